/*
 * Integrator2 (FMI 2.0, Model Exchange and Co-Simulation in one FMU):
 *
 *   der(x) = gain u, x(t0) = x0, y = x (no direct feedthrough).
 *
 * Co-Simulation integrates exactly with u held over the step: x(t + h) = x(t) + gain u h.
 * See README.md for the analytic solution of two instances wired into a loop.
 */
#include "kit.h"

typedef struct {
    double u, x, der_x, y, gain, x0;
} Model;

enum { VR_TIME, VR_U, VR_X, VR_DER_X, VR_Y, VR_GAIN, VR_X0 };

static const KitVar vars[] = {
    KIT_TIME(VR_TIME),
    KIT_VAR(VR_U, "u", T_F64, C_INPUT, V_CONTINUOUS, Model, u),
    KIT_VAR(VR_X, "x", T_F64, C_LOCAL, V_CONTINUOUS, Model, x),
    KIT_VAR(VR_DER_X, "der(x)", T_F64, C_LOCAL, V_CONTINUOUS, Model, der_x),
    KIT_VAR(VR_Y, "y", T_F64, C_OUTPUT, V_CONTINUOUS, Model, y),
    KIT_VAR(VR_GAIN, "gain", T_F64, C_PARAM, V_FIXED, Model, gain),
    KIT_VAR(VR_X0, "x0", T_F64, C_PARAM, V_FIXED, Model, x0),
};

static void start_values(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->gain = 1.0;
    m->x0 = 0.0;
}

static void initialize(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->x = m->x0;
}

static void calculate(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->der_x = m->gain * m->u;
    m->y = m->x;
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

static KitStatus do_step(KitInstance *inst, double t, double h, KitStepResult *result)
{
    (void)t; (void)result;
    Model *m = KIT_DATA(inst, Model);
    m->x += m->gain * m->u * h;
    return KIT_OK;
}

const KitModel kit_model = {
    .interfaces = KIT_ME | KIT_CS,
    .data_size = sizeof(Model),
    .vars = vars,
    .n_vars = KIT_LEN(vars),
    .n_states = 1,
    .can_get_set_state = true,
    .start_values = start_values,
    .initialize = initialize,
    .calculate = calculate,
    .get_states = get_states,
    .set_states = set_states,
    .derivatives = derivatives,
    .do_step = do_step,
};
