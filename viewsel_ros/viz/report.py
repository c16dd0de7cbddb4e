"""The evaluation report as one self-contained HTML page (``evaluate --html FILE``).

The page needs nothing but a browser: no external URL, no CDN, no fetch. Styling is inline CSS,
charts are inline SVG drawn here in Python, example images are base64 PNG ``data:`` URIs, and a
small inline vanilla script only adds drag-to-rotate to the 3-D camera layout (without
JavaScript the layout still shows as a fixed oblique picture).

It is written for a reader who knows nothing of ROS: a headline says which camera view wins,
by how much against a camera picked at random and the generic whole-scene view, and how honest
that figure is; then per-view accuracy bars per detector, the comparison of static / active /
fallback / oracle selection, how often each view was chosen, where the cameras are (coloured
by accuracy) and what they see, and, for the discriminative forest, where in the image it looks
(its heat maps over the example thumbnails, ``report["heatmaps"]``).

Input is a ``viewsel.report/1`` dict (see :func:`viewsel_ros.training.evaluate`), optionally
with the ``active`` and ``mode`` sections of active viewpoint selection; every section the
report lacks is left out with a short note instead.
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from viewsel_ros.contract import ViewsConfig
from viewsel_ros.fsutil import atomic_write, png_bytes
from viewsel_ros.errors import DataError, ImageError

REPORT_SCHEMA = "viewsel.report/1"

#: thumbnails larger than this (longest side, pixels) are shrunk before embedding
MAX_THUMB = 160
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

_DETECTOR_NAMES = {
    "svm": "linear support-vector machine",
    "forest": "fine-grained discriminative forest",
    "logreg": "logistic regression",
}

# viridis, sampled; accuracies are mapped so that the best view is the darkest
_VIRIDIS = ((0.0, (68, 1, 84)), (0.125, (71, 44, 122)), (0.25, (59, 81, 139)), (0.375, (44, 113, 142)),
            (0.5, (33, 144, 141)), (0.625, (39, 173, 129)), (0.75, (92, 200, 99)), (0.875, (170, 220, 50)),
            (1.0, (253, 231, 37)))
_LIGHTEST = 0.9  # the worst view gets viridis(0.9), light but still visible on white
_AZ0, _EL0 = math.radians(-125.0), math.radians(50.0)  # initial viewing direction of the 3-D layout


# =========================================================================== small helpers
def _e(value: Any) -> str:
    """HTML-escape any value (quotes too, so it is safe in attributes)."""
    return html.escape(str(value), quote=True)


def _pct(value: Any) -> str:
    """An accuracy in [0, 1] as ``"97.2 %"`` (one decimal), or an en dash if unknown."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "–"
    if not math.isfinite(v):
        return "–"
    return f"{100.0 * v:.1f} %"


def _pts(value: Any) -> str:
    """A standard deviation of an accuracy, in percentage points: ``"0.8"``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "–"
    return f"{100.0 * v:.1f}" if math.isfinite(v) else "–"


def _num(value: Any) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _f(x: float) -> str:
    """A pixel coordinate for SVG."""
    return f"{x:.1f}"


def _span(text: str, cls: str = "num") -> str:
    return f'<span class="{cls}">{_e(text)}</span>'


def _colour(t: float) -> str:
    """viridis(t) as ``#rrggbb``, t in [0, 1]."""
    t = min(1.0, max(0.0, t))
    for (t0, c0), (t1, c1) in zip(_VIRIDIS, _VIRIDIS[1:]):
        if t <= t1:
            u = (t - t0) / (t1 - t0)
            return "#" + "".join(f"{round(a + (b - a) * u):02x}" for a, b in zip(c0, c1))
    return "#fde725"


class _Scale:
    """Accuracy → colour: the view with the highest accuracy is the darkest."""

    def __init__(self, values: Sequence[float]) -> None:
        vals = [v for v in values if v is not None]
        lo, hi = (min(vals), max(vals)) if vals else (0.0, 1.0)
        if hi - lo < 1e-9:
            lo, hi = lo - 0.05, hi + 0.05
        self.lo, self.hi = lo, hi

    def __call__(self, value: float | None) -> str:
        if value is None:
            return "#bbbbbb"
        u = (value - self.lo) / (self.hi - self.lo)
        return _colour(_LIGHTEST * (1.0 - u))


def _sorted_counts(counts: Mapping[str, Any] | None) -> dict[str, int]:
    out: dict[str, int] = {}
    for k, v in (counts or {}).items():
        n = _num(v)
        if n is not None:
            out[str(k)] = int(round(n))
    return out


def _budgets(mapping: Mapping[str, Any] | None) -> list[tuple[int, float]]:
    """``{"1": acc, "2": acc}`` → sorted ``[(1, acc), (2, acc)]`` (non-numeric keys skipped)."""
    out = []
    for k, v in (mapping or {}).items():
        try:
            b = int(str(k))
        except ValueError:
            continue
        val = _num(v)
        if val is not None:
            out.append((b, val))
    return sorted(out)


# =========================================================================== validation
def _check_report(report: Any) -> None:
    if not isinstance(report, Mapping):
        raise DataError("report", f"must be a mapping (the parsed report JSON), got {type(report).__name__}",
                        "pass the dict `viewsel evaluate --report` writes")
    schema = report.get("schema")
    if schema != REPORT_SCHEMA:
        raise DataError("report", f"schema is {schema!r}, expected {REPORT_SCHEMA!r}",
                        "pass a report written by this version of `viewsel evaluate`")
    dets = report.get("detectors")
    if not isinstance(dets, Mapping) or not dets:
        raise DataError("report: detectors", "the report holds no detector results",
                        "evaluate with at least one detector")
    views = report.get("views")
    if not isinstance(views, Sequence) or isinstance(views, str) or not views:
        raise DataError("report: views", "the report names no views", "pass a complete report")
    for name, det in dets.items():
        if not isinstance(det, Mapping) or not isinstance(det.get("per_view"), Mapping):
            raise DataError(f"report: detectors.{name}", "lacks 'per_view' accuracies", "pass a complete report")
        missing = [v for v in views if v not in det["per_view"]]
        if missing:
            raise DataError(f"report: detectors.{name}.per_view", f"has no accuracy for view(s) {missing}",
                            "pass a complete report")


def _thumb_array(img: Any, where: str) -> np.ndarray:
    """An RGB (or grey) uint8 image as it is embedded: (h, w) grey or (h, w, 3) RGB, shrunk to
    :data:`MAX_THUMB` pixels (longest side)."""
    import cv2

    arr = np.asarray(img)
    if arr.dtype != np.uint8 or not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] in (1, 3, 4))) \
            or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ImageError(where, f"example image must be uint8 (H, W, 3) RGB, got {arr.dtype} {arr.shape}",
                         "pass Dataset.examples (RGB uint8 thumbnails)")
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if arr.ndim == 3 and arr.shape[2] == 4:
        arr = arr[:, :, :3]
    h, w = arr.shape[:2]
    s = MAX_THUMB / max(h, w)
    if s < 1:
        arr = cv2.resize(arr, (max(1, round(w * s)), max(1, round(h * s))), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(arr)


def _png_uri(arr: np.ndarray, where: str) -> str:
    """A (h, w) grey or (h, w, 3) RGB uint8 array as a PNG data URI."""
    return "data:image/png;base64," + base64.b64encode(png_bytes(arr, where=where)).decode("ascii")


def _thumb_uri(img: Any, where: str) -> str:
    """An RGB (or grey) uint8 image as a PNG data URI, shrunk to :data:`MAX_THUMB` pixels."""
    return _png_uri(_thumb_array(img, where), where)


# =========================================================================== report access
class _Det:
    """Convenience view of one detector's results."""

    def __init__(self, name: str, data: Mapping[str, Any], views: list[str], active: Mapping[str, Any] | None):
        self.name = name
        self.data = data
        self.views = views
        self.acc = {v: _num(data["per_view"][v].get("accuracy")) if isinstance(data["per_view"][v], Mapping)
                    else None for v in views}
        self.std = {v: _num(data["per_view"][v].get("std")) if isinstance(data["per_view"][v], Mapping)
                    else None for v in views}
        known = [v for v in views if self.acc[v] is not None]
        best = data.get("best_view")
        if best not in self.acc and known:
            best = max(known, key=lambda v: self.acc[v])
        self.best = best
        self.best_acc = _num(data.get("best_view_accuracy"))
        if self.best_acc is None and best in self.acc:
            self.best_acc = self.acc[best]
        self.best_std = _num(data.get("best_view_std"))
        if self.best_std is None and best in self.std:
            self.best_std = self.std[best]
        self.mean_acc = _num(data.get("mean_view_accuracy"))
        if self.mean_acc is None and known:
            self.mean_acc = float(np.mean([self.acc[v] for v in known]))
        self.chance = _num(data.get("majority_rate"))
        static = data.get("static") if isinstance(data.get("static"), Mapping) else {}
        self.static_acc = _num(static.get("accuracy"))
        self.static_std = _num(static.get("std"))
        self.static_chosen = _sorted_counts(static.get("chosen"))
        self.active = active if isinstance(active, Mapping) else None
        order = {v: i for i, v in enumerate(views)}
        self.ranked = sorted(views, key=lambda v: (-(self.acc[v] if self.acc[v] is not None else -1), order[v]))

    @property
    def label(self) -> str:
        long = _DETECTOR_NAMES.get(self.name)
        return f"{self.name} ({long})" if long else self.name


def _generic_views(report: Mapping[str, Any], views: ViewsConfig | None, names: list[str]) -> list[str]:
    gen = report.get("generic_views")
    if isinstance(gen, Sequence) and not isinstance(gen, str):
        out = [str(g) for g in gen if str(g) in names]
    else:
        out = []
    if not out and views is not None:
        out = [v.name for v in views.views if v.generic and v.name in names]
    return out


# =========================================================================== SVG charts
def _svg_open(w: float, h: float, label: str, cls: str = "chart") -> str:
    return (f'<svg class="{cls}" viewBox="0 0 {_f(w)} {_f(h)}" width="{_f(w)}" height="{_f(h)}" '
            f'role="img" aria-label="{_e(label)}" preserveAspectRatio="xMinYMin meet">')


def _text_width(text: str, size: float = 12.0) -> float:
    return 0.58 * size * len(text)


def _short(name: str, n: int = 26) -> str:
    return name if len(name) <= n else name[: n - 1] + "…"


def _hbar_chart(rows: list[dict[str, Any]], *, label: str, lines: Sequence[tuple[float, str, str, str]] = (),
                axis_label: str = "accuracy on held-out trials") -> str:
    """Horizontal accuracy bars on a 0–100 % axis.

    rows: {"name", "value", "std", "colour", "bold", "hatch", "tag", "value_text"}.
    lines: vertical reference lines (value, text, css class, "top"|"bottom").
    """
    names = [_short(r["name"]) + (f"  {r['tag']}" if r.get("tag") else "") for r in rows]
    left = min(300.0, max(90.0, max(_text_width(n) for n in names) + 16))
    vtexts = [r.get("value_text", "") for r in rows]
    right = max(84.0, max(_text_width(t) for t in vtexts) + 14)
    plot_w = 400.0
    w = left + plot_w + right
    row_h, top, bottom = 22.0, 40.0, 40.0
    h = top + row_h * len(rows) + bottom
    x0 = left

    def X(v: float) -> float:
        return x0 + plot_w * min(1.0, max(0.0, v))

    out = [_svg_open(w, h, label)]
    for t in (0.0, 0.25, 0.5, 0.75, 1.0):
        out.append(f'<line class="grid" x1="{_f(X(t))}" y1="{_f(top - 6)}" x2="{_f(X(t))}" '
                   f'y2="{_f(top + row_h * len(rows))}"/>')
        out.append(f'<text class="tick" x="{_f(X(t))}" y="{_f(top - 10)}" text-anchor="middle">'
                   f'{int(t * 100)} %</text>')
    # the axis title sits above the tick labels
    for i, r in enumerate(rows):
        y = top + row_h * i
        cy = y + row_h / 2
        weight = ' font-weight="700"' if r.get("bold") else ""
        tag = f'<tspan class="tag" dx="6">{_e(r["tag"])}</tspan>' if r.get("tag") else ""
        out.append(f'<text class="lbl" x="{_f(left - 8)}" y="{_f(cy + 4)}" text-anchor="end"{weight}>'
                   f'<title>{_e(r["name"])}</title>{_e(_short(r["name"]))}{tag}</text>')
        v = r.get("value")
        if v is None:
            out.append(f'<text class="tick" x="{_f(x0 + 4)}" y="{_f(cy + 4)}">not available</text>')
            continue
        bw = max(0.5, X(v) - x0)
        stroke = ' stroke="#111" stroke-width="1.6"' if r.get("bold") else ""
        out.append(f'<rect x="{_f(x0)}" y="{_f(y + 4)}" width="{_f(bw)}" height="{_f(row_h - 8)}" '
                   f'fill="{r["colour"]}"{stroke}><title>{_e(r["name"])}: {_e(r.get("value_text", ""))}</title></rect>')
        if r.get("hatch"):
            out.append(f'<rect x="{_f(x0)}" y="{_f(y + 4)}" width="{_f(bw)}" height="{_f(row_h - 8)}" '
                       f'fill="url(#vs-hatch)"/>')
        s = r.get("std")
        if s:
            a, b = X(v - s), X(v + s)
            out.append(f'<line class="err" x1="{_f(a)}" y1="{_f(cy)}" x2="{_f(b)}" y2="{_f(cy)}"/>'
                       f'<line class="err" x1="{_f(a)}" y1="{_f(cy - 4)}" x2="{_f(a)}" y2="{_f(cy + 4)}"/>'
                       f'<line class="err" x1="{_f(b)}" y1="{_f(cy - 4)}" x2="{_f(b)}" y2="{_f(cy + 4)}"/>')
        out.append(f'<text class="val" x="{_f(x0 + plot_w + 8)}" y="{_f(cy + 4)}"{weight}>'
                   f'{_e(r.get("value_text", ""))}</text>')
    y_end = top + row_h * len(rows)
    for v, text, cls, where in lines:
        xv = X(v)
        out.append(f'<line class="{cls}" x1="{_f(xv)}" y1="{_f(top - 4)}" x2="{_f(xv)}" y2="{_f(y_end + 4)}"/>')
        ty = y_end + 16 if where == "bottom" else y_end + 30
        anchor = "middle"
        if xv - _text_width(text, 11) / 2 < 2:
            anchor = "start"
        elif xv + _text_width(text, 11) / 2 > w - 2:
            anchor = "end"
        out.append(f'<text class="ref {cls}-t" x="{_f(xv)}" y="{_f(ty)}" text-anchor="{anchor}">{_e(text)}</text>')
    out.append(f'<text class="axis" x="{_f(x0 + plot_w / 2)}" y="{_f(13)}" text-anchor="middle">'
               f'{_e(axis_label)}</text>')
    out.append("</svg>")
    return "".join(out)


def _count_chart(counts: Mapping[str, int], views: list[str], *, label: str, mark: str | None = None,
                 colour: str = "#4a6fa5") -> str:
    """Small horizontal count bars, one row per view in view order."""
    left = min(220.0, max(70.0, max(_text_width(_short(v, 22), 11) for v in views) + 10))
    plot_w, right = 150.0, 44.0
    row_h, top = 16.0, 6.0
    w, h = left + plot_w + right, top + row_h * len(views) + 6
    vmax = max([1, *counts.values()])
    out = [_svg_open(w, h, label, "chart small")]
    for i, v in enumerate(views):
        y = top + row_h * i
        n = int(counts.get(v, 0))
        weight = ' font-weight="700"' if v == mark else ""
        out.append(f'<text class="lbl s" x="{_f(left - 6)}" y="{_f(y + 12)}" text-anchor="end"{weight}>'
                   f'<title>{_e(v)}</title>{_e(_short(v, 22))}</text>')
        if n:
            out.append(f'<rect x="{_f(left)}" y="{_f(y + 3)}" width="{_f(max(1.0, plot_w * n / vmax))}" '
                       f'height="{_f(row_h - 5)}" fill="{colour}"/>')
        out.append(f'<text class="val s" x="{_f(left + (plot_w * n / vmax if n else 0) + 4)}" '
                   f'y="{_f(y + 12)}">{n}</text>')
    out.append("</svg>")
    return "".join(out)


def _nice_step(span: float, n: int = 5) -> float:
    raw = span / max(1, n)
    mag = 10 ** math.floor(math.log10(raw)) if raw > 0 else 1.0
    for m in (1, 2, 2.5, 5, 10):
        if m * mag >= raw:
            return m * mag
    return 10 * mag


def _fallback_chart(det: _Det, label: str) -> str:
    """Accuracy of active+fallback against the budget of views (line), with reference lines."""
    act = det.active or {}
    fb = _budgets(act.get("fallback"))
    used = dict(_budgets(act.get("mean_views_used")))
    refs: list[tuple[float, str, str]] = []
    for value, text, cls in ((det.best_acc, "best view (optimistic)", "r-best"),
                             (_num(act.get("oracle_accuracy")), "oracle (upper bound)", "r-oracle"),
                             (det.static_acc, "static, nested", "r-static"),
                             (det.mean_acc, "mean over views", "r-mean")):
        if value is not None:
            refs.append((value, text, cls))
    vals = [a for _, a in fb] + [r[0] for r in refs]
    lo = min(vals) - 0.03
    hi = max(vals) + 0.02
    step = _nice_step(hi - lo, 5)
    lo = max(0.0, math.floor(lo / step) * step)
    hi = min(1.0, math.ceil(hi / step) * step)
    w, h = 720.0, 300.0
    left, right, top, bottom = 56.0, 190.0, 16.0, 52.0
    pw, ph = w - left - right, h - top - bottom
    bmax = max(b for b, _ in fb)
    bmin = min(b for b, _ in fb)

    def X(b: float) -> float:
        return left + (pw * (b - bmin) / (bmax - bmin) if bmax > bmin else pw / 2)

    def Y(a: float) -> float:
        return top + ph * (1 - (a - lo) / (hi - lo))

    out = [_svg_open(w, h, label)]
    t = lo
    while t <= hi + 1e-9:
        out.append(f'<line class="grid" x1="{_f(left)}" y1="{_f(Y(t))}" x2="{_f(left + pw)}" y2="{_f(Y(t))}"/>'
                   f'<text class="tick" x="{_f(left - 6)}" y="{_f(Y(t) + 4)}" text-anchor="end">'
                   f'{100 * t:.0f} %</text>')
        t += step
    # with many budgets, value and "used" labels only on a few of them (every point keeps its tooltip)
    stride = max(1, -(-len(fb) // 7))
    last = len(fb) - 1
    labelled = {b for i, (b, _) in enumerate(fb) if (i % stride == 0 and last - i >= max(1, stride // 2)) or i == last}
    for b, _ in fb:
        sub = f"~{used[b]:.1f} used" if b in used and b in labelled else ""
        out.append(f'<text class="tick" x="{_f(X(b))}" y="{_f(top + ph + 16)}" text-anchor="middle">{b}</text>')
        if sub:
            out.append(f'<text class="tick s" x="{_f(X(b))}" y="{_f(top + ph + 29)}" text-anchor="middle">'
                       f'{_e(sub)}</text>')
    out.append(f'<text class="axis" x="{_f(left + pw / 2)}" y="{_f(h - 6)}" text-anchor="middle">'
               'budget: most camera views whose detector may be consulted per trial</text>')
    # reference lines, labels spread so they do not overlap
    placed: list[float] = []
    for value, text, cls in sorted(refs, key=lambda r: -r[0]):
        y = Y(value)
        out.append(f'<line class="{cls}" x1="{_f(left)}" y1="{_f(y)}" x2="{_f(left + pw)}" y2="{_f(y)}"/>')
        ty = y + 4
        for p in placed:
            if abs(ty - p) < 13:
                ty = p + 13
        placed.append(ty)
        out.append(f'<text class="ref {cls}-t" x="{_f(left + pw + 8)}" y="{_f(ty)}">{_e(text)} '
                   f'{_e(_pct(value))}</text>')
    pts = " ".join(f"{_f(X(b))},{_f(Y(a))}" for b, a in fb)
    out.append(f'<polyline class="fb" points="{pts}"/>')
    for i, (b, a) in enumerate(fb):
        anchor = "end" if i == len(fb) - 1 and len(fb) > 1 else ("start" if i == 0 else "middle")
        out.append(f'<circle class="fb-pt" cx="{_f(X(b))}" cy="{_f(Y(a))}" r="4">'
                   f'<title>budget {b}: {_e(_pct(a))}</title></circle>')
        if b in labelled:
            out.append(f'<text class="val s" x="{_f(X(b))}" y="{_f(Y(a) - 8)}" text-anchor="{anchor}">'
                       f'{_e(_pct(a))}</text>')
    out.append("</svg>")
    return "".join(out)


# =========================================================================== 3-D camera layout
def _quat_matrix(q: Sequence[float]) -> np.ndarray:
    """Rotation matrix of a unit quaternion (x, y, z, w); columns are the body x, y, z axes."""
    x, y, z, w = (float(v) for v in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _common_target(positions: np.ndarray, forwards: np.ndarray) -> np.ndarray | None:
    """The point closest (least squares) to every camera's viewing axis, or None if ill-posed."""
    if len(positions) < 2:
        return None
    a = np.zeros((3, 3))
    b = np.zeros(3)
    for p, f in zip(positions, forwards):
        m = np.eye(3) - np.outer(f, f)
        a += m
        b += m @ p
    if np.linalg.cond(a) > 1e6:
        return None
    t = np.linalg.solve(a, b)
    # only meaningful when the cameras look towards it (in front of most of them)
    ahead = [(t - p) @ f > 0 for p, f in zip(positions, forwards)]
    return t if sum(ahead) >= 0.75 * len(ahead) else None


class _Projector:
    """Orthographic projection from azimuth/elevation, identical to the inline script's."""

    def __init__(self, centre: np.ndarray, scale: float, cx: float, cy: float, az: float, el: float) -> None:
        self.c, self.s, self.cx, self.cy, self.az, self.el = centre, scale, cx, cy, az, el

    def __call__(self, p: Sequence[float]) -> tuple[float, float, float]:
        ca, sa, ce, se = math.cos(self.az), math.sin(self.az), math.cos(self.el), math.sin(self.el)
        x, y, z = (float(p[i]) - float(self.c[i]) for i in range(3))
        sx = -sa * x + ca * y
        sy = -se * ca * x - se * sa * y + ce * z
        d = ce * ca * x + ce * sa * y + se * z
        return self.cx + self.s * sx, self.cy - self.s * sy, d


def _p3(points: Sequence[Sequence[float]]) -> str:
    return " ".join(",".join(f"{float(c):.5g}" for c in p) for p in points)


def _poses_section(dets: list[_Det], names: list[str], views: ViewsConfig | None, generic: list[str]) -> str:
    poses = {}
    if views is not None:
        for v in views.views:
            if v.pose is not None and v.name in names:
                poses[v.name] = v.pose
    frame = views.frame_id if views is not None else "world"
    head = '<section id="poses"><h2>Where the cameras are</h2>'
    if not poses:
        return (head + '<p class="note">The camera poses are not known (the views file gives no '
                '<code>pose:</code> for any view), so the layout cannot be drawn. Add '
                '<code>pose: {position: [x, y, z], orientation: [x, y, z, w]}</code> to each view to see it '
                'here.</p></section>')
    cams = [n for n in names if n in poses]
    P = np.array([poses[n].position for n in cams], float)
    R = [_quat_matrix(poses[n].orientation) for n in cams]
    F = np.array([r[:, 0] for r in R])
    target = _common_target(P, F)
    origin = np.zeros(3)
    spread = float(np.linalg.norm(P - P.mean(axis=0), axis=1).max()) if len(P) > 1 else 0.0
    extent = max(spread, float(np.linalg.norm(P, axis=1).max()), 1e-3)
    # frustum size: small against the scene, the gaps between cameras and their distance to the target
    size = 0.08 * extent
    if len(P) > 1:
        dmin = min(float(np.linalg.norm(P[i] - P[j])) for i in range(len(P)) for j in range(i + 1, len(P)))
        if dmin > 1e-9:
            size = min(size, 0.45 * dmin)
    aim = target if target is not None else origin
    dist_aim = float(np.linalg.norm(P - aim, axis=1).min())
    if dist_aim > 1e-9:
        size = min(size, 0.35 * dist_aim)
    size = max(size, 0.02 * extent)
    hw, hh = 0.5 * size, 0.375 * size

    geo: list[np.ndarray] = [origin, *P]
    cam_geo = []
    for n, p, r, f in zip(cams, P, R, F):
        c = p + f * size
        y, z = r[:, 1], r[:, 2]
        base = [c + hw * y + hh * z, c - hw * y + hh * z, c - hw * y - hh * z, c + hw * y - hh * z]
        up = [c + 0.25 * hw * y + hh * z, c - 0.25 * hw * y + hh * z, c + 1.6 * hh * z]
        if target is not None:
            reach = max(size, float((target - p) @ f))
        else:
            reach = 2.5 * size
        sight = p + f * reach
        label = p - f * 0.6 * size + z * 0.45 * size
        cam_geo.append((n, p, base, up, sight, label))
        geo.extend(base)
    if target is not None:
        geo.append(target)
    for item in cam_geo:
        geo.append(item[5])
    G = np.array(geo)
    lo_xy, hi_xy = G[:, :2].min(axis=0), G[:, :2].max(axis=0)
    pad = 0.05 * float((hi_xy - lo_xy).max() or 1.0)
    lo_xy, hi_xy = lo_xy - pad, hi_xy + pad
    step = _nice_step(float((hi_xy - lo_xy).max()), 8)
    corners = [(lo_xy[0], lo_xy[1], 0.0), (hi_xy[0], lo_xy[1], 0.0), (hi_xy[0], hi_xy[1], 0.0),
               (lo_xy[0], hi_xy[1], 0.0)]
    grid = [(corners[k], corners[(k + 1) % 4]) for k in range(4)]
    for k in range(math.ceil(lo_xy[0] / step), math.floor(hi_xy[0] / step) + 1):
        grid.append(((k * step, lo_xy[1], 0.0), (k * step, hi_xy[1], 0.0)))
    for k in range(math.ceil(lo_xy[1] / step), math.floor(hi_xy[1] / step) + 1):
        grid.append(((lo_xy[0], k * step, 0.0), (hi_xy[0], k * step, 0.0)))
    # the fit ignores the grid: the ground plane may run out of the picture
    centre = (G.min(axis=0) + G.max(axis=0)) / 2
    W, H, margin = 720.0, 540.0, 30.0
    det0 = dets[0]
    el0 = _EL0
    longest = max(len(n) + (2 if n == det0.best else 0) + (10 if n in generic else 0) for n in cams)
    margin_x = min(130.0, max(margin, _text_width("x" * longest, 11.5) / 2 + 8))

    def fit(az: float) -> tuple[float, np.ndarray, np.ndarray]:
        unit = _Projector(centre, 1.0, 0.0, 0.0, az, el0)
        Q = np.array([unit(p)[:2] for p in G])
        qlo, qhi = Q.min(axis=0), Q.max(axis=0)
        span = np.maximum(qhi - qlo, 1e-9)
        return float(min((W - 2 * margin_x) / span[0], (H - 2 * margin) / span[1])), qlo, qhi

    # the initial azimuth is the one (in 15° steps) whose picture fills the canvas best, ties to _AZ0;
    # the picture is fitted to the canvas (dragging may move parts out; the wheel zooms)
    cands = [_AZ0 + math.radians(15 * k) for k in range(24)]
    fits = [fit(a) for a in cands]
    best_i = max(range(len(cands)), key=lambda i: (round(fits[i][0] / fits[0][0], 3), -min(i, 24 - i)))
    az0 = cands[best_i]
    scale, qlo, qhi = fits[best_i]
    cx = W / 2 - scale * float(qlo[0] + qhi[0]) / 2
    cy = H / 2 - scale * float(qlo[1] + qhi[1]) / 2
    proj = _Projector(centre, scale, cx, cy, az0, el0)
    scale_c = {d.name: _Scale([d.acc[n] for n in cams]) for d in dets}

    def pts(points: Sequence[Sequence[float]]) -> str:
        return " ".join(f"{_f(proj(p)[0])},{_f(proj(p)[1])}" for p in points)

    def line(a, b, cls: str, extra: str = "") -> str:
        (x1, y1, _), (x2, y2, _) = proj(a), proj(b)
        return (f'<line class="{cls}" data-p3="{_p3([a, b])}" x1="{_f(x1)}" y1="{_f(y1)}" '
                f'x2="{_f(x2)}" y2="{_f(y2)}"{extra}/>')

    def text(p, s: str, cls: str, dx: float = 0.0, dy: float = 0.0, anchor: str = "middle", extra: str = "") -> str:
        x, yv, _ = proj(p)
        return (f'<text class="{cls}" data-p3="{_p3([p])}" data-dx="{dx:g}" data-dy="{dy:g}" '
                f'x="{_f(x + dx)}" y="{_f(yv + dy)}" text-anchor="{anchor}"{extra}>{s}</text>')

    out = [f'<svg id="pose3d" class="chart pose" viewBox="0 0 {_f(W)} {_f(H)}" width="{_f(W)}" height="{_f(H)}" '
           f'role="img" aria-label="camera layout in 3-D">']
    out.append('<g class="ground">')
    for a, b in grid:
        out.append(line(a, b, "g3"))
    out.append("</g>")
    ax_len = 1.5 * size
    out.append('<g class="axes">')
    for k, (cls, nm) in enumerate((("ax-x", "x"), ("ax-y", "y"), ("ax-z", "z"))):
        e = np.zeros(3)
        e[k] = ax_len
        out.append(line(origin, e, cls))
        out.append(text(e * 1.15, nm, f"axl {cls}-t", dy=4))
    out.append(f'<circle class="origin" data-p3="{_p3([origin])}" cx="{_f(proj(origin)[0])}" '
               f'cy="{_f(proj(origin)[1])}" r="3"/>')
    same = target is not None and float(np.linalg.norm(target)) < 0.05 * extent
    # [key, text, x, y, width, p3, dy, class, extra attributes]: labels the script keeps apart
    labels: list[list[Any]] = []
    ox, oy, _ = proj(origin)
    otext = "origin" + (" = target" if same else "")
    labels.append(["", otext, ox, oy + 16, _text_width(otext, 11), origin, 16, "axl rep", ""])
    if target is not None and not same:
        out.append(f'<circle class="target" data-p3="{_p3([target])}" cx="{_f(proj(target)[0])}" '
                   f'cy="{_f(proj(target)[1])}" r="6"/>')
        tx, ty, _ = proj(target)
        labels.append(["", "target", tx, ty - 10, _text_width("target", 11), target, -10, "axl rep", ""])
    out.append("</g>")
    # cameras: one group each, re-ordered by depth by the script
    cam_items = []
    for n, p, base, up, sight, _label in cam_geo:
        col = scale_c[det0.name](det0.acc[n])
        best = n == det0.best
        cls = "cam best" if best else "cam"
        faces = [[p, base[i], base[(i + 1) % 4]] for i in range(4)]
        g = [f'<g class="{cls}" data-view="{_e(n)}" data-c3="{_p3([p])}">']
        g.append(line(p, sight, "sight", f' stroke="{col}"'))
        for fc in faces:
            g.append(f'<polygon class="face" data-p3="{_p3(fc)}" points="{pts(fc)}" fill="{col}" stroke="{col}"/>')
        g.append(f'<polygon class="lens" data-p3="{_p3(base)}" points="{pts(base)}" fill="{col}" stroke="{col}"/>')
        g.append(f'<polygon class="up" data-p3="{_p3(up)}" points="{pts(up)}" fill="{col}"/>')
        g.append(f'<title>{_e(n)}: {_e(_pct(det0.acc[n]))}</title></g>')
        cam_items.append((proj(p)[2], "".join(g)))
    out.append('<g id="pose3d-cams">')
    out.extend(g for _, g in sorted(cam_items, key=lambda t: t[0]))
    out.append("</g>")
    out.append('<g class="labels">')
    for n, p, base, up, sight, lab in cam_geo:
        tag = " ★" if n == det0.best else ""
        tag += " (generic)" if n in generic else ""
        # the label sits just above the drawn pyramid (the script does the same after each redraw)
        q = np.array([proj(v)[:2] for v in [p, *base, *up]])
        x, yv = float(q[:, 0].min() + q[:, 0].max()) / 2, float(q[:, 1].min()) - 5
        weight = ' font-weight="700"' if n == det0.best else ""
        labels.append([n, n + tag, x, yv, _text_width(n + tag, 11.5), None, 0, "camlbl rep",
                       f' data-view="{_e(n)}"{weight}'])
    _repel(labels)
    for _n, shown, x, yv, _w, p3, dy, cls, extra in labels:
        where = f' data-p3="{_p3([p3])}" data-dx="0" data-dy="{dy:g}"' if p3 is not None else ""
        out.append(f'<text class="{cls}"{where} x="{_f(x)}" y="{_f(yv)}" text-anchor="middle"{extra}>'
                   f'{_e(shown)}</text>')
    out.append("</g></svg>")
    data = {"az": az0, "el": el0, "c": [float(v) for v in centre], "s": scale, "cx": cx, "cy": cy,
            "colours": {d.name: {n: scale_c[d.name](d.acc[n]) for n in cams} for d in dets},
            "best": {d.name: d.best for d in dets},
            "range": {d.name: [_pct(scale_c[d.name].lo), _pct(scale_c[d.name].hi)] for d in dets},
            "generic": generic}

    # colour legend
    leg_w = 300.0
    stops = "".join(f'<stop offset="{t:.3f}" stop-color="{_colour(_LIGHTEST * (1 - t))}"/>'
                    for t in np.linspace(0, 1, 11))
    sc0 = scale_c[det0.name]
    legend = (f'<svg class="chart legend" viewBox="0 0 {_f(leg_w + 120)} 46" width="{_f(leg_w + 120)}" height="46" '
              f'role="img" aria-label="colour scale">'
              f'<defs><linearGradient id="vs-grad" x1="0" x2="1" y1="0" y2="0">{stops}</linearGradient></defs>'
              f'<rect x="60" y="6" width="{_f(leg_w)}" height="14" fill="url(#vs-grad)" stroke="#888" '
              'stroke-width="0.5"/>'
              f'<text class="tick" x="54" y="17" text-anchor="end" id="pose3d-lo">{_e(_pct(sc0.lo))}</text>'
              f'<text class="tick" x="{_f(66 + leg_w)}" y="17" id="pose3d-hi">{_e(_pct(sc0.hi))}</text>'
              f'<text class="tick" x="{_f(60 + leg_w / 2)}" y="38" text-anchor="middle">'
              f'accuracy of the view (darker = better)</text></svg>')
    select = ""
    if len(dets) > 1:
        opts = "".join(f'<option value="{_e(d.name)}">{_e(d.name)}</option>' for d in dets)
        select = (f'<label class="noprint pick">colour by detector <select id="pose3d-det">{opts}</select>'
                  f'</label>')
    missing = [n for n in names if n not in poses]
    miss_note = (f'<p class="note">No pose is known for {_e(", ".join(missing))}; '
                 f'{"it is" if len(missing) == 1 else "they are"} not drawn.</p>') if missing else ""
    # a factual sentence about the best view's place
    facts = []
    for n in dict.fromkeys([det0.best, *generic]):
        if n in poses:
            p = np.asarray(poses[n].position, float)
            f = F[cams.index(n)]
            ref = target if target is not None else origin
            dist = float(np.linalg.norm(p - ref))
            down = math.degrees(math.asin(max(-1.0, min(1.0, -float(f[2])))))
            what = "the best view" if n == det0.best else "the generic view"
            facts.append(f"{what}, <b>{_e(n)}</b>, is {dist:.2f} m from the "
                         f"{'target' if target is not None else 'origin'} "
                         f"and looks {abs(down):.0f}° {'down' if down >= 0 else 'up'}")
    fact = ("<p>" + "; ".join(facts) + ".</p>") if facts else ""
    if facts:
        fact = fact[:3] + fact[3].upper() + fact[4:]
    if target is not None and not same:
        fact += ("<p class=\"caption\">The target (red ring) is the point closest to every camera's line of "
                 "sight: where the cameras look.</p>")
    caption = (f'<p class="caption">Each camera is drawn as a small pyramid: its tip is the camera, its open end '
               f'points where the camera looks (the +x axis of the pose\'s orientation, the ROS body-frame '
               f'convention), the small triangle marks '
               f'the top of its image, and the faint line follows its line of sight. '
               f'Colour = how often that view\'s detector was right ({_e(det0.name)}'
               f'{"; switch with the menu" if len(dets) > 1 else ""}); ★ = best view. '
               f'Grey grid: the ground plane z = 0 of frame <code>{_e(frame)}</code>, '
               f'{step:g} m between lines; axes x red, y green, z blue at the origin. '
               f'<span class="noprint">Drag to rotate, scroll to zoom, double-click to reset.</span></p>')
    return (head + fact + select + '<div class="scroll">' + "".join(out) + "</div>" + legend + caption + miss_note
            + f'<script type="application/json" id="pose3d-data">{_json_script(data)}</script></section>')


def _repel(labels: list[list[Any]], line_h: float = 13.0, passes: int = 40) -> None:
    """Push overlapping labels ``[name, text, x, y, width]`` apart vertically (in place).

    The inline script runs the same loop after every redraw.
    """
    for _ in range(passes):
        moved = False
        for i in range(len(labels)):
            for j in range(i + 1, len(labels)):
                a, b = labels[i], labels[j]
                if abs(a[2] - b[2]) < (a[4] + b[4]) / 2 and abs(a[3] - b[3]) < line_h:
                    push = (line_h - abs(a[3] - b[3])) / 2 + 0.1
                    if a[3] <= b[3]:
                        a[3] -= push
                        b[3] += push
                    else:
                        a[3] += push
                        b[3] -= push
                    moved = True
        if not moved:
            break


def _json_script(obj: Any) -> str:
    """JSON safe inside a <script> element."""
    return (json.dumps(obj, separators=(",", ":"))
            .replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026"))


_SCRIPT = r"""
(function(){
  var svg=document.getElementById('pose3d'), dn=document.getElementById('pose3d-data');
  if(!svg||!dn) return;
  var cfg=JSON.parse(dn.textContent), az=cfg.az, el=cfg.el;
  var els=[].slice.call(svg.querySelectorAll('[data-p3]'));
  var pts=els.map(function(e){
    return e.getAttribute('data-p3').split(' ').map(function(s){return s.split(',').map(Number);});});
  var cams=[].slice.call(svg.querySelectorAll('g.cam')), camg=document.getElementById('pose3d-cams');
  var labs=[].slice.call(svg.querySelectorAll('text.rep'));
  var cpos=cams.map(function(g){return g.getAttribute('data-c3').split(',').map(Number);});
  function P(p){var ca=Math.cos(az),sa=Math.sin(az),ce=Math.cos(el),se=Math.sin(el);
    var x=p[0]-cfg.c[0],y=p[1]-cfg.c[1],z=p[2]-cfg.c[2];
    return [cfg.cx+cfg.s*(-sa*x+ca*y), cfg.cy-cfg.s*(-se*ca*x-se*sa*y+ce*z), ce*ca*x+ce*sa*y+se*z];}
  function f(v){return v.toFixed(1);}
  function draw(){
    for(var i=0;i<els.length;i++){var e=els[i],q=pts[i].map(P),t=e.tagName.toLowerCase();
      if(t==='polygon'||t==='polyline'){
        e.setAttribute('points',q.map(function(a){return f(a[0])+','+f(a[1]);}).join(' '));}
      else if(t==='line'){e.setAttribute('x1',f(q[0][0]));e.setAttribute('y1',f(q[0][1]));
        e.setAttribute('x2',f(q[1][0]));e.setAttribute('y2',f(q[1][1]));}
      else if(t==='circle'){e.setAttribute('cx',f(q[0][0]));e.setAttribute('cy',f(q[0][1]));}
      else if(t==='text'){e.setAttribute('x',f(q[0][0]+Number(e.getAttribute('data-dx')||0)));
        e.setAttribute('y',f(q[0][1]+Number(e.getAttribute('data-dy')||0)));}}
    cams.forEach(function(g){var v=g.getAttribute('data-view'),x0=1e9,x1=-1e9,y0=1e9;
      [].slice.call(g.querySelectorAll('polygon')).forEach(function(e){var b=e.getBBox();
        x0=Math.min(x0,b.x);x1=Math.max(x1,b.x+b.width);y0=Math.min(y0,b.y);});
      labs.forEach(function(t){if(t.getAttribute('data-view')===v){
        t.setAttribute('x',f((x0+x1)/2));t.setAttribute('y',f(y0-5));}});});
    var lb=labs.map(function(t){return [t,Number(t.getAttribute('x')),Number(t.getAttribute('y')),
      (t.getComputedTextLength?t.getComputedTextLength():6.7*t.textContent.length)];});
    for(var k=0;k<40;k++){var mv=false;
      for(var a=0;a<lb.length;a++){for(var b=a+1;b<lb.length;b++){var A=lb[a],B=lb[b];
        if(Math.abs(A[1]-B[1])<(A[3]+B[3])/2&&Math.abs(A[2]-B[2])<13){var d=(13-Math.abs(A[2]-B[2]))/2+0.1;
          if(A[2]<=B[2]){A[2]-=d;B[2]+=d;}else{A[2]+=d;B[2]-=d;} mv=true;}}}
      if(!mv)break;}
    lb.forEach(function(l){l[0].setAttribute('y',f(l[2]));});
    var order=cams.map(function(g,i){return [P(cpos[i])[2],g];}).sort(function(a,b){return a[0]-b[0];});
    order.forEach(function(o){camg.appendChild(o[1]);});
  }
  var drag=null;
  svg.addEventListener('pointerdown',function(ev){drag=[ev.clientX,ev.clientY];
    try{svg.setPointerCapture(ev.pointerId);}catch(e){} ev.preventDefault();});
  svg.addEventListener('pointermove',function(ev){if(!drag)return;
    az-=(ev.clientX-drag[0])*0.01; el+=(ev.clientY-drag[1])*0.01;
    el=Math.max(-1.55,Math.min(1.55,el)); drag=[ev.clientX,ev.clientY]; draw();});
  function up(){drag=null;}
  svg.addEventListener('pointerup',up); svg.addEventListener('pointercancel',up);
  var s0=cfg.s;
  svg.addEventListener('dblclick',function(){az=cfg.az;el=cfg.el;cfg.s=s0;draw();});
  svg.addEventListener('wheel',function(ev){ev.preventDefault();
    cfg.s*=Math.exp(-Math.max(-100,Math.min(100,ev.deltaY))*0.002);draw();},{passive:false});
  var sel=document.getElementById('pose3d-det');
  if(sel){sel.addEventListener('change',function(){var d=sel.value,c=cfg.colours[d];
    cams.forEach(function(g){var v=g.getAttribute('data-view'),col=c[v];
      [].slice.call(g.querySelectorAll('polygon,line')).forEach(function(e){
        if(e.getAttribute('fill')&&e.getAttribute('fill').charAt(0)==='#')e.setAttribute('fill',col);
        e.setAttribute('stroke',col);});
      g.setAttribute('class',v===cfg.best[d]?'cam best':'cam');});
    [].slice.call(svg.querySelectorAll('text.camlbl')).forEach(function(t){var v=t.getAttribute('data-view');
      t.textContent=v+(v===cfg.best[d]?' \u2605':'')+(cfg.generic.indexOf(v)>=0?' (generic)':'');
      t.setAttribute('font-weight',v===cfg.best[d]?'700':'400');});
    document.getElementById('pose3d-lo').textContent=cfg.range[d][0];
    document.getElementById('pose3d-hi').textContent=cfg.range[d][1];});}
  draw();
})();
"""

_CSS = """
:root{--fg:#1d1f23;--mute:#5b6270;--line:#d9dce1;--card:#f6f7f9;--accent:#2f5d9e}
*{box-sizing:border-box}
body{margin:0;font:15px/1.5 system-ui,-apple-system,"Segoe UI",Roboto,"DejaVu Sans",Arial,sans-serif;color:var(--fg);
 background:#fff;-webkit-print-color-adjust:exact;print-color-adjust:exact}
main{max-width:1000px;margin:0 auto;padding:18px 18px 40px}
h1{font-size:1.6em;margin:.2em 0 .1em}
h2{font-size:1.25em;margin:1.6em 0 .4em;padding-bottom:.2em;border-bottom:1px solid var(--line)}
h3{font-size:1.05em;margin:1.1em 0 .3em}
p{margin:.4em 0 .7em}
code{font:.92em ui-monospace,"DejaVu Sans Mono",monospace;background:var(--card);padding:0 .25em;border-radius:3px}
.meta,.note,.caption{color:var(--mute);font-size:.92em}
.num{white-space:nowrap;font-variant-numeric:tabular-nums}
.card{background:var(--card);border:1px solid var(--line);border-radius:8px;padding:14px 18px;margin:14px 0}
.headline{font-size:1.15em}
.headline .big{font-size:1.9em;font-weight:700;color:var(--accent);line-height:1.15}
.tiles{display:grid;grid-template-columns:repeat(auto-fill,minmax(170px,1fr));gap:8px;margin:12px 0 6px}
.tile{background:#fff;border:1px solid var(--line);border-radius:6px;padding:7px 10px}
.tile .k{font-size:.8em;color:var(--mute)}
.tile .v{font-size:1.3em;font-weight:650}
.tile.win{border-color:var(--accent);box-shadow:inset 3px 0 0 var(--accent)}
.mode{margin-top:.6em;padding:.4em .7em;border-left:3px solid var(--accent);background:#fff}
.scroll{overflow-x:auto}
.scroll>svg.chart{min-width:480px}
.scroll>svg.pose{min-width:420px}
svg.chart{display:block;max-width:100%;height:auto;font-family:inherit}
svg .grid{stroke:#e4e6ea;stroke-width:1}
svg .tick{font-size:11px;fill:var(--mute)}
svg .tick.s{font-size:10px}
svg .axis{font-size:11px;fill:var(--mute)}
svg .lbl{font-size:12px;fill:var(--fg)}
svg .lbl.s,svg .val.s{font-size:11px}
svg .val{font-size:12px;fill:var(--fg);font-variant-numeric:tabular-nums}
svg .tag{font-size:10.5px;fill:var(--mute);font-weight:400}
svg .err{stroke:#222;stroke-width:1.2}
svg .ref{font-size:11px}
svg .chance{stroke:#b23b3b;stroke-width:1.4;stroke-dasharray:5 3}
svg .chance-t{fill:#b23b3b}
svg .meanl{stroke:#555;stroke-width:1.2;stroke-dasharray:2 3}
svg .meanl-t{fill:#444}
svg .fb{fill:none;stroke:#2a7f62;stroke-width:2.4}
svg .fb-pt{fill:#2a7f62}
svg .r-best{stroke:#7a7a7a;stroke-width:1.2;stroke-dasharray:6 3}
svg .r-best-t{fill:#555}
svg .r-oracle{stroke:#111;stroke-width:1.2;stroke-dasharray:1 3}
svg .r-oracle-t{fill:#111}
svg .r-static{stroke:#2f5d9e;stroke-width:1.6}
svg .r-static-t{fill:#2f5d9e}
svg .r-mean{stroke:#999;stroke-width:1.2;stroke-dasharray:2 3}
svg .r-mean-t{fill:#777}
svg.pose{border:1px solid var(--line);border-radius:6px;background:#fcfcfd;cursor:grab;touch-action:none;
 width:720px}
svg.pose:active{cursor:grabbing}
svg .g3{stroke:#dde0e5;stroke-width:1}
svg .ax-x{stroke:#d03a3a;stroke-width:2}svg .ax-y{stroke:#2f9a44;stroke-width:2}svg .ax-z{stroke:#2f5bd0;stroke-width:2}
svg .axl{font-size:11px;fill:var(--mute)}
svg .ax-x-t{fill:#d03a3a}svg .ax-y-t{fill:#2f9a44}svg .ax-z-t{fill:#2f5bd0}
svg .origin{fill:#333}
svg .target{fill:none;stroke:#b23b3b;stroke-width:1.6}
svg .face{fill-opacity:.28;stroke-width:1;stroke-opacity:.9}
svg .lens{fill-opacity:.85;stroke-width:1}
svg .up{fill-opacity:.9}
svg .sight{stroke-width:1;stroke-dasharray:3 3;stroke-opacity:.45}
svg .cam.best .face,svg .cam.best .lens{stroke:#111;stroke-width:1.8}
svg .camlbl{font-size:11.5px;fill:var(--fg)}
svg .rep{paint-order:stroke;stroke:#fcfcfd;stroke-width:3px;stroke-linejoin:round;pointer-events:none}
svg.legend{margin-top:4px}
.pick{font-size:.9em;display:inline-block;margin:0 0 6px}
.panels{display:flex;flex-wrap:wrap;gap:10px 26px}
.panel{flex:1 1 260px;min-width:0}
.panel h4{margin:.3em 0 .2em;font-size:.95em}
.panel .caption{margin-top:0}
dl.legend{margin:.5em 0 0;display:grid;grid-template-columns:max-content 1fr;gap:3px 12px;font-size:.93em}
dl.legend dt{font-weight:600;display:flex;align-items:baseline;gap:6px}
dl.legend dd{margin:0;color:#333}
.sw{display:inline-block;width:11px;height:11px;border-radius:2px;flex:none;transform:translateY(1px)}
table{border-collapse:collapse;font-size:.93em;margin:.4em 0 .8em}
th,td{border-bottom:1px solid var(--line);padding:4px 10px;text-align:left}
td.n,th.n{text-align:right;font-variant-numeric:tabular-nums}
tr.cur td{background:#eef3fa}
.examples{display:grid;grid-template-columns:repeat(auto-fill,minmax(290px,1fr));gap:10px}
.ex{border:1px solid var(--line);border-radius:6px;padding:6px 8px;background:#fff;break-inside:avoid}
.ex.best{border-color:#111;box-shadow:inset 0 0 0 1px #111}
.ex .h{display:flex;align-items:baseline;gap:6px;font-size:.92em;margin-bottom:4px}
.ex .h b{overflow-wrap:anywhere}
.ex .imgs{display:flex;gap:4px}
.ex img{display:block;width:calc((100% - 8px)/3);height:auto;border-radius:3px;image-rendering:auto;background:#eee}
.ex .none{color:var(--mute);font-size:.85em}
.hmrows{display:flex;flex-direction:column;gap:8px;margin:.5em 0}
.hmrow{display:flex;gap:12px;align-items:flex-start;border:1px solid var(--line);border-radius:6px;
 padding:6px 8px;background:#fff;break-inside:avoid}
.hmrow.best{border-color:#111;box-shadow:inset 0 0 0 1px #111}
.hmrow .h{flex:0 0 150px;display:flex;flex-direction:column;gap:2px;font-size:.92em;overflow-wrap:anywhere}
.hmrow .acc{display:flex;align-items:baseline;gap:6px}
.hmrow .figs{display:flex;flex-wrap:wrap;gap:8px;min-width:0}
figure.hm{margin:0;width:min-content}
figure.hm img{display:block;max-width:none;height:auto;border-radius:3px;background:#eee}
figure.hm.hm-wrong img{outline:3px solid #c62828;outline-offset:-3px}
figure.hm figcaption{display:flex;flex-direction:column;font-size:.8em;line-height:1.3;margin-top:3px;
 min-width:110px}
figure.hm .tid{font:.95em ui-monospace,"DejaVu Sans Mono",monospace;color:var(--mute);overflow-wrap:anywhere}
.wrong{color:#c62828;font-weight:700;white-space:nowrap}
.right{color:#2e7d32;font-weight:700}
.hm-bad{color:#8a4b00}
figure.hm .none{display:block;color:var(--mute);font-size:.85em;padding:1em 0}
.gloss dt{font-weight:600;margin-top:.4em}
.gloss dd{margin:0 0 .2em 1.2em}
footer{color:var(--mute);font-size:.85em;margin-top:2em;border-top:1px solid var(--line);padding-top:.6em;
 overflow-wrap:anywhere}
@media (max-width:640px){body{font-size:14px}main{padding:10px}.hmrow{flex-direction:column}
 .hmrow .h{flex:none}dl.legend{grid-template-columns:1fr}
 dl.legend dd{margin-bottom:.4em}.headline .big{font-size:1.5em}}
@media print{body{font-size:10.5pt}main{max-width:none;padding:0}.noprint{display:none}
 svg,table,.card,.panel,.ex,.hmrow,dl.legend{break-inside:avoid}h2,h3,h4{break-after:avoid}svg.pose{border:none}}
"""


# =========================================================================== page sections
def _protocol_line(report: Mapping[str, Any], det0: _Det) -> str:
    prot = report.get("protocol") if isinstance(report.get("protocol"), Mapping) else {}
    R, k = prot.get("repeats"), prot.get("folds")
    m = _num(report.get("trials"))
    p = det0.mean_acc if det0.mean_acc is not None else 0.8
    parts = []
    if R is not None and k is not None:
        parts.append(f"{_e(R)} repeats × {_e(k)}-fold cross-validation on the same (paired) splits for every "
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
        return f"“{_e(a)}” from “{_e(b)}”"
    return f"the {len(classes)} outcomes (" + ", ".join(f"“{_e(c)}”" for c in classes) + ")"


def _best_fallback(act: Mapping[str, Any]) -> tuple[int, float] | None:
    fb = _budgets(act.get("fallback"))
    if not fb:
        return None
    top = max(a for _, a in fb)
    return next((b, a) for b, a in fb if a >= top - 1e-12)


def _headline(report: Mapping[str, Any], dets: list[_Det], generic: list[str]) -> str:
    d = dets[0]
    names = list(report["views"])
    classes = [str(c) for c in report.get("classes") or []]
    gen = generic[0] if generic else None
    out = ['<section id="summary" class="card headline">']
    out.append(f'<div class="big">Best view: {_e(d.best)} — {_span(_pct(d.best_acc))}</div>')
    s = (f"Of the {len(names)} camera views, <b>{_e(d.best)}</b> tells "
         f"{_classes_phrase(classes) if classes else 'the outcomes'} apart best: a detector trained on its images "
         f"was right on {_span(_pct(d.best_acc))} of the trials it had not been trained on, against "
         f"{_span(_pct(d.mean_acc))} for a camera picked at random")
    if gen is not None:
        s += f" and {_span(_pct(d.acc[gen]))} for the generic whole-scene view <b>{_e(gen)}</b>"
    if d.chance is not None:
        s += f" (always guessing the most common outcome: {_span(_pct(d.chance))})"
    out.append(f"<p>{s}.</p>")
    if d.static_acc is not None:
        most = max(d.static_chosen.items(), key=lambda kv: kv[1]) if d.static_chosen else None
        total = sum(d.static_chosen.values())
        s2 = (f"That figure is slightly optimistic, because the winner was picked on those same scores. Picking the "
              f"view on the training trials only and testing it on held-out ones (“nested” cross-validation) "
              f"gives {_span(_pct(d.static_acc))}")
        if most and total:
            s2 += f"; that procedure picked <b>{_e(most[0])}</b> in {most[1]} of its {total} runs"
        out.append(f'<p class="sub">{s2}.</p>')
    act = d.active
    if act:
        s3 = (f"Choosing the camera per trial instead (“active”: one image from the view "
              f"<b>{_e(act.get('iov', '?'))}</b> "
              f"predicts which camera will judge that trial correctly) scores {_span(_pct(act.get('accuracy')))} "
              "in the same nested test")
        bf = _best_fallback(act)
        if bf:
            s3 += (f"; asking the next-ranked cameras too when the first is unsure reaches {_span(_pct(bf[1]))} "
                   f"with up to {bf[0]} view{'s' if bf[0] != 1 else ''}")
        if _num(act.get("oracle_accuracy")) is not None:
            s3 += (f". No selection can beat the oracle, {_span(_pct(act.get('oracle_accuracy')))}: the share of "
                   "trials on which at least one camera's detector is right")
        out.append(f'<p class="sub">{s3}.</p>')
    tiles = [("best view " + str(d.best) + " (optimistic)", d.best_acc, d.best_std, True),
             ("static selection, nested", d.static_acc, d.static_std, False)]
    if act:
        tiles.append(("active selection, nested", _num(act.get("accuracy")), _num(act.get("std")), False))
        bf = _best_fallback(act)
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
        sdt = f' <span class="k num">± {_e(_pts(sd))}</span>' if sd else ""
        out.append(f'<div class="tile{" win" if win else ""}"><div class="k">{_e(k)}</div>'
                   f'<div class="v">{_span(_pct(v))}{sdt}</div></div>')
    out.append("</div>")
    mode = report.get("mode")
    if isinstance(mode, Mapping) and mode.get("chosen"):
        reason = f" — {_e(mode['reason'])}" if mode.get("reason") else ""
        out.append(f'<div class="mode">Mode the trained model uses: <b>{_e(mode["chosen"])}</b>{reason}</div>')
    if len(dets) > 1:
        others = "; ".join(f"<b>{_e(o.name)}</b>: best view {_e(o.best)} ({_span(_pct(o.best_acc))}), static nested "
                           f"{_span(_pct(o.static_acc))}" for o in dets[1:])
        out.append(f'<p class="sub">Figures above are for the detector <b>{_e(d.name)}</b>. Other detectors: '
                   f"{others}.</p>")
    out.append(f'<p class="meta">{_protocol_line(report, d)}</p>')
    out.append("</section>")
    return "".join(out)


def _per_view_section(dets: list[_Det], generic: list[str]) -> str:
    out = ['<section id="views"><h2>How well each camera view tells the outcome</h2>',
           '<p>For each view, a failure detector was trained on that view\'s images alone and tested on trials it '
           'had not seen. Bars: mean accuracy over the repeats, whiskers: ± one standard deviation over repeats. '
           'Sorted best first; the best view is outlined and starred, generic (whole-scene) views are hatched. '
           'The red dashed line is chance (always guessing the most common outcome), the dotted line the mean '
           'over views.</p>']
    for d in dets:
        sc = _Scale([d.acc[v] for v in d.views])
        rows = []
        for v in d.ranked:
            tag = ("★ best" if v == d.best else "") + (" generic" if v in generic else "")
            rows.append({"name": v, "value": d.acc[v], "std": d.std[v], "colour": sc(d.acc[v]), "bold": v == d.best,
                         "hatch": v in generic, "tag": tag.strip(),
                         "value_text": f"{_pct(d.acc[v])} ± {_pts(d.std[v])}" if d.std[v] is not None
                         else _pct(d.acc[v])})
        lines = []
        if d.chance is not None:
            lines.append((d.chance, f"chance {_pct(d.chance)}", "chance", "top"))
        if d.mean_acc is not None:
            lines.append((d.mean_acc, f"mean over views {_pct(d.mean_acc)}", "meanl", "bottom"))
        out.append(f"<h3>Detector: {_e(d.label)}</h3>")
        out.append('<div class="scroll">' + _hbar_chart(rows, label=f"per-view accuracy, {d.name}", lines=lines)
                   + "</div>")
        conf = d.data.get("best_view_confusion")
        if isinstance(conf, Mapping) and conf.get("classes") and conf.get("counts"):
            out.append(_confusion(d, conf))
    out.append("</section>")
    return "".join(out)


def _confusion(d: _Det, conf: Mapping[str, Any]) -> str:
    cls = [str(c) for c in conf["classes"]]
    counts = conf["counts"]
    try:
        rows = [[int(x) for x in row] for row in counts]
    except (TypeError, ValueError):
        return ""
    if len(rows) != len(cls) or any(len(r) != len(cls) for r in rows):
        return ""
    head = "".join(f'<th class="n">{_e(c)}</th>' for c in cls)
    body = "".join(f"<tr><th>{_e(c)}</th>" + "".join(f'<td class="n">{n}</td>' for n in r) + "</tr>"
                   for c, r in zip(cls, rows))
    return (f'<p class="caption">What the best view, {_e(d.best)}, gets wrong (held-out predictions summed over all '
            f'repeats; rows: the true outcome, columns: the detector\'s call):</p>'
            f'<table class="conf"><tr><th>true \\ called</th>{head}</tr>{body}</table>')


_METHOD_COLOURS = {
    "mean": "#b9bec7", "generic": "#9aa3b0", "static": "#2f5d9e", "active": "#3f9b8a",
    "fallback": "#2a7f62", "best": "#c9d6ea", "oracle": "#30343b",
}


def _compare_section(dets: list[_Det], generic: list[str]) -> str:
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
                         "value_text": f"{_pct(value)} ± {_pts(std)}" if std else _pct(value)})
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
            add("active", "active, nested", _num(act.get("accuracy")), _num(act.get("std")),
                "per trial, one image from the information view (IOV) predicts which camera — the outcome "
                "view (OCV) — will judge this trial correctly, and that camera's detector decides; everything is "
                "trained inside each training fold (nested).")
            bf = _best_fallback(act)
            if bf:
                thr = _num(act.get("fallback_threshold"))
                thr_t = f" (confidence below {thr:.2f})" if thr is not None else ""
                add("fallback", f"active+fallback, ≤{bf[0]} views", bf[1], None,
                    f"like active, but when the chosen camera's detector is unsure{thr_t} the next-ranked camera "
                    "is asked too, up to a budget of views, and their probabilities are fused (best budget shown; "
                    "all budgets in the chart below).")
        add("best", "best view (optimistic)", d.best_acc, d.best_std,
            "the top view's score in the same cross-validation that ranked it — slightly optimistic, because "
            "the winner is picked on these very scores; an upper reference for static selection.", hatch=True)
        if act:
            add("oracle", "oracle (upper bound)", _num(act.get("oracle_accuracy")), None,
                "a trial counts as right if any view's detector is right on it: no way of choosing views can do "
                "better.")
        lines = [(d.chance, f"chance {_pct(d.chance)}", "chance", "top")] if d.chance is not None else []
        out.append(f"<h3>Detector: {_e(d.label)}</h3>")
        out.append('<div class="scroll">' + _hbar_chart(rows, label=f"method comparison, {d.name}", lines=lines)
                   + "</div>")
        if act and _budgets(act.get("fallback")):
            out.append('<h4>Accuracy against the number of images taken (active+fallback)</h4>')
            out.append('<div class="scroll">' + _fallback_chart(d, f"fallback curve, {d.name}") + "</div>")
            mvu = _budgets(act.get("mean_views_used"))
            extra = (" Under each budget: how many views were consulted on average (the first look from the IOV "
                     "is one more image, unless the IOV is itself the chosen view).") if mvu else ""
            out.append(f'<p class="caption">Budget 1 is plain active selection; a larger budget lets the verifier '
                       f'take more images when unsure.{extra}</p>')
            gva = _num(act.get("generic_view_accuracy"))
            if gva is not None:
                out.append(f'<p class="caption">Generic-view baseline in the same splits: {_span(_pct(gva))}.</p>')
    items = "".join(f'<dt><span class="sw" style="background:{_METHOD_COLOURS[k]}"></span>{_e(n)}</dt>'
                    f"<dd>{_e(x)}</dd>" for k, (n, x) in legend.items())
    out.append(f'<dl class="legend">{items}</dl>')
    out.append("</section>")
    return "".join(out)


def _choices_section(report: Mapping[str, Any], dets: list[_Det]) -> str:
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
                           f"Per training fold ({total} = {_e(prot.get('repeats', '?'))} repeats × "
                           f"{_e(prot.get('folds', '?'))} folds), the view with the best inner cross-validation "
                           "score.", _count_chart(d.static_chosen, views, label="static choices",
                                                                   mark=d.best, colour="#2f5d9e")))
        iov = _sorted_counts(act.get("iov_chosen"))
        if iov:
            panels.append(("Active: the first look (IOV)",
                           f"Per training fold ({sum(iov.values())}), the information view (IOV): the view whose "
                           f"image best predicts which camera to trust. On all trials: "
                           f"<b>{_e(act.get('iov', '?'))}</b>.",
                           _count_chart(iov, views, label="IOV choices", mark=str(act.get("iov")),
                                        colour="#7a5ea8")))
        ocv = _sorted_counts(act.get("ocv_counts"))
        if ocv:
            panels.append(("Active: the judging view (OCV)",
                           f"Per held-out trial ({sum(ocv.values())} predictions), the outcome view (OCV): the "
                           "camera whose detector judged that trial.",
                           _count_chart(ocv, views, label="OCV histogram", colour="#3f9b8a")))
        if not panels:
            continue
        out.append(f"<h3>Detector: {_e(d.label)}</h3><div class=\"panels\">")
        for h, cap, svg in panels:
            out.append(f'<div class="panel"><h4>{_e(h)}</h4>{svg}<p class="caption">{cap}</p></div>')
        out.append("</div>")
    out.append("</section>")
    return "".join(out)


def _examples_section(examples: Mapping[str, Sequence[np.ndarray]] | None, dets: list[_Det],
                      generic: list[str]) -> str:
    d = dets[0]
    out = ['<section id="examples"><h2>What each camera sees</h2>']
    if not examples:
        out.append('<p class="note">No example images were given to the report.</p></section>')
        return "".join(out)
    out.append(f'<p>The first trials of the recording, as seen from each view, best view first. The accuracy is '
               f'the {_e(d.name)} detector\'s on that view.</p><div class="examples">')
    sc = _Scale([d.acc[v] for v in d.views])
    for v in d.ranked:
        imgs = list(examples.get(v) or [])[:MAX_EXAMPLES]
        tags = (' <span class="tag">★ best</span>' if v == d.best else "") + \
               (' <span class="tag">generic</span>' if v in generic else "")
        cells = "".join(f'<img alt="{_e(v)} example {i + 1}" src="{_thumb_uri(img, f"examples[{v!r}][{i}]")}">'
                        for i, img in enumerate(imgs))
        if not cells:
            cells = '<span class="none">no example image</span>'
        out.append(f'<div class="ex{" best" if v == d.best else ""}"><div class="h">'
                   f'<span class="sw" style="background:{sc(d.acc[v])}"></span><b>{_e(v)}</b>'
                   f'{_span(_pct(d.acc[v]))}{tags}</div><div class="imgs">{cells}</div></div>')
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
    vals = [_num(v) for v in size] if isinstance(size, Sequence) and not isinstance(size, str) else []
    if len(vals) != 2 or any(v is None or v < 1 for v in vals):
        return None, f"image_size must be [W, H] in pixels, got {size!r}"
    W, H = vals
    box = e.get("box")
    bv = [_num(v) for v in box] if isinstance(box, Sequence) and not isinstance(box, str) else []
    if len(bv) != 4 or any(v is None for v in bv) or bv[2] <= 0 or bv[3] <= 0:
        return None, f"box must be [x, y, w, h] with w, h > 0, got {box!r}"
    x, y, w, h = bv
    if x < -0.5 or y < -0.5 or x + w > W + 0.5 or y + h > H + 0.5:
        return None, f"box {[round(v, 1) for v in bv]} is not inside the {W:g}×{H:g} image"
    label, pred = e.get("label"), e.get("predicted")
    return {"trial": str(e.get("trial", "?")), "label": None if label is None else str(label),
            "predicted": None if pred is None else str(pred), "confidence": _num(e.get("confidence")),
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
        thumb = _thumb_array(img, f"examples[{view!r}][{i}]")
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
        pic = f'<img alt="{_e(alt)}" width="{tw}" height="{th}" src="{_png_uri(rgb, f"heatmaps[{view!r}][{i}]")}">'
    lab, pred, conf = ent["label"], ent["predicted"], ent["confidence"]
    wrong = lab is not None and pred is not None and lab != pred
    mark = ('<span class="wrong" title="the forest got this trial wrong">✗ wrong</span>' if wrong else
            '<span class="right" title="the forest got this trial right">✓</span>' if lab is not None and pred
            is not None else "")
    conf_t = f" {_span(f'{conf:.2f}')}" if conf is not None else ""
    cap = (f'<span class="tid" title="trial id">{_e(ent["trial"])}</span>'
           f'<span>true: <b>{_e(lab if lab is not None else "?")}</b></span>'
           f'<span>{_e(det)}: <b>{_e(pred if pred is not None else "?")}</b>{conf_t} {mark}</span>')
    if why:
        cap += f'<span class="hm-bad">heat map not drawn: {_e(why)}</span>'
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
    return (f'<svg class="chart legend hm-legend" viewBox="0 0 {_f(bar_w + 130)} 46" width="{_f(bar_w + 130)}" '
            f'height="46" role="img" aria-label="heat map colour scale">'
            f'<defs><linearGradient id="vs-heat" x1="0" x2="1" y1="0" y2="0">{stops}</linearGradient></defs>'
            f'<rect x="60" y="6" width="{_f(bar_w)}" height="14" fill="url(#vs-heat)" stroke="#888" '
            'stroke-width="0.5"/>'
            f'<text class="tick" x="54" y="17" text-anchor="end">0</text>'
            f'<text class="tick" x="{_f(66 + bar_w)}" y="17">{_e(f"{vmax:.3g}")}</text>'
            f'<text class="tick" x="{_f(60 + bar_w / 2)}" y="38" text-anchor="middle">'
            f'weight of a pixel: low → high (0 → {_e(f"{vmax:.3g}")}, the same scale for every image)</text></svg>')


def _heatmaps_section(report: Mapping[str, Any], examples: Mapping[str, Sequence[np.ndarray]] | None,
                      dets: list[_Det]) -> str:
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
    vmax = _num(hm.get("vmax"))
    vnote = ""
    if vmax is None or vmax <= 0:
        vnote = (" The report gave no usable top of the colour scale, so it is the largest weight shown "
                 "here.")
        vmax = cell_max
    d = next((x for x in dets if x.name == det), None)
    sc = _Scale([d.acc[v] for v in d.views]) if d is not None else None
    interp = ("nearest-neighbour (each coloured block is exactly one grid cell, the paper's definition)"
              if HEATMAP_INTERPOLATION == "nearest" else
              "linear interpolation (smoothed for display; the paper's definition is one weight per cell)")
    g = f"{grid}×{grid}" if grid else "cell"
    out = [head]
    out.append(f'<p>For the example trials of each view (the same images as above), where the <b>{_e(det)}</b> '
               f'detector found its evidence: red = high weight, blue = low. Views in the {_e(det)} detector\'s '
               f'ranking, best first')
    if len(order) > len(shown):
        out.append(f'; the best {len(shown)} of the {len(order)} views with maps are shown')
    if d is not None:
        out.append(f'; next to each view, the {_e(det)} detector\'s accuracy on it')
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
                  _span(_pct(d.acc[v]))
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
        note = "".join(f'<p class="note hm-bad">{_e(n)}.</p>' for n in notes)
        out.append(f'<div class="hmrow{" best" if d is not None and v == d.best else ""}"><div class="h">'
                   f'<b>{_e(v)}</b><span class="acc">{acc}{tags}</span></div>'
                   f'<div class="figs">{"".join(cells)}{note}</div></div>')
    out.append("</div>")
    note = f" {_e(hm['note'])}" if isinstance(hm.get("note"), str) and hm["note"].strip() else ""
    out.append(
        f'<p class="caption">How the maps are made (Saran et al., after Yao et al.\'s fine-grained discriminative '
        f'forest): each tree of the forest tests, at every node on an image\'s path from the root to a leaf, one '
        f'rectangular patch of the network\'s {g} feature grid with a small classifier. A pixel\'s weight is the '
        f'sum, over every tree, of the probability of the predicted class given by each patch classifier on the '
        f'image\'s path whose patch covers that pixel: pixels that many confident tests looked at are hot. The '
        f'grid covers the part of the image the network saw (its centre square, outlined by where the colour '
        f'stops); the rest is not coloured, since no patch covers it. Drawn with {interp}, scaled 0 → '
        f'{_e(f"{vmax:.3g}")} (the largest weight over all the maps), one scale for every image so colours compare '
        f'across views and trials.{vnote}{note}</p>')
    if bad:
        out.append(f'<p class="note hm-bad">{bad} of the maps could not be drawn; the reasons are given in '
                   'place.</p>')
    out.append("</section>")
    return "".join(out)


def _features_section(report: Mapping[str, Any]) -> str:
    fc = report.get("features_compared")
    if not isinstance(fc, Mapping) or not fc:
        return ""
    cur = report.get("features")
    rows = []
    for kind, per_det in fc.items():
        if not isinstance(per_det, Mapping):
            continue
        for det, r in per_det.items():
            if not isinstance(r, Mapping):
                continue
            rows.append(f'<tr{" class=cur" if kind == cur else ""}><td>{_e(kind)}</td><td>{_e(det)}</td>'
                        f'<td>{_e(r.get("best_view", "–"))}</td>'
                        f'<td class="n">{_e(_pct(r.get("best_view_accuracy")))}</td>'
                        f'<td class="n">{_e(_pct(r.get("mean_view_accuracy")))}</td>'
                        f'<td class="n">{_e(_pct(r.get("static_accuracy")))}</td></tr>')
    if not rows:
        return ""
    cur_t = f" The highlighted row, <code>{_e(cur)}</code>, is the kind used for the rest of this page." if cur else ""
    return ('<section id="features"><h2>Image features compared</h2>'
            f'<p>The same evaluation with each kind of CNN feature, on the same splits.{cur_t}</p>'
            '<div class="scroll"><table><tr><th>features</th><th>detector</th><th>best view</th>'
            '<th class="n">its accuracy</th><th class="n">mean over views</th><th class="n">static, nested</th></tr>'
            + "".join(rows) + "</table></div></section>")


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
        bits.append(f"features: {_e(report['features'])}")
    bb = report.get("backbone")
    if isinstance(bb, Mapping) and bb.get("name"):
        bits.append(f"backbone: {_e(bb['name'])}" + (f" (sha256 {_e(str(bb.get('sha256', ''))[:12])}…)"
                                                     if bb.get("sha256") else ""))
    if report.get("fingerprint"):
        bits.append(f"training data fingerprint: {_e(str(report['fingerprint'])[:16])}…")
    dropped = report.get("dropped_trials")
    if isinstance(dropped, Sequence) and not isinstance(dropped, str):
        bits.append(f"dropped trials: {len(dropped)}")
    prot = report.get("protocol")
    if isinstance(prot, Mapping) and "seed" in prot:
        bits.append(f"seed: {_e(prot['seed'])}")
    tm = report.get("timing")
    if isinstance(tm, Mapping):
        bits.append("timing: " + ", ".join(f"{_e(k)} {_e(v)} s" for k, v in tm.items()))
    if views is not None:
        bits.append(f"views file: {_e(views.source)}")
    bits.append(f"schema {_e(report.get('schema'))}; written by viewsel_ros")
    return "<footer>" + " · ".join(bits) + "</footer>"


# =========================================================================== public API
def render_html(report: Mapping, views: ViewsConfig | None, examples: Mapping[str, Sequence[np.ndarray]] | None = None,
                title: str = "viewsel report") -> str:
    """The evaluation report as one self-contained HTML page.

    Args:
        report: a ``viewsel.report/1`` dict (as ``viewsel evaluate`` writes it), optionally with
            ``active``, ``mode``, ``features_compared`` and ``heatmaps`` sections. ``heatmaps`` (the
            forest's maps of the example trials: ``{"detector", "grid_size", "vmax", "note", "views":
            {view: [{"trial", "label", "predicted", "confidence", "cells", "box", "image_size"}]}}``, one
            entry per ``examples[view]`` image in the same order) becomes the gallery "Where the forest
            looks"; a malformed entry is skipped with a note on the page, not an error.
        views: the views file (for poses and generic flags); ``None`` draws no camera layout.
        examples: ``{view: [RGB uint8 images]}`` (e.g. ``Dataset.examples``); at most
            :data:`MAX_EXAMPLES` per view are shown, shrunk to :data:`MAX_THUMB` pixels.
        title: the page title.

    Returns:
        The HTML text (UTF-8, no external reference: images are ``data:`` URIs).

    Raises:
        DataError: ``report`` is not a complete ``viewsel.report/1`` dict.
        ImageError: an example image is not a uint8 RGB (or grey) array.
    """
    _check_report(report)
    names = [str(v) for v in report["views"]]
    active = report.get("active") if isinstance(report.get("active"), Mapping) else {}
    dets = [_Det(str(k), v, names, active.get(k)) for k, v in report["detectors"].items()]
    generic = _generic_views(report, views, names)
    classes = report.get("classes") or []
    counts = report.get("class_counts") if isinstance(report.get("class_counts"), Mapping) else {}
    cls_t = ", ".join(f"{_e(c)} {_e(counts[c])}" if c in counts else _e(c) for c in classes)
    meta = (f"{_e(report.get('trials', '?'))} recorded trials ({cls_t}) · {len(names)} candidate camera views · "
            f"detector{'s' if len(dets) > 1 else ''}: {_e(', '.join(d.name for d in dets))}")
    body = [
        f"<header><h1>{_e(title)}</h1><p class=\"meta\">{meta}</p>"
        "<p>Which camera viewpoint best tells whether a robot's task succeeded? Each candidate view's images were "
        "used to train a detector, and every detector was scored on trials it had not seen.</p></header>",
        _headline(report, dets, generic),
        _per_view_section(dets, generic),
        _compare_section(dets, generic),
        _choices_section(report, dets),
        _poses_section(dets, names, views, generic),
        _examples_section(examples, dets, generic),
        _heatmaps_section(report, examples, dets),
        _features_section(report),
        '<section id="glossary"><h2>Words used on this page</h2><dl class="gloss">'
        + "".join(f"<dt>{_e(k)}</dt><dd>{_e(v)}</dd>" for k, v in _GLOSSARY) + "</dl></section>",
        _footer(report, views),
    ]
    defs = ('<svg width="0" height="0" style="position:absolute" aria-hidden="true"><defs>'
            '<pattern id="vs-hatch" width="6" height="6" patternUnits="userSpaceOnUse" '
            'patternTransform="rotate(45)"><rect width="2.2" height="6" fill="#ffffff" fill-opacity="0.6"/>'
            "</pattern></defs></svg>")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{_e(title)}</title><style>{_CSS}</style></head><body>{defs}<main>"
            + "\n".join(body) + f"</main><script>{_SCRIPT}</script></body></html>\n")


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
