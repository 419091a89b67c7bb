/*
 * A minimal FMI 2.0 co-simulation host in C, used as tools written in C/C++ use an FMU: dlopen the binary,
 * fmi2Instantiate, fmi2SetupExperiment, initialization, fmi2SetReal + fmi2DoStep on a grid t = n*h,
 * fmi2GetReal, fmi2Terminate, fmi2FreeInstance, dlclose, exit. No Python anywhere in it.
 *
 *   fmi_host [--instances N] [--no-free] [--no-unload] [--bad-vr VR]
 *            DIR MODEL GUID H STEPS IN_VRS IN_VALUES OUT_VRS  [DIR MODEL ...]
 *
 * DIR is an extracted FMU; IN_VRS, IN_VALUES and OUT_VRS are comma lists ('-' for none). Every FMU gets N
 * instances, all stepped in lock-step. Prints "outputs <fmu>.<instance> v..." (%.17g) per instance, or
 * "instantiate-null <fmu>.<instance>"; with --bad-vr, "bad-vr-status <fmu>.<instance> S" for a
 * fmi2GetReal of VR right after initialization (then the instance is freed). Log messages go to stderr.
 * --no-free exits with every instance alive and every library loaded; --no-unload frees but keeps them.
 * Exit status 0 unless the host itself found an FMI call failing that should not.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "stderr_logger.h"

#define MAX_FMUS 4
#define MAX_INSTANCES 4
#define MAX_VARS 64

typedef struct {
    void *lib;
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2DoStepTYPE *do_step;
    fmi2TerminateTYPE *terminate;
    const char *dir, *model, *guid;
    double h;
    int steps, n_in, n_out;
    fmi2ValueReference in_vrs[MAX_VARS], out_vrs[MAX_VARS];
    double in_values[MAX_VARS];
    fmi2Component c[MAX_INSTANCES];
} Fmu;


static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static int parse_list(const char *text, double *out, int max) {
    if (!strcmp(text, "-")) return 0;
    int n = 0;
    char *copy = strdup(text), *save = NULL;
    for (char *p = strtok_r(copy, ",", &save); p && n < max; p = strtok_r(NULL, ",", &save)) out[n++] = strtod(p, NULL);
    free(copy);
    return n;
}

static int parse_vrs(const char *text, fmi2ValueReference *out) {
    double values[MAX_VARS];
    int n = parse_list(text, values, MAX_VARS);
    for (int i = 0; i < n; i++) out[i] = (fmi2ValueReference)values[i];
    return n;
}

static void *symbol(Fmu *f, const char *name) {
    void *p = dlsym(f->lib, name);
    if (!p) {
        fprintf(stderr, "host: %s has no %s\n", f->model, name);
        exit(2);
    }
    return p;
}

static void load(Fmu *f) {
    char path[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", f->dir, f->model);
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) {
        fprintf(stderr, "host: dlopen %s failed: %s\n", path, dlerror());
        exit(2);
    }
    f->instantiate = (fmi2InstantiateTYPE *)symbol(f, "fmi2Instantiate");
    f->free_instance = (fmi2FreeInstanceTYPE *)symbol(f, "fmi2FreeInstance");
    f->setup = (fmi2SetupExperimentTYPE *)symbol(f, "fmi2SetupExperiment");
    f->enter = (fmi2EnterInitializationModeTYPE *)symbol(f, "fmi2EnterInitializationMode");
    f->exit_init = (fmi2ExitInitializationModeTYPE *)symbol(f, "fmi2ExitInitializationMode");
    f->set_real = (fmi2SetRealTYPE *)symbol(f, "fmi2SetReal");
    f->get_real = (fmi2GetRealTYPE *)symbol(f, "fmi2GetReal");
    f->do_step = (fmi2DoStepTYPE *)symbol(f, "fmi2DoStep");
    f->terminate = (fmi2TerminateTYPE *)symbol(f, "fmi2Terminate");
}

static int check(fmi2Status status, const char *what, const char *label) {
    if (status > fmi2Warning) {
        fprintf(stderr, "host: %s of %s returned %d\n", what, label, (int)status);
        return 0;
    }
    return 1;
}

int main(int argc, char **argv) {
    int instances = 1, do_free = 1, do_unload = 1, bad = 0, n_fmus = 0, failed = 0;
    fmi2ValueReference bad_vr = 0;
    Fmu fmus[MAX_FMUS];
    memset(fmus, 0, sizeof fmus);
    int i = 1;
    for (; i < argc && !strncmp(argv[i], "--", 2); i++) {
        if (!strcmp(argv[i], "--instances") && i + 1 < argc) instances = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--no-free")) do_free = do_unload = 0;
        else if (!strcmp(argv[i], "--no-unload")) do_unload = 0;
        else if (!strcmp(argv[i], "--bad-vr") && i + 1 < argc) bad = 1, bad_vr = (fmi2ValueReference)atol(argv[++i]);
        else { fprintf(stderr, "host: unknown option %s\n", argv[i]); return 2; }
    }
    if (instances < 1 || instances > MAX_INSTANCES || (argc - i) % 8 != 0 || argc == i) {
        fprintf(stderr, "usage: fmi_host [options] DIR MODEL GUID H STEPS IN_VRS IN_VALUES OUT_VRS ...\n");
        return 2;
    }
    for (; i < argc && n_fmus < MAX_FMUS; i += 8, n_fmus++) {
        Fmu *f = &fmus[n_fmus];
        f->dir = argv[i]; f->model = argv[i + 1]; f->guid = argv[i + 2];
        f->h = strtod(argv[i + 3], NULL); f->steps = atoi(argv[i + 4]);
        f->n_in = parse_vrs(argv[i + 5], f->in_vrs);
        if (parse_list(argv[i + 6], f->in_values, MAX_VARS) != f->n_in) { fprintf(stderr, "host: IN_VALUES\n"); return 2; }
        f->n_out = parse_vrs(argv[i + 7], f->out_vrs);
        load(f);
    }
    int max_steps = 0;
    for (int k = 0; k < n_fmus; k++) {
        Fmu *f = &fmus[k];
        char uri[4200];
        snprintf(uri, sizeof uri, "file://%s/resources", f->dir);
        if (f->steps > max_steps) max_steps = f->steps;
        for (int j = 0; j < instances; j++) {
            char label[64];
            snprintf(label, sizeof label, "%d.%d", k, j);
            f->c[j] = f->instantiate(label, fmi2CoSimulation, f->guid, uri, &callbacks, fmi2False, fmi2True);
            if (!f->c[j]) { printf("instantiate-null %s\n", label); continue; }
            failed |= !check(f->setup(f->c[j], fmi2False, 0.0, 0.0, fmi2False, 0.0), "setup", label);
            failed |= !check(f->enter(f->c[j]), "enter", label);
            failed |= !check(f->exit_init(f->c[j]), "exit", label);
            if (bad) {
                double value;
                printf("bad-vr-status %s %d\n", label, (int)f->get_real(f->c[j], &bad_vr, 1, &value));
                f->free_instance(f->c[j]);
                f->c[j] = NULL;
            }
        }
    }
    for (int n = 0; n < max_steps && !failed; n++) {
        for (int k = 0; k < n_fmus; k++) {
            Fmu *f = &fmus[k];
            for (int j = 0; j < instances && n < f->steps; j++) {
                if (!f->c[j]) continue;
                failed |= !check(f->set_real(f->c[j], f->in_vrs, (size_t)f->n_in, f->in_values), "setReal", f->model);
                failed |= !check(f->do_step(f->c[j], n * f->h, f->h, fmi2True), "doStep", f->model);
            }
        }
    }
    for (int k = 0; k < n_fmus; k++) {
        Fmu *f = &fmus[k];
        for (int j = 0; j < instances; j++) {
            if (!f->c[j]) continue;
            double out[MAX_VARS];
            if (check(f->get_real(f->c[j], f->out_vrs, (size_t)f->n_out, out), "getReal", f->model)) {
                printf("outputs %d.%d", k, j);
                for (int v = 0; v < f->n_out; v++) printf(" %.17g", out[v]);
                printf("\n");
            } else {
                failed = 1;
            }
            if (do_free) {
                failed |= !check(f->terminate(f->c[j]), "terminate", f->model);
                f->free_instance(f->c[j]);
            }
        }
        if (do_unload) dlclose(f->lib);
    }
    fflush(stdout);
    return failed;
}
