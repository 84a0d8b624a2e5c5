/*
 * Types3 (FMI 3.0 Co-Simulation): one input and one output of each FMI 3 type, with direct
 * feedthrough.
 *
 *   y_<type> = u_<type> for every numeric type (so that the extreme values of each type round
 *   trip exactly), y_bool = !u_bool, y_str = u_str, y_enum = u_enum (Color: red=1, green=2,
 *   blue=3; other values are refused);
 *   counter = completed doSteps; blob is a Binary parameter, blob_size its length in bytes.
 */
#include <string.h>

#include "kit.h"

typedef struct {
    float u_f32, y_f32;
    double u_f64, y_f64;
    int8_t u_i8, y_i8;
    uint8_t u_u8, y_u8;
    int16_t u_i16, y_i16;
    uint16_t u_u16, y_u16;
    int32_t u_i32, y_i32;
    uint32_t u_u32, y_u32;
    int64_t u_i64, y_i64;
    uint64_t u_u64, y_u64;
    bool u_bool, y_bool;
    char u_str[KIT_STR_CAP], y_str[KIT_STR_CAP];
    int64_t u_enum, y_enum;
    uint32_t counter, blob_size;
    KitBinary blob;
} Model;

enum {
    VR_TIME,
    VR_U_F32, VR_Y_F32, VR_U_F64, VR_Y_F64, VR_U_I8, VR_Y_I8, VR_U_U8, VR_Y_U8,
    VR_U_I16, VR_Y_I16, VR_U_U16, VR_Y_U16, VR_U_I32, VR_Y_I32, VR_U_U32, VR_Y_U32,
    VR_U_I64, VR_Y_I64, VR_U_U64, VR_Y_U64, VR_U_BOOL, VR_Y_BOOL, VR_U_STR, VR_Y_STR,
    VR_U_ENUM, VR_Y_ENUM, VR_COUNTER, VR_BLOB, VR_BLOB_SIZE
};

#define PAIR(U, Y, type, var, u, y)                                   \
    KIT_VAR(U, #u, type, C_INPUT, var, Model, u),                     \
    KIT_VAR(Y, #y, type, C_OUTPUT, var, Model, y)

static const KitVar vars[] = {
    KIT_TIME(VR_TIME),
    PAIR(VR_U_F32, VR_Y_F32, T_F32, V_CONTINUOUS, u_f32, y_f32),
    PAIR(VR_U_F64, VR_Y_F64, T_F64, V_CONTINUOUS, u_f64, y_f64),
    PAIR(VR_U_I8, VR_Y_I8, T_I8, V_DISCRETE, u_i8, y_i8),
    PAIR(VR_U_U8, VR_Y_U8, T_U8, V_DISCRETE, u_u8, y_u8),
    PAIR(VR_U_I16, VR_Y_I16, T_I16, V_DISCRETE, u_i16, y_i16),
    PAIR(VR_U_U16, VR_Y_U16, T_U16, V_DISCRETE, u_u16, y_u16),
    PAIR(VR_U_I32, VR_Y_I32, T_I32, V_DISCRETE, u_i32, y_i32),
    PAIR(VR_U_U32, VR_Y_U32, T_U32, V_DISCRETE, u_u32, y_u32),
    PAIR(VR_U_I64, VR_Y_I64, T_I64, V_DISCRETE, u_i64, y_i64),
    PAIR(VR_U_U64, VR_Y_U64, T_U64, V_DISCRETE, u_u64, y_u64),
    PAIR(VR_U_BOOL, VR_Y_BOOL, T_BOOL, V_DISCRETE, u_bool, y_bool),
    PAIR(VR_U_STR, VR_Y_STR, T_STR, V_DISCRETE, u_str, y_str),
    PAIR(VR_U_ENUM, VR_Y_ENUM, T_I64, V_DISCRETE, u_enum, y_enum),
    KIT_VAR(VR_COUNTER, "counter", T_U32, C_OUTPUT, V_DISCRETE, Model, counter),
    KIT_VAR(VR_BLOB, "blob", T_BIN, C_PARAM, V_FIXED, Model, blob),
    KIT_VAR(VR_BLOB_SIZE, "blob_size", T_U32, C_OUTPUT, V_DISCRETE, Model, blob_size),
};

static void start_values(KitInstance *inst)
{
    static const uint8_t blob[] = {0xDE, 0xAD, 0xBE, 0xEF};  /* start="DEADBEEF" */
    Model *m = KIT_DATA(inst, Model);
    m->u_enum = 1;
    m->blob.size = sizeof blob;
    memcpy(m->blob.data, blob, sizeof blob);
}

static void calculate(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->y_f32 = m->u_f32;
    m->y_f64 = m->u_f64;
    m->y_i8 = m->u_i8;
    m->y_u8 = m->u_u8;
    m->y_i16 = m->u_i16;
    m->y_u16 = m->u_u16;
    m->y_i32 = m->u_i32;
    m->y_u32 = m->u_u32;
    m->y_i64 = m->u_i64;
    m->y_u64 = m->u_u64;
    m->y_bool = !m->u_bool;
    memcpy(m->y_str, m->u_str, sizeof m->y_str);
    m->y_enum = m->u_enum;
    m->blob_size = (uint32_t)m->blob.size;
}

static KitStatus check_set(KitInstance *inst, const KitVar *var, size_t element, const void *value)
{
    (void)element;
    if (var->vr == VR_U_ENUM) {
        int64_t item = *(const int64_t *)value;
        if (item < 1 || item > 3) {
            kit_error(inst, "Types3: %lld is not an item of the enumeration Color (red=1, "
                      "green=2, blue=3) for u_enum", (long long)item);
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
    .start_values = start_values,
    .calculate = calculate,
    .check_set = check_set,
    .do_step = do_step,
};
