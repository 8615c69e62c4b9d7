# Cython's view of mathfn.py (tmr_cosim.core_build compiles the core): sig as a C function
# that the compiled modules call directly (it cannot raise: noexcept; it needs no GIL), and the
# fixed-size records the modules share (tuples in Python, C structs of doubles compiled).  The
# definitions are mathfn.py's; the records are declared here once, for every module.
ctypedef (double, double) State2
ctypedef (double, double, double) State3
ctypedef (double, double, double, double, double) State5
ctypedef (double, double, double, double, double, double) State6
ctypedef (double, double, double, double, double, double, double) State7

cpdef double sig(double x, double a) noexcept nogil
cdef int substeps_c(double h, double max_step) noexcept nogil
