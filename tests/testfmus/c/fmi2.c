/*
 * fmi2.c - every function of the FMI 2.0 API, over the model interface of kit.h.
 *
 * Each function first checks its instance (NULL -> fmi2Error, nothing else happens), then the
 * state machine of FMI 2.0 (sections 3.2.3 and 4.2.4 of the standard): a call in a state where
 * it is not allowed is logged with the current and the allowed states and returns fmi2Error.
 * Any fmi2Error moves the instance to the state Error, where only getters, FMU-state functions,
 * fmi2Reset and fmi2FreeInstance remain allowed.
 */
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "kit.h"

#if KIT_FMI_VERSION != 2
#error "fmi2.c is the FMI 2.0 glue: compile with -DKIT_FMI_VERSION=2"
#endif

/* States in which values can be read and written (each variable then has its own rules). */
#define GET_STATES (S_INIT | S_EVENT | S_CONT | S_STEP | S_STEP_FAILED | S_TERMINATED | S_ERROR)
#define SET_STATES (S_INSTANTIATED | S_INIT | S_EVENT | S_CONT | S_STEP)
#define NOT_FATAL (S_ANY & ~S_FATAL)
#define ME_STATE_READ (S_INIT | S_EVENT | S_CONT | S_TERMINATED | S_ERROR)

/* The FMI 2 logger is printf-like: pass the message as the format with '%' escaped, which reads
 * right both to loggers that format and to loggers that print the format as it is. */
static void sink(KitInstance *inst, KitStatus status, const char *category, const char *message)
{
    fmi2CallbackLogger logger = (fmi2CallbackLogger)inst->env_logger;
    if (logger == NULL) {
        return;
    }
    char escaped[2100];
    size_t k = 0;
    for (const char *p = message; *p != '\0' && k + 2 < sizeof escaped; p++) {
        if (*p == '%') {
            escaped[k++] = '%';
        }
        escaped[k++] = *p;
    }
    escaped[k] = '\0';
    logger(inst->env, inst->name, (fmi2Status)status, category, escaped);
}

/* Begin a function: a NULL instance returns fmi2Error at once, a call in the wrong state is
 * logged and returns fmi2Error (and moves the instance to Error). */
#define BEGIN(function, allowed)                                   \
    static const char *const fn = function;                        \
    KitInstance *inst = (KitInstance *)c;                          \
    if (inst == NULL) return fmi2Error;                            \
    if (!kit_allowed(inst, fn, (allowed))) return end(inst, KIT_ERROR)

#define REQUIRE(interface) \
    if (!kit_interface(inst, fn, (interface))) return end(inst, KIT_ERROR)

static fmi2Status end(KitInstance *inst, KitStatus status)
{
    return (fmi2Status)kit_end(inst, status);
}

/* ------------------------------------------------------------------------------------------ */
/* common functions                                                                            */

const char *fmi2GetTypesPlatform(void)
{
    return fmi2TypesPlatform;
}

const char *fmi2GetVersion(void)
{
    return fmi2Version;
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    BEGIN("fmi2SetDebugLogging", NOT_FATAL);
    return end(inst, kit_set_debug_logging(inst, fn, loggingOn != fmi2False, nCategories,
                                           categories));
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    (void)fmuResourceLocation;  /* the kit's FMUs have no resources */
    (void)visible;
    KitInterface interface = (fmuType == fmi2ModelExchange) ? KIT_ME : KIT_CS;
    if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
        if (functions != NULL && functions->logger != NULL) {
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError", "fmi2Instantiate: fmuType must be "
                              "fmi2ModelExchange (0) or fmi2CoSimulation (1)");
        }
        return NULL;
    }
    return kit_new("fmi2Instantiate", instanceName, fmuGUID, interface, loggingOn != fmi2False,
                   sink, functions ? functions->componentEnvironment : NULL,
                   functions ? (void (*)(void))functions->logger : NULL,
                   functions ? functions->allocateMemory : NULL,
                   functions ? functions->freeMemory : NULL, false, false);
}

void fmi2FreeInstance(fmi2Component c)
{
    if (c != NULL) {
        kit_free((KitInstance *)c);
    }
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    BEGIN("fmi2SetupExperiment", S_INSTANTIATED);
    if (stopTimeDefined && stopTime < startTime) {
        kit_error(inst, "%s: stopTime %g is before startTime %g", fn, stopTime, startTime);
        return end(inst, KIT_ERROR);
    }
    inst->s.tolerance_defined = toleranceDefined != fmi2False;
    inst->s.tolerance = tolerance;
    inst->s.start_time = startTime;
    inst->s.stop_defined = stopTimeDefined != fmi2False;
    inst->s.stop_time = stopTime;
    inst->s.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    BEGIN("fmi2EnterInitializationMode", S_INSTANTIATED);
    inst->s.state = S_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    BEGIN("fmi2ExitInitializationMode", S_INIT);
    kit_refresh(inst);  /* the last evaluation with the initialization equations */
    inst->s.last_successful_time = inst->s.time;
    inst->s.state = (inst->interface == KIT_CS) ? S_STEP : S_EVENT;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    BEGIN("fmi2Terminate", S_EVENT | S_CONT | S_STEP | S_STEP_FAILED);
    inst->s.state = S_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    BEGIN("fmi2Reset", NOT_FATAL);
    kit_reset(inst);
    return fmi2OK;
}

/* ------------------------------------------------------------------------------------------ */
/* getting and setting values                                                                  */

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    BEGIN("fmi2GetReal", GET_STATES);
    return end(inst, kit_get(inst, fn, T_F64, vr, nvr, value, nvr));
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    BEGIN("fmi2GetInteger", GET_STATES);
    return end(inst, kit_get(inst, fn, T_I32, vr, nvr, value, nvr));
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    BEGIN("fmi2GetBoolean", GET_STATES);
    return end(inst, kit_get(inst, fn, T_BOOL, vr, nvr, value, nvr));
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    BEGIN("fmi2GetString", GET_STATES);
    return end(inst, kit_get(inst, fn, T_STR, vr, nvr, value, nvr));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    BEGIN("fmi2SetReal", SET_STATES);
    return end(inst, kit_set(inst, fn, T_F64, vr, nvr, value, nvr));
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    BEGIN("fmi2SetInteger", SET_STATES);
    return end(inst, kit_set(inst, fn, T_I32, vr, nvr, value, nvr));
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    BEGIN("fmi2SetBoolean", SET_STATES);
    return end(inst, kit_set(inst, fn, T_BOOL, vr, nvr, value, nvr));
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    BEGIN("fmi2SetString", SET_STATES);
    return end(inst, kit_set(inst, fn, T_STR, vr, nvr, value, nvr));
}

/* ------------------------------------------------------------------------------------------ */
/* FMU states                                                                                  */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    BEGIN("fmi2GetFMUstate", NOT_FATAL & ~S_ERROR);
    return end(inst, kit_state_get(inst, fn, FMUstate));
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    BEGIN("fmi2SetFMUstate", NOT_FATAL);
    return end(inst, kit_state_set(inst, fn, FMUstate));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    BEGIN("fmi2FreeFMUstate", NOT_FATAL);
    return end(inst, kit_state_free(inst, fn, FMUstate));
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    BEGIN("fmi2SerializedFMUstateSize", NOT_FATAL);
    return end(inst, kit_state_size(inst, fn, FMUstate, size));
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size)
{
    BEGIN("fmi2SerializeFMUstate", NOT_FATAL);
    return end(inst, kit_state_serialize(inst, fn, FMUstate, (uint8_t *)serializedState, size));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    BEGIN("fmi2DeSerializeFMUstate", NOT_FATAL);
    return end(inst, kit_state_deserialize(inst, fn, (const uint8_t *)serializedState, size,
                                           FMUstate));
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown;
    (void)dvUnknown;
    BEGIN("fmi2GetDirectionalDerivative", NOT_FATAL);
    kit_error(inst, "%s: not provided by this FMU (providesDirectionalDerivative=\"false\")", fn);
    return end(inst, KIT_ERROR);
}

/* ------------------------------------------------------------------------------------------ */
/* Model Exchange                                                                              */

fmi2Status fmi2EnterEventMode(fmi2Component c)
{
    BEGIN("fmi2EnterEventMode", S_CONT);
    REQUIRE(KIT_ME);
    inst->s.state = S_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo)
{
    BEGIN("fmi2NewDiscreteStates", S_EVENT);
    REQUIRE(KIT_ME);
    if (eventInfo == NULL) {
        kit_error(inst, "%s: NULL eventInfo", fn);
        return end(inst, KIT_ERROR);
    }
    KitEventInfo info;
    memset(&info, 0, sizeof info);
    KitStatus status = kit_model.event_update ? kit_model.event_update(inst, &info) : KIT_OK;
    eventInfo->newDiscreteStatesNeeded = info.discrete_states_need_update;
    eventInfo->terminateSimulation = info.terminate_simulation;
    eventInfo->nominalsOfContinuousStatesChanged = info.nominals_changed;
    eventInfo->valuesOfContinuousStatesChanged = info.values_changed;
    eventInfo->nextEventTimeDefined = info.next_event_time_defined;
    eventInfo->nextEventTime = info.next_event_time;
    return end(inst, status);
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)
{
    BEGIN("fmi2EnterContinuousTimeMode", S_EVENT);
    REQUIRE(KIT_ME);
    inst->s.state = S_CONT;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    BEGIN("fmi2CompletedIntegratorStep", S_CONT);
    REQUIRE(KIT_ME);
    if (enterEventMode == NULL || terminateSimulation == NULL) {
        kit_error(inst, "%s: NULL output argument", fn);
        return end(inst, KIT_ERROR);
    }
    *enterEventMode = fmi2False;  /* no step events */
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    BEGIN("fmi2SetTime", S_EVENT | S_CONT);
    REQUIRE(KIT_ME);
    inst->s.time = time;
    return fmi2OK;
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

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    BEGIN("fmi2SetContinuousStates", S_CONT);
    REQUIRE(KIT_ME);
    if (!check_size(inst, fn, x, nx, kit_model.n_states, "continuous states")) {
        return end(inst, KIT_ERROR);
    }
    if (kit_model.set_states) {
        kit_model.set_states(inst, x);
    }
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    BEGIN("fmi2GetDerivatives", ME_STATE_READ);
    REQUIRE(KIT_ME);
    if (!check_size(inst, fn, derivatives, nx, kit_model.n_states, "continuous states")) {
        return end(inst, KIT_ERROR);
    }
    kit_refresh(inst);
    if (kit_model.derivatives) {
        kit_model.derivatives(inst, derivatives);
    }
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    BEGIN("fmi2GetEventIndicators", ME_STATE_READ);
    REQUIRE(KIT_ME);
    if (!check_size(inst, fn, eventIndicators, ni, kit_model.n_event_indicators,
                    "event indicators")) {
        return end(inst, KIT_ERROR);
    }
    kit_refresh(inst);
    if (kit_model.event_indicators) {
        kit_model.event_indicators(inst, eventIndicators);
    }
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    BEGIN("fmi2GetContinuousStates", ME_STATE_READ);
    REQUIRE(KIT_ME);
    if (!check_size(inst, fn, x, nx, kit_model.n_states, "continuous states")) {
        return end(inst, KIT_ERROR);
    }
    kit_refresh(inst);
    if (kit_model.get_states) {
        kit_model.get_states(inst, x);
    }
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    BEGIN("fmi2GetNominalsOfContinuousStates", S_INSTANTIATED | ME_STATE_READ);
    REQUIRE(KIT_ME);
    if (!check_size(inst, fn, x_nominal, nx, kit_model.n_states, "continuous states")) {
        return end(inst, KIT_ERROR);
    }
    for (size_t i = 0; i < nx; i++) {
        x_nominal[i] = 1.0;
    }
    return fmi2OK;
}

/* ------------------------------------------------------------------------------------------ */
/* Co-Simulation                                                                               */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    BEGIN("fmi2SetRealInputDerivatives", NOT_FATAL);
    kit_error(inst, "%s: this FMU cannot interpolate inputs (canInterpolateInputs=\"false\")", fn);
    return end(inst, KIT_ERROR);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr; (void)nvr; (void)order; (void)value;
    BEGIN("fmi2GetRealOutputDerivatives", NOT_FATAL);
    kit_error(inst, "%s: this FMU provides no output derivatives (maxOutputDerivativeOrder=0)",
              fn);
    return end(inst, KIT_ERROR);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentCommunicationPoint)
{
    (void)noSetFMUStatePriorToCurrentCommunicationPoint;
    BEGIN("fmi2DoStep", S_STEP);
    REQUIRE(KIT_CS);
    double t = currentCommunicationPoint, h = communicationStepSize;
    if (!(h > 0.0)) {
        kit_error(inst, "%s: communicationStepSize must be > 0, got %.17g", fn, h);
        return end(inst, KIT_ERROR);
    }
    if (!kit_close(t, inst->s.time)) {
        kit_error(inst, "%s: currentCommunicationPoint %.17g is not the FMU's time %.17g (a step "
                  "was skipped or repeated without fmi2SetFMUstate)", fn, t, inst->s.time);
        return end(inst, KIT_ERROR);
    }
    if (inst->s.stop_defined && t + h > inst->s.stop_time && !kit_close(t + h, inst->s.stop_time)) {
        kit_error(inst, "%s: the step to %.17g goes past the stop time %.17g given to "
                  "fmi2SetupExperiment", fn, t + h, inst->s.stop_time);
        return end(inst, KIT_ERROR);
    }
    KitStepResult result;
    memset(&result, 0, sizeof result);
    result.last_successful_time = t + h;
    KitStatus status = kit_model.do_step ? kit_model.do_step(inst, t, h, &result) : KIT_OK;
    if (status == KIT_OK || status == KIT_WARNING) {
        inst->s.time = t + h;
        inst->s.last_successful_time = t + h;
        return (fmi2Status)status;
    }
    if (status == KIT_DISCARD) {
        /* The model stopped inside the step: it says how far it came and whether it asks
         * the master to stop (fmi2GetBooleanStatus(fmi2Terminated)). */
        inst->s.time = result.last_successful_time;
        inst->s.last_successful_time = result.last_successful_time;
        inst->s.terminated_by_model = result.terminate;
        inst->s.state = S_STEP_FAILED;
        return fmi2Discard;
    }
    return end(inst, status);
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    BEGIN("fmi2CancelStep", NOT_FATAL);
    REQUIRE(KIT_CS);
    kit_error(inst, "%s: no step is in progress: this FMU never returns fmi2Pending", fn);
    return end(inst, KIT_ERROR);
}

#define STATUS_STATES (S_STEP | S_STEP_FAILED | S_TERMINATED | S_ERROR)

static fmi2Status no_status(KitInstance *inst, const char *fn, int kind)
{
    kit_log(inst, KIT_DISCARD, "%s: status kind %d is not available from this FMU (only "
            "fmi2LastSuccessfulTime via fmi2GetRealStatus and fmi2Terminated via "
            "fmi2GetBooleanStatus)", fn, kind);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    BEGIN("fmi2GetStatus", STATUS_STATES);
    REQUIRE(KIT_CS);
    (void)value;
    return no_status(inst, fn, (int)s);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    BEGIN("fmi2GetRealStatus", STATUS_STATES);
    REQUIRE(KIT_CS);
    if (s != fmi2LastSuccessfulTime || value == NULL) {
        return no_status(inst, fn, (int)s);
    }
    *value = inst->s.last_successful_time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    BEGIN("fmi2GetIntegerStatus", STATUS_STATES);
    REQUIRE(KIT_CS);
    (void)value;
    return no_status(inst, fn, (int)s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    BEGIN("fmi2GetBooleanStatus", STATUS_STATES);
    REQUIRE(KIT_CS);
    if (s != fmi2Terminated || value == NULL) {
        return no_status(inst, fn, (int)s);
    }
    *value = inst->s.terminated_by_model ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    BEGIN("fmi2GetStringStatus", STATUS_STATES);
    REQUIRE(KIT_CS);
    (void)value;
    return no_status(inst, fn, (int)s);
}
