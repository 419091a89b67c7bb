/*
 * Time FMI calls from C, as a C/C++ host makes them: several variants of one FMU in one process (our binary and
 * pythonfmu's), measured in alternating batches so that both see the same machine; the fastest batch counts.
 * Compiled and run by benchmarks/bench_fmi_overhead.py.
 *
 *   fmi_call_timing CALLS REPEATS  LABEL DIR MODEL GUID H IN_VRS IN_VALUES OUT_VRS  [LABEL DIR ...]
 *
 * IN_VRS, IN_VALUES, OUT_VRS are comma lists. The first variant must be one that starts Python itself (ours):
 * pythonfmu's binary then finds the interpreter running. Prints "result LABEL CALL us_per_call" for
 *   set    fmi2SetReal of the first 10 inputs        get    fmi2GetReal of the first 10 outputs (current)
 *   step   fmi2DoStep                                 cycle  fmi2SetReal (all inputs), fmi2GetReal (all outputs),
 *                                                            fmi2DoStep: one exchange of a master
 * and leaves with _exit: pythonfmu's binary may crash in its library destructor (benchmarks/stress_exit.py).
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "fmi2Functions.h"
#include "../tests/c_host/stderr_logger.h"

#define MAX_VARIANTS 4
#define MAX_VARS 128

typedef struct {
    const char *label;
    fmi2Component c;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2DoStepTYPE *do_step;
    double h;
    long step;
    size_t n_in, n_out;
    fmi2ValueReference in[MAX_VARS], out[MAX_VARS];
    double in_values[MAX_VARS], out_values[MAX_VARS];
} Variant;


static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static size_t parse(const char *text, double *out) {
    size_t n = 0;
    char *copy = strdup(text), *save = NULL;
    for (char *p = strtok_r(copy, ",", &save); p && n < MAX_VARS; p = strtok_r(NULL, ",", &save))
        out[n++] = strtod(p, NULL);
    free(copy);
    return n;
}

static void *sym(void *lib, const char *name) {
    void *p = dlsym(lib, name);
    if (!p) {
        fprintf(stderr, "timing: no %s\n", name);
        _exit(2);
    }
    return p;
}

static void check(fmi2Status s, const char *what, const Variant *v) {
    if (s > fmi2Warning) {
        fprintf(stderr, "timing: %s of %s returned %d\n", what, v->label, (int)s);
        _exit(3);
    }
}

static void open_variant(Variant *v, char **arg) {
    char path[4096], uri[4200];
    double values[MAX_VARS];
    v->label = arg[0];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", arg[1], arg[2]);
    snprintf(uri, sizeof uri, "file://%s/resources", arg[1]);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "timing: dlopen %s: %s\n", path, dlerror());
        _exit(2);
    }
    v->set_real = (fmi2SetRealTYPE *)sym(lib, "fmi2SetReal");
    v->get_real = (fmi2GetRealTYPE *)sym(lib, "fmi2GetReal");
    v->do_step = (fmi2DoStepTYPE *)sym(lib, "fmi2DoStep");
    v->h = strtod(arg[4], NULL);
    v->n_in = parse(arg[5], values);
    for (size_t k = 0; k < v->n_in; k++) v->in[k] = (fmi2ValueReference)values[k];
    parse(arg[6], v->in_values);
    v->n_out = parse(arg[7], values);
    for (size_t k = 0; k < v->n_out; k++) v->out[k] = (fmi2ValueReference)values[k];
    v->c = ((fmi2InstantiateTYPE *)sym(lib, "fmi2Instantiate"))(v->label, fmi2CoSimulation, arg[3], uri, &callbacks,
                                                                  fmi2False, fmi2False);
    if (!v->c) {
        fprintf(stderr, "timing: %s: fmi2Instantiate returned NULL\n", v->label);
        _exit(3);
    }
    check(((fmi2SetupExperimentTYPE *)sym(lib, "fmi2SetupExperiment"))(v->c, fmi2False, 0, 0, fmi2False, 0), "setup", v);
    check(((fmi2EnterInitializationModeTYPE *)sym(lib, "fmi2EnterInitializationMode"))(v->c), "enter", v);
    check(((fmi2ExitInitializationModeTYPE *)sym(lib, "fmi2ExitInitializationMode"))(v->c), "exit", v);
}

static size_t first10(size_t n) { return n < 10 ? n : 10; }

static void one(Variant *v, int kind) {
    switch (kind) {
    case 0: check(v->set_real(v->c, v->in, first10(v->n_in), v->in_values), "set", v); break;
    case 1: check(v->get_real(v->c, v->out, first10(v->n_out), v->out_values), "get", v); break;
    case 2: check(v->do_step(v->c, v->step * v->h, v->h, fmi2True), "step", v), v->step++; break;
    default:
        check(v->set_real(v->c, v->in, v->n_in, v->in_values), "set", v);
        check(v->get_real(v->c, v->out, v->n_out, v->out_values), "get", v);
        check(v->do_step(v->c, v->step * v->h, v->h, fmi2True), "step", v), v->step++;
    }
}

static double now_s(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc < 11 || (argc - 3) % 8 != 0) {
        fprintf(stderr, "usage: fmi_call_timing CALLS REPEATS LABEL DIR MODEL GUID H IN_VRS IN_VALUES OUT_VRS ...\n");
        return 2;
    }
    long calls = atol(argv[1]), repeats = atol(argv[2]);
    int n = (argc - 3) / 8;
    if (n > MAX_VARIANTS) n = MAX_VARIANTS;
    static Variant variants[MAX_VARIANTS];
    for (int k = 0; k < n; k++) open_variant(&variants[k], argv + 3 + 8 * k);
    static const char *KIND[4] = {"set", "get", "step", "cycle"};
    for (int kind = 0; kind < 4; kind++) {
        double best[MAX_VARIANTS];
        for (int k = 0; k < n; k++) best[k] = 1e30;
        for (long r = 0; r < repeats; r++) {
            for (int k = 0; k < n; k++) {
                Variant *v = &variants[k];
                if (kind == 1) one(v, 1); /* outputs computed once: the timed reads need no model */
                double t0 = now_s();
                for (long i = 0; i < calls; i++) one(v, kind);
                double us = (now_s() - t0) / (double)calls * 1e6;
                if (us < best[k]) best[k] = us;
            }
        }
        for (int k = 0; k < n; k++) printf("result %s %s %.4f\n", variants[k].label, KIND[kind], best[k]);
    }
    fflush(stdout);
    _exit(0);
}
