"""Stiff Model Exchange FMUs: the RODAS3 Rosenbrock method (cosim/fmu/rosenbrock.py),
the automatic change to it (Hairer's DOPRI5 stiffness test) and the refusal of a
stiff FMU under solver="dopri5".

References are independent of the code under test: scipy's Radau at rtol 1e-10 on
Robertson's equations, closed-form solutions of a stiff test FMU compiled here, and
the stability function / convergence order of the method on scalar problems."""
from __future__ import annotations

import logging
import math
import time

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from cosim import archive
from cosim.exchange.conformance import experiment_of
from cosim.blocks import Signal
from cosim.fmu import FmuBlock
from cosim.fmu.rosenbrock import RosenbrockStep
from cosim.master import FmuError, System
from tests.corpus import c_fmu
from tests.corpus.shared import CORPUS, corpus, own

ROBERTS = ("fmi3", "Roberts.fmu")  # the own test FMU (models/testfmus/roberts)


# ---- the method on its own ------------------------------------------------------------------
def _scalar_step(z: complex) -> complex:
    """One RODAS3 step of h = 1 s on y' = z y from y = 1: the stability function R(z),
    with y = u + i v as the real linear system u' = a u - b v, v' = b u + a v."""
    a, b = z.real, z.imag

    def rhs(t, x, out):
        out[0] = a * x[0] - b * x[1]
        out[1] = b * x[0] + a * x[1]
    st = RosenbrockStep(rhs, 2, np.ones(2), 1e-6, 1e-9)
    x, f0 = np.array([1.0, 0.0]), np.zeros(2)
    rhs(0.0, x, f0)
    x_new, _ = st.step(0.0, x, 1.0, f0)
    return complex(x_new[0], x_new[1])


def test_rodas3_is_l_stable():
    """|R(z)| <= 1 on the closed left half-plane (A-stable) and R(z) -> 0 as z -> -inf
    (L-stable: stiff components are damped, not reflected)."""
    worst = max(abs(_scalar_step(complex(a, b)))
                for a in np.linspace(-200.0, 0.0, 41) for b in np.linspace(-200.0, 200.0, 41))
    assert worst <= 1.0 + 1e-12
    assert abs(_scalar_step(-1e12)) < 1e-10
    assert abs(_scalar_step(1e6j)) < 1e-5  # along the imaginary axis too


def test_rodas3_converges_with_order_three_on_a_nonautonomous_problem():
    """x1' = -x1^2 + cos(t) x2, x2' = -x2 + sin(3t): the time-derivative terms and the
    finite-difference Jacobian included, the global error falls by 2^3 per halving."""
    def rhs(t, x, out):
        out[0] = -x[0] ** 2 + math.cos(t) * x[1]
        out[1] = -x[1] + math.sin(3 * t)
    ref = solve_ivp(lambda t, x: [-x[0] ** 2 + math.cos(t) * x[1], -x[1] + math.sin(3 * t)],
                    (0.0, 1.0), [1.0, 0.5], method="DOP853", rtol=1e-13, atol=1e-14).y[:, -1]
    errs = []
    for n in (10, 20, 40):
        st = RosenbrockStep(rhs, 2, np.ones(2), 1e-10, 1e-12)
        x, h, f0 = np.array([1.0, 0.5]), 1.0 / n, np.zeros(2)
        for i in range(n):
            rhs(i * h, x, f0)
            st.new_point()
            x, _ = st.step(i * h, x, h, f0)
        errs.append(np.max(np.abs(x - ref)))
    ratios = [errs[i] / errs[i + 1] for i in range(2)]
    assert all(6.5 < r < 9.5 for r in ratios), ratios  # 2^3 = 8


# ---- Roberts.fmu (own test FMU, FMI 3) over its DefaultExperiment ---------------------------------
def _roberts_parameters():
    md = archive.read_model_description(own(*ROBERTS))
    return {v.name: float(v.start) for v in md.modelVariables if v.start is not None and
            v.name in ("y1", "y2", "y3", "k1", "k2", "k3", "y1_mark", "y3_mark")}


def _robertson_radau(t_eval):
    """Radau at rtol 1e-10 on Robertson's equations with the FMU's parameters, and the
    instants of its event indicators y1 - y1_mark, y3 - y3_mark."""
    p = _roberts_parameters()
    k1, k2, k3 = p["k1"], p["k2"], p["k3"]

    def f(t, y):
        return [-k1 * y[0] + k3 * y[1] * y[2], k1 * y[0] - k3 * y[1] * y[2] - k2 * y[1] ** 2, k2 * y[1] ** 2]

    def g1(t, y):
        return y[0] - p["y1_mark"]

    def g2(t, y):
        return y[2] - p["y3_mark"]
    return solve_ivp(f, (t_eval[0], t_eval[-1]), [p["y1"], p["y2"], p["y3"]], method="Radau", rtol=1e-10,
                     atol=1e-14, t_eval=t_eval, events=(g1, g2))


def _roberts_run(rtol, h=1e6, solver="auto"):
    path = own(*ROBERTS)
    md = archive.read_model_description(path)
    t0, t1, _ = experiment_of(md)
    assert (t0, t1) == (1e-5, 1e8)
    start = {v.name: float(v.start) for v in md.modelVariables if v.name in ("y1", "y2", "y3")}
    assert start == {"y1": 1.0, "y2": 0.0, "y3": 0.0}  # Robertson's initial values
    s = System(h, start_time=t0)
    blk = s.add(FmuBlock("rob", path, interface="me", rtol=rtol, solver=solver))
    c = time.process_time()
    r = s.run(t1)
    return r, blk, time.process_time() - c


@pytest.mark.parametrize("rtol", [1e-6, 1e-8])
def test_roberts_over_its_default_horizon_matches_radau(rtol, caplog):
    with caplog.at_level(logging.INFO, logger="cosim.fmu"):
        r, blk, cpu = _roberts_run(rtol)
    assert r.stop is None and r.time[-1] == pytest.approx(1e8)
    ref = _robertson_radau(np.asarray(r.time))
    # a modest CPU time: 0.04 s here at rtol 1e-6 (DOPRI5 alone: about 7e10 steps)
    assert cpu < 5.0 and blk.n_steps < 20_000
    # the switch: once, early, logged with the FMU and the time
    assert blk.stiff_at is not None and blk.stiff_at < 1.0
    assert sum("stiff at t" in m and "rob" in m for m in caplog.messages) == 1
    assert blk.n_jac > 0
    # the global error stays within a few tolerance units rtol |y| + atol of each
    # component, over 13 decades of time and 5 decades of decay of y1 (measured: 1.5 and
    # 1.0 units at rtol 1e-6 and 1e-8), and within 10 rtol relative wherever the relative
    # part of the tolerance is the larger (rtol |y| > atol: y1 and y3; y2, below 4e-5, is
    # within atol throughout)
    relative = []
    for i, name in enumerate(("y1", "y2", "y3")):
        y, yr = r[f"rob.{name}"], ref.y[i]
        err = np.abs(y - yr)
        assert np.max(err / (rtol * np.abs(yr) + blk.atol)) <= 10, name
        ok = rtol * np.abs(yr) > blk.atol
        if ok.any():
            assert np.max(err[ok] / np.abs(yr[ok])) <= 10 * rtol, name
            relative.append(name)
    assert relative == ["y1", "y3"]
    # mass: y1 + y2 + y3 = 1 is a linear invariant, which the Runge-Kutta and Rosenbrock
    # steps keep to rounding (the FMU integrates all three concentrations)
    total = r["rob.y1"] + r["rob.y2"] + r["rob.y3"]
    assert np.max(np.abs(total - 1.0)) <= 10 * rtol
    assert np.max(np.abs(ref.y.sum(axis=0) - 1.0)) <= 1e-9
    # the two state events (y1 falls through y1_mark, then y3 rises through y3_mark) where
    # Radau finds them: a time error of (state error) / (slope)
    te1, te2 = ref.t_events[0][0], ref.t_events[1][0]
    assert te1 < te2
    assert blk.n_state_events == 2
    assert blk.event_times[0] == pytest.approx(te1, rel=100 * rtol)
    assert blk.event_times[1] == pytest.approx(te2, rel=100 * rtol)


def test_roberts_with_rosenbrock_from_the_start_agrees_with_auto():
    ra, _, _ = _roberts_run(1e-6)
    rr, blk, _ = _roberts_run(1e-6, solver="rosenbrock")
    # one Jacobian per start point: each accepted step, and the restarts after events
    assert blk.stiff_at is None and blk.n_steps <= blk.n_jac <= blk.n_steps + blk.n_rejected + 110
    for n in ("rob.y1", "rob.y2"):
        assert np.max(np.abs(rr[n] - ra[n]) / np.maximum(np.abs(ra[n]), 1e-300)) < 2e-5


def test_dopri5_forced_on_roberts_is_refused_clearly_and_works_over_a_short_horizon(caplog):
    path = own(*ROBERTS)
    s = System(1e6, start_time=1e-5)
    s.add(FmuBlock("rob", path, interface="me", solver="dopri5"))
    c = time.process_time()
    with pytest.raises(FmuError, match=r"stiff at t = 0\.0\d+ s: with solver='dopri5' the step is "
                                       r"held to about .* s by stability .* use solver='auto'") as ei:
        s.run(1e8)
    assert time.process_time() - c < 2.0  # refused after tens of steps, not a hang
    assert ei.value.block == "rob" and len(ei.value.result) == 1  # the row at t0 is kept
    # over a short horizon it runs (warning once) and matches Radau
    s = System(0.1, start_time=1e-5)
    blk = s.add(FmuBlock("rob", path, interface="me", solver="dopri5", rtol=1e-8))
    with caplog.at_level(logging.WARNING, logger="cosim.fmu"):
        r = s.run(1e-5 + 1.0)
    assert sum("solver='dopri5' keeps the explicit method" in m for m in caplog.messages) == 1
    assert blk.n_jac == 0 and blk.stiff_at is not None
    ref = _robertson_radau(np.asarray(r.time))
    assert np.max(np.abs(r["rob.y1"] - ref.y[0])) < 1e-7


def test_an_unknown_solver_is_refused_naming_the_choices():
    with pytest.raises(ValueError, match=r"FmuBlock 'rob': solver must be one of 'auto', 'dopri5', "
                                         r"'rosenbrock', got 'radau'"):
        FmuBlock("rob", own(*ROBERTS), interface="me", solver="radau")


# ---- a stiff, non-autonomous test FMU with a state event (compiled here) ------------------------
STIFF_C = r"""/* FMI 2.0 ME test model "Stiff": Prothero-Robinson x1' = -k (x1 - cos t) - sin t
 * (exact x1 = cos t + (x10 - 1) exp(-k t)) driving x2' = -x2 + x1; event indicator
 * x2 - thr, each crossing counts. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

enum { VR_K = 0, VR_X10, VR_THR, VR_X1, VR_X2, VR_COUNT, VR_DX1, VR_DX2, NVR };
typedef struct { double v[NVR]; double time; int above; } Inst;

static void eval(Inst *s) {
    double t = s->time;
    s->v[VR_DX1] = -s->v[VR_K] * (s->v[VR_X1] - cos(t)) - sin(t);
    s->v[VR_DX2] = -s->v[VR_X2] + s->v[VR_X1];
}
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) { return fmi2OK; }
fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean vis, fmi2Boolean log) {
    Inst *s = calloc(1, sizeof(Inst));
    s->v[VR_K] = 1e6; s->v[VR_X10] = 1.0; s->v[VR_THR] = 0.5;
    return s;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd, fmi2Real t1) {
    ((Inst *)c)->time = t0; return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Inst *s = c;
    s->v[VR_X1] = s->v[VR_X10]; s->v[VR_X2] = 0; s->v[VR_COUNT] = 0;
    s->above = s->v[VR_X2] > s->v[VR_THR];
    eval(s); return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Inst *s = c; eval(s);
    for (size_t i = 0; i < n; i++) { if (vr[i] >= NVR) return fmi2Error; value[i] = s->v[vr[i]]; }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Inst *s = c;
    for (size_t i = 0; i < n; i++) { if (vr[i] > VR_THR) return fmi2Error; s->v[vr[i]] = value[i]; }
    return fmi2OK;
}
#include "fmi2_unsupported.inc"
fmi2Status fmi2EnterEventMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *e) {
    Inst *s = c;
    int above = s->v[VR_X2] > s->v[VR_THR];
    memset(e, 0, sizeof(*e));
    if (above != s->above) s->v[VR_COUNT] += 1;
    s->above = above;
    return fmi2OK;
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean nosp, fmi2Boolean *enter, fmi2Boolean *term) {
    *enter = fmi2False; *term = fmi2False; return fmi2OK;
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) { ((Inst *)c)->time = t; return fmi2OK; }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    Inst *s = c; s->v[VR_X1] = x[0]; s->v[VR_X2] = x[1]; return fmi2OK;
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    Inst *s = c; eval(s); dx[0] = s->v[VR_DX1]; dx[1] = s->v[VR_DX2]; return fmi2OK;
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) {
    Inst *s = c; z[0] = s->v[VR_X2] - s->v[VR_THR]; return fmi2OK;
}
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    Inst *s = c; x[0] = s->v[VR_X1]; x[1] = s->v[VR_X2]; return fmi2OK;
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) { x[0] = x[1] = 1.0; return fmi2OK; }
"""

STIFF_MD = r"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Stiff" guid="{stiff-test-0001}" numberOfEventIndicators="1">
  <ModelExchange modelIdentifier="Stiff"/>
  <ModelVariables>
    <ScalarVariable name="k" valueReference="0" causality="parameter" variability="fixed"><Real start="1e6"/></ScalarVariable>
    <ScalarVariable name="x10" valueReference="1" causality="parameter" variability="fixed"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="thr" valueReference="2" causality="parameter" variability="fixed"><Real start="0.5"/></ScalarVariable>
    <ScalarVariable name="x1" valueReference="3" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="x2" valueReference="4" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="count" valueReference="5" causality="output" variability="discrete" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="der(x1)" valueReference="6" causality="local" variability="continuous" initial="calculated"><Real derivative="4"/></ScalarVariable>
    <ScalarVariable name="der(x2)" valueReference="7" causality="local" variability="continuous" initial="calculated"><Real derivative="5"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="4" dependencies=""/>
      <Unknown index="5" dependencies=""/>
      <Unknown index="6" dependencies=""/>
    </Outputs>
    <Derivatives>
      <Unknown index="7" dependencies="4"/>
      <Unknown index="8" dependencies="4 5"/>
    </Derivatives>
    <InitialUnknowns>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="6"/>
      <Unknown index="7"/>
      <Unknown index="8"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


@pytest.fixture(scope="module")
def stiff_fmu(tmp_path_factory):
    return str(c_fmu(tmp_path_factory.mktemp("stiff"), "Stiff", STIFF_C, STIFF_MD))


def _stiff_exact(t, k, x10):
    """x1 = cos t + c e^{-kt}; x2' + x2 = x1, x2(0) = 0 (c = x10 - 1)."""
    c = x10 - 1.0
    x1 = np.cos(t) + c * np.exp(-k * t)
    x2 = (np.cos(t) + np.sin(t)) / 2 - np.exp(-t) / 2 + c * (np.exp(-k * t) - np.exp(-t)) / (1 - k)
    return x1, x2


@pytest.mark.parametrize("x10", [1.0, 3.0])  # on the slow manifold / with a 1 us transient
def test_stiff_fmu_switches_to_rosenbrock_and_matches_the_closed_form(stiff_fmu, x10, caplog):
    k, rtol = 1e6, 1e-6
    s = System(0.1)
    blk = s.add(FmuBlock("stiff", stiff_fmu, interface="me", start={"x10": x10}, rtol=rtol))
    with caplog.at_level(logging.INFO, logger="cosim.fmu"):
        r = s.run(10.0)
    assert blk.stiff_at is not None and blk.stiff_at < 1e-3
    assert any("stiff: the FMU is stiff at t" in m for m in caplog.messages)
    x1, x2 = _stiff_exact(np.asarray(r.time), k, x10)
    # DOPRI5 at h <= 3.3/k would need 3e7 steps; this takes a few hundred
    assert blk.n_steps < 2000
    assert np.max(np.abs(r["stiff.x1"] - x1)) < 10 * rtol
    assert np.max(np.abs(r["stiff.x2"] - x2)) < 10 * rtol
    # the state events x2 = 0.5 where the closed form crosses
    f = lambda t: _stiff_exact(t, k, x10)[1] - 0.5  # noqa: E731
    grid = np.linspace(1e-3, 10.0, 2001)
    sign = np.sign(f(grid))
    roots = [brentq(f, grid[i], grid[i + 1], xtol=1e-14) for i in np.nonzero(np.diff(sign))[0]]
    assert len(roots) == 4 and blk.n_state_events == 4  # two periods of the slow response
    assert blk.event_times == pytest.approx(roots, abs=1e-5)
    assert r["stiff.count"][-1] == 4.0


def test_stiff_fmu_under_dopri5_is_refused_with_the_partial_result(stiff_fmu):
    s = System(10.0)  # one communication step: 3e6 stability-held steps would be needed
    s.add(FmuBlock("stiff", stiff_fmu, interface="me", solver="dopri5"))
    c = time.process_time()
    with pytest.raises(FmuError, match=r"stiff at t = .* with solver='dopri5'.* more than the limit "
                                       r"of 1e6 per communication step") as ei:
        s.run(20.0)
    assert time.process_time() - c < 2.0
    assert ei.value.time < 1e-3 and ei.value.result.time[-1] == 0.0


def test_rosenbrock_on_a_non_stiff_fmu_matches_the_closed_form():
    """Dahlquist x' = -k x (own test FMU): x = exp(-k t), the method alone at rtol 1e-8."""
    path = own("fmi2", "Dahlquist.fmu")
    s = System(0.1)
    blk = s.add(FmuBlock("d", path, interface="me", solver="rosenbrock", rtol=1e-8, atol=1e-12))
    r = s.run(10.0)
    k = float(next(v.start for v in archive.read_model_description(path).modelVariables
                   if v.name == "k"))
    assert np.max(np.abs(r["d.x"] - np.exp(-k * r.time))) < 10 * 1e-8
    assert blk.n_jac >= blk.n_steps > 0  # a Jacobian per accepted step (plus rejections)


@pytest.mark.parametrize("fmi", ["fmi2", "fmi3"])
def test_rosenbrock_locates_the_bounces_of_the_bouncing_ball(fmi):
    """State events located on RODAS3 steps of the shortened size (third order: exact
    for the ball's parabola), so the bounces are at the analytic times."""
    from tests.test_conformance_corpus import bouncing_ball_times
    path = own(fmi, "BouncingBall.fmu")
    md = archive.read_model_description(path)
    t0, t1, h = experiment_of(md)
    s = System(h, start_time=t0)
    blk = s.add(FmuBlock("b", path, interface="me", solver="rosenbrock", rtol=1e-8))
    s.run(t1)
    expected = bouncing_ball_times(md, t1)
    assert len(blk.event_times) == len(expected)
    assert np.max(np.abs(np.array(blk.event_times) - expected)) < 1e-8


# ---- non-stiff runs: the detection never fires, results are the Dormand-Prince ones --------------
def _me_fmus():
    """The own test FMUs with Model Exchange but Roberts ("own:fmi2/BouncingBall.fmu", read
    from their model descriptions in models/testfmus) and the shared corpus's ("corpus:...")."""
    from xml.etree import ElementTree as ET

    from cosim.exchange.testfmus import model_folders

    out = []
    for folder in model_folders():
        for xml in sorted(folder.glob("fmi[23].xml")):
            root = ET.parse(xml).getroot()
            if root.find("ModelExchange") is not None and root.get("modelName") != "Roberts":
                out.append(f"own:{xml.stem}/{root.get('modelName')}.fmu")
    if CORPUS.is_dir():
        for p in sorted(CORPUS.rglob("*.fmu")):
            if archive.read_model_description(p).modelExchange is not None:
                out.append(f"corpus:{p.relative_to(CORPUS)}")
    return out


@pytest.mark.parametrize("rel", _me_fmus())
def test_the_stiffness_test_never_fires_on_the_non_stiff_corpus(rel):
    where, name = rel.split(":", 1)
    path = own(name) if where == "own" else corpus(name)
    md = archive.read_model_description(path)
    t0, t1, h = experiment_of(md)
    for rtol in (1e-6, 1e-8):  # the block's default and the conformance setting
        s = System(h, start_time=t0)
        blk = s.add(FmuBlock("fmu", path, interface="me", rtol=rtol))
        n = int(math.floor((t1 - t0) / h + 1e-9))
        s.run(t0 + n * h)
        assert blk.stiff_at is None and blk.n_jac == 0, (rel, rtol, blk.stiff_at)


def test_the_stiffness_test_never_fires_on_the_plant(battery_fmu, battery_fmu3):
    """The project's plant as ME (FMI 2 and 3) under a varying charge current."""
    for path in (battery_fmu, battery_fmu3):
        s = System(1.0)
        blk = s.add(FmuBlock("plant", path, interface="me", start={"SOC": 0.3}))
        s.add(Signal("load", lambda t: -2.0 * (1.0 + 0.5 * math.sin(2 * math.pi * t / 300.0)), unit="A"))
        s.connect("load.y", "plant.I")
        s.run(1200.0)
        assert blk.stiff_at is None and blk.n_jac == 0 and blk.n_steps > 0


# ---- a sparse stiff FMU: the Jacobian by groups of independent columns ----------------------
N_CHAIN = 30
CHAIN_C = r"""/* FMI 2.0 ME test model "Chain": heat conduction along N nodes,
 * x_i' = a (x_{i-1} - 2 x_i + x_{i+1}), x_0 = x_{N+1} = T_b (a linear, stiff system
 * with a tridiagonal Jacobian). vr 0: a, 1: T_b, 2..N+1: x_i, N+2..2N+1: der(x_i). */
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

#define N NCHAIN
#ifndef JVP_FACTOR
#define JVP_FACTOR 1.0
#endif
enum { VR_A = 0, VR_TB = 1, VR_X = 2, VR_DX = 2 + N, NVR = 2 + 2 * N };
typedef struct { double v[NVR]; } Inst;

static void eval(Inst *s) {
    const double a = s->v[VR_A], tb = s->v[VR_TB], *x = s->v + VR_X;
    for (int i = 0; i < N; i++) {
        double l = i > 0 ? x[i - 1] : tb, r = i < N - 1 ? x[i + 1] : tb;
        s->v[VR_DX + i] = a * (l - 2.0 * x[i] + r);
    }
}
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) { return fmi2OK; }
fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean vis, fmi2Boolean log) {
    Inst *s = calloc(1, sizeof(Inst));
    s->v[VR_A] = 1e4; s->v[VR_TB] = 0.0;
    for (int i = 0; i < N; i++) s->v[VR_X + i] = (i % 2) ? 1.0 : 0.5;
    return s;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd, fmi2Real t1) { return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { eval(c); return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Inst *s = c; eval(s);
    for (size_t i = 0; i < n; i++) { if (vr[i] >= NVR) return fmi2Error; value[i] = s->v[vr[i]]; }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Inst *s = c;
    for (size_t i = 0; i < n; i++) { if (vr[i] >= VR_DX) return fmi2Error; s->v[vr[i]] = value[i]; }
    return fmi2OK;
}
#define FMI2_PROVIDES_DIRECTIONAL_DERIVATIVE
#include "fmi2_unsupported.inc"
/* d der / d x times the seed over the states; JVP_FACTOR 1 is right, another value is
 * the wrong derivative an exporting tool may ship */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    Inst *s = c;
    double d[N] = {0}, a = s->v[VR_A] * JVP_FACTOR;
    for (size_t k = 0; k < nz; k++) {
        if (z[k] < VR_X || z[k] >= VR_X + N) return fmi2Error;
        d[z[k] - VR_X] = dv[k];
    }
    for (size_t k = 0; k < nu; k++) {
        if (u[k] < VR_DX || u[k] >= VR_DX + N) return fmi2Error;
        int i = (int)(u[k] - VR_DX);
        double l = i > 0 ? d[i - 1] : 0.0, r = i < N - 1 ? d[i + 1] : 0.0;
        dz[k] = a * (l - 2.0 * d[i] + r);
    }
    return fmi2OK;
}
fmi2Status fmi2EnterEventMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *e) { memset(e, 0, sizeof(*e)); return fmi2OK; }
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean nosp, fmi2Boolean *enter, fmi2Boolean *term) {
    *enter = fmi2False; *term = fmi2False; return fmi2OK;
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) { return fmi2OK; }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    memcpy(((Inst *)c)->v + VR_X, x, nx * sizeof(double)); return fmi2OK;
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    Inst *s = c; eval(s); memcpy(dx, s->v + VR_DX, nx * sizeof(double)); return fmi2OK;
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) { return fmi2OK; }
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    memcpy(x, ((Inst *)c)->v + 2, nx * sizeof(double)); return fmi2OK;
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    for (size_t i = 0; i < nx; i++) x[i] = 1.0;
    return fmi2OK;
}
""".replace("NCHAIN", str(N_CHAIN))


def _chain_md(declare_dependencies: bool, directional: bool = False) -> str:
    """Model description of Chain; without ``dependencies`` attributes the Jacobian
    must be taken as dense (FMI 2.0 Sec. 2.2.8: no attribute = depends on everything);
    ``directional``: it declares providesDirectionalDerivative."""
    n = N_CHAIN
    var = ['<ScalarVariable name="a" valueReference="0" causality="parameter" variability="fixed"><Real start="1e4"/></ScalarVariable>',
           '<ScalarVariable name="T_b" valueReference="1" causality="parameter" variability="fixed"><Real start="0"/></ScalarVariable>']
    var += [f'<ScalarVariable name="x{i}" valueReference="{2 + i}" causality="output" variability="continuous" '
            f'initial="exact"><Real start="{1.0 if i % 2 else 0.5}"/></ScalarVariable>' for i in range(n)]
    var += [f'<ScalarVariable name="der(x{i})" valueReference="{2 + n + i}" causality="local" '
            f'variability="continuous" initial="calculated"><Real derivative="{3 + i}"/></ScalarVariable>'
            for i in range(n)]
    outs = "".join(f'<Unknown index="{3 + i}" dependencies=""/>' for i in range(n))

    def deps(i):  # 1-based indices of the states x_{i-1}, x_i, x_{i+1}
        return " ".join(str(3 + j) for j in (i - 1, i, i + 1) if 0 <= j < n)
    ders = "".join(f'<Unknown index="{3 + n + i}"' + (f' dependencies="{deps(i)}"' if declare_dependencies else "")
                   + "/>" for i in range(n))
    inits = "".join(f'<Unknown index="{3 + n + i}"/>' for i in range(n))
    provides = ' providesDirectionalDerivative="true"' if directional else ""
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="2.0" modelName="Chain" '
            f'guid="{{chain-test-0001}}" numberOfEventIndicators="0">\n<ModelExchange modelIdentifier="Chain"'
            f'{provides}/>\n'
            f'<ModelVariables>{"".join(var)}</ModelVariables>\n<ModelStructure><Outputs>{outs}</Outputs>'
            f'<Derivatives>{ders}</Derivatives><InitialUnknowns>{inits}</InitialUnknowns></ModelStructure>\n'
            '</fmiModelDescription>\n')


@pytest.fixture(scope="module")
def chain_fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("chain")
    return {kind: str(c_fmu(d / kind, "Chain", CHAIN_C, _chain_md(kind == "sparse")))
            for kind in ("sparse", "dense")}


def test_a_sparse_stiff_fmu_takes_its_jacobian_in_three_calls(chain_fmus):
    """The tridiagonal pattern of the ModelStructure groups the 30 columns into 3 (one
    finite-difference call each), with the same solution as the dense Jacobian; both
    match the exact solution x(t) = expm(A t) x0 to the tolerance."""
    from scipy.linalg import expm

    from cosim.fmu.rosenbrock import column_groups
    from cosim.fmu.variables import derivative_sparsity

    n, a, rtol = N_CHAIN, 1e4, 1e-6
    md = archive.read_model_description(chain_fmus["sparse"])
    pattern = derivative_sparsity(md, n)
    assert pattern is not None and pattern.sum() == 3 * n - 2
    assert len(column_groups(pattern)) == 3
    assert derivative_sparsity(archive.read_model_description(chain_fmus["dense"]), n) is None

    A = a * (np.diag(np.full(n, -2.0)) + np.diag(np.ones(n - 1), 1) + np.diag(np.ones(n - 1), -1))
    x0 = np.where(np.arange(n) % 2, 1.0, 0.5)
    t = np.linspace(0.0, 2e-3, 11)
    exact = np.array([expm(A * tk) @ x0 for tk in t])
    runs = {}
    for kind, path in chain_fmus.items():
        s = System(2e-4)
        blk = s.add(FmuBlock("chain", path, interface="me", solver="rosenbrock", rtol=rtol, atol=1e-9))
        r = s.run(2e-3)
        got = np.column_stack([r[f"chain.x{i}"] for i in range(n)])
        assert np.max(np.abs(got - exact)) < 10 * rtol, kind
        runs[kind] = (got, blk.n_rhs, blk.n_jac, blk.n_steps)
    (xs, rhs_s, jac_s, steps_s), (xd, rhs_d, jac_d, steps_d) = runs["sparse"], runs["dense"]
    assert np.max(np.abs(xs - xd)) < rtol
    # derivative calls: 3 per step for the stages and the accepted point, and per
    # Jacobian 3 groups + 1 (df/dt) instead of 30 columns + 1 (a few at the start)
    assert jac_s == steps_s and jac_d == steps_d  # a new Jacobian each step (RODAS3)
    assert 4.0 <= (rhs_s - 3 * steps_s) / jac_s < 4.1
    assert 31.0 <= (rhs_d - 3 * steps_d) / jac_d < 31.1


def test_an_isolated_stiff_fmu_gives_the_same_run_and_statistics():
    """In a worker process (isolate=True) the run and the integrator's statistics
    (steps, rejections, Jacobians, the stiffness switch) are those of the in-process run."""
    path = own(*ROBERTS)
    out = {}
    for isolate in (False, True):
        s = System(1e6, start_time=1e-5)
        blk = s.add(FmuBlock("rob", path, interface="me", isolate=isolate))
        r = s.run(1e8)
        out[isolate] = (np.column_stack([r["rob.y1"], r["rob.y2"], r["rob.y3"]]),
                        (blk.n_steps, blk.n_rejected, blk.n_jac, blk.n_rhs, blk.stiff_at))
    assert out[True][0].tobytes() == out[False][0].tobytes()
    assert out[True][1] == out[False][1] and out[False][1][2] > 0


# ---- the FMU's directional derivatives as the Jacobian, checked ----------------------------------
@pytest.fixture(scope="module")
def chain_jvp_fmus(tmp_path_factory):
    """Chain with providesDirectionalDerivative: a right one and one whose derivative is
    twice the truth (the check must catch it)."""
    d = tmp_path_factory.mktemp("chain_jvp")
    md = _chain_md(True, directional=True)
    return {"right": str(c_fmu(d / "right", "Chain", CHAIN_C, md)),
            "wrong": str(c_fmu(d / "wrong", "Chain", "#define JVP_FACTOR 2.0\n" + CHAIN_C, md))}


def _chain_run(path):
    s = System(2e-4)
    blk = s.add(FmuBlock("chain", path, interface="me", solver="rosenbrock", rtol=1e-6, atol=1e-9))
    r = s.run(2e-3)
    return np.column_stack([r[f"chain.x{i}"] for i in range(N_CHAIN)]), blk


def test_directional_derivatives_give_the_jacobian_without_differences(chain_jvp_fmus, chain_fmus):
    """A right directional derivative passes the check and replaces the differences:
    per step 3 derivative calls (stages, accepted point) + 1 for df/dt; the solution
    equals the difference-Jacobian run to the tolerance."""
    x, blk = _chain_run(chain_jvp_fmus["right"])
    assert blk.jacobian == "directional derivatives"
    x_fd, blk_fd = _chain_run(chain_fmus["sparse"])
    assert blk_fd.jacobian == "finite differences"
    assert np.max(np.abs(x - x_fd)) < 1e-6
    # (and the checks: 2 difference Jacobians at the 1st, 2nd, 4th, ... of them)
    assert 4.0 <= blk.n_rhs / blk.n_steps < 4.5 < 7.0 <= blk_fd.n_rhs / blk_fd.n_steps


def test_a_wrong_directional_derivative_is_caught_and_replaced(chain_jvp_fmus, caplog):
    """An FMU whose directional derivative is wrong (here twice the truth) is checked
    against finite differences at its first Jacobian: one WARNING naming the FMU, the
    time and a column, then differences; the solution is still right."""
    from scipy.linalg import expm

    with caplog.at_level(logging.WARNING, logger="cosim.fmu"):
        x, blk = _chain_run(chain_jvp_fmus["wrong"])
    warned = [m for m in caplog.messages if "directional derivatives disagree" in m]
    assert len(warned) == 1 and warned[0].startswith("chain:") and "t = 0 s" in warned[0]
    assert blk.jacobian == "finite differences"
    n, a = N_CHAIN, 1e4
    A = a * (np.diag(np.full(n, -2.0)) + np.diag(np.ones(n - 1), 1) + np.diag(np.ones(n - 1), -1))
    x0 = np.where(np.arange(n) % 2, 1.0, 0.5)
    assert np.max(np.abs(x[-1] - expm(A * 2e-3) @ x0)) < 1e-5


@pytest.mark.parametrize("fmi", ["fmi2", "fmi3"])
def test_the_vanderpol_directional_derivatives_are_used(fmi):
    """VanDerPol (own test FMUs, FMI 2 and 3) declares directional derivatives: they pass
    the check and give the same solution as differences, with fewer derivative calls."""
    path = own(fmi, "VanDerPol.fmu")
    runs = {}
    for use in (True, False):
        s = System(0.1)
        blk = s.add(FmuBlock("vdp", path, interface="me", solver="rosenbrock"))
        if not use:  # the same FMU without the capability
            blk.model_description.modelExchange.providesDirectionalDerivative = False
        r = s.run(20.0)
        runs[use] = (r["vdp.x0"].copy(), blk.jacobian, blk.n_rhs)
    (x, src, rhs), (x_fd, src_fd, rhs_fd) = runs[True], runs[False]
    assert (src, src_fd) == ("directional derivatives", "finite differences")
    assert np.max(np.abs(x - x_fd)) < 1e-6 and rhs < rhs_fd


def test_roberts_directional_derivatives_pass_the_check(caplog):
    """The own Roberts declares directional derivatives of all three states (its Jacobian
    in closed form): the check against finite differences passes without a warning, the
    run uses them, with fewer derivative calls than differences, and the solution is that
    of the tests above, against Radau."""
    with caplog.at_level(logging.WARNING, logger="cosim.fmu"):
        r, blk, _ = _roberts_run(1e-6)
    assert not any("directional derivatives disagree" in m for m in caplog.messages)
    assert blk.jacobian == "directional derivatives" and blk.n_jac > 0
    ref = _robertson_radau(np.asarray(r.time))
    assert np.max(np.abs(r["rob.y1"] - ref.y[0]) / ref.y[0]) < 1e-5
    s = System(1e6, start_time=1e-5)
    fd = s.add(FmuBlock("rob", own(*ROBERTS), interface="me"))
    fd.model_description.modelExchange.providesDirectionalDerivative = False  # the same FMU without them
    s.run(1e8)
    assert fd.jacobian == "finite differences" and blk.n_rhs < fd.n_rhs
