"""Numpy-only prediction math: per-view linear detectors, the active selector, sequential fallback.

Classifying from a model bundle must need only numpy and onnxruntime, so everything a running
verifier computes from stored arrays lives here, and nothing in this module's import chain imports
scikit-learn (``viewsel_ros.errors`` is its only package import). The estimators that *learn* these
arrays (:class:`viewsel_ros.detectors.SVMDetector`, :class:`viewsel_ros.selection.ActiveSelector`)
delegate their prediction methods to the functions below, so the math is written once.

Detector (``viewsel.svm/1`` arrays)
    ``margin = ((x - mean) / scale) @ coef.T + intercept``; two classes have one output (positive
    means ``classes[1]``), more classes one-vs-rest outputs. The class is the sign (two classes) or
    the argmax of the margins; the calibrated probability is ``sigmoid(calib_a * margin + calib_b)``
    (two classes: ``[1 - p, p]``; more: each output's sigmoid, normalised to sum 1).

Active selector (``viewsel.active/1`` arrays, paper Algorithm 2)
    ``score(v) = score_a[v] * m(v) + score_b[v]`` with ``m(v)`` the ``S_{v,iov}`` margin toward
    "view v's detector is right" on the IOV image's standardized features (``a = 1, b = 0``: the
    paper's raw margin; otherwise the logit of a Platt-calibrated probability); views are ranked by
    score, ties by the static rank. A view whose
    detector was always (never) right in training has ``coef = 0`` and a constant
    ``intercept = +DEGENERATE_SCORE`` (``-DEGENERATE_SCORE``), so the same linear formula covers it.

Sequential fallback (beyond the paper)
    Take the views in ranked order. After the first view the outcome is its detector's decision
    (what cross-validation scored) and the confidence is the calibrated probability of that class;
    after ``j >= 2`` views the outcome is the argmax of the fused probabilities and the confidence
    their maximum. Stop as soon as the confidence reaches the threshold or ``budget`` views were
    used. Fusion (``"logsum"``, the default) multiplies the views' calibrated probabilities
    (sum of log-probabilities, each clipped to ``[PROBA_FLOOR, 1]``) and renormalises: the Bayes
    combination of views whose errors are independent given the outcome, under a flat class prior.
    An uninformative view (``p = 1/k``) leaves the fused belief unchanged, whereas the mean
    (``"mean"``, the linear opinion pool) would dilute a confident first view towards ``1/k`` and
    make every extra view look like lost confidence; the clip keeps one over-confident, wrongly
    calibrated detector from vetoing all others (its log-odds are capped at about 6.9).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import BundleError, DataError

__all__ = [
    "ACTIVE_ARRAYS_FORMAT",
    "DEGENERATE_SCORE",
    "FUSIONS",
    "PROBA_FLOOR",
    "SVM_ARRAYS_FORMAT",
    "ActiveRuntime",
    "FallbackPath",
    "FallbackResult",
    "LinearDetectorRuntime",
    "check_active_arrays",
    "check_detector_arrays",
    "decisions_to_index",
    "fallback_path",
    "fallback_predict",
    "fallback_step",
    "fuse_probas",
    "linear_decisions",
    "proba_from_decisions",
    "rank_by_scores",
    "sigmoid",
]

#: ``format`` entry of a detector's arrays (:meth:`viewsel_ros.detectors.SVMDetector.to_arrays`).
SVM_ARRAYS_FORMAT = "viewsel.svm/1"
#: ``format`` entry of an active selector's arrays (:meth:`viewsel_ros.selection.ActiveSelector.to_arrays`).
ACTIVE_ARRAYS_FORMAT = "viewsel.active/1"
#: Constant score of a view whose detector was always (+) or never (-) right in training. Linear
#: SVM margins on standardized features are O(1) to O(100), so this dominates every trained score.
DEGENERATE_SCORE = 1e6
#: Fusion rules of the sequential fallback.
FUSIONS = ("logsum", "mean")
#: Lower clip of a calibrated probability before its logarithm enters ``"logsum"`` fusion.
PROBA_FLOOR = 1e-3


# ----------------------------------------------------------------------------- detector math
def linear_decisions(X: np.ndarray, mean: np.ndarray, scale: np.ndarray, coef: np.ndarray,
                     intercept: np.ndarray) -> np.ndarray:
    """Margins ``((X - mean) / scale) @ coef.T + intercept``, shaped (n, n_outputs).

    Args:
        X: (n, D) features (float64).
        mean, scale: (D,) standardization.
        coef: (n_outputs, D) weights on standardized features.
        intercept: (n_outputs,).
    """
    return ((X - mean) / scale) @ coef.T + intercept


def decisions_to_index(dec: np.ndarray) -> np.ndarray:
    """Class indices from decision values shaped (n, n_outputs).

    One output (two classes): index 1 where the value is > 0. Several outputs (one-vs-rest): the
    index of the largest value.
    """
    dec = np.asarray(dec)
    if dec.ndim == 1 or dec.shape[-1] == 1:
        d = dec.reshape(dec.shape[0], -1)[:, 0] if dec.ndim > 1 else dec
        return (d > 0).astype(np.intp)
    return np.argmax(dec, axis=-1).astype(np.intp)


def sigmoid(z: np.ndarray) -> np.ndarray:
    """``1 / (1 + exp(-z))`` without overflow."""
    return np.exp(-np.logaddexp(0.0, -z))


def proba_from_decisions(dec: np.ndarray, calib_a: np.ndarray, calib_b: np.ndarray) -> np.ndarray:
    """Calibrated class probabilities from margins.

    Args:
        dec: (..., n_outputs) margins; one output means two classes.
        calib_a, calib_b: (n_outputs,) sigmoid parameters, or arrays broadcasting against ``dec``
            (e.g. (n_views, n_outputs) for ``dec`` shaped (m, n_views, n_outputs)).

    Returns:
        (..., n_classes) probabilities summing to 1 along the last axis.
    """
    dec = np.asarray(dec, dtype=np.float64)
    p = sigmoid(np.asarray(calib_a) * dec + np.asarray(calib_b))
    if dec.shape[-1] == 1:
        return np.concatenate([1.0 - p, p], axis=-1)
    p = np.maximum(p, 1e-300)
    return p / p.sum(axis=-1, keepdims=True)


def _fix() -> str:
    return "retrain with `viewsel train`"


def check_detector_arrays(d: Mapping[str, np.ndarray], classes: Sequence[str] | None = None,
                          n_features: int | None = None, where: str = "detector",
                          keys: Sequence[str] | None = None) -> None:
    """Check that ``d`` (``viewsel.svm/1`` arrays) describes a usable detector.

    Args:
        d: the arrays.
        classes: expected class names, if known.
        n_features: expected feature dimension, if known.
        where: what to name in the error (e.g. ``weights.npz: detector/view_03``).
        keys: keys that must be present (default: the ones prediction needs).

    Raises:
        BundleError: a key is missing, a shape or value is inconsistent.
    """
    fix = _fix()
    need = tuple(keys) if keys is not None else ("format", "classes", "mean", "scale", "coef", "intercept",
                                                 "calib_a", "calib_b")
    missing = [k for k in need if k not in d]
    if missing:
        raise BundleError(where, f"lacks the arrays {missing}", fix)
    if str(np.asarray(d["format"])) != SVM_ARRAYS_FORMAT:
        raise BundleError(where, f"has format {str(np.asarray(d['format']))!r}, expected {SVM_ARRAYS_FORMAT!r}", fix)
    cl = np.asarray(d["classes"])
    if cl.dtype.kind != "U" or cl.ndim != 1 or cl.size < 2:
        raise BundleError(where, f"classes must be a 1-D unicode array of >= 2 names, got {cl.dtype} "
                          f"{cl.shape}", fix)
    if classes is not None and [str(c) for c in cl] != [str(c) for c in classes]:
        raise BundleError(where, f"classes {cl.tolist()} differ from the model's {list(classes)}", fix)
    n_out = 1 if cl.size == 2 else cl.size
    coef = np.asarray(d["coef"])
    if coef.ndim != 2 or coef.shape[0] != n_out:
        raise BundleError(where, f"coef has shape {coef.shape}, expected ({n_out}, D)", fix)
    D = coef.shape[1]
    if n_features is not None and D != int(n_features):
        raise BundleError(where, f"coef has shape {coef.shape}: {D} features, but the model's feature kind "
                          f"has {n_features}", fix)
    for key, shape in (("mean", (D,)), ("scale", (D,)), ("intercept", (n_out,)),
                       ("calib_a", (n_out,)), ("calib_b", (n_out,))):
        arr = np.asarray(d[key])
        if arr.shape != shape or arr.dtype.kind != "f":
            raise BundleError(where, f"{key} has shape {arr.shape} ({arr.dtype}), expected {shape} floats", fix)
    for key in ("coef", "mean", "scale", "intercept", "calib_a", "calib_b"):
        if not np.isfinite(np.asarray(d[key])).all():
            raise BundleError(where, f"{key} contains NaN or infinity", fix)
    if (np.asarray(d["scale"]) <= 0).any():
        raise BundleError(where, "scale has non-positive entries", fix)


def _features_2d(X: Any, D: int, where: str) -> tuple[np.ndarray, bool]:
    """(n, D) float64 features from (D,) or (n, D); also whether the input was one vector."""
    try:
        A = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(where, "features are not numeric", "pass a float array shaped (D,) or (n, D)") from None
    single = A.ndim == 1
    if single:
        A = A[None]
    if A.ndim != 2 or A.shape[0] == 0:
        raise DataError(where, f"features must be shaped (D,) or (n, D), got {np.shape(X)}",
                        "pass one feature vector per image")
    if A.shape[1] != D:
        raise DataError(where, f"features have {A.shape[1]} dimensions, the model expects {D}",
                        "use the feature kind the model was trained on")
    if not np.isfinite(A).all():
        raise DataError(where, "features contain NaN or infinity", "re-extract the image's features")
    return A, single


class LinearDetectorRuntime:
    """Predict-only detector rebuilt from ``viewsel.svm/1`` arrays (numpy only).

    Gives exactly what :class:`viewsel_ros.detectors.SVMDetector` gives on the same arrays (both
    call :func:`linear_decisions`, :func:`decisions_to_index` and :func:`proba_from_decisions`).

    Attributes:
        classes_: (k,) class names. mean_, scale_, coef_, intercept_, calib_a_, calib_b_: the arrays.
    """

    def __init__(self, classes: np.ndarray, mean: np.ndarray, scale: np.ndarray, coef: np.ndarray,
                 intercept: np.ndarray, calib_a: np.ndarray, calib_b: np.ndarray) -> None:
        self.classes_ = np.asarray(classes, dtype=str)
        self.mean_ = np.asarray(mean, dtype=np.float64)
        self.scale_ = np.asarray(scale, dtype=np.float64)
        self.coef_ = np.asarray(coef, dtype=np.float64)
        self.intercept_ = np.asarray(intercept, dtype=np.float64)
        self.calib_a_ = np.asarray(calib_a, dtype=np.float64)
        self.calib_b_ = np.asarray(calib_b, dtype=np.float64)

    @classmethod
    def from_arrays(cls, d: Mapping[str, np.ndarray], where: str = "detector") -> LinearDetectorRuntime:
        """Rebuild from :meth:`SVMDetector.to_arrays` output.

        Raises:
            BundleError: the arrays are incomplete or inconsistent.
        """
        check_detector_arrays(d, where=where)
        return cls(*(np.asarray(d[k]).copy() for k in ("classes", "mean", "scale", "coef", "intercept",
                                                       "calib_a", "calib_b")))

    @property
    def n_features(self) -> int:
        return int(self.coef_.shape[1])

    def decision_function(self, X: Any) -> np.ndarray:
        """Signed margins: (n,) for two classes (positive means ``classes_[1]``), else (n, k)."""
        A, _ = _features_2d(X, self.n_features, "detector")
        d = linear_decisions(A, self.mean_, self.scale_, self.coef_, self.intercept_)
        return d[:, 0] if d.shape[1] == 1 else d

    def predict(self, X: Any) -> np.ndarray:
        """Class names from the margins."""
        d = self.decision_function(X)
        return self.classes_[decisions_to_index(d if d.ndim == 2 else d[:, None])]

    def predict_proba(self, X: Any) -> np.ndarray:
        """Calibrated class probabilities, (n, n_classes), columns in ``classes_`` order."""
        d = self.decision_function(X)
        return proba_from_decisions(d if d.ndim == 2 else d[:, None], self.calib_a_, self.calib_b_)


# ----------------------------------------------------------------------------- ranking
def rank_by_scores(scores: np.ndarray, static_rank: np.ndarray) -> np.ndarray:
    """Views best first by score (descending); equal scores follow ``static_rank``.

    Args:
        scores: (n,) or (T, n) scores.
        static_rank: (n,) view indices, best first (a permutation of 0..n-1).

    Returns:
        int array shaped like ``scores``: view indices, best first (per row).
    """
    s = np.asarray(scores, dtype=np.float64)
    pos = np.empty(static_rank.size, dtype=np.intp)
    pos[np.asarray(static_rank, dtype=np.intp)] = np.arange(static_rank.size)
    if s.ndim == 1:
        return np.lexsort((pos, -s)).astype(np.intp)
    # lexsort along the last axis of 2-D keys: the last key is the primary one.
    return np.lexsort((np.broadcast_to(pos, s.shape), -s), axis=-1).astype(np.intp)


# ----------------------------------------------------------------------------- fallback
def _check_fusion(fusion: str) -> None:
    if fusion not in FUSIONS:
        raise DataError("fallback", f"unknown fusion {fusion!r}", f"one of {FUSIONS}")


def fuse_probas(probas: np.ndarray, fusion: str = "logsum") -> np.ndarray:
    """Fuse calibrated probabilities of several views (axis -2) into one distribution.

    Args:
        probas: (..., j, k) probabilities of j views over k classes.
        fusion: ``"logsum"`` (product of experts, clipped at :data:`PROBA_FLOOR`) or ``"mean"``.

    Returns:
        (..., k) probabilities summing to 1.
    """
    _check_fusion(fusion)
    p = np.asarray(probas, dtype=np.float64)
    if fusion == "mean":
        return p.mean(axis=-2)
    L = np.log(np.maximum(p, PROBA_FLOOR)).sum(axis=-2)
    L -= L.max(axis=-1, keepdims=True)
    e = np.exp(L)
    return e / e.sum(axis=-1, keepdims=True)


@dataclass(frozen=True)
class FallbackPath:
    """What the fallback would conclude after taking the first j ranked views, for every j.

    Attributes:
        pred: (T, n) class index after j+1 views.
        confidence: (T, n) confidence after j+1 views.
        proba: (T, n, k) the (fused) probabilities after j+1 views.
    """

    pred: np.ndarray
    confidence: np.ndarray
    proba: np.ndarray


@dataclass(frozen=True)
class FallbackResult:
    """Outcome of the sequential fallback for T trials.

    Attributes:
        pred: (T,) class index. confidence: (T,). proba: (T, k). n_used: (T,) views used (>= 1).
        views: (T, budget) the ranked views considered, -1 beyond ``n_used``.
    """

    pred: np.ndarray
    confidence: np.ndarray
    proba: np.ndarray
    n_used: np.ndarray
    views: np.ndarray


def _as_batch(rank: Any, probas_per_view: Any, preds_per_view: Any) -> tuple[np.ndarray, np.ndarray,
                                                                              np.ndarray | None, bool]:
    r = np.asarray(rank)
    P = np.asarray(probas_per_view, dtype=np.float64)
    single = r.ndim == 1
    if single:
        r, P = r[None], P[None]
        if preds_per_view is not None:
            preds_per_view = np.asarray(preds_per_view)[None]
    if r.ndim != 2 or P.ndim != 3 or P.shape[:2] != r.shape or r.dtype.kind not in "iu":
        raise DataError("fallback", f"rank {np.shape(rank)} and probas {np.shape(probas_per_view)} do not match",
                        "pass rank (n,) or (T, n) view indices and probas (n, k) or (T, n, k)")
    n = r.shape[1]
    if ((r < 0) | (r >= n)).any():
        raise DataError("fallback", f"rank holds view indices outside 0..{n - 1}", "pass a ranking of the views")
    pv = None
    if preds_per_view is not None:
        pv = np.asarray(preds_per_view)
        if pv.shape != r.shape:
            raise DataError("fallback", f"preds_per_view has shape {pv.shape}, expected {r.shape}",
                            "pass one predicted class index per view")
    return r.astype(np.intp), P, pv, single


def fallback_path(rank: Any, probas_per_view: Any, preds_per_view: Any = None, fusion: str = "logsum"
                  ) -> FallbackPath:
    """The fallback's conclusion after 1, 2, ..., n ranked views (vectorised over trials).

    Args:
        rank: (n,) or (T, n) view indices, best first.
        probas_per_view: (n, k) or (T, n, k) calibrated probabilities of every view's detector,
            indexed by view (not by rank).
        preds_per_view: (n,) or (T, n) class index each view's detector decides (its margin); the
            outcome after one view. ``None``: the argmax of that view's probabilities.
        fusion: see :func:`fuse_probas`.

    Returns:
        A :class:`FallbackPath` (batched even for one trial).
    """
    _check_fusion(fusion)
    r, P, pv, _ = _as_batch(rank, probas_per_view, preds_per_view)
    T, n, k = P.shape
    rows = np.arange(T)[:, None]
    Pr = P[rows, r]  # (T, n, k) in ranked order
    if fusion == "mean":
        fused = np.cumsum(Pr, axis=1) / np.arange(1, n + 1)[None, :, None]
    else:
        L = np.cumsum(np.log(np.maximum(Pr, PROBA_FLOOR)), axis=1)
        L -= L.max(axis=-1, keepdims=True)
        e = np.exp(L)
        fused = e / e.sum(axis=-1, keepdims=True)
    pred = np.argmax(fused, axis=-1).astype(np.intp)
    conf = np.take_along_axis(fused, pred[..., None], axis=-1)[..., 0]
    # one view: the detector's own decision and the calibrated probability of that class
    first = np.argmax(Pr[:, 0], axis=-1) if pv is None else pv[np.arange(T), r[:, 0]].astype(np.intp)
    fused[:, 0] = Pr[:, 0]
    pred[:, 0] = first
    conf[:, 0] = Pr[np.arange(T), 0, first]
    return FallbackPath(pred=pred, confidence=conf, proba=fused)


def _used_from_path(conf: np.ndarray, threshold: np.ndarray, budget: int) -> np.ndarray:
    """Views used: the first j <= budget whose confidence reaches the threshold, else budget.

    ``conf`` (T, n); ``threshold`` broadcasts against (T, ...) leading dims via a trailing axis.
    """
    stop = conf[..., :budget] >= threshold[..., None]
    stop[..., budget - 1] = True
    return np.argmax(stop, axis=-1) + 1


def fallback_predict(rank: Any, probas_per_view: Any, threshold: float, budget: int, *,
                     preds_per_view: Any = None, fusion: str = "logsum") -> FallbackResult:
    """Sequential fallback: ranked views until the confidence reaches ``threshold`` or ``budget``.

    Used by the evaluation and, through :class:`ActiveRuntime`, at run time.

    Args:
        rank: (n,) or (T, n) view indices, best first (from :func:`rank_by_scores`).
        probas_per_view: (n, k) or (T, n, k) calibrated probabilities of every view's detector.
        threshold: stop once the confidence is >= this (0: never fall back; > 1: always use the budget).
        budget: the most views to use (1..n).
        preds_per_view: each view's decided class index (see :func:`fallback_path`).
        fusion: ``"logsum"`` or ``"mean"`` (see module doc).

    Returns:
        A :class:`FallbackResult` (batched: T rows, T = 1 for one trial).

    Raises:
        DataError: shapes do not match, budget outside 1..n, unknown fusion.
    """
    path = fallback_path(rank, probas_per_view, preds_per_view, fusion)
    T, n = path.pred.shape
    if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or not 1 <= budget <= n:
        raise DataError("fallback", f"budget must be an integer in 1..{n}, got {budget!r}",
                        f"use 1 (no fallback) up to {n} (every view)")
    if not np.isfinite(float(threshold)):
        raise DataError("fallback", f"threshold must be a finite number, got {threshold!r}", "use e.g. 0.9")
    used = _used_from_path(path.confidence, np.full(T, float(threshold)), int(budget))
    j = used - 1
    t = np.arange(T)
    r = np.asarray(rank, dtype=np.intp).reshape(T, n)
    views = np.where(np.arange(int(budget))[None, :] < used[:, None], r[:, :int(budget)], -1)
    return FallbackResult(pred=path.pred[t, j], confidence=path.confidence[t, j], proba=path.proba[t, j],
                          n_used=used, views=views)


def fallback_step(probas_taken: Any, threshold: float, budget: int, *, first_pred: int | None = None,
                  fusion: str = "logsum") -> tuple[int, float, np.ndarray, bool]:
    """One decision of the sequential fallback at run time, after taking ``j`` views.

    The same rule as :func:`fallback_predict` (which gives the same answer for the same views).

    Args:
        probas_taken: (j, k) calibrated probabilities of the views taken so far, in ranked order.
        threshold: the confidence at which to stop.
        budget: the most views to use.
        first_pred: the first view's decided class index (its margin); ``None``: argmax of its probabilities.
        fusion: ``"logsum"`` or ``"mean"``.

    Returns:
        ``(pred, confidence, proba, stop)``: class index, confidence, (k,) probabilities, and
        whether to stop (True: report ``pred``; False: take the next ranked view).
    """
    P = np.asarray(probas_taken, dtype=np.float64)
    if P.ndim != 2 or P.shape[0] < 1:
        raise DataError("fallback", f"probas_taken must be (j >= 1, k), got {P.shape}", "pass one row per view taken")
    j = P.shape[0]
    rank = np.arange(j)
    preds = None if first_pred is None else np.full(j, int(first_pred))
    path = fallback_path(rank, P, preds, fusion)
    pred, conf = int(path.pred[0, -1]), float(path.confidence[0, -1])
    stop = j >= int(budget) or conf >= float(threshold)
    return pred, conf, path.proba[0, -1].copy(), bool(stop)


# ----------------------------------------------------------------------------- active selector
_ACTIVE_NEED = ("format", "iov", "mean", "scale", "coef", "intercept", "score_a", "score_b", "static_rank",
                "thresholds", "fusion")


def check_active_arrays(d: Mapping[str, np.ndarray], n_views: int | None = None, n_features: int | None = None,
                        where: str = "active") -> None:
    """Check that ``d`` (``viewsel.active/1`` arrays) describes a usable active selector.

    Args:
        d: the arrays (:meth:`viewsel_ros.selection.ActiveSelector.to_arrays`).
        n_views: expected number of views, if known.
        n_features: expected IOV feature dimension, if known.
        where: what to name in errors.

    Raises:
        BundleError: a key is missing, a shape or value is inconsistent.
    """
    fix = _fix()
    missing = [k for k in _ACTIVE_NEED if k not in d]
    if missing:
        raise BundleError(where, f"lacks the arrays {missing}", fix)
    if str(np.asarray(d["format"])) != ACTIVE_ARRAYS_FORMAT:
        raise BundleError(where, f"has format {str(np.asarray(d['format']))!r}, expected {ACTIVE_ARRAYS_FORMAT!r}",
                          fix)
    coef = np.asarray(d["coef"])
    if coef.ndim != 2 or coef.dtype.kind != "f" or coef.shape[0] < 1:
        raise BundleError(where, f"coef has shape {coef.shape} ({coef.dtype}), expected (n_views, D) floats", fix)
    n, D = coef.shape
    if n_views is not None and n != int(n_views):
        raise BundleError(where, f"coef has {n} rows but the model has {n_views} views", fix)
    if n_features is not None and D != int(n_features):
        raise BundleError(where, f"coef has {D} features but the IOV feature kind has {n_features}", fix)
    for key, shape in (("mean", (D,)), ("scale", (D,)), ("intercept", (n,)), ("score_a", (n,)), ("score_b", (n,)),
                       ("thresholds", (n,))):
        arr = np.asarray(d[key])
        if arr.shape != shape or arr.dtype.kind != "f":
            raise BundleError(where, f"{key} has shape {arr.shape} ({arr.dtype}), expected {shape} floats", fix)
        if not np.isfinite(arr).all():
            raise BundleError(where, f"{key} contains NaN or infinity", fix)
    if not np.isfinite(coef).all():
        raise BundleError(where, "coef contains NaN or infinity", fix)
    if (np.asarray(d["scale"]) <= 0).any():
        raise BundleError(where, "scale has non-positive entries", fix)
    if (np.asarray(d["score_a"]) < 0).any():
        raise BundleError(where, "score_a has negative entries (a larger margin must never score lower)", fix)
    sr = np.asarray(d["static_rank"])
    if sr.dtype.kind not in "iu" or sr.shape != (n,) or sorted(sr.tolist()) != list(range(n)):
        raise BundleError(where, f"static_rank must be a permutation of 0..{n - 1}, got {sr.tolist()}", fix)
    iov = np.asarray(d["iov"])
    if iov.dtype.kind not in "iu" or iov.shape != () or not 0 <= int(iov) < n:
        raise BundleError(where, f"iov must be a view index in 0..{n - 1}, got {iov.tolist()}", fix)
    if str(np.asarray(d["fusion"])) not in FUSIONS:
        raise BundleError(where, f"unknown fusion {str(np.asarray(d['fusion']))!r}", f"one of {FUSIONS}; {fix}")


class ActiveRuntime:
    """Predict-only active selector (paper Algorithm 2) plus the fallback rule, from plain arrays.

    Gives exactly what :class:`viewsel_ros.selection.ActiveSelector` gives on the same arrays.

    Attributes:
        iov: index of the information-optimizing view (the image to capture first).
        static_rank: (n,) views best first by static accuracy (tie-break of the scores).
        thresholds: (n,) fallback threshold for each budget (``thresholds[b - 1]``; budget 1 never
            falls back).
        fusion: the fallback's fusion rule.
        n_views, n_features: sizes.
    """

    def __init__(self, iov: int, mean: np.ndarray, scale: np.ndarray, coef: np.ndarray, intercept: np.ndarray,
                 static_rank: np.ndarray, thresholds: np.ndarray, fusion: str = "logsum",
                 score_a: np.ndarray | None = None, score_b: np.ndarray | None = None) -> None:
        self.iov = int(iov)
        self.mean = np.asarray(mean, dtype=np.float64)
        self.scale = np.asarray(scale, dtype=np.float64)
        self.coef = np.asarray(coef, dtype=np.float64)
        self.intercept = np.asarray(intercept, dtype=np.float64)
        self.static_rank = np.asarray(static_rank, dtype=np.intp)
        self.thresholds = np.asarray(thresholds, dtype=np.float64)
        self.fusion = str(fusion)
        n = self.coef.shape[0]
        self.score_a = np.ones(n) if score_a is None else np.asarray(score_a, dtype=np.float64)
        self.score_b = np.zeros(n) if score_b is None else np.asarray(score_b, dtype=np.float64)

    @classmethod
    def from_arrays(cls, d: Mapping[str, np.ndarray], where: str = "active") -> ActiveRuntime:
        """Rebuild from :meth:`ActiveSelector.to_arrays` output (numpy only).

        Raises:
            BundleError: the arrays are incomplete or inconsistent.
        """
        check_active_arrays(d, where=where)
        return cls(int(np.asarray(d["iov"])), np.asarray(d["mean"]).copy(), np.asarray(d["scale"]).copy(),
                   np.asarray(d["coef"]).copy(), np.asarray(d["intercept"]).copy(),
                   np.asarray(d["static_rank"]).copy(), np.asarray(d["thresholds"]).copy(),
                   str(np.asarray(d["fusion"])), np.asarray(d["score_a"]).copy(), np.asarray(d["score_b"]).copy())

    @property
    def n_views(self) -> int:
        return int(self.coef.shape[0])

    @property
    def n_features(self) -> int:
        return int(self.coef.shape[1])

    @property
    def needs_iov_image(self) -> bool:
        """False when every view's score is a constant (all degenerate): the ranking needs no image."""
        return bool(np.any((self.coef != 0.0).any(axis=1) & (self.score_a != 0.0)))

    def scores(self, x_iov: Any) -> np.ndarray:
        """Scores of "view v is right" from the IOV image: (n,) for one (D,) vector, (T, n) for (T, D)."""
        A, single = _features_2d(x_iov, self.n_features, "active selector: IOV features")
        s = self.score_a * linear_decisions(A, self.mean, self.scale, self.coef, self.intercept) + self.score_b
        return s[0] if single else s

    def rank(self, x_iov: Any) -> np.ndarray:
        """View indices best first (ties: static rank): (n,) or (T, n)."""
        return rank_by_scores(self.scores(x_iov), self.static_rank)

    def ocv(self, x_iov: Any) -> int | np.ndarray:
        """The outcome-classification view (int for one vector, (T,) for several)."""
        r = self.rank(x_iov)
        return int(r[0]) if r.ndim == 1 else r[:, 0]

    def images_needed(self, ocv: int) -> int:
        """Images to capture for IOV -> OCV: 1 when the OCV is the IOV (or no IOV image is needed), else 2."""
        return 1 if (int(ocv) == self.iov or not self.needs_iov_image) else 2

    def threshold(self, budget: int) -> float:
        """The fallback threshold chosen for ``budget`` views."""
        if not 1 <= int(budget) <= self.n_views:
            raise DataError("fallback", f"budget must be in 1..{self.n_views}, got {budget!r}",
                            f"use 1 (no fallback) up to {self.n_views}")
        return float(self.thresholds[int(budget) - 1])

    def fallback(self, probas_taken: Any, budget: int, *, first_pred: int | None = None,
                 threshold: float | None = None) -> tuple[int, float, np.ndarray, bool]:
        """:func:`fallback_step` with this model's fusion and (default) threshold for ``budget``."""
        t = self.threshold(budget) if threshold is None else float(threshold)
        return fallback_step(probas_taken, t, budget, first_pred=first_pred, fusion=self.fusion)

    def fallback_predict(self, rank: Any, probas_per_view: Any, budget: int, *, preds_per_view: Any = None,
                         threshold: float | None = None) -> FallbackResult:
        """:func:`fallback_predict` with this model's fusion and (default) threshold for ``budget``."""
        t = self.threshold(budget) if threshold is None else float(threshold)
        return fallback_predict(rank, probas_per_view, t, budget, preds_per_view=preds_per_view, fusion=self.fusion)
