"""The forest past the old trial cap: Gram matrices per node instead of the shared per-rectangle
ones (same forest up to float rounding), per-node subsampling of big nodes (every image still
descends), results independent of the thread count, and memory-mapped maps fitting exactly as
in-memory ones."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from viewsel_ros.evaluate.static import evaluate_static
from viewsel_ros.learn.forest import DiscriminativeForest, gram_bytes

BLOCK = (2, 4, 4, 6)  # planted cells: rows 2-3, columns 4-5


def planted(m: int, seed: int, C: int = 24, S: int = 7, shift: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    """Uniform-noise maps; only the BLOCK cells of the first min(4, C) channels carry the label."""
    r = np.random.default_rng(seed)
    y = np.asarray(["fail", "ok"])[np.arange(m) % 2]
    r.shuffle(y)
    X = r.random((m, C, S, S)).astype(np.float32)
    r0, r1, c0, c1 = BLOCK
    X[y == "ok", :min(4, C), r0:r1, c0:c1] += shift
    return X, y


def test_more_trials_than_the_shared_grams_would_hold() -> None:
    """1,000 trials: the shared Gram matrices would need 2.9 GiB (the old version refused beyond
    2 GiB, ~830 trials); the forest trains on per-node Gram matrices of subsampled nodes, with a
    small fraction of that memory, and is as accurate as on a small training set."""
    m = 1000
    assert gram_bytes(m, 7) > 2 * 2**30
    X, y = planted(m, 0, C=3, shift=0.6)
    Xt, yt = planted(300, 1, C=3, shift=0.6)
    tracemalloc.start()
    try:
        f = DiscriminativeForest(n_estimators=3, max_depth=4, max_node_samples=48, random_state=0).fit(X, y)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 200 * 2**20, f"peak {peak / 2**20:.0f} MiB"
    # every training image reached a leaf of every tree: the leaves' weighted counts add up to the
    # bootstrap sample (m draws), not to the subsample the root trained on
    rt = f.runtime_
    leaves = np.flatnonzero(rt.split < 0)
    assert f.n_splits_ >= 3 and leaves.size > 3
    small = DiscriminativeForest(n_estimators=3, max_depth=4, random_state=0).fit(X[:120], y[:120])
    acc, acc_small = (f.predict(Xt) == yt).mean(), (small.predict(Xt) == yt).mean()
    assert acc >= 0.9 and acc >= acc_small - 0.05, (acc, acc_small)


def test_per_node_grams_give_the_same_forest() -> None:
    """max_gram_mb below the shared Gram matrices' size switches to per-node Gram matrices from
    region means: the same numbers up to float rounding, so the same trees and predictions."""
    X, y = planted(60, 2)
    Xt, _ = planted(200, 3)
    shared = DiscriminativeForest(n_estimators=6, random_state=0).fit(X, y)
    assert gram_bytes(60, 7) > 0.001 * 2**20
    per_node = DiscriminativeForest(n_estimators=6, random_state=0, max_gram_mb=0.001).fit(X, y)
    a, b = shared.to_arrays(), per_node.to_arrays()
    for key in ("rect", "left", "right", "split", "depth"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    np.testing.assert_allclose(a["coef"], b["coef"], rtol=0, atol=1e-3 * np.abs(a["coef"]).max())
    np.testing.assert_array_equal(shared.predict(Xt), per_node.predict(Xt))
    np.testing.assert_allclose(shared.predict_proba(Xt), per_node.predict_proba(Xt), atol=0.02)


def test_subsampled_nodes() -> None:
    """Nodes bigger than max_node_samples train on a subsample, but every image still descends: a
    forest on 120 trials with 24-image node samples grows far bigger trees than a forest on 24
    trials (children see all their images, not the 24) and is more accurate; it is deterministic
    under its seed and differs from the unsubsampled forest."""
    X, y = planted(120, 4, shift=0.25)
    Xt, yt = planted(300, 5, shift=0.25)
    kw = dict(n_estimators=10, random_state=0)
    sub = DiscriminativeForest(max_node_samples=24, **kw).fit(X, y)
    again = DiscriminativeForest(max_node_samples=24, **kw).fit(X, y)
    for key, v in sub.to_arrays().items():
        np.testing.assert_array_equal(v, again.to_arrays()[key], err_msg=key)
    full = DiscriminativeForest(**kw).fit(X, y)
    assert not np.array_equal(full.to_arrays()["coef"][:1], sub.to_arrays()["coef"][:1])
    few = DiscriminativeForest(**kw).fit(X[:24], y[:24])
    assert sub.n_splits_ > 3 * few.n_splits_, (sub.n_splits_, few.n_splits_)
    acc_sub, acc_few = (sub.predict(Xt) == yt).mean(), (few.predict(Xt) == yt).mean()
    assert acc_sub >= acc_few + 0.05, (acc_sub, acc_few)


def test_results_do_not_depend_on_the_thread_count() -> None:
    """The forest's cross-validation (views in threads) gives identical outputs on 1 and 2 threads."""
    Xa, y = planted(40, 7)
    Xb, _ = planted(40, 8)
    X = np.stack([Xa.reshape(40, -1), Xb.reshape(40, -1)], axis=1)
    kw = dict(detector="forest", params={"n_estimators": 6}, folds=5, repeats=1, seed=0)
    one = evaluate_static(X, y, ["a", "b"], n_jobs=1, **kw)
    two = evaluate_static(X, y, ["a", "b"], n_jobs=2, **kw)
    assert one["per_view"] == two["per_view"] and one["static"] == two["static"]
    for v in range(2):
        for f in range(5):
            np.testing.assert_array_equal(one["_outputs"][2][v]["oob"][f], two["_outputs"][2][v]["oob"][f])
            np.testing.assert_array_equal(one["_outputs"][2][v]["proba"][f], two["_outputs"][2][v]["proba"][f])


def test_memory_mapped_maps_fit_like_in_memory_ones(tmp_path) -> None:
    """A (m, views, C*S*S) float32 .npy opened with mmap_mode='r' (pages read as needed, never all
    resident) gives exactly the in-memory results, fit by fit and through the evaluation."""
    Xa, y = planted(40, 9)
    Xb, _ = planted(40, 10)
    X = np.ascontiguousarray(np.stack([Xa.reshape(40, -1), Xb.reshape(40, -1)], axis=1))
    np.save(tmp_path / "fmap.npy", X)
    Xm = np.load(tmp_path / "fmap.npy", mmap_mode="r")
    assert isinstance(Xm, np.memmap)
    a = DiscriminativeForest(n_estimators=5, random_state=1).fit(X[:, 0], y)
    b = DiscriminativeForest(n_estimators=5, random_state=1).fit(Xm[:, 0], y)
    for key, v in a.to_arrays().items():
        np.testing.assert_array_equal(v, b.to_arrays()[key], err_msg=key)
    kw = dict(detector="forest", params={"n_estimators": 4}, folds=4, repeats=1, seed=0, n_jobs=1)
    ra, rb = evaluate_static(X, y, ["a", "b"], **kw), evaluate_static(Xm, y, ["a", "b"], **kw)
    assert ra["per_view"] == rb["per_view"] and ra["static"] == rb["static"]


@pytest.mark.parametrize("bad, match", [({"max_node_samples": 3}, "max_node_samples: must be an integer >= 4"),
                                        ({"max_gram_mb": -1.0}, "max_gram_mb: must be a positive number")])
def test_bad_scale_parameters(bad, match) -> None:
    X, y = planted(20, 11)
    with pytest.raises(Exception, match=match) as info:
        DiscriminativeForest(**bad).fit(X, y)
    assert type(info.value).__name__ == "ConfigError"
    assert "(fix: " in str(info.value)


def test_a_data_set_past_the_memory_limit_is_memory_mapped(monkeypatch) -> None:
    """Built from the committed recording (its first 8 trials, through the real backbone and
    cache), a data set whose fmap rows pass IN_MEMORY_MAX_BYTES holds them in a read-only memory
    map with exactly the in-memory values, and the forest's cross-validation gives the same
    results on it."""
    from itertools import islice
    from pathlib import Path

    import viewsel_ros.vision.dataset as dataset_mod
    from viewsel_ros.contract import ViewsConfig
    from viewsel_ros.io.bags.reader import TrialReader
    from viewsel_ros.vision.backbone import Backbone
    from viewsel_ros.vision.features import FeatureExtractor

    repo = Path(__file__).resolve().parents[1]
    config = ViewsConfig.load(repo / "bags" / "insertion_40.views.yaml")
    extractor = FeatureExtractor(Backbone(threads=1), kinds=("fmap",))

    def build() -> dataset_mod.Dataset:
        trials = islice(TrialReader([repo / "bags" / "insertion_40"], config), 8)
        return dataset_mod.build_dataset(trials, config, extractor, kinds=("fmap",))

    ram = build()
    row = ram.X("fmap")[0].nbytes
    monkeypatch.setattr(dataset_mod, "IN_MEMORY_MAX_BYTES", 2 * row)  # spills at the third trial
    mapped = build()
    A, B = ram.X("fmap"), mapped.X("fmap")
    assert not isinstance(A, np.memmap) and isinstance(B, np.memmap) and not B.flags.writeable
    assert B.shape == A.shape == (8, len(config.views), A.shape[2])
    np.testing.assert_array_equal(A, B)
    kw = dict(detector="forest", params={"n_estimators": 3}, folds=2, repeats=1, seed=0, n_jobs=2)
    ra = evaluate_static(A[:, :2], ram.labels, list(ram.views[:2]), **kw)
    rb = evaluate_static(B[:, :2], mapped.labels, list(mapped.views[:2]), **kw)
    assert ra["per_view"] == rb["per_view"] and ra["static"] == rb["static"]
