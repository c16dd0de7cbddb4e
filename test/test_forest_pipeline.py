"""The discriminative forest through `viewsel evaluate`, `viewsel train`, the bundle and the runtime model:
real bags (drawn rig and a shifted-scene bag for alignment), the real ONNX backbone, real forests."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from viewsel_ros.io.bags import ContractWriter, read_trials
from viewsel_ros.bundle import Bundle, load_model
from viewsel_ros.runtime.model import VerifierModel
from viewsel_ros.cli.main import main
from viewsel_ros.contract import ViewsConfig
from viewsel_ros.errors import BundleError, ConfigError
from viewsel_ros.evaluate.active import fit_active
from viewsel_ros.evaluate.cv import make_splits
from viewsel_ros.evaluate.static import evaluate_static
from viewsel_ros.learn.forest import DiscriminativeForest
from viewsel_ros.training import LoadOptions, load_dataset

from bagfactory import drawn_rig

TREES = 6
TRIALS = 18


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    return drawn_rig(tmp_path_factory.mktemp("forest_rig"), trials=TRIALS, seed=11, per_ring=3)


def _common(rig) -> list[str]:
    return [str(rig["bag"]), "--views", str(rig["views"]), "--folds", "3", "--repeats", "2", "--trees", str(TREES),
            "--cache", str(rig["cache"])]


@pytest.fixture(scope="module")
def report(rig):
    out = rig["base"] / "report.json"
    assert main(["evaluate", *_common(rig), "--detector", "all", "--report", str(out),
                 "--html", str(rig["base"] / "report.html")]) == 0
    return json.loads(out.read_text())


@pytest.fixture(scope="module")
def forest_bundle(rig):
    out = rig["base"] / "forest_model"
    assert main(["train", *_common(rig), "--detector", "forest", "--out", str(out)]) == 0
    return out


def test_report_has_forest_entries_with_the_svm_keys(report):
    assert list(report["detectors"]) == ["svm", "forest"]
    svm, forest = report["detectors"]["svm"], report["detectors"]["forest"]
    assert set(svm) <= set(forest)
    assert forest["static"]["chosen_by"] == "out-of-bag accuracy"
    assert svm["static"]["chosen_by"] == "inner cross-validation"
    assert forest["params"]["n_estimators"] == TREES and forest["repeats"] == svm["repeats"] == 2
    assert set(report["active"]) == {"svm", "forest"}
    assert set(report["active"]["svm"]) <= set(report["active"]["forest"])
    assert report["active"]["forest"]["correctness_from"] == "out-of-bag forest outputs"
    assert report["detector_features"] == {"svm": "pooled", "forest": "fmap"}
    for det in ("svm", "forest"):
        assert 0.0 <= report["detectors"][det]["static"]["accuracy"] <= 1.0
        # paired: both detectors' static repeat accuracies come from the same 2 repeats
        assert len(report["detectors"][det]["static"]["repeat_accuracies"]) == 2
    assert report["mode"]["detector"] == "svm"


def test_report_heatmaps_are_out_of_fold_maps_of_the_example_trials(report, rig):
    hm = report["heatmaps"]
    assert hm["detector"] == "forest" and hm["grid_size"] == 7
    assert list(hm["views"]) == report["detectors"]["forest"]["ranking"]
    trials = read_trials(rig["bag"], rig["config"])
    vmax = 0.0
    for view, entries in hm["views"].items():
        assert [e["trial"] for e in entries] == [t.trial_id for t in trials[:3]]
        assert [e["label"] for e in entries] == [t.label for t in trials[:3]]
        for e in entries:
            cells = np.asarray(e["cells"])
            assert cells.shape == (7, 7) and (cells >= 0).all() and cells.max() > 0
            x, y, w, h = e["box"]
            W, H = e["image_size"]
            assert (W, H) == (trials[0].images[view].shape[1], trials[0].images[view].shape[0])
            assert 0 <= x and 0 <= y and x + w <= W and y + h <= H and w == h
            vmax = max(vmax, float(cells.max()))
    assert hm["vmax"] == pytest.approx(vmax, rel=1e-3)
    page = (rig["base"] / "report.html").read_text()
    assert 'id="heatmaps"' in page


def test_evaluate_forest_is_deterministic_and_independent_of_threads(rig):
    loaded = load_dataset(LoadOptions(bags=[rig["bag"]], views=rig["views"], kinds=("fmap",), cache_dir=rig["cache"]))
    ds = loaded.dataset
    splits = make_splits(ds.labels, folds=3, repeats=1, seed=4)
    kw = dict(detector="forest", params={"n_estimators": 4}, seed=4)
    a = evaluate_static(ds.X("fmap"), ds.labels, ds.views, splits, n_jobs=1, **kw)
    b = evaluate_static(ds.X("fmap"), ds.labels, ds.views, splits, n_jobs=2, **kw)
    for r in (a, b):
        r.pop("_heat"), r.pop("_outputs")
    assert a == b
    c = evaluate_static(ds.X("fmap"), ds.labels, ds.views, splits, n_jobs=1, detector="forest",
                        params={"n_estimators": 4, "random_state": 5}, seed=4)
    c.pop("_heat"), c.pop("_outputs")
    assert c["params"]["random_state"] == 5 and a["params"]["random_state"] == 4


def test_active_forest_pairs_the_svm_iov_with_forest_ocvs(rig):
    loaded = load_dataset(LoadOptions(bags=[rig["bag"]], views=rig["views"], kinds=("fmap", "pooled"),
                                      cache_dir=rig["cache"]))
    ds = loaded.dataset
    sel, info = fit_active(ds.X("fmap"), ds.labels, X_iov=ds.X("pooled"), detector="forest",
                           params={"n_estimators": 4}, seed=2)
    assert sel.n_features_in_ == 1280  # the IOV classifier reads pooled CNN features
    assert len(info["forests"]) == len(ds.views)
    for j, forest in enumerate(info["forests"]):
        ref = DiscriminativeForest(n_estimators=4, random_state=2).fit(ds.X("fmap")[:, j], ds.labels)
        np.testing.assert_array_equal(forest.predict_proba(ds.X("fmap")[:, j]), ref.predict_proba(ds.X("fmap")[:, j]))
    assert info["correct"].shape == (ds.n_trials, len(ds.views))


def test_forest_bundle_round_trip_and_runtime(forest_bundle, rig):
    b = Bundle.load(forest_bundle)
    assert b.detector["type"] == "forest" and b.feature_kind == "fmap"
    assert b.detector["params"]["n_estimators"] == TREES
    assert b.selection["iov_features"] == "pooled" and b.active
    model = load_model(b)
    assert model.has_heatmaps and model.detector_type == "forest"
    loaded = load_dataset(LoadOptions(bags=[rig["bag"]], views=rig["views"], kinds=("fmap",), cache_dir=rig["cache"]))
    ds = loaded.dataset
    trials = read_trials(rig["bag"], rig["config"])
    view = model.views[1]
    j = list(ds.views).index(view)
    # the bundle's forest is the one fitted on all trials with the training seed
    ref = DiscriminativeForest(n_estimators=TREES, random_state=0).fit(ds.X("fmap")[:, j], ds.labels)
    for i, t in enumerate(trials[:4]):
        out = model.classify(view, t.images[view])
        p = ref.predict_proba(ds.X("fmap")[i:i + 1, j])[0]
        assert out.outcome == ref.classes_[int(np.argmax(p))]
        assert out.probabilities[out.outcome] == pytest.approx(float(p.max()), abs=1e-4)
        assert out.warning == ""
    cells, seen, box = model.heatmap(view, trials[0].images[view])
    np.testing.assert_allclose(cells, ref.heatmap(ds.X("fmap")[0, j]), atol=1e-3)
    assert seen.shape == trials[0].images[view].shape and box[2] == box[3]
    over = model.heatmap_overlay(view, trials[0].images[view])
    assert over.shape == seen.shape and not np.array_equal(over, seen)


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _rewrite_manifest(d: Path, fn) -> None:
    from viewsel_ros.bundle import MANIFEST

    m = yaml.safe_load((d / MANIFEST).read_text())
    fn(m)
    (d / MANIFEST).write_text(yaml.safe_dump(m, sort_keys=False))


def test_forest_bundle_with_svm_features_is_refused(forest_bundle, tmp_path):
    d = _copy(forest_bundle, tmp_path / "b")
    _rewrite_manifest(d, lambda m: m.update(features="pooled"))
    with pytest.raises(BundleError) as err:
        Bundle.load(d)
    assert "forest detector cannot use 'pooled' features" in str(err.value)


def test_forest_bundle_with_damaged_trees_is_refused(forest_bundle, tmp_path):
    from viewsel_ros.bundle import MANIFEST, WEIGHTS, sha256_bytes_of

    d = _copy(forest_bundle, tmp_path / "b")
    with np.load(d / WEIGHTS, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    view = Bundle.load(forest_bundle).views.names[0]
    arrays[f"detector/{view}/rect"] = arrays[f"detector/{view}/rect"] + 7  # patches off the 7x7 grid
    np.savez(d / WEIGHTS, **arrays)
    _rewrite_manifest(d, lambda m: m["weights"].update(sha256=sha256_bytes_of(d / WEIGHTS)))
    assert (d / MANIFEST).is_file()
    with pytest.raises(BundleError) as err:
        Bundle.load(d)
    assert f"detector/{view}" in str(err.value) and "outside the 7x7 grid" in str(err.value)


@pytest.mark.parametrize("argv, needle", [
    (["--detector", "tree"], "unknown detector 'tree'"),
    (["--trees", "0"], "--trees: must be >= 1"),
])
def test_bad_forest_options_give_one_line_errors(rig, tmp_path, capsys, argv, needle):
    code = main(["evaluate", str(rig["bag"]), "--views", str(rig["views"]), "--report", str(tmp_path / "r.json"),
                 "--cache", str(rig["cache"]), *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and needle in err[-1], err
    assert not (tmp_path / "r.json").exists()


def test_train_all_keeps_the_detector_with_the_better_nested_figure(rig, tmp_path, capsys):
    from viewsel_ros.training import mode_accuracy

    out, rep = tmp_path / "m", tmp_path / "r.json"
    assert main(["train", *_common(rig), "--detector", "all", "--out", str(out), "--report", str(rep)]) == 0
    report = json.loads(rep.read_text())
    scores = {d: mode_accuracy(report, d)[0] for d in ("svm", "forest")}
    kept = "forest" if scores["forest"] > scores["svm"] else "svm"
    b = Bundle.load(out)
    assert b.detector["type"] == kept and b.training["mode"]["detector"] == kept
    reason = b.training["mode"]["detector_reason"]
    assert reason.startswith(f"{kept}: {100 * scores[kept]:.1f} % nested")
    assert f"detector kept: {reason}" in capsys.readouterr().out


# ----------------------------------------------------------------------------- alignment
SCENE_H, SCENE_W, MARGIN = 120, 160, 8


def _scene(rng: np.random.Generator) -> np.ndarray:
    """A fixed textured scene (smooth blobs), larger than the camera frame by MARGIN each side."""
    noise = rng.random((SCENE_H + 2 * MARGIN, SCENE_W + 2 * MARGIN, 3)).astype(np.float32)
    smooth = cv2.GaussianBlur(noise, (0, 0), 4)
    smooth = (smooth - smooth.min()) / (smooth.max() - smooth.min())
    return (40 + 180 * smooth).astype(np.uint8)


def _shifted_bag(path: Path, trials: int = 12, noise_trial: int = 5) -> tuple[ViewsConfig, list[tuple[int, int]]]:
    """Two views of the same scene, each trial's camera shifted by up to ±5 px; success shows a
    white peg in a hole; one image of view_01 is noise (it cannot align)."""
    rng = np.random.default_rng(0)
    config = ViewsConfig.from_dict({"views": [{"name": f"view_{i:02d}", "topic": f"/viewsel/view_{i:02d}/image"}
                                              for i in range(2)]})
    scenes = [_scene(rng) for _ in range(2)]
    shifts = []
    with ContractWriter(path, config) as w:
        for t in range(trials):
            label = "success" if t % 2 == 0 else "failure"
            dx, dy = (int(v) for v in rng.integers(-5, 6, 2))
            shifts.append((dx, dy))
            images = {}
            for v, scene in enumerate(scenes):
                world = scene.copy()
                cx, cy = MARGIN + 80, MARGIN + 60
                cv2.circle(world, (cx, cy), 10, (20, 20, 20), -1)
                if label == "success":
                    cv2.circle(world, (cx, cy), 6, (250, 250, 250), -1)
                img = world[MARGIN + dy:MARGIN + dy + SCENE_H, MARGIN + dx:MARGIN + dx + SCENE_W]
                if v == 1 and t == noise_trial:
                    img = rng.integers(0, 256, img.shape, dtype=np.uint8)
                images[config.names[v]] = np.ascontiguousarray(img)
            w.write_trial(f"t{t:02d}", images, label)
    return config, shifts


def test_train_with_alignment_stores_it_and_reports_every_failure(tmp_path, capsys):
    config, shifts = _shifted_bag(tmp_path / "bag")
    config.save(tmp_path / "views.yaml")
    out = tmp_path / "model"
    report_path = tmp_path / "report.json"
    code = main(["train", str(tmp_path / "bag"), "--views", str(tmp_path / "views.yaml"), "--out", str(out),
                 "--detector", "forest", "--trees", "4", "--folds", "3", "--repeats", "1",
                 "--align", "translation", "--no-cache", "--report", str(report_path)])
    err = capsys.readouterr().err
    assert code == 0, err
    report = json.loads(report_path.read_text())
    al = report["alignment"]["views"]
    assert al["view_00"]["failed"] == [] and al["view_00"]["aligned"] == 12
    assert [f["trial"] for f in al["view_01"]["failed"]] == ["t05"] and al["view_01"]["aligned"] == 11
    assert "t05" in err and "1 failed" in err  # said on the terminal too, with the reason
    # the common crop is what every shift leaves visible: at most the frame minus the largest shifts
    x, y, w, h = al["view_00"]["crop"]
    span_x = max(s[0] for s in shifts) - min(s[0] for s in shifts)
    span_y = max(s[1] for s in shifts) - min(s[1] for s in shifts)
    assert SCENE_W - span_x - 2 <= w <= SCENE_W - span_x + 1 and SCENE_H - span_y - 2 <= h <= SCENE_H - span_y + 1
    b = Bundle.load(out)
    assert set(b.alignments) == {"view_00", "view_01"}
    assert b.training["alignment"]["views"]["view_01"]["failed"][0]["trial"] == "t05"
    # live images are aligned the same way: two shifted shots of one scene give the same crop
    model = load_model(b)
    trials = read_trials(tmp_path / "bag", config)
    ref_trial = next(t for t in trials if t.trial_id == al["view_00"]["reference_trial"])
    seen_ref = model._prepared("view_00", ref_trial.images["view_00"])[1]
    assert seen_ref.shape == (h, w, 3)
    other = next(t for t in trials if t.trial_id != ref_trial.trial_id and t.label == ref_trial.label)
    seen = model._prepared("view_00", other.images["view_00"])[1]
    assert np.abs(seen.astype(int) - seen_ref.astype(int)).mean() < 6  # same pixels up to interpolation
    assert model.classify("view_00", other.images["view_00"]).warning == ""
    # a live image that does not register is classified, and the outcome says so
    noisy = np.random.default_rng(3).integers(0, 256, (SCENE_H, SCENE_W, 3), dtype=np.uint8)
    out_noisy = model.classify("view_01", noisy)
    assert "view_01: the image was not aligned" in out_noisy.warning


def test_alignment_with_roi_is_refused(tmp_path, capsys):
    config, _ = _shifted_bag(tmp_path / "bag", trials=6)
    d = config.to_dict()
    d["views"][0]["roi"] = [0, 0, 64, 64]
    ViewsConfig.from_dict(d).save(tmp_path / "views.yaml")
    code = main(["evaluate", str(tmp_path / "bag"), "--views", str(tmp_path / "views.yaml"), "--report",
                 str(tmp_path / "r.json"), "--align", "translation", "--no-cache"])
    err = capsys.readouterr().err
    assert code == 2 and "views ['view_00'] have a roi" in err and "--align" in err
    with pytest.raises(ConfigError, match="align_trials"):
        load_dataset(LoadOptions(bags=[tmp_path / "bag"], align="translation", align_trials=1))


def test_an_iov_image_that_does_not_align_is_said_in_the_verdict(tmp_path):
    """A forest bundle with an active selector (SVM IOV) whose IOV view has an alignment its live
    image cannot match: the verification goes on, and the verdict says so once."""
    import asyncio

    from viewsel_ros.vision.alignment import ViewAlignment
    from viewsel_ros.runtime.verify import verify

    from forestbundle import make_forest_bundle

    fb = make_forest_bundle(tmp_path / "fb", trials=16, n_estimators=8)
    ds = fb["loaded"].dataset
    sel, _ = fit_active(ds.X("fmap"), ds.labels, X_iov=ds.X("pooled"), detector="forest",
                        params={"n_estimators": 8}, seed=5)
    assert not sel.context_free_, "the drawn rig's occluders make the views' correctness depend on the trial"
    b = Bundle.load(fb["bundle"])
    iov = b.views.names[sel.iov_]
    trials = read_trials(fb["bag"], fb["config"])
    H, W = trials[0].images[iov].shape[:2]
    b.active = sel.to_arrays()
    b.selection.update(mode="active", iov=iov, iov_features="pooled")
    b.alignments = {iov: ViewAlignment(np.full((H, W), 128, np.uint8), (0, 0, W, H)).to_arrays()}
    model = VerifierModel(Bundle.load(b.save(tmp_path / "active_aligned")))
    assert model.iov == iov

    async def acquire(view):
        return trials[0].images[view]

    verdict = asyncio.run(verify(model, acquire, trial="x", mode="active"))
    assert verdict.iov == iov and verdict.outcome in ds.classes
    assert verdict.warning.count(f"{iov}: the image was not aligned to the training reference") == 1, verdict.warning
