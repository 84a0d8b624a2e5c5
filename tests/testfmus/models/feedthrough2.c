/*
 * Feedthrough2 (FMI 2.0 Co-Simulation): one output with direct feedthrough and one without.
 *
 *   y_direct = k * u                      (depends on u at the same instant)
 *   dx/dt = -x / tau + u,  x(t0) = x0     (depends on no input at the same instant)
 *
 * x is integrated exactly over each step with u held constant:
 *   x(t + h) = x(t) e^(-h/tau) + u tau (1 - e^(-h/tau)).
 */
#include <math.h>

#include "kit.h"

typedef struct {
    double u, y_direct, x, k, tau, x0;
} Model;

enum { VR_TIME, VR_U, VR_Y_DIRECT, VR_X, VR_K, VR_TAU, VR_X0 };

static const KitVar vars[] = {
    KIT_TIME(VR_TIME),
    KIT_VAR(VR_U, "u", T_F64, C_INPUT, V_CONTINUOUS, Model, u),
    KIT_VAR(VR_Y_DIRECT, "y_direct", T_F64, C_OUTPUT, V_CONTINUOUS, Model, y_direct),
    KIT_VAR(VR_X, "x", T_F64, C_OUTPUT, V_CONTINUOUS, Model, x),
    KIT_VAR(VR_K, "k", T_F64, C_PARAM, V_TUNABLE, Model, k),
    KIT_VAR(VR_TAU, "tau", T_F64, C_PARAM, V_FIXED, Model, tau),
    KIT_VAR(VR_X0, "x0", T_F64, C_PARAM, V_FIXED, Model, x0),
};

static void start_values(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->k = 2.0;
    m->tau = 0.5;
    m->x0 = 1.0;
    m->x = m->x0;
}

static void initialize(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->x = m->x0;
}

static void calculate(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->y_direct = m->k * m->u;
}

static KitStatus check_set(KitInstance *inst, const KitVar *var, size_t element, const void *value)
{
    (void)element;
    if (var->vr == VR_TAU && !(*(const double *)value > 0.0)) {
        kit_error(inst, "Feedthrough2: tau must be > 0, got %g", *(const double *)value);
        return KIT_ERROR;
    }
    return KIT_OK;
}

static KitStatus do_step(KitInstance *inst, double t, double h, KitStepResult *result)
{
    (void)t; (void)result;
    Model *m = KIT_DATA(inst, Model);
    double decay = exp(-h / m->tau);
    m->x = m->x * decay + m->u * m->tau * -expm1(-h / m->tau);
    return KIT_OK;
}

const KitModel kit_model = {
    .interfaces = KIT_CS,
    .data_size = sizeof(Model),
    .vars = vars,
    .n_vars = KIT_LEN(vars),
    .can_get_set_state = true,
    .start_values = start_values,
    .initialize = initialize,
    .calculate = calculate,
    .check_set = check_set,
    .do_step = do_step,
};
