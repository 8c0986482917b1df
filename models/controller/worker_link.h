/* The controller FMU's link to its Python worker process: start, call, stop.
 *
 * One shared memory block (memfd, inherited by the worker as fd 3) holds two
 * process-shared POSIX semaphores and the data slots (layout: controller_vars.h,
 * generated from cosim/exchange/controller_worker.py). Every wait is bounded and
 * checks, every 20 ms, whether the worker is still alive (waitpid), so a worker that
 * dies or hangs gives an error, never a hang of the host. */
#ifndef WORKER_LINK_H
#define WORKER_LINK_H

#include <stddef.h>
#include <sys/types.h>

enum { LINK_OK = 0, LINK_WARNING = 1, LINK_ERROR = 3, LINK_DEAD = -1 };

typedef struct {
    pid_t pid;            /* 0: no worker */
    int alive;
    unsigned char *shm;   /* the shared block, NULL when not mapped */
} worker_link;

/* Start `interpreter -B <pythonpath>/CTRL_WORKER_LAUNCHER 3` (the launcher runs
 * cosim.exchange.controller_worker) with PYTHONPATH = `pythonpath` (the FMU's resources)
 * and wait up to `timeout_s` for its first reply (HELLO). Returns LINK_OK or
 * LINK_WARNING (hello text in `msg`), LINK_ERROR (the worker's reason in `msg`) or
 * LINK_DEAD. */
int link_start(worker_link *w, const char *interpreter, const char *pythonpath,
               double timeout_s, char *msg, size_t msg_len);

/* Post command `cmd` (data already in the block) and wait up to `timeout_s` for the
 * reply. Returns the worker's status (LINK_OK/WARNING/ERROR, its message in `msg`) or
 * LINK_DEAD when the worker has died or timed out (then it is killed and reaped; the
 * reason is in `msg`). */
int link_call(worker_link *w, int cmd, double timeout_s, char *msg, size_t msg_len);

/* Ask the worker to quit, wait briefly, kill it if needed, reap it, unmap the block. */
void link_stop(worker_link *w);

/* Typed views on the block */
double *link_values(worker_link *w);
int *link_int(worker_link *w, size_t offset);
double *link_double(worker_link *w, size_t offset);
char *link_text(worker_link *w, size_t offset);

#endif
