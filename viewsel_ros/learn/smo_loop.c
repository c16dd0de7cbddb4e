/* The SMO iterations of viewsel_ros.learn.smo.smo, compiled (issue 13).
 *
 * libsvm's algorithm (second-order working set selection, libsvm's stopping rule), one problem
 * after another, with the GIL released: every operation is the one the vectorised numpy loop it
 * replaced (learn/smo.py before issue 13's compiled solver) performed, in the same order, so the
 * iterates are the same bit for bit (built with -ffp-contract=off: no fused multiply-add may merge
 * two roundings into one). The bias (libsvm's rho) is computed by the caller, in numpy.
 *
 * Problem p: min 1/2 a^T Q a - sum(a), Q_st = y_s y_t K_st, 0 <= a_s <= C_s, y^T a = 0, with
 * K = K[kof[p]]. F_t = y_t - sum_s a_s y_s K_ts is -y_t times the gradient. Entries with C = 0
 * and a = 0 are in neither working set (padding). The caller starts from a = 0, F = y.
 *
 * solve(K, kof, y, C, alpha, F, B, P, n, tol, max_iter) -> problems not converged within max_iter
 *   K (B, n, n), y, C, alpha, F (P, n): float64, C-contiguous; kof (P,) int64; alpha, F written.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>

#define TAU 1e-12 /* libsvm's TAU: the curvature of a pair whose K_ii + K_jj - 2 K_ij <= 0 */

static int in_up(double a, double c, double y) { return y > 0 ? a < c : a > 0; }
static int in_low(double a, double c, double y) { return y > 0 ? a > 0 : a < c; }

/* One problem to convergence (or max_iter steps); returns 1 if it converged. ``up``, ``low``: n
 * bytes of scratch (working-set membership, updated for the two entries a step moves). */
static int solve_one(const double *K, Py_ssize_t n, const double *y, const double *C, double *a,
                     double *F, double tol, long max_iter, char *up, char *low)
{
    Py_ssize_t s;
    for (s = 0; s < n; s++) {
        up[s] = (char)in_up(a[s], C[s], y[s]);
        low[s] = (char)in_low(a[s], C[s], y[s]);
    }
    for (long it = 0; it < max_iter; it++) {
        /* i: the first largest F on I_up; Fmin: the smallest F on I_low (F is finite) */
        Py_ssize_t i = -1;
        double Fi = -HUGE_VAL, Fmin = HUGE_VAL;
        for (s = 0; s < n; s++) {
            double f = F[s];
            double fu = up[s] ? f : -HUGE_VAL, fl = low[s] ? f : HUGE_VAL;
            if (fu > Fi) {
                i = s;
                Fi = fu;
            }
            Fmin = fl < Fmin ? fl : Fmin;
        }
        if (i < 0 || Fmin == HUGE_VAL || !(Fi - Fmin >= tol))
            return 1;
        const double *Ki = K + i * n;
        const double Kii = Ki[i];
        Py_ssize_t j = 0;
        double best = 0.0, quad_j = TAU;
        for (s = 0; s < n; s++) {
            double d = Fi - F[s];
            if (!low[s] || !(d > 0))
                continue;
            double q = (Kii + K[s * n + s]) - 2.0 * Ki[s];
            if (q <= 0 || s == i)
                q = TAU;
            double v = d * d;
            v /= q;
            if (v > best) {
                best = v;
                j = s;
                quad_j = q;
            }
        }
        double t_star = (Fi - F[j]) / quad_j;
        double yi = y[i], yj = y[j], ai = a[i], aj = a[j], Ci = C[i], Cj = C[j];
        double ub_i = yi > 0 ? Ci - ai : ai;
        double ub_j = yj > 0 ? aj : Cj - aj;
        double ub = ub_i < ub_j ? ub_i : ub_j;
        double t = t_star < ub ? t_star : ub;
        a[i] = t >= ub_i ? (yi > 0 ? Ci : 0.0) : ai + yi * t;
        a[j] = t >= ub_j ? (yj > 0 ? 0.0 : Cj) : aj - yj * t;
        up[i] = (char)in_up(a[i], Ci, yi);
        low[i] = (char)in_low(a[i], Ci, yi);
        up[j] = (char)in_up(a[j], Cj, yj);
        low[j] = (char)in_low(a[j], Cj, yj);
        const double *Kj = K + j * n;
        for (s = 0; s < n; s++)
            F[s] -= (Ki[s] - Kj[s]) * t;
    }
    return 0;
}

static int get(PyObject *obj, Py_buffer *view, int writable, Py_ssize_t nbytes, const char *name)
{
    if (PyObject_GetBuffer(obj, view, (writable ? PyBUF_WRITABLE : PyBUF_SIMPLE) | PyBUF_C_CONTIGUOUS) < 0)
        return -1;
    if (view->len != nbytes) {
        PyErr_Format(PyExc_ValueError, "smo_loop.solve: %s has %zd bytes, expected %zd", name, view->len, nbytes);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

static PyObject *solve(PyObject *self, PyObject *args)
{
    PyObject *oK, *okof, *oy, *oC, *oa, *oF;
    Py_ssize_t B, P, n;
    double tol;
    long max_iter;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOOnnndl", &oK, &okof, &oy, &oC, &oa, &oF, &B, &P, &n, &tol, &max_iter))
        return NULL;
    if (B < 0 || P < 0 || n < 0) {
        PyErr_SetString(PyExc_ValueError, "smo_loop.solve: negative sizes");
        return NULL;
    }
    Py_buffer bK, bkof, by, bC, ba, bF;
    if (get(oK, &bK, 0, B * n * n * 8, "K") < 0)
        return NULL;
    if (get(okof, &bkof, 0, P * 8, "kof") < 0)
        goto e1;
    if (get(oy, &by, 0, P * n * 8, "y") < 0)
        goto e2;
    if (get(oC, &bC, 0, P * n * 8, "C") < 0)
        goto e3;
    if (get(oa, &ba, 1, P * n * 8, "alpha") < 0)
        goto e4;
    if (get(oF, &bF, 1, P * n * 8, "F") < 0)
        goto e5;
    const int64_t *kof = (const int64_t *)bkof.buf;
    for (Py_ssize_t p = 0; p < P; p++) {
        if (kof[p] < 0 || kof[p] >= B) {
            PyErr_Format(PyExc_IndexError, "smo_loop.solve: kof[%zd] = %lld is outside 0..%zd", p, (long long)kof[p], B - 1);
            goto e6;
        }
    }
    char *scratch = PyMem_RawMalloc(2 * (size_t)(n > 0 ? n : 1));
    if (scratch == NULL) {
        PyErr_NoMemory();
        goto e6;
    }
    Py_ssize_t left = 0;
    Py_BEGIN_ALLOW_THREADS
    const double *K = (const double *)bK.buf, *y = (const double *)by.buf, *C = (const double *)bC.buf;
    double *a = (double *)ba.buf, *F = (double *)bF.buf;
    for (Py_ssize_t p = 0; p < P; p++)
        left += !solve_one(K + kof[p] * n * n, n, y + p * n, C + p * n, a + p * n, F + p * n, tol, max_iter,
                           scratch, scratch + n);
    Py_END_ALLOW_THREADS
    PyMem_RawFree(scratch);
    PyBuffer_Release(&bF);
    PyBuffer_Release(&ba);
    PyBuffer_Release(&bC);
    PyBuffer_Release(&by);
    PyBuffer_Release(&bkof);
    PyBuffer_Release(&bK);
    return PyLong_FromSsize_t(left);
e6:
    PyBuffer_Release(&bF);
e5:
    PyBuffer_Release(&ba);
e4:
    PyBuffer_Release(&bC);
e3:
    PyBuffer_Release(&by);
e2:
    PyBuffer_Release(&bkof);
e1:
    PyBuffer_Release(&bK);
    return NULL;
}

static PyMethodDef methods[] = {
    {"solve", solve, METH_VARARGS,
     "solve(K, kof, y, C, alpha, F, B, P, n, tol, max_iter) -> problems not converged (see the file's header)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "smo_loop", "libsvm's SMO iterations, compiled.", -1, methods};

PyMODINIT_FUNC PyInit_smo_loop(void) { return PyModule_Create(&module); }
