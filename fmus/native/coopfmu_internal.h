/*
 * What the parts of coopfmu's FMI 2.0 binary share: the instance, its variables, its messages.
 *
 *   coopfmu_fmi2.c      the FMI 2.0 co-simulation API: state machine, argument checks, values
 *   coopfmu_instance.c  instantiation, the variable table, the calls into the Python bridge (fmus/bridge.py)
 *   coopfmu_state.c     FMU states: get/set/free/serialize/deserialize, the data-only byte format
 *   coopfmu_exchange.c  a coopfmu adapter's exchange_step / exchange_outputs, called without the bridge's Python
 *   coopfmu_python.c    starting or borrowing the interpreter
 */
#ifndef COOPFMU_INTERNAL_H
#define COOPFMU_INTERNAL_H

#include "coopfmu_python.h"

#include <stdint.h>

#include "fmi2Functions.h"

/* --- FMI 2.0 co-simulation states (section 4.2.4), one bit each so a call's allowed states are a mask ------ */
enum {
    S_INSTANTIATED = 1 << 0,
    S_INIT = 1 << 1, /* Initialization Mode */
    S_STEP_COMPLETE = 1 << 2,
    S_STEP_IN_PROGRESS = 1 << 3, /* never entered: fmi2DoStep is synchronous */
    S_STEP_FAILED = 1 << 4,      /* fmi2DoStep returned fmi2Discard */
    S_STEP_CANCELED = 1 << 5,    /* never entered: nothing to cancel */
    S_TERMINATED = 1 << 6,
    S_ERROR = 1 << 7,
    S_FATAL = 1 << 8,
};
const char *coopfmu_state_name(int state);

/* --- variables, as fmus/bridge.py describes them ---------------------------------------------------------- */
enum { T_REAL, T_INTEGER, T_BOOLEAN, T_STRING };
enum { C_PARAMETER, C_CALCULATED_PARAMETER, C_INPUT, C_OUTPUT, C_LOCAL, C_INDEPENDENT };
enum { V_CONSTANT, V_FIXED, V_TUNABLE, V_DISCRETE, V_CONTINUOUS };
enum { I_NONE, I_EXACT, I_APPROX, I_CALCULATED };

typedef struct {
    char *name;
    fmi2ValueReference vr;
    uint8_t type, causality, variability, initial;
    uint32_t slot;         /* index in the array of its type */
    int32_t n_deps;        /* outputs: how many inputs it depends on directly, -1 = all of them */
    uint32_t *deps;        /* outputs: those inputs (variable indices) */
    uint32_t *dependents;  /* inputs: the outputs that depend on it directly (variable indices) */
    uint32_t n_dependents;
    uint8_t pending;       /* set by the host since Python last saw it */
    uint8_t stale;         /* outputs: not computed from the current state and inputs */
} Var;

/* --- log categories, declared in every FMU's modelDescription.xml (fmus/model_description.py) -------------- */
enum { CAT_WARNING, CAT_DISCARD, CAT_ERROR, CAT_FATAL, CAT_ALL, CAT_CALLS, N_CATEGORIES };
extern const char *const COOPFMU_CATEGORY[N_CATEGORIES];
#define CATEGORY_BIT(c) (1u << (c))
/* on unless fmi2SetDebugLogging turns them off: what a host must see */
#define STATUS_CATEGORIES \
    (CATEGORY_BIT(CAT_WARNING) | CATEGORY_BIT(CAT_DISCARD) | CATEGORY_BIT(CAT_ERROR) | CATEGORY_BIT(CAT_FATAL))

typedef struct FmuState FmuState;

/* A coopfmu adapter's exchange (fmus/bridge.py, Bridge.exchange_entries): all NULL for any other slave. */
typedef struct {
    PyObject *step, *outputs;              /* the adapter's bound exchange_step and exchange_outputs */
    PyObject *queue, *log, *output_errors; /* the slave's log queue, the bridge's log, reasons of failed outputs */
    uint32_t n_outputs;                    /* the Real outputs: slots 0 ... n_outputs - 1 */
    uint32_t first_input, n_inputs;        /* the Real inputs: one slice from first_input */
    double *values;                        /* n_outputs converted outputs, written only once all converted */
} Exchange;

typedef struct {
    char *name;                   /* instanceName */
    fmi2CallbackFunctions cb;     /* a copy: the host's struct need not outlive fmi2Instantiate */
    unsigned log_mask, log_mask_at_instantiate;
    int state;
    char model[256], guid[128];
    /* the variable table */
    Var *vars;
    uint32_t n_vars;
    int32_t *var_of_vr; /* value reference -> variable index, -1 for none */
    uint32_t n_vr;      /* largest value reference + 1 */
    uint32_t n_slots[4];
    uint32_t *outputs, n_outputs;
    int eager; /* every output depends on no input: fmi2DoStep computes them all */
    uint64_t layout_hash;
    /* values (each array has at least one element, so none is NULL) */
    double *reals;
    fmi2Integer *ints;
    fmi2Boolean *bools;
    char **strings;
    unsigned char *start_values; /* the layout's start values, for fmi2Reset */
    size_t start_values_size;
    uint32_t *changed, n_changed; /* pending non-String variables, as value references */
    uint32_t n_pending_real_inputs, n_pending_strings;
    uint8_t *failed;              /* written by Python: output (by variable index) that could not be computed */
    char **string_out;            /* fmi2GetString results of outputs, owned until the next call */
    /* time and outcome */
    double time, start_time, stop_time;
    int stop_time_defined, terminated;
    /* Python */
    PyObject *bridge;
    PyObject *m_refresh, *m_step, *m_drain;
    Exchange exchange;
    FmuState *states; /* the FMU states of this instance, freed with it */
} Instance;

/* --- messages (coopfmu_fmi2.c) ------------------------------------------------------------------------------ */
void coopfmu_log(const Instance *in, fmi2Status status, int category, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
/* Log an error of `call`, put the instance in the error state, return fmi2Error. */
fmi2Status coopfmu_fail(Instance *in, const char *call, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
/* The interpreter is gone: every instance is in the fatal state from now on. */
fmi2Status coopfmu_fatal(Instance *in, const char *call, const char *why);
/* The live instance behind `c` if `call` is allowed in its state; NULL (logged) otherwise, and the call then
 * returns coopfmu_refused(): fmi2Fatal when the interpreter was found gone, fmi2Error for every other refusal. */
Instance *coopfmu_enter(fmi2Component c, const char *call, int allowed_states);
fmi2Status coopfmu_refused(void);
const char *coopfmu_cfg_name(void);
size_t coopfmu_live_instances(Instance **out, size_t max);

/* --- instantiation and the bridge (coopfmu_instance.c) --------------------------------------------------------- */
Instance *coopfmu_instance_new(const char *name, const char *guid, const char *resources_uri,
                               const fmi2CallbackFunctions *cb, int visible, int logging_on);
void coopfmu_instance_free(Instance *in);
/* Call the bridge method `method` with the Py_BuildValue arguments `fmt` (after handing over the pending String
 * values), forward its messages; the fmi2Status it reports, with `flags` receiving the bridge's other bits
 * (bridge.OUTPUTS_READY, bridge.TERMINATED). */
fmi2Status coopfmu_bridge_named(Instance *in, const char *call, const char *method, int *flags,
                                const char *fmt, ...);
/* The same for the entries of every exchange, bridge.refresh(pending) and bridge.step(pending, t, h, eager):
 * their cached bound methods called with the arguments on the stack (no tuple, no format). */
fmi2Status coopfmu_bridge_refresh(Instance *in, const char *call, int *flags);
fmi2Status coopfmu_bridge_step(Instance *in, const char *call, int *flags, double t, double h);
/* What a bridge entry is told of the pending values: their count, or -k when they are k Real inputs and nothing
 * else (bridge.Bridge._apply). */
int coopfmu_pending(const Instance *in);
/* Python has the pending values now. */
void coopfmu_pending_taken(Instance *in);
/* After outputs were computed (bridge.OUTPUTS_READY): none is stale. */
void coopfmu_outputs_current(Instance *in);
void coopfmu_outputs_stale(Instance *in);
/* The values of the layout's start (fmi2Reset). */
void coopfmu_restore_start_values(Instance *in);
/* Bytes a bridge method returned (get_state), copied; NULL with *size 0 when it failed (logged). */
unsigned char *coopfmu_bridge_bytes(Instance *in, const char *call, const char *method, size_t *size,
                                    const char *fmt, ...);
uint64_t coopfmu_fnv1a(const unsigned char *data, size_t n, uint64_t h);
#define COOPFMU_FNV_OFFSET 1469598103934665603ULL

/* --- a coopfmu adapter's exchange, called from C (coopfmu_exchange.c); GIL held but for rebind ------------------ */
/* Ask the bridge for its adapter's exchange again (after bind and fmi2Reset: the slave and its log queue change;
 * without an adapter the entries go through the bridge's Python); 0 when the bridge did not answer (a Python error
 * pending, or none when the answer was neither None nor the five objects). */
int coopfmu_exchange_bind(Instance *in);
/* The same from an FMI call (takes the GIL): 0 when it failed, logged as an error of `call`, state error. */
int coopfmu_exchange_rebind(Instance *in, const char *call);
void coopfmu_exchange_release(Instance *in);
/* Bridge.step and Bridge.refresh for pending = n <= 0 (no pending values but Real inputs) when in->exchange.step
 * is set: their code, or -1 with a Python error set when even the bridge's own ending failed. */
long coopfmu_exchange_step(Instance *in, int n, double t, double h, int eager);
long coopfmu_exchange_refresh(Instance *in, int n);

/* --- FMU states (coopfmu_state.c) --------------------------------------------------------------------------- */
void coopfmu_states_free(Instance *in);

/* --- reading little-endian bytes (the bridge's layout and log, FMU states): never past `end` ------------------- */
typedef struct {
    const unsigned char *p, *end;
    int ok; /* cleared by the first read that did not fit */
} Reader;

static inline const unsigned char *rd_take(Reader *r, size_t n) {
    if (!r->ok || (size_t)(r->end - r->p) < n) {
        r->ok = 0;
        return NULL;
    }
    const unsigned char *at = r->p;
    r->p += n;
    return at;
}

static inline uint64_t rd_le(Reader *r, size_t n) {
    const unsigned char *b = rd_take(r, n);
    uint64_t v = 0;
    for (size_t i = 0; b && i < n; i++) v |= (uint64_t)b[i] << (8 * i);
    return v;
}

static inline double rd_f64(Reader *r) {
    uint64_t bits = rd_le(r, 8);
    double x;
    __builtin_memcpy(&x, &bits, sizeof x);
    return x;
}

/* bridge codes (fmus/bridge.py) */
#define BRIDGE_HAS_LOG 0x100
#define BRIDGE_OUTPUTS_READY 0x200
#define BRIDGE_TERMINATED 0x400
#define BRIDGE_INTERRUPTED 0x800

#endif
