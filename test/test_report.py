"""The self-contained HTML report: structure, content, escaping, optional sections, atomic write."""

from __future__ import annotations

import base64
import copy
import re
from html.parser import HTMLParser

import cv2
import numpy as np
import pytest
from sklearn.linear_model import LogisticRegression

from viewsel_ros.contract import ViewsConfig
from viewsel_ros.errors import ConfigError, DataError, ImageError
from viewsel_ros.evaluate.cv import make_splits
from viewsel_ros.evaluate.report import build_report
from viewsel_ros.evaluate.static import evaluate_static
from viewsel_ros.viz.report import MAX_THUMB, render_html, write_html
from viewsel_ros.viz.report.poses3d import quat_matrix as _quat_matrix
from viewsel_ros.sim.drawn.rig import DrawnRig, default_views, views_config
from viewsel_ros.sim.geometry import look_at_quaternion

VOID = {"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source", "track", "wbr"}


class TagChecker(HTMLParser):
    """Collects unbalanced tags and every src/href attribute."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.errors: list[str] = []
        self.refs: list[str] = []
        self.tags: list[str] = []
        self.text: list[str] = []

    def _attrs(self, attrs) -> None:
        for k, v in attrs:
            if k in ("src", "href", "xlink:href", "action", "data", "poster"):
                self.refs.append(v or "")

    def handle_starttag(self, tag, attrs):
        self._attrs(attrs)
        self.tags.append(tag)
        if tag not in VOID:
            self.stack.append(tag)

    def handle_startendtag(self, tag, attrs):
        self._attrs(attrs)
        self.tags.append(tag)

    def handle_endtag(self, tag):
        if tag in VOID:
            self.errors.append(f"end tag of void element </{tag}>")
        elif not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes <{self.stack[-1] if self.stack else None}>")
        else:
            self.stack.pop()

    def handle_data(self, data):
        self.text.append(data)


def check(page: str) -> TagChecker:
    c = TagChecker()
    c.feed(page)
    c.close()
    assert c.errors == [], c.errors[:5]
    assert c.stack == [], f"unclosed: {c.stack}"
    return c


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def rig_views() -> ViewsConfig:
    return views_config(default_views(n_rings=1, per_ring=3, generic=True))


@pytest.fixture(scope="module")
def report(rig_views: ViewsConfig) -> dict:
    """A real report: nested static CV of two detectors on planted features (view_01 informative)."""
    names = rig_views.names
    rng = np.random.default_rng(0)
    m = 30
    y = np.array(["failure"] * 15 + ["success"] * 15)
    X = rng.standard_normal((m, len(names), 16)).astype(np.float32)
    X[y == "success", 1, :6] += 1.6
    X[y == "success", 3, :6] += 0.5
    splits = make_splits(y, folds=3, repeats=2, seed=0)
    results = {"svm": evaluate_static(X, y, names, splits, seed=0),
               "logreg": evaluate_static(X, y, names, splits, seed=0,
                                         detector=LogisticRegression(C=0.5, max_iter=500))}
    rep = build_report(results, trials=m, classes=["failure", "success"], views=names,
                       protocol={"folds": 3, "repeats": 2, "seed": 0}, features="pooled")
    rep["class_counts"] = {"failure": 15, "success": 15}
    rep["generic_views"] = rig_views.generic_views
    return rep


@pytest.fixture(scope="module")
def examples(rig_views: ViewsConfig) -> dict[str, list[np.ndarray]]:
    rig = DrawnRig(default_views(n_rings=1, per_ring=3, generic=True), seed=1)
    out: dict[str, list[np.ndarray]] = {n: [] for n in rig_views.names}
    for label in ("success", "failure", "success", "failure"):  # 4 trials; the page shows at most 3
        _, imgs = rig.trial(label)
        for n, img in imgs.items():
            out[n].append(img)
    return out


def active_section(names: list[str]) -> dict:
    return {"svm": {"accuracy": 0.9125, "std": 0.0375, "iov": names[0], "iov_chosen": {names[0]: 5, names[2]: 1},
                    "ocv_counts": {names[1]: 50, names[3]: 10}, "oracle_accuracy": 0.9875,
                    "fallback": {"1": 0.9125, "2": 0.9375, "3": 0.95},
                    "mean_views_used": {"1": 1.0, "2": 1.25, "3": 1.5}, "generic_view_accuracy": 0.5625,
                    "fallback_threshold": 0.8}}


# --------------------------------------------------------------------------- tests
def test_page_is_self_contained_and_well_formed(report, rig_views, examples):
    page = render_html(report, rig_views, examples)
    c = check(page)
    assert "http://" not in page and "https://" not in page
    assert c.refs and all(r.startswith("data:image/png;base64,") for r in c.refs)
    assert len(re.findall(r"\bsrc\s*=", page)) == len(c.refs)
    assert "<link" not in page and "@import" not in page and "fetch(" not in page and "XMLHttpRequest" not in page
    assert set(re.findall(r"url\(([^)]*)\)", page)) <= {"#vs-hatch", "#vs-grad"}
    assert page.startswith("<!DOCTYPE html>") and "<svg" in page and 'id="pose3d"' in page
    assert render_html(report, rig_views, examples) == page  # deterministic


def test_checker_catches_broken_markup():
    c = TagChecker()
    c.feed("<div><span>text</div>")
    c.close()
    assert c.errors  # the checker above can fail


def test_names_numbers_and_headline(report, rig_views):
    page = render_html(report, rig_views)
    text = "".join(check(page).text)
    svm = report["detectors"]["svm"]
    assert svm["best_view"] == "view_01"
    for v in report["views"]:
        assert v in text
        assert f"{100 * svm['per_view'][v]['accuracy']:.1f} %" in text
        assert f"{100 * svm['per_view'][v]['std']:.1f}" in text
    assert f"Best view: view_01 — {100 * svm['best_view_accuracy']:.1f} %" in text
    assert f"{100 * svm['mean_view_accuracy']:.1f} % for a camera picked at random" in text
    gen = rig_views.generic_views[0]
    assert f"{100 * svm['per_view'][gen]['accuracy']:.1f} % for the generic whole-scene view {gen}" in text
    assert f"gives {100 * svm['static']['accuracy']:.1f} %" in text
    assert "2 repeats × 3-fold cross-validation on the same (paired) splits" in text
    assert "chance 50.0 %" in text
    # the static choices are listed per view
    chart = page.split('aria-label="static choices"')[1].split("</svg>")[0]
    assert svm["static"]["chosen"] and sum(svm["static"]["chosen"].values()) == 6
    for v in report["views"]:
        n = svm["static"]["chosen"].get(v, 0)
        assert re.search(rf">{re.escape(v)}</text>(<rect [^>]*/>)?<text [^>]*>{n}</text>", chart), (v, n)


def test_several_detectors_each_shown(report, rig_views):
    page = render_html(report, rig_views)
    for name in ("svm", "logreg"):
        d = report["detectors"][name]
        assert f"Detector: {name}" in page
        assert f"per-view accuracy, {name}" in page
        assert f"method comparison, {name}" in page
    assert 'id="pose3d-det"' in page  # colour the layout by either detector
    assert "Other detectors: <b>logreg</b>" in page
    one = copy.deepcopy(report)
    del one["detectors"]["logreg"]
    page1 = render_html(one, rig_views)
    assert "logreg" not in page1 and 'id="pose3d-det"' not in page1


def test_no_active_section(report, rig_views):
    page = render_html(report, rig_views)
    assert "no active-selection results" in page
    assert "active, nested" not in page and "oracle" not in page.split('id="compare"')[1].split("</section>")[0]


def test_active_section_and_mode(report, rig_views):
    rep = copy.deepcopy(report)
    rep["active"] = active_section(rep["views"])
    rep["mode"] = {"chosen": "active+fallback", "reason": "nested fallback beats static by 4 points"}
    page = render_html(rep, rig_views)
    text = "".join(check(page).text)
    assert "no active-selection results" not in text
    for s in ("active, nested", "91.2 % ± 3.8", "oracle (upper bound)", "98.8 %", "93.8 %", "95.0 %",
              "active+fallback, ≤3 views", "Active: the first look (IOV)", "Active: the judging view (OCV)",
              "confidence below 0.80", "~1.2 used", "~1.5 used", "Generic-view baseline in the same splits: 56.2 %",
              "Mode the trained model uses: active+fallback — nested fallback beats static by 4 points"):
        assert s in text, s
    assert f"one image from the view {rep['views'][0]} predicts" in text
    assert 'aria-label="fallback curve, svm"' in page and 'aria-label="OCV histogram"' in page
    # the detector without an active section still renders, without its active charts
    assert 'aria-label="fallback curve, logreg"' not in page


def test_no_poses_no_views_file_partial_poses(report, rig_views):
    bare = ViewsConfig.from_dict({"views": [{"name": v.name, "topic": v.topic} for v in rig_views.views]})
    for cfg in (bare, None):
        page = render_html(report, cfg)
        check(page)
        assert "The camera poses are not known" in page and 'id="pose3d"' not in page
    part = ViewsConfig.from_dict({"views": [v.to_dict() if i else {"name": v.name, "topic": v.topic}
                                            for i, v in enumerate(rig_views.views)]})
    page = render_html(report, part)
    check(page)
    assert 'id="pose3d"' in page and "No pose is known for view_00; it is not drawn." in page
    assert 'data-view="view_00"' not in page.split('id="pose3d"')[1].split("</svg>")[0]
    # without a views file the generic view still comes from the report
    assert "generic whole-scene view view_03" in "".join(check(render_html(report, None)).text)


def test_camera_frustums_point_along_body_x(report, rig_views):
    # the generator's convention: the camera's +x axis (REP-103 body frame) looks at the target
    eye, target = np.array([0.3, -0.2, 0.25]), np.array([0.05, 0.1, 0.0])
    fwd = _quat_matrix(look_at_quaternion(tuple(eye), tuple(target)))[:, 0]
    assert np.allclose(fwd, (target - eye) / np.linalg.norm(target - eye), atol=1e-9)
    page = render_html(report, rig_views)
    for v in rig_views.views:
        group = re.search(rf'<g class="cam[^"]*" data-view="{v.name}" data-c3="([^"]+)">(.*?)</g>', page)
        assert group, v.name
        apex = np.array([float(x) for x in group.group(1).split(",")])
        lens = re.search(r'class="lens" data-p3="([^"]+)"', group.group(2)).group(1)
        centre = np.array([[float(x) for x in p.split(",")] for p in lens.split()]).mean(axis=0)
        d = (centre - apex) / np.linalg.norm(centre - apex)
        assert np.dot(d, -apex / np.linalg.norm(apex)) > 0.999  # drawn rig cameras look at the origin
    assert "origin = target" in page
    assert 'class="cam best" data-view="view_01"' in page


def test_examples_embedded_as_png(report, rig_views, examples):
    page = render_html(report, rig_views, examples)
    uris = re.findall(r'<img alt="([^"]+) example \d" src="data:image/png;base64,([^"]+)"', page)
    assert len(uris) == 3 * len(rig_views.names)
    img = cv2.imdecode(np.frombuffer(base64.b64decode(uris[0][1]), np.uint8), cv2.IMREAD_COLOR)
    assert max(img.shape[:2]) == MAX_THUMB
    # colours survive (RGB in, PNG of the same RGB out)
    red = np.zeros((20, 30, 3), np.uint8)
    red[..., 0] = 255
    page = render_html(report, rig_views, {"view_00": [red], "view_01": [red[..., :1].repeat(3, 2)]})
    b64 = re.search(r'alt="view_00 example 1" src="data:image/png;base64,([^"]+)"', page).group(1)
    bgr = cv2.imdecode(np.frombuffer(base64.b64decode(b64), np.uint8), cv2.IMREAD_COLOR)
    assert bgr.shape == (20, 30, 3) and bgr[..., 2].min() == 255 and bgr[..., :2].max() == 0
    assert page.count("no example image") == 2  # view_02, view_03


def test_no_examples(report, rig_views):
    for ex in (None, {}):
        page = render_html(report, rig_views, ex)
        assert "No example images were given" in page and "<img" not in page


def test_bad_example_image(report, rig_views):
    with pytest.raises(ImageError, match=r"examples\['view_02'\]\[0\].*must be uint8 \(H, W, 3\) RGB, got float64"):
        render_html(report, rig_views, {"view_02": [np.zeros((8, 8, 3))]})


def test_names_are_escaped():
    nasty = "<b>&"
    script = "</script><i>x"
    rep = {"schema": "viewsel.report/1", "trials": 4, "classes": [nasty, "ok"], "views": [nasty, "v2"],
           "protocol": {"folds": 2, "repeats": 1, "seed": 0}, "class_counts": {nasty: 2, "ok": 2},
           "generic_views": ["v2"], "features": nasty,
           "detectors": {script: {"per_view": {nasty: {"accuracy": 0.75, "std": 0.0},
                                               "v2": {"accuracy": 0.5, "std": 0.0}},
                                  "best_view": nasty, "best_view_accuracy": 0.75, "mean_view_accuracy": 0.625,
                                  "majority_rate": 0.5,
                                  "static": {"accuracy": 0.5, "std": 0.0, "chosen": {nasty: 2}}}},
           "ablation": {"reference": nasty, "views": [nasty, "v2"], "detector": script, "note": script,
                        "columns": [{"name": f"{script}/{nasty}", "dim": 4, "per_view": {nasty: 0.75, "v2": 0.5},
                                     "mean_view": 0.625, "best_view": {"view": nasty, "accuracy": 0.75},
                                     "static": {"accuracy": 0.5, "std": 0.0}, "active": None,
                                     "difference": {"static": {"mean": 0.0, "se": 0.0}}}],
                        "auto": {"accuracy": 0.5, "chosen": {nasty: 2}, "reason": script,
                                 "difference": {"mean": 0.0, "se": 0.0}}},
           "active": {script: {"accuracy": 0.75, "iov": nasty, "iov_chosen": {nasty: 2},
                               "ocv_counts": {nasty: 4}, "oracle_accuracy": 1.0, "fallback": {"1": 0.75}}},
           "mode": {"chosen": nasty, "reason": script}}
    page = render_html(rep, None, {nasty: [np.zeros((4, 4, 3), np.uint8)]}, title=nasty)
    c = check(page)
    assert "<b>&amp;" not in page and "<i>" not in page and page.count("</script>") == page.count("<script") == 1
    assert "&lt;b&gt;&amp;" in page and "&lt;/script&gt;&lt;i&gt;x" in page
    assert "<title>&lt;b&gt;&amp;</title>" in page
    assert c.tags.count("script") == 1 and c.tags.count("i") == 0
    assert nasty in "".join(c.text) and script in "".join(c.text)


def test_ablation_table(report, rig_views):
    assert 'id="ablation"' not in render_html(report, rig_views)
    rep = copy.deepcopy(report)
    views = rep["views"]

    def column(name, accs, static, active, diff):
        best = max(zip(accs, views))
        return {"name": name, "dim": 1280, "per_view": dict(zip(views, accs)), "mean_view": sum(accs) / len(accs),
                "best_view": {"view": best[1], "accuracy": best[0]}, "static": {"accuracy": static, "std": 0.02},
                "active": {"accuracy": active, "std": 0.03}, "difference": diff}

    n = len(views)
    rep["backbone"] = {"name": "efficientnet_lite0"}
    rep["features"] = "pooled"
    rep["ablation"] = {
        "reference": "efficientnet_lite0/pooled", "views": views, "detector": "svm", "note": "paired, per repeat",
        "columns": [column("efficientnet_lite0/pooled", [0.9] + [0.6] * (n - 1), 0.85, 0.8,
                           {k: {"mean": 0.0, "se": 0.0} for k in ("mean_view", "best_view", "static", "active")}),
                    column("efficientnet_lite2/stage6", [0.5] + [0.8125] * (n - 1), 0.7, 0.75,
                           {"mean_view": {"mean": 0.1, "se": 0.004}, "best_view": {"mean": -0.0875, "se": 0.01},
                            "static": {"mean": -0.15, "se": 0.021}, "active": {"mean": -0.0004, "se": 0.03}})],
        "auto": {"accuracy": 0.8, "chosen": {"efficientnet_lite0/pooled": 7, "efficientnet_lite2/stage6": 3},
                 "difference": {"mean": -0.05, "se": 0.02}, "reason": "kept the first"}}
    page = render_html(rep, rig_views)
    table = page.split('id="ablation"')[1].split("</section>")[0]
    assert '<th class="n curc">lite0<br><b>pooled</b>' in table and "lite2<br><b>stage6</b>" in table
    row = table.split(f"<th>{views[0]}</th>")[1].split("</tr>")[0]
    assert row == '<td class="n"><b>90.0 %</b></td><td class="n">50.0 %</td>'
    assert all(s in table for s in ("85.0 %", "70.0 %", "75.0 %", "81.2 %"))
    assert "<th>Δ static</th><td class=\"n\">ref.</td><td class=\"n\">-15.0 ± 2.1</td>" in table
    assert "<th>Δ active</th><td class=\"n\">ref.</td><td class=\"n\">+0.0 ± 3.0</td>" in table  # never -0.0
    assert "80.0 % (-5.0 ± 2.0 points vs the first column" in table and "efficientnet_lite2/stage6 3" in table
    assert "kept the first" in table


def test_bad_reports_are_named():
    with pytest.raises(DataError, match="must be a mapping"):
        render_html([1, 2], None)
    with pytest.raises(DataError, match=r"schema is 'x/1', expected 'viewsel.report/1'"):
        render_html({"schema": "x/1"}, None)
    with pytest.raises(DataError, match="holds no detector results"):
        render_html({"schema": "viewsel.report/1", "views": ["a"], "detectors": {}}, None)
    with pytest.raises(DataError, match=r"detectors.svm.per_view: has no accuracy for view\(s\) \['b'\]"):
        render_html({"schema": "viewsel.report/1", "views": ["a", "b"],
                     "detectors": {"svm": {"per_view": {"a": {"accuracy": 1.0}}}}}, None)


def test_write_html_atomic_and_overwrites(tmp_path, report, rig_views, examples):
    out = tmp_path / "report.html"
    out.write_text("old page", encoding="utf-8")
    got = write_html(out, report, rig_views, examples, title="first")
    assert got == out and sorted(p.name for p in tmp_path.iterdir()) == ["report.html"]
    assert "<title>first</title>" in out.read_text(encoding="utf-8")
    write_html(out, report, None, title="second")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.html"]
    text = out.read_text(encoding="utf-8")
    assert "<title>second</title>" in text and "<title>first</title>" not in text
    # a failing render leaves the old file and no temp file behind
    with pytest.raises(ImageError):
        write_html(out, report, rig_views, {"view_00": [np.zeros((3, 3), np.float32)]})
    assert out.read_text(encoding="utf-8") == text and len(list(tmp_path.iterdir())) == 1
    with pytest.raises(ConfigError, match="does not exist"):
        write_html(tmp_path / "nope" / "r.html", report, rig_views)


# --------------------------------------------------------------------------- the forest's heat-map gallery
HOT, COLD = (1, 5), (5, 1)  # (row, col) of the hot cell and of a cold one
ORIG = (640, 480)  # the "original" image size: the fixture's 320x240 examples are half-size copies
BOX = [110, 30, 420, 420]  # the backbone's centre square of a 640x480 image


def heatmaps_entry(names: list[str], wrong: set[tuple[str, int]] = frozenset()) -> dict:
    """A well-formed report["heatmaps"]: per view 3 trials, each map cold (0.05) but for a hot cell (0.8)."""
    cells = np.full((7, 7), 0.05)
    cells[HOT] = 0.8
    views = {}
    for v in names:
        ents = []
        for i, label in enumerate(("success", "failure", "success")):
            other = "failure" if label == "success" else "success"
            ents.append({"trial": f"bag/trial_{i:04d}", "label": label,
                         "predicted": other if (v, i) in wrong else label, "confidence": 0.5 + 0.1 * i,
                         "cells": cells.tolist(), "box": list(BOX), "image_size": list(ORIG)})
        views[v] = ents
    return {"detector": "forest", "grid_size": 7, "vmax": 1.0,
            "note": "Maps are out-of-fold: each comes from a forest of the first repeat that did not train on that "
                    "trial.", "views": views}


def gallery(page: str) -> str:
    assert page.count('<section id="heatmaps">') == 1
    return page.split('<section id="heatmaps">')[1].split("</section>")[0]


def decode(uri_b64: str) -> np.ndarray:
    bgr = cv2.imdecode(np.frombuffer(base64.b64decode(uri_b64), np.uint8), cv2.IMREAD_COLOR)
    assert bgr is not None
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def cell_centre(cell: tuple[int, int], tw: int, th: int) -> tuple[int, int]:
    """Pixel (x, y) of a cell's centre in a tw x th thumbnail, from the box scaled as the brief says."""
    sx, sy = tw / ORIG[0], th / ORIG[1]
    x, y, w, h = BOX
    return round((x + (cell[1] + 0.5) * w / 7) * sx), round((y + (cell[0] + 0.5) * h / 7) * sy)


def test_heatmap_gallery(report, rig_views, examples):
    names = list(report["views"])
    order = names[::-1]  # the forest's ranking, not the svm's: the gallery must keep the entry's order
    wrong = {(order[0], 1), (order[2], 0), (order[2], 2)}
    rep = copy.deepcopy(report)
    rep["heatmaps"] = heatmaps_entry(order, wrong)
    rep["heatmaps"]["views"] = {v: rep["heatmaps"]["views"][v] for v in order}
    page = render_html(rep, rig_views, examples)
    c = check(page)
    assert set(re.findall(r"url\(([^)]*)\)", page)) <= {"#vs-hatch", "#vs-grad", "#vs-heat"}
    assert all(r.startswith("data:image/png;base64,") for r in c.refs)
    sec = gallery(page)
    assert "<h2>Where the forest looks</h2>" in sec and "hm-bad" not in sec
    assert 'aria-label="heat map colour scale"' in sec and "0 → 1" in sec
    assert "nearest-neighbour" in sec and "did not train on that trial" in sec
    # one row per view, in the entry's order; one image per example trial (3 of the fixture's 4)
    rows = re.findall(r'<div class="hmrow[^"]*"><div class="h"><b>([^<]+)</b>', sec)
    assert rows == order
    imgs = re.findall(r'<img alt="([^"]+)" width="(\d+)" height="(\d+)" src="data:image/png;base64,([^"]+)"', sec)
    assert len(imgs) == sec.count("<img") == 3 * len(names)
    figs = sec.split('<figure class="hm')[1:]
    assert len(figs) == len(imgs)
    for k, ((alt, w, h, b64), fig) in enumerate(zip(imgs, figs)):
        v, i = order[k // 3], k % 3
        assert alt == f"{v}, trial bag/trial_{i:04d}: forest heat map"
        got = decode(b64)
        plain = examples[v][i]
        thumb = cv2.resize(plain, (160, 120), interpolation=cv2.INTER_AREA)  # what the examples section embeds
        assert got.shape == thumb.shape == (int(h), int(w), 3) == (120, 160, 3)
        # the colour: estimated from overlay = 0.5 * thumbnail + 0.5 * colour
        colour = 2.0 * got.astype(float) - thumb.astype(float)

        def rgb_at(cell):
            x, y = cell_centre(cell, 160, 120)
            return np.median(colour[y - 2:y + 3, x - 2:x + 3].reshape(-1, 3), axis=0)

        hot, cold = rgb_at(HOT), rgb_at(COLD)
        assert hot[0] > hot[2] + 100, hot  # red-ish (jet, 0.8 of vmax)
        assert cold[2] > cold[0] + 100, cold  # blue-ish (jet, 0.05 of vmax)
        # outside the box (left of x = 640 / 4 * 110 / 640 = 27.5) the thumbnail is left alone
        assert np.array_equal(got[:, :26], thumb[:, :26])
        # the wrong-verdict mark exactly where predicted != label
        is_wrong = (v, i) in wrong
        assert fig.startswith(" hm-wrong\"" if is_wrong else "\"")
        assert fig.count('<span class="wrong"') == int(is_wrong)
        assert (f'forest: <b>{"failure" if (i == 1) != is_wrong else "success"}</b>') in fig
        assert f"{0.5 + 0.1 * i:.2f}" in fig and f"bag/trial_{i:04d}" in fig
    assert sec.count('<span class="wrong"') == len(wrong)
    assert sec.count('<span class="right"') == len(imgs) - len(wrong)
    # the legend's end is the entry's vmax, and the maps follow it (a larger vmax makes the hot cell colder)
    rep["heatmaps"]["vmax"] = 8.0
    sec8 = gallery(render_html(rep, rig_views, examples))
    assert "0 → 8" in sec8
    b64 = re.search(r'src="data:image/png;base64,([^"]+)"', sec8).group(1)
    thumb = cv2.resize(examples[order[0]][0], (160, 120), interpolation=cv2.INTER_AREA).astype(float)
    x, y = cell_centre(HOT, 160, 120)
    hot8 = np.median((2.0 * decode(b64).astype(float) - thumb)[y - 2:y + 3, x - 2:x + 3].reshape(-1, 3), axis=0)
    assert hot8[2] > hot8[0], hot8  # 0.8 of 8: blue end of jet


def test_heatmap_gallery_absent_or_explained(report, rig_views, examples):
    names = list(report["views"])
    page = render_html(report, rig_views, examples)
    assert 'id="heatmaps"' not in page and "Where the forest looks" not in page
    rep = copy.deepcopy(report)
    rep["heatmaps"] = heatmaps_entry(names)
    for ex in (None, {}):
        sec = gallery(render_html(rep, rig_views, ex))
        assert "No example images were given" in sec and "<img" not in sec
    # examples for some views only: the others say why, and the page still renders
    sec = gallery(render_html(rep, rig_views, {names[0]: examples[names[0]]}))
    assert sec.count("<img") == 3
    assert sec.count("no example images of this view were given") == len(names) - 1
    for bad in ([], {"views": {}}, {"views": [1, 2]}):
        rep["heatmaps"] = bad
        sec = gallery(render_html(rep, rig_views, examples))
        assert "names no views with maps" in sec and "<img" not in sec


def test_heatmap_gallery_bad_entries_are_skipped_with_a_note(report, rig_views, examples):
    names = list(report["views"])
    rep = copy.deepcopy(report)
    hm = heatmaps_entry(names)
    v0, v1, v2, v3 = names
    hm["views"][v0][0]["cells"] = np.zeros((6, 6)).tolist()
    hm["views"][v0][1]["cells"] = [[1.0, 2.0], [3.0]]  # ragged
    hm["views"][v1][0]["box"] = [600, 30, 420, 420]  # outside the 640x480 image
    hm["views"][v1][1]["image_size"] = [640]
    hm["views"][v1][2]["cells"] = (-np.ones((7, 7))).tolist()
    hm["views"][v2] = "not a list"
    hm["views"][v3][0]["image_size"] = [640, 600]  # not the shape of the example image
    hm["views"][v3][1] = None
    del hm["vmax"]
    rep["heatmaps"] = hm
    page = render_html(rep, rig_views, examples)
    check(page)
    sec = gallery(page)
    for s in ("trial 1: map skipped, its cells have shape 6×6, expected 7×7",
              "trial 2: map skipped, its cells are not a numeric grid",
              "trial 1: map skipped, box [600.0, 30.0, 420.0, 420.0] is not inside the 640×480 image",
              "trial 2: map skipped, image_size must be [W, H] in pixels, got [640]",
              "trial 3: map skipped, its cells contain negative weights",
              "no maps: its entry is a str, not a list of trials",
              "heat map not drawn: the example image (160×120) is not a scaled copy of the 640×600 image",
              "trial 2: map skipped, the entry is a NoneType, not a mapping",
              "no usable top of the colour scale", "8 of the maps could not be drawn"):
        assert s in sec, s
    # drawn: v0's third, v3's first (as a plain thumbnail) and third
    assert sec.count("<img") == 3 and sec.count(": forest heat map") == 2
    assert sec.count("example image (no heat map)") == 1


def test_heatmap_gallery_shows_the_best_views_only(report, rig_views, examples, monkeypatch):
    import viewsel_ros.viz.report.sections as rp

    monkeypatch.setattr(rp, "HEATMAP_MAX_VIEWS", 2)
    names = list(report["views"])
    rep = copy.deepcopy(report)
    rep["heatmaps"] = heatmaps_entry(names)
    sec = gallery(render_html(rep, rig_views, examples))
    assert "the best 2 of the 4 views with maps are shown" in sec
    assert re.findall(r'<div class="hmrow[^"]*"><div class="h"><b>([^<]+)</b>', sec) == names[:2]
    assert sec.count("<img") == 6
    monkeypatch.setattr(rp, "HEATMAP_MAX_VIEWS", 8)
    assert "views with maps are shown" not in gallery(render_html(rep, rig_views, examples))


def test_svm_and_forest_detectors_with_active_sections(report, rig_views, examples):
    names = list(report["views"])
    rep = copy.deepcopy(report)
    rep["detectors"] = {"svm": rep["detectors"]["svm"], "forest": rep["detectors"]["logreg"]}
    act = active_section(names)
    forest_act = copy.deepcopy(act["svm"])
    forest_act.update(accuracy=0.8375, iov=names[2], fallback={"1": 0.8375, "2": 0.875})
    rep["active"] = {"svm": act["svm"], "forest": forest_act}
    rep["heatmaps"] = heatmaps_entry(names)
    page = render_html(rep, rig_views, examples)
    text = "".join(check(page).text)
    for name in ("svm", "forest"):
        assert f"per-view accuracy, {name}" in page and f"method comparison, {name}" in page
        assert f'aria-label="fallback curve, {name}"' in page
    assert "Detector: forest (fine-grained discriminative forest)" in text
    assert "Other detectors: forest" in text and "83.8 %" in text
    assert '<option value="forest">forest</option>' in page
    # the gallery's row headers give the forest's accuracy of that view, not the svm's
    sec = gallery(page)
    acc = report["detectors"]["logreg"]["per_view"][names[0]]["accuracy"]
    assert re.search(rf'<b>{names[0]}</b><span class="acc"><span class="sw"[^>]*></span>'
                     rf'<span class="num">{100 * acc:.1f} %</span>', sec)


def test_heatmap_gallery_grey_and_tiny_examples(report, rig_views, examples):
    names = list(report["views"])
    rep = copy.deepcopy(report)
    rep["heatmaps"] = heatmaps_entry(names[:2])
    grey = [cv2.cvtColor(im, cv2.COLOR_RGB2GRAY) for im in examples[names[0]][:3]]
    tiny = [np.zeros((3, 4, 3), np.uint8)] * 3  # smaller than the 7x7 grid
    sec = gallery(render_html(rep, rig_views, {names[0]: grey, names[1]: tiny}))
    b64 = re.findall(r'src="data:image/png;base64,([^"]+)"', sec)
    assert len(b64) == 6
    got = decode(b64[0])
    x, y = cell_centre(HOT, 160, 120)
    assert got.shape == (120, 160, 3) and int(got[y, x, 0]) > int(got[y, x, 2]) + 40  # coloured over grey
    assert sec.count("heat map not drawn: the map does not fit the 4×3 example image") == 3
