"""The MuJoCo scene base class: the model, offscreen rendering, jittered views, pixel noise, occlusion.

A *scene* (:mod:`viewsel_ros.sim.insertion`, :mod:`viewsel_ros.sim.two_sided`) is a
:class:`MujocoScene`: a MuJoCo model built once from XML plus in-memory PNG textures
(:mod:`viewsel_ros.sim.textures`), a set of candidate viewpoints
(:class:`~viewsel_ros.sim.geometry.ViewSpec`, made by :func:`~viewsel_ros.sim.geometry.ring_views`
on rings around points of interest, as in the paper) and a per-trial procedure (sample a random
initial state, run the physics, read the outcome from the simulation state). After a trial,
:meth:`MujocoScene.render` renders the scene from ANY camera pose and :meth:`MujocoScene.render_views`
from every candidate view (with the trial's small camera-pose jitter and pixel noise). Camera poses
follow the conventions of :mod:`viewsel_ros.sim.geometry`.

Rendering
    Offscreen with EGL on the CPU (Mesa's software rasteriser): this module sets
    ``MUJOCO_GL=egl`` and ``EGL_PLATFORM=surfaceless`` unless the environment says otherwise,
    before MuJoCo is imported. All cameras share one vertical field of view
    (:data:`~viewsel_ros.sim.geometry.DEFAULT_FOVY`, degrees) — one camera moved around, like the
    paper's arm camera.

Determinism
    Every random choice of trial ``i`` comes from :func:`~viewsel_ros.sim.geometry.trial_rng`, so a
    trial is the same whatever trials were run before it; MuJoCo's physics is deterministic for
    equal inputs, and so (on this machine) is its software rendering.

Shifts (``shift=``, :data:`SHIFTS`)
    A scene made with a shift renders what a deployed rig may see and training never showed, to
    measure the verifier's novelty check: ``camera_bump`` (every view's camera turned by its own
    fixed angle of 5-10° about a random axis, the same in every trial: a bumped camera stays
    bumped), ``dark`` (the lights off: 2-6 % of their intensity, no ambient light), ``overexposed``
    (the lights saturated: 6-12 times brighter, full ambient light, and the
    camera over-exposed: the image times 2.5-4, clipped), ``lens_covered`` (a black
    frame with the sensor's noise), ``new_object`` (an object of a shape and colour not in the
    clutter set — a capsule in a pure hue — standing in front of the task's detail). The shift's
    draws come from their own random streams, so trial ``i`` of a shifted scene is trial ``i`` of
    the unshifted scene with the same seed (same physics, label, clutter and jitter) plus the shift;
    a shift changes no physics (the new object is visual only).
"""

from __future__ import annotations

import functools
import math
import os
import threading
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Any, ClassVar

import numpy as np

from viewsel_ros.contract import Pose, ViewsConfig
from viewsel_ros.errors import ConfigError
from viewsel_ros.sim.geometry import (DEFAULT_FOVY, ViewSpec, jitter_pose, pose_to_mujoco, quaternion_to_matrix,
                                      rotation_matrix_to_quaternion, trial_rng, views_config_for)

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
#: Largest image the offscreen buffer allows (set in every scene's XML).
MAX_RENDER_SIZE = (1280, 960)
#: Distribution shifts a scene can render (see the module docstring).
SHIFTS: tuple[str, ...] = ("camera_bump", "dark", "overexposed", "lens_covered", "new_object")
#: Colours of the ``new_object`` shift: pure hues (one channel 0), outside the clutter's colours (every channel >= 0.1).
SHIFT_OBJECT_COLOURS: tuple[tuple[float, float, float], ...] = (
    (1.0, 0.0, 1.0), (0.0, 1.0, 1.0), (1.0, 0.5, 0.0), (0.4, 1.0, 0.0), (1.0, 0.0, 0.4))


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
        shift: a distribution shift to render (:data:`SHIFTS`; None: the normal scene).

    Raises:
        ConfigError: MuJoCo is missing, or an invalid size or option.
    """

    key: ClassVar[str] = "scene"
    classes: tuple[str, ...] = ("failure", "success")

    def __init__(self, *, seed: int = 0, width: int = DEFAULT_SIZE[0], height: int = DEFAULT_SIZE[1],
                 views: Sequence[ViewSpec] | None = None, fovy: float = DEFAULT_FOVY,
                 jitter_mm: float = 3.0, jitter_deg: float = 0.6,
                 noise_std: tuple[float, float] = (2.0, 5.0), shift: str | None = None) -> None:
        mj = require_mujoco(f"scene {self.key!r}")
        _check_size(width, height, f"scene {self.key!r}")
        self.shift = check_shift(shift)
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
        if self.shift == "new_object":  # one visual-only geom, parked under the floor until a trial places it
            xml = xml.replace("</worldbody>", '<geom name="shift_object" type="capsule" size="0.02 0.05" '
                              'pos="0 0 -5" rgba="1 0 1 1" contype="0" conaffinity="0" density="0" group="1"/>\n'
                              "</worldbody>", 1)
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
        #: what the shift did in the current trial (for the ground truth); {} without a shift
        self.shift_record: dict[str, Any] = {}
        self._shift_rng: np.random.Generator | None = None
        self._exposure = 1.0
        #: camera_bump: per view (axis in the camera body frame, angle in degrees), fixed for the scene
        self.bumps: dict[str, tuple[tuple[float, float, float], float]] = {}
        if self.shift == "camera_bump":
            brng = trial_rng(self.seed, self.key + ":shift:camera_bump", 0)
            for v in self.views:
                axis = brng.normal(size=3)
                axis /= np.linalg.norm(axis) or 1.0
                self.bumps[v.name] = (tuple(float(a) for a in axis), float(brng.uniform(5.0, 10.0)))
        if self.shift == "dark":
            self.model.vis.headlight.ambient[:] = 0.0
            self.model.vis.headlight.diffuse[:] = 0.01
            self.model.vis.headlight.specular[:] = 0.0
        elif self.shift == "overexposed":
            self.model.vis.headlight.ambient[:] = 0.8
            self.model.vis.headlight.diffuse[:] = 1.0
        self._shift_geom = (mj.mj_name2id(self.model, mj.mjtObj.mjOBJ_GEOM, "shift_object")
                            if self.shift == "new_object" else -1)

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
        self.shift_record = {}
        if self.shift is not None:  # the shift's own stream: the trial's draws stay those of the normal scene
            self._shift_rng = trial_rng(self.seed, self.key + ":shift:" + self.shift, index)
            self._begin_shift(self._shift_rng)
        return rng

    def _begin_shift(self, srng: np.random.Generator) -> None:
        """Apply the parts of the shift that are fixed before the physics: camera bumps, the new object."""
        if self.shift == "camera_bump":
            self._trial_poses = {n: turn_pose(p, *self.bumps[n]) for n, p in self._trial_poses.items()}
            self.shift_record = {"bump_deg": {n: round(a, 3) for n, (_, a) in self.bumps.items()}}
        elif self.shift == "new_object":
            pos, radius, half_len = self.shift_object_spot(srng)
            colour = SHIFT_OBJECT_COLOURS[int(srng.integers(len(SHIFT_OBJECT_COLOURS)))]
            g = self._shift_geom
            self.model.geom_pos[g] = pos
            self.model.geom_size[g][:2] = (radius, half_len)
            self.model.geom_rgba[g] = (*colour, 1.0)
            self.shift_record = {"object": {"type": "capsule", "position": [round(float(v), 4) for v in pos],
                                            "radius": round(radius, 4), "half_length": round(half_len, 4),
                                            "colour": list(colour)}}

    def shift_object_fractions(self) -> dict[str, float]:
        """``new_object`` shift: per view, the fraction of the image the new object covers in the
        current trial (from a segmentation render); {} for another shift."""
        if self.shift != "new_object":
            return {}
        g = self._shift_geom
        return {n: float((self.render_segmentation(self.trial_pose(n)) == g).mean()) for n in self.view_names}

    def shift_object_spot(self, rng: np.random.Generator) -> tuple[tuple[float, float, float], float, float]:
        """Where the ``new_object`` shift stands its capsule: (centre, radius, half length of the
        cylinder part), in front of the scene's detail. The default stands it near the light centre;
        scenes override it."""
        cx, cy, _ = self._light_centre()
        a = rng.uniform(0.0, 2 * math.pi)
        return (cx + 0.1 * math.cos(a), cy + 0.1 * math.sin(a), 0.07), 0.02, 0.05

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
        if self.shift in ("dark", "overexposed") and self._shift_rng is not None:
            srng = self._shift_rng
            gain = float(srng.uniform(0.02, 0.06) if self.shift == "dark" else srng.uniform(6.0, 12.0))
            m.light_diffuse[key] *= gain
            m.light_diffuse[fill] *= gain
            m.light_ambient[key] = 0.0 if self.shift == "dark" else float(srng.uniform(0.8, 1.0))
            self.shift_record = {"light_gain": round(gain, 4), "ambient": round(float(m.light_ambient[key][0]), 4)}
            if self.shift == "overexposed":  # OpenGL clamps the light, so the camera over-exposes as well
                self._exposure = float(srng.uniform(2.5, 4.0))
                self.shift_record["exposure_gain"] = round(self._exposure, 4)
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
        if self.shift == "lens_covered":  # a black frame (the sensor's noise is added below)
            img = np.zeros_like(img)
        elif self.shift == "overexposed":
            img = np.clip(img.astype(np.float32) * self._exposure, 0, 255).astype(np.uint8)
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


def check_shift(shift: str | None) -> str | None:
    """``shift`` validated (None or one of :data:`SHIFTS`; ``-`` is accepted for ``_``).

    Raises:
        ConfigError: an unknown shift.
    """
    if shift is None or shift == "":
        return None
    key = str(shift).strip().lower().replace("-", "_")
    if key not in SHIFTS:
        raise ConfigError("--shift", f"unknown shift {shift!r}", f"use one of {', '.join(SHIFTS)}")
    return key


def turn_pose(pose: Pose, axis: Sequence[float], angle_deg: float) -> Pose:
    """``pose`` turned by ``angle_deg`` about ``axis`` (a unit vector in the camera body frame), in place."""
    a = np.asarray(axis, float)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    t = math.radians(angle_deg)
    turn = np.eye(3) + math.sin(t) * k + (1 - math.cos(t)) * (k @ k)
    r = quaternion_to_matrix(pose.orientation) @ turn
    return Pose(tuple(pose.position), rotation_matrix_to_quaternion(r))  # type: ignore[arg-type]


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


def body_speed(scene: MujocoScene, body: int) -> float:
    """The largest |velocity| over the dofs of ``body`` (0 for a body without dofs)."""
    m, d = scene.model, scene.data
    a, n = int(m.body_dofadr[body]), int(m.body_dofnum[body])
    return float(np.abs(d.qvel[a:a + n]).max()) if n else 0.0
