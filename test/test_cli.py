"""End to end through the `viewsel` CLI: real bags (drawn rig), the real ONNX backbone, real bundles."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from viewsel_ros.io.bags import ContractWriter
from viewsel_ros.bundle import Bundle, load_model
from viewsel_ros.cli.main import main
from viewsel_ros.errors import BundleError
from viewsel_ros.sim.drawn.rig import DrawnRig, default_views

from bagfactory import drawn_rig

TRIALS = 30


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """A drawn-rig training bag (6 views), its views file, and a feature cache directory."""
    return drawn_rig(tmp_path_factory.mktemp("rig"), trials=TRIALS, seed=3, per_ring=5)


@pytest.fixture(scope="module")
def report(rig):
    out = rig["base"] / "report.json"
    code = main(["evaluate", str(rig["bag"]), "--views", str(rig["views"]), "--report", str(out),
                 "--folds", "5", "--repeats", "3", "--cache", str(rig["cache"])])
    assert code == 0
    return json.loads(out.read_text())


@pytest.fixture(scope="module")
def bundle_dir(rig):
    out = rig["base"] / "model"
    code = main(["train", str(rig["bag"]), "--views", str(rig["views"]), "--out", str(out),
                 "--folds", "5", "--repeats", "2", "--cache", str(rig["cache"])])
    assert code == 0
    return out


def test_report_has_the_documented_keys(report, rig):
    assert report["schema"] == "viewsel.report/1"
    assert report["trials"] == TRIALS
    assert report["classes"] == ["failure", "success"]
    assert report["views"] == rig["config"].names
    assert report["protocol"] == {"folds": 5, "repeats": 3, "seed": 0}
    svm = report["detectors"]["svm"]
    assert set(svm["per_view"]) == set(rig["config"].names)
    for v in svm["per_view"].values():
        assert 0.0 <= v["accuracy"] <= 1.0 and v["std"] >= 0.0
    assert svm["best_view"] in svm["per_view"]
    assert svm["best_view_accuracy"] == max(v["accuracy"] for v in svm["per_view"].values())
    assert svm["mean_view_accuracy"] == pytest.approx(np.mean([v["accuracy"] for v in svm["per_view"].values()]))
    assert sum(svm["static"]["chosen"].values()) == 5 * 3
    assert 0.0 <= svm["static"]["accuracy"] <= 1.0


def test_the_close_views_beat_the_generic_view(report, rig):
    svm = report["detectors"]["svm"]
    generic = rig["config"].generic_views
    assert generic and report["generic_views"] == generic
    assert svm["best_view"] not in generic
    assert svm["best_view_accuracy"] >= 0.8
    assert svm["best_view_accuracy"] > svm["per_view"][generic[0]]["accuracy"]


def test_warm_cache_does_no_cnn_work(report, rig, capsys):
    out = rig["base"] / "report2.json"
    code = main(["evaluate", str(rig["bag"]), "--views", str(rig["views"]), "--report", str(out),
                 "--folds", "5", "--repeats", "3", "--cache", str(rig["cache"])])
    assert code == 0
    assert "0 images through the CNN" in capsys.readouterr().err
    again = json.loads(out.read_text())
    assert again["detectors"] == report["detectors"]


def test_trained_bundle_classifies_fresh_trials(bundle_dir, rig):
    bundle = Bundle.load(bundle_dir)
    assert bundle.selection["mode"] == "static"
    assert bundle.classes == ("failure", "success")
    assert bundle.training["trials"] == TRIALS
    model = load_model(bundle)
    ranked = model.rank_views()
    assert [r.view for r in ranked][0] == bundle.selection["best_view"]
    best = ranked[0].view
    fresh = DrawnRig(default_views(n_rings=1, per_ring=5, generic=True), seed=99)
    correct = 0
    for i in range(10):
        state, images = fresh.trial("success" if i % 2 else "failure")
        out = model.classify(best, images[best])
        assert out.outcome in bundle.classes and 0.5 <= out.confidence <= 1.0
        assert sum(out.probabilities.values()) == pytest.approx(1.0)
        correct += out.outcome == state.label
    assert correct >= 7


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


@pytest.mark.parametrize("edit, needle", [
    (lambda d: (d / "weights.npz").write_bytes((d / "weights.npz").read_bytes()[:-7] + b"tamper!"),
     "the weights were changed or damaged"),
    (lambda d: _edit_manifest(d, lambda m: m.update(schema="viewsel.bundle/0")), "this viewsel_ros reads"),
    (lambda d: _edit_manifest(d, lambda m: m["backbone"].update(sha256="0" * 64)), "was trained on backbone"),
    (lambda d: _edit_manifest(d, lambda m: m.update(features="fisher")), "unknown feature kind 'fisher'"),
    (lambda d: _edit_manifest(d, lambda m: m["selection"]["ranking"].pop()), "must list every view once"),
    (lambda d: _edit_manifest(d, lambda m: m.update(classes=["failure"])), "sorted list of >= 2"),
    (lambda d: (d / "manifest.yaml").unlink(), "missing from the bundle"),
    (lambda d: (d / "manifest.yaml").write_text("schema: [unclosed"), "not valid YAML"),
])
def test_tampered_bundle_is_refused(bundle_dir, tmp_path, edit, needle):
    d = _copy(bundle_dir, tmp_path / "b")
    edit(d)
    with pytest.raises(BundleError) as err:
        Bundle.load(d)
    assert needle in str(err.value)


def _edit_manifest(d: Path, fn) -> None:
    m = yaml.safe_load((d / "manifest.yaml").read_text())
    fn(m)
    (d / "manifest.yaml").write_text(yaml.safe_dump(m, sort_keys=False))


def test_weights_with_wrong_shapes_are_refused(bundle_dir, tmp_path):
    d = _copy(bundle_dir, tmp_path / "b")
    with np.load(d / "weights.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    key = next(k for k in arrays if k.endswith("/coef"))
    arrays[key] = arrays[key][:, :100]
    np.savez(d / "weights.npz", **arrays)
    from viewsel_ros.bundle import sha256_bytes_of

    _edit_manifest(d, lambda m: m["weights"].update(sha256=sha256_bytes_of(d / "weights.npz")))
    with pytest.raises(BundleError, match="coef"):
        Bundle.load(d)


def test_train_refuses_to_overwrite_without_force(bundle_dir, rig, capsys):
    code = main(["train", str(rig["bag"]), "--views", str(rig["views"]), "--out", str(bundle_dir),
                 "--folds", "5", "--repeats", "1", "--cache", str(rig["cache"])])
    assert code == 2
    assert "already exists" in capsys.readouterr().err


def test_inspect_prints_topics_and_trials(rig, capsys):
    assert main(["inspect", str(rig["bag"]), "--views", str(rig["views"])]) == 0
    out = capsys.readouterr().out
    assert "/viewsel/task_done" in out and "/viewsel/view_00/image" in out and str(TRIALS) in out
    assert main(["inspect", str(rig["bag"]), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["bags"]


def _err(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    return err[-1] if err else ""


def test_bad_inputs_give_one_line_errors_and_write_nothing(rig, tmp_path, capsys):
    report = tmp_path / "r.json"
    base = ["--report", str(report), "--cache", str(rig["cache"])]
    # missing bag
    assert main(["evaluate", str(tmp_path / "nope"), *base]) == 2
    assert "nope" in _err(capsys)
    # fewer trials per class than folds
    assert main(["evaluate", str(rig["bag"]), "--views", str(rig["views"]), "--folds", "20", *base]) == 2
    line = _err(capsys)
    counts = {c: sum(s.label == c for s in rig["states"]) for c in ("failure", "success")}
    assert line == (f"viewsel: error: labels: class 'failure' has {counts['failure']} trials, class 'success' has "
                    f"{counts['success']} trials: fewer than the 20 folds (every fold must test every class) "
                    f"(fix: use --folds {min(counts.values())} (the largest valid), or record more trials)"), line
    # a views file naming a topic the bag does not have
    cfg = yaml.safe_load(rig["views"].read_text())
    cfg["views"][0]["topic"] = "/not/recorded"
    bad_views = tmp_path / "bad_views.yaml"
    bad_views.write_text(yaml.safe_dump(cfg))
    assert main(["evaluate", str(rig["bag"]), "--views", str(bad_views), *base]) == 2
    assert "/not/recorded" in _err(capsys)
    # unknown feature kind
    assert main(["evaluate", str(rig["bag"]), "--features", "hog", *base]) == 2
    assert "unknown feature kind" in _err(capsys)
    assert not report.exists()


def test_single_class_recording_is_refused(tmp_path, capsys):
    views = default_views(n_rings=1, per_ring=2, generic=False)
    rig = DrawnRig(views, seed=1)
    from viewsel_ros.sim.drawn.rig import views_config

    config = views_config(views)
    with ContractWriter(tmp_path / "bag", config) as w:
        for i in range(6):
            state, images = rig.trial("success")
            w.write_trial(f"t{i}", images, "success")
    config.save(tmp_path / "views.yaml")
    code = main(["train", str(tmp_path / "bag"), "--views", str(tmp_path / "views.yaml"), "--out",
                 str(tmp_path / "m"), "--cache", str(tmp_path / "cache")])
    assert code == 2
    assert _err(capsys) == ("viewsel: error: labels: need at least 2 outcome classes to learn, found "
                            "{'success': 6} (fix: record trials of every outcome (e.g. success and failure))")
    assert not (tmp_path / "m").exists()


def test_console_script_exit_code(tmp_path):
    exe = Path(sys.executable).with_name("viewsel")
    proc = subprocess.run([str(exe), "evaluate", str(tmp_path / "missing"), "--report", str(tmp_path / "r.json")],
                          capture_output=True, text=True, timeout=120, env=dict(os.environ))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert lines[-1].startswith("viewsel: error: ") and "missing" in lines[-1]


def test_evaluate_writes_html_page(rig, tmp_path):
    html = tmp_path / "page.html"
    code = main(["evaluate", str(rig["bag"]), "--views", str(rig["views"]), "--report", str(tmp_path / "r.json"),
                 "--folds", "5", "--repeats", "1", "--cache", str(rig["cache"]), "--html", str(html)])
    assert code == 0
    text = html.read_text()
    assert "<svg" in text and "data:image/png;base64," in text
    for view in rig["config"].names:
        assert view in text


def test_report_has_active_selection_and_mode(report, rig):
    act = report["active"]["svm"]
    for key in ("accuracy", "iov", "iov_chosen", "ocv_counts", "oracle_accuracy", "fallback"):
        assert key in act, key
    assert act["iov"] in rig["config"].names
    assert sum(act["iov_chosen"].values()) == 5 * 3
    assert sum(act["ocv_counts"].values()) == TRIALS * 3  # every test trial once per repeat
    assert act["oracle_accuracy"] >= max(v["accuracy"] for v in report["detectors"]["svm"]["per_view"].values())
    assert list(act["fallback"]) == [str(b) for b in range(1, len(rig["config"].names) + 1)]
    assert act["fallback"]["1"] == pytest.approx(act["accuracy"])
    # the mode is the product's rule applied to the report's own paired per-repeat figures, with
    # active+fallback budgets up to --max-views (default 3)
    want = _mode_from_figures(report, max_views=3)
    assert report["mode"] == {"chosen": want["mode"], "budget": want["budget"], "reason": want["reason"],
                              "detector": "svm"}
    assert act["mode"] == want
    assert [(g["mode"], g["budget"]) for g in want["gains"]] == [("active", 1), ("active+fallback", 2),
                                                                  ("active+fallback", 3)]


def test_bundle_stores_the_mode_and_the_active_selector(bundle_dir, rig):
    bundle = Bundle.load(bundle_dir)
    sel = bundle.selection
    assert sel["iov"] in rig["config"].names and bundle.active
    # `train` with --folds 5 --repeats 2 (seed 0) evaluates on the same splits as this `evaluate` (warm cache)
    out = rig["base"] / "report_train_protocol.json"
    assert main(["evaluate", str(rig["bag"]), "--views", str(rig["views"]), "--report", str(out),
                 "--folds", "5", "--repeats", "2", "--cache", str(rig["cache"])]) == 0
    figures = json.loads(out.read_text())
    assert figures["detectors"]["svm"]["static"] == bundle.training["cv"]["static"], "not the training's splits"
    want = _mode_from_figures(figures, max_views=3)
    assert (sel["mode"], sel["fallback_budget"], sel["mode_reason"]) == (want["mode"], want["budget"],
                                                                        want["reason"])
    model = load_model(bundle)
    assert model.default_mode == ("static" if sel["mode"] == "static" else "active")
    _, images = DrawnRig(default_views(n_rings=1, per_ring=5, generic=True), seed=5).trial("failure")
    ranked = model.rank_views(images[model.iov])
    assert sorted(r.view for r in ranked) == sorted(rig["config"].names)
    static_scores = {r.view: r.score for r in model.rank_views()}
    assert {r.view: r.score for r in ranked} != static_scores  # Algorithm 2's margins, not CV accuracies


def test_max_views_one_never_chooses_fallback(rig, tmp_path):
    out = tmp_path / "r.json"
    assert main(["evaluate", str(rig["bag"]), "--views", str(rig["views"]), "--report", str(out), "--folds", "5",
                 "--repeats", "2", "--cache", str(rig["cache"]), "--max-views", "1"]) == 0
    figures = json.loads(out.read_text())
    want = _mode_from_figures(figures, max_views=1)
    assert [g["mode"] for g in want["gains"]] == ["active"], "no fallback candidate with one view at most"
    assert figures["mode"] == {"chosen": want["mode"], "budget": 1, "reason": want["reason"], "detector": "svm"}


def _mode_from_figures(report: dict, max_views: int) -> dict:
    """`select_mode` (default margin and z, as `viewsel evaluate` uses) on the report's paired per-repeat
    nested accuracies: static selection, active, and active+fallback for budgets 2..max_views."""
    from viewsel_ros.learn.mode import select_mode

    act = report["active"]["svm"]
    fallback = {int(b): accs for b, accs in act["fallback_repeat_accuracies"].items() if 2 <= int(b) <= max_views}
    return select_mode(report["detectors"]["svm"]["static"]["repeat_accuracies"], act["repeat_accuracies"], fallback)
