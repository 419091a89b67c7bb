/*
 * A C host that misuses an FMU on purpose, the way a careless or hostile tool would, and reports what the FMU
 * answered. Used by tests/test_fmi_binary.py; no Python anywhere in it (the FMU brings its own).
 *
 *   fmi_probe DIR MODEL GUID VARS sequence FUNCTION   one row of FMI 2.0's calling-sequence table: FUNCTION called
 *                                                     in every reachable state, each on a fresh instance
 *   fmi_probe DIR MODEL GUID VARS misuse SCENARIO     one misuse (see `misuse` below)
 *
 * VARS is "name=vr,name=vr,...": the variables the calls use. Output, one line each, in order:
 *   log <instance> <status> <category or NULL>: <message>   every logger call (formatted, printf-style)
 *   cell <state> <status>                                   sequence: FUNCTION's status in that state
 *   call <what> <status>                                    misuse: a call and its status (-1: none/void)
 * The process exits 0 when it got through, whatever the FMU answered; a crash is the FMU's.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void *lib;
static const char *dir, *model, *guid;
static char uri[4200];

#define F(name) ((name##TYPE *)symbol(#name))
static void *symbol(const char *name) {
    void *p = dlsym(lib, name);
    if (!p) {
        fprintf(stderr, "probe: no %s\n", name);
        exit(2);
    }
    return p;
}

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    char text[8192];
    va_list ap;
    va_start(ap, message);
    vsnprintf(text, sizeof text, message ? message : "(NULL message)", ap);
    va_end(ap);
    for (char *p = text; *p; p++)
        if (*p == '\n') *p = ' ';
    printf("log %s %d %s: %s\n", name ? name : "(NULL)", (int)status, category ? category : "NULL", text);
    fflush(stdout);
}

static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

/* --- variables by name ----------------------------------------------------------------------------------- */
static char vars_text[4096];

static fmi2ValueReference vr_of(const char *name) {
    char key[128];
    snprintf(key, sizeof key, "%s=", name);
    const char *at = vars_text;
    while ((at = strstr(at, key))) {
        if (at == vars_text || at[-1] == ',') return (fmi2ValueReference)strtoul(at + strlen(key), NULL, 10);
        at++;
    }
    fprintf(stderr, "probe: VARS has no %s\n", name);
    exit(2);
}

static void call(const char *what, int status) {
    printf("call %s %d\n", what, status);
    fflush(stdout);
}

static fmi2Component instantiate_as(const char *name, fmi2Type type, const char *with_guid,
                                    const fmi2CallbackFunctions *cb) {
    return F(fmi2Instantiate)(name, type, with_guid, uri, cb, fmi2False, fmi2True);
}

static fmi2Component instantiate(const char *name) {
    return instantiate_as(name, fmi2CoSimulation, guid, &callbacks);
}

/* --- reaching a state ---------------------------------------------------------------------------------------- */
enum { INSTANTIATED, INIT, STEP_COMPLETE, STEP_FAILED, TERMINATED, ERROR_STATE, N_STATES };
static const char *STATE[N_STATES] = {"instantiated", "initializationMode", "stepComplete", "stepFailed",
                                      "terminated",   "error"};

static fmi2FMUstate saved;        /* taken right after fmi2Instantiate, for the state calls */
static fmi2Byte serialized[65536]; /* its bytes */
static size_t serialized_size;

static void set_mode(fmi2Component c, int mode) {
    fmi2ValueReference vr = vr_of("mode");
    fmi2Integer value = mode;
    F(fmi2SetInteger)(c, &vr, 1, &value);
}

static fmi2Component reach(int state) {
    fmi2Component c = instantiate("probe");
    if (!c) {
        printf("instantiate-null\n");
        exit(0);
    }
    saved = NULL;
    F(fmi2GetFMUstate)(c, &saved);
    F(fmi2SerializedFMUstateSize)(c, saved, &serialized_size);
    if (serialized_size > sizeof serialized) serialized_size = sizeof serialized;
    F(fmi2SerializeFMUstate)(c, saved, serialized, serialized_size);
    if (state == STEP_FAILED) set_mode(c, 1);
    if (state == ERROR_STATE) set_mode(c, 2);
    if (state == INSTANTIATED) return c;
    F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    F(fmi2EnterInitializationMode)(c);
    if (state == INIT) return c;
    F(fmi2ExitInitializationMode)(c);
    if (state == STEP_FAILED || state == ERROR_STATE) F(fmi2DoStep)(c, 0.0, 0.1, fmi2True);
    if (state == TERMINATED) F(fmi2Terminate)(c);
    return c;
}

/* --- one call of a row, with arguments valid for it in `state` ------------------------------------------------ */
static const char *setter_var(int state, const char *type, char *buf) {
    /* footnotes 1, 3, 6: a start value before initialization, an input in it, a tunable parameter after */
    snprintf(buf, 64, "%s_%s", state == INSTANTIATED ? "p" : state == INIT ? "u" : "t", type);
    return buf;
}

static int call_function(const char *fn, fmi2Component c, int state) {
    char name[64];
    fmi2ValueReference vr, u = vr_of("u_Real"), y = vr_of("y_Real");
    fmi2Real r = 1.25, dv = 1.0, out = 0.0;
    fmi2Integer i = 7, order = 1;
    fmi2Boolean b = fmi2True;
    fmi2String s = "probe";
    fmi2Status st = fmi2OK;
    fmi2FMUstate state_copy = NULL;
    size_t size = 0;
    const char *categories[] = {"logStatusError"};
    if (!strcmp(fn, "fmi2SetDebugLogging")) return F(fmi2SetDebugLogging)(c, fmi2True, 1, categories);
    if (!strcmp(fn, "fmi2SetupExperiment")) return F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    if (!strcmp(fn, "fmi2EnterInitializationMode")) return F(fmi2EnterInitializationMode)(c);
    if (!strcmp(fn, "fmi2ExitInitializationMode")) return F(fmi2ExitInitializationMode)(c);
    if (!strcmp(fn, "fmi2Terminate")) return F(fmi2Terminate)(c);
    if (!strcmp(fn, "fmi2Reset")) return F(fmi2Reset)(c);
    if (!strcmp(fn, "fmi2GetReal")) return F(fmi2GetReal)(c, &y, 1, &r);
    if (!strcmp(fn, "fmi2GetInteger")) return vr = vr_of("y_Integer"), F(fmi2GetInteger)(c, &vr, 1, &i);
    if (!strcmp(fn, "fmi2GetBoolean")) return vr = vr_of("y_Boolean"), F(fmi2GetBoolean)(c, &vr, 1, &b);
    if (!strcmp(fn, "fmi2GetString")) return vr = vr_of("y_String"), F(fmi2GetString)(c, &vr, 1, &s);
    if (!strcmp(fn, "fmi2SetReal")) return vr = vr_of(setter_var(state, "Real", name)), F(fmi2SetReal)(c, &vr, 1, &r);
    if (!strcmp(fn, "fmi2SetInteger"))
        return vr = vr_of(setter_var(state, "Integer", name)), F(fmi2SetInteger)(c, &vr, 1, &i);
    if (!strcmp(fn, "fmi2SetBoolean"))
        return vr = vr_of(setter_var(state, "Boolean", name)), F(fmi2SetBoolean)(c, &vr, 1, &b);
    if (!strcmp(fn, "fmi2SetString"))
        return vr = vr_of(setter_var(state, "String", name)), F(fmi2SetString)(c, &vr, 1, &s);
    if (!strcmp(fn, "fmi2GetFMUstate")) return F(fmi2GetFMUstate)(c, &state_copy);
    if (!strcmp(fn, "fmi2SetFMUstate")) return F(fmi2SetFMUstate)(c, saved);
    if (!strcmp(fn, "fmi2FreeFMUstate")) return F(fmi2FreeFMUstate)(c, &saved);
    if (!strcmp(fn, "fmi2SerializedFMUstateSize")) return F(fmi2SerializedFMUstateSize)(c, saved, &size);
    if (!strcmp(fn, "fmi2SerializeFMUstate")) return F(fmi2SerializeFMUstate)(c, saved, serialized, serialized_size);
    if (!strcmp(fn, "fmi2DeSerializeFMUstate"))
        return F(fmi2DeSerializeFMUstate)(c, serialized, serialized_size, &state_copy);
    if (!strcmp(fn, "fmi2GetDirectionalDerivative"))
        return F(fmi2GetDirectionalDerivative)(c, &y, 1, &u, 1, &dv, &out);
    if (!strcmp(fn, "fmi2SetRealInputDerivatives")) return F(fmi2SetRealInputDerivatives)(c, &u, 1, &order, &r);
    if (!strcmp(fn, "fmi2GetRealOutputDerivatives")) return F(fmi2GetRealOutputDerivatives)(c, &y, 1, &order, &out);
    if (!strcmp(fn, "fmi2DoStep")) return F(fmi2DoStep)(c, 0.0, 0.1, fmi2True);
    if (!strcmp(fn, "fmi2CancelStep")) return F(fmi2CancelStep)(c);
    if (!strcmp(fn, "fmi2GetStatus")) return F(fmi2GetStatus)(c, fmi2DoStepStatus, &st);
    if (!strcmp(fn, "fmi2GetRealStatus")) return F(fmi2GetRealStatus)(c, fmi2LastSuccessfulTime, &r);
    if (!strcmp(fn, "fmi2GetIntegerStatus")) return F(fmi2GetIntegerStatus)(c, fmi2DoStepStatus, &i);
    if (!strcmp(fn, "fmi2GetBooleanStatus")) return F(fmi2GetBooleanStatus)(c, fmi2Terminated, &b);
    if (!strcmp(fn, "fmi2GetStringStatus")) return F(fmi2GetStringStatus)(c, fmi2PendingStatus, &s);
    if (!strcmp(fn, "fmi2FreeInstance")) {
        F(fmi2FreeInstance)(c);
        /* freed: the instance must be gone (a second free is refused, on stderr, and does not crash) */
        return F(fmi2GetReal)(c, &y, 1, &r) == fmi2Error ? -1 : 99;
    }
    if (!strcmp(fn, "fmi2Instantiate")) {
        fmi2Component other = instantiate("probe-other");
        if (other) F(fmi2FreeInstance)(other);
        return other ? fmi2OK : fmi2Error;
    }
    if (!strcmp(fn, "fmi2GetTypesPlatform")) return strcmp(F(fmi2GetTypesPlatform)(), fmi2TypesPlatform) ? 99 : 0;
    if (!strcmp(fn, "fmi2GetVersion")) return strcmp(F(fmi2GetVersion)(), fmi2Version) ? 99 : 0;
    fprintf(stderr, "probe: unknown function %s\n", fn);
    exit(2);
}

/* The interpreter unusable: the host finalizes the Python the FMU started (it holds the GIL to do so). */
static void finalize_python(void) {
    int (*ensure)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    int (*finalize)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_FinalizeEx");
    if (!ensure || !finalize) {
        fprintf(stderr, "probe: no Python in the process to finalize\n");
        exit(2);
    }
    ensure();
    printf("finalized %d\n", finalize());
}

static int sequence(const char *fn) {
    for (int state = 0; state < N_STATES; state++) {
        printf("state %s\n", STATE[state]);
        fmi2Component c = reach(state);
        int status = call_function(fn, c, state);
        printf("cell %s %d\n", STATE[state], status);
        fflush(stdout);
        if (strcmp(fn, "fmi2FreeInstance")) F(fmi2FreeInstance)(c);
    }
    /* fatal last: it is final for every instance of the process */
    printf("state fatal\n");
    fmi2Component c = reach(STEP_COMPLETE);
    finalize_python();
    fmi2ValueReference y = vr_of("y_Real");
    fmi2Real r;
    printf("transition %d\n", (int)F(fmi2GetReal)(c, &y, 1, &r));
    printf("cell fatal %d\n", call_function(fn, c, STEP_COMPLETE));
    fflush(stdout);
    if (strcmp(fn, "fmi2FreeInstance")) F(fmi2FreeInstance)(c);
    return 0;
}

/* --- misuses ------------------------------------------------------------------------------------------------ */
static int misuse(const char *name) {
    fmi2ValueReference y = vr_of("y_Real"), u = vr_of("u_Real"), p = vr_of("p_Real");
    fmi2Real r = 1.0, values[2] = {0.0, 0.0};
    if (!strcmp(name, "wrong-guid")) {
        call("instantiate", instantiate_as("a", fmi2CoSimulation, "{00000000-not-this-fmu}", &callbacks) ? 0 : -1);
    } else if (!strcmp(name, "null-guid")) {
        call("instantiate", instantiate_as("a", fmi2CoSimulation, NULL, &callbacks) ? 0 : -1);
    } else if (!strcmp(name, "model-exchange")) {
        call("instantiate", instantiate_as("a", fmi2ModelExchange, guid, &callbacks) ? 0 : -1);
    } else if (!strcmp(name, "null-instance-name")) {
        call("instantiate", instantiate_as(NULL, fmi2CoSimulation, guid, &callbacks) ? 0 : -1);
    } else if (!strcmp(name, "null-resource-location")) {
        call("instantiate", F(fmi2Instantiate)("a", fmi2CoSimulation, guid, NULL, &callbacks, 0, 1) ? 0 : -1);
    } else if (!strcmp(name, "null-logger") || !strcmp(name, "null-functions") || !strcmp(name, "null-environment")) {
        fmi2CallbackFunctions none = {NULL, NULL, NULL, NULL, NULL}, env = {logger, calloc, free, NULL, NULL};
        const fmi2CallbackFunctions *cb = !strcmp(name, "null-logger") ? &none : !strcmp(name, "null-functions")
                                                                                    ? NULL : &env;
        fmi2Component c = instantiate_as("a", fmi2CoSimulation, guid, cb);
        call("instantiate", c ? 0 : -1);
        if (!c) return 0;
        call("doStep-before-init", F(fmi2DoStep)(c, 0.0, 0.1, fmi2True)); /* refused: its message must go somewhere */
        F(fmi2FreeInstance)(c);
    } else if (!strcmp(name, "state-machine")) {
        fmi2Component c = instantiate("a");
        call("doStep-instantiated", F(fmi2DoStep)(c, 0.0, 0.1, fmi2True));
        call("reset", F(fmi2Reset)(c));
        F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
        call("enter", F(fmi2EnterInitializationMode)(c));
        call("enter-again", F(fmi2EnterInitializationMode)(c));
        call("reset", F(fmi2Reset)(c));
        F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
        F(fmi2EnterInitializationMode)(c);
        F(fmi2ExitInitializationMode)(c);
        call("getReal-y", F(fmi2GetReal)(c, &y, 1, &r));
        printf("value y_Real %.17g\n", r); /* no step was taken by the refused fmi2DoStep */
        call("setReal-fixed-parameter", F(fmi2SetReal)(c, &p, 1, &r));
        call("reset", F(fmi2Reset)(c));
        F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
        F(fmi2EnterInitializationMode)(c);
        F(fmi2ExitInitializationMode)(c);
        call("setReal-output", F(fmi2SetReal)(c, &y, 1, &r));
        call("reset", F(fmi2Reset)(c));
        call("setReal-input-instantiated", F(fmi2SetReal)(c, &u, 1, &r));
        call("reset", F(fmi2Reset)(c));
        F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
        F(fmi2EnterInitializationMode)(c);
        F(fmi2ExitInitializationMode)(c);
        call("doStep", F(fmi2DoStep)(c, 0.0, 0.1, fmi2True));
        call("terminate", F(fmi2Terminate)(c));
        call("doStep-terminated", F(fmi2DoStep)(c, 0.1, 0.1, fmi2True));
        F(fmi2FreeInstance)(c);
    } else if (!strcmp(name, "arguments")) {
        fmi2Component c = instantiate("a");
        fmi2ValueReference pair[2] = {u, 4000000u}, integer = vr_of("y_Integer");
        F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
        F(fmi2EnterInitializationMode)(c);
        F(fmi2ExitInitializationMode)(c);
        call("getReal-null-value", F(fmi2GetReal)(c, &y, 1, NULL));
        F(fmi2Reset)(c), F(fmi2SetupExperiment)(c, 0, 0, 0, 0, 0), F(fmi2EnterInitializationMode)(c);
        call("getReal-null-vr", F(fmi2GetReal)(c, NULL, 1, &r));
        F(fmi2Reset)(c), F(fmi2SetupExperiment)(c, 0, 0, 0, 0, 0), F(fmi2EnterInitializationMode)(c);
        call("getReal-none", F(fmi2GetReal)(c, NULL, 0, NULL)); /* nvr = 0: nothing to read, fmi2OK */
        call("setReal-unknown-vr", F(fmi2SetReal)(c, pair, 2, values));
        F(fmi2Reset)(c), F(fmi2SetupExperiment)(c, 0, 0, 0, 0, 0), F(fmi2EnterInitializationMode)(c);
        call("getReal-integer-vr", F(fmi2GetReal)(c, &integer, 1, &r));
        F(fmi2Reset)(c), F(fmi2SetupExperiment)(c, 0, 0, 0, 0, 0), F(fmi2EnterInitializationMode)(c);
        F(fmi2ExitInitializationMode)(c);
        call("doStep-zero-step", F(fmi2DoStep)(c, 0.0, 0.0, fmi2True));
        F(fmi2FreeInstance)(c);
    } else if (!strcmp(name, "values")) {
        /* every type through the C arrays into the model and back: y = p + t + u + steps (Boolean: xor, String:
         * concatenation), with p set before initialization, u in it, t (tunable) after it */
        fmi2Component c = instantiate("a");
        fmi2ValueReference pi = vr_of("p_Integer"), ui = vr_of("u_Integer"), ti = vr_of("t_Integer");
        fmi2ValueReference pb = vr_of("p_Boolean"), ub = vr_of("u_Boolean"), tb = vr_of("t_Boolean");
        fmi2ValueReference ps = vr_of("p_String"), us = vr_of("u_String"), ts = vr_of("t_String");
        fmi2ValueReference yi = vr_of("y_Integer"), yb = vr_of("y_Boolean"), ys = vr_of("y_String");
        fmi2ValueReference t = vr_of("t_Real");
        fmi2Integer i1 = 40, i2 = 1, i3 = 100, iy = 0;
        fmi2Boolean b1 = fmi2True, b2 = fmi2True, b3 = fmi2True, by = 0;
        fmi2String s1 = "x", s2 = "y", s3 = "z", sy = NULL;
        fmi2Real r2 = 10.0;
        call("set-p", F(fmi2SetInteger)(c, &pi, 1, &i1) | F(fmi2SetBoolean)(c, &pb, 1, &b1) |
                          F(fmi2SetString)(c, &ps, 1, &s1) | F(fmi2SetReal)(c, &p, 1, &r2));
        F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
        F(fmi2EnterInitializationMode)(c);
        call("set-u", F(fmi2SetInteger)(c, &ui, 1, &i2) | F(fmi2SetBoolean)(c, &ub, 1, &b2) |
                          F(fmi2SetString)(c, &us, 1, &s2));
        F(fmi2ExitInitializationMode)(c);
        call("step", F(fmi2DoStep)(c, 0.0, 0.1, fmi2True));
        call("set-t", F(fmi2SetInteger)(c, &ti, 1, &i3) | F(fmi2SetBoolean)(c, &tb, 1, &b3) |
                          F(fmi2SetString)(c, &ts, 1, &s3) | F(fmi2SetReal)(c, &t, 1, &r2));
        call("get", F(fmi2GetInteger)(c, &yi, 1, &iy) | F(fmi2GetBoolean)(c, &yb, 1, &by) |
                        F(fmi2GetString)(c, &ys, 1, &sy) | F(fmi2GetReal)(c, &y, 1, &r));
        printf("value y_Integer %d\nvalue y_Boolean %d\nvalue y_String %s\nvalue y_Real %.17g\n", (int)iy, (int)by,
               sy ? sy : "(NULL)", r);
        F(fmi2FreeInstance)(c);
    } else if (!strcmp(name, "freed")) {
        fmi2Component c = instantiate("a");
        F(fmi2FreeInstance)(c);
        F(fmi2FreeInstance)(c); /* a second time: refused on stderr, no crash */
        call("getReal-freed", F(fmi2GetReal)(c, &y, 1, &r));
        call("doStep-freed", F(fmi2DoStep)(c, 0.0, 0.1, fmi2True));
        call("doStep-garbage-pointer", F(fmi2DoStep)((fmi2Component)&r, 0.0, 0.1, fmi2True));
        F(fmi2FreeInstance)((fmi2Component)&r);
    } else if (!strcmp(name, "model-error")) {
        /* a: its do_step raises (mode 2); b steps on, a is reset and runs again */
        fmi2Component a = instantiate("a"), b = instantiate("b");
        set_mode(a, 2);
        fmi2Component both[2] = {a, b};
        for (int k = 0; k < 2; k++) {
            F(fmi2SetupExperiment)(both[k], fmi2False, 0.0, 0.0, fmi2False, 0.0);
            F(fmi2EnterInitializationMode)(both[k]);
            F(fmi2ExitInitializationMode)(both[k]);
        }
        call("a-doStep", F(fmi2DoStep)(a, 0.0, 0.1, fmi2True));
        call("a-doStep-again", F(fmi2DoStep)(a, 0.0, 0.1, fmi2True));
        call("b-doStep", F(fmi2DoStep)(b, 0.0, 0.1, fmi2True));
        call("b-doStep", F(fmi2DoStep)(b, 0.1, 0.1, fmi2True));
        call("b-getReal", F(fmi2GetReal)(b, &y, 1, &r));
        printf("value b.y_Real %.17g\n", r);
        call("a-reset", F(fmi2Reset)(a));
        F(fmi2SetupExperiment)(a, fmi2False, 0.0, 0.0, fmi2False, 0.0);
        F(fmi2EnterInitializationMode)(a);
        F(fmi2ExitInitializationMode)(a);
        call("a-doStep-after-reset", F(fmi2DoStep)(a, 0.0, 0.1, fmi2True));
        F(fmi2FreeInstance)(a);
        F(fmi2FreeInstance)(b);
    } else if (!strcmp(name, "debug-logging")) {
        fmi2Component c = instantiate("a");
        const char *errors[] = {"logStatusError"}, *calls[] = {"logCalls"}, *bogus[] = {"logNothing"};
        call("logging-off-errors", F(fmi2SetDebugLogging)(c, fmi2False, 1, errors));
        call("doStep-silent", F(fmi2DoStep)(c, 0.0, 0.1, fmi2True)); /* refused, and no message */
        call("reset", F(fmi2Reset)(c));                             /* back to loggingOn's categories */
        call("logging-on-calls", F(fmi2SetDebugLogging)(c, fmi2True, 1, calls));
        call("setupExperiment-traced", F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        call("logging-unknown", F(fmi2SetDebugLogging)(c, fmi2True, 1, bogus));
        F(fmi2FreeInstance)(c);
    } else if (!strcmp(name, "fatal")) {
        fmi2Component a = instantiate("a"), b = instantiate("b");
        finalize_python();
        call("a-setupExperiment-after-finalize", F(fmi2SetupExperiment)(a, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        call("b-getReal", F(fmi2GetReal)(b, &y, 1, &r));
        call("instantiate", instantiate("c") ? 0 : -1);
        F(fmi2FreeInstance)(a);
        F(fmi2FreeInstance)(b);
    } else if (!strcmp(name, "exit-live") || !strcmp(name, "unload-live")) {
        fmi2Component c = instantiate("a");
        F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
        F(fmi2EnterInitializationMode)(c);
        F(fmi2ExitInitializationMode)(c);
        call("doStep", F(fmi2DoStep)(c, 0.0, 0.1, fmi2True));
        if (!strcmp(name, "unload-live")) call("dlclose", dlclose(lib));
        /* exit with the instance alive (and, unloaded, its code gone) */
    } else if (!strcmp(name, "reload-live")) {
        /* what ecos does for a second component of one FMU: the library closed and opened again while the first
         * component's instance lives, then both used through the reopened library */
        fmi2Component a = instantiate("a");
        char path[4096];
        snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, model);
        call("dlclose", dlclose(lib));
        call("dlopen", (lib = dlopen(path, RTLD_NOW | RTLD_LOCAL)) ? 0 : -1);
        fmi2Component b = instantiate("b");
        fmi2Component both[2] = {a, b};
        for (int k = 0; k < 2; k++) {
            F(fmi2SetupExperiment)(both[k], fmi2False, 0.0, 0.0, fmi2False, 0.0);
            call(k ? "b-enter" : "a-enter", F(fmi2EnterInitializationMode)(both[k]));
            F(fmi2ExitInitializationMode)(both[k]);
            call(k ? "b-doStep" : "a-doStep", F(fmi2DoStep)(both[k], 0.0, 0.1, fmi2True));
            F(fmi2FreeInstance)(both[k]);
        }
        /* no instance lives: closing the library now unloads it (1: still loaded) */
        call("dlclose-idle", dlclose(lib));
        void *still = dlopen(path, RTLD_NOW | RTLD_NOLOAD);
        call("loaded-after-close", still ? 1 : 0);
    } else {
        fprintf(stderr, "probe: unknown scenario %s\n", name);
        return 2;
    }
    return 0;
}

int main(int argc, char **argv) {
    if (argc != 7) {
        fprintf(stderr, "usage: fmi_probe DIR MODEL GUID VARS sequence FUNCTION | misuse SCENARIO\n");
        return 2;
    }
    dir = argv[1], model = argv[2], guid = argv[3];
    snprintf(vars_text, sizeof vars_text, "%s", argv[4]);
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    char path[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, model);
    if (!(lib = dlopen(path, RTLD_NOW | RTLD_LOCAL))) {
        fprintf(stderr, "probe: dlopen %s: %s\n", path, dlerror());
        return 2;
    }
    setvbuf(stdout, NULL, _IOLBF, 0);
    int rc = !strcmp(argv[5], "sequence") ? sequence(argv[6]) : !strcmp(argv[5], "misuse") ? misuse(argv[6]) : 2;
    printf("end\n");
    fflush(stdout);
    return rc;
}
