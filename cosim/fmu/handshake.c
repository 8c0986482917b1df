/* Command/acknowledge handshake between two processes over shared memory (Linux futex).
 *
 * Compiled on first use by cosim/handshake.py with the system C compiler; see the
 * docstring there for the protocol. Only the words below are touched here.
 *
 * Why it cannot lose a wake-up: a waiter announces itself (its `sleeping` flag, a
 * sequentially consistent store) before it loads the word for the last time, and the
 * poster stores the word (sequentially consistent) before it loads the flag. In the
 * single total order of these four operations either the waiter sees the new word
 * (and does not sleep) or the poster sees the flag (and calls FUTEX_WAKE). FUTEX_WAIT
 * itself compares the word with the value the waiter last saw and enqueues the waiter
 * atomically with respect to FUTEX_WAKE, so a post between the waiter's last load and
 * its sleep makes FUTEX_WAIT return at once (EAGAIN). Data written before a post
 * (inputs, outputs, status) is published by it: the store is a release, the waiter's
 * load an acquire.
 *
 * The functions are called through ctypes.PyDLL, with the GIL held: the spin keeps it
 * (at most the spin budget, ~50 us), the futex sleep releases it (other Python threads of
 * the process, e.g. the stderr relay of an isolated FMU, run meanwhile). Both calls are
 * part of CPython's stable ABI; the symbols come from the interpreter that loads us.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <limits.h>
#include <stdint.h>
#include <time.h>
#include <unistd.h>
#include <linux/futex.h>
#include <sys/syscall.h>

#define API __attribute__((visibility("default")))

void *PyEval_SaveThread(void);           /* CPython: release the GIL */
void PyEval_RestoreThread(void *tstate); /* CPython: take it back */

/* The first two cache lines of the shared block (int64 words; each side writes only its
 * own line: a line written by one process and polled by the other moves once per post). */
typedef struct {
    int64_t word;        /* command (parent) or acknowledged command (worker) */
    int64_t sleeping;    /* 1 while this side waits on the *other* side's word */
    int64_t spin_max_ns; /* spin budget before sleeping, when spinning pays */
    int64_t spin_ns;     /* current (adaptive) spin budget */
    int64_t last_sleep;  /* own word at the last sleep (command numbers step by 16) */
    int64_t n_sleeps;    /* waits that did not end within the spin */
    int64_t n_blocked;   /* of them: blocked in FUTEX_WAIT and woken */
    int64_t status;      /* worker only: status of the acknowledged command */
} side_t;

typedef struct {
    side_t parent;
    side_t worker;
} channel_t;

_Static_assert(sizeof(side_t) == 64, "one cache line per side");

static inline void cpu_relax(void) {
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#elif defined(__aarch64__)
    __asm__ __volatile__("yield");
#endif
}

/* FUTEX_WAIT/WAKE work on 32 bits: the low half of the 64-bit word. Command numbers
 * step by 16 and at most one is outstanding, so the low half changes at every post. */
static inline uint32_t *futex_addr(int64_t *word) {
#if __BYTE_ORDER__ == __ORDER_BIG_ENDIAN__
    return (uint32_t *)word + 1;
#else
    return (uint32_t *)word;
#endif
}

static int64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

static void post(int64_t *word, int64_t value, int64_t *peer_sleeping) {
    __atomic_store_n(word, value, __ATOMIC_SEQ_CST);
    if (__atomic_load_n(peer_sleeping, __ATOMIC_SEQ_CST))
        syscall(SYS_futex, futex_addr(word), FUTEX_WAKE, INT_MAX, NULL, NULL, 0);
}

/* Adaptive spin (per side): keep the full budget while sleeps are rare (none in the last
 * 16 commands), halve it when they come often (the peer is slower than the spin, or not
 * running: a busy machine), and probe the full budget again every 256 sleeps at zero. */
static void adapt(side_t *me) {
    me->n_sleeps++;
    if (me->word - me->last_sleep >= (16 << 4))
        me->spin_ns = me->spin_max_ns;
    else if (me->spin_ns >= 1000)
        me->spin_ns >>= 1;
    else if (me->spin_ns)
        me->spin_ns = 0;
    else if (me->n_sleeps % 256 == 0)
        me->spin_ns = me->spin_max_ns;
    me->last_sleep = me->word;
}

/* Wait until *word != old. Returns 1 if it changed within the spin, 2 if after sleeping,
 * 0 if timeout_ms (< 0: none) passed first. spin_ns < 0: a continued wait (no spin, and
 * not counted again). */
static int wait_change(int64_t *word, int64_t old, side_t *me, int64_t spin_ns, int timeout_ms) {
    if (spin_ns > 0) {
        int64_t end = now_ns() + spin_ns;
        for (unsigned k = 1;; ++k) {
            if (__atomic_load_n(word, __ATOMIC_ACQUIRE) != old)
                return 1;
            cpu_relax();
            if ((k & 63) == 0 && now_ns() > end)
                break;
        }
    } else if (__atomic_load_n(word, __ATOMIC_ACQUIRE) != old) {
        return 1;
    }
    if (spin_ns >= 0)
        adapt(me);
    int64_t deadline = timeout_ms < 0 ? 0 : now_ns() + (int64_t)timeout_ms * 1000000;
    int result = 2;
    void *gil = PyEval_SaveThread();
    __atomic_store_n(&me->sleeping, 1, __ATOMIC_SEQ_CST);
    while (__atomic_load_n(word, __ATOMIC_SEQ_CST) == old) {
        struct timespec ts, *tsp = NULL;
        if (timeout_ms >= 0) {
            int64_t left = deadline - now_ns();
            if (left <= 0) {
                result = 0;
                break;
            }
            ts.tv_sec = left / 1000000000;
            ts.tv_nsec = left % 1000000000;
            tsp = &ts;
        }
        /* returns at once (EAGAIN) if the word no longer holds `old` */
        if (syscall(SYS_futex, futex_addr(word), FUTEX_WAIT, (uint32_t)old, tsp, NULL, 0) == 0)
            me->n_blocked++;
    }
    __atomic_store_n(&me->sleeping, 0, __ATOMIC_RELAXED);
    PyEval_RestoreThread(gil);
    if (result == 0 && __atomic_load_n(word, __ATOMIC_ACQUIRE) != old)
        result = 2; /* posted just as the time ran out */
    return result;
}

/* ---- parent ---------------------------------------------------------------------------- */

/* The next command word: sequence number + 1, `code` in the low 4 bits. */
static inline int64_t next_cmd(channel_t *c, int code) {
    return (c->parent.word | 15) + 1 + (code & 15);
}

/* Post the next command with `code` (wakes the worker if it sleeps); returns its word. */
API int64_t cosim_hs_post(channel_t *c, int code) {
    int64_t cmd = next_cmd(c, code);
    post(&c->parent.word, cmd, &c->worker.sleeping);
    return cmd;
}

/* Wait for the acknowledgement of the posted command, spinning up to spin_ns first (< 0:
 * a continued wait): 1 (within the spin), 2 (after sleeping) or 0 (timeout_ms, < 0:
 * none, passed first). */
static int wait_ack(channel_t *c, int64_t spin_ns, int timeout_ms) {
    int64_t cmd = c->parent.word, ack;
    int r = 1;
    while ((ack = __atomic_load_n(&c->worker.word, __ATOMIC_ACQUIRE)) != cmd) {
        r = wait_change(&c->worker.word, ack, &c->parent, spin_ns, timeout_ms);
        if (r == 0)
            return 0;
        spin_ns = -1;
    }
    return r;
}

/* Post the next command with `code` and wait for its acknowledgement with the parent's
 * adaptive spin: 1 when acknowledged with status 0, 3 with another status, 0 when
 * timeout_ms passed first (then go on with cosim_hs_wait_ack). */
API int cosim_hs_call(channel_t *c, int code, int timeout_ms) {
    post(&c->parent.word, next_cmd(c, code), &c->worker.sleeping);
    if (wait_ack(c, c->parent.spin_ns, timeout_ms) == 0)
        return 0;
    return c->worker.status ? 3 : 1;
}

/* Go on waiting (no spin) for the acknowledgement of the posted command: 2 when it came,
 * 0 when timeout_ms passed first. */
API int cosim_hs_wait_ack(channel_t *c, int timeout_ms) {
    return wait_ack(c, -1, timeout_ms) ? 2 : 0;
}

/* ---- worker ---------------------------------------------------------------------------- */

/* Wait for a command not yet acknowledged; returns its word, or the last acknowledged
 * one when timeout_ms passed first. */
API int64_t cosim_hs_next(channel_t *c, int timeout_ms) {
    wait_change(&c->parent.word, c->worker.word, &c->worker, c->worker.spin_ns, timeout_ms);
    return __atomic_load_n(&c->parent.word, __ATOMIC_ACQUIRE);
}

/* Acknowledge the current command with `status` (wakes the parent if it sleeps). The
 * parent posts no command before the previous one is acknowledged, so the current one
 * is the command word as it is now. */
API void cosim_hs_ack(channel_t *c, int status) {
    c->worker.status = status; /* published by the release of the post */
    post(&c->worker.word, __atomic_load_n(&c->parent.word, __ATOMIC_ACQUIRE), &c->parent.sleeping);
}

/* cosim_hs_ack, then cosim_hs_next: one call per fast command. */
API int64_t cosim_hs_ack_next(channel_t *c, int status, int timeout_ms) {
    cosim_hs_ack(c, status);
    return cosim_hs_next(c, timeout_ms);
}
