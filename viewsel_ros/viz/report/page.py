"""The whole page: the headline, glossary and footer around the sections, with the stylesheet
(``report.css``) and script (``report.js``) of this package inlined; :func:`render_html`, :func:`write_html`."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np

from viewsel_ros.contract import ViewsConfig
from viewsel_ros.fsutil import atomic_write
from viewsel_ros.viz.report.formatting import esc, num, pct, pct_pts, span
from viewsel_ros.viz.report.poses3d import poses_section
from viewsel_ros.viz.report.reliability import calibration_section
from viewsel_ros.viz.report.results import Detector, best_fallback, check_report, generic_views
from viewsel_ros.viz.report.risk import risk_section
from viewsel_ros.viz.report.sections import (
    choices_section,
    compare_section,
    examples_section,
    ablation_section,
    heatmaps_section,
    per_view_section,
)


def _asset(name: str) -> str:
    """A data file of this package (``report.css``, ``report.js``) as text."""
    return files(__package__).joinpath(name).read_text(encoding="utf-8")


def _protocol_line(report: Mapping[str, Any], det0: Detector) -> str:
    prot = report.get("protocol") if isinstance(report.get("protocol"), Mapping) else {}
    R, k = prot.get("repeats"), prot.get("folds")
    m = num(report.get("trials"))
    p = det0.mean_acc if det0.mean_acc is not None else 0.8
    parts = []
    if R is not None and k is not None:
        parts.append(f"{esc(R)} repeats × {esc(k)}-fold cross-validation on the same (paired) splits for every "
                     "view and method")
    else:
        parts.append("cross-validation on the same (paired) splits for every view and method")
    if m:
        swing = max(1, round(100 * math.sqrt(max(p * (1 - p), 0.01) / m)))
        few = "a few dozen" if m < 100 else f"{int(m)}"
        parts.append(f"with {few} trials ({int(m)} here) one repeat swings by about ±{swing} points, so "
                     "differences of a point or two are noise; the ± figures are the spread over repeats")
    return "Protocol: " + "; ".join(parts) + "."


def _classes_phrase(classes: Sequence[str]) -> str:
    if len(classes) == 2:
        a, b = classes
        if "success" in classes:
            a, b = "success", [c for c in classes if c != "success"][0]
        return f"“{esc(a)}” from “{esc(b)}”"
    return f"the {len(classes)} outcomes (" + ", ".join(f"“{esc(c)}”" for c in classes) + ")"


def _headline(report: Mapping[str, Any], dets: list[Detector], generic: list[str]) -> str:
    d = dets[0]
    names = list(report["views"])
    classes = [str(c) for c in report.get("classes") or []]
    gen = generic[0] if generic else None
    out = ['<section id="summary" class="card headline">']
    out.append(f'<div class="big">Best view: {esc(d.best)} — {span(pct(d.best_acc))}</div>')
    s = (f"Of the {len(names)} camera views, <b>{esc(d.best)}</b> tells "
         f"{_classes_phrase(classes) if classes else 'the outcomes'} apart best: a detector trained on its images "
         f"was right on {span(pct(d.best_acc))} of the trials it had not been trained on, against "
         f"{span(pct(d.mean_acc))} for a camera picked at random")
    if gen is not None:
        s += f" and {span(pct(d.acc[gen]))} for the generic whole-scene view <b>{esc(gen)}</b>"
    if d.chance is not None:
        s += f" (always guessing the most common outcome: {span(pct(d.chance))})"
    out.append(f"<p>{s}.</p>")
    if d.static_acc is not None:
        most = max(d.static_chosen.items(), key=lambda kv: kv[1]) if d.static_chosen else None
        total = sum(d.static_chosen.values())
        s2 = (f"That figure is slightly optimistic, because the winner was picked on those same scores. Picking the "
              f"view on the training trials only and testing it on held-out ones (“nested” cross-validation) "
              f"gives {span(pct(d.static_acc))}")
        if most and total:
            s2 += f"; that procedure picked <b>{esc(most[0])}</b> in {most[1]} of its {total} runs"
        out.append(f'<p class="sub">{s2}.</p>')
    act = d.active
    if act:
        s3 = (f"Choosing the camera per trial instead (“active”: one image from the view "
              f"<b>{esc(act.get('iov', '?'))}</b> "
              f"predicts which camera will judge that trial correctly) scores {span(pct(act.get('accuracy')))} "
              "in the same nested test")
        bf = best_fallback(act)
        if bf:
            s3 += (f"; asking the next-ranked cameras too when the first is unsure reaches {span(pct(bf[1]))} "
                   f"with up to {bf[0]} view{'s' if bf[0] != 1 else ''}")
        if num(act.get("oracle_accuracy")) is not None:
            s3 += (f". No selection can beat the oracle, {span(pct(act.get('oracle_accuracy')))}: the share of "
                   "trials on which at least one camera's detector is right")
        out.append(f'<p class="sub">{s3}.</p>')
    tiles = [("best view " + str(d.best) + " (optimistic)", d.best_acc, d.best_std, True),
             ("static selection, nested", d.static_acc, d.static_std, False)]
    if act:
        tiles.append(("active selection, nested", num(act.get("accuracy")), num(act.get("std")), False))
        bf = best_fallback(act)
        if bf:
            tiles.append((f"active+fallback, ≤{bf[0]} views", bf[1], None, False))
    tiles.append(("mean over views (random view)", d.mean_acc, None, False))
    if gen is not None:
        tiles.append((f"generic view {gen}", d.acc[gen], d.std[gen], False))
    if d.chance is not None:
        tiles.append(("chance (most common outcome)", d.chance, None, False))
    out.append('<div class="tiles">')
    for k, v, sd, win in tiles:
        if v is None:
            continue
        sdt = f' <span class="k num">± {esc(pct_pts(sd))}</span>' if sd else ""
        out.append(f'<div class="tile{" win" if win else ""}"><div class="k">{esc(k)}</div>'
                   f'<div class="v">{span(pct(v))}{sdt}</div></div>')
    out.append("</div>")
    mode = report.get("mode")
    if isinstance(mode, Mapping) and mode.get("chosen"):
        reason = f" — {esc(mode['reason'])}" if mode.get("reason") else ""
        out.append(f'<div class="mode">Mode the trained model uses: <b>{esc(mode["chosen"])}</b>{reason}</div>')
    if len(dets) > 1:
        others = "; ".join(f"<b>{esc(o.name)}</b>: best view {esc(o.best)} ({span(pct(o.best_acc))}), static nested "
                           f"{span(pct(o.static_acc))}" for o in dets[1:])
        out.append(f'<p class="sub">Figures above are for the detector <b>{esc(d.name)}</b>. Other detectors: '
                   f"{others}.</p>")
    out.append(f'<p class="meta">{_protocol_line(report, d)}</p>')
    out.append("</section>")
    return "".join(out)


_GLOSSARY = (
    ("view", "one camera position; the candidates are the places a camera could be mounted."),
    ("detector", "a classifier that looks at one image of a view (as CNN features) and says whether the task "
                 "succeeded or failed."),
    ("accuracy", "the share of trials whose outcome the detector called correctly, measured on trials it was not "
                 "trained on."),
    ("cross-validation", "the trials are split into k parts; each part is tested by a model trained on the "
                         "others. Repeating with other random splits (the same splits for every view and method) "
                         "gives the ± spread."),
    ("nested", "any choice (which view, which IOV) is made inside the training part only, with a second, inner "
               "cross-validation, so the score is that of the whole procedure on new data."),
    ("static selection", "always use the same one camera."),
    ("active selection", "take a first image from the information view (IOV), predict from it which camera "
                         "(the outcome view, OCV) will be right on this trial, and use that camera's detector."),
    ("fallback", "if the chosen camera's detector is unsure, also ask the next camera in the ranking, up to a "
                 "budget."),
    ("oracle", "an imaginary chooser that always picks a camera whose detector is right: the ceiling."),
    ("generic view", "a far camera that sees the whole scene: the natural default without view selection."),
)


def _footer(report: Mapping[str, Any], views: ViewsConfig | None) -> str:
    bits = []
    if report.get("features"):
        bits.append(f"features: {esc(report['features'])}")
    bb = report.get("backbone")
    if isinstance(bb, Mapping) and bb.get("name"):
        bits.append(f"backbone: {esc(bb['name'])}" + (f" (sha256 {esc(str(bb.get('sha256', ''))[:12])}…)"
                                                     if bb.get("sha256") else ""))
    if report.get("fingerprint"):
        bits.append(f"training data fingerprint: {esc(str(report['fingerprint'])[:16])}…")
    dropped = report.get("dropped_trials")
    if isinstance(dropped, Sequence) and not isinstance(dropped, str):
        bits.append(f"dropped trials: {len(dropped)}")
    prot = report.get("protocol")
    if isinstance(prot, Mapping) and "seed" in prot:
        bits.append(f"seed: {esc(prot['seed'])}")
    tm = report.get("timing")
    if isinstance(tm, Mapping):
        bits.append("timing: " + ", ".join(f"{esc(k)} {esc(v)} s" for k, v in tm.items()))
    if views is not None:
        bits.append(f"views file: {esc(views.source)}")
    bits.append(f"schema {esc(report.get('schema'))}; written by viewsel_ros")
    return "<footer>" + " · ".join(bits) + "</footer>"


def render_html(report: Mapping, views: ViewsConfig | None, examples: Mapping[str, Sequence[np.ndarray]] | None = None,
                title: str = "viewsel report") -> str:
    """The evaluation report as one self-contained HTML page.

    Args:
        report: a ``viewsel.report/1`` dict (as ``viewsel evaluate`` writes it), optionally with
            ``active``, ``mode``, ``ablation`` and ``heatmaps`` sections. ``heatmaps`` (the
            forest's maps of the example trials: ``{"detector", "grid_size", "vmax", "note", "views":
            {view: [{"trial", "label", "predicted", "confidence", "cells", "box", "image_size"}]}}``, one
            entry per ``examples[view]`` image in the same order) becomes the gallery "Where the forest
            looks"; a malformed entry is skipped with a note on the page, not an error.
        views: the views file (for poses and generic flags); ``None`` draws no camera layout.
        examples: ``{view: [RGB uint8 images]}`` (e.g. ``Dataset.examples``); at most
            :data:`~viewsel_ros.viz.report.sections.MAX_EXAMPLES` per view are shown, shrunk to
            :data:`~viewsel_ros.viz.report.images.MAX_THUMB` pixels.
        title: the page title.

    Returns:
        The HTML text (UTF-8, no external reference: images are ``data:`` URIs).

    Raises:
        DataError: ``report`` is not a complete ``viewsel.report/1`` dict.
        ImageError: an example image is not a uint8 RGB (or grey) array.
    """
    check_report(report)
    names = [str(v) for v in report["views"]]
    active = report.get("active") if isinstance(report.get("active"), Mapping) else {}
    dets = [Detector(str(k), v, names, active.get(k)) for k, v in report["detectors"].items()]
    generic = generic_views(report, views, names)
    classes = report.get("classes") or []
    counts = report.get("class_counts") if isinstance(report.get("class_counts"), Mapping) else {}
    cls_t = ", ".join(f"{esc(c)} {esc(counts[c])}" if c in counts else esc(c) for c in classes)
    meta = (f"{esc(report.get('trials', '?'))} recorded trials ({cls_t}) · {len(names)} candidate camera views · "
            f"detector{'s' if len(dets) > 1 else ''}: {esc(', '.join(d.name for d in dets))}")
    body = [
        f"<header><h1>{esc(title)}</h1><p class=\"meta\">{meta}</p>"
        "<p>Which camera viewpoint best tells whether a robot's task succeeded? Each candidate view's images were "
        "used to train a detector, and every detector was scored on trials it had not seen.</p></header>",
        _headline(report, dets, generic),
        per_view_section(dets, generic),
        compare_section(dets, generic),
        calibration_section(report, dets),
        risk_section(report),
        choices_section(report, dets),
        poses_section(dets, names, views, generic),
        examples_section(examples, dets, generic),
        heatmaps_section(report, examples, dets),
        ablation_section(report),
        '<section id="glossary"><h2>Words used on this page</h2><dl class="gloss">'
        + "".join(f"<dt>{esc(k)}</dt><dd>{esc(v)}</dd>" for k, v in _GLOSSARY) + "</dl></section>",
        _footer(report, views),
    ]
    defs = ('<svg width="0" height="0" style="position:absolute" aria-hidden="true"><defs>'
            '<pattern id="vs-hatch" width="6" height="6" patternUnits="userSpaceOnUse" '
            'patternTransform="rotate(45)"><rect width="2.2" height="6" fill="#ffffff" fill-opacity="0.6"/>'
            "</pattern></defs></svg>")
    css, script = _asset("report.css"), _asset("report.js")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{esc(title)}</title><style>\n{css}</style></head><body>{defs}<main>"
            + "\n".join(body) + f"</main><script>\n{script}</script></body></html>\n")


def write_html(path: str | Path, report: Mapping, views: ViewsConfig | None,
               examples: Mapping[str, Sequence[np.ndarray]] | None = None, title: str = "viewsel report") -> Path:
    """Render the report (:func:`render_html`) and write it atomically to ``path``.

    The page is written to a temporary file in the same directory and moved over ``path``
    with ``os.replace``, so a reader never sees half a page; an existing file is overwritten.

    Returns:
        The path written.

    Raises:
        DataError, ImageError: see :func:`render_html`.
        ConfigError: the directory of ``path`` does not exist or is not writable.
    """
    from viewsel_ros.errors import ConfigError

    path = Path(path)
    text = render_html(report, views, examples, title=title)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ConfigError(str(path), f"directory {parent} does not exist", "create it or choose another --html path")
    try:
        return atomic_write(path, text)
    except OSError as exc:
        raise ConfigError(str(path), f"cannot write in {parent}: {exc.strerror}",
                          "choose a writable --html path") from None
