"""Where the cameras are: the 3-D camera layout, an orthographic SVG picture of every posed view.

The page's script (``report.js``) projects the same ``data-p3`` points the same way to rotate it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from viewsel_ros.contract import ViewsConfig
from viewsel_ros.viz.report.colours import LIGHTEST, AccuracyScale, viridis
from viewsel_ros.viz.report.formatting import esc, pct, px
from viewsel_ros.viz.report.results import Detector
from viewsel_ros.viz.report.svg import nice_step, repel, text_width

_AZ0, _EL0 = math.radians(-125.0), math.radians(50.0)  # initial viewing direction of the 3-D layout


def quat_matrix(q: Sequence[float]) -> np.ndarray:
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
    """Orthographic projection from azimuth/elevation, identical to the page script's (report.js)."""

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


def poses_section(dets: list[Detector], names: list[str], views: ViewsConfig | None, generic: list[str]) -> str:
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
    R = [quat_matrix(poses[n].orientation) for n in cams]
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
    step = nice_step(float((hi_xy - lo_xy).max()), 8)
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
    margin_x = min(130.0, max(margin, text_width("x" * longest, 11.5) / 2 + 8))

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
    scale_c = {d.name: AccuracyScale([d.acc[n] for n in cams]) for d in dets}

    def pts(points: Sequence[Sequence[float]]) -> str:
        return " ".join(f"{px(proj(p)[0])},{px(proj(p)[1])}" for p in points)

    def line(a, b, cls: str, extra: str = "") -> str:
        (x1, y1, _), (x2, y2, _) = proj(a), proj(b)
        return (f'<line class="{cls}" data-p3="{_p3([a, b])}" x1="{px(x1)}" y1="{px(y1)}" '
                f'x2="{px(x2)}" y2="{px(y2)}"{extra}/>')

    def text(p, s: str, cls: str, dx: float = 0.0, dy: float = 0.0, anchor: str = "middle", extra: str = "") -> str:
        x, yv, _ = proj(p)
        return (f'<text class="{cls}" data-p3="{_p3([p])}" data-dx="{dx:g}" data-dy="{dy:g}" '
                f'x="{px(x + dx)}" y="{px(yv + dy)}" text-anchor="{anchor}"{extra}>{s}</text>')

    out = [f'<svg id="pose3d" class="chart pose" viewBox="0 0 {px(W)} {px(H)}" width="{px(W)}" height="{px(H)}" '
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
    out.append(f'<circle class="origin" data-p3="{_p3([origin])}" cx="{px(proj(origin)[0])}" '
               f'cy="{px(proj(origin)[1])}" r="3"/>')
    same = target is not None and float(np.linalg.norm(target)) < 0.05 * extent
    # [key, text, x, y, width, p3, dy, class, extra attributes]: labels the script keeps apart
    labels: list[list[Any]] = []
    ox, oy, _ = proj(origin)
    otext = "origin" + (" = target" if same else "")
    labels.append(["", otext, ox, oy + 16, text_width(otext, 11), origin, 16, "axl rep", ""])
    if target is not None and not same:
        out.append(f'<circle class="target" data-p3="{_p3([target])}" cx="{px(proj(target)[0])}" '
                   f'cy="{px(proj(target)[1])}" r="6"/>')
        tx, ty, _ = proj(target)
        labels.append(["", "target", tx, ty - 10, text_width("target", 11), target, -10, "axl rep", ""])
    out.append("</g>")
    # cameras: one group each, re-ordered by depth by the script
    cam_items = []
    for n, p, base, up, sight, _label in cam_geo:
        col = scale_c[det0.name](det0.acc[n])
        best = n == det0.best
        cls = "cam best" if best else "cam"
        faces = [[p, base[i], base[(i + 1) % 4]] for i in range(4)]
        g = [f'<g class="{cls}" data-view="{esc(n)}" data-c3="{_p3([p])}">']
        g.append(line(p, sight, "sight", f' stroke="{col}"'))
        for fc in faces:
            g.append(f'<polygon class="face" data-p3="{_p3(fc)}" points="{pts(fc)}" fill="{col}" stroke="{col}"/>')
        g.append(f'<polygon class="lens" data-p3="{_p3(base)}" points="{pts(base)}" fill="{col}" stroke="{col}"/>')
        g.append(f'<polygon class="up" data-p3="{_p3(up)}" points="{pts(up)}" fill="{col}"/>')
        g.append(f'<title>{esc(n)}: {esc(pct(det0.acc[n]))}</title></g>')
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
        labels.append([n, n + tag, x, yv, text_width(n + tag, 11.5), None, 0, "camlbl rep",
                       f' data-view="{esc(n)}"{weight}'])
    repel(labels)
    for _n, shown, x, yv, _w, p3, dy, cls, extra in labels:
        where = f' data-p3="{_p3([p3])}" data-dx="0" data-dy="{dy:g}"' if p3 is not None else ""
        out.append(f'<text class="{cls}"{where} x="{px(x)}" y="{px(yv)}" text-anchor="middle"{extra}>'
                   f'{esc(shown)}</text>')
    out.append("</g></svg>")
    data = {"az": az0, "el": el0, "c": [float(v) for v in centre], "s": scale, "cx": cx, "cy": cy,
            "colours": {d.name: {n: scale_c[d.name](d.acc[n]) for n in cams} for d in dets},
            "best": {d.name: d.best for d in dets},
            "range": {d.name: [pct(scale_c[d.name].lo), pct(scale_c[d.name].hi)] for d in dets},
            "generic": generic}

    # colour legend
    leg_w = 300.0
    stops = "".join(f'<stop offset="{t:.3f}" stop-color="{viridis(LIGHTEST * (1 - t))}"/>'
                    for t in np.linspace(0, 1, 11))
    sc0 = scale_c[det0.name]
    legend = (f'<svg class="chart legend" viewBox="0 0 {px(leg_w + 120)} 46" width="{px(leg_w + 120)}" height="46" '
              f'role="img" aria-label="colour scale">'
              f'<defs><linearGradient id="vs-grad" x1="0" x2="1" y1="0" y2="0">{stops}</linearGradient></defs>'
              f'<rect x="60" y="6" width="{px(leg_w)}" height="14" fill="url(#vs-grad)" stroke="#888" '
              'stroke-width="0.5"/>'
              f'<text class="tick" x="54" y="17" text-anchor="end" id="pose3d-lo">{esc(pct(sc0.lo))}</text>'
              f'<text class="tick" x="{px(66 + leg_w)}" y="17" id="pose3d-hi">{esc(pct(sc0.hi))}</text>'
              f'<text class="tick" x="{px(60 + leg_w / 2)}" y="38" text-anchor="middle">'
              f'accuracy of the view (darker = better)</text></svg>')
    select = ""
    if len(dets) > 1:
        opts = "".join(f'<option value="{esc(d.name)}">{esc(d.name)}</option>' for d in dets)
        select = (f'<label class="noprint pick">colour by detector <select id="pose3d-det">{opts}</select>'
                  f'</label>')
    missing = [n for n in names if n not in poses]
    miss_note = (f'<p class="note">No pose is known for {esc(", ".join(missing))}; '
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
            facts.append(f"{what}, <b>{esc(n)}</b>, is {dist:.2f} m from the "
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
               f'Colour = how often that view\'s detector was right ({esc(det0.name)}'
               f'{"; switch with the menu" if len(dets) > 1 else ""}); ★ = best view. '
               f'Grey grid: the ground plane z = 0 of frame <code>{esc(frame)}</code>, '
               f'{step:g} m between lines; axes x red, y green, z blue at the origin. '
               f'<span class="noprint">Drag to rotate, scroll to zoom, double-click to reset.</span></p>')
    return (head + fact + select + '<div class="scroll">' + "".join(out) + "</div>" + legend + caption + miss_note
            + f'<script type="application/json" id="pose3d-data">{_json_script(data)}</script></section>')


def _json_script(obj: Any) -> str:
    """JSON safe inside a <script> element."""
    return (json.dumps(obj, separators=(",", ":"))
            .replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026"))
