# C declarations of cosim/control/lq.py (Cython pure-Python mode, cosim/compiled.py).
# LQWeights, LQDesign and GainTable (the offline design, numpy) stay Python classes.
cimport cython
from libc cimport math  # math.* is C's libm (same functions, no exceptions)

from cosim.typed cimport Typed
from cosim.control.cellmodel cimport CellModel
from cosim.control.limits cimport CurrentLimiter


@cython.locals(s=double, k=long)
cpdef (long, double) _uniform_index(double x, double x0, double inv_h, long n)


@cython.final
cdef class GainSlice(Typed):
    cdef dict __dict__
    cdef public object table
    cdef public double theta, dod, soc_r, T0, inv_hT, inv_h_tau, tau_c
    cdef public long nT, n_tau
    cdef public list k1, k2
    cdef public bint k2_zero
    cdef public object _S16, _Phi0, _PhiT, _c0, _c1, _c2  # planner arrays (numpy)

    @cython.locals(s=double, n=long, k=long, w=double, w0=double,
                   a=(double, double, double, double), b=(double, double, double, double),
                   k1=(double, double, double, double), K2=double, j=long, v=double,
                   r0=list, r1=list, c00=double, c01=double, c10=double, c11=double)
    cpdef ((double, double, double, double), double) gains(self, double T, double tau)


@cython.final
cdef class LQCharger(Typed):
    cdef dict __dict__
    cdef public object table, initial_outputs
    cdef public CellModel m
    cdef public CurrentLimiter limiter
    cdef public str schedule
    cdef public double soc_r, dod, replan_period, soc_tol, replan_soc, theta_reslice
    cdef public double T_inf_nominal, I_cut, I_star, theta_lo, theta_hi
    # state
    cdef public bint done, _planned
    cdef public GainSlice slice
    cdef public double t_plan, tf_plan, tau_go, I_lq, _offset, _soc_last, _drift

    @cython.locals(x1=double, soc_last=double, th=double, sl=GainSlice, tau=double,
                   replanned=bint, ramp=double,
                   k1=(double, double, double, double), K2=double, i_lq=double,
                   lim=CurrentLimiter, lo=double, cmd=double)
    cpdef double command(self, double t, double I, double V_t, double T, double soc,
                         double v_c, double theta, double R, double dt=*)
