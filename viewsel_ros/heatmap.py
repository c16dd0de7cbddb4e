"""Heat maps of the discriminative forest on image pixels, and PNG overlays (paper Fig. 4).

The forest computes the paper's heat map on its cell grid
(:meth:`viewsel_ros.forest_runtime.ForestRuntime.heatmap`: per cell, the sum over every tree of the
class probabilities of the path patches covering it). Here that grid is put onto the image:

* :func:`upsample` spreads the S x S cells over the pixels the network saw, ``box`` = ``(x, y, w, h)``
  (for the backbone's centre square: ``y0, x0, side = backbone.crop_box(H, W)`` and
  ``box = (x0, y0, side, side)``, see :func:`backbone_box`); pixels outside the box get 0 (no patch
  covers them). ``"nearest"`` keeps the exact definition (a pixel's weight is its cell's weight);
  ``"linear"`` smooths it for display.
* :func:`overlay` colours the map (``cv2.applyColorMap``, scaled to ``[0, vmax]``, default the map's
  maximum) and blends it over the image inside the box (``cv2.addWeighted``); outside the box the
  image is left as it is.
* :func:`write_png` / :func:`save_overlay` write the RGB result as a PNG.
* :func:`write_heatmaps` draws many trials from several views of a :class:`~viewsel_ros.bundle.VerifierModel`
  into a directory (``<view>/<trial>.png`` on one colour scale per view, ``heatmaps.json``, a gallery
  ``index.html``): what ``viewsel heatmap`` calls.

If the forest was trained on aligned images (:mod:`viewsel_ros.alignment`), the heat map belongs to
the aligned crop: overlay it on ``ViewAlignment.align(image).image``.
"""

from __future__ import annotations

import base64
import html
import json
import os
import re
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import quote

import cv2
import numpy as np

from .errors import BundleError, ConfigError, DataError, ImageError

if TYPE_CHECKING:
    from .bundle import VerifierModel
    from .contract import Trial

__all__ = ["COLORMAPS", "HEATMAPS_SCHEMA", "HeatmapSummary", "backbone_box", "check_heatmap_limit",
           "check_heatmap_out", "heatmap_views", "overlay", "save_overlay", "upsample", "write_heatmaps",
           "write_png"]

#: Colour maps by name (OpenCV's).
COLORMAPS = {"jet": cv2.COLORMAP_JET, "inferno": cv2.COLORMAP_INFERNO, "viridis": cv2.COLORMAP_VIRIDIS,
             "turbo": cv2.COLORMAP_TURBO, "hot": cv2.COLORMAP_HOT}
_INTERP = {"nearest": cv2.INTER_NEAREST, "linear": cv2.INTER_LINEAR}


def backbone_box(backbone: Any, height: int, width: int) -> tuple[int, int, int, int]:
    """The ``(x, y, w, h)`` pixel box the backbone's feature map covers in an image of this size.

    Args:
        backbone: a :class:`viewsel_ros.backbone.Backbone` (anything with ``crop_box(h, w) -> (y0, x0, side)``).
        height, width: image size.
    """
    y0, x0, side = backbone.crop_box(int(height), int(width))
    return int(x0), int(y0), int(side), int(side)


def _check_box(box: Sequence[int] | None, shape: tuple[int, int], where: str) -> tuple[int, int, int, int]:
    H, W = shape
    if box is None:
        return 0, 0, W, H
    try:
        x, y, w, h = (int(v) for v in box)
    except (TypeError, ValueError):
        raise ConfigError(where, f"box must be four integers (x, y, w, h), got {box!r}",
                          "pass the pixel box the feature map covers, e.g. backbone_box(...)") from None
    if w < 1 or h < 1 or x < 0 or y < 0 or x + w > W or y + h > H:
        raise ConfigError(where, f"box (x, y, w, h) = ({x}, {y}, {w}, {h}) is not inside the {W}x{H} image",
                          "compute the box for this image's size")
    return x, y, w, h


def _check_cells(cells: Any, where: str) -> np.ndarray:
    try:
        A = np.asarray(cells, dtype=np.float32)
    except (TypeError, ValueError):
        raise DataError(where, "the heat map is not numeric", "pass forest.heatmap(fmap)") from None
    if A.ndim != 2 or A.shape[0] < 1 or A.shape[1] < 1:
        raise DataError(where, f"the heat map must be 2-D (rows, cols), got shape {A.shape}",
                        "pass the heat map of one image")
    if not np.isfinite(A).all():
        raise DataError(where, "the heat map contains NaN or infinity", "recompute it")
    return A


def upsample(cells: Any, image_shape: Sequence[int], box: Sequence[int] | None = None,
             interpolation: str = "nearest") -> np.ndarray:
    """A cell-grid heat map spread over the image's pixels.

    Args:
        cells: (S, S) (or any (r, c)) cell weights.
        image_shape: (H, W) or (H, W, 3) of the target image.
        box: ``(x, y, w, h)`` pixel box the grid covers (None: the whole image).
        interpolation: ``"nearest"`` (exact cell weights) or ``"linear"`` (smooth).

    Returns:
        (H, W) float32; 0 outside the box.

    Raises:
        DataError: the map is not a finite 2-D array.
        ConfigError: bad box or interpolation.
    """
    A = _check_cells(cells, "heat map")
    if interpolation not in _INTERP:
        raise ConfigError("heat map interpolation", f"unknown interpolation {interpolation!r}",
                          f"one of {sorted(_INTERP)}")
    H, W = int(image_shape[0]), int(image_shape[1])
    x, y, w, h = _check_box(box, (H, W), "heat map box")
    out = np.zeros((H, W), dtype=np.float32)
    if interpolation == "nearest":
        # pixel -> cell by integer arithmetic, so cell borders fall exactly at i * w / S
        rows = (np.arange(h) * A.shape[0]) // h
        cols = (np.arange(w) * A.shape[1]) // w
        out[y:y + h, x:x + w] = A[rows[:, None], cols[None, :]]
    else:
        out[y:y + h, x:x + w] = cv2.resize(A, (w, h), interpolation=cv2.INTER_LINEAR)
    return out


def overlay(image: np.ndarray, heat: Any, *, box: Sequence[int] | None = None, alpha: float = 0.5,
            colormap: str = "jet", vmax: float | None = None, interpolation: str = "nearest") -> np.ndarray:
    """The heat map coloured and blended over the image.

    Args:
        image: (H, W, 3) uint8 RGB (the image the features came from).
        heat: a cell grid (upsampled into ``box`` first) or an (H, W) pixel map.
        box: ``(x, y, w, h)`` box the grid covers (cells only; None: the whole image).
        alpha: weight of the colours (0: the image only, 1: the colours only).
        colormap: a name of :data:`COLORMAPS`.
        vmax: the weight shown as the top colour (None: the map's maximum; pass one value for all
            images of a gallery to compare them).
        interpolation: for cell grids, ``"nearest"`` or ``"linear"``.

    Returns:
        (H, W, 3) uint8 RGB, C-contiguous.

    Raises:
        ImageError: not a uint8 RGB image.
        DataError: the map is not finite 2-D, or a pixel map of another size.
        ConfigError: bad box, alpha, colormap, vmax or interpolation.
    """
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        desc = (f"a {image.dtype} array of shape {image.shape}" if isinstance(image, np.ndarray)
                else type(image).__name__)
        raise ImageError("heat map overlay", f"expected a uint8 (H, W, 3) RGB image, got {desc}",
                         "pass the image the features were computed from")
    if colormap not in COLORMAPS:
        raise ConfigError("heat map colormap", f"unknown colormap {colormap!r}", f"one of {sorted(COLORMAPS)}")
    if not 0.0 <= float(alpha) <= 1.0:
        raise ConfigError("heat map alpha", f"must be in [0, 1], got {alpha!r}", "use 0.5")
    H, W = image.shape[:2]
    A = _check_cells(heat, "heat map")
    if A.shape == (H, W):
        if box is not None:
            raise ConfigError("heat map box", "a box is only for cell grids, the map already has the image's size",
                              "pass box=None")
        pix, (x, y, w, h) = A, (0, 0, W, H)
    else:
        if A.shape[0] > H or A.shape[1] > W:
            raise DataError("heat map", f"a {A.shape[1]}x{A.shape[0]} map does not fit the {W}x{H} image",
                            "pass the cell grid or a map of the image's size")
        x, y, w, h = _check_box(box, (H, W), "heat map box")
        pix = upsample(A, (H, W), (x, y, w, h), interpolation)
    top = float(pix.max()) if vmax is None else float(vmax)
    if not np.isfinite(top) or top < 0:
        raise ConfigError("heat map vmax", f"must be a finite number >= 0, got {vmax!r}", "use None (the maximum)")
    scaled = np.clip(pix / top, 0.0, 1.0) if top > 0 else np.zeros_like(pix)
    colours = cv2.applyColorMap(np.round(scaled * 255).astype(np.uint8), COLORMAPS[colormap])
    colours = cv2.cvtColor(colours, cv2.COLOR_BGR2RGB)
    out = np.ascontiguousarray(image).copy()
    region = out[y:y + h, x:x + w]
    out[y:y + h, x:x + w] = cv2.addWeighted(region, 1.0 - float(alpha), colours[y:y + h, x:x + w], float(alpha), 0.0)
    return out


def write_png(path: str | os.PathLike[str], rgb: np.ndarray) -> Path:
    """Write an RGB image as PNG (parent directories are created).

    Raises:
        ImageError: not a uint8 RGB image.
        ConfigError: the file cannot be written.
    """
    if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ImageError(str(path), "expected a uint8 (H, W, 3) RGB image", "pass overlay(...)'s result")
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        if not ok:
            raise OSError("PNG encoding failed")
        p.write_bytes(buf.tobytes())
    except OSError as exc:
        raise ConfigError(str(p), f"cannot write the PNG: {exc.strerror or exc}", "choose a writable --out directory") \
            from None
    return p


def save_overlay(path: str | os.PathLike[str], image: np.ndarray, heat: Any, **kw: Any) -> Path:
    """:func:`overlay` then :func:`write_png`; returns the path."""
    return write_png(path, overlay(image, heat, **kw))


# ------------------------------------------------------------------------- a gallery of many trials
#: schema of ``heatmaps.json`` (:func:`write_heatmaps`)
HEATMAPS_SCHEMA = "viewsel.heatmaps/1"
HEATMAPS_JSON = "heatmaps.json"
HEATMAPS_INDEX = "index.html"


@dataclass(frozen=True)
class HeatmapSummary:
    """What :func:`write_heatmaps` wrote.

    Attributes:
        out_dir: the directory (``<view>/<trial>.png``, ``heatmaps.json``, ``index.html``).
        trials: trials drawn.
        views: the views drawn, in the gallery's order.
        images: PNG files written (trials x views).
        vmax: {view: the weight shown as the top colour in all of that view's PNGs}.
        correct: {view: trials whose true label the forest predicted}.
        seconds: wall time.
    """

    out_dir: Path
    trials: int
    views: list[str]
    images: int
    vmax: dict[str, float]
    correct: dict[str, int]
    seconds: float

    @property
    def index_path(self) -> Path:
        return self.out_dir / HEATMAPS_INDEX

    @property
    def json_path(self) -> Path:
        return self.out_dir / HEATMAPS_JSON


def check_heatmap_out(out_dir: str | os.PathLike[str]) -> Path:
    """Check that ``out_dir`` may be written by :func:`write_heatmaps` (nothing is created).

    It may be new, an empty directory, or an earlier heat-map directory (one holding
    ``heatmaps.json``), which is replaced when the new one is complete.

    Raises:
        ConfigError: it is a file, or a non-empty directory of something else.
    """
    out = Path(out_dir)
    if out.exists() or out.is_symlink():
        if not out.is_dir():
            raise ConfigError(str(out), "exists and is a file, not a directory",
                              "pass a new directory path to --out")
        if any(out.iterdir()) and not (out / HEATMAPS_JSON).is_file():
            raise ConfigError(str(out), f"is a non-empty directory without {HEATMAPS_JSON} (not an earlier "
                              "heat-map directory); refusing to replace it", "choose a new --out directory")
    return out


def check_heatmap_limit(limit: int | None) -> int | None:
    """``limit`` as an int (None: every trial).

    Raises:
        ConfigError: below 1.
    """
    if limit is None:
        return None
    if isinstance(limit, bool) or int(limit) != limit or int(limit) < 1:
        raise ConfigError("--limit", f"must be a whole number >= 1, got {limit!r}",
                          "pass the number of trials to draw, or leave --limit out for all")
    return int(limit)


def heatmap_views(model: VerifierModel, views: Sequence[str] | None = None, class_: str | None = None) -> list[str]:
    """The views to draw: ``views`` (in that order, duplicates dropped) or every view of the model
    best first (its ranking); also checks that the model has heat maps and knows ``class_``.

    Raises:
        BundleError: the model's detector is not the forest.
        ConfigError: an unknown view or class, or an empty view list.
    """
    if not model.has_heatmaps:
        raise BundleError("heat map", f"the model's {model.detector_type} detector has no heat maps",
                          "train with `viewsel train --detector forest`")
    if class_ is not None and str(class_) not in model.bundle.classes:
        raise ConfigError("--class", f"unknown class {class_!r}",
                          f"one of the model's classes {list(model.bundle.classes)}, or leave --class out "
                          "(each image's predicted class)")
    if views is None:
        return [r.view for r in model.rank_views()]
    chosen = list(dict.fromkeys(str(v).strip() for v in views if str(v).strip()))
    if not chosen:
        raise ConfigError("--views", "names no view", f"a comma list of the model's views {model.views}")
    unknown = [v for v in chosen if v not in model.views]
    if unknown:
        raise ConfigError("--views", f"unknown view(s) {unknown}",
                          f"a comma list of the model's views {model.views} (view names, not a views file: "
                          "the bundle holds its own views)")
    return chosen


def _safe_stem(name: str, taken: set[str]) -> str:
    """A file name for ``name`` (trial ids may hold ``/``), unique in ``taken`` (case-insensitively)."""
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", str(name)).strip("._") or "trial"
    out, k = stem, 1
    while out.lower() in taken:
        k += 1
        out = f"{stem}_{k}"
    taken.add(out.lower())
    return out


def _write_bytes(path: Path, data: bytes, where: str) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    except OSError as exc:
        raise ConfigError(where, f"cannot write {path.name}: {exc.strerror or exc}",
                          "choose a writable --out directory") from None


def _png_bytes(rgb: np.ndarray, level: int = 3) -> bytes:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, level])
    if not ok:
        raise ImageError("heat map", "PNG encoding failed", "pass a uint8 RGB image")
    return buf.tobytes()


def write_heatmaps(model: VerifierModel, trials: Iterable[Trial[np.ndarray]], out_dir: str | os.PathLike[str], *,
                   views: Sequence[str] | None = None, limit: int | None = None, class_: str | None = None,
                   alpha: float = 0.5, colormap: str = "jet", interpolation: str = "nearest",
                   bundle_path: str | os.PathLike[str] | None = None, source: str = "trials",
                   total: int | None = None, progress: Callable[[int, int, str], None] | None = None) -> HeatmapSummary:
    """Heat-map PNGs of every trial from every chosen view, with ``heatmaps.json`` and a gallery page.

    Writes ``out_dir/<view>/<trial>.png`` (the forest's heat map over the pixels its detector saw:
    aligned and cut to the view's roi, :meth:`VerifierModel.heatmap_overlay`), ``out_dir/heatmaps.json``
    and ``out_dir/index.html`` (one row per view, each image captioned with the trial's true label
    and the forest's verdict; the PNGs are linked relatively). All PNGs of one view share one colour
    scale, ``vmax`` = the largest cell weight of that view over the trials drawn, so trials can be
    compared; cells are computed first (one CNN pass per image, the pixels staged losslessly), then
    drawn. Everything goes into a temporary sibling renamed to ``out_dir`` when complete: an error
    leaves nothing (an earlier heat-map directory there stays until the new one replaces it).

    ``heatmaps.json`` (schema ``viewsel.heatmaps/1``)::

        {"schema", "bundle": {path, created, classes, success_class, ranking}, "class": NAME or null,
         "overlay": {alpha, colormap, interpolation}, "vmax": {view: w}, "trials": n,
         "views": {view: [{"trial", "label", "predicted", "confidence", "correct", "png", "box", "cells"}]}}

    (``png`` relative to ``out_dir``; ``box`` the ``(x, y, w, h)`` pixels of the PNG the S x S
    ``cells`` cover; ``predicted``/``confidence`` are :meth:`VerifierModel.classify`'s.)

    Args:
        model: a forest model.
        trials: decoded trials (e.g. a :class:`viewsel_ros.bags.TrialReader` over the model's views).
        out_dir: the directory to write (see :func:`check_heatmap_out`).
        views: views to draw (None: all, best first).
        limit: draw only the first ``limit`` trials.
        class_: the class whose probability weighs the patches (None: each image's predicted class).
        alpha, colormap, interpolation: of :func:`overlay`.
        bundle_path: recorded in ``heatmaps.json``.
        source: what the trials come from (e.g. the bag paths), for the no-trials error.
        total: trials expected (for progress only).
        progress: ``progress(done, total, trial_id)`` after each trial's heat maps.

    Raises:
        BundleError: the model has no heat maps. ConfigError: a bad view, class, limit or ``out_dir``,
        or it cannot be written. DataError: no trials, or a trial lacks a view's image.
    """
    t0 = time.perf_counter()
    out = check_heatmap_out(out_dir)
    limit = check_heatmap_limit(limit)
    chosen = heatmap_views(model, views, class_)
    if colormap not in COLORMAPS:
        raise ConfigError("heat map colormap", f"unknown colormap {colormap!r}", f"one of {sorted(COLORMAPS)}")
    taken_dirs: set[str] = set()
    view_dir = {v: _safe_stem(v, taken_dirs) for v in chosen}
    records: dict[str, list[dict[str, Any]]] = {v: [] for v in chosen}
    cells_of: dict[str, list[np.ndarray]] = {v: [] for v in chosen}
    staging: Path | None = None
    taken: set[str] = set()
    n = 0
    expected = min(total, limit) if total is not None and limit is not None else (total or limit or 0)
    try:
        it = iter(trials)
        try:
            for trial in it:
                if staging is None:  # created at the first trial: no trials, nothing written
                    try:
                        out.parent.mkdir(parents=True, exist_ok=True)
                        staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
                    except OSError as exc:
                        raise ConfigError(str(out), f"cannot write here: {exc.strerror or exc}",
                                          "choose a writable --out directory") from None
                stem = _safe_stem(trial.trial_id, taken)
                for view in chosen:
                    image = trial.images.get(view)
                    if image is None:
                        raise DataError(f"trial {trial.trial_id!r}", f"has no image of view {view!r}",
                                        "read the trials with the model's views file")
                    verdict = model.classify(view, image)
                    cells, seen, box = model.heatmap(view, image, class_)
                    rel = f"{view_dir[view]}/{stem}.png"
                    _write_bytes(staging / rel, _png_bytes(np.ascontiguousarray(seen), level=1), str(out))
                    cells_of[view].append(np.asarray(cells, dtype=np.float64))
                    records[view].append({
                        "trial": trial.trial_id, "label": trial.label, "predicted": verdict.outcome,
                        "confidence": verdict.confidence, "correct": trial.label == verdict.outcome,
                        "png": rel, "box": [int(b) for b in box]})
                n += 1
                if progress is not None:
                    progress(n, max(expected, n), trial.trial_id)
                if limit is not None and n >= limit:
                    break
        finally:
            close = getattr(it, "close", None)
            if close is not None:
                close()
        if n == 0 or staging is None:
            raise DataError(source, "no complete trial to draw (the bags hold no trial with every view "
                            "and a label)", "check the bags with `viewsel inspect BAG --views VIEWS.yaml`")
        # pass 2: one colour scale per view, then draw over the staged pixels
        vmax = {v: float(max(c.max() for c in cells_of[v])) for v in chosen}
        for view in chosen:
            for rec, cells in zip(records[view], cells_of[view]):
                path = staging / rec["png"]
                seen = cv2.cvtColor(cv2.imread(str(path), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
                rgb = overlay(seen, cells, box=rec["box"], alpha=alpha, colormap=colormap, vmax=vmax[view],
                              interpolation=interpolation)
                _write_bytes(path, _png_bytes(rgb), str(out))
                rec["cells"] = cells.tolist()
        b = model.bundle
        doc = {"schema": HEATMAPS_SCHEMA,
               "bundle": {"path": None if bundle_path is None else str(bundle_path), "created": b.created,
                          "classes": list(b.classes), "success_class": b.success_class,
                          "ranking": list(b.selection["ranking"])},
               "class": None if class_ is None else str(class_),
               "overlay": {"alpha": float(alpha), "colormap": colormap, "interpolation": interpolation},
               "vmax": vmax, "trials": n, "views": records}
        _write_bytes(staging / HEATMAPS_JSON, _dump_doc(doc).encode("utf-8"), str(out))
        page = _gallery_html(doc, chosen, colormap)
        _write_bytes(staging / HEATMAPS_INDEX, page.encode("utf-8"), str(out))
        _replace_dir(staging, out)
        staging = None
    finally:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
    correct = {v: sum(bool(r["correct"]) for r in records[v]) for v in chosen}
    return HeatmapSummary(out_dir=out, trials=n, views=chosen, images=n * len(chosen), vmax=vmax, correct=correct,
                          seconds=time.perf_counter() - t0)


def _dump_doc(doc: Mapping[str, Any]) -> str:
    """``heatmaps.json`` text: indented, but one line per trial record (its cells are 49 numbers)."""
    head = {k: v for k, v in doc.items() if k != "views"}
    text = json.dumps(head, indent=1)[:-2]  # without the closing "\n}"
    rows = []
    for view, recs in doc["views"].items():
        lines = ",\n".join("   " + json.dumps(r) for r in recs)
        rows.append(f"  {json.dumps(view)}: [\n{lines}\n  ]")
    return text + ',\n "views": {\n' + ",\n".join(rows) + "\n }\n}\n"


def _replace_dir(new: Path, out: Path) -> None:
    """Rename ``new`` to ``out``; an existing ``out`` (checked by :func:`check_heatmap_out`) goes only
    once the rename succeeded."""
    old: Path | None = None
    try:
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
            out.replace(old / out.name)
        new.replace(out)
    except OSError as exc:
        if old is not None and (old / out.name).exists() and not out.exists():
            (old / out.name).replace(out)
        raise ConfigError(str(out), f"cannot move the heat maps into place: {exc.strerror or exc}",
                          "choose a writable --out directory") from None
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def _colour_bar(colormap: str, width: int = 256, height: int = 12) -> str:
    """A ``data:`` URI of a horizontal colour bar, 0 (left) to vmax (right)."""
    ramp = np.tile(np.arange(256, dtype=np.uint8), (height, 1))
    bgr = cv2.applyColorMap(ramp, COLORMAPS[colormap])
    if width != 256:
        bgr = cv2.resize(bgr, (width, height), interpolation=cv2.INTER_LINEAR)
    return "data:image/png;base64," + base64.b64encode(_png_bytes(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))).decode()


def _gallery_html(doc: Mapping[str, Any], views: Sequence[str], colormap: str) -> str:
    """The self-contained gallery: one row per view, the PNGs linked relatively (they sit beside it)."""
    esc = lambda v: html.escape(str(v), quote=True)  # noqa: E731
    b = doc["bundle"]
    ranking = list(b["ranking"])
    weigh = f"class {esc(doc['class'])}" if doc["class"] else "each image's predicted class"
    bar = _colour_bar(colormap)
    parts = [
        "<!doctype html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>viewsel heat maps — {esc(b['path'] or 'model')}</title>",
        "<style>body{font-family:system-ui,sans-serif;margin:1.5em;color:#222}"
        "h2{font-size:1.05em;margin:1.4em 0 .4em}.row{display:flex;gap:10px;overflow-x:auto;padding-bottom:6px}"
        "figure{margin:0;flex:0 0 auto;border:3px solid #ccc;border-radius:4px;padding:3px;background:#fafafa}"
        "figure.ok{border-color:#3a3}figure.bad{border-color:#d33}"
        "figure img{display:block;max-width:220px;height:auto}"
        "figcaption{font-size:.8em;line-height:1.35;margin-top:3px}.muted{color:#666}"
        ".scale img{vertical-align:middle;height:12px;width:160px;margin:0 .4em}</style></head><body>",
        "<h1>Heat maps of the discriminative forest</h1>",
        f"<p>Model <code>{esc(b['path'] or '')}</code> (created {esc(b['created'] or '?')}, classes "
        f"{esc(', '.join(b['classes']))}); {doc['trials']} trial(s). Per cell: the sum over the trees of the "
        f"probabilities of {weigh} of the path patches covering it (paper Fig. 4), over the pixels the "
        "detector saw. A green frame: the forest's verdict equals the true label; red: it does not.</p>",
    ]
    for view in views:
        recs = doc["views"][view]
        right = sum(bool(r["correct"]) for r in recs)
        rank = ranking.index(view) + 1 if view in ranking else "?"
        parts.append(f'<h2 id="{esc(view)}">{esc(view)} <span class="muted">(rank {rank}; right on {right}/{len(recs)}'
                     f' of these trials)</span> <span class="scale muted">0<img src="{bar}" alt="colour scale">'
                     f"{doc['vmax'][view]:.3g}</span></h2>")
        parts.append('<div class="row">')
        for r in recs:
            cls = "ok" if r["correct"] else "bad"
            mark = "✓" if r["correct"] else "✗"
            parts.append(
                f'<figure class="{cls}"><a href="{esc(quote(r["png"]))}"><img src="{esc(quote(r["png"]))}" '
                f'alt="{esc(view)} {esc(r["trial"])}" loading="lazy"></a><figcaption><b>{esc(r["trial"])}</b><br>'
                f'truth: {esc(r["label"])}<br>forest: {esc(r["predicted"])} ({r["confidence"]:.2f}) {mark}'
                "</figcaption></figure>")
        parts.append("</div>")
    parts.append(f'<p class="muted">Written by <code>viewsel heatmap</code>; data in '
                 f'<a href="{HEATMAPS_JSON}">{HEATMAPS_JSON}</a> ({esc(doc["schema"])}).</p></body></html>')
    return "\n".join(parts) + "\n"
