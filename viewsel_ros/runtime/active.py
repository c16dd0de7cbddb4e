"""Numpy-only active selector (paper Algorithm 2, ``viewsel.active/1`` arrays).

``score(v) = score_a[v] * m(v) + score_b[v]`` with ``m(v)`` the ``S_{v,iov}`` margin toward
"view v's detector is right" on the IOV image's standardized features (``a = 1, b = 0``: the
paper's raw margin; otherwise the logit of a Platt-calibrated probability); views are ranked by
score, ties by the static rank. A view whose detector was always (never) right in training has
``coef = 0`` and a constant ``intercept = +DEGENERATE_SCORE`` (``-DEGENERATE_SCORE``), so the same
linear formula covers it. :class:`viewsel_ros.learn.active.ActiveSelector` learns these arrays and
predicts through :class:`ActiveRuntime`.

*Departure from the paper* (the stay bonus, ``stay_bonus``): the score of the static top view
(``static_rank[0]``) gets ``+ stay_bonus``, so another view becomes the OCV only when its score
beats the static view's by more than the bonus (ties keep the static view). ``stay_bonus = 0`` is
the paper's Algorithm 2; arrays without the entry (older bundles) load with 0. The bonus is
learned inside the training trials (:class:`~viewsel_ros.learn.active.ActiveSelector`, ``stay``).
:func:`active_scores` is the one formula of the ranking scores, used for the run-time scores and
for the out-of-fold scores the selector learns its bonus and fallback thresholds on.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from viewsel_ros.errors import BundleError, DataError
from viewsel_ros.runtime.fallback import FUSIONS
from viewsel_ros.runtime.linear import RETRAIN, features_2d, linear_decisions

__all__ = ["ACTIVE_ARRAYS_FORMAT", "DEGENERATE_SCORE", "STAY_BONUS", "ActiveRuntime", "active_scores",
           "check_active_arrays", "rank_by_scores"]

#: ``format`` entry of an active selector's arrays (:meth:`viewsel_ros.learn.active.ActiveSelector.to_arrays`).
ACTIVE_ARRAYS_FORMAT = "viewsel.active/1"
#: Constant score of a view whose detector was always (+) or never (-) right in training. Linear
#: SVM margins on standardized features are O(1) to O(100), so this dominates every trained score.
DEGENERATE_SCORE = 1e6
#: The stay bonus of a selector that stays (``ActiveSelector(stay="auto")``): it keeps the static top
#: view first against every trained (non-constant) score, but not against a view that was always
#: right in training (its constant ``+DEGENERATE_SCORE``), which still wins.
STAY_BONUS = DEGENERATE_SCORE / 2


def active_scores(margins: np.ndarray, score_a: np.ndarray, score_b: np.ndarray, static_rank: np.ndarray,
                  stay_bonus: float = 0.0) -> np.ndarray:
    """The ranking scores ``score_a * margin + score_b``, plus ``stay_bonus`` on the static top view.

    Args:
        margins: (n,) or (T, n) ``S_{v,iov}`` margins.
        score_a, score_b: (n,) the score transform.
        static_rank: (n,) views best first by static accuracy; ``static_rank[0]`` gets the bonus.
        stay_bonus: >= 0 (0: the paper's Algorithm 2).

    Returns:
        float array shaped like ``margins``.
    """
    s = np.asarray(score_a, dtype=np.float64) * np.asarray(margins, dtype=np.float64) + np.asarray(score_b)
    if stay_bonus:
        s[..., int(np.asarray(static_rank)[0])] += float(stay_bonus)
    return s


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


_ACTIVE_NEED = ("format", "iov", "mean", "scale", "coef", "intercept", "score_a", "score_b", "static_rank",
                "thresholds", "fusion")


def check_active_arrays(d: Mapping[str, np.ndarray], n_views: int | None = None, n_features: int | None = None,
                        where: str = "active") -> None:
    """Check that ``d`` (``viewsel.active/1`` arrays) describes a usable active selector.

    Args:
        d: the arrays (:meth:`viewsel_ros.learn.active.ActiveSelector.to_arrays`).
        n_views: expected number of views, if known.
        n_features: expected IOV feature dimension, if known.
        where: what to name in errors.

    Raises:
        BundleError: a key is missing, a shape or value is inconsistent.
    """
    fix = RETRAIN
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
    if "stay_bonus" in d:  # optional: older arrays (without it) mean the paper's rule, bonus 0
        sb = np.asarray(d["stay_bonus"])
        if sb.shape != () or sb.dtype.kind != "f" or not np.isfinite(sb) or float(sb) < 0:
            raise BundleError(where, f"stay_bonus must be one finite float >= 0, got {sb.tolist()!r} ({sb.dtype})",
                              fix)


class ActiveRuntime:
    """Predict-only active selector (paper Algorithm 2) plus the fallback rule, from plain arrays.

    Gives exactly what :class:`viewsel_ros.learn.active.ActiveSelector` gives on the same arrays.

    Attributes:
        iov: index of the information-optimizing view (the image to capture first).
        static_rank: (n,) views best first by static accuracy (tie-break of the scores).
        thresholds: (n,) fallback threshold for each budget (``thresholds[b - 1]``; budget 1 never
            falls back).
        stay: the stay bonus added to the static top view's score (0: the paper's rule).
        fusion: the fallback's fusion rule.
        n_views, n_features: sizes.
    """

    def __init__(self, iov: int, mean: np.ndarray, scale: np.ndarray, coef: np.ndarray, intercept: np.ndarray,
                 static_rank: np.ndarray, thresholds: np.ndarray, fusion: str = "logsum",
                 score_a: np.ndarray | None = None, score_b: np.ndarray | None = None, stay: float = 0.0) -> None:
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
        self.stay = float(stay)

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
                   str(np.asarray(d["fusion"])), np.asarray(d["score_a"]).copy(), np.asarray(d["score_b"]).copy(),
                   float(np.asarray(d.get("stay_bonus", 0.0))))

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
        """Ranking scores of "view v is right" from the IOV image (:func:`active_scores`, the stay
        bonus included): (n,) for one (D,) vector, (T, n) for (T, D)."""
        A, single = features_2d(x_iov, self.n_features, "active selector: IOV features")
        s = active_scores(linear_decisions(A, self.mean, self.scale, self.coef, self.intercept), self.score_a,
                          self.score_b, self.static_rank, self.stay)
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
