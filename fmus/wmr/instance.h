/*
 * The FMI-independent part of a plant instance, shared by the FMI 2.0 glue (fmu.c, FMU
 * "WMR") and the FMI 3.0 glue (../wmr3/fmu3.c, FMU "WMR3").
 *
 * It holds the instance data (parameters, inputs, state, time, life-cycle phase, interface),
 * the variable table, the checks of values, parameters and saved states, getting and
 * setting by value reference, the integration of one communication step (co-simulation),
 * the continuous-state interface of model exchange, and FMU-state
 * save/restore/serialization. Each check that refuses explains why in the instance's
 * own message buffer (no globals: instances are independent); the glue logs it prefixed
 * with the name of its FMI function and returns its own FMI error status. What depends on
 * the FMI version (function signatures, status enums, the names of the state-machine
 * states, instantiation, the logger's signature) stays in the glue. The equations are in
 * model.c.
 *
 * Model exchange (both FMI versions, the same library as co-simulation):
 *  - The continuous state vector is model.c's state, WMR_NSTATES = 7 elements whatever L_a:
 *    x, y, theta, v, omega (the outputs of those names) and the armature currents
 *    i_r_state, i_l_state (local variables). FMI 2 fixes numberOfContinuousStates in the
 *    model description while L_a is an ordinary (fixed) parameter, so the size cannot
 *    depend on L_a. With L_a > 0 the currents are integrated and the outputs i_r, i_l
 *    are these states. With L_a = 0 the currents are algebraic: the outputs i_r, i_l are
 *    computed from u_r, u_l, v, omega (wmr_outputs), and the two current states keep
 *    their initial value 0 with derivative 0 (wmr_derivatives), so they take no part in
 *    the integration; an importer's integrator sees two constant states. Co-simulation
 *    integrates the same 7-vector in the same way.
 *  - No events: no event indicators (WMR_N_EVENT_INDICATORS = 0; the Coulomb friction's
 *    sign is smoothed by tanh and is continuous), no time events, no step events; the
 *    event-mode update has nothing to do and says so.
 *  - Nominals of the states are 1 (the FMI default). h_max (the RK4 step) is not used.
 *  - Phases: instantiated -> initialization -> event <-> continuous time -> terminated,
 *    and error, each call checked against them (the glue gives the masks); the phase and
 *    the interface are part of a saved FMU state.
 * Value references of the model-exchange variables: config.h, from the variable table
 * (WMR_VR_LOCAL_STATE0 .., WMR_VR_DERIVATIVE0 + k is the derivative of state k).
 */
#ifndef WMR_INSTANCE_H
#define WMR_INSTANCE_H

#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include "model.h"

/* Value references (config.h, from the variable table): 0..WMR_NPARAMS-1 parameters
 * (order of WmrParams), then the inputs, then the outputs. WMR_VR_TIME is the independent
 * variable "time", a variable only of the FMUs whose flavour says so (FMI 3). Then the
 * continuous states that are not outputs and the derivatives of the states. */
#define WMR_VR_TIME (WMR_VR_OUTPUT0 + WMR_N_OUTPUTS)

/* A doStep that needs more substeps than this would freeze the caller for minutes;
 * it is refused rather than run. */
#define WMR_MAX_SUBSTEPS 100000000L

#define WMR_STATE_VERSION 2u
#define WMR_MSG_SIZE 512

/* Life-cycle phases, a bit each so that a set of allowed phases is a mask. Each glue
 * names them after its FMI version's state machine. STEP is co-simulation's only, EVENT
 * and CONT (continuous time) are model exchange's only. */
typedef enum {
    WMR_PHASE_INSTANTIATED = 1,
    WMR_PHASE_INIT = 2,
    WMR_PHASE_STEP = 4,
    WMR_PHASE_TERMINATED = 8,
    WMR_PHASE_ERROR = 16,
    WMR_PHASE_EVENT = 32,
    WMR_PHASE_CONT = 64
} WmrPhase;

/* The interface an instance was created for; it never changes. */
typedef enum { WMR_CO_SIMULATION = 1, WMR_MODEL_EXCHANGE = 2 } WmrInterface;

/* Everything an FMU state saves and the live data of an instance alike; plain data so
 * that it serializes by memcpy. */
typedef struct {
    uint32_t magic;   /* the flavour's state_magic: tells our states from foreign memory */
    uint32_t version; /* WMR_STATE_VERSION */
    uint32_t size;    /* sizeof(WmrState) */
    int32_t phase;    /* a WmrPhase */
    int32_t interface; /* a WmrInterface: a state restores only into the same interface */
    int32_t unused;   /* 0: no padding bytes of undefined value in a serialized state */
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
    const char *set_states_call;  /* model exchange: sets the continuous states */
    const char *enter_event_call; /* model exchange: enters event mode */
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
    WmrInterface interface;  /* fixed at instantiation; cur.interface is the same */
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
    WMR_LOCAL_STATE, /* a continuous state that is not an output */
    WMR_DERIVATIVE,  /* the derivative of a continuous state */
    WMR_UNKNOWN
} WmrCausality;

typedef struct {
    const char *name; /* NULL for WMR_UNKNOWN */
    WmrCausality causality;
} WmrVariable;

/* The variable of value reference vr in this flavour (causality WMR_UNKNOWN if none). */
WmrVariable wmr_variable(const WmrFlavour *fl, uint32_t vr);

/* Sets up w: flavour, interface, state memory and the defaults of wmr_reset; no logger
 * yet. */
void wmr_instance_init(WmrInstance *w, const WmrFlavour *fl, WmrInterface iface,
                       WmrAlloc alloc, WmrFree release);

/* Default parameters, zero inputs, the initial state, time 0, phase INSTANTIATED; the
 * interface stays. */
void wmr_reset(WmrInstance *w);

/* Functions returning int give 1 on success, else 0 with the reason in w->msg. */

/* SetDebugLogging: each of the categories must be known; then the calls are traced
 * when on. */
int wmr_set_debug_logging(WmrInstance *w, int on, size_t n, const char *const categories[]);

/* Start time (and optional stop time) of the experiment; sets the time. */
int wmr_set_start_time(WmrInstance *w, double start, int stop_defined, double stop);

/* Leaving initialization: checks the parameters and computes the initial state. The glue
 * then enters STEP (co-simulation) or EVENT (model exchange). */
int wmr_exit_initialization(WmrInstance *w);

/* The values a get call reads: the current state (in INIT the one x0..omega0 would give),
 * its outputs and, computed only when a derivative is read, its derivatives. */
typedef struct {
    double s[WMR_NSTATES];
    WmrOutputs y;
    double ds[WMR_NSTATES];
    int have_ds;
} WmrValues;
void wmr_values(const WmrInstance *w, WmrValues *v);

/* The value of vr, with v from wmr_values. */
int wmr_get_real(WmrInstance *w, WmrValues *v, uint32_t vr, double *value);

/* Sets vr to x in staged, a copy of w->cur that the caller commits only when all the
 * values of a call were accepted (a refused call then leaves nothing half-applied). */
int wmr_set_real(WmrInstance *w, WmrState *staged, uint32_t vr, double x);

/* One communication step of h from t (which must be the FMU time). On failure the
 * state is that before the step. */
int wmr_do_step(WmrInstance *w, double t, double h);

/* ---------------------------------------------------------------- model exchange
 * The size arguments must be WMR_NSTATES (continuous states) or WMR_N_EVENT_INDICATORS;
 * the glue checks the phase (and that the instance is one of model exchange) first. */

/* SetTime: t must be finite (it may go back: an integrator retries steps). */
int wmr_me_set_time(WmrInstance *w, double t);

/* The state vector (in INIT the initial state x0..omega0 gives). */
int wmr_me_get_states(WmrInstance *w, double x[], size_t nx);

/* Sets the state vector; every element must be finite (else nothing is set). */
int wmr_me_set_states(WmrInstance *w, const double x[], size_t nx);

/* The derivatives at the current state, inputs and parameters (model.c's
 * wmr_derivatives); refused when one is not finite. */
int wmr_me_get_derivatives(WmrInstance *w, double dx[], size_t nx);

/* Nominal values of the states: 1 each. */
int wmr_me_get_nominals(WmrInstance *w, double nominals[], size_t nx);

/* Event indicators: there are none (nz must be 0). */
int wmr_me_get_event_indicators(WmrInstance *w, double z[], size_t nz);

/* What the event-mode update reports (NewDiscreteStates, UpdateDiscreteStates): the model
 * has no discrete states and no events, so always nothing to do, no termination, no
 * changed nominals or state values and no next time event. */
typedef struct {
    int discrete_states_need_update;
    int terminate_simulation;
    int nominals_changed;
    int values_changed;
    int next_event_time_defined;
    double next_event_time;
} WmrEventInfo;
void wmr_me_update_discrete_states(WmrInstance *w, WmrEventInfo *info);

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

/* wmr_enter for a function of one interface only: when the instance was created for the
 * other one, 0 after logging "<fn>: not supported for this instance: <why>" (the glue's
 * explanation, naming the instantiation); else as wmr_enter. */
int wmr_enter_interface(WmrInstance *w, const char *fn, WmrInterface iface, int allowed,
                        const char *state, const char *why);

#endif
