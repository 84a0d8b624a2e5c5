/*
 * FMI 2.0 interface of the plant FMU "WMR" (wheeled mobile robot with DC motors):
 * co-simulation and model exchange from one library; fmi2Instantiate's fmuType selects
 * which. The equations live in model.c and what the FMI 2 and FMI 3 builds share
 * (instance data, variables, checks, doStep, the continuous states of model exchange, FMU
 * states) in instance.c; this file only maps FMI 2 calls onto them.
 *
 * Design choices worth knowing:
 *  - Everything lives in the instance struct: several instances are independent.
 *  - The FMI state machine of the instance's interface is enforced on every call:
 *    co-simulation instantiated -> initializationMode -> stepComplete -> terminated;
 *    model exchange instantiated -> initializationMode -> eventMode <->
 *    continuousTimeMode -> terminated; and error. A function of the other interface is
 *    refused with a message saying so. Any call that returns fmi2Error moves the
 *    instance to the error state, as the standard prescribes; from there only
 *    fmi2Reset, fmi2SetFMUstate (of a state taken earlier), fmi2Get* (for debugging)
 *    and fmi2FreeInstance are accepted.
 *  - Model exchange: 7 continuous states whatever L_a, no event indicators, no events
 *    (see instance.h): fmi2NewDiscreteStates always reports nothing to do, and
 *    fmi2CompletedIntegratorStep never asks for an event (completedIntegratorStepNotNeeded).
 *  - Errors are always reported through the logger (category "logStatusError"), even
 *    with loggingOn = false, because a silent fmi2Error is useless to the user.
 *  - Value references: parameters, then inputs, then outputs, as the variable table
 *    fmus/wmr/variables.toml says (config.h and modelDescription.xml are generated from
 *    it); tunable parameters may be set after initialization, fixed ones may not.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "instance.h"

#define INSTANCE_MAGIC 0x574d5231u /* "WMR1" */

static const WmrFlavour flavour = {
    "WMR", 0x574d5253u /* "WMRS" */, "FMUstate", "fmi2ExitInitializationMode", 0, NULL,
    "fmi2SetContinuousStates", "fmi2EnterEventMode",
};

/* The FMI 2.0 co-simulation and model-exchange states, as the shared phases. */
typedef enum {
    ST_INSTANTIATED = WMR_PHASE_INSTANTIATED,
    ST_INIT = WMR_PHASE_INIT,
    ST_STEP_COMPLETE = WMR_PHASE_STEP, /* co-simulation */
    ST_EVENT = WMR_PHASE_EVENT,        /* model exchange */
    ST_CONT = WMR_PHASE_CONT,          /* model exchange: continuousTimeMode */
    ST_TERMINATED = WMR_PHASE_TERMINATED,
    ST_ERROR = WMR_PHASE_ERROR
} MachineState;

#define ST_ANY (ST_INSTANTIATED | ST_INIT | ST_STEP_COMPLETE | ST_EVENT | ST_CONT \
                | ST_TERMINATED | ST_ERROR)
/* Model exchange: where the states, derivatives and event indicators can be read. */
#define ME_READ_STATES (ST_INIT | ST_EVENT | ST_CONT | ST_TERMINATED | ST_ERROR)

static const char *state_name(int st) {
    switch (st) {
    case ST_INSTANTIATED: return "instantiated";
    case ST_INIT: return "initializationMode";
    case ST_STEP_COMPLETE: return "stepComplete";
    case ST_EVENT: return "eventMode";
    case ST_CONT: return "continuousTimeMode";
    case ST_TERMINATED: return "terminated";
    case ST_ERROR: return "error";
    default: return "unknown";
    }
}

#define WHY_CS_ONLY "a co-simulation function, and the instance was created with fmuType = " \
                    "fmi2ModelExchange"
#define WHY_ME_ONLY "a model-exchange function, and the instance was created with fmuType = " \
                    "fmi2CoSimulation"

typedef struct {
    uint32_t magic;
    char *name;
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory alloc_mem;
    fmi2CallbackFreeMemory free_mem;
    fmi2ComponentEnvironment env;
    WmrInstance w; /* parameters, inputs, state, time and phase (instance.h) */
} Instance;

/* ---------------------------------------------------------------- logging */

/* The logger of the shared instance (instance.h): FMI 2's callback, with the instance
 * name; the text already has its '%' escaped (the callback takes a printf format). */
static void emit(const void *ctx, int error, const char *category, const char *text) {
    const Instance *inst = (const Instance *)ctx;
    if (inst->logger == NULL) return;
    inst->logger(inst->env, inst->name ? inst->name : "WMR", error ? fmi2Error : fmi2OK,
                 category, text);
}

/* Logs the message, moves the instance to the error state and returns fmi2Error. */
static fmi2Status fail(Instance *inst, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    wmr_vfail(&inst->w, fmt, ap);
    va_end(ap);
    return fmi2Error;
}

/* The instance if the handle is valid and the call allowed in the current state. */
static Instance *enter(fmi2Component c, const char *fn, int allowed) {
    Instance *inst = (Instance *)c;
    if (inst == NULL || inst->magic != INSTANCE_MAGIC)
        return NULL; /* no logger is reachable without a valid instance */
    return wmr_enter(&inst->w, fn, allowed, state_name(inst->w.cur.phase)) ? inst : NULL;
}

/* enter for a function of one interface only (WMR_CO_SIMULATION, WMR_MODEL_EXCHANGE). */
static Instance *enter_only(fmi2Component c, const char *fn, WmrInterface iface, int allowed) {
    Instance *inst = (Instance *)c;
    if (inst == NULL || inst->magic != INSTANCE_MAGIC) return NULL;
    return wmr_enter_interface(&inst->w, fn, iface, allowed, state_name(inst->w.cur.phase),
                               iface == WMR_CO_SIMULATION ? WHY_CS_ONLY : WHY_ME_ONLY)
               ? inst : NULL;
}

#define BEGIN(fn, allowed)                                  \
    Instance *inst = enter(c, fn, (allowed));               \
    if (inst == NULL) return fmi2Error

#define BEGIN_CS(fn, allowed)                                           \
    Instance *inst = enter_only(c, fn, WMR_CO_SIMULATION, (allowed));   \
    if (inst == NULL) return fmi2Error

#define BEGIN_ME(fn, allowed)                                           \
    Instance *inst = enter_only(c, fn, WMR_MODEL_EXCHANGE, (allowed));  \
    if (inst == NULL) return fmi2Error

/* A call of the shared instance (returning 1 or 0 with the reason in inst->w.msg): on
 * refusal, fail with the reason prefixed by the FMI function's name. */
#define CHECK(fn, call)                                                 \
    do {                                                                \
        if (!(call)) return fail(inst, "%s: %s", (fn), inst->w.msg);    \
    } while (0)

/* ------------------------------------------------------- common functions */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    BEGIN("fmi2SetDebugLogging", ST_ANY);
    CHECK("fmi2SetDebugLogging",
          wmr_set_debug_logging(&inst->w, loggingOn, nCategories, categories));
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    Instance tmp;
    Instance *inst;
    WmrInterface iface;
    const char *name = instanceName ? instanceName : "WMR";
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL) return NULL;
    /* A throw-away instance so that errors before allocation can still be logged. */
    memset(&tmp, 0, sizeof tmp);
    tmp.logger = functions->logger;
    tmp.env = functions->componentEnvironment;
    tmp.name = (char *)name;
    wmr_set_logger(&tmp.w, emit, &tmp, 1, 0);
    if (instanceName == NULL || instanceName[0] == '\0') {
        fail(&tmp, "fmi2Instantiate: instanceName must be a non-empty string");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange) {
        fail(&tmp, "fmi2Instantiate: fmuType = %d must be fmi2ModelExchange (%d) or "
                   "fmi2CoSimulation (%d)", (int)fmuType, (int)fmi2ModelExchange,
             (int)fmi2CoSimulation);
        return NULL;
    }
    iface = fmuType == fmi2ModelExchange ? WMR_MODEL_EXCHANGE : WMR_CO_SIMULATION;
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
    wmr_instance_init(&inst->w, &flavour, iface, inst->alloc_mem, inst->free_mem);
    wmr_set_logger(&inst->w, emit, inst, 1, loggingOn ? 1 : 0);
    wmr_log_call(&inst->w, "fmi2Instantiate: instance \"%s\" created for %s", name,
                 iface == WMR_MODEL_EXCHANGE ? "model exchange" : "co-simulation");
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
    /* Co-simulation: fixed-step RK4, the step is set by h_max, not a tolerance; model
     * exchange: the importer's integrator has the tolerance. */
    (void)toleranceDefined;
    (void)tolerance;
    CHECK("fmi2SetupExperiment",
          wmr_set_start_time(&inst->w, startTime, stopTimeDefined, stopTime));
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    BEGIN("fmi2EnterInitializationMode", ST_INSTANTIATED);
    inst->w.cur.phase = ST_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    BEGIN("fmi2ExitInitializationMode", ST_INIT);
    CHECK("fmi2ExitInitializationMode", wmr_exit_initialization(&inst->w));
    /* Model exchange starts with the event mode of the initial time. */
    inst->w.cur.phase =
        inst->w.interface == WMR_MODEL_EXCHANGE ? ST_EVENT : ST_STEP_COMPLETE;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    BEGIN("fmi2Terminate", ST_STEP_COMPLETE | ST_EVENT | ST_CONT);
    inst->w.cur.phase = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    BEGIN("fmi2Reset", ST_ANY);
    wmr_reset(&inst->w);
    return fmi2OK;
}

/* ------------------------------------------------------- get and set */

#define GET_STATES (ST_INIT | ST_STEP_COMPLETE | ST_EVENT | ST_CONT | ST_TERMINATED | ST_ERROR)
/* Which variables can be set in which state is checked by wmr_set_real: in
 * continuousTimeMode only inputs. */
#define SET_STATES (ST_INSTANTIATED | ST_INIT | ST_STEP_COMPLETE | ST_EVENT | ST_CONT)

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    WmrValues v;
    BEGIN("fmi2GetReal", GET_STATES);
    if (nvr == 0) return fmi2OK;
    if (vr == NULL || value == NULL)
        return fail(inst, "fmi2GetReal: vr or value is NULL with nvr = %zu", nvr);
    wmr_values(&inst->w, &v);
    for (size_t i = 0; i < nvr; i++)
        CHECK("fmi2GetReal", wmr_get_real(&inst->w, &v, vr[i], &value[i]));
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    WmrState staged;
    BEGIN("fmi2SetReal", SET_STATES);
    if (nvr == 0) return fmi2OK;
    if (vr == NULL || value == NULL)
        return fail(inst, "fmi2SetReal: vr or value is NULL with nvr = %zu", nvr);
    staged = inst->w.cur; /* committed only when every value is accepted */
    for (size_t i = 0; i < nvr; i++)
        CHECK("fmi2SetReal", wmr_set_real(&inst->w, &staged, vr[i], value[i]));
    inst->w.cur = staged;
    return fmi2OK;
}

/* WMR has only Real variables: other types accept empty requests only. */
static fmi2Status no_such_type(Instance *inst, const char *fn, const fmi2ValueReference vr[],
                               size_t nvr) {
    if (nvr == 0) return fmi2OK;
    return fail(inst, "%s: unknown value reference %u (WMR has only Real variables)", fn,
                vr ? (unsigned)vr[0] : 0u);
}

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

#define SNAP_STATES (ST_INSTANTIATED | ST_INIT | ST_STEP_COMPLETE | ST_EVENT | ST_CONT \
                     | ST_TERMINATED)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    BEGIN("fmi2GetFMUstate", SNAP_STATES);
    CHECK("fmi2GetFMUstate", wmr_state_get(&inst->w, FMUstate));
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    BEGIN("fmi2SetFMUstate", SNAP_STATES | ST_ERROR);
    CHECK("fmi2SetFMUstate", wmr_state_set(&inst->w, FMUstate));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    BEGIN("fmi2FreeFMUstate", ST_ANY);
    CHECK("fmi2FreeFMUstate", wmr_state_free(&inst->w, FMUstate));
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    BEGIN("fmi2SerializedFMUstateSize", ST_ANY);
    CHECK("fmi2SerializedFMUstateSize", wmr_state_size(&inst->w, FMUstate, size));
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serialized[],
                                 size_t size) {
    BEGIN("fmi2SerializeFMUstate", ST_ANY);
    CHECK("fmi2SerializeFMUstate", wmr_state_serialize(&inst->w, FMUstate, serialized, size));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    BEGIN("fmi2DeSerializeFMUstate", ST_ANY);
    CHECK("fmi2DeSerializeFMUstate",
          wmr_state_deserialize(&inst->w, serialized, size, FMUstate));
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
    BEGIN_CS("fmi2SetRealInputDerivatives", ST_ANY);
    (void)vr; (void)nvr; (void)order; (void)value;
    return fail(inst, "fmi2SetRealInputDerivatives: WMR holds inputs constant "
                      "(canInterpolateInputs=\"false\")");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    BEGIN_CS("fmi2GetRealOutputDerivatives", ST_ANY);
    (void)vr; (void)nvr; (void)order; (void)value;
    return fail(inst, "fmi2GetRealOutputDerivatives: not provided by WMR "
                      "(maxOutputDerivativeOrder=\"0\")");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    BEGIN_CS("fmi2DoStep", ST_STEP_COMPLETE);
    (void)noSetFMUStatePriorToCurrentPoint; /* states are small: nothing to release early */
    CHECK("fmi2DoStep",
          wmr_do_step(&inst->w, currentCommunicationPoint, communicationStepSize));
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    BEGIN_CS("fmi2CancelStep", ST_ANY);
    return fail(inst, "fmi2CancelStep: WMR steps synchronously; there is no step to cancel");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    BEGIN_CS("fmi2GetStatus", ST_ANY);
    (void)s;
    (void)value;
    return fmi2Discard; /* only meaningful for asynchronous doStep, which WMR has not */
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    BEGIN_CS("fmi2GetRealStatus", ST_ANY);
    if (s == fmi2LastSuccessfulTime && value != NULL) {
        *value = inst->w.cur.time;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    BEGIN_CS("fmi2GetIntegerStatus", ST_ANY);
    (void)s;
    (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    BEGIN_CS("fmi2GetBooleanStatus", ST_ANY);
    (void)s;
    (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    BEGIN_CS("fmi2GetStringStatus", ST_ANY);
    (void)s;
    (void)value;
    return fmi2Discard;
}

/* ------------------------------------------------------- model exchange */

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    BEGIN_ME("fmi2SetTime", ST_EVENT | ST_CONT);
    CHECK("fmi2SetTime", wmr_me_set_time(&inst->w, time));
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    BEGIN_ME("fmi2SetContinuousStates", ST_CONT);
    CHECK("fmi2SetContinuousStates", wmr_me_set_states(&inst->w, x, nx));
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    BEGIN_ME("fmi2GetContinuousStates", ME_READ_STATES);
    CHECK("fmi2GetContinuousStates", wmr_me_get_states(&inst->w, x, nx));
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    BEGIN_ME("fmi2GetDerivatives", ME_READ_STATES);
    CHECK("fmi2GetDerivatives", wmr_me_get_derivatives(&inst->w, derivatives, nx));
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[],
                                             size_t nx) {
    BEGIN_ME("fmi2GetNominalsOfContinuousStates", ST_INSTANTIATED | ME_READ_STATES);
    CHECK("fmi2GetNominalsOfContinuousStates", wmr_me_get_nominals(&inst->w, x_nominal, nx));
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    /* numberOfEventIndicators = 0: only an empty request is right. */
    BEGIN_ME("fmi2GetEventIndicators", ME_READ_STATES);
    CHECK("fmi2GetEventIndicators",
          wmr_me_get_event_indicators(&inst->w, eventIndicators, ni));
    return fmi2OK;
}

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    BEGIN_ME("fmi2EnterEventMode", ST_CONT);
    inst->w.cur.phase = ST_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    WmrEventInfo info;
    BEGIN_ME("fmi2NewDiscreteStates", ST_EVENT);
    if (eventInfo == NULL) return fail(inst, "fmi2NewDiscreteStates: eventInfo is NULL");
    /* No discrete states and no events: nothing to do, no next time event. */
    wmr_me_update_discrete_states(&inst->w, &info);
    eventInfo->newDiscreteStatesNeeded = info.discrete_states_need_update ? fmi2True : fmi2False;
    eventInfo->terminateSimulation = info.terminate_simulation ? fmi2True : fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = info.nominals_changed ? fmi2True : fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = info.values_changed ? fmi2True : fmi2False;
    eventInfo->nextEventTimeDefined = info.next_event_time_defined ? fmi2True : fmi2False;
    eventInfo->nextEventTime = info.next_event_time;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    BEGIN_ME("fmi2EnterContinuousTimeMode", ST_EVENT);
    inst->w.cur.phase = ST_CONT;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    BEGIN_ME("fmi2CompletedIntegratorStep", ST_CONT);
    (void)noSetFMUStatePriorToCurrentPoint; /* states are small: nothing to release early */
    if (enterEventMode == NULL || terminateSimulation == NULL)
        return fail(inst, "fmi2CompletedIntegratorStep: enterEventMode or terminateSimulation "
                          "is NULL");
    /* No step events (completedIntegratorStepNotNeeded="true"): nothing to do. */
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}
