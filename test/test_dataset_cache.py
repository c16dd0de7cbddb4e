"""The feature cache keyed by the bag's message bytes: a warm load decodes no image.

Real bags (ContractWriter / rosbags), the real ONNX backbone, the product's own load path
(``training.load_dataset``: lazy TrialReader -> FeatureExtractor -> build_dataset). Decodes are
counted by the product's own counters: ``Dataset.decoded_images`` and the reader's ``stats["decoded"]``
(every decode goes through ``EncodedImage.decode``, which feeds both).
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from viewsel_ros.contract import ViewsConfig
from viewsel_ros.errors import ConfigError
from viewsel_ros.io.bags import ContractWriter, TrialReader
from viewsel_ros.io.encoded_image import EncodedImage, encoded_size
from viewsel_ros.io.images import encode_compressed
from viewsel_ros.training import LoadOptions, load_dataset
from viewsel_ros.vision.features import FeatureCacheWarning

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bagfactory import views_config  # noqa: E402

TRIALS = 4
H, W = 60, 80


def _images(seed: int, config: ViewsConfig, h: int = H, w: int = W) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    # smooth random images (JPEG keeps them recognisable), one per view
    return {n: cv2.resize(rng.integers(0, 256, (6, 8, 3), dtype=np.uint8), (w, h), interpolation=cv2.INTER_LINEAR)
            for n in config.names}


def _write(path: Path, config: ViewsConfig, fmt: str = "rgb8", change: tuple[int, str] | None = None,
           sizes: dict[tuple[int, str], tuple[int, int]] | None = None) -> dict[str, dict[str, np.ndarray]]:
    """TRIALS trials; ``change=(trial, view)`` changes one byte of that image; ``sizes`` gives some images
    another (h, w)."""
    out = {}
    with ContractWriter(path, config, image_format=fmt) as w:
        for t in range(TRIALS):
            imgs = _images(t, config)
            for (tt, view), (h, wd) in (sizes or {}).items():
                if tt == t:
                    imgs[view] = cv2.resize(imgs[view], (wd, h), interpolation=cv2.INTER_LINEAR)
            if change is not None and change[0] == t:
                imgs[change[1]] = imgs[change[1]].copy()
                imgs[change[1]][H // 2, W // 2, 1] ^= 128  # one byte of the message, inside the CNN's crop
            w.write_trial(f"t{t}", imgs, "success" if t % 2 else "failure")
            out[f"t{t}"] = imgs
    return out


def _load(bag: Path, views: Path, cache: Path | None):
    loaded = load_dataset(LoadOptions(bags=[bag], views=views, cache_dir=cache, kinds=("pooled",)))
    return loaded, loaded.dataset


@pytest.fixture()
def rig(tmp_path):
    config = views_config(3)
    config.save(tmp_path / "views.yaml")
    return config, tmp_path


@pytest.mark.parametrize("fmt", ["rgb8", "jpeg", "png", "bgr8"])
def test_a_warm_load_decodes_no_image_and_gives_the_same_data(rig, fmt):
    config, base = rig
    _write(base / "bag", config, fmt)
    cold_l, cold = _load(base / "bag", base / "views.yaml", base / "cache")
    n = TRIALS * len(config.names)
    assert cold.decoded_images == n and cold_l.extractor.forward_images_ == n
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no cache warning on a valid cache
        warm_l, warm = _load(base / "bag", base / "views.yaml", base / "cache")
    assert warm.decoded_images == 0 and warm_l.extractor.forward_images_ == 0 and warm_l.extractor.cache_hits_ == n
    np.testing.assert_array_equal(warm.X("pooled"), cold.X("pooled"))
    assert warm.fingerprint == cold.fingerprint and warm.image_sizes == cold.image_sizes == {
        v: (W, H) for v in config.names}
    for v in config.names:  # the report's thumbnails came from the thumbnail cache
        assert len(warm.examples[v]) == len(cold.examples[v]) == 3
        for a, b in zip(warm.examples[v], cold.examples[v]):
            np.testing.assert_array_equal(a, b)
    # the fingerprint does not depend on the cache: the same keys without one
    _, nocache = _load(base / "bag", base / "views.yaml", None)
    assert nocache.fingerprint == cold.fingerprint and nocache.decoded_images == n
    np.testing.assert_allclose(nocache.X("pooled"), cold.X("pooled"), atol=1e-5)


def test_the_reader_counts_its_decodes(rig):
    config, base = rig
    _write(base / "bag", config)
    _load(base / "bag", base / "views.yaml", base / "cache")
    reader = TrialReader([base / "bag"], config, lazy=lambda view, image: True)
    trials = list(reader)
    assert reader.stats["decoded"] == 0 and all(isinstance(i, EncodedImage) for t in trials for i in t.images.values())
    first = trials[0].images["view_00"]
    assert first.shape == (H, W, 3) and not first.decoded
    pixels = first.decode()
    assert reader.stats["decoded"] == 1 and first.decoded and pixels.flags.writeable and pixels.base is None
    first.decode()  # kept: not decoded again
    assert reader.stats["decoded"] == 1
    eager = TrialReader([base / "bag"], config)
    again = list(eager)
    assert eager.stats["decoded"] == TRIALS * 3
    np.testing.assert_array_equal(again[0].images["view_00"], pixels)


def test_one_changed_message_byte_misses_only_that_image(rig):
    config, base = rig
    _write(base / "bag", config)
    _, cold = _load(base / "bag", base / "views.yaml", base / "cache")
    _write(base / "bag2", config, change=(2, "view_01"))
    loaded, ds = _load(base / "bag2", base / "views.yaml", base / "cache")
    assert ds.decoded_images == 1 and loaded.extractor.forward_images_ == 1
    assert ds.fingerprint != cold.fingerprint
    X, Xc = ds.X("pooled"), cold.X("pooled")
    assert not np.array_equal(X[2, 1], Xc[2, 1])
    mask = np.ones(X.shape[:2], bool)
    mask[2, 1] = False
    np.testing.assert_array_equal(X[mask], Xc[mask])


def test_a_changed_roi_misses_that_view_only(rig):
    config, base = rig
    _write(base / "bag", config)
    _load(base / "bag", base / "views.yaml", base / "cache")
    d = config.to_dict()
    d["views"][1]["roi"] = [10, 5, 40, 30]
    ViewsConfig.from_dict(d).save(base / "roi.yaml")
    loaded, ds = _load(base / "bag", base / "roi.yaml", base / "cache")
    assert ds.decoded_images == TRIALS and loaded.extractor.forward_images_ == TRIALS
    loaded, ds = _load(base / "bag", base / "roi.yaml", base / "cache")
    assert ds.decoded_images == 0 and loaded.extractor.forward_images_ == 0


def test_resized_images_are_keyed_with_the_views_size(rig):
    config, base = rig
    sizes = {(1, "view_00"): (90, 120), (3, "view_00"): (30, 40)}
    _write(base / "bag", config, sizes=sizes)
    cold_l, cold = _load(base / "bag", base / "views.yaml", base / "cache")
    assert any("differs from the view's first image" in w for w in cold_l.warnings)
    warm_l, warm = _load(base / "bag", base / "views.yaml", base / "cache")
    assert warm.decoded_images == 0 and warm_l.extractor.forward_images_ == 0
    np.testing.assert_array_equal(warm.X("pooled"), cold.X("pooled"))
    assert warm_l.warnings == cold_l.warnings  # the size policy is told without decoding too
    # the resized image's features are those of the eager path (decode, resize_to, extract)
    _, eager = _load(base / "bag", base / "views.yaml", None)
    np.testing.assert_allclose(eager.X("pooled"), cold.X("pooled"), atol=1e-5)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "pickled"])
def test_a_corrupt_entry_warns_and_decodes_that_image_again(rig, damage):
    config, base = rig
    _write(base / "bag", config)
    loaded, cold = _load(base / "bag", base / "views.yaml", base / "cache")
    trial = next(iter(TrialReader([base / "bag"], config, lazy=lambda v, i: True)))
    path = loaded.extractor.cache_file(trial.images["view_02"])
    assert path.is_file() and path.suffix == ".npy"
    if damage == "garbage":
        path.write_bytes(b"\x93NUMPY garbage")
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[:100])
    else:  # an object array: np.load(allow_pickle=False) refuses it
        with open(path, "wb") as fh:
            np.save(fh, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.warns(FeatureCacheWarning, match="unreadable.*recomputing"):
        again_l, again = _load(base / "bag", base / "views.yaml", base / "cache")
    assert again.decoded_images == 1 and again_l.extractor.forward_images_ == 1
    np.testing.assert_allclose(again.X("pooled"), cold.X("pooled"), atol=1e-6)
    _, fixed = _load(base / "bag", base / "views.yaml", base / "cache")
    assert fixed.decoded_images == 0


def test_encoded_sizes_from_headers_match_the_decoder():
    rng = np.random.default_rng(1)
    for h, w in [(1, 1), (37, 53), (480, 640), (1080, 1920)]:
        rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        for fmt in ("jpeg", "png"):
            f, data = encode_compressed(rgb, fmt)
            assert encoded_size(f, data) == (h, w) == cv2.imdecode(data, cv2.IMREAD_COLOR).shape[:2]
    f, data = encode_compressed(rng.integers(0, 256, (20, 30, 3), dtype=np.uint8), "jpeg")
    raw = bytes(data)
    exif = b"\xff\xe1" + (2 + 6 + 8).to_bytes(2, "big") + b"Exif\x00\x00" + b"II*\x00\x08\x00\x00\x00"
    assert encoded_size(f, raw[:2] + exif + raw[2:]) is None  # OpenCV may rotate it: decode to know
    assert encoded_size(f, raw[:40]) is None and encoded_size("jpeg", b"") is None
    assert encoded_size("png", raw) is None  # a format that does not fit the data


def test_a_roi_outside_the_image_names_the_view_before_any_decoding(rig):
    config, base = rig
    _write(base / "bag", config)
    d = config.to_dict()
    d["views"][1]["roi"] = [70, 50, 20, 20]
    ViewsConfig.from_dict(d).save(base / "bad.yaml")
    with pytest.raises(ConfigError) as err:
        _load(base / "bag", base / "bad.yaml", base / "cache")
    assert err.value.one_line() == (
        "roi of view 'view_01': roi [x, y, w, h] = [70, 50, 20, 20] is not inside the 80x60 image (width x height) "
        "(fix: make the roi satisfy 0 <= x, 0 <= y, w >= 1, h >= 1, x + w <= 80, y + h <= 60)")


def test_another_backbone_file_misses(rig, tmp_path):
    """The same network with one more (unknown, ignored) protobuf field: another sha256, so other keys."""
    from viewsel_ros.vision.backbone import BACKBONES, Backbone, locate_model_file
    from viewsel_ros.vision.features import FeatureExtractor

    config, base = rig
    _write(base / "bag", config)
    loaded, _ = _load(base / "bag", base / "views.yaml", base / "cache")
    other = tmp_path / "other.onnx"
    other.write_bytes(locate_model_file(BACKBONES["efficientnet_lite0"]).read_bytes() + bytes([0xC2, 0x3E, 3]) + b"abc")
    backbone = Backbone(verify=False, path=other)
    assert backbone.sha256 != loaded.backbone.sha256
    trial = next(iter(TrialReader([base / "bag"], config, lazy=lambda v, i: True)))
    image = trial.images["view_00"]
    fx = FeatureExtractor(backbone, kinds=("pooled",), cache_dir=base / "cache")
    assert loaded.extractor.cached(image) and not fx.cached(image)
    fx.extract([image])
    assert fx.forward_images_ == 1 and image.decoded and fx.cached(image)
