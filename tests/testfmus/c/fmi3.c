/*
 * fmi3.c - every function of the FMI 3.0 API, over the model interface of kit.h.
 *
 * Each function first checks its instance (NULL -> fmi3Error, nothing else happens), then the
 * state machine of FMI 3.0 (chapter 2.3 and the interface chapters): a call in a state where it
 * is not allowed is logged with the current and the allowed states and returns fmi3Error.
 * As FMI 3.0 prescribes, any fmi3Error moves the instance to Terminated.
 *
 * Stricter than many FMUs, on purpose (these FMUs test importers):
 *  - in Step Mode, fmi3Get* after fmi3Set* without fmi3DoStep in between is refused (FMI 3.0,
 *    "State: Step Mode");
 *  - structural parameters can only be set in Configuration Mode;
 *  - fmi3DoStep checks currentCommunicationPoint against the FMU's time and the stop time.
 */
#include <stdio.h>
#include <string.h>

#include "fmi3Functions.h"
#include "kit.h"

#if KIT_FMI_VERSION != 3
#error "fmi3.c is the FMI 3.0 glue: compile with -DKIT_FMI_VERSION=3"
#endif

#define GET_STATES (S_INSTANTIATED | S_INIT | S_EVENT | S_CONT | S_STEP | S_CLOCK_ACTIVATION | \
                    S_TERMINATED)
#define SET_STATES (S_INSTANTIATED | S_INIT | S_CONFIG | S_RECONFIG | S_EVENT | S_CONT | S_STEP | \
                    S_CLOCK_ACTIVATION)
#define NOT_FATAL (S_ANY & ~S_FATAL)
#define ME_STATE_READ (S_INIT | S_EVENT | S_CONT | S_TERMINATED)
#define INITIALIZED (S_EVENT | S_CONT | S_STEP | S_CLOCK_ACTIVATION)

/* FMI 3 log messages carry no instance name: prefix it. '#' is FMI 3's escape character in
 * messages, so a literal '#' is written as "##". */
static void sink(KitInstance *inst, KitStatus status, const char *category, const char *message)
{
    fmi3LogMessageCallback log = (fmi3LogMessageCallback)inst->env_logger;
    if (log == NULL) {
        return;
    }
    char text[2400];
    int k = snprintf(text, sizeof text, "%s: ", inst->name);
    size_t n = (k > 0 && (size_t)k < sizeof text) ? (size_t)k : 0;
    for (const char *p = message; *p != '\0' && n + 2 < sizeof text; p++) {
        if (*p == '#') {
            text[n++] = '#';
        }
        text[n++] = *p;
    }
    text[n] = '\0';
    log(inst->env, (fmi3Status)status, category, text);
}

#define BEGIN(function, allowed)                                   \
    static const char *const fn = function;                        \
    KitInstance *inst = (KitInstance *)instance;                   \
    if (inst == NULL) return fmi3Error;                            \
    if (!kit_allowed(inst, fn, (allowed))) return end(inst, KIT_ERROR)

#define REQUIRE(interface) \
    if (!kit_interface(inst, fn, (interface))) return end(inst, KIT_ERROR)

static fmi3Status end(KitInstance *inst, KitStatus status)
{
    return (fmi3Status)kit_end(inst, status);
}

static fmi3Status refuse(KitInstance *inst, const char *fn, const char *why)
{
    kit_error(inst, "%s: %s", fn, why);
    return end(inst, KIT_ERROR);
}

/* ------------------------------------------------------------------------------------------ */
/* inquire version, logging, instantiation                                                     */

const char *fmi3GetVersion(void)
{
    return fmi3Version;
}

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    BEGIN("fmi3SetDebugLogging", NOT_FATAL);
    return end(inst, kit_set_debug_logging(inst, fn, loggingOn, nCategories, categories));
}

static KitInstance *instantiate(const char *fn, fmi3String instanceName, fmi3String token,
                                KitInterface interface, fmi3Boolean loggingOn,
                                fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage,
                                bool event_mode_used, bool early_return_allowed)
{
    return kit_new(fn, instanceName, token, interface, loggingOn, sink, env,
                   (void (*)(void))logMessage, NULL, NULL, event_mode_used,
                   early_return_allowed);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)resourcePath;
    (void)visible;
    return instantiate("fmi3InstantiateModelExchange", instanceName, instantiationToken, KIT_ME,
                       loggingOn, instanceEnvironment, logMessage, false, false);
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible,
                                         fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    static const char *const fn = "fmi3InstantiateCoSimulation";
    (void)resourcePath;
    (void)visible;
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    KitInstance *inst = instantiate(fn, instanceName, instantiationToken, KIT_CS, loggingOn,
                                    instanceEnvironment, logMessage, eventModeUsed,
                                    earlyReturnAllowed);
    if (inst != NULL && nRequiredIntermediateVariables > 0) {
        kit_error(inst, "%s: requiredIntermediateVariables is not empty, but this FMU has no "
                  "variable with intermediateUpdate=\"true\"", fn);
        kit_free(inst);
        return NULL;
    }
    return inst;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName,
                                               fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)resourcePath;
    (void)visible;
    (void)clockUpdate;  /* no output clocks */
    (void)lockPreemption;
    (void)unlockPreemption;
    return instantiate("fmi3InstantiateScheduledExecution", instanceName, instantiationToken,
                       KIT_SE, loggingOn, instanceEnvironment, logMessage, false, false);
}

void fmi3FreeInstance(fmi3Instance instance)
{
    if (instance != NULL) {
        kit_free((KitInstance *)instance);
    }
}

/* ------------------------------------------------------------------------------------------ */
/* initialization, event mode, termination                                                     */

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    BEGIN("fmi3EnterInitializationMode", S_INSTANTIATED);
    if (stopTimeDefined && stopTime < startTime) {
        kit_error(inst, "%s: stopTime %g is before startTime %g", fn, stopTime, startTime);
        return end(inst, KIT_ERROR);
    }
    inst->s.tolerance_defined = toleranceDefined;
    inst->s.tolerance = tolerance;
    inst->s.start_time = startTime;
    inst->s.stop_defined = stopTimeDefined;
    inst->s.stop_time = stopTime;
    inst->s.time = startTime;
    inst->s.state = S_INIT;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    BEGIN("fmi3ExitInitializationMode", S_INIT);
    kit_refresh(inst);  /* the last evaluation with the initialization equations */
    inst->s.last_successful_time = inst->s.time;
    switch (inst->interface) {
    case KIT_ME: inst->s.state = S_EVENT; break;
    case KIT_CS: inst->s.state = inst->event_mode_used ? S_EVENT : S_STEP; break;
    case KIT_SE: inst->s.state = S_CLOCK_ACTIVATION; break;
    }
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    BEGIN("fmi3EnterEventMode", S_CONT | S_STEP);
    if (inst->interface == KIT_SE) {
        return refuse(inst, fn, "Scheduled Execution has no Event Mode");
    }
    if (inst->interface == KIT_CS && !inst->event_mode_used) {
        return refuse(inst, fn, "the instance was created with eventModeUsed = false");
    }
    inst->s.set_in_step_mode = false;
    inst->s.state = S_EVENT;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    BEGIN("fmi3Terminate", INITIALIZED);
    inst->s.state = S_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    BEGIN("fmi3Reset", NOT_FATAL);
    kit_reset(inst);
    return fmi3OK;
}

/* ------------------------------------------------------------------------------------------ */
/* getting and setting values                                                                  */

/* FMI 3.0, Step Mode: "Calling fmi3Get{VariableType} is not allowed after fmi3Set{VariableType}
 * without calling fmi3DoStep in between." */
static bool get_after_set(KitInstance *inst, const char *fn)
{
    if (inst->s.state == S_STEP && inst->s.set_in_step_mode) {
        kit_error(inst, "%s after fmi3Set* in Step Mode without fmi3DoStep in between is not "
                  "allowed (FMI 3.0, State: Step Mode); use Event Mode or Initialization Mode "
                  "to iterate at a communication point", fn);
        return false;
    }
    return true;
}

static fmi3Status after_set(KitInstance *inst, KitStatus status)
{
    if (status == KIT_OK && inst->s.state == S_STEP) {
        inst->s.set_in_step_mode = true;
    }
    return end(inst, status);
}

#define GET_SET(Name, kit_type, ctype)                                                          \
    fmi3Status fmi3Get##Name(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                             ctype values[], size_t nValues)                                    \
    {                                                                                           \
        BEGIN("fmi3Get" #Name, GET_STATES);                                                     \
        if (!get_after_set(inst, fn)) return end(inst, KIT_ERROR);                              \
        return end(inst, kit_get(inst, fn, kit_type, vr, nvr, values, nValues));                \
    }                                                                                           \
    fmi3Status fmi3Set##Name(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, \
                             const ctype values[], size_t nValues)                              \
    {                                                                                           \
        BEGIN("fmi3Set" #Name, SET_STATES);                                                     \
        return after_set(inst, kit_set(inst, fn, kit_type, vr, nvr, values, nValues));          \
    }

GET_SET(Float32, T_F32, fmi3Float32)
GET_SET(Float64, T_F64, fmi3Float64)
GET_SET(Int8, T_I8, fmi3Int8)
GET_SET(UInt8, T_U8, fmi3UInt8)
GET_SET(Int16, T_I16, fmi3Int16)
GET_SET(UInt16, T_U16, fmi3UInt16)
GET_SET(Int32, T_I32, fmi3Int32)
GET_SET(UInt32, T_U32, fmi3UInt32)
GET_SET(Int64, T_I64, fmi3Int64)
GET_SET(UInt64, T_U64, fmi3UInt64)
GET_SET(Boolean, T_BOOL, fmi3Boolean)
GET_SET(String, T_STR, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues)
{
    BEGIN("fmi3GetBinary", GET_STATES);
    if (!get_after_set(inst, fn)) return end(inst, KIT_ERROR);
    return end(inst, kit_get_binary(inst, fn, vr, nvr, valueSizes, values, nValues));
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues)
{
    BEGIN("fmi3SetBinary", SET_STATES);
    return after_set(inst, kit_set_binary(inst, fn, vr, nvr, valueSizes, values, nValues));
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Clock values[])
{
    BEGIN("fmi3GetClock", S_EVENT);
    return end(inst, kit_get_clock(inst, fn, vr, nvr, values));
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Clock values[])
{
    BEGIN("fmi3SetClock", S_EVENT);
    return end(inst, kit_set_clock(inst, fn, vr, nvr, values));
}

/* ------------------------------------------------------------------------------------------ */
/* dependencies, FMU states, derivatives                                                       */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference;
    (void)nDependencies;
    BEGIN("fmi3GetNumberOfVariableDependencies", NOT_FATAL);
    return refuse(inst, fn, "not provided (providesPerElementDependencies=\"false\"); see "
                  "ModelStructure in modelDescription.xml");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies)
{
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    BEGIN("fmi3GetVariableDependencies", NOT_FATAL);
    return refuse(inst, fn, "not provided (providesPerElementDependencies=\"false\")");
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    BEGIN("fmi3GetFMUState", NOT_FATAL);
    return end(inst, kit_state_get(inst, fn, FMUState));
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    BEGIN("fmi3SetFMUState", NOT_FATAL);
    return end(inst, kit_state_set(inst, fn, FMUState));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    BEGIN("fmi3FreeFMUState", NOT_FATAL);
    return end(inst, kit_state_free(inst, fn, FMUState));
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    BEGIN("fmi3SerializedFMUStateSize", NOT_FATAL);
    return end(inst, kit_state_size(inst, fn, FMUState, size));
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size)
{
    BEGIN("fmi3SerializeFMUState", NOT_FATAL);
    return end(inst, kit_state_serialize(inst, fn, FMUState, serializedState, size));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState)
{
    BEGIN("fmi3DeserializeFMUState", NOT_FATAL);
    return end(inst, kit_state_deserialize(inst, fn, serializedState, size, FMUState));
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    BEGIN("fmi3GetDirectionalDerivative", NOT_FATAL);
    return refuse(inst, fn, "not provided (providesDirectionalDerivatives=\"false\")");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    BEGIN("fmi3GetAdjointDerivative", NOT_FATAL);
    return refuse(inst, fn, "not provided (providesAdjointDerivatives=\"false\")");
}

/* ------------------------------------------------------------------------------------------ */
/* configuration mode                                                                          */

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    BEGIN("fmi3EnterConfigurationMode", S_INSTANTIATED | INITIALIZED);
    if (!kit_model.has_structural_parameters) {
        return refuse(inst, fn, "this FMU has no structural parameters");
    }
    if (inst->s.state != S_INSTANTIATED) {
        return refuse(inst, fn, "this FMU has no tunable structural parameters, so there is no "
                      "Reconfiguration Mode");
    }
    inst->s.state = S_CONFIG;
    return fmi3OK;
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    BEGIN("fmi3ExitConfigurationMode", S_CONFIG);
    inst->s.state = S_INSTANTIATED;
    return fmi3OK;
}

/* ------------------------------------------------------------------------------------------ */
/* clocks: the kit's clocks are triggered (no interval, no shift)                              */

static fmi3Status no_interval(KitInstance *inst, const char *fn)
{
    return refuse(inst, fn, "the clocks of this FMU are triggered: they have no interval or "
                  "shift");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t nvr, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[])
{
    (void)vr; (void)nvr; (void)intervals; (void)qualifiers;
    BEGIN("fmi3GetIntervalDecimal", NOT_FATAL);
    return no_interval(inst, fn);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t nvr, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[])
{
    (void)vr; (void)nvr; (void)counters; (void)resolutions; (void)qualifiers;
    BEGIN("fmi3GetIntervalFraction", NOT_FATAL);
    return no_interval(inst, fn);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Float64 shifts[])
{
    (void)vr; (void)nvr; (void)shifts;
    BEGIN("fmi3GetShiftDecimal", NOT_FATAL);
    return no_interval(inst, fn);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    BEGIN("fmi3GetShiftFraction", NOT_FATAL);
    return no_interval(inst, fn);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t nvr, const fmi3Float64 intervals[])
{
    (void)vr; (void)nvr; (void)intervals;
    BEGIN("fmi3SetIntervalDecimal", NOT_FATAL);
    return no_interval(inst, fn);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t nvr, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    BEGIN("fmi3SetIntervalFraction", NOT_FATAL);
    return no_interval(inst, fn);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[])
{
    (void)vr; (void)nvr; (void)shifts;
    BEGIN("fmi3SetShiftDecimal", NOT_FATAL);
    return no_interval(inst, fn);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    BEGIN("fmi3SetShiftFraction", NOT_FATAL);
    return no_interval(inst, fn);
}

/* ------------------------------------------------------------------------------------------ */
/* event iteration (Model Exchange and Co-Simulation in event mode)                            */

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    BEGIN("fmi3EvaluateDiscreteStates", NOT_FATAL);
    return refuse(inst, fn, "not provided (providesEvaluateDiscreteStates=\"false\")");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime)
{
    BEGIN("fmi3UpdateDiscreteStates", S_EVENT);
    if (!discreteStatesNeedUpdate || !terminateSimulation || !nominalsOfContinuousStatesChanged ||
        !valuesOfContinuousStatesChanged || !nextEventTimeDefined || !nextEventTime) {
        return refuse(inst, fn, "NULL output argument");
    }
    KitEventInfo info;
    memset(&info, 0, sizeof info);
    KitStatus status = kit_model.event_update ? kit_model.event_update(inst, &info) : KIT_OK;
    /* "Deactivate active clocks" at the end of the super-dense time instant */
    for (size_t i = 0; i < kit_model.n_vars; i++) {
        if (kit_model.vars[i].type == T_CLOCK) {
            *(bool *)((uint8_t *)inst->data + kit_model.vars[i].offset) = false;
        }
    }
    *discreteStatesNeedUpdate = info.discrete_states_need_update;
    *terminateSimulation = info.terminate_simulation;
    *nominalsOfContinuousStatesChanged = info.nominals_changed;
    *valuesOfContinuousStatesChanged = info.values_changed;
    *nextEventTimeDefined = info.next_event_time_defined;
    *nextEventTime = info.next_event_time;
    return end(inst, status);
}

/* ------------------------------------------------------------------------------------------ */
/* Model Exchange                                                                              */

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    BEGIN("fmi3EnterContinuousTimeMode", S_EVENT);
    REQUIRE(KIT_ME);
    inst->s.state = S_CONT;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    BEGIN("fmi3CompletedIntegratorStep", S_CONT);
    REQUIRE(KIT_ME);
    if (enterEventMode == NULL || terminateSimulation == NULL) {
        return refuse(inst, fn, "NULL output argument");
    }
    *enterEventMode = fmi3False;  /* no step events */
    *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    BEGIN("fmi3SetTime", S_CONT);
    REQUIRE(KIT_ME);
    inst->s.time = time;
    return fmi3OK;
}

static bool check_size(KitInstance *inst, const char *fn, const void *array, size_t n,
                       size_t expected, const char *what)
{
    if (n != expected || (n > 0 && array == NULL)) {
        kit_error(inst, "%s: this FMU has %zu %s, got an array of %zu%s", fn, expected, what, n,
                  array == NULL ? " (NULL)" : "");
        return false;
    }
    return true;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    BEGIN("fmi3SetContinuousStates", S_CONT);
    REQUIRE(KIT_ME);
    if (!check_size(inst, fn, continuousStates, nContinuousStates, kit_model.n_states,
                    "continuous states")) {
        return end(inst, KIT_ERROR);
    }
    if (kit_model.set_states) {
        kit_model.set_states(inst, continuousStates);
    }
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates)
{
    BEGIN("fmi3GetContinuousStateDerivatives", ME_STATE_READ);
    REQUIRE(KIT_ME);
    if (!check_size(inst, fn, derivatives, nContinuousStates, kit_model.n_states,
                    "continuous states")) {
        return end(inst, KIT_ERROR);
    }
    kit_refresh(inst);
    if (kit_model.derivatives) {
        kit_model.derivatives(inst, derivatives);
    }
    return fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators)
{
    BEGIN("fmi3GetEventIndicators", ME_STATE_READ);
    REQUIRE(KIT_ME);
    if (!check_size(inst, fn, eventIndicators, nEventIndicators, kit_model.n_event_indicators,
                    "event indicators")) {
        return end(inst, KIT_ERROR);
    }
    kit_refresh(inst);
    if (kit_model.event_indicators) {
        kit_model.event_indicators(inst, eventIndicators);
    }
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    BEGIN("fmi3GetContinuousStates", ME_STATE_READ);
    REQUIRE(KIT_ME);
    if (!check_size(inst, fn, continuousStates, nContinuousStates, kit_model.n_states,
                    "continuous states")) {
        return end(inst, KIT_ERROR);
    }
    kit_refresh(inst);
    if (kit_model.get_states) {
        kit_model.get_states(inst, continuousStates);
    }
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates)
{
    BEGIN("fmi3GetNominalsOfContinuousStates", S_INSTANTIATED | ME_STATE_READ);
    REQUIRE(KIT_ME);
    if (!check_size(inst, fn, nominals, nContinuousStates, kit_model.n_states,
                    "continuous states")) {
        return end(inst, KIT_ERROR);
    }
    for (size_t i = 0; i < nContinuousStates; i++) {
        nominals[i] = 1.0;
    }
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    BEGIN("fmi3GetNumberOfEventIndicators", NOT_FATAL);
    REQUIRE(KIT_ME);
    if (nEventIndicators == NULL) {
        return refuse(inst, fn, "NULL output argument");
    }
    *nEventIndicators = kit_model.n_event_indicators;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    BEGIN("fmi3GetNumberOfContinuousStates", NOT_FATAL);
    REQUIRE(KIT_ME);
    if (nContinuousStates == NULL) {
        return refuse(inst, fn, "NULL output argument");
    }
    *nContinuousStates = kit_model.n_states;
    return fmi3OK;
}

/* ------------------------------------------------------------------------------------------ */
/* Co-Simulation                                                                               */

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    BEGIN("fmi3EnterStepMode", S_EVENT);
    REQUIRE(KIT_CS);
    inst->s.set_in_step_mode = false;
    inst->s.state = S_STEP;
    return fmi3OK;
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[],
                                    size_t nvr, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues)
{
    (void)vr; (void)nvr; (void)orders; (void)values; (void)nValues;
    BEGIN("fmi3GetOutputDerivatives", NOT_FATAL);
    return refuse(inst, fn, "this FMU provides no output derivatives "
                  "(maxOutputDerivativeOrder=0)");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    BEGIN("fmi3DoStep", S_STEP);
    REQUIRE(KIT_CS);
    double t = currentCommunicationPoint, h = communicationStepSize;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime) {
        return refuse(inst, fn, "NULL output argument");
    }
    if (!(h > 0.0)) {
        kit_error(inst, "%s: communicationStepSize must be > 0, got %.17g", fn, h);
        return end(inst, KIT_ERROR);
    }
    if (!kit_close(t, inst->s.time)) {
        kit_error(inst, "%s: currentCommunicationPoint %.17g is not the FMU's time %.17g (a step "
                  "was skipped or repeated without fmi3SetFMUState)", fn, t, inst->s.time);
        return end(inst, KIT_ERROR);
    }
    if (inst->s.stop_defined && t + h > inst->s.stop_time && !kit_close(t + h, inst->s.stop_time)) {
        kit_error(inst, "%s: the step to %.17g goes past the stop time %.17g given to "
                  "fmi3EnterInitializationMode", fn, t + h, inst->s.stop_time);
        return end(inst, KIT_ERROR);
    }
    KitStepResult result;
    memset(&result, 0, sizeof result);
    result.last_successful_time = t + h;
    KitStatus status = kit_model.do_step ? kit_model.do_step(inst, t, h, &result) : KIT_OK;
    if (status != KIT_OK && status != KIT_WARNING) {
        return end(inst, status);  /* fmi3Discard: the model left its state as it was */
    }
    bool early = result.last_successful_time < t + h && !kit_close(result.last_successful_time,
                                                                    t + h);
    inst->s.time = early ? result.last_successful_time : t + h;
    inst->s.last_successful_time = inst->s.time;
    inst->s.set_in_step_mode = false;
    *eventHandlingNeeded = result.event_needed && inst->event_mode_used;
    *terminateSimulation = result.terminate;
    /* earlyReturn may only be signalled to an importer that allows it; the time reached is in
     * lastSuccessfulTime either way. */
    *earlyReturn = early && inst->early_return_allowed;
    *lastSuccessfulTime = inst->s.time;
    return (fmi3Status)status;
}

/* ------------------------------------------------------------------------------------------ */
/* Scheduled Execution                                                                         */

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    BEGIN("fmi3ActivateModelPartition", S_CLOCK_ACTIVATION);
    REQUIRE(KIT_SE);
    const KitVar *clock = kit_find(fn, inst, clockReference, T_CLOCK);
    if (clock == NULL) {
        return end(inst, KIT_ERROR);
    }
    if (clock->causality != C_INPUT) {
        kit_error(inst, "%s: \"%s\" is not an input clock", fn, clock->name);
        return end(inst, KIT_ERROR);
    }
    if (activationTime < inst->s.time && !kit_close(activationTime, inst->s.time)) {
        kit_error(inst, "%s: activationTime %.17g is before the previous activation at %.17g", fn,
                  activationTime, inst->s.time);
        return end(inst, KIT_ERROR);
    }
    inst->s.time = activationTime;
    KitStatus status = kit_model.activate_partition
                           ? kit_model.activate_partition(inst, clockReference, activationTime)
                           : KIT_OK;
    return end(inst, status);
}
