/*
 * coopfmu native loader: the linux64 binary of every coopfmu FMU (binaries/linux64/<model>.so).
 *
 * pythonfmu's own binary (shipped beside this one as <model>_pythonfmu.so) does not link libpython and
 * finalizes the interpreter at process exit, which crashes with pinocchio/scipy/numpy loaded. This small
 * library stands in front of it, so that a host with no Python in it and no environment variables set can
 * use the FMU:
 *
 *   - at the first fmi2Instantiate it loads libpython with RTLD_GLOBAL (so Python's extension modules and
 *     pythonfmu's binary resolve their Python symbols), from the path recorded by `coopfmu build` in
 *     resources/coopfmu_python.cfg or from the environment overrides below;
 *   - it starts the interpreter itself, isolated from the environment, in UTF-8 mode, with the sys.path of
 *     the environment the FMU was built in, and never finalizes it: pythonfmu then finds it initialized and
 *     leaves start-up and shut-down alone, and the process exits without tearing down extension modules;
 *   - inside a process that already runs Python (fmpy, libcosimpy) it uses that interpreter and changes
 *     nothing;
 *   - it forwards every FMI call to pythonfmu's binary, and after an fmi2Fatal it never calls pythonfmu's
 *     fmi2FreeInstance on that instance (which crashes there); FMI 2.0 allows only fmi2FreeInstance after
 *     fmi2Fatal, so every other call then returns fmi2Fatal;
 *   - when something is missing, fmi2Instantiate logs what and how to fix it and returns NULL.
 *
 * Environment overrides (for a machine other than the build machine):
 *   COOPFMU_LIBPYTHON   path of the libpython shared library to load
 *   COOPFMU_PYTHON_HOME prefix of that Python (sys.base_prefix); recorded paths under the recorded prefix
 *                       move with it
 *   COOPFMU_PYTHONPATH  ':'-separated sys.path replacing the recorded one
 *
 * It calls Python only through dlsym, so it links nothing but libc and loads in hosts that bind symbols
 * immediately (RTLD_NOW). Python.h is used for the PyConfig types of the Python it was built for.
 */
#define _GNU_SOURCE
#include <Python.h>

#include <dlfcn.h>
#include <errno.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "fmi2Functions.h"

#define CFG_NAME "coopfmu_python.cfg"
#define MAX_LIST 64
#define MSG_LEN 4096
#define STR2(x) #x
#define STR(x) STR2(x)
#define PY_MAJOR_MINOR STR(PY_MAJOR_VERSION) "." STR(PY_MINOR_VERSION) /* the Python of Python.h */

/* --- messages ---------------------------------------------------------------------------------------- */
typedef struct {
    const fmi2CallbackFunctions *functions;
    const char *instance_name;
} Log;

static void log_to(const Log *log, fmi2Status status, const char *fmt, ...) {
    char msg[MSG_LEN];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    const char *category = status >= fmi2Error ? "logStatusError" : "logAll";
    if (log && log->functions && log->functions->logger) {
        /* the message is passed as an argument so that a '%' in a path is never read as a format */
        log->functions->logger(log->functions->componentEnvironment, log->instance_name, status, category,
                               "%s", msg);
    } else {
        fprintf(stderr, "coopfmu FMU %s: %s\n", log && log->instance_name ? log->instance_name : "", msg);
    }
}

/* --- the recorded environment ------------------------------------------------------------------------ */
typedef struct {
    char python_version[16];
    char libpython[1024];
    char home[1024];
    char executable[1024];
    char *paths[MAX_LIST];
    int n_paths;
    char *requires[MAX_LIST];
    int n_requires;
} PythonCfg;

static void cfg_free(PythonCfg *cfg) {
    for (int i = 0; i < cfg->n_paths; i++) free(cfg->paths[i]);
    for (int i = 0; i < cfg->n_requires; i++) free(cfg->requires[i]);
    cfg->n_paths = cfg->n_requires = 0;
}

static void copy_field(char *dst, size_t size, const char *src) {
    snprintf(dst, size, "%s", src);
}

static int cfg_read(const char *path, PythonCfg *cfg, char *why, size_t why_len) {
    FILE *f = fopen(path, "r");
    if (!f) {
        snprintf(why, why_len, "cannot read %s (%s): the FMU was not built by coopfmu build, or its "
                 "resources folder is incomplete", path, strerror(errno));
        return 0;
    }
    char line[4096];
    while (fgets(line, sizeof line, f)) {
        line[strcspn(line, "\r\n")] = '\0';
        char *eq = strchr(line, '=');
        if (line[0] == '#' || !eq) continue;
        *eq = '\0';
        const char *key = line, *value = eq + 1;
        if (!strcmp(key, "python_version")) copy_field(cfg->python_version, sizeof cfg->python_version, value);
        else if (!strcmp(key, "libpython")) copy_field(cfg->libpython, sizeof cfg->libpython, value);
        else if (!strcmp(key, "home")) copy_field(cfg->home, sizeof cfg->home, value);
        else if (!strcmp(key, "executable")) copy_field(cfg->executable, sizeof cfg->executable, value);
        else if (!strcmp(key, "path") && cfg->n_paths < MAX_LIST) cfg->paths[cfg->n_paths++] = strdup(value);
        else if (!strcmp(key, "require") && cfg->n_requires < MAX_LIST)
            cfg->requires[cfg->n_requires++] = strdup(value);
    }
    fclose(f);
    if (!cfg->libpython[0] || !cfg->home[0] || !cfg->python_version[0]) {
        snprintf(why, why_len, "%s lacks libpython=, home= or python_version=: rebuild the FMU with "
                 "coopfmu build", path);
        return 0;
    }
    return 1;
}

/* A recorded path under the recorded prefix moves with COOPFMU_PYTHON_HOME. */
static char *moved_path(const char *path, const char *old_home, const char *new_home) {
    size_t n = strlen(old_home);
    char *out;
    if (strncmp(path, old_home, n) == 0 && (path[n] == '/' || path[n] == '\0')) {
        out = malloc(strlen(new_home) + strlen(path + n) + 1);
        if (out) sprintf(out, "%s%s", new_home, path + n);
    } else {
        out = strdup(path);
    }
    return out;
}

static void cfg_apply_environment(PythonCfg *cfg) {
    const char *home = getenv("COOPFMU_PYTHON_HOME");
    const char *lib = getenv("COOPFMU_LIBPYTHON");
    const char *pythonpath = getenv("COOPFMU_PYTHONPATH");
    if (home && *home) {
        char *moved = moved_path(cfg->libpython, cfg->home, home);
        for (int i = 0; i < cfg->n_paths; i++) {
            char *p = moved_path(cfg->paths[i], cfg->home, home);
            free(cfg->paths[i]);
            cfg->paths[i] = p;
        }
        char *exe = moved_path(cfg->executable, cfg->home, home);
        if (moved) copy_field(cfg->libpython, sizeof cfg->libpython, moved);
        if (exe) copy_field(cfg->executable, sizeof cfg->executable, exe);
        free(moved);
        free(exe);
        copy_field(cfg->home, sizeof cfg->home, home);
    }
    if (lib && *lib) copy_field(cfg->libpython, sizeof cfg->libpython, lib);
    if (pythonpath) {
        for (int i = 0; i < cfg->n_paths; i++) free(cfg->paths[i]);
        cfg->n_paths = 0;
        char *copy = strdup(pythonpath), *save = NULL;
        for (char *p = strtok_r(copy, ":", &save); p && cfg->n_paths < MAX_LIST; p = strtok_r(NULL, ":", &save))
            cfg->paths[cfg->n_paths++] = strdup(p);
        free(copy);
    }
}

static int is_file(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

/* The standard library must be on the path, or Py_InitializeFromConfig fails half-way (and cannot be retried). */
static int stdlib_on_path(const PythonCfg *cfg) {
    char probe[2048];
    for (int i = 0; i < cfg->n_paths; i++) {
        snprintf(probe, sizeof probe, "%s/encodings/__init__.py", cfg->paths[i]);
        if (is_file(probe)) return 1;
    }
    return 0;
}

/* --- the interpreter ------------------------------------------------------------------------------------ */
typedef struct {
    int (*IsInitialized)(void);
    const char *(*GetVersion)(void);
    void (*PreConfig_InitIsolatedConfig)(PyPreConfig *);
    PyStatus (*PreInitialize)(const PyPreConfig *);
    void (*Config_InitIsolatedConfig)(PyConfig *);
    PyStatus (*Config_SetBytesString)(PyConfig *, wchar_t **, const char *);
    PyStatus (*WideStringList_Append)(PyWideStringList *, const wchar_t *);
    wchar_t *(*DecodeLocale)(const char *, size_t *);
    void (*Mem_RawFree)(void *);
    PyStatus (*InitializeFromConfig)(const PyConfig *);
    void (*Config_Clear)(PyConfig *);
    int (*Status_Exception)(PyStatus);
    PyThreadState *(*Eval_SaveThread)(void);
    PyGILState_STATE (*GILState_Ensure)(void);
    void (*GILState_Release)(PyGILState_STATE);
    int (*Run_SimpleString)(const char *);
    PyObject *(*Sys_GetObject)(const char *);
    const char *(*Unicode_AsUTF8)(PyObject *);
} PythonApi;

static int resolve_api(void *lib, PythonApi *api, char *why, size_t why_len) {
#define RESOLVE(field, name)                                                                            \
    do {                                                                                                  \
        *(void **)(&api->field) = dlsym(lib, name);                                                       \
        if (!api->field) {                                                                                \
            snprintf(why, why_len, "the Python library has no symbol %s: it is not CPython %s", name,      \
                     PY_MAJOR_MINOR);                                                                     \
            return 0;                                                                                     \
        }                                                                                                 \
    } while (0)
    RESOLVE(IsInitialized, "Py_IsInitialized");
    RESOLVE(GetVersion, "Py_GetVersion");
    RESOLVE(PreConfig_InitIsolatedConfig, "PyPreConfig_InitIsolatedConfig");
    RESOLVE(PreInitialize, "Py_PreInitialize");
    RESOLVE(Config_InitIsolatedConfig, "PyConfig_InitIsolatedConfig");
    RESOLVE(Config_SetBytesString, "PyConfig_SetBytesString");
    RESOLVE(WideStringList_Append, "PyWideStringList_Append");
    RESOLVE(DecodeLocale, "Py_DecodeLocale");
    RESOLVE(Mem_RawFree, "PyMem_RawFree");
    RESOLVE(InitializeFromConfig, "Py_InitializeFromConfig");
    RESOLVE(Config_Clear, "PyConfig_Clear");
    RESOLVE(Status_Exception, "PyStatus_Exception");
    RESOLVE(Eval_SaveThread, "PyEval_SaveThread");
    RESOLVE(GILState_Ensure, "PyGILState_Ensure");
    RESOLVE(GILState_Release, "PyGILState_Release");
    RESOLVE(Run_SimpleString, "PyRun_SimpleString");
    RESOLVE(Sys_GetObject, "PySys_GetObject");
    RESOLVE(Unicode_AsUTF8, "PyUnicode_AsUTF8");
#undef RESOLVE
    return 1;
}

static int start_interpreter(const PythonApi *api, const PythonCfg *cfg, char *why, size_t why_len) {
    PyPreConfig pre;
    api->PreConfig_InitIsolatedConfig(&pre);
    pre.utf8_mode = 1; /* files and paths are UTF-8 whatever the host's locale (none under env -i) */
    PyStatus status = api->PreInitialize(&pre);
    if (api->Status_Exception(status)) {
        snprintf(why, why_len, "Python pre-initialization failed: %s", status.err_msg ? status.err_msg : "?");
        return 0;
    }
    PyConfig config;
    api->Config_InitIsolatedConfig(&config);
    config.install_signal_handlers = 0; /* the host owns SIGINT */
    config.site_import = 1;              /* .pth files of the recorded site-packages (e.g. pin's cmeel prefix) */
    status = api->Config_SetBytesString(&config, &config.home, cfg->home);
    if (!api->Status_Exception(status) && cfg->executable[0])
        status = api->Config_SetBytesString(&config, &config.executable, cfg->executable);
    config.module_search_paths_set = 1;
    for (int i = 0; i < cfg->n_paths && !api->Status_Exception(status); i++) {
        wchar_t *wide = api->DecodeLocale(cfg->paths[i], NULL);
        if (!wide) {
            snprintf(why, why_len, "cannot decode the path %s", cfg->paths[i]);
            api->Config_Clear(&config);
            return 0;
        }
        status = api->WideStringList_Append(&config.module_search_paths, wide);
        api->Mem_RawFree(wide);
    }
    if (!api->Status_Exception(status)) status = api->InitializeFromConfig(&config);
    api->Config_Clear(&config);
    if (api->Status_Exception(status)) {
        snprintf(why, why_len, "Python %s at %s failed to start (%s: %s)", cfg->python_version, cfg->home,
                 status.func ? status.func : "?", status.err_msg ? status.err_msg : "?");
        return 0;
    }
    api->Eval_SaveThread(); /* release the GIL: pythonfmu takes it with PyGILState_Ensure on every call */
    return 1;
}

/* Report the required modules the interpreter cannot find (empty when all are there). */
static void find_missing_modules(const PythonApi *api, const PythonCfg *cfg, char *why, size_t why_len) {
    char code[8192];
    size_t n = (size_t)snprintf(code, sizeof code,
                                "import sys, importlib\n"
                                "def _coopfmu_missing(names):\n"
                                "    out = []\n"
                                "    for name in names:\n"
                                "        try:\n"
                                "            importlib.import_module(name)\n"
                                "        except BaseException as exc:\n"
                                "            out.append(f'{name} ({type(exc).__name__}: {exc})')\n"
                                "    return '; '.join(out)\n"
                                "sys._coopfmu_missing = _coopfmu_missing([");
    for (int i = 0; i < cfg->n_requires && n < sizeof code; i++)
        n += (size_t)snprintf(code + n, sizeof code - n, "'%s', ", cfg->requires[i]);
    if (n < sizeof code) snprintf(code + n, sizeof code - n, "])\ndel _coopfmu_missing\n");
    PyGILState_STATE gil = api->GILState_Ensure();
    why[0] = '\0';
    if (api->Run_SimpleString(code) != 0) {
        snprintf(why, why_len, "the module check failed in Python (see stderr)");
    } else {
        PyObject *missing = api->Sys_GetObject("_coopfmu_missing");
        const char *text = missing ? api->Unicode_AsUTF8(missing) : NULL;
        if (text && *text)
            snprintf(why, why_len, "the Python at %s cannot import: %s. Install them into that Python, or set "
                     "COOPFMU_PYTHONPATH to a ':'-separated sys.path that holds them (the FMU records the "
                     "build environment's path in resources/" CFG_NAME ")", cfg->home, text);
    }
    api->GILState_Release(gil);
}

/* --- pythonfmu's binary ---------------------------------------------------------------------------------- */
typedef struct {
    fmi2SetDebugLoggingTYPE *SetDebugLogging;
    fmi2InstantiateTYPE *Instantiate;
    fmi2FreeInstanceTYPE *FreeInstance;
    fmi2SetupExperimentTYPE *SetupExperiment;
    fmi2EnterInitializationModeTYPE *EnterInitializationMode;
    fmi2ExitInitializationModeTYPE *ExitInitializationMode;
    fmi2TerminateTYPE *Terminate;
    fmi2ResetTYPE *Reset;
    fmi2GetRealTYPE *GetReal;
    fmi2GetIntegerTYPE *GetInteger;
    fmi2GetBooleanTYPE *GetBoolean;
    fmi2GetStringTYPE *GetString;
    fmi2SetRealTYPE *SetReal;
    fmi2SetIntegerTYPE *SetInteger;
    fmi2SetBooleanTYPE *SetBoolean;
    fmi2SetStringTYPE *SetString;
    fmi2GetFMUstateTYPE *GetFMUstate;
    fmi2SetFMUstateTYPE *SetFMUstate;
    fmi2FreeFMUstateTYPE *FreeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *SerializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *SerializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *DeSerializeFMUstate;
    fmi2GetDirectionalDerivativeTYPE *GetDirectionalDerivative;
    fmi2SetRealInputDerivativesTYPE *SetRealInputDerivatives;
    fmi2GetRealOutputDerivativesTYPE *GetRealOutputDerivatives;
    fmi2DoStepTYPE *DoStep;
    fmi2CancelStepTYPE *CancelStep;
    fmi2GetStatusTYPE *GetStatus;
    fmi2GetRealStatusTYPE *GetRealStatus;
    fmi2GetIntegerStatusTYPE *GetIntegerStatus;
    fmi2GetBooleanStatusTYPE *GetBooleanStatus;
    fmi2GetStringStatusTYPE *GetStringStatus;
} Inner;

static int resolve_inner(void *lib, Inner *in, const char *path, char *why, size_t why_len) {
#define INNER(field)                                                                                      \
    do {                                                                                                  \
        *(void **)(&in->field) = dlsym(lib, "fmi2" #field);                                               \
        if (!in->field) {                                                                                 \
            snprintf(why, why_len, "%s exports no fmi2" #field, path);                                    \
            return 0;                                                                                     \
        }                                                                                                 \
    } while (0)
    INNER(SetDebugLogging); INNER(Instantiate); INNER(FreeInstance); INNER(SetupExperiment);
    INNER(EnterInitializationMode); INNER(ExitInitializationMode); INNER(Terminate); INNER(Reset);
    INNER(GetReal); INNER(GetInteger); INNER(GetBoolean); INNER(GetString);
    INNER(SetReal); INNER(SetInteger); INNER(SetBoolean); INNER(SetString);
    INNER(GetFMUstate); INNER(SetFMUstate); INNER(FreeFMUstate); INNER(SerializedFMUstateSize);
    INNER(SerializeFMUstate); INNER(DeSerializeFMUstate); INNER(GetDirectionalDerivative);
    INNER(SetRealInputDerivatives); INNER(GetRealOutputDerivatives); INNER(DoStep); INNER(CancelStep);
    INNER(GetStatus); INNER(GetRealStatus); INNER(GetIntegerStatus); INNER(GetBooleanStatus);
    INNER(GetStringStatus);
#undef INNER
    return 1;
}

/* The inner binary sits beside this library: <dir>/<model>.so -> <dir>/<model>_pythonfmu.so */
static int inner_path(char *out, size_t size, char *why, size_t why_len) {
    Dl_info info;
    if (!dladdr((void *)&inner_path, &info) || !info.dli_fname) {
        snprintf(why, why_len, "cannot find the path of the FMU's own binary (dladdr failed)");
        return 0;
    }
    const char *self = info.dli_fname;
    size_t n = strlen(self);
    if (n < 3 || strcmp(self + n - 3, ".so") != 0 || n + 16 > size) {
        snprintf(why, why_len, "unexpected FMU binary name %s", self);
        return 0;
    }
    snprintf(out, size, "%.*s_pythonfmu.so", (int)(n - 3), self);
    return 1;
}

/* --- process-wide state ---------------------------------------------------------------------------------- */
static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;
static int g_ready = 0;                /* Python running and pythonfmu's binary loaded */
static char g_broken[MSG_LEN] = "";    /* a start-up failure that cannot be retried */
static Inner g_inner;

/* "file:///a%20b/resources" -> "/a b/resources" */
static int resources_path(const char *uri, char *out, size_t size) {
    if (!uri) return 0;
    if (!strncmp(uri, "file://", 7)) {
        uri += 7;
        if (!strncmp(uri, "localhost/", 10)) uri += 9;
    }
    size_t j = 0;
    for (size_t i = 0; uri[i] && j + 1 < size; i++) {
        if (uri[i] == '%' && uri[i + 1] && uri[i + 2]) {
            char hex[3] = {uri[i + 1], uri[i + 2], 0};
            out[j++] = (char)strtol(hex, NULL, 16);
            i += 2;
        } else {
            out[j++] = uri[i];
        }
    }
    out[j] = '\0';
    while (j > 1 && out[j - 1] == '/') out[--j] = '\0';
    return j > 0;
}

static int python_in_process(void) {
    int (*initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    return initialized && initialized();
}

static int load_python(const char *resources, char *why, size_t why_len) {
    char cfg_file[2048];
    snprintf(cfg_file, sizeof cfg_file, "%s/%s", resources, CFG_NAME);
    PythonCfg cfg;
    memset(&cfg, 0, sizeof cfg);
    int ok = cfg_read(cfg_file, &cfg, why, why_len);
    if (ok) {
        cfg_apply_environment(&cfg);
        ok = 0;
        void *lib = dlopen(cfg.libpython, RTLD_NOW | RTLD_GLOBAL);
        PythonApi api;
        if (!lib) {
            char modules[512] = "";
            for (int i = 0; i < cfg.n_requires; i++)
                snprintf(modules + strlen(modules), sizeof modules - strlen(modules), "%s%s", i ? ", " : "",
                         cfg.requires[i]);
            snprintf(why, why_len, "cannot load the Python library %s (%s). This FMU runs in Python %s with "
                     "the modules %s; install that Python, or set COOPFMU_LIBPYTHON to its libpython and "
                     "COOPFMU_PYTHON_HOME to its prefix", cfg.libpython, dlerror(), cfg.python_version, modules);
        } else if (resolve_api(lib, &api, why, why_len)) {
            const char *version = api.GetVersion();
            size_t vlen = strlen(cfg.python_version);
            if (strncmp(version, cfg.python_version, vlen) != 0 || (version[vlen] != '.' && version[vlen] != ' ')
                || strcmp(cfg.python_version, PY_MAJOR_MINOR) != 0) {
                snprintf(why, why_len, "%s is Python %.20s, but this FMU was built for Python %s: set "
                         "COOPFMU_LIBPYTHON to a libpython of Python %s", cfg.libpython, version,
                         cfg.python_version, cfg.python_version);
            } else if (api.IsInitialized()) {
                ok = 1; /* started by someone else in the meantime */
            } else if (!stdlib_on_path(&cfg)) {
                snprintf(why, why_len, "no folder of the Python path holds the standard library "
                         "(encodings/): the recorded path does not exist here; set COOPFMU_PYTHON_HOME to the "
                         "prefix of Python %s or COOPFMU_PYTHONPATH to its sys.path", cfg.python_version);
            } else if (!start_interpreter(&api, &cfg, why, why_len)) {
                snprintf(g_broken, sizeof g_broken, "%s", why);
            } else {
                find_missing_modules(&api, &cfg, why, why_len);
                ok = why[0] == '\0';
            }
        }
    }
    cfg_free(&cfg);
    return ok;
}

/* Python running, pythonfmu's binary loaded and resolved; on failure `why` says what is missing. */
static int ensure_ready(const char *resource_uri, char *why, size_t why_len) {
    int ok = 0;
    char resources[2048];
    pthread_mutex_lock(&g_lock);
    if (g_ready) {
        ok = 1;
    } else if (g_broken[0]) {
        snprintf(why, why_len, "%s", g_broken);
    } else if (!resources_path(resource_uri, resources, sizeof resources)) {
        snprintf(why, why_len, "fmuResourceLocation is missing or not a file URI: %s",
                 resource_uri ? resource_uri : "(null)");
    } else if (python_in_process() || load_python(resources, why, why_len)) {
        char path[2048];
        if (inner_path(path, sizeof path, why, why_len)) {
            void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
            if (!lib)
                snprintf(why, why_len, "cannot load pythonfmu's binary %s: %s", path, dlerror());
            else
                ok = g_ready = resolve_inner(lib, &g_inner, path, why, why_len);
        }
    }
    pthread_mutex_unlock(&g_lock);
    return ok;
}

/* --- the FMI 2.0 API --------------------------------------------------------------------------------------- */
typedef struct {
    fmi2Component inner;
    int fatal;
    Log log;
    char name[256];
} Instance;

static int g_any_fatal = 0; /* FMI 2.0: after fmi2Fatal only fmi2FreeInstance may be called, on any instance */

static fmi2Status track(Instance *instance, fmi2Status status) {
    if (status == fmi2Fatal) {
        instance->fatal = 1;
        g_any_fatal = 1;
    }
    return status;
}

/* The instance behind c, or NULL (logged) when the call is refused after an fmi2Fatal. */
static Instance *usable(fmi2Component c, const char *call) {
    Instance *in = (Instance *)c;
    if (in && g_any_fatal) {
        log_to(&in->log, fmi2Fatal, "%s refused: an instance of this FMU returned fmi2Fatal; only "
               "fmi2FreeInstance may be called now", call);
        return NULL;
    }
    return in;
}

#define FORWARD(call, ...)                                                                                \
    do {                                                                                                  \
        Instance *in = usable(c, "fmi2" #call);                                                           \
        if (!in) return c ? fmi2Fatal : fmi2Error;                                                        \
        return track(in, g_inner.call(in->inner, ##__VA_ARGS__));                                         \
    } while (0)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Log log = {functions, instanceName};
    char why[MSG_LEN];
    if (!ensure_ready(fmuResourceLocation, why, sizeof why)) {
        log_to(&log, fmi2Error, "fmi2Instantiate: %s", why);
        return NULL;
    }
    Instance *in = calloc(1, sizeof *in);
    if (!in) {
        log_to(&log, fmi2Error, "fmi2Instantiate: out of memory");
        return NULL;
    }
    in->inner = g_inner.Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, functions, visible,
                                    loggingOn);
    if (!in->inner) {
        free(in); /* pythonfmu logged why */
        return NULL;
    }
    snprintf(in->name, sizeof in->name, "%s", instanceName ? instanceName : "");
    in->log.functions = functions;
    in->log.instance_name = in->name;
    return in;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *in = (Instance *)c;
    if (!in) return;
    /* pythonfmu's fmi2FreeInstance crashes after its fmi2Fatal: leave that instance to the process exit */
    if (!in->fatal) g_inner.FreeInstance(in->inner);
    free(in);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    FORWARD(SetDebugLogging, loggingOn, nCategories, categories);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    FORWARD(SetupExperiment, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { FORWARD(EnterInitializationMode); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { FORWARD(ExitInitializationMode); }
fmi2Status fmi2Terminate(fmi2Component c) { FORWARD(Terminate); }
fmi2Status fmi2Reset(fmi2Component c) { FORWARD(Reset); }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    FORWARD(GetReal, vr, nvr, value);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    FORWARD(GetInteger, vr, nvr, value);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    FORWARD(GetBoolean, vr, nvr, value);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    FORWARD(GetString, vr, nvr, value);
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    FORWARD(SetReal, vr, nvr, value);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    FORWARD(SetInteger, vr, nvr, value);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    FORWARD(SetBoolean, vr, nvr, value);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    FORWARD(SetString, vr, nvr, value);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) { FORWARD(GetFMUstate, state); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) { FORWARD(SetFMUstate, state); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) { FORWARD(FreeFMUstate, state); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    FORWARD(SerializedFMUstateSize, state, size);
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    FORWARD(SerializeFMUstate, state, bytes, size);
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    FORWARD(DeSerializeFMUstate, bytes, size, state);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[], size_t nUnknown,
                                        const fmi2ValueReference vKnown[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    FORWARD(GetDirectionalDerivative, vUnknown, nUnknown, vKnown, nKnown, dvKnown, dvUnknown);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    FORWARD(SetRealInputDerivatives, vr, nvr, order, value);
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    FORWARD(GetRealOutputDerivatives, vr, nvr, order, value);
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    FORWARD(DoStep, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint);
}
fmi2Status fmi2CancelStep(fmi2Component c) { FORWARD(CancelStep); }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) { FORWARD(GetStatus, s, value); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    FORWARD(GetRealStatus, s, value);
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    FORWARD(GetIntegerStatus, s, value);
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    FORWARD(GetBooleanStatus, s, value);
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    FORWARD(GetStringStatus, s, value);
}
