# Cython's view of actuators.py (tmr_cosim.core_build): what the blocks' C kernels
# (tmr_core.kernels) call, without the GIL.  The definitions are actuators.py's.
ctypedef (double, bint) Step

cdef double INF

cdef class MotorParams:
    cdef readonly double tau_max, rate_max, T_m, tau_trac

cpdef double clip(double x, double limit) noexcept nogil
cpdef Step motor_step(double m, double u, double h, MotorParams p) noexcept nogil
