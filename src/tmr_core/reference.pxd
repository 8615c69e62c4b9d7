# Cython's view of reference.py (tmr_cosim.core_build): what the blocks' C kernels
# (tmr_core.kernels) call, without the GIL.  The definitions are reference.py's.
from tmr_core.mathfn cimport State3, State7

cdef double TWO_PI

cdef class FigureEightParams:
    cdef readonly double A_x, A_y, T_x, T_y, t_ramp

cpdef State3 smooth_clock(double t, double t_ramp) noexcept nogil
cdef State7 figure_eight_c(double t, FigureEightParams p) noexcept nogil
cpdef double unwrap_near(double angle, double previous) noexcept nogil
