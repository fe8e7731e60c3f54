/* numba's pycc runtime mixin (numba/pycc/modulemixin.c) with a memo in front of numba_unpickle.
 *
 * Boxing a returned array embeds the array's Python class as a pickled constant, and pycc's
 * numba_unpickle runs pickle.loads on it at every call (numba's JIT memoises it): about 0.5 µs
 * per returned array. A class unpickles to the same object every time, so a class is kept per
 * constant (its address in the module); anything else is unpickled at each call, as numba's
 * mixin does.
 *
 * Built by cableloop.app.aot_build in place of modulemixin.c, with numba's pycc directory on the
 * include path and numba's own macros (PYCC_MODULE_NAME, PYCC_USE_NRT, ...).
 */
#define numba_unpickle cableloop_unpickle_uncached
#include "modulemixin.c"
#undef numba_unpickle

#define CABLELOOP_MEMO 64

static struct {
    const char *data;
    PyObject *obj;
} memo[CABLELOOP_MEMO];
static int memo_used;

/* Called with the GIL held (the wrappers box and unbox under it). */
NUMBA_EXPORT_FUNC(PyObject *)
numba_unpickle(const char *data, int n, const char *hashed)
{
    for (int k = 0; k < memo_used; k++) {
        if (memo[k].data == data) {
            Py_INCREF(memo[k].obj);
            return memo[k].obj;
        }
    }
    PyObject *obj = cableloop_unpickle_uncached(data, n, hashed);
    if (obj != NULL && PyType_Check(obj) && memo_used < CABLELOOP_MEMO) {
        Py_INCREF(obj);
        memo[memo_used].data = data;
        memo[memo_used].obj = obj;
        memo_used++;
    }
    return obj;
}
