"""Clutter: everyday objects (after YCB) dropped at random into a MuJoCo scene per trial.

A scene's model holds one free body per :data:`CLUTTER_KINDS` entry (:func:`clutter_bodies_xml`),
parked out of sight, with the materials of :data:`CLUTTER_MATERIALS` (:func:`clutter_materials_xml`,
textures from :func:`clutter_textures`); per trial a :class:`ClutterPool` drops a random subset of
them, each with a random colour and material, and reports where they came to rest
(:class:`ClutterItem`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from viewsel_ros.sim.scene import MujocoScene, body_speed, mujoco
from viewsel_ros.sim.textures import dots_texture, photo_texture, speckle_texture, stripe_texture, tile_texture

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
