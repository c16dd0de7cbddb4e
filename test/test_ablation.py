"""The ablation table and the nested choice among backbone x feature combinations
(viewsel_ros.evaluate.ablation), on features with a planted signal, through evaluate_static as the
product runs it."""

from __future__ import annotations

import numpy as np
import pytest

from viewsel_ros.errors import DataError
from viewsel_ros.evaluate.ablation import AUTO_MARGIN, ablation_table, choose_combination
from viewsel_ros.evaluate.cv import make_splits
from viewsel_ros.evaluate.static import evaluate_static

M, N, D = 24, 4, 16
VIEWS = [f"view_{i}" for i in range(N)]


def _features(strength: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Trials x views x D: every view sees the outcome in two features, with ``strength``."""
    rng = np.random.default_rng(seed)
    y = np.array(["failure", "success"] * (M // 2))
    X = rng.standard_normal((M, N, D)).astype(np.float32)
    X[:, :, :2] += strength * np.where(y == "success", 1.0, -1.0)[:, None, None]
    return X, y


@pytest.fixture(scope="module")
def results():
    _, y = _features(0.0, 0)
    splits = make_splits(y, folds=4, repeats=3, seed=0)
    weak, strong, noise = _features(0.6, 1)[0], _features(2.5, 2)[0], _features(0.0, 3)[0]
    run = {name: evaluate_static(X, y, VIEWS, splits, seed=0, return_predictions=True)
           for name, X in (("a/weak", weak), ("a/strong", strong), ("b/noise", noise))}
    return run, splits, y


def test_the_table_has_every_view_and_the_paired_differences(results):
    run, splits, _ = results
    t = ablation_table(run, VIEWS, splits, dims={c: D for c in run})
    assert t["reference"] == "a/weak" and [c["name"] for c in t["columns"]] == list(run)
    for col in t["columns"]:
        r = run[col["name"]]
        assert col["per_view"] == {v: r["per_view"][v]["accuracy"] for v in VIEWS}
        assert col["static"]["accuracy"] == r["static"]["accuracy"] and col["dim"] == D
        assert col["best_view"] == {"view": r["best_view"], "accuracy": r["best_view_accuracy"]}
    ref, strong, noise = t["columns"]
    assert ref["difference"]["static"] == {"mean": 0.0, "se": 0.0}
    expected = np.mean(np.subtract(run["a/strong"]["static"]["repeat_accuracies"],
                                   run["a/weak"]["static"]["repeat_accuracies"]))
    assert strong["difference"]["static"]["mean"] == pytest.approx(expected)
    assert strong["difference"]["mean_view"]["mean"] > 0.1 > noise["difference"]["mean_view"]["mean"]
    assert "paired" in t["note"] and "standard error" in t["note"]


def test_the_nested_choice_takes_the_clearly_better_combination_in_every_fold(results):
    run, splits, _ = results
    auto = ablation_table(run, VIEWS, splits)["auto"]
    assert auto["choice"] == "a/strong" and auto["chosen"] == {"a/strong": len(splits)}
    # chosen in every outer fold: the nested figure is that combination's own nested static figure
    assert auto["repeat_accuracies"] == run["a/strong"]["static"]["repeat_accuracies"]
    assert "a/strong with view" in auto["reason"] and "highest mean accuracy over views" in auto["reason"]


def test_the_first_combination_is_kept_unless_beaten_by_the_margin(results):
    run, splits, _ = results
    auto = ablation_table({c: run[c] for c in ("a/weak", "b/noise")}, VIEWS, splits)["auto"]
    assert auto["choice"] == "a/weak" and auto["chosen"] == {"a/weak": len(splits)}
    assert auto["repeat_accuracies"] == run["a/weak"]["static"]["repeat_accuracies"]
    assert auto["difference"] == {"mean": 0.0, "se": 0.0}
    assert "as no combination's mean accuracy over views beat" in auto["reason"]
    acc = np.array([[0.80, 0.70], [0.80 + AUTO_MARGIN / 2, 0.71 + AUTO_MARGIN / 2], [0.95, 0.40]])
    assert choose_combination(acc, np.zeros_like(acc)) == (0, 0)  # mean 0.75 vs 0.76 and 0.675
    acc[1] += AUTO_MARGIN
    assert choose_combination(acc, np.zeros_like(acc)) == (1, 0)


def test_results_without_predictions_or_on_other_splits_are_refused(results):
    run, splits, y = results
    bare = {k: v for k, v in run["a/weak"].items() if not k.startswith("_")}
    with pytest.raises(DataError, match=r"ablation: x/pooled: the static result has no predictions "
                                        r"\(fix: call evaluate_static with return_predictions=True\)"):
        ablation_table({"x/pooled": bare}, VIEWS, splits)
    other = evaluate_static(_features(0.6, 1)[0], y, VIEWS, make_splits(y, folds=4, repeats=3, seed=9), seed=0,
                            return_predictions=True)
    with pytest.raises(DataError, match="were not evaluated on the same splits"):
        ablation_table({"a/weak": run["a/weak"], "c/other": other}, VIEWS, splits)
    with pytest.raises(DataError, match=r"ablation: a/weak: views .* differ from"):
        ablation_table({"a/weak": run["a/weak"]}, VIEWS[::-1], splits)
    with pytest.raises(DataError, match="no combination to compare"):
        ablation_table({}, VIEWS, splits)
