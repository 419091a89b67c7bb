/*
 * The Python interpreter behind coopfmu's FMI 2.0 binary: started (or borrowed from the host) once per process,
 * reached only through the function pointers of `py`, resolved with dlsym. The binary links nothing but libc,
 * so a host that binds symbols immediately (RTLD_NOW) loads it with or without a Python in the process.
 *
 * No Python.h macro that touches an object (Py_INCREF, Py_None, PyFloat_Check, ...) may be used here: each
 * compiles to a reference to a libpython symbol. Python.h is included for the types only.
 */
#ifndef COOPFMU_PYTHON_H
#define COOPFMU_PYTHON_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <stdarg.h>
#include <stddef.h>

typedef struct {
    /* start-up */
    int (*IsInitialized)(void);
    int (*IsFinalizing)(void); /* _Py_IsFinalizing (3.11/3.12) or Py_IsFinalizing (3.13+); may be NULL */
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
    /* the GIL */
    PyGILState_STATE (*GILState_Ensure)(void);
    void (*GILState_Release)(PyGILState_STATE);
    /* objects */
    void (*IncRef)(PyObject *);
    void (*DecRef)(PyObject *);
    PyObject *(*Import_ImportModule)(const char *);
    PyObject *(*Object_GetAttrString)(PyObject *, const char *);
    PyObject *(*Object_CallFunction)(PyObject *, const char *, ...);
    PyObject *(*Object_CallObject)(PyObject *, PyObject *);
    PyObject *(*Object_Vectorcall)(PyObject *, PyObject *const *, size_t, PyObject *);
    PyObject *(*VaBuildValue)(const char *, va_list);
    PyObject *(*Object_Str)(PyObject *);
    long (*Long_AsLong)(PyObject *);
    PyObject *(*Long_FromUnsignedLong)(unsigned long);
    PyObject *(*Long_FromLong)(long);
    PyObject *(*Float_FromDouble)(double);
    double (*Float_AsDouble)(PyObject *);
    int (*Object_IsTrue)(PyObject *);
    int (*Bytes_AsStringAndSize)(PyObject *, char **, Py_ssize_t *);
    PyObject *(*Bytes_FromStringAndSize)(const char *, Py_ssize_t);
    PyObject *(*MemoryView_FromMemory)(char *, Py_ssize_t, int);
    PyObject *(*Unicode_FromString)(const char *);
    PyObject *(*Unicode_DecodeFSDefault)(const char *);
    const char *(*Unicode_AsUTF8)(PyObject *);
    PyObject *(*List_New)(Py_ssize_t);
    int (*List_SetItem)(PyObject *, Py_ssize_t, PyObject *);
    PyObject *(*List_GetItem)(PyObject *, Py_ssize_t);
    Py_ssize_t (*List_Size)(PyObject *);
    int (*List_Insert)(PyObject *, Py_ssize_t, PyObject *);
    Py_ssize_t (*Tuple_Size)(PyObject *);
    PyObject *(*Tuple_GetItem)(PyObject *, Py_ssize_t);
    Py_ssize_t (*Dict_Size)(PyObject *);
    int (*Sequence_Contains)(PyObject *, PyObject *);
    PyObject *(*Sys_GetObject)(const char *);
    int (*Run_SimpleString)(const char *);
    /* errors */
    PyObject *(*Err_Occurred)(void);
    void (*Err_Fetch)(PyObject **, PyObject **, PyObject **);
    void (*Err_NormalizeException)(PyObject **, PyObject **, PyObject **);
    void (*Err_Clear)(void);
    void (*Err_SetInterrupt)(void);
    int (*Exception_SetTraceback)(PyObject *, PyObject *);
    /* objects and types of the interpreter (what Py_None, PyList_CheckExact ... would reference) */
    PyObject *None;
    PyTypeObject *List_Type, *Tuple_Type;
} PyApi;

/* Resolved by coopfmu_python_ready(); valid for the life of the process once it returned 1. */
extern PyApi py;

/* Python running (started from resources/coopfmu_python.cfg, or the host's) and `py` resolved; on failure `why`
 * says what is missing and how to fix it. Thread-safe; a start-up failure that cannot be retried is remembered. */
int coopfmu_python_ready(const char *resources_dir, char *why, size_t why_len);

/* The interpreter can run code now: initialized and not finalizing (a host may have finalized it). */
int coopfmu_python_usable(void);

/* The interpreter was running for this library and is not usable any more (finalized by the host). */
int coopfmu_python_lost(void);

/* The pending Python exception as "Type: message" (cleared); "" when there is none. GIL held. */
void coopfmu_python_error(char *out, size_t size);

#endif
