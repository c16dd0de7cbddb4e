"""The insertion scene (MuJoCo), after the paper's IKEA table-assembly task with obstacles.

A table leg (a 40 mm square wooden post, 300 mm tall, with a 30 mm screw protruding from its
bottom) is held by a gripper above an upside-down table top lying on the floor; the top has a
pre-drilled 12 mm hole at the world origin (plate surface at ``z = 0``). Each trial:

1. Random start: the leg starts 25 mm above the hole with a random horizontal offset, tilt and
   yaw; clutter objects (boxes, cans, balls ... with random colours and textures) are dropped at
   random places on the table top; light, materials, camera jitter and pixel noise change.
2. Physics: the gripper is compliant (position servos on x, y and the two tilt axes, and a
   force-limited servo pushing down on z — a stand-in for an impedance-controlled arm); the leg
   is driven down 61 mm at 0.1 m/s and left to settle (0.9 s of simulated time in all). The
   screw finds the hole if it is close enough (the servos' compliance lets it slide in a little),
   rests on the rim or on the table top otherwise, and a tilted leg jams.
3. Outcome, read from the simulation state: the screw tip's depth below the plate surface and the
   leg's final tilt. ``success`` = seated (depth ≥ :data:`DEPTH_OK`) and upright
   (tilt ≤ :data:`TILT_OK_DEG`). With ``fine_classes=True`` failures are split into ``tilted``
   (seated but tilted), ``rim`` (the screw rests on the hole's edge or is partly in) and
   ``failure`` (missed the hole, resting on the table top).

The outcome detail — whether the leg's bottom is flush with the table top or held 30 mm above it on
the screw — is about 30 px tall in the close views, a few pixels in the far ones and hidden under
the leg from above; clutter hides it from different views in different trials. The
ground truth records which views the clutter blocks (ray casts from the camera to the leg's bottom
edge, :meth:`InsertionScene.run_trial`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from viewsel_ros.errors import ConfigError
from viewsel_ros.sim.clutter import (
    CLUTTER_KINDS,
    ClutterItem,
    ClutterPool,
    clutter_bodies_xml,
    clutter_materials_xml,
    clutter_textures,
)
from viewsel_ros.sim.geometry import Ring, ViewSpec, ring_views
from viewsel_ros.sim.scene import Lighting, MujocoScene, body_speed, locked, visual_xml
from viewsel_ros.sim.textures import photo_texture, speckle_texture, texture_assets, tile_texture, wood_texture
from viewsel_ros.sim.scene import mujoco as _mj

#: Half width of the leg's square section (m).
LEG_HALF = 0.02
#: Leg length (m).
LEG_LEN = 0.30
#: Screw radius and length (m).
SCREW_R, SCREW_LEN = 0.004, 0.03
#: Half width of the square pre-drilled hole (m).
HOLE_HALF = 0.006
#: Table-top extent (x and y, m) and thickness; the hole is at the origin, the top surface at z=0.
PLATE_MIN, PLATE_MAX, PLATE_THICK = -0.10, 0.40, 0.05
#: A seated leg has its screw tip at least this deep below the plate surface (m).
DEPTH_OK = 0.027
#: A seated leg counts as upright up to this tilt (degrees).
TILT_OK_DEG = 2.0
#: Start height of the leg's bottom above the plate (m), descent speed (m/s), servo target at the end.
START_Z, DESCENT_SPEED, TARGET_Z = 0.055, 0.10, -0.006
#: Simulated time of a trial (s).
SIM_TIME = 0.9

BINARY_CLASSES = ("failure", "success")
FINE_CLASSES = ("failure", "rim", "success", "tilted")

@dataclass(frozen=True)
class InsertionState:
    """The true state of one insertion trial (what the ground-truth file records).

    Lengths are in millimetres, angles in degrees. ``offset_mm`` is the start offset of the leg's
    bottom centre from the hole centre (world x, y), ``tilt0_deg`` the start tilt; ``depth_mm``,
    ``tilt_deg``, ``tip_mm`` (screw tip) and ``leg_gap_mm`` (lowest corner of the leg's bottom above the
    plate) are read from the final simulation state. ``occlusion`` is, per view, the fraction of
    the detail points clutter hides; ``occluded`` the views where that is at least one half.
    """

    trial: int
    label: str
    fine_label: str
    intent: str
    offset_mm: tuple[float, float]
    tilt0_deg: float
    tilt_dir_deg: float
    yaw_deg: float
    depth_mm: float
    tilt_deg: float
    tip_mm: tuple[float, float, float]
    leg_gap_mm: float
    settled: bool
    occluded: tuple[str, ...]
    occlusion: dict[str, float]
    clutter: tuple[ClutterItem, ...]
    lighting: Lighting
    materials: dict[str, str]
    noise_std: float
    physics_s: float = field(default=0.0, compare=False)

    def to_dict(self) -> dict[str, Any]:
        return {
            "label": self.label, "fine_label": self.fine_label, "intent": self.intent,
            "offset_mm": [round(v, 3) for v in self.offset_mm], "tilt0_deg": round(self.tilt0_deg, 3),
            "tilt_dir_deg": round(self.tilt_dir_deg, 2), "yaw_deg": round(self.yaw_deg, 2),
            "depth_mm": round(self.depth_mm, 3), "tilt_deg": round(self.tilt_deg, 3),
            "tip_mm": [round(v, 3) for v in self.tip_mm], "leg_gap_mm": round(self.leg_gap_mm, 3),
            "settled": bool(self.settled), "occluded": list(self.occluded),
            "occlusion": {k: round(v, 3) for k, v in self.occlusion.items() if v > 0},
            "clutter": [c.to_dict() for c in self.clutter], "lighting": self.lighting.to_dict(),
            "materials": dict(self.materials), "noise_std": round(self.noise_std, 3),
        }


def classify(depth: float, tilt_deg: float, tip_xy: tuple[float, float], fine: bool = False) -> str:
    """The outcome class of a final state (``depth``: screw tip below the plate surface, m).

    Args:
        depth: screw tip depth below the plate surface (m; negative above it).
        tilt_deg: the leg's tilt from vertical.
        tip_xy: the screw tip's horizontal position (m; the hole is at the origin).
        fine: return the finer failure classes (``rim``, ``tilted``, ``failure``).

    Returns:
        ``success`` or ``failure`` (binary), or one of :data:`FINE_CLASSES`.
    """
    seated = depth >= DEPTH_OK
    if seated and tilt_deg <= TILT_OK_DEG:
        return "success"
    if not fine:
        return "failure"
    if seated:
        return "tilted"
    reach = HOLE_HALF + SCREW_R
    if depth > 0.001 or (abs(tip_xy[0]) < reach and abs(tip_xy[1]) < reach):
        return "rim"
    return "failure"


class InsertionScene(MujocoScene):
    """The IKEA-style peg-in-hole scene; see the module docstring.

    Args:
        seed: seed of the trial sequence.
        fine_classes: label failures as ``rim``/``tilted``/``failure`` instead of ``failure``.
        clutter: (min, max) number of clutter objects per trial (at most 8).
        aim_rate: probability that a clutter object is dropped in the line of sight of a random
            ``close`` or ``low`` view (30-80 % of the way from the camera to the hole, as the paper's
            obstacles were placed to block views); the others land anywhere 4-26 cm from the hole.
        **kwargs: image size, views, camera jitter and noise (:class:`MujocoScene`).

    Raises:
        ConfigError: MuJoCo is missing or an option is out of range.
    """

    key = "insertion"

    def __init__(self, *, seed: int = 0, fine_classes: bool = False, clutter: tuple[int, int] = (1, 4),
                 aim_rate: float = 0.5, **kwargs: Any) -> None:
        lo, hi = (int(clutter[0]), int(clutter[1]))
        if not 0 <= lo <= hi <= len(CLUTTER_KINDS):
            raise ConfigError("insertion: clutter", f"(min, max) = {clutter!r} is out of range",
                              f"use 0 <= min <= max <= {len(CLUTTER_KINDS)}")
        self.fine_classes = bool(fine_classes)
        self.classes = FINE_CLASSES if fine_classes else BINARY_CLASSES
        if not 0.0 <= float(aim_rate) <= 1.0:
            raise ConfigError("insertion: aim_rate", f"{aim_rate!r} is not a probability", "use 0..1")
        self.clutter = (lo, hi)
        self.aim_rate = float(aim_rate)
        super().__init__(seed=seed, **kwargs)
        m = self.model
        mj = _mj
        self._peg = mj.mj_name2id(m, mj.mjtObj.mjOBJ_BODY, "peg")
        self._screw = mj.mj_name2id(m, mj.mjtObj.mjOBJ_GEOM, "screw")
        self._detail_geoms = {self._screw, mj.mj_name2id(m, mj.mjtObj.mjOBJ_GEOM, "leg"),
                              mj.mj_name2id(m, mj.mjtObj.mjOBJ_GEOM, "screw_head")}
        self.pool = ClutterPool(self)
        self._mats = {name: mj.mj_name2id(m, mj.mjtObj.mjOBJ_MATERIAL, name) for name in self._material_names}
        self.state: InsertionState | None = None

    # ------------------------------------------------------------------ model
    _material_names = (
        "plate_birch", "plate_walnut", "plate_white", "plate_oak",
        "floor_tiles", "floor_carpet", "floor_gravel", "floor_boards",
        "leg_white", "leg_black", "leg_birch",
        "wall_paint", "wall_brick",
    )

    def _xml(self) -> tuple[str, dict[str, bytes]]:
        rng = np.random.default_rng(20240531)  # textures are part of the scene, not of a trial
        tex = {
            "t_birch": wood_texture(rng, (170, 130, 85), (225, 195, 150)),
            "t_walnut": wood_texture(rng, (60, 38, 22), (125, 85, 55)),
            "t_oak": wood_texture(rng, (130, 95, 55), (190, 150, 100)),
            "t_white": speckle_texture(rng, (190, 190, 186), (222, 222, 216)),
            "t_tiles": tile_texture(rng, (190, 185, 175), (120, 115, 110), tiles=4),
            "t_carpet": speckle_texture(rng, (60, 70, 95), (110, 120, 150)),
            "t_gravel": photo_texture("gravel", (50, 50, 50), (200, 195, 185)),
            "t_boards": wood_texture(rng, (110, 75, 45), (165, 120, 80)),
            "t_wall": speckle_texture(rng, (200, 200, 195), (230, 230, 225)),
            "t_wallbrick": photo_texture("brick", (90, 60, 50), (220, 190, 170)),
            **clutter_textures(rng),
        }
        tex_xml, assets = texture_assets(tex)
        plate_c = (PLATE_MIN + PLATE_MAX) / 2
        plate_h = (PLATE_MAX - PLATE_MIN) / 2
        t2 = PLATE_THICK / 2
        h = HOLE_HALF
        # the collision table top: four slabs around the square hole (invisible, group 3)
        slabs = [
            ((PLATE_MIN - h) / 2, plate_c, (-PLATE_MIN - h) / 2, plate_h),
            ((PLATE_MAX + h) / 2, plate_c, (PLATE_MAX - h) / 2, plate_h),
            (0.0, (PLATE_MIN - h) / 2, h, (-PLATE_MIN - h) / 2),
            (0.0, (PLATE_MAX + h) / 2, h, (PLATE_MAX - h) / 2),
        ]
        slab_xml = "\n".join(
            f'<geom name="slab_{i}" type="box" pos="{x} {y} {-t2}" size="{sx} {sy} {t2}" group="3" friction="0.6"/>'
            for i, (x, y, sx, sy) in enumerate(slabs))
        lh, ll = LEG_HALF, LEG_LEN
        xml = f"""
<mujoco model="viewsel_insertion">
  <compiler angle="radian"/>
  <option timestep="0.002" cone="elliptic" impratio="5"/>
  {visual_xml(1.0, (0.15, 0.15, 0.1))}
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.75 0.8 0.85" rgb2="0.35 0.38 0.42" width="64" height="64"/>
    {tex_xml}
    <material name="plate_birch" texture="t_birch" texrepeat="5 5" texuniform="true" specular="0.2" shininess="0.3"/>
    <material name="plate_walnut" texture="t_walnut" texrepeat="5 5" texuniform="true" specular="0.3" shininess="0.5"/>
    <material name="plate_white" texture="t_white" texrepeat="5 5" texuniform="true" specular="0.2" shininess="0.4"/>
    <material name="plate_oak" texture="t_oak" texrepeat="5 5" texuniform="true" specular="0.2" shininess="0.3"/>
    <material name="floor_tiles" texture="t_tiles" texrepeat="1.2 1.2" texuniform="true"/>
    <material name="floor_carpet" texture="t_carpet" texrepeat="4 4" texuniform="true"/>
    <material name="floor_gravel" texture="t_gravel" texrepeat="2 2" texuniform="true"/>
    <material name="floor_boards" texture="t_boards" texrepeat="1.5 1.5" texuniform="true"/>
    <material name="leg_white" rgba="0.92 0.92 0.9 1" specular="0.3" shininess="0.4"/>
    <material name="leg_black" rgba="0.18 0.13 0.1 1" specular="0.3" shininess="0.4"/>
    <material name="leg_birch" texture="t_birch" texrepeat="8 8" texuniform="true" specular="0.2"/>
    {clutter_materials_xml()}
    <material name="wall_paint" texture="t_wall" texrepeat="1 1" texuniform="true"/>
    <material name="wall_brick" texture="t_wallbrick" texrepeat="1.5 1.5" texuniform="true"/>
    <material name="metal" rgba="0.62 0.62 0.66 1" specular="0.9" shininess="0.8" reflectance="0.1"/>
    <material name="brass" rgba="0.85 0.68 0.3 1" specular="0.9" shininess="0.8"/>
    <material name="robot" rgba="0.25 0.27 0.3 1" specular="0.5" shininess="0.6"/>
    <material name="robot_orange" rgba="0.95 0.45 0.1 1" specular="0.4" shininess="0.5"/>
    <material name="hole" rgba="0.04 0.03 0.02 1" specular="0"/>
  </asset>
  <default>
    <default class="visual"><geom contype="0" conaffinity="0" density="0" group="1"/></default>
  </default>
  <worldbody>
    <light name="key" pos="1 -1 1.6" dir="-0.5 0.5 -0.7" cutoff="60" exponent="2" castshadow="true" diffuse="0.7 0.7 0.7"/>
    <light name="fill" pos="0.15 0.15 2.5" dir="0 0 -1" directional="true" castshadow="false" diffuse="0.2 0.2 0.2"/>
    <camera name="rig_camera" pos="0 -1 0.5" mode="fixed"/>
    <geom name="floor" type="plane" size="2.6 2.6 0.1" pos="0 0 {-PLATE_THICK}" material="floor_tiles" friction="0.8"/>
    <geom name="wall_n" class="visual" type="box" pos="0.15 2.2 1" size="2.4 0.02 1.4" material="wall_paint" rgba="0.8 0.8 0.78 1"/>
    <geom name="wall_s" class="visual" type="box" pos="0.15 -1.9 1" size="2.4 0.02 1.4" material="wall_paint" rgba="0.8 0.8 0.78 1"/>
    <geom name="wall_e" class="visual" type="box" pos="2.2 0.15 1" size="0.02 2.4 1.4" material="wall_paint" rgba="0.8 0.8 0.78 1"/>
    <geom name="wall_w" class="visual" type="box" pos="-1.9 0.15 1" size="0.02 2.4 1.4" material="wall_brick" rgba="1 1 1 1"/>
    <geom name="plate" class="visual" type="box" pos="{plate_c} {plate_c} {-t2}" size="{plate_h} {plate_h} {t2}" material="plate_birch"/>
    <geom name="hole" class="visual" type="box" pos="0 0 0.0001" size="{h} {h} 0.0002" material="hole"/>
    {slab_xml}
    <body name="peg" pos="0 0 0">
      <joint name="px" type="slide" axis="1 0 0" damping="30"/>
      <joint name="py" type="slide" axis="0 1 0" damping="30"/>
      <joint name="pz" type="slide" axis="0 0 1" damping="30"/>
      <joint name="rx" type="hinge" axis="1 0 0" damping="0.3"/>
      <joint name="ry" type="hinge" axis="0 1 0" damping="0.3"/>
      <geom name="leg" type="box" pos="0 0 {ll / 2}" size="{lh} {lh} {ll / 2}" mass="0.3" material="leg_white" friction="0.6"/>
      <geom name="screw" type="cylinder" pos="0 0 {-SCREW_LEN / 2}" size="{SCREW_R} {SCREW_LEN / 2}" mass="0.01" material="brass" friction="0.4"/>
      <geom name="screw_head" class="visual" type="cylinder" pos="0 0 0.0008" size="0.0075 0.001" material="metal"/>
      <geom name="finger_a" class="visual" type="box" pos="{lh + 0.006} 0 {ll - 0.035}" size="0.006 0.017 0.03" material="robot"/>
      <geom name="finger_b" class="visual" type="box" pos="{-lh - 0.006} 0 {ll - 0.035}" size="0.006 0.017 0.03" material="robot"/>
      <geom name="palm" class="visual" type="box" pos="0 0 {ll + 0.012}" size="0.036 0.026 0.012" material="robot"/>
      <geom name="wrist" class="visual" type="cylinder" pos="0 0 {ll + 0.05}" size="0.022 0.026" material="robot_orange"/>
      <geom name="forearm" class="visual" type="capsule" fromto="0 0 {ll + 0.075} -0.12 -0.16 {ll + 0.42}" size="0.028" material="robot"/>
    </body>
    {clutter_bodies_xml()}
  </worldbody>
  <actuator>
    <position name="ax" joint="px" kp="400"/>
    <position name="ay" joint="py" kp="400"/>
    <position name="az" joint="pz" kp="1500" forcerange="-12 12"/>
    <position name="arx" joint="rx" kp="6"/>
    <position name="ary" joint="ry" kp="6"/>
  </actuator>
</mujoco>
"""
        return xml, assets

    def default_views(self) -> list[ViewSpec]:
        """20 views on 4 rings (as in the paper's obstacle data set) plus one far generic view.

        Rings: ``close`` (0.2 m from the leg's bottom, 8° up), ``low`` (0.32 m, 35°), ``mid``
        (0.6 m from the leg's middle, 15°), ``high`` (0.5 m from the gripper, 55°), five views
        each, and ``generic`` (1.5 m from the table's centre, 28°).
        """
        return ring_views([
            Ring("close", (0.0, 0.0, 0.015), 0.20, 8.0, 5, azimuth0_deg=15.0),
            Ring("low", (0.0, 0.0, 0.01), 0.32, 35.0, 5, azimuth0_deg=51.0),
            Ring("mid", (0.0, 0.0, 0.15), 0.60, 15.0, 5, azimuth0_deg=0.0),
            Ring("high", (0.0, 0.0, 0.30), 0.50, 55.0, 5, azimuth0_deg=36.0),
            Ring("generic", (0.15, 0.15, 0.12), 1.5, 28.0, 1, azimuth0_deg=240.0, generic=True),
        ])

    def _light_centre(self) -> tuple[float, float, float]:
        return (0.1, 0.1, 0.0)

    def shift_object_spot(self, rng: np.random.Generator) -> tuple[tuple[float, float, float], float, float]:
        """The ``new_object`` shift's capsule (36 mm thick, 116 mm tall) stands on the table top in the
        line of sight of a random close view, 45-65 % of the way from the hole to that camera."""
        close = [v for v in self.views if v.ring == "close"] or list(self.views)
        cam = close[int(rng.integers(len(close)))].position
        t = rng.uniform(0.45, 0.65)
        radius, half_len = 0.018, 0.04
        return (cam[0] * t, cam[1] * t, radius + half_len), radius, half_len

    # ------------------------------------------------------------------ trials
    def sample_intent(self, rng: np.random.Generator) -> str:
        return "success" if rng.random() < 0.5 else "failure"

    @locked
    def run_trial(self, index: int, *, intent: str | None = None, offset_mm: tuple[float, float] | None = None,
                  tilt_deg: float | None = None, tilt_dir_deg: float | None = None,
                  n_clutter: int | None = None) -> InsertionState:
        """Run trial ``index``: sample the start, simulate, read the outcome.

        The start is drawn from ``intent``'s distribution (``"success"``: offset U(0, 3.5) mm, tilt
        U(0°, 4.5°) — the physics lets offsets up to about 3 mm slide in, so some of these fail;
        ``"failure"``: eight in ten start U(3, 14) mm off, the others tilted U(4.5°, 9°)); the
        label always comes from the final simulation state, never from the intent. Explicit ``offset_mm``,
        ``tilt_deg``, ``tilt_dir_deg`` and ``n_clutter`` override the draws (for tests and demos). Every
        draw is made whether or not it is overridden, so ``run_trial(i, intent=...)`` with the intent a
        ground-truth file records reproduces trial ``i`` of that bag exactly.

        Args:
            index: trial number (selects the random stream, :func:`~viewsel_ros.sim.geometry.trial_rng`).
            intent: ``"success"``/``"failure"``/``None`` (drawn 50/50).
            offset_mm: start offset (x, y) of the leg's bottom centre (the tilt pivot) from the hole centre.
            tilt_deg, tilt_dir_deg: start tilt and its direction (about the vertical).
            n_clutter: number of clutter objects.

        Returns:
            The :class:`InsertionState`; the scene then renders this trial (:meth:`render`).

        Raises:
            ConfigError: an unknown intent or too many clutter objects.
        """
        mj = _mj
        m, d = self.model, self.data
        rng = self._begin_trial(index)
        drawn = self.sample_intent(rng)  # always drawn, so that an explicit intent keeps the random stream
        if intent is None:
            intent = drawn
        if intent not in ("success", "failure"):
            raise ConfigError("insertion: intent", f"unknown intent {intent!r}", "use 'success' or 'failure'")
        # --- start state
        direction = rng.uniform(0, 2 * math.pi)
        if intent == "success":
            r, tilt = rng.uniform(0.0, 3.5), rng.uniform(0.0, 4.5)
        elif rng.random() < 0.8:
            r, tilt = rng.uniform(3.0, 14.0), rng.uniform(0.0, 4.5)
        else:
            r, tilt = rng.uniform(0.0, 3.0), rng.uniform(4.5, 9.0)
        off = (r * math.cos(direction), r * math.sin(direction))
        tdir = rng.uniform(0.0, 360.0)
        yaw = rng.uniform(-10.0, 10.0)
        if offset_mm is not None:
            off = (float(offset_mm[0]), float(offset_mm[1]))
        if tilt_deg is not None:
            tilt = float(tilt_deg)
        if tilt_dir_deg is not None:
            tdir = float(tilt_dir_deg)
        # --- materials and light
        materials = self._apply_materials(rng)
        lighting = self._apply_lighting(rng)
        # --- peg: yaw the joint frame, offset and tilt in that frame
        cy, sy = math.cos(math.radians(yaw) / 2), math.sin(math.radians(yaw) / 2)
        m.body_quat[self._peg] = (cy, 0.0, 0.0, sy)
        c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
        ox, oy = off[0] / 1000.0, off[1] / 1000.0
        jx, jy = c * ox + s * oy, -s * ox + c * oy  # world offset in the yawed frame
        t = math.radians(tilt)
        a = math.radians(tdir) - math.radians(yaw)
        # small-angle tilt about a horizontal axis: hinge rx then ry (in the yawed frame)
        rx, ry = -t * math.sin(a), t * math.cos(a)
        qadr = [m.jnt_qposadr[mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, n)] for n in ("px", "py", "pz", "rx", "ry")]
        start = np.array([jx, jy, START_Z, rx, ry])
        d.qpos[qadr] = start
        # --- clutter
        clutter = self._drop_clutter(rng, n_clutter)
        mj.mj_forward(m, d)
        # --- physics
        t0 = time.perf_counter()
        ctrl = start.copy()
        steps = int(round(SIM_TIME / m.opt.timestep))
        for i in range(steps):
            ctrl[2] = max(START_Z - DESCENT_SPEED * i * m.opt.timestep, TARGET_Z)
            d.ctrl[:] = ctrl
            mj.mj_step(m, d)
        physics_s = time.perf_counter() - t0
        # --- outcome from the state
        rot = d.xmat[self._peg].reshape(3, 3)
        tilt_final = math.degrees(math.acos(max(-1.0, min(1.0, float(rot[2, 2])))))
        tip = d.xpos[self._peg] + rot @ np.array([0.0, 0.0, -SCREW_LEN])
        corners = [d.xpos[self._peg] + rot @ np.array([sx * LEG_HALF, sy_ * LEG_HALF, 0.0])
                   for sx in (-1, 1) for sy_ in (-1, 1)]
        gap = min(float(p[2]) for p in corners)
        depth = -float(tip[2])
        label = classify(depth, tilt_final, (float(tip[0]), float(tip[1])), fine=self.fine_classes)
        fine = classify(depth, tilt_final, (float(tip[0]), float(tip[1])), fine=True)
        settled = body_speed(self, self._peg) < 0.05 and self.pool.settled(clutter)
        # --- which views the clutter hides the leg's bottom edge from
        # detail points: around the leg's bottom edge (2 mm up, inside the leg) and the screw's middle
        edge = [d.xpos[self._peg] + rot @ np.array([sx * LEG_HALF * 0.95, sy_ * LEG_HALF * 0.95, 0.002])
                for sx in (-1, 0, 1) for sy_ in (-1, 0, 1) if (sx, sy_) != (0, 0)]
        edge.append(d.xpos[self._peg] + rot @ np.array([0.0, 0.0, -SCREW_LEN / 2]))
        occlusion = {v.name: self.occluded_fraction(self.trial_pose(v.name), edge, self.pool.geom_set,
                                                    self._detail_geoms) for v in self.views}
        occluded = tuple(n for n, f in occlusion.items() if f >= 0.5)
        final_clutter = self.pool.final(clutter)
        self.state = InsertionState(
            trial=int(index), label=label, fine_label=fine, intent=intent, offset_mm=off, tilt0_deg=float(tilt),
            tilt_dir_deg=float(tdir), yaw_deg=float(yaw), depth_mm=depth * 1000.0, tilt_deg=tilt_final,
            tip_mm=tuple(float(v) * 1000.0 for v in tip), leg_gap_mm=gap * 1000.0, settled=settled,
            occluded=occluded, occlusion=occlusion, clutter=final_clutter, lighting=lighting,
            materials=materials, noise_std=self._noise, physics_s=physics_s)
        return self.state

    def _apply_materials(self, rng: np.random.Generator) -> dict[str, str]:
        m = self.model
        mj = _mj
        choice = {
            "plate": str(rng.choice(["plate_birch", "plate_walnut", "plate_white", "plate_oak"])),
            "floor": str(rng.choice(["floor_tiles", "floor_carpet", "floor_gravel", "floor_boards"])),
            "leg": str(rng.choice(["leg_white", "leg_black", "leg_birch"])),
        }
        for geom, mat in choice.items():
            m.geom_matid[mj.mj_name2id(m, mj.mjtObj.mjOBJ_GEOM, geom)] = self._mats[mat]
        tone = rng.uniform(0.55, 0.95, 3)
        for name in ("wall_n", "wall_s", "wall_e"):
            m.geom_rgba[mj.mj_name2id(m, mj.mjtObj.mjOBJ_GEOM, name)][:3] = tone
        return choice

    def _drop_clutter(self, rng: np.random.Generator, n: int | None) -> list[tuple[int, ClutterItem]]:
        """Drop ``n`` (default: a random number in the ``clutter`` range) objects around the hole."""
        if n is None:
            n = int(rng.integers(self.clutter[0], self.clutter[1] + 1))
        if not 0 <= n <= len(CLUTTER_KINDS):
            raise ConfigError("insertion: n_clutter", f"{n} is out of range", f"use 0..{len(CLUTTER_KINDS)}")

        low = [self._trial_poses[v.name].position for v in self.views if v.ring in ("close", "low")]

        def sample_xy(r: np.random.Generator, radius: float) -> tuple[float, float]:
            if low and r.random() < self.aim_rate:  # in the line of sight of a random close/low view
                cam = low[int(r.integers(len(low)))]
                t = r.uniform(0.3, 0.8)
                x, y = cam[0] * (1 - t), cam[1] * (1 - t)
                if math.hypot(x, y) >= radius + 0.04:  # clear of the leg
                    return x, y
            dist, az = r.uniform(radius + 0.04, 0.26), r.uniform(0, 2 * math.pi)
            return dist * math.cos(az), dist * math.sin(az)

        def ground_z(x: float, y: float) -> float:
            on_plate = PLATE_MIN < x < PLATE_MAX and PLATE_MIN < y < PLATE_MAX
            return 0.0 if on_plate else -PLATE_THICK

        return self.pool.drop(rng, n, sample_xy, ground_z,
                              keep_out=[p.position for p in self._trial_poses.values()])
