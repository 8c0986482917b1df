"""Property-based tests (hypothesis, issue 8): the master on random connection graphs
(evaluation order respected, algebraic loops detected and named correctly) and the
scenario-file parser (valid files round-trip; any out-of-range value, unknown key or
wrong type is named by its key)."""
import math
import re

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import corpus
from cosim.blocks import Block
from cosim.config import ConfigError, Integer, Number, Table
from cosim.master import AlgebraicLoopError, System
from cosim.scenario_file import SCHEMA, load_scenario, parse_scenario

SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


class Sum(Block):
    """y = x0 + x1 + ... + c*(t + 1), direct feedthrough."""

    feedthrough = True
    outputs = ("y",)

    def __init__(self, name, n_inputs, c):
        super().__init__(name)
        self.inputs = tuple(f"x{j}" for j in range(n_inputs))
        self.c = c

    def step(self, t, dt, u):
        acc = 0.0
        for v in u:
            acc += v
        return (acc + self.c * (t + 1.0),)

    def start(self, t0, u):
        return self.step(t0, 0.0, u)


class Delay(Block):
    """y(t + dt) = u(t), no feedthrough (a state block)."""

    inputs = ("u",)
    outputs = ("y",)

    def step(self, t, dt, u):
        return (u[0],)


@st.composite
def graphs(draw):
    """n feedthrough blocks in a random topological order ``topo``; forward edges
    (earlier -> later in ``topo``) and feedback edges through unit delays."""
    n = draw(st.integers(2, 7))
    topo = draw(st.permutations(range(n)))
    forward = []
    for p in range(1, n):
        for q in draw(st.lists(st.integers(0, p - 1), max_size=3, unique=True)):
            forward.append((topo[q], topo[p]))
    feedback = []
    for p in range(n - 1):
        if draw(st.booleans()) and draw(st.booleans()):
            q = draw(st.integers(p, n - 1))
            feedback.append((topo[q], topo[p]))  # later -> earlier (or itself): via a delay
    add_order = draw(st.permutations(range(n)))
    return n, topo, forward, feedback, add_order


def build(n, forward, feedback, add_order, direct_cycle=()):
    inputs = {i: [] for i in range(n)}  # dst -> [(kind, src)] in input order
    for a, b in forward:
        inputs[b].append(("ft", a))
    for a, b in feedback:
        inputs[b].append(("delay", a))
    for a, b in direct_cycle:
        inputs[b].append(("ft", a))
    s = System(1.0)
    blocks = {i: Sum(f"b{i}", len(inputs[i]), c=i + 1) for i in range(n)}
    for i in add_order:
        s.add(blocks[i])
    edges = []
    for b, ins in inputs.items():
        for j, (kind, a) in enumerate(ins):
            if kind == "ft":
                s.connect(f"b{a}.y", f"b{b}.x{j}")
                edges.append((f"b{a}.y", f"b{b}.x{j}"))
            else:
                d = f"d{a}_{b}_{j}"
                s.add(Delay(d))
                s.connect(f"b{a}.y", f"{d}.u")
                s.connect(f"{d}.y", f"b{b}.x{j}")
    return s, inputs, edges


@SETTINGS
@given(graphs())
def test_random_graphs_are_evaluated_in_dependency_order(g):
    n, topo, forward, feedback, add_order = g
    s, inputs, _ = build(n, forward, feedback, add_order)
    r = s.run(6.0)
    # the schedule lists each block after every block feeding it directly
    line = next(x for x in s.schedule().splitlines() if x.startswith("feedthrough blocks"))
    order = re.findall(r"b(\d+)\[", line)
    pos = {int(b): k for k, b in enumerate(order)}
    assert sorted(pos) == list(range(n))
    for a, b in forward:
        assert pos[a] < pos[b]
    # values, tick by tick, computed independently in the topological order: a direct
    # input sees its source at the same tick, a delayed one the source at the previous
    # tick (0 at t0: the delay's initial output)
    prev = {i: 0.0 for i in range(n)}
    for k, t in enumerate(r.time):
        y = {}
        for i in topo:
            acc = 0.0
            for kind, a in inputs[i]:
                acc += y[a] if kind == "ft" else (prev[a] if k > 0 else 0.0)
            y[i] = acc + (i + 1) * (t + 1.0)
        for i in range(n):
            assert r[f"b{i}.y"][k] == y[i], (k, i)
        prev = y


@SETTINGS
@given(graphs(), st.data())
def test_random_direct_cycles_are_reported_exactly(g, data):
    n, topo, forward, feedback, add_order = g
    length = data.draw(st.integers(1, min(4, n)))
    members = data.draw(st.permutations(range(n)))[:length]
    cycle = [(members[k], members[(k + 1) % length]) for k in range(length)]
    s, inputs, edges = build(n, forward, feedback, add_order, direct_cycle=cycle)
    with pytest.raises(AlgebraicLoopError) as ei:
        s.run(3.0)
    e = ei.value
    conns = e.connections
    assert conns and set(conns) <= set(edges)  # reported connections exist, all direct
    blocks_of = [(src.split(".")[0], dst.split(".")[0]) for src, dst in conns]
    for (a1, b1), (a2, b2) in zip(blocks_of, blocks_of[1:] + blocks_of[:1]):
        assert b1 == a2  # a closed chain: each connection ends where the next begins
    assert set(e.blocks) == {a for a, _ in blocks_of}
    assert all(b in str(e) for b in e.blocks)


# ---- scenario files ------------------------------------------------------------------------------
def numeric_keys(spec=SCHEMA, prefix=""):
    """(dotted key, Number spec) of every bounded number in the scenario schema."""
    out = []
    for k, sub in spec.fields.items():
        key = f"{prefix}{k}"
        if isinstance(sub, Table):
            out += numeric_keys(sub, key + ".")
        elif isinstance(sub, Number) and any(x is not None for x in (sub.min, sub.max, sub.gt, sub.lt)):
            out.append((key, sub))
    return out


NUMERIC = numeric_keys()


@st.composite
def scenarios(draw):
    h = draw(st.sampled_from([0.1, 0.5, 1.0, 2.0, 10.0]))
    k_end = draw(st.integers(1, 5000))
    kind = draw(st.sampled_from(["lq", "cccv", "constant", "none"]))
    target = draw(st.floats(0.05, 1.0))
    soc_hi = target if kind in ("lq", "cccv") else 1.0
    soc0 = draw(st.floats(0.0, soc_hi, exclude_max=kind in ("lq", "cccv")))
    d = {"system": {"step_s": h, "t_end_s": k_end * h},
         "plant": {"soc0": soc0, "interface": draw(st.sampled_from(["cs", "me"])),
                   "isolate": draw(st.booleans())},
         "controller": {"kind": kind, "soc_target": target}}
    if draw(st.booleans()):
        d["plant"]["capacity_Ah"] = draw(st.floats(0.01, 100.0))
        d["plant"]["T0_K"] = draw(st.floats(233.15, 373.15))
    if kind == "cccv":
        d["controller"]["c_rate"] = draw(st.floats(0.05, 10.0))
    n_ev = draw(st.integers(0, 3))
    d["events"] = [{"time_s": draw(st.integers(0, k_end)) * h, "target": "plant.f",
                    "value": draw(st.floats(-10, 10))} for _ in range(n_ev)]
    if not d["events"]:
        del d["events"]
    return d


@SETTINGS
@given(scenarios())
def test_valid_scenarios_parse_and_round_trip_through_toml(tmp_path_factory, d):
    scn = parse_scenario(d, file="s.toml")
    for table, values in d.items():
        if isinstance(values, dict):
            for k, v in values.items():
                assert scn.data[table][k] == v
    assert scn.data["system"]["method"] == "gauss-seidel" and scn.data["record"]["every"] == 1
    p = tmp_path_factory.mktemp("scn") / "s.toml"
    p.write_text(corpus.toml_dumps(d))
    assert load_scenario(p).data == parse_scenario(d, file=p).data


def outside(spec: Number):
    """A strategy of values just or far outside the spec's range."""
    if isinstance(spec, Integer):
        opts = []
        if spec.min is not None:
            opts.append(st.integers(int(spec.min) - 10**6, int(spec.min) - 1))
        if spec.max is not None:
            opts.append(st.integers(int(spec.max) + 1, int(spec.max) + 10**6))
        return st.one_of(*opts)
    opts = []
    if spec.min is not None:
        opts.append(st.floats(spec.min - 1e6, spec.min, exclude_max=True))
    if spec.gt is not None:
        opts.append(st.floats(spec.gt - 1e6, spec.gt))
    if spec.max is not None:
        opts.append(st.floats(spec.max, spec.max + 1e6, exclude_min=True))
    if spec.lt is not None:
        opts.append(st.floats(spec.lt, spec.lt + 1e6))
    return st.one_of(*opts)


def set_key(d, key, value):
    node = d
    parts = key.split(".")
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    node[parts[-1]] = value


@SETTINGS
@given(scenarios(), st.data())
def test_any_out_of_range_value_is_named(d, data):
    key, spec = data.draw(st.sampled_from(NUMERIC))
    bad = data.draw(outside(spec).filter(math.isfinite))
    set_key(d, key, bad)
    with pytest.raises(ConfigError) as ei:
        parse_scenario(d, file="scenario.toml")
    e = ei.value
    assert e.key == key and e.file == "scenario.toml"
    assert f"scenario.toml: {key} = " in str(e) and "out of range" in str(e)
    assert f"allowed: {spec.allowed(key)}" in str(e)


@SETTINGS
@given(scenarios(), st.data())
def test_unknown_keys_and_wrong_types_are_named(d, data):
    table = data.draw(st.sampled_from(["system", "plant", "controller"]))
    fields = SCHEMA.fields[table].fields
    name = data.draw(st.from_regex(r"[a-z][a-z0-9_]{0,12}", fullmatch=True))
    assume(name not in fields)
    bad = {k: (dict(v) if isinstance(v, dict) else v) for k, v in d.items()}
    bad[table] = dict(bad[table], **{name: 1.0})
    with pytest.raises(ConfigError) as ei:
        parse_scenario(bad, file="s.toml")
    assert ei.value.key == f"{table}.{name}" and f"unknown key '{table}.{name}'" in str(ei.value)
    assert f"allowed keys in [{table}]" in str(ei.value)
    key, _ = data.draw(st.sampled_from(NUMERIC))
    text = data.draw(st.text(max_size=5))
    set_key(d, key, text)
    with pytest.raises(ConfigError) as ei:
        parse_scenario(d, file="s.toml")
    assert ei.value.key == key and "must be a" in str(ei.value) and "got the string" in str(ei.value)
