"""The verifier node over real DDS: real bundles (trained from a drawn-rig bag), the real ONNX backbone,
real rclpy nodes as peers (test/rigs.py), private contexts, real executors; plus the node as a
subprocess driven from the test process, and the ROS-free verification procedure."""

from __future__ import annotations

import asyncio
import math
import re
import shutil
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter

from viewsel_ros.bundle import Bundle, load_model
from viewsel_ros.cli.main import main as cli_main
from viewsel_ros.errors import BundleError
from viewsel_ros.io.images import decode_compressed, encode_compressed
from viewsel_ros.nodes.verifier import VerifierNode
from viewsel_ros.sim.drawn.rig import DrawnRig, default_views, write_drawn_bag
from viewsel_ros.runtime.verify import OK, STALE, WARN, AcquireFailed, verify

sys.path.insert(0, str(Path(__file__).resolve().parent))
from rigs import (Executive, FixedRigCamera, MovingCamera, RosHarness, Scene, marker_subscriber, node_env,  # noqa: E402
                  values, wait_until)

REPO = Path(__file__).resolve().parents[1]
TRIALS = 24
VIEWS = default_views(n_rings=1, per_ring=4, generic=True)  # 5 views
# a verify answer ends with the trial its verdict is of (`` trial=<id>``); Verdict.message does not
MSG = re.compile(r"^(?P<outcome>success|failure) iov=(?P<iov>-|view_\d\d) ocv=(?P<ocv>view_\d\d) "
                 r"confidence=(?P<c>[01]\.\d{3})(?: trial=(?P<trial>\S+))?$")


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def bundles(tmp_path_factory):
    """The bundle `viewsel train` wrote, as a static one and as an active one (budget 2).

    train stores the active selector in every bundle and records the mode the nested CV figures
    support; whichever it chose here, the two copies fix the mode the tests need (a manifest's
    mode is the user's to change)."""
    base = tmp_path_factory.mktemp("verifier")
    config, _ = write_drawn_bag(base / "bag", trials=TRIALS, seed=3, views=VIEWS)
    config.save(base / "views.yaml")
    trained_dir = base / "model"
    assert cli_main(["train", str(base / "bag"), "--views", str(base / "views.yaml"), "--out", str(trained_dir),
                     "--folds", "3", "--repeats", "1", "--cache", str(base / "cache")]) == 0
    trained = Bundle.load(trained_dir)
    assert trained.selection.get("iov"), "train stores the active selector (IOV) in every bundle"

    def with_mode(name: str, **selection) -> Path:
        d = base / name
        shutil.copytree(trained_dir, d)
        m = yaml.safe_load((d / "manifest.yaml").read_text())
        m["selection"].update(selection)
        (d / "manifest.yaml").write_text(yaml.safe_dump(m, sort_keys=False))
        return d

    static = with_mode("static", mode="static", fallback_budget=1)
    _drop_active_selector(static)  # a static-only bundle (as before issue 3) stays valid
    active = with_mode("active", mode="active+fallback", fallback_budget=2)
    derived = trained.selection["mode"] != "active+fallback"
    assert load_model(active).iov
    return {"static": static, "active": active, "derived_active": derived, "config": config,
            "ranking": list(trained.selection["ranking"])}


def _drop_active_selector(d: Path) -> None:
    from viewsel_ros.bundle import sha256_bytes_of

    with np.load(d / "weights.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if not k.startswith("active/")}
    np.savez(d / "weights.npz", **arrays)
    m = yaml.safe_load((d / "manifest.yaml").read_text())
    for key in ("iov", "iov_features", "fallback_threshold"):
        m["selection"].pop(key, None)
    m["weights"]["sha256"] = sha256_bytes_of(d / "weights.npz")
    (d / "manifest.yaml").write_text(yaml.safe_dump(m, sort_keys=False))


@pytest.fixture(scope="module")
def scenes(bundles):
    """A success and a failure trial (no occluders) that every view of the model judges right,
    raw and after a JPEG round trip (so the verdict's level is known in advance)."""
    model = load_model(bundles["static"])
    rig = DrawnRig(VIEWS, occlusion_rate=0.0, seed=99)
    found: dict[str, dict[str, np.ndarray]] = {}
    for _ in range(60):
        state, images = rig.trial()
        if state.label in found:
            continue
        ok = all(model.classify(v, img).outcome == state.label
                 and model.classify(v, decode_compressed(*encode_compressed(img))).outcome == state.label
                 for v, img in images.items())
        if ok:
            found[state.label] = images
        if len(found) == 2:
            return found
    pytest.fail(f"no clean trials for {sorted(set(['success', 'failure']) - set(found))} in 60 draws")


@contextmanager
def world(bundle_dir: Path, images: dict[str, np.ndarray], *, rig: str = "fixed", params: dict | None = None,
          rig_kw: dict | None = None, verifier_threads: int = 1):
    """The verifier, a fake rig and an executive, spinning; yields (verifier, camera, executive, harness)."""
    views = Bundle.load(bundle_dir).views
    with RosHarness() as h:
        overrides = {"model_dir": str(bundle_dir), "image_timeout_s": 0.5, "pose_timeout_s": 1.0}
        if rig == "moving":
            overrides["camera_topic"] = "camera/image"
        overrides.update(params or {})
        verifier = h.own(VerifierNode(context=h.context,
                                      parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()]))
        scene = Scene(images)
        image_type = overrides.get("image_type", "raw")
        if rig == "moving":
            cam = MovingCamera(views, scene, context=h.context, image_type=image_type, **(rig_kw or {}))
            pubs = [cam.pub]
        else:
            cam = FixedRigCamera(views, scene, context=h.context, image_type=image_type, **(rig_kw or {}))
            pubs = list(cam.pubs.values())
        cam.scene = scene
        ex = Executive(context=h.context)
        h.spin(verifier, threads=verifier_threads)
        h.spin(cam, ex)
        ex.wait_connected(cameras=pubs)
        yield verifier, cam, ex, h
        assert not h.errors, "a spin thread died:\n" + "\n".join(h.errors)


def timed_verdict(ex: Executive, trial: str, timeout: float = 10.0) -> tuple[DiagnosticStatus, float]:
    t = time.monotonic()
    ex.trigger(trial)
    status = ex.wait_verdict(trial, timeout)
    return status, time.monotonic() - t


# ----------------------------------------------------------------------------- fixed rig
def test_fixed_rig_static_verdicts_and_fields(bundles, scenes):
    ranking = bundles["ranking"]
    with world(bundles["static"], scenes["success"]) as (verifier, cam, ex, _):
        t_trigger = verifier.get_clock().now().nanoseconds
        ex.trigger("t_ok", stamp=t_trigger)
        status = ex.wait_verdict("t_ok")
        assert status.level == DiagnosticStatus.OK and status.name == "viewsel/t_ok"
        assert status.message == "success"
        v = values(status)
        for key in ("trial", "outcome", "confidence", "iov", "ocv", "views_used", "latency_ms", "mode"):
            assert key in v, key
        assert v["trial"] == "t_ok" and v["outcome"] == "success" and v["mode"] == "static"
        assert v["iov"] == "" and v["ocv"] == ranking[0] and v["views_used"] == ranking[0]
        assert 0.0 <= float(v["confidence"]) <= 1.0 and float(v["latency_ms"]) > 0
        assert v["ranking"].split(",") == ranking and v["rig"] == "fixed"
        assert int(v[f"stamp_{ranking[0]}"]) >= t_trigger  # an image stamped after the trigger
        # the OCV's pose was announced, in the bundle's frame
        assert ex.wait_for(lambda: len(ex.ocv_poses) >= 1, 2.0)
        pose = ex.ocv_poses[-1]
        assert pose.header.frame_id == "world"
        want = verifier.model.pose(ranking[0]).position
        assert math.dist((pose.pose.position.x, pose.pose.position.y, pose.pose.position.z), want) < 1e-9

        cam.scene.show(scenes["failure"])
        time.sleep(0.15)
        ex.trigger("t_bad")
        status = ex.wait_verdict("t_bad")
        assert status.level == DiagnosticStatus.ERROR and status.message == "failure"
        assert values(status)["outcome"] == "failure"


def test_verify_service_success_flag_and_message_format(bundles, scenes):
    ranking = bundles["ranking"]
    with world(bundles["static"], scenes["success"]) as (_, cam, ex, _h):
        r = ex.call_verify()
        m = MSG.match(r.message)
        assert r.success is True and m, r.message
        assert m["outcome"] == "success" and m["iov"] == "-" and m["ocv"] == ranking[0]
        assert m["trial"] == "verify_0001"  # no task_done before it: a verification of its own
        published = ex.wait_verdict("verify_0001")  # the service's verification is published too
        assert f"confidence={float(values(published)['confidence']):.3f}" in r.message
        cam.scene.show(scenes["failure"])
        time.sleep(0.15)
        r = ex.call_verify()
        m = MSG.match(r.message)
        assert r.success is False and m and m["outcome"] == "failure", r.message


def test_compressed_images_fixed_rig(bundles, scenes):
    with world(bundles["static"], scenes["success"], params={"image_type": "compressed"}) as (_, _c, ex, _h):
        status, _ = timed_verdict(ex, "jpeg")
        assert status.level == DiagnosticStatus.OK, status.message


@pytest.mark.parametrize("fault, needle", [("stall", "stalled"), ("stale", "stale images"),
                                           ("corrupt", "undecodable image")])
def test_fixed_rig_faulty_camera_falls_back_to_next_view(bundles, scenes, fault, needle):
    ranking = bundles["ranking"]
    with world(bundles["static"], scenes["success"]) as (verifier, cam, ex, _):
        assert wait_until(lambda: all(c.count > 0 for c in verifier._cameras.values()), 3.0)
        cam.faults[ranking[0]] = fault
        status, seconds = timed_verdict(ex, f"fault_{fault}")
        v = values(status)
        assert status.level == DiagnosticStatus.OK, status.message
        assert v["ocv"] == ranking[1] and v["views_used"] == ranking[1]
        assert v["faults"].startswith(f"{ranking[0]}: ") and needle in v["faults"], v["faults"]
        assert seconds < 0.5 + 2.0  # image_timeout_s + slack


def test_fixed_rig_every_camera_stalled_is_stale_in_bounded_time(bundles, scenes):
    with world(bundles["static"], scenes["success"]) as (verifier, cam, ex, _):
        assert wait_until(lambda: all(c.count > 0 for c in verifier._cameras.values()), 3.0)
        cam.faults.update({v: "stall" for v in bundles["ranking"]})
        status, seconds = timed_verdict(ex, "dark")
        assert status.level == DiagnosticStatus.STALE
        assert status.message.startswith("no view gave a usable image: ") and status.message.count("stalled") == 5
        assert seconds < 5 * 0.5 + 2.0
        r = ex.call_verify()
        assert r.success is False and r.message.startswith("stale: no view gave a usable image: ")


# ----------------------------------------------------------------------------- moving camera
def test_moving_camera_static_requests_the_best_view(bundles, scenes):
    ranking = bundles["ranking"]
    with world(bundles["static"], scenes["success"], rig="moving") as (verifier, cam, ex, _):
        status, _ = timed_verdict(ex, "m1")
        v = values(status)
        assert status.level == DiagnosticStatus.OK and v["rig"] == "moving", status.message
        assert [r[0] for r in cam.requests] == [ranking[0]]
        view, goal, start, tolerance = cam.requests[0]
        want = verifier.model.pose(ranking[0])
        assert goal.header.frame_id == "world" and tolerance == 0.0
        assert math.dist((goal.pose.position.x, goal.pose.position.y, goal.pose.position.z), want.position) < 1e-9
        q = goal.pose.orientation
        assert np.allclose((q.x, q.y, q.z, q.w), want.orientation)
        assert start.header.frame_id == "" and start.pose.position.x == start.pose.position.y == 0.0
        # the image used was taken after the camera got there
        assert int(v[f"stamp_{ranking[0]}"]) >= cam.answers[0][1]


def test_moving_camera_active_iov_then_ocv_with_settle(bundles, scenes):
    with world(bundles["active"], scenes["success"], rig="moving", params={"settle_s": 0.1}) as (
            verifier, cam, ex, _):
        assert verifier.get_parameter("mode").value == "active"  # the default for a bundle with an IOV
        iov = verifier.model.iov
        status, _ = timed_verdict(ex, "a1")
        v = values(status)
        assert status.level == DiagnosticStatus.OK and v["mode"] == "active", status.message
        ranked = v["ranking"].split(",")
        assert v["iov"] == iov and v["ocv"] == ranked[0]
        requested = [r[0] for r in cam.requests]
        assert requested[0] == iov  # the IOV image first
        assert requested[1:] == [u for u in v["views_used"].split(",") if u != iov]  # the IOV image is reused
        for (view, t_answer, reached), used in zip(cam.answers, requested):
            assert reached and view == used
            if f"stamp_{view}" in v:  # every image used was stamped >= answer + settle_s
                assert int(v[f"stamp_{view}"]) >= t_answer + int(0.1e9)
        assert ex.wait_for(lambda: len(ex.ocv_poses) >= 1, 2.0)


def test_mode_static_overrides_an_active_bundle(bundles, scenes):
    with world(bundles["active"], scenes["success"], rig="moving", params={"mode": "static"}) as (_, cam, ex, _h):
        status, _ = timed_verdict(ex, "s1")
        v = values(status)
        assert v["mode"] == "static" and v["iov"] == ""
        requested = [r[0] for r in cam.requests]  # no IOV request: the views by CV accuracy
        assert requested == v["views_used"].split(",") and requested[0] == bundles["ranking"][0]


def test_pose_service_absent_is_stale_quickly(bundles, scenes):
    with RosHarness() as h:
        views = Bundle.load(bundles["static"]).views
        verifier = h.own(VerifierNode(context=h.context, parameter_overrides=[
            Parameter("model_dir", value=str(bundles["static"])), Parameter("camera_topic", value="camera/image")]))
        cam = MovingCamera(views, Scene(scenes["success"]), context=h.context, serve=False)
        ex = Executive(context=h.context)
        h.spin(verifier)
        h.spin(cam, ex)
        assert wait_until(lambda: ex.trigger_pub.get_subscription_count() > 0 and ex.count_publishers("verdict") > 0, 10)
        time.sleep(0.05)
        status, seconds = timed_verdict(ex, "nobody")
        assert status.level == DiagnosticStatus.STALE
        assert "pose service /request_pose is not available" in status.message
        assert values(status)["faults"].count("not available") == 5  # every view failed, none waited long
        assert seconds < 1.0 + 1.5  # the discovery grace once, not per view
        assert not h.errors


def test_slow_pose_answer_falls_back_then_all_slow_is_stale(bundles, scenes):
    ranking = bundles["ranking"]
    with world(bundles["static"], scenes["success"], rig="moving", params={"pose_timeout_s": 0.4}) as (
            _, cam, ex, _h):
        cam.delay_s[ranking[0]] = 1.5
        status, seconds = timed_verdict(ex, "slow1")
        v = values(status)
        assert status.level == DiagnosticStatus.OK and v["ocv"] == ranking[1], status.message
        assert f"{ranking[0]}: pose service /request_pose did not answer within 0.4 s" in v["faults"]
        assert seconds < 0.4 + 1.5
        cam.delay_s = {"*": 1.5}
        status, seconds = timed_verdict(ex, "slow_all")
        assert status.level == DiagnosticStatus.STALE and status.message.count("did not answer") == 5
        assert seconds < 5 * 0.4 + 2.0


def test_unreachable_view_falls_back_to_next(bundles, scenes):
    ranking = bundles["ranking"]
    with world(bundles["static"], scenes["success"], rig="moving") as (_, cam, ex, _h):
        cam.unreachable.add(ranking[0])
        status, _ = timed_verdict(ex, "far")
        v = values(status)
        assert status.level == DiagnosticStatus.OK and v["ocv"] == ranking[1]
        assert f"{ranking[0]}: unreachable: pose service /request_pose answered an empty plan" in v["faults"]
        assert [r[0] for r in cam.requests] == ranking[:2]


@pytest.mark.parametrize("fault, needle", [("stall", "stalled"), ("stale", "stale images"),
                                           ("corrupt", "undecodable image")])
def test_moving_camera_faults_give_stale_in_bounded_time(bundles, scenes, fault, needle):
    with world(bundles["static"], scenes["success"], rig="moving") as (verifier, cam, ex, _):
        assert wait_until(lambda: all(c.count > 0 for c in verifier._cameras.values()), 3.0)
        cam.camera_fault = fault
        status, seconds = timed_verdict(ex, f"cam_{fault}")
        assert status.level == DiagnosticStatus.STALE
        assert status.message.startswith("no view gave a usable image") and status.message.count(needle) == 5
        assert seconds < 5 * (0.05 + 0.5) + 2.0


# ----------------------------------------------------------------------------- busy, parameters
def test_busy_triggers_queue_one_and_reject_the_rest(bundles, scenes):
    # pair_window_s 0: the verify call below is a trigger of its own (not answered with b3's verdict)
    with world(bundles["static"], scenes["success"], rig="moving", rig_kw={"motion_s": 0.6},
               params={"pair_window_s": 0.0}) as (_, _c, ex, _h):
        for trial in ("b1", "b2", "b3"):
            ex.trigger(trial)
        rejected = ex.wait_verdict("b3", 2.0)
        assert rejected.level == DiagnosticStatus.STALE
        assert rejected.message == "rejected: busy with trial b1 (trial b2 is queued)"
        r = ex.call_verify(5.0)
        assert r.success is False
        assert r.message == "stale: rejected: busy with trial b1 (trial b2 is queued) trial=verify_0001"
        first, second = ex.wait_verdict("b1"), ex.wait_verdict("b2")
        assert first.level == second.level == DiagnosticStatus.OK
        assert "queued_ms" not in values(first) and float(values(second)["queued_ms"]) > 300  # b1's motion
        order = [v.name for v in ex.verdicts]
        assert order.index("viewsel/b1") < order.index("viewsel/b2")
        # idle again: the next trigger runs
        status, _ = timed_verdict(ex, "b4")
        assert status.level == DiagnosticStatus.OK


def test_runtime_parameters_are_validated_and_take_effect(bundles, scenes):
    with world(bundles["static"], scenes["success"]) as (verifier, _c, ex, _h):
        for name, value, needle in [("min_confidence", 1.5, "min_confidence: must be in [0, 1]"),
                                    ("mode", "active", "mode: the bundle has no IOV"),
                                    ("mode", "fast", "mode: must be one of ['active', 'static']"),
                                    ("max_views", 9, "max_views: must be an integer in [0, 5]"),
                                    ("pose_timeout_s", 0.0, "pose_timeout_s: must be a number > 0"),
                                    ("settle_s", "soon", "settle_s: must be a number >= 0"),
                                    ("model_dir", "/elsewhere", "model_dir: cannot change while active")]:
            result = ex.set_parameter(name, value)
            assert result.successful is False and needle in result.reason, (name, result.reason)
        assert verifier.get_parameter("min_confidence").value == 0.0
        assert ex.set_parameter("max_views", 2).successful  # budget 2, threshold 1.0: two views
        status, _ = timed_verdict(ex, "two")
        assert values(status)["views_used"] == ",".join(bundles["ranking"][:2])
        assert ex.set_parameter("min_confidence", 1.0).successful  # no fused confidence reaches 1.0
        status, _ = timed_verdict(ex, "unsure")
        assert status.level == DiagnosticStatus.WARN
        assert re.fullmatch(r"confidence 0\.\d{3} < min_confidence 1\.000 after 2 view\(s\)", status.message)
        r = ex.call_verify()
        assert r.success is False
        assert re.fullmatch(r"abstain: iov=- ocv=view_\d\d confidence=0\.\d{3} \(confidence .*\) trial=\S+", r.message)


@pytest.mark.parametrize("params, needle", [
    ({"mode": "fast"}, "parameter 'mode' = 'fast': must be one of ['active', 'static']"),
    ({"mode": "active"}, "the bundle has no IOV"),
    ({"pose_timeout_s": -1.0}, "parameter 'pose_timeout_s' = -1.0: must be a number > 0"),
    ({"min_confidence": 2}, "parameter 'min_confidence' = 2: must be in [0, 1]"),
    ({"max_views": -1}, "parameter 'max_views' = -1: must be an integer in [0, 5]"),
    ({"image_type": "h264"}, "parameter 'image_type' = 'h264': must be one of ['raw', 'compressed']"),
    ({"camera_reliability": "sometimes"}, "must be one of ['best_effort', 'reliable']"),
    ({"model_dir": ""}, "parameter 'model_dir' is required"),
    ({"camera_topic": "bad topic!"}, "not a valid topic name"),
])
def test_bad_start_parameters_are_refused_with_the_reason(bundles, params, needle):
    with RosHarness() as h:
        overrides = {"model_dir": str(bundles["static"]), **params}
        with pytest.raises(ValueError) as err:
            VerifierNode(context=h.context, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        assert needle in str(err.value)


def test_missing_or_tampered_model_is_refused(bundles, tmp_path):
    with RosHarness() as h:
        with pytest.raises(BundleError, match="model bundle directory not found"):
            VerifierNode(context=h.context, parameter_overrides=[Parameter("model_dir", value=str(tmp_path / "no"))])
        bad = tmp_path / "bad"
        shutil.copytree(bundles["static"], bad)
        (bad / "weights.npz").write_bytes(b"not weights")
        with pytest.raises(BundleError, match="the weights were changed or damaged"):
            VerifierNode(context=h.context, parameter_overrides=[Parameter("model_dir", value=str(bad))])


# ----------------------------------------------------------------------------- markers, diagnostics
def test_markers_are_latched_and_highlight_the_choice(bundles, scenes):
    ranking = bundles["ranking"]
    with world(bundles["active"], scenes["success"], rig="moving") as (verifier, _c, ex, h):
        status, _ = timed_verdict(ex, "mk")
        v = values(status)
        late = h.own(Executive(context=h.context, name="late_viewer"))
        got: list = []
        marker_subscriber(late, got)
        h.spin(late)
        assert wait_until(lambda: got and any(m.ns == "viewsel/chosen" for m in got[-1].markers), 5.0), \
            "a late subscriber got no (highlighted) markers"
        markers = got[-1].markers
        assert markers[0].action == markers[0].DELETEALL
        arrows = {m.id: m for m in markers if m.ns == "viewsel/views"}
        labels = [m.text for m in markers if m.ns == "viewsel/labels"]
        assert len(arrows) == 5 and all(m.type == m.ARROW and m.header.frame_id == "world" for m in arrows.values())
        names = [x.name for x in verifier.views_config.views]
        greens = {names[i]: m.color.g for i, m in arrows.items()}
        assert greens[ranking[0]] >= greens[ranking[-1]]  # greener = higher CV accuracy
        assert any(t.startswith(f"{v['ocv']} ") and "OCV" in t for t in labels)
        assert any(t.startswith(f"{v['iov']} ") and "IOV" in t for t in labels)
        chosen = {m.text for m in markers if m.ns == "viewsel/chosen"}
        assert chosen == {"IOV", "OCV"}


def test_diagnostics_report_health_model_and_latency(bundles, scenes):
    with world(bundles["static"], scenes["success"]) as (_, _c, ex, _h):
        status, _ = timed_verdict(ex, "d1")

        def ours():
            for arr in ex.diagnostics:
                for s in arr.status:
                    if s.name == "viewsel_verifier: verifier" and values(s).get("last_trial") == "d1":
                        return s
            return None
        assert ex.wait_for(ours, 3.0)
        s = ours()
        v = values(s)
        assert s.level == DiagnosticStatus.OK and s.message == "ready"
        assert v["model_dir"] == str(bundles["static"]) and v["verifications"] == "1"
        assert float(v["last_latency_ms"]) == pytest.approx(float(values(status)["latency_ms"]), abs=0.11)


def test_multithreaded_executor_works_too(bundles, scenes):
    with world(bundles["active"], scenes["success"], rig="moving", verifier_threads=2) as (_, _c, ex, _h):
        for i in range(3):
            status, _ = timed_verdict(ex, f"mt{i}")
            assert status.level == DiagnosticStatus.OK, status.message


# ----------------------------------------------------------------------------- as a process
def test_verifier_process_over_dds_and_sigint(bundles, scenes):
    cmd = [sys.executable, "-m", "viewsel_ros.nodes.verifier", "--ros-args",
           "--params-file", str(REPO / "config" / "verifier.yaml"),
           "-p", f"model_dir:={bundles['static']}", "-p", "image_timeout_s:=1.0"]
    proc = subprocess.Popen(cmd, env=node_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        with RosHarness() as h:
            cam = FixedRigCamera(Bundle.load(bundles["static"]).views, Scene(scenes["success"]), context=h.context)
            ex = Executive(context=h.context)
            h.spin(cam, ex)
            ex.wait_connected(timeout=30.0, cameras=list(cam.pubs.values()))
            ex.trigger("proc1")
            status = ex.wait_verdict("proc1", 15.0)
            assert status.level == DiagnosticStatus.OK and status.message == "success"
            r = ex.call_verify()
            assert r.success is True and MSG.match(r.message), r.message
            assert not h.errors
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=15)
        assert proc.returncode == 0, err[-2000:]
        assert "Traceback" not in err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


@pytest.mark.parametrize("case", ["missing model", "bad mode"])
def test_verifier_process_that_cannot_start_exits_1_with_one_line(bundles, tmp_path, case):
    if case == "missing model":
        args, needles = ["-p", f"model_dir:={tmp_path / 'nothing'}"], ["model bundle directory not found", "nothing"]
    else:
        args, needles = ["-p", f"model_dir:={bundles['static']}", "-p", "mode:=fast"], \
            ["parameter 'mode' = 'fast': must be one of ['active', 'static']"]
    proc = subprocess.run([sys.executable, "-m", "viewsel_ros.nodes.verifier", "--ros-args", *args], env=node_env(),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("viewsel_ros: cannot start: ")
    for needle in needles:
        assert needle in lines[0]


# ----------------------------------------------------------------------------- the procedure, ROS-free
def test_verify_procedure_falls_back_once_per_view_and_reports(bundles, scenes):
    model = load_model(bundles["active"])
    ranking = [r.view for r in model.rank_views()]
    iov = model.iov
    broken = {iov, ranking[0]}
    calls: list[str] = []
    choices: list[tuple[str, str]] = []

    async def acquire(view: str) -> np.ndarray:
        calls.append(view)
        if view in broken:
            raise AcquireFailed("camera unplugged")
        return scenes["failure"][view]

    verdict = asyncio.run(verify(model, acquire, trial="x", mode="active", max_views=2, fallback_threshold=1.0,
                                 on_choice=lambda v, role: choices.append((v, role))))
    assert calls.count(iov) == 1 and calls.count(ranking[0]) == 1  # a failed view is not asked again
    assert verdict.mode == "static" and verdict.iov == ""  # no IOV image: ranked statically
    usable = [v for v in ranking if v not in broken]
    assert verdict.views_used == usable[:2] and verdict.ocv == usable[0]
    assert choices[0] == (iov, "iov") and (ranking[0], "ocv") in choices and (usable[0], "ocv") in choices
    assert choices[-1] == (usable[1], "fallback")
    assert verdict.faults[0] == f"{iov}: camera unplugged"
    assert verdict.outcome == "failure" and verdict.level != OK
    assert MSG.match(verdict.message)

    async def nothing(view: str) -> np.ndarray:
        raise AcquireFailed("no camera")

    v = asyncio.run(verify(model, nothing, trial="y", mode="active"))
    assert v.level == STALE and v.message.startswith("stale: no view gave a usable image: ")
    assert v.message.count("no camera") == 5
    v = asyncio.run(verify(model, acquire, trial="z", mode="static", min_confidence=1.0))
    assert v.level == WARN and v.message.startswith("abstain: iov=- ocv=")
    assert v.status_message.startswith("confidence ") and "< min_confidence 1.000" in v.status_message


def test_image_conversion_of_a_live_message_is_exact(bundles):
    """The rclpy Image → RGB path the node uses (array.array data, zero copy for rgb8)."""
    from viewsel_ros.nodes.ros import image_to_rgb, rgb_to_image

    rgb = np.random.default_rng(0).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    msg = rgb_to_image(rgb, 5, "cam")
    out = image_to_rgb(msg)
    assert out.shape == (48, 64, 3) and np.array_equal(out, rgb)
    bgr = rgb_to_image(rgb, 5, "cam", encoding="bgr8")
    assert np.array_equal(image_to_rgb(bgr), rgb)
    assert np.array_equal(cv2.cvtColor(np.asarray(bgr.data, np.uint8).reshape(48, 64, 3), cv2.COLOR_BGR2RGB), rgb)
