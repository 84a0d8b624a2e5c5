/*
 * Stop2 / Stop3 (Co-Simulation): the model asks the importer to stop at t_stop.
 *
 *   y = time, counter = number of doSteps that advanced time.
 *
 * The first doStep whose end would pass t_stop integrates up to t_stop exactly and stops there:
 *  - FMI 2.0 (Stop2): it returns fmi2Discard; then fmi2GetBooleanStatus(fmi2Terminated) is
 *    fmi2True and fmi2GetRealStatus(fmi2LastSuccessfulTime) is t_stop.
 *  - FMI 3.0 (Stop3): it returns fmi3OK with terminateSimulation = fmi3True and
 *    lastSuccessfulTime = t_stop (FMI 3.0 fmi3DoStep: "when terminateSimulation = fmi3True, the
 *    FMU requests to stop the simulation"; fmi3Discard would mean "the FMU is in the same state
 *    as before the call", which is not the case). earlyReturn is fmi3True only if the importer
 *    allowed early return at instantiation.
 */
#include "kit.h"

typedef struct {
    double y, t_stop;
    int32_t counter;
} Model;

enum { VR_TIME, VR_Y, VR_COUNTER, VR_T_STOP };

static const KitVar vars[] = {
    KIT_TIME(VR_TIME),
    KIT_VAR(VR_Y, "y", T_F64, C_OUTPUT, V_CONTINUOUS, Model, y),
    KIT_VAR(VR_COUNTER, "counter", T_I32, C_OUTPUT, V_DISCRETE, Model, counter),
    KIT_VAR(VR_T_STOP, "t_stop", T_F64, C_PARAM, V_FIXED, Model, t_stop),
};

static void start_values(KitInstance *inst)
{
    KIT_DATA(inst, Model)->t_stop = 0.5;
}

static void calculate(KitInstance *inst)
{
    KIT_DATA(inst, Model)->y = inst->s.time;
}

static KitStatus do_step(KitInstance *inst, double t, double h, KitStepResult *result)
{
    Model *m = KIT_DATA(inst, Model);
    double end = t + h;
    if (end <= m->t_stop || kit_close(end, m->t_stop)) {
        m->counter++;
        return KIT_OK;
    }
    double reached = m->t_stop > t ? m->t_stop : t;
    if (reached > t) {
        m->counter++;
    }
    result->last_successful_time = reached;
    result->terminate = true;
#if KIT_FMI_VERSION == 2
    kit_log(inst, KIT_DISCARD, "%s: t_stop = %g reached: the step from %g to %g stopped at %g; "
            "fmi2GetBooleanStatus(fmi2Terminated) is true, please terminate",
            kit_identifier, m->t_stop, t, end, reached);
    return KIT_DISCARD;
#else
    kit_info(inst, "%s: t_stop = %g reached: the step from %g to %g stopped at %g with "
             "terminateSimulation = true", kit_identifier, m->t_stop, t, end, reached);
    return KIT_OK;
#endif
}

const KitModel kit_model = {
    .interfaces = KIT_CS,
    .data_size = sizeof(Model),
    .vars = vars,
    .n_vars = KIT_LEN(vars),
    .can_get_set_state = true,
    .start_values = start_values,
    .calculate = calculate,
    .do_step = do_step,
};
