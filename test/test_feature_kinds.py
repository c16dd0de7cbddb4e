"""The mid-level feature kinds (stage1 .. stage7, + joins) and the second backbone, end to end: the real
ONNX models, real drawn-rig bags, the real CLI, real bundles and the VerifierModel the verifier runs."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import skimage.data
import yaml

from viewsel_ros.bundle import Bundle, load_model
from viewsel_ros.cli.main import main
from viewsel_ros.errors import BundleError, ConfigError
from viewsel_ros.sim.drawn.rig import DrawnRig, default_views
from viewsel_ros.vision.backbone import BACKBONES, Backbone, get_spec
from viewsel_ros.vision.features import FeatureExtractor, backbone_kinds, feature_dims, kind_parts

from bagfactory import drawn_rig

LITE0, LITE2 = "efficientnet_lite0", "efficientnet_lite2"
TRIALS = 16


@pytest.fixture(scope="module")
def nets() -> dict[str, Backbone]:
    return {name: Backbone(name, threads=2) for name in (LITE0, LITE2)}


@pytest.fixture(scope="module")
def photos() -> list[np.ndarray]:
    return [skimage.data.chelsea(), skimage.data.coffee(), skimage.data.astronaut()]


def _one_line(err: pytest.ExceptionInfo) -> str:
    text = str(err.value)
    assert "\n" not in text and " (fix: " in text, text
    return text


# -- the rule ------------------------------------------------------------------------------------

def test_kinds_and_dimensions_of_each_backbone():
    lite0, lite2 = get_spec(LITE0), get_spec(LITE2)
    assert backbone_kinds(lite0) == ("pooled", "pyramid", "fmap") + tuple(f"stage{i}" for i in range(1, 8))
    d0, d2 = feature_dims(lite0), feature_dims(lite2)
    assert (d0["pooled"], d0["pyramid"], d0["fmap"]) == (1280, 1280 * 14, 1280 * 7 * 7)
    assert (d2["pooled"], d2["pyramid"], d2["fmap"]) == (1280, 1280 * 14, 1280 * 9 * 9)
    assert [d0[s] for s in lite0.stage_names] == list(lite0.stage_channels)
    assert [d2[s] for s in lite2.stage_names] == list(lite2.stage_channels)
    joined = feature_dims(lite2, ["stage5", "stage6", "pooled+stage6", "stage6+pooled", "pyramid+stage7"])
    assert joined == {"stage5": 120, "stage6": 208, "pooled+stage6": 1488, "stage6+pooled": 1488,
                      "pyramid+stage7": 1280 * 14 + 352}
    assert kind_parts("pooled + stage6", lite0) == ("pooled", "stage6")


@pytest.mark.parametrize("kind, needle", [
    ("fisher", "feature kinds: unknown feature kind 'fisher' (backbone 'efficientnet_lite0' gives pooled, pyramid, "
               "fmap, stage1, stage2, stage3, stage4, stage5, stage6, stage7) (fix: use one of"),
    ("stage8", "feature kinds: unknown feature kind 'stage8': backbone 'efficientnet_lite0' has no output 'stage8' "
               "(its stages are stage1, stage2, stage3, stage4, stage5, stage6, stage7)"),
    ("pooled+stage9", "has no output 'stage9'"),
    ("fmap+pooled", "feature kind 'fmap+pooled' joins 'fmap', a map (the forest's input), not a vector "
                    "(fix: join only vector kinds (pooled, pyramid, stage1"),
    ("pooled+stage6+pooled", "feature kind 'pooled+stage6+pooled' names 'pooled' twice (fix: name each part once)"),
    ("pooled+", "feature kind 'pooled+' has an empty part"),
    ("", "a feature kind must be a name, got ''"),
])
def test_bad_kinds_give_one_line(kind, needle):
    with pytest.raises(ConfigError) as err:
        kind_parts(kind, get_spec(LITE0))
    assert needle in _one_line(err)


def test_a_backbone_without_stage_outputs_has_no_stage_kinds():
    bare = dataclasses.replace(get_spec(LITE0), name="bare", stage_names=(), stage_channels=())
    assert backbone_kinds(bare) == ("pooled", "pyramid", "fmap")
    with pytest.raises(ConfigError) as err:
        kind_parts("stage6", bare, "--features")
    assert "--features: unknown feature kind 'stage6': backbone 'bare' has no output 'stage6' " \
           "(it gives no stage outputs)" in _one_line(err)


# -- extraction and cache ----------------------------------------------------------------------------

@pytest.mark.parametrize("name", [LITE0, LITE2])
def test_stage_kinds_are_the_networks_stage_outputs_cold_and_warm(name, nets, photos, tmp_path):
    net = nets[name]
    batch = net.empty_batch(len(photos))
    for i, photo in enumerate(photos):
        net.preprocess_into(photo, batch[i])
    ref = net.run(batch)
    kinds = ("stage5", "stage6", "pooled+stage6", "pooled", "fmap")
    cold_fx = FeatureExtractor(net, kinds=kinds, cache_dir=tmp_path / "cache")
    cold = cold_fx.extract(photos)
    assert cold_fx.forward_images_ == 3 and cold_fx.cache_hits_ == 0
    assert cold_fx.dims == feature_dims(net.spec, kinds)
    for stage in ("stage5", "stage6"):
        np.testing.assert_array_equal(cold[stage], ref[stage])  # the network's own output, copied
    np.testing.assert_allclose(cold["pooled"], ref["pooled"], atol=1e-5)
    np.testing.assert_array_equal(cold["pooled+stage6"], np.concatenate([cold["pooled"], cold["stage6"]], axis=1))
    np.testing.assert_array_equal(cold["fmap"], ref["fmap"].reshape(3, -1))
    # a warm cache gives every kind without CNN work, bit for bit, also kinds the cold run did not ask for
    warm_fx = FeatureExtractor(net, kinds=kinds + ("stage7+stage1",), cache_dir=tmp_path / "cache")
    warm = warm_fx.extract(photos)
    assert warm_fx.forward_images_ == 0 and warm_fx.cache_hits_ == 3
    for kind in kinds:
        np.testing.assert_array_equal(warm[kind], cold[kind])
    np.testing.assert_array_equal(warm["stage7+stage1"], np.concatenate([ref["stage7"], ref["stage1"]], axis=1))
    # the cache keys on the backbone: the two backbones never share an entry directory
    (root,) = (tmp_path / "cache").iterdir()
    assert root.name == f"{name}-{net.sha256[:16]}"


def test_pyramid_l2_in_a_join_normalises_the_pyramid_part_only(nets, photos):
    net = nets[LITE0]
    plain = FeatureExtractor(net, kinds=("pyramid", "stage7")).extract(photos[:2])
    l2 = FeatureExtractor(net, kinds=("pyramid+stage7", "pyramid"), pyramid_l2=True).extract(photos[:2])
    np.testing.assert_array_equal(l2["pyramid+stage7"][:, :1280 * 14], l2["pyramid"])
    np.testing.assert_array_equal(l2["pyramid+stage7"][:, 1280 * 14:], plain["stage7"])
    assert np.linalg.norm(l2["pyramid"][:, :1280], axis=1) == pytest.approx([1.0, 1.0], abs=1e-5)


def test_extractor_refuses_a_kind_the_backbone_lacks(nets):
    with pytest.raises(ConfigError) as err:
        FeatureExtractor(nets[LITE2], kinds=("pooled", "stage8"))
    assert "backbone 'efficientnet_lite2' has no output 'stage8'" in _one_line(err)


# -- through the CLI, the bundle and the VerifierModel -------------------------------------------

@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    return drawn_rig(tmp_path_factory.mktemp("kinds"), trials=TRIALS, seed=5, per_ring=3)


def _err(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize("argv, needle", [
    (["--backbone", "resnet9000"], "viewsel: error: --backbone: unknown backbone 'resnet9000' "
                                   "(fix: use one of: efficientnet_lite0, efficientnet_lite2)"),
    (["--features", "stage8"], "viewsel: error: --features: unknown feature kind 'stage8': backbone "
                               "'efficientnet_lite0' has no output 'stage8'"),
    (["--backbone", LITE2, "--features", "pooled,fmap+stage6"], "viewsel: error: --features: feature kind "
                                                                 "'fmap+stage6' joins 'fmap'"),
    (["--backbone", f"{LITE0},resnet9000"], "viewsel: error: --backbone: unknown backbone 'resnet9000'"),
    (["--backbone", f"{LITE0},{LITE0}"], f"viewsel: error: --backbone: '{LITE0}' is named twice "
                                         "(fix: name each backbone once)"),
    (["--backbone", ","], "viewsel: error: --backbone: no backbone name in ','"),
])
@pytest.mark.parametrize("verb", ["evaluate", "train"])
def test_cli_refuses_bad_backbone_and_kinds_before_any_work(rig, tmp_path, capsys, verb, argv, needle):
    out = ["--report", str(tmp_path / "r.json")] if verb == "evaluate" else ["--out", str(tmp_path / "m")]
    code = main([verb, str(rig["bag"]), "--views", str(rig["views"]), *out, "--cache", str(tmp_path / "c"),
                 *argv])
    assert code == 2
    assert _err(capsys).startswith(needle)
    assert not list(tmp_path.iterdir())  # nothing read into a cache, nothing written


@pytest.fixture(scope="module")
def lite2_bundle(rig):
    out = rig["base"] / "model_lite2"
    code = main(["train", str(rig["bag"]), "--views", str(rig["views"]), "--out", str(out), "--backbone", LITE2,
                 "--features", "pooled+stage6", "--folds", "4", "--repeats", "1", "--cache", str(rig["cache"])])
    assert code == 0
    return out


def test_evaluate_with_the_second_backbone_compares_stage_kinds(rig, tmp_path):
    report = tmp_path / "r.json"
    code = main(["evaluate", str(rig["bag"]), "--views", str(rig["views"]), "--report", str(report),
                 "--backbone", LITE2, "--features", "pooled,stage6,pooled+stage6", "--static-only",
                 "--folds", "4", "--repeats", "1", "--cache", str(rig["cache"])])
    assert code == 0
    r = json.loads(report.read_text())
    assert r["backbone"] == {"name": LITE2, "sha256": BACKBONES[LITE2].sha256}
    assert r["features"] == "pooled"
    assert [c["name"] for c in r["ablation"]["columns"]] == [f"{LITE2}/{k}" for k in ("pooled", "stage6",
                                                                                      "pooled+stage6")]
    assert [c["dim"] for c in r["ablation"]["columns"]] == [1280, 208, 1280 + 208]
    # the cache holds only the second backbone's entries for this rig (one directory per backbone)
    entries = sorted(p.name for p in rig["cache"].iterdir() if p.name != "thumbnails")
    assert entries == [f"{LITE2}-{BACKBONES[LITE2].sha256[:16]}"]


def test_two_backbones_are_the_ablation_on_one_set_of_splits(rig, tmp_path, capsys):
    report, html = tmp_path / "r.json", tmp_path / "r.html"
    code = main(["evaluate", str(rig["bag"]), "--views", str(rig["views"]), "--report", str(report),
                 "--html", str(html), "--backbone", f"{LITE0},{LITE2}", "--features", "pooled,stage6",
                 "--folds", "4", "--repeats", "2", "--cache", str(rig["cache"])])
    assert code == 0
    r = json.loads(report.read_text())
    ab = r["ablation"]
    names = [f"{b}/{k}" for b in (LITE0, LITE2) for k in ("pooled", "stage6")]
    assert [c["name"] for c in ab["columns"]] == names and ab["reference"] == names[0]
    # the rest of the report is about the first combination; every column has its nested active figure
    assert r["backbone"]["name"] == LITE0 and r["features"] == "pooled"
    assert ab["columns"][0]["static"]["accuracy"] == r["detectors"]["svm"]["static"]["accuracy"]
    assert ab["columns"][0]["active"]["accuracy"] == r["active"]["svm"]["accuracy"]
    assert all(c["active"] is not None and "active" in c["difference"] for c in ab["columns"])
    assert sum(ab["auto"]["chosen"].values()) == 4 * 2
    out = capsys.readouterr().out
    assert "[ablation: SVM" in out and f"{LITE2}/stage6" in out and "chosen inside each outer fold" in out
    page = html.read_text()
    table = page.split('id="ablation"')[1].split("</section>")[0]
    assert "<b>stage6</b>" in table and "lite2" in table and "Δ static" in table and "active, nested" in table
    assert "Chosen inside each training fold" in table


def test_train_features_auto_keeps_the_nested_choice_and_says_why(rig, tmp_path, capsys):
    out, report = tmp_path / "model", tmp_path / "r.json"
    code = main(["train", str(rig["bag"]), "--views", str(rig["views"]), "--out", str(out), "--report", str(report),
                 "--backbone", f"{LITE0},{LITE2}", "--features", "auto", "--folds", "4", "--repeats", "1",
                 "--novelty-quantile", "0", "--cache", str(rig["cache"])])
    assert code == 0
    r = json.loads(report.read_text())
    choice = r["features_choice"]
    from viewsel_ros.training import AUTO_FEATURES

    assert choice["candidates"] == [f"{b}/{k}" for b in (LITE0, LITE2) for k in AUTO_FEATURES]
    assert choice["combination"] == r["ablation"]["auto"]["choice"] == f"{choice['backbone']}/{choice['features']}"
    bundle = Bundle.load(out)
    assert bundle.backbone["name"] == choice["backbone"] and bundle.feature_kind == choice["features"]
    assert bundle.training["features_choice"]["reason"] == choice["reason"]
    assert f"features kept: {choice['combination']}" in capsys.readouterr().out


def test_the_bundle_records_the_backbone_and_the_verifier_model_runs_it(lite2_bundle, rig, nets):
    bundle = Bundle.load(lite2_bundle)
    spec = BACKBONES[LITE2]
    assert bundle.backbone["name"] == LITE2 and bundle.backbone["sha256"] == spec.sha256
    assert (bundle.backbone["input_size"], bundle.backbone["resize_short"]) == (260, 292)
    assert bundle.feature_kind == "pooled+stage6"
    model = load_model(bundle)
    assert model.backbone.spec is spec and model.backbone.sha256 == spec.sha256
    assert model.extractor.dims["pooled+stage6"] == 1280 + 208
    fresh = DrawnRig(default_views(n_rings=1, per_ring=3, generic=True), seed=77)
    state, images = fresh.trial("success")
    view = model.rank_views()[0].view
    # the model's features of a live image are those of the second backbone, computed independently
    want = FeatureExtractor(nets[LITE2], kinds=("pooled+stage6",)).extract([images[view]])["pooled+stage6"]
    np.testing.assert_allclose(model.features(view, images[view], kind="pooled+stage6"), want[0], atol=1e-5)
    out = model.classify(view, images[view])
    assert out.outcome in bundle.classes and sum(out.probabilities.values()) == pytest.approx(1.0)


def _edited(src: Path, dst: Path, fn) -> Path:
    shutil.copytree(src, dst)
    m = yaml.safe_load((dst / "manifest.yaml").read_text())
    fn(m)
    (dst / "manifest.yaml").write_text(yaml.safe_dump(m, sort_keys=False))
    return dst


def test_a_bundle_naming_an_unknown_backbone_is_refused(lite2_bundle, tmp_path):
    d = _edited(lite2_bundle, tmp_path / "b", lambda m: m["backbone"].update(name="efficientnet_lite9"))
    with pytest.raises(BundleError) as err:
        Bundle.load(d)
    text = _one_line(err)
    assert f"{d / 'manifest.yaml'}: backbone.name: unknown backbone 'efficientnet_lite9'" in text
    assert "(fix: install the viewsel_ros version the bundle was trained with, or retrain)" in text


def test_a_bundle_naming_a_backbone_that_is_not_installed_is_refused(lite2_bundle, tmp_path, monkeypatch):
    # a registry entry whose file this install lacks (a newer viewsel_ros knows it; this one has no file)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    missing = dataclasses.replace(BACKBONES[LITE2], name="efficientnet_lite4", filename="efficientnet_lite4.onnx")
    monkeypatch.setitem(BACKBONES, "efficientnet_lite4", missing)
    d = _edited(lite2_bundle, tmp_path / "b", lambda m: m["backbone"].update(name="efficientnet_lite4"))
    with pytest.raises(BundleError) as err:
        Bundle.load(d)
    text = _one_line(err)
    assert f"{d / 'manifest.yaml'}: backbone.name: the bundle's backbone 'efficientnet_lite4' is not installed " \
           "here: model file of backbone 'efficientnet_lite4' not found; searched: " in text
    assert "efficientnet_lite4.onnx" in text and "(fix: reinstall viewsel_ros" in text


def test_a_bundle_with_another_checksum_is_refused(lite2_bundle, tmp_path):
    # trained on Lite2, relabelled Lite0: the checksum says which file it was trained on
    d = _edited(lite2_bundle, tmp_path / "b", lambda m: m["backbone"].update(name=LITE0))
    with pytest.raises(BundleError) as err:
        Bundle.load(d)
    text = _one_line(err)
    assert f"backbone.sha256: the bundle was trained on backbone {LITE0} with sha256 " \
           f"{BACKBONES[LITE2].sha256[:16]}…, this install has {BACKBONES[LITE0].sha256[:16]}…" in text
    assert text.endswith("(fix: retrain the bundle with this install's backbone)")


@pytest.mark.parametrize("edit, needle", [
    (lambda m: m.update(features="stage8"), "features: unknown feature kind 'stage8': backbone "
                                           "'efficientnet_lite2' has no output 'stage8'"),
    (lambda m: m.update(features="pooled+stage5"), "detector/"),  # a known kind of another width
    (lambda m: m["backbone"].update(input_size=224), "backbone.input_size: is 224, backbone efficientnet_lite2 "
                                                      "preprocesses with 260"),
])
def test_a_bundle_with_a_kind_or_preprocessing_the_backbone_does_not_give_is_refused(lite2_bundle, tmp_path,
                                                                                     edit, needle):
    d = _edited(lite2_bundle, tmp_path / "b", edit)
    with pytest.raises(BundleError) as err:
        Bundle.load(d)
    assert needle in _one_line(err)


def test_the_forest_reads_the_second_backbones_9x9_map(rig, tmp_path):
    """The forest's grid comes from the backbone: a Lite2 forest bundle holds 9x9 trees and classifies."""
    out = tmp_path / "forest"
    code = main(["train", str(rig["bag"]), "--views", str(rig["views"]), "--out", str(out), "--backbone", LITE2,
                 "--detector", "forest", "--trees", "3", "--static-only", "--novelty-quantile", "0",
                 "--folds", "4", "--repeats", "1", "--cache", str(rig["cache"])])
    assert code == 0
    bundle = Bundle.load(out)
    assert bundle.feature_kind == "fmap" and bundle.backbone["name"] == LITE2
    assert {int(np.asarray(d["grid_size"])) for d in bundle.detectors.values()} == {9}
    model = load_model(bundle)
    state, images = DrawnRig(default_views(n_rings=1, per_ring=3, generic=True), seed=78).trial("failure")
    view = model.rank_views()[0].view
    cells, _, _ = model.heatmap(view, images[view])
    assert cells.shape == (9, 9)
    assert model.classify(view, images[view]).outcome in bundle.classes


def test_the_verifier_node_runs_the_bundles_backbone_and_refuses_a_foreign_one(lite2_bundle, tmp_path):
    """A real verifier node (private rclpy context, in-process executor) configures on the Lite2 bundle
    with the Lite2 session, and fails to configure, with the bundle's one line, on a bundle whose
    backbone is unknown here."""
    import sys

    from rclpy.lifecycle import TransitionCallbackReturn
    from rclpy.parameter import Parameter

    from viewsel_ros.nodes.verifier import VerifierNode

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from rigs import RosHarness

    foreign = _edited(lite2_bundle, tmp_path / "foreign", lambda m: m["backbone"].update(name="efficientnet_b7"))
    with pytest.raises(BundleError) as expected:
        Bundle.load(foreign)
    with RosHarness() as h:
        node = h.own(VerifierNode(context=h.context, parameter_overrides=[
            Parameter("model_dir", value=str(lite2_bundle)), Parameter("autostart", value=False)]))
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert node.model.backbone.spec is BACKBONES[LITE2]
        assert node.model.backbone.sha256 == BACKBONES[LITE2].sha256
        bad = h.own(VerifierNode(context=h.context, parameter_overrides=[
            Parameter("model_dir", value=str(foreign)), Parameter("autostart", value=False)]))
        assert bad.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert bad.model is None
        assert bad.stats["last_transition_error"] == "configure failed: " + expected.value.one_line()
