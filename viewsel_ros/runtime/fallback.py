"""The sequential fallback (beyond the paper): the ONE rule the evaluation scores and the verifier runs.

Take the views in ranked order. After the first view the outcome is its detector's decision
(what cross-validation scored) and the confidence is the calibrated probability of that class;
after ``j >= 2`` views the outcome is the argmax of the fused probabilities and the confidence
their maximum (:func:`fallback_path`). Stop as soon as the confidence reaches the threshold or
``budget`` views were used (:func:`views_used`). Fusion (``"logsum"``, the default) multiplies the
views' calibrated probabilities (sum of log-probabilities, each clipped to ``[PROBA_FLOOR, 1]``)
and renormalises: the Bayes combination of views whose errors are independent given the outcome,
under a flat class prior. An uninformative view (``p = 1/k``) leaves the fused belief unchanged,
whereas the mean (``"mean"``, the linear opinion pool) would dilute a confident first view towards
``1/k`` and make every extra view look like lost confidence; the clip keeps one over-confident,
wrongly calibrated detector from vetoing all others (its log-odds are capped at about 6.9).

**The success gate** (optional: a success class index and a success threshold λ, from
:mod:`viewsel_ros.learn.risk`): a conclusion of the success class only counts as confident when its
confidence reaches ``max(threshold, λ)`` (other classes stop at ``threshold`` as before), so a
doubtful "success" takes the next-ranked view; when the budget is spent on a success conclusion
below λ the result is *uncertain* (:func:`gated`): it may not be reported as success. Without a
gate (``success_threshold=None``) the rule is exactly the one above.

Three entry points, one rule: :func:`fallback_predict` (batched, what the nested evaluation
scores), :func:`fallback_step` (one decision after each live view, what the verifier runs), and
:func:`fallback_path` + :func:`views_used` (every threshold at once, how the active selector
chooses its thresholds and :mod:`viewsel_ros.learn.risk` its success thresholds); all three stop
and gate through :func:`views_used` and :func:`gated`. ``test/test_one_rule.py`` runs the live
coroutine and the evaluation's scoring on the same held-out trials, with and without a gate, and
checks they agree view for view.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from viewsel_ros.errors import DataError

__all__ = [
    "FUSIONS",
    "PROBA_FLOOR",
    "FallbackPath",
    "FallbackResult",
    "FallbackStep",
    "fallback_path",
    "fallback_predict",
    "fallback_step",
    "fuse_probas",
    "gated",
    "views_used",
]

#: Fusion rules of the sequential fallback.
FUSIONS = ("logsum", "mean")
#: Lower clip of a calibrated probability before its logarithm enters ``"logsum"`` fusion.
PROBA_FLOOR = 1e-3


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
class FallbackStep:
    """The fallback's conclusion after the views taken so far (:func:`fallback_step`).

    Attributes:
        pred: class index. confidence: its confidence. proba: (k,) probabilities.
        stop: True: report ``pred``; False: take the next ranked view.
        uncertain: the conclusion is the success class below the success threshold (:func:`gated`):
            if no further view is taken it may not be reported as success (always False without a gate).
    """

    pred: int
    confidence: float
    proba: np.ndarray
    stop: bool
    uncertain: bool = False


@dataclass(frozen=True)
class FallbackResult:
    """Outcome of the sequential fallback for T trials.

    Attributes:
        pred: (T,) class index. confidence: (T,). proba: (T, k). n_used: (T,) views used (>= 1).
        views: (T, budget) the ranked views considered, -1 beyond ``n_used``.
        uncertain: (T,) bool: the budget was spent on a success conclusion below the success
            threshold (:func:`gated`; all False without a gate).
    """

    pred: np.ndarray
    confidence: np.ndarray
    proba: np.ndarray
    n_used: np.ndarray
    views: np.ndarray
    uncertain: np.ndarray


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


def _check_gate(success: Any, success_threshold: Any, k: int | None = None) -> bool:
    """True when a success gate is on; validates it."""
    if success_threshold is None:
        return False
    if isinstance(success, bool) or not isinstance(success, (int, np.integer)) or success < 0 or \
            (k is not None and success >= k):
        raise DataError("fallback", f"a success threshold needs the success class index, got {success!r}",
                        f"pass success= the index of the success class (0..{'k-1' if k is None else k - 1})")
    lam = np.asarray(success_threshold, dtype=np.float64)
    if not np.isfinite(lam).all() or (lam < 0).any():
        raise DataError("fallback", f"success threshold must be a number >= 0, got {success_threshold!r}",
                        "pass a probability (e.g. 0.93) or None for no gate")
    return True


def gated(pred: Any, confidence: Any, success: int | None, success_threshold: Any) -> np.ndarray:
    """The success gate: True where a conclusion is the success class with a confidence below the
    success threshold λ (it does not count as confident, and is *uncertain* once the budget is spent).

    Args:
        pred, confidence: (..., J) conclusions after 1..J views (or any matching shape).
        success: index of the success class (ignored without a threshold).
        success_threshold: λ, a scalar or an array broadcasting against the leading dims
            (``...``); ``None``: no gate (all False).
    """
    p = np.asarray(pred)
    if not _check_gate(success, success_threshold):
        return np.zeros(p.shape, dtype=bool)
    lam = np.asarray(success_threshold, dtype=np.float64)
    lam = lam.reshape(lam.shape + (1,) * max(0, p.ndim - lam.ndim)) if lam.ndim else lam
    return (p == int(success)) & (np.asarray(confidence, dtype=np.float64) < lam)


def views_used(confidence: np.ndarray, threshold: Any, budget: int, *, pred: Any = None, success: int | None = None,
               success_threshold: Any = None) -> np.ndarray:
    """The stopping rule: how many ranked views the fallback takes.

    The first ``j <= budget`` whose confidence reaches the threshold (and, with a success gate,
    is not a success conclusion below the success threshold: :func:`gated`), else ``budget``. On a
    path still being taken (fewer than ``budget`` conclusions, none of them confident) the answer
    is ``J + 1``: take another view. Every caller (the evaluation's scores, the choice of
    thresholds, the live verification) decides through this function.

    Args:
        confidence: (..., J) confidence after 1..J views (J >= 1).
        threshold: the threshold, a scalar or an array broadcasting against the leading dims.
        budget: the most views to use (>= 1).
        pred: (..., J) the class after 1..J views (needed with a success gate).
        success: index of the success class (with ``success_threshold``).
        success_threshold: λ, a scalar or an array broadcasting against the leading dims; ``None``: no gate.

    Returns:
        int array of the leading shape.
    """
    conf = np.asarray(confidence, dtype=np.float64)[..., :budget]
    J = conf.shape[-1]
    stop = conf >= np.asarray(threshold, dtype=np.float64)[..., None]
    if success_threshold is not None:
        if pred is None:
            raise DataError("fallback", "a success threshold needs the conclusions' classes",
                            "pass pred= the class after each view")
        stop = stop & ~gated(np.asarray(pred)[..., :budget], conf, success, success_threshold)
    if J >= budget:
        stop[..., budget - 1] = True
    return np.where(stop.any(axis=-1), np.argmax(stop, axis=-1) + 1, J + 1)


def fallback_predict(rank: Any, probas_per_view: Any, threshold: float, budget: int, *,
                     preds_per_view: Any = None, fusion: str = "logsum", success: int | None = None,
                     success_threshold: float | None = None) -> FallbackResult:
    """Sequential fallback: ranked views until the confidence reaches ``threshold`` or ``budget``.

    What the evaluation scores for a chosen threshold and budget (:func:`viewsel_ros.evaluate.active.fallback_outcomes`).

    Args:
        rank: (n,) or (T, n) view indices, best first (from :func:`rank_by_scores`).
        probas_per_view: (n, k) or (T, n, k) calibrated probabilities of every view's detector.
        threshold: stop once the confidence is >= this (0: never fall back; > 1: always use the budget).
        budget: the most views to use (1..n).
        preds_per_view: each view's decided class index (see :func:`fallback_path`).
        fusion: ``"logsum"`` or ``"mean"`` (see module doc).
        success, success_threshold: the success gate (see the module doc; ``None``: no gate).

    Returns:
        A :class:`FallbackResult` (batched: T rows, T = 1 for one trial).

    Raises:
        DataError: shapes do not match, budget outside 1..n, unknown fusion, a bad gate.
    """
    path = fallback_path(rank, probas_per_view, preds_per_view, fusion)
    _check_gate(success, success_threshold, path.proba.shape[-1])
    T, n = path.pred.shape
    if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or not 1 <= budget <= n:
        raise DataError("fallback", f"budget must be an integer in 1..{n}, got {budget!r}",
                        f"use 1 (no fallback) up to {n} (every view)")
    if not np.isfinite(float(threshold)):
        raise DataError("fallback", f"threshold must be a finite number, got {threshold!r}", "use e.g. 0.9")
    used = views_used(path.confidence, np.full(T, float(threshold)), int(budget), pred=path.pred, success=success,
                      success_threshold=success_threshold)
    j = used - 1
    t = np.arange(T)
    r = np.asarray(rank, dtype=np.intp).reshape(T, n)
    views = np.where(np.arange(int(budget))[None, :] < used[:, None], r[:, :int(budget)], -1)
    pred, conf = path.pred[t, j], path.confidence[t, j]
    return FallbackResult(pred=pred, confidence=conf, proba=path.proba[t, j], n_used=used, views=views,
                          uncertain=gated(pred, conf, success, success_threshold))


def fallback_step(probas_taken: Any, threshold: float, budget: int, *, first_pred: int | None = None,
                  fusion: str = "logsum", success: int | None = None,
                  success_threshold: float | None = None) -> FallbackStep:
    """One decision of the sequential fallback at run time, after taking ``j`` views.

    The live verification (:func:`viewsel_ros.runtime.verify.verify`, through
    :meth:`viewsel_ros.runtime.model.VerifierModel.conclude`) calls this after each classified
    view: the same :func:`fallback_path` and :func:`views_used` as :func:`fallback_predict`, on the
    views taken so far, so it takes the same views and stops at the same point.

    Args:
        probas_taken: (j, k) calibrated probabilities of the views taken so far, in ranked order.
        threshold: the confidence at which to stop.
        budget: the most views to use.
        first_pred: the first view's decided class index (its margin); ``None``: argmax of its probabilities.
        fusion: ``"logsum"`` or ``"mean"``.
        success, success_threshold: the success gate (see the module doc; ``None``: no gate).

    Returns:
        A :class:`FallbackStep`: the conclusion after the ``j`` views, whether to stop, and
        whether it is uncertain (a success conclusion below the success threshold).
    """
    P = np.asarray(probas_taken, dtype=np.float64)
    if P.ndim != 2 or P.shape[0] < 1:
        raise DataError("fallback", f"probas_taken must be (j >= 1, k), got {P.shape}", "pass one row per view taken")
    j = P.shape[0]
    preds = None if first_pred is None else np.full(j, int(first_pred))
    path = fallback_path(np.arange(j), P, preds, fusion)
    _check_gate(success, success_threshold, P.shape[1])
    used = int(views_used(path.confidence, np.full(1, float(threshold)), max(1, int(budget)), pred=path.pred,
                          success=success, success_threshold=success_threshold)[0])
    pred, conf = int(path.pred[0, -1]), float(path.confidence[0, -1])
    return FallbackStep(pred=pred, confidence=conf, proba=path.proba[0, -1].copy(), stop=used <= j,
                        uncertain=bool(gated(pred, conf, success, success_threshold)))
