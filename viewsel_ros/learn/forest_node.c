/* The forest's node SVMs, compiled (viewsel_ros.learn.forest, issue 13).
 *
 * A node of a discriminative tree tries P candidate patches; each candidate's SVM is scored by its
 * out-of-fold decisions on the node's images (node_folds folds) and the chosen one is refitted on
 * all of them. For every candidate this kernel does, on the candidate's own n images (no padding,
 * all of it in cache, the GIL released):
 *
 *   1. its raw rectangle Gram matrix: Kr[s, t] = Kraw[gid][rows[s], rows[t]] (float32 -> float64);
 *   2. centring on the node's bootstrap-weighted mean and scaling to unit mean squared norm:
 *      Kc = (Kr - Kw 1^T - 1 Kw^T + cc) / nu + Ka, with wn = W / sum(W), Kw = Kr wn, cc = wn^T Kw,
 *      nu = sum_s wn_s Kc_ss (a patch with nu <= 1e-12 sum_s wn_s Kr_ss is degenerate: ok = 0, nu = 1)
 *      and Ka the node's weighted ancestor Gram matrix;
 *   3. for each fold f < kf: the balanced, bootstrap-weighted C-SVM on the images with fold != f
 *      (box C * W_s * W / (2 W_side(s)); 0 for a side with no weight), solved by smo_core.h's SMO
 *      and bias on exactly those images, and its decisions on the held-out images (fold == f).
 *
 * Before issue 13's kernel, numpy did steps 1-3 on arrays padded to the largest node of a level
 * (the same arithmetic; sums in another order, so forests differ in the last bits: the accuracy
 * before and after, on the same paired 10 x 10 splits, is in the README's forest section).
 *
 * candidates(Kraw, gid, node_of, rows, nimg, W, fold, kf, Ka, ypm, C, tol, max_iter,
 *            oof, nu, ok, alpha, bias, G, M, B, J, n_max, kfm) -> problems not converged within max_iter steps
 *   Kraw (G, M, M) float32; gid, node_of (B,) int64; rows, fold (J, n_max) int64; nimg, kf (J,) int64;
 *   W (J, n_max), Ka (J, n_max, n_max), ypm (B, n_max) float64 (targets +-1).
 *   Candidate b belongs to node j = node_of[b], which has nimg[j] images rows[j, :nimg[j]] (indices
 *   into Kraw's rows), bootstrap counts W[j], folds fold[j] (-1: in every training part) and kf[j]
 *   folds. Written: oof (B, n_max) the held-out decisions (0 where no fold holds an image out),
 *   nu (B,), ok (B,) uint8, alpha (B, kfm, n_max) the dual coefficients of every fold (0 off its
 *   training part) and bias (B, kfm) its intercept (0 for f >= kf[j]).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

#include "pybufs.h"
#include "smo_core.h"

typedef struct {
    double *Kc, *Kp, *wn, *Kw, *y, *C, *a, *F;
    double *diag; /* the SMO's scratch */
    Py_ssize_t *T;
    char *up, *low;
} scratch;

/* Steps 1-2: the candidate's centred, scaled Gram matrix in s->Kc (n x n); returns ok. */
static int centred_gram(const float *Kg, Py_ssize_t M, const int64_t *rows, Py_ssize_t n, const double *W,
                        const double *Ka, Py_ssize_t n_max, scratch *s, double *nu_out)
{
    double *Kc = s->Kc, *wn = s->wn, *Kw = s->Kw;
    double wsum = 0.0;
    for (Py_ssize_t i = 0; i < n; i++)
        wsum += W[i];
    for (Py_ssize_t i = 0; i < n; i++)
        wn[i] = W[i] / wsum;
    double cc = 0.0, raw_diag = 0.0;
    for (Py_ssize_t i = 0; i < n; i++) {
        const float *Krow = Kg + rows[i] * M;
        double *Ci = Kc + i * n, kw = 0.0;
        for (Py_ssize_t t = 0; t < n; t++) {
            Ci[t] = (double)Krow[rows[t]];
            kw += Ci[t] * wn[t];
        }
        Kw[i] = kw;
        raw_diag += Ci[i] * wn[i];
    }
    for (Py_ssize_t i = 0; i < n; i++)
        cc += Kw[i] * wn[i];
    double nu = 0.0;
    for (Py_ssize_t i = 0; i < n; i++) {
        double *Ci = Kc + i * n;
        for (Py_ssize_t t = 0; t < n; t++)
            Ci[t] = ((Ci[t] - Kw[i]) - Kw[t]) + cc;
        nu += Ci[i] * wn[i];
    }
    int ok = nu > 1e-12 * (raw_diag > 1e-300 ? raw_diag : 1e-300);
    if (!ok)
        nu = 1.0;
    for (Py_ssize_t i = 0; i < n; i++) {
        double *Ci = Kc + i * n;
        const double *Ai = Ka + i * n_max;
        for (Py_ssize_t t = 0; t < n; t++)
            Ci[t] = Ci[t] / nu + Ai[t];
    }
    *nu_out = nu;
    return ok;
}

/* Step 3 for fold f: the SVM on the images with fold != f, its alpha (unpacked) and bias, and the
 * decisions of the held-out images added to oof. Returns 1 if the solver did not converge. */
static int fold_svm(Py_ssize_t n, const int64_t *fold, int64_t f, const double *W, const double *ypm, double Cpar,
                    double tol, long max_iter, scratch *s, double *alpha, double *bias, double *oof)
{
    Py_ssize_t w = 0;
    double pos = 0.0, neg = 0.0;
    for (Py_ssize_t i = 0; i < n; i++) {
        if (fold[i] == f)
            continue;
        s->T[w++] = i;
        if (ypm[i] > 0)
            pos += W[i];
        else
            neg += W[i];
    }
    if (w == 0)
        return 0;
    double tot = pos + neg;
    for (Py_ssize_t u = 0; u < w; u++) {
        Py_ssize_t i = s->T[u];
        double side = ypm[i] > 0 ? tot / (2.0 * pos) : tot / (2.0 * neg);
        s->y[u] = ypm[i];
        s->C[u] = isfinite(side) ? Cpar * W[i] * side : 0.0;
        s->a[u] = 0.0;
        s->F[u] = ypm[i];
        const double *Ki = s->Kc + i * n;
        double *Kpu = s->Kp + u * w;
        for (Py_ssize_t v = 0; v < w; v++)
            Kpu[v] = Ki[s->T[v]];
    }
    int stuck = !solve_one(s->Kp, w, s->y, s->C, s->a, s->F, tol, max_iter, s->up, s->low, s->diag);
    double b = -smo_rho(w, s->y, s->C, NULL, s->a, s->F);
    *bias = b;
    for (Py_ssize_t u = 0; u < w; u++) {
        alpha[s->T[u]] = s->a[u];
        s->a[u] *= s->y[u]; /* a_u y_u for the decisions */
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        if (fold[i] != f)
            continue;
        const double *Ki = s->Kc + i * n;
        double d = 0.0;
        for (Py_ssize_t u = 0; u < w; u++)
            d += Ki[s->T[u]] * s->a[u];
        oof[i] += d + b;
    }
    return stuck;
}

static PyObject *candidates(PyObject *self, PyObject *args)
{
    PyObject *oKr, *ogid, *onode, *orows, *onimg, *oW, *ofold, *okf, *oKa, *oy, *ooof, *onu, *ook, *oa, *ob;
    double Cpar, tol;
    long max_iter;
    Py_ssize_t G, M, B, J, n_max, kfm;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOddlOOOOOnnnnnn", &oKr, &ogid, &onode, &orows, &onimg, &oW, &ofold, &okf,
                          &oKa, &oy, &Cpar, &tol, &max_iter, &ooof, &onu, &ook, &oa, &ob, &G, &M, &B, &J, &n_max, &kfm))
        return NULL;
    if (G < 0 || M < 0 || B < 0 || J < 0 || n_max < 1 || kfm < 1) {
        PyErr_SetString(PyExc_ValueError, "forest_node.candidates: bad sizes");
        return NULL;
    }
    pybufs bs = {.n = 0, .func = "forest_node.candidates"};
    const float *Kraw = pybufs_get(&bs, oKr, 0, G * M * M * 4, "Kraw");
    const int64_t *gid = Kraw ? pybufs_get(&bs, ogid, 0, B * 8, "gid") : NULL;
    const int64_t *node_of = gid ? pybufs_get(&bs, onode, 0, B * 8, "node_of") : NULL;
    const int64_t *rows = node_of ? pybufs_get(&bs, orows, 0, J * n_max * 8, "rows") : NULL;
    const int64_t *nimg = rows ? pybufs_get(&bs, onimg, 0, J * 8, "nimg") : NULL;
    const double *W = nimg ? pybufs_get(&bs, oW, 0, J * n_max * 8, "W") : NULL;
    const int64_t *fold = W ? pybufs_get(&bs, ofold, 0, J * n_max * 8, "fold") : NULL;
    const int64_t *kf = fold ? pybufs_get(&bs, okf, 0, J * 8, "kf") : NULL;
    const double *Ka = kf ? pybufs_get(&bs, oKa, 0, J * n_max * n_max * 8, "Ka") : NULL;
    const double *ypm = Ka ? pybufs_get(&bs, oy, 0, B * n_max * 8, "ypm") : NULL;
    double *oof = ypm ? pybufs_get(&bs, ooof, 1, B * n_max * 8, "oof") : NULL;
    double *nu = oof ? pybufs_get(&bs, onu, 1, B * 8, "nu") : NULL;
    unsigned char *ok = nu ? pybufs_get(&bs, ook, 1, B, "ok") : NULL;
    double *alpha = ok ? pybufs_get(&bs, oa, 1, B * kfm * n_max * 8, "alpha") : NULL;
    double *bias = alpha ? pybufs_get(&bs, ob, 1, B * kfm * 8, "bias") : NULL;
    char *mem = NULL;
    Py_ssize_t left = -1;
    if (bias == NULL)
        goto done;
    for (Py_ssize_t j = 0; j < J; j++) {
        if (nimg[j] < 1 || nimg[j] > n_max || kf[j] < 1 || kf[j] > kfm) {
            PyErr_Format(PyExc_ValueError, "forest_node.candidates: node %zd has %lld images (1..%zd) and %lld folds (1..%zd)",
                         j, (long long)nimg[j], n_max, (long long)kf[j], kfm);
            goto done;
        }
        for (Py_ssize_t i = 0; i < nimg[j]; i++) {
            if (rows[j * n_max + i] < 0 || rows[j * n_max + i] >= M) {
                PyErr_Format(PyExc_IndexError, "forest_node.candidates: rows[%zd, %zd] is outside 0..%zd", j, i, M - 1);
                goto done;
            }
        }
    }
    for (Py_ssize_t b = 0; b < B; b++) {
        if (gid[b] < 0 || gid[b] >= G || node_of[b] < 0 || node_of[b] >= J) {
            PyErr_Format(PyExc_IndexError, "forest_node.candidates: candidate %zd has gid %lld (0..%zd) and node %lld (0..%zd)",
                         b, (long long)gid[b], G - 1, (long long)node_of[b], J - 1);
            goto done;
        }
    }
    size_t nn = (size_t)n_max;
    mem = PyMem_RawMalloc(sizeof(double) * (2 * nn * nn + 8 * nn) + sizeof(Py_ssize_t) * nn + 2 * nn);
    if (mem == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    scratch s;
    s.Kc = (double *)mem;
    s.Kp = s.Kc + nn * nn;
    s.wn = s.Kp + nn * nn;
    s.Kw = s.wn + nn;
    s.y = s.Kw + nn;
    s.C = s.y + nn;
    s.a = s.C + nn;
    s.F = s.a + nn;
    s.diag = s.F + nn;
    s.T = (Py_ssize_t *)(s.F + 3 * nn);
    s.up = (char *)(s.T + nn);
    s.low = s.up + nn;
    left = 0;
    Py_BEGIN_ALLOW_THREADS
    memset(oof, 0, sizeof(double) * (size_t)(B * n_max));
    memset(alpha, 0, sizeof(double) * (size_t)(B * kfm * n_max));
    memset(bias, 0, sizeof(double) * (size_t)(B * kfm));
    for (Py_ssize_t b = 0; b < B; b++) {
        Py_ssize_t j = node_of[b], n = nimg[j];
        ok[b] = (unsigned char)centred_gram(Kraw + gid[b] * M * M, M, rows + j * n_max, n, W + j * n_max,
                                            Ka + j * n_max * n_max, n_max, &s, &nu[b]);
        for (Py_ssize_t f = 0; f < kf[j]; f++)
            left += fold_svm(n, fold + j * n_max, f, W + j * n_max, ypm + b * n_max, Cpar, tol, max_iter, &s,
                             alpha + (b * kfm + f) * n_max, bias + b * kfm + f, oof + b * n_max);
    }
    Py_END_ALLOW_THREADS
done:
    PyMem_RawFree(mem);
    pybufs_release(&bs);
    return left < 0 ? NULL : PyLong_FromSsize_t(left);
}

static PyMethodDef methods[] = {
    {"candidates", candidates, METH_VARARGS,
     "candidates(Kraw, gid, node_of, rows, nimg, W, fold, kf, Ka, ypm, C, tol, max_iter, oof, nu, ok, alpha, bias, "
     "G, M, B, J, n_max, kfm) -> problems not converged (see the file's header)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "forest_node", "The forest's node SVMs, compiled.", -1, methods};

PyMODINIT_FUNC PyInit_forest_node(void) { return PyModule_Create(&module); }
