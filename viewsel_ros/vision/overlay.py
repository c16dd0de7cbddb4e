"""Heat maps on image pixels: a cell grid spread over the pixels the network saw, coloured and
blended over the image, and written as PNG (paper Fig. 4).

The forest computes the paper's heat map on its cell grid
(:meth:`viewsel_ros.runtime.forest.ForestRuntime.heatmap`: per cell, the sum over every tree of the
class probabilities of the path patches covering it). Here that grid is put onto the image:

* :func:`upsample` spreads the S x S cells over the pixels the network saw, ``box`` = ``(x, y, w, h)``
  (for the backbone's centre square: :func:`backbone_box`); pixels outside the box get 0 (no patch
  covers them). ``"nearest"`` keeps the exact definition (a pixel's weight is its cell's weight);
  ``"linear"`` smooths it for display.
* :func:`overlay` colours the map (``cv2.applyColorMap``, scaled to ``[0, vmax]``, default the map's
  maximum) and blends it over the image inside the box (``cv2.addWeighted``); outside the box the
  image is left as it is.
* :func:`write_png` writes the RGB result as a PNG.

This is image-level code (numpy and OpenCV), below the runtime: the verifier's model draws its
``heatmap`` topic with it, and the galleries (:mod:`viewsel_ros.viz.heatmaps`) draw many trials.
If the forest was trained on aligned images (:mod:`viewsel_ros.vision.alignment`), the heat map belongs to
the aligned crop: overlay it on ``ViewAlignment.align(image).image``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from viewsel_ros.errors import ConfigError, DataError, ImageError
from viewsel_ros.fsutil import atomic_write, png_bytes

__all__ = ["COLORMAPS", "backbone_box", "overlay", "upsample", "write_png"]

#: Colour maps by name (OpenCV's).
COLORMAPS = {"jet": cv2.COLORMAP_JET, "inferno": cv2.COLORMAP_INFERNO, "viridis": cv2.COLORMAP_VIRIDIS,
             "turbo": cv2.COLORMAP_TURBO, "hot": cv2.COLORMAP_HOT}
_INTERP = {"nearest": cv2.INTER_NEAREST, "linear": cv2.INTER_LINEAR}


def backbone_box(backbone: Any, height: int, width: int) -> tuple[int, int, int, int]:
    """The ``(x, y, w, h)`` pixel box the backbone's feature map covers in an image of this size.

    Args:
        backbone: a :class:`viewsel_ros.vision.backbone.Backbone` (anything with ``crop_box(h, w) -> (y0, x0, side)``).
        height, width: image size.
    """
    y0, x0, side = backbone.crop_box(int(height), int(width))
    return int(x0), int(y0), int(side), int(side)


def _check_box(box: Sequence[int] | None, shape: tuple[int, int], where: str) -> tuple[int, int, int, int]:
    H, W = shape
    if box is None:
        return 0, 0, W, H
    try:
        x, y, w, h = (int(v) for v in box)
    except (TypeError, ValueError):
        raise ConfigError(where, f"box must be four integers (x, y, w, h), got {box!r}",
                          "pass the pixel box the feature map covers, e.g. backbone_box(...)") from None
    if w < 1 or h < 1 or x < 0 or y < 0 or x + w > W or y + h > H:
        raise ConfigError(where, f"box (x, y, w, h) = ({x}, {y}, {w}, {h}) is not inside the {W}x{H} image",
                          "compute the box for this image's size")
    return x, y, w, h


def _check_cells(cells: Any, where: str) -> np.ndarray:
    try:
        A = np.asarray(cells, dtype=np.float32)
    except (TypeError, ValueError):
        raise DataError(where, "the heat map is not numeric", "pass forest.heatmap(fmap)") from None
    if A.ndim != 2 or A.shape[0] < 1 or A.shape[1] < 1:
        raise DataError(where, f"the heat map must be 2-D (rows, cols), got shape {A.shape}",
                        "pass the heat map of one image")
    if not np.isfinite(A).all():
        raise DataError(where, "the heat map contains NaN or infinity", "recompute it")
    return A


def upsample(cells: Any, image_shape: Sequence[int], box: Sequence[int] | None = None,
             interpolation: str = "nearest") -> np.ndarray:
    """A cell-grid heat map spread over the image's pixels.

    Args:
        cells: (S, S) (or any (r, c)) cell weights.
        image_shape: (H, W) or (H, W, 3) of the target image.
        box: ``(x, y, w, h)`` pixel box the grid covers (None: the whole image).
        interpolation: ``"nearest"`` (exact cell weights) or ``"linear"`` (smooth).

    Returns:
        (H, W) float32; 0 outside the box.

    Raises:
        DataError: the map is not a finite 2-D array.
        ConfigError: bad box or interpolation.
    """
    A = _check_cells(cells, "heat map")
    if interpolation not in _INTERP:
        raise ConfigError("heat map interpolation", f"unknown interpolation {interpolation!r}",
                          f"one of {sorted(_INTERP)}")
    H, W = int(image_shape[0]), int(image_shape[1])
    x, y, w, h = _check_box(box, (H, W), "heat map box")
    out = np.zeros((H, W), dtype=np.float32)
    if interpolation == "nearest":
        # pixel -> cell by integer arithmetic, so cell borders fall exactly at i * w / S
        rows = (np.arange(h) * A.shape[0]) // h
        cols = (np.arange(w) * A.shape[1]) // w
        out[y:y + h, x:x + w] = A[rows[:, None], cols[None, :]]
    else:
        out[y:y + h, x:x + w] = cv2.resize(A, (w, h), interpolation=cv2.INTER_LINEAR)
    return out


def overlay(image: np.ndarray, heat: Any, *, box: Sequence[int] | None = None, alpha: float = 0.5,
            colormap: str = "jet", vmax: float | None = None, interpolation: str = "nearest") -> np.ndarray:
    """The heat map coloured and blended over the image.

    Args:
        image: (H, W, 3) uint8 RGB (the image the features came from).
        heat: a cell grid (upsampled into ``box`` first) or an (H, W) pixel map.
        box: ``(x, y, w, h)`` box the grid covers (cells only; None: the whole image).
        alpha: weight of the colours (0: the image only, 1: the colours only).
        colormap: a name of :data:`COLORMAPS`.
        vmax: the weight shown as the top colour (None: the map's maximum; pass one value for all
            images of a gallery to compare them).
        interpolation: for cell grids, ``"nearest"`` or ``"linear"``.

    Returns:
        (H, W, 3) uint8 RGB, C-contiguous.

    Raises:
        ImageError: not a uint8 RGB image.
        DataError: the map is not finite 2-D, or a pixel map of another size.
        ConfigError: bad box, alpha, colormap, vmax or interpolation.
    """
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        desc = (f"a {image.dtype} array of shape {image.shape}" if isinstance(image, np.ndarray)
                else type(image).__name__)
        raise ImageError("heat map overlay", f"expected a uint8 (H, W, 3) RGB image, got {desc}",
                         "pass the image the features were computed from")
    if colormap not in COLORMAPS:
        raise ConfigError("heat map colormap", f"unknown colormap {colormap!r}", f"one of {sorted(COLORMAPS)}")
    if not 0.0 <= float(alpha) <= 1.0:
        raise ConfigError("heat map alpha", f"must be in [0, 1], got {alpha!r}", "use 0.5")
    H, W = image.shape[:2]
    A = _check_cells(heat, "heat map")
    if A.shape == (H, W):
        if box is not None:
            raise ConfigError("heat map box", "a box is only for cell grids, the map already has the image's size",
                              "pass box=None")
        pix, (x, y, w, h) = A, (0, 0, W, H)
    else:
        if A.shape[0] > H or A.shape[1] > W:
            raise DataError("heat map", f"a {A.shape[1]}x{A.shape[0]} map does not fit the {W}x{H} image",
                            "pass the cell grid or a map of the image's size")
        x, y, w, h = _check_box(box, (H, W), "heat map box")
        pix = upsample(A, (H, W), (x, y, w, h), interpolation)
    top = float(pix.max()) if vmax is None else float(vmax)
    if not np.isfinite(top) or top < 0:
        raise ConfigError("heat map vmax", f"must be a finite number >= 0, got {vmax!r}", "use None (the maximum)")
    scaled = np.clip(pix / top, 0.0, 1.0) if top > 0 else np.zeros_like(pix)
    colours = cv2.applyColorMap(np.round(scaled * 255).astype(np.uint8), COLORMAPS[colormap])
    colours = cv2.cvtColor(colours, cv2.COLOR_BGR2RGB)
    out = np.ascontiguousarray(image).copy()
    region = out[y:y + h, x:x + w]
    out[y:y + h, x:x + w] = cv2.addWeighted(region, 1.0 - float(alpha), colours[y:y + h, x:x + w], float(alpha), 0.0)
    return out


def write_png(path: str | os.PathLike[str], rgb: np.ndarray) -> Path:
    """Write an RGB image as PNG (parent directories are created).

    Raises:
        ImageError: not a uint8 RGB image.
        ConfigError: the file cannot be written.
    """
    if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ImageError(str(path), "expected a uint8 (H, W, 3) RGB image", "pass overlay(...)'s result")
    p = Path(path)
    try:
        atomic_write(p, png_bytes(rgb, where=str(p)))
    except OSError as exc:
        raise ConfigError(str(p), f"cannot write the PNG: {exc.strerror or exc}", "choose a writable --out directory") \
            from None
    return p
