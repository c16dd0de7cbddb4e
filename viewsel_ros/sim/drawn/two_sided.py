"""A drawn (2-D, no physics) two-sided scene after the paper's car/quadrotor surveillance task.

A car stands in the middle; a person stands by the driver's door on its left or on its right side
(random per trial, balanced). The outcome is whether the person is *breaking in* (a hand on the
door handle, label ``"failure"``) or *just standing* (arms down, label ``"success"``), balanced and
independent of the side. Five cameras look at the car as in the paper's Fig. 3: ``front``,
``front_left``, ``front_right``, ``left`` and ``right``.

What each view can tell:

* a view on the person's side (``left``/``front_left`` for a person on the left) sees the whole
  person in front of the car, and the arm either hanging or reaching to the handle: the outcome;
* a view on the other side sees the car's other flank; the person is behind the car, only the head
  shows above the roof (as the paper notes for its less informative views), the arm is hidden: the
  side, but not the outcome;
* ``front`` sees the person beside the car (so the side) but not the arm, which the side mirror and
  the person's own body hide from the front: the side, never the outcome.

So no single view is right on more than about 3/4 of the trials, while a selector that first looks
at any view (the IOV: it shows the side) and then picks a view on the person's side (the OCV) can
be right on nearly all of them: the case where active selection beats static selection.

Geometry: the car is a box (length along +x = forward, width along y, +y = the car's left) with a
cabin on top; a camera at azimuth ``az`` (0 = in front) projects orthographically, ``u = p . r``
with ``r = (-sin az, cos az)`` and depth ``p . d`` with ``d = (cos az, sin az)``. The person on the
camera's side is drawn after the car, the other one before it (so the car hides everything of them
below the roof line). Per trial the person's position, clothes and skin tone, the car colour, the
light and (per view) the camera framing vary a little, and pixel noise is added.

Everything is drawn with OpenCV from a seeded ``numpy`` generator: the same seed gives the same
bytes. Images are 240 x 240 RGB (the backbone's centre crop keeps the whole scene).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from viewsel_ros.contract import Pose, View, ViewsConfig
from viewsel_ros.sim.geometry import look_at_quaternion

SIZE = 240
SUCCESS, FAILURE = "success", "failure"
SIDES = ("left", "right")

# car (metres): body box, cabin box on top, door handle on each flank
CAR_LEN, CAR_W, BODY_Z0, BODY_Z1 = 3.6, 1.7, 0.32, 1.0
CABIN_X0, CABIN_X1, CABIN_Z1 = -1.1, 0.6, 1.42
HANDLE_X, HANDLE_Z = -0.15, 0.9
WHEEL_X, WHEEL_R = 1.15, 0.32
# person (metres): stands by the driver's door, facing the car
PERSON_X, PERSON_GAP = -0.75, 0.42
HIP_Z, SHOULDER_Z, HEAD_Z, HEAD_R, TORSO_W = 0.92, 1.42, 1.62, 0.15, 0.42

CAR_COLOURS = ((170, 35, 35), (150, 40, 45))
SHIRTS = ((40, 90, 200), (60, 150, 70), (150, 60, 170))
PANTS = ((40, 40, 70), (70, 50, 40), (30, 30, 30))


@dataclass(frozen=True)
class TwoSidedView:
    """One camera: its name and azimuth (radians, 0 = in front of the car, +pi/2 = its left)."""

    name: str
    azimuth: float
    distance: float = 6.0
    height: float = 1.6


@dataclass(frozen=True)
class TwoSidedState:
    """The true state of one trial."""

    label: str
    side: str
    person_dx: float
    car_colour: tuple[int, int, int]
    shirt: tuple[int, int, int]
    pants: tuple[int, int, int]
    skin: tuple[int, int, int]
    light: float


def default_views() -> list[TwoSidedView]:
    """The paper's five quadrotor viewpoints: front, the two front corners and the two sides."""
    q = math.pi / 4
    return [TwoSidedView("front", 0.0), TwoSidedView("front_left", q), TwoSidedView("front_right", -q),
            TwoSidedView("left", 2 * q), TwoSidedView("right", -2 * q)]


def views_config(views: Sequence[TwoSidedView] | None = None, *, topic_prefix: str = "/viewsel") -> ViewsConfig:
    """The views file of the scene: poses on a circle around the car, each looking at its centre."""
    out = []
    for v in views if views is not None else default_views():
        eye = (v.distance * math.cos(v.azimuth), v.distance * math.sin(v.azimuth), v.height)
        out.append(View(name=v.name, topic=f"{topic_prefix}/{v.name}/image",
                        pose=Pose(eye, look_at_quaternion(eye, (0.0, 0.0, 0.8)))))
    return ViewsConfig(views=tuple(out), frame_id="world")


def _shade(colour: Sequence[int], light: float, k: float = 1.0) -> tuple[int, int, int]:
    return tuple(int(min(255, max(0, c * light * k))) for c in colour)  # type: ignore[return-value]


class TwoSidedScene:
    """Draws trials of the two-sided scene from every view.

    Args:
        views: the cameras (default: :func:`default_views`).
        seed: seed of the trial sequence.
    """

    def __init__(self, views: Sequence[TwoSidedView] | None = None, seed: int = 0) -> None:
        self.views = list(views) if views is not None else default_views()
        self.rng = np.random.default_rng(seed)

    def sample_state(self, label: str, side: str, k: int | None = None) -> TwoSidedState:
        """The state of one trial; ``k`` (the trial's count within its outcome x side combination)
        cycles the clothes and car colours so that they are balanced across combinations and give
        no chance cue of the outcome in a small data set (``None``: random)."""
        rng = self.rng
        if k is None:
            k = int(rng.integers(0, 10**6))
        skin = tuple(int(v) for v in np.array([225, 185, 150]) * rng.uniform(0.8, 1.05))
        return TwoSidedState(label=label, side=side, person_dx=float(rng.uniform(-0.15, 0.15)),
                             car_colour=CAR_COLOURS[(k // (len(SHIRTS) * len(PANTS))) % len(CAR_COLOURS)],
                             shirt=SHIRTS[k % len(SHIRTS)], pants=PANTS[(k // len(SHIRTS)) % len(PANTS)],
                             skin=skin, light=float(rng.uniform(0.85, 1.1)))  # type: ignore[arg-type]

    # -- drawing
    def render(self, state: TwoSidedState, view: TwoSidedView) -> np.ndarray:
        """One RGB image (SIZE, SIZE, 3) uint8 of ``state`` from ``view``."""
        rng = self.rng
        L = state.light
        img = np.empty((SIZE, SIZE, 3), np.uint8)
        horizon = int(SIZE * 0.55 + rng.normal(0, 3))
        sky = np.linspace(0.75, 1.0, horizon)[:, None] * np.array([150, 185, 225]) * L
        img[:horizon] = np.clip(sky, 0, 255).astype(np.uint8)[:, None, :]
        img[horizon:] = _shade((120, 120, 115), L)
        for _ in range(3):  # far clutter on the horizon (trees, posts)
            x = int(rng.integers(0, SIZE))
            c = _shade((60 + int(rng.integers(40)), 100 + int(rng.integers(60)), 60), L)
            cv2.circle(img, (x, horizon - int(rng.integers(5, 15))), int(rng.integers(8, 18)), c, -1)

        az = view.azimuth
        d = np.array([math.cos(az), math.sin(az)])
        r = np.array([-math.sin(az), math.cos(az)])
        s = 52.0 * rng.uniform(0.97, 1.03)  # pixels per metre
        cx = SIZE / 2 + rng.normal(0, 4)
        gy = SIZE * 0.80 + rng.normal(0, 3)

        def px(x: float, y: float, z: float) -> tuple[int, int]:
            u = x * r[0] + y * r[1]
            return int(round(cx + s * u)), int(round(gy - s * z))

        person_y = (CAR_W / 2 + PERSON_GAP) * (1.0 if state.side == "left" else -1.0)
        person_x = PERSON_X + state.person_dx
        near = (person_y * d[1]) > 0  # the person is on this camera's side of the car
        front_view = abs(math.sin(az)) < 1e-6

        def person(show_reach: bool) -> None:
            sgn = -1.0 if person_y > 0 else 1.0  # towards the car, in y
            hip = (person_x, person_y, HIP_Z)
            for dx in (-0.1, 0.1):  # legs
                foot = px(person_x + dx * abs(r[0]) + 0.0, person_y + dx * abs(r[1]), 0.0)
                hip_p = px(person_x + dx * abs(r[0]) * 0.5, person_y + dx * abs(r[1]) * 0.5, HIP_Z)
                cv2.line(img, hip_p, foot, _shade(state.pants, L), max(2, int(0.16 * s)))
            # torso: a fixed-width band in the image, shoulders to hips
            tc_hip, tc_sh = px(*hip), px(person_x, person_y, SHOULDER_Z)
            hw = int(TORSO_W / 2 * s)
            cv2.rectangle(img, (tc_sh[0] - hw, tc_sh[1]), (tc_hip[0] + hw, tc_hip[1]), _shade(state.shirt, L), -1)
            cv2.circle(img, px(person_x, person_y, HEAD_Z), int(HEAD_R * s), _shade(state.skin, L), -1)
            cv2.circle(img, px(person_x, person_y, HEAD_Z + 0.08), int(HEAD_R * s * 0.9), _shade((60, 40, 25), L), -1)
            cv2.circle(img, px(person_x, person_y, HEAD_Z - 0.02), int(HEAD_R * s * 0.85), _shade(state.skin, L), -1)
            if not show_reach:
                return
            arm_w = max(3, int(0.17 * s))
            # the arm away from the car always hangs; the arm towards the car hangs or reaches
            for toward in (False, True):
                off = 0.16 * (sgn if toward else -sgn)
                sh = (person_x, person_y + off, SHOULDER_Z - 0.05)
                if toward and state.label == FAILURE:
                    hand = (HANDLE_X, person_y + sgn * PERSON_GAP, HANDLE_Z)
                else:
                    hand = (person_x, person_y + off * 1.25, SHOULDER_Z - 0.62)
                cv2.line(img, px(*sh), px(*hand), _shade(state.skin, L, 0.95), arm_w)  # bare arm
                cv2.circle(img, px(*hand), max(3, int(0.11 * s)), _shade(state.skin, L), -1)

        if not near and not front_view:
            # behind the car, which (drawn next) hides all but the head, shoulders and legs; the
            # arms are left out so no gap in the drawn car can show the reaching hand
            person(show_reach=False)
        self._car(img, state, px, d, L)
        if front_view:
            # beside the car, seen from the front: the reaching arm is behind the mirror and the
            # person's own body, so both outcomes look the same
            person(show_reach=False)
        elif near:
            person(show_reach=True)
        noise = rng.normal(0, 3, img.shape)
        return np.clip(img.astype(np.float32) + noise, 0, 255).astype(np.uint8)

    def _car(self, img: np.ndarray, state: TwoSidedState, px: Callable, d: np.ndarray, L: float) -> None:
        body = _shade(state.car_colour, L)
        dark = _shade(state.car_colour, L, 0.7)
        glass = _shade((170, 200, 220), L)
        hx, hy = CAR_LEN / 2, CAR_W / 2
        faces = []  # (depth, polygon corners (x, y) of the face's bottom edge, normal name)
        if d[0] > 1e-6:
            faces.append(((hx, -hy), (hx, hy), "front"))
        if d[0] < -1e-6:
            faces.append(((-hx, hy), (-hx, -hy), "rear"))
        if d[1] > 1e-6:
            faces.append(((hx, hy), (-hx, hy), "left"))
        if d[1] < -1e-6:
            faces.append(((-hx, -hy), (hx, -hy), "right"))
        # wheels first (the body covers their upper half)
        for x in (-WHEEL_X, WHEEL_X):
            for y in (-hy, hy):
                if y * d[1] > 0 or abs(d[1]) < 1e-6:
                    cv2.circle(img, px(x, y, WHEEL_R), int(WHEEL_R * 52), _shade((25, 25, 25), L), -1)
        for (x0, y0), (x1, y1), name in faces:
            poly = np.array([px(x0, y0, BODY_Z0), px(x1, y1, BODY_Z0), px(x1, y1, BODY_Z1), px(x0, y0, BODY_Z1)])
            cv2.fillConvexPoly(img, poly, body if name in ("left", "right") else dark)
            cv2.polylines(img, [poly], True, _shade((30, 30, 30), L), 1)
            # cabin face (windows) over the part of the face under the cabin
            if name in ("left", "right"):
                cx0, cx1 = (CABIN_X1, CABIN_X0) if name == "left" else (CABIN_X0, CABIN_X1)
                lean = 1.0 if name == "left" else -1.0  # windscreen and rear window slope inwards
                cab = np.array([px(cx0, y0, BODY_Z1), px(cx1, y0, BODY_Z1), px(cx1 + 0.25 * lean, y0, CABIN_Z1),
                                px(cx0 - 0.35 * lean, y0, CABIN_Z1)])
                cv2.fillConvexPoly(img, cab, glass)
                cv2.polylines(img, [cab], True, dark, 2)
                # door line and handle
                cv2.line(img, px(HANDLE_X - 0.35, y0, BODY_Z0 + 0.05), px(HANDLE_X - 0.35, y0, BODY_Z1), dark, 1)
                h0, h1 = px(HANDLE_X - 0.1, y0, HANDLE_Z), px(HANDLE_X + 0.1, y0, HANDLE_Z - 0.05)
                cv2.rectangle(img, h0, h1, _shade((20, 20, 20), L), -1)
            else:
                sgn = 1.0 if name == "front" else -1.0
                xc = CABIN_X1 if name == "front" else CABIN_X0
                cab = np.array([px(sgn * hx, -hy * sgn, BODY_Z1), px(sgn * hx, hy * sgn, BODY_Z1),
                                px(xc, hy * sgn * 0.85, CABIN_Z1), px(xc, -hy * sgn * 0.85, CABIN_Z1)])
                cv2.fillConvexPoly(img, cab, glass)
                cv2.polylines(img, [cab], True, dark, 2)
                if name == "front":  # headlights, grille and the side mirrors
                    for y in (-hy * 0.7, hy * 0.7):
                        cv2.circle(img, px(hx, y, 0.75), 6, _shade((250, 250, 210), L), -1)
                    cv2.rectangle(img, px(hx, -hy * 0.4, 0.7), px(hx, hy * 0.4, 0.5), _shade((40, 40, 40), L), -1)
        # roof line of the cabin seen from above the horizon: a cap joining the visible faces
        roof = [px(x, y, CABIN_Z1) for x in (CABIN_X0 + 0.2, CABIN_X1 - 0.1) for y in (-hy * 0.85, hy * 0.85)]
        hull = cv2.convexHull(np.array(roof))
        cv2.fillConvexPoly(img, hull, dark)
        # side mirrors: small blocks sticking out at the front of the cabin, on both flanks
        for y in (-hy - 0.22, hy + 0.22):
            a, b = px(CABIN_X1 + 0.05, y, BODY_Z1 + 0.05), px(CABIN_X1 + 0.05, y * 0.85, BODY_Z1 + 0.25)
            cv2.rectangle(img, a, b, dark, -1)

    def trial(self, label: str, side: str, k: int | None = None) -> tuple[TwoSidedState, dict[str, np.ndarray]]:
        """Sample a trial with this outcome and side (``k``: see :meth:`sample_state`); render every view."""
        state = self.sample_state(label, side, k)
        return state, {v.name: self.render(state, v) for v in self.views}


def balanced_plan(trials: int, rng: np.random.Generator) -> list[tuple[str, str, int]]:
    """``trials`` (label, side, k) triples, every outcome x side combination equally often (up to
    remainders), shuffled; k counts the trial within its combination."""
    combos = [(lab, side) for lab in (SUCCESS, FAILURE) for side in SIDES]
    plan = [(*combos[i % 4], i // 4) for i in range(trials)]
    order = rng.permutation(trials)
    return [plan[i] for i in order]


def write_two_sided_bag(path: str | Path, trials: int = 48, seed: int = 0, *,
                        views: Sequence[TwoSidedView] | None = None, image_format: str = "rgb8",
                        progress: Callable[[int, int, str], None] | None = None
                        ) -> tuple[ViewsConfig, list[TwoSidedState]]:
    """Generate a contract bag of the two-sided scene at ``path`` (balanced outcomes and sides).

    Args:
        path: the rosbag2 directory to create (must not exist).
        trials: number of trials (multiples of 4 balance every outcome x side combination).
        seed: seed of everything random.
        views: the cameras (default: :func:`default_views`).
        image_format: as :class:`viewsel_ros.io.bags.ContractWriter`.
        progress: ``progress(done, total, trial id)`` after each trial.

    Returns:
        (views config, list of per-trial :class:`TwoSidedState`).
    """
    from viewsel_ros.io.bags import ContractWriter

    scene = TwoSidedScene(views, seed=seed)
    config = views_config(scene.views)
    states = []
    plan = balanced_plan(int(trials), scene.rng)
    with ContractWriter(path, config, image_format=image_format) as writer:
        for i, (label, side, k) in enumerate(plan):
            state, images = scene.trial(label, side, k)
            writer.write_trial(f"trial_{i:04d}", images, label=state.label)
            states.append(state)
            if progress is not None:
                progress(i + 1, len(plan), f"trial_{i:04d}")
    return config, states
