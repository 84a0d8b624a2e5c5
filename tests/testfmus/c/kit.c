/*
 * kit.c - the version-neutral half of the glue: logging, state-machine checks, variable access
 * through the model's table, and FMU state snapshots. See kit.h.
 */
#include "kit.h"

#include <ctype.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

const char *const kit_categories[KIT_N_CATEGORIES] = {
    "logEvents", "logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal"
};

/* ------------------------------------------------------------------------------------------ */
/* logging                                                                                     */

void kit_log(KitInstance *inst, KitStatus status, const char *fmt, ...)
{
    if (inst == NULL || inst->sink == NULL) {
        return;
    }
    int category = (int)status;  /* KIT_OK..KIT_FATAL map onto kit_categories in order */
    if (category < 0 || category >= KIT_N_CATEGORIES) {
        category = 3;
    }
    if (status == KIT_OK && !(inst->logging_on && inst->category_on[0])) {
        return;
    }
    char message[1024];
    va_list args;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    inst->sink(inst, status, kit_categories[category], message);
}

KitStatus kit_set_debug_logging(KitInstance *inst, const char *function, bool on, size_t n,
                                const char *const categories[])
{
    if (n > 0 && categories == NULL) {
        kit_error(inst, "%s: nCategories = %zu but categories is NULL", function, n);
        return KIT_ERROR;
    }
    bool wanted[KIT_N_CATEGORIES];
    for (int c = 0; c < KIT_N_CATEGORIES; c++) {
        wanted[c] = (n == 0);
    }
    for (size_t i = 0; i < n; i++) {
        int found = -1;
        for (int c = 0; c < KIT_N_CATEGORIES; c++) {
            if (categories[i] != NULL && strcmp(categories[i], kit_categories[c]) == 0) {
                found = c;
            }
        }
        if (found < 0) {
            kit_error(inst, "%s: unknown log category \"%s\" (this FMU has logEvents, "
                      "logStatusWarning, logStatusDiscard, logStatusError, logStatusFatal)",
                      function, categories[i] ? categories[i] : "(NULL)");
            return KIT_ERROR;
        }
        wanted[found] = true;
    }
    inst->logging_on = on;
    if (on) {
        memcpy(inst->category_on, wanted, sizeof wanted);
    }
    return KIT_OK;
}

/* ------------------------------------------------------------------------------------------ */
/* the state machine                                                                           */

static const struct {
    unsigned bit;
    const char *name;
} state_names[] = {
    {S_INSTANTIATED, "Instantiated"},
    {S_INIT, "Initialization Mode"},
    {S_CONFIG, "Configuration Mode"},
    {S_RECONFIG, "Reconfiguration Mode"},
    {S_EVENT, "Event Mode"},
    {S_CONT, "Continuous-Time Mode"},
#if KIT_FMI_VERSION == 2
    {S_STEP, "Step Complete"},
#else
    {S_STEP, "Step Mode"},
#endif
    {S_STEP_FAILED, "Step Failed"},
    {S_CLOCK_ACTIVATION, "Clock Activation Mode"},
    {S_TERMINATED, "Terminated"},
    {S_ERROR, "Error"},
    {S_FATAL, "Fatal"},
};

const char *kit_state_name(unsigned state)
{
    for (size_t i = 0; i < sizeof state_names / sizeof state_names[0]; i++) {
        if (state_names[i].bit == state) {
            return state_names[i].name;
        }
    }
    return "(unknown state)";
}

bool kit_allowed(KitInstance *inst, const char *function, unsigned allowed)
{
    if (inst->s.state & allowed) {
        return true;
    }
    char list[512] = "";
    size_t used = 0;
    for (size_t i = 0; i < sizeof state_names / sizeof state_names[0]; i++) {
        if ((allowed & state_names[i].bit) && used < sizeof list) {
            used += (size_t)snprintf(list + used, sizeof list - used, "%s%s",
                                     used ? ", " : "", state_names[i].name);
        }
    }
    kit_error(inst, "%s is not allowed in state %s (allowed in: %s)", function,
              kit_state_name(inst->s.state), used ? list : "no state of this FMU");
    return false;
}

static const char *interface_name(KitInterface interface)
{
    switch (interface) {
    case KIT_ME: return "Model Exchange";
    case KIT_CS: return "Co-Simulation";
    default: return "Scheduled Execution";
    }
}

bool kit_interface(KitInstance *inst, const char *function, KitInterface interface)
{
    if (inst->interface == interface) {
        return true;
    }
    kit_error(inst, "%s is a %s function, but this instance was instantiated for %s", function,
              interface_name(interface), interface_name(inst->interface));
    return false;
}

KitStatus kit_end(KitInstance *inst, KitStatus status)
{
    if (status == KIT_ERROR) {
        /* FMI 2: "the simulation cannot be continued with this FMU instance" (state Error);
         * FMI 3: "if any function returns fmi3Error, the FMU enters state Terminated". */
        inst->s.state = (KIT_FMI_VERSION == 2) ? S_ERROR : S_TERMINATED;
    } else if (status == KIT_FATAL) {
        inst->s.state = S_FATAL;
    }
    return status;
}

/* ------------------------------------------------------------------------------------------ */
/* instances                                                                                   */

KitInstance *kit_new(const char *function, const char *name, const char *token,
                     KitInterface interface, bool logging_on, KitLogSink sink, void *env,
                     void (*env_logger)(void), void *(*alloc)(size_t, size_t),
                     void (*dealloc)(void *), bool event_mode_used, bool early_return_allowed)
{
    /* A stack instance carries the logger until the real one exists. */
    KitInstance tmp;
    memset(&tmp, 0, sizeof tmp);
    snprintf(tmp.name, sizeof tmp.name, "%s", name ? name : kit_identifier);
    tmp.interface = interface;
    tmp.logging_on = logging_on;
    for (int c = 0; c < KIT_N_CATEGORIES; c++) {
        tmp.category_on[c] = true;
    }
    tmp.sink = sink;
    tmp.env = env;
    tmp.env_logger = env_logger;
    tmp.alloc = alloc ? alloc : calloc;
    tmp.dealloc = dealloc ? dealloc : free;
    tmp.s.state = S_INSTANTIATED;
    tmp.event_mode_used = event_mode_used;
    tmp.early_return_allowed = early_return_allowed;

    bool blank = true;
    for (const char *p = name; p && *p; p++) {
        if (!isspace((unsigned char)*p)) {
            blank = false;
        }
    }
    if (blank) {
        kit_error(&tmp, "%s: instanceName must be a non-empty string", function);
        return NULL;
    }
    if (token == NULL || strcmp(token, kit_token) != 0) {
        kit_error(&tmp, "%s: the token \"%s\" does not match \"%s\" of this binary of %s "
                  "(is the modelDescription.xml from another FMU?)", function,
                  token ? token : "(NULL)", kit_token, kit_identifier);
        return NULL;
    }
    if (!(kit_model.interfaces & interface)) {
        kit_error(&tmp, "%s: %s does not provide %s", function, kit_identifier,
                  interface_name(interface));
        return NULL;
    }
    if (event_mode_used && !kit_model.has_event_mode) {
        kit_error(&tmp, "%s: eventModeUsed = true, but %s has no event mode "
                  "(hasEventMode=\"false\")", function, kit_identifier);
        return NULL;
    }
    KitInstance *inst = tmp.alloc(1, sizeof *inst);
    void *data = tmp.alloc(1, kit_model.data_size ? kit_model.data_size : 1);
    if (inst == NULL || data == NULL) {
        kit_error(&tmp, "%s: out of memory", function);
        if (inst) tmp.dealloc(inst);
        if (data) tmp.dealloc(data);
        return NULL;
    }
    *inst = tmp;
    inst->data = data;
    kit_reset(inst);
    if (kit_model.instantiate && kit_model.instantiate(inst) != KIT_OK) {
        inst->dealloc(inst->data);
        inst->dealloc(inst);
        return NULL;
    }
    return inst;
}

void kit_free(KitInstance *inst)
{
    if (kit_model.free_instance) {
        kit_model.free_instance(inst);
    }
    void (*dealloc)(void *) = inst->dealloc;
    dealloc(inst->data);
    dealloc(inst);
}

void kit_reset(KitInstance *inst)
{
    memset(&inst->s, 0, sizeof inst->s);
    inst->s.state = S_INSTANTIATED;
    memset(inst->data, 0, kit_model.data_size);
    if (kit_model.start_values) {
        kit_model.start_values(inst);
    }
}

void kit_refresh(KitInstance *inst)
{
    if (inst->s.state & (S_INSTANTIATED | S_CONFIG)) {
        return;  /* nothing is computed yet: values are the start values */
    }
    if (inst->s.state == S_INIT && kit_model.initialize) {
        kit_model.initialize(inst);
    }
    if (kit_model.calculate) {
        kit_model.calculate(inst);
    }
}

/* ------------------------------------------------------------------------------------------ */
/* variables                                                                                   */

static const char *type_name(KitType type)
{
#if KIT_FMI_VERSION == 2
    switch (type) {
    case T_F64: return "Real";
    case T_I32: return "Integer (or Enumeration)";
    case T_BOOL: return "Boolean";
    case T_STR: return "String";
    default: return "(not an FMI 2 type)";
    }
#else
    static const char *const names[] = {
        "Float64", "Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32",
        "Int64 (or Enumeration)", "UInt64", "Boolean", "String", "Binary", "Clock"
    };
    return (unsigned)type < sizeof names / sizeof names[0] ? names[type] : "(unknown)";
#endif
}

static size_t element_size(KitType type)
{
    switch (type) {
    case T_F64: return sizeof(double);
    case T_F32: return sizeof(float);
    case T_I8: case T_U8: return 1;
    case T_I16: case T_U16: return 2;
    case T_I32: case T_U32: return 4;
    case T_I64: case T_U64: return 8;
    case T_BOOL: case T_CLOCK: return sizeof(bool);
    case T_STR: return KIT_STR_CAP;
    case T_BIN: return sizeof(KitBinary);
    }
    return 0;
}

const KitVar *kit_find(const char *function, KitInstance *inst, unsigned vr, KitType type)
{
    for (size_t i = 0; i < kit_model.n_vars; i++) {
        const KitVar *v = &kit_model.vars[i];
        if (v->vr != vr) {
            continue;
        }
        if (v->type != type) {
            kit_error(inst, "%s: value reference %u is \"%s\" of type %s, not %s", function, vr,
                      v->name, type_name(v->type), type_name(type));
            return NULL;
        }
        return v;
    }
    kit_error(inst, "%s: unknown value reference %u for type %s", function, vr, type_name(type));
    return NULL;
}

size_t kit_count(const KitInstance *inst, const KitVar *var)
{
    if (var->count_field >= 0) {
        return (size_t)*(const uint64_t *)((const uint8_t *)inst->data + var->count_field);
    }
    return var->count;
}

static uint8_t *element(KitInstance *inst, const KitVar *v, size_t j)
{
    return (uint8_t *)inst->data + v->offset + j * element_size(v->type);
}

/* Look up every value reference and check that they hold nvalues values in total. */
static bool collect(KitInstance *inst, const char *function, KitType type, const unsigned vr[],
                    size_t nvr, const void *values, size_t nvalues, const KitVar *found[])
{
    if ((nvr > 0 && vr == NULL) || (nvalues > 0 && values == NULL)) {
        kit_error(inst, "%s: NULL array argument with nvr = %zu, nValues = %zu", function, nvr,
                  nvalues);
        return false;
    }
    size_t total = 0;
    for (size_t i = 0; i < nvr; i++) {
        found[i] = kit_find(function, inst, vr[i], type);
        if (found[i] == NULL) {
            return false;
        }
        total += kit_count(inst, found[i]);
    }
    if (total != nvalues) {
        kit_error(inst, "%s: the %zu value reference(s) hold %zu value(s) in total, but "
                  "nValues = %zu (arrays are passed flattened in row-major order)",
                  function, nvr, total, nvalues);
        return false;
    }
    return true;
}

#define KIT_MAX_VRS 1024

KitStatus kit_get(KitInstance *inst, const char *function, KitType type, const unsigned vr[],
                  size_t nvr, void *values, size_t nvalues)
{
    const KitVar *found[KIT_MAX_VRS];
    if (nvr > KIT_MAX_VRS) {
        kit_error(inst, "%s: at most %d value references per call", function, KIT_MAX_VRS);
        return KIT_ERROR;
    }
    if (!collect(inst, function, type, vr, nvr, values, nvalues, found)) {
        return KIT_ERROR;
    }
    kit_refresh(inst);
    size_t k = 0;
    for (size_t i = 0; i < nvr; i++) {
        const KitVar *v = found[i];
        size_t n = kit_count(inst, v);
        for (size_t j = 0; j < n; j++, k++) {
            if (v->causality == C_INDEPENDENT) {
                ((double *)values)[k] = inst->s.time;
            } else if (type == T_STR) {
                ((const char **)values)[k] = (const char *)element(inst, v, j);
            } else if (type == T_BOOL) {
                bool b = *(const bool *)element(inst, v, j);
#if KIT_FMI_VERSION == 2
                ((int *)values)[k] = b ? 1 : 0;
#else
                ((bool *)values)[k] = b;
#endif
            } else {
                size_t size = element_size(type);
                memcpy((uint8_t *)values + k * size, element(inst, v, j), size);
            }
        }
    }
    return KIT_OK;
}

/* May `v` be set in the current state? If not, say why. */
static bool settable(const KitInstance *inst, const KitVar *v, const char **why)
{
    unsigned st = inst->s.state;
    switch (v->causality) {
    case C_INDEPENDENT:
        *why = "the independent variable cannot be set (time advances through doStep/setTime)";
        return false;
    case C_OUTPUT:
    case C_LOCAL:
    case C_CALC_PARAM:
        *why = "it is computed by the FMU (causality output, local or calculatedParameter)";
        return false;
    case C_STRUCT:
        if (st & S_CONFIG) return true;
        if ((st & S_RECONFIG) && v->variability == V_TUNABLE) return true;
        *why = "a structural parameter can only be set in Configuration Mode "
               "(call fmi3EnterConfigurationMode first)";
        return false;
    case C_PARAM:
        if (v->variability == V_CONSTANT) {
            *why = "it is a constant";
            return false;
        }
        if (st & (S_INSTANTIATED | S_INIT)) return true;
        if (v->variability == V_TUNABLE && (st & (S_EVENT | S_STEP | S_CLOCK_ACTIVATION)))
            return true;
        *why = v->variability == V_TUNABLE
                   ? "a tunable parameter can only be set before initialization ends, in "
                     "Event Mode or between communication steps"
                   : "a fixed parameter can only be set before initialization ends";
        return false;
    case C_INPUT:
        if (st & (S_INSTANTIATED | S_INIT | S_EVENT | S_STEP | S_CLOCK_ACTIVATION)) return true;
        if ((st & S_CONT) && v->variability == V_CONTINUOUS) return true;
        *why = (st & S_CONT) ? "only continuous inputs can be set in Continuous-Time Mode"
                             : "inputs cannot be set in this state";
        return false;
    }
    *why = "(unknown causality)";
    return false;
}

static bool check_settable(KitInstance *inst, const char *function, const KitVar *v)
{
    const char *why = "";
    if (settable(inst, v, &why)) {
        return true;
    }
    kit_error(inst, "%s: \"%s\" (value reference %u) cannot be set in state %s: %s", function,
              v->name, v->vr, kit_state_name(inst->s.state), why);
    return false;
}

KitStatus kit_set(KitInstance *inst, const char *function, KitType type, const unsigned vr[],
                  size_t nvr, const void *values, size_t nvalues)
{
    const KitVar *found[KIT_MAX_VRS];
    if (nvr > KIT_MAX_VRS) {
        kit_error(inst, "%s: at most %d value references per call", function, KIT_MAX_VRS);
        return KIT_ERROR;
    }
    if (!collect(inst, function, type, vr, nvr, values, nvalues, found)) {
        return KIT_ERROR;
    }
    size_t k = 0;
    for (size_t i = 0; i < nvr; i++) {
        const KitVar *v = found[i];
        if (!check_settable(inst, function, v)) {
            return KIT_ERROR;
        }
        size_t n = kit_count(inst, v);
        for (size_t j = 0; j < n; j++, k++) {
            if (type == T_STR) {
                const char *s = ((const char *const *)values)[k];
                if (s == NULL) {
                    kit_error(inst, "%s: NULL string for \"%s\"", function, v->name);
                    return KIT_ERROR;
                }
                if (strlen(s) >= KIT_STR_CAP) {
                    kit_error(inst, "%s: the string for \"%s\" has %zu bytes; this FMU keeps "
                              "at most %d", function, v->name, strlen(s), KIT_STR_CAP - 1);
                    return KIT_ERROR;
                }
                if (kit_model.check_set && kit_model.check_set(inst, v, j, s) != KIT_OK) {
                    return KIT_ERROR;
                }
                memcpy(element(inst, v, j), s, strlen(s) + 1);
            } else if (type == T_BOOL) {
#if KIT_FMI_VERSION == 2
                bool b = ((const int *)values)[k] != 0;
#else
                bool b = ((const bool *)values)[k];
#endif
                if (kit_model.check_set && kit_model.check_set(inst, v, j, &b) != KIT_OK) {
                    return KIT_ERROR;
                }
                *(bool *)element(inst, v, j) = b;
            } else {
                size_t size = element_size(type);
                const uint8_t *src = (const uint8_t *)values + k * size;
                if (kit_model.check_set && kit_model.check_set(inst, v, j, src) != KIT_OK) {
                    return KIT_ERROR;
                }
                memcpy(element(inst, v, j), src, size);
            }
        }
    }
    return KIT_OK;
}

KitStatus kit_get_binary(KitInstance *inst, const char *function, const unsigned vr[], size_t nvr,
                         size_t sizes[], const uint8_t *values[], size_t nvalues)
{
    const KitVar *found[KIT_MAX_VRS];
    if (nvr > KIT_MAX_VRS || (nvalues > 0 && sizes == NULL)) {
        kit_error(inst, "%s: too many value references or NULL valueSizes", function);
        return KIT_ERROR;
    }
    if (!collect(inst, function, T_BIN, vr, nvr, values, nvalues, found)) {
        return KIT_ERROR;
    }
    kit_refresh(inst);
    size_t k = 0;
    for (size_t i = 0; i < nvr; i++) {
        size_t n = kit_count(inst, found[i]);
        for (size_t j = 0; j < n; j++, k++) {
            const KitBinary *b = (const KitBinary *)element(inst, found[i], j);
            sizes[k] = b->size;
            values[k] = b->data;
        }
    }
    return KIT_OK;
}

KitStatus kit_set_binary(KitInstance *inst, const char *function, const unsigned vr[], size_t nvr,
                         const size_t sizes[], const uint8_t *const values[], size_t nvalues)
{
    const KitVar *found[KIT_MAX_VRS];
    if (nvr > KIT_MAX_VRS || (nvalues > 0 && sizes == NULL)) {
        kit_error(inst, "%s: too many value references or NULL valueSizes", function);
        return KIT_ERROR;
    }
    if (!collect(inst, function, T_BIN, vr, nvr, values, nvalues, found)) {
        return KIT_ERROR;
    }
    size_t k = 0;
    for (size_t i = 0; i < nvr; i++) {
        const KitVar *v = found[i];
        if (!check_settable(inst, function, v)) {
            return KIT_ERROR;
        }
        size_t n = kit_count(inst, v);
        for (size_t j = 0; j < n; j++, k++) {
            if (sizes[k] > KIT_BIN_CAP || (sizes[k] > 0 && values[k] == NULL)) {
                kit_error(inst, "%s: binary value of %zu bytes for \"%s\" (at most %d bytes, "
                          "and not NULL)", function, sizes[k], v->name, KIT_BIN_CAP);
                return KIT_ERROR;
            }
            KitBinary *b = (KitBinary *)element(inst, v, j);
            b->size = sizes[k];
            if (sizes[k] > 0) {
                memcpy(b->data, values[k], sizes[k]);
            }
        }
    }
    return KIT_OK;
}

KitStatus kit_get_clock(KitInstance *inst, const char *function, const unsigned vr[], size_t nvr,
                        bool values[])
{
    const KitVar *found[KIT_MAX_VRS];
    if (nvr > KIT_MAX_VRS || !collect(inst, function, T_CLOCK, vr, nvr, values, nvr, found)) {
        return KIT_ERROR;
    }
    for (size_t i = 0; i < nvr; i++) {
        values[i] = *(const bool *)element(inst, found[i], 0);
    }
    return KIT_OK;
}

KitStatus kit_set_clock(KitInstance *inst, const char *function, const unsigned vr[], size_t nvr,
                        const bool values[])
{
    const KitVar *found[KIT_MAX_VRS];
    if (nvr > KIT_MAX_VRS || !collect(inst, function, T_CLOCK, vr, nvr, values, nvr, found)) {
        return KIT_ERROR;
    }
    for (size_t i = 0; i < nvr; i++) {
        if (found[i]->causality != C_INPUT) {
            kit_error(inst, "%s: \"%s\" is not an input clock", function, found[i]->name);
            return KIT_ERROR;
        }
        *(bool *)element(inst, found[i], 0) = values[i];
    }
    return KIT_OK;
}

/* ------------------------------------------------------------------------------------------ */
/* FMU states: a header, the restorable part of the instance and a copy of the model data      */

#define KIT_STATE_MAGIC 0x4b495453u /* "KITS" */

typedef struct {
    uint32_t magic;
    uint32_t data_size;
    KitSnap s;
} KitStateHeader;

static size_t state_bytes(void)
{
    return sizeof(KitStateHeader) + kit_model.data_size;
}

static bool state_supported(KitInstance *inst, const char *function)
{
    if (kit_model.can_get_set_state) {
        return true;
    }
    kit_error(inst, "%s: %s does not support FMU states (canGetAndSetFMUstate=\"false\")",
              function, kit_identifier);
    return false;
}

static bool state_valid(KitInstance *inst, const char *function, const void *state)
{
    const KitStateHeader *h = state;
    if (h == NULL || h->magic != KIT_STATE_MAGIC || h->data_size != kit_model.data_size) {
        kit_error(inst, "%s: the FMU state %p was not made by this FMU", function, state);
        return false;
    }
    return true;
}

KitStatus kit_state_get(KitInstance *inst, const char *function, void **state)
{
    if (!state_supported(inst, function)) return KIT_ERROR;
    if (state == NULL) {
        kit_error(inst, "%s: NULL FMUstate argument", function);
        return KIT_ERROR;
    }
    KitStateHeader *h = *state;
    if (h != NULL && !state_valid(inst, function, h)) return KIT_ERROR;
    if (h == NULL) {
        h = inst->alloc(1, state_bytes());
        if (h == NULL) {
            kit_error(inst, "%s: out of memory", function);
            return KIT_ERROR;
        }
    }
    h->magic = KIT_STATE_MAGIC;
    h->data_size = (uint32_t)kit_model.data_size;
    h->s = inst->s;
    memcpy(h + 1, inst->data, kit_model.data_size);
    *state = h;
    return KIT_OK;
}

KitStatus kit_state_set(KitInstance *inst, const char *function, const void *state)
{
    if (!state_supported(inst, function) || !state_valid(inst, function, state)) {
        return KIT_ERROR;
    }
    const KitStateHeader *h = state;
    inst->s = h->s;
    memcpy(inst->data, h + 1, kit_model.data_size);
    return KIT_OK;
}

KitStatus kit_state_free(KitInstance *inst, const char *function, void **state)
{
    if (!state_supported(inst, function)) return KIT_ERROR;
    if (state == NULL || *state == NULL) {
        return KIT_OK;  /* nothing to free */
    }
    if (!state_valid(inst, function, *state)) return KIT_ERROR;
    inst->dealloc(*state);
    *state = NULL;
    return KIT_OK;
}

KitStatus kit_state_size(KitInstance *inst, const char *function, const void *state, size_t *size)
{
    if (!state_supported(inst, function) || !state_valid(inst, function, state)) {
        return KIT_ERROR;
    }
    if (size == NULL) {
        kit_error(inst, "%s: NULL size argument", function);
        return KIT_ERROR;
    }
    *size = state_bytes();
    return KIT_OK;
}

KitStatus kit_state_serialize(KitInstance *inst, const char *function, const void *state,
                              uint8_t bytes[], size_t size)
{
    if (!state_supported(inst, function) || !state_valid(inst, function, state)) {
        return KIT_ERROR;
    }
    if (bytes == NULL || size != state_bytes()) {
        kit_error(inst, "%s: a buffer of %zu bytes is needed, got %zu", function, state_bytes(),
                  bytes ? size : 0);
        return KIT_ERROR;
    }
    memcpy(bytes, state, size);
    return KIT_OK;
}

KitStatus kit_state_deserialize(KitInstance *inst, const char *function, const uint8_t bytes[],
                                size_t size, void **state)
{
    if (!state_supported(inst, function)) return KIT_ERROR;
    if (bytes == NULL || state == NULL || size != state_bytes()) {
        kit_error(inst, "%s: expected %zu bytes of serialized state, got %zu", function,
                  state_bytes(), bytes ? size : 0);
        return KIT_ERROR;
    }
    KitStateHeader header;
    memcpy(&header, bytes, sizeof header);
    if (!state_valid(inst, function, &header)) return KIT_ERROR;
    if (*state != NULL && !state_valid(inst, function, *state)) return KIT_ERROR;
    void *copy = (*state != NULL) ? *state : inst->alloc(1, size);
    if (copy == NULL) {
        kit_error(inst, "%s: out of memory", function);
        return KIT_ERROR;
    }
    memcpy(copy, bytes, size);
    *state = copy;
    return KIT_OK;
}

/* ------------------------------------------------------------------------------------------ */

bool kit_close(double a, double b)
{
    return fabs(a - b) <= 1e-9 * fmax(1.0, fmax(fabs(a), fabs(b)));
}
