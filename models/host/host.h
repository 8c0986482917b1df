/* cosim-host: a small FMI 2.0 / 3.0 importer (Co-Simulation and Model Exchange) written
 * for this project from the standards. Declarations shared by its parts:
 *
 *   description.c  modelDescription.xml -> ModelDescription (variables, interfaces)
 *   fmi2.c, fmi3.c the FMU's binary: loading, calls, status checks (one Fmu API)
 *   table.c        the input CSV (time + input columns) and its interpolation
 *   output.c       the output CSV
 *   simulate.c     the Co-Simulation loop; Model Exchange with Euler or Dormand-Prince
 *                  5(4) and time, state and step events
 *   main.c         options
 *
 * Messages go to stderr as "cosim-host: ..." (the host) and "[status] instance: ..."
 * (the FMU's logger). Exit status: 0 done (also when the FMU ends the simulation early),
 * 1 the simulation failed (rows written before the failure are kept), 2 bad usage or
 * input (options, files, CSV). */
#ifndef HOST_H
#define HOST_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define MAX_DIMS 8

typedef enum {
    VT_FLOAT64, VT_FLOAT32, VT_INT8, VT_UINT8, VT_INT16, VT_UINT16, VT_INT32, VT_UINT32,
    VT_INT64, VT_UINT64, VT_BOOLEAN, VT_STRING, VT_BINARY, VT_ENUMERATION, VT_CLOCK
} VarType;

typedef enum {
    CAUS_PARAMETER, CAUS_CALCULATED, CAUS_INPUT, CAUS_OUTPUT, CAUS_LOCAL, CAUS_INDEPENDENT,
    CAUS_STRUCTURAL
} Causality;

typedef struct {
    char *name;
    unsigned vr;
    VarType type;
    Causality causality;
    bool continuous; /* variability continuous (else constant, fixed, tunable or discrete) */
    char *start;     /* the start value as text (space separated for an array), or NULL */
    int n_dims;      /* FMI 3 arrays: 0 for a scalar */
    size_t dim_size[MAX_DIMS];
    bool dim_from_vr[MAX_DIMS]; /* the size is the value of the structural parameter dim_vr */
    unsigned dim_vr[MAX_DIMS];
    size_t count; /* elements, after the dimensions are resolved */
    int line;     /* in modelDescription.xml */
} Variable;

typedef struct {
    int fmi_version; /* 2 or 3 */
    char *model_name, *token; /* guid (FMI 2) or instantiationToken (FMI 3) */
    char *me_id, *cs_id;      /* model identifiers, NULL without the interface */
    bool has_se;
    bool needs_completed_step; /* Model Exchange: call CompletedIntegratorStep */
    size_t n_states_md, n_event_indicators_md; /* FMI 2 (FMI 3 asks the instance) */
    bool has_start, has_stop, has_step, has_tolerance;
    double start_time, stop_time, step, tolerance;
    Variable *vars;
    size_t n_vars;
} ModelDescription;

/* one element of a variable's value, whatever its type */
typedef struct {
    double f;    /* Float32, Float64 */
    int64_t i;   /* signed integers, Enumeration */
    uint64_t u;  /* unsigned integers */
    bool b;      /* Boolean, Clock */
    char *s;     /* String (owned), Binary (owned bytes) */
    size_t size; /* Binary */
} Cell;

/* ---- description.c ---------------------------------------------------------------------- */
/* Read <dir>/modelDescription.xml; 0 or -1 with a message in err. */
int md_read(const char *dir, ModelDescription *md, char *err, size_t err_size);
void md_free(ModelDescription *md);
Variable *md_find(ModelDescription *md, const char *name);
Variable *md_find_vr(ModelDescription *md, VarType type, unsigned vr);
/* Array sizes from the dimensions (a structural parameter's start value, or a value given
 * with --start); 0 or -1 with a message. */
int md_resolve_dims(ModelDescription *md, char *err, size_t err_size);
const char *type_name(VarType t, int fmi_version);
/* Parse text (one element) into a cell for v's type; 0 or -1 */
int cell_parse(const Variable *v, const char *text, Cell *c);
/* Parse a whole value (count elements separated by spaces); 0 or -1 with a message */
int value_parse(const Variable *v, const char *text, Cell *cells, char *err, size_t err_size);
void cell_clear(Cell *c);
double cell_number(const Variable *v, const Cell *c); /* as a double (NaN for text) */

/* ---- fmi2.c / fmi3.c: the FMU's binary ------------------------------------------------------ */
typedef enum { HS_OK = 0, HS_WARNING, HS_DISCARD, HS_ERROR, HS_FATAL } HostStatus;
typedef enum { IF_CS, IF_ME } Interface;

typedef struct {
    bool terminate, states_changed, nominals_changed, next_time_defined;
    double next_time;
} EventResult;

typedef struct Fmu Fmu;
typedef struct {
    int (*load)(Fmu *f, char *err, size_t err_size);
    HostStatus (*instantiate)(Fmu *f);
    HostStatus (*enter_initialization)(Fmu *f, double t0, double t1, double tolerance, bool tol_defined);
    HostStatus (*exit_initialization)(Fmu *f);
    HostStatus (*set)(Fmu *f, const Variable *v, const Cell *values);
    HostStatus (*get)(Fmu *f, const Variable *v, Cell *values);
    /* Co-Simulation: *terminate and *t_last (the end of the last successful part) */
    HostStatus (*do_step)(Fmu *f, double t, double h, bool *terminate, double *t_last);
    /* Model Exchange */
    HostStatus (*enter_event_mode)(Fmu *f);
    HostStatus (*update_discrete_states)(Fmu *f, bool *again, EventResult *r);
    HostStatus (*enter_continuous_time_mode)(Fmu *f);
    HostStatus (*completed_integrator_step)(Fmu *f, bool *enter_event, bool *terminate);
    HostStatus (*set_time)(Fmu *f, double t);
    HostStatus (*set_states)(Fmu *f, const double *x, size_t n);
    HostStatus (*get_states)(Fmu *f, double *x, size_t n);
    HostStatus (*get_derivatives)(Fmu *f, double *dx, size_t n);
    HostStatus (*get_event_indicators)(Fmu *f, double *z, size_t n);
    HostStatus (*get_nominals)(Fmu *f, double *x, size_t n);
    HostStatus (*sizes)(Fmu *f, size_t *n_states, size_t *n_event_indicators);
    HostStatus (*terminate)(Fmu *f);
    void (*free_instance)(Fmu *f);
} FmuApi;

struct Fmu {
    ModelDescription *md;
    const FmuApi *api;
    Interface interface;
    const char *dir; /* the extracted FMU (absolute) */
    void *lib;       /* dlopen handle */
    void *fn;        /* the version's table of functions */
    void *instance;
    int log_level;   /* messages of at least this status are printed (0: all) */
    const char *last_function; /* name of the last FMI function called (for messages) */
};

extern const FmuApi FMI2_API, FMI3_API;
const char *status_name(HostStatus s);

/* ---- table.c: the input CSV -------------------------------------------------------------- */
typedef struct {
    Variable *var;
    size_t element; /* of an array variable */
} Column;

typedef struct {
    char *path;
    Column *col;
    size_t n_col;
    double *time; /* n_row */
    Cell *cell;   /* n_row x n_col */
    size_t n_row;
    bool linear; /* continuous Float inputs interpolated linearly (else held) */
} InputTable;

/* Read the CSV; 0 or -1 (2 for the exit status) with a message in err. */
int table_read(const char *path, ModelDescription *md, bool linear, InputTable *t, char *err, size_t err_size);
void table_free(InputTable *t);
/* The value of column j at time t (after any row at exactly t) into c (not owned). */
void table_value(const InputTable *t, size_t j, double time, Cell *c);
/* The first row time strictly after t (INFINITY if none). */
double table_next_time(const InputTable *t, double time);
/* Does any discrete (held) column change at row time t? */
bool table_discrete_change_at(const InputTable *t, double time);

/* ---- output.c: the output CSV ------------------------------------------------------------------ */
typedef struct {
    void *file;
    Variable **var;
    size_t n_var;
    Cell *buf; /* the values of one row */
    size_t n_cells;
    double last_time;
    size_t rows;
} Output;

int output_open(Output *o, const char *path, Variable **vars, size_t n, char *err, size_t err_size);
/* Read the variables from the FMU and write a row at time t; HostStatus of the getters. */
HostStatus output_row(Output *o, Fmu *f, double t);
void output_close(Output *o);

/* ---- simulate.c ----------------------------------------------------------------------------- */
typedef enum { SOLVER_EULER, SOLVER_RK45 } Solver;

typedef struct {
    double start_time, stop_time, step; /* step: communication step / output interval [s] */
    double tolerance;                   /* relative tolerance of the ME integrator */
    bool tolerance_defined;             /* given (option or DefaultExperiment): passed to the FMU */
    double fixed_step;                  /* ME Euler step [s] */
    Solver solver;
    /* start values: variable, cells */
    Variable **start_var;
    Cell **start_value;
    size_t n_start;
    InputTable *inputs; /* or NULL */
    Output *out;
} Settings;

/* Run the simulation: 0 done, 1 failed (message printed). */
int simulate(Fmu *f, const Settings *s);

void host_error(const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 1, 2)))
#endif
    ;
void host_note(const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 1, 2)))
#endif
    ;

#endif
