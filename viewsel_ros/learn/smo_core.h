/* libsvm's SMO for one dual problem, shared by the compiled SVM solver (smo_loop.c) and the forest's
 * node kernel (forest_node.c): the iterations and the bias, one rule in one place.
 *
 * Problem: min 1/2 a^T Q a - sum(a), Q_st = y_s y_t K_st, 0 <= a_s <= C_s, y^T a = 0 (K: n x n,
 * row-major). F_t = y_t - sum_s a_s y_s K_ts is -y_t times the gradient. Entries with C = 0 and
 * a = 0 are in neither working set (padding). The caller starts from a = 0, F = y.
 */
#ifndef VIEWSEL_SMO_CORE_H
#define VIEWSEL_SMO_CORE_H

#include <Python.h>
#include <math.h>

#define TAU 1e-12 /* libsvm's TAU: the curvature of a pair whose K_ii + K_jj - 2 K_ij <= 0 */

static int in_up(double a, double c, double y) { return y > 0 ? a < c : a > 0; }
static int in_low(double a, double c, double y) { return y > 0 ? a > 0 : a < c; }

/* One problem to convergence (or max_iter steps); returns 1 if it converged. Scratch: ``up``, ``low``
 * (n bytes each: working-set membership, updated for the two entries a step moves) and ``diag`` (n
 * doubles: K's diagonal, read contiguously by every step). */
static int solve_one(const double *K, Py_ssize_t n, const double *y, const double *C, double *a,
                     double *F, double tol, long max_iter, char *up, char *low, double *diag)
{
    Py_ssize_t s;
    for (s = 0; s < n; s++) {
        up[s] = (char)in_up(a[s], C[s], y[s]);
        low[s] = (char)in_low(a[s], C[s], y[s]);
        diag[s] = K[s * n + s];
    }
    /* i: the first largest F on I_up; Fmin: the smallest F on I_low (F is finite); after the first
     * step they are found in the same pass that updates F */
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
    for (long it = 0; it < max_iter; it++) {
        if (i < 0 || Fmin == HUGE_VAL || !(Fi - Fmin >= tol))
            return 1;
        const double *Ki = K + i * n;
        const double Kii = diag[i];
        Py_ssize_t j = 0;
        double best = 0.0, quad_j = TAU;
        for (s = 0; s < n; s++) {
            double d = Fi - F[s];
            if (!low[s] || !(d > 0)) /* so s != i */
                continue;
            double q = (Kii + diag[s]) - 2.0 * Ki[s];
            if (q <= 0)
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
        i = -1;
        Fi = -HUGE_VAL;
        Fmin = HUGE_VAL;
        for (s = 0; s < n; s++) {
            double f = F[s] - (Ki[s] - Kj[s]) * t;
            F[s] = f;
            double fu = up[s] ? f : -HUGE_VAL, fl = low[s] ? f : HUGE_VAL;
            if (fu > Fi) {
                i = s;
                Fi = fu;
            }
            Fmin = fl < Fmin ? fl : Fmin;
        }
    }
    return 0;
}

/* libsvm's rho of a solved problem (the decision function is sum_s a_s y_s K(x_s, x) - rho): the mean
 * of y * gradient over the free vectors, else the middle of the feasible interval. ``valid``: which
 * entries are real (NULL: all n). */
static double smo_rho(Py_ssize_t n, const double *y, const double *C, const unsigned char *valid,
                      const double *a, const double *F)
{
    double sum_free = 0.0, ub = HUGE_VAL, lb = -HUGE_VAL;
    Py_ssize_t nfree = 0;
    for (Py_ssize_t s = 0; s < n; s++) {
        if (valid != NULL && !valid[s])
            continue;
        double yG = -F[s];
        int at_up = a[s] >= C[s], at_low = a[s] <= 0, pos = y[s] > 0;
        if (!at_up && !at_low) {
            sum_free += yG;
            nfree++;
        }
        if ((at_up && !pos) || (at_low && pos))
            ub = yG < ub ? yG : ub;
        if ((at_up && pos) || (at_low && !pos))
            lb = yG > lb ? yG : lb;
    }
    if (nfree > 0)
        return sum_free / (double)nfree;
    int fin_u = isfinite(ub), fin_l = isfinite(lb);
    if (fin_u && fin_l)
        return 0.5 * (ub + lb);
    return fin_u ? ub : (fin_l ? lb : 0.0);
}

#endif
