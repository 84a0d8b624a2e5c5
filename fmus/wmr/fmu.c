/*
 * FMI 2.0 co-simulation interface of the plant FMU "WMR" (wheeled mobile robot with
 * DC motors). The equations live in model.c; this file only maps FMI calls onto them.
 *
 * Design choices worth knowing:
 *  - Everything lives in the instance struct: several instances are independent.
 *  - The FMI state machine is enforced. Any call that returns fmi2Error moves the
 *    instance to the error state, as the standard prescribes; from there only
 *    fmi2Reset, fmi2SetFMUstate (of a state taken earlier), fmi2Get* (for debugging)
 *    and fmi2FreeInstance are accepted.
 *  - Errors are always reported through the logger (category "logStatusError"), even
 *    with loggingOn = false, because a silent fmi2Error is useless to the user.
 *  - Value references: 0..21 parameters (order of WmrParams), 22..25 inputs,
 *    26..34 outputs; see modelDescription.xml.
 */
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model.h"

#define WMR_GUID "{5b0c6f1e-8d7a-4a52-9c1b-2f4e6d8a3c71}"

#define VR_INPUT0 22
#define VR_OUTPUT0 26
#define N_INPUTS 4
#define N_OUTPUTS 9
#define N_VARIABLES (VR_OUTPUT0 + N_OUTPUTS)

/* A doStep that needs more substeps than this would freeze the caller for minutes;
 * it is refused rather than run. */
#define MAX_SUBSTEPS 100000000L

#define INSTANCE_MAGIC 0x574d5231u /* "WMR1" */
#define SNAPSHOT_MAGIC 0x574d5253u /* "WMRS" */
#define SNAPSHOT_VERSION 1u

typedef enum {
    ST_INSTANTIATED = 1,
    ST_INIT = 2,
    ST_STEP_COMPLETE = 4,
    ST_TERMINATED = 8,
    ST_ERROR = 16
} MachineState;

#define ST_ANY (ST_INSTANTIATED | ST_INIT | ST_STEP_COMPLETE | ST_TERMINATED | ST_ERROR)

static const char *state_name(int st) {
    switch (st) {
    case ST_INSTANTIATED: return "instantiated";
    case ST_INIT: return "initializationMode";
    case ST_STEP_COMPLETE: return "stepComplete";
    case ST_TERMINATED: return "terminated";
    case ST_ERROR: return "error";
    default: return "unknown";
    }
}

/* Everything that fmi2GetFMUstate saves; plain data so it serializes by memcpy. */
typedef struct {
    uint32_t magic;
    uint32_t version;
    uint32_t size;
    int32_t machine;
    WmrParams p;
    WmrInputs u;
    double s[WMR_NSTATES];
    double time;
    double start_time;
} Snapshot;

typedef struct {
    uint32_t magic;
    char *name;
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory alloc_mem;
    fmi2CallbackFreeMemory free_mem;
    fmi2ComponentEnvironment env;
    int logging_on;
    Snapshot cur; /* the live state of the instance, same layout as a snapshot */
} Instance;

static const char *const log_categories[] = {"logStatusError", "logStatusWarning", "logCalls"};
#define N_LOG_CATEGORIES (sizeof log_categories / sizeof log_categories[0])

/* ---------------------------------------------------------------- logging */

static void vlog(const Instance *inst, fmi2Status status, const char *category, const char *fmt,
                 va_list ap) {
    char raw[1024], esc[2048];
    size_t i, j;
    if (inst == NULL || inst->logger == NULL) return;
    vsnprintf(raw, sizeof raw, fmt, ap);
    /* The logger's message is itself a printf format: escape '%' so text is literal. */
    for (i = 0, j = 0; raw[i] != '\0' && j + 2 < sizeof esc; i++) {
        if (raw[i] == '%') esc[j++] = '%';
        esc[j++] = raw[i];
    }
    esc[j] = '\0';
    inst->logger(inst->env, inst->name ? inst->name : "WMR", status, category, esc);
}

static void log_debug(const Instance *inst, const char *fmt, ...) {
    va_list ap;
    if (inst == NULL || !inst->logging_on) return;
    va_start(ap, fmt);
    vlog(inst, fmi2OK, "logCalls", fmt, ap);
    va_end(ap);
}

/* Logs the message, moves the instance to the error state and returns fmi2Error. */
static fmi2Status fail(Instance *inst, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vlog(inst, fmi2Error, "logStatusError", fmt, ap);
    va_end(ap);
    if (inst != NULL) inst->cur.machine = ST_ERROR;
    return fmi2Error;
}

/* Checks the handle and that the call is allowed in the current state. */
static Instance *enter(fmi2Component c, const char *fn, int allowed, fmi2Status *st) {
    Instance *inst = (Instance *)c;
    if (inst == NULL || inst->magic != INSTANCE_MAGIC) {
        *st = fmi2Error; /* no logger is reachable without a valid instance */
        return NULL;
    }
    if (!(inst->cur.machine & allowed)) {
        *st = fail(inst, "%s: illegal call sequence: not allowed in state %s", fn,
                   state_name(inst->cur.machine));
        return NULL;
    }
    log_debug(inst, "%s", fn);
    *st = fmi2OK;
    return inst;
}

#define BEGIN(fn, allowed)                                  \
    fmi2Status status_;                                     \
    Instance *inst = enter(c, fn, (allowed), &status_);     \
    if (inst == NULL) return status_

/* ---------------------------------------------------------------- helpers */

static void set_defaults(Instance *inst) {
    memset(&inst->cur, 0, sizeof inst->cur);
    inst->cur.magic = SNAPSHOT_MAGIC;
    inst->cur.version = SNAPSHOT_VERSION;
    inst->cur.size = (uint32_t)sizeof(Snapshot);
    inst->cur.machine = ST_INSTANTIATED;
    wmr_default_params(&inst->cur.p);
    wmr_initial_state(&inst->cur.p, inst->cur.s);
}

static const char *input_name(int k) {
    static const char *const names[N_INPUTS] = {"u_r", "u_l", "tau_d_v", "tau_d_w"};
    return names[k];
}

static const char *output_name(int k) {
    static const char *const names[N_OUTPUTS] = {"x", "y", "theta", "v", "omega",
                                                 "i_r", "i_l", "w_r", "w_l"};
    return names[k];
}

static double *input_ptr(WmrInputs *u, int k) {
    switch (k) {
    case 0: return &u->u_r;
    case 1: return &u->u_l;
    case 2: return &u->tau_d_v;
    default: return &u->tau_d_w;
    }
}

static double output_value(const WmrOutputs *y, int k) {
    const double v[N_OUTPUTS] = {y->x, y->y, y->theta, y->v, y->omega,
                                 y->i_r, y->i_l, y->w_r, y->w_l};
    return v[k];
}

static int all_finite(const Snapshot *s) {
    WmrParams p = s->p;
    WmrInputs u = s->u;
    for (int k = 0; k < WMR_NPARAMS; k++)
        if (!isfinite(*wmr_param_ptr(&p, k))) return 0;
    for (int k = 0; k < N_INPUTS; k++)
        if (!isfinite(*input_ptr(&u, k))) return 0;
    for (int k = 0; k < WMR_NSTATES; k++)
        if (!isfinite(s->s[k])) return 0;
    return isfinite(s->time) && isfinite(s->start_time);
}

/* ------------------------------------------------------- common functions */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    BEGIN("fmi2SetDebugLogging", ST_ANY);
    if (nCategories > 0 && categories == NULL)
        return fail(inst, "fmi2SetDebugLogging: categories is NULL but nCategories = %zu",
                    nCategories);
    for (size_t i = 0; i < nCategories; i++) {
        int known = 0;
        if (categories[i] == NULL)
            return fail(inst, "fmi2SetDebugLogging: categories[%zu] is NULL", i);
        for (size_t k = 0; k < N_LOG_CATEGORIES; k++)
            if (strcmp(categories[i], log_categories[k]) == 0) known = 1;
        if (!known)
            return fail(inst, "fmi2SetDebugLogging: unknown log category \"%s\"", categories[i]);
    }
    inst->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    Instance tmp;
    Instance *inst;
    const char *name = instanceName ? instanceName : "WMR";
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL) return NULL;
    /* A throw-away instance so that errors before allocation can still be logged. */
    memset(&tmp, 0, sizeof tmp);
    tmp.logger = functions->logger;
    tmp.env = functions->componentEnvironment;
    tmp.name = (char *)name;
    if (instanceName == NULL || instanceName[0] == '\0') {
        fail(&tmp, "fmi2Instantiate: instanceName must be a non-empty string");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        fail(&tmp, "fmi2Instantiate: fmuType must be fmi2CoSimulation; WMR has no "
                   "model-exchange interface");
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, WMR_GUID) != 0) {
        fail(&tmp, "fmi2Instantiate: fmuGUID \"%s\" does not match \"%s\" of this binary",
             fmuGUID ? fmuGUID : "(null)", WMR_GUID);
        return NULL;
    }
    inst = functions->allocateMemory ? (Instance *)functions->allocateMemory(1, sizeof *inst)
                                     : (Instance *)calloc(1, sizeof *inst);
    if (inst == NULL) {
        fail(&tmp, "fmi2Instantiate: out of memory");
        return NULL;
    }
    memset(inst, 0, sizeof *inst);
    inst->alloc_mem = functions->allocateMemory;
    inst->free_mem = functions->allocateMemory ? functions->freeMemory : NULL;
    inst->name = (char *)malloc(strlen(name) + 1);
    if (inst->name == NULL) {
        if (inst->free_mem) inst->free_mem(inst); else free(inst);
        fail(&tmp, "fmi2Instantiate: out of memory");
        return NULL;
    }
    strcpy(inst->name, name);
    inst->magic = INSTANCE_MAGIC;
    inst->logger = functions->logger;
    inst->env = functions->componentEnvironment;
    inst->logging_on = loggingOn ? 1 : 0;
    set_defaults(inst);
    log_debug(inst, "fmi2Instantiate: instance \"%s\" created", name);
    return (fmi2Component)inst;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (inst == NULL || inst->magic != INSTANCE_MAGIC) return;
    inst->magic = 0; /* a second free of the same pointer is then a no-op, not a crash */
    free(inst->name);
    inst->name = NULL;
    if (inst->free_mem) inst->free_mem(inst); else free(inst);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    BEGIN("fmi2SetupExperiment", ST_INSTANTIATED);
    (void)toleranceDefined; /* fixed-step RK4: the step is set by h_max, not a tolerance */
    (void)tolerance;
    if (!isfinite(startTime))
        return fail(inst, "fmi2SetupExperiment: startTime = %g is not finite", startTime);
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime))
        return fail(inst, "fmi2SetupExperiment: stopTime = %g must be finite and >= startTime"
                    " = %g", stopTime, startTime);
    inst->cur.start_time = startTime;
    inst->cur.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    BEGIN("fmi2EnterInitializationMode", ST_INSTANTIATED);
    inst->cur.machine = ST_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    char msg[256];
    BEGIN("fmi2ExitInitializationMode", ST_INIT);
    if (!wmr_check_params(&inst->cur.p, msg, sizeof msg))
        return fail(inst, "fmi2ExitInitializationMode: %s", msg);
    wmr_initial_state(&inst->cur.p, inst->cur.s);
    inst->cur.time = inst->cur.start_time;
    inst->cur.machine = ST_STEP_COMPLETE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    BEGIN("fmi2Terminate", ST_STEP_COMPLETE);
    inst->cur.machine = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    BEGIN("fmi2Reset", ST_ANY);
    set_defaults(inst);
    return fmi2OK;
}

/* ------------------------------------------------------- get and set */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    WmrOutputs y;
    double s0[WMR_NSTATES];
    const double *s;
    BEGIN("fmi2GetReal", ST_INIT | ST_STEP_COMPLETE | ST_TERMINATED | ST_ERROR);
    if (nvr == 0) return fmi2OK;
    if (vr == NULL || value == NULL)
        return fail(inst, "fmi2GetReal: vr or value is NULL with nvr = %zu", nvr);
    /* Before exiting initialization the state is the one x0..omega0 would give. */
    if (inst->cur.machine == ST_INIT) {
        wmr_initial_state(&inst->cur.p, s0);
        s = s0;
    } else {
        s = inst->cur.s;
    }
    wmr_outputs(&inst->cur.p, s, &inst->cur.u, &y);
    for (size_t i = 0; i < nvr; i++) {
        const fmi2ValueReference r = vr[i];
        if (r < WMR_NPARAMS) {
            value[i] = *wmr_param_ptr(&inst->cur.p, (int)r);
        } else if (r < VR_OUTPUT0) {
            value[i] = *input_ptr(&inst->cur.u, (int)(r - VR_INPUT0));
        } else if (r < N_VARIABLES) {
            value[i] = output_value(&y, (int)(r - VR_OUTPUT0));
        } else {
            return fail(inst, "fmi2GetReal: unknown value reference %u", (unsigned)r);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    WmrParams p;
    WmrInputs u;
    BEGIN("fmi2SetReal", ST_INSTANTIATED | ST_INIT | ST_STEP_COMPLETE);
    if (nvr == 0) return fmi2OK;
    if (vr == NULL || value == NULL)
        return fail(inst, "fmi2SetReal: vr or value is NULL with nvr = %zu", nvr);
    /* Work on copies so that a refused call leaves no half-applied values behind. */
    p = inst->cur.p;
    u = inst->cur.u;
    for (size_t i = 0; i < nvr; i++) {
        const fmi2ValueReference r = vr[i];
        const double x = value[i];
        if (r < WMR_NPARAMS) {
            const char *name = wmr_param_table[r].name;
            if (inst->cur.machine == ST_STEP_COMPLETE)
                return fail(inst, "fmi2SetReal: parameter %s has variability \"fixed\" and "
                            "cannot be set after fmi2ExitInitializationMode", name);
            if (!isfinite(x))
                return fail(inst, "fmi2SetReal: parameter %s = %g is not finite", name, x);
            *wmr_param_ptr(&p, (int)r) = x;
        } else if (r < VR_OUTPUT0) {
            const char *name = input_name((int)(r - VR_INPUT0));
            if (!isfinite(x))
                return fail(inst, "fmi2SetReal: input %s = %g is not finite", name, x);
            *input_ptr(&u, (int)(r - VR_INPUT0)) = x;
        } else if (r < N_VARIABLES) {
            return fail(inst, "fmi2SetReal: %s is an output and cannot be set",
                        output_name((int)(r - VR_OUTPUT0)));
        } else {
            return fail(inst, "fmi2SetReal: unknown value reference %u", (unsigned)r);
        }
    }
    inst->cur.p = p;
    inst->cur.u = u;
    return fmi2OK;
}

/* WMR has only Real variables: other types accept empty requests only. */
static fmi2Status no_such_type(Instance *inst, const char *fn, const fmi2ValueReference vr[],
                               size_t nvr) {
    if (nvr == 0) return fmi2OK;
    return fail(inst, "%s: unknown value reference %u (WMR has only Real variables)", fn,
                vr ? (unsigned)vr[0] : 0u);
}

#define GET_STATES (ST_INIT | ST_STEP_COMPLETE | ST_TERMINATED | ST_ERROR)
#define SET_STATES (ST_INSTANTIATED | ST_INIT | ST_STEP_COMPLETE)

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    BEGIN("fmi2GetInteger", GET_STATES);
    (void)value;
    return no_such_type(inst, "fmi2GetInteger", vr, nvr);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    BEGIN("fmi2GetBoolean", GET_STATES);
    (void)value;
    return no_such_type(inst, "fmi2GetBoolean", vr, nvr);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    BEGIN("fmi2GetString", GET_STATES);
    (void)value;
    return no_such_type(inst, "fmi2GetString", vr, nvr);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    BEGIN("fmi2SetInteger", SET_STATES);
    (void)value;
    return no_such_type(inst, "fmi2SetInteger", vr, nvr);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    BEGIN("fmi2SetBoolean", SET_STATES);
    (void)value;
    return no_such_type(inst, "fmi2SetBoolean", vr, nvr);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    BEGIN("fmi2SetString", SET_STATES);
    (void)value;
    return no_such_type(inst, "fmi2SetString", vr, nvr);
}

/* ------------------------------------------------------- FMU state */

#define SNAP_STATES (ST_INSTANTIATED | ST_INIT | ST_STEP_COMPLETE | ST_TERMINATED)

static int snapshot_ok(const Snapshot *s) {
    char msg[256];
    if (s->magic != SNAPSHOT_MAGIC || s->version != SNAPSHOT_VERSION
        || s->size != (uint32_t)sizeof(Snapshot))
        return 0;
    if (s->machine != ST_INSTANTIATED && s->machine != ST_INIT
        && s->machine != ST_STEP_COMPLETE && s->machine != ST_TERMINATED)
        return 0;
    if (!all_finite(s)) return 0;
    /* Parameters are only guaranteed valid once initialization has been left. */
    if ((s->machine == ST_STEP_COMPLETE || s->machine == ST_TERMINATED)
        && !wmr_check_params(&s->p, msg, sizeof msg))
        return 0;
    return 1;
}

static Snapshot *new_snapshot(Instance *inst) {
    return inst->alloc_mem ? (Snapshot *)inst->alloc_mem(1, sizeof(Snapshot))
                           : (Snapshot *)calloc(1, sizeof(Snapshot));
}

static void free_snapshot(Instance *inst, Snapshot *s) {
    if (s == NULL) return;
    s->magic = 0;
    if (inst->free_mem) inst->free_mem(s); else free(s);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Snapshot *snap;
    BEGIN("fmi2GetFMUstate", SNAP_STATES);
    if (FMUstate == NULL) return fail(inst, "fmi2GetFMUstate: FMUstate is NULL");
    snap = (Snapshot *)*FMUstate;
    /* The standard lets the caller pass a state to overwrite; reuse it if it is ours. */
    if (snap == NULL || snap->magic != SNAPSHOT_MAGIC) {
        snap = new_snapshot(inst);
        if (snap == NULL) return fail(inst, "fmi2GetFMUstate: out of memory");
    }
    *snap = inst->cur;
    *FMUstate = (fmi2FMUstate)snap;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    const Snapshot *snap = (const Snapshot *)FMUstate;
    BEGIN("fmi2SetFMUstate", SNAP_STATES | ST_ERROR);
    if (snap == NULL) return fail(inst, "fmi2SetFMUstate: FMUstate is NULL");
    if (!snapshot_ok(snap))
        return fail(inst, "fmi2SetFMUstate: FMUstate is not a valid WMR state");
    inst->cur = *snap;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    BEGIN("fmi2FreeFMUstate", ST_ANY);
    if (FMUstate == NULL) return fmi2OK;
    if (*FMUstate != NULL) {
        Snapshot *snap = (Snapshot *)*FMUstate;
        if (snap->magic != SNAPSHOT_MAGIC)
            return fail(inst, "fmi2FreeFMUstate: FMUstate is not a WMR state");
        free_snapshot(inst, snap);
    }
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    BEGIN("fmi2SerializedFMUstateSize", ST_ANY);
    if (size == NULL) return fail(inst, "fmi2SerializedFMUstateSize: size is NULL");
    if (FMUstate == NULL || ((Snapshot *)FMUstate)->magic != SNAPSHOT_MAGIC)
        return fail(inst, "fmi2SerializedFMUstateSize: FMUstate is not a WMR state");
    *size = sizeof(Snapshot);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serialized[],
                                 size_t size) {
    BEGIN("fmi2SerializeFMUstate", ST_ANY);
    if (FMUstate == NULL || ((Snapshot *)FMUstate)->magic != SNAPSHOT_MAGIC)
        return fail(inst, "fmi2SerializeFMUstate: FMUstate is not a WMR state");
    if (serialized == NULL || size < sizeof(Snapshot))
        return fail(inst, "fmi2SerializeFMUstate: buffer is NULL or smaller than %zu bytes",
                    sizeof(Snapshot));
    memcpy(serialized, FMUstate, sizeof(Snapshot));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    Snapshot tmp;
    Snapshot *snap;
    BEGIN("fmi2DeSerializeFMUstate", ST_ANY);
    if (FMUstate == NULL || serialized == NULL)
        return fail(inst, "fmi2DeSerializeFMUstate: serializedState or FMUstate is NULL");
    if (size != sizeof(Snapshot))
        return fail(inst, "fmi2DeSerializeFMUstate: size %zu differs from the %zu bytes of a "
                    "serialized WMR state", size, sizeof(Snapshot));
    memcpy(&tmp, serialized, sizeof tmp);
    if (!snapshot_ok(&tmp))
        return fail(inst, "fmi2DeSerializeFMUstate: the bytes are not a valid WMR state");
    snap = (Snapshot *)*FMUstate;
    if (snap == NULL || snap->magic != SNAPSHOT_MAGIC) {
        snap = new_snapshot(inst);
        if (snap == NULL) return fail(inst, "fmi2DeSerializeFMUstate: out of memory");
    }
    *snap = tmp;
    *FMUstate = (fmi2FMUstate)snap;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    BEGIN("fmi2GetDirectionalDerivative", ST_ANY);
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown;
    (void)dvKnown; (void)dvUnknown;
    return fail(inst, "fmi2GetDirectionalDerivative: not provided by WMR "
                      "(providesDirectionalDerivative=\"false\")");
}

/* ------------------------------------------------------- co-simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    BEGIN("fmi2SetRealInputDerivatives", ST_ANY);
    (void)vr; (void)nvr; (void)order; (void)value;
    return fail(inst, "fmi2SetRealInputDerivatives: WMR holds inputs constant "
                      "(canInterpolateInputs=\"false\")");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    BEGIN("fmi2GetRealOutputDerivatives", ST_ANY);
    (void)vr; (void)nvr; (void)order; (void)value;
    return fail(inst, "fmi2GetRealOutputDerivatives: not provided by WMR "
                      "(maxOutputDerivativeOrder=\"0\")");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    double s[WMR_NSTATES];
    double t_now, tol;
    BEGIN("fmi2DoStep", ST_STEP_COMPLETE);
    (void)noSetFMUStatePriorToCurrentPoint; /* states are small: nothing to release early */
    t_now = inst->cur.time;
    if (!isfinite(currentCommunicationPoint))
        return fail(inst, "fmi2DoStep: currentCommunicationPoint = %g is not finite",
                    currentCommunicationPoint);
    tol = 1e-9 * fmax(1.0, fabs(t_now));
    if (fabs(currentCommunicationPoint - t_now) > tol)
        return fail(inst, "fmi2DoStep: currentCommunicationPoint = %.17g differs from the FMU "
                    "time %.17g", currentCommunicationPoint, t_now);
    if (!(isfinite(communicationStepSize) && communicationStepSize > 0))
        return fail(inst, "fmi2DoStep: communicationStepSize = %g must be finite and > 0",
                    communicationStepSize);
    if (communicationStepSize / inst->cur.p.h_max > (double)MAX_SUBSTEPS)
        return fail(inst, "fmi2DoStep: communicationStepSize = %g with h_max = %g needs more "
                    "than %ld RK4 substeps", communicationStepSize, inst->cur.p.h_max,
                    MAX_SUBSTEPS);
    /* Integrate a copy: on failure the instance keeps the last good state for rollback. */
    memcpy(s, inst->cur.s, sizeof s);
    wmr_integrate(&inst->cur.p, s, &inst->cur.u, communicationStepSize);
    for (int j = 0; j < WMR_NSTATES; j++)
        if (!isfinite(s[j]))
            return fail(inst, "fmi2DoStep: the state became non-finite in the step from t = %g"
                        " (h = %g)", t_now, communicationStepSize);
    memcpy(inst->cur.s, s, sizeof s);
    /* The master's own clock is the reference; following it avoids drift between both. */
    inst->cur.time = currentCommunicationPoint + communicationStepSize;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    BEGIN("fmi2CancelStep", ST_ANY);
    return fail(inst, "fmi2CancelStep: WMR steps synchronously; there is no step to cancel");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    BEGIN("fmi2GetStatus", ST_ANY);
    (void)s;
    (void)value;
    return fmi2Discard; /* only meaningful for asynchronous doStep, which WMR has not */
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    BEGIN("fmi2GetRealStatus", ST_ANY);
    if (s == fmi2LastSuccessfulTime && value != NULL) {
        *value = inst->cur.time;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    BEGIN("fmi2GetIntegerStatus", ST_ANY);
    (void)s;
    (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    BEGIN("fmi2GetBooleanStatus", ST_ANY);
    (void)s;
    (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    BEGIN("fmi2GetStringStatus", ST_ANY);
    (void)s;
    (void)value;
    return fmi2Discard;
}
