/*
 * Scheduled3 (FMI 3.0 Scheduled Execution only, no Co-Simulation or Model Exchange element):
 * it exists to test that an importer names the interface type correctly (and refuses it if
 * it does not support Scheduled Execution).
 *
 *   tick      input clock (triggered): fmi3ActivateModelPartition(tick, t) runs the partition
 *   count     number of activations so far (Int32, clocked by tick)
 *   y         the time of the last activation (Float64, clocked by tick)
 */
#include "kit.h"

typedef struct {
    bool tick;
    int32_t count;
    double y;
} Model;

enum { VR_TIME, VR_TICK, VR_COUNT, VR_Y };

static const KitVar vars[] = {
    KIT_TIME(VR_TIME),
    KIT_VAR(VR_TICK, "tick", T_CLOCK, C_INPUT, V_DISCRETE, Model, tick),
    KIT_VAR(VR_COUNT, "count", T_I32, C_OUTPUT, V_DISCRETE, Model, count),
    KIT_VAR(VR_Y, "y", T_F64, C_OUTPUT, V_DISCRETE, Model, y),
};

static KitStatus activate_partition(KitInstance *inst, unsigned clock_vr, double t)
{
    (void)clock_vr;  /* the only input clock */
    Model *m = KIT_DATA(inst, Model);
    m->count++;
    m->y = t;
    return KIT_OK;
}

const KitModel kit_model = {
    .interfaces = KIT_SE,
    .data_size = sizeof(Model),
    .vars = vars,
    .n_vars = KIT_LEN(vars),
    .can_get_set_state = true,
    .activate_partition = activate_partition,
};
