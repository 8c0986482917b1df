"""Start-up of FMU-to-FMU loops (cosim.master docstring, "Initialization").

* The plant FMU and the controller FMU closed in a loop start in either order of
  addition, and give the same result to the last bit.
* No FMU input is set from an output that has not been computed: the plant is
  initialized with its own coolant start value, not with the controller's output slot.
* A loop at t0 of two tiny C FMUs ``y = a*u + b`` (outputs depending on the inputs in
  initialization mode, per their InitialUnknowns) settles at its analytic fixed point
  when it contracts, and fails with an error naming the loop when it does not.
"""
from __future__ import annotations

import numpy as np
import pytest

from cosim.errors import InitializationLoopError
from cosim.fmu import FmuBlock
from cosim.master import System
from cosim.recorder import Observer
from tests.corpus import c_fmu

T_AMBIENT_K = 298.15  # the plant FMU's start value of T_inf (its model description)


# ---- plant FMU <-> controller FMU -------------------------------------------------------------
@pytest.fixture(scope="module")
def controller_fmu(tmp_path_factory):
    from cosim.exchange.controller_fmu import export_controller

    return export_controller(tmp_path_factory.mktemp("ctrl_fmu") / "ChargeController.fmu", 2)


class _InitInputs(Observer):
    """Reads what the plant FMU was initialized with (observers start after the blocks)."""

    def __init__(self, plant):
        self.plant = plant
        self.seen = {}

    def start(self, names, t0):
        self.seen = {n: self.plant.get(n) for n in ("I", "T_inf")}

    def step(self, t, values):
        pass


def _plant_and_controller(battery_fmu, controller_fmu, order, method, ctrl_direct, t_end):
    s = System(1.0, method=method)
    plant = FmuBlock("plant", battery_fmu)
    ctrl = FmuBlock("ctrl", controller_fmu, direct_feedthrough=ctrl_direct)
    for name in order:
        s.add({"plant": plant, "ctrl": ctrl}[name])
    for a, b in [("plant.V_t", "ctrl.V_t"), ("plant.T", "ctrl.T"), ("ctrl.I_cmd", "plant.I"),
                 ("ctrl.T_inf_cmd", "plant.T_inf")]:
        s.connect(a, b)
    seen = _InitInputs(plant)
    s.observe(seen)
    return s.run(t_end), seen.seen


@pytest.mark.parametrize("method, ctrl_direct",
                         [("gauss-seidel", False), ("jacobi", False), ("gauss-seidel", True)],
                         ids=["gauss-seidel-sampled", "jacobi-sampled", "gauss-seidel-direct"])
def test_plant_and_controller_fmus_start_in_either_order(battery_fmu, controller_fmu, method,
                                                         ctrl_direct):
    """Before, the plant added first was initialized with the controller's empty output
    slot (T_inf = 0 K: the plant refused it). Now the loop is settled in initialization
    mode and every recorded signal is the same in both orders, to the last bit: the
    issue's system as written (both FMUs sampled, Gauss-Seidel, the default) steps the
    controller FMU (no continuous states) before the plant in either order (step 6)."""
    runs = {order: _plant_and_controller(battery_fmu, controller_fmu, order, method, ctrl_direct,
                                         900.0)
            for order in (("plant", "ctrl"), ("ctrl", "plant"))}
    (a, seen_a), (b, seen_b) = runs.values()
    assert sorted(a.names) == sorted(b.names) and len(a) == len(b) == 901
    for n in a.names:
        assert np.array_equal(a[n], b[n]), n
    # the plant was initialized with its own start values, not with outputs the controller
    # had not computed yet (its initialization-mode outputs are its start values: I_cmd 0)
    assert seen_a == seen_b == {"I": 0.0, "T_inf": T_AMBIENT_K}
    # the controller saw the plant's computed outputs at t0, and then charged it
    assert a["ctrl.V_t"][0] == a["plant.V_t"][0] and a["ctrl.T"][0] == a["plant.T"][0]
    assert a["plant.I"][0] < 0.0 and a["plant.SOC"][-1] > a["plant.SOC"][0] + 0.2


def test_gauss_seidel_steps_the_controller_fmu_first_in_either_order(battery_fmu, controller_fmu):
    """The issue's system as written (both FMUs sampled, Gauss-Seidel): step 6 steps the
    controller FMU (no continuous states) before the plant, with a look-ahead on its
    commands, so the plant integrates with the command computed from the measurement at
    t, whatever the order of addition; the row at t0 is the same in both orders."""
    rows = []
    for order in (("plant", "ctrl"), ("ctrl", "plant")):
        s = System(1.0)
        for name in order:
            s.add(FmuBlock(name, {"plant": battery_fmu, "ctrl": controller_fmu}[name]))
        for x, y in [("plant.V_t", "ctrl.V_t"), ("plant.T", "ctrl.T"), ("ctrl.I_cmd", "plant.I"),
                     ("ctrl.T_inf_cmd", "plant.T_inf")]:
            s.connect(x, y)
        text = s.schedule()
        assert "state blocks (in order): ctrl[p=1], plant[p=1]" in text, text
        assert "Gauss-Seidel look-ahead: ctrl.I_cmd -> plant.I" in text, text
        r = s.run(3.0)
        rows.append({n: r[n][0] for n in r.names})
    assert rows[0] == rows[1]


# ---- two tiny C FMUs y = a*u + b in a loop at t0 ----------------------------------------------
AFFINE_C = r"""/* Tiny FMI 2.0 CS test model "Affine": y = a*u + b at every instant, also in
 * initialization mode (its InitialUnknowns declare y depending on u). */
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

enum { VR_A = 0, VR_B, VR_U, VR_Y, NVR };
typedef struct { double v[NVR]; double time; } Inst;

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) { return fmi2OK; }
fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean vis, fmi2Boolean log) {
    Inst *s = calloc(1, sizeof(Inst));
    s->v[VR_A] = 0.5; s->v[VR_B] = 1.0; s->v[VR_U] = 0.0;
    return s;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd, fmi2Real t1) {
    ((Inst *)c)->time = t0; return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Inst *s = c;
    s->v[VR_Y] = s->v[VR_A] * s->v[VR_U] + s->v[VR_B];
    for (size_t i = 0; i < n; i++) { if (vr[i] >= NVR) return fmi2Error; value[i] = s->v[vr[i]]; }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Inst *s = c;
    for (size_t i = 0; i < n; i++) { if (vr[i] >= NVR || vr[i] == VR_Y) return fmi2Error; s->v[vr[i]] = value[i]; }
    return fmi2OK;
}
#include "fmi2_unsupported.inc"
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], const fmi2Real v[]) { return fmi2Error; }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], fmi2Real v[]) { return fmi2Error; }
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean np) { ((Inst *)c)->time = t + h; return fmi2OK; }
fmi2Status fmi2CancelStep(fmi2Component c) { return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) { return fmi2Error; }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) { return fmi2Error; }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) { return fmi2Error; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) { return fmi2Error; }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) { return fmi2Error; }
"""

AFFINE_MD = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Affine" guid="{affine-test-0001}" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="Affine" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <ScalarVariable name="a" valueReference="0" causality="parameter" variability="fixed"><Real start="0.5"/></ScalarVariable>
    <ScalarVariable name="b" valueReference="1" causality="parameter" variability="fixed"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="u" valueReference="2" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="3" causality="output" variability="continuous"><Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="4" dependencies="3"/></Outputs>
    <InitialUnknowns><Unknown index="4" dependencies="3"/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


@pytest.fixture(scope="module")
def affine_fmu(tmp_path_factory):
    return str(c_fmu(tmp_path_factory.mktemp("affine"), "Affine", AFFINE_C, AFFINE_MD))


def _affine_loop(path, order, p, q, t_end=2.0):
    """p.y -> q.u, q.y -> p.u with p = (a, b), q = (a, b)."""
    blocks = {"p": FmuBlock("p", path, start={"a": p[0], "b": p[1]}),
              "q": FmuBlock("q", path, start={"a": q[0], "b": q[1]})}
    s = System(1.0, method="jacobi")
    for n in order:
        s.add(blocks[n])
    s.connect("p.y", "q.u")
    s.connect("q.y", "p.u")
    return s, blocks


def test_a_contracting_loop_at_t0_settles_at_its_fixed_point(affine_fmu):
    """y_p = a_p*y_q + b_p, y_q = a_q*y_p + b_q: y_p = (a_p*b_q + b_p)/(1 - a_p*a_q)."""
    p, q = (0.8, 1.0), (-0.9, 2.0)
    res = {}
    for order in (("p", "q"), ("q", "p")):
        s, _ = _affine_loop(affine_fmu, order, p, q)
        res[order] = s.run(2.0)
    a, b = res.values()
    yp = (p[0] * q[1] + p[1]) / (1.0 - p[0] * q[0])
    yq = q[0] * yp + q[1]
    assert a["p.y"][0] == pytest.approx(yp, rel=1e-10)
    assert a["q.y"][0] == pytest.approx(yq, rel=1e-10)
    # consistent at t0: each input equals the output feeding it (to the settling tolerance)
    assert a["q.u"][0] == pytest.approx(a["p.y"][0], rel=1e-10)
    for n in a.names:
        assert np.array_equal(a[n], b[n]), n


@pytest.mark.parametrize("order", [("p", "q"), ("q", "p")])
def test_a_loop_at_t0_that_cannot_settle_is_named(affine_fmu, order):
    """Loop gain a_p*a_q = -1.5: the fixed point exists but the exchange diverges. The
    error names both blocks and both connections; nothing was recorded, and the FMUs are
    freed."""
    s, blocks = _affine_loop(affine_fmu, order, (1.5, 1.0), (-1.0, 0.0))
    with pytest.raises(InitializationLoopError) as ei:
        s.run(2.0)
    e = ei.value
    assert set(e.blocks) == {"p", "q"}
    assert set(e.connections) == {("p.y", "q.u"), ("q.y", "p.u")}
    msg = str(e)
    assert "p.y -> q.u" in msg and "q.y -> p.u" in msg and "t = 0 s" in msg
    assert "initialization mode" in msg and ("does not settle" in msg or "diverges" in msg)
    assert e.time == 0.0 and len(e.result) == 0
    assert all(b._fmu is None for b in blocks.values())


def test_an_oscillating_loop_at_t0_is_named(affine_fmu):
    """Loop gain -1 (y_p = -y_q + 1, y_q = y_p): the exchanged values cycle for ever."""
    s, _ = _affine_loop(affine_fmu, ("p", "q"), (-1.0, 1.0), (1.0, 0.0))
    with pytest.raises(InitializationLoopError, match="does not settle"):
        s.run(2.0)


def test_an_isolated_fmu_takes_part_in_the_loop(affine_fmu):
    """The initialization-mode exchange reaches an FMU in a worker process too: the same
    doubles as in-process."""
    p, q = (0.8, 1.0), (-0.9, 2.0)
    s, _ = _affine_loop(affine_fmu, ("p", "q"), p, q)
    ref = s.run(2.0)
    s = System(1.0, method="jacobi")
    s.add(FmuBlock("p", affine_fmu, start={"a": p[0], "b": p[1]}, isolate=True))
    s.add(FmuBlock("q", affine_fmu, start={"a": q[0], "b": q[1]}))
    s.connect("p.y", "q.u")
    s.connect("q.y", "p.u")
    r = s.run(2.0)
    for n in ref.names:
        assert np.array_equal(r[n], ref[n]), n
