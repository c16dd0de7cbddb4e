"""A drawn (2-D, no physics) multi-view insertion rig: fast, deterministic trial data.

It stands in for the MuJoCo rig where physics is not needed: unit tests, CI without MuJoCo,
and the first-run demo. The scene is the paper's IKEA task seen from the side: a peg above a
plate with a hole. In a success the peg is seated (its tip below the plate surface, centred);
in a failure it rests on the rim (raised by the rim height, offset sideways). Each view is a
camera at an azimuth around the hole and a distance: the sideways offset appears scaled by
``|sin(phi - azimuth)|`` and every length by the view's zoom, so close views that look across
the offset see the outcome and far ones hardly do. Per trial, occluders (coloured boxes and
discs) are dropped in front of random views, the light level and clutter change, and pixel
noise is added — so which view is informative varies from trial to trial, as in the paper's
obstacle data set.

Everything is drawn with OpenCV from a seeded ``numpy`` generator: the same seed gives the same
bytes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from viewsel_ros.contract import Pose, View, ViewsConfig
from viewsel_ros.sim.geometry import look_at_quaternion

WIDTH, HEIGHT = 320, 240


@dataclass(frozen=True)
class DrawnView:
    name: str
    azimuth: float  # radians around the hole
    zoom: float  # pixels per millimetre
    elevation: float  # radians above the plate


@dataclass(frozen=True)
class DrawnTrialState:
    """The true state of one trial (the ground truth a generator writes)."""

    label: str
    offset_mm: float
    offset_dir: float
    lift_mm: float
    occluded: tuple[str, ...]
    light: float


def default_views(n_rings: int = 2, per_ring: int = 5, generic: bool = True) -> list[DrawnView]:
    """Views on rings around the hole (closer rings zoom more) plus one far generic view."""
    views = []
    for r in range(n_rings):
        zoom = 6.0 / (1 + r)
        elevation = math.radians(15 + 20 * r)
        for k in range(per_ring):
            az = 2 * math.pi * k / per_ring + r * math.pi / per_ring
            views.append(DrawnView(f"view_{len(views):02d}", az, zoom, elevation))
    if generic:
        views.append(DrawnView(f"view_{len(views):02d}", 0.3, 1.2, math.radians(30)))
    return views


def views_config(views: list[DrawnView], *, topic_prefix: str = "/viewsel") -> ViewsConfig:
    """The views file for a drawn rig: poses on a sphere around the hole, looking at it."""
    out = []
    for v in views:
        dist = 0.6 / v.zoom
        x = dist * math.cos(v.elevation) * math.cos(v.azimuth)
        y = dist * math.cos(v.elevation) * math.sin(v.azimuth)
        z = dist * math.sin(v.elevation)
        out.append(View(name=v.name, topic=f"{topic_prefix}/{v.name}/image",
                        pose=Pose((x, y, z), look_at_quaternion((x, y, z), (0.0, 0.0, 0.0))),
                        generic=v.zoom < 1.5))
    return ViewsConfig(views=tuple(out), frame_id="world")


class DrawnRig:
    """Draws trials of the insertion task from every view.

    Args:
        views: the cameras (default: :func:`default_views`).
        occlusion_rate: probability that a view is blocked by an occluder in a trial.
        seed: seed of the trial sequence.
    """

    def __init__(self, views: list[DrawnView] | None = None, occlusion_rate: float = 0.25, seed: int = 0) -> None:
        self.views = views if views is not None else default_views()
        self.occlusion_rate = occlusion_rate
        self.rng = np.random.default_rng(seed)

    def sample_state(self, label: str | None = None) -> DrawnTrialState:
        rng = self.rng
        if label is None:
            label = "success" if rng.random() < 0.5 else "failure"
        if label == "success":
            offset, lift = rng.uniform(0.0, 0.3), rng.uniform(-0.2, 0.2)
        else:
            offset, lift = rng.uniform(1.5, 3.5), rng.uniform(0.5, 1.0)
        occluded = tuple(v.name for v in self.views if rng.random() < self.occlusion_rate)
        return DrawnTrialState(label, float(offset), float(rng.uniform(0, 2 * math.pi)), float(lift),
                               occluded, float(rng.uniform(0.7, 1.2)))

    def render(self, state: DrawnTrialState, view: DrawnView) -> np.ndarray:
        """One RGB image (HEIGHT, WIDTH, 3) uint8 of ``state`` from ``view``."""
        rng = self.rng
        img = np.empty((HEIGHT, WIDTH, 3), np.uint8)
        img[:] = (np.array([150, 160, 170]) * state.light).clip(0, 255).astype(np.uint8)
        for _ in range(4):  # background clutter
            c = tuple(int(v) for v in rng.integers(60, 220, 3))
            p = (int(rng.integers(0, WIDTH)), int(rng.integers(0, HEIGHT // 2)))
            cv2.circle(img, p, int(rng.integers(5, 25)), c, -1)
        z = view.zoom * rng.uniform(0.95, 1.05)
        cx = WIDTH / 2 + rng.normal(0, 3)
        plate_y = HEIGHT * 0.62 + rng.normal(0, 2)
        cos_e = math.cos(view.elevation)
        # plate (seen as a slab) and hole (an ellipse squashed by the elevation)
        plate_col = tuple(int(v) for v in (np.array([120, 85, 50]) * state.light).clip(0, 255))
        cv2.rectangle(img, (0, int(plate_y)), (WIDTH, HEIGHT), plate_col, -1)
        hole_w = 4.0 * z
        hole_h = max(1.0, hole_w * math.sin(view.elevation))
        cv2.ellipse(img, (int(cx), int(plate_y + hole_h)), (int(hole_w), int(hole_h)), 0, 0, 360, (25, 20, 15), -1)
        # peg: a vertical leg with a screw tip; failure = lifted by the rim and offset sideways
        dx = state.offset_mm * math.sin(state.offset_dir - view.azimuth) * z
        lift = state.lift_mm * z * cos_e
        peg_w = 3.0 * z
        tip_y = plate_y + hole_h - lift
        peg_col = tuple(int(v) for v in (np.array([200, 200, 190]) * state.light).clip(0, 255))
        top = int(tip_y - 40 * z)
        cv2.rectangle(img, (int(cx + dx - peg_w), top), (int(cx + dx + peg_w), int(tip_y - 1.5 * z)), peg_col, -1)
        cv2.rectangle(img, (int(cx + dx - peg_w * 0.35), int(tip_y - 1.5 * z)),
                      (int(cx + dx + peg_w * 0.35), int(tip_y + 1.5 * z)), (90, 90, 95), -1)
        if state.label == "success":  # the seated tip is hidden by the plate's front edge
            cv2.rectangle(img, (0, int(plate_y + hole_h)), (WIDTH, HEIGHT), plate_col, -1)
        if view.name in state.occluded:
            c = tuple(int(v) for v in rng.integers(30, 230, 3))
            w, h = int(rng.uniform(0.25, 0.4) * WIDTH), int(rng.uniform(0.3, 0.5) * HEIGHT)
            x0 = int(cx - w / 2 + rng.normal(0, 10))
            y0 = int(plate_y - h / 2 + rng.normal(0, 10))
            if rng.random() < 0.5:
                cv2.rectangle(img, (x0, y0), (x0 + w, y0 + h), c, -1)
            else:
                cv2.circle(img, (x0 + w // 2, y0 + h // 2), max(w, h) // 2, c, -1)
        noise = rng.normal(0, 4, img.shape)
        return np.clip(img.astype(np.float32) + noise, 0, 255).astype(np.uint8)

    def trial(self, label: str | None = None) -> tuple[DrawnTrialState, dict[str, np.ndarray]]:
        """Sample a trial and render it from every view."""
        state = self.sample_state(label)
        return state, {v.name: self.render(state, v) for v in self.views}


def write_drawn_bag(path, trials: int = 40, seed: int = 0, *, views: list[DrawnView] | None = None,
                    occlusion_rate: float = 0.25, image_format: str = "rgb8", progress=None):
    """Generate a contract bag of the drawn rig at ``path`` (balanced labels), and its views file.

    Returns:
        (views config, list of per-trial :class:`DrawnTrialState`).
    """
    from viewsel_ros.io.bags import ContractWriter

    rig = DrawnRig(views, occlusion_rate=occlusion_rate, seed=seed)
    config = views_config(rig.views)
    states = []
    labels = ["success", "failure"] * (trials // 2) + ["success"] * (trials % 2)
    rig.rng.shuffle(labels)
    with ContractWriter(path, config, image_format=image_format) as writer:
        for i, label in enumerate(labels):
            state, images = rig.trial(label)
            writer.write_trial(f"trial_{i:04d}", images, label=state.label)
            states.append(state)
            if progress is not None:
                progress(i + 1, trials, f"trial_{i:04d}")
    return config, states
