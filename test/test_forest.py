"""DiscriminativeForest: planted patches are found, ancestors' decisions reach the children, seeded
determinism, the plain-array round trip through the numpy-only runtime, probabilities, the CV loop,
and the error messages."""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from sklearn.base import clone

from viewsel_ros.errors import BundleError, ConfigError, DataError
from viewsel_ros.evaluate.cv import cross_val_view_predictions, make_splits, view_scores
from viewsel_ros.learn.forest import DiscriminativeForest, ForestMaps, rectangles
from viewsel_ros.runtime.forest import FOREST_ARRAYS_FORMAT, ForestRuntime, integral_maps, region_means

REPO = Path(__file__).resolve().parents[1]
BLOCK = (2, 4, 4, 6)  # planted cells: rows 2-3, columns 4-5


def planted(m: int, seed: int, C: int = 24, S: int = 7, shift: float = 0.8,
            names: tuple[str, ...] = ("fail", "ok")) -> tuple[np.ndarray, np.ndarray]:
    """Uniform-noise maps; only the BLOCK cells of 4 channels carry the label (class 1 brighter)."""
    r = np.random.default_rng(seed)
    y = np.asarray(names)[np.arange(m) % len(names)]
    r.shuffle(y)
    X = r.random((m, C, S, S)).astype(np.float32)
    r0, r1, c0, c1 = BLOCK
    for c, name in enumerate(names[1:], start=1):
        X[y == name, 4 * (c - 1):4 * c, r0:r1, c0:c1] += shift
    return X, y


def combination(m: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """2x2 grid, 2 channels: cell (0, 0) carries a, cell (1, 1) carries b, label = a + b > 0.

    Neither cell alone separates (each gives ~75-80 %); every rectangle holding both cells also
    holds two cells of loud noise. Only a child that reads its parent's decision (a) together with
    its own patch (b) can separate the classes.
    """
    r = np.random.default_rng(seed)
    X = (2.0 * r.standard_normal((m, 2, 2, 2))).astype(np.float32)
    a, b = r.standard_normal(m), r.standard_normal(m)
    X[:, :, 0, 0] = 0.05 * r.standard_normal((m, 2))
    X[:, 0, 0, 0] += a
    X[:, :, 1, 1] = 0.05 * r.standard_normal((m, 2))
    X[:, 1, 1, 1] += b
    return X, np.where(a + b > 0, "ok", "fail")


def overlaps(rect: np.ndarray, block: tuple[int, int, int, int]) -> bool:
    r0, r1, c0, c1 = (int(v) for v in rect)
    b0, b1, d0, d1 = block
    return r0 < b1 and b0 < r1 and c0 < d1 and d0 < c1


@pytest.fixture(scope="module")
def data() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    X, y = planted(60, 0)
    Xt, yt = planted(200, 1)
    return X, y, Xt, yt


@pytest.fixture(scope="module")
def forest(data) -> DiscriminativeForest:
    X, y, _, _ = data
    return DiscriminativeForest(n_estimators=30, random_state=0).fit(X, y)


# ----------------------------------------------------------------------------- learning
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_tree_finds_the_planted_patch(data, seed: int) -> None:
    X, y, Xt, yt = data
    tree = DiscriminativeForest(n_estimators=1, random_state=seed).fit(X, y)
    rt = tree.runtime_
    root_split = rt.split[rt.tree_root[0]]
    assert root_split >= 0
    assert overlaps(rt.rect[root_split], BLOCK), rt.rect[root_split]
    assert (tree.predict(Xt) == yt).mean() >= 0.85
    # the root's patch weights load on the planted channels
    coef = np.abs(rt.coef[root_split])
    assert coef[:4].mean() > 3 * coef[4:].mean()


def test_root_split_is_libsvm_on_the_normalised_patch(data) -> None:
    """The stored root classifier = scikit-learn's libsvm on the patch features as the module doc
    defines them (raw region means, centred, unit mean squared norm), balanced, C = 1."""
    from sklearn.svm import SVC

    X, y, Xt, _ = data
    f = DiscriminativeForest(n_estimators=1, bootstrap=False, tol=1e-6, random_state=0).fit(X, y)
    rt = f.runtime_
    s = rt.split[rt.tree_root[0]]
    r0, r1, c0, c1 = rt.rect[s]

    def feats(A: np.ndarray) -> np.ndarray:
        return A[:, :, r0:r1, c0:c1].astype(np.float64).mean(axis=(2, 3))

    G = feats(X)
    mu = G.mean(axis=0)
    nu = np.square(G - mu).sum(axis=1).mean()
    svc = SVC(kernel="linear", C=1.0, class_weight="balanced", tol=1e-6).fit((G - mu) / np.sqrt(nu), y)
    ref = svc.decision_function((feats(Xt) - mu) / np.sqrt(nu))
    _, dec = f.decision_path(Xt)
    np.testing.assert_allclose(dec[:, 0, 0], ref, atol=2e-3 * np.abs(ref).max())


def test_forest_is_accurate_and_probabilities_sum_to_one(forest, data) -> None:
    _, _, Xt, yt = data
    assert (forest.predict(Xt) == yt).mean() >= 0.95
    P = forest.predict_proba(Xt)
    assert P.shape == (len(yt), 2)
    np.testing.assert_allclose(P.sum(axis=1), 1.0, atol=1e-12)
    assert ((P >= 0) & (P <= 1)).all()
    d = forest.decision_function(Xt)
    np.testing.assert_allclose(d, P[:, 1] - P[:, 0])
    np.testing.assert_array_equal(forest.predict(Xt), forest.classes_[(P[:, 1] > P[:, 0]).astype(int)])
    assert forest.apply(Xt).shape == (len(yt), 30)


def test_out_of_bag_estimate() -> None:
    X, y = planted(60, 0)
    f = DiscriminativeForest(n_estimators=30, oob_score=True, random_state=0).fit(X, y)
    P = f.oob_decision_function_
    assert P.shape == (60, 2)
    np.testing.assert_allclose(P.sum(axis=1), 1.0, atol=1e-12)  # 30 trees: every trial is out of bag somewhere
    assert f.oob_score_ >= 0.9
    noise = np.random.default_rng(9).random(X.shape).astype(np.float32)
    assert DiscriminativeForest(n_estimators=30, oob_score=True, random_state=0).fit(noise, y).oob_score_ <= 0.75
    assert not hasattr(DiscriminativeForest(n_estimators=2).fit(X, y), "oob_score_")
    with pytest.raises(ConfigError, match="out-of-bag estimates need bootstrap=True"):
        DiscriminativeForest(oob_score=True, bootstrap=False).fit(X, y)


def test_three_classes() -> None:
    X, y = planted(90, 3, names=("a_fail", "b_ok", "c_slip"))
    Xt, yt = planted(150, 4, names=("a_fail", "b_ok", "c_slip"))
    f = DiscriminativeForest(n_estimators=20, random_state=0).fit(X, y)
    assert f.classes_.tolist() == ["a_fail", "b_ok", "c_slip"]
    P = f.predict_proba(Xt)
    np.testing.assert_allclose(P.sum(axis=1), 1.0, atol=1e-12)
    assert (f.predict(Xt) == yt).mean() >= 0.8
    assert f.decision_function(Xt).shape == (150, 3)
    g = f.runtime_.pos_group
    assert g.any(axis=1).all() and (~g).any(axis=1).all()  # every split: two non-empty class groups
    assert f.heatmap(Xt[0], "c_slip").shape == (7, 7)


def test_parent_decisions_enter_the_children_splits() -> None:
    X, y = combination(150, 0)
    Xt, _ = combination(100, 1)
    forest = DiscriminativeForest(n_estimators=5, grid_size=2, random_state=0).fit(X, y)
    rt = forest.runtime_
    nodes, dec = forest.decision_path(Xt)
    II = integral_maps(Xt)
    seen = 0
    for i, t in zip(*np.nonzero(~np.isnan(dec[:, :, 1]))):
        node = nodes[i, t, 1]
        s = rt.split[node]
        f = region_means(II, np.array([i]), rt.rect[s][None])[0]
        own = float(f @ rt.coef[s].astype(np.float64)) + rt.intercept[s]
        # the depth-2 split's input holds the depth-1 decision value of the same image
        np.testing.assert_allclose(dec[i, t, 1], own + dec[i, t, 0] * rt.anc_coef[s, 0], rtol=1e-9, atol=1e-9)
        seen += 1
    assert seen > 0
    deep = rt.depth[rt.split >= 0]
    used = np.abs(rt.anc_coef[rt.split[(rt.split >= 0) & (rt.depth >= 1)], 0])
    assert deep.max() >= 1 and (used > 0).any()
    assert (rt.anc_coef[rt.split[(rt.split >= 0) & (rt.depth == 0)]] == 0).all()  # roots have no ancestors


def test_only_parent_plus_patch_separates() -> None:
    X, y = combination(150, 0)
    Xt, yt = combination(400, 1)
    acc = {}
    for w in (1.0, 0.0):
        accs = []
        for seed in range(4):
            tree = DiscriminativeForest(n_estimators=1, max_depth=2, bootstrap=False, n_patches=40, grid_size=2,
                                        ancestor_weight=w, random_state=seed).fit(X, y)
            rt = tree.runtime_
            root = rt.split[rt.tree_root[0]]
            assert rt.rect[root].tolist() in ([0, 1, 0, 1], [1, 2, 1, 2])  # one informative cell
            if w:
                assert (np.abs(rt.anc_coef[rt.split[rt.depth == 1]][:, 0]) > 0.1).all()
            else:
                assert (rt.anc_coef == 0).all()
            accs.append((tree.predict(Xt) == yt).mean())
        acc[w] = float(np.mean(accs))
    assert acc[1.0] >= 0.9
    assert acc[1.0] >= acc[0.0] + 0.08, acc


def test_deterministic_under_a_seed(data) -> None:
    X, y, Xt, _ = data
    a = DiscriminativeForest(n_estimators=8, random_state=5).fit(X, y).to_arrays()
    b = DiscriminativeForest(n_estimators=8, random_state=5).fit(X, y).to_arrays()
    c = DiscriminativeForest(n_estimators=8, random_state=6).fit(X, y).to_arrays()
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert not (a["rect"].shape == c["rect"].shape and (a["rect"] == c["rect"]).all())


def test_flattened_input_and_clone(data) -> None:
    X, y, Xt, _ = data
    f4 = DiscriminativeForest(n_estimators=5, random_state=1).fit(X, y)
    f2 = clone(f4).fit(X.reshape(len(X), -1), y)
    np.testing.assert_array_equal(f4.predict_proba(Xt), f2.predict_proba(Xt.reshape(len(Xt), -1)))
    assert f2.n_features_in_ == 24 * 49 and f2.n_channels_ == 24 and f2.grid_size_ == 7


def test_prepared_maps_fit_the_forest_of_their_rows(data) -> None:
    """``fit(ForestMaps(X).take(rows))`` (what cross-validation runs) is ``fit(X[rows])`` up to the
    rounding of another centring shift: the same trees and patches, the SVMs within the SMO's
    tolerance, the same predictions."""
    X, y, Xt, _ = data
    rows = np.arange(5, 50)
    a = DiscriminativeForest(n_estimators=6, random_state=2).fit(X[rows], y[rows])
    maps = ForestMaps(X)
    b = DiscriminativeForest(n_estimators=6, random_state=2).fit(maps.take(rows), y[rows])
    assert len(maps) == 60 and len(maps.take(rows)) == rows.size
    A, B = a.to_arrays(), b.to_arrays()
    assert A.keys() == B.keys()
    for k in ("tree_root", "left", "right", "split", "depth", "rect", "pos_group"):
        np.testing.assert_array_equal(A[k], B[k], err_msg=k)
    np.testing.assert_allclose(A["coef"], B["coef"], atol=0.02 * np.abs(A["coef"]).max())
    np.testing.assert_array_equal(a.predict(Xt), b.predict(Xt))
    np.testing.assert_allclose(a.predict_proba(Xt), b.predict_proba(Xt), atol=0.02)
    # a taken part of a taken part indexes the same arrays
    np.testing.assert_array_equal(maps.take(rows).take([0, 2]).rows, rows[[0, 2]])


def test_gram_products_run_on_one_blas_thread(data, monkeypatch) -> None:
    """A direct fit prepares its maps on one BLAS thread whatever the caller allows, so a seed gives
    one forest on any thread count."""
    from threadpoolctl import threadpool_info, threadpool_limits

    import viewsel_ros.learn.forest as lf

    seen: list[int] = []
    real = lf._rect_grams

    def spy(*args):
        seen.append(max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"))
        return real(*args)

    monkeypatch.setattr(lf, "_rect_grams", spy)
    X, y, _, _ = data
    with threadpool_limits(limits=2, user_api="blas"):
        DiscriminativeForest(n_estimators=2, random_state=0).fit(X, y)
    assert seen == [1]


def test_prepared_maps_on_another_grid_are_refused(data) -> None:
    X, y, _, _ = data
    with pytest.raises(DataError, match="the ForestMaps are on a 7x7 grid, the forest's grid_size is 5.*fix: set grid_size=7"):
        DiscriminativeForest(grid_size=5).fit(ForestMaps(X), y)
    with pytest.raises(DataError, match="60 feature maps but 45 labels"):
        DiscriminativeForest().fit(ForestMaps(X), y[:45])


# ----------------------------------------------------------------------------- arrays and runtime
def test_round_trip_predicts_identically(forest, data, tmp_path) -> None:
    _, _, Xt, _ = data
    arrays = forest.to_arrays()
    assert str(arrays["format"]) == FOREST_ARRAYS_FORMAT
    assert all(np.asarray(v).dtype.kind != "O" for v in arrays.values())
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    buf.seek(0)
    with np.load(buf, allow_pickle=False) as z:
        loaded = {k: z[k] for k in z.files}
    back = DiscriminativeForest.from_arrays(loaded)
    assert back.get_params() == forest.get_params()
    np.testing.assert_array_equal(back.predict_proba(Xt), forest.predict_proba(Xt))
    np.testing.assert_array_equal(back.heatmap(Xt[:3]), forest.heatmap(Xt[:3]))
    rt = ForestRuntime.from_arrays(loaded)
    np.testing.assert_array_equal(rt.predict(Xt), forest.predict(Xt))
    # numpy-only at run time: a fresh interpreter predicts from the file without importing scikit-learn
    np.savez(tmp_path / "forest.npz", **arrays)
    np.save(tmp_path / "x.npy", Xt[:5])
    np.save(tmp_path / "p.npy", forest.predict_proba(Xt[:5]))
    code = (
        "import sys, numpy as np\n"
        "from viewsel_ros.runtime.forest import ForestRuntime\n"
        "import viewsel_ros.vision.alignment, viewsel_ros.viz.heatmaps  # the other run-time parts of issue 6\n"
        f"d = dict(np.load({str(tmp_path / 'forest.npz')!r}, allow_pickle=False))\n"
        "rt = ForestRuntime.from_arrays(d)\n"
        f"p = rt.predict_proba(np.load({str(tmp_path / 'x.npy')!r}))\n"
        f"assert np.array_equal(p, np.load({str(tmp_path / 'p.npy')!r})), 'predictions differ'\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('sklearn', 'scipy'))\n"
        "assert not bad, bad\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_through_the_cv_loop() -> None:
    """The estimator plugs into cross_val_view_predictions on (m, views, C*S*S) features."""
    Xa, y = planted(40, 7)
    noise = np.random.default_rng(8).random(Xa.shape).astype(np.float32)
    X = np.stack([Xa.reshape(40, -1), noise.reshape(40, -1)], axis=1)
    splits = make_splits(y, folds=5, repeats=1, seed=0)
    vp = cross_val_view_predictions(X, y, splits, detector=DiscriminativeForest(n_estimators=10), n_jobs=1)
    acc, _ = view_scores(vp)
    assert acc[0] >= 0.9 and acc[1] <= 0.75
    assert vp.decision is not None


def test_node_kernel_is_a_weighted_balanced_svm_per_fold() -> None:
    """The compiled node kernel (forest_node.c): a candidate's Gram matrix centred on the node's
    bootstrap-weighted mean, scaled to unit mean squared norm, plus the ancestors'; per fold
    scikit-learn's libsvm with the bootstrap counts as sample weights and the classes balanced on
    them, and its decisions on the held-out images; the refit (fold -1 everywhere) on all images."""
    from sklearn.svm import SVC

    from viewsel_ros.learn.forest import _node_svms

    r = np.random.default_rng(5)
    m, n, n_max = 30, 17, 20
    Z = r.standard_normal((m, 40))
    Kraw = np.stack([Z @ Z.T, (Z[:, :9] @ Z[:, :9].T)]).astype(np.float32)
    rows = np.zeros((1, n_max), dtype=np.int64)
    rows[0, :n] = r.choice(m, n, replace=False)
    W = np.zeros((1, n_max))
    W[0, :n] = r.integers(1, 4, n)
    y = np.where(r.random(n) < 0.45, 1.0, -1.0)
    fold = np.full((1, n_max), -1)
    fold[0, :n] = np.arange(n) % 3
    A = r.standard_normal((n, 2))
    Ka = np.zeros((1, n_max, n_max))
    Ka[0, :n, :n] = A @ A.T
    ypm = np.ones((2, n_max))
    ypm[:, :n] = y
    est = DiscriminativeForest(tol=1e-8)
    oof, nu, ok, alpha, bias = _node_svms(Kraw, np.array([0, 1]), np.array([0, 0]), rows, np.array([n]), W, fold,
                                          np.array([3]), Ka, ypm, est)
    assert ok.all() and oof.shape == (2, n_max) and np.all(oof[:, n:] == 0)
    w = W[0, :n]
    for b in range(2):
        K = Kraw[b].astype(np.float64)[np.ix_(rows[0, :n], rows[0, :n])]
        H = np.eye(n) - np.outer(np.ones(n), w / w.sum())
        Kc = H @ K @ H.T
        assert nu[b] == pytest.approx(np.sum(w / w.sum() * np.diag(Kc)), rel=1e-9)
        Kc = Kc / nu[b] + A @ A.T
        for f in range(3):
            tr, te = np.flatnonzero(fold[0, :n] != f), np.flatnonzero(fold[0, :n] == f)
            pos, neg = w[tr][y[tr] > 0].sum(), w[tr][y[tr] < 0].sum()
            svc = SVC(kernel="precomputed", C=1.0, tol=1e-8,
                      class_weight={1.0: (pos + neg) / (2 * pos), -1.0: (pos + neg) / (2 * neg)})
            svc.fit(Kc[np.ix_(tr, tr)], y[tr], sample_weight=w[tr])
            ref = svc.decision_function(Kc[np.ix_(te, tr)])
            np.testing.assert_allclose(oof[b, te], ref, atol=1e-5 * np.abs(ref).max())
            assert np.all(alpha[b, f, te] == 0)
    # the refit: one fold holding out none, on every image
    _, _, _, a1, b1 = _node_svms(Kraw, np.array([1]), np.array([0]), rows, np.array([n]), W, np.full_like(fold, -1),
                                 np.array([1]), Ka, ypm[1:], est)
    pos, neg = w[y > 0].sum(), w[y < 0].sum()
    svc = SVC(kernel="precomputed", C=1.0, tol=1e-8, class_weight={1.0: (pos + neg) / (2 * pos), -1.0: (pos + neg) / (2 * neg)})
    svc.fit(Kc, y, sample_weight=w)
    np.testing.assert_allclose(Kc @ (a1[0, 0, :n] * y) + b1[0, 0], svc.decision_function(Kc), atol=1e-5 * 10)


def test_rectangle_grams_in_blocks(monkeypatch) -> None:
    """The shared Gram matrices equal brute-force region-mean products, also when built in blocks."""
    import viewsel_ros.learn.forest as forest_mod

    Fs = np.random.default_rng(3).standard_normal((9, 5, 4, 4)).astype(np.float32)
    rects, _ = rectangles(4)
    means = np.stack([Fs[:, :, r0:r1, c0:c1].astype(np.float64).mean(axis=(2, 3)) for r0, r1, c0, c1 in rects])
    brute = np.einsum("ric,rjc->rij", means, means)
    cells = np.ascontiguousarray(Fs.transpose(0, 2, 3, 1)).reshape(-1, 5)  # channels last, a row per cell
    np.testing.assert_allclose(forest_mod._rect_grams(cells, 4), brute, rtol=1e-5, atol=1e-5)
    monkeypatch.setattr(forest_mod, "_GRAM_BLOCK_BYTES", 1)  # one image per block
    np.testing.assert_allclose(forest_mod._rect_grams(cells, 4), brute, rtol=1e-5, atol=1e-5)


def test_rectangles_cover_the_grid() -> None:
    rects, iid = rectangles(7)
    assert rects.shape == (784, 4)
    assert len({tuple(r) for r in rects.tolist()}) == 784
    assert iid[0, 7] >= 0 and iid[3, 3] == -1


# ----------------------------------------------------------------------------- errors
def test_bad_training_input(data, monkeypatch) -> None:
    X, y, _, _ = data
    f = DiscriminativeForest(n_estimators=2)
    with pytest.raises(DataError, match="single class"):
        f.fit(X, np.full(len(y), "ok"))
    with pytest.raises(DataError, match="too few samples.*single trial"):
        f.fit(X[:5], np.array(["ok", "ok", "ok", "ok", "fail"]))
    with pytest.raises(DataError, match="60 feature maps but 59 labels"):
        f.fit(X, y[:-1])
    with pytest.raises(DataError, match="single image"):
        f.fit(X[0], y[:1])
    with pytest.raises(DataError, match="is not C x 7 x 7"):
        f.fit(X.reshape(60, -1)[:, :-1], y)
    with pytest.raises(DataError, match="grid"):
        DiscriminativeForest(grid_size=5).fit(X, y)
    Xn = X.copy()
    Xn[3, 0, 0, 0] = np.nan
    with pytest.raises(DataError, match="image 3 contains NaN"):
        f.fit(Xn, y)
    with pytest.raises(ConfigError, match="max_node_samples: must be an integer >= 4, got 3"):
        DiscriminativeForest(max_node_samples=3).fit(X, y)
    with pytest.raises(ConfigError, match="max_gram_mb: must be a positive number, got 0"):
        DiscriminativeForest(max_gram_mb=0).fit(X, y)
    with pytest.raises(ConfigError, match="n_estimators: must be an integer >= 1"):
        DiscriminativeForest(n_estimators=0).fit(X, y)
    with pytest.raises(ConfigError, match="node_folds"):
        DiscriminativeForest(node_folds=1).fit(X, y)
    with pytest.raises(ConfigError, match="ancestor_weight"):
        DiscriminativeForest(ancestor_weight=-1.0).fit(X, y)


def test_bad_prediction_input_and_arrays(forest, data) -> None:
    _, _, Xt, _ = data
    with pytest.raises(DataError, match="12 channels, the forest expects 24"):
        forest.predict(Xt[:, :12])
    with pytest.raises(DataError, match="unknown class 'maybe'"):
        forest.heatmap(Xt[0], "maybe")
    d = forest.to_arrays()
    with pytest.raises(BundleError, match=r"lacks the arrays \['coef'\]"):
        ForestRuntime.from_arrays({k: v for k, v in d.items() if k != "coef"})
    bad = dict(d)
    bad["left"] = d["left"].copy()
    bad["left"][d["split"] >= 0] = len(d["left"]) + 5
    with pytest.raises(BundleError, match="child or split index out of range"):
        DiscriminativeForest.from_arrays(bad)
    bad = dict(d, format=np.array("viewsel.svm/1"))
    with pytest.raises(BundleError, match="expected 'viewsel.forest/1'"):
        ForestRuntime.from_arrays(bad)
    bad = dict(d, rect=d["rect"].copy())
    bad["rect"][0] = [3, 3, 0, 1]
    with pytest.raises(BundleError, match="empty or outside"):
        ForestRuntime.from_arrays(bad)
    with pytest.raises(BundleError, match="param_"):
        DiscriminativeForest.from_arrays({k: v for k, v in d.items() if k != "param_C"})
    from sklearn.exceptions import NotFittedError

    with pytest.raises(NotFittedError):
        DiscriminativeForest().predict(Xt)
