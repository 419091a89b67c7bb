/* Fault-injection FMI 2.0 co-simulation FMU in C, for the master's outcome tests.
 *
 * Output y (Real vr 0) = time reached by the last successful step; output steps (Integer vr 11) = number of
 * successful fmi2DoStep calls.  Parameters: mode (Integer vr 10), fail_at (Real vr 1, s), sleep_s (Real vr 2, s),
 * max_step_s (Real vr 3, s).  A fault acts in every fmi2DoStep(t, h) whose interval reaches fail_at
 * (t + h > fail_at) -- for the mode "terminate" that is where the model ends, for the others the first step
 * that starts at or after fail_at (t >= fail_at):
 *
 *   mode 0  none
 *   mode 1  terminate: the model ends at fail_at (a counter reached its end).  The step advances the state to
 *           fail_at, returns fmi2Discard, fmi2GetBooleanStatus(fmi2Terminated) = true and
 *           fmi2GetRealStatus(fmi2LastSuccessfulTime) = fail_at (FMI 2.0 section 4.2.3).
 *   mode 2  discard: steps longer than max_step_s (0: every step) return fmi2Discard without computing
 *           anything (fmi2LastSuccessfulTime = t, fmi2Terminated = false); shorter steps succeed.
 *   mode 3  error: fmi2Error with a log message
 *   mode 4  fatal: fmi2Fatal with a log message
 *   mode 5  nan: the step succeeds but y becomes NaN
 *   mode 6  sleep: every step sleeps sleep_s of wall time (for real-time overruns), then succeeds
 *   mode 7  warning: the step succeeds with fmi2Warning and a log message
 *   mode 8  slow teardown: the steps succeed; fmi2Terminate sleeps sleep_s of wall time (signals during teardown)
 * A pythonfmu FMU cannot produce modes 1-4 faithfully: it maps an exception to fmi2Fatal and has no status
 * functions.  Built with fmus/c_observer/fmi2_common.c.  canHandleVariableCommunicationStepSize is set by the modelDescription the tests write.
 */
#define _POSIX_C_SOURCE 199309L  /* nanosleep under -std=c99 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "fmi2Functions.h"

enum { MODE_NONE, MODE_TERMINATE, MODE_DISCARD, MODE_ERROR, MODE_FATAL, MODE_NAN, MODE_SLEEP, MODE_WARNING,
       MODE_SLOW_TEARDOWN };
enum { VR_Y = 0, VR_FAIL_AT = 1, VR_SLEEP_S = 2, VR_MAX_STEP_S = 3, VR_MODE = 10, VR_STEPS = 11 };

typedef struct {
    fmi2CallbackFunctions cb;
    char name[128];
    double time_s;        /* time reached by the last successful step */
    double y;
    double fail_at_s;
    double sleep_s;
    double max_step_s;
    int mode;
    int steps;
    int terminated;
} Instance;

#define LOG(x, status, category, ...) \
    (x)->cb.logger((x)->cb.componentEnvironment, (x)->name, (status), (category), __VA_ARGS__)


fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                              fmi2String resourceLocation, const fmi2CallbackFunctions* functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)guid; (void)resourceLocation; (void)visible; (void)loggingOn;
    if (fmuType != fmi2CoSimulation || functions == NULL || functions->logger == NULL) return NULL;
    Instance* x = (Instance*)calloc(1, sizeof(Instance));
    if (!x) return NULL;
    x->cb = *functions;
    strncpy(x->name, instanceName ? instanceName : "", sizeof(x->name) - 1);
    x->fail_at_s = 1e300;
    return x;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real start,
                               fmi2Boolean sd, fmi2Real stop) {
    Instance* x = (Instance*)c;
    (void)td; (void)tol; (void)sd; (void)stop;
    x->time_s = start; x->y = start; x->steps = 0; x->terminated = 0;
    return fmi2OK;
}
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
static void sleep_wall(double seconds);
fmi2Status fmi2Terminate(fmi2Component c) {
    Instance* x = (Instance*)c;
    if (x->mode == MODE_SLOW_TEARDOWN) sleep_wall(x->sleep_s);
    return fmi2OK;
}
fmi2Status fmi2Reset(fmi2Component c) {
    Instance* x = (Instance*)c;
    x->time_s = 0; x->y = 0; x->steps = 0; x->terminated = 0;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Instance* x = (Instance*)c;
    for (size_t i = 0; i < n; i++) {
        switch (vr[i]) {
            case VR_Y: v[i] = x->y; break;
            case VR_FAIL_AT: v[i] = x->fail_at_s; break;
            case VR_SLEEP_S: v[i] = x->sleep_s; break;
            case VR_MAX_STEP_S: v[i] = x->max_step_s; break;
            default: LOG(x, fmi2Error, "logStatusError", "fmi2GetReal: no Real variable has value reference %u",
                         (unsigned)vr[i]);
                     return fmi2Error;
        }
    }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Instance* x = (Instance*)c;
    for (size_t i = 0; i < n; i++) {
        switch (vr[i]) {
            case VR_FAIL_AT: x->fail_at_s = v[i]; break;
            case VR_SLEEP_S: x->sleep_s = v[i]; break;
            case VR_MAX_STEP_S: x->max_step_s = v[i]; break;
            default: LOG(x, fmi2Error, "logStatusError", "fmi2SetReal: value reference %u is not a Real parameter",
                         (unsigned)vr[i]);
                     return fmi2Error;
        }
    }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    Instance* x = (Instance*)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == VR_MODE) v[i] = x->mode;
        else if (vr[i] == VR_STEPS) v[i] = x->steps;
        else return fmi2Error;
    }
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    Instance* x = (Instance*)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == VR_MODE) x->mode = v[i];
        else return fmi2Error;
    }
    return fmi2OK;
}


static void sleep_wall(double seconds) {
    struct timespec req, rem;
    req.tv_sec = (time_t)seconds;
    req.tv_nsec = (long)((seconds - (double)req.tv_sec) * 1e9);
    while (nanosleep(&req, &rem) != 0) req = rem;  /* a signal to the host must not shorten the sleep */
}

static fmi2Status complete(Instance* x, double end_s) {
    x->time_s = end_s;
    x->y = end_s;
    x->steps += 1;
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Instance* x = (Instance*)c;
    (void)noSetPrior;
    if (x->terminated) {
        LOG(x, fmi2Error, "logStatusError", "fmi2DoStep after the model ended at t=%g s", x->time_s);
        return fmi2Error;
    }
    if (x->mode == MODE_TERMINATE && t + h > x->fail_at_s) {
        complete(x, x->fail_at_s);
        x->terminated = 1;
        LOG(x, fmi2Discard, "logStatusDiscard", "end of the model reached at t=%g s", x->fail_at_s);
        return fmi2Discard;
    }
    if (t < x->fail_at_s) return complete(x, t + h);
    switch (x->mode) {
        case MODE_DISCARD:
            if (h > x->max_step_s) {
                LOG(x, fmi2Discard, "logStatusDiscard", "step of %g s from t=%g s is too long (max_step_s=%g s)",
                    h, t, x->max_step_s);
                return fmi2Discard;
            }
            return complete(x, t + h);
        case MODE_ERROR:
            LOG(x, fmi2Error, "logStatusError", "simulated solver failure at t=%g s (fail_at=%g s)", t, x->fail_at_s);
            return fmi2Error;
        case MODE_FATAL:
            LOG(x, fmi2Fatal, "logStatusFatal", "simulated memory corruption at t=%g s", t);
            return fmi2Fatal;
        case MODE_NAN:
            complete(x, t + h);
            x->y = NAN;
            return fmi2OK;
        case MODE_SLEEP:
            sleep_wall(x->sleep_s);
            return complete(x, t + h);
        case MODE_WARNING:
            complete(x, t + h);
            LOG(x, fmi2Warning, "logStatusWarning", "step from t=%g s is inaccurate", t);
            return fmi2Warning;
        default:
            return complete(x, t + h);
    }
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real* v) {
    if (k != fmi2LastSuccessfulTime) return fmi2Discard;
    *v = ((Instance*)c)->time_s;
    return fmi2OK;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean* v) {
    if (k != fmi2Terminated) return fmi2Discard;
    *v = ((Instance*)c)->terminated ? fmi2True : fmi2False;
    return fmi2OK;
}
