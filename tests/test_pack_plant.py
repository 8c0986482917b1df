"""The pack plant FMU (models/pack) against the single-cell FMU, an independent numpy /
scipy computation of the pack equations, and the FMI standard; the pack assembled from
cell FMUs (cosim.pack.wiring) against the pack FMU."""
from __future__ import annotations

import ctypes

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Model
from fmpy.fmi3 import FMU3Model
from fmpy.validation import validate_fmu

from _pack import CELL_STATES, PackPlant, PackReference, pack_current, spread
from _plant import AGING, Plant, aging_parameters
from cosim import build
from cosim.blocks import Block, Constant, Signal
from cosim.cell import NOMINAL
from cosim.fmu import FmuBlock
from cosim.master import System
from cosim.pack import PackArrangement
from cosim.pack.wiring import PackWiring, _PackModel, battery_cell_start

VERSIONS = ("2.0", "3.0")


@pytest.fixture(scope="module")
def pack_fmu():
    """pack_fmu(arrangement, version) -> path, built if missing or stale."""
    return lambda arrangement, version="3.0": build.build_pack_fmu(arrangement, version)


def _battery(version, battery_fmus):
    return battery_fmus[version]


# ---- the FMUs ----------------------------------------------------------------------------
@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("arrangement", ["1p12s", "4p3s", "4p24s"])
def test_validate_fmu_reports_nothing(pack_fmu, arrangement, version):
    path = pack_fmu(arrangement, version)
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    arr = PackArrangement.parse(arrangement)
    assert md.numberOfContinuousStates == 5 * arr.n_cells
    names = {v.name for v in md.modelVariables}
    if version == "3.0":
        shapes = {v.name: tuple(v.shape) for v in md.modelVariables}
        assert shapes["SOC"] == (arr.n_cells,) and shapes["V_group"] == (arr.n_series,)
        assert shapes["V_pack"] == () and shapes["bleed"] == (arr.n_cells,)
        assert md.variableNamingConvention == "structured"
    else:
        assert {f"SOC[{k}]" for k in range(1, arr.n_cells + 1)} <= names
        assert f"der(T[{arr.n_cells}])" in names and f"SOC[{arr.n_cells + 1}]" not in names


def test_build_names_and_errors(tmp_path):
    assert build.pack_fmu_path("4p24s").name == "Pack-4p24s.fmu"
    assert build.pack_fmu_path("1p12s", "3.0").name == "Pack-1p12s-fmi3.fmu"
    assert build.load_pack_model("2p6s").identifier == "Pack_2p6s"
    with pytest.raises(ValueError, match="expected <Np>p<Ns>s"):
        build.pack_fmu_path("4x24")
    with pytest.raises(build.BuildError, match="must give the sizes of the dimensions"):
        build.load_model("pack")


def test_fmi2_element_dependencies_follow_the_groups(pack_fmu):
    """FMI 2.0 ModelStructure: a cell's V_t depends on its own group's cells only; its
    temperature derivative on its thermal neighbours' temperatures."""
    md = read_model_description(str(pack_fmu("4p3s", "2.0")))
    arr = PackArrangement(4, 3)
    outputs = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    ders = {u.variable.name: {d.name for d in u.dependencies} for u in md.derivatives}
    k = 5  # cell 6, 1-based; group 2
    group = {f"SOC[{j + 1}]" for j in arr.cells_of(arr.group_of(k))}
    assert {d for d in outputs[f"V_t[{k + 1}]"] if d.startswith("SOC")} == group
    assert {d for d in ders[f"der(T[{k + 1}])"] if d.startswith("T[")} == \
        {f"T[{n + 1}]" for n in [k] + arr.neighbours(k)}
    assert outputs["V_pack"] >= {f"R[{j}]" for j in range(1, 13)} | {"I"}


# ---- per-cell physics: bit-identical to Battery.fmu --------------------------------------------
def _cell_inputs(t, n):
    """Per-cell fault heat and depth of discharge."""
    f = np.zeros(n)
    if 1000.0 <= t < 1300.0:
        f[4] = 2.0
    return f, 0.2 + 0.05 * np.arange(n) / n


@pytest.mark.parametrize("version", VERSIONS)
def test_1p12s_cells_are_bit_identical_to_battery_fmu(pack_fmu, battery_fmus, version):
    """Each cell of an uncoupled 1p12s pack, with spread, aging, per-cell fault heat and
    DOD, follows Battery.fmu given the same parameters and current to the last bit, over
    steps from 0.25 s to 450 s (the CS step control is per cell)."""
    arr = PackArrangement(1, 12)
    n = arr.n_cells
    sp = spread(arr, seed=3)
    soc0 = 0.3 + 0.01 * np.arange(n)
    pack = PackPlant(pack_fmu(arr.name, version), arr,
                     {"SOC": soc0, **sp, **aging_parameters(AGING)})
    cells = [Plant(battery_fmus[version], {
        "SOC": soc0[k], **battery_cell_start(sp["capacity_scale"][k], sp["R0_scale"][k],
                                             sp["heat_capacity_scale"][k]),
        **aging_parameters(AGING)}) for k in range(n)]
    steps = [1.0] * 300 + [0.5, 1.5, 7.0, 450.0, 3.0, 120.0, 0.25, 300.0, 17.75] * 2 + [10.0] * 60
    names = CELL_STATES + ("V_t", "OCV")
    t = 0.0
    try:
        for h in steps:
            I = pack_current(t)
            f, dod = _cell_inputs(t, n)
            pack.put(I=I, f=f, DOD=dod, T_inf=298.15 if t < 1500 else 290.0)
            for k, c in enumerate(cells):
                c.set(I=I, f=f[k], DOD=dod[k], T_inf=298.15 if t < 1500 else 290.0)
                c.step(t, h)
            pack.step(t, h)
            t += h
            got = np.array([pack.take(x) for x in names])
            ref = np.array([c.get(*names) for c in cells]).T
            assert got.tobytes() == ref.tobytes(), (t, np.abs(got - ref).max(axis=1))
        assert pack.take("V_pack")[0] == sum(pack.take("V_t"))  # 1p: V_group = V_t
    finally:
        pack.close()
        for c in cells:
            c.close()
    assert got[0].max() > got[0].min() + 0.01  # the spread shows
    assert abs(got[3] - 1.0 / (NOMINAL.capacity_C * sp["capacity_scale"])).max() > 1e-9  # aging ran


def _me_instance(path, version, start):
    md = read_model_description(str(path))
    unzip = extract(str(path))
    kw = dict(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.modelExchange.modelIdentifier)
    fmu = (FMU2Model if version == "2.0" else FMU3Model)(**kw)
    fmu.instantiate()
    if version == "2.0":
        fmu.setupExperiment(startTime=0.0)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    for name, value in start.items():
        vals = list(np.ravel(value))
        if version == "2.0" and len(vals) > 1:
            fmu.setReal([vr[f"{name}[{j + 1}]"] for j in range(len(vals))], vals)
        elif version == "2.0":
            fmu.setReal([vr[name]], vals)
        else:
            fmu.setFloat64([vr[name]], vals)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    if version == "2.0":
        fmu.newDiscreteStates()
    else:
        fmu.updateDiscreteStates()
    fmu.enterContinuousTimeMode()
    return fmu, md, vr


@pytest.mark.parametrize("version", VERSIONS)
def test_me_derivatives_are_bit_identical_to_battery_fmu(pack_fmu, battery_fmus, version):
    """Model Exchange: at random states and inputs, the pack's derivatives of every cell
    equal Battery.fmu's to the last bit (uncoupled 1p12s, with spread and aging)."""
    arr = PackArrangement(1, 12)
    n = arr.n_cells
    sp = spread(arr, seed=5)
    rng = np.random.default_rng(7)
    pack, _, pvr = _me_instance(pack_fmu(arr.name, version), version,
                                {**sp, **aging_parameters(AGING)})
    cells = [_me_instance(battery_fmus[version], version, {
        **battery_cell_start(sp["capacity_scale"][k], sp["R0_scale"][k], sp["heat_capacity_scale"][k]),
        **aging_parameters(AGING)}) for k in range(n)]
    try:
        for _ in range(20):
            x = np.concatenate([rng.uniform(0.02, 0.98, n), rng.uniform(-0.05, 0.05, n),
                                rng.uniform(280, 320, n), NOMINAL.theta0 * rng.uniform(0.9, 1.1, n),
                                NOMINAL.R0_ohm * rng.uniform(0.8, 1.3, n)])
            I, T_inf = rng.uniform(-3, 3), rng.uniform(280, 310)
            f, dod = rng.uniform(0, 5, n), rng.uniform(0, 1, n)
            if version == "2.0":
                pack.setReal([pvr["I"], pvr["T_inf"]] + [pvr[f"f[{k + 1}]"] for k in range(n)]
                             + [pvr[f"DOD[{k + 1}]"] for k in range(n)], [I, T_inf, *f, *dod])
            else:
                pack.setFloat64([pvr["I"], pvr["T_inf"], pvr["f"], pvr["DOD"]], [I, T_inf, *f, *dod])
            dx = _derivatives(pack, version, x).reshape(5, n)
            for k, (c, _, cvr) in enumerate(cells):
                refs, vals = [cvr["I"], cvr["T_inf"], cvr["f"], cvr["DOD"]], [I, T_inf, f[k], dod[k]]
                c.setReal(refs, vals) if version == "2.0" else c.setFloat64(refs, vals)
                dk = _derivatives(c, version, x.reshape(5, n)[:, k])
                assert dx[:, k].tobytes() == dk.tobytes(), (k, dx[:, k], dk)
    finally:
        for fmu in [pack] + [c for c, _, _ in cells]:
            fmu.terminate()
            fmu.freeInstance()


def _derivatives(fmu, version, x):
    """Set the continuous states x, return the state derivatives (Model Exchange)."""
    n = len(x)
    xs, dx = (ctypes.c_double * n)(*x), (ctypes.c_double * n)()
    fmu.setContinuousStates(xs, n)
    (fmu.getDerivatives if version == "2.0" else fmu.getContinuousStateDerivatives)(dx, n)
    return np.array(dx)


def _run_pack(path, arrangement, start, steps, inputs):
    """CS run with fmpy: every output array after each step, stacked."""
    p = PackPlant(path, arrangement, start)
    outs = ("SOC", "V_c", "T", "theta", "R", "V_t", "I_cell", "I_bleed", "OCV", "V_group", "V_pack")
    rows = {o: [] for o in outs}
    t = 0.0
    try:
        for h in steps:
            p.put(**inputs(t))
            p.step(t, h)
            t += h
            for o in outs:
                rows[o].append(p.take(o))
    finally:
        p.close()
    return {o: np.array(v) for o, v in rows.items()}


def _bleed_inputs(arr):
    def inputs(t):
        bleed = np.zeros(arr.n_cells)
        if t >= 300.0:
            bleed[[1, 6]] = 1.0
            bleed[9] = 0.5
        f = np.zeros(arr.n_cells)
        f[5] = 3.0 if t >= 200.0 else 0.0
        return {"I": pack_current(t, arr.n_parallel), "bleed": bleed, "f": f}
    return inputs


def test_fmi2_and_fmi3_give_the_same_results(pack_fmu):
    """A coupled 4p3s pack with spread, bleeding and a fault: every output bit-identical
    in the FMI 2.0 and 3.0 builds."""
    arr = PackArrangement(4, 3)
    start = {**spread(arr, seed=11), "G_neighbour": 0.4, "SOC": 0.4}
    steps = [1.0] * 600 + [30.0] * 40
    r2 = _run_pack(pack_fmu(arr.name, "2.0"), arr, start, steps, _bleed_inputs(arr))
    r3 = _run_pack(pack_fmu(arr.name, "3.0"), arr, start, steps, _bleed_inputs(arr))
    for o in r2:
        assert r2[o].tobytes() == r3[o].tobytes(), o
    assert np.ptp(r2["I_cell"][-1]) > 0.01  # the branches carry different currents


# ---- the parallel split -----------------------------------------------------------------------
def test_parallel_split_conserves_current_and_matches_a_linear_solve(pack_fmu):
    """4p24s in the master (FMI 3 arrays) with a resistance spread and bleeding: at every
    recorded step every group's branch currents add up to the pack current plus the
    group's bleed currents to 1e-12 A, and equal the solution of the group's linear
    equations (numpy.linalg.solve from the recorded OCV, V_c, R) to 1e-12 A."""
    arr = PackArrangement(4, 24)
    sp = spread(arr, seed=2, resistance=0.05)
    s = System(1.0)
    s.add(Signal("load", lambda t: pack_current(t, 4), "I", unit="A"))
    s.add(FmuBlock("pack", pack_fmu(arr.name, "3.0"),
                   start={**sp, "SOC": np.linspace(0.35, 0.45, arr.n_cells)}))
    s.connect("load.I", "pack.I")
    bleed = np.zeros(arr.n_cells)
    bleed[[3, 10, 40, 95]] = 1.0
    s.at(400.0, "pack.bleed", bleed)
    r = s.run(1500.0)
    # outputs at row k come from the step with the inputs recorded at row k - 1
    I = r["pack.I"][:-1]
    out = {x: r[f"pack.{x}"][1:] for x in ("I_cell", "I_bleed", "OCV", "V_c", "R", "V_group", "V_t")}
    b_in = r["pack.bleed"][:-1]
    groups = np.arange(arr.n_cells) // arr.n_parallel
    for g in range(arr.n_series):
        ks = groups == g
        balance = out["I_cell"][:, ks].sum(axis=1) - (I + out["I_bleed"][:, ks].sum(axis=1))
        assert np.abs(balance).max() <= 1e-12, (g, np.abs(balance).max())
    worst_I = worst_V = 0.0
    for i in range(len(I)):
        Ik, V = _split_from(out["OCV"][i] - out["V_c"][i], out["R"][i], I[i], b_in[i], arr, 33.0)
        worst_I = max(worst_I, np.abs(Ik - out["I_cell"][i]).max())
        worst_V = max(worst_V, np.abs(V - out["V_group"][i]).max())
    assert worst_I <= 1e-12 and worst_V <= 1e-12, (worst_I, worst_V)
    # the spread makes the split uneven, and the cells of a group share one voltage
    assert np.ptp(out["I_cell"][-1][:4]) > 0.02
    assert np.abs(out["V_t"] - out["V_group"][:, groups]).max() < 1e-12
    assert np.abs(out["I_bleed"][-1][[3, 10, 40, 95]] - out["V_group"][-1][[0, 2, 10, 23]] / 33.0).max() < 1e-15


def _split_from(a, R, I, bleed, arr, R_bleed):
    """numpy.linalg.solve of each group's [R_j I_j + V = a_j, sum I_j - G_bleed V = I]."""
    Np = arr.n_parallel
    I_cell = np.empty(arr.n_cells)
    V = np.empty(arr.n_series)
    for g in range(arr.n_series):
        ks = list(arr.cells_of(g))
        A = np.zeros((Np + 1, Np + 1))
        A[np.arange(Np), np.arange(Np)] = R[ks]
        A[:Np, Np] = 1.0
        A[Np, :Np] = 1.0
        A[Np, Np] = -bleed[ks].sum() / R_bleed
        x = np.linalg.solve(A, np.concatenate([a[ks], [I]]))
        I_cell[ks], V[g] = x[:Np], x[Np]
    return I_cell, V
