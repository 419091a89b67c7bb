/*
 * coopfmu's FMI 2.0 co-simulation API: the linux64 binary of every coopfmu FMU.
 *
 * Every function checks that its instance is live (a registry of the instances this library created: a freed or
 * foreign pointer is refused, never dereferenced), that the call is allowed in the instance's state (FMI 2.0,
 * section 4.2.4, the co-simulation calling-sequence table) and its arguments, and then does one thing. A refused
 * call or a failed one returns fmi2Error with a message naming the call and puts that instance, and only it,
 * in the error state; fmi2Fatal means the Python interpreter itself is unusable.
 *
 * Values live in C arrays (coopfmu_instance.c): fmi2Set* and fmi2Get* of parameters, inputs and outputs that are
 * current run no Python. Python (fmus/bridge.py) is entered once per fmi2DoStep, with the inputs set since it last
 * ran, and once when an output is read that depends directly on an input set since the outputs were computed.
 *
 * Messages carry one of the categories of COOPFMU_CATEGORY, all declared in the modelDescription.xml; the status
 * categories are on unless fmi2SetDebugLogging turns them off, logAll follows loggingOn, logCalls (every call)
 * only when named. Without a logger they go to stderr.
 */
#define _GNU_SOURCE
#include "coopfmu_internal.h"

#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* what `coopfmu doctor` looks for in the binary of an FMU */
const char coopfmu_binary_id[] __attribute__((used)) = "coopfmu-fmi2-binary/1";

const char *const COOPFMU_CATEGORY[N_CATEGORIES] = {"logStatusWarning", "logStatusDiscard", "logStatusError",
                                                     "logStatusFatal",   "logAll",           "logCalls"};

const char *coopfmu_cfg_name(void) { return "coopfmu_python.cfg"; }

/* --- the calling-sequence table: the states each call is allowed in --------------------------------------- */
#define M_LIVE (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_STEP_CANCELED | S_TERMINATED | S_ERROR)
#define M_SET_DEBUG_LOGGING (M_LIVE | S_STEP_IN_PROGRESS)
#define M_FREE_INSTANCE M_LIVE
#define M_SETUP_EXPERIMENT S_INSTANTIATED
#define M_ENTER_INIT S_INSTANTIATED
#define M_EXIT_INIT S_INIT
#define M_TERMINATE (S_STEP_COMPLETE | S_STEP_FAILED)
#define M_RESET M_LIVE
#define M_GET (S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_STEP_CANCELED | S_TERMINATED | S_ERROR)
#define M_SET (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE)
#define M_FMU_STATE M_LIVE
#define M_DIRECTIONAL_DERIVATIVE M_GET
#define M_SET_INPUT_DERIVATIVES (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE)
#define M_GET_OUTPUT_DERIVATIVES (S_STEP_COMPLETE | S_STEP_FAILED | S_STEP_CANCELED | S_TERMINATED | S_ERROR)
#define M_DO_STEP S_STEP_COMPLETE
#define M_CANCEL_STEP S_STEP_IN_PROGRESS
#define M_STATUS (S_STEP_COMPLETE | S_STEP_IN_PROGRESS | S_STEP_FAILED | S_TERMINATED)

static const char *const STATE_NAMES[] = {"instantiated", "initializationMode", "stepComplete", "stepInProgress",
                                          "stepFailed",   "stepCanceled",       "terminated",   "error",
                                          "fatal"};

const char *coopfmu_state_name(int state) {
    for (int k = 0; k < 9; k++)
        if (state == 1 << k) return STATE_NAMES[k];
    return "?";
}

static void state_names(int mask, char *out, size_t size) {
    size_t n = 0;
    out[0] = '\0';
    for (int k = 0; k < 9 && n < size; k++)
        if (mask & (1 << k)) n += (size_t)snprintf(out + n, size - n, "%s%s", n ? ", " : "", STATE_NAMES[k]);
}

/* --- process-wide: the live instances and the fatal flag --------------------------------------------------- */
static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;
static Instance **g_live = NULL;
static size_t g_n_live = 0, g_cap_live = 0;
static volatile int g_fatal = 0;
/* A reference to this library of its own, held while an instance lives: a host may dlclose and reopen the
 * library meanwhile (ecos does for the second component of one FMU), which would otherwise unload it, reset the
 * registry and refuse the live instance. Released when the last instance is freed, so that a process that runs
 * many FMUs from fresh folders unloads each (the host's own handle keeps it loaded during that call). */
static void *g_self = NULL;

static void hold_library(void) {
    Dl_info info;
    if (!g_self && dladdr((void *)&hold_library, &info) && info.dli_fname)
        g_self = dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD);
}

static void release_library_if_idle(void) {
    pthread_mutex_lock(&g_lock);
    void *self = g_n_live == 0 ? g_self : NULL;
    if (self) g_self = NULL;
    pthread_mutex_unlock(&g_lock);
    if (self) dlclose(self);
}

static int registry_add(Instance *in) {
    pthread_mutex_lock(&g_lock);
    hold_library();
    int ok = 1;
    if (g_n_live == g_cap_live) {
        size_t cap = g_cap_live ? 2 * g_cap_live : 16;
        Instance **grown = realloc(g_live, cap * sizeof *grown);
        if (grown) g_live = grown, g_cap_live = cap;
        else ok = 0;
    }
    if (ok) g_live[g_n_live++] = in;
    pthread_mutex_unlock(&g_lock);
    return ok;
}

static Instance *registry_find(const void *c, int remove) {
    Instance *found = NULL;
    pthread_mutex_lock(&g_lock);
    for (size_t k = 0; k < g_n_live && !found; k++) {
        if ((const void *)g_live[k] != c) continue;
        found = g_live[k];
        if (remove) g_live[k] = g_live[--g_n_live];
    }
    pthread_mutex_unlock(&g_lock);
    return found;
}

/* The live instances (for FMU states made by one instance and restored into another). */
size_t coopfmu_live_instances(Instance **out, size_t max) {
    pthread_mutex_lock(&g_lock);
    size_t n = g_n_live < max ? g_n_live : max;
    memcpy(out, g_live, n * sizeof *out);
    pthread_mutex_unlock(&g_lock);
    return n;
}

/* Python's shortest round-trip repr of a double ("0.0", "-0.009", "1e+300"), so messages quote what was passed. */
static void real_repr(double x, char *out, size_t size) {
    for (int p = 1; p <= 17; p++) {
        snprintf(out, size, "%.*g", p, x);
        if (strtod(out, NULL) == x || isnan(x)) break;
    }
    if (isfinite(x) && !strpbrk(out, ".e")) strncat(out, ".0", size - strlen(out) - 1);
}

/* --- messages -------------------------------------------------------------------------------------------- */
/* The message with every '%' doubled: it is the logger's format string (FMI 2.0's logger is printf-like; a host
 * that formats prints it as is, one that does not, such as a ctypes callback, still reads the text). */
static char *escaped(const char *msg) {
    size_t n = strlen(msg), percents = 0;
    for (size_t i = 0; i < n; i++) percents += msg[i] == '%';
    char *out = malloc(n + percents + 1);
    if (!out) return NULL;
    for (size_t i = 0, j = 0; i <= n; i++) {
        out[j++] = msg[i];
        if (msg[i] == '%') out[j++] = '%';
    }
    return out;
}

void coopfmu_log(const Instance *in, fmi2Status status, int category, const char *fmt, ...) {
    if (in && !(in->log_mask & CATEGORY_BIT(category))) return;
    char small[1024], *msg = small;
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(small, sizeof small, fmt, ap);
    va_end(ap);
    if (n >= (int)sizeof small && (msg = malloc((size_t)n + 1))) {
        va_start(ap, fmt);
        vsnprintf(msg, (size_t)n + 1, fmt, ap);
        va_end(ap);
    }
    if (!msg) msg = small;
    char *format = in && in->cb.logger ? escaped(msg) : NULL;
    if (format)
        in->cb.logger(in->cb.componentEnvironment, in->name, status, COOPFMU_CATEGORY[category], format);
    else
        fprintf(stderr, "coopfmu FMU %s [%s]: %s\n", in && in->name ? in->name : "", COOPFMU_CATEGORY[category], msg);
    free(format);
    if (msg != small) free(msg);
}

fmi2Status coopfmu_fail(Instance *in, const char *call, const char *fmt, ...) {
    char msg[4096];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    char t[64];
    real_repr(in->time, t, sizeof t);
    coopfmu_log(in, fmi2Error, CAT_ERROR, "%s at t = %s s: %s", call, t, msg);
    if (!g_fatal) in->state = S_ERROR;
    return fmi2Error;
}

fmi2Status coopfmu_fatal(Instance *in, const char *call, const char *why) {
    g_fatal = 1;
    coopfmu_log(in, fmi2Fatal, CAT_FATAL, "%s: %s: every instance of this FMU in the process is unusable now; "
                "only fmi2FreeInstance may be called", call, why);
    return fmi2Fatal;
}

static int current_state(const Instance *in) { return g_fatal ? S_FATAL : in->state; }

/* What the call coopfmu_enter refused returns: fmi2Fatal when it found the interpreter gone, else fmi2Error. */
static __thread fmi2Status t_refusal = fmi2Error;

fmi2Status coopfmu_refused(void) { return t_refusal; }

Instance *coopfmu_enter(fmi2Component c, const char *call, int allowed) {
    Instance *in = registry_find(c, 0);
    t_refusal = fmi2Error;
    if (in && !g_fatal && coopfmu_python_lost()) { /* e.g. the host finalized Python: no instance can run */
        t_refusal = coopfmu_fatal(in, call, "the Python interpreter of this process has been finalized");
        return NULL;
    }
    if (!in) {
        fprintf(stderr, "coopfmu FMU: %s(%p) refused: not an instance of this FMU (never instantiated, or already "
                "freed)\n", call, c);
        return NULL;
    }
    int state = current_state(in);
    if (!(state & allowed)) {
        char names[256];
        state_names(allowed, names, sizeof names);
        coopfmu_log(in, fmi2Error, CAT_ERROR, "%s: not allowed in state %s (FMI 2.0 allows it in: %s)", call,
                    coopfmu_state_name(state), names);
        if (!g_fatal) in->state = S_ERROR;
        return NULL;
    }
    if (in->log_mask & CATEGORY_BIT(CAT_CALLS)) {
        char t[64];
        real_repr(in->time, t, sizeof t);
        coopfmu_log(in, fmi2OK, CAT_CALLS, "%s in state %s at t = %s s", call, coopfmu_state_name(state), t);
    }
    return in;
}

/* --- functions without an instance ------------------------------------------------------------------------- */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

/* --- creation and destruction ---------------------------------------------------------------------------------- */
fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance probe = {0}; /* for messages before there is an instance */
    probe.name = (char *)(instanceName ? instanceName : "");
    if (functions) probe.cb = *functions;
    probe.log_mask = STATUS_CATEGORIES;
    if (!instanceName || !instanceName[0]) {
        coopfmu_log(&probe, fmi2Error, CAT_ERROR, "fmi2Instantiate: instanceName is %s; FMI 2.0 requires a "
                    "non-empty name", instanceName ? "empty" : "NULL");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        coopfmu_log(&probe, fmi2Error, CAT_ERROR, "fmi2Instantiate: fmuType %d is not fmi2CoSimulation (%d): this "
                    "FMU implements co-simulation only", (int)fmuType, (int)fmi2CoSimulation);
        return NULL;
    }
    if (g_fatal) {
        coopfmu_log(&probe, fmi2Error, CAT_ERROR, "fmi2Instantiate: the Python interpreter of this process is "
                    "unusable (an earlier fmi2Fatal)");
        return NULL;
    }
    Instance *in = coopfmu_instance_new(instanceName, fmuGUID, fmuResourceLocation, functions, visible != fmi2False,
                                        loggingOn != fmi2False);
    if (in && !registry_add(in)) {
        coopfmu_log(in, fmi2Error, CAT_ERROR, "fmi2Instantiate: out of memory");
        coopfmu_instance_free(in);
        in = NULL;
    }
    return in;
}

void fmi2FreeInstance(fmi2Component c) {
    if (!c) return; /* FMI 2.0: a NULL pointer is ignored */
    Instance *in = registry_find(c, 0);
    if (!in) {
        fprintf(stderr, "coopfmu FMU: fmi2FreeInstance(%p) ignored: not an instance of this FMU (never "
                "instantiated, or already freed)\n", c);
        return;
    }
    /* FMI 2.0 allows it in every state but stepInProgress (never entered) and fatal; after fatal the C side is
     * freed too, and the Python objects are left to the process */
    coopfmu_log(in, fmi2OK, CAT_CALLS, "fmi2FreeInstance in state %s", coopfmu_state_name(current_state(in)));
    registry_find(c, 1);
    coopfmu_instance_free(in);
    release_library_if_idle();
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Instance *in = coopfmu_enter(c, "fmi2SetDebugLogging", M_SET_DEBUG_LOGGING);
    if (!in) return coopfmu_refused();
    unsigned mask = 0;
    if (nCategories == 0) {
        mask = (CATEGORY_BIT(N_CATEGORIES) - 1);
    } else if (!categories) {
        return coopfmu_fail(in, "fmi2SetDebugLogging", "categories is NULL with nCategories = %zu", nCategories);
    } else {
        for (size_t k = 0; k < nCategories; k++) {
            int found = -1;
            for (int j = 0; j < N_CATEGORIES && categories[k] && found < 0; j++)
                if (!strcmp(categories[k], COOPFMU_CATEGORY[j])) found = j;
            if (found < 0)
                return coopfmu_fail(in, "fmi2SetDebugLogging", "categories[%zu] = %s is not a log category of this "
                                    "FMU (logStatusWarning, logStatusDiscard, logStatusError, logStatusFatal, "
                                    "logAll, logCalls)", k, categories[k] ? categories[k] : "NULL");
            mask |= CATEGORY_BIT(found);
        }
    }
    in->log_mask = loggingOn ? (in->log_mask | mask) : (in->log_mask & ~mask);
    return fmi2OK;
}

/* --- initialization, termination, reset --------------------------------------------------------------------- */
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    const char *call = "fmi2SetupExperiment";
    Instance *in = coopfmu_enter(c, call, M_SETUP_EXPERIMENT);
    if (!in) return coopfmu_refused();
    if (!isfinite(startTime)) return coopfmu_fail(in, call, "startTime must be finite, got %g", startTime);
    if (stopTimeDefined && !(stopTime >= startTime))
        return coopfmu_fail(in, call, "stopTime %.17g must not be before startTime %.17g", stopTime, startTime);
    in->time = in->start_time = startTime;
    in->stop_time_defined = stopTimeDefined != fmi2False;
    in->stop_time = stopTime;
    return coopfmu_bridge_named(in, call, "setup_experiment", NULL, "(iiddid)", coopfmu_pending(in),
                                toleranceDefined != fmi2False, tolerance, startTime, in->stop_time_defined,
                                stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *in = coopfmu_enter(c, "fmi2EnterInitializationMode", M_ENTER_INIT);
    if (!in) return coopfmu_refused();
    fmi2Status s = coopfmu_bridge_named(in, "fmi2EnterInitializationMode", "enter_initialization_mode", NULL, "(i)",
                                        coopfmu_pending(in));
    if (s <= fmi2Warning) in->state = S_INIT;
    return s;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *in = coopfmu_enter(c, "fmi2ExitInitializationMode", M_EXIT_INIT);
    if (!in) return coopfmu_refused();
    fmi2Status s = coopfmu_bridge_named(in, "fmi2ExitInitializationMode", "exit_initialization_mode", NULL, "(i)",
                                        coopfmu_pending(in));
    coopfmu_outputs_stale(in); /* the model was rebuilt from its parameters */
    if (s <= fmi2Warning) in->state = S_STEP_COMPLETE;
    return s;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *in = coopfmu_enter(c, "fmi2Terminate", M_TERMINATE);
    if (!in) return coopfmu_refused();
    fmi2Status s = coopfmu_bridge_named(in, "fmi2Terminate", "terminate", NULL, "(i)", coopfmu_pending(in));
    if (s <= fmi2Warning) in->state = S_TERMINATED;
    return s;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *in = coopfmu_enter(c, "fmi2Reset", M_RESET);
    if (!in) return coopfmu_refused();
    coopfmu_pending_taken(in);
    for (uint32_t i = 0; i < in->n_vars; i++) in->vars[i].pending = 0; /* Strings too */
    in->n_pending_strings = 0;
    fmi2Status s = coopfmu_bridge_named(in, "fmi2Reset", "reset", NULL, "()");
    /* the bridge may hold a new slave even when reset failed half-way: its exchange is asked for again either way */
    if (coopfmu_python_usable() && !coopfmu_exchange_rebind(in, "fmi2Reset")) return fmi2Error;
    if (s > fmi2Warning) return s;
    coopfmu_restore_start_values(in);
    coopfmu_outputs_stale(in);
    memset(in->failed, 0, in->n_vr ? in->n_vr : 1);
    in->time = in->start_time = in->stop_time = 0.0;
    in->stop_time_defined = in->terminated = 0;
    in->log_mask = in->log_mask_at_instantiate;
    in->state = S_INSTANTIATED;
    return s;
}

/* --- value references ------------------------------------------------------------------------------------------ */
static const char *const TYPE_NAMES[] = {"Real", "Integer", "Boolean", "String"};

static Var *variable(Instance *in, const char *call, fmi2ValueReference vr, int type) {
    if (vr >= in->n_vr || in->var_of_vr[vr] < 0) {
        coopfmu_fail(in, call, "no variable has value reference %u (this FMU's value references are 0..%u)", vr,
                     in->n_vr ? in->n_vr - 1 : 0);
        return NULL;
    }
    Var *v = &in->vars[in->var_of_vr[vr]];
    if (v->type != type) {
        coopfmu_fail(in, call, "value reference %u is '%s', %s %s variable, not %s", vr, v->name,
                     v->type == T_INTEGER ? "an" : "a", TYPE_NAMES[v->type], TYPE_NAMES[type]);
        return NULL;
    }
    return v;
}

/* FMI 2.0's default `initial` (section 2.2.7) where the model description leaves it out */
static int effective_initial(const Var *v) {
    if (v->initial != I_NONE) return v->initial;
    switch (v->causality) {
    case C_PARAMETER: return I_EXACT;
    case C_OUTPUT: return v->variability == V_CONSTANT ? I_EXACT : I_CALCULATED;
    case C_CALCULATED_PARAMETER:
    case C_LOCAL: return I_CALCULATED;
    default: return I_NONE;
    }
}

/* Why `v` may not be set in the instance's state (footnotes 1, 3 and 6 of the calling-sequence table), or NULL. */
static const char *why_not_settable(const Instance *in, const Var *v) {
    int initial = effective_initial(v);
    if (v->variability == V_CONSTANT) return "is a constant";
    switch (in->state) {
    case S_INSTANTIATED: /* inputs too, as fmpy sets them and FMI 3.0 allows (FMI 2.0.4 lists start values only) */
        if (initial == I_EXACT || initial == I_APPROX || v->causality == C_INPUT) return NULL;
        return "has no start value to set (initial is not exact or approx) and is not an input";
    case S_INIT:
        if (initial == I_EXACT || v->causality == C_INPUT) return NULL;
        return "is calculated by the model (initial is not exact) and not an input";
    default: /* stepComplete */
        if (v->causality == C_INPUT || (v->causality == C_PARAMETER && v->variability == V_TUNABLE)) return NULL;
        if (v->causality == C_PARAMETER)
            return "is a fixed parameter: it can be set only before fmi2ExitInitializationMode";
        return v->causality == C_OUTPUT ? "is an output: FMI 2.0 does not allow setting it"
                                        : "is neither an input nor a tunable parameter";
    }
}

/* The host set `v`: keep it for Python (outputs' start values are not), mark what it makes stale. */
static void mark_set(Instance *in, Var *v) {
    if (v->causality == C_OUTPUT) return;
    if (!v->pending) {
        v->pending = 1;
        if (v->type == T_STRING) in->n_pending_strings++;
        else in->changed[in->n_changed++] = v->vr;
        if (v->type == T_REAL && v->causality == C_INPUT) in->n_pending_real_inputs++;
    }
    if (v->causality == C_INPUT) {
        for (uint32_t k = 0; k < v->n_dependents; k++) in->vars[v->dependents[k]].stale = 1;
    } else {
        coopfmu_outputs_stale(in); /* a parameter: the model is rebuilt from it */
    }
}

/* Before a set: every value reference exists, has the type and may be set now (nothing is set otherwise). */
static int check_set(Instance *in, const char *call, const fmi2ValueReference vr[], size_t nvr, const void *value,
                     int type) {
    if (!vr || !value) {
        coopfmu_fail(in, call, "%s is NULL with nvr = %zu", vr ? "value" : "vr", nvr);
        return 0;
    }
    for (size_t k = 0; k < nvr; k++) {
        Var *v = variable(in, call, vr[k], type);
        if (!v) return 0;
        const char *why = why_not_settable(in, v);
        if (why) {
            coopfmu_fail(in, call, "'%s' (value reference %u) %s; the instance is in state %s", v->name, vr[k], why,
                         coopfmu_state_name(in->state));
            return 0;
        }
        if (type == T_STRING && !((const fmi2String *)value)[k]) {
            coopfmu_fail(in, call, "value[%zu] (for '%s') is NULL", k, v->name);
            return 0;
        }
    }
    return 1;
}

/* The model can compute its outputs in this state (in the others, values are returned as they are: FMI 2.0 says
 * they are for debugging only). */
#define M_COMPUTES (S_INIT | S_STEP_COMPLETE | S_TERMINATED)

static fmi2Status refresh(Instance *in, const char *call) {
    int flags = 0;
    fmi2Status s = coopfmu_bridge_refresh(in, call, &flags);
    if (flags & BRIDGE_OUTPUTS_READY) coopfmu_outputs_current(in);
    return s;
}

/* Before a get: every value reference exists and has the type; stale outputs are computed (once). */
static fmi2Status prepare_get(Instance *in, const char *call, const fmi2ValueReference vr[], size_t nvr,
                              const void *value, int type, Var **vars) {
    if (!vr || !value) return coopfmu_fail(in, call, "%s is NULL with nvr = %zu", vr ? "value" : "vr", nvr);
    int stale = 0;
    for (size_t k = 0; k < nvr; k++) {
        if (!(vars[k] = variable(in, call, vr[k], type))) return fmi2Error;
        stale |= vars[k]->causality == C_OUTPUT && vars[k]->stale;
    }
    fmi2Status s = stale && (in->state & M_COMPUTES) ? refresh(in, call) : fmi2OK;
    if (s > fmi2Warning) return s;
    for (size_t k = 0; k < nvr; k++) {
        if (vars[k]->causality != C_OUTPUT || !in->failed[vars[k]->vr] || !(in->state & M_COMPUTES)) continue;
        char why[2048] = "";
        if (coopfmu_python_usable()) {
            PyGILState_STATE gil = py.GILState_Ensure();
            PyObject *fn = py.Object_GetAttrString(in->bridge, "output_error");
            PyObject *text = fn ? py.Object_CallFunction(fn, "I", vr[k]) : NULL;
            if (fn) py.DecRef(fn);
            const char *t = text ? py.Unicode_AsUTF8(text) : NULL;
            snprintf(why, sizeof why, "%s", t ? t : "");
            if (!t) py.Err_Clear();
            if (text) py.DecRef(text);
            py.GILState_Release(gil);
        }
        return coopfmu_fail(in, call, "output '%s' cannot be computed from the current state and inputs: %s",
                            vars[k]->name, why);
    }
    return s;
}

/* String outputs and locals are computed by the model at each read (none of our blocks has one). */
static fmi2Status computed_strings(Instance *in, const char *call, Var **vars, size_t nvr, fmi2String value[]) {
    for (size_t k = 0; k < nvr; k++) {
        Var *v = vars[k];
        if (v->causality != C_OUTPUT && v->causality != C_LOCAL && v->causality != C_CALCULATED_PARAMETER) {
            value[k] = in->strings[v->slot];
            continue;
        }
        if (!(in->state & M_COMPUTES) || !coopfmu_python_usable()) {
            value[k] = in->string_out[v->slot] ? in->string_out[v->slot] : "";
            continue;
        }
        PyGILState_STATE gil = py.GILState_Ensure();
        PyObject *list = py.List_New(1);
        if (list) py.List_SetItem(list, 0, py.Long_FromUnsignedLong(v->vr));
        PyObject *fn = py.Object_GetAttrString(in->bridge, "get_strings");
        PyObject *res = fn && list ? py.Object_CallFunction(fn, "O", list) : NULL;
        PyObject *item = res && py.List_Size(res) == 1 ? py.List_GetItem(res, 0) : NULL;
        const char *text = item ? py.Unicode_AsUTF8(item) : NULL;
        if (text) {
            free(in->string_out[v->slot]);
            in->string_out[v->slot] = strdup(text);
        }
        py.Err_Clear();
        if (res) py.DecRef(res);
        if (fn) py.DecRef(fn);
        if (list) py.DecRef(list);
        py.GILState_Release(gil);
        if (!text || !in->string_out[v->slot])
            return coopfmu_fail(in, call, "the model could not compute the String '%s'", v->name);
        value[k] = in->string_out[v->slot];
    }
    return fmi2OK;
}

/* fmi2GetReal, fmi2GetInteger, fmi2GetBoolean: check, compute stale outputs (once), copy from the C arrays. */
static fmi2Status get_values(fmi2Component c, const char *call, const fmi2ValueReference vr[], size_t nvr,
                             void *value, int type) {
    Instance *in = coopfmu_enter(c, call, M_GET);
    if (!in) return coopfmu_refused();
    if (nvr == 0) return fmi2OK;
    Var *small[32], **vars = nvr <= 32 ? small : malloc(nvr * sizeof *vars);
    if (!vars) return coopfmu_fail(in, call, "out of memory for %zu value references", nvr);
    fmi2Status s = prepare_get(in, call, vr, nvr, value, type, vars);
    for (size_t k = 0; s <= fmi2Warning && k < nvr; k++) {
        uint32_t slot = vars[k]->slot;
        switch (type) {
        case T_REAL: ((fmi2Real *)value)[k] = in->reals[slot]; break;
        case T_INTEGER: ((fmi2Integer *)value)[k] = in->ints[slot]; break;
        case T_BOOLEAN: ((fmi2Boolean *)value)[k] = in->bools[slot]; break;
        default: break;
        }
    }
    if (s <= fmi2Warning && type == T_STRING) s = computed_strings(in, call, vars, nvr, (fmi2String *)value);
    if (vars != small) free(vars);
    return s;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    return get_values(c, "fmi2GetReal", vr, nvr, value, T_REAL);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    return get_values(c, "fmi2GetInteger", vr, nvr, value, T_INTEGER);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    return get_values(c, "fmi2GetBoolean", vr, nvr, value, T_BOOLEAN);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    return get_values(c, "fmi2GetString", vr, nvr, value, T_STRING);
}

/* fmi2SetReal ... fmi2SetString: every value reference checked first (nothing is set on a refusal). */
static fmi2Status set_values(fmi2Component c, const char *call, const fmi2ValueReference vr[], size_t nvr,
                             const void *value, int type) {
    Instance *in = coopfmu_enter(c, call, M_SET);
    if (!in) return coopfmu_refused();
    if (nvr == 0) return fmi2OK;
    if (!check_set(in, call, vr, nvr, value, type)) return fmi2Error;
    for (size_t k = 0; k < nvr; k++) {
        Var *v = &in->vars[in->var_of_vr[vr[k]]];
        switch (type) {
        case T_REAL: in->reals[v->slot] = ((const fmi2Real *)value)[k]; break;
        case T_INTEGER: in->ints[v->slot] = ((const fmi2Integer *)value)[k]; break;
        case T_BOOLEAN: in->bools[v->slot] = ((const fmi2Boolean *)value)[k] ? fmi2True : fmi2False; break;
        default: {
            char *copy = strdup(((const fmi2String *)value)[k]);
            if (!copy) return coopfmu_fail(in, call, "out of memory for the value of '%s'", v->name);
            free(in->strings[v->slot]);
            in->strings[v->slot] = copy;
        }
        }
        mark_set(in, v);
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    return set_values(c, "fmi2SetReal", vr, nvr, value, T_REAL);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    return set_values(c, "fmi2SetInteger", vr, nvr, value, T_INTEGER);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    return set_values(c, "fmi2SetBoolean", vr, nvr, value, T_BOOLEAN);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    return set_values(c, "fmi2SetString", vr, nvr, value, T_STRING);
}

/* --- stepping ---------------------------------------------------------------------------------------------- */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    const char *call = "fmi2DoStep";
    Instance *in = coopfmu_enter(c, call, M_DO_STEP);
    if (!in) return coopfmu_refused();
    char h[64], t[64]; /* formatted only for a message */
    if (!(communicationStepSize > 0.0) || !isfinite(communicationStepSize)) {
        real_repr(communicationStepSize, h, sizeof h);
        return coopfmu_fail(in, call, "communication step size must be > 0 s, got %s", h);
    }
    if (!isfinite(currentCommunicationPoint)) {
        real_repr(currentCommunicationPoint, t, sizeof t);
        return coopfmu_fail(in, call, "currentCommunicationPoint must be finite, got %s", t);
    }
    double end = currentCommunicationPoint + communicationStepSize;
    if (in->stop_time_defined && end > in->stop_time + 1e-9 * fmax(1.0, fabs(in->stop_time))) {
        real_repr(communicationStepSize, h, sizeof h);
        real_repr(currentCommunicationPoint, t, sizeof t);
        return coopfmu_fail(in, call, "a step of %s s from %s s ends after the stop time %.17g s of "
                            "fmi2SetupExperiment", h, t, in->stop_time);
    }
    int flags = 0;
    fmi2Status s = coopfmu_bridge_step(in, call, &flags, currentCommunicationPoint, communicationStepSize);
    if (s > fmi2Discard) return s;
    if (flags & BRIDGE_OUTPUTS_READY) coopfmu_outputs_current(in);
    else coopfmu_outputs_stale(in);
    if (s == fmi2Discard) { /* the model ended the simulation: the step did not complete */
        in->terminated = (flags & BRIDGE_TERMINATED) != 0;
        in->state = S_STEP_FAILED;
        return s;
    }
    in->time = end;
    return s;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    /* fmi2DoStep never returns fmi2Pending, so there is never a step in progress to cancel */
    return coopfmu_enter(c, "fmi2CancelStep", M_CANCEL_STEP) ? fmi2OK : coopfmu_refused();
}

/* --- what the model description says it does not provide --------------------------------------------------------- */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    const char *call = "fmi2GetDirectionalDerivative";
    Instance *in = coopfmu_enter(c, call, M_DIRECTIONAL_DERIVATIVE);
    if (!in) return coopfmu_refused();
    return coopfmu_fail(in, call, "not provided (providesDirectionalDerivative is false)");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    const char *call = "fmi2SetRealInputDerivatives";
    Instance *in = coopfmu_enter(c, call, M_SET_INPUT_DERIVATIVES);
    if (!in) return coopfmu_refused();
    return coopfmu_fail(in, call, "not provided (canInterpolateInputs is false: inputs are held over a step)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    const char *call = "fmi2GetRealOutputDerivatives";
    Instance *in = coopfmu_enter(c, call, M_GET_OUTPUT_DERIVATIVES);
    if (!in) return coopfmu_refused();
    return coopfmu_fail(in, call, "not provided (maxOutputDerivativeOrder is 0)");
}

/* --- status ------------------------------------------------------------------------------------------------ */
static fmi2Status no_status(Instance *in, const char *call, fmi2StatusKind s) {
    coopfmu_log(in, fmi2Discard, CAT_DISCARD, "%s: status kind %d is not available (fmi2DoStep is never pending; "
                "fmi2LastSuccessfulTime is a Real status, fmi2Terminated a Boolean one)", call, (int)s);
    return fmi2Discard;
}

#define STATUS_ENTRY(name)                                                                                    \
    const char *call = name;                                                                                  \
    Instance *in = coopfmu_enter(c, call, M_STATUS);                                                          \
    if (!in) return coopfmu_refused();                                                                        \
    if (!value) return coopfmu_fail(in, call, "value is NULL")

/* A getter of the one status kind of its type that synchronous steps have: `kind`, whose value is `current`. */
#define ONE_STATUS_GETTER(name, type, kind, current)                                                          \
    fmi2Status name(fmi2Component c, const fmi2StatusKind s, type *value) {                                   \
        STATUS_ENTRY(#name);                                                                                  \
        if (s != kind) return no_status(in, call, s);                                                         \
        *value = (current);                                                                                   \
        return fmi2OK;                                                                                        \
    }

/* A getter of status kinds that only asynchronous steps have (never here): fmi2Discard for every kind. */
#define NO_STATUS_GETTER(name, type)                                                                          \
    fmi2Status name(fmi2Component c, const fmi2StatusKind s, type *value) {                                   \
        STATUS_ENTRY(#name);                                                                                  \
        return no_status(in, call, s);                                                                        \
    }

NO_STATUS_GETTER(fmi2GetStatus, fmi2Status)
ONE_STATUS_GETTER(fmi2GetRealStatus, fmi2Real, fmi2LastSuccessfulTime, in->time)
NO_STATUS_GETTER(fmi2GetIntegerStatus, fmi2Integer)
ONE_STATUS_GETTER(fmi2GetBooleanStatus, fmi2Boolean, fmi2Terminated, in->terminated ? fmi2True : fmi2False)
NO_STATUS_GETTER(fmi2GetStringStatus, fmi2String)
