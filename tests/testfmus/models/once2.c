/*
 * Once2 (FMI 2.0 Co-Simulation, canBeInstantiatedOnlyOncePerProcess="true"): a second live
 * instance in the same process is refused (NULL, with a log message). y = time.
 *
 * The one global of the kit: whether an instance of this library is alive.
 */
#include "kit.h"

static volatile int alive = 0;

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
    if (!__sync_bool_compare_and_swap(&alive, 0, 1)) {
        kit_error(inst, "Once2 refuses to instantiate \"%s\": another instance is alive in this "
                  "process and canBeInstantiatedOnlyOncePerProcess=\"true\"", inst->name);
        return KIT_ERROR;
    }
    return KIT_OK;
}

static void free_instance(KitInstance *inst)
{
    (void)inst;
    __sync_lock_release(&alive);
}

static void calculate(KitInstance *inst)
{
    KIT_DATA(inst, Model)->y = inst->s.time;
}

const KitModel kit_model = {
    .interfaces = KIT_CS,
    .data_size = sizeof(Model),
    .vars = vars,
    .n_vars = KIT_LEN(vars),
    .can_get_set_state = true,
    .instantiate = instantiate,
    .free_instance = free_instance,
    .calculate = calculate,
};
