"""The pack plant FMU (models/pack) against the single-cell FMU, an independent numpy /
scipy computation of the pack equations, and the FMI standard; the pack assembled from
cell FMUs (cosim.pack.wiring) against the pack FMU."""
from __future__ import annotations

import ctypes

import numpy as np
import pytest
from _pack import CELL_STATES, PackPlant, PackReference, pack_current, spread
from _plant import AGING, Plant, aging_parameters
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Model
from fmpy.fmi3 import FMU3Model
from fmpy.validation import validate_fmu

from cosim import build
from cosim.blocks import Constant, Signal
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
    kw = {"guid": md.guid, "unzipDirectory": unzip, "modelIdentifier": md.modelExchange.modelIdentifier}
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


# ---- thermal coupling ------------------------------------------------------------------------
def test_thermal_coupling_matches_solve_ivp(pack_fmu):
    """A coupled 4p3s pack (G = 0.4 W/K between neighbours, heat-capacity and resistance
    spread, a 3 W fault in cell 6, bleeding, a charge/rest/discharge current) against
    scipy's DOP853 at rtol 1e-12 of the pack equations written independently in numpy
    (tests/_pack.py), inputs held over each 10 s step. Bound: what the integrator's
    error control allows, the sum over the steps of the local error sqrt(5)*rtol*
    (nominal + |x|) of a state (a cell's RMS error norm <= 1 over its 5 states)."""
    from scipy.integrate import solve_ivp

    arr = PackArrangement(4, 3)
    sp = spread(arr, seed=8, heat_capacity=0.1)
    G, h, t_end = 0.4, 10.0, 1800.0
    inputs = _bleed_inputs(arr)
    steps = [h] * int(t_end / h)
    r = _run_pack(pack_fmu(arr.name, "3.0"), arr, {**sp, "G_neighbour": G, "SOC": 0.4}, steps, inputs)
    ref = PackReference(arr, sp["capacity_scale"], sp["R0_scale"], sp["heat_capacity_scale"], G)
    x = ref.initial_state(0.4)
    atol = 1e-12 * np.repeat([1.0, 0.1, 300.0, 2.5e-4, 0.025], arr.n_cells)
    xs = []
    for k in range(len(steps)):
        u = inputs(k * h)

        def rhs(_t, y, u=u):
            return ref.derivatives(y, u["I"], NOMINAL.T_ambient_K, u["f"], u["bleed"])

        sol = solve_ivp(rhs, (k * h, (k + 1) * h), x, method="DOP853", rtol=1e-12, atol=atol)
        x = sol.y[:, -1]
        xs.append(x)
    xs = np.array(xs).reshape(len(steps), 5, arr.n_cells)
    rtol = build.CS_SETTINGS["CS_RTOL"]
    for i, (name, nominal) in enumerate(zip(CELL_STATES[:3], (1.0, 0.1, 300.0))):
        err = np.abs(r[name] - xs[:, i]).max()
        bound = len(steps) * np.sqrt(5) * rtol * (nominal + np.abs(xs[:, i]).max())
        assert err < bound, (name, err, bound)
    # the coupling matters: without it the fault cell's neighbours stay cooler
    r0 = _run_pack(pack_fmu(arr.name, "3.0"), arr, {**sp, "G_neighbour": 0.0, "SOC": 0.4}, steps, inputs)
    near = arr.neighbours(5)
    assert (r["T"][-1, near] - r0["T"][-1, near]).min() > 0.1
    assert r0["T"][-1, 5] - r["T"][-1, 5] > 0.5


# ---- the pack from cell FMUs ------------------------------------------------------------------
def _system(block, t_end, arr, bleed=True):
    s = System(1.0)
    s.add(Signal("load", lambda t: pack_current(t, arr.n_parallel), "I", unit="A"))
    s.add(Constant("coolant", T_inf=298.15, units={"T_inf": "K"}))
    s.add(block)
    s.connect("load.I", "pack.I")
    s.connect("coolant.T_inf", "pack.T_inf")
    inputs = _bleed_inputs(arr)
    for t in (200.0, 300.0):
        u = inputs(t)
        s.at(t, "pack.f", u["f"])
        if bleed:
            s.at(t, "pack.bleed", u["bleed"])
    return s.run(t_end)


def _wiring(arr, sp, battery, **kw):
    cells = [battery_cell_start(*x) for x in zip(sp["capacity_scale"], sp["R0_scale"],
                                                  sp["heat_capacity_scale"])]
    return PackWiring("pack", arr, battery, cell_start=cells, soc0=0.4, **kw)


@pytest.mark.parametrize("arrangement, G", [("1p12s", 0.3), ("4p3s", 0.4)])
def test_n_cell_fmus_agree_with_the_pack_fmu(pack_fmu, battery_fmus, arrangement, G):
    """The pack as 12 Battery.fmu (Model Exchange, integrated together by the wiring
    block, the split solved from the cells' V_t(I)) against the pack FMU (FMI 3 arrays,
    Model Exchange, the same integrator settings): spread, coupling, bleeding and a
    fault; every output within 1e-9 at every step."""
    arr = PackArrangement.parse(arrangement)
    sp = spread(arr, seed=6)
    t_end = 900.0
    fmu = FmuBlock("pack", pack_fmu(arr.name, "3.0"), interface="me", rtol=1e-12, atol=1e-12,
                   start={**sp, "SOC": 0.4, "G_neighbour": G})
    a = _system(fmu, t_end, arr)
    b = _system(_wiring(arr, sp, battery_fmus["2.0"], G_neighbour=G, rtol=1e-12, atol=1e-12),
                t_end, arr)
    for name in ("SOC", "T", "V_t", "I_cell", "I_bleed", "V_group", "V_pack"):
        d = np.abs(a[f"pack.{name}"] - b[f"pack.{name}"]).max()
        assert d <= 1e-9, (name, d)
    assert a["pack.SOC"].shape == (int(t_end) + 1, arr.n_cells)
    assert np.ptp(a["pack.T"][-1]) > 0.05 and np.ptp(a["pack.SOC"][-1]) > 1e-3


def test_series_pack_of_cs_cell_fmus_is_bit_identical_to_the_pack_fmu(pack_fmu, battery_fmus):
    """1p12s without coupling: the trivial wiring (every Co-Simulation cell FMU carries
    the pack current) gives the pack FMU's doubles."""
    arr = PackArrangement(1, 12)
    sp = spread(arr, seed=9)
    fmu = FmuBlock("pack", pack_fmu(arr.name, "3.0"), start={**sp, "SOC": 0.4})
    a = _system(fmu, 1200.0, arr, bleed=False)
    b = _system(_wiring(arr, sp, battery_fmus["3.0"], interface="cs"), 1200.0, arr, bleed=False)
    for name in ("SOC", "T", "V_t", "I_cell", "V_group", "V_pack"):
        assert np.array_equal(a[f"pack.{name}"], b[f"pack.{name}"]), name
    with pytest.raises(ValueError, match="interface='cs' steps every cell"):
        _wiring(PackArrangement(2, 6), spread(PackArrangement(2, 6)), battery_fmus["3.0"],
                interface="cs")


class _NonlinearCell:
    """A stand-in cell for the split: V_t = E - R I - b asinh(I / I0) (a Butler-Volmer
    overpotential), so that V_t is not affine in I."""

    def __init__(self, E, R, b, I0):
        self.E, self.R, self.b, self.I0 = E, R, b, I0
        self.I = 0.0
        self.n_reads = 0
        self.n = 0  # no states: only the split is exercised

    def set_current(self, I, t):
        self.I = I

    def set_current_and_heat(self, I, f, t):
        self.I = I

    def v_t(self, t):
        self.n_reads += 1
        return self.E - self.R * self.I - self.b * np.arcsinh(self.I / self.I0)


def test_split_of_nonlinear_cells_converges_to_the_exact_solution():
    """The wiring's split on cells whose V_t(I) is not affine: the secant (Newton) steps
    reach equal cell voltages to 1e-12 V, the branch currents add up to the group
    current, and they agree with scipy's root finder."""
    from scipy.optimize import fsolve

    arr = PackArrangement(3, 1)
    cells = [_NonlinearCell(3.30, 0.025, 0.02, 0.5), _NonlinearCell(3.28, 0.030, 0.015, 0.8),
             _NonlinearCell(3.31, 0.020, 0.03, 0.3)]

    class _W:
        arrangement = arr
        name = "pack"
        I, R_bleed, G_neighbour = 2.5, 33.0, 0.0
        f = np.zeros(3)
        bleed = np.array([0.0, 1.0, 0.0])
        split_tol_V, split_max_iterations = 1e-12, 20

    model = _PackModel(_W(), cells)
    model.solve(0.0)
    gb = 1.0 / 33.0
    V = model.V_group[0]
    v = np.array([c.v_t(0.0) for c in cells])
    assert np.abs(v - V).max() <= 1e-12
    assert abs(model.I_cell.sum() - (2.5 + gb * V)) <= 1e-12

    def residual(z):
        Ik, Vz = z[:3], z[3]
        return [*(c.E - c.R * i - c.b * np.arcsinh(i / c.I0) - Vz for c, i in zip(cells, Ik)),
                Ik.sum() - 2.5 - gb * Vz]

    exact = fsolve(residual, [0.8, 0.8, 0.8, 3.2], xtol=1e-13)
    assert np.abs(model.I_cell - exact[:3]).max() < 1e-10 and abs(V - exact[3]) < 1e-12
    assert cells[0].n_reads > 3  # it needed secant steps beyond the affine solve


def test_cells_from_another_tool_through_their_port_map(tmp_path):
    """A 1p3s pack of ThermalEcm2RC cells (pythonfmu; current positive on charge, degC,
    percent) through its port map: the wiring's canonical signals equal each cell run
    through the same map in the master, and a charge raises every SOC."""
    from cosim.exchange.pfmu import build_fmu as build_python_fmu
    from cosim.exchange.portmap import PlantMap

    root = build.REPO_ROOT / "models" / "foreign" / "ecm2rc"
    fmu = build_python_fmu(root / "ThermalEcm2RC.py", tmp_path / "ThermalEcm2RC.fmu")
    pmap = PlantMap.load(root / "ThermalEcm2RC.toml")
    arr = PackArrangement(1, 3)
    soc0 = [0.3, 0.35, 0.4]
    w = PackWiring("pack", arr, fmu, port_map=pmap, soc0=soc0, interface="cs")
    assert w.units["T"] == "K" and w.inputs == ("I", "T_inf", "f")
    s = System(1.0)
    s.add(Signal("load", lambda t: -1.0 if t < 200 else 0.5, "I", unit="A"))
    s.add(Constant("coolant", T_inf=300.0, units={"T_inf": "K"}))
    s.add(w)
    s.connect("load.I", "pack.I")
    s.connect("coolant.T_inf", "pack.T_inf")
    s.at(50.0, "pack.f", [0.0, 2.0, 0.0])
    r = s.run(300.0)
    for k in range(3):
        s2 = System(1.0)
        s2.add(Signal("load", lambda t: -1.0 if t < 200 else 0.5, "I", unit="A"))
        s2.add(Constant("coolant", T_inf=300.0, units={"T_inf": "K"}))
        mp = pmap.instantiate(fmu, name="cell", soc0=soc0[k])
        s2.add(mp.block)
        mp.connect_input(s2, "load.I", "I")
        mp.connect_input(s2, "coolant.T_inf", "T_inf")
        if k == 1:
            mp.at(s2, 50.0, "f", 2.0)
        r2 = s2.run(300.0)
        for sig in ("V_t", "T", "SOC"):
            assert np.allclose(r[f"pack.{sig}"][:, k], mp.signal(r2, sig), rtol=0, atol=1e-12), (k, sig)
    assert np.all(r["pack.SOC"][200] > r["pack.SOC"][0] + 0.04)  # 200 s of 1 A charge: +5 % SOC
    assert np.allclose(r["pack.V_pack"], r["pack.V_t"].sum(axis=1))
    assert r["pack.T"][-1, 1] > r["pack.T"][-1, 0] + 0.2  # the fault heats cell 2


# ---- FMU state and errors ------------------------------------------------------------------
@pytest.mark.parametrize("version", VERSIONS)
def test_saved_state_continues_bit_identically(pack_fmu, version):
    """Get/set and serialize the FMU state of a 4p3s pack mid-run (every group's carried
    integrator step included): the continued runs equal the uninterrupted one."""
    arr = PackArrangement(4, 3)
    p = PackPlant(pack_fmu(arr.name, version), arr, {**spread(arr, seed=12), "SOC": 0.5})
    try:
        t = 0.0
        for _ in range(120):
            p.put(I=pack_current(t, 4))
            p.step(t, 7.0)
            t += 7.0
        state = p.fmu.getFMUState() if version == "3.0" else p.fmu.getFMUstate()
        ser = (p.fmu.serializeFMUState(state) if version == "3.0" else p.fmu.serializeFMUstate(state))

        def continued(t0):
            t, out = t0, []
            for _ in range(60):
                p.put(I=pack_current(t, 4))
                p.step(t, 7.0)
                t += 7.0
                out.append(np.concatenate([p.take(x) for x in ("SOC", "T", "V_t", "I_cell")]))
            return np.array(out)

        a = continued(t)
        (p.fmu.setFMUState if version == "3.0" else p.fmu.setFMUstate)(state)
        b = continued(t)
        restored = (p.fmu.deserializeFMUState(ser) if version == "3.0" else p.fmu.deSerializeFMUstate(ser))
        (p.fmu.setFMUState if version == "3.0" else p.fmu.setFMUstate)(restored)
        c = continued(t)
    finally:
        p.close()
    assert a.tobytes() == b.tobytes() == c.tobytes()


def test_errors_name_the_cell(pack_fmu):
    """An over-charged cell, a bleed switch out of range and a zero resistance in a
    parallel group are refused with a message naming the cell (and its group)."""
    arr = PackArrangement(4, 3)
    soc = np.full(arr.n_cells, 0.9)
    soc[6] = 0.99
    p = PackPlant(pack_fmu(arr.name, "3.0"), arr, {"SOC": soc})
    try:
        with pytest.raises(FMICallException):
            for k in range(100):
                p.put(I=-8.0)
                p.step(10.0 * k, 10.0)
        assert any("SOC[7]" in m and "cell 7 (group 2) is over-charged" in m for _, m in p.messages)
    finally:
        p.close()
    p = PackPlant(pack_fmu(arr.name, "3.0"), arr, {})
    try:
        bleed = np.zeros(arr.n_cells)
        bleed[2] = 1.5
        with pytest.raises(FMICallException):
            p.put(bleed=bleed)
            p.step(0.0, 1.0)
        assert any("bleed[3] = 1.5" in m and "[0, 1]" in m for _, m in p.messages)
    finally:
        p.close()
    r0 = np.ones(arr.n_cells)
    r0[4] = 0.0
    p = PackPlant(pack_fmu(arr.name, "3.0"), arr, instantiate_only=True)
    try:
        with pytest.raises(FMICallException):
            p.initialize({"R0_scale": r0})
        assert any("R[5] = 0 Ohm" in m and "parallel group" in m for _, m in p.messages)
    finally:
        p.close()
