"""Port mapping: unit conversions, sign flips, and the unit checks of connections."""
import math

import pytest

from cosim.blocks import Block, Constant, Gain
from cosim.master import System
from cosim.ports import PortMap, UnitError, check_connection, unit_conversion


@pytest.mark.parametrize("src,dst,x,y", [
    ("K", "degC", 300.0, 26.85),
    ("degC", "K", 25.0, 298.15),
    ("degC", "degF", 100.0, 212.0),
    ("degF", "K", 32.0, 273.15),
    ("A", "mA", 1.2, 1200.0),
    ("mV", "V", 3600.0, 3.6),
    ("Ah", "C", 1.0891666666666666, 3921.0),
    ("mAh", "Ah", 1100.0, 1.1),
    ("1/C", "1/Ah", 1.0 / 3921.0, 3600.0 / 3921.0),
    ("mOhm", "Ohm", 25.0, 0.025),
    ("kWh", "J", 1.0, 3.6e6),
    ("h", "s", 1.5, 5400.0),
    ("%", "1", 98.0, 0.98),
])
def test_unit_conversion_values(src, dst, x, y):
    g, o = unit_conversion(src, dst)
    assert g * x + o == pytest.approx(y, rel=1e-12, abs=1e-12)
    # the inverse map brings the value back
    m = PortMap.convert(src, dst)
    assert m.inverse().apply(m.apply(x)) == pytest.approx(x, rel=1e-12, abs=1e-12)


def test_incompatible_and_unknown_units_are_errors():
    with pytest.raises(UnitError, match="different dimensions"):
        unit_conversion("A", "V")
    with pytest.raises(UnitError, match="unknown unit 'furlong'"):
        unit_conversion("furlong", "m")


def test_sign_flip_and_composition():
    m = PortMap.convert("A", "mA", sign=-1)  # tool current in mA, positive on charge
    assert m.apply(-1.0) == pytest.approx(1000.0)  # 1 A of charge (I < 0 in the paper)
    flip = PortMap.sign_flip("A")
    assert flip.apply(2.5) == -2.5 and flip.then(flip).is_identity
    k2f = PortMap.convert("K", "degC").then(PortMap.convert("degC", "degF"))
    assert k2f.apply(300.0) == pytest.approx(PortMap.convert("K", "degF").apply(300.0), rel=1e-14)
    assert (k2f.from_unit, k2f.to_unit) == ("K", "degF")
    with pytest.raises(UnitError):
        PortMap.convert("K", "degC").then(PortMap.convert("A", "mA"))
    with pytest.raises(ValueError):
        PortMap(gain=0.0)


def test_check_connection_rules():
    # differing units without a mapping: error naming both ends and both units
    with pytest.raises(UnitError) as ei:
        check_connection("plant.T", "K", "ctrl.T_degC", "degC", None)
    msg = str(ei.value)
    assert "plant.T [K]" in msg and "ctrl.T_degC [degC]" in msg
    # convert_units derives the map
    m = check_connection("plant.T", "K", "ctrl.T_degC", "degC", None, convert_units=True)
    assert m.apply(298.15) == pytest.approx(25.0)
    # a unit-aware map must match both ends
    with pytest.raises(UnitError, match="converts from 'degC', but plant.T is in 'K'"):
        check_connection("plant.T", "K", "ctrl.T", "degF", PortMap.convert("degC", "degF"))
    with pytest.raises(UnitError, match="converts to 'mA'"):
        check_connection("a.I", "A", "b.I", "A", PortMap.convert("A", "mA"))
    # a raw gain is the user's statement; undeclared units pass
    assert check_connection("a.I", "A", "b.I", "mA", PortMap.scale(1000.0)).gain == 1000.0
    assert check_connection("a.x", None, "b.x", "K", None).is_identity


class _Sink(Block):
    inputs = ("T_degC",)
    outputs = ("y",)
    units = {"T_degC": "degC"}
    feedthrough = True

    def step(self, t, dt, u):
        return (u[0],)


def test_system_rejects_unit_mismatch_and_applies_mapping():
    s = System(1.0)
    s.add(Constant("src", T=300.0, units={"T": "K"}))
    s.add(_Sink("sink"))
    s.connect("src.T", "sink.T_degC")
    with pytest.raises(UnitError) as ei:
        s.run(2.0)
    assert "src.T [K]" in str(ei.value) and "sink.T_degC [degC]" in str(ei.value)

    s = System(1.0)
    s.add(Constant("src", T=300.0, units={"T": "K"}))
    s.add(_Sink("sink"))
    s.connect("src.T", "sink.T_degC", PortMap.convert("K", "degC"))
    r = s.run(2.0)
    assert r["sink.T_degC"] == pytest.approx([26.85] * 3)
    assert r["sink.y"] == pytest.approx([26.85] * 3)


def test_gain_offset_expression_matches_apply():
    # the master emits the mapping as source code: it must compute exactly apply()
    for m in (PortMap(), PortMap(-1.0), PortMap(2.5), PortMap(1.0, -273.15), PortMap(1e3, 7.0)):
        x = 301.7
        assert eval(m.expr("x"), {"x": x}) == m.apply(x)  # noqa: S307 - the expression under test
    s = System(0.5)
    s.add(Constant("c", y=2.0))
    s.add(Gain("g", 1.0))
    s.connect("c.y", "g.x", PortMap(3.0, -1.0))
    assert s.run(1.0)["g.y"] == pytest.approx([5.0, 5.0, 5.0])
    assert math.isclose(PortMap.convert("K", "degC").offset, -273.15)
