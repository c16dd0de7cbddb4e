"""The registry of simulated scenes by name: :data:`SCENE_NAMES`, :func:`scene_class`, :func:`make_scene`.

The scene modules are imported on first use, so naming a scene needs MuJoCo only when it is made.
"""

from __future__ import annotations

from typing import Any

from viewsel_ros.errors import ConfigError
from viewsel_ros.sim.scene import MujocoScene, require_mujoco

#: Scene names accepted by :func:`make_scene` (``two-sided`` is accepted for ``two_sided``).
SCENE_NAMES: tuple[str, ...] = ("insertion", "two_sided")


def scene_class(name: str) -> type[MujocoScene]:
    """The scene class for ``name`` (``insertion``, ``two_sided``).

    Raises:
        ConfigError: an unknown scene name, or MuJoCo is missing.
    """
    key = str(name).strip().lower().replace("-", "_")
    if key not in SCENE_NAMES:
        raise ConfigError("--scene", f"unknown scene {name!r}", f"use one of {list(SCENE_NAMES)}")
    require_mujoco(f"scene {key!r}")
    if key == "insertion":
        from viewsel_ros.sim.insertion import InsertionScene

        return InsertionScene
    from viewsel_ros.sim.two_sided import TwoSidedScene

    return TwoSidedScene


def make_scene(name: str, *, seed: int = 0, width: int = 320, height: int = 240, **options: Any) -> MujocoScene:
    """A scene instance by name (see :data:`SCENE_NAMES`); ``options`` go to the scene's constructor.

    Options of ``insertion``: ``fine_classes`` (bool), ``clutter`` ((min, max) objects); of
    ``two_sided``: ``clutter``; of both: ``views``, ``fovy``, ``jitter_mm``, ``jitter_deg``,
    ``noise_std``, ``shift`` (a distribution shift, :data:`viewsel_ros.sim.scene.SHIFTS`).

    Raises:
        ConfigError: an unknown scene or option, or MuJoCo is missing.
    """
    cls = scene_class(name)
    try:
        return cls(seed=seed, width=width, height=height, **options)
    except TypeError as exc:
        raise ConfigError(f"scene {name!r}", f"bad option: {exc}",
                          "see viewsel_ros.sim.scenes.make_scene for the options") from None
