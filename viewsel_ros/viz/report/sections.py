"""The page's sections below the headline: per-view accuracy, the method comparison, the views picked,
the example images, the heat-map gallery ("Where the forest looks") and the ablation (backbone × layer)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from viewsel_ros.errors import DataError, ImageError
from viewsel_ros.viz.report.colours import AccuracyScale
from viewsel_ros.viz.report.formatting import esc, num, pct, pct_pts, px, span
from viewsel_ros.viz.report.images import png_uri, thumb_array, thumb_uri
from viewsel_ros.viz.report.results import Detector, best_fallback, budgets, sorted_counts
from viewsel_ros.viz.report.svg import count_chart, fallback_chart, hbar_chart

#: at most this many example images per view are embedded
MAX_EXAMPLES = 3

#: the heat-map gallery shows at most this many views (the forest's ranking, best first)
HEATMAP_MAX_VIEWS = 8
#: how the cell grid is spread over a thumbnail: "nearest" is the paper's definition (a pixel's weight is its
#: cell's weight); "linear" would smooth it
HEATMAP_INTERPOLATION = "nearest"
#: colour map (a name of viewsel_ros.vision.overlay.COLORMAPS) and blending weight of the heat-map gallery
HEATMAP_COLORMAP = "jet"
HEATMAP_ALPHA = 0.5


def per_view_section(dets: list[Detector], generic: list[str]) -> str:
    out = ['<section id="views"><h2>How well each camera view tells the outcome</h2>',
           '<p>For each view, a failure detector was trained on that view\'s images alone and tested on trials it '
           'had not seen. Bars: mean accuracy over the repeats, whiskers: ± one standard deviation over repeats. '
           'Sorted best first; the best view is outlined and starred, generic (whole-scene) views are hatched. '
           'The red dashed line is chance (always guessing the most common outcome), the dotted line the mean '
           'over views.</p>']
    for d in dets:
        sc = AccuracyScale([d.acc[v] for v in d.views])
        rows = []
        for v in d.ranked:
            tag = ("★ best" if v == d.best else "") + (" generic" if v in generic else "")
            rows.append({"name": v, "value": d.acc[v], "std": d.std[v], "colour": sc(d.acc[v]), "bold": v == d.best,
                         "hatch": v in generic, "tag": tag.strip(),
                         "value_text": f"{pct(d.acc[v])} ± {pct_pts(d.std[v])}" if d.std[v] is not None
                         else pct(d.acc[v])})
        lines = []
        if d.chance is not None:
            lines.append((d.chance, f"chance {pct(d.chance)}", "chance", "top"))
        if d.mean_acc is not None:
            lines.append((d.mean_acc, f"mean over views {pct(d.mean_acc)}", "meanl", "bottom"))
        out.append(f"<h3>Detector: {esc(d.label)}</h3>")
        out.append('<div class="scroll">' + hbar_chart(rows, label=f"per-view accuracy, {d.name}", lines=lines)
                   + "</div>")
        conf = d.data.get("best_view_confusion")
        if isinstance(conf, Mapping) and conf.get("classes") and conf.get("counts"):
            out.append(_confusion(d, conf))
    out.append("</section>")
    return "".join(out)


def _confusion(d: Detector, conf: Mapping[str, Any]) -> str:
    cls = [str(c) for c in conf["classes"]]
    counts = conf["counts"]
    try:
        rows = [[int(x) for x in row] for row in counts]
    except (TypeError, ValueError):
        return ""
    if len(rows) != len(cls) or any(len(r) != len(cls) for r in rows):
        return ""
    head = "".join(f'<th class="n">{esc(c)}</th>' for c in cls)
    body = "".join(f"<tr><th>{esc(c)}</th>" + "".join(f'<td class="n">{n}</td>' for n in r) + "</tr>"
                   for c, r in zip(cls, rows))
    return (f'<p class="caption">What the best view, {esc(d.best)}, gets wrong (held-out predictions summed over all '
            f'repeats; rows: the true outcome, columns: the detector\'s call):</p>'
            f'<table class="conf"><tr><th>true \\ called</th>{head}</tr>{body}</table>')


_METHOD_COLOURS = {
    "mean": "#b9bec7", "generic": "#9aa3b0", "static": "#2f5d9e", "active": "#3f9b8a",
    "fallback": "#2a7f62", "best": "#c9d6ea", "oracle": "#30343b",
}


def compare_section(dets: list[Detector], generic: list[str]) -> str:
    any_active = any(d.active for d in dets)
    out = ['<section id="compare"><h2>One fixed camera, or a camera chosen per trial?</h2>']
    if not any_active:
        out.append('<p class="note">This report has no active-selection results (choosing the camera per trial '
                   'from a first look); only the static methods are compared.</p>')
    legend: dict[str, tuple[str, str]] = {}
    for d in dets:
        act = d.active or {}
        gen = generic[0] if generic else None
        rows = []

        def add(key: str, name: str, value: float | None, std: float | None, expl: str, hatch: bool = False) -> None:
            if value is None:
                return
            rows.append({"name": name, "value": value, "std": std, "colour": _METHOD_COLOURS[key], "hatch": hatch,
                         "value_text": f"{pct(value)} ± {pct_pts(std)}" if std else pct(value)})
            legend.setdefault(key, (name if key not in ("generic", "fallback") else
                                    {"generic": "generic view", "fallback": "active+fallback"}[key], expl))

        add("mean", "mean over views", d.mean_acc, None,
            "the average accuracy of all views: what a camera mounted at a random candidate place gives.")
        if gen is not None:
            add("generic", f"generic view ({gen})", d.acc[gen], d.std[gen],
                "the far camera that sees the whole scene, as one would mount it without this tool.")
        add("static", "static, nested", d.static_acc, d.static_std,
            "one fixed camera, picked by cross-validation inside the training trials only and then scored on "
            "held-out trials (“nested”: the choice itself is tested on data it never saw) — the honest figure "
            "for picking one view.")
        if act:
            add("active", "active, nested", num(act.get("accuracy")), num(act.get("std")),
                "per trial, one image from the information view (IOV) predicts which camera — the outcome "
                "view (OCV) — will judge this trial correctly, and that camera's detector decides; everything is "
                "trained inside each training fold (nested).")
            bf = best_fallback(act)
            if bf:
                thr = num(act.get("fallback_threshold"))
                thr_t = f" (confidence below {thr:.2f})" if thr is not None else ""
                add("fallback", f"active+fallback, ≤{bf[0]} views", bf[1], None,
                    f"like active, but when the chosen camera's detector is unsure{thr_t} the next-ranked camera "
                    "is asked too, up to a budget of views, and their probabilities are fused (best budget shown; "
                    "all budgets in the chart below).")
        add("best", "best view (optimistic)", d.best_acc, d.best_std,
            "the top view's score in the same cross-validation that ranked it — slightly optimistic, because "
            "the winner is picked on these very scores; an upper reference for static selection.", hatch=True)
        if act:
            add("oracle", "oracle (upper bound)", num(act.get("oracle_accuracy")), None,
                "a trial counts as right if any view's detector is right on it: no way of choosing views can do "
                "better.")
        lines = [(d.chance, f"chance {pct(d.chance)}", "chance", "top")] if d.chance is not None else []
        out.append(f"<h3>Detector: {esc(d.label)}</h3>")
        out.append('<div class="scroll">' + hbar_chart(rows, label=f"method comparison, {d.name}", lines=lines)
                   + "</div>")
        if act and budgets(act.get("fallback")):
            out.append('<h4>Accuracy against the number of images taken (active+fallback)</h4>')
            out.append('<div class="scroll">' + fallback_chart(d, f"fallback curve, {d.name}") + "</div>")
            mvu = budgets(act.get("mean_views_used"))
            extra = (" Under each budget: how many views were consulted on average (the first look from the IOV "
                     "is one more image, unless the IOV is itself the chosen view).") if mvu else ""
            out.append(f'<p class="caption">Budget 1 is plain active selection; a larger budget lets the verifier '
                       f'take more images when unsure.{extra}</p>')
            gva = num(act.get("generic_view_accuracy"))
            if gva is not None:
                out.append(f'<p class="caption">Generic-view baseline in the same splits: {span(pct(gva))}.</p>')
    items = "".join(f'<dt><span class="sw" style="background:{_METHOD_COLOURS[k]}"></span>{esc(n)}</dt>'
                    f"<dd>{esc(x)}</dd>" for k, (n, x) in legend.items())
    out.append(f'<dl class="legend">{items}</dl>')
    out.append("</section>")
    return "".join(out)


def choices_section(report: Mapping[str, Any], dets: list[Detector]) -> str:
    views = list(report["views"])
    prot = report.get("protocol") if isinstance(report.get("protocol"), Mapping) else {}
    out = ['<section id="choices"><h2>Which views the methods picked</h2>',
           '<p>How often each view was chosen inside the cross-validation. A view that is picked almost every time '
           'is a stable winner; choices spread over many views mean the data cannot tell them apart.</p>']
    for d in dets:
        act = d.active or {}
        panels = []
        if d.static_chosen:
            total = sum(d.static_chosen.values())
            panels.append(("Static: the view picked",
                           f"Per training fold ({total} = {esc(prot.get('repeats', '?'))} repeats × "
                           f"{esc(prot.get('folds', '?'))} folds), the view with the best inner cross-validation "
                           "score.", count_chart(d.static_chosen, views, label="static choices",
                                                                   mark=d.best, colour="#2f5d9e")))
        iov = sorted_counts(act.get("iov_chosen"))
        if iov:
            panels.append(("Active: the first look (IOV)",
                           f"Per training fold ({sum(iov.values())}), the information view (IOV): the view whose "
                           f"image best predicts which camera to trust. On all trials: "
                           f"<b>{esc(act.get('iov', '?'))}</b>.",
                           count_chart(iov, views, label="IOV choices", mark=str(act.get("iov")),
                                        colour="#7a5ea8")))
        ocv = sorted_counts(act.get("ocv_counts"))
        if ocv:
            panels.append(("Active: the judging view (OCV)",
                           f"Per held-out trial ({sum(ocv.values())} predictions), the outcome view (OCV): the "
                           "camera whose detector judged that trial.",
                           count_chart(ocv, views, label="OCV histogram", colour="#3f9b8a")))
        if not panels:
            continue
        out.append(f"<h3>Detector: {esc(d.label)}</h3><div class=\"panels\">")
        for h, cap, svg in panels:
            out.append(f'<div class="panel"><h4>{esc(h)}</h4>{svg}<p class="caption">{cap}</p></div>')
        out.append("</div>")
    out.append("</section>")
    return "".join(out)


def examples_section(examples: Mapping[str, Sequence[np.ndarray]] | None, dets: list[Detector],
                      generic: list[str]) -> str:
    d = dets[0]
    out = ['<section id="examples"><h2>What each camera sees</h2>']
    if not examples:
        out.append('<p class="note">No example images were given to the report.</p></section>')
        return "".join(out)
    out.append(f'<p>The first trials of the recording, as seen from each view, best view first. The accuracy is '
               f'the {esc(d.name)} detector\'s on that view.</p><div class="examples">')
    sc = AccuracyScale([d.acc[v] for v in d.views])
    for v in d.ranked:
        imgs = list(examples.get(v) or [])[:MAX_EXAMPLES]
        tags = (' <span class="tag">★ best</span>' if v == d.best else "") + \
               (' <span class="tag">generic</span>' if v in generic else "")
        cells = "".join(f'<img alt="{esc(v)} example {i + 1}" src="{thumb_uri(img, f"examples[{v!r}][{i}]")}">'
                        for i, img in enumerate(imgs))
        if not cells:
            cells = '<span class="none">no example image</span>'
        out.append(f'<div class="ex{" best" if v == d.best else ""}"><div class="h">'
                   f'<span class="sw" style="background:{sc(d.acc[v])}"></span><b>{esc(v)}</b>'
                   f'{span(pct(d.acc[v]))}{tags}</div><div class="imgs">{cells}</div></div>')
    out.append("</div></section>")
    return "".join(out)


# --------------------------------------------------------------------------- heat-map gallery
def _heat_entry(e: Any, grid: int | None) -> tuple[dict[str, Any] | None, str]:
    """One validated gallery entry of ``report["heatmaps"]["views"][view]``, or (None, why not)."""
    if not isinstance(e, Mapping):
        return None, f"the entry is a {type(e).__name__}, not a mapping"
    try:
        cells = np.asarray(e.get("cells"), dtype=np.float64)
    except (TypeError, ValueError):
        return None, "its cells are not a numeric grid"
    want = f"{grid}×{grid}" if grid else "2-D"
    if cells.ndim != 2 or cells.size == 0 or (grid and cells.shape != (grid, grid)):
        return None, f"its cells have shape {'×'.join(map(str, cells.shape)) or 'scalar'}, expected {want}"
    if not np.isfinite(cells).all():
        return None, "its cells contain NaN or infinity"
    if (cells < 0).any():
        return None, "its cells contain negative weights"
    size = e.get("image_size")
    vals = [num(v) for v in size] if isinstance(size, Sequence) and not isinstance(size, str) else []
    if len(vals) != 2 or any(v is None or v < 1 for v in vals):
        return None, f"image_size must be [W, H] in pixels, got {size!r}"
    W, H = vals
    box = e.get("box")
    bv = [num(v) for v in box] if isinstance(box, Sequence) and not isinstance(box, str) else []
    if len(bv) != 4 or any(v is None for v in bv) or bv[2] <= 0 or bv[3] <= 0:
        return None, f"box must be [x, y, w, h] with w, h > 0, got {box!r}"
    x, y, w, h = bv
    if x < -0.5 or y < -0.5 or x + w > W + 0.5 or y + h > H + 0.5:
        return None, f"box {[round(v, 1) for v in bv]} is not inside the {W:g}×{H:g} image"
    label, pred = e.get("label"), e.get("predicted")
    return {"trial": str(e.get("trial", "?")), "label": None if label is None else str(label),
            "predicted": None if pred is None else str(pred), "confidence": num(e.get("confidence")),
            "cells": cells, "box": (x, y, w, h), "size": (W, H)}, ""


def _thumb_box(box: Sequence[float], size: Sequence[float], tw: int, th: int) -> tuple[int, int, int, int]:
    """A box of the original W×H image in pixels of a tw×th scaled copy: scaled, rounded, clipped."""
    (x, y, w, h), (W, H) = box, size
    sx, sy = tw / W, th / H
    x0 = min(max(round(x * sx), 0), tw - 1)
    y0 = min(max(round(y * sy), 0), th - 1)
    x1 = min(max(round((x + w) * sx), x0 + 1), tw)
    y1 = min(max(round((y + h) * sy), y0 + 1), th)
    return x0, y0, x1 - x0, y1 - y0


def _heat_figure(view: str, i: int, ent: dict[str, Any], img: Any, vmax: float, det: str) -> tuple[str, str]:
    """One gallery figure (HTML) and, if the map could not be drawn, why not."""
    from viewsel_ros.errors import ConfigError
    from viewsel_ros.vision.overlay import overlay

    why = "" if img is not None else "no example image for this trial"
    pic = '<span class="none">no example image</span>'
    if img is not None:
        thumb = thumb_array(img, f"examples[{view!r}][{i}]")
        rgb = np.repeat(thumb[:, :, None], 3, axis=2) if thumb.ndim == 2 else thumb
        th, tw = rgb.shape[:2]
        W, H = ent["size"]
        if abs(th - H * tw / W) > 1.0 + 0.03 * th:
            why = (f"the example image ({tw}×{th}) is not a scaled copy of the {W:g}×{H:g} image the map "
                   "belongs to")
        else:
            try:
                rgb = overlay(rgb, ent["cells"], box=_thumb_box(ent["box"], ent["size"], tw, th),
                              alpha=HEATMAP_ALPHA, colormap=HEATMAP_COLORMAP, vmax=vmax,
                              interpolation=HEATMAP_INTERPOLATION)
            except (DataError, ConfigError, ImageError) as exc:
                why = f"the map does not fit the {tw}×{th} example image ({exc})"
        alt = f"{view}, trial {ent['trial']}: " + ("example image (no heat map)" if why else "forest heat map")
        pic = f'<img alt="{esc(alt)}" width="{tw}" height="{th}" src="{png_uri(rgb, f"heatmaps[{view!r}][{i}]")}">'
    lab, pred, conf = ent["label"], ent["predicted"], ent["confidence"]
    wrong = lab is not None and pred is not None and lab != pred
    mark = ('<span class="wrong" title="the forest got this trial wrong">✗ wrong</span>' if wrong else
            '<span class="right" title="the forest got this trial right">✓</span>' if lab is not None and pred
            is not None else "")
    conf_t = f" {span(f'{conf:.2f}')}" if conf is not None else ""
    cap = (f'<span class="tid" title="trial id">{esc(ent["trial"])}</span>'
           f'<span>true: <b>{esc(lab if lab is not None else "?")}</b></span>'
           f'<span>{esc(det)}: <b>{esc(pred if pred is not None else "?")}</b>{conf_t} {mark}</span>')
    if why:
        cap += f'<span class="hm-bad">heat map not drawn: {esc(why)}</span>'
    return f'<figure class="hm{" hm-wrong" if wrong else ""}">{pic}<figcaption>{cap}</figcaption></figure>', why


def _heat_legend(vmax: float) -> str:
    """A gradient bar of the gallery's colour map, 0 → vmax."""
    import cv2

    from viewsel_ros.vision.overlay import COLORMAPS

    n = 17
    ramp = np.round(np.linspace(0, 255, n)).astype(np.uint8)[None, :]
    rgb = cv2.cvtColor(cv2.applyColorMap(ramp, COLORMAPS[HEATMAP_COLORMAP]), cv2.COLOR_BGR2RGB)[0]
    stops = "".join(f'<stop offset="{k / (n - 1):.4f}" stop-color="#{int(c[0]):02x}{int(c[1]):02x}{int(c[2]):02x}"/>'
                    for k, c in enumerate(rgb))
    bar_w = 300.0
    return (f'<svg class="chart legend hm-legend" viewBox="0 0 {px(bar_w + 130)} 46" width="{px(bar_w + 130)}" '
            f'height="46" role="img" aria-label="heat map colour scale">'
            f'<defs><linearGradient id="vs-heat" x1="0" x2="1" y1="0" y2="0">{stops}</linearGradient></defs>'
            f'<rect x="60" y="6" width="{px(bar_w)}" height="14" fill="url(#vs-heat)" stroke="#888" '
            'stroke-width="0.5"/>'
            f'<text class="tick" x="54" y="17" text-anchor="end">0</text>'
            f'<text class="tick" x="{px(66 + bar_w)}" y="17">{esc(f"{vmax:.3g}")}</text>'
            f'<text class="tick" x="{px(60 + bar_w / 2)}" y="38" text-anchor="middle">'
            f'weight of a pixel: low → high (0 → {esc(f"{vmax:.3g}")}, the same scale for every image)'
            '</text></svg>')


def heatmaps_section(report: Mapping[str, Any], examples: Mapping[str, Sequence[np.ndarray]] | None,
                      dets: list[Detector]) -> str:
    """"Where the forest looks": the forest's heat maps over the example thumbnails (``report["heatmaps"]``).

    Lenient like the other optional sections: a malformed entry is shown as a note (``class="hm-bad"``)
    instead of its map, and the page still renders.
    """
    hm = report.get("heatmaps")
    if hm is None:
        return ""
    head = '<section id="heatmaps"><h2>Where the forest looks</h2>'
    if not isinstance(hm, Mapping) or not isinstance(hm.get("views"), Mapping) or not hm["views"]:
        return head + ('<p class="note hm-bad">The report\'s heat-map entry names no views with maps, so '
                       'there is nothing to show.</p></section>')
    det = str(hm.get("detector") or "forest")
    gs = hm.get("grid_size")
    grid = int(gs) if isinstance(gs, (int, np.integer)) and not isinstance(gs, bool) and gs > 0 else None
    if not examples:
        return head + ('<p class="note">No example images were given to the report, so the heat maps have no '
                       'picture to be drawn on.</p></section>')
    order = [str(v) for v in hm["views"]]
    shown = order[:HEATMAP_MAX_VIEWS]
    # validate every entry shown first: the colour scale must be known before drawing
    rows: list[tuple[str, list[tuple[dict[str, Any] | None, str]], str]] = []
    for v in shown:
        ents = hm["views"][v]
        if not isinstance(ents, Sequence) or isinstance(ents, (str, bytes)):
            rows.append((v, [], f"its entry is a {type(ents).__name__}, not a list of trials"))
            continue
        rows.append((v, [_heat_entry(e, grid) for e in list(ents)[:MAX_EXAMPLES]], ""))
    cell_max = max([float(e["cells"].max()) for _, ents, _ in rows for e, _ in ents if e is not None], default=0.0)
    vmax = num(hm.get("vmax"))
    vnote = ""
    if vmax is None or vmax <= 0:
        vnote = (" The report gave no usable top of the colour scale, so it is the largest weight shown "
                 "here.")
        vmax = cell_max
    d = next((x for x in dets if x.name == det), None)
    sc = AccuracyScale([d.acc[v] for v in d.views]) if d is not None else None
    interp = ("nearest-neighbour (each coloured block is exactly one grid cell, the paper's definition)"
              if HEATMAP_INTERPOLATION == "nearest" else
              "linear interpolation (smoothed for display; the paper's definition is one weight per cell)")
    g = f"{grid}×{grid}" if grid else "cell"
    out = [head]
    out.append(f'<p>For the example trials of each view (the same images as above), where the <b>{esc(det)}</b> '
               f'detector found its evidence: red = high weight, blue = low. Views in the {esc(det)} detector\'s '
               f'ranking, best first')
    if len(order) > len(shown):
        out.append(f'; the best {len(shown)} of the {len(order)} views with maps are shown')
    if d is not None:
        out.append(f'; next to each view, the {esc(det)} detector\'s accuracy on it')
    out.append('. Under each image: the trial, its true outcome, and the forest\'s verdict with its confidence; '
               'a red outline and <span class="wrong eg">✗ wrong</span> mark a wrong verdict.</p>')
    out.append(_heat_legend(vmax))
    out.append('<div class="hmrows">')
    bad = 0
    for v, ents, why in rows:
        imgs = list((examples or {}).get(v) or [])
        tags = (' <span class="tag">★ best</span>' if d is not None and v == d.best else "")
        acc = ""
        if d is not None and v in d.acc:
            acc = (f'<span class="sw" style="background:{sc(d.acc[v])}"></span>' if sc else "") + \
                  span(pct(d.acc[v]))
        cells = []
        notes = []
        if why:
            notes.append(f"no maps: {why}")
            bad += 1
        elif not imgs:
            notes.append("no example images of this view were given, so its maps are not drawn")
            bad += len(ents)
        else:
            for i, (ent, reason) in enumerate(ents):
                if ent is None:
                    notes.append(f"trial {i + 1}: map skipped, {reason}")
                    bad += 1
                    continue
                fig, fwhy = _heat_figure(v, i, ent, imgs[i] if i < len(imgs) else None, vmax, det)
                cells.append(fig)
                bad += bool(fwhy)
            if len(ents) < min(len(imgs), MAX_EXAMPLES):
                notes.append(f"{min(len(imgs), MAX_EXAMPLES) - len(ents)} example trial(s) have no heat map")
        note = "".join(f'<p class="note hm-bad">{esc(n)}.</p>' for n in notes)
        out.append(f'<div class="hmrow{" best" if d is not None and v == d.best else ""}"><div class="h">'
                   f'<b>{esc(v)}</b><span class="acc">{acc}{tags}</span></div>'
                   f'<div class="figs">{"".join(cells)}{note}</div></div>')
    out.append("</div>")
    note = f" {esc(hm['note'])}" if isinstance(hm.get("note"), str) and hm["note"].strip() else ""
    out.append(
        f'<p class="caption">How the maps are made (Saran et al., after Yao et al.\'s fine-grained discriminative '
        f'forest): each tree of the forest tests, at every node on an image\'s path from the root to a leaf, one '
        f'rectangular patch of the network\'s {g} feature grid with a small classifier. A pixel\'s weight is the '
        f'sum, over every tree, of the probability of the predicted class given by each patch classifier on the '
        f'image\'s path whose patch covers that pixel: pixels that many confident tests looked at are hot. The '
        f'grid covers the part of the image the network saw (its centre square, outlined by where the colour '
        f'stops); the rest is not coloured, since no patch covers it. Drawn with {interp}, scaled 0 → '
        f'{esc(f"{vmax:.3g}")} (the largest weight over all the maps), one scale for every image so colours compare '
        f'across views and trials.{vnote}{note}</p>')
    if bad:
        out.append(f'<p class="note hm-bad">{bad} of the maps could not be drawn; the reasons are given in '
                   'place.</p>')
    out.append("</section>")
    return "".join(out)


def _pm(d: Any) -> str:
    """A paired difference ``{"mean", "se"}`` as ``"+1.2 ± 0.8"`` (points), an en dash if absent."""
    if not isinstance(d, Mapping) or num(d.get("mean")) is None:
        return "–"
    se = num(d.get("se"))
    return f"{round(100 * num(d['mean']), 1) + 0.0:+.1f}" + (f" ± {100 * se:.1f}" if se is not None else "")


def ablation_section(report: Mapping[str, Any]) -> str:
    """The paper's Tables I-III: rows the views, columns backbone × features, the summary rows and
    the paired differences to the first column; then the nested choice among the columns."""
    ab = report.get("ablation")
    if not isinstance(ab, Mapping) or not isinstance(ab.get("columns"), Sequence) or not ab["columns"]:
        return ""
    cols = [c for c in ab["columns"] if isinstance(c, Mapping) and isinstance(c.get("per_view"), Mapping)]
    if not cols:
        return ""
    views = [str(v) for v in ab.get("views") or cols[0]["per_view"]]
    from viewsel_ros.evaluate.ablation import combination_name

    bb = report.get("backbone", {}).get("name") if isinstance(report.get("backbone"), Mapping) else None
    cur = combination_name(bb, str(report.get("features"))) if bb else None
    ref = ab.get("reference", cols[0].get("name"))

    def head(c: Mapping[str, Any]) -> str:
        name = str(c.get("name", "?"))
        backbone, _, kind = name.partition("/")
        dim = f"<br><small>{esc(c['dim'])}-d</small>" if c.get("dim") else ""
        return (f'<th class="n{" curc" if name == cur else ""}">{esc(backbone.replace("efficientnet_", ""))}<br>'
                f'<b>{esc(kind or name)}</b>{dim}</th>')

    rows = []
    for v in views:
        vals = [num(c["per_view"].get(v)) for c in cols]
        best = max((x for x in vals if x is not None), default=None)
        cells = "".join(f'<td class="n">{"<b>" if x is not None and x == best else ""}{esc(pct(x))}'
                        f'{"</b>" if x is not None and x == best else ""}</td>' for x in vals)
        rows.append(f"<tr><th>{esc(v)}</th>{cells}</tr>")

    def row(label: str, cells: list[str], cls: str = "sum") -> str:
        return f'<tr class="{cls}"><th>{label}</th>' + "".join(f'<td class="n">{c}</td>' for c in cells) + "</tr>"

    def get(c: Mapping[str, Any], key: str) -> Any:
        v = c.get(key)
        return v.get("accuracy") if isinstance(v, Mapping) else v

    rows.append(row("mean view", [esc(pct(get(c, "mean_view"))) for c in cols]))
    rows.append(row("best view", [f'{esc(pct(get(c, "best_view")))}<br><small>{esc((c.get("best_view") or {}).get("view", ""))}</small>'
                                  for c in cols]))
    rows.append(row("static, nested", [esc(pct(get(c, "static"))) for c in cols]))
    if any(c.get("active") for c in cols):
        rows.append(row("active, nested", [esc(pct(get(c, "active"))) for c in cols]))
    keys = [("mean_view", "Δ mean view"), ("best_view", "Δ best view"), ("static", "Δ static"), ("active", "Δ active")]
    for key, label in keys:
        if any(isinstance(c.get("difference"), Mapping) and key in c["difference"] for c in cols):
            rows.append(row(esc(label), [esc(_pm((c.get("difference") or {}).get(key))) if c.get("name") != ref
                                         else "ref." for c in cols], "diff"))
    auto = ab.get("auto") if isinstance(ab.get("auto"), Mapping) else {}
    auto_t = ""
    if auto:
        chosen = auto.get("chosen") if isinstance(auto.get("chosen"), Mapping) else {}
        picks = ", ".join(f"{esc(k)} {esc(n)}" for k, n in chosen.items())
        auto_t = (f'<p><b>Chosen inside each training fold</b> (the column with the best mean accuracy over views, '
                  f'kept over the first only when it wins by more than a point, then its view by static selection; '
                  f'nested: the honest figure for choosing the features too): {esc(pct(auto.get("accuracy")))} '
                  f'({esc(_pm(auto.get("difference")))} points vs the first column\'s static); outer folds per column: '
                  f'{picks}. On all trials: {esc(auto.get("reason", ""))}.</p>')
    cur_t = (f" The highlighted column, <code>{esc(cur)}</code>, is the one the rest of this page is about."
             if cur and any(c.get("name") == cur for c in cols) else "")
    return ('<section id="ablation"><h2>Which network and layer: the ablation</h2>'
            f'<p>Every backbone × feature kind with the same detector ({esc(ab.get("detector", "svm"))}) on the same '
            f'splits, as in the paper\'s Tables I–III: per-view accuracy (the best of each row in bold), then the mean '
            f'over views, the best view, nested static and nested active selection, and each column\'s paired '
            f'difference to the first (points; {esc(ab.get("note", ""))}).{cur_t}</p>'
            f'<div class="scroll"><table class="ablation"><tr><th>view</th>{"".join(head(c) for c in cols)}</tr>'
            + "".join(rows) + f"</table></div>{auto_t}</section>")
