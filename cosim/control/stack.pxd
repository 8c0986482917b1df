# C declarations of cosim/control/stack.py (Cython pure-Python mode, cosim/compiled.py)
cimport cython
from libc cimport math  # math.* is C's libm (same functions, no exceptions)

from cosim.typed cimport Typed
from cosim.control.cellmodel cimport CellModel
from cosim.control.decision cimport DecisionMaker
from cosim.control.lq cimport LQCharger
from cosim.estimation.ekf cimport StateEstimator
from cosim.estimation.fault_observer cimport SlidingModeFaultObserver


cdef class ChargeController(Typed):
    cdef dict __dict__
    cdef public object fast, mode1, mode2, initial_outputs
    cdef public CellModel m
    cdef public StateEstimator estimator
    cdef public SlidingModeFaultObserver observer
    cdef public DecisionMaker decision
    cdef public str mode1_kind
    cdef public double T_inf_nominal

    @cython.locals(I=double, V_t=double, T=double, est=StateEstimator, soc=double,
                   v_c=double, theta=double, R=double, observer=SlidingModeFaultObserver,
                   f_hat=double, mode=double, lq=LQCharger, I_cmd=double, T_inf=double)
    cpdef tuple step(self, double t, double dt, object u)
