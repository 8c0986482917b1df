# C declarations of cosim/estimation/fault_observer.py (Cython pure-Python mode,
# cosim/compiled.py)
cimport cython

from cosim.typed cimport Typed
from cosim.control.cellmodel cimport CellModel


@cython.final
cdef class SlidingModeFaultObserver(Typed):
    cdef dict __dict__
    cdef public CellModel m
    cdef public double L_T, tau, f_th, phi, L_over_phi, T_hat_offset, inv_mCp, hA
    cdef public str method
    cdef public long n_sub
    cdef public double _dt, h, g_f, h_mcp
    cdef public (double, double, double, bint, double, double, long) _step_k
    # state
    cdef public double T_hat, f_hat, injection

    @cython.locals(T_hat=double, hA=double, h_mcp=double, g_f=double, boundary_layer=bint,
                   L_over_phi=double, L=double, n_sub=long, ocv=double, mu=double,
                   q=double, f_hat=double, e=double, v=double, _=long)
    cpdef double advance(self, double dt, double I, double V_t, double T, double T_inf,
                         double soc, double dI_R=*, double q_ext=*)
