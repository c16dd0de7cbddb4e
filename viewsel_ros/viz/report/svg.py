"""The SVG chart kit, drawn in Python: accuracy bars, count bars, the fallback curve, and what they
share (the ``<svg>`` element, text widths, nice axis steps, labels pushed apart)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from viewsel_ros.viz.report.formatting import esc, num, pct, px
from viewsel_ros.viz.report.results import Detector, budgets


def svg_open(w: float, h: float, label: str, cls: str = "chart") -> str:
    return (f'<svg class="{cls}" viewBox="0 0 {px(w)} {px(h)}" width="{px(w)}" height="{px(h)}" '
            f'role="img" aria-label="{esc(label)}" preserveAspectRatio="xMinYMin meet">')


def text_width(text: str, size: float = 12.0) -> float:
    return 0.58 * size * len(text)


def short(name: str, n: int = 26) -> str:
    return name if len(name) <= n else name[: n - 1] + "…"


def hbar_chart(rows: list[dict[str, Any]], *, label: str, lines: Sequence[tuple[float, str, str, str]] = (),
                axis_label: str = "accuracy on held-out trials") -> str:
    """Horizontal accuracy bars on a 0–100 % axis.

    rows: {"name", "value", "std", "colour", "bold", "hatch", "tag", "value_text"}.
    lines: vertical reference lines (value, text, css class, "top"|"bottom").
    """
    names = [short(r["name"]) + (f"  {r['tag']}" if r.get("tag") else "") for r in rows]
    left = min(300.0, max(90.0, max(text_width(n) for n in names) + 16))
    vtexts = [r.get("value_text", "") for r in rows]
    right = max(84.0, max(text_width(t) for t in vtexts) + 14)
    plot_w = 400.0
    w = left + plot_w + right
    row_h, top, bottom = 22.0, 40.0, 40.0
    h = top + row_h * len(rows) + bottom
    x0 = left

    def X(v: float) -> float:
        return x0 + plot_w * min(1.0, max(0.0, v))

    out = [svg_open(w, h, label)]
    for t in (0.0, 0.25, 0.5, 0.75, 1.0):
        out.append(f'<line class="grid" x1="{px(X(t))}" y1="{px(top - 6)}" x2="{px(X(t))}" '
                   f'y2="{px(top + row_h * len(rows))}"/>')
        out.append(f'<text class="tick" x="{px(X(t))}" y="{px(top - 10)}" text-anchor="middle">'
                   f'{int(t * 100)} %</text>')
    # the axis title sits above the tick labels
    for i, r in enumerate(rows):
        y = top + row_h * i
        cy = y + row_h / 2
        weight = ' font-weight="700"' if r.get("bold") else ""
        tag = f'<tspan class="tag" dx="6">{esc(r["tag"])}</tspan>' if r.get("tag") else ""
        out.append(f'<text class="lbl" x="{px(left - 8)}" y="{px(cy + 4)}" text-anchor="end"{weight}>'
                   f'<title>{esc(r["name"])}</title>{esc(short(r["name"]))}{tag}</text>')
        v = r.get("value")
        if v is None:
            out.append(f'<text class="tick" x="{px(x0 + 4)}" y="{px(cy + 4)}">not available</text>')
            continue
        bw = max(0.5, X(v) - x0)
        stroke = ' stroke="#111" stroke-width="1.6"' if r.get("bold") else ""
        out.append(f'<rect x="{px(x0)}" y="{px(y + 4)}" width="{px(bw)}" height="{px(row_h - 8)}" '
                   f'fill="{r["colour"]}"{stroke}><title>{esc(r["name"])}: '
                   f'{esc(r.get("value_text", ""))}</title></rect>')
        if r.get("hatch"):
            out.append(f'<rect x="{px(x0)}" y="{px(y + 4)}" width="{px(bw)}" height="{px(row_h - 8)}" '
                       f'fill="url(#vs-hatch)"/>')
        s = r.get("std")
        if s:
            a, b = X(v - s), X(v + s)
            out.append(f'<line class="err" x1="{px(a)}" y1="{px(cy)}" x2="{px(b)}" y2="{px(cy)}"/>'
                       f'<line class="err" x1="{px(a)}" y1="{px(cy - 4)}" x2="{px(a)}" y2="{px(cy + 4)}"/>'
                       f'<line class="err" x1="{px(b)}" y1="{px(cy - 4)}" x2="{px(b)}" y2="{px(cy + 4)}"/>')
        out.append(f'<text class="val" x="{px(x0 + plot_w + 8)}" y="{px(cy + 4)}"{weight}>'
                   f'{esc(r.get("value_text", ""))}</text>')
    y_end = top + row_h * len(rows)
    for v, text, cls, where in lines:
        xv = X(v)
        out.append(f'<line class="{cls}" x1="{px(xv)}" y1="{px(top - 4)}" x2="{px(xv)}" y2="{px(y_end + 4)}"/>')
        ty = y_end + 16 if where == "bottom" else y_end + 30
        anchor = "middle"
        if xv - text_width(text, 11) / 2 < 2:
            anchor = "start"
        elif xv + text_width(text, 11) / 2 > w - 2:
            anchor = "end"
        out.append(f'<text class="ref {cls}-t" x="{px(xv)}" y="{px(ty)}" text-anchor="{anchor}">{esc(text)}</text>')
    out.append(f'<text class="axis" x="{px(x0 + plot_w / 2)}" y="{px(13)}" text-anchor="middle">'
               f'{esc(axis_label)}</text>')
    out.append("</svg>")
    return "".join(out)


def count_chart(counts: Mapping[str, int], views: list[str], *, label: str, mark: str | None = None,
                 colour: str = "#4a6fa5") -> str:
    """Small horizontal count bars, one row per view in view order."""
    left = min(220.0, max(70.0, max(text_width(short(v, 22), 11) for v in views) + 10))
    plot_w, right = 150.0, 44.0
    row_h, top = 16.0, 6.0
    w, h = left + plot_w + right, top + row_h * len(views) + 6
    vmax = max([1, *counts.values()])
    out = [svg_open(w, h, label, "chart small")]
    for i, v in enumerate(views):
        y = top + row_h * i
        n = int(counts.get(v, 0))
        weight = ' font-weight="700"' if v == mark else ""
        out.append(f'<text class="lbl s" x="{px(left - 6)}" y="{px(y + 12)}" text-anchor="end"{weight}>'
                   f'<title>{esc(v)}</title>{esc(short(v, 22))}</text>')
        if n:
            out.append(f'<rect x="{px(left)}" y="{px(y + 3)}" width="{px(max(1.0, plot_w * n / vmax))}" '
                       f'height="{px(row_h - 5)}" fill="{colour}"/>')
        out.append(f'<text class="val s" x="{px(left + (plot_w * n / vmax if n else 0) + 4)}" '
                   f'y="{px(y + 12)}">{n}</text>')
    out.append("</svg>")
    return "".join(out)


def nice_step(span: float, n: int = 5) -> float:
    raw = span / max(1, n)
    mag = 10 ** math.floor(math.log10(raw)) if raw > 0 else 1.0
    for m in (1, 2, 2.5, 5, 10):
        if m * mag >= raw:
            return m * mag
    return 10 * mag


def fallback_chart(det: Detector, label: str) -> str:
    """Accuracy of active+fallback against the budget of views (line), with reference lines."""
    act = det.active or {}
    fb = budgets(act.get("fallback"))
    used = dict(budgets(act.get("mean_views_used")))
    refs: list[tuple[float, str, str]] = []
    for value, text, cls in ((det.best_acc, "best view (optimistic)", "r-best"),
                             (num(act.get("oracle_accuracy")), "oracle (upper bound)", "r-oracle"),
                             (det.static_acc, "static, nested", "r-static"),
                             (det.mean_acc, "mean over views", "r-mean")):
        if value is not None:
            refs.append((value, text, cls))
    vals = [a for _, a in fb] + [r[0] for r in refs]
    lo = min(vals) - 0.03
    hi = max(vals) + 0.02
    step = nice_step(hi - lo, 5)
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

    out = [svg_open(w, h, label)]
    t = lo
    while t <= hi + 1e-9:
        out.append(f'<line class="grid" x1="{px(left)}" y1="{px(Y(t))}" x2="{px(left + pw)}" y2="{px(Y(t))}"/>'
                   f'<text class="tick" x="{px(left - 6)}" y="{px(Y(t) + 4)}" text-anchor="end">'
                   f'{100 * t:.0f} %</text>')
        t += step
    # with many budgets, value and "used" labels only on a few of them (every point keeps its tooltip)
    stride = max(1, -(-len(fb) // 7))
    last = len(fb) - 1
    labelled = {b for i, (b, _) in enumerate(fb) if (i % stride == 0 and last - i >= max(1, stride // 2)) or i == last}
    for b, _ in fb:
        sub = f"~{used[b]:.1f} used" if b in used and b in labelled else ""
        out.append(f'<text class="tick" x="{px(X(b))}" y="{px(top + ph + 16)}" text-anchor="middle">{b}</text>')
        if sub:
            out.append(f'<text class="tick s" x="{px(X(b))}" y="{px(top + ph + 29)}" text-anchor="middle">'
                       f'{esc(sub)}</text>')
    out.append(f'<text class="axis" x="{px(left + pw / 2)}" y="{px(h - 6)}" text-anchor="middle">'
               'budget: most camera views whose detector may be consulted per trial</text>')
    # reference lines, labels spread so they do not overlap
    placed: list[float] = []
    for value, text, cls in sorted(refs, key=lambda r: -r[0]):
        y = Y(value)
        out.append(f'<line class="{cls}" x1="{px(left)}" y1="{px(y)}" x2="{px(left + pw)}" y2="{px(y)}"/>')
        ty = y + 4
        for p in placed:
            if abs(ty - p) < 13:
                ty = p + 13
        placed.append(ty)
        out.append(f'<text class="ref {cls}-t" x="{px(left + pw + 8)}" y="{px(ty)}">{esc(text)} '
                   f'{esc(pct(value))}</text>')
    pts = " ".join(f"{px(X(b))},{px(Y(a))}" for b, a in fb)
    out.append(f'<polyline class="fb" points="{pts}"/>')
    for i, (b, a) in enumerate(fb):
        anchor = "end" if i == len(fb) - 1 and len(fb) > 1 else ("start" if i == 0 else "middle")
        out.append(f'<circle class="fb-pt" cx="{px(X(b))}" cy="{px(Y(a))}" r="4">'
                   f'<title>budget {b}: {esc(pct(a))}</title></circle>')
        if b in labelled:
            out.append(f'<text class="val s" x="{px(X(b))}" y="{px(Y(a) - 8)}" text-anchor="{anchor}">'
                       f'{esc(pct(a))}</text>')
    out.append("</svg>")
    return "".join(out)


def repel(labels: list[list[Any]], line_h: float = 13.0, passes: int = 40) -> None:
    """Push overlapping labels ``[name, text, x, y, width]`` apart vertically (in place).

    The page script (report.js) runs the same loop after every redraw.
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
