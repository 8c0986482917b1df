"""Property-based tests (hypothesis, issue 8) of port-map parsing (cosim.exchange.portmap,
read-only use): random valid maps parse to the stated variables, signs and units; a
random unknown key, wrong type, bad sign or missing required entry is an error that
names the file, the entry and the key."""
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import corpus

from cosim.exchange.portmap import PlantMap, PortMapError

SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])
UNITS = {("outputs", "V_t"): ["V", "mV"], ("outputs", "T"): ["K", "degC"],
         ("outputs", "SOC"): ["1", "%"], ("inputs", "I"): ["A", "mA"],
         ("inputs", "T_inf"): ["K", "degC"], ("inputs", "f"): ["W", "mW"]}
REQUIRED = [("outputs", "V_t"), ("outputs", "T"), ("inputs", "I")]
names = st.from_regex(r"[A-Za-z][A-Za-z0-9_]{0,15}", fullmatch=True)


@st.composite
def maps(draw):
    entries = list(REQUIRED) + [k for k in UNITS if k not in REQUIRED and draw(st.booleans())]
    variables = draw(st.lists(names, min_size=len(entries), max_size=len(entries), unique=True))
    data: dict = {"plant": {"name": draw(names)}}
    for (section, signal), var in zip(entries, variables):
        e = {"variable": var, "unit": draw(st.sampled_from(UNITS[(section, signal)]))}
        if draw(st.booleans()):
            e["sign"] = draw(st.sampled_from([1, -1]))
        data.setdefault(section, {})[signal] = e
    return data


def write(tmp_path_factory, data):
    p = tmp_path_factory.mktemp("map") / "plant.toml"
    p.write_text(corpus.toml_dumps(data))
    return p


@SETTINGS
@given(maps())
def test_valid_maps_parse_to_what_they_say(tmp_path_factory, data):
    m = PlantMap.load(write(tmp_path_factory, data))
    for section in ("outputs", "inputs"):
        for signal, e in data.get(section, {}).items():
            spec = m.spec(section, signal)
            assert (spec.variable, spec.unit, spec.sign) == (e["variable"], e["unit"], e.get("sign", 1))


@SETTINGS
@given(maps(), st.data())
def test_unknown_entry_key_is_named_with_file_and_entry(tmp_path_factory, data, d):
    section, signal = d.draw(st.sampled_from(REQUIRED))
    key = d.draw(names)
    assume(key not in {"variable", "unit", "sign", "scale", "offset", "description"})
    data[section][signal][key] = 1.0
    p = write(tmp_path_factory, data)
    with pytest.raises(PortMapError) as ei:
        PlantMap.load(p)
    msg = str(ei.value)
    assert str(p) in msg and f"[{section}.{signal}]" in msg and key in msg


@SETTINGS
@given(maps(), st.data())
def test_bad_values_are_named(tmp_path_factory, data, d):
    section, signal = d.draw(st.sampled_from(REQUIRED))
    field, value = d.draw(st.sampled_from([("sign", 2), ("sign", 0), ("sign", "minus"),
                                           ("unit", 3.5), ("scale", 0.0), ("variable", "")]))
    entry = data[section][signal]
    if field == "scale":
        entry.pop("unit", None)
    entry[field] = value
    p = write(tmp_path_factory, data)
    with pytest.raises(PortMapError) as ei:
        PlantMap.load(p)
    msg = str(ei.value)
    assert str(p) in msg and f"[{section}.{signal}]" in msg and field in msg


@SETTINGS
@given(maps(), st.sampled_from(REQUIRED))
def test_missing_required_entry_is_named(tmp_path_factory, data, which):
    section, signal = which
    del data[section][signal]
    p = write(tmp_path_factory, data)
    with pytest.raises(PortMapError) as ei:
        PlantMap.load(p)
    assert str(p) in str(ei.value) and f"[{section}.{signal}]" in str(ei.value)


def test_syntax_error_and_unknown_section_name_the_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[outputs.V_t]\nvariable = \n")
    with pytest.raises(PortMapError) as ei:
        PlantMap.load(p)
    assert str(p) in str(ei.value) and "TOML" in str(ei.value)
    p.write_text(corpus.toml_dumps({"outputz": {"V_t": {"variable": "v"}}}))
    with pytest.raises(PortMapError, match="outputz"):
        PlantMap.load(p)
