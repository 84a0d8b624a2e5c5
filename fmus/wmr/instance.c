/* The FMI-independent part of a plant instance; see instance.h. */
#include "instance.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define WMR_NAME(name, ...) #name,
static const char *const input_names[WMR_N_INPUTS] = {WMR_INPUTS(WMR_NAME)};
static const char *const output_names[WMR_N_OUTPUTS] = {WMR_OUTPUTS(WMR_NAME)};
static const char *const local_state_names[WMR_N_LOCAL_STATES] = {WMR_LOCAL_STATES(WMR_NAME)};
#undef WMR_NAME

/* The state vector of the table, in its order: names and value references of each state
 * and of its derivative. */
#define WMR_STATE_NAME(state, state_vr, der, der_vr) state,
#define WMR_STATE_VR(state, state_vr, der, der_vr) state_vr,
#define WMR_DER_NAME(state, state_vr, der, der_vr) der,
static const char *const state_names[WMR_N_CONTINUOUS_STATES] = {
    WMR_CONTINUOUS_STATES(WMR_STATE_NAME)};
static const uint32_t state_vrs[WMR_N_CONTINUOUS_STATES] = {WMR_CONTINUOUS_STATES(WMR_STATE_VR)};
static const char *const derivative_names[WMR_N_CONTINUOUS_STATES] = {
    WMR_CONTINUOUS_STATES(WMR_DER_NAME)};
#undef WMR_STATE_NAME
#undef WMR_STATE_VR
#undef WMR_DER_NAME

/* The table's state vector is model.c's (a compile error otherwise). */
typedef char wmr_state_vector_size_check[(WMR_N_CONTINUOUS_STATES == WMR_NSTATES) ? 1 : -1];

#define WMR_INPUT_OFFSET(name, ...) offsetof(WmrInputs, name),
#define WMR_OUTPUT_OFFSET(name, ...) offsetof(WmrOutputs, name),
static const size_t input_offsets[WMR_N_INPUTS] = {WMR_INPUTS(WMR_INPUT_OFFSET)};
static const size_t output_offsets[WMR_N_OUTPUTS] = {WMR_OUTPUTS(WMR_OUTPUT_OFFSET)};
#undef WMR_INPUT_OFFSET
#undef WMR_OUTPUT_OFFSET
static const char *const log_categories[] = {"logStatusError", "logStatusWarning", "logCalls"};
#define N_LOG_CATEGORIES (sizeof log_categories / sizeof log_categories[0])

/* Writes the reason of a refusal into w->msg and returns 0. */
static int refuse(WmrInstance *w, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(w->msg, sizeof w->msg, fmt, ap);
    va_end(ap);
    return 0;
}

/* ---------------------------------------------------------------- variables */

WmrVariable wmr_variable(const WmrFlavour *fl, uint32_t vr) {
    WmrVariable v = {NULL, WMR_UNKNOWN};
    if (vr < WMR_VR_INPUT0) {
        v.name = wmr_param_table[vr].name;
        v.causality = WMR_PARAMETER;
    } else if (vr < WMR_VR_OUTPUT0) {
        v.name = input_names[vr - WMR_VR_INPUT0];
        v.causality = WMR_INPUT;
    } else if (vr < WMR_VR_TIME) {
        v.name = output_names[vr - WMR_VR_OUTPUT0];
        v.causality = WMR_OUTPUT;
    } else if (vr == WMR_VR_TIME && fl->has_time_variable) {
        v.name = "time";
        v.causality = WMR_INDEPENDENT;
    } else if (vr >= WMR_VR_LOCAL_STATE0 && vr < WMR_VR_LOCAL_STATE0 + WMR_N_LOCAL_STATES) {
        v.name = local_state_names[vr - WMR_VR_LOCAL_STATE0];
        v.causality = WMR_LOCAL_STATE;
    } else if (vr >= WMR_VR_DERIVATIVE0 && vr < WMR_VR_DERIVATIVE0 + WMR_N_CONTINUOUS_STATES) {
        v.name = derivative_names[vr - WMR_VR_DERIVATIVE0];
        v.causality = WMR_DERIVATIVE;
    }
    return v;
}

/* Position in the state vector of the state of value reference vr (-1 if none). */
static int state_index(uint32_t vr) {
    for (int k = 0; k < WMR_N_CONTINUOUS_STATES; k++)
        if (state_vrs[k] == vr) return k;
    return -1;
}

static double *input_ptr(WmrInputs *u, int k) {
    return (double *)((char *)u + input_offsets[k]);
}

static double output_value(const WmrOutputs *y, int k) {
    return *(const double *)((const char *)y + output_offsets[k]);
}

/* ---------------------------------------------------------------- life cycle */

void wmr_instance_init(WmrInstance *w, const WmrFlavour *fl, WmrInterface iface,
                       WmrAlloc alloc, WmrFree release) {
    memset(w, 0, sizeof *w);
    w->flavour = fl;
    w->interface = iface;
    w->alloc = alloc;
    w->release = release;
    wmr_reset(w);
}

void wmr_reset(WmrInstance *w) {
    memset(&w->cur, 0, sizeof w->cur);
    w->cur.magic = w->flavour->state_magic;
    w->cur.version = WMR_STATE_VERSION;
    w->cur.size = (uint32_t)sizeof(WmrState);
    w->cur.phase = WMR_PHASE_INSTANTIATED;
    w->cur.interface = (int32_t)w->interface;
    wmr_default_params(&w->cur.p);
    wmr_initial_state(&w->cur.p, w->cur.s);
}

int wmr_set_debug_logging(WmrInstance *w, int on, size_t n, const char *const categories[]) {
    if (n > 0 && categories == NULL)
        return refuse(w, "categories is NULL but nCategories = %zu", n);
    for (size_t i = 0; i < n; i++) {
        int known = 0;
        if (categories[i] == NULL) return refuse(w, "categories[%zu] is NULL", i);
        for (size_t k = 0; k < N_LOG_CATEGORIES; k++)
            if (strcmp(categories[i], log_categories[k]) == 0) known = 1;
        if (!known) return refuse(w, "unknown log category \"%s\"", categories[i]);
    }
    w->logging_on = on ? 1 : 0;
    return 1;
}

int wmr_set_start_time(WmrInstance *w, double start, int stop_defined, double stop) {
    if (!isfinite(start)) return refuse(w, "startTime = %g is not finite", start);
    if (stop_defined && !(isfinite(stop) && stop >= start))
        return refuse(w, "stopTime = %g must be finite and >= startTime = %g", stop, start);
    w->cur.start_time = start;
    w->cur.time = start;
    return 1;
}

int wmr_exit_initialization(WmrInstance *w) {
    if (!wmr_check_params(&w->cur.p, w->msg, sizeof w->msg)) return 0;
    wmr_initial_state(&w->cur.p, w->cur.s);
    w->cur.time = w->cur.start_time;
    return 1;
}

/* ---------------------------------------------------------------- get and set */

/* The state the values are of: before exiting initialization the one x0..omega0 would
 * give, afterwards the live state. */
static void current_state(const WmrInstance *w, double s[WMR_NSTATES]) {
    if (w->cur.phase == WMR_PHASE_INIT)
        wmr_initial_state(&w->cur.p, s);
    else
        memcpy(s, w->cur.s, sizeof w->cur.s);
}

void wmr_values(const WmrInstance *w, WmrValues *v) {
    current_state(w, v->s);
    wmr_outputs(&w->cur.p, v->s, &w->cur.u, &v->y);
    v->have_ds = 0;
}

int wmr_get_real(WmrInstance *w, WmrValues *v, uint32_t vr, double *value) {
    switch (wmr_variable(w->flavour, vr).causality) {
    case WMR_PARAMETER: *value = *wmr_param_ptr(&w->cur.p, (int)vr); return 1;
    case WMR_INPUT: *value = *input_ptr(&w->cur.u, (int)(vr - WMR_VR_INPUT0)); return 1;
    case WMR_OUTPUT: *value = output_value(&v->y, (int)(vr - WMR_VR_OUTPUT0)); return 1;
    case WMR_INDEPENDENT: *value = w->cur.time; return 1;
    case WMR_LOCAL_STATE: *value = v->s[state_index(vr)]; return 1;
    case WMR_DERIVATIVE:
        if (!v->have_ds) {
            wmr_derivatives(&w->cur.p, v->s, &w->cur.u, v->ds);
            v->have_ds = 1;
        }
        *value = v->ds[vr - WMR_VR_DERIVATIVE0];
        return 1;
    default: return refuse(w, "unknown value reference %u", (unsigned)vr);
    }
}

int wmr_set_real(WmrInstance *w, WmrState *staged, uint32_t vr, double x) {
    const WmrVariable v = wmr_variable(w->flavour, vr);
    switch (v.causality) {
    case WMR_PARAMETER:
        if (staged->phase == WMR_PHASE_CONT)
            return refuse(w, "parameter %s cannot be set in continuous-time mode (only "
                          "inputs can; a tunable parameter is set in event mode, after %s)",
                          v.name, w->flavour->enter_event_call);
        if (staged->phase == WMR_PHASE_STEP || staged->phase == WMR_PHASE_EVENT) {
            /* A tunable parameter takes effect from the next step (co-simulation) or at
             * once (model exchange's event mode), so it must be valid now; the others are
             * checked together when initialization ends. */
            if (!wmr_param_table[vr].tunable)
                return refuse(w, "parameter %s has variability \"fixed\" and cannot be set "
                              "after %s", v.name, w->flavour->exit_init_call);
            if (!wmr_check_param((int)vr, x, w->msg, sizeof w->msg)) return 0;
        }
        if (!isfinite(x)) return refuse(w, "parameter %s = %g is not finite", v.name, x);
        *wmr_param_ptr(&staged->p, (int)vr) = x;
        return 1;
    case WMR_INPUT:
        if (!isfinite(x)) return refuse(w, "input %s = %g is not finite", v.name, x);
        *input_ptr(&staged->u, (int)(vr - WMR_VR_INPUT0)) = x;
        return 1;
    case WMR_OUTPUT:
        return refuse(w, "%s is an output and cannot be set", v.name);
    case WMR_INDEPENDENT:
        return refuse(w, "time is the independent variable and cannot be set (the start "
                      "time is an argument of %s)", w->flavour->start_call);
    case WMR_LOCAL_STATE:
        return refuse(w, "%s is a continuous state computed in initialization and cannot be "
                      "set (model exchange sets the states with %s)", v.name,
                      w->flavour->set_states_call);
    case WMR_DERIVATIVE:
        return refuse(w, "%s is a state derivative and cannot be set", v.name);
    default:
        return refuse(w, "unknown value reference %u", (unsigned)vr);
    }
}

/* ---------------------------------------------------------------- doStep */

int wmr_do_step(WmrInstance *w, double t, double h) {
    double s[WMR_NSTATES];
    const double t_now = w->cur.time;
    const double tol = 1e-9 * fmax(1.0, fabs(t_now));
    if (!isfinite(t)) return refuse(w, "currentCommunicationPoint = %g is not finite", t);
    if (fabs(t - t_now) > tol)
        return refuse(w, "currentCommunicationPoint = %.17g differs from the FMU time %.17g",
                      t, t_now);
    if (!(isfinite(h) && h > 0))
        return refuse(w, "communicationStepSize = %g must be finite and > 0", h);
    if (h / w->cur.p.h_max > (double)WMR_MAX_SUBSTEPS)
        return refuse(w, "communicationStepSize = %g with h_max = %g needs more than %ld RK4 "
                      "substeps", h, w->cur.p.h_max, WMR_MAX_SUBSTEPS);
    /* Integrate a copy: on failure the instance keeps the last good state for rollback. */
    memcpy(s, w->cur.s, sizeof s);
    wmr_integrate(&w->cur.p, s, &w->cur.u, h);
    for (int j = 0; j < WMR_NSTATES; j++)
        if (!isfinite(s[j]))
            return refuse(w, "the state became non-finite in the step from t = %g (h = %g)",
                          t_now, h);
    memcpy(w->cur.s, s, sizeof s);
    /* The master's own clock is the reference; following it avoids drift between both. */
    w->cur.time = t + h;
    return 1;
}

/* ---------------------------------------------------------------- model exchange */

static int check_size(WmrInstance *w, const void *array, size_t n, size_t expected,
                      const char *what) {
    if (n != expected)
        return refuse(w, "%s has %zu %s, got n = %zu", w->flavour->model, expected, what, n);
    if (n > 0 && array == NULL) return refuse(w, "the array of %zu %s is NULL", n, what);
    return 1;
}

int wmr_me_set_time(WmrInstance *w, double t) {
    if (!isfinite(t)) return refuse(w, "time = %g is not finite", t);
    /* The model is autonomous: time only names the instant (and is FMI 3's "time"). */
    w->cur.time = t;
    return 1;
}

int wmr_me_get_states(WmrInstance *w, double x[], size_t nx) {
    if (!check_size(w, x, nx, WMR_NSTATES, "continuous states")) return 0;
    current_state(w, x);
    return 1;
}

int wmr_me_set_states(WmrInstance *w, const double x[], size_t nx) {
    if (!check_size(w, x, nx, WMR_NSTATES, "continuous states")) return 0;
    for (size_t k = 0; k < nx; k++)
        if (!isfinite(x[k]))
            return refuse(w, "state %s = %g is not finite", state_names[k], x[k]);
    memcpy(w->cur.s, x, sizeof w->cur.s);
    return 1;
}

int wmr_me_get_derivatives(WmrInstance *w, double dx[], size_t nx) {
    double s[WMR_NSTATES], ds[WMR_NSTATES];
    if (!check_size(w, dx, nx, WMR_NSTATES, "continuous states")) return 0;
    current_state(w, s);
    wmr_derivatives(&w->cur.p, s, &w->cur.u, ds);
    for (int k = 0; k < WMR_NSTATES; k++)
        if (!isfinite(ds[k]))
            return refuse(w, "the derivative %s = %g is not finite at t = %g",
                          derivative_names[k], ds[k], w->cur.time);
    memcpy(dx, ds, sizeof ds);
    return 1;
}

int wmr_me_get_nominals(WmrInstance *w, double nominals[], size_t nx) {
    if (!check_size(w, nominals, nx, WMR_NSTATES, "continuous states")) return 0;
    for (size_t k = 0; k < nx; k++) nominals[k] = 1.0;
    return 1;
}

int wmr_me_get_event_indicators(WmrInstance *w, double z[], size_t nz) {
    return check_size(w, z, nz, WMR_N_EVENT_INDICATORS, "event indicators");
}

void wmr_me_update_discrete_states(WmrInstance *w, WmrEventInfo *info) {
    (void)w; /* no discrete states, no events: nothing to update, nothing to report */
    memset(info, 0, sizeof *info);
}

/* ---------------------------------------------------------------- FMU states */

static int all_finite(const WmrState *s) {
    WmrParams p = s->p;
    WmrInputs u = s->u;
    for (int k = 0; k < WMR_NPARAMS; k++)
        if (!isfinite(*wmr_param_ptr(&p, k))) return 0;
    for (int k = 0; k < WMR_N_INPUTS; k++)
        if (!isfinite(*input_ptr(&u, k))) return 0;
    for (int k = 0; k < WMR_NSTATES; k++)
        if (!isfinite(s->s[k])) return 0;
    return isfinite(s->time) && isfinite(s->start_time);
}

/* The phases a state is taken in, for each interface. */
#define CS_SNAP_PHASES \
    (WMR_PHASE_INSTANTIATED | WMR_PHASE_INIT | WMR_PHASE_STEP | WMR_PHASE_TERMINATED)
#define ME_SNAP_PHASES (WMR_PHASE_INSTANTIATED | WMR_PHASE_INIT | WMR_PHASE_EVENT \
                        | WMR_PHASE_CONT | WMR_PHASE_TERMINATED)

static const char *interface_name(int32_t iface) {
    return iface == WMR_MODEL_EXCHANGE ? "model exchange" : "co-simulation";
}

/* A state that can be restored: ours, of this format and interface, in a phase a state
 * of that interface is taken in, with finite values and, once initialization has been
 * left, valid parameters. */
static int state_valid(const WmrInstance *w, const WmrState *s) {
    char msg[256];
    int phases;
    if (s->magic != w->flavour->state_magic || s->version != WMR_STATE_VERSION
        || s->size != (uint32_t)sizeof(WmrState) || s->interface != (int32_t)w->interface
        || s->unused != 0)
        return 0;
    phases = w->interface == WMR_MODEL_EXCHANGE ? ME_SNAP_PHASES : CS_SNAP_PHASES;
    /* A single known bit of the interface's phases. */
    if (s->phase <= 0 || (s->phase & (s->phase - 1)) != 0 || !(s->phase & phases)) return 0;
    if (!all_finite(s)) return 0;
    /* Parameters are only guaranteed valid once initialization has been left. */
    if (s->phase != WMR_PHASE_INSTANTIATED && s->phase != WMR_PHASE_INIT
        && !wmr_check_params(&s->p, msg, sizeof msg))
        return 0;
    return 1;
}

/* The reason a state of ours cannot be restored here, when it is another interface's. */
static int refuse_state(WmrInstance *w, const WmrState *s, const char *what) {
    if (s->magic == w->flavour->state_magic && s->interface != (int32_t)w->interface
        && (s->interface == WMR_CO_SIMULATION || s->interface == WMR_MODEL_EXCHANGE))
        return refuse(w, "%s is a state of a %s instance; this instance is %s", what,
                      interface_name(s->interface), interface_name(w->interface));
    return refuse(w, "%s is not a valid %s state", what, w->flavour->model);
}

int wmr_is_state(const WmrInstance *w, const void *p) {
    return p != NULL && ((const WmrState *)p)->magic == w->flavour->state_magic;
}

/* *state if it is one of ours (the standard lets the caller pass a state to overwrite),
 * else fresh memory; NULL when out of memory. */
static WmrState *reuse_or_new(const WmrInstance *w, void *state) {
    if (wmr_is_state(w, state)) return (WmrState *)state;
    return w->alloc ? (WmrState *)w->alloc(1, sizeof(WmrState))
                    : (WmrState *)calloc(1, sizeof(WmrState));
}

int wmr_state_get(WmrInstance *w, void **state) {
    WmrState *snap;
    if (state == NULL) return refuse(w, "%s is NULL", w->flavour->state_arg);
    snap = reuse_or_new(w, *state);
    if (snap == NULL) return refuse(w, "out of memory");
    *snap = w->cur;
    *state = snap;
    return 1;
}

int wmr_state_set(WmrInstance *w, const void *state) {
    if (state == NULL) return refuse(w, "%s is NULL", w->flavour->state_arg);
    if (!state_valid(w, (const WmrState *)state))
        return refuse_state(w, (const WmrState *)state, w->flavour->state_arg);
    w->cur = *(const WmrState *)state;
    return 1;
}

int wmr_state_free(WmrInstance *w, void **state) {
    if (state == NULL) return 1;
    if (*state != NULL) {
        WmrState *snap = (WmrState *)*state;
        if (!wmr_is_state(w, snap))
            return refuse(w, "%s is not a %s state", w->flavour->state_arg, w->flavour->model);
        snap->magic = 0;
        if (w->release) w->release(snap); else free(snap);
    }
    *state = NULL;
    return 1;
}

int wmr_state_size(WmrInstance *w, const void *state, size_t *size) {
    if (size == NULL) return refuse(w, "size is NULL");
    if (!wmr_is_state(w, state))
        return refuse(w, "%s is not a %s state", w->flavour->state_arg, w->flavour->model);
    *size = sizeof(WmrState);
    return 1;
}

int wmr_state_serialize(WmrInstance *w, const void *state, void *buffer, size_t size) {
    if (!wmr_is_state(w, state))
        return refuse(w, "%s is not a %s state", w->flavour->state_arg, w->flavour->model);
    if (buffer == NULL || size < sizeof(WmrState))
        return refuse(w, "buffer is NULL or smaller than %zu bytes", sizeof(WmrState));
    memcpy(buffer, state, sizeof(WmrState));
    return 1;
}

int wmr_state_deserialize(WmrInstance *w, const void *buffer, size_t size, void **state) {
    WmrState tmp;
    WmrState *snap;
    if (state == NULL || buffer == NULL)
        return refuse(w, "serializedState or %s is NULL", w->flavour->state_arg);
    if (size != sizeof(WmrState))
        return refuse(w, "size %zu differs from the %zu bytes of a serialized %s state", size,
                      sizeof(WmrState), w->flavour->model);
    memcpy(&tmp, buffer, sizeof tmp);
    if (!state_valid(w, &tmp)) return refuse_state(w, &tmp, "the serialized state");
    snap = reuse_or_new(w, *state);
    if (snap == NULL) return refuse(w, "out of memory");
    *snap = tmp;
    *state = snap;
    return 1;
}

/* ---------------------------------------------------------------- logging */

void wmr_set_logger(WmrInstance *w, WmrLogSink sink, const void *ctx, int escape_percent,
                    int logging_on) {
    w->sink = sink;
    w->log_ctx = ctx;
    w->escape_percent = escape_percent;
    w->logging_on = logging_on;
}

static void vlog(const WmrInstance *w, int error, const char *category, const char *fmt,
                 va_list ap) {
    char raw[1024], esc[2048];
    size_t i, j;
    if (w->sink == NULL) return;
    vsnprintf(raw, sizeof raw, fmt, ap);
    if (!w->escape_percent) {
        w->sink(w->log_ctx, error, category, raw);
        return;
    }
    /* The logger's message is itself a printf format: escape '%' so text is literal. */
    for (i = 0, j = 0; raw[i] != '\0' && j + 2 < sizeof esc; i++) {
        if (raw[i] == '%') esc[j++] = '%';
        esc[j++] = raw[i];
    }
    esc[j] = '\0';
    w->sink(w->log_ctx, error, category, esc);
}

void wmr_log_call(const WmrInstance *w, const char *fmt, ...) {
    va_list ap;
    if (!w->logging_on) return;
    va_start(ap, fmt);
    vlog(w, 0, "logCalls", fmt, ap);
    va_end(ap);
}

void wmr_vfail(WmrInstance *w, const char *fmt, va_list ap) {
    vlog(w, 1, "logStatusError", fmt, ap);
    w->cur.phase = WMR_PHASE_ERROR;
}

static void fail(WmrInstance *w, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    wmr_vfail(w, fmt, ap);
    va_end(ap);
}

int wmr_enter(WmrInstance *w, const char *fn, int allowed, const char *state) {
    if (!(w->cur.phase & allowed)) {
        fail(w, "%s: illegal call sequence: not allowed in state %s", fn, state);
        return 0;
    }
    wmr_log_call(w, "%s", fn);
    return 1;
}

int wmr_enter_interface(WmrInstance *w, const char *fn, WmrInterface iface, int allowed,
                        const char *state, const char *why) {
    if (w->interface != iface) {
        fail(w, "%s: not supported for this instance: %s", fn, why);
        return 0;
    }
    return wmr_enter(w, fn, allowed, state);
}
