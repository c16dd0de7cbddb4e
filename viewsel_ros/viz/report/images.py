"""Example images as the page embeds them: thumbnails shrunk to :data:`MAX_THUMB`, as PNG ``data:`` URIs."""

from __future__ import annotations

import base64
from typing import Any

import numpy as np

from viewsel_ros.errors import ImageError
from viewsel_ros.fsutil import png_bytes

#: thumbnails larger than this (longest side, pixels) are shrunk before embedding
MAX_THUMB = 160


def thumb_array(img: Any, where: str) -> np.ndarray:
    """An RGB (or grey) uint8 image as it is embedded: (h, w) grey or (h, w, 3) RGB, shrunk to
    :data:`MAX_THUMB` pixels (longest side)."""
    import cv2

    arr = np.asarray(img)
    if arr.dtype != np.uint8 or not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] in (1, 3, 4))) \
            or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ImageError(where, f"example image must be uint8 (H, W, 3) RGB, got {arr.dtype} {arr.shape}",
                         "pass Dataset.examples (RGB uint8 thumbnails)")
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if arr.ndim == 3 and arr.shape[2] == 4:
        arr = arr[:, :, :3]
    h, w = arr.shape[:2]
    s = MAX_THUMB / max(h, w)
    if s < 1:
        arr = cv2.resize(arr, (max(1, round(w * s)), max(1, round(h * s))), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(arr)


def png_uri(arr: np.ndarray, where: str) -> str:
    """A (h, w) grey or (h, w, 3) RGB uint8 array as a PNG data URI."""
    return "data:image/png;base64," + base64.b64encode(png_bytes(arr, where=where)).decode("ascii")


def thumb_uri(img: Any, where: str) -> str:
    """An RGB (or grey) uint8 image as a PNG data URI, shrunk to :data:`MAX_THUMB` pixels."""
    return png_uri(thumb_array(img, where), where)
