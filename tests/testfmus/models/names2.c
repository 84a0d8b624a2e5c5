/*
 * Names2 (FMI 2.0 Co-Simulation, variableNamingConvention="structured"): outputs with odd but
 * legal names (see the model description for the exact spelling):
 *
 *   pos[i,j] = 10 i + j + time   (i, j in 1..2)
 *   'x,y'    = 42 (a constant)
 *   'say \"hi\"' = 2 time        (the structured grammar has no bare " inside a q-name, only the
 *                                 escape \" ; the name is the 12 characters 'say \"hi\"')
 *   'u copy' = u                 (direct feedthrough from the input u)
 */
#include "kit.h"

typedef struct {
    double pos[2][2], xy, say_hi, u, u_copy;
} Model;

enum { VR_TIME, VR_POS11, VR_POS12, VR_POS21, VR_POS22, VR_XY, VR_SAY_HI, VR_U, VR_U_COPY };

static const KitVar vars[] = {
    KIT_TIME(VR_TIME),
    KIT_VAR(VR_POS11, "pos[1,1]", T_F64, C_OUTPUT, V_CONTINUOUS, Model, pos[0][0]),
    KIT_VAR(VR_POS12, "pos[1,2]", T_F64, C_OUTPUT, V_CONTINUOUS, Model, pos[0][1]),
    KIT_VAR(VR_POS21, "pos[2,1]", T_F64, C_OUTPUT, V_CONTINUOUS, Model, pos[1][0]),
    KIT_VAR(VR_POS22, "pos[2,2]", T_F64, C_OUTPUT, V_CONTINUOUS, Model, pos[1][1]),
    KIT_VAR(VR_XY, "'x,y'", T_F64, C_OUTPUT, V_CONSTANT, Model, xy),
    KIT_VAR(VR_SAY_HI, "'say \\\"hi\\\"'", T_F64, C_OUTPUT, V_CONTINUOUS, Model, say_hi),
    KIT_VAR(VR_U, "u", T_F64, C_INPUT, V_CONTINUOUS, Model, u),
    KIT_VAR(VR_U_COPY, "'u copy'", T_F64, C_OUTPUT, V_CONTINUOUS, Model, u_copy),
};

static void start_values(KitInstance *inst)
{
    KIT_DATA(inst, Model)->xy = 42.0;
}

static void calculate(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    for (int i = 0; i < 2; i++) {
        for (int j = 0; j < 2; j++) {
            m->pos[i][j] = 10.0 * (i + 1) + (j + 1) + inst->s.time;
        }
    }
    m->say_hi = 2.0 * inst->s.time;
    m->u_copy = m->u;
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
