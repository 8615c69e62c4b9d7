# Cython's view of hosmo.py (tmr_cosim.core_build): what the blocks' C kernels
# (tmr_core.kernels) call, without the GIL.  The definitions are hosmo.py's.
from tmr_core.mathfn cimport State2, State3, State5, State6

cdef class HosmoParams:
    cdef readonly double m, I, b, r, L_theta, L_psi, lambda1, lambda2, lambda3

cpdef State6 hosmo_rhs(State6 state, double x, double y, double theta, double tau_l,
                       double tau_r, HosmoParams p) noexcept nogil
cdef State6 hosmo_advance(State6 x, State5 u, State5 du, bint ramped, double t, double h,
                          int n, HosmoParams p) noexcept nogil
cdef State6 hosmo_advance_sampled(State6 x, State5 *samples, double h, int n,
                                  HosmoParams p) noexcept nogil
cpdef State2 hosmo_iotas(State6 state, double x, double y, double theta,
                         HosmoParams p) noexcept nogil
