"""Textures of the MuJoCo scenes, as RGB images and as in-memory PNG assets of a model.

Procedural (numpy: wood grain, tiles, stripes, checks, speckle) and scikit-image's bundled
CC0 photographs (``brick``, ``grass``, ``gravel``); nothing is fetched. Every random choice comes
from the ``numpy`` generator passed in, so a seeded scene gets the same textures every time.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from viewsel_ros.errors import ConfigError
from viewsel_ros.fsutil import png_bytes


def _smooth_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Value noise in [0, 1]: a ``cells``×``cells`` random grid upsampled with cubic interpolation."""
    grid = rng.random((cells + 3, cells + 3)).astype(np.float32)
    big = cv2.resize(grid, (size + 3 * size // cells, size + 3 * size // cells), interpolation=cv2.INTER_CUBIC)
    off = size // cells
    out = big[off:off + size, off:off + size]
    return (out - out.min()) / max(float(out.max() - out.min()), 1e-6)


def _tint(grey: np.ndarray, dark: Sequence[int], light: Sequence[int]) -> np.ndarray:
    g = np.clip(grey, 0.0, 1.0)[..., None]
    return (np.asarray(dark, np.float32) * (1 - g) + np.asarray(light, np.float32) * g).astype(np.uint8)


def wood_texture(rng: np.random.Generator, dark: Sequence[int], light: Sequence[int], size: int = 256) -> np.ndarray:
    """Wood grain: stretched sinusoidal rings disturbed by value noise (RGB uint8)."""
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    warp = _smooth_noise(rng, size, 3) * 1.2 + _smooth_noise(rng, size, 12) * 0.12
    rings = 0.5 + 0.5 * np.sin((x * 14.0 + warp * 2.0) * 2 * math.pi)
    streaks = cv2.resize(rng.random((size, 24)).astype(np.float32), (size, size), interpolation=cv2.INTER_LINEAR)
    fine = _smooth_noise(rng, size, 64)
    grey = 0.45 * rings ** 2 + 0.25 * streaks.T + 0.15 * fine + 0.15 * _smooth_noise(rng, size, 6)
    return _tint(grey, dark, light)


def tile_texture(rng: np.random.Generator, a: Sequence[int], b: Sequence[int], size: int = 256,
                 tiles: int = 4, grout: Sequence[int] = (70, 70, 70)) -> np.ndarray:
    """Square tiles of two colours with grout lines and speckle (RGB uint8)."""
    y, x = np.mgrid[0:size, 0:size] * tiles // size
    img = np.where(((x + y) % 2 == 0)[..., None], np.asarray(a, np.uint8), np.asarray(b, np.uint8)).astype(np.float32)
    img *= (0.85 + 0.3 * _smooth_noise(rng, size, 32))[..., None]
    line = size // tiles
    yy, xx = np.mgrid[0:size, 0:size]
    mask = ((yy % line) < 3) | ((xx % line) < 3)
    img[mask] = grout
    return np.clip(img, 0, 255).astype(np.uint8)


def stripe_texture(rng: np.random.Generator, a: Sequence[int], b: Sequence[int], size: int = 128,
                   period: int = 16) -> np.ndarray:
    """Diagonal stripes of two colours (RGB uint8)."""
    y, x = np.mgrid[0:size, 0:size]
    mask = ((x + y) // (period // 2)) % 2 == 0
    img = np.where(mask[..., None], np.asarray(a, np.uint8), np.asarray(b, np.uint8))
    return np.ascontiguousarray(img.astype(np.uint8))


def dots_texture(rng: np.random.Generator, base: Sequence[int], dot: Sequence[int], size: int = 128) -> np.ndarray:
    """Random discs of one colour on another (RGB uint8)."""
    img = np.empty((size, size, 3), np.uint8)
    img[:] = np.asarray(base, np.uint8)
    for _ in range(40):
        c = (int(rng.integers(0, size)), int(rng.integers(0, size)))
        cv2.circle(img, c, int(rng.integers(3, 10)), tuple(int(v) for v in dot), -1)
    return img


def speckle_texture(rng: np.random.Generator, dark: Sequence[int], light: Sequence[int], size: int = 256) -> np.ndarray:
    """Carpet/concrete-like speckle: fine and coarse value noise (RGB uint8)."""
    grey = 0.6 * rng.random((size, size)).astype(np.float32) + 0.4 * _smooth_noise(rng, size, 8)
    grey = cv2.GaussianBlur(grey, (3, 3), 0)
    return _tint(grey, dark, light)


def photo_texture(name: str, dark: Sequence[int], light: Sequence[int], size: int = 256) -> np.ndarray:
    """One of scikit-image's bundled CC0 texture photographs (``brick``, ``grass``, ``gravel``), tinted.

    Raises:
        ConfigError: an unknown name, or scikit-image (or its bundled file) is missing.
    """
    if name not in ("brick", "grass", "gravel"):
        raise ConfigError("texture", f"unknown photo texture {name!r}", "use brick, grass or gravel")
    try:
        from skimage import data as skdata

        grey = np.asarray(getattr(skdata, name)(), np.float32)
    except Exception as exc:  # noqa: BLE001 - ImportError, or a missing bundled file
        raise ConfigError("texture", f"cannot load scikit-image's {name!r} texture: {exc}",
                          "pip install scikit-image (requirements/test.txt)") from None
    if grey.ndim == 3:
        grey = grey.mean(axis=2)
    grey = cv2.resize(grey, (size, size), interpolation=cv2.INTER_AREA) / 255.0
    return _tint(grey, dark, light)


def texture_assets(textures: Mapping[str, np.ndarray]) -> tuple[str, dict[str, bytes]]:
    """``<texture>`` XML lines and the in-memory PNG assets for ``{name: RGB image}``."""
    lines, assets = [], {}
    for name, img in textures.items():
        assets[f"{name}.png"] = png_bytes(img)
        lines.append(f'<texture name="{name}" type="2d" file="{name}.png"/>')
    return "\n".join(lines), assets
