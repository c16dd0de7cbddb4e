"""Synthetic camera turns: a training image as a camera turned about its optical centre would see it.

A camera turned by a rotation ``R`` about its optical centre sees the scene moved by the homography
``H = K R K⁻¹`` (``K`` the pinhole intrinsics; exact for a pure rotation, whatever the depth of the
scene). The novelty scorer (:mod:`viewsel_ros.runtime.novelty`) uses such images as a faithful model
of a bumped camera: per view, every training image is turned by :data:`DEFAULT_TURNS` seeded random
rotations of 5–10° (:data:`TURN_RANGE_DEG`) about random axes and run through the same feature
extraction as the verifier's, and the scorer learns the feature directions a turn moves and the
rig's own trial-to-trial variation does not.

The recordings carry no intrinsics, so ``K`` comes from a nominal vertical field of view
(:data:`DEFAULT_FOVY_DEG`, the simulated rig's 50°; ``fovy_deg`` to change it) with the principal
point at the image centre. What is outside the image after a turn is filled by reflecting the
image at its border (``cv2.BORDER_REFLECT_101``: no black wedge a real turned camera never shows).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from viewsel_ros.errors import ConfigError

__all__ = ["DEFAULT_FOVY_DEG", "DEFAULT_TURNS", "TURN_RANGE_DEG", "intrinsics", "random_turns", "rotation",
           "turn_homography", "turn_image", "turned_features"]

#: Nominal vertical field of view (degrees) when the recording has no intrinsics: the simulated rig's.
DEFAULT_FOVY_DEG = 50.0
#: Synthetic turns per training image.
DEFAULT_TURNS = 4
#: Angle range of a synthetic turn (degrees): the issue's bumped camera.
TURN_RANGE_DEG = (5.0, 10.0)


def rotation(axis: Sequence[float], angle_deg: float) -> np.ndarray:
    """The 3×3 rotation by ``angle_deg`` about ``axis`` (any non-zero 3-vector; Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64)
    norm = float(np.linalg.norm(a))
    if a.shape != (3,) or not np.isfinite(a).all() or norm == 0.0:
        raise ConfigError("camera turn", f"axis must be a non-zero 3-vector, got {axis!r}", "pass e.g. (0, 1, 0)")
    a = a / norm
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    t = math.radians(float(angle_deg))
    return np.eye(3) + math.sin(t) * k + (1.0 - math.cos(t)) * (k @ k)


def intrinsics(width: int, height: int, fovy_deg: float = DEFAULT_FOVY_DEG) -> np.ndarray:
    """Pinhole ``K`` of a ``width`` × ``height`` image with vertical field of view ``fovy_deg``,
    square pixels, the principal point at the centre."""
    if not 1.0 <= float(fovy_deg) < 180.0 or width < 1 or height < 1:
        raise ConfigError("camera turn", f"needs a field of view in [1, 180) degrees and a positive size, got "
                          f"{fovy_deg!r} and {width}x{height}",
                          f"use the camera's vertical field of view (default {DEFAULT_FOVY_DEG})")
    f = 0.5 * height / math.tan(math.radians(float(fovy_deg)) / 2.0)
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def turn_homography(width: int, height: int, rot: np.ndarray, fovy_deg: float = DEFAULT_FOVY_DEG) -> np.ndarray:
    """``K R K⁻¹``: where a pixel moves when the camera turns by ``rot`` about its optical centre."""
    K = intrinsics(width, height, fovy_deg)
    return K @ np.asarray(rot, dtype=np.float64) @ np.linalg.inv(K)


def random_turns(rng: np.random.Generator, count: int,
                 angle_range: tuple[float, float] = TURN_RANGE_DEG) -> list[np.ndarray]:
    """``count`` rotations about uniformly random axes by angles uniform in ``angle_range`` (degrees)."""
    out = []
    for _ in range(int(count)):
        axis = rng.normal(size=3)
        while not np.linalg.norm(axis) > 1e-9:
            axis = rng.normal(size=3)
        out.append(rotation(axis, float(rng.uniform(*angle_range))))
    return out


def turn_image(image: np.ndarray, rot: np.ndarray, fovy_deg: float = DEFAULT_FOVY_DEG) -> np.ndarray:
    """``image`` (H, W, 3) as the camera turned by ``rot`` would see it (borders reflected)."""
    import cv2

    h, w = image.shape[:2]
    H = turn_homography(w, h, rot, fovy_deg)
    return cv2.warpPerspective(np.ascontiguousarray(image), H, (w, h), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REFLECT_101)


def turned_features(trials: Iterable[Mapping[str, np.ndarray]], views: Sequence[str], rois: Sequence,
                    extractor, kind: str, turns: int = DEFAULT_TURNS, seed: int = 0,
                    fovy_deg: float = DEFAULT_FOVY_DEG) -> np.ndarray:
    """``(m, len(views), turns, dims[kind])`` features of every trial's images, each turned ``turns`` times.

    Args:
        trials: per trial ``{view: (H, W, 3) uint8 image}`` (the images training read, before roi).
        views, rois: the views in order and their roi (or None) — the crop is applied after the turn,
            as a turned camera would deliver the image.
        extractor: a :class:`viewsel_ros.vision.features.FeatureExtractor` computing ``kind``.
        turns: rotations per image; seed: the rotations of trial i, view j are drawn from
            ``default_rng([seed, i, j])`` (the same images → the same turns).
    """
    rows = []
    for i, images in enumerate(trials):
        batch, batch_rois = [], []
        for j, (v, roi) in enumerate(zip(views, rois)):
            for rot in random_turns(np.random.default_rng([int(seed), i, j]), turns):
                batch.append(turn_image(images[v], rot, fovy_deg))
                batch_rois.append(roi)
        feats = extractor.extract(batch, rois=batch_rois)[kind]
        rows.append(np.asarray(feats, dtype=np.float32).reshape(len(views), int(turns), -1))
    if not rows:
        return np.zeros((0, len(views), int(turns), 0), dtype=np.float32)
    return np.stack(rows)
