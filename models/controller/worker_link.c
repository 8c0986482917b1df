/* See worker_link.h. Linux: memfd_create, posix_spawn, process-shared semaphores. */
#define _GNU_SOURCE
#include "worker_link.h"
#include "controller_vars.h"

#include <errno.h>
#include <fcntl.h>
#include <semaphore.h>
#include <signal.h>
#include <spawn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

extern char **environ;

/* the semaphores must fit the slots the Python side leaves for them */
typedef char sem_slot_fits[(sizeof(sem_t) <= SHM_SEM_SLOT) ? 1 : -1];

#define POLL_SLICE_NS 20000000L /* how often a wait checks that the worker lives: 20 ms */
/* Spin on the reply before sleeping: a step of the Python stack answers within some
 * 10 us, while waking a sleeping thread costs 50-100 us on an idle machine (deep
 * C-states); a longer wait (worker start, a slow host) sleeps as before. */
#define SPIN_S 100e-6
#define WORKER_FD 3             /* the block's descriptor number in the worker */

static sem_t *sem_at(worker_link *w, size_t off) { return (sem_t *)(void *)(w->shm + off); }
double *link_values(worker_link *w) { return (double *)(void *)(w->shm + SHM_OFF_VALUES); }
int *link_int(worker_link *w, size_t off) { return (int *)(void *)(w->shm + off); }
double *link_double(worker_link *w, size_t off) { return (double *)(void *)(w->shm + off); }
char *link_text(worker_link *w, size_t off) { return (char *)(w->shm + off); }

static double monotonic_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void describe_exit(int st, pid_t pid, char *msg, size_t n) {
    if (WIFSIGNALED(st))
        snprintf(msg, n, "the controller's Python worker (pid %d) was killed by signal %d (%s)",
                 (int)pid, WTERMSIG(st), strsignal(WTERMSIG(st)));
    else
        snprintf(msg, n, "the controller's Python worker (pid %d) exited with status %d",
                 (int)pid, WEXITSTATUS(st));
}

/* Has the worker ended? Reaps it and describes how, if so. */
static int worker_ended(worker_link *w, char *msg, size_t n) {
    int st = 0;
    pid_t r = waitpid(w->pid, &st, WNOHANG);
    if (r == w->pid) {
        describe_exit(st, w->pid, msg, n);
        w->alive = 0;
        return 1;
    }
    if (r < 0 && errno == ECHILD && kill(w->pid, 0) != 0) { /* reaped by the host (SIGCHLD ignored) */
        snprintf(msg, n, "the controller's Python worker (pid %d) has ended", (int)w->pid);
        w->alive = 0;
        return 1;
    }
    return 0;
}

static void kill_and_reap(worker_link *w) {
    if (w->alive) {
        kill(w->pid, SIGKILL);
        while (waitpid(w->pid, NULL, 0) < 0 && errno == EINTR) {
        }
        w->alive = 0;
    }
}

/* Wait for the worker's reply: LINK_OK when it came, LINK_DEAD when the worker ended or
 * did not answer within timeout_s (then it is killed). */
static int wait_reply(worker_link *w, double timeout_s, char *msg, size_t n) {
    sem_t *ack = sem_at(w, SHM_OFF_ACK);
    const double now = monotonic_s(), deadline = now + timeout_s, spin_end = now + SPIN_S;
    do {
        if (sem_trywait(ack) == 0)
            return LINK_OK;
    } while (monotonic_s() < spin_end);
    for (;;) {
        struct timespec slice;
        clock_gettime(CLOCK_REALTIME, &slice); /* sem_timedwait takes a CLOCK_REALTIME deadline */
        slice.tv_nsec += POLL_SLICE_NS;
        if (slice.tv_nsec >= 1000000000L) {
            slice.tv_sec += 1;
            slice.tv_nsec -= 1000000000L;
        }
        if (sem_timedwait(ack, &slice) == 0)
            return LINK_OK;
        if (errno == EINTR)
            continue;
        if (errno != ETIMEDOUT) {
            snprintf(msg, n, "waiting for the controller's Python worker failed: %s", strerror(errno));
            kill_and_reap(w);
            return LINK_DEAD;
        }
        if (worker_ended(w, msg, n))
            /* it may have answered just before it ended (e.g. the HELLO of a worker
             * that lacks numpy): the answer counts */
            return sem_trywait(ack) == 0 ? LINK_OK : LINK_DEAD;
        if (monotonic_s() > deadline) {
            kill_and_reap(w);
            snprintf(msg, n, "the controller's Python worker (pid %d) did not answer within %g s "
                     "(parameter worker_timeout); it was stopped", (int)w->pid, timeout_s);
            return LINK_DEAD;
        }
    }
}

static int reply_status(worker_link *w, char *msg, size_t n) {
    snprintf(msg, n, "%s", link_text(w, SHM_OFF_MSG));
    return *link_int(w, SHM_OFF_STATUS);
}

/* The worker's environment: the host's, without variables that would point its
 * interpreter at another Python installation, and with PYTHONPATH = the resources. */
static char **worker_environment(char *pythonpath_entry) {
    static const char *const dropped[] = {"PYTHONHOME=", "PYTHONPATH=", "PYTHONSTARTUP=",
                                          "PYTHONEXECUTABLE=", "PYTHONINSPECT=", NULL};
    size_t count = 0, k = 0, i;
    char **env;
    while (environ && environ[count])
        count++;
    env = (char **)calloc(count + 2, sizeof(char *));
    if (!env)
        return NULL;
    for (i = 0; i < count; i++) {
        int keep = 1;
        const char *const *d;
        for (d = dropped; *d; d++)
            if (strncmp(environ[i], *d, strlen(*d)) == 0)
                keep = 0;
        if (keep)
            env[k++] = environ[i];
    }
    env[k] = pythonpath_entry;
    return env;
}

static int spawn_worker(worker_link *w, int fd, const char *interpreter, const char *pythonpath,
                        char *msg, size_t n) {
    posix_spawn_file_actions_t fa;
    posix_spawnattr_t attr;
    sigset_t none, defaults;
    char fd_arg[16];
    char *argv[5];
    char *launcher = (char *)malloc(strlen(pythonpath) + sizeof(CTRL_WORKER_LAUNCHER) + 1);
    char *pp = (char *)malloc(strlen(pythonpath) + sizeof("PYTHONPATH="));
    char **env = pp ? worker_environment(pp) : NULL;
    int rc;
    if (!env || !launcher) {
        free(pp);
        free(env);
        free(launcher);
        snprintf(msg, n, "out of memory");
        return -1;
    }
    sprintf(pp, "PYTHONPATH=%s", pythonpath);
    sprintf(launcher, "%s/%s", pythonpath, CTRL_WORKER_LAUNCHER);
    snprintf(fd_arg, sizeof fd_arg, "%d", WORKER_FD);
    argv[0] = (char *)interpreter;
    argv[1] = (char *)"-B"; /* no bytecode written into the (possibly read-only) resources */
    /* a script in the resources: its folder, not the working directory, is sys.path[0]
     * (what -P does, which Python 3.10 lacks), so the bundled cosim is imported */
    argv[2] = launcher;
    argv[3] = fd_arg;
    argv[4] = NULL;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_adddup2(&fa, fd, WORKER_FD); /* dup2 clears close-on-exec */
    posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_adddup2(&fa, 2, 1); /* the host's stdout may be its data */
#if defined(__GLIBC__) && (__GLIBC__ > 2 || (__GLIBC__ == 2 && __GLIBC_MINOR__ >= 34))
    /* the worker keeps none of the host's files, pipes or sockets open */
    posix_spawn_file_actions_addclosefrom_np(&fa, WORKER_FD + 1);
#endif
    posix_spawnattr_init(&attr);
    /* own process group: a Ctrl-C meant for the host does not kill the worker under it;
     * signals blocked or ignored by the host are not inherited */
    sigemptyset(&none);
    sigemptyset(&defaults);
    sigaddset(&defaults, SIGINT);
    sigaddset(&defaults, SIGTERM);
    sigaddset(&defaults, SIGPIPE);
    sigaddset(&defaults, SIGCHLD);
    sigaddset(&defaults, SIGHUP);
    posix_spawnattr_setpgroup(&attr, 0);
    posix_spawnattr_setsigmask(&attr, &none);
    posix_spawnattr_setsigdefault(&attr, &defaults);
    posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETPGROUP | POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);
    rc = posix_spawnp(&w->pid, interpreter, &fa, &attr, argv, env);
    posix_spawn_file_actions_destroy(&fa);
    posix_spawnattr_destroy(&attr);
    free(pp);
    free(env);
    free(launcher);
    if (rc != 0) {
        snprintf(msg, n, "cannot start the Python interpreter %s: %s", interpreter, strerror(rc));
        w->pid = 0;
        return -1;
    }
    w->alive = 1;
    return 0;
}

int link_start(worker_link *w, const char *interpreter, const char *pythonpath, double timeout_s,
               char *msg, size_t n) {
    int fd, rc;
    void *p;
    memset(w, 0, sizeof *w);
    fd = memfd_create("cosim-controller", MFD_CLOEXEC);
    if (fd < 0) {
        snprintf(msg, n, "memfd_create failed: %s", strerror(errno));
        return LINK_DEAD;
    }
    if (fd == WORKER_FD) { /* dup2(3, 3) would keep close-on-exec: move it */
        int moved = fcntl(fd, F_DUPFD_CLOEXEC, WORKER_FD + 1);
        close(fd);
        fd = moved;
    }
    if (fd < 0 || ftruncate(fd, SHM_SIZE) != 0) {
        snprintf(msg, n, "cannot size the shared memory block: %s", strerror(errno));
        if (fd >= 0)
            close(fd);
        return LINK_DEAD;
    }
    p = mmap(NULL, SHM_SIZE, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
    if (p == MAP_FAILED) {
        snprintf(msg, n, "cannot map the shared memory block: %s", strerror(errno));
        close(fd);
        return LINK_DEAD;
    }
    w->shm = (unsigned char *)p;
    *(unsigned *)(void *)(w->shm + SHM_OFF_MAGIC) = SHM_MAGIC;
    *link_int(w, SHM_OFF_CMD) = CMD_HELLO; /* the worker's first reply, unasked */
    if (sem_init(sem_at(w, SHM_OFF_REQ), 1, 0) != 0 || sem_init(sem_at(w, SHM_OFF_ACK), 1, 0) != 0) {
        snprintf(msg, n, "sem_init failed: %s", strerror(errno));
        close(fd);
        link_stop(w);
        return LINK_DEAD;
    }
    rc = spawn_worker(w, fd, interpreter, pythonpath, msg, n);
    close(fd); /* the mapping and the worker's copy keep the block */
    if (rc != 0) {
        link_stop(w);
        return LINK_DEAD;
    }
    rc = wait_reply(w, timeout_s, msg, n);
    if (rc != LINK_OK) {
        char why[512];
        snprintf(why, sizeof why, "%s", msg);
        snprintf(msg, n, "%s before it was ready (is %s a Python >= 3.10 interpreter?)", why, interpreter);
        return LINK_DEAD;
    }
    return reply_status(w, msg, n);
}

int link_call(worker_link *w, int cmd, double timeout_s, char *msg, size_t n) {
    int rc;
    if (!w->alive) {
        snprintf(msg, n, "the controller's Python worker is not running (see the earlier message); "
                 "reset or free the instance");
        return LINK_DEAD;
    }
    *link_int(w, SHM_OFF_CMD) = cmd;
    link_text(w, SHM_OFF_MSG)[0] = '\0';
    sem_post(sem_at(w, SHM_OFF_REQ));
    rc = wait_reply(w, timeout_s, msg, n);
    return rc == LINK_OK ? reply_status(w, msg, n) : rc;
}

void link_stop(worker_link *w) {
    if (w->alive) {
        char msg[256];
        *link_int(w, SHM_OFF_CMD) = CMD_QUIT;
        sem_post(sem_at(w, SHM_OFF_REQ));
        if (wait_reply(w, 2.0, msg, sizeof msg) == LINK_OK) {
            const double deadline = monotonic_s() + 2.0; /* it leaves right after the reply */
            while (!worker_ended(w, msg, sizeof msg) && monotonic_s() < deadline) {
                struct timespec ms = {0, 1000000L};
                nanosleep(&ms, NULL);
            }
        }
        kill_and_reap(w);
    }
    if (w->shm) {
        sem_destroy(sem_at(w, SHM_OFF_REQ));
        sem_destroy(sem_at(w, SHM_OFF_ACK));
        munmap(w->shm, SHM_SIZE);
        w->shm = NULL;
    }
    w->pid = 0;
}
