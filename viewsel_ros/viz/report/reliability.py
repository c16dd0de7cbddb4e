"""The page's calibration section: reliability diagrams of the held-out verdicts' confidences.

One diagram per mode (static, active, active+fallback at the budget the report shows) and detector,
from ``report["calibration"]`` (:mod:`viewsel_ros.evaluate.calibration`): per equal-width confidence
bin, a bar up to the share of its verdicts that were right, a dot at (the bin's mean confidence, that
share), the diagonal a perfectly calibrated confidence would follow, and under the plot how many
verdicts each bin holds. The caption gives the expected calibration error (ECE) of the confidence a
verdict reports (after the verdict calibration map) and, when the entry has it (``raw``), the ECE of
the raw confidence the fallback rule decides on, for comparison.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from viewsel_ros.viz.report.formatting import esc, num, pct, px
from viewsel_ros.viz.report.results import Detector
from viewsel_ros.viz.report.svg import svg_open

#: bar colour (accuracy of a bin), gap colour (between accuracy and mean confidence)
BAR_COLOUR = "#2f5d9e"
GAP_COLOUR = "#c62828"
COUNT_COLOUR = "#9aa3b0"

_MODES = (("static", "Static", "the chosen view's verdict"),
          ("active", "Active", "the outcome view's verdict"),
          ("fallback", "Active+fallback", "the fused verdict"))


def _bins(entry: Mapping[str, Any]) -> list[tuple[float, float, int, float | None, float | None]]:
    """``(lo, hi, count, confidence, accuracy)`` of each well-formed bin of a reliability dict."""
    out = []
    for b in entry.get("bins") or []:
        if not isinstance(b, Mapping):
            continue
        lo, hi, n = num(b.get("lo")), num(b.get("hi")), num(b.get("count"))
        if lo is None or hi is None or n is None or not 0.0 <= lo < hi <= 1.0:
            continue
        out.append((lo, hi, int(n), num(b.get("confidence")), num(b.get("accuracy"))))
    return out


def reliability_chart(entry: Mapping[str, Any], *, label: str) -> str:
    """A reliability diagram (SVG) of one :func:`~viewsel_ros.evaluate.calibration.reliability` dict."""
    bins = _bins(entry)
    w, left, right, top = 310.0, 46.0, 20.0, 12.0
    pw = w - left - right
    ph = pw * 0.82
    strip = 46.0
    y0 = top + ph + 44  # the count strip
    h = y0 + strip + 8

    def X(c: float) -> float:
        return left + pw * min(1.0, max(0.0, c))

    def Y(a: float) -> float:
        return top + ph * (1.0 - min(1.0, max(0.0, a)))

    out = [svg_open(w, h, label)]
    for t in (0.0, 0.25, 0.5, 0.75, 1.0):
        out.append(f'<line class="grid" x1="{px(left)}" y1="{px(Y(t))}" x2="{px(left + pw)}" y2="{px(Y(t))}"/>'
                   f'<text class="tick" x="{px(left - 5)}" y="{px(Y(t) + 4)}" text-anchor="end">{int(100 * t)} %</text>'
                   f'<line class="grid" x1="{px(X(t))}" y1="{px(top)}" x2="{px(X(t))}" y2="{px(top + ph)}"/>'
                   f'<text class="tick" x="{px(X(t))}" y="{px(top + ph + 14)}" text-anchor="middle">'
                   f'{int(100 * t)} %</text>')
    for lo, hi, n, c, a in bins:
        if not n or a is None or c is None:
            continue
        x0, x1 = X(lo) + 1, X(hi) - 1
        tip = f"confidence {pct(lo)}–{pct(hi)}: {n} verdicts, mean confidence {pct(c)}, right {pct(a)}"
        out.append(f'<rect x="{px(x0)}" y="{px(Y(a))}" width="{px(max(0.5, x1 - x0))}" '
                   f'height="{px(max(0.0, Y(0.0) - Y(a)))}" fill="{BAR_COLOUR}" fill-opacity="0.75">'
                   f'<title>{esc(tip)}</title></rect>')
        g0, g1 = sorted((Y(a), Y(c)))
        if g1 - g0 > 0.5:
            out.append(f'<rect x="{px(x0)}" y="{px(g0)}" width="{px(max(0.5, x1 - x0))}" height="{px(g1 - g0)}" '
                       f'fill="none" stroke="{GAP_COLOUR}" stroke-width="1.3" stroke-dasharray="3 2">'
                       f'<title>{esc(tip)}</title></rect>')
    out.append(f'<line x1="{px(X(0))}" y1="{px(Y(0))}" x2="{px(X(1))}" y2="{px(Y(1))}" stroke="#333" '
               'stroke-width="1.3" stroke-dasharray="5 4"/>')
    out.append(f'<text class="tick" x="{px(X(0.02))}" y="{px(Y(0.02) - 6)}" '
               f'transform="rotate(-39.4 {px(X(0.02))} {px(Y(0.02) - 6)})">perfectly calibrated</text>')
    for lo, hi, n, c, a in bins:
        if n and a is not None and c is not None:
            out.append(f'<circle cx="{px(X(c))}" cy="{px(Y(a))}" r="3.2" fill="#111"><title>'
                       f'{esc(f"mean confidence {pct(c)}, right {pct(a)} ({n} verdicts)")}</title></circle>')
    out.append(f'<text class="axis" x="{px(left + pw / 2)}" y="{px(top + ph + 28)}" text-anchor="middle">'
               'confidence of the verdict</text>')
    out.append(f'<text class="axis" x="{px(12)}" y="{px(top + ph / 2)}" text-anchor="middle" '
               f'transform="rotate(-90 {px(12)} {px(top + ph / 2)})">share of verdicts right</text>')
    # bar counts: how many verdicts each bin holds
    nmax = max([1, *(n for _, _, n, _, _ in bins)])
    for lo, hi, n, _, _ in bins:
        if not n:
            continue
        bh = (strip - 14) * n / nmax
        out.append(f'<rect x="{px(X(lo) + 1)}" y="{px(y0 + strip - 14 - bh)}" width="{px(max(0.5, X(hi) - X(lo) - 2))}" '
                   f'height="{px(max(0.5, bh))}" fill="{COUNT_COLOUR}"><title>{n} verdicts</title></rect>'
                   f'<text class="tick s" x="{px((X(lo) + X(hi)) / 2)}" y="{px(y0 + strip - 17 - bh)}" '
                   f'text-anchor="middle">{n}</text>')
    out.append(f'<line class="grid" x1="{px(left)}" y1="{px(y0 + strip - 14)}" x2="{px(left + pw)}" '
               f'y2="{px(y0 + strip - 14)}"/>')
    out.append(f'<text class="axis" x="{px(left + pw / 2)}" y="{px(y0 + strip + 2)}" text-anchor="middle">'
               'verdicts per confidence bin</text>')
    out.append("</svg>")
    return "".join(out)


def reliability_caption(entry: Mapping[str, Any]) -> str:
    """The caption of a diagram: ECE first, then MCE, N, and the noise floor of a calibrated model."""
    ece, mce, n = num(entry.get("ece")), num(entry.get("mce")), num(entry.get("n"))
    noise = num(entry.get("ece_noise"))
    worst = max(((abs(a - c), k) for _, _, k, c, a in _bins(entry) if k and a is not None and c is not None),
                default=None)
    mce_t = f"MCE {esc(pct(mce))}" + (f" (in a bin of {worst[1]})" if worst is not None else "")
    parts = [f"<b>ECE {esc(pct(ece))}</b>", mce_t, f"N = {int(n) if n is not None else '?'}"]
    mc, acc = num(entry.get("mean_confidence")), num(entry.get("accuracy"))
    if mc is not None and acc is not None:
        side = ("under-confident" if acc > mc + 0.02 else "over-confident" if acc < mc - 0.02 else "level")
        parts.append(f"mean confidence {esc(pct(mc))} vs {esc(pct(acc))} right ({side})")
    text = " · ".join(parts)
    raw = entry.get("raw") if isinstance(entry.get("raw"), Mapping) else None
    if entry.get("verdict_map") is False:
        text += (". No verdict calibration map for this mode: it reports its view's Platt-calibrated confidence "
                 "(the static view was chosen on the training trials' own outcomes, so a map fitted on them "
                 "would over-state)")
    elif raw is not None and num(raw.get("ece")) is not None:
        rmc, racc = num(raw.get("mean_confidence")), num(raw.get("accuracy"))
        text += (f". Before the verdict calibration map (the raw confidence the fallback rule decides on): "
                 f"ECE {esc(pct(num(raw.get('ece'))))}"
                 + (f", mean confidence {esc(pct(rmc))} vs {esc(pct(racc))} right" if rmc is not None and
                    racc is not None else ""))
    if noise is not None:
        text += (f". A perfectly calibrated confidence would still show an ECE of about {esc(pct(noise))} on these "
                 "bins by chance (more, since repeats reuse trials).")
    return text


def _has_raw(cal: Mapping[str, Any]) -> bool:
    """True when some mode of some detector's entry carries the raw confidences' figures."""
    for entry in cal.values():
        if not isinstance(entry, Mapping):
            continue
        modes = [entry.get("static"), entry.get("active")]
        if isinstance(entry.get("fallback"), Mapping):
            modes += list(entry["fallback"].values())
        if any(isinstance(e, Mapping) and isinstance(e.get("raw"), Mapping) for e in modes):
            return True
    return False


def calibration_section(report: Mapping[str, Any], dets: list[Detector]) -> str:
    """The section "Does the confidence mean what it says?" (reliability diagrams per detector and mode)."""
    cal = report.get("calibration") if isinstance(report.get("calibration"), Mapping) else {}
    prot = report.get("protocol") if isinstance(report.get("protocol"), Mapping) else {}
    out = ['<section id="calibration"><h2>Does the confidence mean what it says?</h2>']
    if not cal:
        out.append('<p class="note">This report has no calibration figures (they come with the active-selection '
                   'evaluation, which scores every held-out verdict with its confidence).</p></section>')
        return "".join(out)
    out.append('<p>Every verdict comes with a confidence. It means what it says when, of the verdicts given with '
               'a confidence of about 80 %, about 80 % are right. Each diagram sorts the held-out verdicts of the '
               f'nested cross-validation ({esc(prot.get("repeats", "?"))} repeats × {esc(prot.get("folds", "?"))} '
               'folds: every trial once per repeat, judged by models that never saw it) into confidence bins. Bars: '
               'the share of a bin\'s verdicts that were right; dots: at the bin\'s mean confidence; dashed '
               'diagonal: a perfectly calibrated confidence. A bar below the diagonal is over-confident, above it '
               'under-confident (red dashed boxes: the gap). Grey bars below: how many verdicts each bin holds. The '
               'expected calibration error (ECE) is the gap averaged over the verdicts.'
               + (' The confidence shown is the one a verdict reports: the raw confidence of the fallback rule '
                  '(which its thresholds decide on) through the verdict calibration map, fitted in each outer '
                  'training part on its out-of-fold conclusions as <code>viewsel train</code> fits it; the caption of '
                  'each mode with a map gives the raw ECE for comparison.' if _has_raw(cal) else '') + '</p>')
    for d in dets:
        entry = cal.get(d.name)
        if not isinstance(entry, Mapping):
            continue
        panels = []
        for key, title, what in _MODES:
            e = entry.get(key)
            if key == "fallback":
                b = entry.get("budget")
                e = e.get(str(b)) if isinstance(e, Mapping) and b is not None else None
                title = f"{title}, ≤{b} views"
            if isinstance(e, Mapping) and _bins(e):
                panels.append((title, reliability_chart(e, label=f"reliability diagram, {d.name}, {title}"),
                               f"{esc(what[0].upper() + what[1:])}: {reliability_caption(e)}"))
        if not panels:
            continue
        src = entry.get("confidence_from")
        out.append(f"<h3>Detector: {esc(d.label)}</h3>")
        if src:
            out.append(f'<p class="caption">Confidences: {esc(src)}.</p>')
        out.append('<div class="panels">')
        for title, svg, cap in panels:
            out.append(f'<div class="panel"><h4>{esc(title)}</h4>{svg}<p class="caption">{cap}</p></div>')
        out.append("</div>")
    out.append("</section>")
    return "".join(out)
