# C declarations of cosim/control/cellmodel.py (Cython pure-Python mode, cosim/compiled.py)
cimport cython

from cosim.typed cimport Typed


@cython.final
cdef class CellModel(Typed):
    cdef dict __dict__
    cdef public object cell
    cdef public long n_table, _n2
    cdef public double soc_step, inv_soc_step
    cdef public list soc_grid, ocv_tab, mu_tab, ocv_slope, mu_slope, _ao, _am
    cdef public double Q_C, theta0, R0, R1, C1, tau_RC, mCp, hA, one_C, V_min, V_max
    cdef public double I_charge_max, T_charge_max, T_safe_max, T_ambient, ocv_error
    cdef public double hyst_M, hyst_gamma, soc_low, mu_abs_max

    @cython.locals(s=double, k=long)
    cdef inline (double, long) _segment(self, double soc)
    @cython.locals(s=double, k=long, a=double, b=double)
    cdef inline double _on_segment(self, list intercepts, list slopes, double soc)
    cpdef double ocv(self, double soc)
    cpdef double mu(self, double soc)
    @cython.locals(s=double, k=long)
    cpdef double slope(self, double soc)
    cpdef (double, double, double) ocv3(self, double soc, double d)
    cpdef (double, double) ocv_mu(self, double soc)
    cpdef (double, double) rc_factors(self, double dt)
