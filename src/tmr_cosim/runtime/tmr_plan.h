/* tmr_plan.h: the master's step plan, declared once.
 *
 * The master (tmr_cosim.plan) allocates these records with cffi and fills them; the stepping
 * kernel (stepper.c) and the master's Python stepping loop (tmr_cosim.plan.python_step, the
 * oracle the kernel is tested against bit for bit) both read them.  cffi reads the
 * declarations between the two TMR_PLAN markers, so that part is plain C declarations only (no
 * preprocessor lines, no initializers).  One plan holds the blocks in stepping order; each
 * block holds its FMI functions, its component, its arrays, where its inputs are copied from
 * (runs of consecutive outputs of one source block) and its interpolated inputs (ramps).
 * Only Float64 values travel here (FMI 2.0 Real, FMI 3.0 Float64); a plan whose blocks
 * exchange values of other types is stepped by the Python loop, which handles those too.
 * Sources are named by block index and offset, never by address, so that the kernel can check
 * every range it is given.
 */
#ifndef TMR_PLAN_H
#define TMR_PLAN_H
#include <stddef.h>

/* TMR_PLAN_BEGIN */
/* what failed in a step: the master turns these into its FMUCallError or NonFiniteError */
enum tmr_step_failure {
    TMR_FAIL_SET_REAL = 0,         /* fmi2SetReal returned more than fmi2Warning */
    TMR_FAIL_DO_STEP = 1,          /* fmi2DoStep */
    TMR_FAIL_GET_REAL = 2,         /* fmi2GetReal */
    TMR_FAIL_NON_FINITE = 3,       /* an output read is not finite (status 0) */
    TMR_FAIL_SET_DERIVATIVES = 4,  /* fmi2SetRealInputDerivatives */
    TMR_FAIL_TERMINATED = 5,       /* fmi3DoStep set terminateSimulation (at last_time) */
    TMR_FAIL_EARLY_RETURN = 6      /* fmi3DoStep returned early, which was not allowed */
};

/* inputs in_vals[dst .. dst+count) come from block src_block's link_vals[src_off ..) */
typedef struct {
    size_t dst;
    size_t src_block;
    size_t src_off;
    size_t count;
} tmr_copy;

/* input in_vals[input] follows a line through src_block's link_vals[src_off]: from its value
 * at t_k (snap) to its value now at t_k+1 (interpolate), or through t_k-1 (prev) and t_k
 * (extrapolate: the source steps after this block, or Jacobi; slope 0 in the first step) */
typedef struct {
    size_t input;
    size_t src_block;
    size_t src_off;
    int extrapolate;
} tmr_ramp;

/* A block's FMI functions are FMI 2.0's (fmi3 = 0: set_real, get_real, do_step, set_derivs)
 * or FMI 3.0's (fmi3 = 1: set_f64, get_f64, do_step3).  An FMI 3.0 block's ramps are answered
 * inside its fmi3DoStep, by intermediate update (tmr_intermediate_update): the FMU asks for its
 * inputs at a time t' and gets in_vals + derivs (t' - step_t), set with fmi3SetFloat64 through
 * iu_vals; the worst status of those calls is kept in iu_status. */
typedef struct {
    int fmi3;
    int (*set_real)(void *, const unsigned int *, size_t, const double *);
    int (*get_real)(void *, const unsigned int *, size_t, double *);
    int (*do_step)(void *, double, double, int);
    int (*set_derivs)(void *, const unsigned int *, size_t, const int *, const double *);
    int (*set_f64)(void *, const unsigned int *, size_t, const double *, size_t);
    int (*get_f64)(void *, const unsigned int *, size_t, double *, size_t);
    int (*do_step3)(void *, double, double, _Bool, _Bool *, _Bool *, _Bool *, double *);
    double last_time;               /* FMI 3.0: lastSuccessfulTime of the last step */
    void *component;
    const unsigned int *in_vrs;     /* n_in inputs set before each fmi2DoStep */
    double *in_vals;
    size_t n_in;
    const unsigned int *link_vrs;   /* n_link outputs read after it (others' inputs, metrics) */
    double *link_vals;
    size_t n_link;
    tmr_copy *copies;
    size_t n_copies;
    double *snap;                   /* link_vals at t_k and t_k-1, where a ramp reads them */
    double *prev;
    const unsigned int *deriv_vrs;  /* n_ramps: the interpolated inputs' references, */
    const int *orders;              /* their derivative orders (1) and */
    double *derivs;                 /* their slopes */
    tmr_ramp *ramps;
    size_t n_ramps;
    double step_t;                  /* FMI 3.0 ramps: the step's start, */
    double *iu_vals;                /* n_ramps values set inside an intermediate update, */
    int iu_status;                  /* and the worst status of those fmi3SetFloat64 calls */
    int release_gil;                /* 1: another tool's FMU: the kernel releases the GIL
                                       around its DoStep (one that never returns leaves the
                                       master's watchdog thread able to end the run) */
    const unsigned int *rec_vrs;    /* n_rec recorded Float64 outputs (the kernel's row) */
    double *rec_vals;
    size_t n_rec;
} tmr_block;

/* an FMI 3.0 instance's instanceEnvironment: the block of the plan that steps it (NULL until
 * the plan is laid out and after it is released) */
typedef struct {
    tmr_block *block;
} tmr_iu_env;

/* the run's integrals of |a - b| (b_block < 0: of |a|) over the communication grid, by the
 * trapezoid rule, and the last time it was at or above the threshold (tmr_cosim.observers'
 * Metrics: its _Integral keeps its sums here, so that the kernel's run adds to them) */
typedef struct {
    size_t a_block, a_off;
    long b_block;
    size_t b_off;
    double iae, itae, prev, t_prev, last_above;
    int above;                      /* 1 once last_above is a time */
} tmr_integral;

/* the largest and the final value of |a| (hypot = 0) or of the distance
 * sqrt((a - b)^2 + (c - d)^2) (hypot = 1) over the grid, and when it was largest */
typedef struct {
    int hypot;
    size_t block[4], off[4];
    double max, final, t_max;
} tmr_peak;

typedef struct {
    tmr_block *blocks;
    size_t n_blocks;
    int jacobi;                     /* 1: every block reads the outputs at t_k */
    long steps;                     /* steps done (the first has no t_k-1) */
    long at_block;                  /* the block in an FMI call now (-1: none), */
    int at_call;                    /* which call (enum tmr_step_failure's SET_REAL, DO_STEP,
                                       GET_REAL, SET_DERIVATIVES), */
    double at_t;                    /* the step's start: read by the master's watchdog */
    tmr_integral *integrals;        /* the metrics the kernel's run adds to after each step */
    size_t n_integrals;
    tmr_peak *peaks;
    size_t n_peaks;
    double threshold;
} tmr_plan;
/* TMR_PLAN_END */

/* TMR_ODE_BEGIN */
/* (read by cffi in tmr_cosim.fmu.ode_fast, as the plan's part above is by tmr_cosim.plan) */
/* One Model Exchange block of the one ODE (tmr_cosim.fmu.ode_group, stepper's ode_evaluate):
 * its calls (FMI 2.0's or, fmi3 = 1, FMI 3.0's Float64 getter and setter; set_time, set_x and
 * get_dx are the same signatures in both), its slice y[offset .. offset + nx) of the state
 * vector, the outputs other members read, and its inputs: in_vals[k] is member src_member[k]'s
 * out_vals[src_pos[k]]; late[0 .. n_late) are the inputs whose source comes at or after this
 * member (set again once every member has computed its outputs). */
typedef struct {
    void *component;
    int fmi3;
    int (*set_time)(void *, double);
    int (*set_x)(void *, const double *, size_t);
    int (*get_dx)(void *, double *, size_t);
    int (*set_real)(void *, const unsigned int *, size_t, const double *);
    int (*get_real)(void *, const unsigned int *, size_t, double *);
    int (*set_f64)(void *, const unsigned int *, size_t, const double *, size_t);
    int (*get_f64)(void *, const unsigned int *, size_t, double *, size_t);
    size_t offset;
    size_t nx;
    double *x;
    double *dx;
    const unsigned int *out_vrs;
    double *out_vals;
    size_t n_out;
    const unsigned int *in_vrs;
    double *in_vals;
    size_t n_in;
    const size_t *src_member;
    const size_t *src_pos;
    const size_t *late;
    size_t n_late;
} tmr_ode_member;

/* what failed in an evaluation of the one ODE */
enum tmr_ode_failure {
    TMR_ODE_SET_TIME = 0,
    TMR_ODE_SET_X = 1,
    TMR_ODE_SET_REAL = 2,
    TMR_ODE_GET_REAL = 3,
    TMR_ODE_GET_DX = 4,
    TMR_ODE_NON_FINITE = 5         /* a derivative is not finite (status: its index) */
};

typedef struct {
    tmr_ode_member *members;
    size_t n_members;
    size_t nx;                      /* the length of the state vector */
} tmr_ode;
/* TMR_ODE_END */

#endif
