"""The batched SVM solver and the one Platt calibration fit.

:func:`smo` is libsvm's algorithm (SMO with second-order working set selection, the same stopping
rule and the same bias rule) over a batch of dual problems, its iterations compiled
(``viewsel_ros/learn/smo_loop.c``, built by ``pip install`` / ``colcon build``; one problem after another with
the GIL released, so views solved in threads use every core); it agrees with
``SVC(kernel="linear", class_weight="balanced")`` to the solver tolerance (``test/test_detectors.py``)
and every SVM of the package comes from it: the per-view detectors (:mod:`viewsel_ros.learn.svm`),
the active selector's ``S_{v,c}`` (:mod:`viewsel_ros.learn.active`), the forest's node classifiers
(:mod:`viewsel_ros.learn.forest`) and the cross-validation's fold fits.

Why a dual solver of our own: the data have m (a few dozen trials) << D (1280 or 17920 features),
so the SVM is solved in its dual on the m x m Gram matrix ``K = Z Z^T`` of the standardized
features ``Z`` and the primal weights are recovered as ``coef = (alpha * y) @ Z``. scikit-learn's
``SVC(kernel="precomputed")`` solves exactly this problem with libsvm, but costs about 0.95 ms per
fit of 36 trials, almost all of it Python-side validation (libsvm itself takes ~30 us); LinearSVC
(dual) costs ~1.5 ms. A nested 10 x 10 cross-validation of 20 views needs ~22 000 fits, so both
would take 20-35 s on their own; :func:`oof_decisions` costs ~0.25 ms per fold *including* the
fold's standardization, Gram matrix and prediction (``bench/bench_evaluate_core.py``).
:func:`fold_grams`, :func:`fold_grams_views` and :func:`solve_shared_grams` expose the fold Gram
matrices and the batched solver to callers that train many label vectors on shared features.

:func:`platt` is Platt scaling, batched and weighted: the one calibration fit.

Conventions: two classes use one decision function (positive means ``classes[1]``); more classes
use one-vs-rest, each binary problem balanced on its own. The hinge loss weight of a trial is
``C * n / (2 * n_its_side)`` (scikit-learn's ``class_weight="balanced"``).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
from sklearn.exceptions import ConvergenceWarning

from viewsel_ros.errors import ConfigError, DataError
from viewsel_ros.learn import compiled, thread_map

smo_loop = compiled("smo_loop", "the compiled SVM solver")

__all__ = [
    "as_features_2d",
    "balanced_C",
    "binary_targets",
    "fold_grams",
    "fold_grams_views",
    "oof_decisions",
    "platt",
    "smo",
    "solve_shared_grams",
    "standardize_stats",
]

_EPS = float(np.finfo(np.float64).eps)
# Memory budget (bytes) of one block of folds' Gram matrices in the fast path.
_BLOCK_BYTES = 64 * 2**20
# Largest trial count for which fold Gram matrices are built from pair products (see _fold_kernels).
_PAIR_MAX_TRIALS = 128


# ----------------------------------------------------------------------------- helpers
def as_features_2d(X: Any, where: str) -> np.ndarray:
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


def binary_targets(y_idx: np.ndarray, n_classes: int) -> np.ndarray:
    """±1 targets per output: (n_outputs, n). Two classes: +1 for class 1; else one-vs-rest."""
    if n_classes == 2:
        return np.where(y_idx == 1, 1.0, -1.0)[None, :]
    return np.where(y_idx[None, :] == np.arange(n_classes)[:, None], 1.0, -1.0)


def balanced_C(ypm: np.ndarray, valid: np.ndarray, C: float) -> np.ndarray:
    """Per-trial box constraint ``C * n / (2 n_side)`` (0 on padding). ypm, valid: (P, n)."""
    pos = ((ypm > 0) & valid).sum(axis=1, keepdims=True).astype(np.float64)
    neg = ((ypm < 0) & valid).sum(axis=1, keepdims=True).astype(np.float64)
    n = pos + neg
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(ypm > 0, n / (2.0 * pos), n / (2.0 * neg))
    return np.where(valid, C * w, 0.0)


# ----------------------------------------------------------------------------- the solver
def smo(K: np.ndarray, kof: np.ndarray, y: np.ndarray, Cb: np.ndarray, valid: np.ndarray,
         tol: float, max_iter: int | None = None, threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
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
        threads: threads that solve the problems (in blocks of consecutive problems, each block on
            one thread); the result does not depend on it.

    Returns:
        ``(alpha, b)``: (P, n) dual coefficients and (P,) intercepts; the decision function of
        problem p is ``sum_i alpha_i y_i K(x_i, x) + b``.
    """
    P, n = y.shape
    if max_iter is None:
        max_iter = default_max_iter(n)
    K = np.ascontiguousarray(K, dtype=np.float64)
    yv = np.array(y, dtype=np.float64)
    alpha = np.zeros((P, n))
    F = yv.copy()  # F_t = -y_t * gradient_t = y_t - sum_s alpha_s y_s K_ts
    rho = np.empty(P)  # libsvm's rho: mean of y*grad over free vectors, else the middle of the feasible interval
    # the iterations and the bias run compiled (viewsel_ros/learn/smo_core.h, the GIL released), one problem after
    # another within a block
    kof = np.ascontiguousarray(kof, dtype=np.int64)
    Cb = np.ascontiguousarray(Cb, dtype=np.float64)
    valid = np.ascontiguousarray(valid, dtype=np.uint8)

    def block(a: int, b: int) -> int:
        return smo_loop.solve(K, kof[a:b], yv[a:b], Cb[a:b], valid[a:b], alpha[a:b], F[a:b], rho[a:b], K.shape[0],
                              b - a, n, float(tol), int(max_iter))

    # blocks of consecutive problems (four per thread, so that one slow block does not keep the others waiting)
    edges = np.linspace(0, P, min(P, 4 * threads if threads > 1 else 1) + 1).astype(int)
    left = sum(thread_map(block, threads, edges[:-1].tolist(), edges[1:].tolist()))
    warn_unconverged(left, max_iter, tol)
    return alpha, -rho


def default_max_iter(n: int) -> int:
    """The SMO's iteration cap for problems of n entries: smo()'s default and the forest node kernel's."""
    return max(10_000, 100 * int(n))


def warn_unconverged(left: int, max_iter: int, tol: float) -> None:
    """The one warning of a batch of SVM problems of which ``left`` stopped at ``max_iter``."""
    if left:
        warnings.warn(f"SVM solver stopped after {max_iter} iterations with {left} problem(s) "
                      f"not converged to tol={tol}", ConvergenceWarning, stacklevel=4)


# ----------------------------------------------------------------------------- fast path
def _fold_index(folds: Sequence[tuple[np.ndarray, np.ndarray]], m: int, where: str
                ) -> list[tuple[np.ndarray, np.ndarray]]:
    out = [(np.asarray(tr, dtype=np.intp).ravel(), np.asarray(te, dtype=np.intp).ravel()) for tr, te in folds]
    for f, (tr, te) in enumerate(out):
        if tr.size == 0 or te.size == 0:
            raise DataError(where, f"fold {f} has an empty training or test part", "use make_splits to build folds")
    if out:
        # one pass over all folds' indices; the first fold out of range is then looked up
        idx = np.concatenate([np.concatenate(fold) for fold in out])
        if idx.min() < 0 or idx.max() >= m:
            f = next(f for f, (tr, te) in enumerate(out) if min(tr.min(), te.min()) < 0 or max(tr.max(), te.max()) >= m)
            raise DataError(where, f"fold {f} indexes trials outside 0..{m - 1}", "use make_splits to build folds")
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
        yield start, [Kfull[b][tr[:, None], tr] for b, (tr, _) in enumerate(fl)], \
            [Kfull[b][te[:, None], tr] for b, (tr, te) in enumerate(fl)]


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
        ypm[b, :, :nb] = binary_targets(yy, n_classes)
    ypm = ypm.reshape(B * n_out, nmax)
    valid = np.repeat(valid_f, n_out, axis=0)
    Cb = balanced_C(ypm, valid, C)
    kof = np.repeat(np.arange(B), n_out)
    alpha, b0 = smo(Kb, kof, ypm, Cb, valid, tol)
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
    Xf = as_features_2d(X, where)
    y_idx = np.asarray(y_idx, dtype=np.intp).ravel()
    if y_idx.shape[0] != Xf.shape[0]:
        raise DataError(where, f"{Xf.shape[0]} feature rows but {y_idx.shape[0]} labels", "pass one label per trial")
    if n_classes < 2:
        raise DataError(where, f"{n_classes} class(es); a detector needs at least two", "record both outcomes")
    fl = _fold_index(folds, Xf.shape[0], where)
    y_tr = [y_idx[tr] for tr, _ in fl]
    # the classes each fold's training part holds, all folds at once
    counts = np.zeros((len(fl), n_classes), dtype=np.intp)
    np.add.at(counts, (np.repeat(np.arange(len(fl)), [yy.size for yy in y_tr]), np.concatenate(y_tr)), 1)
    lacking = np.flatnonzero((counts == 0).any(axis=1))
    if lacking.size:
        f = int(lacking[0])
        missing = [int(c) for c in np.flatnonzero(counts[f] == 0)]
        raise DataError(where, f"the training part of fold {f} has no trial of class index {missing}",
                        "use stratified folds (make_splits) with at most as many folds as the "
                        "smallest class has trials")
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
    Xf = as_features_2d(X, where)
    fl = _fold_index(folds, Xf.shape[0], where)
    Ktr: list[np.ndarray] = []
    Kte: list[np.ndarray] = []
    for _, a, b in _fold_kernels(Xf, fl, gram):
        Ktr.extend(a)
        Kte.extend(b)
    return Ktr, Kte


def fold_grams_views(X: np.ndarray, folds: Sequence[tuple[np.ndarray, np.ndarray]], threads: int = 1
                     ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Standardized fold Gram matrices of several feature sets at once (one per view).

    The same matrices as :func:`fold_grams` on ``X[:, c, :]`` for every c (standardization on
    each fold's training rows, constant features scaled by 1), built with one batched product per
    fold: the fast path for a few folds over many views (the active selector's error estimate).

    Args:
        X: (m, n, D) features of n views.
        folds: ``(train_idx, test_idx)`` pairs indexing the m rows.
        threads: folds computed at once (each with the BLAS threads the caller allows).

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

    def grams(tr: np.ndarray, te: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        Zt = V[:, tr, :]  # (n, t, D), a copy
        mean = Zt.mean(axis=1)
        Zt -= mean[:, None, :]
        var = np.square(Zt).mean(axis=1)
        scale = _scale_from_var(var, mean, tr.size)[:, None, :]
        Zt /= scale
        Zs = (V[:, te, :] - mean[:, None, :]) / scale
        ZtT = Zt.transpose(0, 2, 1)
        return np.matmul(Zt, ZtT), np.matmul(Zs, ZtT)

    out = thread_map(grams, threads, [tr for tr, _ in fl], [te for _, te in fl])
    return [k for k, _ in out], [k for _, k in out]


def solve_shared_grams(K: np.ndarray, kof: np.ndarray, ypm: np.ndarray, valid: np.ndarray, *, C: float = 1.0,
                       tol: float = 1e-3, balanced: bool = True, threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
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
        threads: threads solving the problems (:func:`smo`; the result does not depend on it).

    Returns:
        ``(alpha, b)``: (P, n) dual coefficients (0 on padding) and (P,) intercepts; the decision of
        problem p on a point with Gram row ``k`` (length n) is ``k @ (alpha[p] * ypm[p]) + b[p]``. A
        problem whose valid targets are all one sign gets alpha = 0 and b = that sign.
    """
    ypm = np.where(valid, np.asarray(ypm, dtype=np.float64), 1.0)
    if balanced:
        Cb = balanced_C(ypm, valid, float(C))
    else:
        Cb = np.where(valid, float(C), 0.0)
    return smo(np.asarray(K, dtype=np.float64), np.asarray(kof, dtype=np.intp), ypm, Cb, valid, float(tol),
               threads=threads)


# ----------------------------------------------------------------------------- calibration
def platt(f: np.ndarray, pos: np.ndarray, w: np.ndarray | None = None, max_iter: int = 100
          ) -> tuple[np.ndarray, np.ndarray]:
    """Platt scaling (Lin, Lin & Weng 2007) of many problems at once: ``P(pos | f) = sigmoid(a f + b)``.

    The one calibration fit of the package: the SVM detector, the active selector's calibrated
    scores, the cross-validation's fold calibrations and the forest's node classifiers all call it.
    Targets are Platt's smoothed ``(N+ + 1)/(N+ + 2)`` and ``1/(N- + 2)`` (on weighted counts);
    Newton's method with backtracking line search on the weighted cross-entropy. The slope is kept
    >= 0: a fit with ``a < 0`` (margins that point the wrong way) becomes ``a = 0``,
    ``b = logit(mean target)``: larger margins must never mean less confidence.

    Args:
        f: (P, n) decision values, or (n,) for one problem.
        pos: bool positives, shaped like ``f``.
        w: weights shaped like ``f`` (0 = padding); ``None``: all 1.
        max_iter: Newton iterations at most.

    Returns:
        ``(a, b)``, each (P,) (floats for one (n,) problem).
    """
    single = np.ndim(f) == 1
    f = np.atleast_2d(np.asarray(f, dtype=np.float64))
    pos = np.atleast_2d(np.asarray(pos, dtype=bool))
    w = np.ones_like(f) if w is None else np.atleast_2d(np.asarray(w, dtype=np.float64))
    n1 = (w * pos).sum(axis=1, keepdims=True)
    n0 = (w * ~pos).sum(axis=1, keepdims=True)
    t = np.where(pos, (n1 + 1.0) / (n1 + 2.0), 1.0 / (n0 + 2.0))
    P = f.shape[0]
    a = np.zeros(P)
    b = np.log((n1[:, 0] + 1.0) / (n0[:, 0] + 1.0))

    def nll(a_: np.ndarray, b_: np.ndarray) -> np.ndarray:
        z = f * a_[:, None] + b_[:, None]
        return (w * (t * np.logaddexp(0.0, -z) + (1.0 - t) * np.logaddexp(0.0, z))).sum(axis=1)

    fval = nll(a, b)
    going = np.ones(P, dtype=bool)
    for _ in range(max_iter):
        z = f * a[:, None] + b[:, None]
        p = np.exp(-np.logaddexp(0.0, -z))
        d1 = w * (p - t)
        g1, g2 = (d1 * f).sum(axis=1), d1.sum(axis=1)
        d2 = w * p * (1.0 - p)
        h11 = 1e-12 + (d2 * f * f).sum(axis=1)
        h22 = 1e-12 + d2.sum(axis=1)
        h21 = (d2 * f).sum(axis=1)
        going &= (np.abs(g1) >= 1e-5) | (np.abs(g2) >= 1e-5)
        if not going.any():
            break
        det = h11 * h22 - h21 * h21
        da = -(h22 * g1 - h21 * g2) / det
        db = -(-h21 * g1 + h11 * g2) / det
        gd = g1 * da + g2 * db
        step = np.ones(P)
        todo = going.copy()
        while todo.any():
            na, nb = a + step * da, b + step * db
            nf = nll(na, nb)
            ok = todo & (nf < fval + 1e-4 * step * gd)
            a, b, fval = np.where(ok, na, a), np.where(ok, nb, b), np.where(ok, nf, fval)
            todo &= ~ok
            step = np.where(todo, step / 2.0, step)
            stuck = todo & (step < 1e-10)
            going &= ~stuck
            todo &= ~stuck
    tm = (w * t).sum(axis=1) / np.maximum(w.sum(axis=1), 1e-300)
    flat = a < 0.0
    b = np.where(flat, np.log(tm / (1.0 - tm)), b)
    a = np.where(flat, 0.0, a)
    if single:
        return float(a[0]), float(b[0])
    return a, b
