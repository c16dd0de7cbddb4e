"""The two-sided scene (MuJoCo), after the paper's quadrotor surveillance task (car break-in).

A toy car (0.76 m long, front towards +x, on the ground plane ``z = 0``) has a door handle on each
side, mounted low on the door, under the car's wider shoulder line. A mannequin stands on one side
(left = +y or right = -y, random) and reaches for that side's handle. Each trial:

1. Random start: side, the mannequin's place along the car, where it aims its hand — *on* the
   handle (intent ``success``) or beside it (intent ``failure``: 8-15 cm ahead of or behind the
   handle, a little off the door) — plus paint colour, ground, light, clutter on the ground,
   camera jitter and pixel noise.
2. Physics: the hand is a sphere on three servoed slide joints that moves in from the side and
   pushes towards its target (0.7 s simulated).
3. Outcome, read from the simulation state: ``success`` if the hand touches the handle
   (a MuJoCo contact between the hand and a handle geom), ``failure`` otherwise.

The ground truth's ``occluded`` lists the views from which clutter or the mannequin's own body
hides the detail (ray casts to the handle and the hand).

The detail (hand on the handle or beside it) is visible only from the mannequin's side: the car's
shoulder hides the handles from above, from the front and from behind, and the other side's views
look at the other, empty handle. A front view shows which side the mannequin is on — the paper's
information-optimising view that points to the outcome-classifying view.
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
from viewsel_ros.sim.textures import photo_texture, speckle_texture, texture_assets, tile_texture
from viewsel_ros.sim.scene import mujoco as _mj

#: Handle centre (x, |y|, z) in the car frame (m); the handle is a bar along x.
HANDLE = (0.02, 0.176, 0.15)
#: Half length and radius of the handle bar (m).
HANDLE_HALF, HANDLE_R = 0.035, 0.008
#: Hand radius (m).
HAND_R = 0.022
#: Distance of the mannequin's feet from the car's centre line (m).
AGENT_Y = 0.55
#: Simulated time of a trial (s) and the time the hand takes to move in.
SIM_TIME, REACH_TIME = 0.7, 0.4
CLASSES = ("failure", "success")
_CLUTTER_SCALE = 1.6
#: Car paint colours (RGB in [0, 1]); a trial jitters one of them.
_PAINTS = ((0.75, 0.08, 0.08), (0.1, 0.2, 0.6), (0.7, 0.72, 0.75), (0.92, 0.92, 0.9), (0.08, 0.08, 0.1),
           (0.1, 0.4, 0.2), (0.9, 0.75, 0.1), (0.45, 0.3, 0.2))


@dataclass(frozen=True)
class TwoSidedState:
    """The true state of one two-sided trial (lengths in mm, in the world frame)."""

    trial: int
    label: str
    intent: str
    side: str
    agent_x_mm: float
    target_mm: tuple[float, float, float]
    hand_mm: tuple[float, float, float]
    hand_to_handle_mm: float
    touching: bool
    settled: bool
    occluded: tuple[str, ...]
    occlusion: dict[str, float]
    clutter: tuple[ClutterItem, ...]
    lighting: Lighting
    materials: dict[str, str]
    paint: tuple[float, float, float]
    noise_std: float
    physics_s: float = field(default=0.0, compare=False)

    @property
    def fine_label(self) -> str:
        return self.label

    def to_dict(self) -> dict[str, Any]:
        return {
            "label": self.label, "intent": self.intent, "side": self.side,
            "agent_x_mm": round(self.agent_x_mm, 2), "target_mm": [round(v, 2) for v in self.target_mm],
            "hand_mm": [round(v, 2) for v in self.hand_mm], "hand_to_handle_mm": round(self.hand_to_handle_mm, 2),
            "touching": bool(self.touching), "settled": bool(self.settled), "occluded": list(self.occluded),
            "occlusion": {k: round(v, 3) for k, v in self.occlusion.items() if v > 0},
            "clutter": [c.to_dict() for c in self.clutter], "lighting": self.lighting.to_dict(),
            "materials": dict(self.materials), "paint": [round(v, 3) for v in self.paint],
            "noise_std": round(self.noise_std, 3),
        }


class TwoSidedScene(MujocoScene):
    """The car / door-handle scene; see the module docstring.

    Args:
        seed: seed of the trial sequence.
        clutter: (min, max) number of clutter objects on the ground per trial (at most 8).
        **kwargs: image size, views, camera jitter and noise (:class:`MujocoScene`).

    Raises:
        ConfigError: MuJoCo is missing or an option is out of range.
    """

    key = "two_sided"
    classes = CLASSES

    def __init__(self, *, seed: int = 0, clutter: tuple[int, int] = (0, 3), **kwargs: Any) -> None:
        lo, hi = (int(clutter[0]), int(clutter[1]))
        if not 0 <= lo <= hi <= len(CLUTTER_KINDS):
            raise ConfigError("two_sided: clutter", f"(min, max) = {clutter!r} is out of range",
                              f"use 0 <= min <= max <= {len(CLUTTER_KINDS)}")
        self.clutter = (lo, hi)
        super().__init__(seed=seed, **kwargs)
        m = self.model
        obj = _mj.mjtObj
        self.pool = ClutterPool(self, _CLUTTER_SCALE)
        self._hand_body = _mj.mj_name2id(m, obj.mjOBJ_BODY, "hand")
        self._hand = _mj.mj_name2id(m, obj.mjOBJ_GEOM, "hand")
        self._handles = {_mj.mj_name2id(m, obj.mjOBJ_GEOM, n) for n in ("handle_left", "handle_right")}
        self._body = {_mj.mj_name2id(m, obj.mjOBJ_GEOM, n) for n in ("torso", "head", "leg_a", "leg_b", "arm_other")}
        self._agent_mocap = int(m.body_mocapid[_mj.mj_name2id(m, obj.mjOBJ_BODY, "agent")])
        self._paint_geoms = [_mj.mj_name2id(m, obj.mjOBJ_GEOM, n) for n in ("body_low", "body_shoulder", "bonnet")]
        self._mats = {n: _mj.mj_name2id(m, obj.mjOBJ_MATERIAL, n) for n in
                      ("ground_asphalt", "ground_gravel", "ground_grass", "ground_tiles",
                       "shirt_plain", "shirt_checks", "shirt_stripes")}
        self._qadr = [int(m.jnt_qposadr[_mj.mj_name2id(m, obj.mjOBJ_JOINT, n)]) for n in ("hx", "hy", "hz")]
        self.state: TwoSidedState | None = None

    # ------------------------------------------------------------------ model
    def _xml(self) -> tuple[str, dict[str, bytes]]:
        rng = np.random.default_rng(20240601)
        tex = {
            "t_asphalt": speckle_texture(rng, (45, 45, 48), (110, 110, 112)),
            "t_gravel": photo_texture("gravel", (60, 55, 50), (200, 195, 185)),
            "t_grass": photo_texture("grass", (30, 60, 20), (140, 190, 90)),
            "t_tiles": tile_texture(rng, (170, 160, 150), (130, 120, 110), tiles=4),
            "t_wall": photo_texture("brick", (90, 60, 50), (220, 190, 170)),
            "t_shirt_checks": tile_texture(rng, (200, 40, 40), (240, 240, 240), size=64, tiles=4, grout=(30, 30, 30)),
            **clutter_textures(rng),
        }
        tex_xml, assets = texture_assets(tex)
        hx, hy, hz = HANDLE
        sides = []
        for name, sgn in (("left", 1), ("right", -1)):
            y = sgn * hy
            ys = sgn * (0.16 + 0.005)
            sides.append(
                f'<geom name="handle_{name}" type="capsule" fromto="{hx - HANDLE_HALF} {y} {hz} {hx + HANDLE_HALF} {y} {hz}" '
                f'size="{HANDLE_R}" material="chrome"/>'
                f'<geom name="post_{name}_a" class="visual" type="box" pos="{hx - HANDLE_HALF + 0.006} {(y + ys) / 2} {hz}" '
                f'size="0.004 {abs(y - ys) / 2} 0.005" material="chrome"/>'
                f'<geom name="post_{name}_b" class="visual" type="box" pos="{hx + HANDLE_HALF - 0.006} {(y + ys) / 2} {hz}" '
                f'size="0.004 {abs(y - ys) / 2} 0.005" material="chrome"/>'
                f'<geom name="seam_{name}" class="visual" type="box" pos="{hx - 0.09} {sgn * 0.1605} 0.18" '
                f'size="0.002 0.001 0.09" rgba="0.1 0.1 0.1 1"/>'
                f'<geom name="mirror_{name}" class="visual" type="box" pos="0.17 {sgn * 0.215} 0.36" '
                f'size="0.015 0.03 0.02" material="trim"/>')
        wheels = "".join(
            f'<geom name="wheel_{i}" class="visual" type="cylinder" pos="{x} {y} 0.07" euler="1.5708 0 0" '
            f'size="0.07 0.028" material="tyre"/>'
            for i, (x, y) in enumerate([(0.23, 0.15), (0.23, -0.15), (-0.23, 0.15), (-0.23, -0.15)]))
        xml = f"""
<mujoco model="viewsel_two_sided">
  <compiler angle="radian"/>
  <option timestep="0.002" cone="elliptic" impratio="5"/>
  {visual_xml(1.5, (0.0, 0.0, 0.25))}
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.7 0.8 0.95" rgb2="0.3 0.35 0.45" width="64" height="64"/>
    {tex_xml}
    <material name="ground_asphalt" texture="t_asphalt" texrepeat="1.5 1.5" texuniform="true"/>
    <material name="ground_gravel" texture="t_gravel" texrepeat="1 1" texuniform="true"/>
    <material name="ground_grass" texture="t_grass" texrepeat="1 1" texuniform="true"/>
    <material name="ground_tiles" texture="t_tiles" texrepeat="0.8 0.8" texuniform="true"/>
    <material name="wall" texture="t_wall" texrepeat="0.8 0.8" texuniform="true"/>
    <material name="paint" rgba="0.7 0.1 0.1 1" specular="0.6" shininess="0.7" reflectance="0.05"/>
    <material name="glass" rgba="0.12 0.15 0.2 1" specular="0.9" shininess="0.9" reflectance="0.1"/>
    <material name="chrome" rgba="0.8 0.8 0.82 1" specular="1" shininess="0.9"/>
    <material name="trim" rgba="0.08 0.08 0.09 1" specular="0.3"/>
    <material name="tyre" rgba="0.05 0.05 0.05 1" specular="0.1"/>
    <material name="skin" rgba="0.85 0.65 0.5 1" specular="0.2"/>
    <material name="glove" rgba="0.15 0.8 0.95 1" specular="0.3"/>
    <material name="trousers" rgba="0.15 0.2 0.35 1"/>
    <material name="shirt_plain" rgba="0.2 0.5 0.3 1"/>
    <material name="shirt_checks" texture="t_shirt_checks" texrepeat="6 6" texuniform="true"/>
    <material name="shirt_stripes" texture="t_stripes" texrepeat="6 6" texuniform="true" rgba="0.9 0.8 0.2 1"/>
    {clutter_materials_xml(_CLUTTER_SCALE)}
  </asset>
  <default>
    <default class="visual"><geom contype="0" conaffinity="0" density="0" group="1"/></default>
  </default>
  <worldbody>
    <light name="key" pos="1 -1 2" dir="-0.5 0.5 -0.7" cutoff="60" exponent="2" castshadow="true" diffuse="0.7 0.7 0.7"/>
    <light name="fill" pos="0 0 3" dir="0 0 -1" directional="true" castshadow="false" diffuse="0.2 0.2 0.2"/>
    <camera name="rig_camera" pos="2 0 0.5" mode="fixed"/>
    <geom name="ground" type="plane" size="4 4 0.1" material="ground_asphalt" friction="0.8"/>
    <geom name="wall_n" class="visual" type="box" pos="0 3.5 1.2" size="4 0.05 1.2" material="wall"/>
    <geom name="wall_w" class="visual" type="box" pos="-3.5 0 1.2" size="0.05 4 1.2" material="wall"/>
    <geom name="pillar" class="visual" type="box" pos="2.6 -2.6 1.0" size="0.2 0.2 1.0" rgba="0.6 0.6 0.6 1"/>
    <geom name="body_low" type="box" pos="0 0 0.14" size="0.36 0.16 0.06" material="paint"/>
    <geom name="body_shoulder" type="box" pos="0 0 0.26" size="0.38 0.222 0.06" material="paint"/>
    <geom name="bonnet" class="visual" type="box" pos="0.25 0 0.325" size="0.13 0.2 0.006" material="paint"/>
    <geom name="cabin" class="visual" type="box" pos="-0.05 0 0.38" size="0.19 0.17 0.06" material="glass"/>
    <geom name="roof" class="visual" type="box" pos="-0.05 0 0.445" size="0.17 0.155 0.008" material="trim"/>
    <geom name="bumper_f" class="visual" type="box" pos="0.385 0 0.13" size="0.01 0.17 0.03" material="trim"/>
    <geom name="bumper_r" class="visual" type="box" pos="-0.385 0 0.13" size="0.01 0.17 0.03" material="trim"/>
    <geom name="lamp_l" class="visual" type="box" pos="0.382 0.15 0.25" size="0.004 0.04 0.02" rgba="1 1 0.85 1"/>
    <geom name="lamp_r" class="visual" type="box" pos="0.382 -0.15 0.25" size="0.004 0.04 0.02" rgba="1 1 0.85 1"/>
    {"".join(sides)}
    {wheels}
    <body name="agent" mocap="true" pos="0 {AGENT_Y} 0">
      <geom name="leg_a" class="visual" type="capsule" fromto="0.05 0 0.0 0.05 0 0.28" size="0.028" material="trousers"/>
      <geom name="leg_b" class="visual" type="capsule" fromto="-0.05 0 0.0 -0.05 0 0.28" size="0.028" material="trousers"/>
      <geom name="torso" class="visual" type="capsule" fromto="0 0 0.32 0 0 0.5" size="0.075" material="shirt_plain"/>
      <geom name="head" class="visual" type="sphere" pos="0 0 0.63" size="0.06" material="skin"/>
      <geom name="arm_other" class="visual" type="capsule" fromto="-0.09 0 0.52 -0.1 0 0.33" size="0.022" material="shirt_plain"/>
      <site name="shoulder" pos="0.08 0 0.52" size="0.01"/>
    </body>
    <body name="hand" pos="0 0.4 0.15">
      <joint name="hx" type="slide" axis="1 0 0" damping="20"/>
      <joint name="hy" type="slide" axis="0 1 0" damping="20"/>
      <joint name="hz" type="slide" axis="0 0 1" damping="20"/>
      <geom name="hand" type="sphere" size="{HAND_R}" mass="0.2" material="glove" friction="1"/>
      <site name="wrist" pos="0 0 0" size="0.005"/>
    </body>
    {clutter_bodies_xml(_CLUTTER_SCALE)}
  </worldbody>
  <tendon>
    <spatial name="arm" width="0.016" material="shirt_plain">
      <site site="shoulder"/><site site="wrist"/>
    </spatial>
  </tendon>
  <actuator>
    <position name="ahx" joint="hx" kp="300" forcerange="-8 8"/>
    <position name="ahy" joint="hy" kp="300" forcerange="-8 8"/>
    <position name="ahz" joint="hz" kp="300" forcerange="-8 8"/>
  </actuator>
</mujoco>
"""
        return xml, assets

    def default_views(self) -> list[ViewSpec]:
        """20 views on 4 rings plus one far generic view.

        Rings: ``around`` (8 views all around the car, 1.1 m, 15° up; ``view_00`` is the front
        view), ``left`` and ``right`` (4 views each over a 70° arc facing that side's handle, 0.26 m,
        10° up), ``high`` (4 views, 0.9 m, 50° up), and ``generic`` (far front view, 2.6 m, 30° up).
        """
        hx, hy, hz = HANDLE
        return ring_views([
            Ring("around", (0.0, 0.0, 0.22), 1.1, 15.0, 8, azimuth0_deg=0.0),
            Ring("left", (hx, hy, hz), 0.26, 10.0, 4, azimuth0_deg=55.0, span_deg=70.0),
            Ring("right", (hx, -hy, hz), 0.26, 10.0, 4, azimuth0_deg=-125.0, span_deg=70.0),
            Ring("high", (0.0, 0.0, 0.22), 0.9, 50.0, 4, azimuth0_deg=0.0),
            Ring("generic", (0.0, 0.0, 0.25), 2.6, 30.0, 1, azimuth0_deg=0.0, generic=True),
        ])

    def _light_centre(self) -> tuple[float, float, float]:
        return (0.0, 0.0, 0.0)

    def shift_object_spot(self, rng: np.random.Generator) -> tuple[tuple[float, float, float], float, float]:
        """The ``new_object`` shift's capsule (70 mm thick, 190 mm tall) stands on the ground in front of
        the door handle of a random side, 10-14 cm out from the door."""
        hx, hy, _ = HANDLE
        sgn = 1.0 if rng.random() < 0.5 else -1.0
        radius, half_len = 0.035, 0.06
        return (hx + rng.uniform(-0.08, 0.08), sgn * (hy + rng.uniform(0.10, 0.14)), radius + half_len), radius, half_len

    # ------------------------------------------------------------------ trials
    @locked
    def run_trial(self, index: int, *, intent: str | None = None, side: str | None = None,
                  target_offset_mm: tuple[float, float, float] | None = None,
                  n_clutter: int | None = None) -> TwoSidedState:
        """Run trial ``index``: sample the start, move the hand, read the outcome (contact).

        Every draw is made whether or not an argument overrides it, so ``run_trial(i, intent=...)``
        with the intent a ground-truth file records reproduces trial ``i`` of that bag exactly.

        Args:
            index: trial number (selects the random stream).
            intent: ``"success"`` (aim at the handle: ±10 mm along it, pressing 4-10 mm in),
                ``"failure"`` (aim 80-150 mm ahead of or behind it, 0-20 mm off the door), or
                ``None`` (50/50).
            side: ``"left"`` (+y) or ``"right"`` (-y); default random.
            target_offset_mm: explicit hand target relative to the handle centre (x along the car,
                y away from the door, z up), overriding the intent's draw.
            n_clutter: number of clutter objects on the ground.

        Returns:
            The :class:`TwoSidedState`.

        Raises:
            ConfigError: an unknown intent or side, or too many clutter objects.
        """
        mj = _mj
        m, d = self.model, self.data
        rng = self._begin_trial(index)
        # always drawn, so that an explicit intent or side keeps the rest of the random stream
        drawn_intent = "success" if rng.random() < 0.5 else "failure"
        drawn_side = "left" if rng.random() < 0.5 else "right"
        intent = drawn_intent if intent is None else intent
        side = drawn_side if side is None else side
        if intent not in ("success", "failure"):
            raise ConfigError("two_sided: intent", f"unknown intent {intent!r}", "use 'success' or 'failure'")
        if side not in ("left", "right"):
            raise ConfigError("two_sided: side", f"unknown side {side!r}", "use 'left' or 'right'")
        sgn = 1.0 if side == "left" else -1.0
        hx, hy, hz = HANDLE
        if intent == "success":
            off = (rng.uniform(-10, 10), rng.uniform(-10, -4), rng.uniform(-4, 4))
        else:
            off = (rng.choice([-1.0, 1.0]) * rng.uniform(80, 150), rng.uniform(0, 20), rng.uniform(-15, 15))
        if target_offset_mm is not None:
            off = tuple(float(v) for v in target_offset_mm)
        # y: away from the door = +y on the left side, -y on the right; the hand's surface rests at the
        # handle's outer side when off[1] = 0
        target = np.array([hx + off[0] / 1000.0, sgn * (hy + HANDLE_R + HAND_R + off[1] / 1000.0),
                           hz + off[2] / 1000.0])
        agent_x = float(rng.uniform(0.12, 0.22) * rng.choice([-1.0, 1.0]) + hx)
        # materials, light, agent
        materials = self._apply_materials(rng)
        base = _PAINTS[int(rng.integers(len(_PAINTS)))]
        paint = tuple(float(np.clip(v + rng.uniform(-0.06, 0.06), 0.02, 0.98)) for v in base)
        for g in self._paint_geoms:
            m.geom_rgba[g] = (*paint, 1.0)
        lighting = self._apply_lighting(rng)
        d.mocap_pos[self._agent_mocap] = (agent_x, sgn * AGENT_Y, 0.0)
        yaw = (-math.pi / 2 if side == "left" else math.pi / 2) + rng.uniform(-0.3, 0.3)
        d.mocap_quat[self._agent_mocap] = (math.cos(yaw / 2), 0, 0, math.sin(yaw / 2))
        # the hand starts out from the door and moves in
        start = target + np.array([0.0, sgn * 0.14, 0.05])
        hand0 = np.array([0.0, 0.4, 0.15])  # the hand body's position in the XML (joint origin)
        d.qpos[self._qadr] = start - hand0
        clutter = self._drop_clutter(rng, n_clutter)
        mj.mj_forward(m, d)
        t0 = time.perf_counter()
        steps = int(round(SIM_TIME / m.opt.timestep))
        for i in range(steps):
            f = min(1.0, i * m.opt.timestep / REACH_TIME)
            f = f * f * (3 - 2 * f)
            d.ctrl[:3] = (start + (target - start) * f) - hand0
            mj.mj_step(m, d)
        physics_s = time.perf_counter() - t0
        touching = any({int(c.geom1), int(c.geom2)} & self._handles and self._hand in (int(c.geom1), int(c.geom2))
                       for c in d.contact[:d.ncon])
        hand = d.xpos[self._hand_body].copy()
        handle_c = np.array([hx, sgn * hy, hz])
        along = np.clip(hand[0] - hx, -HANDLE_HALF, HANDLE_HALF)
        gap = float(np.linalg.norm(hand - (handle_c + np.array([along, 0, 0]))) - HAND_R - HANDLE_R)
        label = "success" if touching else "failure"
        settled = body_speed(self, self._hand_body) < 0.05 and self.pool.settled(clutter)
        points = [handle_c + np.array([dx, sgn * HANDLE_R, 0.0]) for dx in (-0.03, 0.0, 0.03)]
        points += [hand + np.array([0.0, sgn * HAND_R * 0.7, dz]) for dz in (-0.01, 0.01)]
        occlusion = {v.name: self.occluded_fraction(self.trial_pose(v.name), points, self.pool.geom_set | self._body,
                                                 self._handles | {self._hand})
                     for v in self.views}
        occluded = tuple(n for n, f in occlusion.items() if f >= 0.5)
        self.state = TwoSidedState(
            trial=int(index), label=label, intent=intent, side=side, agent_x_mm=agent_x * 1000.0,
            target_mm=tuple(float(v) * 1000.0 for v in target), hand_mm=tuple(float(v) * 1000.0 for v in hand),
            hand_to_handle_mm=gap * 1000.0, touching=bool(touching), settled=settled, occluded=occluded,
            occlusion=occlusion, clutter=self.pool.final(clutter), lighting=lighting, materials=materials,
            paint=paint, noise_std=self._noise, physics_s=physics_s)  # type: ignore[arg-type]
        return self.state

    def _apply_materials(self, rng: np.random.Generator) -> dict[str, str]:
        m = self.model
        obj = _mj.mjtObj
        choice = {"ground": str(rng.choice(["ground_asphalt", "ground_gravel", "ground_grass", "ground_tiles"])),
                  "torso": str(rng.choice(["shirt_plain", "shirt_checks", "shirt_stripes"]))}
        for geom, mat in choice.items():
            m.geom_matid[_mj.mj_name2id(m, obj.mjOBJ_GEOM, geom)] = self._mats[mat]
        sleeve = self._mats[choice["torso"]]
        m.geom_matid[_mj.mj_name2id(m, obj.mjOBJ_GEOM, "arm_other")] = sleeve
        m.tendon_matid[0] = sleeve
        return choice

    def _drop_clutter(self, rng: np.random.Generator, n: int | None) -> list[tuple[int, ClutterItem]]:
        if n is None:
            n = int(rng.integers(self.clutter[0], self.clutter[1] + 1))
        if not 0 <= n <= len(CLUTTER_KINDS):
            raise ConfigError("two_sided: n_clutter", f"{n} is out of range", f"use 0..{len(CLUTTER_KINDS)}")

        def sample_xy(r: np.random.Generator, radius: float) -> tuple[float, float]:
            while True:  # on the ground around the car, clear of the car and the mannequin
                x, y = r.uniform(-1.0, 1.0), r.uniform(-1.0, 1.0)
                if abs(x) > 0.45 + radius or abs(y) > 0.7 + radius:
                    return x, y

        return self.pool.drop(rng, n, sample_xy, lambda x, y: 0.0,
                              keep_out=[p.position for p in self._trial_poses.values()])
