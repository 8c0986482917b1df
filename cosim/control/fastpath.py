"""The C kernel of the :class:`~cosim.control.ChargeController` tick, and its state sync.

Why: the closed loop's Python stack costs ~5 us a tick, twice the plant FMU and the
master together (issue 15: ``closed_loop_vs_fmpy_ratio`` <= 0.6). ``stack_kernel.c``
transcribes the Mode 1 (LQ) tick of the Python blocks operation by operation, so that its
results are the same doubles (asserted bit for bit by tests/test_control_stack_kernel.py);
the Python classes stay the definition of the control laws, and every tick the kernel
does not handle (first sample, a new step length, Mode 2, CCCV, an input Python would
refuse) is run by them.

State. While the kernel steps, it holds the state of the estimator, decision maker, LQ
charger, its limiter and the observer in a C array (:data:`FIELDS`, defined in
``stack_kernel.c`` and checked against :func:`state_of` here when the module loads).
The Python objects are then stale: reading a component through the controller
(``ctrl.estimator`` etc., properties) pulls the state back into them, and the kernel's
next tick pushes it again, so code that reads or changes the components between ticks
sees and makes the same changes as with the pure Python stack. A reference to a component
kept across ticks is not refreshed: read it through the controller again.

Build. The extension is compiled on first use with the system C compiler into the cache
of :mod:`cosim.ccache` (``-O2 -ffp-contract=off``: no fused multiply-add, so that every
product is rounded as in Python). Without a compiler, or with ``COSIM_PURE_PYTHON=1``,
:func:`available` is False and the controllers run in Python (same results, slower).
"""
from __future__ import annotations

import importlib.machinery
import importlib.util
import math
import os
import sysconfig
from pathlib import Path

from cosim import ccache

_SOURCE = Path(__file__).with_name("stack_kernel.c")
_MODULE_NAME = "cosim_stack_kernel"
_module = None
_reason: str | None = None

#: the order of the kernel's state array (must equal the C source's FIELDS)
FIELDS = (
    "e_soc", "e_v_c", "e_theta", "e_R",
    "e_p11", "e_p12", "e_p13", "e_p22", "e_p23", "e_p33",
    "e_p_R", "e_bias", "e_p14", "e_p24", "e_p34", "e_p44",
    "e_has_I_prev", "e_I_prev", "e_V_prev", "e_innovation", "e_n_R_updates",
    "e_dt_cached", "e_a", "e_b", "e_sigma_I", "e_q_vc", "e_q_theta",
    "e_q_R", "e_dI_min", "e_r_diff", "e_r_fast", "e_var_ocv", "e_var_shift",
    "e_q_b_per_soc", "e_theta_soc_res2", "e_soc_res2", "e_theta_lo", "e_theta_hi",
    "e_R_lo", "e_R_hi",
    "d_mode", "d_f_th",
    "q_done", "q_soc_r", "q_dod", "q_soc_tol", "q_soc_last", "q_drift", "q_replan_soc",
    "q_theta_lo", "q_theta_hi", "q_theta_reslice", "q_time_to_go", "q_tf_plan",
    "q_t_plan", "q_replan_period", "q_tau_go", "q_I_star", "q_I_lq", "q_I_cut",
    "l_bias", "l_s", "l_den", "l_v_last", "l_i_last", "l_trend", "l_cv", "l_lam",
    "l_bias_max", "l_dt", "l_a_rc", "l_b_rc", "l_v_hi", "l_v_limit", "l_T_max",
    "l_t_band", "l_I_charge_max",
    "o_T_hat", "o_f_hat", "o_injection", "o_dt", "o_hA", "o_h_mcp", "o_g_f",
    "o_boundary_layer", "o_L_over_phi", "o_L", "o_n_sub", "o_T_hat_offset",
    "c_T_inf_nominal",
    "e_h", "e_var_h", "e_hyst_M", "e_hyst_gamma",
)
INDEX = {name: i for i, name in enumerate(FIELDS)}
_NAN = math.nan


def _flags() -> list[str]:
    # no -Werror: a warning new in another compiler version must not cost the kernel
    # (tests/test_control_stack_kernel.py requires it to build wherever cc and the
    # Python headers exist)
    inc = sysconfig.get_paths()["include"]
    return ["-std=c11", "-O2", "-ffp-contract=off", "-fno-fast-math", "-fPIC", "-shared",
            "-fvisibility=hidden", "-Wall", "-Wextra", "-Wno-unused-parameter",
            "-Wno-missing-field-initializers", "-Wno-cast-function-type", f"-I{inc}"]


def _disabled() -> bool:
    """COSIM_PURE_PYTHON=1 (read at every call: it may be set after the first use)."""
    return os.environ.get("COSIM_PURE_PYTHON", "") not in ("", "0")


def _load():
    global _module, _reason
    if _module is not None or _reason is not None:
        return _module
    try:
        suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
        path = ccache.build(_SOURCE, "stack_kernel", _flags(), "the controller's C kernel",
                            suffix=suffix)
        spec = importlib.util.spec_from_file_location(_MODULE_NAME, path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    except (ccache.BuildUnavailable, OSError, ImportError) as e:
        _reason = f"{type(e).__name__}: {e}"
        return None
    if tuple(mod.FIELDS) != FIELDS:  # the two lists are written by hand in two languages
        _reason = "the kernel's FIELDS differ from cosim.control.fastpath.FIELDS"
        return None
    _module = mod
    return mod


def available() -> bool:
    """True if the C kernel is (or can be) built and loaded here, and not switched off."""
    return not _disabled() and _load() is not None


def unavailable_reason() -> str | None:
    """Why the kernel is not available (None if it is)."""
    if _disabled():
        return "COSIM_PURE_PYTHON is set"
    _load()
    return _reason


def new_kernel():
    """A new, unbound kernel object (RuntimeError naming why, if unavailable)."""
    if not available():
        raise RuntimeError(f"the controller's C kernel is unavailable: {unavailable_reason()}")
    return _module.Kernel()


# --- the mapping between the Python objects and FIELDS ----------------------------------
def slice_info(sl) -> tuple:
    """What the kernel needs of a :class:`~cosim.control.lq.GainSlice` (cached on it)."""
    info = getattr(sl, "_kernel_info", None)
    if info is None:
        import numpy as np

        k1 = np.asarray(sl.k1, dtype=float).reshape(-1)
        k2 = np.asarray(sl.k2, dtype=float).reshape(-1)
        packed = np.concatenate([k1, k2]).tobytes()
        nT = sl.nT
        info = (sl, packed, float(sl.theta), nT, float(sl.T0) if nT > 1 else 0.0,
                float(sl.inv_hT) if nT > 1 else 0.0, sl.n_tau, float(sl.inv_h_tau),
                float(sl.tau_c), bool(sl.k2_zero))
        sl._kernel_info = info
    return info


def state_of(ctrl) -> list[float]:
    """The values of :data:`FIELDS` from the controller's Python objects."""
    e, d, q, o = ctrl._estimator, ctrl._decision, ctrl._mode1, ctrl._observer
    lim = q.limiter
    has_prev = e.I_prev is not None
    e_pred = e._pred if e._dt_cached is not None else (_NAN,) * 5
    if o._dt is not None:
        hA, h_mcp, g_f, bl, L_over_phi, L, n_sub = o._step_k
    else:
        hA = h_mcp = g_f = L_over_phi = L = n_sub = _NAN
        bl = o.method == "boundary_layer"
    return [
        e.soc, e.v_c, e.theta, e.R, *e.P, e.p_R, e.bias, *e.Pb,
        1.0 if has_prev else 0.0, e.I_prev if has_prev else 0.0, e.V_prev, e.innovation,
        e.n_R_updates, _NAN if e._dt_cached is None else e._dt_cached, *e_pred,
        e.q_R, e.dI_min, e.r_diff, e.r_fast, e.var_ocv, e.var_shift, e.q_b_per_soc,
        e.theta_soc_res2, e.soc_res2, e.theta_lo, e.theta_hi, e.R_lo, e.R_hi,
        d.mode, d.f_th,
        1.0 if q.done else 0.0, q.soc_r, q.dod, q.soc_tol, q._soc_last, q._drift,
        q.replan_soc, q.theta_lo, q.theta_hi, q.theta_reslice,
        1.0 if q.schedule == "time_to_go" else 0.0, q.tf_plan, q.t_plan, q.replan_period,
        q.tau_go, q.I_star, q.I_lq, q.I_cut,
        lim.bias, lim._s, lim._den, lim._v_last, lim._i_last, 1.0 if lim.trend else 0.0,
        1.0 if lim.cv else 0.0, lim.lam, lim.bias_max, lim.dt, lim.a_rc, lim.b_rc,
        lim.v_hi, lim.v_limit, lim.T_max, lim.t_band, lim.I_charge_max,
        o.T_hat, o.f_hat, o.injection, _NAN if o._dt is None else o._dt, hA, h_mcp, g_f,
        1.0 if bl else 0.0, L_over_phi, L, n_sub, o.T_hat_offset,
        ctrl.T_inf_nominal,
        e.h, e.var_h, e.hyst_M, e.hyst_gamma,
    ]


def set_state(ctrl, values, sl) -> None:
    """Write the fields a kernel tick changes back into the controller's Python objects."""
    (soc, v_c, theta, R, p11, p12, p13, p22, p23, p33, p_R, bias, p14, p24, p34, p44,
     has_prev, I_prev, V_prev, innovation, n_R) = values[:21]
    e = ctrl._estimator
    e.soc, e.v_c, e.theta, e.R = soc, v_c, theta, R
    e.P = (p11, p12, p13, p22, p23, p33)
    e.p_R, e.bias, e.Pb = p_R, bias, (p14, p24, p34, p44)
    e.I_prev = I_prev if has_prev else None
    e.V_prev, e.innovation, e.n_R_updates = V_prev, innovation, int(n_R)
    i = INDEX
    q = ctrl._mode1
    q.done = values[i["q_done"]] != 0.0
    q._soc_last, q._drift = values[i["q_soc_last"]], values[i["q_drift"]]
    q.tf_plan, q.t_plan = values[i["q_tf_plan"]], values[i["q_t_plan"]]
    q.tau_go, q.I_lq = values[i["q_tau_go"]], values[i["q_I_lq"]]
    q.slice = sl
    lim = q.limiter
    lim.bias, lim._s, lim._den = values[i["l_bias"]], values[i["l_s"]], values[i["l_den"]]
    lim._v_last, lim._i_last = values[i["l_v_last"]], values[i["l_i_last"]]
    lim.trend, lim.cv = values[i["l_trend"]] != 0.0, values[i["l_cv"]] != 0.0
    o = ctrl._observer
    o.T_hat, o.f_hat, o.injection = (values[i["o_T_hat"]], values[i["o_f_hat"]],
                                     values[i["o_injection"]])
    e.h, e.var_h = values[i["e_h"]], values[i["e_var_h"]]
