"""Shared machinery of the MuJoCo rigs: offscreen rendering, camera poses, rings of views, textures.

A *scene* (:mod:`viewsel_ros.sim.insertion`, :mod:`viewsel_ros.sim.two_sided`) is a
:class:`MujocoScene`: a MuJoCo model built once from XML plus in-memory PNG textures, a set of
candidate viewpoints (:class:`ViewSpec`, made by :func:`ring_views` on rings around points of
interest, as in the paper) and a per-trial procedure (sample a random initial state, run the
physics, read the outcome from the simulation state). After a trial, :meth:`MujocoScene.render`
renders the scene from ANY camera pose and :meth:`MujocoScene.render_views` from every candidate
view (with the trial's small camera-pose jitter and pixel noise).

Camera poses
    A :class:`~viewsel_ros.contract.Pose` in a views file is the pose of a camera body in the
    REP-103 convention used everywhere in the project (:func:`viewsel_ros.sim.drawn.rig.look_at_quaternion`):
    +x is the optical axis (forward), +y points left in the image, +z up. A MuJoCo camera looks
    along its -z axis with +y up and +x to the right, so its rotation matrix is
    ``R_mj = R_body @ BODY_TO_MUJOCO_CAMERA`` (:func:`pose_to_mujoco`).

Rendering
    Offscreen with EGL on the CPU (Mesa's software rasteriser): this module sets
    ``MUJOCO_GL=egl`` and ``EGL_PLATFORM=surfaceless`` unless the environment says otherwise,
    before MuJoCo is imported. All cameras share one vertical field of view
    (:data:`DEFAULT_FOVY`, degrees) — one camera moved around, like the paper's arm camera.

Determinism
    Every random choice of trial ``i`` comes from ``numpy.random.default_rng(SeedSequence([seed,
    scene key, i]))`` (:func:`trial_rng`), so a trial is the same whatever trials were run before
    it; MuJoCo's physics is deterministic for equal inputs, and so (on this machine) is its
    software rendering.

Textures
    Procedural (numpy: wood grain, tiles, stripes, checks, speckle) and scikit-image's bundled
    CC0 photographs (``brick``, ``grass``, ``gravel``); nothing is fetched.
"""

from __future__ import annotations

import functools
import math
import os
import threading
import zlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Any, ClassVar

import cv2
import numpy as np

from viewsel_ros.contract import Pose, View, ViewsConfig
from viewsel_ros.fsutil import png_bytes
from viewsel_ros.errors import ConfigError
from viewsel_ros.sim.drawn.rig import look_at_quaternion, rotation_matrix_to_quaternion

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("EGL_PLATFORM", "surfaceless")

try:  # MuJoCo is an optional dependency (requirements/sim.txt)
    import mujoco
except ImportError as _exc:  # pragma: no cover - exercised only without mujoco
    mujoco = None
    MUJOCO_IMPORT_ERROR: str | None = f"{type(_exc).__name__}: {_exc}"
else:
    MUJOCO_IMPORT_ERROR = None

#: Default image size (width, height) of every rendered view.
DEFAULT_SIZE = (320, 240)
#: Vertical field of view of every camera (degrees).
DEFAULT_FOVY = 50.0
#: Columns: the MuJoCo camera axes (x right, y up, z backwards) in the REP-103 camera body frame.
BODY_TO_MUJOCO_CAMERA = np.array([[0.0, 0.0, -1.0],
                                  [-1.0, 0.0, 0.0],
                                  [0.0, 1.0, 0.0]])
#: Largest image the offscreen buffer allows (set in every scene's XML).
MAX_RENDER_SIZE = (1280, 960)


def require_mujoco(where: str = "viewsel_ros.sim") -> Any:
    """The ``mujoco`` module, or a clear error when it is not installed.

    Raises:
        ConfigError: MuJoCo cannot be imported.
    """
    if mujoco is None:
        raise ConfigError(where, f"MuJoCo is not installed or cannot be loaded ({MUJOCO_IMPORT_ERROR})",
                          "pip install -r requirements/sim.txt (MuJoCo from PyPI); it renders offscreen "
                          "with MUJOCO_GL=egl EGL_PLATFORM=surfaceless")
    return mujoco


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


# =========================================================================== textures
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


# =========================================================================== scene base class
def locked(method: Callable[..., Any]) -> Callable[..., Any]:
    """Run a scene method under the scene's :attr:`MujocoScene.lock` (the model and data are shared)."""

    @functools.wraps(method)
    def wrapper(self: MujocoScene, *args: Any, **kwargs: Any) -> Any:
        with self.lock:
            return method(self, *args, **kwargs)

    return wrapper


def _release_gl() -> None:
    """Detach the current EGL context from this thread, so that another thread can render next.

    An EGL context can be current in one thread only; MuJoCo's renderer makes its context current
    before every render but never releases it. Other backends are left alone (use one thread).
    """
    if os.environ.get("MUJOCO_GL", "").lower() != "egl":
        return
    try:
        from mujoco import egl

        if egl.EGL_DISPLAY is not None:
            egl.EGL.eglMakeCurrent(egl.EGL_DISPLAY, egl.EGL.EGL_NO_SURFACE, egl.EGL.EGL_NO_SURFACE,
                                   egl.EGL.EGL_NO_CONTEXT)
    except Exception:  # pragma: no cover - best effort
        pass



@dataclass(frozen=True)
class Lighting:
    """The light of one trial (stored in the ground truth)."""

    key_diffuse: float
    fill_diffuse: float
    ambient: float
    key_azimuth_deg: float

    def to_dict(self) -> dict[str, float]:
        return {k: round(float(v), 4) for k, v in self.__dict__.items()}


class MujocoScene:
    """Base class of the MuJoCo rigs: model, offscreen renderers, views, jitter, noise, occlusion.

    Subclasses define :attr:`key`, :attr:`classes`, :meth:`_xml` (model XML and in-memory assets),
    :meth:`default_views` and :meth:`run_trial`. The model holds one camera named ``rig_camera``
    that every render moves to the requested pose.

    Threads: :meth:`render`, :meth:`render_views`, :meth:`render_segmentation` and ``run_trial``
    hold :attr:`lock` (an ``RLock``), so one scene can serve several threads (e.g. ROS callbacks),
    one call at a time; with EGL every render releases its GL context afterwards, so any thread may
    render next. Hold ``scene.lock`` yourself to make a sequence of calls atomic.

    Args:
        seed: seed of the trial sequence (see :func:`trial_rng`).
        width, height: image size of :meth:`render_views` and the default of :meth:`render`.
        views: the candidate views (default: the scene's :meth:`default_views`).
        fovy: vertical field of view of every camera (degrees).
        jitter_mm, jitter_deg: per-trial camera-pose jitter (std of position per axis, of rotation).
        noise_std: range of the per-trial std of additive Gaussian pixel noise (grey levels).

    Raises:
        ConfigError: MuJoCo is missing, or an invalid size or option.
    """

    key: ClassVar[str] = "scene"
    classes: tuple[str, ...] = ("failure", "success")

    def __init__(self, *, seed: int = 0, width: int = DEFAULT_SIZE[0], height: int = DEFAULT_SIZE[1],
                 views: Sequence[ViewSpec] | None = None, fovy: float = DEFAULT_FOVY,
                 jitter_mm: float = 3.0, jitter_deg: float = 0.6,
                 noise_std: tuple[float, float] = (2.0, 5.0)) -> None:
        mj = require_mujoco(f"scene {self.key!r}")
        _check_size(width, height, f"scene {self.key!r}")
        self.seed = int(seed)
        trial_rng(self.seed, self.key, 0)  # validates the seed
        self.width = int(width)
        self.height = int(height)
        self.fovy = float(fovy)
        self.jitter_mm = float(jitter_mm)
        self.jitter_deg = float(jitter_deg)
        self.noise_std = (float(noise_std[0]), float(noise_std[1]))
        self.views: list[ViewSpec] = list(views) if views is not None else self.default_views()
        if not self.views:
            raise ConfigError(f"scene {self.key!r}", "needs at least one view", "pass views=None for the defaults")
        xml, assets = self._xml()
        try:
            self.model = mj.MjModel.from_xml_string(xml, assets)
        except Exception as exc:  # pragma: no cover - a bug in a scene's XML
            raise ConfigError(f"scene {self.key!r}", f"MuJoCo cannot compile the scene: {exc}", "") from None
        self.data = mj.MjData(self.model)
        self.camera_id = mj.mj_name2id(self.model, mj.mjtObj.mjOBJ_CAMERA, "rig_camera")
        self.model.cam_fovy[self.camera_id] = self.fovy
        self._renderers: dict[tuple[int, int], Any] = {}
        self.lock = threading.RLock()
        self._rng: np.random.Generator = trial_rng(self.seed, self.key + ":idle", 0)
        self._trial_poses: dict[str, Pose] = {}
        self._noise = 0.0
        self.trial_index: int | None = None

    # ------------------------------------------------------------------ to override
    def _xml(self) -> tuple[str, dict[str, bytes]]:  # pragma: no cover - abstract
        raise NotImplementedError

    def default_views(self) -> list[ViewSpec]:  # pragma: no cover - abstract
        raise NotImplementedError

    # ------------------------------------------------------------------ views
    def views_config(self, topic_prefix: str = "/viewsel") -> ViewsConfig:
        """The views file of this scene's views (nominal poses, generic flags)."""
        return views_config_for(self.views, topic_prefix=topic_prefix)

    @property
    def view_names(self) -> list[str]:
        return [v.name for v in self.views]

    def _begin_trial(self, index: int) -> np.random.Generator:
        """Reset the simulation and the per-trial randomness; draw camera jitter and noise level."""
        mj = mujoco
        self.trial_index = int(index)
        self._rng = rng = trial_rng(self.seed, self.key, index)
        mj.mj_resetData(self.model, self.data)
        self._trial_poses = {v.name: jitter_pose(v.pose, rng, self.jitter_mm / 1000.0, self.jitter_deg)
                             for v in self.views}
        self._noise = float(rng.uniform(*self.noise_std))
        return rng

    def trial_pose(self, name: str) -> Pose:
        """The (jittered) pose view ``name`` is rendered from in the current trial.

        Raises:
            ConfigError: no trial was run yet, or an unknown view.
        """
        if not self._trial_poses:
            raise ConfigError(f"scene {self.key!r}", "no trial has been run", "call run_trial() first")
        if name not in self._trial_poses:
            raise ConfigError(f"scene {self.key!r}", f"no view named {name!r}", f"known views: {self.view_names}")
        return self._trial_poses[name]

    # ------------------------------------------------------------------ lighting
    def _apply_lighting(self, rng: np.random.Generator, key_range: tuple[float, float] = (0.45, 0.85),
                        fill_range: tuple[float, float] = (0.1, 0.3),
                        ambient_range: tuple[float, float] = (0.1, 0.3)) -> Lighting:
        """Random intensities and key-light direction (lights ``key`` and ``fill`` of the XML)."""
        m = self.model
        key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_LIGHT, "key")
        fill = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_LIGHT, "fill")
        light = Lighting(float(rng.uniform(*key_range)), float(rng.uniform(*fill_range)),
                         float(rng.uniform(*ambient_range)), float(rng.uniform(0.0, 360.0)))
        tint = 1.0 + rng.uniform(-0.06, 0.06, 3)
        a = math.radians(light.key_azimuth_deg)
        centre = np.asarray(self._light_centre(), float)
        pos = centre + np.array([1.2 * math.cos(a), 1.2 * math.sin(a), 1.6])
        m.light_pos[key] = pos
        d = centre - pos
        m.light_dir[key] = d / np.linalg.norm(d)
        m.light_diffuse[key] = light.key_diffuse * tint
        m.light_diffuse[fill] = light.fill_diffuse
        m.light_ambient[key] = light.ambient
        return light

    def _light_centre(self) -> tuple[float, float, float]:
        return (0.0, 0.0, 0.0)

    # ------------------------------------------------------------------ rendering
    def _renderer(self, width: int, height: int) -> Any:
        r = self._renderers.get((width, height))
        if r is None:
            try:
                r = mujoco.Renderer(self.model, height, width)
            except Exception as exc:  # mujoco.FatalError: no OpenGL platform
                gl = os.environ.get("MUJOCO_GL", "(unset)")
                _release_gl()
                raise ConfigError(f"scene {self.key!r}: renderer", f"MuJoCo cannot create an offscreen OpenGL "
                                  f"context with MUJOCO_GL={gl}: {' '.join(str(exc).split())}",
                                  "run with MUJOCO_GL=egl EGL_PLATFORM=surfaceless (set them before anything "
                                  "imports mujoco, or import viewsel_ros.sim first); EGL needs Mesa's libEGL "
                                  "(apt install libegl1), or use MUJOCO_GL=osmesa") from None
            self._renderers[(width, height)] = r
            _release_gl()
        return r

    @locked
    def render(self, pose: Pose, *, width: int | None = None, height: int | None = None,
               noise: bool = True) -> np.ndarray:
        """Render the current simulation state from ``pose`` (any pose, not only the stored views).

        Args:
            pose: camera pose in the world frame (REP-103 camera body: x forward, y left, z up).
            width, height: image size (default: the scene's).
            noise: add the trial's Gaussian pixel noise.

        Returns:
            ``(height, width, 3)`` uint8 RGB, C-contiguous.

        Raises:
            ConfigError: an image larger than :data:`MAX_RENDER_SIZE` or not positive.
        """
        w = self.width if width is None else int(width)
        h = self.height if height is None else int(height)
        _check_size(w, h, "render")
        self._place_camera(pose)
        r = self._renderer(w, h)
        r.update_scene(self.data, camera=self.camera_id)
        try:
            img = r.render()
        finally:
            _release_gl()
        if noise and self._noise > 0:
            noisy = img.astype(np.float32) + self._rng.normal(0.0, self._noise, img.shape).astype(np.float32)
            img = np.clip(noisy, 0, 255).astype(np.uint8)
        return np.ascontiguousarray(img)

    @locked
    def render_segmentation(self, pose: Pose, *, width: int | None = None, height: int | None = None) -> np.ndarray:
        """The geom id seen at every pixel from ``pose`` (``-1``: background), ``(height, width)`` int32.

        Useful to check what a camera sees (tests, the live rig's ground truth).
        """
        w = self.width if width is None else int(width)
        h = self.height if height is None else int(height)
        _check_size(w, h, "render_segmentation")
        self._place_camera(pose)
        r = self._renderer(w, h)
        r.enable_segmentation_rendering()
        try:
            r.update_scene(self.data, camera=self.camera_id)
            seg = r.render()
        finally:
            r.disable_segmentation_rendering()
            _release_gl()
        ids = seg[..., 0].astype(np.int32)
        ids[seg[..., 1] != int(mujoco.mjtObj.mjOBJ_GEOM)] = -1
        return ids

    def _place_camera(self, pose: Pose) -> None:
        pos, quat = pose_to_mujoco(pose)
        self.model.cam_pos[self.camera_id] = pos
        self.model.cam_quat[self.camera_id] = quat
        mujoco.mj_camlight(self.model, self.data)

    @locked
    def render_views(self, names: Iterable[str] | None = None, *, noise: bool = True) -> dict[str, np.ndarray]:
        """Render the current trial from its views (jittered poses), in view order.

        Raises:
            ConfigError: no trial was run yet, or an unknown view name.
        """
        wanted = self.view_names if names is None else list(names)
        return {n: self.render(self.trial_pose(n), noise=noise) for n in wanted}

    # ------------------------------------------------------------------ occlusion
    def occluded_fraction(self, pose: Pose, points: Sequence[Sequence[float]], blocker_geoms: set[int],
                          target_geoms: set[int] = frozenset()) -> float:
        """Fraction of the detail ``points`` that ``blocker_geoms`` hide from a camera at ``pose``.

        A ray is cast from the camera to every point (visible geom groups 0-2 only, as rendered).
        It is *blocked* when the first surface it meets before the point is a ``blocker_geoms`` geom,
        *visible* when it meets nothing before the point or a ``target_geoms`` geom (the detail's own
        surfaces); points hidden by anything else (the scene itself) do not count. Returns
        blocked / (blocked + visible), 0 when no point counts.
        """
        eye = np.asarray(pose.position, float)
        groups = np.array([1, 1, 1, 0, 0, 0], np.uint8)
        gid = np.zeros(1, np.int32)
        blocked = visible = 0
        for p in points:
            vec = np.asarray(p, float) - eye
            dist = float(np.linalg.norm(vec))
            hit = mujoco.mj_ray(self.model, self.data, eye, vec / dist, groups, 1, -1, gid)
            if hit < 0 or hit >= dist - 1e-4 or int(gid[0]) in target_geoms:
                visible += 1
            elif int(gid[0]) in blocker_geoms:
                blocked += 1
        return blocked / (blocked + visible) if blocked + visible else 0.0

    def geom_ids(self, prefix: str) -> set[int]:
        """Ids of the geoms whose name starts with ``prefix``."""
        m = self.model
        out = set()
        for i in range(m.ngeom):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) or ""
            if name.startswith(prefix):
                out.add(i)
        return out

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        """Free the renderers (GL contexts)."""
        with self.lock:
            for r in self._renderers.values():
                r.close()
            self._renderers.clear()
            _release_gl()

    def __enter__(self) -> MujocoScene:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def _check_size(width: int, height: int, where: str) -> None:
    if not (1 <= int(width) <= MAX_RENDER_SIZE[0] and 1 <= int(height) <= MAX_RENDER_SIZE[1]):
        raise ConfigError(where, f"image size {width}x{height} is out of range",
                          f"use 1..{MAX_RENDER_SIZE[0]} x 1..{MAX_RENDER_SIZE[1]} pixels")


def visual_xml(extent: float, center: Sequence[float]) -> str:
    """The ``<visual>``/``<statistic>`` XML shared by the scenes (buffer size, shadows, clip planes)."""
    return (f'<statistic extent="{extent}" center="{center[0]} {center[1]} {center[2]}"/>\n'
            f'<visual><global offwidth="{MAX_RENDER_SIZE[0]}" offheight="{MAX_RENDER_SIZE[1]}"/>'
            '<quality shadowsize="2048" offsamples="4"/><map znear="0.01" zfar="40"/>'
            '<headlight ambient="0.15 0.15 0.15" diffuse="0.25 0.25 0.25" specular="0.05 0.05 0.05"/></visual>')


def texture_assets(textures: Mapping[str, np.ndarray]) -> tuple[str, dict[str, bytes]]:
    """``<texture>`` XML lines and the in-memory PNG assets for ``{name: RGB image}``."""
    lines, assets = [], {}
    for name, img in textures.items():
        assets[f"{name}.png"] = png_bytes(img)
        lines.append(f'<texture name="{name}" type="2d" file="{name}.png"/>')
    return "\n".join(lines), assets


# =========================================================================== clutter
#: Clutter kinds (after YCB objects): name, MuJoCo geom type, half sizes at scale 1 (m), radius in
#: the ground plane (m), whether it may be dropped lying on its side.
CLUTTER_KINDS: tuple[tuple[str, str, tuple[float, float, float], float, bool], ...] = (
    ("cracker_box", "box", (0.03, 0.08, 0.105), 0.085, True),
    ("soup_can", "cylinder", (0.034, 0.05, 0.0), 0.034, True),
    ("sugar_box", "box", (0.045, 0.02, 0.088), 0.05, True),
    ("mug", "cylinder", (0.042, 0.045, 0.0), 0.042, False),
    ("ball", "sphere", (0.036, 0.0, 0.0), 0.036, False),
    ("cube", "box", (0.032, 0.032, 0.032), 0.045, False),
    ("bottle", "cylinder", (0.03, 0.095, 0.0), 0.03, True),
    ("pear", "ellipsoid", (0.05, 0.036, 0.032), 0.05, False),
)
#: Materials a clutter object is given (one per trial, tinted by a random colour).
CLUTTER_MATERIALS = ("clutter_plain", "clutter_stripes", "clutter_dots", "clutter_brick", "clutter_speckle",
                     "clutter_checks")
_PARK = (-2.0, -2.0, -3.0)


def clutter_textures(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """The textures of :data:`CLUTTER_MATERIALS`."""
    return {
        "t_stripes": stripe_texture(rng, (240, 240, 240), (40, 40, 40)),
        "t_dots": dots_texture(rng, (235, 235, 235), (30, 30, 30)),
        "t_cbrick": photo_texture("brick", (60, 40, 35), (230, 200, 190), size=128),
        "t_speckle": speckle_texture(rng, (90, 90, 90), (250, 250, 250), size=128),
        "t_checks": tile_texture(rng, (245, 245, 245), (30, 30, 30), size=128, tiles=6, grout=(128, 128, 128)),
    }


def clutter_materials_xml(scale: float = 1.0) -> str:
    """``<material>`` XML of :data:`CLUTTER_MATERIALS` (textures from :func:`clutter_textures`)."""
    r = 1.0 / scale
    lines = ['<material name="clutter_plain" specular="0.3" shininess="0.5"/>']
    for name, tex, repeat in (("stripes", "t_stripes", 12), ("dots", "t_dots", 8), ("brick", "t_cbrick", 6),
                              ("speckle", "t_speckle", 8), ("checks", "t_checks", 6)):
        lines.append(f'<material name="clutter_{name}" texture="{tex}" texrepeat="{repeat * r:.3g} {repeat * r:.3g}" '
                     'texuniform="true"/>')
    return "\n".join(lines)


def clutter_bodies_xml(scale: float = 1.0) -> str:
    """One free body per :data:`CLUTTER_KINDS` entry (``clutter_<k>``), parked out of sight.

    Parked bodies have gravity compensation on (so they float) and, once
    :meth:`ClutterPool.park_all` ran, no contacts.
    """
    out = []
    for k, (_kind, gtype, size, _r, _lie) in enumerate(CLUTTER_KINDS):
        sz = " ".join(f"{v * scale:.5g}" for v in size if v > 0)
        out.append(f'<body name="clutter_{k}" pos="{_PARK[0] + 0.3 * k} {_PARK[1]} {_PARK[2]}" gravcomp="1">'
                   f'<freejoint/><geom name="clutter_{k}" type="{gtype}" size="{sz}" density="400" '
                   'material="clutter_plain" condim="6" friction="0.9 0.02 0.005"/></body>')
    return "\n".join(out)


@dataclass(frozen=True)
class ClutterItem:
    """One clutter object of a trial: its kind, position (m, after settling), colour and material."""

    kind: str
    position: tuple[float, float, float]
    colour: tuple[float, float, float]
    material: str

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "position": [round(v, 4) for v in self.position],
                "colour": [round(v, 3) for v in self.colour], "material": self.material}


class ClutterPool:
    """Drops a random subset of the clutter bodies (:func:`clutter_bodies_xml`) into a scene per trial.

    Args:
        scene: the scene whose model holds the ``clutter_<k>`` bodies and the clutter materials.
        scale: the size scale the bodies were built with.
    """

    def __init__(self, scene: MujocoScene, scale: float = 1.0) -> None:
        m = scene.model
        obj = mujoco.mjtObj
        self.scene = scene
        self.scale = float(scale)
        self.bodies = [mujoco.mj_name2id(m, obj.mjOBJ_BODY, f"clutter_{k}") for k in range(len(CLUTTER_KINDS))]
        self.geoms = [mujoco.mj_name2id(m, obj.mjOBJ_GEOM, f"clutter_{k}") for k in range(len(CLUTTER_KINDS))]
        self.materials = {n: mujoco.mj_name2id(m, obj.mjOBJ_MATERIAL, n) for n in CLUTTER_MATERIALS}
        self.geom_set = set(self.geoms)

    def _qadr(self, k: int) -> int:
        m = self.scene.model
        return int(m.jnt_qposadr[m.body_jntadr[self.bodies[k]]])

    def park_all(self) -> None:
        """Move every clutter body out of sight, floating, without contacts."""
        m, d = self.scene.model, self.scene.data
        for k in range(len(CLUTTER_KINDS)):
            a = self._qadr(k)
            d.qpos[a:a + 7] = (_PARK[0] + 0.3 * k, _PARK[1], _PARK[2], 1, 0, 0, 0)
            m.geom_contype[self.geoms[k]] = m.geom_conaffinity[self.geoms[k]] = 0
            m.body_gravcomp[self.bodies[k]] = 1.0

    def drop(self, rng: np.random.Generator, n: int,
             sample_xy: Callable[[np.random.Generator, float], tuple[float, float]],
             ground_z: Callable[[float, float], float],
             keep_out: Sequence[Sequence[float]] = ()) -> list[tuple[int, ClutterItem]]:
        """Park all, then drop ``n`` random kinds at ``sample_xy(rng, radius)``, 5-30 mm above ``ground_z(x, y)``.

        Objects are kept apart (centres further than the sum of their radii plus 1 cm) and away
        from the ``keep_out`` points (camera positions: at least the radius plus 1.5 cm in the ground
        plane, for points less than 0.4 m above the ground — no camera ends up inside an object);
        an object for which 30 draws find no free place is left out. Returns ``[(k, item)]``
        (start positions).
        """
        m, d = self.scene.model, self.scene.data
        self.park_all()
        s = self.scale
        placed: list[tuple[int, ClutterItem]] = []
        spots: list[tuple[float, float, float]] = []
        for k in (int(v) for v in rng.permutation(len(CLUTTER_KINDS))[:n]):
            kind, gtype, size, radius, can_lie = CLUTTER_KINDS[k]
            radius *= s
            for _attempt in range(30):
                x, y = sample_xy(rng, radius)
                g = ground_z(x, y)
                if (all(math.hypot(x - sx, y - sy) > radius + sr + 0.01 for sx, sy, sr in spots)
                        and all(math.hypot(x - p[0], y - p[1]) > radius + 0.015 for p in keep_out if p[2] - g < 0.4)):
                    break
            else:
                continue
            spots.append((x, y, radius))
            yaw = rng.uniform(0, 2 * math.pi)
            lie = can_lie and rng.random() < 0.3
            half_h = {"box": size[1] if lie else size[2], "cylinder": size[0] if lie else size[1],
                      "sphere": size[0]}.get(gtype, size[2]) * s
            z = g + half_h + rng.uniform(0.005, 0.03)
            q = np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
            if lie:  # then 90 degrees about x
                q2 = np.empty(4)
                mujoco.mju_mulQuat(q2, q, np.array([math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0]))
                q = q2
            a = self._qadr(k)
            d.qpos[a:a + 7] = (x, y, z, *q)
            g = self.geoms[k]
            m.geom_contype[g] = m.geom_conaffinity[g] = 1
            m.body_gravcomp[self.bodies[k]] = 0.0
            colour = tuple(float(v) for v in rng.uniform(0.1, 1.0, 3))
            mat = str(rng.choice(CLUTTER_MATERIALS))
            m.geom_matid[g] = self.materials[mat]
            m.geom_rgba[g] = (*colour, 1.0)
            placed.append((k, ClutterItem(kind, (float(x), float(y), float(z)), colour, mat)))  # type: ignore[arg-type]
        return placed

    def final(self, placed: Sequence[tuple[int, ClutterItem]]) -> tuple[ClutterItem, ...]:
        """The dropped items with their positions after the physics ran."""
        d = self.scene.data
        return tuple(ClutterItem(it.kind, tuple(float(v) for v in d.xpos[self.bodies[k]]), it.colour, it.material)
                     for k, it in placed)  # type: ignore[misc]

    def settled(self, placed: Sequence[tuple[int, ClutterItem]], tol: float = 0.05) -> bool:
        """Whether every dropped body moves slower than ``tol`` (m/s or rad/s per dof)."""
        return all(body_speed(self.scene, self.bodies[k]) < tol for k, _ in placed)


def body_speed(scene: MujocoScene, body: int) -> float:
    """The largest |velocity| over the dofs of ``body`` (0 for a body without dofs)."""
    m, d = scene.model, scene.data
    a, n = int(m.body_dofadr[body]), int(m.body_dofnum[body])
    return float(np.abs(d.qvel[a:a + n]).max()) if n else 0.0


# =========================================================================== montage
def montage(images: Mapping[str, np.ndarray], columns: int = 6, caption: Mapping[str, str] | None = None,
            title: str = "") -> np.ndarray:
    """Tile ``{name: RGB image}`` (all one size) into one RGB image, each tile labelled with its name.

    Args:
        images: the tiles, in order.
        columns: tiles per row.
        caption: extra text per tile (e.g. ``"generic"``), drawn after the name.
        title: a line of text above the tiles.
    """
    items = list(images.items())
    if not items:
        raise ConfigError("montage", "no images", "pass at least one image")
    h, w = items[0][1].shape[:2]
    rows = (len(items) + columns - 1) // columns
    top = 28 if title else 0
    out = np.full((top + rows * h, columns * w, 3), 255, np.uint8)
    for i, (name, img) in enumerate(items):
        r, c = divmod(i, columns)
        tile = img.copy()
        text = name + (f" {caption[name]}" if caption and caption.get(name) else "")
        cv2.rectangle(tile, (0, 0), (8 + 8 * len(text), 18), (0, 0, 0), -1)
        cv2.putText(tile, text, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
        cv2.rectangle(tile, (0, 0), (w - 1, h - 1), (255, 255, 255), 1)
        out[top + r * h: top + (r + 1) * h, c * w:(c + 1) * w] = tile
    if title:
        cv2.putText(out, title, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    return out
