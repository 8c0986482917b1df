/* See controller.h. */
#define _GNU_SOURCE
#include "controller.h"
#include "controller_vars.h"
#include "worker_link.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* the value slots of the shared block hold every value reference */
typedef char values_fit[(CTRL_N_VR <= SHM_N_VALUES) ? 1 : -1];

#define START_TIMEOUT_S 120.0 /* importing numpy, scipy and the stack on a loaded machine */
#define MSG_LEN 2048
#define PATH_LEN 4096

enum { ST_INSTANTIATED, ST_INITIALIZATION, ST_STEP, ST_TERMINATED, ST_BROKEN };

struct controller {
    char *name;
    char resources[PATH_LEN];
    char interpreter[PATH_LEN];
    char why[PATH_LEN + 256]; /* how find_interpreter chose it (for the log) */
    ctrl_logger log;
    void *log_env;
    int logging_on;
    int state;
    int outputs_stale; /* inputs or time changed since the worker last sampled */
    double t;
    double real[CTRL_N_VR];
    int integer[CTRL_N_VR];
    char cell_file[SHM_CELL_LEN];
    worker_link link;
};

static void ctrl_log(const controller *c, int status, const char *fmt, ...) {
    char msg[MSG_LEN + 256];
    va_list ap;
    const char *category = status == CTRL_ERROR ? "logStatusError"
                           : status == CTRL_OK   ? "logWorker" : "logStatusWarning";
    if (!c->log || (status == CTRL_OK && !c->logging_on))
        return;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    c->log(c->log_env, c->name, status, category, msg);
}

static void set_start_values(controller *c) {
    unsigned vr;
    for (vr = 0; vr < CTRL_N_VR; vr++) {
        c->real[vr] = CTRL_VARIABLES[vr].start;
        c->integer[vr] = (int)CTRL_VARIABLES[vr].start;
    }
    snprintf(c->cell_file, sizeof c->cell_file, "%s", CTRL_CELL_FILE_START);
    c->t = 0.0;
    c->state = ST_INSTANTIATED;
    c->outputs_stale = 1;
}

/* Strip trailing newline, carriage return and blanks. */
static size_t trim_end(char *s) {
    size_t len = strlen(s);
    while (len > 0 && (s[len - 1] == '\n' || s[len - 1] == '\r' || s[len - 1] == ' ' || s[len - 1] == '\t'))
        s[--len] = '\0';
    return len;
}

/* `name` on PATH: its full path into `out`; 0 if found (an executable file). */
static int which(const char *name, char *out, size_t n) {
    const char *path = getenv("PATH");
    while (path && *path) {
        const char *end = strchr(path, ':');
        size_t len = end ? (size_t)(end - path) : strlen(path);
        if (len > 0 && len < n) {
            snprintf(out, n, "%.*s/%s", (int)len, path, name);
            if (access(out, X_OK) == 0)
                return 0;
        }
        path = end ? end + 1 : NULL;
    }
    return -1;
}

/* The worker's interpreter, in this order: the environment variable
 * COSIM_CONTROLLER_PYTHON; the path in <resources>/interpreter.txt (the exporting
 * interpreter) if it exists here; python3 on PATH. c->why says which and why. */
static int find_interpreter(controller *c) {
    char path[PATH_LEN + 32], named[PATH_LEN], found[PATH_LEN];
    const char *env = getenv("COSIM_CONTROLLER_PYTHON");
    const char *txt_state = "cannot be read";
    FILE *f;
    if (env && *env) {
        snprintf(c->interpreter, sizeof c->interpreter, "%s", env);
        trim_end(c->interpreter);
        if (!strchr(c->interpreter, '/')) { /* a bare name: resolved on PATH */
            if (which(c->interpreter, found, sizeof found) != 0) {
                ctrl_log(c, CTRL_ERROR, "the Python interpreter '%s' (from the environment variable "
                         "COSIM_CONTROLLER_PYTHON) is not on PATH", c->interpreter);
                return -1;
            }
            snprintf(c->interpreter, sizeof c->interpreter, "%s", found);
        } else if (access(c->interpreter, X_OK) != 0) {
            ctrl_log(c, CTRL_ERROR, "the Python interpreter '%s' (from the environment variable "
                     "COSIM_CONTROLLER_PYTHON) %s: the controller FMU runs its Python controller "
                     "stack in that interpreter (Python >= 3.10 with numpy and scipy)", c->interpreter,
                     errno == ENOENT ? "does not exist" : "is not executable");
            return -1;
        }
        snprintf(c->why, sizeof c->why, "from the environment variable COSIM_CONTROLLER_PYTHON");
        return 0;
    }
    named[0] = '\0';
    snprintf(path, sizeof path, "%s/interpreter.txt", c->resources);
    f = fopen(path, "r");
    if (f) {
        if (fgets(named, sizeof named, f) && trim_end(named) > 0) {
            int usable = strchr(named, '/') ? access(named, X_OK) == 0
                                            : which(named, found, sizeof found) == 0;
            if (usable) {
                fclose(f);
                snprintf(c->interpreter, sizeof c->interpreter, "%s", strchr(named, '/') ? named : found);
                snprintf(c->why, sizeof c->why, "named in resources/interpreter.txt (the exporting "
                         "interpreter); COSIM_CONTROLLER_PYTHON is not set");
                return 0;
            }
            txt_state = !strchr(named, '/') ? "is not on PATH"
                        : (errno == ENOENT ? "does not exist here" : "is not executable");
        } else {
            txt_state = "is empty";
        }
        fclose(f);
    } else {
        txt_state = "is missing";
    }
    if (which("python3", found, sizeof found) == 0) {
        snprintf(c->interpreter, sizeof c->interpreter, "%s", found);
        if (named[0])
            snprintf(c->why, sizeof c->why, "python3 on PATH: COSIM_CONTROLLER_PYTHON is not set and "
                     "'%.1000s' named in resources/interpreter.txt %s", named, txt_state);
        else
            snprintf(c->why, sizeof c->why, "python3 on PATH: COSIM_CONTROLLER_PYTHON is not set and "
                     "resources/interpreter.txt %s", txt_state);
        return 0;
    }
    ctrl_log(c, CTRL_ERROR, "no Python interpreter for the controller's worker: COSIM_CONTROLLER_PYTHON "
             "is not set, %s%s%s (resources/interpreter.txt) %s, and there is no python3 on PATH; set "
             "COSIM_CONTROLLER_PYTHON to a Python >= 3.10 with numpy and scipy", named[0] ? "'" : "",
             named[0] ? named : "the interpreter", named[0] ? "'" : "", txt_state);
    return -1;
}

/* Start the worker; its HELLO reply is logged with the interpreter's choice: as a
 * warning when the worker warns (e.g. no C compiler: the Python stack runs). */
static int start_worker(controller *c) {
    char msg[MSG_LEN];
    int rc = link_start(&c->link, c->interpreter, c->resources, START_TIMEOUT_S, msg, sizeof msg);
    if (rc == LINK_OK || rc == LINK_WARNING) {
        ctrl_log(c, rc == LINK_OK ? CTRL_OK : CTRL_WARNING, "%s; interpreter %s (%s)", msg,
                 c->interpreter, c->why);
        return 0;
    }
    ctrl_log(c, CTRL_ERROR, "%s; interpreter %s (%s)", msg, c->interpreter, c->why);
    link_stop(&c->link);
    return -1;
}

controller *ctrl_instantiate(const char *instance_name, const char *resources_dir, ctrl_logger log,
                             void *log_env, int logging_on) {
    controller *c = (controller *)calloc(1, sizeof *c);
    size_t len;
    if (!c)
        return NULL;
    c->name = strdup(instance_name ? instance_name : "controller");
    c->log = log;
    c->log_env = log_env;
    c->logging_on = logging_on;
    set_start_values(c);
    if (!c->name) {
        free(c);
        return NULL;
    }
    if (!resources_dir || !*resources_dir) {
        ctrl_log(c, CTRL_ERROR, "no resource location given: the FMU needs its resources folder "
                 "(interpreter.txt, the cosim modules)");
        ctrl_free(c);
        return NULL;
    }
    snprintf(c->resources, sizeof c->resources, "%s", resources_dir);
    len = strlen(c->resources);
    while (len > 1 && c->resources[len - 1] == '/')
        c->resources[--len] = '\0';
    if (find_interpreter(c) != 0 || start_worker(c) != 0) {
        ctrl_free(c);
        return NULL;
    }
    return c;
}

void ctrl_free(controller *c) {
    if (!c)
        return;
    link_stop(&c->link);
    free(c->name);
    free(c);
}

void ctrl_set_logging(controller *c, int on) { c->logging_on = on; }
double ctrl_time(const controller *c) { return c->t; }

/* One command to the worker with the present values; the outputs come back. */
static int call_worker(controller *c, int cmd, const char *what, double dt) {
    char msg[MSG_LEN];
    int rc;
    unsigned vr;
    if (c->state == ST_BROKEN || !c->link.alive) {
        c->state = ST_BROKEN;
        ctrl_log(c, CTRL_ERROR, "%s at t = %g s: the controller's Python worker is not running (see "
                 "the earlier message); reset or free the instance", what, c->t);
        return CTRL_ERROR;
    }
    memcpy(link_values(&c->link), c->real, sizeof c->real);
    *link_int(&c->link, SHM_OFF_MODE1) = c->integer[CTRL_VR_mode1];
    memcpy(link_text(&c->link, SHM_OFF_CELL), c->cell_file, sizeof c->cell_file);
    *link_double(&c->link, SHM_OFF_T) = c->t;
    *link_double(&c->link, SHM_OFF_DT) = dt;
    rc = link_call(&c->link, cmd, c->real[CTRL_VR_worker_timeout], msg, sizeof msg);
    if (rc == LINK_DEAD) {
        c->state = ST_BROKEN;
        ctrl_log(c, CTRL_ERROR, "%s at t = %g s: %s", what, c->t, msg);
        return CTRL_ERROR;
    }
    for (vr = 0; vr < CTRL_N_VR; vr++)
        if (CTRL_VARIABLES[vr].causality == CTRL_CAUS_OUTPUT)
            c->real[vr] = link_values(&c->link)[vr];
    if (rc == LINK_OK) {
        if (msg[0])
            ctrl_log(c, CTRL_OK, "%s", msg);
        return CTRL_OK;
    }
    ctrl_log(c, rc == LINK_WARNING ? CTRL_WARNING : CTRL_ERROR, "%s at t = %g s: %s", what, c->t, msg);
    return rc == LINK_WARNING ? CTRL_WARNING : CTRL_ERROR;
}

static int check_vr(controller *c, unsigned vr, int type, const char *function) {
    static const char *const type_names[] = {"", "Real", "Integer", "String"};
    if (vr >= CTRL_N_VR || CTRL_VARIABLES[vr].type != type) {
        ctrl_log(c, CTRL_ERROR, "%s: value reference %u is not a %s variable of this FMU", function,
                 vr, type_names[type]);
        return CTRL_ERROR;
    }
    return CTRL_OK;
}

static int check_settable(controller *c, unsigned vr, const char *function) {
    const ctrl_variable *v = &CTRL_VARIABLES[vr];
    if (v->causality == CTRL_CAUS_PARAMETER) {
        if (c->state == ST_INSTANTIATED || c->state == ST_INITIALIZATION ||
            (vr == CTRL_VR_worker_timeout && c->state != ST_TERMINATED)) /* tunable */
            return CTRL_OK;
        ctrl_log(c, CTRL_ERROR, "%s: parameter %s is fixed: set it before the end of the "
                 "initialization (or reset the instance)", function, v->name);
        return CTRL_ERROR;
    }
    if (v->causality == CTRL_CAUS_INPUT && c->state != ST_TERMINATED)
        return CTRL_OK;
    ctrl_log(c, CTRL_ERROR, "%s: %s cannot be set%s", function, v->name,
             v->causality == CTRL_CAUS_INPUT ? " after the instance terminated" : " (not an input or parameter)");
    return CTRL_ERROR;
}

int ctrl_get_real(controller *c, const unsigned vr[], size_t n, double values[]) {
    size_t k;
    for (k = 0; k < n; k++)
        if (check_vr(c, vr[k], CTRL_REAL, "get Real") != CTRL_OK)
            return CTRL_ERROR;
    for (k = 0; k < n; k++) {
        if (CTRL_VARIABLES[vr[k]].causality == CTRL_CAUS_OUTPUT && c->outputs_stale &&
            (c->state == ST_STEP || c->state == ST_BROKEN)) {
            /* the controller samples its inputs at the first output read of a
             * communication point (controller_core.py) */
            if (call_worker(c, CMD_SAMPLE, "sampling the controller", 0.0) != CTRL_OK)
                return CTRL_ERROR;
            c->outputs_stale = 0;
        }
        values[k] = CTRL_VARIABLES[vr[k]].causality == CTRL_CAUS_INDEPENDENT ? c->t : c->real[vr[k]];
    }
    return CTRL_OK;
}

int ctrl_set_real(controller *c, const unsigned vr[], size_t n, const double values[]) {
    size_t k;
    for (k = 0; k < n; k++) {
        if (check_vr(c, vr[k], CTRL_REAL, "set Real") != CTRL_OK ||
            check_settable(c, vr[k], "set Real") != CTRL_OK)
            return CTRL_ERROR;
        if (!isfinite(values[k])) {
            ctrl_log(c, CTRL_ERROR, "%s = %g at t = %g s is not a finite number (refused; the "
                     "controller keeps %s = %g)", CTRL_VARIABLES[vr[k]].name, values[k], c->t,
                     CTRL_VARIABLES[vr[k]].name, c->real[vr[k]]);
            return CTRL_ERROR;
        }
        if (vr[k] == CTRL_VR_worker_timeout && !(values[k] > 0.0)) {
            ctrl_log(c, CTRL_ERROR, "worker_timeout = %g s must be > 0", values[k]);
            return CTRL_ERROR;
        }
    }
    for (k = 0; k < n; k++) {
        if (CTRL_VARIABLES[vr[k]].causality == CTRL_CAUS_INPUT && c->real[vr[k]] != values[k])
            c->outputs_stale = 1;
        c->real[vr[k]] = values[k];
    }
    return CTRL_OK;
}

int ctrl_get_integer(controller *c, const unsigned vr[], size_t n, int values[]) {
    size_t k;
    for (k = 0; k < n; k++) {
        if (check_vr(c, vr[k], CTRL_INTEGER, "get Integer") != CTRL_OK)
            return CTRL_ERROR;
        values[k] = c->integer[vr[k]];
    }
    return CTRL_OK;
}

int ctrl_set_integer(controller *c, const unsigned vr[], size_t n, const int values[]) {
    size_t k;
    for (k = 0; k < n; k++)
        if (check_vr(c, vr[k], CTRL_INTEGER, "set Integer") != CTRL_OK ||
            check_settable(c, vr[k], "set Integer") != CTRL_OK)
            return CTRL_ERROR;
    for (k = 0; k < n; k++)
        c->integer[vr[k]] = values[k];
    return CTRL_OK;
}

int ctrl_get_string(controller *c, const unsigned vr[], size_t n, const char *values[]) {
    size_t k;
    for (k = 0; k < n; k++) {
        if (check_vr(c, vr[k], CTRL_STRING, "get String") != CTRL_OK)
            return CTRL_ERROR;
        values[k] = c->cell_file; /* the only String variable */
    }
    return CTRL_OK;
}

int ctrl_set_string(controller *c, const unsigned vr[], size_t n, const char *const values[]) {
    size_t k;
    for (k = 0; k < n; k++) {
        if (check_vr(c, vr[k], CTRL_STRING, "set String") != CTRL_OK ||
            check_settable(c, vr[k], "set String") != CTRL_OK)
            return CTRL_ERROR;
        if (values[k] && strlen(values[k]) >= sizeof c->cell_file) {
            ctrl_log(c, CTRL_ERROR, "%s: the path is longer than %u bytes", CTRL_VARIABLES[vr[k]].name,
                     (unsigned)(sizeof c->cell_file - 1));
            return CTRL_ERROR;
        }
    }
    for (k = 0; k < n; k++)
        snprintf(c->cell_file, sizeof c->cell_file, "%s", values[k] ? values[k] : "");
    return CTRL_OK;
}

int ctrl_no_variable(controller *c, const char *function, size_t n) {
    if (n == 0)
        return CTRL_OK;
    ctrl_log(c, CTRL_ERROR, "%s: this FMU has no variable of that type", function);
    return CTRL_ERROR;
}

int ctrl_unsupported(controller *c, const char *function) {
    ctrl_log(c, CTRL_ERROR, "%s is not supported by this FMU", function);
    return CTRL_ERROR;
}

int ctrl_enter_initialization(controller *c, double start_time) {
    if (c->state != ST_INSTANTIATED) {
        ctrl_log(c, CTRL_ERROR, "enter initialization mode: only allowed once after instantiation or reset");
        return CTRL_ERROR;
    }
    c->t = start_time;
    c->state = ST_INITIALIZATION;
    return CTRL_OK;
}

int ctrl_exit_initialization(controller *c) {
    int rc;
    if (c->state != ST_INITIALIZATION) {
        ctrl_log(c, CTRL_ERROR, "exit initialization mode: not in initialization mode");
        return CTRL_ERROR;
    }
    rc = call_worker(c, CMD_INIT, "controller initialization", 0.0);
    if (rc <= CTRL_WARNING) {
        c->state = ST_STEP;
        c->outputs_stale = 1;
    }
    return rc;
}

int ctrl_do_step(controller *c, double t, double dt) {
    int rc;
    if (c->state != ST_STEP && c->state != ST_BROKEN) {
        ctrl_log(c, CTRL_ERROR, "doStep at t = %g s: the instance is not initialized (or terminated)", t);
        return CTRL_ERROR;
    }
    c->t = t;
    rc = call_worker(c, CMD_STEP, "doStep", dt);
    if (rc <= CTRL_WARNING) {
        c->t = t + dt;
        c->outputs_stale = 1;
    }
    return rc;
}

int ctrl_terminate(controller *c) {
    c->state = ST_TERMINATED;
    return CTRL_OK;
}

int ctrl_reset(controller *c) {
    char msg[MSG_LEN];
    int alive = c->link.alive;
    if (alive && link_call(&c->link, CMD_RESET, c->real[CTRL_VR_worker_timeout], msg, sizeof msg) != LINK_OK)
        alive = 0;
    set_start_values(c);
    if (!alive) { /* a new worker for the instance */
        link_stop(&c->link);
        if (start_worker(c) != 0) {
            c->state = ST_BROKEN;
            return CTRL_ERROR;
        }
    }
    return CTRL_OK;
}
