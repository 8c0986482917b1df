/* The controller FMU's instance, independent of the FMI version: variable store, FMI
 * state machine, and the forwarding of each sample and step to the Python worker
 * (worker_link.h), which runs the controller stack. fmi2_controller.c and
 * fmi3_controller.c map the FMI functions onto these. */
#ifndef CONTROLLER_H
#define CONTROLLER_H

#include <stddef.h>

/* status codes: those of fmi2Status / fmi3Status */
enum { CTRL_OK = 0, CTRL_WARNING = 1, CTRL_DISCARD = 2, CTRL_ERROR = 3 };

typedef void (*ctrl_logger)(void *env, const char *instance, int status, const char *category,
                            const char *message);
typedef struct controller controller;

/* Finds the worker's interpreter (COSIM_CONTROLLER_PYTHON, else the path in
 * <resources_dir>/interpreter.txt if it exists, else python3 on PATH), starts the
 * worker and waits for it to be ready; the log says which interpreter and why.
 * NULL (after an error message to `log`) when that fails. */
controller *ctrl_instantiate(const char *instance_name, const char *resources_dir,
                             ctrl_logger log, void *log_env, int logging_on);
void ctrl_free(controller *c);
void ctrl_set_logging(controller *c, int on);

int ctrl_get_real(controller *c, const unsigned vr[], size_t n, double values[]);
int ctrl_set_real(controller *c, const unsigned vr[], size_t n, const double values[]);
int ctrl_get_integer(controller *c, const unsigned vr[], size_t n, int values[]);
int ctrl_set_integer(controller *c, const unsigned vr[], size_t n, const int values[]);
int ctrl_get_string(controller *c, const unsigned vr[], size_t n, const char *values[]);
int ctrl_set_string(controller *c, const unsigned vr[], size_t n, const char *const values[]);
/* a call for a type the FMU has no variable of: error unless n == 0 */
int ctrl_no_variable(controller *c, const char *function, size_t n);
int ctrl_unsupported(controller *c, const char *function);

int ctrl_enter_initialization(controller *c, double start_time);
int ctrl_exit_initialization(controller *c);
int ctrl_do_step(controller *c, double t, double dt);
int ctrl_terminate(controller *c);
int ctrl_reset(controller *c);
double ctrl_time(const controller *c);

#endif
