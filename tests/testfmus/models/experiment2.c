/*
 * Experiment2 (FMI 2.0 Co-Simulation; DefaultExperiment startTime="1" stopTime="3"
 * stepSize="0.25"): shows what the importer passed to fmi2SetupExperiment.
 *
 *   start_seen = startTime, stop_seen = stopTime (-1 when stopTimeDefined is false), y = time.
 */
#include "kit.h"

typedef struct {
    double start_seen, stop_seen, y;
} Model;

enum { VR_TIME, VR_START_SEEN, VR_STOP_SEEN, VR_Y };

static const KitVar vars[] = {
    KIT_TIME(VR_TIME),
    KIT_VAR(VR_START_SEEN, "start_seen", T_F64, C_OUTPUT, V_DISCRETE, Model, start_seen),
    KIT_VAR(VR_STOP_SEEN, "stop_seen", T_F64, C_OUTPUT, V_DISCRETE, Model, stop_seen),
    KIT_VAR(VR_Y, "y", T_F64, C_OUTPUT, V_CONTINUOUS, Model, y),
};

static void calculate(KitInstance *inst)
{
    Model *m = KIT_DATA(inst, Model);
    m->start_seen = inst->s.start_time;
    m->stop_seen = inst->s.stop_defined ? inst->s.stop_time : -1.0;
    m->y = inst->s.time;
}

const KitModel kit_model = {
    .interfaces = KIT_CS,
    .data_size = sizeof(Model),
    .vars = vars,
    .n_vars = KIT_LEN(vars),
    .can_get_set_state = true,
    .calculate = calculate,
};
