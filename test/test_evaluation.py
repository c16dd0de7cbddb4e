"""The CV protocol: splits, per-view out-of-fold predictions, nested static selection, the report."""

from __future__ import annotations

import json

import numpy as np
import pytest
from sklearn.linear_model import LogisticRegression

from viewsel_ros.learn.svm import SVMDetector
from viewsel_ros.errors import ConfigError, DataError
from viewsel_ros.evaluate.cv import ViewPredictions, inner_splits, repeat_structure, cross_val_view_predictions, make_splits, view_scores
from viewsel_ros.evaluate.report import REPORT_SCHEMA, build_report
from viewsel_ros.evaluate.static import evaluate_static

VIEWS6 = [f"view_{i:02d}" for i in range(6)]


def planted(m: int = 40, n: int = 6, D: int = 64, k: int = 3, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian features; only view k (the last one if n <= k) carries the label strongly, view 1 weakly."""
    rng = np.random.default_rng(seed)
    y = np.array(["fail"] * (m // 2) + ["success"] * (m - m // 2))
    rng.shuffle(y)
    X = rng.standard_normal((m, n, D)).astype(np.float32)
    X[y == "success", min(k, n - 1), :10] += 1.5
    X[y == "success", 1, :10] += 0.5
    return X, y


def _strip(r: dict) -> dict:
    return dict(r)


# ----------------------------------------------------------------------------- splits
def test_make_splits_repeated_stratified_and_seeded() -> None:
    y = np.array(["fail"] * 18 + ["success"] * 22)
    sp = make_splits(y, folds=10, repeats=3, seed=5)
    assert len(sp) == 30
    for r in range(3):
        tests = np.concatenate([te for _, te in sp[10 * r:10 * r + 10]])
        np.testing.assert_array_equal(np.sort(tests), np.arange(40))
    for tr, te in sp:
        assert np.intersect1d(tr, te).size == 0 and tr.size + te.size == 40
        assert set(y[te]) == {"fail", "success"}  # stratified: every fold tests both classes
    again = make_splits(y, folds=10, repeats=3, seed=5)
    assert all(np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) for a, b in zip(sp, again))
    other = make_splits(y, folds=10, repeats=3, seed=6)
    assert not all(np.array_equal(a[1], b[1]) for a, b in zip(sp, other))


def test_make_splits_too_few_trials_names_class_and_largest_folds() -> None:
    y = np.array(["fail"] * 3 + ["success"] * 30)
    with pytest.raises(DataError) as e:
        make_splits(y, folds=10)
    msg = str(e.value)
    assert "class 'fail' has 3 trials: fewer than the 10 folds" in msg
    assert "--folds 3 (the largest valid)" in msg


def test_make_splits_one_class_or_one_trial() -> None:
    with pytest.raises(DataError, match=r"only 1 class \['success'\]"):
        make_splits(np.array(["success"] * 12), folds=3)
    with pytest.raises(DataError, match="class 'fail' has 1 trial: .*record at least 2 trials of every class"):
        make_splits(np.array(["fail"] + ["success"] * 12), folds=3)
    with pytest.raises(ConfigError, match="--folds: must be an integer >= 2, got 1"):
        make_splits(np.array(["a", "b"] * 5), folds=1)
    with pytest.raises(ConfigError, match="--repeats"):
        make_splits(np.array(["a", "b"] * 5), folds=2, repeats=0)


def test_splits_validation() -> None:
    y = np.array(["a", "b"] * 6)
    sp = make_splits(y, folds=3, repeats=2)
    with pytest.raises(DataError, match="do not test every trial once"):
        repeat_structure(sp[:4], 12)
    twice = [sp[0], sp[0]] + sp[1:3]
    with pytest.raises(DataError, match="tests a trial twice"):
        repeat_structure(twice, 12)
    _, rep_of, ks = repeat_structure(sp, 12)
    np.testing.assert_array_equal(rep_of, [0, 0, 0, 1, 1, 1])
    np.testing.assert_array_equal(ks, [3, 3])


# ----------------------------------------------------------------------------- per-view CV
def test_out_of_fold_predictions_are_first_class() -> None:
    X, y = planted()
    sp = make_splits(y, folds=5, repeats=2, seed=1)
    vp = cross_val_view_predictions(X, y, sp)
    assert isinstance(vp, ViewPredictions)
    assert vp.pred.shape == (2, 40, 6) and vp.correct.shape == (2, 40, 6)
    assert vp.decision is not None and vp.decision.shape == (2, 40, 6, 1)
    assert vp.classes == ("fail", "success")
    # every trial predicted once per repeat, by the fold that tested it
    for f, (tr, te) in enumerate(sp):
        r = vp.fold_repeat[f]
        assert (vp.fold[r, te] == f).all()
        # the fast path equals the estimator trained on that fold's training part
        for v in (1, 3):
            det = SVMDetector().fit(X[tr, v], y[tr])
            np.testing.assert_array_equal(np.array(vp.classes)[vp.pred[r, te, v]], det.predict(X[te, v]))
            np.testing.assert_allclose(vp.decision[r, te, v, 0], det.decision_function(X[te, v]), rtol=1e-5, atol=1e-5)
    acc, std = view_scores(vp)
    np.testing.assert_allclose(acc, vp.correct.mean(axis=(0, 1)))
    np.testing.assert_allclose(std, vp.repeat_accuracy().std(axis=0, ddof=1))
    np.testing.assert_allclose(vp.fold_accuracy().mean(axis=0), acc)  # 5 equal folds of 8


# ----------------------------------------------------------------------------- evaluate_static
def test_planted_view_is_found_and_nested_estimate_is_close() -> None:
    X, y = planted()
    calls = []
    r = evaluate_static(X, y, VIEWS6, folds=10, repeats=3, seed=0, progress=lambda *a: calls.append(a))
    assert r["best_view"] == "view_03"
    assert r["ranking"][0] == "view_03"
    assert r["best_view_accuracy"] > 0.85
    assert r["mean_view_accuracy"] < r["best_view_accuracy"] - 0.2
    assert r["mean_view_accuracy"] == pytest.approx(np.mean([v["accuracy"] for v in r["per_view"].values()]))
    assert r["static"]["accuracy"] >= r["best_view_accuracy"] - 0.1
    assert sum(r["static"]["chosen"].values()) == 30
    assert r["static"]["chosen"].get("view_03", 0) >= 24
    assert r["static"]["inner_folds"] == [10] and r["repeats"] == 3 and r["folds"] == [10]
    assert set(r["per_view"]) == set(VIEWS6) and set(r["per_view"]["view_00"]) >= {"accuracy", "std"}
    assert np.sum(r["best_view_confusion"]["counts"]) == 3 * 40
    assert [c[:2] for c in calls] == [(i, 6) for i in range(1, 7)]
    assert sorted(c[2] for c in calls) == [f"svm: {v}" for v in VIEWS6]
    json.dumps(r)  # JSON-ready


def test_random_labels_give_chance() -> None:
    X, y = planted(n=5, seed=2)
    y = np.random.default_rng(9).permutation(y)
    X = np.delete(X, [1, 3], axis=1)  # drop the views that carried the old labels
    r = evaluate_static(X, y, ["a", "b", "c"], folds=10, repeats=3, seed=0)
    assert 0.3 <= r["mean_view_accuracy"] <= 0.65
    assert 0.25 <= r["static"]["accuracy"] <= 0.7
    assert all(0.2 <= v["accuracy"] <= 0.8 for v in r["per_view"].values())


def test_deterministic_and_independent_of_threads() -> None:
    X, y = planted(seed=3)
    sp = make_splits(y, folds=5, repeats=2, seed=4)
    a = evaluate_static(X, y, VIEWS6, sp, seed=4, n_jobs=1)
    b = evaluate_static(X, y, VIEWS6, sp, seed=4, n_jobs=2)
    c = evaluate_static(X, y, VIEWS6, folds=5, repeats=2, seed=4)
    assert _strip(a) == _strip(b) == _strip(c)


def test_three_classes_end_to_end() -> None:
    rng = np.random.default_rng(5)
    names = np.array(["drop", "ok", "slip"])
    idx = np.repeat(np.arange(3), 14)
    rng.shuffle(idx)
    X = rng.standard_normal((42, 4, 40)).astype(np.float32)
    for c in range(3):
        X[idx == c, 2, 5 * c:5 * c + 5] += 2.0
    r = evaluate_static(X, names[idx], ["w", "x", "y", "z"], folds=7, repeats=2, seed=0)
    assert r["best_view"] == "y" and r["best_view_accuracy"] > 0.8
    assert r["best_view_confusion"]["classes"] == ["drop", "ok", "slip"]
    assert np.array(r["best_view_confusion"]["counts"]).shape == (3, 3)
    assert r["static"]["accuracy"] > 0.7
    vp = cross_val_view_predictions(X, names[idx], make_splits(names[idx], 7, 1, 0))
    assert vp.decision.shape == (1, 42, 4, 3) and vp.pred.max() == 2


def test_nested_inner_splits_stay_inside_outer_training_part() -> None:
    X, y = planted()
    classes, y_idx = np.unique(y, return_inverse=True)
    sp = make_splits(y, folds=10, repeats=2, seed=0)
    outer, rep_of, ks = repeat_structure(sp, 40)
    inner, inner_ks = inner_splits(y_idx, classes, outer, rep_of, ks, 2, 0)
    for (tr, te), isp, k in zip(outer, inner, inner_ks):
        assert len(isp) == 2 * k
        for itr, ite in isp:
            assert np.isin(itr, tr).all() and np.isin(ite, tr).all()
            assert not np.isin(te, itr).any()
    with pytest.raises(DataError, match="outer fold 0 holds 1 trial\\(s\\) of class 'a'"):
        y2 = np.array(["a"] * 2 + ["b"] * 10)
        c2, i2 = np.unique(y2, return_inverse=True)
        o2, r2, k2 = repeat_structure(make_splits(y2, 2, 1, 0), 12)
        inner_splits(i2, c2, o2, r2, k2, 1, 0)


def test_generic_estimator_detector() -> None:
    X, y = planted(n=4)
    r = evaluate_static(X, y, ["v0", "v1", "v2", "v3"], folds=5, repeats=1, seed=0,
                        detector=LogisticRegression(max_iter=500))
    assert r["best_view"] == "v3"


def test_bad_inputs_are_named() -> None:
    X, y = planted(n=3)
    bad = X.copy()
    bad[7, 2, 0] = np.inf
    with pytest.raises(DataError, match="trial 7, view_c: features contain NaN or infinity"):
        evaluate_static(bad, y, ["view_a", "view_b", "view_c"], folds=5, repeats=1)
    with pytest.raises(DataError, match="3 views of features but 2 view names"):
        evaluate_static(X, y, ["a", "b"], folds=5, repeats=1)
    with pytest.raises(DataError, match="not unique"):
        evaluate_static(X, y, ["a", "a", "b"], folds=5, repeats=1)
    with pytest.raises(ConfigError, match="unknown detector 'forest9'"):
        evaluate_static(X, y, ["a", "b", "c"], folds=5, repeats=1, detector="forest9")
    with pytest.raises(ConfigError, match=r"unknown SVM parameter\(s\) \['gamma'\]"):
        evaluate_static(X, y, ["a", "b", "c"], folds=5, repeats=1, params={"gamma": 1})
    with pytest.raises(ConfigError, match=r"n_jobs: must be None or an integer >= 1, got 0.*use None \(auto\) or 1"):
        evaluate_static(X, y, ["a", "b", "c"], folds=5, repeats=1, n_jobs=0)
    with pytest.raises(DataError, match="class 'fail' has 2 trials"):
        evaluate_static(X[:22], np.array(["fail"] * 2 + ["success"] * 20), ["a", "b", "c"], folds=5)


# ----------------------------------------------------------------------------- report
def test_build_report_shape() -> None:
    X, y = planted(n=3)
    views = ["v0", "v1", "v2"]
    sp = make_splits(y, folds=5, repeats=2, seed=0)
    res = evaluate_static(X, y, views, sp, seed=0, return_predictions=True)
    assert isinstance(res["_predictions"], ViewPredictions)
    rep = build_report({"svm": res}, trials=40, classes=["fail", "success"], views=views,
                       protocol={"folds": 5, "repeats": 2, "seed": 0}, features="pooled")
    assert rep["schema"] == REPORT_SCHEMA and rep["trials"] == 40 and rep["features"] == "pooled"
    assert rep["protocol"] == {"folds": 5, "repeats": 2, "seed": 0}
    assert set(rep["detectors"]["svm"]) >= {"per_view", "best_view", "best_view_accuracy", "mean_view_accuracy",
                                            "static"}
    assert "_predictions" not in rep["detectors"]["svm"]
    json.dumps(rep)
    with pytest.raises(DataError, match="differ from views"):
        build_report({"svm": res}, trials=40, classes=["fail", "success"], views=["x", "y", "z"],
                     protocol={"folds": 5, "repeats": 2, "seed": 0})


def test_nested_static_equals_brute_force_sklearn() -> None:
    """Nested selection, re-done independently with scikit-learn's libsvm (StandardScaler + SVC)."""
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    X, y = planted(m=30, n=4, D=40, k=2, seed=6)
    X[:, 2] += np.random.default_rng(1).standard_normal(X[:, 2].shape).astype(np.float32)  # blur the signal
    sp = make_splits(y, folds=5, repeats=2, seed=3)
    r = evaluate_static(X, y, ["v0", "v1", "v2", "v3"], sp, seed=3)

    def fit_predict(tr: np.ndarray, te: np.ndarray, v: int) -> np.ndarray:
        model = make_pipeline(StandardScaler(), SVC(kernel="linear", C=1.0, class_weight="balanced"))
        return model.fit(X[tr, v], y[tr]).predict(X[te, v])

    correct, chosen = 0, []
    for f, (tr, te) in enumerate(sp):
        k = min(5, int(np.unique(y[tr], return_counts=True)[1].min()))
        inner = make_splits(y[tr], k, 1, int(np.random.SeedSequence([3, f]).generate_state(1)[0]))
        acc = [sum((fit_predict(tr[a], tr[b], v) == y[tr[b]]).sum() for a, b in inner) / tr.size for v in range(4)]
        best = int(np.lexsort((np.arange(4), -np.round(acc, 12)))[0])
        chosen.append(f"v{best}")
        correct += int((fit_predict(tr, te, best) == y[te]).sum())
    assert r["static"]["accuracy"] == pytest.approx(correct / (2 * 30))
    assert r["static"]["chosen"] == {v: chosen.count(v) for v in sorted(set(chosen), key=lambda v: (-chosen.count(v), v))}
