/*
 * Overlap2 (FMI 2.0 Co-Simulation): counts how many of its instances, across the whole
 * loaded library, are inside doStep at the same moment.
 *
 * doStep marks itself active in a counter shared by every instance of this binary (the
 * kind of global state that makes an FMU unsafe to step from two threads), holds the step
 * for `hold_us` microseconds so that a concurrent step would overlap it, and records the
 * largest count it has seen. Output `overlap` is that largest count (1 when no two steps
 * ever ran together), output `y` integrates `u` exactly: y(t + h) = y(t) + u h.
 */
#define _POSIX_C_SOURCE 199309L
#include <time.h>

#include "kit.h"

typedef struct {
    double u, y, overlap, hold_us;
} Model;

enum { VR_TIME, VR_U, VR_Y, VR_OVERLAP, VR_HOLD };

static const KitVar vars[] = {
    KIT_TIME(VR_TIME),
    KIT_VAR(VR_U, "u", T_F64, C_INPUT, V_CONTINUOUS, Model, u),
    KIT_VAR(VR_Y, "y", T_F64, C_OUTPUT, V_CONTINUOUS, Model, y),
    KIT_VAR(VR_OVERLAP, "overlap", T_F64, C_OUTPUT, V_DISCRETE, Model, overlap),
    KIT_VAR(VR_HOLD, "hold_us", T_F64, C_PARAM, V_FIXED, Model, hold_us),
};

/* Shared by every instance of this library: deliberately not thread-safe to use, so the
 * counts are updated atomically only to measure, never to protect. */
static int active = 0;
static int most = 0;

static void start_values(KitInstance *inst)
{
    KIT_DATA(inst, Model)->hold_us = 200.0;
}

static void calculate(KitInstance *inst)
{
    KIT_DATA(inst, Model)->overlap = (double)__atomic_load_n(&most, __ATOMIC_SEQ_CST);
}

static KitStatus do_step(KitInstance *inst, double t, double h, KitStepResult *result)
{
    (void)t; (void)result;
    Model *m = KIT_DATA(inst, Model);
    int now = __atomic_add_fetch(&active, 1, __ATOMIC_SEQ_CST);
    int seen = __atomic_load_n(&most, __ATOMIC_SEQ_CST);
    while (now > seen && !__atomic_compare_exchange_n(&most, &seen, now, false,
                                                      __ATOMIC_SEQ_CST, __ATOMIC_SEQ_CST)) {
    }
    if (m->hold_us > 0) {
        struct timespec wait = {0, (long)(m->hold_us * 1000.0)};
        nanosleep(&wait, NULL);
    }
    m->y += m->u * h;
    __atomic_sub_fetch(&active, 1, __ATOMIC_SEQ_CST);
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
    .do_step = do_step,
};
