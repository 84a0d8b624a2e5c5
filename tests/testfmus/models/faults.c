/*
 * Faults2 / Faults3 (Co-Simulation): misbehaving native code, to test that the importer
 * survives it (run these in a child process).
 *
 *   y = time. The first doStep that starts at t >= fault_time does what `mode` says:
 *     0 nothing   1 segmentation fault (write through NULL)   2 abort()   3 exit(0)
 *     4 hang forever (a sleep loop)   5 return fmi2Error / fmi3Error with a logged reason
 *     6 exit(3)   7 write bytes that are no importer's message into every file
 *     descriptor from 3 to 63 (then carry on)   8 send SIGTERM to the parent process
 *     (then carry on)
 *
 * With WMR_TEST_CRASH_IN_INSTANTIATE set (non-empty), instantiate crashes (segmentation
 * fault) instead.
 *
 * A library constructor appends one line to the file named by WMR_TEST_CONSTRUCTOR_MARKER
 * (when set) as soon as the shared library is loaded, before any FMI function is called: it
 * shows when (and in which process) native code was loaded.
 */
#define _POSIX_C_SOURCE 200809L

#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>

#include "kit.h"

__attribute__((constructor)) static void announce_load(void)
{
    const char *path = getenv("WMR_TEST_CONSTRUCTOR_MARKER");
    if (path == NULL || *path == '\0') {
        return;
    }
    FILE *f = fopen(path, "a");
    if (f != NULL) {
        fprintf(f, "%s loaded in pid %ld\n", kit_identifier, (long)getpid());
        fclose(f);
    }
}

typedef struct {
    double y, fault_time;
    int32_t mode;
} Model;

enum { VR_TIME, VR_Y, VR_MODE, VR_FAULT_TIME };

static const KitVar vars[] = {
    KIT_TIME(VR_TIME),
    KIT_VAR(VR_Y, "y", T_F64, C_OUTPUT, V_CONTINUOUS, Model, y),
    KIT_VAR(VR_MODE, "mode", T_I32, C_PARAM, V_FIXED, Model, mode),
    KIT_VAR(VR_FAULT_TIME, "fault_time", T_F64, C_PARAM, V_FIXED, Model, fault_time),
};

static void start_values(KitInstance *inst)
{
    /* called by instantiate: WMR_TEST_CRASH_IN_INSTANTIATE set makes it crash there */
    const char *crash = getenv("WMR_TEST_CRASH_IN_INSTANTIATE");
    if (crash != NULL && *crash != '\0') {
        volatile int *volatile p = NULL;
        *p = 42;
    }
    Model *m = KIT_DATA(inst, Model);
    m->mode = 0;
    m->fault_time = 0.5;
}

static void calculate(KitInstance *inst)
{
    KIT_DATA(inst, Model)->y = inst->s.time;
}

static KitStatus check_set(KitInstance *inst, const KitVar *var, size_t element, const void *value)
{
    (void)element;
    int32_t mode = *(const int32_t *)value;
    if (var->vr == VR_MODE && (mode < 0 || mode > 8)) {
        kit_error(inst, "%s: mode must be 0..8 (0 none, 1 segfault, 2 abort, 3 exit(0), 4 hang, "
                  "5 error, 6 exit(3), 7 write into others' descriptors, 8 SIGTERM the "
                  "parent), got %d", kit_identifier, (int)mode);
        return KIT_ERROR;
    }
    return KIT_OK;
}

static KitStatus do_step(KitInstance *inst, double t, double h, KitStepResult *result)
{
    (void)h; (void)result;
    Model *m = KIT_DATA(inst, Model);
    if (m->mode == 0 || (t < m->fault_time && !kit_close(t, m->fault_time))) {
        return KIT_OK;
    }
    kit_info(inst, "%s: fault mode %d at t = %g", kit_identifier, (int)m->mode, t);
    switch (m->mode) {
    case 1: {
        /* both the pointer and the target are volatile: the store cannot be optimised away
         * or replaced by a trap instruction */
        volatile int *volatile p = NULL;
        *p = 42;
        break;
    }
    case 2:
        abort();
    case 3:
        exit(0);
    case 4:
        for (;;) {
            sleep(1);
        }
    case 5:
        kit_error(inst, "%s: fault mode 5: doStep at t = %g fails on purpose (fault_time = %g)",
                  kit_identifier, t, m->fault_time);
        return KIT_ERROR;
    case 6:
        exit(3);
    case 7: {
        static const char junk[] = "\xff\xff\xff\x7fZ not a message of anyone's";
        for (int fd = 3; fd < 64; fd++) {
            ssize_t ignored = write(fd, junk, sizeof junk - 1);
            (void)ignored;
        }
        break;
    }
    case 8:
        kill(getppid(), SIGTERM);
        break;
    }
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
