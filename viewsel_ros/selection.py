"""Viewpoint selection (paper section III-C).

* Static selection (III-C.1): rank the views by cross-validated accuracy and always use the top
  one. :func:`rank_views` / :func:`choose_view` are the one implementation of "choose a view"; the
  nested cross-validation in :mod:`viewsel_ros.evaluation` calls :func:`choose_view` on each outer
  training part, and :class:`StaticSelector` uses :func:`rank_views` on the whole data set.
* Active selection (III-C.2, IOV -> OCV, Algorithms 1 and 2): not implemented yet; see the marked
  section at the end of this file.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator

from .errors import DataError

__all__ = ["StaticSelector", "choose_view", "rank_views"]

# Accuracies are ratios of counts; rounding before comparing makes equal counts tie exactly
# whatever the order of the floating-point sums that produced them.
_TIE_DECIMALS = 12


def rank_views(scores: Sequence[float] | np.ndarray, stds: Sequence[float] | np.ndarray | None = None) -> np.ndarray:
    """View indices, best first: highest score, then lowest std, then lowest index.

    Args:
        scores: (n,) cross-validated accuracy of each view.
        stds: (n,) spread of each view's accuracy (std across repeats); ``None`` means all equal.

    Returns:
        (n,) int array of view indices.

    Raises:
        DataError: no views, mismatched lengths or non-finite scores.
    """
    s = np.asarray(scores, dtype=np.float64).ravel()
    if s.size == 0:
        raise DataError("view selection", "there are no views to choose from", "give at least one view")
    sd = np.zeros_like(s) if stds is None else np.asarray(stds, dtype=np.float64).ravel()
    if sd.shape != s.shape:
        raise DataError("view selection", f"{s.size} scores but {sd.size} stds", "pass one std per view")
    if not (np.isfinite(s).all() and np.isfinite(sd).all()):
        raise DataError("view selection", "scores or stds contain NaN or infinity", "check the CV results")
    idx = np.arange(s.size)
    # np.lexsort sorts by the last key first.
    return np.lexsort((idx, np.round(sd, _TIE_DECIMALS), -np.round(s, _TIE_DECIMALS))).astype(np.intp)


def choose_view(scores: Sequence[float] | np.ndarray, stds: Sequence[float] | np.ndarray | None = None) -> int:
    """The static choice: index of the best view by :func:`rank_views`."""
    return int(rank_views(scores, stds)[0])


class StaticSelector(BaseEstimator):
    """Static viewpoint selection: rank views by repeated stratified k-fold CV accuracy.

    Args:
        detector: detector name known to :mod:`viewsel_ros.evaluation` (``"svm"``) or an
            unfitted scikit-learn classifier.
        C: SVM regularisation (``detector="svm"``).
        tol: SVM solver tolerance.
        folds, repeats, seed: the CV protocol used when ``fit`` gets no ``splits``.

    Attributes:
        classes_: sorted class names.
        scores_: (n_views,) mean CV accuracy of each view.
        stds_: (n_views,) std of each view's accuracy across repeats.
        ranking_: (n_views,) view indices, best first (ties: lower std, then view order).
        best_view_: index of the chosen view.
        predictions_: the :class:`~viewsel_ros.evaluation.ViewPredictions` behind the scores.
    """

    def __init__(self, detector: Any = "svm", C: float = 1.0, tol: float = 1e-3, folds: int = 10,
                 repeats: int = 10, seed: int = 0) -> None:
        self.detector = detector
        self.C = C
        self.tol = tol
        self.folds = folds
        self.repeats = repeats
        self.seed = seed

    def fit(self, X: np.ndarray, y: Any, splits: Sequence[tuple[np.ndarray, np.ndarray]] | None = None
            ) -> StaticSelector:
        """Cross-validate every view and rank them.

        Args:
            X: (m, n_views, D) features.
            y: (m,) class names.
            splits: ``(train, test)`` folds (default ``make_splits(y, folds, repeats, seed)``).

        Returns:
            self.

        Raises:
            DataError: the data cannot support the protocol (see ``evaluation.make_splits``).
        """
        # evaluation imports this module (choose_view), so import it here, not at module level.
        from .evaluation import cross_val_view_predictions, make_splits, view_scores

        if splits is None:
            splits = make_splits(y, folds=self.folds, repeats=self.repeats, seed=self.seed)
        params = {"C": self.C, "tol": self.tol} if isinstance(self.detector, str) else None
        vp = cross_val_view_predictions(X, y, splits, detector=self.detector, params=params)
        acc, std = view_scores(vp)
        self.classes_ = np.asarray(vp.classes, dtype=str)
        self.scores_ = acc
        self.stds_ = std
        self.ranking_ = rank_views(acc, std)
        self.best_view_ = int(self.ranking_[0])
        self.predictions_ = vp
        return self


# ----------------------------------------------------------------------------------------------
# Active viewpoint selection (paper III-C.2, Algorithms 1 and 2: IOV -> OCV) goes here.
# It will reuse ``evaluation.cross_val_view_predictions(...).correct`` (out-of-fold correctness of
# every view for every trial and repeat) as the labels of the n x n "which view will be right"
# detectors, and ``choose_view`` for the IOV choice. Not implemented yet.
# ----------------------------------------------------------------------------------------------
