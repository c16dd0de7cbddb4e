"""The replay rig node, in process: private Context, real executors (one spin thread per node), real bags.

The harness here (:class:`RosHarness`, :class:`Peer`, :func:`make_bag`) is also used by
test_collector.py and test_soak.py.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rclpy.node import Node
from rclpy.parameter import Parameter

from geometry_msgs.msg import PoseStamped
from nav_msgs.srv import GetPlan
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger

from viewsel_ros.nodes.harness import LiveHarness
from viewsel_ros.io.bags import ContractWriter
from viewsel_ros.contract import Pose, ViewsConfig
from viewsel_ros.errors import BagError
from viewsel_ros.nodes.replay_rig import ReplayRigNode
from viewsel_ros.nodes.ros import pose_distance
from viewsel_ros.nodes.ros import EVENT_QOS, camera_qos, image_to_rgb, pose_to_msg, stamp_ns
from viewsel_ros.sim.drawn.rig import default_views, views_config

from rigs import node_env, wait_for_output

H, W = 48, 64
REPO = Path(__file__).resolve().parents[1]


# =========================================================================== harness
def make_bag(tmp_path: Path, n_views: int = 3, n_trials: int = 4, h: int = H, w: int = W, seed: int = 0,
             name: str = "bag", image_format: str = "rgb8") -> tuple[Path, Path, ViewsConfig, dict[str, tuple[str, dict]]]:
    """A contract bag of random images with posed views; returns (bag, views file, config, {id: (label, images)})."""
    config = views_config(default_views(n_rings=1, per_ring=n_views, generic=False))
    views_file = tmp_path / f"{name}_views.yaml"
    config.save(views_file)
    rng = np.random.default_rng(seed)
    trials: dict[str, tuple[str, dict]] = {}
    bag = tmp_path / name
    with ContractWriter(bag, config, image_format=image_format) as writer:
        for i in range(n_trials):
            images = {v: rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for v in config.names}
            label = "success" if i % 2 == 0 else "failure"
            writer.write_trial(f"{name}_{i:03d}", images, label=label)
            trials[f"{name}_{i:03d}"] = (label, images)
    return bag, views_file, ViewsConfig.load(views_file), trials


def params(**kw: Any) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in kw.items()]


class RosHarness(LiveHarness):
    """The package's harness with one executor and spin thread per node; :meth:`close` also fails
    the test if a callback raised."""

    def spin(self, node: Node) -> Node:  # type: ignore[override]
        super().spin(node)
        return node

    def close(self) -> None:
        super().close()
        assert not self.errors, f"a callback raised: {self.errors!r}"


@pytest.fixture
def ros() -> Iterator[RosHarness]:
    harness = RosHarness()
    try:
        yield harness
    finally:
        harness.close()


@dataclass
class Received:
    topic: str
    msg: Any
    t_ns: int  # wall time of receipt


@dataclass
class Peer:
    """A test node that records what it receives, in receipt order, and calls services."""

    node: Node
    log: list[Received] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    @classmethod
    def create(cls, ros: RosHarness, name: str = "peer") -> Peer:
        peer = cls(Node(name, context=ros.context))
        ros.spin(peer.node)
        return peer

    def listen(self, msg_type: Any, topic: str, qos: Any = EVENT_QOS) -> None:
        def cb(msg: Any) -> None:
            with self.lock:
                self.log.append(Received(topic, msg, time.time_ns()))
        self.node.create_subscription(msg_type, topic, cb, qos)

    def on(self, topic: str) -> list[Received]:
        with self.lock:
            return [r for r in self.log if r.topic == topic]

    def clear(self) -> None:
        with self.lock:
            self.log.clear()

    def wait_for(self, cond: Callable[[], bool], timeout: float = 5.0, what: str = "condition") -> None:
        deadline = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            time.sleep(0.005)

    def call(self, srv_type: Any, name: str, request: Any, timeout: float = 10.0) -> Any:
        client = getattr(self, "_clients", {}).get((srv_type, name))
        if client is None:
            client = self.node.create_client(srv_type, name)
            self.__dict__.setdefault("_clients", {})[(srv_type, name)] = client
        assert client.wait_for_service(timeout_sec=timeout), f"service {name} not available"
        future = client.call_async(request)
        self.wait_for(future.done, timeout, f"answer of {name}")
        return future.result()

    def wait_subscribers(self, topic: str, count: int = 1, timeout: float = 5.0) -> None:
        self.wait_for(lambda: self.node.count_subscribers(topic) >= count, timeout, f"subscribers of {topic}")

    def wait_publishers(self, topic: str, count: int = 1, timeout: float = 5.0) -> None:
        self.wait_for(lambda: self.node.count_publishers(topic) >= count, timeout, f"publishers of {topic}")


def next_trial(peer: Peer, service: str = "next_trial") -> tuple[bool, dict[str, str], str]:
    resp = peer.call(Trigger, service, Trigger.Request())
    fields = dict(re.findall(r"(\w+)=(\S+)", resp.message))
    return resp.success, fields, resp.message


def goal_request(pose: Pose, frame: str = "world") -> GetPlan.Request:
    req = GetPlan.Request()
    req.goal = PoseStamped()
    req.goal.header.frame_id = frame
    req.goal.pose = pose_to_msg(pose)
    return req


def rgb(msg: Any) -> np.ndarray:
    return np.array(image_to_rgb(msg))


# =========================================================================== fixed rig
def test_fixed_rig_publishes_every_view_fresh_at_rate(ros: RosHarness, tmp_path: Path) -> None:
    bag, views_file, cfg, trials = make_bag(tmp_path, n_views=3, n_trials=2)
    rig = ros.spin(ReplayRigNode(context=ros.context, parameter_overrides=params(
        bags=[str(bag)], views_file=str(views_file), rate_hz=20.0)))
    peer = Peer.create(ros)
    for t in cfg.topics:
        peer.listen(Image, t, camera_qos())
    peer.listen(Header, cfg.trigger_topic)
    peer.listen(String, cfg.outcome_topic)
    for t in [*cfg.topics, cfg.trigger_topic, cfg.outcome_topic]:
        peer.wait_publishers(t)
    time.sleep(0.3)
    assert not any(peer.on(t) for t in cfg.topics), "images before any trial started"
    ok, fields, _ = next_trial(peer)
    assert ok and fields == {"trial": "bag_000", "truth": "success", "index": "0"}
    peer.wait_for(lambda: peer.on(cfg.trigger_topic) and peer.on(cfg.outcome_topic), what="trigger and outcome")
    t_start = time.time_ns()
    time.sleep(1.0)
    trig = peer.on(cfg.trigger_topic)
    assert [r.msg.frame_id for r in trig] == ["bag_000"]
    assert [r.msg.data for r in peer.on(cfg.outcome_topic)] == ["success"]
    assert trig[0].t_ns <= peer.on(cfg.outcome_topic)[0].t_ns
    label, images = trials["bag_000"]
    for v in cfg.views:
        got = [r for r in peer.on(v.topic) if r.t_ns >= t_start]
        assert 12 <= len(got) <= 28, f"{v.name}: {len(got)} images in 1 s at 20 Hz"
        stamps = [stamp_ns(r.msg.header.stamp) for r in got]
        assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps), "stamps must be fresh per publish"
        assert all(abs(r.t_ns - s) < 0.2e9 for r, s in zip(got, stamps)), "stamps are not 'now'"
        assert all(s > stamp_ns(trig[0].msg.stamp) for s in stamps)
        assert got[-1].msg.header.frame_id == v.name and got[-1].msg.encoding == "rgb8"
        np.testing.assert_array_equal(rgb(got[-1].msg), images[v.name])
    assert rig.held_messages == 3 and rig.held_bytes == 3 * H * W * 3


def test_next_trial_switches_trials_ends_and_loops(ros: RosHarness, tmp_path: Path) -> None:
    bag, views_file, cfg, trials = make_bag(tmp_path, n_views=2, n_trials=3)
    rig = ros.spin(ReplayRigNode(context=ros.context, parameter_overrides=params(
        bags=str(bag), views_file=str(views_file), rate_hz=50.0, image_type="compressed", encoding="png")))
    peer = Peer.create(ros)
    for t in cfg.topics:
        peer.listen(CompressedImage, t, camera_qos())
    peer.listen(Header, cfg.trigger_topic)
    peer.listen(String, cfg.outcome_topic)
    for t in [*cfg.topics, cfg.trigger_topic, cfg.outcome_topic]:
        peer.wait_publishers(t)
    for i, (tid, (label, images)) in enumerate(trials.items()):
        ok, fields, _ = next_trial(peer)
        assert ok and fields == {"trial": tid, "truth": label, "index": str(i)}
        peer.wait_for(lambda: len(peer.on(cfg.outcome_topic)) == i + 1, what="outcome")
        trig = peer.on(cfg.trigger_topic)[-1].msg
        assert trig.frame_id == tid
        assert peer.on(cfg.outcome_topic)[-1].msg.data == label
        t_trig = stamp_ns(trig.stamp)
        for v in cfg.views:  # the first image stamped after the trigger is the new trial's
            peer.wait_for(lambda: any(stamp_ns(r.msg.header.stamp) > t_trig for r in peer.on(v.topic)),
                          what=f"{v.name} image after the trigger")
            first = next(r for r in peer.on(v.topic) if stamp_ns(r.msg.header.stamp) > t_trig)
            np.testing.assert_array_equal(rgb(first.msg), images[v.name])  # png: lossless
    ok, _, message = next_trial(peer)
    assert not ok and "no more trials" in message and "loop" in message
    ok, _, message = next_trial(peer)
    assert not ok, "after the end (loop false) the rig must not restart by itself"
    assert rig.get_parameter("loop").value is False
    assert rig.set_parameters(params(loop=True))[0].successful
    ok, fields, _ = next_trial(peer)
    assert ok and fields == {"trial": "bag_000", "truth": "success", "index": "3"}
    for _ in range(4):  # wraps around without an error
        ok, fields, _ = next_trial(peer)
        assert ok
    assert fields["trial"] == "bag_001" and fields["index"] == "7"


def test_autoplay_starts_trials_every_period_and_stops_at_the_end(ros: RosHarness, tmp_path: Path) -> None:
    bag, views_file, cfg, trials = make_bag(tmp_path, n_views=2, n_trials=2)
    peer = Peer.create(ros)
    peer.listen(Header, "task_done")
    peer.listen(String, "outcome")
    ros.spin(ReplayRigNode(context=ros.context, parameter_overrides=params(
        bags=[str(bag)], views_file=str(views_file), autoplay=True, period_s=0.25,
        trigger_topic="task_done", outcome_topic="outcome")))
    peer.wait_for(lambda: len(peer.on("outcome")) >= 2, timeout=5, what="2 trials")
    time.sleep(0.8)
    got = [r.msg.frame_id for r in peer.on("task_done")]
    assert got == list(trials), f"autoplay must play each trial once, then stop: {got}"
    outcomes = [r.msg.data for r in peer.on("outcome")]
    assert outcomes == [lab for lab, _ in trials.values()]


# =========================================================================== moving camera
def test_moving_rig_serves_get_plan_and_shows_the_reached_view(ros: RosHarness, tmp_path: Path) -> None:
    bag, views_file, cfg, trials = make_bag(tmp_path, n_views=3, n_trials=2)
    rig = ros.spin(ReplayRigNode(context=ros.context, parameter_overrides=params(
        bags=[str(bag)], views_file=str(views_file), camera_topic="camera/image", rate_hz=50.0)))
    peer = Peer.create(ros)
    peer.listen(Image, "/camera/image", camera_qos())
    peer.wait_publishers("/camera/image")
    for t in cfg.topics:  # a moving rig publishes no per-view topics
        assert peer.node.count_publishers(t) == 0
    ok, fields, _ = next_trial(peer)
    assert ok
    _, images = trials[fields["trial"]]
    for v in (cfg.views[1], cfg.views[2], cfg.views[0]):
        near = Pose(tuple(p + 0.01 for p in v.pose.position), v.pose.orientation)
        resp = peer.call(GetPlan, "request_pose", goal_request(near))
        assert len(resp.plan.poses) == 1 and resp.plan.header.frame_id == "world"
        assert pose_distance(Pose((resp.plan.poses[0].pose.position.x, resp.plan.poses[0].pose.position.y,
                                   resp.plan.poses[0].pose.position.z)), Pose(v.pose.position))[0] < 1e-9
        t_answer = stamp_ns(resp.plan.header.stamp)
        peer.wait_for(lambda: any(stamp_ns(r.msg.header.stamp) > t_answer for r in peer.on("/camera/image")),
                      what="an image after the answer")
        first = next(r.msg for r in peer.on("/camera/image") if stamp_ns(r.msg.header.stamp) > t_answer)
        assert first.header.frame_id == v.name and rig.current_view == v.name
        np.testing.assert_array_equal(rgb(first), images[v.name])
    # unreachable: far away, turned away, or in another frame → empty plan, the camera stays
    v0 = cfg.views[0]
    far = Pose((5.0, 5.0, 5.0), v0.pose.orientation)
    turned = Pose(v0.pose.position, (0.0, 0.0, 1.0, 0.0))
    for req in (goal_request(far), goal_request(turned), goal_request(v0.pose, frame="map")):
        resp = peer.call(GetPlan, "request_pose", req)
        assert len(resp.plan.poses) == 0
        assert rig.current_view == v0.name
    # the request's own tolerance widens the match
    req = goal_request(Pose(tuple(p + 0.2 for p in cfg.views[1].pose.position), cfg.views[1].pose.orientation))
    assert len(peer.call(GetPlan, "request_pose", req).plan.poses) == 0
    req.tolerance = 0.5
    assert len(peer.call(GetPlan, "request_pose", req).plan.poses) == 1


def test_moving_rig_move_delay_keeps_showing_the_old_view(ros: RosHarness, tmp_path: Path) -> None:
    bag, views_file, cfg, trials = make_bag(tmp_path, n_views=2, n_trials=1)
    rig = ros.spin(ReplayRigNode(context=ros.context, parameter_overrides=params(
        bags=[str(bag)], views_file=str(views_file), camera_topic="/cam", rate_hz=50.0, move_delay_s=0.4)))
    peer = Peer.create(ros)
    peer.listen(Image, "/cam", camera_qos())
    peer.wait_publishers("/cam")
    assert next_trial(peer)[0]
    t0 = time.monotonic()
    resp = peer.call(GetPlan, "request_pose", goal_request(cfg.views[1].pose))
    took = time.monotonic() - t0
    assert len(resp.plan.poses) == 1 and 0.38 <= took < 2.0, took
    t_answer = stamp_ns(resp.plan.header.stamp)
    peer.wait_for(lambda: any(stamp_ns(r.msg.header.stamp) > t_answer for r in peer.on("/cam")), what="image")
    during = [r.msg.header.frame_id for r in peer.on("/cam") if stamp_ns(r.msg.header.stamp) < t_answer - 0.1e9]
    after = [r.msg.header.frame_id for r in peer.on("/cam") if stamp_ns(r.msg.header.stamp) > t_answer]
    assert during and set(during[-5:]) == {cfg.views[0].name}, "while moving the old view is shown"
    assert after and set(after) == {cfg.views[1].name}
    assert rig.set_parameters(params(move_delay_s=0.0))[0].successful
    t0 = time.monotonic()
    assert len(peer.call(GetPlan, "request_pose", goal_request(cfg.views[0].pose)).plan.poses) == 1
    assert time.monotonic() - t0 < 0.3


# =========================================================================== memory
def _rss_bytes() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise AssertionError("no VmRSS")


def test_memory_holds_one_trial_only(ros: RosHarness, tmp_path: Path) -> None:
    n_trials, n_views, h, w = 60, 2, 240, 320
    bag, views_file, cfg, trials = make_bag(tmp_path, n_views=n_views, n_trials=n_trials, h=h, w=w)
    trial_bytes = n_views * h * w * 3
    del trials
    rig = ros.spin(ReplayRigNode(context=ros.context, parameter_overrides=params(
        bags=[str(bag)], views_file=str(views_file), rate_hz=5.0)))
    peer = Peer.create(ros)
    for _ in range(3):
        assert next_trial(peer)[0]
    rss0 = _rss_bytes()
    for _ in range(n_trials - 3):
        ok, _, _ = next_trial(peer)
        assert ok
        assert rig.held_messages == n_views and rig.held_bytes == trial_bytes
    growth = _rss_bytes() - rss0
    total = n_trials * trial_bytes
    assert growth < 0.25 * total, f"RSS grew {growth / 1e6:.1f} MB while playing {total / 1e6:.1f} MB of images"
    assert not next_trial(peer)[0]


# =========================================================================== bad input
def test_bad_parameters_are_rejected_with_a_reason(ros: RosHarness, tmp_path: Path) -> None:
    bag, views_file, cfg, _ = make_bag(tmp_path, n_views=2, n_trials=1)
    cases = [
        (dict(), ValueError, "'bags'"),
        (dict(bags=[str(bag)], image_type="png"), ValueError, "must be one of ['raw', 'compressed']"),
        (dict(bags=[str(bag)], image_type="compressed", encoding="rgb8"), ValueError, "does not fit image_type"),
        (dict(bags=[str(bag)], rate_hz=0.0), ValueError, "must be a number > 0"),
        (dict(bags=[str(tmp_path / "nope.mcap")]), BagError, "bag not found"),
        (dict(bags=[str(bag)], camera_topic="/cam"), ValueError, "no view has a pose"),
        (dict(bags=[str(bag)], rate_hz="fast"), ValueError, "'rate_hz' = 'fast': must be a number > 0"),
        (dict(bags=[str(bag)], views_file=str(views_file), camera_topic="bad name!"), ValueError,
         "Invalid topic name"),
        (dict(bags=[str(bag)], loop="yes"), ValueError, "parameter 'loop': Trying to set parameter 'loop' to 'yes'"),
    ]
    for kw, exc_type, text in cases:
        with pytest.raises(exc_type) as info:
            ReplayRigNode(context=ros.context, parameter_overrides=params(**kw))
        assert text in str(info.value), (kw, str(info.value))
    rig = ReplayRigNode(context=ros.context, parameter_overrides=params(bags=[str(bag)], views_file=str(views_file)))
    try:
        result = rig.set_parameters(params(rate_hz=-1.0))[0]
        assert not result.successful and "rate_hz" in result.reason and "> 0" in result.reason
        result = rig.set_parameters(params(image_type="compressed"))[0]
        assert not result.successful and "read-only" in result.reason
        assert rig.set_parameters(params(rate_hz=30))[0].successful  # an integer is fine
        assert rig._publish_timer.timer_period_ns == int(1e9 / 30)
    finally:
        rig.destroy_node()


def test_main_exits_1_with_one_line_on_a_bad_bag(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "viewsel_ros.nodes.replay_rig", "--ros-args", "-p",
                           f"bags:=[{tmp_path / 'missing.mcap'}]"], capture_output=True, text=True,
                          timeout=60, env=node_env(), cwd=REPO)
    assert proc.returncode == 1, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("viewsel_ros: cannot start:") and "bag not found" in lines[0]


def test_main_runs_and_sigint_exits_0(tmp_path: Path) -> None:
    bag, views_file, _, _ = make_bag(tmp_path, n_views=2, n_trials=1)
    proc = subprocess.Popen([sys.executable, "-m", "viewsel_ros.nodes.replay_rig", "--ros-args", "-p",
                             f"bags:=[{bag}]", "-p", f"views_file:={views_file}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=node_env(), cwd=REPO)
    try:
        seen = wait_for_output(proc, "replaying 1 trial")
        assert "replaying 1 trial" in seen, seen
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def config_keys(path: Path) -> dict[str, Any]:
    import yaml

    data = yaml.safe_load(path.read_text())
    assert list(data) == ["/**"] and list(data["/**"]) == ["ros__parameters"]
    return data["/**"]["ros__parameters"]


def test_config_file_names_every_parameter_with_its_default(ros: RosHarness, tmp_path: Path) -> None:
    path = REPO / "config" / "replay_rig.yaml"
    keys = config_keys(path)
    bag, views_file, _, _ = make_bag(tmp_path, n_views=2, n_trials=1)
    plain = ReplayRigNode(context=ros.context, parameter_overrides=params(bags=[str(bag)]))
    from_file = ReplayRigNode("rig_from_file", context=ros.context, cli_args=["--ros-args", "--params-file", str(path)],
                              parameter_overrides=params(bags=[str(bag)]))
    try:
        declared = set(plain._parameters) - {"use_sim_time", "start_type_description_service"}
        assert set(keys) == declared - {"bags"}, "the file must list every parameter but the required bags"
        for k, v in keys.items():
            assert plain.get_parameter(k).value == v, f"{k}: file says {v!r}, the node's default differs"
            assert from_file.get_parameter(k).value == v
    finally:
        plain.destroy_node()
        from_file.destroy_node()
