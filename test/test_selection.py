"""Static viewpoint selection: ranking rule, ties, and the evaluation's static selection on planted-signal data."""

from __future__ import annotations

import numpy as np
import pytest

from viewsel_ros.errors import DataError
from viewsel_ros.evaluate.cv import make_splits
from viewsel_ros.evaluate.static import evaluate_static
from viewsel_ros.learn.static import choose_view, rank_views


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


def test_static_selection_finds_the_planted_view() -> None:
    """The product's static selection (evaluate_static: per-view CV, ranking, nested choice) on data
    where only view 2 carries the signal."""
    X, y = planted()
    views = [f"v{i}" for i in range(5)]
    r = evaluate_static(X, y, views, make_splits(y, 5, 2, 1), seed=1)
    assert r["best_view"] == "v2" and r["ranking"][0] == "v2"
    assert r["per_view"]["v2"]["accuracy"] > 0.85
    assert max(r["per_view"][v]["accuracy"] for v in views if v != "v2") < 0.75  # noise views near chance
    # the nested estimate chose the planted view in every outer fold, and scored it on held-out trials
    assert r["static"]["chosen"] == {"v2": 10}
    assert r["static"]["accuracy"] > 0.85
    # the ranking is the one rule's, on the reported figures
    acc = [r["per_view"][v]["accuracy"] for v in views]
    std = [r["per_view"][v]["std"] for v in views]
    assert [views[i] for i in rank_views(acc, std)] == r["ranking"]
    # the same splits give the same figures
    again = evaluate_static(X, y, views, make_splits(y, 5, 2, 1), seed=1)
    assert again["per_view"] == r["per_view"] and again["static"]["chosen"] == r["static"]["chosen"]


def test_static_selection_reports_too_few_trials() -> None:
    X, y = planted(m=12)
    y = np.array(["fail"] * 3 + ["success"] * 9)
    with pytest.raises(DataError, match=r"class 'fail' has 3 trials.*--folds 3"):
        evaluate_static(X, y, [f"v{i}" for i in range(5)], folds=10, repeats=1)
