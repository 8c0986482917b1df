# C declarations of cosim/control/limits.py (Cython pure-Python mode, cosim/compiled.py)
cimport cython
from libc cimport math  # math.* is C's libm (same functions, no exceptions)

from cosim.typed cimport Typed
from cosim.control.cellmodel cimport CellModel


@cython.final
cdef class TrendBound(Typed):
    cdef dict __dict__
    cdef public double v_limit, sign, sigma_V, margin, z_min
    cdef public long periods
    # state
    cdef public double _u1, _z1, _d1, _w, _dw, zeta, z, w, x1

    @cython.locals(sg=double, d=double, u=double, u1=double, z1=double, d1=double, z=double,
                   w=double, r=double, noise=double, D=double, x=double, aw=double,
                   j=long, c=double, a=double, bj=double, xj=double, gz=double, zp=double,
                   den=double)
    cpdef double bound(self, double I_meas, double V_t, double R, double g)


@cython.final
cdef class CurrentLimiter(Typed):
    cdef dict __dict__
    cdef public CellModel m
    cdef public double dt, a_rc, b_rc, v_limit, v_floor, v_hi, v_lo, I_charge_max
    cdef public double I_discharge_max, T_max, t_band, lam, bias_max
    cdef public long lookahead
    cdef public TrendBound upper, lower
    # state
    cdef public double bias, _s, _den, i_hold
    cdef public bint trend, cv

    @cython.locals(m=CellModel, i_max=double, reach=double, g0=double, g1=double)
    cpdef double slope_ahead(self, double soc, double theta, double direction)
    @cython.locals(s_prev=double, b=double, bm=double, g=double, den=double, s=double)
    cpdef (double, double) _predict(self, double I_meas, double V_t, double soc, double v_c,
                                    double theta, double R, double direction)
    @cython.locals(s=double, den=double, i_v=double, frac=double, i_t=double, hold=double,
                   i_tr=double, lo=double)
    cpdef double charge_bound(self, double I_meas, double V_t, double T, double soc,
                              double v_c, double theta, double R)
    @cython.locals(s=double, den=double, i_v=double, hold=double, i_tr=double, hi=double)
    cpdef double discharge_bound(self, double I_meas, double V_t, double soc, double v_c,
                                 double theta, double R)
