"""The stay bonus of active selection (departure from the paper's Algorithm 2): where one view is
informative in almost every trial the learned bonus keeps it; with a planted context the selector
still moves; the bonus is one score term shared by fit, evaluation and runtime; arrays round trip,
older arrays load with the paper's rule, bad values give one-line errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from viewsel_ros.errors import BundleError, ConfigError
from viewsel_ros.evaluate.active import evaluate_active, oof_paths
from viewsel_ros.evaluate.cv import make_splits
from viewsel_ros.learn.active import ActiveSelector
from viewsel_ros.runtime.active import STAY_BONUS, ActiveRuntime, rank_by_scores
from viewsel_ros.runtime.fallback import fallback_path

STAY_KEYS = ("stay", "stay_se", "stay_bonus", "stay_accuracy")


def one_good_view(m: int = 40, n: int = 6, D: int = 30, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """IOV images of pure noise; view 0's detector is right on 90 % of the trials, the others at random."""
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((m, n, D))
    correct = rng.random((m, n)) < 0.5
    correct[:, 0] = rng.permutation(np.arange(m) < int(0.9 * m))
    return X, correct


def planted_context(m: int = 40, D: int = 30, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """View 0's image shows the side; view 1's detector is right on side 0, view 2's on side 1."""
    rng = np.random.default_rng(seed)
    side = rng.permutation(np.arange(m) % 2)
    X = rng.standard_normal((m, 3, D))
    X[:, 0, :6] += 2.5 * (2 * side[:, None] - 1)
    correct = np.zeros((m, 3), dtype=bool)
    correct[:, 1], correct[:, 2] = side == 0, side == 1
    return X, correct


def fresh(T: int, D: int = 30, seed: int = 5) -> np.ndarray:
    return np.random.default_rng(seed).standard_normal((T, D))


def test_the_learned_bonus_stays_where_one_view_is_informative_in_almost_every_trial() -> None:
    X, correct = one_good_view()
    auto = ActiveSelector().fit(X, correct)
    off = ActiveSelector(stay="off").fit(X, correct)
    assert auto.static_rank_[0] == 0 == off.static_rank_[0]
    assert auto.stay_bonus_ == STAY_BONUS and off.stay_bonus_ == 0.0
    # out of fold, the static view is right far more often than Algorithm 2's pick
    assert auto.stay_accuracy_[1] == pytest.approx(correct[:, 0].mean())
    assert auto.stay_accuracy_[1] > auto.stay_accuracy_[0] + 0.1
    np.testing.assert_array_equal(auto.stay_accuracy_, off.stay_accuracy_)
    x = fresh(200)
    assert (auto.ocv(x) == 0).all()
    assert np.mean(off.ocv(x) == 0) < 0.3  # the paper's rule follows the noise views' margins
    # the other views keep the selector's order behind the static view (the fallback uses it)
    np.testing.assert_array_equal(auto.rank(x)[:, 1:], np.array([r[r != 0] for r in off.rank(x)]))


@pytest.mark.parametrize("score", ["margin", "calibrated"])
def test_with_a_planted_context_the_learned_bonus_still_moves(score: str) -> None:
    X, correct = planted_context()
    sel = ActiveSelector(score=score).fit(X, correct, static_rank=np.array([1, 2, 0]))
    assert sel.iov_ == 0 and sel.stay_bonus_ == 0.0
    assert sel.stay_accuracy_[0] >= 0.9 > 0.6 > sel.stay_accuracy_[1]
    rng = np.random.default_rng(9)
    side = rng.integers(0, 2, 200)
    x = rng.standard_normal((200, 30))
    x[:, :6] += 2.5 * (2 * side[:, None] - 1)
    assert np.mean(sel.ocv(x) == np.where(side == 0, 1, 2)) >= 0.9


def test_a_fixed_bonus_is_added_to_the_static_views_score_only() -> None:
    X, correct = one_good_view()
    off = ActiveSelector(stay="off").fit(X, correct, static_rank=np.array([2, 0, 1, 3, 4, 5]))
    fixed = ActiveSelector(stay=0.5).fit(X, correct, static_rank=np.array([2, 0, 1, 3, 4, 5]))
    assert fixed.stay_bonus_ == 0.5
    x = fresh(50)
    want = off.scores(x)
    want[:, 2] += 0.5
    np.testing.assert_allclose(fixed.scores(x), want)
    np.testing.assert_array_equal(fixed.rank(x), rank_by_scores(want, fixed.static_rank_))
    # the out-of-fold ranking (fallback thresholds, risk, verdict calibration) carries the same bonus
    oof = off.oof_scores_.copy()
    oof[:, 2] += 0.5
    np.testing.assert_array_equal(fixed.oof_rank(), rank_by_scores(oof, fixed.static_rank_))


def test_an_always_right_view_still_beats_a_staying_static_view() -> None:
    X, correct = one_good_view()
    correct[:, 4] = True  # always right, but not the static top view
    sel = ActiveSelector(stay=STAY_BONUS).fit(X, correct, static_rank=np.array([0, 1, 2, 3, 4, 5]))
    assert sel.degenerate_[4] == 1
    assert (sel.ocv(fresh(30)) == 4).all()


def test_context_free_selectors_keep_the_paper_rule() -> None:
    X, _ = planted_context()
    correct = np.zeros((40, 3), dtype=bool)
    correct[:, [0, 2]] = True
    sel = ActiveSelector().fit(X, correct, static_rank=np.array([2, 1, 0]))
    assert sel.context_free_ and sel.stay_bonus_ == 0.0  # nothing moves, nothing to learn
    np.testing.assert_array_equal(sel.rank(fresh(5)), np.tile([2, 0, 1], (5, 1)))


def test_runtime_and_fit_rank_identically_and_arrays_round_trip(tmp_path: Path) -> None:
    X, correct = one_good_view()
    sel = ActiveSelector().fit(X, correct, static_rank=np.array([0, 3, 1, 2, 4, 5]))
    assert sel.stay_bonus_ == STAY_BONUS
    np.savez(tmp_path / "a.npz", **sel.to_arrays())
    with np.load(tmp_path / "a.npz", allow_pickle=False) as z:
        loaded = {k: z[k] for k in z.files}
    rt = ActiveRuntime.from_arrays(loaded)
    back = ActiveSelector.from_arrays(loaded)
    assert rt.stay == back.stay_bonus_ == STAY_BONUS and back.get_params() == sel.get_params()
    np.testing.assert_array_equal(back.stay_accuracy_, sel.stay_accuracy_)
    x = fresh(40)
    np.testing.assert_array_equal(rt.rank(x), sel.rank(x))
    np.testing.assert_array_equal(back.rank(x), sel.rank(x))
    # what the verifier's model does with the runtime's scores (rank once, by the static tie-break)
    np.testing.assert_array_equal(rank_by_scores(rt.scores(x[0]), rt.static_rank), sel.rank(x[0]))
    # the evaluation's out-of-fold active path ranks as the selector does
    P = np.random.default_rng(1).dirichlet([1, 1], size=(40, 6))
    pred = P.argmax(axis=2)
    got = oof_paths(sel, pred, P, sel.static_rank_)["active"]
    want = fallback_path(sel.oof_rank(), P, pred, sel.fusion)
    np.testing.assert_array_equal(got.pred, want.pred)
    assert (sel.oof_rank()[:, 0] == 0).all()


def test_arrays_without_the_stay_entries_load_with_the_papers_rule() -> None:
    X, correct = one_good_view()
    sel = ActiveSelector().fit(X, correct)
    old = {k: v for k, v in sel.to_arrays().items() if k not in STAY_KEYS}
    rt = ActiveRuntime.from_arrays(old)
    back = ActiveSelector.from_arrays(old)
    assert rt.stay == 0.0 and back.stay_bonus_ == 0.0 and back.stay == "off"
    assert np.isnan(back.stay_accuracy_).all()
    paper = ActiveSelector(stay="off").fit(X, correct)
    x = fresh(60)
    np.testing.assert_array_equal(rt.rank(x), paper.rank(x))
    assert not np.array_equal(rt.rank(x), sel.rank(x))


@pytest.mark.parametrize("value, shown", [(np.array(-1.0), "-1.0"), (np.array(np.nan), "nan"), (np.array(3), "3"),
                                          (np.array([0.5, 0.5]), "[0.5, 0.5]")])
def test_a_bad_stored_bonus_is_one_line_naming_it(value: np.ndarray, shown: str) -> None:
    X, correct = one_good_view()
    d = ActiveSelector().fit(X, correct).to_arrays()
    with pytest.raises(BundleError) as exc:
        ActiveRuntime.from_arrays({**d, "stay_bonus": value}, where="model/weights.npz: active")
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(f"model/weights.npz: active: stay_bonus must be one finite float >= 0, got {shown} ("), msg
    assert msg.endswith("(fix: retrain with `viewsel train`)"), msg


def test_bad_stay_entries_and_parameters_are_one_line_errors() -> None:
    X, correct = one_good_view()
    d = ActiveSelector().fit(X, correct).to_arrays()
    with pytest.raises(BundleError, match=r"^active: stay is 'sometimes', expected 'auto', 'off' or a number >= 0 "
                                          r"\(fix: retrain with `viewsel train`\)$"):
        ActiveSelector.from_arrays({**d, "stay": np.array("sometimes")})
    with pytest.raises(BundleError, match=r"^active: stay_se is -2.0, expected one finite float >= 0"):
        ActiveSelector.from_arrays({**d, "stay_se": np.array(-2.0)})
    with pytest.raises(BundleError, match=r"stay_accuracy has shape \(3,\), expected \(2,\)"):
        ActiveSelector.from_arrays({**d, "stay_accuracy": np.zeros(3)})
    for bad in ("always", -0.5, float("inf"), True):
        with pytest.raises(ConfigError, match=r"^ActiveSelector.stay: must be 'auto', 'off' or a finite number >= 0, "
                                              r"got .* \(fix: use stay='auto' \(learned\), 'off' \(the paper's rule\)"):
            ActiveSelector(stay=bad).fit(X, correct)
    with pytest.raises(ConfigError, match=r"^ActiveSelector.stay_se: must be a finite number >= 0, got -1"):
        ActiveSelector(stay_se=-1).fit(X, correct)
    with pytest.raises(ConfigError, match="ActiveSelector.stay: must be"):
        evaluate_active(X, np.array(["a", "b"] * 20), [f"v{i}" for i in range(6)], selector_params={"stay": "x"})


def test_nested_active_with_the_bonus_does_not_lose_to_the_static_view() -> None:
    """Detector features: view 0 shows the outcome in every trial, the other views are noise."""
    rng = np.random.default_rng(3)
    m, n, D = 40, 5, 40
    y_idx = rng.permutation(np.arange(m) % 2)
    X = rng.standard_normal((m, n, D))
    X[:, 0, :6] += 1.2 * (2 * y_idx[:, None] - 1)
    y = np.array(["failure", "success"])[y_idx]
    views = [f"view_{i}" for i in range(n)]
    sp = make_splits(y, folds=5, repeats=2, seed=0)
    auto = evaluate_active(X, y, views, sp, seed=0, budgets=(1,))
    off = evaluate_active(X, y, views, sp, seed=0, budgets=(1,), selector_params={"stay": "off"})
    assert auto["static_accuracy"] == off["static_accuracy"] >= 0.75
    assert auto["stay_bonus"] == STAY_BONUS and off["stay_bonus"] == 0.0
    assert auto["static_ocv_rate"] >= 0.9 > off["static_ocv_rate"] + 0.2
    assert auto["accuracy"] >= auto["static_accuracy"] - 0.02
    assert auto["accuracy"] > off["accuracy"]
    assert auto["selector"]["stay"] == "auto" and auto["selector"]["stay_se"] > 0
