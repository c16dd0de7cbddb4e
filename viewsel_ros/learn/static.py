"""Static viewpoint selection (paper III-C.1): rank the views by cross-validated accuracy and
always use the top one.

:func:`rank_views` / :func:`choose_view` are the one implementation of "choose a view": the nested
cross-validation (:mod:`viewsel_ros.evaluate.static`) calls :func:`choose_view` on each outer
training part, training ranks all trials with :func:`rank_views`, and the active selector takes
its tie-break order from it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from viewsel_ros.errors import DataError

__all__ = ["choose_view", "rank_views"]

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
