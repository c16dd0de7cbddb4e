"""`viewsel heatmap BUNDLE BAG --out DIR`: a real forest bundle (drawn rig, real backbone maps, fitted
forests), every trial x view drawn on one colour scale per view, heatmaps.json, the gallery page,
--views / --limit / --class, the ROS-free writer, the one-line errors (nothing written), and the
installed console script as a real process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from forestbundle import make_forest_bundle
from viewsel_ros.io.bags import ContractWriter, read_trials
from viewsel_ros.bundle import Bundle, load_model
from viewsel_ros.cli.main import main
from viewsel_ros.errors import ConfigError
from viewsel_ros.viz.heatmaps import HEATMAPS_SCHEMA, write_heatmaps
from viewsel_ros.sim.drawn.rig import DrawnRig, default_views


@pytest.fixture(scope="module")
def fb(tmp_path_factory) -> dict:
    """The forest bundle, its bag (16 trials x 4 views), the model and the decoded trials."""
    out = make_forest_bundle(tmp_path_factory.mktemp("fb"))
    bundle = Bundle.load(out["bundle"])
    out["model"] = load_model(bundle)
    out["trials"] = read_trials(out["bag"], bundle.views)
    out["ranking"] = list(bundle.selection["ranking"])
    return out


@pytest.fixture(scope="module")
def full(fb, tmp_path_factory) -> dict:
    """One run over every trial and view; returns the directory and its heatmaps.json."""
    out = tmp_path_factory.mktemp("hm") / "out"
    assert main(["heatmap", str(fb["bundle"]), str(fb["bag"]), "--out", str(out)]) == 0
    return {"out": out, "doc": json.loads((out / "heatmaps.json").read_text(encoding="utf-8"))}


def _png(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert img is not None, path
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def _err(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    return lines[-1] if lines else ""


def test_a_png_for_every_trial_and_view(fb, full):
    out, doc = full["out"], full["doc"]
    ids = [t.trial_id for t in fb["trials"]]
    assert len(ids) == 16
    assert list(doc["views"]) == fb["ranking"]  # default: every view, best first
    for view in fb["ranking"]:
        assert sorted(p.name for p in (out / view).iterdir()) == sorted(f"{t}.png" for t in ids)
        assert [r["png"] for r in doc["views"][view]] == [f"{view}/{t}.png" for t in ids]
    assert sorted(p.name for p in out.iterdir()) == sorted([*fb["ranking"], "heatmaps.json", "index.html"])
    assert [p.name for p in out.parent.iterdir()] == ["out"]  # no staging directory left behind


def test_png_is_the_models_overlay_on_one_scale_per_view(fb, full):
    out, doc = full["out"], full["doc"]
    model, trials = fb["model"], fb["trials"]
    for view in (fb["ranking"][0], fb["ranking"][-1]):
        recs = doc["views"][view]
        vmax = doc["vmax"][view]
        assert vmax == max(float(np.max(r["cells"])) for r in recs)  # the view's largest cell over all trials
        low = int(np.argmin([np.max(r["cells"]) for r in recs]))  # a trial whose own maximum is below vmax
        for i in sorted({3, low}):
            want = model.heatmap_overlay(view, trials[i].images[view], vmax=vmax)
            got = _png(out / recs[i]["png"])
            assert got.shape == want.shape
            np.testing.assert_array_equal(got, want)
        own = model.heatmap_overlay(view, trials[low].images[view])  # its own maximum as the top colour
        assert (own != _png(out / recs[low]["png"])).any()


def test_json_cells_and_verdicts(fb, full):
    doc, model = full["doc"], fb["model"]
    assert doc["schema"] == HEATMAPS_SCHEMA
    assert doc["bundle"]["path"] == str(fb["bundle"]) and doc["bundle"]["ranking"] == fb["ranking"]
    assert doc["class"] is None and doc["trials"] == 16
    for view in fb["ranking"]:
        recs = doc["views"][view]
        assert len(recs) == 16
        for trial, rec in zip(fb["trials"], recs):
            assert set(rec) >= {"trial", "label", "predicted", "confidence", "png", "cells"}
            assert rec["trial"] == trial.trial_id and rec["label"] == trial.label
            cells = np.asarray(rec["cells"])
            assert cells.shape == (7, 7) and (cells >= 0).all()
        for i in (0, 9):  # against the runtime object, recomputed
            image = fb["trials"][i].images[view]
            verdict = model.classify(view, image)
            assert recs[i]["predicted"] == verdict.outcome
            assert recs[i]["confidence"] == pytest.approx(verdict.confidence)
            assert recs[i]["correct"] == (verdict.outcome == recs[i]["label"])
            np.testing.assert_allclose(recs[i]["cells"], model.heatmap(view, image)[0], rtol=1e-9)


def test_index_html_shows_every_png_with_truth_and_verdict(fb, full):
    page = (full["out"] / "index.html").read_text(encoding="utf-8")
    assert page.startswith("<!doctype html>") and "http://" not in page and "https://" not in page
    heads = [page.index(f'<h2 id="{v}">') for v in fb["ranking"]]
    assert heads == sorted(heads)  # one row per view, best first
    for view in fb["ranking"]:
        for rec in full["doc"]["views"][view]:
            assert f'src="{rec["png"]}"' in page
            assert (f"<b>{rec['trial']}</b><br>truth: {rec['label']}<br>forest: {rec['predicted']} "
                    f"({rec['confidence']:.2f})") in page


def test_views_limit_and_class_restrict(fb, tmp_path):
    out = tmp_path / "out"
    args = ["heatmap", str(fb["bundle"]), str(fb["bag"]), "--out", str(out)]
    assert main([*args, "--views", "view_02,view_00", "--limit", "2", "--class", "success"]) == 0
    doc = json.loads((out / "heatmaps.json").read_text(encoding="utf-8"))
    assert list(doc["views"]) == ["view_02", "view_00"] and doc["trials"] == 2 and doc["class"] == "success"
    assert sorted(p.name for p in out.iterdir()) == ["heatmaps.json", "index.html", "view_00", "view_02"]
    model, trials = fb["model"], fb["trials"]
    for view in ("view_02", "view_00"):
        assert sorted(p.name for p in (out / view).iterdir()) == ["trial_0000.png", "trial_0001.png"]
        np.testing.assert_allclose(doc["views"][view][1]["cells"],
                                   model.heatmap(view, trials[1].images[view], "success")[0], rtol=1e-9)
        assert doc["vmax"][view] == max(float(np.max(r["cells"])) for r in doc["views"][view])
    # an earlier heat-map directory is replaced as a whole
    assert main([*args, "--views", "view_01", "--limit", "1"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["heatmaps.json", "index.html", "view_01"]
    assert [p.name for p in (out / "view_01").iterdir()] == ["trial_0000.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_write_heatmaps_without_ros_names_files_safely(fb, tmp_path):
    """The core function on plain Trial objects: ids with '/' or spaces get unique, safe file names."""
    import dataclasses

    trials = [dataclasses.replace(t, trial_id=tid) for t, tid in zip(fb["trials"], ["bag/a", "bag_a", "x y"])]
    seen: list[tuple[int, int, str]] = []
    summary = write_heatmaps(fb["model"], trials, tmp_path / "g", views=["view_03"], bundle_path="m",
                             progress=lambda d, n, text: seen.append((d, n, text)))
    assert summary.trials == 3 and summary.images == 3 and summary.views == ["view_03"]
    assert seen == [(1, 1, "bag/a"), (2, 2, "bag_a"), (3, 3, "x y")]
    doc = json.loads(summary.json_path.read_text(encoding="utf-8"))
    assert [r["png"] for r in doc["views"]["view_03"]] == ["view_03/bag_a.png", "view_03/bag_a_2.png",
                                                           "view_03/x_y.png"]
    assert [r["trial"] for r in doc["views"]["view_03"]] == ["bag/a", "bag_a", "x y"]
    assert all((tmp_path / "g" / r["png"]).is_file() for r in doc["views"]["view_03"])
    with pytest.raises(ConfigError, match="--limit"):
        write_heatmaps(fb["model"], trials, tmp_path / "h", limit=0)
    assert not (tmp_path / "h").exists()


@pytest.fixture(scope="module")
def svm_bundle(fb, tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("svm") / "model"
    assert main(["train", str(fb["bag"]), "--views", str(fb["views"]), "--out", str(d), "--folds", "3",
                 "--repeats", "1", "--static-only", "--cache", str(Path(fb["bag"]).parent / "cache")]) == 0
    return d


@pytest.fixture(scope="module")
def empty_bag(fb, tmp_path_factory) -> Path:
    """A contract bag whose every trial lacks one view (a different one each): no complete trial."""
    path = tmp_path_factory.mktemp("nobag") / "bag"
    config = fb["config"]
    rig = DrawnRig(default_views(n_rings=1, per_ring=3, generic=True), seed=11)
    with ContractWriter(path, config) as w:
        for i, missing in enumerate(config.names):
            _, images = rig.trial("success" if i % 2 else "failure")
            w.write_trial(f"t{i}", {v: img for v, img in images.items() if v != missing}, "success")
    return path


@pytest.mark.parametrize("case, needle", [
    ("svm", "has no heat maps (fix: train with --detector forest)"),
    ("view", "--views: unknown view(s) ['nope']"),
    ("class", "--class: unknown class 'maybe'"),
    ("empty", "no complete trial to draw"),
    ("file", "exists and is a file"),
    ("foreign", "refusing to replace it"),
    ("limit", "--limit: must be a whole number >= 1, got 0"),
])
def test_bad_input_one_line_error_nothing_written(fb, svm_bundle, empty_bag, tmp_path, capsys, case, needle):
    out = tmp_path / "out"
    bundle, bag, extra = fb["bundle"], fb["bag"], []
    if case == "svm":
        bundle = svm_bundle
    elif case == "view":
        extra = ["--views", "view_00,nope"]
    elif case == "class":
        extra = ["--class", "maybe"]
    elif case == "empty":
        bag = empty_bag
    elif case == "file":
        out.write_text("keep me")
    elif case == "foreign":
        out.mkdir()
        (out / "notes.txt").write_text("keep me")
    elif case == "limit":
        extra = ["--limit", "0"]
    before = sorted(p.name for p in tmp_path.rglob("*"))
    code = main(["heatmap", str(bundle), str(bag), "--out", str(out), *extra])
    line = _err(capsys)
    assert code == 2
    assert line.startswith("viewsel: error: ") and needle in line, line
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing written, nothing left behind
    if case == "file":
        assert out.read_text() == "keep me"
    if case == "empty":
        assert str(empty_bag) in line


def test_console_script(fb, tmp_path):
    exe = Path(sys.executable).with_name("viewsel")
    out = tmp_path / "out"
    proc = subprocess.run([str(exe), "heatmap", str(fb["bundle"]), str(fb["bag"]), "--out", str(out),
                           "--views", "view_01", "--limit", "2"],
                          capture_output=True, text=True, timeout=120, env=dict(os.environ))
    assert proc.returncode == 0, proc.stderr
    assert "heat maps" in proc.stderr  # the progress display
    assert f"written to {out}" in proc.stdout
    assert sorted(p.name for p in (out / "view_01").iterdir()) == ["trial_0000.png", "trial_0001.png"]
    bad = subprocess.run([str(exe), "heatmap", str(fb["bundle"]), str(fb["bag"]), "--out", str(out / "index.html")],
                         capture_output=True, text=True, timeout=120, env=dict(os.environ))
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines()[-1].startswith("viewsel: error: ") and "exists and is a file" in bad.stderr
