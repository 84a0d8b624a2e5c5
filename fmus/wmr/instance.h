/*
 * The FMI-independent part of a plant instance, shared by the FMI 2.0 glue (fmu.c, FMU
 * "WMR") and the FMI 3.0 glue (../wmr3/fmu3.c, FMU "WMR3").
 *
 * It holds the instance data (parameters, inputs, state, time, life-cycle phase), the
 * variable table, the checks of values, parameters and saved states, getting and setting
 * by value reference, the integration of one communication step, and FMU-state
 * save/restore/serialization. Each check that refuses explains why in the instance's
 * own message buffer (no globals: instances are independent); the glue logs it prefixed
 * with the name of its FMI function and returns its own FMI error status. What depends on
 * the FMI version (function signatures, status enums, the names of the state-machine
 * states, instantiation, the logger's signature) stays in the glue. The equations are in
 * model.c.
 */
#ifndef WMR_INSTANCE_H
#define WMR_INSTANCE_H

#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include "model.h"

/* Value references (config.h, from the variable table): 0..WMR_NPARAMS-1 parameters
 * (order of WmrParams), then the inputs, then the outputs. WMR_VR_TIME is the independent
 * variable "time", a variable only of the FMUs whose flavour says so (FMI 3). */
#define WMR_N_VARIABLES (WMR_VR_OUTPUT0 + WMR_N_OUTPUTS)
#define WMR_VR_TIME WMR_N_VARIABLES

/* A doStep that needs more substeps than this would freeze the caller for minutes;
 * it is refused rather than run. */
#define WMR_MAX_SUBSTEPS 100000000L

#define WMR_STATE_VERSION 1u
#define WMR_MSG_SIZE 512

/* Life-cycle phases, a bit each so that a set of allowed phases is a mask. Each glue
 * names them after its FMI version's state machine. */
typedef enum {
    WMR_PHASE_INSTANTIATED = 1,
    WMR_PHASE_INIT = 2,
    WMR_PHASE_STEP = 4,
    WMR_PHASE_TERMINATED = 8,
    WMR_PHASE_ERROR = 16
} WmrPhase;

/* Everything an FMU state saves and the live data of an instance alike; plain data so
 * that it serializes by memcpy. */
typedef struct {
    uint32_t magic;   /* the flavour's state_magic: tells our states from foreign memory */
    uint32_t version; /* WMR_STATE_VERSION */
    uint32_t size;    /* sizeof(WmrState) */
    int32_t phase;    /* a WmrPhase */
    WmrParams p;
    WmrInputs u;
    double s[WMR_NSTATES];
    double time;
    double start_time;
} WmrState;

/* What tells the FMUs apart in the shared code: constant data of each glue. */
typedef struct {
    const char *model;          /* "WMR", "WMR3": names the FMU in messages */
    uint32_t state_magic;       /* WmrState.magic of this FMU's states */
    const char *state_arg;      /* the FMU-state argument in messages: "FMUstate" ... */
    const char *exit_init_call; /* after this call parameters can no longer be set */
    int has_time_variable;      /* WMR_VR_TIME is the read-only variable "time" */
    const char *start_call;     /* the call whose argument is the start time */
} WmrFlavour;

/* Logging: the glue's sink calls its FMI logger with ctx (the glue's instance); error
 * tells an error (category "logStatusError") from the trace of a call ("logCalls"),
 * which the glue maps onto its FMI status codes. */
typedef void (*WmrLogSink)(const void *ctx, int error, const char *category,
                           const char *text);

/* Memory for FMU states: calloc-like and free-like, or NULL for calloc and free. */
typedef void *(*WmrAlloc)(size_t nobj, size_t size);
typedef void (*WmrFree)(void *obj);

typedef struct {
    const WmrFlavour *flavour;
    WmrAlloc alloc;
    WmrFree release;
    WmrState cur;            /* the live state, same layout as a saved one */
    char msg[WMR_MSG_SIZE];  /* why the last refused call was refused */
    WmrLogSink sink;         /* the glue's logger; NULL: none */
    const void *log_ctx;     /* passed to sink */
    int escape_percent;      /* double each '%' (FMI 2's logger takes a printf format) */
    int logging_on;          /* trace every call (category "logCalls") */
} WmrInstance;

/* Variables by value reference. */
typedef enum {
    WMR_PARAMETER,
    WMR_INPUT,
    WMR_OUTPUT,
    WMR_INDEPENDENT,
    WMR_UNKNOWN
} WmrCausality;

typedef struct {
    const char *name; /* NULL for WMR_UNKNOWN */
    WmrCausality causality;
} WmrVariable;

/* The variable of value reference vr in this flavour (causality WMR_UNKNOWN if none). */
WmrVariable wmr_variable(const WmrFlavour *fl, uint32_t vr);

/* Sets up w: flavour, state memory and the defaults of wmr_reset; no logger yet. */
void wmr_instance_init(WmrInstance *w, const WmrFlavour *fl, WmrAlloc alloc, WmrFree release);

/* Default parameters, zero inputs, the initial state, time 0, phase INSTANTIATED. */
void wmr_reset(WmrInstance *w);

/* Functions returning int give 1 on success, else 0 with the reason in w->msg. */

/* SetDebugLogging: each of the categories must be known; then the calls are traced
 * when on. */
int wmr_set_debug_logging(WmrInstance *w, int on, size_t n, const char *const categories[]);

/* Start time (and optional stop time) of the experiment; sets the time. */
int wmr_set_start_time(WmrInstance *w, double start, int stop_defined, double stop);

/* Leaving initialization: checks the parameters and computes the initial state. */
int wmr_exit_initialization(WmrInstance *w);

/* Outputs of the current state (in INIT the one x0..omega0 would give). */
void wmr_current_outputs(const WmrInstance *w, WmrOutputs *y);

/* The value of vr, with y from wmr_current_outputs. */
int wmr_get_real(WmrInstance *w, const WmrOutputs *y, uint32_t vr, double *value);

/* Sets vr to x in staged, a copy of w->cur that the caller commits only when all the
 * values of a call were accepted (a refused call then leaves nothing half-applied). */
int wmr_set_real(WmrInstance *w, WmrState *staged, uint32_t vr, double x);

/* One communication step of h from t (which must be the FMU time). On failure the
 * state is that before the step. */
int wmr_do_step(WmrInstance *w, double t, double h);

/* 1 when p is a state of this flavour (a non-NULL pointer with its magic). */
int wmr_is_state(const WmrInstance *w, const void *p);

/* FMU states. *state may hold an earlier state of ours, which is then reused. */
int wmr_state_get(WmrInstance *w, void **state);
int wmr_state_set(WmrInstance *w, const void *state);
int wmr_state_free(WmrInstance *w, void **state);
int wmr_state_size(WmrInstance *w, const void *state, size_t *size);
int wmr_state_serialize(WmrInstance *w, const void *state, void *buffer, size_t size);
int wmr_state_deserialize(WmrInstance *w, const void *buffer, size_t size, void **state);

/* Logging. Errors are always logged, even with logging off, because a silent error is
 * useless to the user; they move w to WMR_PHASE_ERROR, as FMI prescribes. */
void wmr_set_logger(WmrInstance *w, WmrLogSink sink, const void *ctx, int escape_percent,
                    int logging_on);
void wmr_log_call(const WmrInstance *w, const char *fmt, ...);
void wmr_vfail(WmrInstance *w, const char *fmt, va_list ap);

/* 1 when the call fn is allowed in the current phase (allowed: a mask of WmrPhase);
 * else 0 after logging "illegal call sequence" with state, the glue's name of the
 * current state. */
int wmr_enter(WmrInstance *w, const char *fn, int allowed, const char *state);

#endif
