/* The compiled exchange schedule's step ticks in C (master/native_schedule.py).
 *
 * master/schedule.py plans each phase ``m mod D`` of the fixed-step algorithm once into a short program of
 * operations (set the due inputs of one component, step one component, read the needed outputs of one
 * component).  This file runs those programs over a range of ticks: the same operations, the same FMI calls in
 * the same order with the same arguments, the same two run-time decisions (an input is set only when its value
 * changed, an output is read only when it is stale), on one flat array of the values (Real, Integer and Boolean, held as doubles: exact for all three).  It knows FMI 2.0's
 * fmi2Set/GetReal, -Integer, -Boolean and fmi2DoStep and nothing else: whatever is not the plain case (a status above
 * fmi2Warning, a non-finite output, a component that ended) stops the run at that operation and hands it to the
 * Python side, which decides as the Python schedule decides and resumes after it.
 *
 * Arithmetic: the tick time t0 + m*h and a connection's factor*v + offset are the Python schedule's expressions
 * in IEEE double; compiled with -ffp-contract=off (no fused multiply-add) they round the same way.
 */
#define _POSIX_C_SOURCE 199309L /* clock_gettime */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <time.h>

typedef int (*set_real_fn)(void *, const unsigned int *, size_t, const double *);
typedef int (*get_real_fn)(void *, const unsigned int *, size_t, double *);
typedef int (*do_step_fn)(void *, double, double, int);
typedef int (*set_int_fn)(void *, const unsigned int *, size_t, const int *); /* fmi2Integer, fmi2Boolean: int */
typedef int (*get_int_fn)(void *, const unsigned int *, size_t, int *);

/* One FMU instance: its raw functions and what the Python side reads back after a run. */
typedef struct {
    void *component;
    set_real_fn set_real;
    get_real_fn get_real;
    do_step_fn do_step;
    set_int_fn set_integer, set_boolean;
    get_int_fn get_integer, get_boolean;
    int64_t n_set, n_get, n_do_step; /* calls made, cumulative */
    double time;                     /* the communication point of the last fmi2DoStep (master/fmu.py's time) */
    int32_t ended;                   /* set by the Python side: after fmi2Terminated only values may be read */
    int32_t timed;                   /* 1: add the wall time of every call to call_ns */
    int64_t call_ns;
} cf_fmu;

enum { OP_SET = 0, OP_GET = 1, OP_STEP = 2 };
enum { T_REAL = 0, T_INTEGER = 1, T_BOOLEAN = 2 };

/* One operation (the fields an operation kind does not use are 0/NULL). */
typedef struct {
    int32_t kind;
    int32_t type;         /* set, get: the variables' FMI type (their values are held as doubles: exact) */
    int32_t fmu;
    int32_t n;            /* variables (set, get), output slots (step) */
    int32_t always;       /* get: read all (a component's outputs right after its step), else only the stale */
    const unsigned int *vrs;
    const int32_t *slots; /* set: the inputs' slots; get: the outputs' slots; step: the stepped outputs' slots */
    const int32_t *src;   /* set: the sources' slots */
    const uint8_t *scaled;            /* set: NULL, or per input 1 when value = factor * source + offset */
    const double *factor, *offset;
    const int32_t *dep_start;         /* set: input k's dependents are deps[dep_start[k] .. dep_start[k + 1]) */
    const int32_t *deps;
    double step_s;                    /* step */
    unsigned int *sub_vr;             /* scratch of n value references (set and get of a subset) */
    double *buf;                      /* scratch of n values */
    int *ibuf;                        /* scratch of n Integer or Boolean values */
    int32_t *picked;                  /* scratch of n positions */
} cf_op;

/* Everything a run works on; ``stop_*`` say where and why the last run stopped before its end. */
typedef struct {
    cf_fmu *fmus;
    cf_op *ops;
    const int32_t *program_start; /* phase p's operations are op_index[program_start[p] .. program_start[p + 1]) */
    const int32_t *op_index;
    int32_t D;
    double t0, h;
    double *values;
    uint8_t *known; /* 0: no value yet (unequal to every value, so the first due exchange sets it) */
    uint8_t *stale; /* outputs: 1 when their component stepped or a direct input changed since the last read */
    int64_t stop_tick;
    int32_t stop_position; /* the operation's position in its phase's program */
    int32_t stop_status;   /* the FMI status, or CF_NONFINITE's: the position of the first non-finite value */
} cf_plan;

/* cf_run's results */
enum { CF_DONE = 0, CF_STATUS = 1, CF_DISCARD = 2, CF_NONFINITE = 3 };

static int64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static int set_values(cf_fmu *f, const cf_op *op, const unsigned int *vr, int32_t n) {
    if (op->type == T_REAL) return f->set_real(f->component, vr, (size_t)n, op->buf);
    return (op->type == T_INTEGER ? f->set_integer : f->set_boolean)(f->component, vr, (size_t)n, op->ibuf);
}

static int get_values(cf_fmu *f, const cf_op *op, const unsigned int *vr, int32_t n) {
    if (op->type == T_REAL) return f->get_real(f->component, vr, (size_t)n, op->buf);
    int status = (op->type == T_INTEGER ? f->get_integer : f->get_boolean)(f->component, vr, (size_t)n, op->ibuf);
    for (int32_t j = 0; j < n; j++)
        op->buf[j] = op->type == T_INTEGER ? (double)op->ibuf[j] : (double)(op->ibuf[j] != 0);
    return status;
}

/* An FMI call of ``f`` begins: its clock reading when its calls are timed (else 0, no clock read). */
static int64_t call_begins(const cf_fmu *f) { return f->timed ? now_ns() : 0; }

/* ... and ends: its wall time added to ``call_ns`` when its calls are timed. */
static void call_ends(cf_fmu *f, int64_t begun) {
    if (f->timed) f->call_ns += now_ns() - begun;
}

static double source_value(const cf_plan *p, const cf_op *op, int32_t k) {
    double v = p->values[op->src[k]];
    if (op->scaled != NULL && op->scaled[k]) v = op->factor[k] * v + op->offset[k];
    return v;
}

/* Set the inputs whose source changed (all of them in one call when all changed); mark their dependents stale. */
static int run_set(cf_plan *p, cf_op *op) {
    cf_fmu *f = &p->fmus[op->fmu];
    if (f->ended) return 0;
    int32_t changed = 0;
    for (int32_t k = 0; k < op->n; k++) {
        double v = source_value(p, op, k);
        int32_t s = op->slots[k];
        if (p->known[s] && v == p->values[s]) continue;
        op->picked[changed] = k;
        op->sub_vr[changed] = op->vrs[k];
        /* as Python's int() and truthiness convert them for the Python schedule's ctypes arrays; exact, and never out of
         * int's range: an Integer input is fed by an Integer output only, untransformed (master/system.py) */
        if (op->type == T_INTEGER) op->ibuf[changed] = (int)v;
        if (op->type == T_BOOLEAN) op->ibuf[changed] = v != 0.0;
        op->buf[changed++] = v;
    }
    if (changed == 0) return 0;
    for (int32_t j = 0; j < changed; j++) {
        int32_t k = op->picked[j];
        p->values[op->slots[k]] = op->buf[j];
        p->known[op->slots[k]] = 1;
        for (int32_t d = op->dep_start[k]; d < op->dep_start[k + 1]; d++) p->stale[op->deps[d]] = 1;
    }
    f->n_set++;
    int64_t begun = call_begins(f);
    int status = set_values(f, op, changed == op->n ? op->vrs : op->sub_vr, changed);
    call_ends(f, begun);
    return status;
}

/* Read the stale outputs (all with ``always``); a non-finite Real stops the run before any value is stored. */
static int run_get(cf_plan *p, cf_op *op, int32_t *nonfinite) {
    cf_fmu *f = &p->fmus[op->fmu];
    int32_t n = 0;
    for (int32_t k = 0; k < op->n; k++) {
        if (op->always || p->stale[op->slots[k]]) {
            op->picked[n] = k;
            op->sub_vr[n++] = op->vrs[k];
        }
    }
    if (n == 0) return 0;
    f->n_get++;
    int64_t begun = call_begins(f);
    int status = get_values(f, op, n == op->n ? op->vrs : op->sub_vr, n);
    call_ends(f, begun);
    if (status > 1) return status;
    for (int32_t j = 0; j < n && op->type == T_REAL; j++) {
        if (!isfinite(op->buf[j])) {
            *nonfinite = j;
            return -1;
        }
    }
    for (int32_t j = 0; j < n; j++) {
        int32_t s = op->slots[op->picked[j]];
        p->values[s] = op->buf[j];
        p->known[s] = 1;
        p->stale[s] = 0;
    }
    return status;
}

static int run_step(cf_plan *p, cf_op *op, int64_t m) {
    cf_fmu *f = &p->fmus[op->fmu];
    double t = p->t0 + (double)m * p->h;
    f->time = t;
    f->n_do_step++;
    int64_t begun = call_begins(f);
    int status = f->do_step(f->component, t, op->step_s, 1);
    call_ends(f, begun);
    if (status <= 1) {
        f->time = t + op->step_s;
        for (int32_t k = 0; k < op->n; k++) p->stale[op->slots[k]] = 1;
    }
    return status;
}

static int stop(cf_plan *p, int64_t m, int32_t position, int32_t status, int result) {
    p->stop_tick = m;
    p->stop_position = position;
    p->stop_status = status;
    return result;
}

/* Run ticks m_begin .. m_end - 1, starting at operation ``position`` of tick m_begin's program.  CF_DONE, or why
 * it stopped (stop_tick, stop_position: the operation; stop_status: the FMI status).  A stepped component that
 * returned fmi2Discard has not had its outputs marked stale: the Python side does that after deciding. */
int cf_run(cf_plan *p, int64_t m_begin, int64_t m_end, int32_t position) {
    for (int64_t m = m_begin; m < m_end; m++, position = 0) {
        int32_t phase = (int32_t)(m % p->D);
        int32_t first = p->program_start[phase], count = p->program_start[phase + 1] - first;
        for (int32_t j = position; j < count; j++) {
            cf_op *op = &p->ops[p->op_index[first + j]];
            int status, nonfinite = 0;
            if (op->kind == OP_SET) {
                status = run_set(p, op);
            } else if (op->kind == OP_GET) {
                status = run_get(p, op, &nonfinite);
                if (status < 0) return stop(p, m, j, nonfinite, CF_NONFINITE);
            } else {
                status = run_step(p, op, m);
                if (status == 2) return stop(p, m, j, status, CF_DISCARD);
            }
            if (status > 1) return stop(p, m, j, status, CF_STATUS);
        }
    }
    return CF_DONE;
}

/* The binary's identity, checked by the loader against the source it compiled. */
const char *cf_version(void) { return "coopfmu-exchange/1"; }
