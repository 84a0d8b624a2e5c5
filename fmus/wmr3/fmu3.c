/*
 * FMI 3.0 interface of the plant FMU "WMR3", co-simulation and model exchange from one
 * library: the same wheeled mobile robot with DC motors as the FMI 2.0 FMU "WMR". The
 * equations are those of ../wmr/model.c, compiled together with this file (never
 * copied), as is ../wmr/instance.c, the instance logic both builds share; this file only
 * maps FMI 3 calls onto them. fmi3InstantiateCoSimulation or
 * fmi3InstantiateModelExchange selects the interface of an instance.
 *
 * Design choices worth knowing (mirroring ../wmr/fmu.c):
 *  - Everything lives in the instance struct: several instances are independent.
 *  - The FMI 3 state machine is enforced on every call for the modes WMR3 has:
 *    co-simulation Instantiated -> InitializationMode -> StepMode -> Terminated (no
 *    event mode in co-simulation: hasEventMode="false"); model exchange Instantiated ->
 *    InitializationMode -> EventMode <-> ContinuousTimeMode -> Terminated; and Error.
 *    There is no configuration mode and there are no clocks. A function of the other
 *    interface is refused with a message saying so. Any call
 *    that returns fmi3Error moves the instance to the error state; from there only
 *    fmi3Reset, fmi3SetFMUState (of a state taken earlier), fmi3Get* (for debugging)
 *    and fmi3FreeInstance are accepted.
 *  - Model exchange: 7 continuous states whatever L_a, no event indicators, no events
 *    (see ../wmr/instance.h): fmi3UpdateDiscreteStates always reports nothing to do, and
 *    fmi3CompletedIntegratorStep never asks for an event (needsCompletedIntegratorStep
 *    ="false").
 *  - Errors are always reported through the logger (category "logStatusError"), even
 *    with loggingOn = false, because a silent fmi3Error is useless to the user.
 *  - Every function of fmi3Functions.h is exported (importers such as FMPy resolve all
 *    of them); those WMR3 does not support log "not supported" and return fmi3Error.
 *  - Value references: those of WMR (from the variable table fmus/wmr/variables.toml,
 *    through the generated config.h and modelDescription.xml); the one after the last
 *    output is the independent variable "time" that FMI 3 requires (read-only).
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "instance.h"

#define INSTANCE_MAGIC 0x574d5233u /* "WMR3" */

static const WmrFlavour flavour = {
    "WMR3", 0x574d3353u /* "WM3S" */, "FMUState", "fmi3ExitInitializationMode",
    1, "fmi3EnterInitializationMode", "fmi3SetContinuousStates", "fmi3EnterEventMode",
};

/* The FMI 3 co-simulation and model-exchange states WMR3 has, as the shared phases. */
typedef enum {
    ST_INSTANTIATED = WMR_PHASE_INSTANTIATED,
    ST_INIT = WMR_PHASE_INIT,
    ST_STEP = WMR_PHASE_STEP,   /* co-simulation */
    ST_EVENT = WMR_PHASE_EVENT, /* model exchange */
    ST_CONT = WMR_PHASE_CONT,   /* model exchange: ContinuousTimeMode */
    ST_TERMINATED = WMR_PHASE_TERMINATED,
    ST_ERROR = WMR_PHASE_ERROR
} MachineState;

#define ST_ANY (ST_INSTANTIATED | ST_INIT | ST_STEP | ST_EVENT | ST_CONT | ST_TERMINATED \
                | ST_ERROR)
/* Model exchange: where the states, derivatives and event indicators can be read. */
#define ME_READ_STATES (ST_INIT | ST_EVENT | ST_CONT | ST_TERMINATED | ST_ERROR)

static const char *state_name(int st) {
    switch (st) {
    case ST_INSTANTIATED: return "Instantiated";
    case ST_INIT: return "InitializationMode";
    case ST_STEP: return "StepMode";
    case ST_EVENT: return "EventMode";
    case ST_CONT: return "ContinuousTimeMode";
    case ST_TERMINATED: return "Terminated";
    case ST_ERROR: return "Error";
    default: return "unknown";
    }
}

typedef struct {
    uint32_t magic;
    char *name;
    fmi3LogMessageCallback logger;
    fmi3InstanceEnvironment env;
    WmrInstance w; /* parameters, inputs, state, time and phase (../wmr/instance.h) */
} Instance;

/* ---------------------------------------------------------------- logging */

/* The logger of the shared instance (../wmr/instance.h): FMI 3 passes the message as
 * plain text (FMI 2's logger is a printf format, which ../wmr/fmu.c must escape); the
 * importer tells instances apart by its environment. */
static void emit(const void *ctx, int error, const char *category, const char *text) {
    const Instance *inst = (const Instance *)ctx;
    if (inst->logger == NULL) return;
    inst->logger(inst->env, error ? fmi3Error : fmi3OK, category, text);
}

/* Logs the message, moves the instance to the error state and returns fmi3Error. */
static fmi3Status fail(Instance *inst, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    wmr_vfail(&inst->w, fmt, ap);
    va_end(ap);
    return fmi3Error;
}

/* The instance if the handle is valid and the call allowed in the current state. */
static Instance *enter(fmi3Instance instance, const char *fn, int allowed) {
    Instance *inst = (Instance *)instance;
    if (inst == NULL || inst->magic != INSTANCE_MAGIC)
        return NULL; /* no logger is reachable without a valid instance */
    return wmr_enter(&inst->w, fn, allowed, state_name(inst->w.cur.phase)) ? inst : NULL;
}

#define WHY_CS_ONLY "it is a co-simulation function and the instance was created by " \
                    "fmi3InstantiateModelExchange"
#define WHY_ME_ONLY "it is a model-exchange function and the instance was created by " \
                    "fmi3InstantiateCoSimulation"

/* enter for a function of one interface only (WMR_CO_SIMULATION, WMR_MODEL_EXCHANGE). */
static Instance *enter_only(fmi3Instance instance, const char *fn, WmrInterface iface,
                            int allowed) {
    Instance *inst = (Instance *)instance;
    if (inst == NULL || inst->magic != INSTANCE_MAGIC) return NULL;
    return wmr_enter_interface(&inst->w, fn, iface, allowed, state_name(inst->w.cur.phase),
                               iface == WMR_CO_SIMULATION ? WHY_CS_ONLY : WHY_ME_ONLY)
               ? inst : NULL;
}

#define BEGIN(fn, allowed)                                  \
    Instance *inst = enter(instance, fn, (allowed));        \
    if (inst == NULL) return fmi3Error

#define BEGIN_CS(fn, allowed)                                                   \
    Instance *inst = enter_only(instance, fn, WMR_CO_SIMULATION, (allowed));    \
    if (inst == NULL) return fmi3Error

#define BEGIN_ME(fn, allowed)                                                   \
    Instance *inst = enter_only(instance, fn, WMR_MODEL_EXCHANGE, (allowed));   \
    if (inst == NULL) return fmi3Error

/* A call of the shared instance (returning 1 or 0 with the reason in inst->w.msg): on
 * refusal, fail with the reason prefixed by the FMI function's name. */
#define CHECK(fn, call)                                                 \
    do {                                                                \
        if (!(call)) return fail(inst, "%s: %s", (fn), inst->w.msg);    \
    } while (0)

/* A function of fmi3Functions.h that WMR3 does not offer: fmi3Error with a message. */
#define NOT_SUPPORTED(fn, why)                                          \
    do {                                                                \
        BEGIN(fn, ST_ANY);                                              \
        return fail(inst, "%s: not supported by WMR3 (%s)", fn, why);   \
    } while (0)

/* 1 for a valid instance created by fmi3InstantiateCoSimulation: the event-mode functions
 * WMR3 has in model exchange only are "not supported" there (hasEventMode="false"). */
static int is_co_simulation(fmi3Instance instance) {
    const Instance *inst = (const Instance *)instance;
    return inst != NULL && inst->magic == INSTANCE_MAGIC
           && inst->w.interface == WMR_CO_SIMULATION;
}

#define WHY_SE "WMR3 has no scheduled-execution interface"
#define WHY_EVENTS "WMR3 has no event mode in co-simulation (hasEventMode=\"false\")"
#define WHY_CLOCKS "WMR3 has no clocks"

/* --------------------------------------------- inquire version, debug logging */

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    BEGIN("fmi3SetDebugLogging", ST_ANY);
    CHECK("fmi3SetDebugLogging",
          wmr_set_debug_logging(&inst->w, loggingOn, nCategories, categories));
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
    wmr_set_logger(&tmp.w, emit, &tmp, 0, 0);
    va_start(ap, fmt);
    wmr_vfail(&tmp.w, fmt, ap);
    va_end(ap);
}

/* The checks both instantiate functions share: 1, or 0 after logging why. */
static int valid_arguments(const char *fn, fmi3String instanceName,
                           fmi3String instantiationToken,
                           fmi3InstanceEnvironment instanceEnvironment,
                           fmi3LogMessageCallback logMessage) {
    if (instanceName == NULL || instanceName[0] == '\0') {
        log_early(logMessage, instanceEnvironment, NULL,
                  "%s: instanceName must be a non-empty string", fn);
        return 0;
    }
    if (instantiationToken == NULL || strcmp(instantiationToken, WMR3_TOKEN) != 0) {
        log_early(logMessage, instanceEnvironment, instanceName,
                  "%s: instantiationToken \"%s\" does not match \"%s\" of this binary", fn,
                  instantiationToken ? instantiationToken : "(null)", WMR3_TOKEN);
        return 0;
    }
    return 1;
}

/* A new instance of the interface iface; NULL after logging when out of memory. */
static Instance *create(const char *fn, WmrInterface iface, fmi3String instanceName,
                        fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                        fmi3LogMessageCallback logMessage) {
    Instance *inst = (Instance *)calloc(1, sizeof *inst);
    if (inst == NULL) {
        log_early(logMessage, instanceEnvironment, instanceName, "%s: out of memory", fn);
        return NULL;
    }
    inst->name = (char *)malloc(strlen(instanceName) + 1);
    if (inst->name == NULL) {
        free(inst);
        log_early(logMessage, instanceEnvironment, instanceName, "%s: out of memory", fn);
        return NULL;
    }
    strcpy(inst->name, instanceName);
    inst->magic = INSTANCE_MAGIC;
    inst->logger = logMessage;
    inst->env = instanceEnvironment;
    wmr_instance_init(&inst->w, &flavour, iface, NULL, NULL);
    wmr_set_logger(&inst->w, emit, inst, 0, loggingOn ? 1 : 0);
    wmr_log_call(&inst->w, "%s: instance \"%s\" created", fn, instanceName);
    return inst;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed; /* allowed, but WMR3 never returns early */
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate; /* providesIntermediateUpdate="false": never called */
    if (!valid_arguments("fmi3InstantiateCoSimulation", instanceName, instantiationToken,
                         instanceEnvironment, logMessage))
        return NULL;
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
    return (fmi3Instance)create("fmi3InstantiateCoSimulation", WMR_CO_SIMULATION, instanceName,
                                loggingOn, instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName,
                                          fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)resourcePath;
    (void)visible;
    if (!valid_arguments("fmi3InstantiateModelExchange", instanceName, instantiationToken,
                         instanceEnvironment, logMessage))
        return NULL;
    return (fmi3Instance)create("fmi3InstantiateModelExchange", WMR_MODEL_EXCHANGE,
                                instanceName, loggingOn, instanceEnvironment, logMessage);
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
    /* Co-simulation: fixed-step RK4, the step is set by h_max, not a tolerance; model
     * exchange: the importer's integrator has the tolerance. */
    (void)toleranceDefined;
    (void)tolerance;
    CHECK("fmi3EnterInitializationMode",
          wmr_set_start_time(&inst->w, startTime, stopTimeDefined, stopTime));
    inst->w.cur.phase = ST_INIT;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    BEGIN("fmi3ExitInitializationMode", ST_INIT);
    CHECK("fmi3ExitInitializationMode", wmr_exit_initialization(&inst->w));
    /* Without event mode a co-simulation FMU goes straight to step mode; model exchange
     * starts with the event mode of the initial time. */
    inst->w.cur.phase = inst->w.interface == WMR_MODEL_EXCHANGE ? ST_EVENT : ST_STEP;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    if (is_co_simulation(instance)) NOT_SUPPORTED("fmi3EnterEventMode", WHY_EVENTS);
    BEGIN_ME("fmi3EnterEventMode", ST_CONT);
    inst->w.cur.phase = ST_EVENT;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    BEGIN("fmi3Terminate", ST_STEP | ST_EVENT | ST_CONT);
    inst->w.cur.phase = ST_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    BEGIN("fmi3Reset", ST_ANY);
    wmr_reset(&inst->w);
    return fmi3OK;
}

/* --------------------------------------------- getting and setting Float64 */

#define GET_STATES (ST_INIT | ST_STEP | ST_EVENT | ST_CONT | ST_TERMINATED | ST_ERROR)
/* Which variables can be set in which state is checked by wmr_set_real: in
 * ContinuousTimeMode only inputs. */
#define SET_STATES (ST_INSTANTIATED | ST_INIT | ST_STEP | ST_EVENT | ST_CONT)

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    WmrValues v;
    BEGIN("fmi3GetFloat64", GET_STATES);
    if (nValues != nValueReferences)
        return fail(inst, "fmi3GetFloat64: nValues = %zu differs from nValueReferences = %zu "
                    "(WMR3 has only scalar variables)", nValues, nValueReferences);
    if (nValueReferences == 0) return fmi3OK;
    if (valueReferences == NULL || values == NULL)
        return fail(inst, "fmi3GetFloat64: valueReferences or values is NULL with "
                    "nValueReferences = %zu", nValueReferences);
    wmr_values(&inst->w, &v);
    for (size_t i = 0; i < nValueReferences; i++)
        CHECK("fmi3GetFloat64", wmr_get_real(&inst->w, &v, valueReferences[i], &values[i]));
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[],
                          size_t nValues) {
    WmrState staged;
    BEGIN("fmi3SetFloat64", SET_STATES);
    if (nValues != nValueReferences)
        return fail(inst, "fmi3SetFloat64: nValues = %zu differs from nValueReferences = %zu "
                    "(WMR3 has only scalar variables)", nValues, nValueReferences);
    if (nValueReferences == 0) return fmi3OK;
    if (valueReferences == NULL || values == NULL)
        return fail(inst, "fmi3SetFloat64: valueReferences or values is NULL with "
                    "nValueReferences = %zu", nValueReferences);
    staged = inst->w.cur; /* committed only when every value is accepted */
    for (size_t i = 0; i < nValueReferences; i++)
        CHECK("fmi3SetFloat64", wmr_set_real(&inst->w, &staged, valueReferences[i], values[i]));
    inst->w.cur = staged;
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

#define SNAP_STATES (ST_INSTANTIATED | ST_INIT | ST_STEP | ST_EVENT | ST_CONT | ST_TERMINATED)

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    BEGIN("fmi3GetFMUState", SNAP_STATES);
    CHECK("fmi3GetFMUState", wmr_state_get(&inst->w, FMUState));
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    BEGIN("fmi3SetFMUState", SNAP_STATES | ST_ERROR);
    CHECK("fmi3SetFMUState", wmr_state_set(&inst->w, FMUState));
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    BEGIN("fmi3FreeFMUState", ST_ANY);
    CHECK("fmi3FreeFMUState", wmr_state_free(&inst->w, FMUState));
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState,
                                      size_t *size) {
    BEGIN("fmi3SerializedFMUStateSize", ST_ANY);
    CHECK("fmi3SerializedFMUStateSize", wmr_state_size(&inst->w, FMUState, size));
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    BEGIN("fmi3SerializeFMUState", ST_ANY);
    CHECK("fmi3SerializeFMUState",
          wmr_state_serialize(&inst->w, FMUState, serializedState, size));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    BEGIN("fmi3DeserializeFMUState", ST_ANY);
    CHECK("fmi3DeserializeFMUState",
          wmr_state_deserialize(&inst->w, serializedState, size, FMUState));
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
    WmrEventInfo info;
    if (is_co_simulation(instance)) NOT_SUPPORTED("fmi3UpdateDiscreteStates", WHY_EVENTS);
    BEGIN_ME("fmi3UpdateDiscreteStates", ST_EVENT);
    /* No discrete states and no events: nothing to do, no next time event. */
    wmr_me_update_discrete_states(&inst->w, &info);
    if (discreteStatesNeedUpdate)
        *discreteStatesNeedUpdate = info.discrete_states_need_update ? fmi3True : fmi3False;
    if (terminateSimulation)
        *terminateSimulation = info.terminate_simulation ? fmi3True : fmi3False;
    if (nominalsOfContinuousStatesChanged)
        *nominalsOfContinuousStatesChanged = info.nominals_changed ? fmi3True : fmi3False;
    if (valuesOfContinuousStatesChanged)
        *valuesOfContinuousStatesChanged = info.values_changed ? fmi3True : fmi3False;
    if (nextEventTimeDefined)
        *nextEventTimeDefined = info.next_event_time_defined ? fmi3True : fmi3False;
    if (nextEventTime) *nextEventTime = info.next_event_time;
    return fmi3OK;
}

/* --------------------------------------------- model exchange */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    BEGIN_ME("fmi3EnterContinuousTimeMode", ST_EVENT);
    inst->w.cur.phase = ST_CONT;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    BEGIN_ME("fmi3CompletedIntegratorStep", ST_CONT);
    (void)noSetFMUStatePriorToCurrentPoint; /* states are small: nothing to release early */
    /* No step events (needsCompletedIntegratorStep="false"): nothing to do. */
    if (enterEventMode) *enterEventMode = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    BEGIN_ME("fmi3SetTime", ST_CONT);
    CHECK("fmi3SetTime", wmr_me_set_time(&inst->w, time));
    return fmi3OK;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance,
                                   const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    BEGIN_ME("fmi3SetContinuousStates", ST_CONT);
    CHECK("fmi3SetContinuousStates",
          wmr_me_set_states(&inst->w, continuousStates, nContinuousStates));
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    BEGIN_ME("fmi3GetContinuousStateDerivatives", ME_READ_STATES);
    CHECK("fmi3GetContinuousStateDerivatives",
          wmr_me_get_derivatives(&inst->w, derivatives, nContinuousStates));
    return fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) {
    /* No event indicators: only an empty request is right. */
    BEGIN_ME("fmi3GetEventIndicators", ME_READ_STATES);
    CHECK("fmi3GetEventIndicators",
          wmr_me_get_event_indicators(&inst->w, eventIndicators, nEventIndicators));
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    BEGIN_ME("fmi3GetContinuousStates", ME_READ_STATES);
    CHECK("fmi3GetContinuousStates",
          wmr_me_get_states(&inst->w, continuousStates, nContinuousStates));
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    BEGIN_ME("fmi3GetNominalsOfContinuousStates", ST_INSTANTIATED | ME_READ_STATES);
    CHECK("fmi3GetNominalsOfContinuousStates",
          wmr_me_get_nominals(&inst->w, nominals, nContinuousStates));
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    BEGIN_ME("fmi3GetNumberOfEventIndicators", ST_ANY);
    if (nEventIndicators == NULL)
        return fail(inst, "fmi3GetNumberOfEventIndicators: nEventIndicators is NULL");
    *nEventIndicators = WMR_N_EVENT_INDICATORS; /* 0: the model has no events */
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    BEGIN_ME("fmi3GetNumberOfContinuousStates", ST_ANY);
    if (nContinuousStates == NULL)
        return fail(inst, "fmi3GetNumberOfContinuousStates: nContinuousStates is NULL");
    *nContinuousStates = WMR_NSTATES; /* 7 whatever L_a: see ../wmr/instance.h */
    return fmi3OK;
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
    BEGIN_CS("fmi3DoStep", ST_STEP);
    (void)noSetFMUStatePriorToCurrentPoint; /* states are small: nothing to release early */
    /* The outputs are written first so that they are defined whatever happens below:
     * no events, no termination request, never an early return, and the last
     * successful time is the FMU time (advanced only on success). */
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = inst->w.cur.time;
    CHECK("fmi3DoStep",
          wmr_do_step(&inst->w, currentCommunicationPoint, communicationStepSize));
    if (lastSuccessfulTime) *lastSuccessfulTime = inst->w.cur.time;
    return fmi3OK;
}

/* --------------------------------------------- scheduled execution */

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    NOT_SUPPORTED("fmi3ActivateModelPartition", WHY_SE);
}
