/*
 * The interpreter behind coopfmu's FMI 2.0 binary (see coopfmu_python.h and coopfmu_fmi2.c).
 *
 *   - At the first fmi2Instantiate of a process with no Python in it, libpython is loaded with RTLD_GLOBAL (so
 *     Python's extension modules resolve their symbols), from the path `coopfmu build` recorded in
 *     resources/coopfmu_python.cfg or from the environment overrides below, and the interpreter is started
 *     isolated from the environment, in UTF-8 mode, without signal handlers, with the recorded sys.path. It is
 *     never finalized: the process exits without tearing down extension modules (numpy, scipy, Pinocchio crash
 *     when torn down from a library destructor).
 *   - Inside a process that already runs Python (fmpy, libcosimpy) that interpreter is used and nothing changes.
 *   - When something is missing, the caller gets a sentence saying what and how to fix it.
 *
 * Environment overrides (for a machine other than the build machine):
 *   COOPFMU_LIBPYTHON   path of the libpython shared library to load
 *   COOPFMU_PYTHON_HOME prefix of that Python (sys.base_prefix); recorded paths under the recorded prefix
 *                       move with it
 *   COOPFMU_PYTHONPATH  ':'-separated sys.path replacing the recorded one
 */
#define _GNU_SOURCE
#include "coopfmu_python.h"

#include <dlfcn.h>
#include <errno.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#define CFG_NAME "coopfmu_python.cfg"
#define MAX_LIST 64
#define MSG_LEN 4096
#define STR2(x) #x
#define STR(x) STR2(x)
#define PY_MAJOR_MINOR STR(PY_MAJOR_VERSION) "." STR(PY_MINOR_VERSION) /* the Python of Python.h */

PyApi py;

/* --- process-wide ------------------------------------------------------------------------------------------ */
static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;
static int g_ready = 0;             /* Python running and `py` resolved */
static char g_broken[MSG_LEN] = ""; /* a start-up failure that cannot be retried */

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


/* --- the Python C API, by name ------------------------------------------------------------------------------ */
static int resolve_api(void *lib, PyApi *api, char *why, size_t why_len) {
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
    RESOLVE(IncRef, "Py_IncRef");
    RESOLVE(DecRef, "Py_DecRef");
    RESOLVE(Import_ImportModule, "PyImport_ImportModule");
    RESOLVE(Object_GetAttrString, "PyObject_GetAttrString");
    RESOLVE(Object_CallFunction, "PyObject_CallFunction");
    RESOLVE(Object_CallObject, "PyObject_CallObject");
    RESOLVE(Object_Vectorcall, "PyObject_Vectorcall");
    RESOLVE(VaBuildValue, "Py_VaBuildValue");
    RESOLVE(Object_Str, "PyObject_Str");
    RESOLVE(Long_AsLong, "PyLong_AsLong");
    RESOLVE(Long_FromUnsignedLong, "PyLong_FromUnsignedLong");
    RESOLVE(Long_FromLong, "PyLong_FromLong");
    RESOLVE(Float_FromDouble, "PyFloat_FromDouble");
    RESOLVE(Float_AsDouble, "PyFloat_AsDouble");
    RESOLVE(Object_IsTrue, "PyObject_IsTrue");
    RESOLVE(Bytes_AsStringAndSize, "PyBytes_AsStringAndSize");
    RESOLVE(Bytes_FromStringAndSize, "PyBytes_FromStringAndSize");
    RESOLVE(MemoryView_FromMemory, "PyMemoryView_FromMemory");
    RESOLVE(Unicode_FromString, "PyUnicode_FromString");
    RESOLVE(Unicode_DecodeFSDefault, "PyUnicode_DecodeFSDefault");
    RESOLVE(Unicode_AsUTF8, "PyUnicode_AsUTF8");
    RESOLVE(List_New, "PyList_New");
    RESOLVE(List_SetItem, "PyList_SetItem");
    RESOLVE(List_GetItem, "PyList_GetItem");
    RESOLVE(List_Size, "PyList_Size");
    RESOLVE(List_Insert, "PyList_Insert");
    RESOLVE(Tuple_Size, "PyTuple_Size");
    RESOLVE(Tuple_GetItem, "PyTuple_GetItem");
    RESOLVE(Dict_Size, "PyDict_Size");
    RESOLVE(Sequence_Contains, "PySequence_Contains");
    RESOLVE(Sys_GetObject, "PySys_GetObject");
    RESOLVE(Run_SimpleString, "PyRun_SimpleString");
    RESOLVE(Err_Occurred, "PyErr_Occurred");
    RESOLVE(Err_Fetch, "PyErr_Fetch");
    RESOLVE(Err_NormalizeException, "PyErr_NormalizeException");
    RESOLVE(Err_Clear, "PyErr_Clear");
    RESOLVE(Err_SetInterrupt, "PyErr_SetInterrupt");
    RESOLVE(Exception_SetTraceback, "PyException_SetTraceback");
    RESOLVE(None, "_Py_NoneStruct");
    RESOLVE(List_Type, "PyList_Type");
    RESOLVE(Tuple_Type, "PyTuple_Type");
#undef RESOLVE
    /* renamed in 3.13; a Python without either cannot tell, and the binary then only checks Py_IsInitialized */
    *(void **)(&api->IsFinalizing) = dlsym(lib, "Py_IsFinalizing");
    if (!api->IsFinalizing) *(void **)(&api->IsFinalizing) = dlsym(lib, "_Py_IsFinalizing");
    return 1;
}

/* --- starting the interpreter --------------------------------------------------------------------------- */
static int start_interpreter(const PyApi *api, const PythonCfg *cfg, char *why, size_t why_len) {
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
    api->Eval_SaveThread(); /* release the GIL: every entry takes it with PyGILState_Ensure */
    return 1;
}

/* Report the required modules the interpreter cannot find (empty when all are there). */
static void find_missing_modules(const PyApi *api, const PythonCfg *cfg, char *why, size_t why_len) {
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
        if (!lib) {
            char modules[512] = "";
            for (int i = 0; i < cfg.n_requires; i++)
                snprintf(modules + strlen(modules), sizeof modules - strlen(modules), "%s%s", i ? ", " : "",
                         cfg.requires[i]);
            snprintf(why, why_len, "cannot load the Python library %s (%s). This FMU runs in Python %s with "
                     "the modules %s; install that Python, or set COOPFMU_LIBPYTHON to its libpython and "
                     "COOPFMU_PYTHON_HOME to its prefix", cfg.libpython, dlerror(), cfg.python_version, modules);
        } else if (resolve_api(lib, &py, why, why_len)) {
            const char *version = py.GetVersion();
            size_t vlen = strlen(cfg.python_version);
            if (strncmp(version, cfg.python_version, vlen) != 0 || (version[vlen] != '.' && version[vlen] != ' ')
                || strcmp(cfg.python_version, PY_MAJOR_MINOR) != 0) {
                snprintf(why, why_len, "%s is Python %.20s, but this FMU was built for Python %s: set "
                         "COOPFMU_LIBPYTHON to a libpython of Python %s", cfg.libpython, version,
                         cfg.python_version, cfg.python_version);
            } else if (py.IsInitialized()) {
                ok = 1; /* started by someone else in the meantime */
            } else if (!stdlib_on_path(&cfg)) {
                snprintf(why, why_len, "no folder of the Python path holds the standard library "
                         "(encodings/): the recorded path does not exist here; set COOPFMU_PYTHON_HOME to the "
                         "prefix of Python %s or COOPFMU_PYTHONPATH to its sys.path", cfg.python_version);
            } else if (!start_interpreter(&py, &cfg, why, why_len)) {
                snprintf(g_broken, sizeof g_broken, "%s", why);
            } else {
                find_missing_modules(&py, &cfg, why, why_len);
                ok = why[0] == '\0';
            }
        }
    }
    cfg_free(&cfg);
    return ok;
}



int coopfmu_python_ready(const char *resources, char *why, size_t why_len) {
    int ok = 0;
    pthread_mutex_lock(&g_lock);
    if (g_ready) {
        ok = 1;
    } else if (g_broken[0]) {
        snprintf(why, why_len, "%s", g_broken);
    } else if (python_in_process()) {
        /* the host's interpreter: its symbols are in the global namespace */
        ok = g_ready = resolve_api(RTLD_DEFAULT, &py, why, why_len);
    } else {
        ok = g_ready = load_python(resources, why, why_len);
    }
    pthread_mutex_unlock(&g_lock);
    return ok;
}

int coopfmu_python_usable(void) {
    return g_ready && py.IsInitialized() && !(py.IsFinalizing && py.IsFinalizing());
}

int coopfmu_python_lost(void) { return g_ready && !coopfmu_python_usable(); }

void coopfmu_python_error(char *out, size_t size) {
    PyObject *type = NULL, *value = NULL, *trace = NULL;
    out[0] = '\0';
    if (!py.Err_Occurred()) return;
    py.Err_Fetch(&type, &value, &trace);
    py.Err_NormalizeException(&type, &value, &trace);
    PyObject *name = type ? py.Object_GetAttrString(type, "__name__") : NULL;
    PyObject *text = value ? py.Object_Str(value) : NULL;
    const char *name_s = name ? py.Unicode_AsUTF8(name) : NULL;
    const char *text_s = text ? py.Unicode_AsUTF8(text) : NULL;
    snprintf(out, size, "%s: %s", name_s ? name_s : "exception", text_s ? text_s : "(no message)");
    py.Err_Clear(); /* a failed __name__ or str() above leaves an error of its own */
    if (name) py.DecRef(name);
    if (text) py.DecRef(text);
    if (type) py.DecRef(type);
    if (value) py.DecRef(value);
    if (trace) py.DecRef(trace);
}
