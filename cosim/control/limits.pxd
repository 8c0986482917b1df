# C declarations of cosim/control/limits.py (Cython pure-Python mode, cosim/compiled.py)
cimport cython

from cosim.typed cimport Typed
from cosim.control.cellmodel cimport CellModel


@cython.final
cdef class CurrentLimiter(Typed):
    cdef dict __dict__
    cdef public CellModel m
    cdef public double dt, a_rc, b_rc, v_limit, v_hi, v_lo, I_charge_max, I_discharge_max
    cdef public double T_max, t_band, lam, bias_max
    # state
    cdef public double bias, _s, _den, _v_last, _i_last
    cdef public bint trend, cv

    @cython.locals(s_prev=double, b=double, bm=double, g=double, den=double, s=double)
    cpdef (double, double) _predict(self, double I_meas, double V_t, double soc, double v_c,
                                    double theta, double R)
    @cython.locals(s=double, den=double, i_v=double, v_last=double, i_last=double,
                   rise=double, i_tr=double, frac=double, i_t=double, lo=double)
    cpdef double charge_bound(self, double I_meas, double V_t, double T, double soc,
                              double v_c, double theta, double R)
    @cython.locals(s=double, den=double, i_v=double, hi=double)
    cpdef double discharge_bound(self, double I_meas, double V_t, double soc, double v_c,
                                 double theta, double R)
