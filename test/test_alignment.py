"""Image alignment: known shifts are recovered to < 0.5 px, the crop is the common area, the stored
arrays align live images the same way, failures are reported per image with reasons."""

from __future__ import annotations

import io

import cv2
import numpy as np
import pytest
from skimage import data as skdata

from viewsel_ros.vision.alignment import (ALIGN_ARRAYS_FORMAT, ViewAlignment, _common_crop, fit_alignment,
                                          medoid_index, warp_crop)
from viewsel_ros.errors import BundleError, ConfigError, DataError, ImageError

SHIFTS = [(0.0, 0.0), (3.3, -2.7), (-5.1, 4.2), (7.75, 1.25), (-2.5, -6.0)]


def shifted(image: np.ndarray, tx: float, ty: float, angle_deg: float = 0.0) -> np.ndarray:
    """``image`` moved by (tx, ty) pixels (content appears tx to the right), optionally rotated."""
    H, W = image.shape[:2]
    M = cv2.getRotationMatrix2D((W / 2, H / 2), angle_deg, 1.0)
    M[:, 2] += (tx, ty)
    return cv2.warpAffine(image, M, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


@pytest.fixture(scope="module")
def camera() -> np.ndarray:
    g = skdata.camera()[::2, ::2]  # 256 x 256, a real photograph
    return np.ascontiguousarray(np.repeat(g[:, :, None], 3, axis=2))


@pytest.fixture(scope="module")
def astronaut() -> np.ndarray:
    return np.ascontiguousarray(skdata.astronaut()[::2, ::2])  # 256 x 256 RGB


@pytest.mark.parametrize("which", ["camera", "astronaut"])
def test_recovers_known_shifts(which: str, request) -> None:
    base = request.getfixturevalue(which)
    images = [shifted(base, tx, ty) for tx, ty in SHIFTS]
    res = fit_alignment(images, reference="first")
    assert res.ok.all(), res.summary()
    assert res.model.reference_index == 0
    for (tx, ty), r in zip(SHIFTS, res.images):
        # the warp maps reference pixels to image pixels: its translation is the image's shift
        assert abs(r.warp[0, 2] - tx) < 0.5 and abs(r.warp[1, 2] - ty) < 0.5, (tx, ty, r.warp)
        assert r.correlation > 0.95
    # crop = the intersection of the valid areas: x from ceil(max(-tx)) to floor(W - 1 - max(tx))
    x, y, w, h = res.model.crop
    assert (x, y) == (6, 7)
    assert (x + w - 1, y + h - 1) == (255 - 8, 255 - 5)
    # every aligned crop shows the reference crop's content (up to interpolation blur), unlike the raw crop
    ref = res.aligned[0].astype(np.float64)
    for im, a in zip(images[1:], res.aligned[1:]):
        assert a.shape == (h, w, 3)
        raw = im[y:y + h, x:x + w].astype(np.float64)
        assert np.abs(a - ref).mean() < 0.35 * np.abs(raw - ref).mean()


def test_translation_crop_does_not_depend_on_the_estimates_last_digits() -> None:
    # one true shift of (2.5, -6) px as OpenCV 4.6 (1/32 px interpolation inside ECC) and OpenCV 5 estimate
    # it: the crop bound that falls on a whole pixel must not flip between 6 and 7
    estimates = [(2.5, -6.0), (2.4876, -5.9904), (2.5012, -6.0001), (2.53, -6.03), (2.47, -5.97)]
    crops = {_common_crop([np.array([[1, 0, tx], [0, 1, ty]], np.float32)], (256, 256), "translation")
             for tx, ty in estimates}
    assert crops == {(0, 7, 253, 249)}


def test_medoid_reference_and_euclidean(astronaut) -> None:
    images = [shifted(astronaut, 2.0 * i - 4.0, 1.5 - i, angle_deg=0.6 * (i - 2)) for i in range(5)]
    assert medoid_index(images) == 2  # the middle of the spread
    res = fit_alignment(images, motion="euclidean")
    assert res.model.reference_index == 2 and res.ok.all(), res.summary()
    for i, r in enumerate(res.images):
        rot = np.degrees(np.arctan2(r.warp[1, 0], r.warp[0, 0]))
        assert abs(abs(rot) - abs(0.6 * (i - 2))) < 0.1
    x, y, w, h = res.model.crop
    assert 0 < w < 256 and 0 < h < 256


def test_stored_alignment_aligns_live_images(camera) -> None:
    images = [shifted(camera, tx, ty) for tx, ty in SHIFTS]
    res = fit_alignment(images, reference="first", max_shift=0.25)
    arrays = res.model.to_arrays()
    assert str(arrays["format"]) == ALIGN_ARRAYS_FORMAT
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    buf.seek(0)
    with np.load(buf, allow_pickle=False) as z:
        model = ViewAlignment.from_arrays({k: z[k] for k in z.files})
    live = model.align(shifted(camera, -4.4, 3.6))
    assert live.ok and live.reason == "" and live.coverage == 1.0
    assert abs(live.warp[0, 2] + 4.4) < 0.5 and abs(live.warp[1, 2] - 3.6) < 0.5
    assert live.image.shape == res.aligned[0].shape and live.image.flags["C_CONTIGUOUS"]
    x, y, w, h = model.crop
    raw = shifted(camera, -4.4, 3.6)[y:y + h, x:x + w].astype(float)
    assert np.abs(live.image - res.aligned[0].astype(float)).mean() < 0.35 * np.abs(raw - res.aligned[0]).mean()
    # a live image that moved further than any training image: aligned, but flagged
    far = model.align(shifted(camera, 45.0, 0.0))
    assert not far.ok and "covers" in far.reason and far.coverage < 0.9
    assert far.image.shape == live.image.shape
    strict = fit_alignment(images, reference="first").model  # default max_shift = 0.1 (25.6 px here)
    assert "exceeds max_shift" in strict.align(shifted(camera, 45.0, 0.0)).reason


def test_failures_are_reported_not_hidden(camera) -> None:
    images = [shifted(camera, tx, ty) for tx, ty in SHIFTS]
    noise = np.random.default_rng(0).integers(0, 256, camera.shape, dtype=np.uint8)
    flat = np.full_like(camera, 128)
    res = fit_alignment(images + [noise, flat], reference="first")
    assert res.ok.tolist() == [True] * 5 + [False, False]
    failed = {r.index: r.reason for r in res.failed}
    assert set(failed) == {5, 6}
    for reason in failed.values():
        assert "ECC did not converge" in reason or "below min_correlation" in reason
    assert "failed: image 5:" in res.summary() and "5/7 images aligned" in res.summary()
    # failed images keep the identity warp and do not shrink the common area
    np.testing.assert_array_equal(res.warps[5], np.eye(2, 3, dtype=np.float32))
    assert res.model.crop == fit_alignment(images, reference="first").model.crop
    assert len(res.aligned) == 7
    # a live image the reference does not match is flagged too
    live = res.model.align(noise)
    assert not live.ok and live.reason


def test_large_shift_is_a_failure(camera) -> None:
    res = fit_alignment([camera, shifted(camera, 12.0, 0.0)], reference="first", max_shift=0.02)
    assert not res.ok[1] and "exceeds max_shift" in res.failed[0].reason


def test_warp_crop_is_the_shifted_window(camera) -> None:
    warp = np.array([[1, 0, 5], [0, 1, -3]], dtype=np.float32)
    out = warp_crop(camera, warp, (10, 20, 30, 40))
    np.testing.assert_array_equal(out, camera[17:57, 15:45])


def test_bad_input() -> None:
    img = np.zeros((64, 64, 3), np.uint8)
    with pytest.raises(DataError, match="at least 2"):
        fit_alignment([img])
    with pytest.raises(DataError, match="image 1 is 32x64, image 0 is 64x64"):
        fit_alignment([img, np.zeros((64, 32, 3), np.uint8)])
    with pytest.raises(ImageError, match="expected a uint8"):
        fit_alignment([img, img.astype(np.float32)])
    with pytest.raises(ConfigError, match="unknown motion model 'affine'"):
        fit_alignment([img, img], motion="affine")
    with pytest.raises(DataError, match="reference must be"):
        fit_alignment([img, img], reference=7)
    model = ViewAlignment(np.zeros((64, 64), np.uint8), (0, 0, 64, 64))
    with pytest.raises(ImageError, match="is 80x60, the view's alignment reference is 64x64"):
        model.align(np.zeros((60, 80, 3), np.uint8))
    with pytest.raises(ConfigError, match="empty or outside"):
        ViewAlignment(np.zeros((64, 64), np.uint8), (10, 10, 60, 10))
    d = model.to_arrays()
    with pytest.raises(BundleError, match=r"lacks the arrays \['crop'\]"):
        ViewAlignment.from_arrays({k: v for k, v in d.items() if k != "crop"})
    with pytest.raises(BundleError, match="unknown motion model"):
        ViewAlignment.from_arrays(dict(d, motion=np.array("homography")))
