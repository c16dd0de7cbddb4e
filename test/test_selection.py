"""Static viewpoint selection: ranking rule, ties, and StaticSelector on planted-signal data."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.base import clone

from viewsel_ros.errors import DataError
from viewsel_ros.evaluation import evaluate_static, make_splits
from viewsel_ros.selection import StaticSelector, choose_view, rank_views


def planted(m: int = 40, n: int = 5, D: int = 64, k: int = 2, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    y = np.array(["fail"] * (m // 2) + ["success"] * (m - m // 2))
    rng.shuffle(y)
    X = rng.standard_normal((m, n, D)).astype(np.float32)
    X[y == "success", k, :10] += 1.5
    return X, y


def test_rank_by_accuracy_then_std_then_order() -> None:
    np.testing.assert_array_equal(rank_views([0.6, 0.9, 0.7]), [1, 2, 0])
    np.testing.assert_array_equal(rank_views([0.8, 0.8, 0.8], [0.05, 0.01, 0.05]), [1, 0, 2])
    np.testing.assert_array_equal(rank_views([0.5, 0.8, 0.8], [0.0, 0.02, 0.02]), [1, 2, 0])
    # equal counts computed in different orders still tie exactly
    assert choose_view([0.1 + 0.2, 0.3], [0.0, 0.0]) == 0
    assert choose_view([0.3, 0.1 + 0.2]) == 0


def test_rank_views_errors() -> None:
    with pytest.raises(DataError, match="no views to choose from"):
        rank_views([])
    with pytest.raises(DataError, match="3 scores but 2 stds"):
        rank_views([0.1, 0.2, 0.3], [0.0, 0.1])
    with pytest.raises(DataError, match="NaN"):
        rank_views([0.1, np.nan])


def test_static_selector_finds_planted_view_and_agrees_with_evaluation() -> None:
    X, y = planted()
    sel = StaticSelector(folds=5, repeats=2, seed=1)
    assert sel.fit(X, y) is sel
    assert sel.best_view_ == 2 and sel.ranking_[0] == 2
    assert sel.scores_.shape == (5,) and sel.stds_.shape == (5,)
    assert sel.scores_[2] > 0.85
    np.testing.assert_array_equal(sel.ranking_, rank_views(sel.scores_, sel.stds_))
    assert list(sel.classes_) == ["fail", "success"]
    # same splits, same figures as the report; explicit splits give the same result
    views = [f"v{i}" for i in range(5)]
    r = evaluate_static(X, y, views, make_splits(y, 5, 2, 1), seed=1)
    assert [views[i] for i in sel.ranking_] == r["ranking"]
    np.testing.assert_allclose(sel.scores_, [r["per_view"][v]["accuracy"] for v in views])
    again = clone(sel).fit(X, y, splits=make_splits(y, 5, 2, 1))
    np.testing.assert_array_equal(again.ranking_, sel.ranking_)
    np.testing.assert_array_equal(again.predictions_.pred, sel.predictions_.pred)


def test_static_selector_reports_too_few_trials() -> None:
    X, y = planted(m=12)
    y = np.array(["fail"] * 3 + ["success"] * 9)
    with pytest.raises(DataError, match=r"class 'fail' has 3 trials.*--folds 3"):
        StaticSelector(folds=10, repeats=1).fit(X, y)
