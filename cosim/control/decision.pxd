# C declarations of cosim/control/decision.py (Cython pure-Python mode, cosim/compiled.py)
cimport cython

from cosim.typed cimport Typed


@cython.final
cdef class DecisionMaker(Typed):
    cdef dict __dict__
    cdef public double f_th
    # state
    cdef public double mode
    cdef public object t_switch  # None or [s]
    cdef public long n_switches

    cpdef double decide(self, double t, double f_hat)
