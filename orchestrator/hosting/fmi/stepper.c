/*
 * The master's batch stepper: one call steps many co-simulation FMU instances and reads
 * their real outputs, without returning to Python between them.
 *
 * Python calls wmr_step_jobs() through ctypes, which releases the interpreter lock for
 * the duration of the call, so two threads each stepping their own slice of the jobs
 * run truly in parallel. Each job is one instance: its doStep and get-real functions
 * (FMI 2.0 fmi2DoStep / fmi2GetReal or FMI 3.0 fmi3DoStep / fmi3GetFloat64, as FMPy
 * loaded them), the value references of its outputs and a buffer for their values.
 * Anything but a plain successful step (a Discard, an error, FMI 3's terminate or early
 * return) is left for Python to interpret: the job's status and flags say what happened.
 *
 * A job may also be an FMU isolated in a process of its own (`fmi` = 0, REMOTE): its
 * step is a request through the shared-memory channel of host_loop.c, whose functions
 * the job holds (do_step posts a request, get collects the answer; comp is the
 * channel's parent end). Every remote job's request is posted before the jobs in this
 * process step, and collected after, so that the FMUs in other processes step meanwhile.
 * Whatever is not a plain answer in the region (the child died or answered on the pipe,
 * the first wait ran out) is left to Python, with the wait's code as the status.
 * Compiled on first use by orchestrator/hosting/fmi/native.py; without a C compiler the master
 * steps each FMU from Python instead, with the same results.
 */
#include <math.h>
#include <stdbool.h>
#include <stddef.h>

typedef int (*do_step2_fn)(void *, double, double, int);
typedef int (*get_real2_fn)(void *, const unsigned int *, size_t, double *);
typedef int (*do_step3_fn)(void *, double, double, bool, bool *, bool *, bool *, double *);
typedef int (*get_f64_3_fn)(void *, const unsigned int *, size_t, double *, size_t);
typedef void (*post_fn)(void *, unsigned int, double, double);
typedef int (*collect_fn)(void *, double *, size_t);

typedef struct {
    void *comp;
    void *do_step;
    void *get;
    const unsigned int *vr;
    size_t nvr;
    size_t nvalues;
    double *out;
    int fmi;      /* 2 or 3, or REMOTE */
    int status;   /* the doStep (or, if it succeeded, the get) status */
    int flags;    /* FMI 3: 1 terminate requested, 2 early return, 4 event */
    double last;  /* FMI 3: last successful time */
    int finite;   /* 1 when every output read is finite */
    int stage;    /* 0 doStep failed or flagged, 1 get failed, 2 done */
} wmr_job;

#define WARNING 1
#define REMOTE 0
#define OP_STEP 1   /* host_loop.c's request to step */
#define OP_SHARED 0x100 /* host_loop.c: others step meanwhile (keep the processes apart) */
#define WAIT_DONE 1 /* host_loop.c's plain answer in the region */

static void check_outputs(wmr_job *j) {
    for (size_t k = 0; k < j->nvalues; k++)
        if (!isfinite(j->out[k])) j->finite = 0;
}

static void collect_one(wmr_job *j) {
    j->flags = 0;
    j->stage = 0;
    j->finite = 1;
    j->status = ((collect_fn)j->get)(j->comp, j->out, j->nvalues);
    if (j->status != WAIT_DONE) return;
    check_outputs(j);
    j->stage = 2;
}

static void step_one(wmr_job *j, double t, double h) {
    int status;
    j->flags = 0;
    j->stage = 0;
    j->finite = 1;
    if (j->fmi == 2) {
        status = ((do_step2_fn)j->do_step)(j->comp, t, h, 1);
    } else {
        bool event = false, terminate = false, early = false;
        double last = t + h;
        status = ((do_step3_fn)j->do_step)(j->comp, t, h, true, &event, &terminate, &early,
                                           &last);
        j->flags = (terminate ? 1 : 0) | (early ? 2 : 0) | (event ? 4 : 0);
        j->last = last;
    }
    j->status = status;
    if (status > WARNING || (j->flags & 3)) return;
    j->stage = 1;
    if (j->nvr > 0) {
        if (j->fmi == 2)
            status = ((get_real2_fn)j->get)(j->comp, j->vr, j->nvr, j->out);
        else
            status = ((get_f64_3_fn)j->get)(j->comp, j->vr, j->nvr, j->out, j->nvalues);
        j->status = status;
        if (status > WARNING) return;
        check_outputs(j);
    }
    j->stage = 2;
}

/* Step jobs[0..n-1] from t by h; returns how many did not simply succeed (status above
 * Warning, a flag, or a non-finite output), which Python then looks at one by one. */
int wmr_step_jobs(wmr_job *jobs, int n, double t, double h) {
    int odd = 0;
    unsigned op = n > 1 ? OP_STEP | OP_SHARED : OP_STEP;
    for (int i = 0; i < n; i++)
        if (jobs[i].fmi == REMOTE) ((post_fn)jobs[i].do_step)(jobs[i].comp, op, t, h);
    for (int i = 0; i < n; i++) {
        if (jobs[i].fmi == REMOTE) continue;
        step_one(&jobs[i], t, h);
        if (jobs[i].stage != 2 || !jobs[i].finite) odd++;
    }
    for (int i = 0; i < n; i++) {
        if (jobs[i].fmi != REMOTE) continue;
        collect_one(&jobs[i]);
        if (jobs[i].stage != 2 || !jobs[i].finite) odd++;
    }
    return odd;
}

/* sizeof(wmr_job), so that Python can check its layout matches. */
size_t wmr_job_size(void) { return sizeof(wmr_job); }
