"""Tests of viewsel_ros.vision.features with the real shipped ONNX model and real images."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import skimage.data

from viewsel_ros.vision.backbone import Backbone
from viewsel_ros.errors import ConfigError, ContractError, ImageError
from viewsel_ros.vision.features import (
    FEATURE_KINDS,
    FeatureCacheWarning,
    FeatureExtractor,
    pyramid_cells,
    pyramid_matrix,
    pyramid_pool,
)


@pytest.fixture(scope="module")
def backbone() -> Backbone:
    return Backbone(threads=2)


@pytest.fixture(scope="module")
def images() -> list[np.ndarray]:
    return [skimage.data.chelsea(), skimage.data.coffee(), skimage.data.astronaut()]


@pytest.fixture(scope="module")
def reference(backbone, images) -> dict[str, np.ndarray]:
    """The network outputs for ``images``, computed directly with the backbone."""
    batch = backbone.empty_batch(len(images))
    for i, img in enumerate(images):
        backbone.preprocess_into(img, batch[i])
    return backbone.run(batch)


def cache_files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*.npy") if not p.name.startswith("."))


# -- pyramid pooling on hand-made maps ------------------------------------------------------------

def test_pyramid_cells_on_7x7_overlap():
    cells = pyramid_cells(7)
    assert len(cells) == 14
    assert cells[0] == (0, 7, 0, 7)
    # 2x2: rows/cols 0..3 and 3..6 (end exclusive 4 and 7), the middle row/col is shared.
    assert cells[1:5] == [(0, 4, 0, 4), (0, 4, 3, 7), (3, 7, 0, 4), (3, 7, 3, 7)]
    # 3x3: 0..2, 2..4, 4..6.
    bounds = [(0, 3), (2, 5), (4, 7)]
    assert cells[5:] == [(y0, y1, x0, x1) for y0, y1 in bounds for x0, x1 in bounds]


def test_pyramid_pool_matches_hand_computation():
    rng = np.random.default_rng(0)
    fmap = rng.random((2, 5, 7, 7)).astype(np.float32)
    fmap[1, :, :, :] = np.arange(49, dtype=np.float32).reshape(7, 7)  # a ramp, same on every channel
    vec = pyramid_pool(fmap)
    assert vec.shape == (2, 5 * 14) and vec.dtype == np.float32
    blocks = vec.reshape(2, 14, 5)  # (image, cell, channel)
    np.testing.assert_allclose(blocks[:, 0], fmap.mean(axis=(2, 3)), rtol=1e-6)
    np.testing.assert_allclose(blocks[0, 2], fmap[0, :, 0:4, 3:7].mean(axis=(1, 2)), rtol=1e-6)
    np.testing.assert_allclose(blocks[0, 3], fmap[0, :, 3:7, 0:4].mean(axis=(1, 2)), rtol=1e-6)
    np.testing.assert_allclose(blocks[0, 9], fmap[0, :, 2:5, 2:5].mean(axis=(1, 2)), rtol=1e-6)
    np.testing.assert_allclose(blocks[0, 13], fmap[0, :, 4:7, 4:7].mean(axis=(1, 2)), rtol=1e-6)
    # On the ramp value(y, x) = 7y + x the mean of a cell is 7*mean(y) + mean(x).
    assert blocks[1, 0, 0] == pytest.approx(24.0)
    assert blocks[1, 1, 0] == pytest.approx(7 * 1.5 + 1.5)      # rows 0-3, cols 0-3
    assert blocks[1, 4, 0] == pytest.approx(7 * 4.5 + 4.5)      # rows 3-6, cols 3-6
    assert blocks[1, 7, 0] == pytest.approx(7 * 1.0 + 5.0)      # rows 0-2, cols 4-6
    # A single map gives a vector.
    np.testing.assert_array_equal(pyramid_pool(fmap[0]), vec[0])
    assert pyramid_matrix(7).sum(axis=0) == pytest.approx(np.ones(14))


def test_pyramid_l2_normalises_each_level_block():
    fmap = np.random.default_rng(1).random((3, 4, 7, 7)).astype(np.float32)
    vec = pyramid_pool(fmap, l2=True)
    for start, stop in ((0, 4), (4, 20), (20, 56)):
        np.testing.assert_allclose(np.linalg.norm(vec[:, start:stop], axis=1), 1.0, rtol=1e-5)


# -- extraction --------------------------------------------------------------------------------

def test_dims_and_kinds(backbone):
    fx = FeatureExtractor(backbone)
    assert fx.dims == {"pooled": 1280, "pyramid": 17920}
    assert FeatureExtractor(backbone, kinds=("pyramid",)).dims == {"pyramid": 17920}
    assert FEATURE_KINDS == ("pooled", "pyramid", "fmap")
    assert FeatureExtractor(backbone, kinds=("fmap",)).dims == {"fmap": 1280 * 7 * 7}
    with pytest.raises(ConfigError) as err:
        FeatureExtractor(backbone, kinds=("pooled", "gram"))
    assert "gram" in str(err.value) and "pyramid" in str(err.value)
    with pytest.raises(ConfigError, match="batch_size"):
        FeatureExtractor(backbone, batch_size=0)


def test_extract_matches_backbone_outputs(backbone, images, reference):
    fx = FeatureExtractor(backbone, batch_size=2)  # 3 images: batches of 2 and 1
    out = fx.extract(images)
    assert fx.forward_images_ == 3 and fx.cache_hits_ == 0
    assert out["pooled"].shape == (3, 1280) and out["pyramid"].shape == (3, 17920)
    assert out["pooled"].dtype == np.float32 and out["pyramid"].dtype == np.float32
    np.testing.assert_allclose(out["pooled"], reference["pooled"], atol=1e-4)
    np.testing.assert_allclose(out["pyramid"], pyramid_pool(reference["fmap"]), atol=1e-4)
    np.testing.assert_array_equal(out["pyramid"][:, :1280], out["pooled"])
    assert not np.allclose(out["pooled"][0], out["pooled"][1])


def test_fmap_kind_is_the_flattened_backbone_map(backbone, images, reference):
    out = FeatureExtractor(backbone, kinds=("fmap", "pooled")).extract(images)
    assert out["fmap"].shape == (3, 1280 * 49) and out["fmap"].dtype == np.float32
    np.testing.assert_allclose(out["fmap"], reference["fmap"].reshape(3, -1), atol=1e-4)
    np.testing.assert_allclose(out["fmap"].reshape(3, 1280, 49).mean(axis=2), out["pooled"], atol=1e-5)
    only = FeatureExtractor(backbone, kinds=("fmap",)).extract(images[:1])
    assert set(only) == {"fmap"}
    np.testing.assert_array_equal(only["fmap"][0], out["fmap"][0])


def test_extract_pooled_only_and_empty(backbone, images):
    fx = FeatureExtractor(backbone, kinds=("pooled",))
    out = fx.extract(images[:1])
    assert set(out) == {"pooled"} and out["pooled"].shape == (1, 1280)
    empty = fx.extract([])
    assert empty["pooled"].shape == (0, 1280)


def test_extract_with_pyramid_l2(backbone, images):
    out = FeatureExtractor(backbone, pyramid_l2=True).extract(images[:2])
    np.testing.assert_allclose(np.linalg.norm(out["pyramid"][:, 1280:1280 * 5], axis=1), 1.0, rtol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(out["pyramid"][:, :1280], axis=1), 1.0, rtol=1e-5)


def test_roi_crops_before_preprocessing(backbone, images):
    fx = FeatureExtractor(backbone)
    img = images[0]  # 300 x 451
    roi = (100, 20, 250, 200)
    with_roi = fx.extract([img], rois=[roi])
    cropped = fx.extract([img[20:220, 100:350].copy()])
    np.testing.assert_allclose(with_roi["pyramid"], cropped["pyramid"], atol=1e-5)
    whole = fx.extract([img], rois=[None])
    assert not np.allclose(whole["pooled"], with_roi["pooled"], atol=1e-2)


@pytest.mark.parametrize("roi", [(400, 0, 100, 100), (-1, 0, 10, 10), (0, 250, 10, 60), (0, 0, 0, 5)])
def test_roi_outside_image_is_named(backbone, images, roi):
    fx = FeatureExtractor(backbone)
    with pytest.raises(ConfigError) as err:
        fx.extract([images[1], images[0]], rois=[None, roi])
    text = str(err.value)
    assert "roi of images[1]" in text
    assert f"[{roi[0]}, {roi[1]}, {roi[2]}, {roi[3]}]" in text
    assert "451x300" in text
    assert fx.forward_images_ == 0  # validated before any CNN work


def test_bad_rois_and_images(backbone, images):
    fx = FeatureExtractor(backbone)
    with pytest.raises(ConfigError, match="four integers"):
        fx.extract([images[0]], rois=[(1.5, 0, 10, 10)])
    with pytest.raises(ConfigError, match="2 rois for 1 images"):
        fx.extract([images[0]], rois=[None, None])
    with pytest.raises(ImageError) as err:
        fx.extract([images[0], images[0][..., 0]])
    assert "images[1]" in str(err.value) and "uint8 (H, W, 3)" in str(err.value)


# -- cache -------------------------------------------------------------------------------------

def test_warm_cache_does_no_cnn_work(backbone, images, tmp_path):
    fx = FeatureExtractor(backbone, cache_dir=tmp_path)
    cold = fx.extract(images)
    assert fx.forward_images_ == 3
    files = cache_files(tmp_path)
    assert len(files) == 3
    assert all(f.parent.parent.name.startswith("efficientnet_lite0-") for f in files)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warm = fx.extract(images)
    assert fx.forward_images_ == 3 and fx.cache_hits_ == 3
    for kind in cold:
        np.testing.assert_array_equal(cold[kind], warm[kind])
    # A new extractor (e.g. a new process) on the same directory, other kinds / normalisation.
    fresh = FeatureExtractor(backbone, kinds=("pyramid",), cache_dir=tmp_path, pyramid_l2=True)
    again = fresh.extract(images[::-1])
    assert fresh.forward_images_ == 0 and fresh.cache_hits_ == 3
    np.testing.assert_allclose(again["pyramid"][2], pyramid_pool(
        reference_fmap(backbone, images[0]), l2=True), atol=1e-4)
    assert fx.cache_file(images[0]) in files


def reference_fmap(backbone: Backbone, image: np.ndarray) -> np.ndarray:
    return backbone.run(backbone.preprocess(image)[None])["fmap"][0]


def test_cache_key_depends_on_roi_and_content(backbone, images, tmp_path):
    fx = FeatureExtractor(backbone, cache_dir=tmp_path)
    img = images[0]
    keys = {fx.cache_file(img), fx.cache_file(img, (0, 0, 100, 100)), fx.cache_file(img, (1, 0, 100, 100))}
    changed = img.copy()
    changed[0, 0, 0] ^= 1
    keys.add(fx.cache_file(changed))
    assert len(keys) == 4
    fx.extract([img, img], rois=[None, (0, 0, 100, 100)])
    assert fx.forward_images_ == 2 and len(cache_files(tmp_path)) == 2
    fx.extract([img], rois=[(0, 0, 100, 100)])
    assert fx.forward_images_ == 2
    assert FeatureExtractor(backbone).cache_file(img) is None


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty", "wrong_shape"])
def test_corrupt_cache_entry_is_recomputed(backbone, images, tmp_path, damage):
    fx = FeatureExtractor(backbone, cache_dir=tmp_path)
    cold = fx.extract(images[:2])
    path = fx.cache_file(images[1])
    data = path.read_bytes()
    if damage == "garbage":
        path.write_bytes(b"not a .npy file at all")
    elif damage == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "empty":
        path.write_bytes(b"")
    else:
        with open(path, "wb") as fh:  # a valid .npy of the wrong shape
            np.save(fh, np.zeros((3, 7, 7), np.float32))
    with pytest.warns(FeatureCacheWarning) as record:
        again = fx.extract(images[:2])
    assert any(str(path) in str(w.message) and "recomputing" in str(w.message) for w in record)
    assert fx.forward_images_ == 3  # only the damaged entry went through the CNN again
    np.testing.assert_array_equal(again["pooled"][0], cold["pooled"][0])
    np.testing.assert_allclose(again["pyramid"], cold["pyramid"], atol=1e-4)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fx.extract(images[:2])  # the entry was rewritten and is valid now
    assert fx.forward_images_ == 3


def test_no_temp_files_left(backbone, images, tmp_path):
    fx = FeatureExtractor(backbone, cache_dir=tmp_path)
    fx.extract(images)
    assert not [p for p in tmp_path.rglob("*") if p.name.startswith(".tmp-")]


# -- many trials -------------------------------------------------------------------------------

def test_extract_many_batches_across_trials(backbone, images, tmp_path):
    trials = [images, images[::-1], [images[1], images[1], images[0]]]
    fx = FeatureExtractor(backbone, batch_size=4)
    out = fx.extract_many(trials)
    assert out["pooled"].shape == (3, 3, 1280) and out["pyramid"].shape == (3, 3, 17920)
    assert fx.forward_images_ == 9
    per_trial = [FeatureExtractor(backbone).extract(t) for t in trials]
    for t in range(3):
        np.testing.assert_allclose(out["pyramid"][t], per_trial[t]["pyramid"], atol=1e-4)
    # A generator of trials gives the same, and rois apply per view.
    rois = [None, (0, 0, 200, 200), None]
    gen = fx.extract_many((t for t in trials), rois=rois)
    listed = fx.extract_many(trials, rois=rois)
    np.testing.assert_array_equal(gen["pooled"], listed["pooled"])
    np.testing.assert_allclose(listed["pooled"][0, 1],
                               fx.extract([images[1][:200, :200].copy()])["pooled"][0], atol=1e-4)
    empty = fx.extract_many(iter([]))
    assert empty["pooled"].shape[0] == 0


def test_extract_many_uses_the_cache(backbone, images, tmp_path):
    fx = FeatureExtractor(backbone, cache_dir=tmp_path)
    cold = fx.extract_many([images, images])
    assert fx.forward_images_ == 6  # identical images in one call are not deduplicated
    warm = fx.extract_many([images, images])
    assert fx.forward_images_ == 6
    np.testing.assert_array_equal(cold["pyramid"], warm["pyramid"])


def test_extract_many_rejects_ragged_trials(backbone, images):
    fx = FeatureExtractor(backbone)
    with pytest.raises(ContractError) as err:
        fx.extract_many([images, images[:2]])
    assert "trial 1" in str(err.value) and "2 images" in str(err.value)
    with pytest.raises(ConfigError) as err:
        fx.extract_many([images], rois=[None, (0, 0, 5000, 10), None])
    assert "trial 0 view 1" in str(err.value) and "600x400" in str(err.value)
