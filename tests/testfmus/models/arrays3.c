/*
 * Arrays3 (FMI 3.0 Co-Simulation): array variables.
 *
 *   n        structural parameter (UInt64, fixed, 1..8, start 3): the length of u and y; it
 *            can only be set in Configuration Mode
 *   u[i]     input, length n, start i (1-based); elements beyond the start list also start at i
 *   y[i]     = 2 u[i]
 *   M[i,j]   = 10 i + j + time, fixed shape 2x3, exchanged row-major: M[1,1] M[1,2] M[1,3] M[2,1]..
 *   idx[i]   = i * counter (Int32, 3 elements), counter = completed doSteps
 *   gains    parameter, 3 elements, start 1 2 3;  g_out[i] = gains[i] * time
 */
#include "kit.h"

#define N_MAX 8

typedef struct {
    uint64_t n;
    double u[N_MAX], y[N_MAX];
    double M[2][3];
    int32_t idx[3];
    double gains[3], g_out[3];
    uint32_t counter;
} Model;

enum { VR_TIME, VR_N, VR_U, VR_Y, VR_M, VR_IDX, VR_GAINS, VR_G_OUT, VR_COUNTER };

static const KitVar vars[] = {
    KIT_TIME(VR_TIME),
    KIT_VAR(VR_N, "n", T_U64, C_STRUCT, V_FIXED, Model, n),
    KIT_DYN_ARRAY(VR_U, "u", T_F64, C_INPUT, V_CONTINUOUS, Model, u, n),
    KIT_DYN_ARRAY(VR_Y, "y", T_F64, C_OUTPUT, V_CONTINUOUS, Model, y, n),
    KIT_ARRAY(VR_M, "M", T_F64, C_OUTPUT, V_CONTINUOUS, Model, M, 6),
    KIT_ARRAY(VR_IDX, "idx", T_I32, C_OUTPUT, V_DISCRETE, Model, idx, 3),
    KIT_ARRAY(VR_GAINS, "gains", T_F64, C_PARAM, V_TUNABLE, Model, gains, 3),
    KIT_ARRAY(VR_G_OUT, "g_out", T_F64, C_OUTPUT, V_CONTINUOUS, Model, g_out, 3),
    KIT_VAR(VR_COUNTER, "counter", T_U32, C_OUTPUT, V_DISCRETE, Model, counter),
};

static void start_values(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->n = 3;
    for (int i = 0; i < N_MAX; i++) {
        m->u[i] = i + 1;
    }
    for (int i = 0; i < 3; i++) {
        m->gains[i] = i + 1;
    }
}

static void calculate(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    for (uint64_t i = 0; i < m->n; i++) {
        m->y[i] = 2.0 * m->u[i];
    }
    for (int i = 0; i < 2; i++) {
        for (int j = 0; j < 3; j++) {
            m->M[i][j] = 10.0 * (i + 1) + (j + 1) + inst->s.time;
        }
    }
    for (int i = 0; i < 3; i++) {
        m->idx[i] = (int32_t)((i + 1) * m->counter);
        m->g_out[i] = m->gains[i] * inst->s.time;
    }
}

static KitStatus check_set(KitInstance *inst, const KitVar *var, size_t element, const void *value)
{
    (void)element;
    if (var->vr == VR_N) {
        uint64_t n = *(const uint64_t *)value;
        if (n < 1 || n > N_MAX) {
            kit_error(inst, "Arrays3: the structural parameter n must be in 1..%d, got %llu",
                      N_MAX, (unsigned long long)n);
            return KIT_ERROR;
        }
    }
    return KIT_OK;
}

static KitStatus do_step(KitInstance *inst, double t, double h, KitStepResult *result)
{
    (void)t; (void)h; (void)result;
    KIT_DATA(inst, Model)->counter++;
    return KIT_OK;
}

const KitModel kit_model = {
    .interfaces = KIT_CS,
    .data_size = sizeof(Model),
    .vars = vars,
    .n_vars = KIT_LEN(vars),
    .can_get_set_state = true,
    .has_structural_parameters = true,
    .start_values = start_values,
    .calculate = calculate,
    .check_set = check_set,
    .do_step = do_step,
};
