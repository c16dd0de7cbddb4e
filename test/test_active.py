"""Active viewpoint selection (paper III-C.2): Algorithms 1 and 2, degenerate cases, the sequential
fallback, the mode choice, the nested evaluation, the numpy-only runtime, and the two-sided scene
(real bags, the real ONNX backbone) where active selection must beat static selection."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from sklearn.base import clone

from viewsel_ros.learn.svm import SVMDetector
from viewsel_ros.errors import BundleError, ConfigError, DataError
import viewsel_ros.evaluate.active as active_mod
from viewsel_ros.evaluate.active import evaluate_active, fit_active
from viewsel_ros.evaluate.cv import make_splits
from viewsel_ros.evaluate.report import build_report
from viewsel_ros.evaluate.static import evaluate_static
from viewsel_ros.learn.active import ActiveSelector, majority_correct
from viewsel_ros.learn.mode import select_mode
from viewsel_ros.runtime.active import DEGENERATE_SCORE, ActiveRuntime, rank_by_scores
from viewsel_ros.runtime.fallback import PROBA_FLOOR, fallback_path, fallback_predict, fallback_step, fuse_probas
from viewsel_ros.runtime.linear import LinearDetectorRuntime

REPO = Path(__file__).resolve().parents[1]
V5 = [f"view_{i:02d}" for i in range(5)]


# ----------------------------------------------------------------------------- hand-built data
def context_labels(m: int = 40, D: int = 30, seed: int = 0, noise_view: bool = False
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """View 0's image shows the context (side); view 1's detector is right exactly on side 0,
    view 2's exactly on side 1; view 0's own detector is never right. Optional view 3: right at random."""
    rng = np.random.default_rng(seed)
    side = rng.permutation(np.arange(m) % 2)
    n = 4 if noise_view else 3
    X = rng.standard_normal((m, n, D))
    X[:, 0, :6] += 2.5 * (2 * side[:, None] - 1)
    correct = np.zeros((m, n), dtype=bool)
    correct[:, 1] = side == 0
    correct[:, 2] = side == 1
    if noise_view:
        correct[:, 3] = rng.random(m) < 0.5
    return X, correct, side


def fresh_iov_images(n_trials: int, D: int = 30, seed: int = 99) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    side = rng.integers(0, 2, n_trials)
    x = rng.standard_normal((n_trials, D))
    x[:, :6] += 2.5 * (2 * side[:, None] - 1)
    return x, side


def context_trials(m: int = 40, n: int = 5, D: int = 40, seed: int = 0, names: tuple[str, ...] = ("failure", "success"),
                   side_in_det: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Detector features: view 1 shows the outcome on side 0, view 2 on side 1, view 0 shows the side."""
    rng = np.random.default_rng(seed)
    K = len(names)
    y_idx = rng.permutation(np.arange(m) % K)
    side = rng.permutation(np.arange(m) % 2)
    X = rng.standard_normal((m, n, D)).astype(np.float32)
    if side_in_det:
        X[:, 0, :8] += 2.5 * (2 * side[:, None] - 1)
    for c in range(K):
        X[(side == 0) & (y_idx == c), 1, 8 + 6 * c:14 + 6 * c] += 3.0
        X[(side == 1) & (y_idx == c), 2, 8 + 6 * c:14 + 6 * c] += 3.0
    return X, np.array(names)[y_idx], side


# ----------------------------------------------------------------------------- Algorithm 1 and 2
@pytest.mark.parametrize("score", ["margin", "calibrated"])
def test_iov_is_the_context_view_and_ocv_follows_the_context(score: str) -> None:
    X, correct, side = context_labels()
    sel = ActiveSelector(score=score).fit(X, correct, static_rank=np.array([1, 2, 0]))
    assert sel.iov_ == 0
    assert sel.candidate_ranking_[0] == 0
    assert sel.errors_[0] < min(sel.errors_[1], sel.errors_[2]) - 0.1
    assert sel.errors_.shape == (3,) and sel.view_errors_.shape == (3, 3)
    assert sel.degenerate_.tolist() == [-1, 0, 0]
    x, s = fresh_iov_images(200)
    ocv = sel.ocv(x)
    assert ocv.shape == (200,)
    assert np.mean(ocv == np.where(s == 0, 1, 2)) >= 0.9
    # Algorithm 2 for one trial: score(v) = margin of S_{v,iov}; OCV = argmax
    sc = sel.scores(x[0])
    assert sc.shape == (3,) and sc[0] == -DEGENERATE_SCORE
    assert sel.ocv(x[0]) == int(np.argmax(sc)) == int(sel.rank(x[0])[0])
    assert sel.rank(x[:5]).shape == (5, 3)


def test_scores_are_the_svm_margins_of_the_iov_features() -> None:
    """S_{v,iov} is a plain (unbalanced) linear SVM on standardized IOV features: equal to libsvm's."""
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    X, correct, _ = context_labels(m=30)
    sel = ActiveSelector(tol=1e-6).fit(X, correct)
    sc = StandardScaler().fit(X[:, 0])
    x, _ = fresh_iov_images(10)
    for v in (1, 2):
        ref = SVC(kernel="linear", C=1.0, tol=1e-6).fit(sc.transform(X[:, 0]), correct[:, v])
        np.testing.assert_allclose(sel.scores(x)[:, v], ref.decision_function(sc.transform(x)), atol=1e-4)


def test_a_noise_view_competes_on_raw_margins_but_not_on_calibrated_scores() -> None:
    X, correct, _ = context_labels(noise_view=True)
    x, s = fresh_iov_images(300)
    right = np.where(s == 0, 1, 2)
    raw = ActiveSelector(score="margin").fit(X, correct)
    cal = ActiveSelector(score="calibrated").fit(X, correct)
    assert raw.iov_ == cal.iov_ == 0
    acc_raw, acc_cal = np.mean(raw.ocv(x) == right), np.mean(cal.ocv(x) == right)
    assert acc_cal >= 0.95 and acc_cal > acc_raw + 0.05
    assert cal.score_a_[3] < 0.5 * min(cal.score_a_[1], cal.score_a_[2])  # flat-ish for the noise view
    np.testing.assert_array_equal(raw.score_a_, 1.0)


def test_ocv_accuracy_criterion_uses_the_same_oof_margins() -> None:
    X, correct, _ = context_labels(noise_view=True)
    a = ActiveSelector().fit(X, correct)
    b = ActiveSelector(iov_criterion="ocv_accuracy").fit(X, correct)
    np.testing.assert_array_equal(a.ocv_accuracy_, b.ocv_accuracy_)
    np.testing.assert_array_equal(a.errors_, b.errors_)
    assert b.iov_ == int(np.argmax(b.ocv_accuracy_)) == 0
    assert b.ocv_accuracy_[0] >= 0.8 > b.ocv_accuracy_[1:].max()


# ----------------------------------------------------------------------------- degenerate cases
def test_always_right_view_wins_and_never_right_view_loses() -> None:
    X, correct, _ = context_labels(noise_view=True)
    correct[:, 3] = True
    sel = ActiveSelector().fit(X, correct, static_rank=np.array([1, 2, 3, 0]))
    assert sel.degenerate_.tolist() == [-1, 0, 0, 1]
    assert sel.correct_rate_[3] == 1.0 and sel.correct_rate_[0] == 0.0
    np.testing.assert_array_equal(sel.coef_[[0, 3]], 0.0)
    assert sel.intercept_[3] == DEGENERATE_SCORE and sel.intercept_[0] == -DEGENERATE_SCORE
    x, _ = fresh_iov_images(50)
    r = sel.rank(x)
    assert (r[:, 0] == 3).all() and (r[:, -1] == 0).all()
    assert not sel.context_free_


def test_all_views_degenerate_gives_the_static_choice_without_an_image() -> None:
    X, _, _ = context_labels()
    correct = np.zeros((40, 3), dtype=bool)
    correct[:, [0, 2]] = True
    sel = ActiveSelector().fit(X, correct, static_rank=np.array([2, 1, 0]))
    assert sel.context_free_
    np.testing.assert_array_equal(sel.errors_, 0.0)
    assert sel.iov_ == 2  # every candidate ties: the top static view
    x, _ = fresh_iov_images(20)
    np.testing.assert_array_equal(sel.rank(x), np.tile([2, 0, 1], (20, 1)))
    rt = sel.runtime()
    assert not rt.needs_iov_image and rt.images_needed(2) == 1 and rt.images_needed(0) == 1


def test_iov_equal_to_ocv_needs_one_image() -> None:
    X, correct, side = context_labels()
    correct[:, 0] = side == 0  # the context view is itself the right view on side 0
    correct[:, 1] = False
    correct[:, 2] = side == 1
    sel = ActiveSelector().fit(X, correct)
    assert sel.iov_ == 0
    x, s = fresh_iov_images(100)
    ocv = sel.ocv(x)
    assert np.mean(ocv == np.where(s == 0, 0, 2)) >= 0.9
    assert sel.images_needed(0) == 1 and sel.images_needed(2) == 2


def test_a_fold_with_one_label_in_training_is_handled() -> None:
    X, correct, _ = context_labels(m=20)
    correct[:, 1] = True
    correct[3, 1] = False  # a single wrong trial: the error-CV fold that tests it trains on one label
    sel = ActiveSelector().fit(X, correct)
    assert sel.degenerate_[1] == 0
    assert np.isfinite(sel.errors_).all()
    assert (np.abs(sel.oof_scores_[:, 1]) == DEGENERATE_SCORE).sum() >= 1


def test_candidate_blocks_and_threads_do_not_change_the_result(monkeypatch: pytest.MonkeyPatch) -> None:
    import viewsel_ros.learn.active as selection

    X, correct, _ = context_labels(noise_view=True)
    whole = ActiveSelector().fit(X, correct)
    monkeypatch.setattr(selection, "_GRAM_BLOCK_BYTES", 1)  # one candidate per block
    blocks = ActiveSelector().fit(X, correct)
    for key in ("oof_scores_", "errors_", "view_errors_", "coef_", "intercept_"):
        np.testing.assert_array_equal(getattr(blocks, key), getattr(whole, key))
    threads = ActiveSelector(n_jobs=2).fit(X, correct)  # the Gram matrices and duals on two threads
    for key in ("oof_scores_", "errors_", "view_errors_", "coef_", "intercept_"):
        np.testing.assert_array_equal(getattr(threads, key), getattr(whole, key))


def test_majority_correct() -> None:
    c = np.array([[[1, 0], [1, 1]], [[0, 0], [1, 0]], [[1, 0], [0, 1]]], dtype=bool)  # (R=3, m=2, n=2)
    np.testing.assert_array_equal(majority_correct(c), [[True, False], [True, True]])
    np.testing.assert_array_equal(majority_correct(c[:2]), [[False, False], [True, False]])  # ties: not right
    np.testing.assert_array_equal(majority_correct(c[0]), c[0])  # one repeat: the identity
    with pytest.raises(DataError, match=r"must be shaped \(trials, views\)"):
        majority_correct(np.ones(3, dtype=bool))
    with pytest.raises(DataError, match="must hold booleans"):
        majority_correct(np.full((2, 2), 0.5))


def test_selector_errors_name_the_problem() -> None:
    X, correct, _ = context_labels()
    with pytest.raises(ConfigError, match="ActiveSelector.C: must be a positive number"):
        ActiveSelector(C=0).fit(X, correct)
    with pytest.raises(ConfigError, match="error_folds: must be an integer >= 2"):
        ActiveSelector(error_folds=1).fit(X, correct)
    with pytest.raises(ConfigError, match="unknown fusion 'max'"):
        ActiveSelector(fusion="max").fit(X, correct)
    with pytest.raises(ConfigError, match="unknown score"):
        ActiveSelector(score="prob").fit(X, correct)
    with pytest.raises(ConfigError, match="threshold: must be 'auto' or a number"):
        ActiveSelector(threshold="high").fit(X, correct)
    with pytest.raises(ConfigError, match=r"ActiveSelector.n_jobs: must be None or an integer >= 1, got 0.*n_jobs=None"):
        ActiveSelector(n_jobs=0).fit(X, correct)
    with pytest.raises(DataError, match=r"correct has shape \(40, 2\) but the IOV features have 40 trials and 3 views"):
        ActiveSelector().fit(X, correct[:, :2])
    with pytest.raises(DataError, match="3 trials; estimating the S SVMs' errors needs at least 4"):
        ActiveSelector().fit(X[:3], correct[:3])
    bad = X.copy()
    bad[5, 1, 2] = np.nan
    with pytest.raises(DataError, match="trial 5, view 1: IOV features contain NaN"):
        ActiveSelector().fit(bad, correct)
    with pytest.raises(DataError, match="static_rank must be a permutation"):
        ActiveSelector().fit(X, correct, static_rank=[0, 0, 1])
    with pytest.raises(DataError, match="y_idx, oof_pred and oof_proba must be given together"):
        ActiveSelector().fit(X, correct, y_idx=np.zeros(40, dtype=int))
    with pytest.raises(DataError, match=r"oof_proba \(40, 2, 2\) do not match 40 trials and 3 views"):
        ActiveSelector().fit(X, correct, y_idx=np.zeros(40, dtype=int), oof_pred=np.zeros((40, 2), dtype=int),
                             oof_proba=np.full((40, 2, 2), 0.5))
    with pytest.raises(DataError, match="must hold booleans"):
        ActiveSelector().fit(X, correct * 2.5)


# ----------------------------------------------------------------------------- fallback
def _one_trial() -> tuple[np.ndarray, np.ndarray]:
    rank = np.array([2, 0, 1])
    probas = np.array([[0.1, 0.9],     # view 0: confident class 1
                       [0.5, 0.5],     # view 1: knows nothing
                       [0.55, 0.45]])  # view 2 (the OCV): unsure
    return rank, probas


def test_fallback_takes_the_next_view_when_the_ocv_is_unsure() -> None:
    rank, P = _one_trial()
    r = fallback_predict(rank, P, threshold=0.8, budget=3)
    assert r.n_used.tolist() == [2] and r.views.tolist() == [[2, 0, -1]]
    fused = np.array([0.55 * 0.1, 0.45 * 0.9])
    np.testing.assert_allclose(r.proba[0], fused / fused.sum())
    assert r.pred.tolist() == [1] and r.confidence[0] == pytest.approx(0.405 / 0.46)
    # a confident OCV is enough; budget 1 never falls back; threshold 0 never; > max always to the budget
    assert fallback_predict(rank, P, threshold=0.5, budget=3).n_used.tolist() == [1]
    one = fallback_predict(rank, P, threshold=0.99, budget=1)
    assert one.n_used.tolist() == [1] and one.pred.tolist() == [0] and one.confidence[0] == pytest.approx(0.55)
    assert fallback_predict(rank, P, threshold=0.0, budget=3).n_used.tolist() == [1]
    full = fallback_predict(rank, P, threshold=1.0, budget=3)
    assert full.n_used.tolist() == [3]
    # an uninformative extra view does not change the product of experts
    np.testing.assert_allclose(full.proba, r.proba)


def test_fallback_first_view_uses_the_detectors_decision_and_mean_fusion_differs() -> None:
    rank, P = _one_trial()
    r = fallback_predict(rank, P, threshold=0.0, budget=3, preds_per_view=np.array([1, 0, 1]))
    assert r.pred.tolist() == [1] and r.confidence[0] == pytest.approx(0.45)  # view 2's SVM said class 1
    m = fallback_predict(rank, P, threshold=0.8, budget=3, fusion="mean")
    assert m.n_used.tolist() == [3]  # the mean dilutes: 0.675 after two views, 0.6167 after three
    np.testing.assert_allclose(m.proba[0], P.mean(axis=0))


def test_logsum_clip_keeps_one_confidently_wrong_view_from_vetoing() -> None:
    P = np.array([[0.0, 1.0], [0.99, 0.01], [0.99, 0.01]])
    f = fuse_probas(P)
    assert np.argmax(f) == 0
    L = np.log(np.maximum(P, PROBA_FLOOR)).sum(axis=0)
    np.testing.assert_allclose(f, np.exp(L) / np.exp(L).sum())


def test_fallback_step_agrees_with_fallback_predict_and_vectorises() -> None:
    rng = np.random.default_rng(3)
    T, n, k = 30, 5, 3
    P = rng.dirichlet(np.ones(k) * 0.7, size=(T, n))
    rank = np.stack([rng.permutation(n) for _ in range(T)])
    preds = P.argmax(axis=2)
    for fusion in ("logsum", "mean"):
        batch = fallback_predict(rank, P, 0.8, 4, preds_per_view=preds, fusion=fusion)
        for t in range(T):
            taken = []
            while True:
                taken.append(P[t, rank[t, len(taken)]])
                step = fallback_step(np.array(taken), 0.8, 4, first_pred=int(preds[t, rank[t, 0]]), fusion=fusion)
                if step.stop:
                    break
            assert len(taken) == batch.n_used[t] and step.pred == batch.pred[t]
            assert step.confidence == pytest.approx(batch.confidence[t]) and step.proba == pytest.approx(batch.proba[t])
    path = fallback_path(rank, P, preds)
    assert path.pred.shape == (T, n) and path.proba.shape == (T, n, k)
    assert (np.diff((path.proba.sum(axis=2) - 1) ** 2) < 1e-20).all()


def test_fallback_errors() -> None:
    rank, P = _one_trial()
    with pytest.raises(DataError, match=r"budget must be an integer in 1..3, got 4"):
        fallback_predict(rank, P, 0.8, 4)
    with pytest.raises(DataError, match="unknown fusion 'vote'"):
        fallback_predict(rank, P, 0.8, 2, fusion="vote")
    with pytest.raises(DataError, match="do not match"):
        fallback_predict(rank, P[:2], 0.8, 2)
    with pytest.raises(DataError, match="outside 0..2"):
        fallback_predict(np.array([0, 1, 5]), P, 0.8, 2)


def test_thresholds_are_chosen_on_training_data_preferring_fewer_views() -> None:
    """Every view is right on a random 70 % of the trials, confident (0.95) when right and unsure
    (0.55) when wrong: falling back on an unsure view pays, and 0.6 is the lowest threshold that
    catches every unsure view, so it is chosen for every budget >= 2."""
    rng = np.random.default_rng(4)
    m, n = 40, 3
    X = rng.standard_normal((m, n, 20))
    y_idx = np.arange(m) % 2
    correct = rng.random((m, n)) < 0.7
    pred = np.where(correct, y_idx[:, None], 1 - y_idx[:, None])
    conf = np.where(correct, 0.95, 0.55)
    P = np.stack([np.where(pred == 0, conf, 1 - conf), np.where(pred == 1, conf, 1 - conf)], axis=2)
    sel = ActiveSelector().fit(X, correct, y_idx=y_idx, oof_pred=pred, oof_proba=P)
    grid = np.asarray(sel.threshold_grid)
    acc = sel.threshold_accuracy_
    assert acc.shape == (n, grid.size)
    assert sel.thresholds_.tolist() == [0.0, 0.6, 0.6]
    i0, i6 = 0, int(np.flatnonzero(grid == 0.6)[0])
    assert acc[1, i6] > acc[1, i0] + 0.1 and acc[2, i6] >= acc[1, i6]
    # the same figures through the public fallback function, on the out-of-fold ranking
    rank = sel.oof_rank()  # the out-of-fold ranking (score transform and stay bonus)
    for b in (1, 2, 3):
        for g, t in enumerate(grid):
            r = fallback_predict(rank, P, t, b, preds_per_view=pred)
            assert np.mean(r.pred == y_idx) == pytest.approx(acc[b - 1, g])
    fixed = ActiveSelector(threshold=0.75).fit(X, correct, y_idx=y_idx, oof_pred=pred, oof_proba=P)
    np.testing.assert_array_equal(fixed.thresholds_, 0.75)
    assert np.isnan(fixed.threshold_accuracy_).all()
    np.testing.assert_array_equal(ActiveSelector().fit(X, correct).thresholds_, 0.9)  # no oof data: default


# ----------------------------------------------------------------------------- mode choice
def test_select_mode_prefers_the_simpler_mode_unless_the_gain_is_clear() -> None:
    static = [0.70, 0.72, 0.69, 0.71]
    assert select_mode(static, [0.85, 0.86, 0.84, 0.87])["mode"] == "active"
    r = select_mode(static, [0.705, 0.725, 0.695, 0.715])
    mode, reason = r["mode"], r["reason"]  # +0.5 points: below the margin
    assert mode == "static" and "static 70.5 %" in reason
    assert select_mode(static, [0.95, 0.60, 0.92, 0.62])["mode"] == "static"  # +4.5 points but noisy (SE 8.5)
    assert select_mode([0.9] * 4, [0.8] * 4)["mode"] == "static"
    r = select_mode(static, [0.85, 0.86, 0.84, 0.87], {1: [0.85] * 4, 2: [0.93, 0.94, 0.92, 0.95], 3: [0.93] * 4})
    assert (r["mode"], r["budget"]) == ("active+fallback", 2)
    assert "budget 2" in r["reason"] and len(r["gains"]) == 3
    # active (77.3 %) is rejected as noisy; fallback (76.5 %) beats static clearly but is worse than
    # the rejected simpler active on average, so it is not preferred either
    fb = {2: [0.76, 0.78, 0.75, 0.77]}
    r = select_mode(static, [0.95, 0.60, 0.92, 0.62], fb)
    assert r["mode"] == "static" and not r["gains"][1]["won"] and r["gains"][1]["gain"] > 0.05
    # ... while a fallback that is also at least as good as the rejected active is chosen
    r = select_mode(static, [0.95, 0.60, 0.92, 0.50], fb)
    assert (r["mode"], r["budget"]) == ("active+fallback", 2)
    # one repeat: the margin alone decides
    assert select_mode(0.70, 0.72)["mode"] == "active" and select_mode(0.70, 0.705)["mode"] == "static"
    with pytest.raises(DataError, match="active has 2 accuracies but static has 4"):
        select_mode(static, [0.8, 0.9])


# ----------------------------------------------------------------------------- nested evaluation
@pytest.fixture(scope="module")
def context_run() -> dict:
    X, y, side = context_trials()
    sp = make_splits(y, 5, 3, 0)
    st = evaluate_static(X, y, V5, sp, seed=0)
    r = evaluate_active(X, y, V5, sp, seed=0, static_result=st, generic_views=["view_04"], return_predictions=True)
    return {"X": X, "y": y, "side": side, "splits": sp, "static": st, "active": r}


def test_evaluate_active_report_keys_and_consistency(context_run: dict) -> None:
    r, st = context_run["active"], context_run["static"]
    for key in ("accuracy", "iov", "iov_chosen", "ocv_counts", "oracle_accuracy", "fallback", "std",
                "mean_views_used", "generic_view_accuracy", "fallback_threshold", "mode", "mean_images"):
        assert key in r, key
    json.dumps({k: v for k, v in r.items() if not k.startswith("_")})
    R, m, F = 3, 40, 15
    assert r["repeats"] == R and r["folds"] == [5]
    assert sum(r["iov_chosen"].values()) == F and sum(r["ocv_counts"].values()) == R * m
    assert list(r["fallback"]) == ["1", "2", "3", "4", "5"]
    assert r["fallback"]["1"] == r["accuracy"] and r["mean_views_used"]["1"] == 1.0
    assert all(1.0 <= r["mean_views_used"][b] <= int(b) for b in r["fallback"])
    assert 1.0 <= r["mean_images"]["1"] <= 2.0 and r["one_image_rate"] == pytest.approx(
        np.mean(r["_predictions"]["images"][1] == 1))
    assert list(r["fallback_threshold"]) == ["2", "3", "4", "5"]
    # paired with the static evaluation: same splits, same inner splits, same static figures
    assert r["static_accuracy"] == pytest.approx(st["static"]["accuracy"])
    assert r["static_repeat_accuracies"] == pytest.approx(st["static"]["repeat_accuracies"])
    assert r["mean_view_accuracy"] == pytest.approx(st["mean_view_accuracy"])
    assert r["generic_view_accuracy"] == {"view_04": st["per_view"]["view_04"]["accuracy"]}
    # the oracle bounds every selector from above
    assert r["oracle_accuracy"] >= max(r["accuracy"], r["static_accuracy"], max(r["fallback"].values()))
    p = r["_predictions"]
    np.testing.assert_allclose(np.mean(p["active_pred"] == p["vp"].y_idx[None]), r["accuracy"])
    assert r["iov"] == V5[fit_active(context_run["X"], context_run["y"], folds=5, seed=0)[0].iov_]
    # the mode: the product's rule on these paired per-repeat figures (static from the static evaluation
    # passed in; every fallback budget 2..5, as no budget cap was given)
    fallback = {int(b): r["fallback_repeat_accuracies"][b] for b in r["fallback"] if int(b) >= 2}
    want = select_mode(st["static"]["repeat_accuracies"], r["repeat_accuracies"], fallback)
    assert r["mode"] == want
    assert [(g["mode"], g["budget"]) for g in want["gains"]] == [("active", 1)] + [("active+fallback", b)
                                                                                  for b in (2, 3, 4, 5)]
    rep = build_report({"svm": st}, trials=40, classes=["failure", "success"], views=V5,
                       protocol={"folds": 5, "repeats": 3, "seed": 0}, active={"svm": r})
    assert set(rep["active"]["svm"]) >= {"accuracy", "iov", "iov_chosen", "ocv_counts", "oracle_accuracy", "fallback"}
    assert "_predictions" not in rep["active"]["svm"]
    json.dumps(rep)


def test_evaluate_active_is_deterministic(context_run: dict) -> None:
    X, y, sp = context_run["X"], context_run["y"], context_run["splits"]
    a = evaluate_active(X, y, V5, sp, seed=0, n_jobs=1, generic_views=["view_04"])
    b = evaluate_active(X, y, V5, sp, seed=0, n_jobs=2, generic_views=["view_04"])
    ref = {k: v for k, v in context_run["active"].items() if not k.startswith("_")}
    ref["mode"] = a["mode"]  # the fixture's mode used the static_result (equal figures anyway)
    assert a == b == ref


def test_static_outputs_spare_the_static_fits_and_change_no_figure(context_run: dict,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    X, y, sp = context_run["X"], context_run["y"], context_run["splits"]
    st = evaluate_static(X, y, V5, sp, seed=0, return_predictions=True)
    fitted = []  # folds fitted per view: the CV pass, then fit_active's on all trials
    real = active_mod.run_folds
    monkeypatch.setattr(active_mod, "run_folds",
                        lambda A, labels, y_idx, k, folds, *rest: fitted.append(len(folds)) or
                        real(A, labels, y_idx, k, folds, *rest))
    a = evaluate_active(X, y, V5, sp, seed=0, static_result=context_run["static"], generic_views=["view_04"],
                        static_outputs=st["_outputs"])
    ref = context_run["active"]
    assert len(fitted) == 2 and 0 < fitted[0] < len(st["_outputs"][0][0])  # only the calibration folds
    evaluate_active(X, y, V5, sp, seed=0, static_result=context_run["static"], generic_views=["view_04"])
    assert fitted[2:] == [fitted[0] + len(st["_outputs"][0][0]), fitted[1]]
    for key in ("accuracy", "repeat_accuracies", "fallback", "fallback_repeat_accuracies", "iov_chosen",
                "ocv_counts", "oracle_accuracy", "static_accuracy", "mean_views_used", "fallback_threshold", "mode"):
        assert a[key] == ref[key], key


def test_single_informative_view_static_is_not_worse_and_is_chosen() -> None:
    rng = np.random.default_rng(0)
    y = np.array(["fail", "success"] * 20)
    rng.shuffle(y)
    X = rng.standard_normal((40, 5, 40)).astype(np.float32)
    X[y == "success", 3, :10] += 1.5
    sp = make_splits(y, 5, 3, 0)
    st = evaluate_static(X, y, V5, sp, seed=0)
    r = evaluate_active(X, y, V5, sp, seed=0, static_result=st)
    assert st["static"]["accuracy"] >= r["accuracy"]
    assert r["mode"]["mode"] == "static"


def test_three_classes_in_the_active_path() -> None:
    X, y, _ = context_trials(m=42, names=("drop", "ok", "slip"))
    sp = make_splits(y, 6, 2, 0)
    r = evaluate_active(X, y, V5, sp, seed=0)
    assert r["oracle_accuracy"] > 0.9
    assert r["accuracy"] > r["static_accuracy"] > 1 / 3
    sel, info = fit_active(X, y, folds=6, seed=0)
    assert info["calib_a"].shape == (5, 3)  # one-vs-rest: 3 outputs
    det = SVMDetector(random_state=0).fit(X[:, 1], y)
    np.testing.assert_allclose(info["calib_a"][1], det.calib_a_, rtol=1e-6, atol=1e-8)


def test_iov_features_may_come_from_another_feature_set() -> None:
    X, y, side = context_trials(side_in_det=False, seed=1)
    Xi = np.random.default_rng(5).standard_normal((40, 5, 16)).astype(np.float32)
    Xi[:, 0, :4] += 2.5 * (2 * side[:, None] - 1)
    sel, info = fit_active(X, y, X_iov=Xi, folds=5, seed=0)
    assert sel.n_features_in_ == 16 and sel.mean_.shape == (16,)
    same, same_info = fit_active(X, y, folds=5, seed=0)
    np.testing.assert_array_equal(info["correct"], same_info["correct"])  # labels: X_det's
    assert same.n_features_in_ == 40
    sp = make_splits(y, 5, 2, 0)
    base = evaluate_active(X, y, V5, sp, seed=0)
    explicit = evaluate_active(X, y, V5, sp, seed=0, X_iov=X)
    assert explicit.pop("iov_features_separate") is True and base.pop("iov_features_separate") is False
    assert explicit == base  # the default is the detector features
    other = evaluate_active(X, y, V5, sp, seed=0, X_iov=Xi)
    assert other["static_accuracy"] == base["static_accuracy"] and other["oracle_accuracy"] == base["oracle_accuracy"]
    assert other["iov_chosen"] != base["iov_chosen"]
    with pytest.raises(DataError, match="3 views of features but 5 view names"):
        evaluate_active(X, y, V5, X_iov=Xi[:, :3])


def test_fit_active_calibration_matches_the_bundle_detectors() -> None:
    X, y, _ = context_trials(m=30)
    sel, info = fit_active(X, y, folds=5, seed=4)
    for v in range(5):
        det = SVMDetector(random_state=4).fit(X[:, v], y)
        np.testing.assert_allclose(info["calib_a"][v], det.calib_a_, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(info["calib_b"][v], det.calib_b_, rtol=1e-6, atol=1e-8)
    assert info["correct"].shape == (30, 5) and info["folds"] == 5


def test_evaluate_active_errors() -> None:
    X, y, _ = context_trials(m=20)
    with pytest.raises(DataError, match=r"\['cam9'\] are not among the views"):
        evaluate_active(X, y, V5, folds=5, repeats=1, generic_views=["cam9"])
    with pytest.raises(ConfigError, match=r"fallback budgets must be integers in 1..5, got 6"):
        evaluate_active(X, y, V5, folds=5, repeats=1, budgets=[2, 6])
    with pytest.raises(ConfigError, match="supports the 'svm' and 'forest' detectors, got 'tree'"):
        evaluate_active(X, y, V5, folds=5, repeats=1, detector="tree")
    with pytest.raises(ConfigError, match=r"unknown forest parameter\(s\) \['kernel'\]"):
        evaluate_active(X, y, V5, folds=5, repeats=1, detector="forest", params={"kernel": "rbf"})
    with pytest.raises(ConfigError, match="invalid ActiveSelector parameters"):
        evaluate_active(X, y, V5, folds=5, repeats=1, selector_params={"gamma": 2})
    with pytest.raises(ConfigError, match="unknown SVM parameter"):
        evaluate_active(X, y, V5, folds=5, repeats=1, params={"kernel": "rbf"})
    with pytest.raises(DataError, match="has 1 static repeat accuracies, the splits have 2 repeats"):
        evaluate_active(X, y, V5, folds=5, repeats=2, static_result={"static": {"repeat_accuracies": [0.5]}})
    one = evaluate_static(X, y, V5, folds=5, repeats=1, seed=0, return_predictions=True)["_outputs"]
    with pytest.raises(DataError, match=r"static_outputs: they hold 5 views x 30 folds of decisions; these splits "
                                        r"need 5 views x 60 folds.*evaluate_static on the same splits, seed"):
        evaluate_active(X, y, V5, folds=5, repeats=2, seed=0, static_outputs=one)


# ----------------------------------------------------------------------------- numpy-only runtime
def test_runtime_module_imports_no_scikit_learn() -> None:
    code = ("import sys; import viewsel_ros.runtime.linear as L; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('sklearn', 'scipy', 'cv2', 'rclpy')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


@pytest.mark.parametrize("classes", [("fail", "success"), ("a", "b", "c")])
def test_linear_detector_runtime_equals_svm_detector(classes: tuple[str, ...]) -> None:
    rng = np.random.default_rng(2)
    y = np.array(classes)[np.arange(36) % len(classes)]
    X = rng.standard_normal((36, 25))
    X[:, :4] += np.searchsorted(np.array(classes), y)[:, None]
    det = SVMDetector().fit(X, y)
    rt = LinearDetectorRuntime.from_arrays(det.to_arrays())
    Xt = rng.standard_normal((7, 25))
    np.testing.assert_array_equal(rt.decision_function(Xt), det.decision_function(Xt))
    np.testing.assert_array_equal(rt.predict(Xt), det.predict(Xt))
    np.testing.assert_array_equal(rt.predict_proba(Xt), det.predict_proba(Xt))
    with pytest.raises(DataError, match="features have 24 dimensions, the model expects 25"):
        rt.predict(Xt[:, :24])


def test_active_runtime_equals_selector_and_arrays_round_trip(tmp_path: Path) -> None:
    X, correct, _ = context_labels(noise_view=True)
    sel = ActiveSelector(score="calibrated").fit(X, correct, static_rank=np.array([3, 1, 2, 0]))
    d = sel.to_arrays()
    assert all("/" not in k for k in d) and all(np.asarray(v).dtype != object for v in d.values())
    np.savez(tmp_path / "a.npz", **d)
    with np.load(tmp_path / "a.npz", allow_pickle=False) as z:
        loaded = {k: z[k] for k in z.files}
    rt = ActiveRuntime.from_arrays(loaded)
    back = ActiveSelector.from_arrays(loaded)
    x, _ = fresh_iov_images(25)
    np.testing.assert_array_equal(rt.scores(x), sel.scores(x))
    np.testing.assert_array_equal(rt.rank(x), sel.rank(x))
    np.testing.assert_array_equal(back.rank(x), sel.rank(x))
    assert rt.ocv(x[0]) == sel.ocv(x[0]) and rt.iov == sel.iov_ == back.iov_
    assert back.get_params() == sel.get_params()
    np.testing.assert_array_equal(back.errors_, sel.errors_)
    assert clone(back).get_params() == sel.get_params()
    P = np.random.default_rng(0).dirichlet([1, 1], size=(25, 4))
    a = fallback_predict(rt.rank(x), P, rt.threshold(3), 3, fusion=rt.fusion)
    b = fallback_predict(sel.rank(x), P, sel.thresholds_[2], 3, fusion=sel.fusion)
    np.testing.assert_array_equal(a.pred, b.pred)
    np.testing.assert_array_equal(a.views, b.views)


def test_active_arrays_are_checked() -> None:
    X, correct, _ = context_labels()
    d = ActiveSelector().fit(X, correct).to_arrays()
    with pytest.raises(BundleError, match=r"lacks the arrays \['coef'\]"):
        ActiveRuntime.from_arrays({k: v for k, v in d.items() if k != "coef"})
    with pytest.raises(BundleError, match="static_rank must be a permutation of 0..2"):
        ActiveRuntime.from_arrays({**d, "static_rank": np.array([0, 0, 2])})
    with pytest.raises(BundleError, match="coef has 3 rows but the model has 4 views"):
        ActiveSelector.check_arrays(d, n_views=4)
    with pytest.raises(BundleError, match=r"iov must be a view index in 0..2, got 7"):
        ActiveRuntime.from_arrays({**d, "iov": np.array(7)})
    with pytest.raises(BundleError, match="has format 'viewsel.svm/1'"):
        ActiveRuntime.from_arrays({**d, "format": np.array("viewsel.svm/1")})
    with pytest.raises(BundleError, match=r"lacks the arrays \['oof_scores'\]"):
        ActiveSelector.from_arrays({k: v for k, v in d.items() if k != "oof_scores"})


def test_rank_by_scores_breaks_ties_by_static_rank() -> None:
    sr = np.array([2, 0, 1])
    np.testing.assert_array_equal(rank_by_scores(np.array([1.0, 1.0, 1.0]), sr), [2, 0, 1])
    np.testing.assert_array_equal(rank_by_scores(np.array([[0.0, 5.0, 0.0], [3.0, 3.0, 9.0]]), sr),
                                  [[1, 2, 0], [2, 0, 1]])


# ----------------------------------------------------------------------------- the two-sided scene
def test_two_sided_scene_is_deterministic_and_hides_the_outcome_from_the_far_side() -> None:
    from viewsel_ros.sim.drawn.two_sided import FAILURE, SUCCESS, TwoSidedScene, views_config

    a, b = TwoSidedScene(seed=3), TwoSidedScene(seed=3)
    sa, ia = a.trial(SUCCESS, "left", 0)
    sb, ib = b.trial(SUCCESS, "left", 0)
    assert sa == sb and all(np.array_equal(ia[k], ib[k]) for k in ia)
    assert all(img.shape == (240, 240, 3) and img.dtype == np.uint8 for img in ia.values())
    for side, near in (("left", {"left", "front_left"}), ("right", {"right", "front_right"})):
        s1, s2 = TwoSidedScene(seed=7), TwoSidedScene(seed=7)
        st1, st2 = s1.sample_state(SUCCESS, side, 1), s2.sample_state(FAILURE, side, 1)
        for v in s1.views:
            same = np.array_equal(s1.render(st1, v), s2.render(st2, v))
            assert same == (v.name not in near), (side, v.name)  # only the person's side sees the arm
    cfg = views_config()
    assert cfg.names == ["front", "front_left", "front_right", "left", "right"]
    for v in cfg.views:
        assert v.pose is not None and np.linalg.norm(v.pose.orientation) == pytest.approx(1.0)
    assert cfg.view("left").pose.position[1] > 0 > cfg.view("right").pose.position[1]


@pytest.fixture(scope="module")
def scene_dataset(tmp_path_factory: pytest.TempPathFactory):
    from viewsel_ros.vision.backbone import Backbone
    from viewsel_ros.io.bags import TrialReader
    from viewsel_ros.vision.dataset import build_dataset
    from viewsel_ros.vision.features import FeatureExtractor
    from viewsel_ros.sim.drawn.two_sided import write_two_sided_bag

    path = tmp_path_factory.mktemp("scene") / "two_sided"
    config, states = write_two_sided_bag(path, trials=48, seed=0)
    reader = TrialReader(path, config)
    ds = build_dataset(reader, reader.config, FeatureExtractor(Backbone(threads=2), kinds=("pooled",)))
    assert list(ds.labels) == [s.label for s in states]
    return ds, states


def test_two_sided_scene_active_beats_static_on_the_same_splits(scene_dataset) -> None:
    ds, states = scene_dataset
    X, y, views = ds.X("pooled"), ds.labels, list(ds.views)
    assert X.shape == (48, 5, 1280) and ds.class_counts() == {"failure": 24, "success": 24}
    sp = make_splits(y, folds=8, repeats=3, seed=0)
    st = evaluate_static(X, y, views, sp, seed=0)
    r = evaluate_active(X, y, views, sp, seed=0, static_result=st, return_predictions=True)
    static_rep, active_rep = np.array(st["static"]["repeat_accuracies"]), np.array(r["repeat_accuracies"])
    assert r["accuracy"] >= st["static"]["accuracy"] + 0.08
    assert (active_rep > static_rep).all()
    # no single view is right on much more than the trials on its side (~3/4); some view always is
    assert st["best_view_accuracy"] <= 0.85
    assert r["oracle_accuracy"] >= 0.95
    assert r["mode"]["mode"] in ("active", "active+fallback")
    # the mechanism: the OCV is mostly a view on the person's side
    side = np.array([s.side for s in states])
    ocv_names = np.array(views)[r["_predictions"]["ocv"]]
    on_side = np.char.find(ocv_names, np.where(side == "left", "left", "right")[None, :]) >= 0
    assert on_side.mean() >= 0.75
