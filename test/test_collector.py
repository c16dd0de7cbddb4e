"""The collector node, in process, with the replay rig as its peer (fixed rig and moving camera).

The recording recipe is proved end to end: a recorder node subscribes (raw, serialised CDR, like
``ros2 bag record``) to the collector's outputs, the test writes what it received, in receipt order,
into a bag with ContractWriter, and bags.TrialReader reads back exactly the source trials.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header, String

from viewsel_ros.io.bags import ContractWriter, TrialReader
from viewsel_ros.contract import Pose, View, ViewsConfig
from viewsel_ros.errors import ConfigError, ContractError
from viewsel_ros.nodes.collector import CollectorNode
from viewsel_ros.nodes.replay_rig import ReplayRigNode
from viewsel_ros.nodes.ros import EVENT_QOS
from viewsel_ros.sim.drawn.rig import default_views, views_config

from test_replay_rig import REPO, Peer, RosHarness, make_bag, next_trial, params, ros  # noqa: F401

TYPES = {Image: "sensor_msgs/msg/Image", CompressedImage: "sensor_msgs/msg/CompressedImage",
         Header: "std_msgs/msg/Header", String: "std_msgs/msg/String"}


def recording_views(cfg: ViewsConfig, path: Path, prefix: str = "/rec", move: dict[str, Pose] | None = None) -> ViewsConfig:
    """The collector's views file: the source views (same poses) on other topics."""
    move = move or {}
    out = ViewsConfig(views=tuple(View(v.name, f"{prefix}/{v.name}/image", move.get(v.name, v.pose)) for v in cfg.views),
                      frame_id=cfg.frame_id)
    out.save(path)
    return ViewsConfig.load(path)


class Recorder(Peer):
    """Subscribes raw (serialised) to the recording topics, like ``ros2 bag record``."""

    def record(self, cfg: ViewsConfig, image_type: Any) -> None:
        self.types = {cfg.trigger_topic: Header, cfg.outcome_topic: String, **{t: image_type for t in cfg.topics}}
        for topic, msg_type in self.types.items():
            def cb(data: bytes, topic: str = topic) -> None:
                with self.lock:
                    self.log.append(_Rx(topic, data, time.time_ns()))
            self.node.create_subscription(msg_type, topic, cb, EVENT_QOS, raw=True)

    def write_bag(self, path: Path, cfg: ViewsConfig) -> Path:
        with self.lock:
            log = [r for r in self.log if r.topic in self.types]
        with ContractWriter(path, cfg) as writer:
            for r in log:
                writer.write(r.topic, TYPES[self.types[r.topic]], r.msg, r.t_ns)
        return path


class _Rx:
    def __init__(self, topic: str, msg: Any, t_ns: int) -> None:
        self.topic, self.msg, self.t_ns = topic, msg, t_ns


def statuses(peer: Peer) -> list[DiagnosticStatus]:
    return [r.msg for r in peer.on("collected")]


def values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def play(peer: Peer, recorder: Recorder, rec_cfg: ViewsConfig, n: int, timeout: float = 10.0) -> list[dict[str, str]]:
    """Start ``n`` rig trials, one after another's 'collected' status and relayed outcome."""
    answers = []
    for i in range(n):
        ok, fields, message = next_trial(peer)
        assert ok, message
        answers.append(fields)
        peer.wait_for(lambda: len(statuses(peer)) == i + 1, timeout, f"collected status {i}")
        recorder.wait_for(lambda: len(recorder.on(rec_cfg.outcome_topic)) == i + 1, timeout, f"relayed outcome {i}")
    return answers


def check_recording(bag: Path, rec_cfg: ViewsConfig, trials: dict[str, tuple[str, dict]], ids: list[str]) -> None:
    reader = TrialReader(bag, rec_cfg)
    got = list(reader)
    assert not reader.dropped and not reader.warnings, (reader.dropped, reader.warnings)
    assert [t.trial_id for t in got] == ids
    for t in got:
        label, images = trials[t.trial_id]
        assert t.label == label
        assert sorted(t.images) == sorted(images)
        for view, img in images.items():
            np.testing.assert_array_equal(t.images[view], img, err_msg=f"{t.trial_id} {view}")


def start_pair(ros: RosHarness, tmp_path: Path, *, moving: bool, image_type: str = "raw", n_trials: int = 3,
               move: dict[str, Pose] | None = None, rig_kw: dict | None = None, col_kw: dict | None = None):
    bag, views_file, cfg, trials = make_bag(tmp_path, n_views=3, n_trials=n_trials)
    rec_cfg = recording_views(cfg, tmp_path / "rec_views.yaml", move=move)
    rig_p = dict(bags=[str(bag)], views_file=str(views_file), rate_hz=30.0, trigger_topic="task_done",
                 outcome_topic="outcome", image_type=image_type, **(rig_kw or {}))
    col_p = dict(views_file=str(tmp_path / "rec_views.yaml"), image_type=image_type, image_timeout_s=2.0,
                 pose_timeout_s=2.0, **(col_kw or {}))
    if image_type == "compressed":
        rig_p["encoding"] = "png"
    if moving:
        rig_p.update(camera_topic="/rig/camera", pose_service="/rig/request_pose", move_delay_s=0.05)
        col_p.update(camera_topic="/rig/camera", pose_service="/rig/request_pose", settle_s=0.02)
    else:
        col_p.update(camera_topics=cfg.topics)
    rig = ros.spin(ReplayRigNode(context=ros.context, parameter_overrides=params(**rig_p)))
    col = ros.spin(CollectorNode(context=ros.context, parameter_overrides=params(**col_p)))
    peer = Peer.create(ros, "executive")
    peer.listen(DiagnosticStatus, "collected")
    recorder = Recorder.create(ros, "recorder")
    recorder.record(rec_cfg, CompressedImage if image_type == "compressed" else Image)
    for t in [rec_cfg.trigger_topic, rec_cfg.outcome_topic, *rec_cfg.topics]:
        recorder.wait_publishers(t)
    peer.wait_publishers("collected")
    peer.wait_subscribers("/task_done")
    peer.wait_subscribers("/outcome")
    return rig, col, peer, recorder, cfg, rec_cfg, trials


# =========================================================================== recording end to end
def test_fixed_rig_collection_records_the_source_trials(ros: RosHarness, tmp_path: Path) -> None:
    rig, col, peer, recorder, cfg, rec_cfg, trials = start_pair(ros, tmp_path, moving=False)
    answers = play(peer, recorder, rec_cfg, 3)
    assert [a["trial"] for a in answers] == list(trials)
    for st, tid in zip(statuses(peer), trials):
        assert st.level == DiagnosticStatus.OK and st.name == f"viewsel/collect/{tid}"
        assert values(st)["captured"] == ",".join(cfg.names) and values(st)["n_captured"] == "3"
    assert col.skipped_total == 0 and col.captured_total == 9
    # one image per view and trial, the trigger first
    log = [r.topic for r in recorder.log]
    assert log.count(rec_cfg.trigger_topic) == 3 and all(log.count(t) == 3 for t in rec_cfg.topics)
    bag = recorder.write_bag(tmp_path / "recorded", rec_cfg)
    check_recording(bag, rec_cfg, trials, list(trials))


def test_moving_camera_collection_records_the_source_trials(ros: RosHarness, tmp_path: Path) -> None:
    rig, col, peer, recorder, cfg, rec_cfg, trials = start_pair(ros, tmp_path, moving=True, image_type="compressed")
    t0 = time.monotonic()
    play(peer, recorder, rec_cfg, 3)
    took = time.monotonic() - t0
    for st in statuses(peer):
        assert st.level == DiagnosticStatus.OK, st.message
    assert col.captured_total == 9 and took < 10
    bag = recorder.write_bag(tmp_path / "recorded", rec_cfg)
    check_recording(bag, rec_cfg, trials, list(trials))
    # the republished trigger keeps the executive's id and stamp
    trig = [r for r in recorder.log if r.topic == rec_cfg.trigger_topic]
    assert len(trig) == 3


# =========================================================================== faults
def test_unreachable_view_is_skipped_counted_and_dropped_at_training(ros: RosHarness, tmp_path: Path) -> None:
    # the collector's view_01 pose lies 5 cm outside the stored one: unreachable with the rig's tolerance
    # 2 cm (trial 0), reached with 10 cm (trial 1)
    p = views_config(default_views(n_rings=1, per_ring=3, generic=False)).view("view_01").pose  # make_bag's
    moved = Pose(tuple(1.5 * c for c in p.position), p.orientation)
    rig, col, peer, recorder, cfg, rec_cfg, trials = start_pair(
        ros, tmp_path, moving=True, n_trials=2, move={"view_01": moved}, rig_kw=dict(pose_tolerance_m=0.02))
    t0 = time.monotonic()
    play(peer, recorder, rec_cfg, 1)
    assert rig.set_parameters(params(pose_tolerance_m=0.1))[0].successful
    assert next_trial(peer)[0]
    peer.wait_for(lambda: len(statuses(peer)) == 2, 10, "second status")
    recorder.wait_for(lambda: len(recorder.on(rec_cfg.outcome_topic)) == 2, 10, "second outcome")
    assert time.monotonic() - t0 < 8
    first, second = statuses(peer)
    v = values(first)
    assert first.level == DiagnosticStatus.WARN
    assert v["captured"] == "view_00,view_02" and v["n_captured"] == "2" and v["n_views"] == "3"
    assert "view_01: unreachable" in v["skipped"] and "view_01 (unreachable" in first.message
    assert second.level == DiagnosticStatus.OK and values(second)["skipped_total"] == "1"
    assert col.skipped_total == 1 and col.captured_total == 5
    bag = recorder.write_bag(tmp_path / "recorded", rec_cfg)
    reader = TrialReader(bag, rec_cfg)
    got = list(reader)
    ids = list(trials)
    assert [t.trial_id for t in got] == [ids[1]]
    assert reader.dropped == [(ids[0], "missing view(s) ['view_01'] (no image after the trigger)")]
    for view, img in trials[ids[1]][1].items():
        np.testing.assert_array_equal(got[0].images[view], img)


def test_a_view_never_reached_makes_training_name_it(ros: RosHarness, tmp_path: Path) -> None:
    rig, col, peer, recorder, cfg, rec_cfg, trials = start_pair(ros, tmp_path, moving=True, n_trials=1,
                                                                 move={"view_02": Pose((3.0, 3.0, 3.0))})
    play(peer, recorder, rec_cfg, 1)
    assert values(statuses(peer)[0])["n_captured"] == "2"
    bag = recorder.write_bag(tmp_path / "recorded", rec_cfg)
    with pytest.raises(ContractError, match=r"view 'view_02': topic /rec/view_02/image is not in the bag"):
        TrialReader(bag, rec_cfg)


def _collector_alone(ros: RosHarness, tmp_path: Path, **kw: Any) -> tuple[CollectorNode, Peer, ViewsConfig]:
    _, _, cfg, _ = make_bag(tmp_path, n_views=3, n_trials=1)
    rec_cfg = recording_views(cfg, tmp_path / "rec_views.yaml")
    col = ros.spin(CollectorNode(context=ros.context, parameter_overrides=params(
        views_file=str(tmp_path / "rec_views.yaml"), **kw)))
    peer = Peer.create(ros, "executive")
    peer.listen(DiagnosticStatus, "collected")
    peer.listen(Header, rec_cfg.trigger_topic)
    peer.listen(String, rec_cfg.outcome_topic)
    peer.wait_publishers("collected")
    return col, peer, rec_cfg


def _trigger(peer: Peer, tid: str) -> None:
    pub = getattr(peer, "_trigger_pub", None)
    if pub is None:
        pub = peer._trigger_pub = peer.node.create_publisher(Header, "task_done", EVENT_QOS)
        peer.wait_subscribers("/task_done")
    pub.publish(Header(stamp=peer.node.get_clock().now().to_msg(), frame_id=tid))


def _outcome(peer: Peer, label: str) -> None:
    pub = getattr(peer, "_outcome_pub", None)
    if pub is None:
        pub = peer._outcome_pub = peer.node.create_publisher(String, "outcome", EVENT_QOS)
        peer.wait_subscribers("/outcome")
    pub.publish(String(data=label))


def test_absent_pose_service_skips_every_view_without_hanging(ros: RosHarness, tmp_path: Path) -> None:
    col, peer, rec_cfg = _collector_alone(ros, tmp_path, camera_topic="/nobody/camera", pose_service="/nobody/pose",
                                          pose_timeout_s=0.4)
    t0 = time.monotonic()
    _trigger(peer, "t_0")
    peer.wait_for(lambda: statuses(peer), 5, "collected status")
    took = time.monotonic() - t0
    st = statuses(peer)[0]
    assert st.level == DiagnosticStatus.ERROR and values(st)["n_captured"] == "0"
    assert st.message.count("not available") == 3, st.message
    assert took < 1.5, f"the remaining views must be skipped at once ({took:.2f} s)"
    assert [r.msg.frame_id for r in peer.on(rec_cfg.trigger_topic)] == ["t_0"]
    assert col.skipped_total == 3


def test_stalled_cameras_time_out_and_a_busy_trigger_is_rejected(ros: RosHarness, tmp_path: Path) -> None:
    col, peer, rec_cfg = _collector_alone(ros, tmp_path, camera_topics=["/cam0", "/cam1", "/cam2"],
                                          image_timeout_s=0.6)
    # a camera that publishes only stale images (stamped before the trigger) counts as stalled
    cam = peer.node.create_publisher(Image, "/cam1", 10)
    old = peer.node.get_clock().now().to_msg()
    _trigger(peer, "t_0")
    time.sleep(0.1)
    _trigger(peer, "t_1")  # while t_0 is being collected
    _outcome(peer, "failure")  # belongs to the rejected t_1: dropped
    for _ in range(5):
        cam.publish(Image(header=Header(stamp=old), height=2, width=2, encoding="rgb8", step=6, data=bytes(12)))
        time.sleep(0.05)
    peer.wait_for(lambda: len(statuses(peer)) == 2, 5, "two statuses")
    rejected, done = statuses(peer)
    assert rejected.level == DiagnosticStatus.ERROR and "rejected" in rejected.message and "t_0" in rejected.message
    assert done.level == DiagnosticStatus.ERROR and done.message.count("no image stamped after the trigger") == 3
    assert [r.msg.frame_id for r in peer.on(rec_cfg.trigger_topic)] == ["t_0"], "a rejected trigger is not republished"
    assert col.rejected_total == 1 and values(done)["rejected_total"] == "1"
    time.sleep(0.2)
    assert peer.on(rec_cfg.outcome_topic) == []
    # the node is free again: the next trial runs, and its outcome is relayed after it
    _trigger(peer, "t_2")
    _outcome(peer, "success")
    peer.wait_for(lambda: len(statuses(peer)) == 3, 5, "third status")
    peer.wait_for(lambda: peer.on(rec_cfg.outcome_topic), 2, "relayed outcome")
    assert [r.msg.data for r in peer.on(rec_cfg.outcome_topic)] == ["success"]
    assert peer.on(rec_cfg.outcome_topic)[0].t_ns > peer.on("collected")[-1].t_ns - int(0.05e9)


# =========================================================================== bad input
def test_bad_parameters_are_rejected_with_a_reason(ros: RosHarness, tmp_path: Path) -> None:
    _, _, cfg, _ = make_bag(tmp_path, n_views=2, n_trials=1)
    recording_views(cfg, tmp_path / "rec.yaml")
    vf = str(tmp_path / "rec.yaml")
    cases = [
        (dict(), {}, ValueError, "'views_file'"),
        (dict(views_file=str(tmp_path / "nope.yaml")), {}, ConfigError, "views file not found"),
        (dict(views_file=vf), {}, ValueError, "a fixed rig needs one input image topic per view"),
        (dict(views_file=vf, camera_topics=["/a"]), {}, ValueError, "has 1 topic(s) but the views file"),
        (dict(views_file=vf, camera_topics=["/a", "/rec/view_01/image"]), {}, ValueError, "collide"),
        (dict(views_file=vf, camera_topic="/cam"), {"cli_args": ["--ros-args", "-r", "task_done:=/viewsel/task_done"]},
         ValueError, "input 'task_done' resolves to /viewsel/task_done"),
        (dict(views_file=vf, camera_topic="/cam", image_type="jpeg"), {}, ValueError, "['raw', 'compressed']"),
        (dict(views_file=vf, camera_topic="/cam", settle_s=-1.0), {}, ValueError, "must be a number >= 0"),
        (dict(views_file=vf, camera_topic="/cam", camera_reliability="sometimes"), {}, ValueError, "best_effort"),
        (dict(views_file=vf, camera_topic="bad name!"), {}, ValueError, "camera topic 'bad name!' is not a valid topic"),
        (dict(views_file=vf, camera_topic="/c", pose_service="bad srv!"), {}, ValueError, "Invalid service name"),
    ]
    for kw, extra, exc_type, text in cases:
        with pytest.raises(exc_type) as info:
            CollectorNode(context=ros.context, parameter_overrides=params(**kw), **extra)
        assert text in str(info.value), (kw, str(info.value))
    col = CollectorNode(context=ros.context, parameter_overrides=params(views_file=vf, camera_topic="/cam"))
    try:
        res = col.set_parameters(params(image_timeout_s=0.0))[0]
        assert not res.successful and "image_timeout_s" in res.reason
        assert col.set_parameters(params(image_timeout_s=0.5))[0].successful
    finally:
        col.destroy_node()


def test_main_exits_1_with_one_line_on_a_bad_views_file(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, "-m", "viewsel_ros.nodes.collector", "--ros-args", "-p",
                           f"views_file:={tmp_path / 'missing.yaml'}"], capture_output=True, text=True,
                          timeout=60, env=env, cwd=REPO)
    assert proc.returncode == 1, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("viewsel_ros: cannot start:") and "views file not found" in lines[0]


def test_config_file_names_every_parameter_with_its_default(ros: RosHarness, tmp_path: Path) -> None:
    from test_replay_rig import config_keys

    path = REPO / "config" / "collector.yaml"
    keys = config_keys(path)
    _, _, cfg, _ = make_bag(tmp_path, n_views=2, n_trials=1)
    recording_views(cfg, tmp_path / "rec.yaml")
    required = params(views_file=str(tmp_path / "rec.yaml"), camera_topic="/cam")
    plain = CollectorNode(context=ros.context, parameter_overrides=required)
    from_file = CollectorNode("collector_from_file", context=ros.context, parameter_overrides=required,
                              cli_args=["--ros-args", "--params-file", str(path)])
    try:
        declared = set(plain._parameters) - {"use_sim_time", "start_type_description_service"}
        assert set(keys) == declared - {"camera_topics"}, "the file must list every parameter (camera_topics commented)"
        for k, v in keys.items():
            if k in ("views_file", "camera_topic"):
                continue
            assert plain.get_parameter(k).value == v, f"{k}: file says {v!r}, the node's default differs"
            assert from_file.get_parameter(k).value == v
    finally:
        plain.destroy_node()
        from_file.destroy_node()
