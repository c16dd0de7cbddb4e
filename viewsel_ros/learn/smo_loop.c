/* The SMO iterations of viewsel_ros.learn.smo.smo, compiled (issue 13).
 *
 * libsvm's algorithm (second-order working set selection, libsvm's stopping rule and bias), one
 * problem after another, with the GIL released; the algorithm itself is smo_core.h (shared with
 * the forest's node kernel, forest_node.c). Every operation of the iterations is the one the
 * vectorised numpy loop it replaced (learn/smo.py before issue 13's compiled solver) performed, in
 * the same order, so the iterates are the same bit for bit (built with -ffp-contract=off: no fused
 * multiply-add may merge two roundings into one).
 *
 * Problem p: smo_core.h's problem with K = K[kof[p]]. The caller starts from a = 0, F = y.
 *
 * solve(K, kof, y, C, valid, alpha, F, rho, B, P, n, tol, max_iter) -> problems not converged within max_iter
 *   K (B, n, n), y, C, alpha, F (P, n): float64, C-contiguous; kof (P,) int64; valid (P, n) uint8;
 *   rho (P,) float64; alpha, F and rho (libsvm's rho: the intercept is -rho) written.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>

#include "pybufs.h"
#include "smo_core.h"

static PyObject *solve(PyObject *self, PyObject *args)
{
    PyObject *oK, *okof, *oy, *oC, *ov, *oa, *oF, *orho;
    Py_ssize_t B, P, n;
    double tol;
    long max_iter;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOOOOnnndl", &oK, &okof, &oy, &oC, &ov, &oa, &oF, &orho, &B, &P, &n, &tol, &max_iter))
        return NULL;
    if (B < 0 || P < 0 || n < 0) {
        PyErr_SetString(PyExc_ValueError, "smo_loop.solve: negative sizes");
        return NULL;
    }
    pybufs bs = {.n = 0, .func = "smo_loop.solve"};
    const double *K = pybufs_get(&bs, oK, 0, B * n * n * 8, "K");
    const int64_t *kof = K ? pybufs_get(&bs, okof, 0, P * 8, "kof") : NULL;
    const double *y = kof ? pybufs_get(&bs, oy, 0, P * n * 8, "y") : NULL;
    const double *C = y ? pybufs_get(&bs, oC, 0, P * n * 8, "C") : NULL;
    const unsigned char *v = C ? pybufs_get(&bs, ov, 0, P * n, "valid") : NULL;
    double *a = v ? pybufs_get(&bs, oa, 1, P * n * 8, "alpha") : NULL;
    double *F = a ? pybufs_get(&bs, oF, 1, P * n * 8, "F") : NULL;
    double *rho = F ? pybufs_get(&bs, orho, 1, P * 8, "rho") : NULL;
    double *scratch = NULL; /* n doubles (K's diagonal), then 2n bytes (the working sets) */
    Py_ssize_t left = -1;
    if (rho == NULL)
        goto done;
    for (Py_ssize_t p = 0; p < P; p++) {
        if (kof[p] < 0 || kof[p] >= B) {
            PyErr_Format(PyExc_IndexError, "smo_loop.solve: kof[%zd] = %lld is outside 0..%zd", p, (long long)kof[p], B - 1);
            goto done;
        }
    }
    scratch = PyMem_RawMalloc((sizeof(double) + 2) * (size_t)(n > 0 ? n : 1));
    if (scratch == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    left = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t p = 0; p < P; p++) {
        left += !solve_one(K + kof[p] * n * n, n, y + p * n, C + p * n, a + p * n, F + p * n, tol, max_iter,
                           (char *)(scratch + n), (char *)(scratch + n) + n, scratch);
        rho[p] = smo_rho(n, y + p * n, C + p * n, v + p * n, a + p * n, F + p * n);
    }
    Py_END_ALLOW_THREADS
done:
    PyMem_RawFree(scratch);
    pybufs_release(&bs);
    return left < 0 ? NULL : PyLong_FromSsize_t(left);
}

static PyMethodDef methods[] = {
    {"solve", solve, METH_VARARGS,
     "solve(K, kof, y, C, valid, alpha, F, rho, B, P, n, tol, max_iter) -> problems not converged (see the file's header)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "smo_loop", "libsvm's SMO iterations, compiled.", -1, methods};

PyMODINIT_FUNC PyInit_smo_loop(void) { return PyModule_Create(&module); }
