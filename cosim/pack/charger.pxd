# C declarations of cosim/pack/charger.py (Cython pure-Python mode, cosim/compiled.py)
cimport cython

from cosim.typed cimport Typed
from cosim.control.cellmodel cimport CellModel
from cosim.control.decision cimport DecisionMaker
from cosim.control.limits cimport CurrentLimiter
from cosim.estimation.ekf cimport StateEstimator
from cosim.estimation.fault_observer cimport SlidingModeFaultObserver


cdef class PackCharger(Typed):
    cdef dict __dict__
    cdef public object arr, mode2, inputs, outputs, port_shapes, port_sizes, units
    cdef public CellModel m
    cdef public DecisionMaker decision
    cdef public long n, n_parallel, n_series, fault_cell
    cdef public double I_cc, I_cut, soc_target, G_bleed, G_neighbour, balance_band
    cdef public double T_inf_nominal, phase, t_located, sigma_V, sigma_V_trend
    cdef public bint balance
    cdef public list estimators, limiters, observers, nb_start, nb_flat, bleed, slope

    @cython.locals(N=long, Np=long, I=double, k=long, x=double, ests=list, obs=list,
                   e=StateEstimator, slope=list, bleed=list, Gb=double, g=long, k0=long,
                   Gs=double, gb=double, b=double, worst=long, f_max=double,
                   o=SlidingModeFaultObserver, mode=double, I_cmd=double, T_inf=double,
                   Gn=double, nb_start=list, nb_flat=list, dI=double, out=list, Ic=double,
                   Tk=double, s=double, Ik=double, q=double, j=long, n=long)
    cpdef list step(self, double t, double dt, object u)

    @cython.locals(N=long, ests=list, lims=list, slope=list, lo=double, hold=double,
                   soc_sum=double, k=long, e=StateEstimator, lim=CurrentLimiter, Ic=double,
                   lo_k=double, s=double, b=double, h=double, cmd=double)
    cpdef double _charge(self, double I, object u)

    @cython.locals(Np=long, G=long, ests=list, bleed=list, sg=list, low=double, g=long,
                   x=double, k=long, e=StateEstimator, band=double, b=double, on=bint)
    cpdef _balance(self)

    @cython.locals(N=long, ests=list, lims=list, slope=list, k=long, e=StateEstimator,
                   o=SlidingModeFaultObserver, Ic=double, I_k=double, T_inf=double,
                   s=double, I_cmd=double, j=long, lim=CurrentLimiter, hi=double, b=double)
    cpdef tuple _fault_tolerant(self, double I, object u)
