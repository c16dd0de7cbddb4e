"""Pose maths of the simulated rigs: camera poses, projection, rings of candidate views, per-trial randomness.

Camera poses
    A :class:`~viewsel_ros.contract.Pose` in a views file is the pose of a camera body in the
    REP-103 convention used everywhere in the project (:func:`look_at_quaternion`):
    +x is the optical axis (forward), +y points left in the image, +z up. A MuJoCo camera looks
    along its -z axis with +y up and +x to the right, so its rotation matrix is
    ``R_mj = R_body @ BODY_TO_MUJOCO_CAMERA`` (:func:`pose_to_mujoco`).

Views
    A scene's candidate viewpoints are :class:`ViewSpec` s, made by :func:`ring_views` on
    :class:`Ring` s around points of interest, as in the paper; :func:`views_config_for` is their
    views file. All cameras share one vertical field of view (:data:`DEFAULT_FOVY`, degrees).

Determinism
    Every random choice of trial ``i`` comes from ``numpy.random.default_rng(SeedSequence([seed,
    scene key, i]))`` (:func:`trial_rng`), so a trial is the same whatever trials were run before
    it.

Only numpy: nothing here needs MuJoCo (the drawn rigs use it too).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from viewsel_ros.contract import Pose, View, ViewsConfig
from viewsel_ros.errors import ConfigError

#: Vertical field of view of every camera (degrees).
DEFAULT_FOVY = 50.0
#: Columns: the MuJoCo camera axes (x right, y up, z backwards) in the REP-103 camera body frame.
BODY_TO_MUJOCO_CAMERA = np.array([[0.0, 0.0, -1.0],
                                  [-1.0, 0.0, 0.0],
                                  [0.0, 1.0, 0.0]])


# =========================================================================== rotations
def look_at_quaternion(eye: tuple[float, float, float], target: tuple[float, float, float]) -> tuple[float, ...]:
    """Quaternion (x, y, z, w) of a camera at ``eye`` whose +x axis points at ``target`` (REP-103 body frame)."""
    f = np.asarray(target, float) - np.asarray(eye, float)
    f /= np.linalg.norm(f) or 1.0
    up = np.array([0.0, 0.0, 1.0])
    left = np.cross(up, f)
    if np.linalg.norm(left) < 1e-9:
        left = np.array([0.0, 1.0, 0.0])
    left /= np.linalg.norm(left)
    up2 = np.cross(f, left)
    m = np.stack([f, left, up2], axis=1)  # columns: x (forward), y (left), z (up)
    return rotation_matrix_to_quaternion(m)


def rotation_matrix_to_quaternion(m: np.ndarray) -> tuple[float, float, float, float]:
    """A 3×3 rotation matrix to a unit quaternion (x, y, z, w)."""
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    q = np.array([x, y, z, w])
    q /= np.linalg.norm(q)
    return tuple(float(v) for v in q)  # type: ignore[return-value]


# =========================================================================== poses
def quaternion_to_matrix(q: Sequence[float]) -> np.ndarray:
    """A unit quaternion ``(x, y, z, w)`` (ROS order) to a 3×3 rotation matrix."""
    x, y, z, w = (float(v) for v in q)
    n = math.sqrt(x * x + y * y + z * z + w * w) or 1.0
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def pose_to_mujoco(pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """A views-file camera pose as a MuJoCo camera: position and quaternion ``(w, x, y, z)``.

    The pose's +x axis (forward) becomes the MuJoCo camera's -z, its +z (up) the camera's +y.

    Args:
        pose: camera pose in the world frame (REP-103 camera body: x forward, y left, z up).

    Returns:
        ``(pos (3,), quat (4,) in MuJoCo's w, x, y, z order)``.
    """
    r = quaternion_to_matrix(pose.orientation) @ BODY_TO_MUJOCO_CAMERA
    x, y, z, w = rotation_matrix_to_quaternion(r)
    return np.asarray(pose.position, float), np.array([w, x, y, z])


def mujoco_to_pose(pos: Sequence[float], quat_wxyz: Sequence[float]) -> Pose:
    """The inverse of :func:`pose_to_mujoco`: a MuJoCo camera pose as a views-file :class:`Pose`."""
    w, x, y, z = (float(v) for v in quat_wxyz)
    r = quaternion_to_matrix((x, y, z, w)) @ BODY_TO_MUJOCO_CAMERA.T
    return Pose(tuple(float(v) for v in pos), rotation_matrix_to_quaternion(r))  # type: ignore[arg-type]


def look_at_pose(eye: Sequence[float], target: Sequence[float]) -> Pose:
    """The pose of a camera at ``eye`` looking at ``target`` (up = world +z)."""
    eye_t = tuple(float(v) for v in eye)
    return Pose(eye_t, look_at_quaternion(eye_t, tuple(float(v) for v in target)))  # type: ignore[arg-type]


def project(pose: Pose, point: Sequence[float], width: int, height: int,
            fovy: float = DEFAULT_FOVY) -> tuple[float, float, float]:
    """Pixel coordinates ``(u, v, depth)`` of a world ``point`` seen from ``pose`` (pinhole, MuJoCo's model).

    ``u`` grows to the right, ``v`` downwards, ``depth`` is the distance along the optical axis
    (negative: behind the camera).
    """
    r = quaternion_to_matrix(pose.orientation)
    p = r.T @ (np.asarray(point, float) - np.asarray(pose.position, float))  # camera body frame
    f = 0.5 * height / math.tan(math.radians(fovy) / 2)
    depth = float(p[0])
    if abs(depth) < 1e-12:
        return math.inf, math.inf, depth
    return width / 2 - f * p[1] / depth, height / 2 - f * p[2] / depth, depth


def jitter_pose(pose: Pose, rng: np.random.Generator, position_std: float, angle_std_deg: float) -> Pose:
    """``pose`` moved by N(0, position_std) per axis and turned by N(0, angle_std_deg) about a random axis."""
    pos = np.asarray(pose.position, float) + rng.normal(0.0, position_std, 3)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis) or 1.0
    angle = math.radians(rng.normal(0.0, angle_std_deg))
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    turn = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)
    r = quaternion_to_matrix(pose.orientation) @ turn
    return Pose(tuple(float(v) for v in pos), rotation_matrix_to_quaternion(r))  # type: ignore[arg-type]


# =========================================================================== views
@dataclass(frozen=True)
class ViewSpec:
    """One candidate viewpoint of a scene: a camera on a ring around a point of interest.

    Attributes:
        name: the view name (``view_00`` ...).
        ring: the ring's name (``"close"``, ``"generic"``, ...).
        poi: the point of interest the camera looks at (world frame, m).
        distance: camera distance from ``poi`` (m).
        azimuth_deg: angle around the world z axis (0 = +x).
        elevation_deg: angle above the horizontal plane through ``poi``.
        generic: the far whole-scene baseline view of the paper.
    """

    name: str
    ring: str
    poi: tuple[float, float, float]
    distance: float
    azimuth_deg: float
    elevation_deg: float
    generic: bool = False

    @property
    def position(self) -> tuple[float, float, float]:
        a, e = math.radians(self.azimuth_deg), math.radians(self.elevation_deg)
        c = math.cos(e)
        return (self.poi[0] + self.distance * c * math.cos(a),
                self.poi[1] + self.distance * c * math.sin(a),
                self.poi[2] + self.distance * math.sin(e))

    @property
    def pose(self) -> Pose:
        return look_at_pose(self.position, self.poi)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "ring": self.ring, "poi": [round(v, 6) for v in self.poi],
                "distance": self.distance, "azimuth_deg": self.azimuth_deg,
                "elevation_deg": self.elevation_deg, "generic": self.generic}


@dataclass(frozen=True)
class Ring:
    """A ring of ``count`` views around ``poi`` at ``distance`` and ``elevation_deg``.

    The azimuths are ``azimuth0_deg + k * span_deg / count`` (``span_deg`` = 360: all around), or, for a
    partial arc (``span_deg`` < 360), spread evenly from ``azimuth0_deg`` to ``azimuth0_deg + span_deg``.
    """

    name: str
    poi: tuple[float, float, float]
    distance: float
    elevation_deg: float
    count: int
    azimuth0_deg: float = 0.0
    span_deg: float = 360.0
    generic: bool = False

    def azimuths(self) -> list[float]:
        if self.count == 1:
            return [self.azimuth0_deg]
        if self.span_deg >= 360.0:
            return [self.azimuth0_deg + k * 360.0 / self.count for k in range(self.count)]
        return [self.azimuth0_deg + k * self.span_deg / (self.count - 1) for k in range(self.count)]


def ring_views(rings: Iterable[Ring], prefix: str = "view_") -> list[ViewSpec]:
    """The views of ``rings``, numbered in order (``view_00``, ``view_01``, ...)."""
    out: list[ViewSpec] = []
    for ring in rings:
        if ring.count < 1 or ring.distance <= 0:
            raise ConfigError(f"ring {ring.name!r}", f"needs count >= 1 and distance > 0, got "
                              f"count={ring.count}, distance={ring.distance}", "fix the ring definition")
        for az in ring.azimuths():
            out.append(ViewSpec(f"{prefix}{len(out):02d}", ring.name, tuple(float(v) for v in ring.poi),
                                float(ring.distance), round(float(az) % 360.0, 6), float(ring.elevation_deg),
                                ring.generic))
    return out


def views_config_for(specs: Sequence[ViewSpec], *, topic_prefix: str = "/viewsel") -> ViewsConfig:
    """The views file of ``specs``: frame ``world``, topics ``<prefix>/<name>/image``, nominal poses."""
    views = tuple(View(name=s.name, topic=f"{topic_prefix}/{s.name}/image", pose=s.pose, generic=s.generic)
                  for s in specs)
    return ViewsConfig(views=views, frame_id="world")


# =========================================================================== randomness
def trial_rng(seed: int, key: str, index: int) -> np.random.Generator:
    """The random generator of trial ``index`` of scene ``key`` for ``seed`` (independent of other trials).

    Raises:
        ConfigError: a negative seed or index.
    """
    if int(seed) < 0 or int(index) < 0:
        raise ConfigError("seed", f"seed {seed} and trial index {index} must be >= 0", "use a non-negative seed")
    tag = zlib.crc32(key.encode("utf-8"))
    return np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, tag, int(index)]))
