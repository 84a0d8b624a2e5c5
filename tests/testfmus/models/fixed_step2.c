/*
 * FixedStep2 (FMI 2.0 Co-Simulation, canHandleVariableCommunicationStepSize="false"): doStep
 * accepts only the communication step size 0.1 (the DefaultExperiment stepSize); any other
 * size returns fmi2Error with a message. y = time.
 */
#include "kit.h"

#define FIXED_STEP 0.1

typedef struct {
    double y;
} Model;

enum { VR_TIME, VR_Y };

static const KitVar vars[] = {
    KIT_TIME(VR_TIME),
    KIT_VAR(VR_Y, "y", T_F64, C_OUTPUT, V_CONTINUOUS, Model, y),
};

static void calculate(KitInstance *inst)
{
    KIT_DATA(inst, Model)->y = inst->s.time;
}

static KitStatus do_step(KitInstance *inst, double t, double h, KitStepResult *result)
{
    (void)t; (void)result;
    if (!kit_close(h, FIXED_STEP)) {
        kit_error(inst, "FixedStep2 accepts only communicationStepSize = %g "
                  "(canHandleVariableCommunicationStepSize=\"false\"), got %.17g", FIXED_STEP, h);
        return KIT_ERROR;
    }
    return KIT_OK;
}

const KitModel kit_model = {
    .interfaces = KIT_CS,
    .data_size = sizeof(Model),
    .vars = vars,
    .n_vars = KIT_LEN(vars),
    .can_get_set_state = true,
    .calculate = calculate,
    .do_step = do_step,
};
