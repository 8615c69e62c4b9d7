# Cython's view of observers.py (tmr_cosim.core_build): what the blocks' C kernels
# (tmr_core.kernels) call, without the GIL.  The definitions are observers.py's.
from tmr_core.mathfn cimport State2, State3, State5, State6

cdef class ObserverParams:
    cdef readonly str kind
    cdef readonly double m, I, b, r, mu1, mu2, mu3, eps1, eps2, eps3
    cdef readonly double alpha1, alpha2, alpha3, beta1, beta2, beta3, Y
    cdef readonly int code

cpdef State3 injections(double e, ObserverParams p) noexcept nogil
cpdef double velocity_injection(double e, ObserverParams p) noexcept nogil
cpdef double psi_of(double x, double y, double theta) noexcept nogil
cpdef State6 observer_rhs(State6 state, double x, double y, double theta, double tau_l,
                          double tau_r, ObserverParams p) noexcept nogil
cdef State6 observer_advance(State6 x, State5 u, State5 du, bint ramped, double t, double h,
                             int n, ObserverParams p) noexcept nogil
cdef State6 observer_advance_sampled(State6 x, State5 *samples, double h, int n,
                                     ObserverParams p) noexcept nogil
cpdef State2 iotas(State6 state, double x, double y, double theta,
                   ObserverParams p) noexcept nogil
