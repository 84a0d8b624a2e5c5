/*
 * The isolation host's fast step path: a shared-memory channel between the parent
 * (orchestrator/hosting/fmi/host.py) and the child that runs the FMU (orchestrator/hosting/fmi/host_child.py).
 *
 * One region, mapped by both processes, holds a request slot written by the parent (a
 * sequence number, the operation, t and h, which bound inputs follow and their values)
 * and a reply slot written by the child (the acknowledged sequence number, how the
 * request ended, the bound outputs as doubles). The child's loop (wmr_ipc_serve) spins on
 * the request sequence for a bounded time after each request and then sleeps on a futex
 * (a "doorbell" word the parent bumps), so an idle child costs no CPU; the parent posts
 * a request (wmr_ipc_post) and waits for it (wmr_ipc_collect, wmr_ipc_wait): it spins,
 * then sleeps on the acknowledgement word in slices so that it notices a dead child (its
 * end of the reply pipe hangs up) and returns to Python in time for a stop request. Each
 * side rings the other's doorbell only when that side said it sleeps: "I sleep" is
 * stored and then the condition re-checked, with sequentially consistent atomics, so
 * that one of the two always sees the other (a Dekker-style handshake; the futex
 * re-checks the word itself, so no wake is lost).
 * Spinning adapts (wmr_spin): it yields the CPU after a few pauses, and a side whose spins
 * stop paying (they run out, or see the answer late because the scheduler took the
 * spinner off its CPU, as on a machine with more work than cores) sleeps at once for a
 * while. Where the two run adapts as well (wmr_place): while the parent keeps sleeping
 * all the same, its thread and the child share one CPU and neither spins.
 *
 * Anything but a plain success (a status above Warning, a Discard, FMI 3's terminate or
 * early return, a failed set or get) is left to Python in the child, which answers on the
 * pipe as before and then acknowledges with "the reply is on the pipe". Pipe messages
 * (calls that are not a step) are counted in the region: the child's loop returns to
 * Python when the parent has sent more than the child has read.
 *
 * The child may run hostile native code: the parent trusts nothing in the region but
 * numbers. It keeps its own sequence number, accepts only the previous or the current one
 * as an acknowledgement and only the two known reply codes, and reads exactly as many
 * outputs as it bound.
 *
 * Linux only (futex). Compiled on first use by orchestrator/hosting/fmi/native.py; without a C
 * compiler the isolation host uses the pipe for every call instead.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <limits.h>
#include <linux/futex.h>
#include <poll.h>
#include <sched.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

/* Operations of a request. */
#define OP_STEP 1
#define OP_READ 2
/* Or'ed into a posted operation by the batch stepper when other FMUs step meanwhile. */
#define OP_SHARED 0x100
/* Reply codes in the region. */
#define CODE_DONE 1 /* plain success, outputs in the slot */
#define CODE_PIPE 2 /* the reply (an outcome or an error) is on the pipe */
/* What the parent's wait returns. */
#define WAIT_PENDING 0
#define WAIT_DONE 1
#define WAIT_PIPE 2
#define WAIT_DEAD -1
#define WAIT_BAD -2
/* What the child's loop returns. */
#define SERVE_PIPE 1 /* pipe messages to read (or the parent went away) */
#define SERVE_ODD 2  /* a request not simply done: Python answers it, then wmr_ipc_ack */
#define SERVE_REQ 3  /* passive mode: a request for Python to answer */
#define SERVE_INTR 4 /* a signal arrived: let Python run its handlers */
/* Stages of an odd request (wmr_child.stage). */
#define STAGE_BAD 1  /* malformed request */
#define STAGE_SET 2  /* setting the inputs failed */
#define STAGE_STEP 3 /* doStep did not simply succeed */
#define STAGE_GET 4  /* getting the outputs failed */

#define WARNING 1
/* Longest futex sleep of the parent (ns): how late a dead child is noticed. */
#define PARENT_SLICE_NS 10000000L
/* Longest futex sleep of the child (ns): how late it notices its parent is gone. */
#define CHILD_SLICE_NS 100000000L

#define LOAD(p) __atomic_load_n((p), __ATOMIC_SEQ_CST)
#define STORE(p, v) __atomic_store_n((p), (v), __ATOMIC_SEQ_CST)

typedef int (*do_step2_fn)(void *, double, double, int);
typedef int (*get2_fn)(void *, const unsigned int *, size_t, void *);
typedef int (*do_step3_fn)(void *, double, double, bool, bool *, bool *, bool *, double *);
typedef int (*get3_fn)(void *, const unsigned int *, size_t, void *, size_t);
typedef int (*set2_fn)(void *, const unsigned int *, size_t, const double *);
typedef int (*set3_fn)(void *, const unsigned int *, size_t, const double *, size_t);

/* The region's head; the inputs follow it, then the outputs (offsets fixed by Python). */
typedef struct {
    /* written by the parent */
    uint32_t req;           /* sequence number of the last request */
    uint32_t pipe;          /* pipe messages sent since the channel opened */
    uint32_t bell;          /* bumped with each of the two above; the child sleeps on it */
    uint32_t parent_asleep; /* the parent sleeps on ack */
    uint32_t op;
    int32_t in_key;         /* input binding whose values are in the slot (0: none) */
    uint32_t n_in;
    uint32_t together;      /* 1 while the two share one CPU (wmr_place): no spinning */
    double t, h;
    double posted;          /* CLOCK_MONOTONIC (s) when the request was posted */
    char pad1[64 - 56];
    /* written by the child */
    uint32_t ack;           /* sequence number of the last request answered */
    uint32_t code;          /* how it was answered */
    uint32_t child_asleep;  /* the child sleeps on bell */
    uint32_t pad2;
    double answered;        /* CLOCK_MONOTONIC (s) when it was answered */
    uint64_t counts[4];     /* the child's wait counts (spun, late, slept, wake_ns; reports) */
    char pad3[64 - 56];
} wmr_ipc_head;

/* Adaptive spinning, one per side, in the process's own memory. Spinning pays when the
 * other side answers within the spin and both run on CPUs of their own; on a loaded
 * machine it costs instead: the spinner holds a CPU the other side may be waiting for,
 * and a spinner the scheduler took off the CPU sees the answer late (the lag between
 * the other side's time stamp and the moment it saw it says so), whereas a sleeper is
 * woken at once. So after a miss the side sleeps at once for `backoff` waits, a number
 * that doubles with each miss in a row and is reset by a prompt answer. An answer seen
 * late is a miss; a spin that ran out is one only after `runouts_max` in a row: one
 * long wait among short ones (a controller's sample every few plant steps) says
 * nothing about the next, and skipping the next spins would make the short waits
 * that follow pay a sleep and a wake-up each. */
typedef struct {
    double spin_s;     /* longest spin (s) */
    double late_s;     /* an answer seen later than this after its time stamp (s) is late:
                        * a spinner on its CPU sees it at once */
    uint32_t pauses;   /* spin turns per yield of the CPU (a pause instruction at the others) */
    uint32_t skip;     /* waits left without spinning */
    uint32_t backoff;  /* waits to skip after the next miss */
    uint32_t backoff_max;
    uint32_t runouts;     /* spins in a row that ran out */
    uint32_t runouts_max; /* spins in a row that may run out before one counts as a miss */
    uint64_t spun;     /* answers seen while spinning */
    uint64_t late;     /* of them, seen late (the spinner had been descheduled) */
    uint64_t slept;    /* answers that needed a sleep */
    uint64_t wake_ns;  /* their wake-ups summed: from the other side's time stamp to the
                        * moment this side ran again (ns); what a sleep costs here */
} wmr_spin;

/* Value types of the outputs a reply carries (each one exact in a double). */
#define T_F64 1
#define T_F32 2
#define T_I8 3
#define T_U8 4
#define T_I16 5
#define T_U16 6
#define T_I32 7
#define T_U32 8
#define T_BOOL_INT 9 /* fmi2Boolean */
#define T_BOOL 10    /* fmi3Boolean */

/* One group of outputs of one type: its getter, value references, number of values, and
 * a buffer of its C type (the values are converted to doubles into the reply slot). */
typedef struct {
    void *get;
    const unsigned int *vr;
    size_t nvr;
    size_t n;
    int type;
    void *buf;
} wmr_output;

/* One input binding of the child: the value references and the number of values. */
typedef struct {
    const unsigned int *vr;
    size_t nvr;
    size_t n;
    int ok; /* one group of 64-bit reals */
} wmr_input;

/* The child's side: the FMU's functions and bindings, and the request being served. */
typedef struct {
    void *comp;
    void *do_step;
    void *set;            /* sets an input binding's 64-bit reals */
    const wmr_output *outs;
    size_t n_outs;        /* groups of outputs (in the order of the values) */
    const wmr_input *ins; /* indexed by binding key - 1 */
    size_t n_ins;
    size_t in_cap;        /* values the input slot holds */
    int fmi;              /* 2 or 3 */
    int req_fd;           /* the request pipe: hung up when the parent is gone */
    int passive;          /* 1: hand every request to Python */
    uint32_t consumed;    /* pipe messages Python has read */
    wmr_spin spin;        /* how long to spin for the next request before sleeping */
    /* the request being served (out) */
    uint32_t seq;
    uint32_t op;
    int32_t in_key;
    uint32_t n_in;
    double t, h;
    int stage;
    int status;
    int group;            /* the output group whose get failed */
    /* FMI 3 doStep results, kept from call to call as the Python path keeps its ctypes */
    bool event, terminate, early;
    double last;
} wmr_child;

static double now_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* One spin iteration (the k-th): a pause instruction, and at every `pauses`-th turn the
 * CPU is yielded, so that a spinner never keeps the other side (or anyone) from a CPU
 * for long: on a loaded machine the two processes may well share one. Not at every
 * turn: a loop of system calls on one core slowed the master's controller on the
 * other (docs/bench.md). */
static inline void relax(const wmr_spin *s, unsigned k) {
    if (s->pauses == 0 || k % s->pauses == 0) {
        sched_yield();
        return;
    }
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#elif defined(__aarch64__)
    __asm__ __volatile__("yield");
#endif
}

/* How long to spin now (s). */
static double spin_budget(wmr_spin *s) {
    if (s->skip > 0) {
        s->skip--;
        return 0.0;
    }
    return s->spin_s;
}

/* Spinning did not pay: skip it for a while, longer after each miss in a row. */
static void spin_missed(wmr_spin *s) {
    s->skip = s->backoff;
    s->backoff = s->backoff < s->backoff_max ? 2u * s->backoff : s->backoff_max;
}

/* A spin ran out before the other side's word changed. (Exported, like wmr_spin_result,
 * so that the tests can drive the policy without timing anything.) */
void wmr_spin_ran_out(wmr_spin *s) {
    if (++s->runouts >= s->runouts_max) {
        s->runouts = 0;
        spin_missed(s);
    }
}

/* A sleeper woke at `seen` to an answer stamped `stamp` (s; the stamp comes from the other
 * process, so only a lag of 0 to 1 s is counted). */
static void woke(wmr_spin *s, double stamp, double seen) {
    double lag = seen - stamp;
    if (lag >= 0.0 && lag < 1.0) s->wake_ns += (uint64_t)(lag * 1e9);
}

/* A spinner saw the other side's word at `seen`, stamped `stamp` (s). */
void wmr_spin_result(wmr_spin *s, double stamp, double seen) {
    s->spun++;
    if (seen - stamp > s->late_s) {
        s->late++;
        spin_missed(s);
    } else {
        s->backoff = 1u;
        s->runouts = 0;
    }
}

static int futex_wait(uint32_t *addr, uint32_t expected, long ns) {
    struct timespec ts = {ns / 1000000000L, ns % 1000000000L};
    if (syscall(SYS_futex, addr, FUTEX_WAIT, expected, &ts, NULL, 0) == 0) return 0;
    return errno;
}

static void futex_wake(uint32_t *addr) {
    syscall(SYS_futex, addr, FUTEX_WAKE, INT_MAX, NULL, NULL, 0);
}

/* -- mapping ---------------------------------------------------------------------------- */

/* Map `size` bytes of `fd` shared, read-write; NULL on failure. */
void *wmr_ipc_map(int fd, size_t size) {
    void *p = mmap(NULL, size, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
    return p == MAP_FAILED ? NULL : p;
}

int wmr_ipc_unmap(void *p, size_t size) { return munmap(p, size); }

size_t wmr_ipc_head_size(void) { return sizeof(wmr_ipc_head); }

size_t wmr_ipc_child_size(void) { return sizeof(wmr_child); }

size_t wmr_ipc_input_size(void) { return sizeof(wmr_input); }

size_t wmr_ipc_output_size(void) { return sizeof(wmr_output); }

size_t wmr_ipc_spin_size(void) { return sizeof(wmr_spin); }

size_t wmr_ipc_ack_offset(void) { return offsetof(wmr_ipc_head, ack); }

/* -- the parent's side ------------------------------------------------------------------ */

static void ring_child(wmr_ipc_head *r) {
    __atomic_add_fetch(&r->bell, 1, __ATOMIC_SEQ_CST);
    if (LOAD(&r->child_asleep)) futex_wake(&r->bell);
}

/* The parent has sent `count` pipe messages since the channel opened (called before the
 * message is written, so that a child that sees the count finds the bytes coming). */
void wmr_ipc_notify(wmr_ipc_head *r, uint32_t count) {
    STORE(&r->pipe, count);
    ring_child(r);
}

/* Has request `seq` been answered? WAIT_PENDING, WAIT_DONE, WAIT_PIPE or WAIT_BAD (an
 * acknowledgement or a code the protocol does not allow). */
static int answered(wmr_ipc_head *r, uint32_t seq) {
    uint32_t a = LOAD(&r->ack);
    if (a == seq) {
        uint32_t code = LOAD(&r->code);
        return code == CODE_DONE ? WAIT_DONE : code == CODE_PIPE ? WAIT_PIPE : WAIT_BAD;
    }
    return a == seq - 1u ? WAIT_PENDING : WAIT_BAD;
}

/* Wait for the answer to request `seq`: spin (up to sp->spin_s when `spin`), then sleep
 * in slices up to `wait_s` in all (s). WAIT_PENDING when the time is up (or a signal
 * arrived), WAIT_DEAD when the child's end of the reply pipe `reply_fd` hung up. */
int wmr_ipc_wait(wmr_ipc_head *r, wmr_spin *sp, uint32_t seq, int spin, double wait_s,
                 int reply_fd) {
    double start = now_s();
    double until = start + wait_s;
    int rc;
    if (spin) {
        double budget = spin_budget(sp);
        double spin_until = start + budget;
        unsigned k = 0;
        for (;;) {
            rc = answered(r, seq);
            if (rc != WAIT_PENDING) {
                if (k > 0) wmr_spin_result(sp, r->answered, now_s());
                return rc;
            }
            if (budget <= 0) break;
            ++k;
            if ((k & 15u) == 0 && now_s() >= spin_until) {
                wmr_spin_ran_out(sp);
                break;
            }
            relax(sp, k);
        }
    }
    sp->slept++;
    for (;;) {
        double left = until - now_s();
        if (left <= 0) return WAIT_PENDING;
        long ns = (long)(left * 1e9);
        if (ns > PARENT_SLICE_NS) ns = PARENT_SLICE_NS;
        if (ns < 1000) ns = 1000;
        STORE(&r->parent_asleep, 1u);
        rc = answered(r, seq);
        int e = 0;
        if (rc == WAIT_PENDING) e = futex_wait(&r->ack, seq - 1u, ns);
        STORE(&r->parent_asleep, 0u);
        rc = answered(r, seq);
        if (rc != WAIT_PENDING) {
            woke(sp, r->answered, now_s());
            return rc;
        }
        struct pollfd pfd = {reply_fd, POLLIN, 0};
        if (poll(&pfd, 1, 0) > 0 && (pfd.revents & (POLLHUP | POLLERR | POLLNVAL))) {
            rc = answered(r, seq);
            return rc != WAIT_PENDING ? rc : WAIT_DEAD;
        }
        if (e == EINTR) return WAIT_PENDING;
    }
}

/* The parent's end of one channel, in the parent's own memory (the child can spoil
 * nothing here): what posting a request and waiting for it need, so that one C call does
 * each, from Python or from the master's batch stepper (stepper.c), which posts the steps
 * of all its isolated FMUs before it steps the others and then collects the answers. */
typedef struct {
    wmr_ipc_head *r;        /* the region (NULL once it is unmapped) */
    wmr_spin *sp;           /* this side's spinning */
    const double *outputs;  /* the region's reply slot */
    uint32_t n_out;         /* outputs bound to the step */
    uint32_t seq;           /* the last request posted */
    int32_t in_key;         /* input binding whose values wait in the slot (0: none) */
    uint32_t n_in;
    double wait_s;          /* first wait (s) before the caller looks at timeouts, stops */
    double posted;          /* when the last request was posted (CLOCK_MONOTONIC, s) */
    uint64_t done;          /* requests answered in the region by wmr_ipc_collect */
    int reply_fd;           /* the parent's end of the reply pipe (see wmr_ipc_wait) */
    int pad;
    struct wmr_place *place; /* where the two processes run (NULL: left to the system) */
} wmr_ipc_link;

size_t wmr_ipc_link_size(void) { return sizeof(wmr_ipc_link); }

/* -- placement: one CPU for both while the channel sleeps anyway ------------------------ *
 * When spinning pays, the two ends run on CPUs of their own and a request costs little
 * more than the step. When it does not (the parent sleeps for a good part of the answers:
 * the machine is loaded, or a virtual machine's host is slow to run a woken virtual CPU),
 * each request costs two wake-ups of a sleeping process on another CPU, which on a
 * virtual machine can cost many times a step. Then the parent's thread and the child are
 * pinned to the CPU the parent runs on, and neither spins: a wake-up is a switch between
 * two processes on one CPU, several times cheaper there (docs/bench.md). "For a good
 * part": more than a quarter of the answers of two windows of `window` requests in a
 * row. After `hold_now` requests together they go apart again for one window, the
 * parent's spin policy starting afresh: if it still sleeps they go back together for
 * twice as long (up to `hold_max`), else the hold is `hold` again. Never while other
 * FMUs step beside this one (OP_SHARED: their steps would no longer overlap), and for
 * one channel of the process at a time. */
#define PLACE_OFF 0
#define PLACE_AUTO 1
#define PLACE_ALWAYS 2 /* together from the first request on (tests) */

typedef struct wmr_place {
    int32_t child;     /* the child's process id */
    int32_t tid;       /* the parent's thread pinned with it (0: apart) */
    uint32_t mode;     /* PLACE_OFF, PLACE_AUTO or PLACE_ALWAYS */
    uint32_t window;   /* requests apart before judging */
    uint32_t hold;     /* requests together before trying apart again, at first */
    uint32_t hold_max; /* ... at most */
    uint32_t hold_now; /* ... now */
    uint32_t left;     /* requests left in the current phase */
    uint32_t shared;   /* a request of this phase was posted beside other FMUs' steps */
    uint32_t streak;   /* windows in a row in which the parent slept for a good part */
    uint64_t slept0;   /* the parent's sleeps when the window began */
    uint64_t moves;    /* times the two went to one CPU */
    uint64_t together; /* requests answered while together */
    uint64_t self_mask[16];  /* the affinities before (cpu_set_t, 1024 CPUs) */
    uint64_t child_mask[16];
} wmr_place;

_Static_assert(sizeof(cpu_set_t) == 16 * sizeof(uint64_t), "cpu_set_t is 1024 bits");

size_t wmr_place_size(void) { return sizeof(wmr_place); }

/* The placement whose two processes share a CPU now (at most one per process). */
static wmr_place *together_now = NULL;

/* The calling thread's id (a system call the first time only). */
static pid_t this_thread(void) {
    static __thread pid_t tid = 0;
    if (tid == 0) tid = (pid_t)syscall(SYS_gettid);
    return tid;
}

/* Pin the calling thread and the child to the CPU the thread runs on; 1 when done. */
static int go_together(wmr_place *p, wmr_ipc_head *r) {
    wmr_place *none = NULL;
    if (!__atomic_compare_exchange_n(&together_now, &none, p, false, __ATOMIC_SEQ_CST,
                                     __ATOMIC_SEQ_CST))
        return 0;
    pid_t tid = this_thread();
    int cpu = sched_getcpu();
    cpu_set_t self, child, one;
    if (cpu < 0 || sched_getaffinity(tid, sizeof self, &self) != 0 ||
        sched_getaffinity(p->child, sizeof child, &child) != 0 || !CPU_ISSET(cpu, &child))
        goto fail;
    CPU_ZERO(&one);
    CPU_SET(cpu, &one);
    if (sched_setaffinity(p->child, sizeof one, &one) != 0) goto fail;
    if (sched_setaffinity(tid, sizeof one, &one) != 0) {
        sched_setaffinity(p->child, sizeof child, &child);
        goto fail;
    }
    memcpy(p->self_mask, &self, sizeof self);
    memcpy(p->child_mask, &child, sizeof child);
    p->tid = tid;
    p->moves++;
    STORE(&r->together, 1u);
    return 1;
fail:
    STORE(&together_now, NULL);
    return 0;
}

/* Give both their affinities back (the child's only when `child_alive`: a reaped
 * child's process id may belong to someone else by now); `r` (or NULL) hears of it. */
void wmr_place_apart(wmr_place *p, wmr_ipc_head *r, int child_alive) {
    if (p == NULL || p->tid == 0) return;
    if (r != NULL) STORE(&r->together, 0u);
    if (child_alive) sched_setaffinity(p->child, sizeof(cpu_set_t), (cpu_set_t *)p->child_mask);
    sched_setaffinity(p->tid, sizeof(cpu_set_t), (cpu_set_t *)p->self_mask);
    p->tid = 0;
    STORE(&together_now, NULL);
}

/* What wmr_place_next says to do. */
#define PLACE_STAY 0
#define PLACE_GO 1   /* go to one CPU (then `left` = `hold_now`, as place_after sets it) */
#define PLACE_BACK 2 /* go apart */

/* The placement policy without its system calls, after an answer: `slept`, the
 * parent's sleeps so far; `other_thread`, the answer was collected by another thread
 * than the pinned one. (Exported so that the tests can drive it.) */
int wmr_place_next(wmr_place *p, uint64_t slept, int other_thread) {
    if (p->mode == PLACE_OFF) return PLACE_STAY;
    if (p->tid != 0) {
        p->together++;
        /* apart when others step beside it, when another thread steps it now (the
         * pinned one may be busy elsewhere), or when the hold is over */
        if (!p->shared && !other_thread &&
            (p->mode != PLACE_AUTO || (p->left != 0 && --p->left != 0)))
            return PLACE_STAY;
        p->left = p->window;
        p->slept0 = slept;
        p->streak = p->shared ? 0u : 1u; /* then one more slow window sends them back */
        p->hold_now = p->hold_now < p->hold_max / 2u ? 2u * p->hold_now : p->hold_max;
        p->shared = 0;
        return PLACE_BACK;
    }
    if (p->left > 1) {
        p->left--;
        return PLACE_STAY;
    }
    if (!p->shared && 4u * (slept - p->slept0) > p->window) {
        p->streak++;
    } else {
        p->streak = 0;
        p->hold_now = p->hold;
    }
    int go = !p->shared && (p->mode == PLACE_ALWAYS || p->streak >= 2u);
    p->shared = 0;
    p->slept0 = slept;
    p->left = p->window;
    return go ? PLACE_GO : PLACE_STAY;
}

/* After each answer: move the two together or apart when the policy says so. */
static void place_after(wmr_ipc_link *l) {
    wmr_place *p = l->place;
    if (p == NULL || p->mode == PLACE_OFF || l->r == NULL) return;
    wmr_spin *sp = l->sp;
    int act = wmr_place_next(p, sp->slept, p->tid != 0 && p->tid != this_thread());
    if (act == PLACE_BACK) {
        wmr_place_apart(p, l->r, 1);
        sp->skip = 0; /* spinning gets a fresh chance */
        sp->backoff = 1u;
        sp->runouts = 0;
    } else if (act == PLACE_GO && go_together(p, l->r)) {
        p->left = p->mode == PLACE_ALWAYS ? 0u : p->hold_now;
    }
}

/* Post the next request: operation `op`, `t`, `h`, and the input binding waiting in the
 * slot, which is then no longer waiting. Nothing happens on a link whose region is gone
 * (wmr_ipc_collect then says the child is dead). */
void wmr_ipc_post(wmr_ipc_link *l, uint32_t op, double t, double h) {
    wmr_ipc_head *r = l->r;
    if (r == NULL) return;
    if (op & OP_SHARED) {
        op &= ~(uint32_t)OP_SHARED;
        if (l->place != NULL) l->place->shared = 1;
    }
    l->seq++;
    r->op = op;
    r->t = t;
    r->h = h;
    r->in_key = l->in_key;
    r->n_in = l->n_in;
    l->in_key = 0;
    l->n_in = 0;
    l->posted = now_s();
    r->posted = l->posted;
    STORE(&r->req, l->seq); /* after the fields above: the child reads them once it sees it */
    ring_child(r);
}

/* Wait for the last request posted, as wmr_ipc_wait (spinning first, up to l->wait_s in
 * all); when it is done, copy up to `n` outputs into `out` (if not NULL). */
int wmr_ipc_collect(wmr_ipc_link *l, double *out, size_t n) {
    if (l->r == NULL) return WAIT_DEAD;
    int apart = l->place == NULL || l->place->tid == 0;
    int rc = wmr_ipc_wait(l->r, l->sp, l->seq, apart, l->wait_s, l->reply_fd);
    if (rc == WAIT_DONE) {
        l->done++;
        if (out != NULL)
            memcpy(out, l->outputs, sizeof(double) * (n < l->n_out ? n : l->n_out));
        place_after(l);
    }
    return rc;
}

/* wmr_ipc_post, then wmr_ipc_collect without copying (Python reads the slot). */
int wmr_ipc_request(wmr_ipc_link *l, uint32_t op, double t, double h) {
    wmr_ipc_post(l, op, t, h);
    return wmr_ipc_collect(l, NULL, 0);
}

/* -- the child's side ------------------------------------------------------------------- */

/* Answer request `seq` with `code` (after the outputs or the pipe reply are written). */
void wmr_ipc_ack(wmr_ipc_head *r, uint32_t seq, uint32_t code) {
    r->answered = now_s();
    STORE(&r->code, code);
    STORE(&r->ack, seq);
    if (LOAD(&r->parent_asleep)) futex_wake(&r->ack);
}

/* Group `o`'s values, read into its buffer, as doubles into `out`. */
static void to_doubles(const wmr_output *o, double *out) {
    size_t n = o->n;
    switch (o->type) {
    case T_F32: for (size_t i = 0; i < n; i++) out[i] = ((const float *)o->buf)[i]; break;
    case T_I8: for (size_t i = 0; i < n; i++) out[i] = ((const int8_t *)o->buf)[i]; break;
    case T_U8: for (size_t i = 0; i < n; i++) out[i] = ((const uint8_t *)o->buf)[i]; break;
    case T_I16: for (size_t i = 0; i < n; i++) out[i] = ((const int16_t *)o->buf)[i]; break;
    case T_U16: for (size_t i = 0; i < n; i++) out[i] = ((const uint16_t *)o->buf)[i]; break;
    case T_I32: for (size_t i = 0; i < n; i++) out[i] = ((const int32_t *)o->buf)[i]; break;
    case T_U32: for (size_t i = 0; i < n; i++) out[i] = ((const uint32_t *)o->buf)[i]; break;
    case T_BOOL_INT:
        for (size_t i = 0; i < n; i++) out[i] = ((const int32_t *)o->buf)[i] != 0;
        break;
    case T_BOOL: for (size_t i = 0; i < n; i++) out[i] = ((const bool *)o->buf)[i]; break;
    default: break;
    }
}

/* Do one request; 0 when it was answered here, else SERVE_ODD or SERVE_REQ. */
static int handle(wmr_ipc_head *r, const double *in, double *out, wmr_child *c, uint32_t req) {
    c->seq = req;
    c->op = r->op;
    c->in_key = r->in_key;
    c->n_in = r->n_in;
    c->t = r->t;
    c->h = r->h;
    c->stage = 0;
    c->status = 0;
    if (c->passive) return SERVE_REQ;
    int status;
    if (c->in_key != 0) {
        size_t k = (size_t)c->in_key;
        if (c->in_key < 0 || k > c->n_ins || !c->ins[k - 1].ok || c->n_in != c->ins[k - 1].n ||
            c->n_in > c->in_cap) {
            c->stage = STAGE_BAD;
            return SERVE_ODD;
        }
        const wmr_input *b = &c->ins[k - 1];
        if (c->fmi == 2)
            status = ((set2_fn)c->set)(c->comp, b->vr, b->nvr, in);
        else
            status = ((set3_fn)c->set)(c->comp, b->vr, b->nvr, in, b->n);
        if (status > WARNING) {
            c->stage = STAGE_SET;
            c->status = status;
            return SERVE_ODD;
        }
    }
    if (c->op == OP_STEP) {
        if (c->fmi == 2) {
            status = ((do_step2_fn)c->do_step)(c->comp, c->t, c->h, 1);
            if (status > WARNING) {
                c->stage = STAGE_STEP;
                c->status = status;
                return SERVE_ODD;
            }
        } else {
            status = ((do_step3_fn)c->do_step)(c->comp, c->t, c->h, true, &c->event,
                                               &c->terminate, &c->early, &c->last);
            if (status > WARNING || c->terminate || c->early) {
                c->stage = STAGE_STEP;
                c->status = status;
                return SERVE_ODD;
            }
        }
    } else if (c->op != OP_READ) {
        c->stage = STAGE_BAD;
        return SERVE_ODD;
    }
    for (size_t g = 0; g < c->n_outs; g++) {
        const wmr_output *o = &c->outs[g];
        void *dst = o->type == T_F64 ? (void *)out : o->buf;
        if (c->fmi == 2)
            status = ((get2_fn)o->get)(c->comp, o->vr, o->nvr, dst);
        else
            status = ((get3_fn)o->get)(c->comp, o->vr, o->nvr, dst, o->n);
        if (status > WARNING) {
            c->stage = STAGE_GET;
            c->status = status;
            c->group = (int)g;
            return SERVE_ODD;
        }
        if (o->type != T_F64) to_doubles(o, out);
        out += o->n;
    }
    r->counts[0] = c->spin.spun;
    r->counts[1] = c->spin.late;
    r->counts[2] = c->spin.slept;
    r->counts[3] = c->spin.wake_ns;
    wmr_ipc_ack(r, req, CODE_DONE);
    return 0;
}

/* Answer requests until Python is needed: SERVE_PIPE (the parent sent pipe messages,
 * or its end of the request pipe hung up), SERVE_ODD / SERVE_REQ (request c->seq, not
 * yet acknowledged), SERVE_INTR (a signal). */
int wmr_ipc_serve(wmr_ipc_head *r, const double *in, double *out, wmr_child *c) {
    uint32_t done = LOAD(&r->ack);
    for (;;) {
        double budget = LOAD(&r->together) ? 0.0 : spin_budget(&c->spin);
        double until = now_s() + budget;
        unsigned k = 0;
        for (;;) {
            uint32_t req = LOAD(&r->req);
            /* Pipe messages first: the parent sent them before any later request. */
            if (LOAD(&r->pipe) != c->consumed) return SERVE_PIPE;
            if (req != done) {
                if (k > 0) wmr_spin_result(&c->spin, r->posted, now_s());
                int rc = handle(r, in, out, c, req);
                if (rc) return rc;
                done = req;
                budget = LOAD(&r->together) ? 0.0 : spin_budget(&c->spin);
                until = now_s() + budget;
                k = 0;
                continue;
            }
            if (budget <= 0) break;
            ++k;
            if ((k & 15u) == 0 && now_s() >= until) {
                wmr_spin_ran_out(&c->spin);
                break;
            }
            relax(&c->spin, k);
        }
        STORE(&r->child_asleep, 1u);
        uint32_t bell = LOAD(&r->bell);
        if (LOAD(&r->pipe) != c->consumed || LOAD(&r->req) != done) {
            STORE(&r->child_asleep, 0u);
            continue;
        }
        int e = futex_wait(&r->bell, bell, CHILD_SLICE_NS);
        STORE(&r->child_asleep, 0u);
        if (e == EINTR) return SERVE_INTR;
        if (e == ETIMEDOUT) {
            struct pollfd pfd = {c->req_fd, POLLIN, 0};
            if (poll(&pfd, 1, 0) > 0 && pfd.revents) return SERVE_PIPE;
            continue;
        }
        /* Woken: the request is there (or soon, for a spurious wake); answer it without
         * counting the sleep as a spin. */
        uint32_t req = LOAD(&r->req);
        if (LOAD(&r->pipe) != c->consumed) return SERVE_PIPE;
        if (req != done) {
            c->spin.slept++;
            woke(&c->spin, r->posted, now_s());
            int rc = handle(r, in, out, c, req);
            if (rc) return rc;
            done = req;
        }
    }
}
