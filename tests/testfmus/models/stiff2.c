/*
 * Stiff2 (FMI 2.0 Model Exchange only): a linear stiff system with a closed-form solution.
 *
 *   der(x1) = -x1 + x2,  der(x2) = -k x2,  x1(0) = x2(0) = 1   (k = 1e4 by default)
 *
 *   x2(t) = e^(-k t),  x1(t) = (k e^(-t) - e^(-k t)) / (k - 1)   (k != 1)
 */
#include "kit.h"

typedef struct {
    double x1, der_x1, x2, der_x2, k;
} Model;

enum { VR_TIME, VR_X1, VR_DER_X1, VR_X2, VR_DER_X2, VR_K };

static const KitVar vars[] = {
    KIT_TIME(VR_TIME),
    KIT_VAR(VR_X1, "x1", T_F64, C_OUTPUT, V_CONTINUOUS, Model, x1),
    KIT_VAR(VR_DER_X1, "der(x1)", T_F64, C_LOCAL, V_CONTINUOUS, Model, der_x1),
    KIT_VAR(VR_X2, "x2", T_F64, C_OUTPUT, V_CONTINUOUS, Model, x2),
    KIT_VAR(VR_DER_X2, "der(x2)", T_F64, C_LOCAL, V_CONTINUOUS, Model, der_x2),
    KIT_VAR(VR_K, "k", T_F64, C_PARAM, V_FIXED, Model, k),
};

static void start_values(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->k = 1e4;
    m->x1 = 1.0;
    m->x2 = 1.0;
}

static void initialize(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->x1 = 1.0;
    m->x2 = 1.0;
}

static void calculate(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->der_x1 = -m->x1 + m->x2;
    m->der_x2 = -m->k * m->x2;
}

static void get_states(KitInstance *inst, double x[])
{
    Model *m = KIT_DATA(inst, Model);
    x[0] = m->x1;
    x[1] = m->x2;
}

static void set_states(KitInstance *inst, const double x[])
{
    Model *m = KIT_DATA(inst, Model);
    m->x1 = x[0];
    m->x2 = x[1];
}

static void derivatives(KitInstance *inst, double dx[])
{
    Model *m = KIT_DATA(inst, Model);
    dx[0] = m->der_x1;
    dx[1] = m->der_x2;
}

const KitModel kit_model = {
    .interfaces = KIT_ME,
    .data_size = sizeof(Model),
    .vars = vars,
    .n_vars = KIT_LEN(vars),
    .n_states = 2,
    .can_get_set_state = true,
    .start_values = start_values,
    .initialize = initialize,
    .calculate = calculate,
    .get_states = get_states,
    .set_states = set_states,
    .derivatives = derivatives,
};
