/* Ticker: counts the activations of its input clock 'tick' (periodic, 0.5 s) and keeps
 * the time of the last one: a Scheduled Execution FMU only (FMI 3.0 sec. 5), whose one
 * model partition the importer activates with fmi3ActivateModelPartition. */
#include <stddef.h>

#include "testmodel.h"

enum { VR_TIME, VR_TICK, VR_COUNT, VR_LAST };

struct ModelData {
    bool tick;
    int32_t count;
    double last;
};

static const VarInfo vars[] = {
    { "time", VR_TIME, TY_FLOAT64, CA_INDEPENDENT, VA_CONTINUOUS, 0, 1 },
    { "tick", VR_TICK, TY_CLOCK, CA_INPUT, VA_DISCRETE, offsetof(ModelData, tick), 1 },
    { "count", VR_COUNT, TY_INT32, CA_OUTPUT, VA_DISCRETE, offsetof(ModelData, count), 1 },
    { "last_tick", VR_LAST, TY_FLOAT64, CA_OUTPUT, VA_DISCRETE, offsetof(ModelData, last), 1 },
};

static void clock_tick(Instance *m, unsigned clock_vr) {
    if (clock_vr != VR_TICK) return;
    m->d->count++;
    m->d->last = m->time;
}

const ModelInfo MODEL = {
    .vars = vars, .n_vars = sizeof vars / sizeof vars[0], .data_size = sizeof(ModelData),
    .cs_method = CS_EULER, .cs_step = 1.0, .clock_tick = clock_tick,
};
