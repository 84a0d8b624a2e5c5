/*
 * Faults2 / Faults3 (Co-Simulation): misbehaving native code, to test that the importer
 * survives it (run these in a child process).
 *
 *   y = time. The first doStep that starts at t >= fault_time does what `mode` says:
 *     0 nothing   1 segmentation fault (write through NULL)   2 abort()   3 exit(0)
 *     4 hang forever (a sleep loop)   5 return fmi2Error / fmi3Error with a logged reason
 *     6 exit(3)   7 write bytes that are no importer's message into every file
 *     descriptor from 3 to 63 (then carry on)   8 send SIGTERM to the parent process
 *     (then carry on)   9 start a process that sleeps forever, once (then carry on)
 *     10 into every descriptor from 3 to 63, the head of a reply announcing 400 bytes,
 *     then one byte every 100 ms (then carry on)   11 the same announcing 1 GiB, then
 *     bytes as fast as they are taken   12 a well-formed reply whose payload is not
 *     what the importer's reply holds (then carry on)
 *
 * With WMR_TEST_FAULT_IN_INSTANTIATE set to a mode, instantiate does what that mode
 * says instead (5: nothing; 4 and 10 only for WMR_TEST_FAULT_SECONDS when that is set).
 *
 * A library constructor appends one line to the file named by WMR_TEST_CONSTRUCTOR_MARKER
 * (when set) as soon as the shared library is loaded, before any FMI function is called: it
 * shows when (and in which process) native code was loaded.
 */
#define _POSIX_C_SOURCE 200809L

#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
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

/* write all of data into every descriptor from 3 to 63 that takes it */
static void write_everywhere(const char *data, size_t n)
{
    for (int fd = 3; fd < 64; fd++) {
        ssize_t ignored = write(fd, data, n);
        (void)ignored;
    }
}

/* the head of a reply of the importer's pipe: a 4-byte little-endian length, code 'o' */
static void reply_head(uint32_t length)
{
    char head[5] = {(char)(length & 0xff), (char)((length >> 8) & 0xff),
                    (char)((length >> 16) & 0xff), (char)((length >> 24) & 0xff), 'o'};
    write_everywhere(head, sizeof head);
}

/* how long modes 4 and 10 last when done in instantiate (s; < 0: as in doStep) */
static double fault_seconds(void)
{
    const char *s = getenv("WMR_TEST_FAULT_SECONDS");
    return s != NULL && *s != '\0' ? atof(s) : -1.0;
}

static void nap(double seconds)
{
    struct timespec ts = {(time_t)seconds, (long)((seconds - (double)(time_t)seconds) * 1e9)};
    nanosleep(&ts, NULL);
}

/* modes 1-4 and 6-12 (see the top of the file); limit: seconds for modes 4 and 10 (< 0:
 * forever and 400 bytes) */
static void fault(int mode, double limit)
{
    switch (mode) {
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
        if (limit >= 0) {
            nap(limit);
            break;
        }
        for (;;) {
            sleep(1);
        }
    case 6:
        exit(3);
    case 7: {
        static const char junk[] = "\xff\xff\xff\x7fZ not a message of anyone's";
        write_everywhere(junk, sizeof junk - 1);
        break;
    }
    case 8:
        kill(getppid(), SIGTERM);
        break;
    case 9: {
        static int started = 0; /* one process, however many steps come */
        if (!started && fork() == 0) {
            for (;;) {
                pause();
            }
        }
        started = 1;
        break;
    }
    case 10: {
        int n = limit >= 0 ? (int)(limit * 10.0) : 400;
        reply_head(400);
        for (int k = 0; k < n && k < 400; k++) {
            nap(0.1);
            write_everywhere("x", 1);
        }
        break;
    }
    case 11: {
        static char block[1 << 16];
        memset(block, 'x', sizeof block);
        reply_head(1u << 30);
        for (long k = 0; k < (1L << 30) / (long)sizeof block; k++) {
            write_everywhere(block, sizeof block);
        }
        break;
    }
    case 12: {
        static const char frame[] = "\x05\x00\x00\x00ojunk!";
        write_everywhere(frame, sizeof frame - 1);
        break;
    }
    }
}

static void start_values(KitInstance *inst)
{
    /* called by instantiate: WMR_TEST_FAULT_IN_INSTANTIATE makes the fault happen there */
    const char *mode = getenv("WMR_TEST_FAULT_IN_INSTANTIATE");
    if (mode != NULL && *mode != '\0') {
        fault(atoi(mode), fault_seconds());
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
    if (var->vr == VR_MODE && (mode < 0 || mode > 12)) {
        kit_error(inst, "%s: mode must be 0..12 (0 none, 1 segfault, 2 abort, 3 exit(0), 4 hang, "
                  "5 error, 6 exit(3), 7 write into others' descriptors, 8 SIGTERM the "
                  "parent, 9 start a process, 10 trickle a reply, 11 announce 1 GiB, 12 a "
                  "reply of junk), got %d", kit_identifier, (int)mode);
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
    if (m->mode == 5) {
        kit_error(inst, "%s: fault mode 5: doStep at t = %g fails on purpose (fault_time = %g)",
                  kit_identifier, t, m->fault_time);
        return KIT_ERROR;
    }
    fault(m->mode, -1.0);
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
