# Cython's view of plant.py (tmr_cosim.core_build): what the blocks' C kernels
# (tmr_core.kernels) call, without the GIL.  The definitions are plant.py's.
from tmr_core.mathfn cimport State2, State5

cdef class RobotParams:
    cdef readonly double m, I, b, r, xi

cpdef State2 lumped_disturbances(double theta, double omega, double d_x, double d_y,
                                 double d_theta, RobotParams p) noexcept nogil
cpdef State5 robot_rhs(State5 state, double tau_l, double tau_r, double d_x, double d_y,
                       double d_theta, RobotParams p) noexcept nogil
cdef State5 robot_advance(State5 x, State5 u, State5 du, bint ramped, double t, double h,
                          int n, RobotParams p) noexcept nogil
cdef State5 robot_advance_sampled(State5 x, State5 *samples, double h, int n,
                                  RobotParams p) noexcept nogil
