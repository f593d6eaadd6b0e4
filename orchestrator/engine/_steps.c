/* The master's macro-step loop in C: the planned FMI calls of a run of macro steps, made without
 * a Python operation between them.
 *
 * The master plans each macro step once as a list of calls (orchestrator.engine.exchange.planner);
 * orchestrator.engine.stepper turns that list into a table of `entry` (below) and calls `run`, which
 * makes the same calls in the same order, with the same arguments, as the Python loop of
 * orchestrator.engine.master, and copies the stage buffer into the next row after each recorded step.
 * The time of step k is computed as in Python, start + k * h in doubles (built with
 * -ffp-contract=off: no fused multiply-add), so both loops pass the same bits to every FMU.
 *
 * As ctypes does: a call into a library loaded with ctypes.PyDLL (a pythonfmu FMU, which runs
 * Python) keeps the GIL and is checked for a Python exception afterwards; a call into any other
 * library releases the GIL around the call. A table none of whose calls runs Python (the native
 * FMUs) releases the GIL once for the whole run of steps instead (what ctypes' release and
 * re-acquire around each call cost was most of a native step).
 *
 * run(table, count, now, start, h, first, last, stage, rows, row_size, reached) makes the `count`
 * calls of `table` for each macro step first <= k < last; `now` is the address of the double that
 * the doStep entries read as their current time, set before each step. If `rows` is not 0, the
 * `row_size` bytes at `stage` are copied to rows + (k - first) * row_size after each step.
 * It returns None when every call returned fmi2OK / fmi3OK, else (k, index, status) of the first
 * call that did not, where index is its place in the table; no further call is made. An
 * fmi3UpdateDiscreteStates that returns OK but asks for another update or to terminate (a clocked
 * run, orchestrator.engine.clocked) counts as one that did not, with the status ASKED. Either way,
 * and when a call leaves a Python exception (raised), the first step not made in full is written
 * to the Py_ssize_t at `reached`.
 */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdbool.h>
#include <stdint.h>
#include <string.h>

enum kind {
    GET_SET_2 = 1, /* fmi2{Get,Set}<Type>(c, vrs, nvr, values) */
    GET_SET_3 = 2, /* fmi3{Get,Set}<Type>(instance, vrs, nvr, values, nValues) */
    DO_STEP_2 = 3, /* fmi2DoStep(c, *time, *size, flag) */
    DO_STEP_3 = 4, /* fmi3DoStep(instance, *time, *size, flag, event, terminate, early, reached) */
    COPY = 5,      /* memcpy(target, source, bytes): a value from an output to an input buffer */
    INSTANCE_3 = 6, /* fmi3EnterEventMode(instance), fmi3EnterStepMode(instance) */
    UPDATE_3 = 7   /* fmi3UpdateDiscreteStates(instance, needUpdate, terminate, nominals, values,
                      nextEventTimeDefined, nextEventTime) */
};

/* The status of an fmi3UpdateDiscreteStates that returned OK and asked for more (see run). */
#define ASKED 64

/* One planned call; laid out as orchestrator.engine.stepper.Entry. */
typedef struct {
    int64_t kind;
    int64_t keep_gil;
    void *function;
    uintptr_t a[8];
} entry;

typedef int (*get_set_2)(void *, const void *, size_t, void *);
typedef int (*get_set_3)(void *, const void *, size_t, void *, size_t);
typedef int (*do_step_2)(void *, double, double, int);
typedef int (*do_step_3)(void *, double, double, bool, void *, void *, void *, void *);
typedef int (*instance_3)(void *);
typedef int (*update_3)(void *, void *, void *, void *, void *, void *, void *);

static int call(const entry *e)
{
    const uintptr_t *a = e->a;
    switch (e->kind) {
    case GET_SET_2:
        return ((get_set_2)e->function)((void *)a[0], (const void *)a[1], (size_t)a[2], (void *)a[3]);
    case GET_SET_3:
        return ((get_set_3)e->function)((void *)a[0], (const void *)a[1], (size_t)a[2], (void *)a[3],
                                        (size_t)a[4]);
    case DO_STEP_2:
        return ((do_step_2)e->function)((void *)a[0], *(const double *)a[1], *(const double *)a[2],
                                        (int)a[3]);
    case DO_STEP_3:
        return ((do_step_3)e->function)((void *)a[0], *(const double *)a[1], *(const double *)a[2],
                                        a[3] != 0, (void *)a[4], (void *)a[5], (void *)a[6], (void *)a[7]);
    case INSTANCE_3:
        return ((instance_3)e->function)((void *)a[0]);
    case UPDATE_3: {
        int status = ((update_3)e->function)((void *)a[0], (void *)a[1], (void *)a[2], (void *)a[3],
                                             (void *)a[4], (void *)a[5], (void *)a[6]);
        bool more = *(const bool *)a[1], terminate = *(const bool *)a[2];
        return status == 0 && (more || terminate) ? ASKED : status;
    }
    default:
        return -1;
    }
}

/* The steps first <= k < last of the table without Python: every call into a library that runs no
   Python, so the caller has released the GIL once for all of them. Returns -1 when all were made,
   else the index of the call that did not return OK (its step in *failed_step, its status in
   *failed_status). */
static Py_ssize_t run_released(const entry *entries, Py_ssize_t count, double *time, double start, double h,
                               Py_ssize_t first, Py_ssize_t last, const char *stage, char *row,
                               Py_ssize_t row_size, Py_ssize_t *reached, Py_ssize_t *failed_step,
                               int *failed_status)
{
    for (Py_ssize_t k = first; k < last; k++) {
        *time = start + (double)k * h;
        for (Py_ssize_t i = 0; i < count; i++) {
            const entry *e = &entries[i];
            if (e->kind == COPY) {
                memcpy((void *)e->a[0], (const void *)e->a[1], (size_t)e->a[2]);
                continue;
            }
            int status = call(e);
            if (status != 0) {
                *reached = k;
                *failed_step = k;
                *failed_status = status;
                return i;
            }
        }
        if (row != NULL) {
            memcpy(row, stage, (size_t)row_size);
            row += row_size;
        }
        *reached = k + 1;
    }
    return -1;
}

static PyObject *run(PyObject *self, PyObject *args)
{
    unsigned long long table, now, stage, rows, reached_at;
    Py_ssize_t count, first, last, row_size;
    double start, h;
    if (!PyArg_ParseTuple(args, "KnKddnnKKnK", &table, &count, &now, &start, &h, &first, &last, &stage,
                          &rows, &row_size, &reached_at))
        return NULL;
    const entry *entries = (const entry *)(uintptr_t)table;
    double *time = (double *)(uintptr_t)now;
    char *row = (char *)(uintptr_t)rows;
    Py_ssize_t *reached = (Py_ssize_t *)(uintptr_t)reached_at;
    *reached = first;
    bool python = false; /* a call into a library that runs Python (it keeps the GIL) */
    for (Py_ssize_t i = 0; i < count; i++)
        python = python || entries[i].keep_gil;
    if (!python) { /* the GIL released once for the whole run of steps, not around each call */
        Py_ssize_t index, failed_step = 0;
        int failed_status = 0;
        Py_BEGIN_ALLOW_THREADS index = run_released(entries, count, time, start, h, first, last,
                                                    (const char *)(uintptr_t)stage, row, row_size, reached,
                                                    &failed_step, &failed_status);
        Py_END_ALLOW_THREADS
        if (index < 0)
            Py_RETURN_NONE;
        return Py_BuildValue("nni", failed_step, index, failed_status);
    }
    for (Py_ssize_t k = first; k < last; k++) {
        *time = start + (double)k * h;
        for (Py_ssize_t i = 0; i < count; i++) {
            const entry *e = &entries[i];
            int status;
            if (e->kind == COPY) {
                memcpy((void *)e->a[0], (const void *)e->a[1], (size_t)e->a[2]);
                continue;
            }
            if (e->keep_gil) {
                status = call(e);
                if (PyErr_Occurred()) {
                    *reached = k;
                    return NULL;
                }
            } else {
                Py_BEGIN_ALLOW_THREADS status = call(e);
                Py_END_ALLOW_THREADS
            }
            if (status != 0) {
                *reached = k;
                return Py_BuildValue("nni", k, i, status);
            }
        }
        if (row != NULL) {
            memcpy(row, (const void *)(uintptr_t)stage, (size_t)row_size);
            row += row_size;
        }
        *reached = k + 1;
    }
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"run", run, METH_VARARGS, "Make the planned calls of the macro steps first <= k < last."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_steps",
                                    "The master's macro-step loop in C (orchestrator.engine.stepper).", -1,
                                    methods};

/* SOURCE_DIGEST: the SHA-256 of this file, which setup.py computes and defines at build time;
 * orchestrator.engine.stepper runs this loop only if it is that of the _steps.c beside it (an editable
 * install does not rebuild the extension when this file changes) */
#ifndef STEPS_SOURCE_DIGEST
#define STEPS_SOURCE_DIGEST unknown /* built without setup.py: taken for no source */
#endif
#define STRING(x) #x
#define EXPANDED_STRING(x) STRING(x)

PyMODINIT_FUNC PyInit__steps(void)
{
    PyObject *m = PyModule_Create(&module);
    const char *digest = EXPANDED_STRING(STEPS_SOURCE_DIGEST);
    if (m != NULL && (PyModule_AddIntConstant(m, "ENTRY_SIZE", (long)sizeof(entry)) < 0 ||
                      PyModule_AddStringConstant(m, "SOURCE_DIGEST", digest) < 0)) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
