"""The page's risk–coverage section: what a bounded miss rate costs in verdicts given (``report["risk"]``)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from viewsel_ros.viz.report.formatting import esc, num, pct, px
from viewsel_ros.viz.report.svg import svg_open

#: line colours of the modes in the risk–coverage figure
MODE_COLOURS = ("#2f5d9e", "#2a7f62", "#b8860b", "#b23b3b", "#6a3d9a", "#555555")


def _mode_name(entry: Mapping[str, Any]) -> str:
    mode, b = str(entry.get("mode", "?")), entry.get("budget")
    return f"{mode}, budget {b}" if mode == "active+fallback" else mode


def _cell(level: Mapping[str, Any], alpha: float | None) -> str:
    folds, cert = level.get("folds"), level.get("folds_certified")
    if not cert:
        need = level.get("failures_needed")
        have = num(level.get("train_failed_median"))
        why = (f"needs ≥ {esc(need)} failed training trials, has {have:.0f}" if need is not None and have is not None
               and have < need else "no threshold passed the test")
        return f'<td class="n mute" title="{why}">not certifiable<br><span class="caption">{why}</span></td>'
    miss, ans, err = num(level.get("miss_rate")), num(level.get("answered")), num(level.get("error_among_answered"))
    over = miss is not None and alpha is not None and miss > alpha
    mark = ' style="color:#b23b3b;font-weight:600"' if over else ""
    part = "" if cert == folds else f"<br><span class=\"caption\">{esc(cert)} of {esc(folds)} folds</span>"
    return (f'<td class="n"><span{mark}>miss {esc(pct(miss))}</span><br>answered {esc(pct(ans))}<br>'
            f'<span class="caption">error {esc(pct(err))}</span>{part}</td>')


def _figure(modes: Sequence[Mapping[str, Any]], alphas: Sequence[str], det: str) -> str:
    """Realized held-out miss rate against the fraction answered: one line per mode through its certified
    levels, with each mode's ungated rule (everything answered) as an open circle."""
    series = []
    for i, e in enumerate(modes):
        pts = []
        for a in alphas:
            lv = (e.get("levels") or {}).get(a) or {}
            miss, ans = num(lv.get("miss_rate")), num(lv.get("answered"))
            if lv.get("folds_certified") and miss is not None and ans is not None:
                pts.append((ans, miss, a))
        ung = e.get("ungated") or {}
        u = num(ung.get("miss_rate"))
        series.append((i, _mode_name(e), pts, u))
    if not any(pts for _, _, pts, _ in series):
        return ""
    ymax = max([m for _, _, pts, u in series for _, m, _ in pts] + [u for *_, u in series if u is not None]
               + [max(float(a) for a in alphas)])
    ymax = max(0.05, min(1.0, ymax * 1.1))
    w, h = 720.0, 300.0
    left, right, top, bottom = 56.0, 170.0, 16.0, 44.0
    pw, ph = w - left - right, h - top - bottom

    def X(v: float) -> float:
        return left + pw * v

    def Y(v: float) -> float:
        return top + ph * (1 - v / ymax)

    out = [svg_open(w, h, f"risk–coverage of {det}: held-out miss rate against the fraction of trials answered")]
    for k in range(6):
        t = ymax * k / 5
        out.append(f'<line class="grid" x1="{px(left)}" y1="{px(Y(t))}" x2="{px(left + pw)}" y2="{px(Y(t))}"/>'
                   f'<text class="tick" x="{px(left - 6)}" y="{px(Y(t) + 4)}" text-anchor="end">{100 * t:.1f} %</text>')
    for k in range(6):
        x = k / 5
        out.append(f'<text class="tick" x="{px(X(x))}" y="{px(top + ph + 16)}" text-anchor="middle">'
                   f'{100 * x:.0f} %</text>')
    out.append(f'<text class="axis" x="{px(left + pw / 2)}" y="{px(h - 8)}" text-anchor="middle">fraction of '
               'held-out trials answered (the rest abstain as uncertain)</text>')
    for i, name, pts, u in series:
        col = MODE_COLOURS[i % len(MODE_COLOURS)]
        if len(pts) > 1:
            line = " ".join(f"{px(X(a))},{px(Y(m))}" for a, m, _ in sorted(pts))
            out.append(f'<polyline points="{line}" fill="none" stroke="{col}" stroke-width="2"/>')
        for a, m, lvl in pts:
            out.append(f'<circle cx="{px(X(a))}" cy="{px(Y(m))}" r="4" fill="{col}"><title>{esc(name)}, α = '
                       f'{esc(lvl)}: miss {esc(pct(m))}, answered {esc(pct(a))}</title></circle>')
        if u is not None:
            out.append(f'<circle cx="{px(X(1.0))}" cy="{px(Y(u))}" r="4" fill="#fff" stroke="{col}" '
                       f'stroke-width="1.6"><title>{esc(name)} without a success threshold: miss {esc(pct(u))}'
                       '</title></circle>')
        out.append(f'<text class="lbl s" x="{px(left + pw + 12)}" y="{px(top + 14 + 16 * i)}" fill="{col}">'
                   f'● {esc(name)}</text>')
    out.append(f'<text class="tag" x="{px(left + pw + 12)}" y="{px(top + 20 + 16 * len(series))}">○ no threshold</text>')
    out.append("</svg>")
    return "".join(out)


def risk_section(report: Mapping[str, Any]) -> str:
    """The section "Verdicts with a bounded miss rate" (one table and one figure per detector), or ""."""
    risk = report.get("risk")
    if not isinstance(risk, Mapping) or not risk:
        return ""
    out = ['<section id="risk"><h2>Verdicts with a bounded miss rate</h2>']
    first = next((v for v in risk.values() if isinstance(v, Mapping)), None)
    if first is None:
        return ""
    delta = num(first.get("delta"))
    succ = esc(first.get("success_class", "success"))
    out.append(
        f"<p>A <b>miss</b> is a trial that did not end in “{succ}” but is called “{succ}”. With a miss rate α, "
        "the verifier calls a trial success only when the evidence clears a confidence threshold chosen on the "
        "training trials by <i>Learn then Test</i> (binomial tail bound): the miss rate is then at most α with "
        f"probability {esc(pct(1 - delta) if delta is not None else '1 − δ')} over the training trials, if live trials "
        "are exchangeable with them. Below the threshold the next-ranked view is taken; when the budget is spent "
        "the verdict abstains as uncertain. Below: each outer training part fitted its own threshold, as "
        "<code>train</code> does, and it was applied to that part's held-out trials (so these are honest figures). "
        "An α needs about ln(1/δ)/α failed training trials even with no miss: with fewer it is "
        "<i>not certifiable</i>.</p>")
    for det, r in risk.items():
        if not isinstance(r, Mapping):
            continue
        modes = [e for e in r.get("modes") or [] if isinstance(e, Mapping)]
        alphas = [str(a) for a in r.get("alphas") or []]
        if not modes or not alphas:
            continue
        user = num(r.get("max_miss_rate"))
        head = "".join(f'<th class="n">α = {esc(a)}{" (yours)" if user is not None and num(a) == user else ""}</th>'
                       for a in alphas)
        rows = []
        for e in modes:
            ung = e.get("ungated") or {}
            cells = "".join(_cell((e.get("levels") or {}).get(a) or {}, num(a)) for a in alphas)
            rows.append(f"<tr><td>{esc(_mode_name(e))}</td><td class=\"n\">miss {esc(pct(ung.get('miss_rate')))}"
                        f"<br><span class=\"caption\">error {esc(pct(ung.get('error')))}</span></td>{cells}</tr>")
        out.append(f"<h3>{esc(det)}</h3>")
        out.append('<div class="scroll"><table><tr><th>mode</th><th class="n">no threshold</th>' + head + "</tr>"
                   + "".join(rows) + "</table></div>")
        out.append('<p class="caption">miss = failed held-out trials called success / failed held-out trials; '
                   "answered = verdicts given / held-out trials; error = wrong among the verdicts given; over the "
                   "outer folds where α was certified (each trial once per repeat). A miss rate above α is in red: "
                   "the guarantee allows it in a fraction δ of training sets.</p>")
        fig = _figure(modes, alphas, det)
        if fig:
            out.append('<div class="scroll">' + fig + "</div>")
    out.append("</section>")
    return "".join(out)
