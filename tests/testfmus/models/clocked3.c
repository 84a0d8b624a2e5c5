/*
 * Clocked3 (FMI 3.0 Co-Simulation with hasEventMode="true"): one input clock, so that an
 * importer's refusal of clocks can be tested.
 *
 *   tick      input clock (triggered), set with fmi3SetClock in Event Mode
 *   ticks     number of event iterations (fmi3UpdateDiscreteStates) in which tick was active
 *
 * FMI 3.0: "For FMUs that have clocks, eventModeUsed == fmi3True is required", so an instance
 * with eventModeUsed = fmi3False is refused.
 */
#include "kit.h"

typedef struct {
    bool tick;
    double ticks;
} Model;

enum { VR_TIME, VR_TICK, VR_TICKS };

static const KitVar vars[] = {
    KIT_TIME(VR_TIME),
    KIT_VAR(VR_TICK, "tick", T_CLOCK, C_INPUT, V_DISCRETE, Model, tick),
    KIT_VAR(VR_TICKS, "ticks", T_F64, C_OUTPUT, V_DISCRETE, Model, ticks),
};

static KitStatus instantiate(KitInstance *inst)
{
    if (!inst->event_mode_used) {
        kit_error(inst, "Clocked3 has an input clock and needs eventModeUsed = true at "
                  "fmi3InstantiateCoSimulation (FMI 3.0: FMUs with clocks require event mode)");
        return KIT_ERROR;
    }
    return KIT_OK;
}

static KitStatus event_update(KitInstance *inst, KitEventInfo *info)
{
    (void)info;
    Model *m = KIT_DATA(inst, Model);
    if (m->tick) {
        m->ticks += 1.0;
        kit_info(inst, "Clocked3: tick at t = %.17g (%g ticks)", inst->s.time, m->ticks);
    }
    return KIT_OK;
}

const KitModel kit_model = {
    .interfaces = KIT_CS,
    .data_size = sizeof(Model),
    .vars = vars,
    .n_vars = KIT_LEN(vars),
    .can_get_set_state = true,
    .has_event_mode = true,
    .instantiate = instantiate,
    .event_update = event_update,
};
