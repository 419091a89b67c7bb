/* The velocity observer of one robot (observer/velocity.py, spec section 5.2) as a plain FMI 2.0 co-simulation
 * FMU in C: what a user's own block looks like to the coopfmu master.  Its interface is its own
 * modelDescription.xml (same variable names, units and dependencies as CoopfmuVelocityObserver.fmu).
 *
 * Per joint j, with the innovation z = q - q_hat held over a sample of length h (zero-order hold):
 *   outputs  qhat = q_hat,  qhatdot = w + (Lambda_z + k_d) z,  qodot = w + k_d z
 *   update   q_hat' = q_hat + h w + g11 z + g12 qrdd,   w' = w + g21 z + h qrdd   (Phi = [[1, h], [0, 1]])
 *   g11 = h (Lambda_z + k_d) + h^2/2 k_d Lambda_z,  g12 = h^2/2,  g21 = h k_d Lambda_z
 * The coefficients and the sums are evaluated in the same order as observer.velocity (and it must be compiled
 * without floating-point contraction, -ffp-contract=off), so both give the same doubles.
 * The optional FMI functions it does not support are in fmi2_common.c.
 * State: q_hat = qhat_start_rad, w = 0 when Initialization Mode is left.  Units: rad, rad/s, rad/s2, 1/s, s.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

#define N_JOINTS 3
/* value references, as in modelDescription.xml */
enum {
    VR_LAMBDA_Z = 0, VR_K_D = 1, VR_SAMPLE_TIME = 2,
    VR_QHAT_START = 3,   /* 3..5 */
    VR_Q = 6,            /* 6..8  inputs */
    VR_QRDD = 9,         /* 9..11 inputs */
    VR_QHAT = 12,        /* 12..14 outputs */
    VR_QHATDOT = 15,     /* 15..17 outputs */
    VR_QODOT = 18,       /* 18..20 outputs */
    VR_COUNT = 21
};

typedef struct {
    fmi2CallbackFunctions cb;
    char name[128];
    double lambda_z_per_s, k_d_per_s, sample_time_s;
    double qhat_start_rad[N_JOINTS];
    double q_rad[N_JOINTS], qrdd_rad_s2[N_JOINTS];
    double qhat_rad[N_JOINTS], w_rad_s[N_JOINTS];
    int initialized;
} Observer;

#define LOG_ERROR(x, ...) \
    (x)->cb.logger((x)->cb.componentEnvironment, (x)->name, fmi2Error, "logStatusError", __VA_ARGS__)


static void reset_state(Observer* x) {
    for (int j = 0; j < N_JOINTS; j++) { x->qhat_rad[j] = x->qhat_start_rad[j]; x->w_rad_s[j] = 0.0; }
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                              fmi2String resourceLocation, const fmi2CallbackFunctions* functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)guid; (void)resourceLocation; (void)visible; (void)loggingOn;
    if (fmuType != fmi2CoSimulation || functions == NULL || functions->logger == NULL) return NULL;
    Observer* x = (Observer*)calloc(1, sizeof(Observer));
    if (!x) return NULL;
    x->cb = *functions;
    strncpy(x->name, instanceName ? instanceName : "", sizeof(x->name) - 1);
    /* start values of modelDescription.xml */
    x->lambda_z_per_s = 20.0; x->k_d_per_s = 80.0; x->sample_time_s = 0.009;
    reset_state(x);
    return x;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real start,
                               fmi2Boolean sd, fmi2Real stop) {
    (void)c; (void)td; (void)tol; (void)start; (void)sd; (void)stop; return fmi2OK; }

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Observer* x = (Observer*)c;
    if (!(x->lambda_z_per_s > 0.0) || !(x->k_d_per_s > 0.0) || !(x->sample_time_s > 0.0)) {
        LOG_ERROR(x, "Lambda_z_per_s, k_d_per_s and sample_time_s must be > 0, got "
                  "%g 1/s, %g 1/s, %g s", x->lambda_z_per_s, x->k_d_per_s, x->sample_time_s);
        return fmi2Error;
    }
    reset_state(x);
    x->initialized = 1;
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { Observer* x = (Observer*)c; x->initialized = 0; reset_state(x); return fmi2OK; }

static double output(const Observer* x, fmi2ValueReference vr) {
    int j;
    if (vr >= VR_QODOT) {
        j = (int)(vr - VR_QODOT);
        return x->w_rad_s[j] + x->k_d_per_s * (x->q_rad[j] - x->qhat_rad[j]);
    }
    if (vr >= VR_QHATDOT) {
        j = (int)(vr - VR_QHATDOT);
        return x->w_rad_s[j] + (x->lambda_z_per_s + x->k_d_per_s) * (x->q_rad[j] - x->qhat_rad[j]);
    }
    return x->qhat_rad[vr - VR_QHAT];
}

static double* variable(Observer* x, fmi2ValueReference vr) {
    if (vr == VR_LAMBDA_Z) return &x->lambda_z_per_s;
    if (vr == VR_K_D) return &x->k_d_per_s;
    if (vr == VR_SAMPLE_TIME) return &x->sample_time_s;
    if (vr < VR_Q) return &x->qhat_start_rad[vr - VR_QHAT_START];
    if (vr < VR_QRDD) return &x->q_rad[vr - VR_Q];
    if (vr < VR_QHAT) return &x->qrdd_rad_s2[vr - VR_QRDD];
    return NULL;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Observer* x = (Observer*)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= VR_COUNT) { LOG_ERROR(x, "fmi2GetReal: no variable has value reference %u", (unsigned)vr[i]); return fmi2Error; }
        v[i] = vr[i] >= VR_QHAT ? output(x, vr[i]) : *variable(x, vr[i]);
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Observer* x = (Observer*)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= VR_QHAT) {
            LOG_ERROR(x, "fmi2SetReal: value reference %u is %s", (unsigned)vr[i],
                      vr[i] < VR_COUNT ? "an output" : "not a variable");
            return fmi2Error;
        }
        if (vr[i] < VR_Q && x->initialized) {
            LOG_ERROR(x, "fmi2SetReal: parameter (value reference %u) is fixed after initialization", (unsigned)vr[i]);
            return fmi2Error;
        }
        *variable(x, vr[i]) = v[i];
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Observer* x = (Observer*)c;
    (void)noSetPrior;
    /* the same tolerance as observer_fmu.ObserverAdapter.step_block */
    if (fabs(h - x->sample_time_s) > 1e-12) {
        LOG_ERROR(x, "the observer is discretized for the sample time %.17g s (parameter sample_time_s); "
                  "the master called fmi2DoStep at t=%g s with %.17g s", x->sample_time_s, t, h);
        return fmi2Error;
    }
    const double ds = x->sample_time_s, lz = x->lambda_z_per_s, kd = x->k_d_per_s;
    /* Phi and Gamma as observer.velocity.zoh_matrices builds them */
    const double p11 = 1.0, p12 = ds, p21 = 0.0, p22 = 1.0;
    const double g11 = ds * (lz + kd) + 0.5 * ds * ds * kd * lz, g12 = 0.5 * ds * ds;
    const double g21 = ds * kd * lz, g22 = ds;
    for (int j = 0; j < N_JOINTS; j++) {
        const double qh = x->qhat_rad[j], w = x->w_rad_s[j], z = x->q_rad[j] - qh, a = x->qrdd_rad_s2[j];
        x->qhat_rad[j] = p11 * qh + p12 * w + g11 * z + g12 * a;
        x->w_rad_s[j] = p21 * qh + p22 * w + g21 * z + g22 * a;
    }
    return fmi2OK;
}

/* no Integer variables */
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real* v) { (void)c; (void)k; (void)v; return fmi2Discard; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean* v) { (void)c; (void)k; (void)v; return fmi2Discard; }
