# Cython's view of sources.py (tmr_cosim.core_build): what the blocks' C kernels
# (tmr_core.kernels) call, without the GIL.  The definitions are sources.py's.
from tmr_core.mathfn cimport State2, State3

cdef double PI

cpdef State3 disturbance(double t, double scale=*) noexcept nogil
cdef State2 noise_c(double t, int kind) noexcept nogil
