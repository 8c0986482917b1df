/* Internal interface of the glue: engine.c for fmi2_glue.c and fmi3_glue.c (models see
 * testmodel.h only). */
#ifndef GLUE_H
#define GLUE_H

#include "testmodel.h"

/* ---- engine.c: the model-independent parts of both FMI versions ------------------------- */
Instance *instance_new(const char *name, Mode mode, bool logging_on);
void instance_free(Instance *m);
void instance_reset(Instance *m);
const VarInfo *find_var(Instance *m, unsigned vr, const char *function);
void *var_data(Instance *m, const VarInfo *v);
/* may v be set now? (causality, variability and the current phase; logs why not) */
bool settable(Instance *m, const VarInfo *v, const char *function);
void evaluate(Instance *m);
Status exit_initialization(Instance *m);
/* Model Exchange: one event update (FMI 2 fmi2NewDiscreteStates, FMI 3 fmi3UpdateDiscreteStates) */
void event_update(Instance *m);
/* Co-Simulation: advance from t over h [s]; *terminated when the model ends the run */
Status do_step(Instance *m, double t, double h, bool *terminated);
/* directional derivative of derivatives (or states) with respect to states */
Status directional_derivative(Instance *m, const unsigned unknowns[], size_t n_unknowns,
                              const unsigned knowns[], size_t n_knowns, const double seed[],
                              double sensitivity[], const char *function);

#endif
