/*
 * Types2 (FMI 2.0 Co-Simulation): one input and one output of each FMI 2 type, with direct
 * feedthrough, plus outputs that only change at doStep.
 *
 *   y_real = gain * u_real + offset      y_int  = u_int + int_offset
 *   y_bool = !u_bool                     y_str  = prefix + u_str (cut at 255 bytes)
 *   y_enum = u_enum (Color: red=1, green=2, blue=3; other values are refused)
 *   counter = completed doSteps, toggle flips at each doStep, label = "step <counter>",
 *   t_out = time. flag is a Boolean parameter that is only stored (read it back).
 */
#include <stdio.h>
#include <string.h>

#include "kit.h"

typedef struct {
    double u_real, y_real, t_out, gain, offset;
    int32_t u_int, y_int, u_enum, y_enum, counter, int_offset;
    bool u_bool, y_bool, toggle, flag;
    char u_str[KIT_STR_CAP], y_str[KIT_STR_CAP], label[KIT_STR_CAP], prefix[KIT_STR_CAP];
} Model;

enum {
    VR_TIME, VR_U_REAL, VR_U_INT, VR_U_BOOL, VR_U_STR, VR_U_ENUM,
    VR_Y_REAL, VR_Y_INT, VR_Y_BOOL, VR_Y_STR, VR_Y_ENUM,
    VR_COUNTER, VR_TOGGLE, VR_LABEL, VR_T_OUT,
    VR_GAIN, VR_OFFSET, VR_INT_OFFSET, VR_PREFIX, VR_FLAG
};

static const KitVar vars[] = {
    KIT_TIME(VR_TIME),
    KIT_VAR(VR_U_REAL, "u_real", T_F64, C_INPUT, V_CONTINUOUS, Model, u_real),
    KIT_VAR(VR_U_INT, "u_int", T_I32, C_INPUT, V_DISCRETE, Model, u_int),
    KIT_VAR(VR_U_BOOL, "u_bool", T_BOOL, C_INPUT, V_DISCRETE, Model, u_bool),
    KIT_VAR(VR_U_STR, "u_str", T_STR, C_INPUT, V_DISCRETE, Model, u_str),
    KIT_VAR(VR_U_ENUM, "u_enum", T_I32, C_INPUT, V_DISCRETE, Model, u_enum),
    KIT_VAR(VR_Y_REAL, "y_real", T_F64, C_OUTPUT, V_CONTINUOUS, Model, y_real),
    KIT_VAR(VR_Y_INT, "y_int", T_I32, C_OUTPUT, V_DISCRETE, Model, y_int),
    KIT_VAR(VR_Y_BOOL, "y_bool", T_BOOL, C_OUTPUT, V_DISCRETE, Model, y_bool),
    KIT_VAR(VR_Y_STR, "y_str", T_STR, C_OUTPUT, V_DISCRETE, Model, y_str),
    KIT_VAR(VR_Y_ENUM, "y_enum", T_I32, C_OUTPUT, V_DISCRETE, Model, y_enum),
    KIT_VAR(VR_COUNTER, "counter", T_I32, C_OUTPUT, V_DISCRETE, Model, counter),
    KIT_VAR(VR_TOGGLE, "toggle", T_BOOL, C_OUTPUT, V_DISCRETE, Model, toggle),
    KIT_VAR(VR_LABEL, "label", T_STR, C_OUTPUT, V_DISCRETE, Model, label),
    KIT_VAR(VR_T_OUT, "t_out", T_F64, C_OUTPUT, V_CONTINUOUS, Model, t_out),
    KIT_VAR(VR_GAIN, "gain", T_F64, C_PARAM, V_TUNABLE, Model, gain),
    KIT_VAR(VR_OFFSET, "offset", T_F64, C_PARAM, V_FIXED, Model, offset),
    KIT_VAR(VR_INT_OFFSET, "int_offset", T_I32, C_PARAM, V_FIXED, Model, int_offset),
    KIT_VAR(VR_PREFIX, "prefix", T_STR, C_PARAM, V_FIXED, Model, prefix),
    KIT_VAR(VR_FLAG, "flag", T_BOOL, C_PARAM, V_FIXED, Model, flag),
};

static void start_values(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->u_enum = 1;
    m->gain = 2.0;
    m->offset = 0.5;
    m->int_offset = 10;
    strcpy(m->prefix, "pre:");
    m->flag = true;
    strcpy(m->label, "step 0");
}

static void calculate(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->y_real = m->gain * m->u_real + m->offset;
    m->y_int = m->u_int + m->int_offset;
    m->y_bool = !m->u_bool;
    size_t np = strlen(m->prefix), nu = strlen(m->u_str);
    if (nu > KIT_STR_CAP - 1 - np) {
        nu = KIT_STR_CAP - 1 - np;  /* both fit on their own; together they are cut */
    }
    memcpy(m->y_str, m->prefix, np);
    memcpy(m->y_str + np, m->u_str, nu);
    m->y_str[np + nu] = '\0';
    m->y_enum = m->u_enum;
    m->t_out = inst->s.time;
}

static KitStatus check_set(KitInstance *inst, const KitVar *var, size_t element, const void *value)
{
    (void)element;
    int32_t item = *(const int32_t *)value;
    if (var->vr == VR_U_ENUM && (item < 1 || item > 3)) {
        kit_error(inst, "Types2: %d is not an item of the enumeration Color (red=1, green=2, "
                  "blue=3) for u_enum", (int)item);
        return KIT_ERROR;
    }
    return KIT_OK;
}

static KitStatus do_step(KitInstance *inst, double t, double h, KitStepResult *result)
{
    (void)t; (void)h; (void)result;
    Model *m = KIT_DATA(inst, Model);
    m->counter++;
    m->toggle = !m->toggle;
    snprintf(m->label, sizeof m->label, "step %d", (int)m->counter);
    return KIT_OK;
}

const KitModel kit_model = {
    .interfaces = KIT_CS,
    .data_size = sizeof(Model),
    .vars = vars,
    .n_vars = KIT_LEN(vars),
    .can_get_set_state = true,
    .start_values = start_values,
    .calculate = calculate,
    .check_set = check_set,
    .do_step = do_step,
};
