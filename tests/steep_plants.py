"""Two test plants with steep ends like those of issue 20's filer, built by the test
session from the C plant ``models/foreign/lco_pouch/LcoPouchEcm.c`` with other tables
and parameters (FMI 2.0 Model Exchange only; current in mA positive on charge, degC,
percent, as the LCO plant):

* ``nmc_knee``: a 3 Ah NMC cell, 2.5-4.2 V: Chen2020's NMC811 curve (the ``nmc811``
  plant's) from 2.86 V to 4.16 V, with exponential knees at both ends: the last 0.36 V
  collapse with an e-folding of 0.1 % of SOC (up to 360 V per unit of SOC: 80 mV per
  1 s step at 1C where V_t reaches V_min under 1C, the knee the filer saw; beyond SOC 0
  it goes on with that slope), the last 27 mV rise with the same e-folding; above SOC 1
  it rises with 150 V per unit of SOC. The identified table (1 % grid) sees each knee
  as one steep segment.
* ``lto``: a 2.75 Ah LTO-anode cell, 1.5-2.8 V, rated for 10C charging (the coarse
  identification cycle then moves 1 % of SOC per 30 s step), with exponential ends
  (e-folding over 3 % of SOC) and 60 / 80 V per unit of SOC beyond its window.

The knees are smooth (exponentials of SOC evaluated in the C code, not table segments):
a real OCV curve has no kinks.

:func:`build` writes each plant's FMU, port map and true parameters (the format of
``models/foreign/*_truth.toml``, on the window's SOC scale: SOC 0 at OCV = V_min, 1 at
V_max) into a folder.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
LCO = ROOT / "models" / "foreign" / "lco_pouch"
N = 101  # table points (SOC 0, 0.01, ..., 1), as LcoPouchEcm_tables.h

#: the NMC811 curve of models/foreign/nmc811 (Chen2020), SOC 0, 0.02, ..., 1
_NMC_OCV = [
    2.50000, 2.86249, 3.05040, 3.15529, 3.22763, 3.29591, 3.36368, 3.41573, 3.44798, 3.46868,
    3.48519, 3.50136, 3.51898, 3.53864, 3.55988, 3.58145, 3.60193, 3.62051, 3.63715, 3.65240,
    3.66701, 3.68174, 3.69722, 3.71390, 3.73188, 3.75087, 3.77024, 3.78920, 3.80722, 3.82417,
    3.84058, 3.85777, 3.87793, 3.90201, 3.92655, 3.94791, 3.96676, 3.98503, 4.00373, 4.02296,
    4.04208, 4.05991, 4.07491, 4.08578, 4.09239, 4.09666, 4.10250, 4.11437, 4.13507, 4.16449,
    4.20000]


@dataclass(frozen=True)
class SteepPlant:
    name: str
    V_min: float
    V_max: float
    I_charge_max: float
    body: tuple  # OCV without the knees [V] at plant SOC 0, 0.01, ..., 1 (25 degC)
    mu: tuple  # dOCV/dT [V/K] at the same SOCs
    knee_lo: tuple  # (A [V], w [1]): - A exp(-SOC/w)
    knee_hi: tuple  # (A [V], w [1]): + A exp((SOC - 1)/w)
    slope_below: float  # least dOCV/dSOC below plant SOC 0 [V]
    slope_above: float  # least dOCV/dSOC above plant SOC 1 [V]
    capacity_mAh: float  # charge of plant SOC 0 -> 1
    R0: float
    RF: float
    tauF: float
    RS: float
    tauS: float
    mCp: float
    hA: float
    guid: str

    def _in(self, s):
        grid = np.linspace(0.0, 1.0, N)
        (al, wl), (ah, wh) = self.knee_lo, self.knee_hi
        return np.interp(s, grid, self.body) - al * np.exp(-s / wl) + ah * np.exp((s - 1.0) / wh)

    def _end_slopes(self):
        (al, wl), (ah, wh) = self.knee_lo, self.knee_hi
        g0 = al / wl + ah / wh * math.exp(-1.0 / wh)
        g1 = al / wl * math.exp(-1.0 / wl) + ah / wh
        return max(self.slope_below, g0), max(self.slope_above, g1)

    def ocv_at(self, s) -> np.ndarray:
        """The plant's OCV [V] at plant SOC ``s`` (as ``ocv25`` of its C code)."""
        s = np.asarray(s, float)
        g0, g1 = self._end_slopes()
        v = self._in(np.clip(s, 0.0, 1.0))
        v = np.where(s < 0.0, self._in(0.0) + g0 * s, v)
        return np.where(s > 1.0, self._in(1.0) + g1 * (s - 1.0), v)

    def window(self) -> tuple[float, float]:
        """Plant SOCs where the OCV is V_min and V_max (bisection)."""
        def solve(v):
            a, b = -0.05, 1.05
            for _ in range(200):
                m = 0.5 * (a + b)
                a, b = (m, b) if self.ocv_at(m) < v else (a, m)
            return 0.5 * (a + b)
        return solve(self.V_min), solve(self.V_max)

    def truth(self) -> dict:
        lo, hi = self.window()
        s_w = np.linspace(0.0, 1.0, N)
        s_p = lo + s_w * (hi - lo)
        mu = np.interp(np.clip(s_p, 0.0, 1.0), np.linspace(0.0, 1.0, N), self.mu)
        return {"capacity_C": self.capacity_mAh * 3.6 * (hi - lo),
                "R0_ohm": self.R0 + self.RF * (1 - math.exp(-1 / self.tauF)) + self.RS * (1 - math.exp(-1 / self.tauS)),
                "mCp_J_per_K": self.mCp, "hA_W_per_K": self.hA, "V_min_V": self.V_min, "V_max_V": self.V_max,
                "soc": s_w.tolist(), "ocv_V": self.ocv_at(s_p).tolist(),
                "dOCV_dT_mV_per_K": (mu * 1e3).tolist()}


def _nmc_knee() -> SteepPlant:
    src = np.linspace(0.0, 1.0, len(_NMC_OCV))
    s = np.linspace(0.0, 1.0, N)
    body = np.interp(0.02 + s * (0.985 - 0.02), src, _NMC_OCV)  # 2.86 ... 4.16 V
    mu = np.interp(s, [0.0, 0.4, 1.0], [-3e-4, 0.0, 1e-4])
    return SteepPlant("nmc_knee", 2.5, 4.2, 3.0, tuple(body), tuple(mu),
                      (float(body[0]) - 2.5, 0.001), (4.2 - float(body[-1]), 0.001), 0.0, 150.0, 3000.0,
                      0.025, 0.010, 15.0, 0.015, 400.0, 45.0, 0.10,
                      "{0b7c2a61-5d3e-4f8a-9c1b-6e2d4a8f0c31}")


def _lto() -> SteepPlant:
    s = np.linspace(0.0, 1.0, N)
    body = 2.25 + 0.35 * (s - 0.5) + 0.05 * np.tanh((s - 0.5) / 0.1)
    mu = np.interp(s, [0.0, 0.5, 1.0], [-2e-4, -5e-5, 1e-4])
    return SteepPlant("lto", 1.5, 2.8, 27.5, tuple(body), tuple(mu),
                      (float(body[0]) - 1.5, 0.03), (2.8 - float(body[-1]), 0.03), 60.0, 80.0, 2750.0,
                      0.010, 0.004, 20.0, 0.006, 500.0, 60.0, 0.15,
                      "{7e41d2c8-93a6-4b0f-8d25-1f6c3e9a7b54}")


PLANTS = {"nmc_knee": _nmc_knee(), "lto": _lto()}


#: ocv25 of the test plants: the table plus the smooth knees, linear beyond [0, 1] with
#: the steeper of the knees' end slope and SLOPE_*
_OCV25 = """static double knee(double s) {
    return -KNEE_LO_A * exp(-s / KNEE_LO_W) + KNEE_HI_A * exp((s - 1.0) / KNEE_HI_W);
}

static double ocv25(double soc) {
    if (soc < 0.0) return OCV_V[0] + knee(0.0) + SLOPE_BELOW_EMPTY_V * soc;
    if (soc > 1.0) return OCV_V[TABLE_N - 1] + knee(1.0) + SLOPE_ABOVE_FULL_V * (soc - 1.0);
    return table(OCV_V, soc) + knee(soc);
}
"""


def _sub(text: str, pattern: str, repl: str, flags: int = 0) -> str:
    out, n = re.subn(pattern, repl, text, flags=flags)
    if n != 1:
        raise AssertionError(f"LcoPouchEcm source changed: {pattern!r} matched {n} times")
    return out


def _header(p: SteepPlant) -> str:
    def arr(name, v, fmt):
        items = [fmt % x for x in v]
        rows = [", ".join(items[i:i + 8]) for i in range(0, len(items), 8)]
        return f"static const double {name}[TABLE_N] = {{\n    " + ",\n    ".join(rows) + "\n};\n"
    return (f"/* tables of the test plant {p.name} (tests/steep_plants.py) */\n"
            "#ifndef LCO_POUCH_ECM_TABLES_H\n#define LCO_POUCH_ECM_TABLES_H\n"
            f"#define TABLE_N {N}\n"
            f"#define KNEE_LO_A {p.knee_lo[0]!r}\n#define KNEE_LO_W {p.knee_lo[1]!r}\n"
            f"#define KNEE_HI_A {p.knee_hi[0]!r}\n#define KNEE_HI_W {p.knee_hi[1]!r}\n"
            + arr("OCV_V", p.body, "%.9f") + arr("DOCV_DT_V_PER_K", p.mu, "%.6e") + "#endif\n")


def build(name: str, dest: Path) -> tuple[Path, Path, dict]:
    """(FMU, port map, truth) of plant ``name`` in folder ``dest`` (reused when built)."""
    from cosim.exchange.pfmu import build_c_fmu

    p = PLANTS[name]
    d = Path(dest) / name
    fmu = d / "LcoPouchEcm.fmu"
    pmap = d / f"{name}.toml"
    if not fmu.exists():
        d.mkdir(parents=True, exist_ok=True)
        c = (LCO / "LcoPouchEcm.c").read_text()
        g0, g1 = p._end_slopes()
        c = _sub(c, r"#define SLOPE_BELOW_EMPTY_V 80\.0", f"#define SLOPE_BELOW_EMPTY_V {g0!r}")
        c = _sub(c, r"#define SLOPE_ABOVE_FULL_V 60\.0", f"#define SLOPE_ABOVE_FULL_V {g1!r}")
        c = _sub(c, r"static double ocv25\(double soc\) \{.*?\n\}\n", _OCV25, re.DOTALL)
        c = _sub(c, r'#define GUID "\{[^}]*\}"', f'#define GUID "{p.guid}"')
        starts = {"nominalCapacity": p.capacity_mAh, "seriesResistance": p.R0, "fastResistance": p.RF,
                  "fastTimeConstant": p.tauF, "slowResistance": p.RS, "slowTimeConstant": p.tauS,
                  "heatCapacity": p.mCp, "coolingConductance": p.hA}
        body = re.search(r"PARAMETER_START\[N_PARAMETERS\] = \{(.*?)\};", c, re.DOTALL)
        vals = re.findall(r"([0-9.]+),\s*/\* (\w+)", body.group(1))
        names = [n for _, n in vals]
        new = body.group(1)
        for (v, n) in vals:
            if n in starts:
                new = _sub(new, rf"{re.escape(v)},(\s*/\* {n}\b)", f"{starts[n]!r},\\1")
        c = c.replace(body.group(1), new)
        assert set(starts) <= set(names), names
        (d / "LcoPouchEcm.c").write_text(c)
        (d / "LcoPouchEcm_tables.h").write_text(_header(p))
        md = (LCO / "modelDescription.xml").read_text()
        md = _sub(md, r'guid="\{[^}]*\}"', f'guid="{p.guid}"')
        for n, v in starts.items():
            md = _sub(md, rf'(name="{n}"[^>]*>\s*<Real [^>]*?start=")[^"]*"', rf'\g<1>{v!r}"')
        md = re.sub(r'description="Enertech[^"]*"', f'description="test plant {p.name} (tests/steep_plants.py)"', md)
        (d / "modelDescription.xml").write_text(md)
        build_c_fmu(d / "LcoPouchEcm.c", fmu)
        m = (LCO / "LcoPouchEcm.toml").read_text()
        m = _sub(m, r'fmu = "[^"]*"', f'fmu = "{fmu.name}"')
        m = _sub(m, r"V_min_V = 3\.0", f"V_min_V = {p.V_min}")
        m = _sub(m, r"V_max_V = 4\.2", f"V_max_V = {p.V_max}")
        m = _sub(m, r"I_charge_max_A = 2\.28", f"I_charge_max_A = {p.I_charge_max}")
        pmap.write_text(m)
    return fmu, pmap, p.truth()
