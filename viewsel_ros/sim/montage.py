"""Contact sheets of a scene: every view of one trial tiled into one labelled image.

:func:`montage` tiles images; :func:`write_montage` runs one trial of a scene and saves the tiles
of all its views as one PNG (to look at a scene, or at what a bag's trial showed).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from viewsel_ros.errors import ConfigError
from viewsel_ros.sim.scenes import make_scene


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


def write_montage(scene: str, path: str | Path, *, seed: int = 0, trial: int = 0, columns: int = 6,
                  width: int = 320, height: int = 240, scene_options: Mapping[str, Any] | None = None,
                  noise: bool = True, **trial_options: Any) -> Any:
    """Render trial ``trial`` of ``scene`` from every view and save the tiles as one PNG at ``path``.

    Args:
        scene: a scene name.
        path: the PNG to write.
        seed, trial: which trial; with ``intent=`` the intent the bag's ground truth records for
            it, the montage shows exactly trial ``trial`` of the bag generated with ``seed``.
        columns: tiles per row.
        width, height: tile size.
        scene_options: scene options (:func:`make_scene`).
        noise: add the trial's pixel noise (``False``: clean tiles, a much smaller PNG).
        **trial_options: passed to the scene's ``run_trial`` (e.g. ``intent="failure"``).

    Returns:
        The trial's true state.
    """
    with make_scene(scene, seed=seed, width=width, height=height, **dict(scene_options or {})) as sim:
        state = sim.run_trial(trial, **trial_options)  # type: ignore[attr-defined]
        images = sim.render_views(noise=noise)
        caption = {v.name: ("generic" if v.generic else v.ring) + (" [occluded]" if v.name in state.occluded else "")
                   for v in sim.views}
        extra = f" ({state.fine_label})" if getattr(state, "fine_label", state.label) != state.label else ""
        title = (f"{sim.key}, seed {seed}, trial {trial}: {state.label}{extra}"
                 + (f", {state.side} side" if hasattr(state, "side") else "")
                 + f" - {len(images)} views at {width}x{height}")
        img = montage(images, columns=columns, caption=caption, title=title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    params = [cv2.IMWRITE_PNG_COMPRESSION, 9] if path.suffix.lower() == ".png" else []
    if not cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR), params):
        raise ConfigError(str(path), "cannot write the montage", "check the directory exists and is writable")
    return state
