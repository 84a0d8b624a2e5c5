/* The FMI-independent part of a plant instance; see instance.h. */
#include "instance.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define WMR_NAME(name, ...) #name,
static const char *const input_names[WMR_N_INPUTS] = {WMR_INPUTS(WMR_NAME)};
static const char *const output_names[WMR_N_OUTPUTS] = {WMR_OUTPUTS(WMR_NAME)};
#undef WMR_NAME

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
    } else if (vr < WMR_N_VARIABLES) {
        v.name = output_names[vr - WMR_VR_OUTPUT0];
        v.causality = WMR_OUTPUT;
    } else if (vr == WMR_VR_TIME && fl->has_time_variable) {
        v.name = "time";
        v.causality = WMR_INDEPENDENT;
    }
    return v;
}

static double *input_ptr(WmrInputs *u, int k) {
    return (double *)((char *)u + input_offsets[k]);
}

static double output_value(const WmrOutputs *y, int k) {
    return *(const double *)((const char *)y + output_offsets[k]);
}

/* ---------------------------------------------------------------- life cycle */

void wmr_instance_init(WmrInstance *w, const WmrFlavour *fl, WmrAlloc alloc, WmrFree release) {
    memset(w, 0, sizeof *w);
    w->flavour = fl;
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

void wmr_current_outputs(const WmrInstance *w, WmrOutputs *y) {
    double s0[WMR_NSTATES];
    const double *s = w->cur.s;
    /* Before exiting initialization the state is the one x0..omega0 would give. */
    if (w->cur.phase == WMR_PHASE_INIT) {
        wmr_initial_state(&w->cur.p, s0);
        s = s0;
    }
    wmr_outputs(&w->cur.p, s, &w->cur.u, y);
}

int wmr_get_real(WmrInstance *w, const WmrOutputs *y, uint32_t vr, double *value) {
    switch (wmr_variable(w->flavour, vr).causality) {
    case WMR_PARAMETER: *value = *wmr_param_ptr(&w->cur.p, (int)vr); return 1;
    case WMR_INPUT: *value = *input_ptr(&w->cur.u, (int)(vr - WMR_VR_INPUT0)); return 1;
    case WMR_OUTPUT: *value = output_value(y, (int)(vr - WMR_VR_OUTPUT0)); return 1;
    case WMR_INDEPENDENT: *value = w->cur.time; return 1;
    default: return refuse(w, "unknown value reference %u", (unsigned)vr);
    }
}

int wmr_set_real(WmrInstance *w, WmrState *staged, uint32_t vr, double x) {
    const WmrVariable v = wmr_variable(w->flavour, vr);
    switch (v.causality) {
    case WMR_PARAMETER:
        if (staged->phase == WMR_PHASE_STEP) {
            /* A tunable parameter takes effect from the next step, so it must be valid now;
             * the others are checked together when initialization ends. */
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

/* A state that can be restored: ours, of this format, in a phase a state is taken in,
 * with finite values and, once initialization has been left, valid parameters. */
static int state_valid(const WmrInstance *w, const WmrState *s) {
    char msg[256];
    if (s->magic != w->flavour->state_magic || s->version != WMR_STATE_VERSION
        || s->size != (uint32_t)sizeof(WmrState))
        return 0;
    if (s->phase != WMR_PHASE_INSTANTIATED && s->phase != WMR_PHASE_INIT
        && s->phase != WMR_PHASE_STEP && s->phase != WMR_PHASE_TERMINATED)
        return 0;
    if (!all_finite(s)) return 0;
    /* Parameters are only guaranteed valid once initialization has been left. */
    if ((s->phase == WMR_PHASE_STEP || s->phase == WMR_PHASE_TERMINATED)
        && !wmr_check_params(&s->p, msg, sizeof msg))
        return 0;
    return 1;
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
        return refuse(w, "%s is not a valid %s state", w->flavour->state_arg, w->flavour->model);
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
    if (!state_valid(w, &tmp))
        return refuse(w, "the bytes are not a valid %s state", w->flavour->model);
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
