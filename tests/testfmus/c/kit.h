/*
 * kit.h - the contract between the generic FMI glue and one model file.
 *
 * Every test FMU of the kit is three translation units compiled into one shared library:
 *
 *   kit.c          version-neutral helpers: logging, the state-machine check, variable
 *                  access by value reference, FMU state snapshots
 *   fmi2.c/fmi3.c  every function of the FMI 2.0 or FMI 3.0 API, written once over the
 *                  model interface below; each call is checked against the state machine
 *   models/x.c     the model: its data, a table of its variables and a few hooks
 *
 * plus identity.c, which holds the model identifier and the GUID / instantiationToken. kit.py
 * compiles everything with -DKIT_FMI_VERSION=2|3, and identity.c also with
 * -DKIT_MODEL_IDENTIFIER="..." -DKIT_TOKEN="..." read from the model description (so that the
 * binary and the XML cannot drift apart); kit.c and the glue are compiled once per version.
 *
 * A model keeps all of its values in one flat struct (no pointers), so that FMU states are a
 * plain copy and no globals are needed.
 */
#ifndef KIT_H
#define KIT_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#ifndef KIT_FMI_VERSION
#error "compile with -DKIT_FMI_VERSION=2 or -DKIT_FMI_VERSION=3"
#endif

/* The FMU's model identifier and GUID / instantiationToken (identity.c). */
extern const char kit_identifier[];
extern const char kit_token[];

/* Same numbers as fmi2Status and fmi3Status. */
typedef enum { KIT_OK = 0, KIT_WARNING = 1, KIT_DISCARD = 2, KIT_ERROR = 3, KIT_FATAL = 4 } KitStatus;

/* Interface types; a model says which ones it provides. */
typedef enum { KIT_ME = 1, KIT_CS = 2, KIT_SE = 4 } KitInterface;

/* States of the FMI state machines, one bit each so that a set of allowed states is a mask. */
enum {
    S_INSTANTIATED = 1u << 0,
    S_INIT = 1u << 1,               /* Initialization Mode */
    S_CONFIG = 1u << 2,             /* FMI 3 Configuration Mode */
    S_RECONFIG = 1u << 3,           /* FMI 3 Reconfiguration Mode */
    S_EVENT = 1u << 4,              /* Event Mode (ME; FMI 3 CS with event mode) */
    S_CONT = 1u << 5,               /* Continuous-Time Mode (ME) */
    S_STEP = 1u << 6,               /* FMI 2 "step complete", FMI 3 Step Mode */
    S_STEP_FAILED = 1u << 7,        /* FMI 2 after fmi2DoStep returned fmi2Discard */
    S_CLOCK_ACTIVATION = 1u << 8,   /* FMI 3 Scheduled Execution */
    S_TERMINATED = 1u << 9,
    S_ERROR = 1u << 10,             /* FMI 2 only: FMI 3 enters Terminated on fmi3Error */
    S_FATAL = 1u << 11
};
#define S_ANY 0xFFFu

typedef enum {
    T_F64, T_F32, T_I8, T_U8, T_I16, T_U16, T_I32, T_U32, T_I64, T_U64,
    T_BOOL,   /* stored as bool; FMI 2 passes int */
    T_STR,    /* stored as char[KIT_STR_CAP] */
    T_BIN,    /* stored as KitBinary */
    T_CLOCK   /* stored as bool (active) */
} KitType;
/* FMI 2: Real -> T_F64, Integer and Enumeration -> T_I32, Boolean -> T_BOOL, String -> T_STR.
 * FMI 3: Enumeration -> T_I64 (it is read and written with fmi3Get/SetInt64). */

typedef enum { C_PARAM, C_CALC_PARAM, C_INPUT, C_OUTPUT, C_LOCAL, C_STRUCT, C_INDEPENDENT } KitCausality;
typedef enum { V_CONSTANT, V_FIXED, V_TUNABLE, V_DISCRETE, V_CONTINUOUS } KitVariability;

#define KIT_STR_CAP 256   /* strings hold at most KIT_STR_CAP - 1 bytes */
#define KIT_BIN_CAP 256   /* binaries hold at most KIT_BIN_CAP bytes */

typedef struct {
    size_t size;
    uint8_t data[KIT_BIN_CAP];
} KitBinary;

/* One row of a model's variable table. */
typedef struct {
    unsigned vr;
    const char *name;            /* for messages */
    KitType type;
    KitCausality causality;
    KitVariability variability;
    size_t offset;               /* offsetof(ModelData, field) of the first element */
    size_t count;                /* number of elements when count_field < 0 (1: a scalar) */
    ptrdiff_t count_field;       /* >= 0: offsetof a uint64_t field holding the element count */
} KitVar;

/* Shorthand for the tables: a scalar, and an array whose length is a structural parameter. */
#define KIT_VAR(vr, name, type, caus, var, Model, field) \
    { vr, name, type, caus, var, offsetof(Model, field), 1, -1 }
#define KIT_ARRAY(vr, name, type, caus, var, Model, field, n) \
    { vr, name, type, caus, var, offsetof(Model, field), n, -1 }
#define KIT_DYN_ARRAY(vr, name, type, caus, var, Model, field, nfield) \
    { vr, name, type, caus, var, offsetof(Model, field), 0, (ptrdiff_t)offsetof(Model, nfield) }
#define KIT_TIME(vr) { vr, "time", T_F64, C_INDEPENDENT, V_CONTINUOUS, 0, 1, -1 }

/* Result of an event iteration (fmi2NewDiscreteStates / fmi3UpdateDiscreteStates). */
typedef struct {
    bool discrete_states_need_update;
    bool terminate_simulation;
    bool nominals_changed;
    bool values_changed;
    bool next_event_time_defined;
    double next_event_time;
} KitEventInfo;

/* Result of one communication step. */
typedef struct {
    double last_successful_time;  /* preset to t + h by the glue; lower it to stop early */
    bool terminate;               /* the model asks the importer to stop the simulation */
    bool event_needed;            /* FMI 3: eventHandlingNeeded (only with event mode) */
} KitStepResult;

typedef struct KitInstance KitInstance;

/* What a model file defines (as `const KitModel kit_model = {...};`). Hooks may be NULL. */
typedef struct {
    unsigned interfaces;          /* KIT_ME | KIT_CS | KIT_SE */
    size_t data_size;             /* sizeof the model's data struct */
    const KitVar *vars;
    size_t n_vars;
    size_t n_states;              /* continuous states (ME) */
    size_t n_event_indicators;    /* ME */
    bool can_get_set_state;       /* also serialization: the data is a flat struct */
    bool has_structural_parameters;
    bool has_event_mode;          /* FMI 3 CS: hasEventMode="true" */

    /* Called once the instance exists; return KIT_ERROR (after logging why) to refuse it. */
    KitStatus (*instantiate)(KitInstance *inst);
    void (*free_instance)(KitInstance *inst);
    /* Write the start values into inst->data (at instantiation and at reset). */
    void (*start_values)(KitInstance *inst);
    /* Initial states and discrete states from the parameters; called before every evaluation
     * in Initialization Mode and once more when it is left. */
    void (*initialize)(KitInstance *inst);
    /* Outputs and derivatives from inputs, parameters, states and time; no side effects on
     * states. Called before values are read. */
    void (*calculate)(KitInstance *inst);
    /* Check one element before it is written by fmiXSet; log and return KIT_ERROR to refuse. */
    KitStatus (*check_set)(KitInstance *inst, const KitVar *var, size_t element, const void *value);
    /* CS: advance from t (== inst time) by h; NULL means "outputs depend on time only". */
    KitStatus (*do_step)(KitInstance *inst, double t, double h, KitStepResult *result);
    /* ME: continuous states, derivatives, event indicators. */
    void (*get_states)(KitInstance *inst, double x[]);
    void (*set_states)(KitInstance *inst, const double x[]);
    void (*derivatives)(KitInstance *inst, double dx[]);
    void (*event_indicators)(KitInstance *inst, double z[]);
    /* Event Mode: handle the event at the current time and say what follows. */
    KitStatus (*event_update)(KitInstance *inst, KitEventInfo *info);
    /* Scheduled Execution: fmi3ActivateModelPartition. */
    KitStatus (*activate_partition)(KitInstance *inst, unsigned clock_vr, double t);
} KitModel;

extern const KitModel kit_model;

/* The part of an instance that an FMU state snapshot saves and restores. */
typedef struct {
    unsigned state;               /* one S_* bit */
    double time;
    double start_time;
    double stop_time;
    bool stop_defined;
    double tolerance;
    bool tolerance_defined;
    bool terminated_by_model;     /* the model asked to stop (FMI 2 fmi2Terminated status) */
    double last_successful_time;  /* FMI 2 fmi2LastSuccessfulTime status */
    bool set_in_step_mode;        /* FMI 3: fmi3Set was called in Step Mode since the last step */
} KitSnap;

typedef void (*KitLogSink)(KitInstance *inst, KitStatus status, const char *category,
                           const char *message);

#define KIT_NAME_CAP 256
#define KIT_N_CATEGORIES 5

struct KitInstance {
    char name[KIT_NAME_CAP];
    KitInterface interface;
    bool logging_on;
    bool category_on[KIT_N_CATEGORIES];
    /* set by the glue: how a formatted message reaches the environment's logger */
    KitLogSink sink;
    void *env;                    /* componentEnvironment / instanceEnvironment */
    void (*env_logger)(void);     /* the environment's logger function (cast by the glue) */
    void *(*alloc)(size_t n, size_t size);
    void (*dealloc)(void *p);
    bool event_mode_used;         /* FMI 3 CS */
    bool early_return_allowed;    /* FMI 3 CS */
    KitSnap s;
    void *data;                   /* the model's struct, kit_model.data_size bytes */
};

/* Names of the log categories, in the order of KitInstance.category_on. */
extern const char *const kit_categories[KIT_N_CATEGORIES];

/* --- logging ------------------------------------------------------------------------------
 * Messages with status >= KIT_WARNING always reach the logger: the kit exists to tell the
 * importer why a call failed. Information messages (KIT_OK, category logEvents) are sent only
 * when logging is on and logEvents is enabled. */
void kit_log(KitInstance *inst, KitStatus status, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;
#define kit_error(inst, ...) kit_log((inst), KIT_ERROR, __VA_ARGS__)
#define kit_info(inst, ...) kit_log((inst), KIT_OK, __VA_ARGS__)

/* --- the state machine --------------------------------------------------------------------- */
const char *kit_state_name(unsigned state);
/* true if the current state is in `allowed`; otherwise logs why and returns false. */
bool kit_allowed(KitInstance *inst, const char *function, unsigned allowed);
/* true if the instance was made for `interface`; otherwise logs why. */
bool kit_interface(KitInstance *inst, const char *function, KitInterface interface);
/* Apply the state-machine consequence of a return status (error -> Error / Terminated). */
KitStatus kit_end(KitInstance *inst, KitStatus status);
KitStatus kit_set_debug_logging(KitInstance *inst, const char *function, bool on, size_t n,
                                const char *const categories[]);

/* --- instances ------------------------------------------------------------------------------ */
/* Allocate an instance, fill it with start values; NULL if the model refuses (logged).
 * event_mode_used and early_return_allowed are FMI 3 Co-Simulation's arguments (else false). */
KitInstance *kit_new(const char *function, const char *name, const char *token,
                     KitInterface interface, bool logging_on, KitLogSink sink, void *env,
                     void (*env_logger)(void), void *(*alloc)(size_t, size_t),
                     void (*dealloc)(void *), bool event_mode_used, bool early_return_allowed);
void kit_free(KitInstance *inst);
void kit_reset(KitInstance *inst);
/* Make the outputs current: initial values in Initialization Mode, then `calculate`. */
void kit_refresh(KitInstance *inst);

/* --- variables ----------------------------------------------------------------------------- */
const KitVar *kit_find(const char *function, KitInstance *inst, unsigned vr, KitType type);
size_t kit_count(const KitInstance *inst, const KitVar *var);
/* Get / set typed values. `nvalues` is FMI 3's nValues; FMI 2 passes nvr (scalars only). Strings
 * are exchanged as const char *, FMI 2 booleans as int, FMI 3 booleans as bool. */
KitStatus kit_get(KitInstance *inst, const char *function, KitType type, const unsigned vr[],
                  size_t nvr, void *values, size_t nvalues);
KitStatus kit_set(KitInstance *inst, const char *function, KitType type, const unsigned vr[],
                  size_t nvr, const void *values, size_t nvalues);
KitStatus kit_get_binary(KitInstance *inst, const char *function, const unsigned vr[], size_t nvr,
                         size_t sizes[], const uint8_t *values[], size_t nvalues);
KitStatus kit_set_binary(KitInstance *inst, const char *function, const unsigned vr[], size_t nvr,
                         const size_t sizes[], const uint8_t *const values[], size_t nvalues);
KitStatus kit_get_clock(KitInstance *inst, const char *function, const unsigned vr[], size_t nvr,
                        bool values[]);
KitStatus kit_set_clock(KitInstance *inst, const char *function, const unsigned vr[], size_t nvr,
                        const bool values[]);

/* --- FMU states ------------------------------------------------------------------------------ */
KitStatus kit_state_get(KitInstance *inst, const char *function, void **state);
KitStatus kit_state_set(KitInstance *inst, const char *function, const void *state);
KitStatus kit_state_free(KitInstance *inst, const char *function, void **state);
KitStatus kit_state_size(KitInstance *inst, const char *function, const void *state, size_t *size);
KitStatus kit_state_serialize(KitInstance *inst, const char *function, const void *state,
                              uint8_t bytes[], size_t size);
KitStatus kit_state_deserialize(KitInstance *inst, const char *function, const uint8_t bytes[],
                                size_t size, void **state);

/* --- helpers for models --------------------------------------------------------------------- */
/* |a - b| small relative to the magnitudes (time comparisons). */
bool kit_close(double a, double b);
/* Number of elements of a static array. */
#define KIT_LEN(a) (sizeof(a) / sizeof((a)[0]))
/* The instance's model data, typed: `Model *m = KIT_DATA(inst, Model);` */
#define KIT_DATA(inst, Model) ((Model *)(inst)->data)

#endif /* KIT_H */
