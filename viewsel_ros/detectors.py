"""Per-view outcome detectors: a class-balanced linear SVM on standardized features.

Two faces, one solver:

* :class:`SVMDetector` is the public, scikit-learn style estimator (``fit`` / ``predict`` /
  ``decision_function`` / ``predict_proba``) that the model bundle stores as plain arrays
  (:meth:`SVMDetector.to_arrays`, :meth:`SVMDetector.from_arrays`). Its prediction math is
  :mod:`viewsel_ros.linear`'s (numpy only, no scikit-learn import), which
  :class:`~viewsel_ros.linear.LinearDetectorRuntime` uses at run time on the same arrays.
* :func:`oof_decisions` is the fast "fit and predict many folds" path used by cross-validation:
  it standardizes every fold on its own training rows, builds every fold's Gram matrix with a few
  large matrix products, and solves all the folds' SVM duals at once.

Why a dual solver of our own: the data have m (a few dozen trials) << D (1280 or 17920 features),
so the SVM is solved in its dual on the m x m Gram matrix ``K = Z Z^T`` of the standardized
features ``Z`` and the primal weights are recovered as ``coef = (alpha * y) @ Z``. scikit-learn's
``SVC(kernel="precomputed")`` solves exactly this problem with libsvm, but costs about 0.95 ms per
fit of 36 trials, almost all of it Python-side validation (libsvm itself takes ~30 us); LinearSVC
(dual) costs ~1.5 ms. A nested 10 x 10 cross-validation of 20 views needs ~22 000 fits, so both
would take 20-35 s on their own; :func:`oof_decisions` costs ~0.25 ms per fold *including* the
fold's standardization, Gram matrix and prediction (``bench/bench_evaluate_core.py``).
:func:`_smo` is libsvm's algorithm (SMO with second-order working set selection, the same
stopping rule and the same bias rule) vectorised over a batch of problems;
it agrees with ``SVC(kernel="linear", class_weight="balanced")`` to the solver tolerance (see
``test/test_detectors.py``) and both faces use it, so CV figures and deployed detectors come from the
same code.
:func:`fold_grams`, :func:`fold_grams_views` and :func:`solve_shared_grams` expose the fold Gram
matrices and the batched solver to callers that train many label vectors on shared features (the
active selector's n SVMs per candidate view).

Conventions: labels are class-name strings; ``classes_`` is sorted. Two classes use one decision
function (positive means ``classes_[1]``); more classes use one-vs-rest, each binary problem
balanced on its own (positives and negatives weigh the same in total). The hinge loss weight of a
trial is ``C * n / (2 * n_its_side)`` (scikit-learn's ``class_weight="balanced"``).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.exceptions import ConvergenceWarning
from sklearn.model_selection import StratifiedKFold

from .errors import ConfigError, DataError
from .linear import (
    SVM_ARRAYS_FORMAT,
    LinearDetectorRuntime,
    check_detector_arrays,
    decisions_to_index,
    linear_decisions,
    proba_from_decisions,
    sigmoid,
)

__all__ = [
    "ARRAYS_FORMAT",
    "SVMDetector",
    "decisions_to_index",
    "fold_grams",
    "fold_grams_views",
    "oof_decisions",
    "solve_shared_grams",
    "standardize_stats",
]

#: Value of the ``format`` entry of :meth:`SVMDetector.to_arrays`.
ARRAYS_FORMAT = SVM_ARRAYS_FORMAT

_EPS = float(np.finfo(np.float64).eps)
_TAU = 1e-12  # libsvm's TAU: curvature used when a pair's K_ii + K_jj - 2 K_ij <= 0
_FAR = 1e300  # sentinel of masked entries in the SMO loop (finite, so 0 * _FAR == 0)
_CALIBRATIONS = ("sigmoid", "none")
# Memory budget (bytes) of one block of folds' Gram matrices in the fast path.
_BLOCK_BYTES = 64 * 2**20
# Largest trial count for which fold Gram matrices are built from pair products (see _fold_kernels).
_PAIR_MAX_TRIALS = 128


# ----------------------------------------------------------------------------- helpers
def _as_2d(X: Any, where: str) -> np.ndarray:
    """Validate a (n, D) feature matrix of finite numbers; return it as C-contiguous float64."""
    try:
        A = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(where, "features are not numeric", "pass a float array shaped (trials, D)") from None
    if A.ndim != 2:
        raise DataError(where, f"features must be 2-D (trials, D), got shape {A.shape}",
                        "pass one view's features, e.g. X[:, view, :]")
    if A.shape[0] == 0 or A.shape[1] == 0:
        raise DataError(where, f"features are empty (shape {A.shape})", "pass at least one trial and one feature")
    if not np.isfinite(A).all():
        bad = int(np.flatnonzero(~np.isfinite(A).all(axis=1))[0])
        raise DataError(where, f"features of trial {bad} contain NaN or infinity",
                        "re-extract the features of that trial or drop it")
    return np.ascontiguousarray(A)


def _scale_from_var(var: np.ndarray, mean_raw: np.ndarray, n: Any,
                    mean_centered: np.ndarray | None = None) -> np.ndarray:
    """Standard deviation with constant features mapped to 1.

    A feature counts as constant when its variance is at the level of the rounding error of its
    mean (``var <= 4 n eps mean^2``); the fast path adds the rounding level of its centred mean.
    """
    ref = mean_raw * mean_raw
    if mean_centered is not None:
        ref = ref + mean_centered * mean_centered
    const = var <= 4.0 * np.asarray(n, dtype=np.float64) * _EPS * ref
    return np.sqrt(np.where(const, 1.0, np.maximum(var, 0.0)))


def standardize_stats(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and scale (population std, constant features -> 1) of the rows of ``X``.

    Args:
        X: (n, D) training features (float64).

    Returns:
        ``(mean, scale)``, both (D,) float64.
    """
    mean = X.mean(axis=0)
    var = np.square(X - mean).mean(axis=0)
    return mean, _scale_from_var(var, mean, X.shape[0])


def _binary_targets(y_idx: np.ndarray, n_classes: int) -> np.ndarray:
    """±1 targets per output: (n_outputs, n). Two classes: +1 for class 1; else one-vs-rest."""
    if n_classes == 2:
        return np.where(y_idx == 1, 1.0, -1.0)[None, :]
    return np.where(y_idx[None, :] == np.arange(n_classes)[:, None], 1.0, -1.0)


def _balanced_C(ypm: np.ndarray, valid: np.ndarray, C: float) -> np.ndarray:
    """Per-trial box constraint ``C * n / (2 n_side)`` (0 on padding). ypm, valid: (P, n)."""
    pos = ((ypm > 0) & valid).sum(axis=1, keepdims=True).astype(np.float64)
    neg = ((ypm < 0) & valid).sum(axis=1, keepdims=True).astype(np.float64)
    n = pos + neg
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(ypm > 0, n / (2.0 * pos), n / (2.0 * neg))
    return np.where(valid, C * w, 0.0)


# ----------------------------------------------------------------------------- the solver
def _smo(K: np.ndarray, kof: np.ndarray, y: np.ndarray, Cb: np.ndarray, valid: np.ndarray,
         tol: float, max_iter: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Solve a batch of C-SVM duals (libsvm's SMO, second-order working set selection).

    Problem p: ``min 1/2 a^T Q a - sum(a)`` with ``Q_ij = y_i y_j K_ij``, ``0 <= a_i <= C_i``,
    ``y^T a = 0``, where ``K = K[kof[p]]``. Padding entries (``valid`` False) must have C = 0.

    Args:
        K: (B, n, n) Gram matrices (float64); several problems may share one.
        kof: (P,) index into K of each problem.
        y: (P, n) targets ±1.
        Cb: (P, n) box constraints.
        valid: (P, n) which entries are real trials.
        tol: stopping tolerance on the maximal KKT violation (libsvm's ``eps``).
        max_iter: iteration cap (default ``max(10000, 100 n)``).

    Returns:
        ``(alpha, b)``: (P, n) dual coefficients and (P,) intercepts; the decision function of
        problem p is ``sum_i alpha_i y_i K(x_i, x) + b``.
    """
    P, n = y.shape
    if max_iter is None:
        max_iter = max(10_000, 100 * n)
    alpha = np.zeros((P, n))
    F = y.astype(np.float64).copy()  # F_t = -y_t * gradient_t = y_t - sum_s alpha_s y_s K_ts
    diag = np.einsum("bii->bi", K)
    # Working copies of the problems still running (compacted as problems converge).
    act = np.arange(P)
    k_act = np.asarray(kof, dtype=np.intp).copy()
    a = alpha.copy()
    Fa = F.copy()
    y_act = y.astype(np.float64)
    C_act = Cb.astype(np.float64)
    pos_act = y_act > 0
    dg = diag[k_act]
    r = np.arange(P)
    # Masked entries get a -/+ _FAR sentinel instead of -/+inf: they are never selected while the
    # set has a member, and a problem whose set is empty stops (its gap is < 0) either way, so the
    # iterates are exactly libsvm's; arithmetic masking is ~10x faster than np.where here.
    neg_act = ~pos_act
    for _ in range(max_iter):
        below_C = a < C_act
        above_0 = a > 0
        up = (pos_act & below_C) | (neg_act & above_0)
        low = (pos_act & above_0) | (neg_act & below_C)
        F_up = Fa - (~up) * _FAR
        i = np.argmax(F_up, axis=1)
        Fi = F_up[r, i]
        F_low_min = (Fa + (~low) * _FAR).min(axis=1)
        going = (Fi - F_low_min) >= tol
        if not going.all():
            done = ~going
            alpha[act[done]] = a[done]
            F[act[done]] = Fa[done]
            keep = np.flatnonzero(going)
            if keep.size == 0:
                act = keep
                break
            act, k_act, y_act, C_act, pos_act, neg_act, dg = (act[keep], k_act[keep], y_act[keep], C_act[keep],
                                                              pos_act[keep], neg_act[keep], dg[keep])
            a, Fa, low, i, Fi = a[keep], Fa[keep], low[keep], i[keep], Fi[keep]
            r = np.arange(act.size)
        Ki = K[k_act, i, :]
        Kii = dg[r, i]
        quad = Kii[:, None] + dg - 2.0 * Ki
        quad[r, i] = _TAU  # K_ii + K_ii - 2 K_ii is exactly 0
        nonpos = quad <= 0
        if nonpos.any():
            quad[nonpos] = _TAU
        gd = Fi[:, None] - Fa
        obj = -(gd * gd) / quad + (~(low & (gd > 0))) * _FAR
        j = np.argmin(obj, axis=1)
        t_star = gd[r, j] / quad[r, j]
        yi, yj = y_act[r, i], y_act[r, j]
        ai, aj = a[r, i], a[r, j]
        Ci, Cj = C_act[r, i], C_act[r, j]
        ub_i = np.where(yi > 0, Ci - ai, ai)
        ub_j = np.where(yj > 0, aj, Cj - aj)
        t = np.minimum(t_star, np.minimum(ub_i, ub_j))
        a[r, i] = np.where(t >= ub_i, np.where(yi > 0, Ci, 0.0), ai + yi * t)
        a[r, j] = np.where(t >= ub_j, np.where(yj > 0, 0.0, Cj), aj - yj * t)
        Kj = K[k_act, j, :]
        Fa -= t[:, None] * (Ki - Kj)
    else:
        alpha[act] = a
        F[act] = Fa
        warnings.warn(f"SVM solver stopped after {max_iter} iterations with {act.size} problem(s) "
                      f"not converged to tol={tol}", ConvergenceWarning, stacklevel=3)
    # libsvm's rho: mean of y*grad over free vectors, else the middle of the feasible interval.
    yG = -F
    at_up = alpha >= Cb
    at_low = alpha <= 0
    free = valid & ~at_up & ~at_low
    pos = y > 0
    nfree = free.sum(axis=1)
    rho_free = np.where(free, yG, 0.0).sum(axis=1) / np.maximum(nfree, 1)
    ub_set = valid & ((at_up & ~pos) | (at_low & pos))
    lb_set = valid & ((at_up & pos) | (at_low & ~pos))
    ub = np.where(ub_set, yG, np.inf).min(axis=1)
    lb = np.where(lb_set, yG, -np.inf).max(axis=1)
    fin_u, fin_l = np.isfinite(ub), np.isfinite(lb)
    mid = np.where(fin_u & fin_l, 0.5 * (np.where(fin_u, ub, 0.0) + np.where(fin_l, lb, 0.0)),
                   np.where(fin_u, ub, np.where(fin_l, lb, 0.0)))
    rho = np.where(nfree > 0, rho_free, mid)
    return alpha, -rho


# ----------------------------------------------------------------------------- fast path
def _fold_index(folds: Sequence[tuple[np.ndarray, np.ndarray]], m: int, where: str
                ) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    for f, (tr, te) in enumerate(folds):
        tr = np.asarray(tr, dtype=np.intp).ravel()
        te = np.asarray(te, dtype=np.intp).ravel()
        if tr.size == 0 or te.size == 0:
            raise DataError(where, f"fold {f} has an empty training or test part", "use make_splits to build folds")
        if tr.min() < 0 or te.min() < 0 or tr.max() >= m or te.max() >= m:
            raise DataError(where, f"fold {f} indexes trials outside 0..{m - 1}", "use make_splits to build folds")
        out.append((tr, te))
    return out


def _fold_kernels(X: np.ndarray, folds: list[tuple[np.ndarray, np.ndarray]], method: str = "auto"
                  ) -> Iterator[tuple[int, list[np.ndarray], list[np.ndarray]]]:
    """Standardized Gram matrices of folds, in blocks: yields ``(start, [Ktr], [Kte])``.

    For fold f with training rows T and test rows S, standardization statistics come from T only,
    ``Ktr = Z_T Z_T^T`` and ``Kte = Z_S Z_T^T``.

    ``method="pairs"`` (default for m <= 128 trials) centres X once on all trials, then for every
    block of folds computes ``Kraw_f[i, j] = sum_d x_id x_jd w_fd`` for all trial pairs (i <= j) and
    all folds in one matrix product (w = 1/scale^2 of the fold), then centres it on the fold's
    training mean: ``K_f = H Kraw_f H^T`` with ``H = I - 1 M_f^T / n_f`` (M_f: training indicator).
    ``method="direct"`` standardizes each fold's rows and multiplies (better for many trials).
    """
    m, D = X.shape
    if method == "auto":
        method = "pairs" if m <= _PAIR_MAX_TRIALS else "direct"
    if method == "direct":
        ktr: list[np.ndarray] = []
        kte: list[np.ndarray] = []
        start = used = 0
        for f, (tr, te) in enumerate(folds):
            mean, scale = standardize_stats(X[tr])
            Zt = (X[tr] - mean) / scale
            Zs = (X[te] - mean) / scale
            ktr.append(Zt @ Zt.T)
            kte.append(Zs @ Zt.T)
            used += 8 * tr.size * (tr.size + te.size)
            if used >= _BLOCK_BYTES // 4:
                yield start, ktr, kte
                ktr, kte, start, used = [], [], f + 1, 0
        if ktr:
            yield start, ktr, kte
        return
    if method != "pairs":
        raise ConfigError("gram", f"unknown Gram method {method!r}", "one of 'auto', 'pairs', 'direct'")
    gmean = X.mean(axis=0)
    Xc = X - gmean
    # |raw mean| <= max|x| and |centred mean| <= 2 max|x|: a cheap bound that finds the few
    # features that may be constant in a fold before the exact rule of _scale_from_var is applied.
    maxabs2 = np.square(np.abs(X).max(axis=0))
    iu, ju = np.triu_indices(m)
    flat_u, flat_l = iu * m + ju, ju * m + iu
    npairs = iu.size
    block = max(1, int(_BLOCK_BYTES // (8 * (npairs + 3 * m * m))))
    for start in range(0, len(folds), block):
        fl = folds[start:start + block]
        B = len(fl)
        M = np.zeros((B, m))
        for b, (tr, _) in enumerate(fl):
            M[b, tr] = 1.0
        n = M.sum(axis=1, keepdims=True)
        inv_n = 1.0 / n
        bound_n = 20.0 * _EPS * n
        dchunk = min(D, max(16, int((8 * 2**20) // (8 * max(npairs, B)))))
        mc_buf = np.empty((B, dchunk))
        var_buf = np.empty((B, dchunk))
        sq_buf = np.empty((B, dchunk))
        G = np.zeros((B, npairs))
        for d0 in range(0, D, dchunk):
            Xd = Xc[:, d0:d0 + dchunk]
            dc = Xd.shape[1]
            mc, var, sq = mc_buf[:, :dc], var_buf[:, :dc], sq_buf[:, :dc]
            np.matmul(M, Xd, out=mc)
            mc *= inv_n
            np.matmul(M, Xd * Xd, out=var)
            var *= inv_n
            np.multiply(mc, mc, out=sq)
            var -= sq
            cand = np.nonzero(var <= bound_n * maxabs2[d0:d0 + dc])
            np.maximum(var, np.finfo(np.float64).tiny, out=var)
            w = np.reciprocal(var, out=var)
            if cand[0].size:
                bb, dd = cand
                mcc = mc[bb, dd]
                vc = 1.0 / w[bb, dd]
                raw = gmean[d0 + dd] + mcc
                const = vc <= 4.0 * n[bb, 0] * _EPS * (raw * raw + mcc * mcc)
                w[bb[const], dd[const]] = 1.0
            G += w @ (Xd[iu] * Xd[ju]).T
        # G holds sum_d xc_id xc_jd w_fd; centre on each fold's training mean (double centering:
        # K = H Kraw H^T with H = I - 1 M_f^T / n_f).
        Kraw = np.empty((B, m * m))
        Kraw[:, flat_u] = G
        Kraw[:, flat_l] = G
        Kraw = Kraw.reshape(B, m, m)
        a = np.einsum("bik,bk->bi", Kraw, M) * inv_n
        c = np.einsum("bi,bi->b", a, M) * inv_n[:, 0]
        Kfull = Kraw
        Kfull -= a[:, :, None]
        Kfull -= a[:, None, :]
        Kfull += c[:, None, None]
        yield start, [Kfull[b][np.ix_(tr, tr)] for b, (tr, _) in enumerate(fl)], \
            [Kfull[b][np.ix_(te, tr)] for b, (tr, te) in enumerate(fl)]


def _solve_folds(Ktr: list[np.ndarray], Kte: list[np.ndarray], y_tr: list[np.ndarray], n_classes: int,
                 C: float, tol: float) -> list[np.ndarray]:
    """Solve every fold's SVM(s) on its training Gram; return test decisions (n_test, n_outputs)."""
    B = len(Ktr)
    n_out = 1 if n_classes == 2 else n_classes
    nmax = max(k.shape[0] for k in Ktr)
    Kb = np.zeros((B, nmax, nmax))
    valid_f = np.zeros((B, nmax), dtype=bool)
    ypm = np.ones((B, n_out, nmax))
    for b, (K, yy) in enumerate(zip(Ktr, y_tr)):
        nb = K.shape[0]
        Kb[b, :nb, :nb] = K
        valid_f[b, :nb] = True
        ypm[b, :, :nb] = _binary_targets(yy, n_classes)
    ypm = ypm.reshape(B * n_out, nmax)
    valid = np.repeat(valid_f, n_out, axis=0)
    Cb = _balanced_C(ypm, valid, C)
    kof = np.repeat(np.arange(B), n_out)
    alpha, b0 = _smo(Kb, kof, ypm, Cb, valid, tol)
    coef = (alpha * ypm).reshape(B, n_out, nmax)
    b0 = b0.reshape(B, n_out)
    out = []
    for b, Ks in enumerate(Kte):
        nb = Ktr[b].shape[0]
        out.append(Ks @ coef[b, :, :nb].T + b0[b])
    return out


def oof_decisions(X: np.ndarray, y_idx: np.ndarray, n_classes: int,
                  folds: Sequence[tuple[np.ndarray, np.ndarray]], *, C: float = 1.0, tol: float = 1e-3,
                  gram: str = "auto") -> list[np.ndarray]:
    """Fit a standardized, class-balanced linear SVM on each fold's training rows; decide its test rows.

    The fast path behind cross-validation: equivalent to
    ``SVMDetector(C=C, tol=tol).fit(X[tr], classes[y_idx[tr]]).decision_function(X[te])`` for every
    fold (up to the solver tolerance), but all folds are standardized, turned into Gram matrices and
    solved together.

    Args:
        X: (m, D) features of one view (any float dtype).
        y_idx: (m,) class index of each trial, in ``0..n_classes-1``.
        n_classes: number of classes (>= 2); 2 gives one output, more give one-vs-rest outputs.
        folds: ``(train_idx, test_idx)`` pairs indexing the rows of ``X``.
        C: SVM regularisation.
        tol: solver tolerance.
        gram: ``"auto"``, ``"pairs"`` or ``"direct"`` (how fold Gram matrices are built; same result).

    Returns:
        One (n_test, n_outputs) float64 array per fold, test rows in the fold's order.

    Raises:
        DataError: bad shapes, non-finite features, or a fold whose training part lacks a class.
    """
    where = "cross-validation"
    Xf = _as_2d(X, where)
    y_idx = np.asarray(y_idx, dtype=np.intp).ravel()
    if y_idx.shape[0] != Xf.shape[0]:
        raise DataError(where, f"{Xf.shape[0]} feature rows but {y_idx.shape[0]} labels", "pass one label per trial")
    if n_classes < 2:
        raise DataError(where, f"{n_classes} class(es); a detector needs at least two", "record both outcomes")
    fl = _fold_index(folds, Xf.shape[0], where)
    y_tr = []
    for f, (tr, _) in enumerate(fl):
        yy = y_idx[tr]
        present = np.bincount(yy, minlength=n_classes)
        if (present == 0).any():
            missing = [int(c) for c in np.flatnonzero(present == 0)]
            raise DataError(where, f"the training part of fold {f} has no trial of class index {missing}",
                            "use stratified folds (make_splits) with at most as many folds as the "
                            "smallest class has trials")
        y_tr.append(yy)
    out: list[np.ndarray] = []
    for start, Ktr, Kte in _fold_kernels(Xf, fl, gram):
        out.extend(_solve_folds(Ktr, Kte, y_tr[start:start + len(Ktr)], n_classes, float(C), float(tol)))
    return out


def fold_grams(X: np.ndarray, folds: Sequence[tuple[np.ndarray, np.ndarray]], gram: str = "auto"
               ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Standardized Gram matrices of every fold: ``([Ktr], [Kte])``.

    Fold f standardizes on its training rows T only; ``Ktr = Z_T Z_T^T``, ``Kte = Z_S Z_T^T``
    (S: its test rows). The same matrices :func:`oof_decisions` solves on, for callers that train
    several label vectors on one set of features (the active selector's n SVMs per candidate).

    Args:
        X: (m, D) features.
        folds: ``(train_idx, test_idx)`` pairs indexing the rows of ``X``.
        gram: ``"auto"``, ``"pairs"`` or ``"direct"``.

    Raises:
        DataError: bad shapes, non-finite features, folds outside the rows.
    """
    where = "fold Gram matrices"
    Xf = _as_2d(X, where)
    fl = _fold_index(folds, Xf.shape[0], where)
    Ktr: list[np.ndarray] = []
    Kte: list[np.ndarray] = []
    for _, a, b in _fold_kernels(Xf, fl, gram):
        Ktr.extend(a)
        Kte.extend(b)
    return Ktr, Kte


def fold_grams_views(X: np.ndarray, folds: Sequence[tuple[np.ndarray, np.ndarray]]
                     ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Standardized fold Gram matrices of several feature sets at once (one per view).

    The same matrices as :func:`fold_grams` on ``X[:, c, :]`` for every c (standardization on
    each fold's training rows, constant features scaled by 1), built with one batched product per
    fold: the fast path for a few folds over many views (the active selector's error estimate).

    Args:
        X: (m, n, D) features of n views.
        folds: ``(train_idx, test_idx)`` pairs indexing the m rows.

    Returns:
        ``([Ktr], [Kte])``, one entry per fold: (n, n_train, n_train) and (n, n_test, n_train).

    Raises:
        DataError: bad shapes or folds.
    """
    A = np.asarray(X, dtype=np.float64)
    if A.ndim != 3:
        raise DataError("fold Gram matrices", f"features must be (trials, views, D), got {A.shape}",
                        "stack the views' features")
    fl = _fold_index(folds, A.shape[0], "fold Gram matrices")
    V = np.ascontiguousarray(A.transpose(1, 0, 2))  # (n, m, D): one view's trials contiguous
    Ktr: list[np.ndarray] = []
    Kte: list[np.ndarray] = []
    for tr, te in fl:
        Zt = V[:, tr, :]  # (n, t, D), a copy
        mean = Zt.mean(axis=1)
        Zt -= mean[:, None, :]
        var = np.square(Zt).mean(axis=1)
        scale = _scale_from_var(var, mean, tr.size)[:, None, :]
        Zt /= scale
        Zs = (V[:, te, :] - mean[:, None, :]) / scale
        ZtT = Zt.transpose(0, 2, 1)
        Ktr.append(np.matmul(Zt, ZtT))
        Kte.append(np.matmul(Zs, ZtT))
    return Ktr, Kte


def solve_shared_grams(K: np.ndarray, kof: np.ndarray, ypm: np.ndarray, valid: np.ndarray, *, C: float = 1.0,
                       tol: float = 1e-3, balanced: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Solve a batch of binary linear-SVM duals, several problems per Gram matrix.

    The solver both :class:`SVMDetector` and :func:`oof_decisions` use (libsvm's SMO, batched).

    Args:
        K: (B, n, n) Gram matrices (zero-padded beyond each problem's trials).
        kof: (P,) index into ``K`` of each problem.
        ypm: (P, n) targets ±1 (anything on padding).
        valid: (P, n) which entries are real trials of the problem.
        C: regularisation of the hinge loss.
        tol: solver tolerance.
        balanced: weigh the two sides equally in total (``class_weight="balanced"``); False gives
            every trial the weight C (a plain C-SVM).

    Returns:
        ``(alpha, b)``: (P, n) dual coefficients (0 on padding) and (P,) intercepts; the decision of
        problem p on a point with Gram row ``k`` (length n) is ``k @ (alpha[p] * ypm[p]) + b[p]``. A
        problem whose valid targets are all one sign gets alpha = 0 and b = that sign.
    """
    ypm = np.where(valid, np.asarray(ypm, dtype=np.float64), 1.0)
    if balanced:
        Cb = _balanced_C(ypm, valid, float(C))
    else:
        Cb = np.where(valid, float(C), 0.0)
    return _smo(np.asarray(K, dtype=np.float64), np.asarray(kof, dtype=np.intp), ypm, Cb, valid, float(tol))


# ----------------------------------------------------------------------------- calibration
def _platt(f: np.ndarray, positive: np.ndarray, max_iter: int = 100) -> tuple[float, float]:
    """Platt scaling (Lin, Lin & Weng 2007): ``P(positive | f) = 1 / (1 + exp(-(a f + b)))``.

    Targets are Platt's smoothed ``(N+ + 1)/(N+ + 2)`` and ``1/(N- + 2)``; Newton's method with
    backtracking line search. The slope is kept >= 0: if the best fit has a < 0 (out-of-fold
    margins point the wrong way), the result is a = 0 and b = logit(mean target).

    Returns:
        ``(a, b)``.
    """
    f = np.asarray(f, dtype=np.float64)
    positive = np.asarray(positive, dtype=bool)
    n1 = float(positive.sum())
    n0 = float(positive.size - n1)
    t = np.where(positive, (n1 + 1.0) / (n1 + 2.0), 1.0 / (n0 + 2.0))
    A, B = 0.0, float(np.log((n0 + 1.0) / (n1 + 1.0)))

    def nll(A_: float, B_: float) -> float:
        z = f * A_ + B_
        return float(np.sum(t * np.logaddexp(0.0, z) + (1.0 - t) * np.logaddexp(0.0, -z)))

    fval = nll(A, B)
    sigma = 1e-12
    for _ in range(max_iter):
        z = f * A + B
        p = np.exp(-np.logaddexp(0.0, z))  # 1 / (1 + e^z)
        q = 1.0 - p
        d2 = p * q
        h11 = sigma + float(np.sum(f * f * d2))
        h22 = sigma + float(np.sum(d2))
        h21 = float(np.sum(f * d2))
        d1 = t - p
        g1 = float(np.sum(f * d1))
        g2 = float(np.sum(d1))
        if abs(g1) < 1e-5 and abs(g2) < 1e-5:
            break
        det = h11 * h22 - h21 * h21
        dA = -(h22 * g1 - h21 * g2) / det
        dB = -(-h21 * g1 + h11 * g2) / det
        gd = g1 * dA + g2 * dB
        step = 1.0
        while step >= 1e-10:
            nA, nB = A + step * dA, B + step * dB
            nf = nll(nA, nB)
            if nf < fval + 1e-4 * step * gd:
                A, B, fval = nA, nB, nf
                break
            step /= 2.0
        else:
            break
    if -A < 0.0:
        # Larger margins must never mean less confidence: a detector whose out-of-fold margins are
        # anti-informative gets a flat sigmoid at the (smoothed) base rate.
        tm = float(t.mean())
        return 0.0, float(np.log(tm / (1.0 - tm)))
    return -A, -B


_sigmoid = sigmoid  # kept for callers of the old private name


# ----------------------------------------------------------------------------- estimator
class SVMDetector(ClassifierMixin, BaseEstimator):
    """Class-balanced linear SVM on standardized features, with a calibrated confidence.

    Standardization (mean, population std; constant features get scale 1) is learned on the
    training rows only. Two classes use one decision function (positive means ``classes_[1]``),
    more classes one-vs-rest. ``predict`` follows the margins (``decision_function``);
    ``predict_proba`` maps each margin through a sigmoid fitted by Platt scaling on
    *out-of-fold* margins of the training set (``calibration_folds`` stratified folds), because a
    linear SVM on ~1000-d features separates its own training set perfectly and in-sample margins
    say nothing about confidence. The sigmoid's slope is kept >= 0 (anti-informative out-of-fold
    margins give a flat sigmoid at the base rate). Platt's intercept may move the 0.5 point away
    from margin 0, so near the boundary ``argmax(predict_proba)`` can differ from ``predict``.

    Args:
        C: regularisation of the hinge loss.
        calibration: ``"sigmoid"`` (Platt on out-of-fold margins) or ``"none"`` (``sigmoid(margin)``).
        calibration_folds: folds of the out-of-fold margins (reduced to the smallest class count;
            below 2 the detector falls back to ``"none"`` and sets ``calibrated_ = False``).
        random_state: seed of the calibration folds.
        tol: dual solver tolerance (as libsvm's ``tol``).

    Attributes:
        classes_: sorted class names (unicode array).
        mean_, scale_: (D,) standardization.
        coef_: (n_outputs, D) weights on standardized features; intercept_: (n_outputs,).
        calib_a_, calib_b_: (n_outputs,) sigmoid ``p = 1 / (1 + exp(-(a * margin + b)))``.
        calibrated_: whether calib_* were fitted on out-of-fold margins.
        n_features_in_: D.
    """

    def __init__(self, C: float = 1.0, calibration: str = "sigmoid", calibration_folds: int = 3,
                 random_state: int | None = 0, tol: float = 1e-3) -> None:
        self.C = C
        self.calibration = calibration
        self.calibration_folds = calibration_folds
        self.random_state = random_state
        self.tol = tol

    # -- fitting
    def _check_params(self) -> None:
        if not (isinstance(self.C, (int, float, np.number)) and float(self.C) > 0):
            raise ConfigError("SVMDetector.C", f"must be a positive number, got {self.C!r}", "use e.g. C=1.0")
        if self.calibration not in _CALIBRATIONS:
            raise ConfigError("SVMDetector.calibration", f"unknown calibration {self.calibration!r}",
                              f"one of {_CALIBRATIONS}")
        if int(self.calibration_folds) < 2:
            raise ConfigError("SVMDetector.calibration_folds", f"must be >= 2, got {self.calibration_folds!r}",
                              "use e.g. 3")
        if not float(self.tol) > 0:
            raise ConfigError("SVMDetector.tol", f"must be > 0, got {self.tol!r}", "use e.g. 1e-3")

    def fit(self, X: Any, y: Any) -> SVMDetector:
        """Fit standardization, the SVM(s) and the calibration.

        Args:
            X: (n, D) features of one view.
            y: (n,) class names.

        Returns:
            self.

        Raises:
            DataError: bad shapes or values, or a single class in ``y``.
            ConfigError: invalid hyper-parameters.
        """
        self._check_params()
        where = "SVMDetector.fit"
        Xf = _as_2d(X, where)
        labels = np.asarray(y).astype(str).ravel()
        if labels.shape[0] != Xf.shape[0]:
            raise DataError(where, f"{Xf.shape[0]} feature rows but {labels.shape[0]} labels",
                            "pass one label per trial")
        classes, y_idx = np.unique(labels, return_inverse=True)
        if classes.size < 2:
            raise DataError(where, f"the training labels hold a single class {classes.tolist()} "
                            f"({labels.size} trials); a detector needs at least two",
                            "record trials of the other outcome(s) too")
        k = classes.size
        mean, scale = standardize_stats(Xf)
        Z = (Xf - mean) / scale
        K = Z @ Z.T
        ypm = _binary_targets(y_idx, k)
        valid = np.ones_like(ypm, dtype=bool)
        Cb = _balanced_C(ypm, valid, float(self.C))
        alpha, b0 = _smo(K[None], np.zeros(ypm.shape[0], dtype=np.intp), ypm, Cb, valid, float(self.tol))
        self.classes_ = classes
        self.mean_ = mean
        self.scale_ = scale
        self.coef_ = (alpha * ypm) @ Z
        self.intercept_ = b0
        self.n_features_in_ = Xf.shape[1]
        self._fit_calibration(Xf, y_idx, ypm)
        return self

    def _fit_calibration(self, Xf: np.ndarray, y_idx: np.ndarray, ypm: np.ndarray) -> None:
        n_out = ypm.shape[0]
        self.calib_a_ = np.ones(n_out)
        self.calib_b_ = np.zeros(n_out)
        self.calibrated_ = False
        if self.calibration == "none":
            return
        nfold = min(int(self.calibration_folds), int(np.bincount(y_idx).min()))
        if nfold < 2:
            return
        skf = StratifiedKFold(n_splits=nfold, shuffle=True, random_state=self.random_state)
        folds = list(skf.split(np.zeros(len(y_idx)), y_idx))
        dec = oof_decisions(Xf, y_idx, self.classes_.size, folds, C=float(self.C), tol=float(self.tol))
        oof = np.empty((len(y_idx), n_out))
        for (_, te), d in zip(folds, dec):
            oof[te] = d
        for o in range(n_out):
            self.calib_a_[o], self.calib_b_[o] = _platt(oof[:, o], ypm[o] > 0)
        self.calibrated_ = True

    # -- prediction
    def _check_fitted(self) -> None:
        if not hasattr(self, "coef_"):
            from sklearn.exceptions import NotFittedError

            raise NotFittedError("this SVMDetector is not fitted yet; call fit or from_arrays first")

    def decision_function(self, X: Any) -> np.ndarray:
        """Signed margins: (n,) for two classes (positive means ``classes_[1]``), else (n, k)."""
        self._check_fitted()
        Xf = _as_2d(X, "SVMDetector.decision_function")
        if Xf.shape[1] != self.coef_.shape[1]:
            raise DataError("SVMDetector", f"features have {Xf.shape[1]} dimensions, the detector expects "
                            f"{self.coef_.shape[1]}", "use the feature kind the detector was trained on")
        d = linear_decisions(Xf, self.mean_, self.scale_, self.coef_, self.intercept_)
        return d[:, 0] if d.shape[1] == 1 else d

    def predict(self, X: Any) -> np.ndarray:
        """Class names from the margins."""
        d = self.decision_function(X)
        return self.classes_[decisions_to_index(d if d.ndim == 2 else d[:, None])]

    def predict_proba(self, X: Any) -> np.ndarray:
        """Calibrated class probabilities, (n, n_classes), rows sum to 1, columns in ``classes_`` order."""
        d = self.decision_function(X)
        return proba_from_decisions(d[:, None] if d.ndim == 1 else d, self.calib_a_, self.calib_b_)

    # -- plain arrays (model bundle)
    _ARRAY_KEYS = ("format", "classes", "mean", "scale", "coef", "intercept", "calib_a", "calib_b",
                   "calibrated", "C", "calibration", "calibration_folds", "random_state", "tol")

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The fitted detector as plain numpy arrays (no object dtype; ``np.savez`` without pickle)."""
        self._check_fitted()
        return {
            "format": np.array(ARRAYS_FORMAT),
            "classes": np.asarray(self.classes_, dtype=str),
            "mean": np.asarray(self.mean_, dtype=np.float64),
            "scale": np.asarray(self.scale_, dtype=np.float64),
            "coef": np.asarray(self.coef_, dtype=np.float64),
            "intercept": np.asarray(self.intercept_, dtype=np.float64),
            "calib_a": np.asarray(self.calib_a_, dtype=np.float64),
            "calib_b": np.asarray(self.calib_b_, dtype=np.float64),
            "calibrated": np.array(bool(self.calibrated_)),
            "C": np.array(float(self.C)),
            "calibration": np.array(str(self.calibration)),
            "calibration_folds": np.array(int(self.calibration_folds)),
            "random_state": np.array(-1 if self.random_state is None else int(self.random_state)),
            "tol": np.array(float(self.tol)),
        }

    @classmethod
    def check_arrays(cls, d: Mapping[str, np.ndarray], classes: Sequence[str] | None = None,
                     n_features: int | None = None, where: str = "detector") -> None:
        """Check that ``d`` (from :meth:`to_arrays`) describes a usable detector.

        Args:
            d: the arrays.
            classes: expected class names, if known.
            n_features: expected feature dimension, if known.
            where: what to name in the error (e.g. ``weights.npz: detector/view_03``).

        Raises:
            BundleError: a key is missing, a shape or value is inconsistent.
        """
        check_detector_arrays(d, classes, n_features, where, keys=cls._ARRAY_KEYS)

    @classmethod
    def from_arrays(cls, d: Mapping[str, np.ndarray]) -> SVMDetector:
        """Rebuild a predict-capable detector from :meth:`to_arrays` output (numpy only, no refit).

        Raises:
            BundleError: the arrays are incomplete or inconsistent.
        """
        cls.check_arrays(d)
        rs = int(np.asarray(d["random_state"]))
        det = cls(C=float(np.asarray(d["C"])), calibration=str(np.asarray(d["calibration"])),
                  calibration_folds=int(np.asarray(d["calibration_folds"])),
                  random_state=None if rs < 0 else rs, tol=float(np.asarray(d["tol"])))
        rt = LinearDetectorRuntime.from_arrays(d)  # the fitted arrays, converted as the runtime does
        for name in ("classes_", "mean_", "scale_", "coef_", "intercept_", "calib_a_", "calib_b_"):
            setattr(det, name, getattr(rt, name))
        det.calibrated_ = bool(np.asarray(d["calibrated"]))
        det.n_features_in_ = det.coef_.shape[1]
        return det
