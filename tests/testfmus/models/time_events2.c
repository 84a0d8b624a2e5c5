/*
 * TimeEvents2 (FMI 2.0 Model Exchange only): time events announced through nextEventTime.
 *
 *   der(x) = rate, x(t0) = 0; rate starts at +1 and changes sign at t0 + k period (k = 1, 2,
 *   ...), so x is a triangle wave: x(t0 + k period) = period for odd k and 0 for even k.
 */
#include "kit.h"

typedef struct {
    double x, der_x, rate, period;
    double next_time;   /* the next time event */
    int64_t n_events;   /* time events handled so far */
} Model;

enum { VR_TIME, VR_X, VR_DER_X, VR_RATE, VR_PERIOD };

static const KitVar vars[] = {
    KIT_TIME(VR_TIME),
    KIT_VAR(VR_X, "x", T_F64, C_OUTPUT, V_CONTINUOUS, Model, x),
    KIT_VAR(VR_DER_X, "der(x)", T_F64, C_LOCAL, V_CONTINUOUS, Model, der_x),
    KIT_VAR(VR_RATE, "rate", T_F64, C_OUTPUT, V_DISCRETE, Model, rate),
    KIT_VAR(VR_PERIOD, "period", T_F64, C_PARAM, V_FIXED, Model, period),
};

static void start_values(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->period = 0.25;
    m->rate = 1.0;
}

static void initialize(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->x = 0.0;
    m->rate = 1.0;
    m->n_events = 0;
    m->next_time = inst->s.start_time + m->period;
}

static void calculate(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->der_x = m->rate;
}

static KitStatus check_set(KitInstance *inst, const KitVar *var, size_t element, const void *value)
{
    (void)element;
    if (var->vr == VR_PERIOD && !(*(const double *)value > 0.0)) {
        kit_error(inst, "TimeEvents2: period must be > 0, got %g", *(const double *)value);
        return KIT_ERROR;
    }
    return KIT_OK;
}

static void get_states(KitInstance *inst, double x[])
{
    x[0] = KIT_DATA(inst, Model)->x;
}

static void set_states(KitInstance *inst, const double x[])
{
    KIT_DATA(inst, Model)->x = x[0];
}

static void derivatives(KitInstance *inst, double dx[])
{
    dx[0] = KIT_DATA(inst, Model)->der_x;
}

static KitStatus event_update(KitInstance *inst, KitEventInfo *info)
{
    Model *m = KIT_DATA(inst, Model);
    if (inst->s.time >= m->next_time || kit_close(inst->s.time, m->next_time)) {
        m->n_events++;
        m->rate = -m->rate;
        m->next_time = inst->s.start_time + (double)(m->n_events + 1) * m->period;
        kit_info(inst, "TimeEvents2: time event %lld at t = %.17g, rate = %g",
                 (long long)m->n_events, inst->s.time, m->rate);
    }
    info->next_event_time_defined = true;
    info->next_event_time = m->next_time;
    return KIT_OK;
}

const KitModel kit_model = {
    .interfaces = KIT_ME,
    .data_size = sizeof(Model),
    .vars = vars,
    .n_vars = KIT_LEN(vars),
    .n_states = 1,
    .can_get_set_state = true,
    .start_values = start_values,
    .initialize = initialize,
    .calculate = calculate,
    .check_set = check_set,
    .get_states = get_states,
    .set_states = set_states,
    .derivatives = derivatives,
    .event_update = event_update,
};
