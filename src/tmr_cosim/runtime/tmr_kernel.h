/* tmr_kernel.h: the contract between a block's C kernel and the FMI runtime, declared once.
 *
 * A block of this project (tmr_core.slave.BlockSlave with a KERNEL) has, where its math core
 * is compiled, a C kernel (tmr_core/kernels.py, compiled by Cython): its variables, state,
 * parameters, input slopes and scratch in C memory the kernel object owns, and a step that
 * needs no Python and no GIL.  After fmi2ExitInitializationMode (fmi3ExitInitializationMode)
 * the runtime asks the slave for it (slave._tmr_kernel(): a capsule named TMR_KERNEL_CAPSULE
 * holding a tmr_kernel *, or None: the Python path), and from then on serves in C:
 *
 *   fmi2GetReal                 values[vr] of every vr whose kind is not TMR_KV_NONE
 *   fmi2SetReal                 values[vr] = v where every vr is an input (TMR_KV_INPUT)
 *   fmi2SetRealInputDerivatives slopes[vr] = v, sloped[vr] = 1, ramped = 1, where every vr is
 *                               an input, every order 1 and the values' sum finite
 *   fmi2DoStep                  step(k, t, h): TMR_KS_OK, or why it failed
 *
 * and the FMI 3.0 twins (fmi3SetFloat64 also inside an intermediate update).  Anything else,
 * and every case these do not cover (an unknown value reference, a parameter set after
 * initialization, an order other than 1, a failed step), goes to the slave's Python with the
 * GIL, which says what went wrong in the words of the Python path; it reads the kernel's memory
 * first (pull) and, after a change of its own (fmi2SetFMUstate), writes it back (push).
 *
 * The step integrates over [t, t + h] with the inputs held (ramped = 0), on their ramps
 * values[vr] + slopes[vr] (t' - t) (ramped = 1; unset slopes are 0), or, where the runtime set
 * `ask` and no slope is set, at each RK4 stage time t' asks the host for the inputs at t'
 * (ask(ask_ctx, t'): the host's intermediate update, during which its fmi3SetFloat64 writes
 * values[] through the runtime; nonzero: it failed).  At the end, an input with a slope ends
 * on its ramp (values[vr] += slopes[vr] h), the slopes are cleared, the outputs written,
 * values[time_vr] is t + h.  A step that fails leaves the kernel as the Python path would
 * leave the slave (a step that would need too many RK4 sub-steps: nothing changed; a state that
 * became non-finite: that state, and its outputs).
 *
 * Model Exchange (ABI 2).  A Model Exchange instance's kernel is not stepped: the runtime
 * writes the time into values[time_vr], the continuous states into state[0 .. n_state - 1] and
 * the inputs into values[], and calls outputs(k) (the outputs into values[], as a step's end
 * writes them) before it serves the outputs, and derivatives(k, dx) (the right-hand side at
 * them, the one the step integrates) for fmi2GetDerivatives.  Neither fails: a non-finite
 * derivative is the runtime's to find.
 *
 * One kernel serves one FMU instance.  Its step touches only its own memory and the kernel
 * object's parameter record (immutable), so different instances step on different threads at
 * once; one instance used from two threads at once is the host's error (FMI 2.0 leaves it to
 * the importer; docs/runtime.md).
 */
#ifndef TMR_KERNEL_H
#define TMR_KERNEL_H

#define TMR_KERNEL_ABI 2
#define TMR_KERNEL_CAPSULE "tmr_kernel"

/* what a value reference is to the kernel */
enum tmr_kernel_kind {
    TMR_KV_NONE = 0,      /* not a Real variable of the kernel: the Python path */
    TMR_KV_PARAMETER = 1, /* a fixed parameter: read only after initialization */
    TMR_KV_INPUT = 2,
    TMR_KV_OUTPUT = 3,
    TMR_KV_TIME = 4       /* FMI 3.0's independent variable: read only */
};

/* what a step returns */
enum tmr_kernel_status {
    TMR_KS_OK = 0,
    TMR_KS_NON_FINITE = 1, /* the state became non-finite (fmi2Discard, with the message) */
    TMR_KS_TOO_LONG = 2,   /* the step needs more RK4 sub-steps than one may take (Discard) */
    TMR_KS_ASK_FAILED = 3  /* the host's fmi3SetFloat64 inside an intermediate update failed */
};

typedef struct tmr_kernel tmr_kernel;

/* the host's intermediate update at time t (the runtime's); 0: the inputs were set */
typedef int (*tmr_kernel_ask_fn)(void *ask_ctx, double t);
typedef int (*tmr_kernel_step_fn)(tmr_kernel *k, double t, double h);
typedef void (*tmr_kernel_derivatives_fn)(tmr_kernel *k, double *dx);
typedef void (*tmr_kernel_outputs_fn)(tmr_kernel *k);

struct tmr_kernel {
    int abi;                  /* TMR_KERNEL_ABI */
    unsigned int n_vr;        /* value references 0 .. n_vr - 1 (the time's is the last) */
    unsigned int time_vr;
    double *values;           /* by value reference */
    double *slopes;           /* the next step's input derivatives, by value reference */
    unsigned char *sloped;    /* 1 where a slope was set for the next step */
    unsigned char *kind;      /* enum tmr_kernel_kind, by value reference */
    int ramped;               /* some slope is set for the next step */
    tmr_kernel_step_fn step;
    void *owner;              /* the kernel object (borrowed: it owns this record) */
    tmr_kernel_ask_fn ask;    /* set by the runtime where the host answers intermediate */
    void *ask_ctx;            /* updates; NULL: none */
    /* Model Exchange (see the top) */
    unsigned int n_state;
    double *state;            /* the continuous states, in the model description's order */
    tmr_kernel_derivatives_fn derivatives;
    tmr_kernel_outputs_fn outputs;
};

#endif
