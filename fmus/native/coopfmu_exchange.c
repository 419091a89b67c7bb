/*
 * fmi2DoStep and the refresh of the outputs (before fmi2GetReal) of a coopfmu adapter, without the bridge's Python
 * frame: the adapter's bound exchange_step(inputs, t, h) and exchange_outputs(inputs) (fmus/adapter.py) are called
 * from here, every Real input in as one list, the Real outputs written straight into the value array.
 *
 * This is Bridge.step and Bridge.refresh (fmus/bridge.py) for a coopfmu adapter, line for line, in the plain case
 * of every step: no exception, outputs a list or tuple of exactly n numbers, no failed output to clear. Anything
 * else is handed back to the bridge (Bridge.exchange_failed, Bridge.exchange_outputs_taken) with the log queue
 * lengths it would have taken itself, so statuses and messages are the bridge's own.
 */
#include "coopfmu_internal.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void drop(PyObject **object) {
    if (*object) py.DecRef(*object);
    *object = NULL;
}

void coopfmu_exchange_release(Instance *in) {
    Exchange *x = &in->exchange;
    drop(&x->step);
    drop(&x->outputs);
    drop(&x->queue);
    drop(&x->log);
    drop(&x->output_errors);
    free(x->values);
    x->values = NULL;
}

/* The Real slices of the layout (Bridge._table: each type's outputs first, then its inputs). */
static void count_real_slots(Instance *in) {
    Exchange *x = &in->exchange;
    x->n_outputs = x->n_inputs = 0;
    for (uint32_t i = 0; i < in->n_vars; i++) {
        const Var *v = &in->vars[i];
        if (v->type != T_REAL) continue;
        x->n_outputs += v->causality == C_OUTPUT;
        x->n_inputs += v->causality == C_INPUT;
    }
    x->first_input = x->n_outputs;
}

int coopfmu_exchange_bind(Instance *in) {
    coopfmu_exchange_release(in);
    PyObject *fn = py.Object_GetAttrString(in->bridge, "exchange_entries");
    PyObject *entries = fn ? py.Object_CallObject(fn, NULL) : NULL;
    if (fn) py.DecRef(fn);
    if (!entries) return 0;
    Exchange *x = &in->exchange;
    int ok = entries == py.None;
    if (entries->ob_type == py.Tuple_Type && py.Tuple_Size(entries) == 5) {
        PyObject **slots[5] = {&x->step, &x->outputs, &x->queue, &x->log, &x->output_errors};
        for (Py_ssize_t k = 0; k < 5; k++) {
            *slots[k] = py.Tuple_GetItem(entries, k);
            py.IncRef(*slots[k]);
        }
        count_real_slots(in);
        ok = (x->values = malloc(sizeof *x->values * (x->n_outputs ? x->n_outputs : 1))) != NULL;
        if (!ok) coopfmu_exchange_release(in);
    }
    py.DecRef(entries);
    return ok;
}

/* --- the pieces of Bridge.step and Bridge.refresh ------------------------------------------------------------ */
static PyObject *new_none(void) {
    py.IncRef(py.None);
    return py.None;
}

/* What the adapter takes: every Real input, one new list (Bridge._apply: it takes the whole slice), or None when
 * none is pending (n = 0). */
static PyObject *inputs_of(Instance *in, int n) {
    if (n == 0) return new_none();
    const Exchange *x = &in->exchange;
    PyObject *list = py.List_New((Py_ssize_t)x->n_inputs);
    for (uint32_t k = 0; list && k < x->n_inputs; k++) {
        PyObject *value = py.Float_FromDouble(in->reals[x->first_input + k]);
        if (!value) drop(&list);
        else py.List_SetItem(list, (Py_ssize_t)k, value); /* steals the reference */
    }
    return list;
}

/* The bridge's ending of every entry: HAS_LOG when messages wait in its log or the slave's queue. */
static long with_log(const Exchange *x, long code) {
    return py.List_Size(x->log) > 0 || py.List_Size(x->queue) > 0 ? code | BRIDGE_HAS_LOG : code;
}

/* The pending exception as an object, with its traceback on it (the bridge's message shows it); None if none. */
static PyObject *take_exception(void) {
    PyObject *type = NULL, *value = NULL, *trace = NULL;
    py.Err_Fetch(&type, &value, &trace);
    py.Err_NormalizeException(&type, &value, &trace);
    if (value && trace) py.Exception_SetTraceback(value, trace);
    if (type) py.DecRef(type);
    if (trace) py.DecRef(trace);
    return value ? value : new_none();
}

/* The code of the bridge's `method` called with argv[0 ... n-1] (new references, released here; NULL: making the
 * argument failed, its error pending), or -1 with a Python error pending. */
static long bridge_code(Instance *in, const char *method, PyObject **argv, size_t n) {
    int made = 1;
    for (size_t k = 0; k < n; k++) made &= argv[k] != NULL;
    PyObject *fn = made ? py.Object_GetAttrString(in->bridge, method) : NULL;
    PyObject *res = fn ? py.Object_Vectorcall(fn, argv, n, NULL) : NULL;
    long code = res ? py.Long_AsLong(res) : -1;
    if (res) py.DecRef(res);
    if (fn) py.DecRef(fn);
    for (size_t k = 0; k < n; k++)
        if (argv[k]) py.DecRef(argv[k]);
    return code;
}

/* The step's time for the bridge's message, or None: the refresh (fmi2GetReal). */
static PyObject *time_of(const double *t) { return t ? py.Float_FromDouble(*t) : new_none(); }

/* Bridge.step's / Bridge.refresh's except clause for the pending exception; `queued`: the slave's queue length
 * when the entry began. */
static long failed(Instance *in, const double *t, long queued) {
    PyObject *exc = take_exception(); /* first: no other call may run with an error pending */
    PyObject *argv[3] = {time_of(t), exc, py.Long_FromLong(queued)};
    return bridge_code(in, "exchange_failed", argv, 3);
}

/* The values exchange_outputs gave into the Real output slots: 1 when they are a list or a tuple (exactly: a list
 * subclass holds outputs the block could not compute, for the bridge to read one by one) of n_outputs numbers that
 * all convert, as struct's "d" converts them (PyFloat_AsDouble); else 0, nothing written, no error pending. */
static int write_outputs(Instance *in, PyObject *values) {
    Exchange *x = &in->exchange;
    int is_list = values->ob_type == py.List_Type;
    if (!is_list && values->ob_type != py.Tuple_Type) return 0;
    Py_ssize_t n = is_list ? py.List_Size(values) : py.Tuple_Size(values);
    if (n != (Py_ssize_t)x->n_outputs) return 0;
    for (Py_ssize_t k = 0; k < n; k++) {
        PyObject *item = is_list ? py.List_GetItem(values, k) : py.Tuple_GetItem(values, k);
        py.IncRef(item); /* borrowed from a list an item's __float__ might change */
        double value = py.Float_AsDouble(item);
        py.DecRef(item);
        if (value == -1.0 && py.Err_Occurred()) {
            py.Err_Clear(); /* the bridge converts them again and reports it */
            return 0;
        }
        x->values[k] = value;
    }
    memcpy(in->reals, x->values, sizeof *x->values * (size_t)n);
    return 1;
}

/* Bridge._write_outputs for the adapter: exchange_outputs(inputs) (a new reference, released here), its values
 * into the Real output slots; `entry_queued`: the slave's queue length when the entry began. */
static long exchange_outputs(Instance *in, PyObject *inputs, const double *t, long entry_queued) {
    Exchange *x = &in->exchange;
    long queued = (long)py.List_Size(x->queue);
    PyObject *argv[2] = {NULL, inputs}; /* argv[0] free for the bound method's self */
    PyObject *values = py.Object_Vectorcall(x->outputs, argv + 1, 1 | PY_VECTORCALL_ARGUMENTS_OFFSET, NULL);
    py.DecRef(inputs);
    if (values && py.Dict_Size(x->output_errors) == 0 && write_outputs(in, values)) {
        py.DecRef(values);
        return with_log(x, fmi2OK | BRIDGE_OUTPUTS_READY);
    }
    /* an exception, failed outputs to clear, or values not plain: the bridge goes on from here */
    PyObject *exc = values ? new_none() : take_exception();
    PyObject *args[5] = {time_of(t), values ? values : new_none(), exc, py.Long_FromLong(entry_queued),
                         py.Long_FromLong(queued)};
    return bridge_code(in, "exchange_outputs_taken", args, 5);
}

/* --- the entries -------------------------------------------------------------------------------------------- */
long coopfmu_exchange_step(Instance *in, int n, double t, double h, int eager) {
    Exchange *x = &in->exchange;
    long queued = (long)py.List_Size(x->queue);
    PyObject *argv[4] = {NULL, inputs_of(in, n), NULL, NULL}; /* argv[0] free for the bound method's self */
    if (argv[1]) argv[2] = py.Float_FromDouble(t);
    if (argv[2]) argv[3] = py.Float_FromDouble(h);
    PyObject *going = argv[3] ? py.Object_Vectorcall(x->step, argv + 1, 3 | PY_VECTORCALL_ARGUMENTS_OFFSET, NULL)
                              : NULL;
    for (int k = 1; k < 4; k++)
        if (argv[k]) py.DecRef(argv[k]);
    int goes = going ? py.Object_IsTrue(going) : -1; /* Bridge.step's `if not going` */
    if (going) py.DecRef(going);
    if (goes < 0) return failed(in, &t, queued);
    if (!goes) return with_log(x, fmi2Discard | BRIDGE_TERMINATED);
    return eager ? exchange_outputs(in, new_none(), &t, queued) : with_log(x, fmi2OK);
}

long coopfmu_exchange_refresh(Instance *in, int n) {
    long queued = (long)py.List_Size(in->exchange.queue);
    PyObject *inputs = inputs_of(in, n);
    return inputs ? exchange_outputs(in, inputs, NULL, queued) : failed(in, NULL, queued);
}

int coopfmu_exchange_rebind(Instance *in, const char *call) {
    PyGILState_STATE gil = py.GILState_Ensure();
    int ok = coopfmu_exchange_bind(in);
    char err[1024];
    snprintf(err, sizeof err, "Bridge.exchange_entries gave neither None nor its five objects");
    if (!ok && py.Err_Occurred()) coopfmu_python_error(err, sizeof err);
    py.GILState_Release(gil);
    if (!ok) coopfmu_fail(in, call, "the bridge's exchange could not be read: %s", err);
    return ok;
}
