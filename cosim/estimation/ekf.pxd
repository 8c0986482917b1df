# C declarations of cosim/estimation/ekf.py (Cython pure-Python mode, cosim/compiled.py)
cimport cython
from libc cimport math  # math.* is C's libm (same functions, no exceptions)

from cosim.typed cimport Typed
from cosim.control.cellmodel cimport CellModel

cdef double _SQRT3, _W0, _W1  # private constants (C globals, not module attributes)


@cython.final
cdef class StateEstimator(Typed):
    cdef dict __dict__
    cdef public CellModel m
    cdef public object soc_init  # None or [1]
    cdef public double sigma_soc0, v_c0, sigma_vc0, theta_init, R_init, p_R0, r_fast
    cdef public double r_diff, sigma_I, q_theta, q_R, q_vc, dI_min, ocv_error, var_ocv
    cdef public double p_theta0, q_b_per_soc, var_shift, theta_soc_res2, soc_res2
    cdef public double hyst_M, hyst_gamma, theta_lo, theta_hi, R_lo, R_hi
    cdef public double _dt_cached
    cdef public (double, double, double, double, double) _pred
    # state
    cdef public double soc, v_c, theta, R, p_R, bias, V_prev, innovation, h, var_h
    cdef public (double, double, double, double, double, double) P
    cdef public (double, double, double, double) Pb
    cdef public object I_prev  # None before the first update, else [A]
    cdef public long n_R_updates

    @cython.locals(m=CellModel, soc=double, v_c=double, theta=double, R=double, g=double,
                   var_v=double, sig=double, p11=double, p12=double, p13=double,
                   p22=double, p23=double, p33=double, I_prev=object, M=double,
                   hy_prev=double, hy=double, a_h=double, var_hv=double, a=double,
                   b=double, sigma_I=double, q_vc=double, q_theta=double, c=double,
                   soc_prev=double, v_prev=double, q_s=double, dI=double, dE=double,
                   y_R=double, h=double, p_R=double, k_R=double, var=double, dsp=double,
                   gm=double, g0=double, gp=double, gbar=double, h1=double, em=double,
                   ep=double, e0=double, omega=double, y=double, r=double, p14=double,
                   p24=double, p34=double, p44=double, ph1=double, ph2=double,
                   ph3=double, ph4=double, s=double, lim=double, k1=double, k2=double,
                   k3=double, k4=double, h2=double, var_model=double)
    cpdef update(self, double dt, double I, double V_t)
