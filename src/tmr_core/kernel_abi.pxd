# The contract between a block's C kernel and the FMI runtime: tmr_kernel.h (in
# tmr_cosim/runtime/, the one declaration), as Cython sees it; tmr_core.kernels uses it.
cdef extern from "tmr_kernel.h":
    int TMR_KERNEL_ABI
    const char *TMR_KERNEL_CAPSULE
    enum:
        TMR_KV_NONE
        TMR_KV_PARAMETER
        TMR_KV_INPUT
        TMR_KV_OUTPUT
        TMR_KV_TIME
    enum:
        TMR_KS_OK
        TMR_KS_NON_FINITE
        TMR_KS_TOO_LONG
        TMR_KS_ASK_FAILED

    cdef struct tmr_kernel:
        int abi
        unsigned int n_vr
        unsigned int time_vr
        double *values
        double *slopes
        unsigned char *sloped
        unsigned char *kind
        int ramped
        int (*step)(tmr_kernel *, double, double) noexcept nogil
        void *owner
        int (*ask)(void *, double) noexcept nogil
        void *ask_ctx
        unsigned int n_state
        double *state
        void (*derivatives)(tmr_kernel *, double *) noexcept nogil
        void (*outputs)(tmr_kernel *) noexcept nogil
