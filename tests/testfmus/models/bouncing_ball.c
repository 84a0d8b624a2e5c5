/*
 * BouncingBall2 / BouncingBall3 (Model Exchange only): a ball dropped from h0.
 *
 *   der(h) = v, der(v) = -g, event indicator z = h.
 *   At the event (h <= 0 while falling): v := -e v, and h := 0 if it is slightly negative.
 *   If the speed after a bounce is below v_min the ball stays at rest (h = v = 0, no more
 *   events, z = 1), which ends the Zeno sequence of ever shorter bounces cleanly.
 *
 * Analytic solution: impacts at t1 = sqrt(2 h0 / g) and t(k+1) = t(k) + 2 e^k v1 / g with
 * v1 = g t1 (the speed of the first impact); the speed after bounce k is e^k v1.
 */
#include "kit.h"

typedef struct {
    double h, der_h, v, der_v, g, e, h0, v_min, z;
    bool at_rest;
} Model;

enum { VR_TIME, VR_H, VR_DER_H, VR_V, VR_DER_V, VR_G, VR_E, VR_H0, VR_V_MIN, VR_Z };

static const KitVar vars[] = {
    KIT_TIME(VR_TIME),
    KIT_VAR(VR_H, "h", T_F64, C_OUTPUT, V_CONTINUOUS, Model, h),
    KIT_VAR(VR_DER_H, "der(h)", T_F64, C_LOCAL, V_CONTINUOUS, Model, der_h),
    KIT_VAR(VR_V, "v", T_F64, C_OUTPUT, V_CONTINUOUS, Model, v),
    KIT_VAR(VR_DER_V, "der(v)", T_F64, C_LOCAL, V_CONTINUOUS, Model, der_v),
    KIT_VAR(VR_G, "g", T_F64, C_PARAM, V_FIXED, Model, g),
    KIT_VAR(VR_E, "e", T_F64, C_PARAM, V_FIXED, Model, e),
    KIT_VAR(VR_H0, "h0", T_F64, C_PARAM, V_FIXED, Model, h0),
    KIT_VAR(VR_V_MIN, "v_min", T_F64, C_PARAM, V_FIXED, Model, v_min),
    KIT_VAR(VR_Z, "z", T_F64, C_LOCAL, V_CONTINUOUS, Model, z),
};

static void start_values(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->g = 9.81;
    m->e = 0.7;
    m->h0 = 1.0;
    m->v_min = 0.1;
    m->h = m->h0;
}

static void initialize(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->h = m->h0;
    m->v = 0.0;
    m->at_rest = false;
}

static void calculate(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->der_h = m->at_rest ? 0.0 : m->v;
    m->der_v = m->at_rest ? 0.0 : -m->g;
    m->z = m->at_rest ? 1.0 : m->h;
}

static KitStatus check_set(KitInstance *inst, const KitVar *var, size_t element, const void *value)
{
    (void)element;
    double x = *(const double *)value;
    if ((var->vr == VR_G && !(x > 0)) || (var->vr == VR_E && !(x >= 0 && x < 1)) ||
        (var->vr == VR_H0 && !(x >= 0)) || (var->vr == VR_V_MIN && !(x > 0))) {
        kit_error(inst, "%s: %g is out of range for %s (g > 0, 0 <= e < 1, h0 >= 0, v_min > 0)",
                  kit_identifier, x, var->name);
        return KIT_ERROR;
    }
    return KIT_OK;
}

static void get_states(KitInstance *inst, double x[])
{
    Model *m = KIT_DATA(inst, Model);
    x[0] = m->h;
    x[1] = m->v;
}

static void set_states(KitInstance *inst, const double x[])
{
    Model *m = KIT_DATA(inst, Model);
    m->h = x[0];
    m->v = x[1];
}

static void derivatives(KitInstance *inst, double dx[])
{
    Model *m = KIT_DATA(inst, Model);
    dx[0] = m->der_h;
    dx[1] = m->der_v;
}

static void event_indicators(KitInstance *inst, double z[])
{
    z[0] = KIT_DATA(inst, Model)->z;
}

static KitStatus event_update(KitInstance *inst, KitEventInfo *info)
{
    Model *m = KIT_DATA(inst, Model);
    if (!m->at_rest && m->h <= 0.0 && m->v < 0.0) {
        double impact = -m->v;
        m->h = 0.0;
        m->v = m->e * impact;
        if (m->v < m->v_min) {
            m->v = 0.0;
            m->at_rest = true;
            kit_info(inst, "%s: the ball rests at t = %.17g (rebound speed %g < v_min = %g)",
                     kit_identifier, inst->s.time, m->e * impact, m->v_min);
        } else {
            kit_info(inst, "%s: bounce at t = %.17g, impact speed %g", kit_identifier,
                     inst->s.time, impact);
        }
        info->values_changed = true;
    }
    return KIT_OK;
}

const KitModel kit_model = {
    .interfaces = KIT_ME,
    .data_size = sizeof(Model),
    .vars = vars,
    .n_vars = KIT_LEN(vars),
    .n_states = 2,
    .n_event_indicators = 1,
    .can_get_set_state = true,
    .start_values = start_values,
    .initialize = initialize,
    .calculate = calculate,
    .check_set = check_set,
    .get_states = get_states,
    .set_states = set_states,
    .derivatives = derivatives,
    .event_indicators = event_indicators,
    .event_update = event_update,
};
