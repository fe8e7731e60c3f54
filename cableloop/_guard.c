/* cableloop_guard: argument checks in front of the ahead-of-time kernels (cableloop/_jit.py).
 *
 * numba's pycc wrappers unbox their arguments without checking them: a 2-D array where a 1-D
 * one is declared, an int64 array for a float64 one or a strided view is read with the wrong
 * layout (wrong numbers or a crash). numba's JIT dispatcher would compile another
 * specialisation instead. Guard(fn, spec, fallback) calls fn only when every positional
 * argument is what its signature declares, else fallback (which moves the process to the JIT).
 *
 * spec: one letter per argument, an array's followed by its ndim (1-9):
 *   f  float    a Python float (numpy.float64 is one)
 *   i  int64    a Python int, not a bool
 *   b  boolean  True or False
 *   F  float64 array, I  int64 array, B  bool array: an exact ndarray of that dtype and ndim,
 *      C-contiguous, aligned and writeable (numba's mutable 'C' arrays)
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stddef.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#include <structmember.h>

typedef struct {
    PyObject_HEAD
    vectorcallfunc vectorcall;
    PyObject *fn;
    PyObject *fallback;
    PyObject *py_func; /* the kernel's Python source function, as on a numba dispatcher */
    char *spec;      /* one code per argument, arrays as two characters */
    Py_ssize_t nargs;
} Guard;

static int array_ok(PyObject *o, int typenum, int ndim) {
    if (Py_TYPE(o) != &PyArray_Type)
        return 0;
    PyArrayObject *a = (PyArrayObject *)o;
    const int need = NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_ALIGNED | NPY_ARRAY_WRITEABLE;
    return PyArray_NDIM(a) == ndim && PyArray_TYPE(a) == typenum && (PyArray_FLAGS(a) & need) == need
           && PyArray_ISNOTSWAPPED(a);
}

static int args_ok(const Guard *g, PyObject *const *args) {
    const char *s = g->spec;
    for (Py_ssize_t k = 0; k < g->nargs; k++) {
        PyObject *o = args[k];
        switch (*s++) {
        case 'f': if (!PyFloat_Check(o)) return 0; break;
        case 'i': if (!PyLong_Check(o) || PyBool_Check(o)) return 0; break;
        case 'b': if (!PyBool_Check(o)) return 0; break;
        case 'F': if (!array_ok(o, NPY_FLOAT64, *s++ - '0')) return 0; break;
        case 'I': if (!array_ok(o, NPY_INT64, *s++ - '0')) return 0; break;
        case 'B': if (!array_ok(o, NPY_BOOL, *s++ - '0')) return 0; break;
        default: return 0;
        }
    }
    return 1;
}

static PyObject *guard_vectorcall(PyObject *self, PyObject *const *args, size_t nargsf, PyObject *kwnames) {
    Guard *g = (Guard *)self;
    PyObject *target = g->fallback;
    if (kwnames == NULL && PyVectorcall_NARGS(nargsf) == g->nargs && args_ok(g, args))
        target = g->fn;
    return PyObject_Vectorcall(target, args, nargsf, kwnames);
}

static Py_ssize_t spec_nargs(const char *s) {
    Py_ssize_t n = 0;
    while (*s) {
        char c = *s++;
        if (c == 'F' || c == 'I' || c == 'B') {
            if (*s < '1' || *s > '9')
                return -1;
            s++;
        } else if (c != 'f' && c != 'i' && c != 'b') {
            return -1;
        }
        n++;
    }
    return n;
}

static PyObject *guard_new(PyTypeObject *type, PyObject *args, PyObject *kwds) {
    PyObject *fn, *fallback;
    const char *spec;
    (void)kwds;
    if (!PyArg_ParseTuple(args, "OsO:Guard", &fn, &spec, &fallback))
        return NULL;
    Py_ssize_t n = spec_nargs(spec);
    if (n < 0) {
        PyErr_Format(PyExc_ValueError, "Guard: bad argument spec %R", PyTuple_GET_ITEM(args, 1));
        return NULL;
    }
    Guard *g = (Guard *)type->tp_alloc(type, 0);
    if (g == NULL)
        return NULL;
    g->spec = PyMem_Malloc(strlen(spec) + 1);
    if (g->spec == NULL) {
        Py_DECREF(g);
        return PyErr_NoMemory();
    }
    strcpy(g->spec, spec);
    g->nargs = n;
    Py_INCREF(fn);
    Py_INCREF(fallback);
    g->fn = fn;
    g->fallback = fallback;
    g->vectorcall = guard_vectorcall;
    return (PyObject *)g;
}

static void guard_dealloc(Guard *g) {
    Py_XDECREF(g->fn);
    Py_XDECREF(g->fallback);
    Py_XDECREF(g->py_func);
    PyMem_Free(g->spec);
    Py_TYPE(g)->tp_free((PyObject *)g);
}

static PyObject *guard_check(PyObject *self, PyObject *args) {
    /* check(*args): would these arguments reach fn? (for tests) */
    Guard *g = (Guard *)self;
    if (PyTuple_GET_SIZE(args) != g->nargs)
        Py_RETURN_FALSE;
    return PyBool_FromLong(args_ok(g, &PyTuple_GET_ITEM(args, 0)));
}

static PyMethodDef guard_methods[] = {
    {"check", guard_check, METH_VARARGS, "check(*args) -> bool: these arguments would reach the compiled function"},
    {NULL, NULL, 0, NULL},
};

static PyObject *guard_spec(Guard *g, void *closure) {
    (void)closure;
    return PyUnicode_FromString(g->spec);
}

static PyGetSetDef guard_getset[] = {
    {"spec", (getter)guard_spec, NULL, "the argument spec", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyMemberDef guard_members[] = {
    {"py_func", T_OBJECT, offsetof(Guard, py_func), 0, "the kernel's Python function (None until set)"},
    {NULL, 0, 0, 0, NULL},
};

static PyTypeObject GuardType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "cableloop_guard.Guard",
    .tp_basicsize = sizeof(Guard),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_VECTORCALL,
    .tp_doc = "Guard(fn, spec, fallback): fn(*args) if the arguments match spec, else fallback(*args)",
    .tp_new = guard_new,
    .tp_dealloc = (destructor)guard_dealloc,
    .tp_call = PyVectorcall_Call,
    .tp_vectorcall_offset = offsetof(Guard, vectorcall),
    .tp_methods = guard_methods,
    .tp_getset = guard_getset,
    .tp_members = guard_members,
};

static struct PyModuleDef guard_module = {PyModuleDef_HEAD_INIT, "cableloop_guard", NULL, -1, NULL, NULL, NULL, NULL,
                                          NULL};

PyMODINIT_FUNC PyInit_cableloop_guard(void) {
    import_array();
    if (PyType_Ready(&GuardType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&guard_module);
    if (m == NULL)
        return NULL;
    Py_INCREF(&GuardType);
    if (PyModule_AddObject(m, "Guard", (PyObject *)&GuardType) < 0) {
        Py_DECREF(&GuardType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
