"""The aging blocks in the master, feeding theta_ext / R_ext back into the plant FMU."""
import numpy as np
import pytest

from cosim.aging.linear import CycleStress, LinearAging, LinearAgingBlock
from cosim.aging.truth import TrueAging, TrueAgingBlock
from cosim.blocks import Block
from cosim.cell import NOMINAL as CELL
from cosim.fmu import FmuBlock
from cosim.master import System

ONE_C = CELL.one_C_A


class Cycler(Block):
    """CC cycling between two SOC limits: charge at -c_ch [C] up to soc_hi, discharge at
    +c_dis [C] down to soc_lo (feedthrough on SOC)."""

    inputs = ("soc",)
    outputs = ("I",)
    units = {"soc": "1", "I": "A"}
    feedthrough = True

    def __init__(self, name, soc_lo=0.6, soc_hi=0.98, c_ch=1.0, c_dis=1.0):
        super().__init__(name)
        self.lo, self.hi, self.c_ch, self.c_dis = soc_lo, soc_hi, c_ch, c_dis
        self.charging = False

    def _command(self, soc):
        if self.charging and soc >= self.hi:
            self.charging = False
        elif not self.charging and soc <= self.lo:
            self.charging = True
        return (-self.c_ch * ONE_C if self.charging else self.c_dis * ONE_C,)

    def start(self, t0, u):
        return self._command(u[0])

    def step(self, t, dt, u):
        return self._command(u[0])


def test_true_aging_feeds_capacity_and_resistance_back(battery_fmu):
    h = 10.0
    s = System(h)
    s.add(FmuBlock("plant", battery_fmu, outputs=["SOC", "T", "R", "theta"],
                   start={"SOC": 0.9, "use_external_aging": True}))
    s.add(Cycler("load"))
    # degradation_scalar 200: visible aging within a few cycles
    truth = TrueAging(degradation_scalar=200.0)
    s.add(TrueAgingBlock("aging", truth=truth))
    s.add(LinearAgingBlock("linear"))
    s.connect("plant.SOC", "load.soc")
    s.connect("load.I", "plant.I")
    for blk in ("aging", "linear"):
        s.connect("plant.SOC", f"{blk}.soc")
        s.connect("plant.T", f"{blk}.T")
        s.connect("load.I", f"{blk}.I")
    s.connect("aging.theta_ext", "plant.theta_ext")
    s.connect("aging.R_ext", "plant.R_ext")
    r = s.run(4 * 2700.0 + 1800.0)
    soc, I = r["plant.SOC"], r["load.I"]
    # one blast-lite update per discharge end (charging follows a discharge)
    n_ends = int(np.sum((I[:-1] > 0) & (I[1:] < 0)))
    assert n_ends >= 4 and truth.n_updates == n_ends and len(s["linear"].stresses) == n_ends
    # the plant uses the truth's capacity and resistance (one tick after each update)
    assert r.final("plant.theta") == pytest.approx(truth.theta, rel=1e-12)
    assert r.final("plant.R") == pytest.approx(truth.R, rel=1e-12)
    assert truth.q < 0.99 and r.final("plant.theta") > CELL.theta0
    # Eq. (1) with the fed-back theta: dSOC = -theta_ext * I * h on every interval
    th = r["plant.theta"]
    assert np.allclose(np.diff(soc), -th[1:] * I[:-1] * h, rtol=0, atol=1e-12)
    # the linear block saw the same cycles: its state is Eqs. (5)-(6) over their stresses
    lin = s["linear"]
    ref = LinearAging(lin.model.coeffs).predict(lin.stresses, [st.duration_s for st in lin.stresses])
    assert lin.theta == pytest.approx(ref["theta"][-1], rel=1e-12)
    assert lin.stresses[1].dod == pytest.approx(0.38, abs=0.01)
    assert lin.stresses[1].I_charge_A == pytest.approx(-ONE_C, rel=1e-9)
    assert isinstance(lin.stresses[0], CycleStress)
