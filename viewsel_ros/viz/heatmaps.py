"""Heat-map galleries of a forest bundle: many trials from several views (``viewsel heatmap``).

:func:`write_heatmaps` draws many trials from several views of a
:class:`~viewsel_ros.runtime.model.VerifierModel` into a directory (``<view>/<trial>.png`` on one
colour scale per view, ``heatmaps.json``, a gallery ``index.html``) with the overlays of
:mod:`viewsel_ros.vision.overlay`: what ``viewsel heatmap`` calls.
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

from viewsel_ros.fsutil import png_bytes, replace_dir
from viewsel_ros.vision.overlay import COLORMAPS, overlay
from viewsel_ros.errors import BundleError, ConfigError, DataError

if TYPE_CHECKING:
    from viewsel_ros.runtime.model import VerifierModel
    from viewsel_ros.contract import Trial

__all__ = ["HEATMAPS_SCHEMA", "HeatmapSummary", "check_heatmap_limit", "check_heatmap_out", "heatmap_views",
           "write_heatmaps"]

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
        trials: decoded trials (e.g. a :class:`viewsel_ros.io.bags.TrialReader` over the model's views).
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
                    _write_bytes(staging / rel, png_bytes(np.ascontiguousarray(seen), level=1, where="heat map"), str(out))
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
                _write_bytes(path, png_bytes(rgb, where="heat map"), str(out))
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
    """:func:`viewsel_ros.fsutil.replace_dir` with the gallery's error message."""
    try:
        replace_dir(new, out)
    except OSError as exc:
        raise ConfigError(str(out), f"cannot move the heat maps into place: {exc.strerror or exc}",
                          "choose a writable --out directory") from None


def _colour_bar(colormap: str, width: int = 256, height: int = 12) -> str:
    """A ``data:`` URI of a horizontal colour bar, 0 (left) to vmax (right)."""
    ramp = np.tile(np.arange(256, dtype=np.uint8), (height, 1))
    bgr = cv2.applyColorMap(ramp, COLORMAPS[colormap])
    if width != 256:
        bgr = cv2.resize(bgr, (width, height), interpolation=cv2.INTER_LINEAR)
    return "data:image/png;base64," + base64.b64encode(png_bytes(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), where="colour bar")).decode()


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
