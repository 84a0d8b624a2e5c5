/*
 * Loop2 (FMI 2.0 Co-Simulation): y = a * u + b with direct feedthrough.
 *
 * Two instances wired into a loop (y1 -> u2, y2 -> u1) have the fixed point
 *   y1 = (a1 b2 + b1) / (1 - a1 a2),  y2 = a2 y1 + b2   (if a1 a2 != 1).
 */
#include "kit.h"

typedef struct {
    double u, y, a, b;
} Model;

enum { VR_TIME, VR_U, VR_Y, VR_A, VR_B };

static const KitVar vars[] = {
    KIT_TIME(VR_TIME),
    KIT_VAR(VR_U, "u", T_F64, C_INPUT, V_CONTINUOUS, Model, u),
    KIT_VAR(VR_Y, "y", T_F64, C_OUTPUT, V_CONTINUOUS, Model, y),
    KIT_VAR(VR_A, "a", T_F64, C_PARAM, V_FIXED, Model, a),
    KIT_VAR(VR_B, "b", T_F64, C_PARAM, V_FIXED, Model, b),
};

static void start_values(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->a = 0.5;
    m->b = 1.0;
}

static void calculate(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->y = m->a * m->u + m->b;
}

const KitModel kit_model = {
    .interfaces = KIT_CS,
    .data_size = sizeof(Model),
    .vars = vars,
    .n_vars = KIT_LEN(vars),
    .can_get_set_state = true,
    .start_values = start_values,
    .calculate = calculate,
};
