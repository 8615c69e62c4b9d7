# Cython's view of mathfn.py (tmr_cosim.core_build compiles the core): sig as a C function
# that the compiled observers and controllers call directly (it cannot raise: noexcept).  The
# definition is mathfn.py's.
cpdef double sig(double x, double a) noexcept
