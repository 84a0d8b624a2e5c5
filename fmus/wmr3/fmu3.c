/*
 * FMI 3.0 co-simulation interface of the plant FMU "WMR3": the same wheeled mobile robot
 * with DC motors as the FMI 2.0 FMU "WMR". The equations are those of ../wmr/model.c,
 * compiled together with this file (never copied); this file only maps FMI 3 calls onto
 * them.
 *
 * Design choices worth knowing (mirroring ../wmr/fmu.c):
 *  - Everything lives in the instance struct: several instances are independent.
 *  - The FMI 3 co-simulation state machine is enforced for the modes WMR3 has:
 *    Instantiated -> InitializationMode -> StepMode -> Terminated, and Error. There is
 *    no event mode (hasEventMode="false"), no configuration mode, no clocks. Any call
 *    that returns fmi3Error moves the instance to the error state; from there only
 *    fmi3Reset, fmi3SetFMUState (of a state taken earlier), fmi3Get* (for debugging)
 *    and fmi3FreeInstance are accepted.
 *  - Errors are always reported through the logger (category "logStatusError"), even
 *    with loggingOn = false, because a silent fmi3Error is useless to the user.
 *  - Every function of fmi3Functions.h is exported (importers such as FMPy resolve all
 *    of them); those WMR3 does not support log "not supported" and return fmi3Error.
 *  - Value references: 0..21 parameters (order of WmrParams), 22..25 inputs,
 *    26..34 outputs, the same as WMR; 35 is the independent variable "time" that FMI 3
 *    requires (read-only). See modelDescription.xml.
 */
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "model.h"

#define WMR3_TOKEN "{8e2d4b7a-3f61-4c09-a5d8-71b0c9e2f463}"

#define VR_INPUT0 22
#define VR_OUTPUT0 26
#define N_INPUTS 4
#define N_OUTPUTS 9
#define N_VARIABLES (VR_OUTPUT0 + N_OUTPUTS)
#define VR_TIME N_VARIABLES /* the independent variable */

/* A doStep that needs more substeps than this would freeze the caller for minutes;
 * it is refused rather than run. */
#define MAX_SUBSTEPS 100000000L

#define INSTANCE_MAGIC 0x574d5233u /* "WMR3" */
#define SNAPSHOT_MAGIC 0x574d3353u /* "WM3S" */
#define SNAPSHOT_VERSION 1u

typedef enum {
    ST_INSTANTIATED = 1,
    ST_INIT = 2,
    ST_STEP = 4,
    ST_TERMINATED = 8,
    ST_ERROR = 16
} MachineState;

#define ST_ANY (ST_INSTANTIATED | ST_INIT | ST_STEP | ST_TERMINATED | ST_ERROR)

static const char *state_name(int st) {
    switch (st) {
    case ST_INSTANTIATED: return "Instantiated";
    case ST_INIT: return "InitializationMode";
    case ST_STEP: return "StepMode";
    case ST_TERMINATED: return "Terminated";
    case ST_ERROR: return "Error";
    default: return "unknown";
    }
}

/* Everything that fmi3GetFMUState saves; plain data so it serializes by memcpy. */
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
    fmi3LogMessageCallback logger;
    fmi3InstanceEnvironment env;
    int logging_on;
    Snapshot cur; /* the live state of the instance, same layout as a snapshot */
} Instance;

static const char *const log_categories[] = {"logStatusError", "logStatusWarning", "logCalls"};
#define N_LOG_CATEGORIES (sizeof log_categories / sizeof log_categories[0])

/* ---------------------------------------------------------------- logging */

static void vlog(const Instance *inst, fmi3Status status, const char *category, const char *fmt,
                 va_list ap) {
    char msg[1024];
    if (inst == NULL || inst->logger == NULL) return;
    /* FMI 3 passes the message as plain text (FMI 2's logger is a printf format, which
     * ../wmr/fmu.c must escape); the importer tells instances apart by its environment. */
    vsnprintf(msg, sizeof msg, fmt, ap);
    inst->logger(inst->env, status, category, msg);
}

static void log_debug(const Instance *inst, const char *fmt, ...) {
    va_list ap;
    if (inst == NULL || !inst->logging_on) return;
    va_start(ap, fmt);
    vlog(inst, fmi3OK, "logCalls", fmt, ap);
    va_end(ap);
}

/* Logs the message, moves the instance to the error state and returns fmi3Error. */
static fmi3Status fail(Instance *inst, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vlog(inst, fmi3Error, "logStatusError", fmt, ap);
    va_end(ap);
    if (inst != NULL) inst->cur.machine = ST_ERROR;
    return fmi3Error;
}

/* Checks the handle and that the call is allowed in the current state. */
static Instance *enter(fmi3Instance c, const char *fn, int allowed, fmi3Status *st) {
    Instance *inst = (Instance *)c;
    if (inst == NULL || inst->magic != INSTANCE_MAGIC) {
        *st = fmi3Error; /* no logger is reachable without a valid instance */
        return NULL;
    }
    if (!(inst->cur.machine & allowed)) {
        *st = fail(inst, "%s: illegal call sequence: not allowed in state %s", fn,
                   state_name(inst->cur.machine));
        return NULL;
    }
    log_debug(inst, "%s", fn);
    *st = fmi3OK;
    return inst;
}

#define BEGIN(fn, allowed)                                  \
    fmi3Status status_;                                     \
    Instance *inst = enter(instance, fn, (allowed), &status_); \
    if (inst == NULL) return status_

/* A function of fmi3Functions.h that WMR3 does not offer: fmi3Error with a message. */
#define NOT_SUPPORTED(fn, why)                                          \
    do {                                                                \
        BEGIN(fn, ST_ANY);                                              \
        return fail(inst, "%s: not supported by WMR3 (%s)", fn, why);   \
    } while (0)

#define WHY_ME "WMR3 has no model-exchange interface"
#define WHY_SE "WMR3 has no scheduled-execution interface"
#define WHY_EVENTS "WMR3 has no event mode (hasEventMode=\"false\")"
#define WHY_CLOCKS "WMR3 has no clocks"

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

/* --------------------------------------------- inquire version, debug logging */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    BEGIN("fmi3SetDebugLogging", ST_ANY);
    if (nCategories > 0 && categories == NULL)
        return fail(inst, "fmi3SetDebugLogging: categories is NULL but nCategories = %zu",
                    nCategories);
    for (size_t i = 0; i < nCategories; i++) {
        int known = 0;
        if (categories[i] == NULL)
            return fail(inst, "fmi3SetDebugLogging: categories[%zu] is NULL", i);
        for (size_t k = 0; k < N_LOG_CATEGORIES; k++)
            if (strcmp(categories[i], log_categories[k]) == 0) known = 1;
        if (!known)
            return fail(inst, "fmi3SetDebugLogging: unknown log category \"%s\"", categories[i]);
    }
    inst->logging_on = loggingOn ? 1 : 0;
    return fmi3OK;
}

/* --------------------------------------------- creation and destruction */

/* Logs through a throw-away instance (errors before or without an instance). */
static void log_early(fmi3LogMessageCallback logger, fmi3InstanceEnvironment env,
                      const char *name, const char *fmt, ...) {
    Instance tmp;
    va_list ap;
    memset(&tmp, 0, sizeof tmp);
    tmp.logger = logger;
    tmp.env = env;
    tmp.name = (char *)(name && name[0] ? name : "WMR3");
    va_start(ap, fmt);
    vlog(&tmp, fmi3Error, "logStatusError", fmt, ap);
    va_end(ap);
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    Instance *inst;
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed; /* allowed, but WMR3 never returns early */
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate; /* providesIntermediateUpdate="false": never called */
    if (instanceName == NULL || instanceName[0] == '\0') {
        log_early(logMessage, instanceEnvironment, NULL,
                  "fmi3InstantiateCoSimulation: instanceName must be a non-empty string");
        return NULL;
    }
    if (instantiationToken == NULL || strcmp(instantiationToken, WMR3_TOKEN) != 0) {
        log_early(logMessage, instanceEnvironment, instanceName,
                  "fmi3InstantiateCoSimulation: instantiationToken \"%s\" does not match "
                  "\"%s\" of this binary",
                  instantiationToken ? instantiationToken : "(null)", WMR3_TOKEN);
        return NULL;
    }
    if (eventModeUsed) {
        log_early(logMessage, instanceEnvironment, instanceName,
                  "fmi3InstantiateCoSimulation: eventModeUsed = true, but %s", WHY_EVENTS);
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0) {
        log_early(logMessage, instanceEnvironment, instanceName,
                  "fmi3InstantiateCoSimulation: %zu required intermediate variables "
                  "requested, but WMR3 provides no intermediate update "
                  "(providesIntermediateUpdate=\"false\")", nRequiredIntermediateVariables);
        return NULL;
    }
    inst = (Instance *)calloc(1, sizeof *inst);
    if (inst == NULL) {
        log_early(logMessage, instanceEnvironment, instanceName,
                  "fmi3InstantiateCoSimulation: out of memory");
        return NULL;
    }
    inst->name = (char *)malloc(strlen(instanceName) + 1);
    if (inst->name == NULL) {
        free(inst);
        log_early(logMessage, instanceEnvironment, instanceName,
                  "fmi3InstantiateCoSimulation: out of memory");
        return NULL;
    }
    strcpy(inst->name, instanceName);
    inst->magic = INSTANCE_MAGIC;
    inst->logger = logMessage;
    inst->env = instanceEnvironment;
    inst->logging_on = loggingOn ? 1 : 0;
    set_defaults(inst);
    log_debug(inst, "fmi3InstantiateCoSimulation: instance \"%s\" created", instanceName);
    return (fmi3Instance)inst;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName,
                                          fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    log_early(logMessage, instanceEnvironment, instanceName,
              "fmi3InstantiateModelExchange: not supported by WMR3 (%s)", WHY_ME);
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    log_early(logMessage, instanceEnvironment, instanceName,
              "fmi3InstantiateScheduledExecution: not supported by WMR3 (%s)", WHY_SE);
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    Instance *inst = (Instance *)instance;
    if (inst == NULL || inst->magic != INSTANCE_MAGIC) return;
    inst->magic = 0; /* a second free of the same pointer is then a no-op, not a crash */
    free(inst->name);
    inst->name = NULL;
    free(inst);
}

/* --------------------------------------------- initialization, termination, reset */

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    BEGIN("fmi3EnterInitializationMode", ST_INSTANTIATED);
    (void)toleranceDefined; /* fixed-step RK4: the step is set by h_max, not a tolerance */
    (void)tolerance;
    if (!isfinite(startTime))
        return fail(inst, "fmi3EnterInitializationMode: startTime = %g is not finite",
                    startTime);
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime))
        return fail(inst, "fmi3EnterInitializationMode: stopTime = %g must be finite and >= "
                    "startTime = %g", stopTime, startTime);
    inst->cur.start_time = startTime;
    inst->cur.time = startTime;
    inst->cur.machine = ST_INIT;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    char msg[256];
    BEGIN("fmi3ExitInitializationMode", ST_INIT);
    if (!wmr_check_params(&inst->cur.p, msg, sizeof msg))
        return fail(inst, "fmi3ExitInitializationMode: %s", msg);
    wmr_initial_state(&inst->cur.p, inst->cur.s);
    inst->cur.time = inst->cur.start_time;
    /* Without event mode a co-simulation FMU goes straight to step mode. */
    inst->cur.machine = ST_STEP;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    NOT_SUPPORTED("fmi3EnterEventMode", WHY_EVENTS);
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    BEGIN("fmi3Terminate", ST_STEP);
    inst->cur.machine = ST_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    BEGIN("fmi3Reset", ST_ANY);
    set_defaults(inst);
    return fmi3OK;
}

/* --------------------------------------------- getting and setting Float64 */

#define GET_STATES (ST_INIT | ST_STEP | ST_TERMINATED | ST_ERROR)
#define SET_STATES (ST_INSTANTIATED | ST_INIT | ST_STEP)

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    WmrOutputs y;
    double s0[WMR_NSTATES];
    const double *s;
    BEGIN("fmi3GetFloat64", GET_STATES);
    if (nValues != nValueReferences)
        return fail(inst, "fmi3GetFloat64: nValues = %zu differs from nValueReferences = %zu "
                    "(WMR3 has only scalar variables)", nValues, nValueReferences);
    if (nValueReferences == 0) return fmi3OK;
    if (valueReferences == NULL || values == NULL)
        return fail(inst, "fmi3GetFloat64: valueReferences or values is NULL with "
                    "nValueReferences = %zu", nValueReferences);
    /* Before exiting initialization the state is the one x0..omega0 would give. */
    if (inst->cur.machine == ST_INIT) {
        wmr_initial_state(&inst->cur.p, s0);
        s = s0;
    } else {
        s = inst->cur.s;
    }
    wmr_outputs(&inst->cur.p, s, &inst->cur.u, &y);
    for (size_t i = 0; i < nValueReferences; i++) {
        const fmi3ValueReference r = valueReferences[i];
        if (r < WMR_NPARAMS) {
            values[i] = *wmr_param_ptr(&inst->cur.p, (int)r);
        } else if (r < VR_OUTPUT0) {
            values[i] = *input_ptr(&inst->cur.u, (int)(r - VR_INPUT0));
        } else if (r < N_VARIABLES) {
            values[i] = output_value(&y, (int)(r - VR_OUTPUT0));
        } else if (r == VR_TIME) {
            values[i] = inst->cur.time;
        } else {
            return fail(inst, "fmi3GetFloat64: unknown value reference %u", (unsigned)r);
        }
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[],
                          size_t nValues) {
    WmrParams p;
    WmrInputs u;
    BEGIN("fmi3SetFloat64", SET_STATES);
    if (nValues != nValueReferences)
        return fail(inst, "fmi3SetFloat64: nValues = %zu differs from nValueReferences = %zu "
                    "(WMR3 has only scalar variables)", nValues, nValueReferences);
    if (nValueReferences == 0) return fmi3OK;
    if (valueReferences == NULL || values == NULL)
        return fail(inst, "fmi3SetFloat64: valueReferences or values is NULL with "
                    "nValueReferences = %zu", nValueReferences);
    /* Work on copies so that a refused call leaves no half-applied values behind. */
    p = inst->cur.p;
    u = inst->cur.u;
    for (size_t i = 0; i < nValueReferences; i++) {
        const fmi3ValueReference r = valueReferences[i];
        const double x = values[i];
        if (r < WMR_NPARAMS) {
            const char *name = wmr_param_table[r].name;
            if (inst->cur.machine == ST_STEP)
                return fail(inst, "fmi3SetFloat64: parameter %s has variability \"fixed\" and "
                            "cannot be set after fmi3ExitInitializationMode", name);
            if (!isfinite(x))
                return fail(inst, "fmi3SetFloat64: parameter %s = %g is not finite", name, x);
            *wmr_param_ptr(&p, (int)r) = x;
        } else if (r < VR_OUTPUT0) {
            const char *name = input_name((int)(r - VR_INPUT0));
            if (!isfinite(x))
                return fail(inst, "fmi3SetFloat64: input %s = %g is not finite", name, x);
            *input_ptr(&u, (int)(r - VR_INPUT0)) = x;
        } else if (r < N_VARIABLES) {
            return fail(inst, "fmi3SetFloat64: %s is an output and cannot be set",
                        output_name((int)(r - VR_OUTPUT0)));
        } else if (r == VR_TIME) {
            return fail(inst, "fmi3SetFloat64: time is the independent variable and cannot be "
                        "set (the start time is an argument of fmi3EnterInitializationMode)");
        } else {
            return fail(inst, "fmi3SetFloat64: unknown value reference %u", (unsigned)r);
        }
    }
    inst->cur.p = p;
    inst->cur.u = u;
    return fmi3OK;
}

/* --------------------------------------------- other types: WMR3 has none */

/* Empty requests are fine; any value reference is unknown for these types. */
static fmi3Status no_such_type(Instance *inst, const char *fn,
                               const fmi3ValueReference vr[], size_t nvr) {
    if (nvr == 0) return fmi3OK;
    return fail(inst, "%s: unknown value reference %u (WMR3 has only Float64 variables)", fn,
                vr ? (unsigned)vr[0] : 0u);
}

#define GETTER(T, fn)                                                                   \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference valueReferences[],    \
                  size_t nValueReferences, T values[], size_t nValues) {                \
        BEGIN(#fn, GET_STATES);                                                         \
        (void)values;                                                                   \
        (void)nValues;                                                                  \
        return no_such_type(inst, #fn, valueReferences, nValueReferences);              \
    }

#define SETTER(T, fn)                                                                   \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference valueReferences[],    \
                  size_t nValueReferences, const T values[], size_t nValues) {          \
        BEGIN(#fn, SET_STATES);                                                         \
        (void)values;                                                                   \
        (void)nValues;                                                                  \
        return no_such_type(inst, #fn, valueReferences, nValueReferences);              \
    }

GETTER(fmi3Float32, fmi3GetFloat32)
GETTER(fmi3Int8, fmi3GetInt8)
GETTER(fmi3UInt8, fmi3GetUInt8)
GETTER(fmi3Int16, fmi3GetInt16)
GETTER(fmi3UInt16, fmi3GetUInt16)
GETTER(fmi3Int32, fmi3GetInt32)
GETTER(fmi3UInt32, fmi3GetUInt32)
GETTER(fmi3Int64, fmi3GetInt64)
GETTER(fmi3UInt64, fmi3GetUInt64)
GETTER(fmi3Boolean, fmi3GetBoolean)
GETTER(fmi3String, fmi3GetString)

SETTER(fmi3Float32, fmi3SetFloat32)
SETTER(fmi3Int8, fmi3SetInt8)
SETTER(fmi3UInt8, fmi3SetUInt8)
SETTER(fmi3Int16, fmi3SetInt16)
SETTER(fmi3UInt16, fmi3SetUInt16)
SETTER(fmi3Int32, fmi3SetInt32)
SETTER(fmi3UInt32, fmi3SetUInt32)
SETTER(fmi3Int64, fmi3SetInt64)
SETTER(fmi3UInt64, fmi3SetUInt64)
SETTER(fmi3Boolean, fmi3SetBoolean)
SETTER(fmi3String, fmi3SetString)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues) {
    BEGIN("fmi3GetBinary", GET_STATES);
    (void)valueSizes; (void)values; (void)nValues;
    return no_such_type(inst, "fmi3GetBinary", valueReferences, nValueReferences);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    BEGIN("fmi3SetBinary", SET_STATES);
    (void)valueSizes; (void)values; (void)nValues;
    return no_such_type(inst, "fmi3SetBinary", valueReferences, nValueReferences);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[]) {
    (void)valueReferences; (void)nValueReferences; (void)values;
    NOT_SUPPORTED("fmi3GetClock", WHY_CLOCKS);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[]) {
    (void)valueReferences; (void)nValueReferences; (void)values;
    NOT_SUPPORTED("fmi3SetClock", WHY_CLOCKS);
}

/* --------------------------------------------- variable dependencies */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference; (void)nDependencies;
    NOT_SUPPORTED("fmi3GetNumberOfVariableDependencies",
                  "providesPerElementDependencies=\"false\"; see <ModelStructure>");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    NOT_SUPPORTED("fmi3GetVariableDependencies",
                  "providesPerElementDependencies=\"false\"; see <ModelStructure>");
}

/* --------------------------------------------- FMU state */

#define SNAP_STATES (ST_INSTANTIATED | ST_INIT | ST_STEP | ST_TERMINATED)

static int snapshot_ok(const Snapshot *s) {
    char msg[256];
    if (s->magic != SNAPSHOT_MAGIC || s->version != SNAPSHOT_VERSION
        || s->size != (uint32_t)sizeof(Snapshot))
        return 0;
    if (s->machine != ST_INSTANTIATED && s->machine != ST_INIT && s->machine != ST_STEP
        && s->machine != ST_TERMINATED)
        return 0;
    if (!all_finite(s)) return 0;
    /* Parameters are only guaranteed valid once initialization has been left. */
    if ((s->machine == ST_STEP || s->machine == ST_TERMINATED)
        && !wmr_check_params(&s->p, msg, sizeof msg))
        return 0;
    return 1;
}

static void free_snapshot(Snapshot *s) {
    if (s == NULL) return;
    s->magic = 0;
    free(s);
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    Snapshot *snap;
    BEGIN("fmi3GetFMUState", SNAP_STATES);
    if (FMUState == NULL) return fail(inst, "fmi3GetFMUState: FMUState is NULL");
    snap = (Snapshot *)*FMUState;
    /* The standard lets the caller pass a state to overwrite; reuse it if it is ours. */
    if (snap == NULL || snap->magic != SNAPSHOT_MAGIC) {
        snap = (Snapshot *)calloc(1, sizeof(Snapshot));
        if (snap == NULL) return fail(inst, "fmi3GetFMUState: out of memory");
    }
    *snap = inst->cur;
    *FMUState = (fmi3FMUState)snap;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    const Snapshot *snap = (const Snapshot *)FMUState;
    BEGIN("fmi3SetFMUState", SNAP_STATES | ST_ERROR);
    if (snap == NULL) return fail(inst, "fmi3SetFMUState: FMUState is NULL");
    if (!snapshot_ok(snap))
        return fail(inst, "fmi3SetFMUState: FMUState is not a valid WMR3 state");
    inst->cur = *snap;
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    BEGIN("fmi3FreeFMUState", ST_ANY);
    if (FMUState == NULL) return fmi3OK;
    if (*FMUState != NULL) {
        Snapshot *snap = (Snapshot *)*FMUState;
        if (snap->magic != SNAPSHOT_MAGIC)
            return fail(inst, "fmi3FreeFMUState: FMUState is not a WMR3 state");
        free_snapshot(snap);
    }
    *FMUState = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState,
                                      size_t *size) {
    BEGIN("fmi3SerializedFMUStateSize", ST_ANY);
    if (size == NULL) return fail(inst, "fmi3SerializedFMUStateSize: size is NULL");
    if (FMUState == NULL || ((Snapshot *)FMUState)->magic != SNAPSHOT_MAGIC)
        return fail(inst, "fmi3SerializedFMUStateSize: FMUState is not a WMR3 state");
    *size = sizeof(Snapshot);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    BEGIN("fmi3SerializeFMUState", ST_ANY);
    if (FMUState == NULL || ((Snapshot *)FMUState)->magic != SNAPSHOT_MAGIC)
        return fail(inst, "fmi3SerializeFMUState: FMUState is not a WMR3 state");
    if (serializedState == NULL || size < sizeof(Snapshot))
        return fail(inst, "fmi3SerializeFMUState: buffer is NULL or smaller than %zu bytes",
                    sizeof(Snapshot));
    memcpy(serializedState, FMUState, sizeof(Snapshot));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    Snapshot tmp;
    Snapshot *snap;
    BEGIN("fmi3DeserializeFMUState", ST_ANY);
    if (FMUState == NULL || serializedState == NULL)
        return fail(inst, "fmi3DeserializeFMUState: serializedState or FMUState is NULL");
    if (size != sizeof(Snapshot))
        return fail(inst, "fmi3DeserializeFMUState: size %zu differs from the %zu bytes of a "
                    "serialized WMR3 state", size, sizeof(Snapshot));
    memcpy(&tmp, serializedState, sizeof tmp);
    if (!snapshot_ok(&tmp))
        return fail(inst, "fmi3DeserializeFMUState: the bytes are not a valid WMR3 state");
    snap = (Snapshot *)*FMUState;
    if (snap == NULL || snap->magic != SNAPSHOT_MAGIC) {
        snap = (Snapshot *)calloc(1, sizeof(Snapshot));
        if (snap == NULL) return fail(inst, "fmi3DeserializeFMUState: out of memory");
    }
    *snap = tmp;
    *FMUState = (fmi3FMUState)snap;
    return fmi3OK;
}

/* --------------------------------------------- partial derivatives */

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance,
                                        const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns,
                                        const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns;
    (void)seed; (void)nSeed; (void)sensitivity; (void)nSensitivity;
    NOT_SUPPORTED("fmi3GetDirectionalDerivative", "providesDirectionalDerivatives=\"false\"");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns;
    (void)seed; (void)nSeed; (void)sensitivity; (void)nSensitivity;
    NOT_SUPPORTED("fmi3GetAdjointDerivative", "providesAdjointDerivatives=\"false\"");
}

/* --------------------------------------------- configuration mode */

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    NOT_SUPPORTED("fmi3EnterConfigurationMode", "WMR3 has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    NOT_SUPPORTED("fmi3ExitConfigurationMode", "WMR3 has no structural parameters");
}

/* --------------------------------------------- clocks */

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance,
                                  const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals; (void)qualifiers;
    NOT_SUPPORTED("fmi3GetIntervalDecimal", WHY_CLOCKS);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    (void)qualifiers;
    NOT_SUPPORTED("fmi3GetIntervalFraction", WHY_CLOCKS);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance,
                               const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    NOT_SUPPORTED("fmi3GetShiftDecimal", WHY_CLOCKS);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance,
                                const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    NOT_SUPPORTED("fmi3GetShiftFraction", WHY_CLOCKS);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance,
                                  const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals;
    NOT_SUPPORTED("fmi3SetIntervalDecimal", WHY_CLOCKS);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance,
                                   const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    NOT_SUPPORTED("fmi3SetIntervalFraction", WHY_CLOCKS);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance,
                               const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    NOT_SUPPORTED("fmi3SetShiftDecimal", WHY_CLOCKS);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance,
                                const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    NOT_SUPPORTED("fmi3SetShiftFraction", WHY_CLOCKS);
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    NOT_SUPPORTED("fmi3EvaluateDiscreteStates", "providesEvaluateDiscreteStates=\"false\"");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance,
                                    fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate; (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged; (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined; (void)nextEventTime;
    NOT_SUPPORTED("fmi3UpdateDiscreteStates", WHY_EVENTS);
}

/* --------------------------------------------- model exchange */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    NOT_SUPPORTED("fmi3EnterContinuousTimeMode", WHY_ME);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    NOT_SUPPORTED("fmi3CompletedIntegratorStep", WHY_ME);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    NOT_SUPPORTED("fmi3SetTime", WHY_ME);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance,
                                   const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    NOT_SUPPORTED("fmi3SetContinuousStates", WHY_ME);
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    (void)derivatives; (void)nContinuousStates;
    NOT_SUPPORTED("fmi3GetContinuousStateDerivatives", WHY_ME);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) {
    (void)eventIndicators; (void)nEventIndicators;
    NOT_SUPPORTED("fmi3GetEventIndicators", WHY_ME);
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    NOT_SUPPORTED("fmi3GetContinuousStates", WHY_ME);
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    (void)nominals; (void)nContinuousStates;
    NOT_SUPPORTED("fmi3GetNominalsOfContinuousStates", WHY_ME);
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    (void)nEventIndicators;
    NOT_SUPPORTED("fmi3GetNumberOfEventIndicators", WHY_ME);
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    (void)nContinuousStates;
    NOT_SUPPORTED("fmi3GetNumberOfContinuousStates", WHY_ME);
}

/* --------------------------------------------- co-simulation */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    /* Only used after event mode, which WMR3 has not: fmi3ExitInitializationMode already
     * enters step mode. */
    NOT_SUPPORTED("fmi3EnterStepMode", WHY_EVENTS);
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance,
                                    const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)orders; (void)values; (void)nValues;
    NOT_SUPPORTED("fmi3GetOutputDerivatives", "maxOutputDerivativeOrder=\"0\"");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    double s[WMR_NSTATES];
    double t_now, tol;
    BEGIN("fmi3DoStep", ST_STEP);
    (void)noSetFMUStatePriorToCurrentPoint; /* states are small: nothing to release early */
    t_now = inst->cur.time;
    /* The outputs are written first so that they are defined whatever happens below:
     * no events, no termination request, never an early return, and the last
     * successful time is the FMU time (advanced only on success). */
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = t_now;
    if (!isfinite(currentCommunicationPoint))
        return fail(inst, "fmi3DoStep: currentCommunicationPoint = %g is not finite",
                    currentCommunicationPoint);
    tol = 1e-9 * fmax(1.0, fabs(t_now));
    if (fabs(currentCommunicationPoint - t_now) > tol)
        return fail(inst, "fmi3DoStep: currentCommunicationPoint = %.17g differs from the FMU "
                    "time %.17g", currentCommunicationPoint, t_now);
    if (!(isfinite(communicationStepSize) && communicationStepSize > 0))
        return fail(inst, "fmi3DoStep: communicationStepSize = %g must be finite and > 0",
                    communicationStepSize);
    if (communicationStepSize / inst->cur.p.h_max > (double)MAX_SUBSTEPS)
        return fail(inst, "fmi3DoStep: communicationStepSize = %g with h_max = %g needs more "
                    "than %ld RK4 substeps", communicationStepSize, inst->cur.p.h_max,
                    MAX_SUBSTEPS);
    /* Integrate a copy: on failure the instance keeps the last good state for rollback. */
    memcpy(s, inst->cur.s, sizeof s);
    wmr_integrate(&inst->cur.p, s, &inst->cur.u, communicationStepSize);
    for (int j = 0; j < WMR_NSTATES; j++)
        if (!isfinite(s[j]))
            return fail(inst, "fmi3DoStep: the state became non-finite in the step from t = %g"
                        " (h = %g)", t_now, communicationStepSize);
    memcpy(inst->cur.s, s, sizeof s);
    /* The master's own clock is the reference; following it avoids drift between both. */
    inst->cur.time = currentCommunicationPoint + communicationStepSize;
    if (lastSuccessfulTime) *lastSuccessfulTime = inst->cur.time;
    return fmi3OK;
}

/* --------------------------------------------- scheduled execution */

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    NOT_SUPPORTED("fmi3ActivateModelPartition", WHY_SE);
}
