/* Stair: an Int32 counter that starts at 1 and steps up by one at every whole second
 * (time events); when it reaches 10, at t = 9 s, the model ends the simulation
 * (early termination: FMI 2 Co-Simulation returns Discard with fmi2Terminated, FMI 3
 * sets terminateSimulation, Model Exchange sets terminateSimulation in the event update). */
#include <math.h>
#include <stddef.h>

#include "testmodel.h"

#define LAST_COUNT 10 /* reached at t = 9 s from counter = 1 at t = 0 */

enum { VR_TIME, VR_COUNTER };

struct ModelData {
    int32_t counter;
};

static const VarInfo vars[] = {
    { "time", VR_TIME, TY_FLOAT64, CA_INDEPENDENT, VA_CONTINUOUS, 0, 1 },
    { "counter", VR_COUNTER, TY_INT32, CA_OUTPUT, VA_DISCRETE, offsetof(ModelData, counter), 1 },
};

static void start(ModelData *d) { d->counter = 1; }

static Status initialize(Instance *m) {
    m->ev.next_time_defined = true;
    m->ev.next_time = floor(m->time) + 1.0;
    return ST_OK;
}

static void event(Instance *m) {
    /* the importer sets the time to nextEventTime; allow for its rounding */
    if (!m->ev.next_time_defined || m->time < m->ev.next_time - 1e-12 * fmax(1.0, m->ev.next_time)) return;
    m->d->counter++;
    m->ev.next_time += 1.0;
    if (m->d->counter >= LAST_COUNT) {
        m->ev.terminate = true;
        m->ev.next_time_defined = false;
        log_message(m, ST_OK, "Stair: counter %d at t = %g s: the simulation ends", m->d->counter, m->time);
    }
}

const ModelInfo MODEL = {
    .vars = vars, .n_vars = sizeof vars / sizeof vars[0], .data_size = sizeof(ModelData),
    .n_states = 0, .n_event_indicators = 0, .cs_method = CS_EULER, .cs_step = 1.0,
    .start = start, .initialize = initialize, .event = event,
};
