"""Automatic intensity-based registration of a view's images (paper section IV-A, forest input).

The paper aligned the images of every view pixel-wise before the fine-grained forest (small
differences in inverse kinematics and servoing move the camera between trials) and cropped them
to the intersection of their overlapping areas. Here:

* :func:`fit_alignment` registers every training image of one view to a reference image of that
  view (the *medoid* by default: the image with the smallest summed distance to all others on
  64-pixel thumbnails, so the crop loses least on average; or ``"first"``, or an index) with
  OpenCV's ECC maximisation (:func:`cv2.findTransformECC`, motion ``"translation"`` or
  ``"euclidean"``), coarse to fine on an image pyramid (``levels``), and crops every image to the
  largest axis-aligned rectangle inside the intersection of all warped images' valid areas (for a
  translation: where every registered image's source lies at least 0.1 px inside it, so that the
  crop does not depend on the estimates' last digits, which differ between OpenCV versions).
* When it does not fit: ECC registers whole images by intensity, so it needs the scene to look the
  same from trial to trial apart from the camera's small moves (the paper's setting). Where the
  scene's appearance changes between trials (the simulated rig ``bags/insertion_40`` randomises
  materials, light and clutter per trial) most images fail to register and are reported as such;
  ``bench/bench_forest.py --align`` measures it (there the forest is better on raw images).
* Failures are reported per image, never hidden: an image whose ECC raises (did not converge),
  whose correlation is below ``min_correlation`` or whose shift exceeds ``max_shift`` (a fraction of
  the image size) is listed in :attr:`AlignmentResult.failed` with the reason; it is kept with the
  identity warp (cropped like the others) and does not shrink the common area.
* :class:`ViewAlignment` is what a model bundle stores (:meth:`ViewAlignment.to_arrays`: the
  grayscale reference, the motion model, the crop, the ECC settings; plain arrays) and applies to a
  live image the same way (:meth:`ViewAlignment.align`: register to the stored reference, warp,
  crop; an :class:`AlignedImage` says whether that worked and how much of the crop the live image
  covered).

Warps follow OpenCV's convention: ``warp`` (2 x 3, float32) maps reference pixel coordinates to
input image coordinates, ``aligned = cv2.warpAffine(image, warp, ..., WARP_INVERSE_MAP)``; for a
translation its last column is the image's offset from the reference (an image shifted right by
3 px has ``warp[0, 2] = 3``).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from viewsel_ros.errors import BundleError, ConfigError, DataError, ImageError

__all__ = [
    "ALIGN_ARRAYS_FORMAT",
    "MOTIONS",
    "AlignedImage",
    "AlignmentResult",
    "ImageAlignment",
    "ViewAlignment",
    "fit_alignment",
    "medoid_index",
    "warp_crop",
]

#: ``format`` entry of :meth:`ViewAlignment.to_arrays`.
ALIGN_ARRAYS_FORMAT = "viewsel.align/1"
#: Supported motion models.
MOTIONS = {"translation": cv2.MOTION_TRANSLATION, "euclidean": cv2.MOTION_EUCLIDEAN}


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True)
class ImageAlignment:
    """How one image registered to the reference.

    Attributes:
        index: position of the image in the input list.
        ok: registration converged and passed the checks.
        warp: (2, 3) float32 warp (identity when not ok).
        correlation: ECC correlation coefficient reached (NaN when ECC raised).
        reason: why it failed ("" when ok).
    """

    index: int
    ok: bool
    warp: np.ndarray
    correlation: float
    reason: str = ""


@dataclass
class AlignmentResult:
    """Outcome of :func:`fit_alignment` for one view.

    Attributes:
        model: the :class:`ViewAlignment` to store and apply to live images.
        images: one :class:`ImageAlignment` per input image, in order.
        aligned: the warped, cropped RGB images, in order (failed ones with the identity warp).
    """

    model: ViewAlignment
    images: list[ImageAlignment]
    aligned: list[np.ndarray] = field(repr=False)

    @property
    def ok(self) -> np.ndarray:
        """(m,) bool: which images registered."""
        return np.array([r.ok for r in self.images], dtype=bool)

    @property
    def failed(self) -> list[ImageAlignment]:
        """The images that did not register, with reasons."""
        return [r for r in self.images if not r.ok]

    @property
    def warps(self) -> np.ndarray:
        """(m, 2, 3) float32 warps."""
        return np.stack([r.warp for r in self.images])

    def summary(self) -> str:
        """One line: how many registered, the crop, and every failure with its reason."""
        x, y, w, h = self.model.crop
        H, W = self.model.image_shape
        text = (f"{int(self.ok.sum())}/{len(self.images)} images aligned to image {self.model.reference_index} "
                f"({self.model.motion}); common area {w}x{h} at ({x}, {y}) of {W}x{H}")
        if self.failed:
            text += "; failed: " + "; ".join(f"image {r.index}: {r.reason}" for r in self.failed)
        return text


@dataclass(frozen=True)
class AlignedImage:
    """A live image aligned with a stored :class:`ViewAlignment`.

    Attributes:
        image: (h, w, 3) uint8 RGB, the crop (always produced; pixels the live image does not
            cover are filled by replicating its border).
        ok: registration converged, passed the checks, and the image covers at least
            ``min_coverage`` of the crop.
        warp: (2, 3) float32 warp used (identity if registration failed).
        correlation: ECC correlation (NaN when ECC raised).
        coverage: fraction of the crop's pixels that lie inside the live image.
        reason: why ``ok`` is False ("" when ok).
    """

    image: np.ndarray
    ok: bool
    warp: np.ndarray
    correlation: float
    coverage: float
    reason: str = ""


# ----------------------------------------------------------------------------- helpers
def _check_rgb(image: Any, where: str) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        desc = (f"a {image.dtype} array of shape {image.shape}" if isinstance(image, np.ndarray)
                else type(image).__name__)
        raise ImageError(where, f"expected a uint8 (H, W, 3) RGB image, got {desc}",
                         "decode images with viewsel_ros.io.images first")
    if image.shape[0] < 8 or image.shape[1] < 8:
        raise ImageError(where, f"image is too small to register ({image.shape[1]}x{image.shape[0]})",
                         "use images of at least 8x8 pixels")
    return image


def _gray(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)


def medoid_index(images: Sequence[np.ndarray], side: int = 64) -> int:
    """Index of the medoid image: smallest summed squared distance to all others on thumbnails.

    Args:
        images: uint8 (H, W, 3) RGB images of one size.
        side: long side of the thumbnails.

    Returns:
        The index (ties: the first).
    """
    H, W = images[0].shape[:2]
    s = side / max(H, W)
    size = (max(1, round(W * s)), max(1, round(H * s)))
    T = np.stack([cv2.resize(_gray(im), size, interpolation=cv2.INTER_AREA).astype(np.float32).ravel()
                  for im in images])
    sq = np.einsum("ij,ij->i", T, T)
    D = sq[:, None] + sq[None, :] - 2.0 * (T @ T.T)
    return int(np.argmin(D.sum(axis=1)))


def _identity() -> np.ndarray:
    return np.eye(2, 3, dtype=np.float32)


def _ecc(ref_pyr: list[np.ndarray], img: np.ndarray, motion: str, iterations: int, eps: float,
         gauss: int) -> tuple[np.ndarray, float]:
    """Coarse-to-fine ECC of a grayscale image against a reference pyramid (finest first).

    Raises:
        cv2.error: ECC did not converge at some level.
    """
    pyr = [img.astype(np.float32)]
    for _ in range(len(ref_pyr) - 1):
        pyr.append(cv2.pyrDown(pyr[-1]))
    warp = _identity()
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, int(iterations), float(eps))
    cc = float("nan")
    for lv in range(len(ref_pyr) - 1, -1, -1):
        cc, warp = cv2.findTransformECC(ref_pyr[lv], pyr[lv], warp, MOTIONS[motion], crit, None, int(gauss))
        if lv:
            warp = warp.copy()
            warp[:, 2] *= 2.0
    return warp.astype(np.float32), float(cc)


def _ref_pyramid(ref: np.ndarray, levels: int) -> list[np.ndarray]:
    pyr = [ref.astype(np.float32)]
    for _ in range(levels - 1):
        if min(pyr[-1].shape) < 32:
            break
        pyr.append(cv2.pyrDown(pyr[-1]))
    return pyr


def _check_warp(warp: np.ndarray, shape: tuple[int, int], max_shift: float, max_rotation_deg: float) -> str:
    H, W = shape
    tx, ty = float(warp[0, 2]), float(warp[1, 2])
    lim = max_shift * max(H, W)
    if not np.isfinite(warp).all():
        return "the warp is not finite"
    if abs(tx) > lim or abs(ty) > lim:
        return (f"shift ({tx:+.1f}, {ty:+.1f}) px exceeds max_shift = {max_shift:g} of the image size "
                f"({lim:.0f} px)")
    rot = float(np.degrees(np.arctan2(warp[1, 0], warp[0, 0])))
    if abs(rot) > max_rotation_deg:
        return f"rotation {rot:+.1f} deg exceeds max_rotation_deg = {max_rotation_deg:g}"
    return ""


def _valid_mask(warp: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Reference pixels whose bilinear source lies inside the image (eroded by one pixel)."""
    H, W = shape
    ones = np.full((H, W), 255, dtype=np.uint8)
    m = cv2.warpAffine(ones, warp, (W, H), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                       borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return cv2.erode(m, np.ones((3, 3), np.uint8)) > 0


def _largest_rectangle(mask: np.ndarray) -> tuple[int, int, int, int]:
    """Largest axis-aligned all-True rectangle ``(x, y, w, h)`` of a boolean mask (histogram method)."""
    H, W = mask.shape
    heights = np.zeros(W + 1, dtype=np.int64)
    best = (0, 0, 0, 0)
    best_area = 0
    for r in range(H):
        heights[:W] = np.where(mask[r], heights[:W] + 1, 0)
        stack: list[int] = []
        for c in range(W + 1):
            h = heights[c]
            while stack and heights[stack[-1]] >= h:
                ht = int(heights[stack.pop()])
                left = stack[-1] + 1 if stack else 0
                area = ht * (c - left)
                if area > best_area:
                    best_area, best = area, (left, r - ht + 1, c - left, ht)
            stack.append(c)
    return best


#: How far inside an image (px) the source of every crop pixel must lie, for each *estimated* warp.
#: ECC's translations are estimates, good to about 1/32 px on OpenCV 4.6 (Ubuntu 24.04's python3-opencv:
#: its warpAffine, which ECC uses internally, snaps sub-pixel positions to a 1/32 px grid even on float
#: images) and to about 0.003 px on OpenCV 5 (exact float interpolation). A crop bound computed from the
#: raw estimate flips by a whole pixel whenever the true bound is a whole number (an image shifted by
#: exactly 6 px comes out as 5.990 on one and 6.0001 on the other: ceil gives 6 or 7). The margin puts
#: the decision well outside that noise on both (3x OpenCV 4.6's worst error seen, and small against the
#: 0.5 px registration accuracy) and keeps pixels whose source may lie just outside the image out of the
#: crop.
_CROP_MARGIN_PX = 0.1


def _common_crop(warps: Sequence[np.ndarray], shape: tuple[int, int], motion: str) -> tuple[int, int, int, int]:
    """``(x, y, w, h)``: the largest rectangle inside the reference and every warped image's valid area.

    ``warps`` are the registered images' estimated warps (not the reference's identity, which is
    exact: the reference covers the whole image).
    """
    H, W = shape
    if motion == "translation":
        m = _CROP_MARGIN_PX
        tx = np.array([float(w[0, 2]) for w in warps], dtype=np.float64)
        ty = np.array([float(w[1, 2]) for w in warps], dtype=np.float64)
        # reference pixel x is valid for image i when m <= x + tx_i <= W - 1 - m (and for the reference
        # when 0 <= x <= W - 1)
        x0 = int(np.ceil(np.max(m - tx, initial=0.0)))
        x1 = int(np.floor(np.min(W - 1 - m - tx, initial=W - 1.0)))
        y0 = int(np.ceil(np.max(m - ty, initial=0.0)))
        y1 = int(np.floor(np.min(H - 1 - m - ty, initial=H - 1.0)))
        return x0, y0, max(0, x1 - x0 + 1), max(0, y1 - y0 + 1)
    mask = _valid_mask(_identity(), shape)  # the reference's own (eroded) area, as for every image
    for w in warps:
        mask &= _valid_mask(w, shape)
    # the largest rectangle on a coarse grid (a coarse cell counts only when all its pixels are valid)
    f = max(1, int(np.ceil(max(H, W) / 160)))
    Hc, Wc = H // f, W // f
    coarse = mask[:Hc * f, :Wc * f].reshape(Hc, f, Wc, f).all(axis=(1, 3))
    x, y, w, h = _largest_rectangle(coarse)
    return x * f, y * f, w * f, h * f


def warp_crop(image: np.ndarray, warp: np.ndarray, crop: Sequence[int]) -> np.ndarray:
    """Warp an image into reference coordinates and cut the crop.

    Args:
        image: (H, W, 3) uint8 RGB.
        warp: (2, 3) warp (reference -> image coordinates, OpenCV ECC convention).
        crop: ``(x, y, w, h)`` in reference coordinates.

    Returns:
        (h, w, 3) uint8 RGB, C-contiguous; pixels outside the image replicate its border.
    """
    x, y, w, h = (int(v) for v in crop)
    # shift the warp so that output pixel (0, 0) is reference pixel (x, y): only the crop is computed
    M = np.asarray(warp, dtype=np.float64).copy()
    M[:, 2] += M[:, :2] @ np.array([x, y], dtype=np.float64)
    out = cv2.warpAffine(np.ascontiguousarray(image), M, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                         borderMode=cv2.BORDER_REPLICATE)
    return np.ascontiguousarray(out)


def _coverage(warp: np.ndarray, crop: Sequence[int], shape: tuple[int, int]) -> float:
    """Fraction of the crop's pixels whose source lies inside the image."""
    x, y, w, h = (int(v) for v in crop)
    H, W = shape
    ys, xs = np.mgrid[y:y + h:max(1, h // 64), x:x + w:max(1, w // 64)]
    sx = warp[0, 0] * xs + warp[0, 1] * ys + warp[0, 2]
    sy = warp[1, 0] * xs + warp[1, 1] * ys + warp[1, 2]
    inside = (sx >= -1e-6) & (sx <= W - 1 + 1e-6) & (sy >= -1e-6) & (sy <= H - 1 + 1e-6)
    return float(inside.mean())


def _cv_reason(exc: Exception) -> str:
    """``ECC did not converge (<OpenCV's message>)`` without OpenCV's source path and function."""
    text = " ".join(str(exc).split())
    m = re.search(r"error: \(-?\d+:([^)]*)\)\s*(.*?)(?: in function '.*')?$", text)
    msg = (m.group(2) or m.group(1)).strip() if m else text
    return f"ECC did not converge: {msg}"


# ----------------------------------------------------------------------------- the stored model
class ViewAlignment:
    """One view's stored alignment: reference, motion model, crop and ECC settings (plain arrays).

    Args:
        reference: (H, W) uint8 grayscale reference image.
        crop: ``(x, y, w, h)`` common area in reference coordinates.
        motion: ``"translation"`` or ``"euclidean"``.
        reference_index: which training image is the reference (information only).
        levels, iterations, eps, gauss_size, min_correlation, max_shift, max_rotation_deg,
        min_coverage: see :func:`fit_alignment`.

    Raises:
        ConfigError: invalid settings.
    """

    def __init__(self, reference: np.ndarray, crop: Sequence[int], motion: str = "translation", *,
                 reference_index: int = 0, levels: int = 3, iterations: int = 100, eps: float = 1e-5,
                 gauss_size: int = 5, min_correlation: float = 0.5, max_shift: float = 0.1,
                 max_rotation_deg: float = 10.0, min_coverage: float = 0.9) -> None:
        _check_settings(motion, levels, iterations, eps, gauss_size, min_correlation, max_shift, max_rotation_deg,
                        min_coverage)
        ref = np.asarray(reference)
        if ref.dtype != np.uint8 or ref.ndim != 2:
            raise ConfigError("alignment reference", f"must be a (H, W) uint8 grayscale image, got {ref.dtype} "
                              f"{ref.shape}", "pass cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)")
        self.reference = np.ascontiguousarray(ref)
        self.crop = tuple(int(v) for v in crop)
        H, W = ref.shape
        x, y, w, h = self.crop
        if w < 1 or h < 1 or x < 0 or y < 0 or x + w > W or y + h > H:
            raise ConfigError("alignment crop", f"crop (x, y, w, h) = {self.crop} is empty or outside the "
                              f"{W}x{H} reference", "the images have no common area: check the view's recordings")
        self.motion = str(motion)
        self.reference_index = int(reference_index)
        self.levels = int(levels)
        self.iterations = int(iterations)
        self.eps = float(eps)
        self.gauss_size = int(gauss_size)
        self.min_correlation = float(min_correlation)
        self.max_shift = float(max_shift)
        self.max_rotation_deg = float(max_rotation_deg)
        self.min_coverage = float(min_coverage)
        self._pyr = _ref_pyramid(self.reference, self.levels)

    @property
    def image_shape(self) -> tuple[int, int]:
        """(H, W) of the images this alignment applies to."""
        return (int(self.reference.shape[0]), int(self.reference.shape[1]))

    def register(self, image: np.ndarray) -> ImageAlignment:
        """Register one RGB image to the reference (no warping).

        Raises:
            ImageError: not a uint8 RGB image of the reference's size.
        """
        return self._register(image, 0)

    def _register(self, image: np.ndarray, index: int) -> ImageAlignment:
        img = _check_rgb(image, f"image {index}")
        if img.shape[:2] != self.image_shape:
            H, W = self.image_shape
            raise ImageError(f"image {index}", f"is {img.shape[1]}x{img.shape[0]}, the view's alignment reference "
                             f"is {W}x{H}", "record the view at the resolution it was trained with")
        try:
            warp, cc = _ecc(self._pyr, _gray(img), self.motion, self.iterations, self.eps, self.gauss_size)
        except cv2.error as exc:
            return ImageAlignment(index, False, _identity(), float("nan"), _cv_reason(exc))
        if not cc >= self.min_correlation:
            return ImageAlignment(index, False, _identity(), cc,
                                  f"correlation {cc:.3f} is below min_correlation = {self.min_correlation:g}")
        why = _check_warp(warp, self.image_shape, self.max_shift, self.max_rotation_deg)
        if why:
            return ImageAlignment(index, False, _identity(), cc, why)
        return ImageAlignment(index, True, warp, cc, "")

    def align(self, image: np.ndarray) -> AlignedImage:
        """Register a live image to the stored reference, warp it and cut the stored crop.

        Never hides a failure: when registration fails the crop is cut with the identity warp and
        ``ok`` is False with the reason; when the live image covers less than ``min_coverage`` of
        the crop, ``ok`` is False too.

        Raises:
            ImageError: not a uint8 RGB image of the reference's size.
        """
        r = self._register(image, 0)
        cov = _coverage(r.warp, self.crop, self.image_shape)
        out = warp_crop(image, r.warp, self.crop)
        reason = r.reason
        ok = r.ok
        if ok and cov < self.min_coverage:
            ok = False
            reason = (f"the image covers {100 * cov:.0f} % of the common area (min_coverage = "
                      f"{100 * self.min_coverage:.0f} %): it moved further than any training image")
        return AlignedImage(out, ok, r.warp, r.correlation, cov, reason)

    # -- plain arrays
    _KEYS = ("format", "reference", "crop", "motion", "reference_index", "levels", "iterations", "eps", "gauss_size",
             "min_correlation", "max_shift", "max_rotation_deg", "min_coverage")

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The alignment as plain arrays (``viewsel.align/1``; no object dtype)."""
        return {
            "format": np.array(ALIGN_ARRAYS_FORMAT), "reference": self.reference.copy(),
            "crop": np.asarray(self.crop, dtype=np.int32), "motion": np.array(self.motion),
            "reference_index": np.array(self.reference_index, dtype=np.int64),
            "levels": np.array(self.levels, dtype=np.int64), "iterations": np.array(self.iterations, dtype=np.int64),
            "eps": np.array(self.eps), "gauss_size": np.array(self.gauss_size, dtype=np.int64),
            "min_correlation": np.array(self.min_correlation), "max_shift": np.array(self.max_shift),
            "max_rotation_deg": np.array(self.max_rotation_deg), "min_coverage": np.array(self.min_coverage),
        }

    @classmethod
    def from_arrays(cls, d: Mapping[str, np.ndarray], where: str = "alignment") -> ViewAlignment:
        """Rebuild from :meth:`to_arrays` output.

        Raises:
            BundleError: arrays missing or inconsistent.
        """
        fix = "retrain with `viewsel train`"
        missing = [k for k in cls._KEYS if k not in d]
        if missing:
            raise BundleError(where, f"lacks the arrays {missing}", fix)
        if str(np.asarray(d["format"])) != ALIGN_ARRAYS_FORMAT:
            raise BundleError(where, f"has format {str(np.asarray(d['format']))!r}, expected {ALIGN_ARRAYS_FORMAT!r}",
                              fix)
        crop = np.asarray(d["crop"])
        if crop.shape != (4,) or crop.dtype.kind not in "iu":
            raise BundleError(where, f"crop must be 4 integers, got {crop.dtype} {crop.shape}", fix)
        try:
            return cls(np.asarray(d["reference"]), crop.tolist(), str(np.asarray(d["motion"])),
                       reference_index=int(np.asarray(d["reference_index"])), levels=int(np.asarray(d["levels"])),
                       iterations=int(np.asarray(d["iterations"])), eps=float(np.asarray(d["eps"])),
                       gauss_size=int(np.asarray(d["gauss_size"])),
                       min_correlation=float(np.asarray(d["min_correlation"])),
                       max_shift=float(np.asarray(d["max_shift"])),
                       max_rotation_deg=float(np.asarray(d["max_rotation_deg"])),
                       min_coverage=float(np.asarray(d["min_coverage"])))
        except ConfigError as exc:
            raise BundleError(where, f"{exc.where}: {exc.problem}", fix) from None

    def __repr__(self) -> str:
        H, W = self.image_shape
        return f"ViewAlignment({self.motion}, {W}x{H}, crop={self.crop}, reference_index={self.reference_index})"


def _check_settings(motion: str, levels: int, iterations: int, eps: float, gauss_size: int, min_correlation: float,
                    max_shift: float, max_rotation_deg: float, min_coverage: float) -> None:
    if motion not in MOTIONS:
        raise ConfigError("alignment motion", f"unknown motion model {motion!r}", f"one of {sorted(MOTIONS)}")
    for name, v, lo in (("levels", levels, 1), ("iterations", iterations, 1)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise ConfigError(f"alignment {name}", f"must be an integer >= {lo}, got {v!r}", "use the defaults")
    if isinstance(gauss_size, bool) or not isinstance(gauss_size, (int, np.integer)) or gauss_size < 1 \
            or gauss_size % 2 == 0:
        raise ConfigError("alignment gauss_size", f"must be an odd integer >= 1, got {gauss_size!r}", "use 5")
    if not float(eps) > 0:
        raise ConfigError("alignment eps", f"must be > 0, got {eps!r}", "use 1e-5")
    if not -1.0 <= float(min_correlation) <= 1.0:
        raise ConfigError("alignment min_correlation", f"must be in [-1, 1], got {min_correlation!r}", "use 0.5")
    if not 0 < float(max_shift) <= 1.0:
        raise ConfigError("alignment max_shift", f"must be in (0, 1], got {max_shift!r}", "use 0.1")
    if not 0 <= float(max_rotation_deg) <= 180:
        raise ConfigError("alignment max_rotation_deg", f"must be in [0, 180], got {max_rotation_deg!r}", "use 10")
    if not 0 <= float(min_coverage) <= 1:
        raise ConfigError("alignment min_coverage", f"must be in [0, 1], got {min_coverage!r}", "use 0.9")


# ----------------------------------------------------------------------------- training
def fit_alignment(images: Sequence[np.ndarray], *, motion: str = "translation", reference: str | int = "medoid",
                  levels: int = 3, iterations: int = 100, eps: float = 1e-5, gauss_size: int = 5,
                  min_correlation: float = 0.5, max_shift: float = 0.1, max_rotation_deg: float = 10.0,
                  min_coverage: float = 0.9) -> AlignmentResult:
    """Register one view's images to a reference and crop them to their common area.

    Args:
        images: the view's uint8 (H, W, 3) RGB images (all the same size), e.g. one per trial.
        motion: ``"translation"`` (2 parameters) or ``"euclidean"`` (translation + rotation).
        reference: ``"medoid"`` (see module doc), ``"first"``, or an image index.
        levels: image pyramid levels of the coarse-to-fine ECC (1: full resolution only).
        iterations, eps: ECC stopping rule per level (at most ``iterations`` steps, or a correlation
            increment below ``eps``).
        gauss_size: ECC's Gaussian pre-blur (odd).
        min_correlation: an image whose final ECC correlation is lower failed.
        max_shift: an image shifted by more than this fraction of the image's long side failed (the
            default 0.1 is 32 px at 320x240: servoing and IK errors move a fixed camera a few pixels;
            a larger "registration" usually locked onto objects that moved, not onto the scene).
        max_rotation_deg: an image rotated by more (euclidean) failed.
        min_coverage: what a live image must cover of the crop for :meth:`ViewAlignment.align` to be ok.

    Returns:
        An :class:`AlignmentResult` (``model`` to store, per-image results, the aligned crops).

    Raises:
        DataError: fewer than 2 images, images of different sizes, a bad reference, or no common area.
        ImageError: an image is not uint8 RGB.
        ConfigError: invalid settings.
    """
    _check_settings(motion, levels, iterations, eps, gauss_size, min_correlation, max_shift, max_rotation_deg,
                    min_coverage)
    where = "alignment"
    imgs = [_check_rgb(im, f"image {i}") for i, im in enumerate(images)]
    if len(imgs) < 2:
        raise DataError(where, f"got {len(imgs)} image(s); aligning needs at least 2", "pass one image per trial")
    shape = imgs[0].shape[:2]
    for i, im in enumerate(imgs):
        if im.shape[:2] != shape:
            raise DataError(where, f"image {i} is {im.shape[1]}x{im.shape[0]}, image 0 is {shape[1]}x{shape[0]}",
                            "record every trial of a view at one resolution")
    if reference == "medoid":
        ref_i = medoid_index(imgs)
    elif reference == "first":
        ref_i = 0
    elif isinstance(reference, (int, np.integer)) and not isinstance(reference, bool) and 0 <= reference < len(imgs):
        ref_i = int(reference)
    else:
        raise DataError(where, f"reference must be 'medoid', 'first' or an index in 0..{len(imgs) - 1}, "
                        f"got {reference!r}", "use reference='medoid'")
    ref = _gray(imgs[ref_i])
    H, W = shape
    provisional = ViewAlignment(ref, (0, 0, W, H), motion, reference_index=ref_i, levels=levels,
                                iterations=iterations, eps=eps, gauss_size=gauss_size,
                                min_correlation=min_correlation, max_shift=max_shift,
                                max_rotation_deg=max_rotation_deg, min_coverage=min_coverage)
    results = []
    for i, im in enumerate(imgs):
        if i == ref_i:
            results.append(ImageAlignment(i, True, _identity(), 1.0, ""))
        else:
            results.append(provisional._register(im, i))
    crop = _common_crop([r.warp for r in results if r.ok and r.index != ref_i], shape, motion)
    if crop[2] < 1 or crop[3] < 1:
        raise DataError(where, "the registered images have no common area", "check the view's recordings")
    model = ViewAlignment(ref, crop, motion, reference_index=ref_i, levels=levels, iterations=iterations, eps=eps,
                          gauss_size=gauss_size, min_correlation=min_correlation, max_shift=max_shift,
                          max_rotation_deg=max_rotation_deg, min_coverage=min_coverage)
    aligned = [warp_crop(im, r.warp, crop) for im, r in zip(imgs, results)]
    return AlignmentResult(model=model, images=results, aligned=aligned)
