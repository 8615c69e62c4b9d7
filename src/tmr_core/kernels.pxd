# Cython's view of kernels.py (tmr_cosim.core_build): the kernels' C records and their C
# methods, which run without the GIL.  The definitions are kernels.py's.
from cpython.pycapsule cimport PyCapsule_New
from libc.math cimport isfinite
from libc.stdlib cimport free, realloc
from libc.string cimport memset
from posix.stdlib cimport posix_memalign

from tmr_core.actuators cimport MotorParams, Step, clip, motor_step
from tmr_core.controllers cimport FXZNNParams, KinematicParams, fxznn_c, kinematic_c
from tmr_core.hosmo cimport (HosmoParams, hosmo_advance, hosmo_advance_sampled, hosmo_iotas,
                             hosmo_rhs)
from tmr_core.kernel_abi cimport *
from tmr_core.mathfn cimport State2, State3, State5, State6, State7, substeps_c
from tmr_core.observers cimport (ObserverParams, iotas, observer_advance,
                                 observer_advance_sampled, observer_rhs)
from tmr_core.plant cimport (RobotParams, lumped_disturbances, robot_advance,
                             robot_advance_sampled, robot_rhs)
from tmr_core.reference cimport FigureEightParams, figure_eight_c, unwrap_near
from tmr_core.sources cimport disturbance, noise_c

cdef int _step_entry(tmr_kernel *k, double t, double h) noexcept nogil
cdef void _derivatives_entry(tmr_kernel *k, double *dx) noexcept nogil
cdef void _outputs_entry(tmr_kernel *k) noexcept nogil
cdef void *_aligned(size_t size) noexcept nogil

cdef class Kernel:
    cdef tmr_kernel *c
    cdef int io[20]
    cdef int ins[20]
    cdef int n_ins
    cdef int n_state
    cdef double *state
    cdef int *flags
    cdef State5 *samples
    cdef int n_samples
    cdef double sub_h
    cdef int sub_n
    cdef double max_step
    cdef list names
    cdef dict vr

    cdef int step(self, double t, double h) noexcept nogil
    cdef int advance(self, double t, double h) noexcept nogil
    cdef void outputs(self) noexcept nogil
    cdef void derivatives(self, double *dx) noexcept nogil
    cdef int substeps(self, double h) noexcept nogil
    cdef State5 inputs5(self, int first) noexcept nogil
    cdef State5 slopes5(self, int first) noexcept nogil
    cdef bint asks(self) noexcept nogil
    cdef int ask_stages(self, int first, double t, double h, int n) noexcept nogil
    cdef void put(self, int i, double value) noexcept nogil

cdef class RobotKernel(Kernel):
    cdef RobotParams p

cdef class ObserverKernel(Kernel):
    cdef ObserverParams p
    cdef HosmoParams hp
    cdef bint hosmo

cdef class HosmoKernel(ObserverKernel):
    pass

cdef class KinematicKernel(Kernel):
    cdef KinematicParams p

cdef class FXZNNKernel(Kernel):
    cdef FXZNNParams p

cdef class SourceKernel(Kernel):
    pass

cdef class FigureEightKernel(SourceKernel):
    cdef FigureEightParams p

cdef class DisturbanceKernel(SourceKernel):
    cdef double scale

cdef class NoiseKernel(SourceKernel):
    cdef int kind

cdef class MotorsKernel(Kernel):
    cdef MotorParams p
