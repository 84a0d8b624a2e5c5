/*
 * NullInstance2 (FMI 2.0 Co-Simulation): fmi2Instantiate logs why and returns NULL.
 *
 * Every other function is safe with a NULL component: the glue (fmi2.c) returns fmi2Error for
 * a NULL instance before touching anything, and fmi2FreeInstance(NULL) does nothing.
 */
#include "kit.h"

typedef struct {
    double y;
} Model;

enum { VR_TIME, VR_Y };

static const KitVar vars[] = {
    KIT_TIME(VR_TIME),
    KIT_VAR(VR_Y, "y", T_F64, C_OUTPUT, V_CONTINUOUS, Model, y),
};

static KitStatus instantiate(KitInstance *inst)
{
    kit_error(inst, "NullInstance2 refuses to instantiate: it exists to test that importers "
              "handle a NULL instance from fmi2Instantiate (instance \"%s\")", inst->name);
    return KIT_ERROR;
}

const KitModel kit_model = {
    .interfaces = KIT_CS,
    .data_size = sizeof(Model),
    .vars = vars,
    .n_vars = KIT_LEN(vars),
    .can_get_set_state = false,
    .instantiate = instantiate,
};
