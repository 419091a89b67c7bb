/*
 * FMU states (fmi2GetFMUstate ... fmi2DeSerializeFMUstate) in a data-only, versioned byte format.
 *
 * An FMUstate is kept as its serialized bytes, so a state in memory and one deserialized from a host's bytes are
 * checked and restored by the same code. Little-endian throughout:
 *
 *   "COOPFMUS"  magic (8 bytes)            u32 format version (STATE_VERSION)
 *   u32 n + n bytes  model identifier      u32 n + n bytes  GUID
 *   u64 layout hash (FNV-1a of the variable table the bridge gave: names, types, causalities, slots, starts)
 *   u32 FMI state it was taken in          f64 time, f64 start time, u8 terminated
 *   u32 n_real, n_integer, n_boolean, n_string, then the values: f64, i32, u8, (u32 n + n bytes) each
 *   u32 n + n bytes  the model's own state, encoded by fmus/state_codec.py (numbers and strings only)
 *   u64 FNV-1a of every byte before it
 *
 * Bytes of another FMU, another build (GUID, layout), a truncated or changed copy are refused with a message
 * saying which; the model's part is decoded by the state codec, which builds nothing but numbers, strings and
 * containers of them, and checked against the instance's own state before any value is used. Nothing in a
 * state's bytes is ever executed.
 */
#define _GNU_SOURCE
#include "coopfmu_internal.h"

#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define STATE_MAGIC "COOPFMUS"
#define STATE_VERSION 1u
#define VALID_STATES \
    (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_STEP_CANCELED | S_TERMINATED | S_ERROR)

struct FmuState {
    FmuState *next;
    unsigned char *bytes;
    size_t size;
};

static pthread_mutex_t g_states_lock = PTHREAD_MUTEX_INITIALIZER;

/* --- writing ----------------------------------------------------------------------------------------------- */
typedef struct {
    unsigned char *data;
    size_t n, cap;
    int ok;
} Buf;

static void put(Buf *b, const void *src, size_t n) {
    if (!b->ok) return;
    if (b->n + n > b->cap) {
        size_t cap = b->cap ? b->cap : 256;
        while (cap < b->n + n) cap *= 2;
        unsigned char *grown = realloc(b->data, cap);
        if (!grown) {
            b->ok = 0;
            return;
        }
        b->data = grown, b->cap = cap;
    }
    memcpy(b->data + b->n, src, n);
    b->n += n;
}

static void put_le(Buf *b, uint64_t v, size_t n) {
    unsigned char bytes[8];
    for (size_t i = 0; i < n; i++) bytes[i] = (unsigned char)(v >> (8 * i));
    put(b, bytes, n);
}

static void put_f64(Buf *b, double x) {
    uint64_t bits;
    memcpy(&bits, &x, sizeof bits);
    put_le(b, bits, 8);
}

static void put_str(Buf *b, const void *s, size_t n) {
    put_le(b, n, 4);
    put(b, s, n);
}

static unsigned char *serialize(const Instance *in, int fmi_state, const unsigned char *model_state, size_t n_model,
                                size_t *size) {
    Buf b = {NULL, 0, 0, 1};
    put(&b, STATE_MAGIC, 8);
    put_le(&b, STATE_VERSION, 4);
    put_str(&b, in->model, strlen(in->model));
    put_str(&b, in->guid, strlen(in->guid));
    put_le(&b, in->layout_hash, 8);
    put_le(&b, (uint64_t)fmi_state, 4);
    put_f64(&b, in->time);
    put_f64(&b, in->start_time);
    put_le(&b, (uint64_t)(in->terminated != 0), 1);
    for (int t = T_REAL; t <= T_STRING; t++) put_le(&b, in->n_slots[t], 4);
    for (uint32_t k = 0; k < in->n_slots[T_REAL]; k++) put_f64(&b, in->reals[k]);
    for (uint32_t k = 0; k < in->n_slots[T_INTEGER]; k++) put_le(&b, (uint32_t)in->ints[k], 4);
    for (uint32_t k = 0; k < in->n_slots[T_BOOLEAN]; k++) put_le(&b, in->bools[k] != 0, 1);
    for (uint32_t k = 0; k < in->n_slots[T_STRING]; k++) put_str(&b, in->strings[k], strlen(in->strings[k]));
    put_str(&b, model_state, n_model);
    put_le(&b, b.ok ? coopfmu_fnv1a(b.data, b.n, COOPFMU_FNV_OFFSET) : 0, 8);
    if (!b.ok) {
        free(b.data);
        return NULL;
    }
    *size = b.n;
    return b.data;
}

/* --- reading ----------------------------------------------------------------------------------------------- */
typedef struct {
    int fmi_state, terminated;
    double time, start_time;
    const unsigned char *values; /* reals, integers, booleans, strings, as serialized */
    const unsigned char *model_state;
    size_t n_model;
} Parsed;

static int same(const unsigned char *s, size_t n, const char *expected) {
    return s && n == strlen(expected) && !memcmp(s, expected, n);
}

/* Check `bytes` are a state of this instance's FMU and build; `why` says what is wrong otherwise. */
static int parse(const Instance *in, const unsigned char *bytes, size_t size, Parsed *p, char *why, size_t why_len) {
    Reader r = {bytes, bytes + size, 1};
    const unsigned char *magic = rd_take(&r, 8);
    if (!magic || memcmp(magic, STATE_MAGIC, 8) != 0) {
        snprintf(why, why_len, "the %zu bytes are not a coopfmu FMU state (they do not start with \"%s\")", size,
                 STATE_MAGIC);
        return 0;
    }
    uint32_t version = (uint32_t)rd_le(&r, 4);
    if (r.ok && version != STATE_VERSION) {
        snprintf(why, why_len, "state format version %u; this binary reads version %u", version, STATE_VERSION);
        return 0;
    }
    size_t n_model_id = (size_t)rd_le(&r, 4);
    const unsigned char *model = rd_take(&r, n_model_id);
    size_t n_guid = (size_t)rd_le(&r, 4);
    const unsigned char *guid = rd_take(&r, n_guid);
    if (!r.ok) {
        snprintf(why, why_len, "truncated state: %zu bytes end inside the header", size);
        return 0;
    }
    if (!same(model, n_model_id, in->model) || !same(guid, n_guid, in->guid)) {
        snprintf(why, why_len, "a state of model %.*s (GUID %.*s), not of this FMU, %s (GUID %s)",
                 (int)(n_model_id < 200 ? n_model_id : 200), (const char *)model, (int)(n_guid < 100 ? n_guid : 100),
                 (const char *)guid, in->model, in->guid);
        return 0;
    }
    Reader tail = {bytes + size - 8, bytes + size, 1}; /* size >= 8: the magic was there */
    if (coopfmu_fnv1a(bytes, size - 8, COOPFMU_FNV_OFFSET) != rd_le(&tail, 8)) {
        snprintf(why, why_len, "the checksum does not match: the %zu bytes were truncated or changed after "
                 "fmi2SerializeFMUstate", size);
        return 0;
    }
    r.end = bytes + size - 8;
    uint64_t layout = rd_le(&r, 8);
    p->fmi_state = (int)rd_le(&r, 4);
    p->time = rd_f64(&r);
    p->start_time = rd_f64(&r);
    p->terminated = (int)rd_le(&r, 1);
    uint32_t counts[4];
    for (int t = 0; t < 4; t++) counts[t] = (uint32_t)rd_le(&r, 4);
    if (!r.ok || layout != in->layout_hash) {
        snprintf(why, why_len, "the variable table differs from this instance's (another build of %s)", in->model);
        return 0;
    }
    if (!(p->fmi_state & VALID_STATES) || (p->fmi_state & (p->fmi_state - 1))) {
        snprintf(why, why_len, "forged state: FMI state code %d", p->fmi_state);
        return 0;
    }
    for (int t = 0; t < 4; t++) {
        if (counts[t] != in->n_slots[t]) {
            snprintf(why, why_len, "forged state: %u values of type %d, the FMU has %u", counts[t], t, in->n_slots[t]);
            return 0;
        }
    }
    p->values = r.p;
    rd_take(&r, 8 * (size_t)counts[0] + 4 * (size_t)counts[1] + (size_t)counts[2]);
    for (uint32_t k = 0; k < counts[3] && r.ok; k++) {
        size_t n = (size_t)rd_le(&r, 4);
        const unsigned char *s = rd_take(&r, n);
        if (s && memchr(s, 0, n)) r.ok = 0;
    }
    p->n_model = (size_t)rd_le(&r, 4);
    p->model_state = rd_take(&r, p->n_model);
    if (!r.ok || r.p != r.end) {
        snprintf(why, why_len, "forged state: its sections do not add up to its %zu bytes", size);
        return 0;
    }
    return 1;
}

/* The C part of a parsed state into the instance (after its model's part was restored). */
static int apply(Instance *in, const Parsed *p) {
    Reader r = {p->values, p->model_state, 1};
    for (uint32_t k = 0; k < in->n_slots[T_REAL]; k++) in->reals[k] = rd_f64(&r);
    for (uint32_t k = 0; k < in->n_slots[T_INTEGER]; k++) in->ints[k] = (fmi2Integer)(int32_t)rd_le(&r, 4);
    for (uint32_t k = 0; k < in->n_slots[T_BOOLEAN]; k++) in->bools[k] = rd_le(&r, 1) ? fmi2True : fmi2False;
    for (uint32_t k = 0; k < in->n_slots[T_STRING]; k++) {
        size_t n = (size_t)rd_le(&r, 4);
        const unsigned char *s = rd_take(&r, n);
        char *copy = s ? strndup((const char *)s, n) : NULL;
        if (!copy) return 0;
        free(in->strings[k]);
        in->strings[k] = copy;
    }
    coopfmu_pending_taken(in);
    for (uint32_t i = 0; i < in->n_vars; i++) in->vars[i].pending = 0; /* Strings too */
    in->n_pending_strings = 0;
    memset(in->failed, 0, in->n_vr ? in->n_vr : 1);
    coopfmu_outputs_stale(in);
    in->time = p->time;
    in->start_time = p->start_time;
    in->terminated = p->terminated;
    in->state = p->fmi_state;
    return 1;
}

/* Hand the model's part to a bridge method taking bytes (set_state, check_state). */
static fmi2Status model_state_call(Instance *in, const char *call, const char *method, const Parsed *p) {
    if (!coopfmu_python_usable())
        return coopfmu_fatal(in, call, "the Python interpreter of this process has been finalized");
    PyGILState_STATE gil = py.GILState_Ensure();
    PyObject *blob = py.Bytes_FromStringAndSize((const char *)p->model_state, (Py_ssize_t)p->n_model);
    fmi2Status s = blob ? coopfmu_bridge_named(in, call, method, NULL, "(O)", blob) : fmi2Error;
    if (blob) py.DecRef(blob);
    else py.Err_Clear();
    py.GILState_Release(gil);
    return s;
}

/* --- the registry of states -------------------------------------------------------------------------------- */
static FmuState *find_own(Instance *in, const void *state) {
    FmuState *found = NULL;
    pthread_mutex_lock(&g_states_lock);
    for (FmuState *s = in->states; s && !found; s = s->next)
        if ((const void *)s == state) found = s;
    pthread_mutex_unlock(&g_states_lock);
    return found;
}

/* A state of any live instance of this library (one instance's state may be restored into another). */
static FmuState *find_any(Instance *in, const void *state) {
    FmuState *found = find_own(in, state);
    Instance *live[1024];
    size_t n = found ? 0 : coopfmu_live_instances(live, 1024);
    for (size_t k = 0; k < n && !found; k++) found = find_own(live[k], state);
    return found;
}

static FmuState *add_state(Instance *in, unsigned char *bytes, size_t size) {
    FmuState *s = calloc(1, sizeof *s);
    if (!s) return NULL;
    s->bytes = bytes, s->size = size;
    pthread_mutex_lock(&g_states_lock);
    s->next = in->states;
    in->states = s;
    pthread_mutex_unlock(&g_states_lock);
    return s;
}

void coopfmu_states_free(Instance *in) {
    pthread_mutex_lock(&g_states_lock);
    for (FmuState *s = in->states, *next; s; s = next) {
        next = s->next;
        free(s->bytes);
        free(s);
    }
    in->states = NULL;
    pthread_mutex_unlock(&g_states_lock);
}

/* The state `FMUstate` names (NULL, logged and the instance in the error state, when it names none). */
static FmuState *known_state(Instance *in, const char *call, fmi2FMUstate FMUstate) {
    FmuState *st = FMUstate ? find_any(in, FMUstate) : NULL;
    if (!st)
        coopfmu_fail(in, call, "FMUstate %p is not an FMU state of this FMU (NULL, freed, or never made by "
                     "fmi2GetFMUstate or fmi2DeSerializeFMUstate)", FMUstate);
    return st;
}

/* --- the FMI functions -------------------------------------------------------------------------------------- */
#define M_FMU_STATE \
    (S_INSTANTIATED | S_INIT | S_STEP_COMPLETE | S_STEP_FAILED | S_STEP_CANCELED | S_TERMINATED | S_ERROR)

/* The start of a call on an FMU state: `in` allowed in its state and `st`, the state FMUstate names. */
#define KNOWN_STATE_ENTRY(name)                                                                               \
    const char *call = name;                                                                                  \
    Instance *in = coopfmu_enter(c, call, M_FMU_STATE);                                                       \
    if (!in) return coopfmu_refused();                                                                        \
    FmuState *st = known_state(in, call, FMUstate);                                                           \
    if (!st) return fmi2Error

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    const char *call = "fmi2GetFMUstate";
    Instance *in = coopfmu_enter(c, call, M_FMU_STATE);
    if (!in) return coopfmu_refused();
    if (!FMUstate) return coopfmu_fail(in, call, "FMUstate is NULL");
    FmuState *reuse = NULL;
    if (*FMUstate && !(reuse = find_own(in, *FMUstate)))
        return coopfmu_fail(in, call, "*FMUstate = %p is not an FMU state of this instance (pass NULL for a new "
                            "one)", *FMUstate);
    int fmi_state = in->state;
    size_t n_model = 0, size = 0;
    unsigned char *model_state = coopfmu_bridge_bytes(in, call, "get_state", &n_model, "(i)", coopfmu_pending(in));
    if (!model_state) return fmi2Error;
    unsigned char *bytes = serialize(in, fmi_state, model_state, n_model, &size);
    free(model_state);
    if (!bytes) return coopfmu_fail(in, call, "out of memory");
    if (reuse) {
        pthread_mutex_lock(&g_states_lock);
        free(reuse->bytes);
        reuse->bytes = bytes, reuse->size = size;
        pthread_mutex_unlock(&g_states_lock);
    } else if (!(reuse = add_state(in, bytes, size))) {
        free(bytes);
        return coopfmu_fail(in, call, "out of memory");
    }
    *FMUstate = reuse;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    KNOWN_STATE_ENTRY("fmi2SetFMUstate");
    Parsed p;
    char why[1024];
    if (!parse(in, st->bytes, st->size, &p, why, sizeof why)) return coopfmu_fail(in, call, "%s", why);
    fmi2Status s = model_state_call(in, call, "set_state", &p);
    if (s > fmi2Warning) return s;
    if (!apply(in, &p)) return coopfmu_fail(in, call, "out of memory");
    return s;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    const char *call = "fmi2FreeFMUstate";
    Instance *in = coopfmu_enter(c, call, M_FMU_STATE);
    if (!in) return coopfmu_refused();
    if (!FMUstate) return coopfmu_fail(in, call, "FMUstate is NULL");
    if (!*FMUstate) return fmi2OK; /* FMI 2.0: freeing a NULL state is ignored */
    pthread_mutex_lock(&g_states_lock);
    FmuState **link = &in->states;
    while (*link && (void *)*link != *FMUstate) link = &(*link)->next;
    FmuState *st = *link;
    if (st) *link = st->next;
    pthread_mutex_unlock(&g_states_lock);
    if (!st) return coopfmu_fail(in, call, "*FMUstate = %p is not an FMU state of this instance (freed twice?)",
                                 *FMUstate);
    free(st->bytes);
    free(st);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    KNOWN_STATE_ENTRY("fmi2SerializedFMUstateSize");
    if (!size) return coopfmu_fail(in, call, "size is NULL");
    *size = st->size;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size) {
    KNOWN_STATE_ENTRY("fmi2SerializeFMUstate");
    if (!serializedState) return coopfmu_fail(in, call, "serializedState is NULL");
    if (size < st->size)
        return coopfmu_fail(in, call, "size %zu is less than the %zu bytes of fmi2SerializedFMUstateSize", size,
                            st->size);
    memcpy(serializedState, st->bytes, st->size);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    const char *call = "fmi2DeSerializeFMUstate";
    Instance *in = coopfmu_enter(c, call, M_FMU_STATE);
    if (!in) return coopfmu_refused();
    if (!FMUstate) return coopfmu_fail(in, call, "FMUstate is NULL");
    if (!serializedState && size) return coopfmu_fail(in, call, "serializedState is NULL with size = %zu", size);
    Parsed p;
    char why[1024];
    const unsigned char *bytes = (const unsigned char *)serializedState;
    if (!parse(in, bytes ? bytes : (const unsigned char *)"", size, &p, why, sizeof why))
        return coopfmu_fail(in, call, "%s", why);
    fmi2Status s = model_state_call(in, call, "check_state", &p);
    if (s > fmi2Warning) return s;
    unsigned char *copy = malloc(size);
    FmuState *st = copy ? add_state(in, copy, size) : NULL;
    if (!st) {
        free(copy);
        return coopfmu_fail(in, call, "out of memory");
    }
    memcpy(copy, bytes, size);
    *FMUstate = st;
    return s;
}
