"""The sim rig node (MuJoCo live rig), in process over real DDS: private Contexts, real executors, real
scenes rendered offscreen, the real verifier with a bundle trained from a generated bag; plus the node as
a subprocess.

Skips with the reason when MuJoCo cannot be imported or cannot render offscreen here.
"""

from __future__ import annotations

import math
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseArray
from nav_msgs.srv import GetPlan
from rclpy.parameter import Parameter
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger

from viewsel_ros.contract import Pose
from viewsel_ros.nodes.ros import pose_distance
from viewsel_ros.nodes.ros import EVENT_QOS, LATCHED_QOS, camera_qos, image_to_rgb, stamp_ns
from viewsel_ros.sim import geometry as geo
from viewsel_ros.sim import scene as mr

sys.path.insert(0, str(Path(__file__).resolve().parent))
from rigs import Executive, node_env, values, wait_for_output, wait_until  # noqa: E402
from rigs import RosHarness as SharedHarness  # noqa: E402
from test_replay_rig import Peer, RosHarness, goal_request, next_trial, params, ros  # noqa: E402,F401

REPO = Path(__file__).resolve().parents[1]
CAMERA = "/camera/image"

pytestmark = pytest.mark.skipif(mr.mujoco is None, reason=f"MuJoCo cannot be imported ({mr.MUJOCO_IMPORT_ERROR}); "
                                "pip install -r requirements/sim.txt")


@pytest.fixture(scope="module", autouse=True)
def _needs_gl(gl) -> None:
    """Every test here renders (``gl`` in conftest skips where MuJoCo cannot)."""


@pytest.fixture(scope="module")
def reference():
    """Second scene instances (same seeds) rendering directly: ``reference(scene, seed)``."""
    from viewsel_ros.sim.scenes import make_scene

    made: dict[tuple[str, int], Any] = {}

    def get(name: str, seed: int = 1) -> Any:
        if (name, seed) not in made:
            made[(name, seed)] = make_scene(name, seed=seed)
        return made[(name, seed)]

    yield get
    for scene in made.values():
        scene.close()


def sim_rig(ros: Any, **kw: Any) -> Any:
    from viewsel_ros.nodes.sim_rig import SimRigNode

    kw.setdefault("balance", False)  # trial i = the reference scene's run_trial(i) (no steering)
    return ros.spin(SimRigNode(context=ros.context, parameter_overrides=params(**kw)))


def frames(peer: Peer, after_ns: int = 0, topic: str = CAMERA) -> list[Any]:
    return [r for r in peer.on(topic) if stamp_ns(r.msg.header.stamp) > after_ns]


def first_frame_after(peer: Peer, t_ns: int, topic: str = CAMERA, timeout: float = 5.0) -> Any:
    peer.wait_for(lambda: frames(peer, t_ns, topic), timeout, f"an image stamped after {t_ns}")
    return frames(peer, t_ns, topic)[0].msg


def rgb(msg: Any) -> np.ndarray:
    return np.array(image_to_rgb(msg))


def plan(peer: Peer, pose: Pose, frame: str = "world") -> GetPlan.Response:
    return peer.call(GetPlan, "request_pose", goal_request(pose, frame))


def same(a: Pose, b: Pose) -> bool:
    return max(pose_distance(a, b)) < 1e-6


def mean_abs(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16)).mean())


# =========================================================================== the pose service
# arbitrary poses, no stored view: a low one beside the leg, a high one behind the car's left side
ANY_POSE = {"insertion": geo.look_at_pose((0.13, -0.21, 0.07), (0.0, 0.0, 0.02)),
            "two_sided": geo.look_at_pose((-0.35, 0.9, 0.55), (0.0, 0.15, 0.2))}


@pytest.mark.parametrize("scene", ["insertion", "two_sided"])
def test_pose_service_moves_the_camera_to_any_pose_and_publishes_its_render(ros, reference, scene):
    rig = sim_rig(ros, scene=scene, noise=False, rate_hz=20.0)
    peer = Peer.create(ros)
    peer.listen(Image, CAMERA, camera_qos())
    peer.wait_publishers(CAMERA)
    ok, fields, _ = next_trial(peer, "run_trial")
    assert ok and fields == {"trial": "sim_0000", "truth": fields["truth"], "index": "0"}
    ref = reference(scene)
    state = ref.run_trial(0)
    assert fields["truth"] == state.label
    home = next(v for v in ref.views if v.generic)
    first = first_frame_after(peer, 0)
    assert first.header.frame_id == home.name and first.encoding == "rgb8" and (first.width, first.height) == (320, 240)
    home_img = ref.render(home.pose, noise=False)
    assert mean_abs(rgb(first), home_img) < 0.5, "the first frame is the home (generic) view of the trial"

    goal = ANY_POSE[scene]
    assert all(math.dist(goal.position, v.pose.position) > 0.05 for v in ref.views), "not a stored view"
    renders = rig.renders
    resp = plan(peer, goal)
    assert len(resp.plan.poses) == 1 and resp.plan.header.frame_id == "world"
    got = resp.plan.poses[0]
    assert got.header.frame_id == "world"
    assert math.dist((got.pose.position.x, got.pose.position.y, got.pose.position.z), goal.position) < 1e-9
    assert rig.renders == renders + 1
    t_answer = stamp_ns(resp.plan.header.stamp)
    # the new frame was on the topic before the answer went out, and everything after it shows the new pose
    peer.wait_for(lambda: len(frames(peer, t_answer)) >= 2, what="frames after the answer")
    new = [r.msg for r in peer.on(CAMERA) if r.msg.header.frame_id == "camera"]
    assert new and stamp_ns(new[0].header.stamp) <= t_answer
    after = frames(peer, t_answer)
    assert all(r.msg.header.frame_id == "camera" for r in after)
    want = ref.render(goal, noise=False)
    for r in after[:2]:
        assert mean_abs(rgb(r.msg), want) < 0.5, "the published frame is a render of the requested pose"
    assert mean_abs(want, home_img) > 10, "the requested pose shows something else than the home view"
    assert rig.renders == renders + 1, "re-stamped, not re-rendered, while the camera stays"

    # a stored view's nominal pose: frame_id is the view's name
    view = ref.views[3]
    resp = plan(peer, view.pose)
    assert len(resp.plan.poses) == 1
    msg = first_frame_after(peer, stamp_ns(resp.plan.header.stamp))
    assert msg.header.frame_id == view.name
    assert mean_abs(rgb(msg), ref.render(view.pose, noise=False)) < 0.5


def test_unreachable_poses_get_empty_plans_and_the_camera_stays(ros):
    rig = sim_rig(ros, scene="insertion", rate_hz=20.0)
    peer = Peer.create(ros)
    peer.listen(Image, CAMERA, camera_qos())
    peer.wait_publishers(CAMERA)
    # before the first trial: a valid request moves the camera, nothing is published yet
    goal = ANY_POSE["insertion"]
    assert len(plan(peer, goal).plan.poses) == 1
    assert same(rig.camera_pose, goal) and rig.renders == 0
    time.sleep(0.2)
    assert not peer.on(CAMERA), "no images before the first trial"
    assert next_trial(peer, "run_trial")[0]
    first_frame_after(peer, 0)
    renders = rig.renders
    nan = float("nan")
    cases = {
        "nan position": (Pose((nan, 0.0, 0.3), goal.orientation), "world", "non-finite"),
        "inf orientation": (Pose(goal.position, (0.0, 0.0, math.inf, 1.0)), "world", "non-finite"),
        "non-unit quaternion": (Pose(goal.position, (0.0, 0.0, 0.0, 2.0)), "world", "not a unit quaternion"),
        "zero quaternion": (Pose(goal.position, (0.0, 0.0, 0.0, 0.0)), "world", "not a unit quaternion"),
        "another frame": (goal, "map", "frame 'map'"),
        "far away": (Pose((3.0, 3.0, 1.0), goal.orientation), "world", "outside the workspace"),
        "inside the table top": (Pose((0.2, 0.2, -0.02), goal.orientation), "world", "plate"),
        "inside the leg": (Pose((0.0, 0.0, 0.2), goal.orientation), "world", "leg"),
        "under the floor": (Pose((0.8, 0.8, -0.2), goal.orientation), "world", "floor"),
    }
    for name, (pose, frame, needle) in cases.items():
        resp = plan(peer, pose, frame)
        assert len(resp.plan.poses) == 0, name
        assert resp.plan.header.frame_id == "world" and stamp_ns(resp.plan.header.stamp) > 0
        assert same(rig.camera_pose, goal), f"{name}: the camera must stay"
        assert needle in _last_reason(rig, pose, frame), name
    assert rig.renders == renders and rig.unreachable == len(cases)
    time.sleep(0.15)
    assert {r.msg.header.frame_id for r in frames(peer, 0)} == {"camera"}
    # the workspace radius and clearance are runtime parameters
    with rig.scene.lock:  # 6 mm in front of a face of the leg, wherever the trial left it
        leg = mr.mujoco.mj_name2id(rig.scene.model, mr.mujoco.mjtObj.mjOBJ_GEOM, "leg")
        centre, axes = rig.scene.data.geom_xpos[leg].copy(), rig.scene.data.geom_xmat[leg].reshape(3, 3).copy()
    eye = centre + axes @ np.array([0.0, -0.026, 0.0])
    near = geo.look_at_pose(eye, eye + axes @ np.array([0.0, -1.0, 0.0]))
    assert "within 0.01 m of leg" in rig.pose_problem(near)  # closer than the 1 cm clearance
    assert len(plan(peer, near).plan.poses) == 0
    assert rig.set_parameters(params(min_clearance_m=0.0))[0].successful
    assert len(plan(peer, near).plan.poses) == 1 and same(rig.camera_pose, near)
    assert rig.set_parameters(params(workspace_radius_m=0.1))[0].successful
    assert "outside the workspace (radius 0.100 m)" in rig.pose_problem(goal)
    assert len(plan(peer, goal).plan.poses) == 0
    assert rig.set_parameters(params(workspace_radius_m=0))[0].successful  # 0 = automatic (an integer is fine)
    assert rig.workspace_radius == pytest.approx(1.25 * max(math.dist(v.position, (0, 0, 0)) for v in rig.views))
    assert len(plan(peer, goal).plan.poses) == 1


def _last_reason(rig: Any, pose: Pose, frame: str) -> str:
    """The reason the rig gives for ``pose`` (the same checks the service runs)."""
    from viewsel_ros.nodes.ros import pose_stamped
    from viewsel_ros.nodes.sim_rig import goal_problem

    goal = pose_stamped(pose, frame, 0)
    checked, reason = goal_problem(goal)
    return reason or rig.pose_problem(checked)


def test_move_delay_keeps_the_old_frame_until_the_answer(ros):
    rig = sim_rig(ros, scene="insertion", rate_hz=50.0, move_delay_s=0.4, noise=False)
    peer = Peer.create(ros)
    peer.listen(Image, CAMERA, camera_qos())
    peer.wait_publishers(CAMERA)
    assert next_trial(peer, "next_trial")[0]  # the replay rig's name works too
    first_frame_after(peer, 0)
    t0 = time.monotonic()
    resp = plan(peer, ANY_POSE["insertion"])
    took = time.monotonic() - t0
    assert len(resp.plan.poses) == 1 and 0.38 <= took < 2.0, took
    t_answer = stamp_ns(resp.plan.header.stamp)
    first_frame_after(peer, t_answer)
    during = [r.msg.header.frame_id for r in peer.on(CAMERA) if stamp_ns(r.msg.header.stamp) < t_answer - int(0.1e9)]
    assert during and set(during[-10:]) == {"view_20"}, "while moving, the old frame is published"
    assert {r.msg.header.frame_id for r in frames(peer, t_answer)} == {"camera"}
    assert rig.set_parameters(params(move_delay_s=0.0))[0].successful
    t0 = time.monotonic()
    assert len(plan(peer, rig.views[0].pose).plan.poses) == 1
    assert time.monotonic() - t0 < 0.3


# =========================================================================== trials
def test_run_trial_publishes_trigger_outcome_and_physics_truth(ros, reference):
    from viewsel_ros.sim.insertion import DEPTH_OK, TILT_OK_DEG, classify

    rig = sim_rig(ros, scene="insertion", seed=3, noise=False, rate_hz=20.0)
    peer = Peer.create(ros)
    peer.listen(Image, CAMERA, camera_qos())
    peer.listen(Header, "/task_done")
    peer.listen(String, "/outcome")
    peer.listen(DiagnosticStatus, "/truth")
    for t in (CAMERA, "/task_done", "/outcome", "/truth"):
        peer.wait_publishers(t)
    ref = reference("insertion", 3)
    view = ref.views[1]
    assert len(plan(peer, view.pose).plan.poses) == 1  # before any trial: the camera goes there
    labels = []
    for i in range(4):
        ok, fields, message = next_trial(peer, "run_trial")
        state = ref.run_trial(i)  # the same trial of the same seed, in another scene instance
        assert ok and fields == {"trial": f"sim_{i:04d}", "truth": state.label, "index": str(i)}, message
        peer.wait_for(lambda: len(peer.on("/truth")) == i + 1, what="truth")
        trig = peer.on("/task_done")[-1].msg
        assert trig.frame_id == f"sim_{i:04d}"
        assert peer.on("/outcome")[-1].msg.data == state.label
        truth = peer.on("/truth")[-1].msg
        v = values(truth)
        assert truth.name == f"viewsel_sim/sim_{i:04d}" and truth.message == state.label
        assert truth.level == (DiagnosticStatus.OK if state.label == "success" else DiagnosticStatus.ERROR)
        assert v["trial"] == f"sim_{i:04d}" and v["index"] == str(i) and v["scene"] == "insertion" and v["seed"] == "3"
        assert v["label"] == state.label and float(v["depth_mm"]) == pytest.approx(state.depth_mm, abs=1e-3)
        tip = [float(c) / 1000 for c in v["tip_mm"].strip("[]").split(",")]
        # the label follows from the simulated final state
        assert classify(float(v["depth_mm"]) / 1000, float(v["tilt_deg"]), (tip[0], tip[1])) == v["label"]
        if v["label"] == "success":
            assert float(v["depth_mm"]) >= 1000 * DEPTH_OK and float(v["tilt_deg"]) <= TILT_OK_DEG
        assert v["occluded"] == ",".join(state.occluded) and float(v["physics_ms"]) > 0
        # every frame stamped after the trigger is the new trial's
        msg = first_frame_after(peer, stamp_ns(trig.stamp))
        assert msg.header.frame_id == view.name
        assert mean_abs(rgb(msg), ref.render(view.pose, noise=False)) < 0.5
        labels.append(state.label)
    assert rig.trials_run == 4 and rig.trial_id == "sim_0003" and rig.truth == labels[-1]
    r_task, r_out = peer.on("/task_done"), peer.on("/outcome")
    assert all(a.t_ns <= b.t_ns for a, b in zip(r_task, r_out)), "the trigger goes out before the outcome"


def test_concurrent_trials_and_pose_requests_in_a_multithreaded_executor(reference):
    import threading

    from viewsel_ros.nodes.sim_rig import SimRigNode

    ref = reference("insertion")
    poses = [ANY_POSE["insertion"], ref.views[2].pose, ref.views[12].pose, ref.views[7].pose]
    with SharedHarness() as h:
        rig = SimRigNode(context=h.context, parameter_overrides=params(noise=False, rate_hz=30.0, balance=False))
        h.spin(rig, threads=3)  # trials, pose requests and publishing in different threads
        trials, mover = Peer.create(h, "trials"), Peer.create(h, "mover")
        mover.listen(Image, CAMERA, camera_qos())
        answers: list[int] = []
        errors: list[BaseException] = []

        def run(fn: Any) -> threading.Thread:
            def body() -> None:
                try:
                    fn()
                except BaseException as exc:  # noqa: BLE001 - reported below
                    errors.append(exc)
            th = threading.Thread(target=body)
            th.start()
            return th

        workers = [run(lambda: [next_trial(trials, "run_trial") for _ in range(4)]),
                   run(lambda: [answers.append(len(plan(mover, p).plan.poses)) for p in poses])]
        for th in workers:
            th.join(timeout=20)
        assert not errors and answers == [1, 1, 1, 1], (errors, answers)
        assert rig.trials_run == 4 and same(rig.camera_pose, poses[-1])
        msg = first_frame_after(mover, stamp_ns(rig.get_clock().now().to_msg()))
        ref.run_trial(3)
        assert mean_abs(rgb(msg), ref.render(poses[-1], noise=False)) < 0.5, "the last trial, from the last pose"
        assert not h.errors, "a spin thread died:\n" + "\n".join(h.errors)


def test_images_at_rate_with_fresh_stamps_rendered_only_when_needed(ros):
    rig = sim_rig(ros, scene="two_sided", rate_hz=20.0, image_type="compressed")
    peer = Peer.create(ros)
    peer.listen(CompressedImage, CAMERA, camera_qos())
    peer.wait_publishers(CAMERA)
    assert next_trial(peer, "run_trial")[0]
    first_frame_after(peer, 0)
    renders = rig.renders
    t0 = time.time_ns()
    time.sleep(1.0)
    got = [r for r in peer.on(CAMERA) if r.t_ns >= t0]
    assert 14 <= len(got) <= 26, f"{len(got)} images in 1 s at 20 Hz"
    stamps = [stamp_ns(r.msg.header.stamp) for r in got]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps), "a fresh stamp per publication"
    assert all(abs(r.t_ns - s) < 0.2e9 for r, s in zip(got, stamps)), "stamps are 'now'"
    assert got[-1].msg.format.startswith("rgb8; jpeg")
    assert rig.renders == renders, "an idle camera is re-stamped, not re-rendered"
    assert rig.set_parameters(params(rate_hz=5))[0].successful
    time.sleep(0.3)
    t0 = time.time_ns()
    time.sleep(1.0)
    n = len([r for r in peer.on(CAMERA) if r.t_ns >= t0])
    assert 3 <= n <= 7, f"{n} images in 1 s at 5 Hz"


def test_start_topic_and_autoplay_run_trials(ros):
    rig = sim_rig(ros, scene="two_sided", start_topic="task_start", trial_prefix="live")
    peer = Peer.create(ros)
    peer.listen(Header, "/task_done")
    peer.listen(PoseArray, "/standard_views", LATCHED_QOS)  # a late joiner gets the latched views
    peer.wait_publishers("/task_done")
    pub = peer.node.create_publisher(Header, "task_start", 10)
    peer.wait_for(lambda: pub.get_subscription_count() > 0, what="the rig's start subscription")
    pub.publish(Header(frame_id="exec_07"))
    pub.publish(Header())
    peer.wait_for(lambda: len(peer.on("/task_done")) == 2, what="two triggers")
    assert [r.msg.frame_id for r in peer.on("/task_done")] == ["exec_07", "live_0001"]
    peer.wait_for(lambda: peer.on("/standard_views"), what="standard views")
    views = peer.on("/standard_views")[0].msg
    assert views.header.frame_id == "world" and len(views.poses) == len(rig.views) == 21
    assert views.poses[0].position.x == pytest.approx(rig.views[0].pose.position[0])
    assert rig.set_parameters(params(period_s=0.25, autoplay=True))[0].successful
    peer.wait_for(lambda: len(peer.on("/task_done")) >= 5, timeout=5, what="autoplay trials")
    assert rig.set_parameters(params(autoplay=False))[0].successful
    time.sleep(0.1)
    n = len(peer.on("/task_done"))
    time.sleep(0.6)
    assert len(peer.on("/task_done")) == n, "autoplay stopped"
    assert [r.msg.frame_id for r in peer.on("/task_done")][2:5] == ["live_0002", "live_0003", "live_0004"]


# =========================================================================== parameters
def test_bad_parameters_are_refused_with_a_reason(ros):
    from viewsel_ros.nodes.sim_rig import SimRigNode

    cases = [
        (dict(scene="kitchen"), "parameter 'scene' = 'kitchen': must be one of ['insertion', 'two_sided']"),
        (dict(seed=-1), "parameter 'seed' = -1: must be an integer in [0, 4294967295]"),
        (dict(width=0), "parameter 'width' = 0: must be an integer in [1, 1280]"),
        (dict(height=2000), "parameter 'height' = 2000: must be an integer in [1, 960]"),
        (dict(image_type="png"), "must be one of ['raw', 'compressed']"),
        (dict(image_type="compressed", encoding="rgb8"), "does not fit image_type 'compressed'"),
        (dict(rate_hz=0.0), "parameter 'rate_hz' = 0.0: must be a number > 0"),
        (dict(move_delay_s=-1), "parameter 'move_delay_s' = -1: must be a number >= 0"),
        (dict(camera_topic=" "), "parameter 'camera_topic' = ' ': must be a non-empty string"),
        (dict(camera_topic="bad name!"), "Invalid topic name"),
        (dict(fine_classes=True, scene="two_sided"), "only the insertion scene has finer classes"),
        (dict(noise="yes"), "parameter 'noise': Trying to set parameter 'noise' to 'yes'"),
        (dict(start_topic="task_done"), "resolves to the trigger topic /task_done"),
        (dict(start_topic="/go", trigger_topic="/go"), "would start a trial on its own trigger"),
    ]
    for kw, text in cases:
        with pytest.raises(ValueError) as info:
            SimRigNode(context=ros.context, parameter_overrides=params(**kw))
        assert text in str(info.value), (kw, str(info.value))
    rig = SimRigNode(context=ros.context, parameter_overrides=params(fine_classes=True))
    try:
        assert rig.scene.classes == ("failure", "rim", "success", "tilted")
        for name, value, text in (("rate_hz", -1.0, "rate_hz: must be a number > 0"),
                                  ("period_s", 0, "period_s: must be a number > 0"),
                                  ("min_clearance_m", "x", "min_clearance_m: must be a number >= 0"),
                                  ("autoplay", 1, "expected 'Type.BOOL'"),
                                  ("scene", "two_sided", "read-only")):
            result = rig.set_parameters(params(**{name: value}))[0]
            assert not result.successful and text in result.reason, (name, result.reason)
        assert rig.set_parameters(params(rate_hz=30))[0].successful
        assert rig._publish_timer.timer_period_ns == int(1e9 / 30)
    finally:
        rig.destroy_node()


def test_config_file_names_every_parameter_with_its_default(ros):
    import yaml

    from viewsel_ros.nodes.sim_rig import SimRigNode

    path = REPO / "config" / "sim_rig.yaml"
    data = yaml.safe_load(path.read_text())
    assert list(data) == ["/**"] and list(data["/**"]) == ["ros__parameters"]
    keys = data["/**"]["ros__parameters"]
    plain = SimRigNode(context=ros.context)
    from_file = SimRigNode("rig_from_file", context=ros.context, cli_args=["--ros-args", "--params-file", str(path)])
    try:
        declared = set(plain._parameters) - {"use_sim_time", "start_type_description_service"}
        assert set(keys) == declared, "the file must list every parameter"
        for k, v in keys.items():
            assert plain.get_parameter(k).value == v, f"{k}: file says {v!r}, the node's default differs"
            assert from_file.get_parameter(k).value == v
    finally:
        plain.destroy_node()
        from_file.destroy_node()


# =========================================================================== live, with the verifier
#: live trials scored against the bundle's own nested CV figure (~0.3 s each)
LIVE_TRIALS = 60
#: the live verifier's fallback budget (active+fallback, at most 3 views per verification)
LIVE_MAX_VIEWS = 3

# the bundle: conftest.sim_bundle (shared with test_executive)


def test_live_run_with_the_verifier_gets_a_verdict_per_trial(sim_bundle):
    from rigs import chance_passes, fewest_right, nested_accuracy

    from viewsel_ros.bundle import Bundle
    from viewsel_ros.nodes.sim_rig import SimRigNode
    from viewsel_ros.nodes.verifier import VerifierNode

    with SharedHarness() as h:
        # seed 2: trials 0-2 are failure, success, success (physics); active mode: IOV, then OCV (then up to
        # two fallback views); in a few trials clutter stands where a view's camera would be (e.g. sim_0018,
        # the IOV view_02): the rig refuses that pose and the verifier goes on without it
        iov = Bundle.load(sim_bundle).selection["iov"]
        rig = h.own(SimRigNode(context=h.context, parameter_overrides=[Parameter("seed", value=2)]))
        verifier = h.own(VerifierNode(context=h.context, parameter_overrides=[
            Parameter("model_dir", value=str(sim_bundle)), Parameter("camera_topic", value="camera/image"),
            Parameter("mode", value="active"), Parameter("max_views", value=LIVE_MAX_VIEWS),
            Parameter("pose_timeout_s", value=3.0), Parameter("image_timeout_s", value=1.0)]))
        ex = Executive(context=h.context)
        run = ex.create_client(Trigger, "run_trial")
        triggers: list[Header] = []
        ex.create_subscription(Header, "task_done", triggers.append, EVENT_QOS)
        h.spin(rig, verifier)  # one SingleThreadedExecutor for both: the rig never blocks the verifier
        h.spin(ex)
        ex.wait_connected(cameras=[rig._pub_image])
        assert wait_until(run.service_is_ready, 10.0)
        rows = []
        for i in range(LIVE_TRIALS):
            requests, refused = rig.pose_requests, rig.unreachable
            t0 = time.monotonic()
            resp = ex._call(run, Trigger.Request(), 10.0)
            fields = dict(re.findall(r"(\w+)=(\S+)", resp.message))
            assert resp.success and fields["trial"] == f"sim_{i:04d}", resp.message
            status = ex.wait_verdict(fields["trial"], 15.0)
            seconds = time.monotonic() - t0
            v = values(status)
            assert status.level in (DiagnosticStatus.OK, DiagnosticStatus.ERROR), status.message
            assert status.message in ("success", "failure") and v["rig"] == "moving", str(v)
            used = v["views_used"].split(",")
            faults = [f for f in v.get("faults", "").split("; ") if f]
            blocked = [f.split(":", 1)[0] for f in faults if ": unreachable: " in f]
            # the novelty check distrusts ~1/(n+1) of normal images by construction (test_novelty.py): a view
            # whose image was unfamiliar is skipped like one that gave none
            unfamiliar = [f.split(":", 1)[0] for f in faults if ": unfamiliar image: " in f]
            assert len(blocked) + len(unfamiliar) == len(faults) and len(blocked) == rig.unreachable - refused, (
                "the only faults are the poses the rig refused (and unfamiliar images)", str(v))
            # every unfamiliar image is named in `unfamiliar`, the IOV's too (a warning, not a fault: it was had)
            distrusted = [u for u in v.get("unfamiliar", "").split(",") if u]
            assert set(unfamiliar) <= set(distrusted), str(v)
            reached_iov = iov not in blocked + distrusted  # without the IOV image the verifier ranks statically
            assert (v["mode"], v["iov"]) == (("active", iov) if reached_iov else ("static", "")), str(v)
            assert v["ocv"] == used[0] and 1 <= len(used) <= LIVE_MAX_VIEWS
            assert not set(used) & set(blocked + unfamiliar)
            assert rig.pose_requests >= requests + len(used) + len(blocked), "the rig was asked for every view"
            trig = wait_until(lambda: next((t for t in triggers if t.frame_id == fields["trial"]), None), 2.0)
            assert trig is not None, "the rig's trigger reaches other nodes too"
            assert all(int(v[f"stamp_{u}"]) > stamp_ns(trig.stamp) for u in used), "images of this trial"
            rows.append((fields["trial"], fields["truth"], status.message, v["iov"], v["ocv"], seconds))
        assert not h.errors, "a spin thread died:\n" + "\n".join(h.errors)
    assert {truth for _, truth, *_ in rows} == {"success", "failure"}
    right = sum(truth == verdict for _, truth, verdict, *_ in rows)
    print("\nlive run: " + "; ".join(f"{t} truth={a} verdict={b} iov={c or '-'} ocv={d} {s:.2f} s"
                                      for t, a, b, c, d, s in rows) + f"; {right}/{len(rows)} right")
    # How many must be right: `train`'s nested CV accuracy p of this very configuration (active, fallback
    # budget LIVE_MAX_VIEWS), read from the bundle's manifest, is what a live trial of the same scene gets
    # right with probability p (the live trials are new draws of the same generator: other seed, same
    # balancing). So the number right of n independent live trials is ~ Binomial(n, p), and fewest_right
    # requires the largest k with P(Binomial(n, p) < k) <= 1e-3 (p with half a trial added to each side,
    # see rigs.fewest_right). With this fixture p = 0.867 of 60 trials -> p' = 0.861 and n = 60 give
    # k = 42 (70 %), where a coin flip would get 30 +- 3.9.
    p, trials = nested_accuracy(Bundle.load(sim_bundle), "active", LIVE_MAX_VIEWS)
    need = fewest_right(len(rows), p, trials)
    assert chance_passes(len(rows), need) < 0.01, f"nested accuracy {p:.3f}: a bound of {need} means nothing"
    assert right >= need, (f"{right}/{len(rows)} live verdicts right; nested CV {p:.3f} on {trials} trials "
                           f"makes fewer than {need} a 1e-3 event")


# =========================================================================== the process
def test_process_starts_serves_and_sigint_exits_0():
    proc = subprocess.Popen([sys.executable, "-m", "viewsel_ros.nodes.sim_rig", "--ros-args", "-p", "scene:=insertion",
                             "-p", "rate_hz:=20.0"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=node_env(), cwd=REPO)
    try:
        seen = wait_for_output(proc, "sim rig ready")
        assert "sim rig ready" in seen, seen
        harness = RosHarness()
        try:
            peer = Peer.create(harness)
            peer.listen(Image, CAMERA, camera_qos())
            ok, fields, message = next_trial(peer, "run_trial")
            assert ok and fields["trial"] == "sim_0000" and fields["truth"] in ("success", "failure"), message
            resp = plan(peer, ANY_POSE["insertion"])
            assert len(resp.plan.poses) == 1
            msg = first_frame_after(peer, stamp_ns(resp.plan.header.stamp), timeout=10.0)
            assert msg.header.frame_id == "camera" and (msg.width, msg.height) == (320, 240)
            assert len(plan(peer, Pose((9.0, 0.0, 0.0))).plan.poses) == 0
        finally:
            harness.close()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == 0
        rest = proc.stdout.read()
        assert "Traceback" not in seen + rest, seen + rest
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_process_that_cannot_start_exits_1_with_one_line():
    proc = subprocess.run([sys.executable, "-m", "viewsel_ros.nodes.sim_rig", "--ros-args", "-p", "scene:=kitchen"],
                          capture_output=True, text=True, timeout=60, env=node_env(), cwd=REPO)
    assert proc.returncode == 1, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("viewsel_ros: cannot start: ")
    assert "parameter 'scene' = 'kitchen': must be one of ['insertion', 'two_sided']" in lines[0]


def test_balance_steers_the_live_trials_towards_both_classes(ros):
    """With ``balance`` (the default) each trial aims at the class that is behind, as the generator
    does; without it the insertion scene's outcomes lean to failure (rim, tilted, missed)."""
    def successes(node) -> int:
        return sum(dict(kv.split("=") for kv in node.run_trial()[1].split())["truth"] == "success"
                   for _ in range(12))

    steered = successes(sim_rig(ros, scene="insertion", seed=1, balance=True))
    free = successes(sim_rig(ros, scene="insertion", seed=1, balance=False))
    assert steered > free and steered >= 4, (steered, free)
