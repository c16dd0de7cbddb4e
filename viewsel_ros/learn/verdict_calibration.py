"""Fitting the verdict calibration map: what a verdict's raw confidence means, on out-of-fold conclusions.

The map (:mod:`viewsel_ros.runtime.verdict_calibration`, what the verifier applies) turns the raw
confidence of a verdict — the probability the one fallback rule gives the class it concludes —
into the confidence the verdict reports, ``sigmoid(a · logit(raw) + b)``. :class:`VerdictCalibrator`
fits ``a, b`` for one ranking and budget with the package's one Platt fit
(:func:`viewsel_ros.learn.smo.platt`, slope kept >= 0, so the map is monotone) of "the verdict was
right" on ``logit(raw)``, over the **out-of-fold conclusions** of the training trials: the same
fallback paths the risk control certifies its success thresholds on
(:func:`viewsel_ros.evaluate.active.oof_paths`), stopped where the one rule stops them
(:func:`viewsel_ros.runtime.fallback.views_used`, without a success gate) at that budget's fallback
threshold. With R repeats of out-of-fold conclusions every conclusion weighs 1/R, so each training
trial counts once (as in :mod:`viewsel_ros.learn.risk`). Maps are fitted for the rankings of
:data:`CALIBRATED_RANKINGS` only (why: there).

Why it is needed and what it does not do: README, *Calibrated confidence*. It changes no decision:
the fallback and success thresholds keep acting on the raw confidence.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.base import BaseEstimator

from viewsel_ros.errors import DataError
from viewsel_ros.learn.smo import platt
from viewsel_ros.runtime.fallback import views_used
from viewsel_ros.runtime.verdict_calibration import VerdictMap, apply_map, logit

__all__ = ["CALIBRATED_RANKINGS", "VerdictCalibrator", "conclusions"]

#: The rankings a verdict map is fitted for. ``active``: each training trial's views are ordered by
#: the selector's *out-of-fold* scores, so no trial's own outcome chose the views it is concluded
#: from. Not ``static``: the static ranking was chosen by these same trials' out-of-fold accuracies,
#: so its first view is right more often on them than on new trials (the best of n noisy accuracies
#: is optimistic), and a map fitted there over-states: on the outer held-out folds (10 x 10, SVM) it
#: said 75.9 % for 70.2 % right (two-sided scene) and 89.0 % for 82.2 % (``bags/insertion_40``),
#: where the per-view Platt confidence errs the safe way (67.5 %, 75.9 %). A static verdict keeps
#: its view's Platt-calibrated confidence.
CALIBRATED_RANKINGS = ("active",)


def conclusions(pred: Any, confidence: Any, *, threshold: float = 0.0, budget: int = 1
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the one fallback rule (no success gate) stops on fallback paths, and what it concludes.

    Args:
        pred: ([R,] m, J) class index after 1..J ranked views (a :class:`FallbackPath`'s ``pred``).
        confidence: the matching raw confidences.
        threshold: the fallback threshold of this budget (0 for budget 1).
        budget: views at most (1..J).

    Returns:
        ``(pred, confidence, used)``, each (R, m): the concluded class, its raw confidence, the views used.

    Raises:
        DataError: shapes do not match, a bad budget.
    """
    P = np.asarray(pred)
    C = np.asarray(confidence, dtype=np.float64)
    if P.ndim == 2:
        P, C = P[None], C[None]
    if P.ndim != 3 or C.shape != P.shape or P.dtype.kind not in "iu":
        raise DataError("verdict calibration", f"pred {np.shape(pred)} and confidence {np.shape(confidence)} do not "
                        "match", "pass ([R,] m, J) fallback paths (class indices and their confidences)")
    J = P.shape[2]
    if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or not 1 <= budget <= J:
        raise DataError("verdict calibration", f"budget must be an integer in 1..{J}, got {budget!r}", f"use 1..{J}")
    used = views_used(C, float(threshold), int(budget), pred=P)
    j = (used - 1)[..., None]
    return np.take_along_axis(P, j, axis=2)[..., 0], np.take_along_axis(C, j, axis=2)[..., 0], used


class VerdictCalibrator(BaseEstimator):
    """The verdict calibration map of one ranking and budget (module doc).

    Args:
        max_iter: Newton iterations of the Platt fit at most.

    Attributes:
        a_, b_: the map ``sigmoid(a_ · logit(raw) + b_)`` (``a_ >= 0``).
        n_: training trials (m). conclusions_: out-of-fold conclusions fitted on (R · m).
        accuracy_: share of them right. mean_raw_: their mean raw confidence.
        map_: the :class:`~viewsel_ros.runtime.verdict_calibration.VerdictMap` (what a bundle stores).
    """

    def __init__(self, max_iter: int = 100) -> None:
        self.max_iter = max_iter

    def fit(self, pred: Any, confidence: Any, y: Any, *, threshold: float = 0.0, budget: int = 1
            ) -> VerdictCalibrator:
        """Fit on out-of-fold fallback paths (see :func:`conclusions` for the arguments; ``y`` (m,)
        the true class indices)."""
        fp, fc, _ = conclusions(pred, confidence, threshold=threshold, budget=budget)
        yi = np.asarray(y)
        R, m = fp.shape
        if yi.shape != (m,) or yi.dtype.kind not in "iu":
            raise DataError("verdict calibration", f"y has shape {yi.shape}, the paths hold {m} trials",
                            "pass one true class index per training trial")
        right = fp == yi[None, :]
        a, b = platt(logit(fc).ravel(), right.ravel(), np.full(R * m, 1.0 / R), max_iter=int(self.max_iter))
        self.a_, self.b_ = float(a), float(b)
        self.n_, self.conclusions_ = int(m), int(R * m)
        self.accuracy_, self.mean_raw_ = float(right.mean()), float(fc.mean())
        self.map_ = VerdictMap(self.a_, self.b_, self.n_)
        return self

    def transform(self, raw: Any) -> np.ndarray:
        """The reported confidences of raw ones (the runtime's :func:`~viewsel_ros.runtime.verdict_calibration.apply_map`)."""
        if not hasattr(self, "map_"):
            from sklearn.exceptions import NotFittedError

            raise NotFittedError("this VerdictCalibrator is not fitted yet; call fit first")
        return apply_map(raw, self.a_, self.b_)
