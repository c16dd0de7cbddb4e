"""SVMDetector and the fast many-folds path: agreement with scikit-learn's libsvm, one solver for
both faces, calibration, the plain-array round trip, and the error messages."""

from __future__ import annotations

import io

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.model_selection import StratifiedKFold
from sklearn.svm import SVC

from viewsel_ros.learn.smo import oof_decisions, standardize_stats
from viewsel_ros.learn.svm import ARRAYS_FORMAT, SVMDetector
from viewsel_ros.runtime.linear import decisions_to_index
from viewsel_ros.errors import BundleError, ConfigError, DataError


def _binary(m: int = 40, D: int = 120, shift: float = 1.2, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    y = np.array(["fail"] * (m // 2) + ["success"] * (m - m // 2))
    rng.shuffle(y)
    X = rng.standard_normal((m, D)).astype(np.float32)
    X[y == "success", :10] += shift
    X[:, 20] = 7.0                      # constant feature
    X[:, 21] += 1000.0                  # large offset
    X[:, 22] = 0.0
    X[int(np.flatnonzero(y == "fail")[0]), 22] = 5.0   # sparse: constant except in one trial
    return X, y


def _three(m: int = 45, D: int = 80, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    names = np.array(["a_slip", "b_ok", "c_drop"])
    idx = np.repeat(np.arange(3), m // 3)
    rng.shuffle(idx)
    X = rng.standard_normal((m, D))
    for c in range(3):
        X[idx == c, 5 * c:5 * c + 5] += 2.0
    return X.astype(np.float32), names[idx]


def _standardized(det: SVMDetector, X: np.ndarray) -> np.ndarray:
    return (X.astype(np.float64) - det.mean_) / det.scale_


def test_binary_matches_libsvm() -> None:
    X, y = _binary()
    tr, te = np.arange(30), np.arange(30, 40)
    det = SVMDetector(tol=1e-6).fit(X[tr], y[tr])
    ref = SVC(kernel="linear", C=1.0, class_weight="balanced", tol=1e-6).fit(_standardized(det, X[tr]), y[tr])
    np.testing.assert_allclose(det.decision_function(X[te]), ref.decision_function(_standardized(det, X[te])),
                               atol=1e-4)
    np.testing.assert_allclose(det.coef_, ref.coef_, atol=1e-5)
    np.testing.assert_allclose(det.intercept_, ref.intercept_, atol=1e-4)
    assert list(det.classes_) == ["fail", "success"]
    assert det.coef_.shape == (1, X.shape[1]) and det.intercept_.shape == (1,)


def test_one_vs_rest_matches_libsvm_per_class() -> None:
    X, y = _three()
    det = SVMDetector(tol=1e-6).fit(X, y)
    assert det.coef_.shape == (3, X.shape[1])
    Z = _standardized(det, X)
    dec = det.decision_function(X)
    for c, name in enumerate(det.classes_):
        ref = SVC(kernel="linear", C=1.0, class_weight="balanced", tol=1e-6).fit(Z, (y == name).astype(int))
        np.testing.assert_allclose(dec[:, c], ref.decision_function(Z), atol=1e-4)
    assert (det.predict(X) == y).mean() > 0.95


def test_standardization_fit_on_training_rows_and_constant_feature() -> None:
    X, y = _binary()
    det = SVMDetector().fit(X[:30], y[:30])
    mean, scale = standardize_stats(X[:30].astype(np.float64))
    np.testing.assert_array_equal(det.mean_, mean)
    np.testing.assert_array_equal(det.scale_, scale)
    assert det.scale_[20] == 1.0 and det.mean_[20] == 7.0
    np.testing.assert_allclose(det.scale_[1], X[:30, 1].astype(np.float64).std())
    assert np.isfinite(det.decision_function(X)).all()


@pytest.mark.parametrize("gram", ["pairs", "direct"])
def test_fast_path_equals_estimator(gram: str) -> None:
    X, y = _binary(m=36)
    classes, y_idx = np.unique(y, return_inverse=True)
    folds = list(StratifiedKFold(6, shuffle=True, random_state=3).split(X, y_idx))
    # a fold whose training part keeps the sparse feature 22 constant: its one non-zero trial is tested
    lone = int(np.flatnonzero(X[:, 22])[0])
    folds.append((np.setdiff1d(np.arange(36), [lone, 0, 1]), np.array(sorted({lone, 0, 1}))))
    fast = oof_decisions(X, y_idx, 2, folds, gram=gram)
    for (tr, te), d in zip(folds, fast):
        det = SVMDetector().fit(X[tr], y[tr])
        np.testing.assert_allclose(d[:, 0], det.decision_function(X[te]), rtol=1e-7, atol=1e-7)
        np.testing.assert_array_equal(classes[decisions_to_index(d)], det.predict(X[te]))


def test_fast_path_one_vs_rest_equals_estimator() -> None:
    X, y = _three()
    classes, y_idx = np.unique(y, return_inverse=True)
    folds = list(StratifiedKFold(5, shuffle=True, random_state=0).split(X, y_idx))
    fast = oof_decisions(X, y_idx, 3, folds)
    for (tr, te), d in zip(folds, fast):
        det = SVMDetector().fit(X[tr], y[tr])
        assert d.shape == (te.size, 3)
        np.testing.assert_allclose(d, det.decision_function(X[te]), rtol=1e-7, atol=1e-7)
        np.testing.assert_array_equal(classes[decisions_to_index(d)], det.predict(X[te]))


def test_fast_path_rejects_fold_without_a_class() -> None:
    X, y = _binary()
    y_idx = (y == "success").astype(int)
    tr = np.flatnonzero(y_idx == 0)
    with pytest.raises(DataError, match="has no trial of class index"):
        oof_decisions(X, y_idx, 2, [(tr, np.flatnonzero(y_idx == 1))])


def test_single_class_raises_with_the_class_named() -> None:
    X, _ = _binary()
    with pytest.raises(DataError, match=r"single class \['success'\] \(40 trials\)"):
        SVMDetector().fit(X, np.array(["success"] * 40))


def test_bad_inputs_are_named() -> None:
    X, y = _binary()
    bad = X.copy()
    bad[5, 3] = np.nan
    with pytest.raises(DataError, match="trial 5 contain NaN"):
        SVMDetector().fit(bad, y)
    with pytest.raises(DataError, match="must be 2-D"):
        SVMDetector().fit(X[None], y)
    with pytest.raises(DataError, match="40 feature rows but 39 labels"):
        SVMDetector().fit(X, y[:-1])
    det = SVMDetector().fit(X, y)
    with pytest.raises(DataError, match="features have 119 dimensions, the detector expects 120"):
        det.predict(X[:, :-1])
    with pytest.raises(ConfigError, match="unknown calibration 'isotonic'"):
        SVMDetector(calibration="isotonic").fit(X, y)


def test_predict_proba_calibrated_on_held_out_trials() -> None:
    X, y = _binary(m=60, shift=1.5, seed=4)
    det = SVMDetector().fit(X[:40], y[:40])
    assert det.calibrated_ and det.calib_a_[0] > 0
    proba = det.predict_proba(X[40:])
    assert proba.shape == (20, 2)
    np.testing.assert_allclose(proba.sum(axis=1), 1.0)
    margin = det.decision_function(X[40:])
    pred = det.predict(X[40:])
    confident = (np.abs(margin) > 0.5) & (pred == y[40:])
    assert confident.sum() >= 5
    col = np.searchsorted(det.classes_, pred)
    assert (proba[np.arange(20), col][confident] > 0.5).all()
    # a larger margin never means a lower probability of the positive class
    order = np.argsort(margin)
    assert (np.diff(proba[order, 1]) >= 0).all()


def test_predict_proba_one_vs_rest_rows_sum_to_one() -> None:
    X, y = _three()
    det = SVMDetector().fit(X[:36], y[:36])
    p = det.predict_proba(X[36:])
    assert p.shape == (9, 3)
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    assert (det.predict(X[36:]) == y[36:]).mean() >= 0.8
    assert (det.classes_[p.argmax(axis=1)] == y[36:]).mean() >= 0.8


def test_calibration_falls_back_when_a_class_has_one_trial() -> None:
    X, y = _binary()
    y = np.where(np.arange(40) == 0, "rare", "common")
    det = SVMDetector().fit(X, y)
    assert not det.calibrated_
    np.testing.assert_array_equal(det.calib_a_, [1.0])
    np.testing.assert_array_equal(det.calib_b_, [0.0])
    none = SVMDetector(calibration="none").fit(*_binary())
    assert not none.calibrated_


def test_arrays_round_trip_without_pickle() -> None:
    for X, y in (_binary(), _three()):
        det = SVMDetector(C=0.5, random_state=7).fit(X, y)
        arrays = det.to_arrays()
        assert all(a.dtype != object for a in arrays.values())
        assert arrays["classes"].dtype.kind == "U" and str(arrays["format"]) == ARRAYS_FORMAT
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        buf.seek(0)
        with np.load(buf, allow_pickle=False) as z:
            loaded = {k: z[k] for k in z.files}
        back = SVMDetector.from_arrays(loaded)
        np.testing.assert_array_equal(back.predict(X), det.predict(X))
        np.testing.assert_array_equal(back.decision_function(X), det.decision_function(X))
        np.testing.assert_array_equal(back.predict_proba(X), det.predict_proba(X))
        assert back.get_params() == det.get_params()
        SVMDetector.check_arrays(loaded, classes=list(det.classes_), n_features=X.shape[1])


def test_check_arrays_names_the_problem() -> None:
    X, y = _binary()
    arrays = SVMDetector().fit(X, y).to_arrays()
    broken = dict(arrays)
    del broken["coef"]
    with pytest.raises(BundleError, match=r"detector/v1: lacks the arrays \['coef'\]"):
        SVMDetector.check_arrays(broken, where="detector/v1")
    with pytest.raises(BundleError, match=r"classes \['fail', 'success'\] differ from the model's \['no', 'yes'\]"):
        SVMDetector.check_arrays(arrays, classes=["no", "yes"])
    with pytest.raises(BundleError, match=r"coef has shape \(1, 120\): 120 features, but the model's feature kind has 1280"):
        SVMDetector.check_arrays(arrays, n_features=1280)
    bad = dict(arrays, scale=np.zeros_like(arrays["scale"]))
    with pytest.raises(BundleError, match="scale has non-positive entries"):
        SVMDetector.from_arrays(bad)


def test_estimator_contract() -> None:
    det = SVMDetector(C=2.0, calibration="none", calibration_folds=4, random_state=3, tol=1e-4)
    assert clone(det).get_params() == det.get_params()
    X, y = _binary()
    assert det.fit(X, y) is det
    assert det.n_features_in_ == X.shape[1]
    assert det.score(X, y) == 1.0  # ClassifierMixin; 120 dims separate 40 trials


def test_decisions_to_index() -> None:
    np.testing.assert_array_equal(decisions_to_index(np.array([[0.3], [-0.1], [0.0]])), [1, 0, 0])
    np.testing.assert_array_equal(decisions_to_index(np.array([[0.1, 0.5, -1.0], [2.0, 0.0, 0.0]])), [1, 0])


def test_check_arrays_catches_truncated_weights() -> None:
    X, y = _binary()
    arrays = SVMDetector().fit(X, y).to_arrays()
    with pytest.raises(BundleError, match=r"mean has shape \(120,\) \(float64\), expected \(100,\) floats"):
        SVMDetector.check_arrays(dict(arrays, coef=arrays["coef"][:, :100]))


def test_fold_grams_of_many_views_equal_one_view_at_a_time() -> None:
    from viewsel_ros.learn.smo import fold_grams, fold_grams_views

    rng = np.random.default_rng(8)
    X = rng.standard_normal((23, 3, 50))
    X[:, 1, 7] = 4.0  # a constant feature (scale 1) in one view
    folds = list(StratifiedKFold(4, shuffle=True, random_state=0).split(np.zeros(23), np.arange(23) % 2))
    Ktr_v, Kte_v = fold_grams_views(X, folds)
    Ktr_t, Kte_t = fold_grams_views(X, folds, threads=2)
    for f in range(4):
        np.testing.assert_array_equal(Ktr_t[f], Ktr_v[f])
        np.testing.assert_array_equal(Kte_t[f], Kte_v[f])
    for c in range(3):
        Ktr, Kte = fold_grams(X[:, c, :], folds, gram="direct")
        for f in range(4):
            np.testing.assert_allclose(Ktr_v[f][c], Ktr[f], rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(Kte_v[f][c], Kte[f], rtol=1e-12, atol=1e-9)
    with pytest.raises(DataError, match="fold 0 indexes trials outside 0..22"):
        fold_grams_views(X, [(np.array([0, 30]), np.array([1]))])


def test_solve_shared_grams_plain_and_balanced_match_libsvm() -> None:
    from viewsel_ros.learn.smo import solve_shared_grams

    X, y = _binary(m=30)
    Z = (X - X.mean(axis=0)) / np.where(X.std(axis=0) > 1e-9, X.std(axis=0), 1.0)
    K = Z @ Z.T
    ypm = np.where(y == "success", 1.0, -1.0)
    labels = np.stack([ypm, np.roll(ypm, 3), np.where(np.arange(30) < 22, 1.0, -1.0)])  # 3 label vectors, 1 Gram
    for balanced in (False, True):
        alpha, b = solve_shared_grams(K[None], np.zeros(3, dtype=int), labels, np.ones((3, 30), bool),
                                      C=1.0, tol=1e-6, balanced=balanced)
        for p in range(3):
            ref = SVC(kernel="precomputed", C=1.0, tol=1e-6,
                      class_weight="balanced" if balanced else None).fit(K, labels[p])
            np.testing.assert_allclose(K @ (alpha[p] * labels[p]) + b[p], ref.decision_function(K), atol=1e-4)
    one = solve_shared_grams(K[None], np.zeros(1, dtype=int), np.ones((1, 30)), np.ones((1, 30), bool))
    assert np.all(one[0] == 0) and one[1][0] == 1.0  # one label only: alpha 0, b = that label
    # the problems on three threads (blocks of consecutive problems): the same numbers
    many = np.concatenate([labels] * 5)
    serial = solve_shared_grams(K[None], np.zeros(15, dtype=int), many, np.ones((15, 30), bool), tol=1e-6)
    threads = solve_shared_grams(K[None], np.zeros(15, dtype=int), many, np.ones((15, 30), bool), tol=1e-6, threads=3)
    np.testing.assert_array_equal(threads[0], serial[0])
    np.testing.assert_array_equal(threads[1], serial[1])


@pytest.mark.parametrize("name, importer, what", [
    ("smo_loop", "viewsel_ros.learn.smo", "the compiled SVM solver"),
    ("forest_node", "viewsel_ros.learn.forest", "the forest's compiled node SVMs"),
])
def test_unbuilt_kernel_says_how_to_build_it(name: str, importer: str, what: str) -> None:
    """A source tree whose C kernels were never compiled fails at import with the command that builds them."""
    import os
    import subprocess
    import sys

    code = ("import sys\n"
            "class Unbuilt:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            f"        if name == 'viewsel_ros.learn.{name}':\n"
            f"            raise ImportError('No module named viewsel_ros.learn.{name}')\n"
            "sys.meta_path.insert(0, Unbuilt())\n"
            f"import {importer}\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=dict(os.environ), timeout=60)
    assert proc.returncode != 0
    last = proc.stderr.strip().splitlines()[-1]
    assert f"viewsel_ros.learn.{name}, {what} (viewsel_ros/learn/{name}.c), is not built" in last, last
    assert "make venv" in last and "colcon build" in last, last


def test_solver_warns_when_it_stops_at_the_iteration_cap() -> None:
    from sklearn.exceptions import ConvergenceWarning

    from viewsel_ros.learn.smo import balanced_C, smo

    r = np.random.default_rng(0)
    Z = r.normal(size=(1, 30, 50))
    K = Z @ Z.transpose(0, 2, 1)
    y = np.where(np.arange(30) % 2 == 0, 1.0, -1.0)[None]
    valid = np.ones((1, 30), dtype=bool)
    with pytest.warns(ConvergenceWarning, match=r"stopped after 3 iterations with 1 problem\(s\) not converged"):
        alpha, _ = smo(K, np.zeros(1, dtype=np.intp), y, balanced_C(y, valid, 1.0), valid, 1e-3, max_iter=3)
    assert np.count_nonzero(alpha) <= 6  # three two-variable steps
