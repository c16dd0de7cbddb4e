"""Fresh images under real clocks: the verifier's freshness rules, trained sizes and per-view image
types, each over real DDS with a fake camera (test/rigs.py's StampedRig, SimClock) publishing the
offending stamps, sizes or types, against a real bundle trained from a drawn-rig bag."""

from __future__ import annotations

import math
import re
import shutil
import sys
import time
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter

from viewsel_ros.bundle import Bundle, load_model
from viewsel_ros.cli.main import main as cli_main
from viewsel_ros.contract import (COMPRESSED_TYPE, IMAGE_TYPE, OUTCOME_TYPE, TRIGGER_TYPE, ViewsConfig,
                                  topic_image_type)
from viewsel_ros.errors import BundleError, ConfigError
from viewsel_ros.io.bags import ContractWriter
from viewsel_ros.io.bags.storage import typestore
from viewsel_ros.io.images import decode_compressed, encode_compressed
from viewsel_ros.nodes.verifier import VerifierNode
from viewsel_ros.sim.drawn.rig import DrawnRig, DrawnView, default_views, write_drawn_bag

sys.path.insert(0, str(Path(__file__).resolve().parent))
from rigs import Executive, RosHarness, Scene, SimClock, StampedRig, diagnostics_of, values, wait_until  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TRIALS = 24
VIEWS = default_views(n_rings=1, per_ring=4, generic=True)  # 5 views, 320x240
ROI = (40, 30, 240, 200)  # every view crops: an image of another size would not fit it without the resize
CLOCK_WAIT = "waiting for /clock (use_sim_time is true)"
STAMP_ZERO = "stamp 0: the camera does not stamp its images; set stamp_source:=receipt"


def _train(base: Path, bag: Path, views_file: Path) -> Path:
    out = base / "model"
    assert cli_main(["train", str(bag), "--views", str(views_file), "--out", str(out), "--folds", "3",
                     "--repeats", "1", "--static-only", "--cache", str(base / "cache")]) == 0
    return out


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    """A static bundle of the drawn rig's 5 views, each with a roi, trained by `viewsel train`."""
    base = tmp_path_factory.mktemp("freshness")
    config, _ = write_drawn_bag(base / "bag", trials=TRIALS, seed=3, views=VIEWS)
    config = replace(config, views=tuple(replace(v, roi=ROI) for v in config.views))
    config.save(base / "views.yaml")
    return _train(base, base / "bag", base / "views.yaml")


@pytest.fixture(scope="module")
def ranking(bundle):
    return list(Bundle.load(bundle).selection["ranking"])


def _clean_trials(model, rig: DrawnRig, live=lambda view, img: img) -> dict[str, dict[str, np.ndarray]]:
    """A success and a failure trial that every view judges right on the image the camera sends."""
    found: dict[str, dict[str, np.ndarray]] = {}
    for _ in range(80):
        state, images = rig.trial()
        if state.label not in found and all(model.classify(v, live(v, img)).outcome == state.label
                                            for v, img in images.items()):
            found[state.label] = images
        if len(found) == 2:
            return found
    pytest.fail(f"no clean trials for {sorted({'success', 'failure'} - set(found))} in 80 draws")


@pytest.fixture(scope="module")
def scenes(bundle):
    return _clean_trials(load_model(bundle), DrawnRig(VIEWS, occlusion_rate=0.0, seed=99))


@contextmanager
def world(bundle_dir: Path, images: dict[str, np.ndarray], *, params: dict | None = None, sim: bool = False):
    """The verifier (fixed rig), a StampedRig, an executive (and a SimClock), spinning."""
    views = Bundle.load(bundle_dir).views
    with RosHarness() as h:
        overrides = {"model_dir": str(bundle_dir), "image_timeout_s": 0.5, **(params or {})}
        verifier = h.own(VerifierNode(context=h.context,
                                      parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()]))
        cam = StampedRig(views, Scene(images), context=h.context, image_type=overrides.get("image_type", "raw"))
        ex = Executive(context=h.context)
        clock = SimClock(context=h.context) if sim else None
        h.spin(verifier)
        h.spin(cam, ex, *([clock] if clock else []))
        ex.wait_connected(cameras=list(cam.pubs.values()))
        assert wait_until(lambda: all(c.count > 0 for c in verifier._cameras.values()), 3.0)
        yield verifier, cam, ex, clock
        assert not h.errors, "a spin thread died:\n" + "\n".join(h.errors)


def verdict(ex: Executive, trial: str, stamp: int | None = None, timeout: float = 10.0):
    t = time.monotonic()
    ex.trigger(trial, stamp=stamp)
    status = ex.wait_verdict(trial, timeout)
    return status, values(status), time.monotonic() - t


def faults(v: dict[str, str]) -> list[str]:
    """The verdict's faults, one per view (a reason may itself hold "; ")."""
    return re.split(r"; (?=(?:view_\d\d|overview): )", v["faults"]) if v.get("faults") else []


# ----------------------------------------------------------------------------- stamps
@pytest.mark.parametrize("case, stamp, needle", [
    ("zero", lambda now: 0, STAMP_ZERO),
    # a camera on its own clock (seconds since its boot): far behind this node's
    ("own_clock", lambda now: int(time.monotonic() * 1e9),
     "the camera stamps with another clock? sync it with this node's or set stamp_source:=receipt"),
])
def test_camera_that_does_not_stamp_or_has_its_own_clock(bundle, scenes, ranking, case, stamp, needle):
    with world(bundle, scenes["success"]) as (verifier, cam, ex, _):
        for view in cam.pubs:
            cam.stamps[view] = stamp
        time.sleep(0.6)  # the buffers hold only such images
        status, v, seconds = verdict(ex, f"{case}_header")
        assert status.level == DiagnosticStatus.STALE, status.message
        assert len(faults(v)) == 5 and all(needle in f for f in faults(v)), v["faults"]
        assert [f.split(":")[0] for f in faults(v)] == ranking  # every view was tried, in rank order
        if case == "zero":  # refused at the next image, not after image_timeout_s per view
            assert all(f.split(": ", 1)[1].startswith(f"refused the image on /viewsel/{f.split(':')[0]}/image: ")
                       for f in faults(v))
            assert seconds < 5 * 0.5
        assert ex.set_parameter("stamp_source", "receipt").successful
        t_trigger = verifier.get_clock().now().nanoseconds
        status, v, _ = verdict(ex, f"{case}_receipt", stamp=t_trigger)
        assert status.level == DiagnosticStatus.OK and status.message == "success", status.message
        ocv = v["ocv"]
        assert ocv == ranking[0] and "faults" not in v
        assert int(v[f"receipt_{ocv}"]) >= t_trigger  # received after the trigger, whatever its stamp
        if case == "zero":
            assert v[f"stamp_{ocv}"] == "0"


def test_future_stamp_is_refused_and_the_next_view_tried(bundle, scenes, ranking):
    with world(bundle, scenes["success"]) as (_, cam, ex, _c):
        cam.stamps[ranking[0]] = lambda now: now + 5_000_000_000  # a camera clock 5 s ahead
        time.sleep(0.6)
        status, v, _ = verdict(ex, "future")
        assert status.level == DiagnosticStatus.OK and v["ocv"] == ranking[1], status.message
        (fault,) = faults(v)
        assert fault.startswith(f"{ranking[0]}: refused the image on /viewsel/{ranking[0]}/image: stamped 4.9") \
            or fault.startswith(f"{ranking[0]}: refused the image on /viewsel/{ranking[0]}/image: stamped 5.0"), fault
        assert "s in the future (beyond the 0.1 s tolerance): the camera's clock is ahead of this node's" in fault
        # within the tolerance (clock offsets of a few tens of ms) the image counts
        cam.stamps[ranking[0]] = lambda now: now + 40_000_000
        time.sleep(0.6)
        status, v, _ = verdict(ex, "near_future")
        assert status.level == DiagnosticStatus.OK and v["ocv"] == ranking[0] and "faults" not in v, v


def test_too_old_image_is_refused_and_the_next_view_tried(bundle, scenes, ranking):
    with world(bundle, scenes["success"]) as (verifier, cam, ex, _):
        cam.stamps[ranking[0]] = lambda now: now - 5_000_000_000  # 5 s old at arrival
        time.sleep(0.6)
        # the trigger is stamped 10 s ago: the 5 s old images are "after the trigger", but too old
        past = verifier.get_clock().now().nanoseconds - 10_000_000_000
        status, v, _ = verdict(ex, "old", stamp=past)
        assert status.level == DiagnosticStatus.OK and v["ocv"] == ranking[1], status.message
        (fault,) = faults(v)
        assert fault.startswith(f"{ranking[0]}: stale images on /viewsel/{ranking[0]}/image: "), fault
        assert "all older than max_image_age_s 1 s (the newest 5.0" in fault, fault
        # max_image_age_s 0 = no limit: the same image counts
        assert ex.set_parameter("max_image_age_s", 0.0).successful
        past = verifier.get_clock().now().nanoseconds - 10_000_000_000
        status, v, _ = verdict(ex, "old_no_limit", stamp=past)
        assert status.level == DiagnosticStatus.OK and v["ocv"] == ranking[0] and "faults" not in v, v


# ----------------------------------------------------------------------------- sim time
def test_use_sim_time_waits_for_the_clock_and_says_so(bundle, scenes, ranking):
    with world(bundle, scenes["success"], params={"use_sim_time": True}, sim=True) as (verifier, cam, ex, sim):
        for view in cam.pubs:  # the simulator stamps its images with sim time; its /clock is not published yet
            cam.stamps[view] = lambda now: sim.last_ns
        assert verifier.get_clock().now().nanoseconds == 0
        waiting = ex.wait_for(lambda: diagnostics_of(ex, where=lambda s: values(s).get("clock") == CLOCK_WAIT), 3.0)
        assert waiting, "diagnostics did not say the node waits for /clock"
        s = diagnostics_of(ex, where=lambda s: values(s).get("clock") == CLOCK_WAIT)
        assert s.level == DiagnosticStatus.WARN and s.message == CLOCK_WAIT
        # images are buffered (time 0 as "now" would have let them pass): none is used without a clock
        assert all(c.count > 0 for c in verifier._cameras.values())
        status, v, _ = verdict(ex, "no_clock", stamp=0)
        assert status.level == DiagnosticStatus.STALE
        assert status.message == (f"{CLOCK_WAIT}: no /clock message within 0.5 s (start the simulator or its "
                                  "/clock bridge, or set use_sim_time:=false)")
        assert not any(k.startswith("stamp_") for k in v)
        # the clock starts while a verification waits for it: that one succeeds, on sim-time images
        assert ex.set_parameter("image_timeout_s", 3.0).successful
        ex.trigger("late_clock", stamp=0)
        time.sleep(0.4)
        t_clock = sim.last_ns  # the first /clock carries this time or a later one
        sim.start()
        status = ex.wait_verdict("late_clock")
        v = values(status)
        assert status.level == DiagnosticStatus.OK and v["ocv"] == ranking[0], status.message
        stamp = int(v[f"stamp_{ranking[0]}"])
        assert t_clock <= stamp <= sim.last_ns  # stamped after the clock started, in sim time
        assert float(v["wait_ms"]) >= 300  # it waited for the clock rather than take an image at time 0
        after = lambda s: values(s).get("clock") == "sim time" and values(s).get("last_trial") == "late_clock"  # noqa: E731
        assert ex.wait_for(lambda: diagnostics_of(ex, where=after), 3.0)
        s = diagnostics_of(ex, where=after)
        assert s.level == DiagnosticStatus.OK and s.message == "ready"


# ----------------------------------------------------------------------------- sizes
def test_a_live_image_of_another_size_is_resized_as_training_does(bundle, scenes, ranking, tmp_path):
    view = ranking[0]
    manifest = yaml.safe_load((bundle / "manifest.yaml").read_text())
    assert manifest["training"]["image_sizes"] == {v.name: [320, 240] for v in VIEWS}
    model = load_model(bundle)
    with world(bundle, scenes["success"]) as (_, cam, ex, _c):
        for size in ((640, 480), (200, 150)):  # larger; smaller than the roi (which would not fit it)
            cam.sizes[view] = size
            time.sleep(0.6)
            status, v, _ = verdict(ex, f"size_{size[0]}")
            assert status.level in (DiagnosticStatus.OK, DiagnosticStatus.ERROR), status.message
            assert v["ocv"] == view and "faults" not in v
            assert v["warning"] == (f"{view}: image {size[0]}x{size[1]} differs from the trained size 320x240; "
                                    "resized to it, as training does")
            # the verdict is the detector's on the image resized the way training resizes (area / linear)
            live = cam.image(view)
            interp = cv2.INTER_AREA if size[0] > 320 else cv2.INTER_LINEAR
            want = model.classify(view, cv2.resize(live, (320, 240), interpolation=interp))
            assert v["outcome"] == want.outcome
            assert abs(float(v["p_success"]) - want.probabilities["success"]) < 2e-4
        r = ex.call_verify()
        answer, _, trial = r.message.rpartition(" trial=")  # a verify answer ends with its trial's id
        assert trial and answer.endswith(f" warning: {view}: image 200x150 differs from the trained size 320x240; "
                                         "resized to it, as training does"), r.message
    # an older bundle, without training.image_sizes, still loads: no resize and no warning
    old = tmp_path / "old"
    shutil.copytree(bundle, old)
    m = yaml.safe_load((old / "manifest.yaml").read_text())
    del m["training"]["image_sizes"]
    (old / "manifest.yaml").write_text(yaml.safe_dump(m, sort_keys=False))
    legacy = load_model(old)
    assert legacy.trained_sizes == {}
    big = cv2.resize(scenes["success"][view], (640, 480))
    assert legacy.classify(view, big).warning == ""
    # a damaged entry is refused with the field
    m["training"]["image_sizes"] = {view: [320, 0]}
    (old / "manifest.yaml").write_text(yaml.safe_dump(m, sort_keys=False))
    with pytest.raises(BundleError, match=rf"training.image_sizes.{view}: must be \[width, height\]"):
        load_model(old)


# ----------------------------------------------------------------------------- per-view image types
DRAWN_EXAMPLE = [DrawnView("view_00", 0.0, 6.0, math.radians(15)), DrawnView("view_01", math.pi / 2, 6.0,
                 math.radians(15)), DrawnView("overview", 0.3, 1.2, math.radians(30))]


@pytest.fixture(scope="module")
def example_bundle(tmp_path_factory):
    """A bundle trained on a bag recorded from the rig of config/views.example.yaml as it is: view_00
    raw, view_01 and overview compressed (JPEG CompressedImage topics), with that views file."""
    base = tmp_path_factory.mktemp("example_rig")
    views_file = REPO / "config" / "views.example.yaml"
    config = ViewsConfig.load(views_file)
    assert [v.image_type() for v in config.views] == [IMAGE_TYPE, COMPRESSED_TYPE, COMPRESSED_TYPE]
    rig = DrawnRig(DRAWN_EXAMPLE, occlusion_rate=0.0, seed=5)
    labels = ["success", "failure"] * (TRIALS // 2)
    rig.rng.shuffle(labels)
    with ContractWriter(base / "bag", config) as w:
        for i, label in enumerate(labels):
            _, images = rig.trial(label)
            t = w.next_stamp_ns
            w.write(config.trigger_topic, TRIGGER_TYPE, w.header(t, f"trial_{i:04d}"), t)
            for k, v in enumerate(config.views, start=1):
                fmt = "jpeg" if v.image_type() == COMPRESSED_TYPE else "rgb8"
                w.write(v.topic, v.image_type(), w.image_message(images[v.name], t + k * 1_000_000, fmt),
                        t + k * 1_000_000)
            w.write(config.outcome_topic, OUTCOME_TYPE, typestore().types[OUTCOME_TYPE](data=label), t + 4_000_000)
    return _train(base, base / "bag", views_file)


def test_the_example_views_file_runs_as_a_mixed_raw_and_compressed_fixed_rig(example_bundle):
    model = load_model(example_bundle)
    jpeg = {"view_01", "overview"}
    scenes = _clean_trials(model, DrawnRig(DRAWN_EXAMPLE, occlusion_rate=0.0, seed=77),
                           live=lambda v, img: decode_compressed(*encode_compressed(img)) if v in jpeg else img)
    with world(example_bundle, scenes["success"], params={"max_views": 3}) as (verifier, cam, ex, _):
        # each view subscribed with its own type: the field (view_01), the topic's name (overview), image_type
        assert {c.topic: c.msg_type.__name__ for c in verifier._cameras.values()} == {
            "/viewsel/view_00/image": "Image", "/viewsel/view_01/image": "CompressedImage",
            "/camera/overview/image_raw/compressed": "CompressedImage"}
        status, v, _ = verdict(ex, "mixed_ok")
        assert status.level == DiagnosticStatus.OK and status.message == "success", v
        assert sorted(v["views_used"].split(",")) == ["overview", "view_00", "view_01"] and "faults" not in v
        cam.scene.show(scenes["failure"])
        time.sleep(0.3)
        status, v, _ = verdict(ex, "mixed_bad")
        assert status.level == DiagnosticStatus.ERROR and status.message == "failure", v
        assert ex.wait_for(lambda: diagnostics_of(ex), 3.0)
        d = values(diagnostics_of(ex))
        assert d["image_type /camera/overview/image_raw/compressed"] == COMPRESSED_TYPE
        assert d["image_type /viewsel/view_00/image"] == IMAGE_TYPE


def test_a_type_mismatch_says_which_rule_chose_the_type(example_bundle):
    """image_type:=compressed makes view_00 (which says nothing) a CompressedImage subscriber; its raw
    camera then never matches, and the reason names the rule and the fix."""
    rig = DrawnRig(DRAWN_EXAMPLE, occlusion_rate=0.0, seed=1)
    _, images = rig.trial("success")
    # the camera in a context of its own: DDS refuses two types on one topic within one participant
    with RosHarness() as h, RosHarness() as camera_side:
        verifier = h.own(VerifierNode(context=h.context, parameter_overrides=[
            Parameter("model_dir", value=str(example_bundle)), Parameter("image_type", value="compressed"),
            Parameter("image_timeout_s", value=0.5), Parameter("max_views", value=3)]))
        cam = StampedRig(Bundle.load(example_bundle).views, Scene(images), context=camera_side.context)  # view_00 raw
        ex = Executive(context=h.context)
        h.spin(verifier)
        h.spin(ex)
        camera_side.spin(cam)
        ex.wait_connected()
        assert wait_until(lambda: verifier.count_publishers("/viewsel/view_00/image") > 0, 3.0)
        status, v, _ = verdict(ex, "mismatch")
        (fault,) = [f for f in faults(v) if f.startswith("view_00:")]
        assert ("the publisher sends sensor_msgs/msg/Image, image_type wants sensor_msgs/msg/CompressedImage "
                "(set the view's compressed field in the views file, or image_type)") in fault, fault
        assert status.level != DiagnosticStatus.STALE and "view_00" not in v["views_used"].split(",")


# ----------------------------------------------------------------------------- bad values
@pytest.mark.parametrize("params, needle", [
    ({"stamp_source": "camera"}, "parameter 'stamp_source' = 'camera': must be one of ['header', 'receipt']"),
    ({"max_image_age_s": -1.0}, "parameter 'max_image_age_s' = -1.0: must be a number >= 0"),
    ({"max_image_age_s": "old"}, "parameter 'max_image_age_s' = 'old': must be a number >= 0"),
])
def test_bad_freshness_parameters_are_refused_with_the_reason(bundle, params, needle):
    with RosHarness() as h:
        with pytest.raises(ValueError) as err:
            VerifierNode(context=h.context, parameter_overrides=[
                Parameter(k, value=v) for k, v in {"model_dir": str(bundle), **params}.items()])
        assert needle in str(err.value)


def test_bad_freshness_parameters_at_runtime_are_refused(bundle, scenes):
    with world(bundle, scenes["success"]) as (verifier, _c, ex, _):
        for name, value, needle in [("stamp_source", "both", "stamp_source: must be one of ['header', 'receipt']"),
                                    ("max_image_age_s", -0.5, "max_image_age_s: must be a number >= 0")]:
            result = ex.set_parameter(name, value)
            assert result.successful is False and needle in result.reason, (name, result.reason)
        assert verifier.get_parameter("stamp_source").value == "header"
        assert verifier.get_parameter("max_image_age_s").value == 1.0


@pytest.mark.parametrize("entry, needle", [
    ({"compressed": "yes"}, "views[0].compressed: must be true or false, got 'yes'"),
    ({"compressed": 1}, "views[0].compressed: must be true or false, got 1"),
    ({"transport": "compressed"}, "unknown key(s) ['transport'] (fix: use name, topic, pose, generic, roi, compressed)"),
])
def test_bad_compressed_field_in_a_views_file_is_refused(tmp_path, entry, needle):
    path = tmp_path / "views.yaml"
    path.write_text(yaml.safe_dump({"views": [{"name": "a", "topic": "/cam/a/image", **entry}]}))
    with pytest.raises(ConfigError) as err:
        ViewsConfig.load(path)
    assert needle in str(err.value) and str(path) in str(err.value)


def test_image_type_rules_and_round_trip(tmp_path):
    assert topic_image_type("/cam/image_raw") == IMAGE_TYPE
    assert topic_image_type("/cam/image_raw", default=COMPRESSED_TYPE) == COMPRESSED_TYPE
    assert topic_image_type("/cam/image_raw/compressed") == COMPRESSED_TYPE
    assert topic_image_type("/cam/image_raw/compressed", compressed=False) == IMAGE_TYPE  # the field wins
    assert topic_image_type("/cam/image_raw", compressed=True) == COMPRESSED_TYPE
    cfg = ViewsConfig.from_dict({"views": [{"name": "a", "topic": "/a", "compressed": False},
                                           {"name": "b", "topic": "/b"}]})
    cfg.save(tmp_path / "v.yaml")
    again = ViewsConfig.load(tmp_path / "v.yaml")
    assert again == cfg and again.view("a").compressed is False and again.view("b").compressed is None
    assert "compressed" not in again.to_dict()["views"][1]  # not said: not written (older files stay as they were)
