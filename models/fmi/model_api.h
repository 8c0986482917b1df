/* Model-independent contract between the FMI glue (fmi2.c / fmi3.c, instance.c,
 * solver.c) and one model (e.g. models/battery/battery.c).
 *
 * All variables live in one array v[] of N_VR slots (booleans stored as 0.0 / 1.0). A
 * scalar takes one slot, an array variable one slot per element in row-major order.
 * The slot of a scalar, and of the first element of an array, is its value reference;
 * in FMI 2.0, where arrays are indexed scalars (SOC[1], SOC[2], ...), every slot is the
 * value reference of one element. VAR_VR_SIZE[slot] is the number of values a value
 * reference moves: 1 for a scalar, the number of elements for an FMI 3.0 array, 0 for
 * the slots inside an FMI 3.0 array (not value references). model_config.h is generated
 * by cosim/build.py from the model's model.toml: N_VR, N_STATES, STATE_VR[], DER_VR[]
 * (slots), VAR_START[], VAR_TYPE[], VAR_CAUSALITY[], VAR_VARIABILITY[], VAR_NAME[]
 * (element names such as "SOC[3]" for error messages), VAR_VR_SIZE[], NOMINAL of
 * states, tables, the instantiation token, and optionally MODEL_OWN_INTEGRATION and
 * SOLVER_STEP_SLOTS (below). */
#ifndef MODEL_API_H
#define MODEL_API_H

#include <stddef.h>
#include "model_config.h"

typedef enum { ST_OK = 0, ST_WARNING = 1, ST_DISCARD = 2, ST_ERROR = 3, ST_FATAL = 4 } Status;

typedef enum {
    PHASE_INSTANTIATED, PHASE_INIT, PHASE_STEP, PHASE_EVENT, PHASE_CONT_TIME,
    PHASE_TERMINATED, PHASE_FAILED
} Phase;

typedef enum { INTERFACE_ME, INTERFACE_CS } InterfaceType;

struct ModelInstance;
/* Forwards a formatted message to the FMI logger of the version in use. */
typedef void (*LogFunction)(struct ModelInstance *m, Status status, const char *category,
                            const char *message);

/* Number of independently step-controlled parts of the model's Co-Simulation
 * integration (one carried step size each); 1 unless the model integrates itself. */
#ifndef SOLVER_STEP_SLOTS
#define SOLVER_STEP_SLOTS 1
#endif

/* The serializable part of an instance: everything that defines its future. */
typedef struct {
    double time;
    double v[N_VR];
    /* last accepted internal step of the CS integrator [s], per integrated part */
    double solver_h[SOLVER_STEP_SLOTS];
    int phase;
    int dirty;       /* outputs/derivatives must be re-evaluated */
} ModelState;

typedef struct ModelInstance {
    ModelState s;
    InterfaceType type;
    char instance_name[128];
    int logging_on;
    LogFunction log;
    void *fmi_env;       /* version-specific logger environment */
    void *fmi_logger;    /* version-specific logger callback */
    char last_error[512];
} ModelInstance;

/* ---- provided by the model (e.g. battery.c) ---------------------------------------- */
/* Compute outputs and state derivatives from states, inputs and parameters in m->s.v.
 * Returns ST_OK, or ST_ERROR after logging why (e.g. non-physical parameter). */
Status model_evaluate(ModelInstance *m);
/* Check parameters and initial states once at the end of initialization. */
Status model_check_parameters(ModelInstance *m);
/* Check the state after an integration step (e.g. SOC window). */
Status model_check_state(ModelInstance *m);
#if defined(MODEL_OWN_INTEGRATION) && MODEL_OWN_INTEGRATION
/* Co-Simulation: advance the states over h seconds with inputs held (a model that
 * integrates parts of its state separately, with solver_integrate; otherwise
 * instance_do_step calls solver_integrate_model). Leaves s.dirty = 1, or 0 when its
 * outputs are those of the final state already. */
Status model_integrate(ModelInstance *m, double h);
#endif

/* ---- provided by instance.c -------------------------------------------------------- */
void log_message(ModelInstance *m, Status status, const char *category, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 4, 5)))
#endif
    ;
#define log_error(m, ...) log_message((m), ST_ERROR, "logStatusError", __VA_ARGS__)

ModelInstance *instance_new(const char *name, InterfaceType type, int logging_on);
void instance_free(ModelInstance *m);
void instance_reset(ModelInstance *m);
/* Set variables with checks (known value reference, finite value, causality and phase). */
Status instance_set(ModelInstance *m, const unsigned vr[], size_t n, const double value[],
                    const char *function);
/* Get variables (re-evaluates the model first when needed). */
Status instance_get(ModelInstance *m, const unsigned vr[], size_t n, double value[],
                    const char *function);
/* The same for count consecutive slots from first (the elements of an array). */
Status instance_set_slots(ModelInstance *m, unsigned first, size_t count, const double value[],
                          const char *function);
Status instance_get_slots(ModelInstance *m, unsigned first, size_t count, double value[],
                          const char *function);
Status instance_evaluate(ModelInstance *m);
Status instance_exit_initialization(ModelInstance *m);
/* Co-Simulation: integrate from the current time over h seconds. */
Status instance_do_step(ModelInstance *m, double current_time, double h);
/* Serialization: a fixed-size byte image of ModelState with a header. */
size_t instance_serialized_size(void);
void instance_serialize(const ModelState *s, char *buffer);
Status instance_deserialize(ModelInstance *m, const char *buffer, size_t size, ModelState *out);

/* ---- provided by solver.c ---------------------------------------------------------- */
/* dxdt = f(x) of the states being integrated, inputs held; ST_OK or an error (logged). */
typedef Status (*SolverRhs)(ModelInstance *m, void *context, const double *x, double *dxdt);

#define SOLVER_WORK_PER_STATE 9

/* One integration problem for solver_integrate. */
typedef struct {
    int n;                 /* number of states */
    int norm_block;        /* error norm: largest RMS over blocks of this many states */
    const double *nominal; /* n nominal values: atol_i = rtol*nominal_i */
    SolverRhs rhs;
    void *context;         /* passed to rhs */
    double *work;          /* SOLVER_WORK_PER_STATE*n doubles of scratch */
} SolverProblem;

/* Adaptive Dormand-Prince 5(4) integration of x (n states, in/out) over h_total seconds;
 * *h_carry: the internal step carried between calls (0: none yet). */
Status solver_integrate(ModelInstance *m, const SolverProblem *p, double *x, double *h_carry,
                        double h_total);
/* All N_STATES states of the model at once (the right-hand side: instance_evaluate),
 * with the step carried in solver_h[0]. */
Status solver_integrate_model(ModelInstance *m, double h_total);

#endif
