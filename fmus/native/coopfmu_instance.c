/*
 * Instantiation and the calls into Python (fmus/bridge.py): an instance's identity from
 * resources/coopfmu_python.cfg, its variable table from the bridge's layout, its value arrays (shared with
 * Python as memoryviews), and one function through which every call into the bridge goes.
 */
#define _GNU_SOURCE
#include "coopfmu_internal.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MSG_LEN 4096

uint64_t coopfmu_fnv1a(const unsigned char *data, size_t n, uint64_t h) {
    for (size_t i = 0; i < n; i++) {
        h ^= data[i];
        h *= 1099511628211ULL;
    }
    return h;
}

/* --- the FMU's identity: written by coopfmu build into resources/coopfmu_python.cfg ----------------------- */
typedef struct {
    char guid[128], model[256], script[256], bridge[256];
} Identity;

static void copy_field(char *dst, size_t size, const char *src) { snprintf(dst, size, "%s", src); }

static int read_identity(const char *resources, Identity *id, char *why, size_t why_len) {
    char path[4096];
    snprintf(path, sizeof path, "%s/%s", resources, coopfmu_cfg_name());
    FILE *f = fopen(path, "r");
    if (!f) {
        snprintf(why, why_len, "cannot read %.3000s: the FMU was not built by coopfmu build, or fmuResourceLocation "
                 "is not its resources folder", path);
        return 0;
    }
    memset(id, 0, sizeof *id);
    char line[4096];
    while (fgets(line, sizeof line, f)) {
        line[strcspn(line, "\r\n")] = '\0';
        char *eq = strchr(line, '=');
        if (line[0] == '#' || !eq) continue;
        *eq = '\0';
        if (!strcmp(line, "guid")) copy_field(id->guid, sizeof id->guid, eq + 1);
        else if (!strcmp(line, "model")) copy_field(id->model, sizeof id->model, eq + 1);
        else if (!strcmp(line, "script")) copy_field(id->script, sizeof id->script, eq + 1);
        else if (!strcmp(line, "bridge")) copy_field(id->bridge, sizeof id->bridge, eq + 1);
    }
    fclose(f);
    if (!id->guid[0] || !id->model[0] || !id->script[0] || !id->bridge[0]) {
        snprintf(why, why_len, "%.3000s lacks guid=, model=, script= or bridge=: rebuild the FMU with coopfmu build",
                 path);
        return 0;
    }
    return 1;
}

/* "file:///a%20b/resources", "file:/a/resources" or "file://localhost/a" -> "/a b/resources" */
static int resources_path(const char *uri, char *out, size_t size) {
    if (!uri || strncmp(uri, "file:", 5) != 0) return 0;
    uri += 5;
    if (!strncmp(uri, "//localhost/", 12)) uri += 11;
    else if (!strncmp(uri, "///", 3)) uri += 2;
    else if (uri[0] != '/' || uri[1] == '/') return 0;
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

/* --- the variable table (bridge.Bridge.layout) ------------------------------------------------------------ */
static char *take_string(Reader *r, size_t n) {
    const unsigned char *b = rd_take(r, n);
    if (!b || memchr(b, 0, n)) {
        r->ok = 0;
        return NULL;
    }
    char *s = malloc(n + 1);
    if (!s) {
        r->ok = 0;
        return NULL;
    }
    memcpy(s, b, n);
    s[n] = '\0';
    return s;
}

static void *zalloc(size_t n, size_t size) { return calloc(n ? n : 1, size); }

/* Apply the start values (a Reader positioned at them) to the value arrays. */
static int read_start_values(Instance *in, Reader *r) {
    for (uint32_t i = 0; i < in->n_vars && r->ok; i++) {
        Var *v = &in->vars[i];
        switch (v->type) {
        case T_REAL: in->reals[v->slot] = rd_f64(r); break;
        case T_INTEGER: in->ints[v->slot] = (fmi2Integer)(int32_t)rd_le(r, 4); break;
        case T_BOOLEAN: in->bools[v->slot] = rd_le(r, 1) ? fmi2True : fmi2False; break;
        default: {
            char *s = take_string(r, (size_t)rd_le(r, 4));
            if (s) {
                free(in->strings[v->slot]);
                in->strings[v->slot] = s;
            }
        }
        }
    }
    return r->ok;
}

void coopfmu_restore_start_values(Instance *in) {
    Reader r = {in->start_values, in->start_values + in->start_values_size, 1};
    read_start_values(in, &r);
}

static int parse_variables(Instance *in, Reader *r, char *why, size_t why_len) {
    uint32_t max_vr = 0;
    for (uint32_t i = 0; i < in->n_vars && r->ok; i++) {
        Var *v = &in->vars[i];
        v->vr = (fmi2ValueReference)rd_le(r, 4);
        v->type = (uint8_t)rd_le(r, 1);
        v->causality = (uint8_t)rd_le(r, 1);
        v->variability = (uint8_t)rd_le(r, 1);
        v->initial = (uint8_t)rd_le(r, 1);
        v->slot = (uint32_t)rd_le(r, 4);
        v->name = take_string(r, (size_t)rd_le(r, 2));
        if (!r->ok) break;
        if (v->type > T_STRING || v->causality > C_INDEPENDENT || v->variability > V_CONTINUOUS ||
            v->initial > I_CALCULATED || v->vr > 0xFFFFFF) {
            snprintf(why, why_len, "the bridge described variable %u (%s) with codes out of range", i, v->name);
            return 0;
        }
        in->n_slots[v->type] = v->slot + 1 > in->n_slots[v->type] ? v->slot + 1 : in->n_slots[v->type];
        if (v->vr > max_vr) max_vr = v->vr;
        if (v->causality == C_OUTPUT) in->n_outputs++;
    }
    if (!r->ok) {
        snprintf(why, why_len, "the bridge's variable table is truncated");
        return 0;
    }
    in->n_vr = in->n_vars ? max_vr + 1 : 0;
    in->var_of_vr = zalloc(in->n_vr, sizeof *in->var_of_vr);
    in->outputs = zalloc(in->n_outputs, sizeof *in->outputs);
    if (!in->var_of_vr || !in->outputs) {
        snprintf(why, why_len, "out of memory");
        return 0;
    }
    for (uint32_t k = 0; k < in->n_vr; k++) in->var_of_vr[k] = -1;
    uint32_t n_out = 0;
    for (uint32_t i = 0; i < in->n_vars; i++) {
        if (in->var_of_vr[in->vars[i].vr] >= 0) {
            snprintf(why, why_len, "two variables have value reference %u", in->vars[i].vr);
            return 0;
        }
        in->var_of_vr[in->vars[i].vr] = (int32_t)i;
        if (in->vars[i].causality == C_OUTPUT) in->outputs[n_out++] = i;
        in->vars[i].stale = 1;
    }
    return 1;
}

static int parse_dependencies(Instance *in, Reader *r, char *why, size_t why_len) {
    uint32_t n = (uint32_t)rd_le(r, 4);
    for (uint32_t k = 0; k < n && r->ok; k++) {
        uint32_t vr = (uint32_t)rd_le(r, 4);
        int32_t n_deps = (int32_t)rd_le(r, 4);
        if (!r->ok || vr >= in->n_vr || in->var_of_vr[vr] < 0 || in->vars[in->var_of_vr[vr]].causality != C_OUTPUT ||
            n_deps < -1 || n_deps > (int32_t)in->n_vars) {
            snprintf(why, why_len, "the bridge's dependency table names no output at entry %u", k);
            return 0;
        }
        Var *out = &in->vars[in->var_of_vr[vr]];
        out->n_deps = n_deps;
        out->deps = zalloc(n_deps > 0 ? (size_t)n_deps : 0, sizeof *out->deps);
        for (int32_t d = 0; d < n_deps && r->ok; d++) {
            uint32_t dep = (uint32_t)rd_le(r, 4);
            if (dep >= in->n_vr || in->var_of_vr[dep] < 0 || in->vars[in->var_of_vr[dep]].causality != C_INPUT) {
                snprintf(why, why_len, "output %s depends on value reference %u, which is not an input", out->name,
                         dep);
                return 0;
            }
            out->deps[d] = (uint32_t)in->var_of_vr[dep];
        }
    }
    in->eager = (int)rd_le(r, 1);
    if (!r->ok || r->p != r->end) {
        snprintf(why, why_len, "the bridge's dependency table is truncated or too long");
        return 0;
    }
    /* each input: the outputs to mark stale when it is set */
    for (uint32_t i = 0; i < in->n_vars; i++) {
        Var *v = &in->vars[i];
        if (v->causality != C_INPUT) continue;
        v->dependents = zalloc(in->n_outputs, sizeof *v->dependents);
        for (uint32_t k = 0; k < in->n_outputs && v->dependents; k++) {
            Var *out = &in->vars[in->outputs[k]];
            int depends = out->n_deps < 0;
            for (int32_t d = 0; d < out->n_deps && !depends; d++) depends = out->deps[d] == i;
            if (depends) v->dependents[v->n_dependents++] = in->outputs[k];
        }
    }
    return 1;
}

static int parse_layout(Instance *in, const unsigned char *data, size_t size, char *why, size_t why_len) {
    Reader r = {data, data + size, 1};
    const unsigned char *magic = rd_take(&r, 4);
    if (!magic || memcmp(magic, "CFL1", 4) != 0) {
        snprintf(why, why_len, "the bridge answered with no variable table (CFL1)");
        return 0;
    }
    in->n_vars = (uint32_t)rd_le(&r, 4);
    if (!r.ok || in->n_vars > size / 14) {
        snprintf(why, why_len, "the bridge's variable table claims %u variables in %zu bytes", in->n_vars, size);
        return 0;
    }
    in->layout_hash = coopfmu_fnv1a(data, size, COOPFMU_FNV_OFFSET);
    in->vars = zalloc(in->n_vars, sizeof *in->vars);
    if (!in->vars || !parse_variables(in, &r, why, why_len)) return 0;
    in->reals = zalloc(in->n_slots[T_REAL], sizeof *in->reals);
    in->ints = zalloc(in->n_slots[T_INTEGER], sizeof *in->ints);
    in->bools = zalloc(in->n_slots[T_BOOLEAN], sizeof *in->bools);
    in->strings = zalloc(in->n_slots[T_STRING], sizeof *in->strings);
    in->string_out = zalloc(in->n_slots[T_STRING], sizeof *in->string_out);
    in->changed = zalloc(in->n_vars, sizeof *in->changed);
    in->failed = zalloc(in->n_vr, 1);
    if (!in->reals || !in->ints || !in->bools || !in->strings || !in->string_out || !in->changed || !in->failed) {
        snprintf(why, why_len, "out of memory");
        return 0;
    }
    const unsigned char *starts = r.p;
    if (!read_start_values(in, &r)) {
        snprintf(why, why_len, "the bridge's start values are truncated");
        return 0;
    }
    for (uint32_t s = 0; s < in->n_slots[T_STRING]; s++)
        if (!in->strings[s] && !(in->strings[s] = calloc(1, 1))) return 0;
    in->start_values_size = (size_t)(r.p - starts);
    in->start_values = malloc(in->start_values_size ? in->start_values_size : 1);
    if (!in->start_values) return 0;
    memcpy(in->start_values, starts, in->start_values_size);
    return parse_dependencies(in, &r, why, why_len);
}

/* --- creating the Python side --------------------------------------------------------------------------------- */
static int put_on_path(const char *folder, char *why, size_t why_len) {
    PyObject *path = py.Sys_GetObject("path"); /* borrowed */
    PyObject *entry = py.Unicode_DecodeFSDefault(folder);
    int ok = path && entry;
    if (ok && py.Sequence_Contains(path, entry) == 0) ok = py.List_Insert(path, 0, entry) == 0;
    if (entry) py.DecRef(entry);
    if (!ok) {
        char err[1024];
        coopfmu_python_error(err, sizeof err);
        snprintf(why, why_len, "cannot put %s on sys.path: %s", folder, err);
    }
    return ok;
}

static PyObject *open_bridge(const Identity *id, const char *name, const char *resources, int visible, char *why,
                             size_t why_len) {
    PyObject *script = py.Import_ImportModule(id->script); /* first: it points our packages at this FMU */
    PyObject *module = script ? py.Import_ImportModule(id->bridge) : NULL;
    PyObject *open = module ? py.Object_GetAttrString(module, "open_instance") : NULL;
    PyObject *bridge = open ? py.Object_CallFunction(open, "ssssi", id->script, id->model, name, resources, visible)
                            : NULL;
    if (!bridge) {
        char err[MSG_LEN - 256];
        coopfmu_python_error(err, sizeof err);
        snprintf(why, why_len, "creating the model in Python failed: %s", err);
    }
    if (open) py.DecRef(open);
    if (module) py.DecRef(module);
    if (script) py.DecRef(script);
    return bridge;
}

static PyObject *view(void *memory, size_t bytes) {
    return py.MemoryView_FromMemory((char *)memory, (Py_ssize_t)bytes, PyBUF_WRITE);
}

/* layout() and bind(): the variable table in C, the value arrays shared with Python. */
static int connect_bridge(Instance *in, char *why, size_t why_len) {
    PyObject *layout_fn = py.Object_GetAttrString(in->bridge, "layout");
    PyObject *layout = layout_fn ? py.Object_CallFunction(layout_fn, NULL) : NULL;
    if (layout_fn) py.DecRef(layout_fn);
    char *data = NULL;
    Py_ssize_t size = 0;
    int ok = layout && py.Bytes_AsStringAndSize(layout, &data, &size) == 0;
    if (!ok) {
        char err[1024];
        coopfmu_python_error(err, sizeof err);
        snprintf(why, why_len, "the model's variable table could not be read: %s", err);
    } else {
        ok = parse_layout(in, (const unsigned char *)data, (size_t)size, why, why_len);
    }
    if (layout) py.DecRef(layout);
    if (!ok) return 0;
    PyObject *views[5] = {view(in->reals, sizeof *in->reals * (in->n_slots[T_REAL] ? in->n_slots[T_REAL] : 1)),
                          view(in->ints, sizeof *in->ints * (in->n_slots[T_INTEGER] ? in->n_slots[T_INTEGER] : 1)),
                          view(in->bools, sizeof *in->bools * (in->n_slots[T_BOOLEAN] ? in->n_slots[T_BOOLEAN] : 1)),
                          view(in->changed, sizeof *in->changed * (in->n_vars ? in->n_vars : 1)),
                          view(in->failed, in->n_vr ? in->n_vr : 1)};
    PyObject *bind = py.Object_GetAttrString(in->bridge, "bind");
    PyObject *bound = bind && views[0] && views[1] && views[2] && views[3] && views[4]
                          ? py.Object_CallFunction(bind, "OOOOO", views[0], views[1], views[2], views[3], views[4])
                          : NULL;
    in->m_refresh = py.Object_GetAttrString(in->bridge, "refresh");
    in->m_step = py.Object_GetAttrString(in->bridge, "step");
    in->m_drain = py.Object_GetAttrString(in->bridge, "drain_log");
    ok = bound && in->m_refresh && in->m_step && in->m_drain && coopfmu_exchange_bind(in);
    if (!ok) {
        char err[1024];
        coopfmu_python_error(err, sizeof err);
        snprintf(why, why_len, "the bridge could not take the value arrays: %s", err);
    }
    if (bound) py.DecRef(bound);
    if (bind) py.DecRef(bind);
    for (int k = 0; k < 5; k++)
        if (views[k]) py.DecRef(views[k]);
    return ok;
}

static void free_arrays(Instance *in) {
    for (uint32_t i = 0; i < in->n_vars && in->vars; i++) {
        free(in->vars[i].name);
        free(in->vars[i].deps);
        free(in->vars[i].dependents);
    }
    for (uint32_t s = 0; s < in->n_slots[T_STRING]; s++) {
        if (in->strings) free(in->strings[s]);
        if (in->string_out) free(in->string_out[s]);
    }
    free(in->vars);
    free(in->var_of_vr);
    free(in->outputs);
    free(in->reals);
    free(in->ints);
    free(in->bools);
    free(in->strings);
    free(in->string_out);
    free(in->start_values);
    free(in->changed);
    free(in->failed);
}

/* Release the Python side: the bridge's views first (its memory is about to be freed), then the objects. */
static void close_bridge(Instance *in) {
    PyObject *objects[4] = {in->m_refresh, in->m_step, in->m_drain, in->bridge};
    if (!objects[3] || !coopfmu_python_usable()) return; /* a finalized interpreter: nothing left to release */
    PyGILState_STATE gil = py.GILState_Ensure();
    PyObject *close = py.Object_GetAttrString(in->bridge, "close");
    PyObject *done = close ? py.Object_CallFunction(close, NULL) : NULL;
    if (!done) py.Err_Clear();
    if (done) py.DecRef(done);
    if (close) py.DecRef(close);
    coopfmu_exchange_release(in);
    for (int k = 0; k < 4; k++)
        if (objects[k]) py.DecRef(objects[k]);
    py.GILState_Release(gil);
}

void coopfmu_instance_free(Instance *in) {
    if (!in) return;
    close_bridge(in);
    coopfmu_states_free(in);
    free_arrays(in);
    free(in->name);
    free(in);
}

Instance *coopfmu_instance_new(const char *name, const char *guid, const char *resources_uri,
                               const fmi2CallbackFunctions *cb, int visible, int logging_on) {
    char why[MSG_LEN], resources[4096];
    Identity id;
    Instance *in = calloc(1, sizeof *in);
    if (!in || !(in->name = strdup(name))) {
        free(in);
        return NULL;
    }
    if (cb) in->cb = *cb;
    in->log_mask = in->log_mask_at_instantiate = STATUS_CATEGORIES | (logging_on ? CATEGORY_BIT(CAT_ALL) : 0);
    in->state = S_INSTANTIATED;
    int ok = 0;
    if (!resources_path(resources_uri, resources, sizeof resources)) {
        snprintf(why, sizeof why, "fmuResourceLocation must be a file URI of the FMU's resources folder, got %s",
                 resources_uri ? resources_uri : "NULL");
    } else if (read_identity(resources, &id, why, sizeof why)) {
        copy_field(in->model, sizeof in->model, id.model);
        copy_field(in->guid, sizeof in->guid, id.guid);
        if (!guid || strcmp(guid, id.guid) != 0) {
            snprintf(why, sizeof why, "fmuGUID %s is not this FMU's GUID %s (model %s): the host read another "
                     "modelDescription.xml", guid ? guid : "NULL", id.guid, id.model);
        } else if (coopfmu_python_ready(resources, why, sizeof why)) {
            if (!coopfmu_python_usable()) {
                snprintf(why, sizeof why, "the Python interpreter of this process has been finalized");
            } else {
                PyGILState_STATE gil = py.GILState_Ensure();
                ok = put_on_path(resources, why, sizeof why) &&
                     (in->bridge = open_bridge(&id, name, resources, visible, why, sizeof why)) != NULL &&
                     connect_bridge(in, why, sizeof why);
                py.GILState_Release(gil);
            }
        }
    }
    if (!ok) {
        coopfmu_log(in, fmi2Error, CAT_ERROR, "fmi2Instantiate: %s", why);
        coopfmu_instance_free(in);
        return NULL;
    }
    return in;
}

/* --- calls into the bridge --------------------------------------------------------------------------------- */
static const char *category_of(const char *name, size_t n, int status) {
    for (int k = 0; k < N_CATEGORIES; k++)
        if (strlen(COOPFMU_CATEGORY[k]) == n && !strncmp(COOPFMU_CATEGORY[k], name, n)) return COOPFMU_CATEGORY[k];
    static const int by_status[5] = {CAT_ALL, CAT_WARNING, CAT_DISCARD, CAT_ERROR, CAT_FATAL};
    return COOPFMU_CATEGORY[by_status[status]];
}

/* The messages of bridge.drain_log(), forwarded after the GIL is released (a host's logger may take it). */
static void forward_log(const Instance *in, const unsigned char *data, size_t size) {
    Reader r = {data, data + size, 1};
    while (r.ok && r.p < r.end) {
        int status = (int)rd_le(&r, 1);
        size_t n_cat = (size_t)rd_le(&r, 2);
        const char *cat = (const char *)rd_take(&r, n_cat);
        size_t n_msg = (size_t)rd_le(&r, 4);
        const char *msg = (const char *)rd_take(&r, n_msg);
        if (!r.ok || status > 4) break;
        const char *category = category_of(cat, n_cat, status);
        int k = 0;
        while (k < N_CATEGORIES && COOPFMU_CATEGORY[k] != category) k++;
        coopfmu_log(in, (fmi2Status)status, k, "%.*s", (int)n_msg, msg);
    }
}

static unsigned char *drain(Instance *in, size_t *size) {
    *size = 0;
    PyObject *log = py.Object_CallFunction(in->m_drain, NULL);
    char *data = NULL;
    Py_ssize_t n = 0;
    unsigned char *copy = NULL;
    if (log && py.Bytes_AsStringAndSize(log, &data, &n) == 0 && n > 0 && (copy = malloc((size_t)n))) {
        memcpy(copy, data, (size_t)n);
        *size = (size_t)n;
    }
    if (!log) py.Err_Clear();
    if (log) py.DecRef(log);
    return copy;
}

int coopfmu_pending(const Instance *in) {
    int only_real_inputs = in->n_pending_real_inputs == in->n_changed;
    return in->n_changed && only_real_inputs ? -(int)in->n_changed : (int)in->n_changed;
}

void coopfmu_pending_taken(Instance *in) {
    for (uint32_t k = 0; k < in->n_changed; k++) in->vars[in->var_of_vr[in->changed[k]]].pending = 0;
    in->n_changed = in->n_pending_real_inputs = 0;
}

/* Pending String values go first, through bridge.set_strings (they are not in the shared arrays). */
static long push_strings(Instance *in, char *why, size_t why_len) {
    uint32_t n = in->n_pending_strings;
    if (!n) return fmi2OK;
    in->n_pending_strings = 0;
    PyObject *vrs = py.List_New((Py_ssize_t)n), *values = py.List_New((Py_ssize_t)n);
    Py_ssize_t k = 0;
    for (uint32_t i = 0; i < in->n_vars && vrs && values; i++) {
        Var *v = &in->vars[i];
        if (v->type != T_STRING || !v->pending) continue;
        py.List_SetItem(vrs, k, py.Long_FromUnsignedLong(v->vr)); /* steals the new reference */
        py.List_SetItem(values, k++, py.Unicode_FromString(in->strings[v->slot]));
        v->pending = 0;
    }
    PyObject *fn = vrs && values ? py.Object_GetAttrString(in->bridge, "set_strings") : NULL;
    PyObject *res = fn ? py.Object_CallFunction(fn, "OO", vrs, values) : NULL;
    if (fn) py.DecRef(fn);
    long code = res ? py.Long_AsLong(res) : -1;
    if (!res || (code == -1 && py.Err_Occurred())) {
        char err[1024];
        coopfmu_python_error(err, sizeof err);
        snprintf(why, why_len, "passing String values failed: %s", err);
        code = fmi2Error;
    }
    if (res) py.DecRef(res);
    if (vrs) py.DecRef(vrs);
    if (values) py.DecRef(values);
    return code;
}

static fmi2Status finish(Instance *in, const char *call, long code, int *flags, const char *why,
                         unsigned char *log, size_t log_size) {
    if (log) forward_log(in, log, log_size);
    free(log);
    int status = (int)(code & 0xFF);
    if (why[0]) coopfmu_log(in, fmi2Error, CAT_ERROR, "%s: %s", call, why);
    if (status > fmi2Error) status = fmi2Error; /* a model's failure is its instance's, never the process's */
    if (flags) *flags = (int)(code & ~0xFFL);
    if (status >= fmi2Error) in->state = S_ERROR;
    return (fmi2Status)status;
}

/* How a bridge entry is called (GIL held): with a tuple built from a Py_BuildValue format, or (the entries of every
 * step) with its int and double arguments on the stack, no tuple and no format to parse. */
typedef struct {
    PyObject *method;   /* a bound method of the bridge, or NULL: look up `name` */
    const char *name;
    const char *fmt;    /* non-NULL: Py_BuildValue format of the arguments in `ap` */
    va_list *ap;
    int n;              /* else: the pending count (coopfmu_pending), then: */
    int n_reals;        /* 0 (refresh) or 2 (step: t, h) doubles, */
    double reals[2];
    int eager;          /* and for a step the eager flag */
    int exchange;       /* Bridge.step or Bridge.refresh: run from C for a coopfmu adapter (coopfmu_exchange.c) */
} Entry;

static PyObject *invoke(Instance *in, const Entry *e) {
    PyObject *fn = e->method ? e->method : py.Object_GetAttrString(in->bridge, e->name);
    if (!fn) return NULL;
    PyObject *res = NULL;
    if (e->fmt) {
        PyObject *args = py.VaBuildValue(e->fmt, *e->ap);
        res = args ? py.Object_CallObject(fn, args) : NULL;
        if (args) py.DecRef(args);
    } else {
        /* argv[0] left free: a bound method puts its self there instead of copying the arguments */
        PyObject *argv[5] = {NULL, NULL, NULL, NULL, NULL};
        size_t nargs = 0;
        argv[1 + nargs++] = py.Long_FromLong(e->n);
        for (int k = 0; k < e->n_reals; k++) argv[1 + nargs++] = py.Float_FromDouble(e->reals[k]);
        if (e->n_reals) argv[1 + nargs++] = py.Long_FromLong(e->eager);
        int made = 1;
        for (size_t k = 1; k <= nargs; k++) made &= argv[k] != NULL;
        if (made) res = py.Object_Vectorcall(fn, argv + 1, nargs | PY_VECTORCALL_ARGUMENTS_OFFSET, NULL);
        for (size_t k = 1; k <= nargs; k++)
            if (argv[k]) py.DecRef(argv[k]);
    }
    if (!e->method) py.DecRef(fn);
    return res;
}

/* The entry's code; *failed when it raised (a Python error pending). A step or refresh of a coopfmu adapter with
 * nothing pending but Real inputs (n <= 0) calls the adapter from C, else the bridge runs the entry. */
static long run_entry(Instance *in, const Entry *e, int *failed) {
    long code;
    if (e->exchange && in->exchange.step && e->n <= 0) {
        code = e->n_reals ? coopfmu_exchange_step(in, e->n, e->reals[0], e->reals[1], e->eager)
                          : coopfmu_exchange_refresh(in, e->n);
        *failed = 0;
    } else {
        PyObject *res = invoke(in, e);
        code = res ? py.Long_AsLong(res) : -1;
        *failed = !res;
        if (res) py.DecRef(res);
    }
    *failed |= code == -1 && py.Err_Occurred() != NULL;
    return code;
}

static fmi2Status vcall(Instance *in, const char *call, const Entry *entry, int *flags) {
    char why[MSG_LEN]; /* not zero-filled: only why[0] is read unless a message was written */
    why[0] = '\0';
    if (flags) *flags = 0;
    if (!coopfmu_python_usable())
        return coopfmu_fatal(in, call, "the Python interpreter of this process has been finalized");
    PyGILState_STATE gil = py.GILState_Ensure();
    long code = push_strings(in, why, sizeof why);
    if ((code & 0xFF) < fmi2Error) {
        int failed;
        code = run_entry(in, entry, &failed);
        if (failed) {
            char err[MSG_LEN - 64];
            coopfmu_python_error(err, sizeof err);
            snprintf(why, sizeof why, "the bridge failed: %s", err);
            code = fmi2Error;
        }
    }
    coopfmu_pending_taken(in);
    size_t log_size = 0;
    unsigned char *log = (code & BRIDGE_HAS_LOG) || (code & 0xFF) >= fmi2Error ? drain(in, &log_size) : NULL;
    py.GILState_Release(gil);
    fmi2Status status = finish(in, call, code, flags, why, log, log_size);
    /* Ctrl-C hit the model: raised again in the host's main thread when it next runs Python, after the messages
     * went to the host's logger (a host without Python's SIGINT handler, a C host, ignores it; no GIL needed) */
    if (code & BRIDGE_INTERRUPTED) py.Err_SetInterrupt();
    return status;
}

fmi2Status coopfmu_bridge_refresh(Instance *in, const char *call, int *flags) {
    Entry entry = {.method = in->m_refresh, .n = coopfmu_pending(in), .exchange = 1};
    return vcall(in, call, &entry, flags);
}

fmi2Status coopfmu_bridge_step(Instance *in, const char *call, int *flags, double t, double h) {
    Entry entry = {.method = in->m_step, .n = coopfmu_pending(in), .n_reals = 2, .reals = {t, h},
                   .eager = in->eager, .exchange = 1};
    return vcall(in, call, &entry, flags);
}

fmi2Status coopfmu_bridge_named(Instance *in, const char *call, const char *method, int *flags,
                                const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    Entry entry = {.name = method, .fmt = fmt, .ap = &ap};
    fmi2Status status = vcall(in, call, &entry, flags);
    va_end(ap);
    return status;
}

unsigned char *coopfmu_bridge_bytes(Instance *in, const char *call, const char *method, size_t *size,
                                    const char *fmt, ...) {
    char why[MSG_LEN]; /* not zero-filled: only why[0] is read unless a message was written */
    why[0] = '\0';
    *size = 0;
    if (!coopfmu_python_usable()) {
        coopfmu_fatal(in, call, "the Python interpreter of this process has been finalized");
        return NULL;
    }
    PyGILState_STATE gil = py.GILState_Ensure();
    long code = push_strings(in, why, sizeof why);
    unsigned char *copy = NULL;
    if ((code & 0xFF) < fmi2Error) {
        va_list ap;
        va_start(ap, fmt);
        PyObject *fn = py.Object_GetAttrString(in->bridge, method);
        PyObject *args = fn ? py.VaBuildValue(fmt, ap) : NULL;
        va_end(ap);
        PyObject *res = args ? py.Object_CallObject(fn, args) : NULL;
        char *data = NULL;
        Py_ssize_t n = 0;
        if (res && py.Bytes_AsStringAndSize(res, &data, &n) == 0 && n > 0 && (copy = malloc((size_t)n))) {
            memcpy(copy, data, (size_t)n);
            *size = (size_t)n;
        } else if (!res || py.Err_Occurred()) {
            char err[MSG_LEN - 64];
            coopfmu_python_error(err, sizeof err);
            snprintf(why, sizeof why, "the bridge failed: %s", err);
        }
        if (res) py.DecRef(res);
        if (args) py.DecRef(args);
        if (fn) py.DecRef(fn);
    }
    coopfmu_pending_taken(in);
    size_t log_size = 0;
    unsigned char *log = drain(in, &log_size);
    py.GILState_Release(gil);
    finish(in, call, copy ? fmi2OK : fmi2Error, NULL, why, log, log_size);
    return copy;
}

void coopfmu_outputs_current(Instance *in) {
    for (uint32_t k = 0; k < in->n_outputs; k++) in->vars[in->outputs[k]].stale = 0;
}

void coopfmu_outputs_stale(Instance *in) {
    for (uint32_t k = 0; k < in->n_outputs; k++) in->vars[in->outputs[k]].stale = 1;
}
