"""The collector node: on each ``task_done``, capture one image per view and republish it on the
contract's per-view topics, so that ``ros2 bag record`` of those topics yields a training bag.

Run it with ``ros2 run viewsel_ros collector --ros-args --params-file config/collector.yaml``
(colcon install) or ``viewsel node collector --ros-args ...`` (the project's ``.venv``, nothing
sourced); SIGINT ends it with exit 0, a bad parameter or views file ends it at start with one line.

Parameters (read-only unless marked *runtime*; bad values are rejected with a reason)
    ``views_file`` (string, required)
        The views file (YAML, :class:`viewsel_ros.contract.ViewsConfig`): the views, their poses
        (moving camera) and the topics the collector *publishes*: one per view, the trigger topic
        and the outcome topic. Train with the same file.
    ``camera_topic`` (string, default ``""``)
        Non-empty: a moving camera's single image topic; each view is visited through
        ``pose_service``. Empty: a fixed rig, one input topic per view (``camera_topics``).
    ``camera_topics`` (string array, fixed rig only, required there)
        The input image topic of each view, in the views file's order. They must differ from the
        views file's topics (those are the collector's outputs).
    ``image_type`` (``raw`` | ``compressed``, default ``raw``)
        The input type: ``sensor_msgs/msg/Image`` or ``CompressedImage``; the captured message is
        republished unchanged (same type, header and bytes: no re-encoding).
    ``pose_service`` (string, default ``request_pose``)
        ``nav_msgs/srv/GetPlan`` server that moves the camera: ``goal`` = the view's pose
        (PoseStamped in the views file's ``frame_id``), empty ``start``, ``tolerance`` 0; it answers
        when the camera is there; a non-empty ``plan`` = reached, an empty one = unreachable.
    ``pose_timeout_s`` (double > 0, default 10, *runtime*)
        Longest wait for the pose service to appear and answer, per view.
    ``image_timeout_s`` (double > 0, default 2, *runtime*)
        Longest wait for a fresh image, per view (moving camera) or for all views (fixed rig).
    ``settle_s`` (double >= 0, default 0, *runtime*)
        Moving camera: the image used is the first one stamped later than the pose answer plus
        ``settle_s``. (Fixed rig: the first image of each view stamped later than the trigger.)
    ``trigger_gap_s`` (double >= 0, default 0.05, *runtime*)
        Pause between republishing the trigger and publishing anything else of the trial, so that a
        recorder that takes several ready topics in one go still logs the trigger first.
    ``camera_reliability`` (``""`` | ``best_effort`` | ``reliable``), ``camera_depth`` (int >= 0)
        QoS overrides of the camera subscriptions (default: sensor-data QoS, best effort, depth 5).

Subscribes
    ``task_done`` (``std_msgs/msg/Header``, relative, remappable; ``frame_id`` = trial id): starts
    a collection. A zero stamp is replaced by the time of receipt. A trigger that arrives while a
    collection runs is rejected (warning, counted, a ``collected`` status at ERROR level); it is
    not republished, so the running trial is not cut in two.
    ``outcome`` (``std_msgs/msg/String``, relative, remappable): the trial's class name; relayed
    to the views file's outcome topic once the trial's images are out (an outcome that arrives
    during the collection waits for it), so the recording holds trigger, images, outcome in that
    order. Outcomes before the first trigger or of a rejected trigger are dropped with a warning.
    The camera topic(s) above.

    The input and output names must differ: the collector refuses to start when ``task_done`` or
    ``outcome`` resolve (after remapping) to the views file's trigger/outcome topic, or a camera
    topic to a view topic. With the defaults (node in the root namespace) the inputs are
    ``/task_done`` and ``/outcome`` and the outputs ``/viewsel/task_done`` and ``/viewsel/outcome``.

Publishes
    The views file's ``trigger_topic`` (``std_msgs/msg/Header``, default ``/viewsel/task_done``):
    the trigger, republished before anything else of the trial (same stamp and frame_id).
    Each view's ``topic``: the captured image (at most one per view and trial).
    The views file's ``outcome_topic`` (``std_msgs/msg/String``, default ``/viewsel/outcome``).
    ``collected`` (``diagnostic_msgs/msg/DiagnosticStatus``) once per trial: name
    ``viewsel/collect/<trial id>``; level OK = every view captured, WARN = some skipped, ERROR = none
    captured or trigger rejected; message e.g. ``captured 2/3 views; skipped: view_01 (unreachable)``;
    values ``trial``, ``captured``, ``skipped`` (``view: reason; ...``), ``n_captured``,
    ``n_views``, ``seconds``, ``skipped_total``, ``rejected_total``.

Faults
    A view that cannot be captured (no pose in the views file, pose service absent or silent for
    ``pose_timeout_s``, unreachable, no fresh decodable image within ``image_timeout_s``) is
    skipped with a warning and counted; the recording then lacks that view for the trial and
    ``viewsel train`` drops the trial with that reason. When the pose service is absent, the
    remaining views of the trial are skipped at once. Never a hang or a crash.

Recording recipe (moving camera; a fixed rig sets ``camera_topics`` instead of ``camera_topic``)::

    # 1. the collector (inputs: /task_done, /outcome, the camera; outputs: the views file's topics)
    ros2 run viewsel_ros collector --ros-args -p views_file:=views.yaml \\
        -p camera_topic:=/arm_camera/image_raw -p pose_service:=/arm/request_pose
    # 2. record the collector's outputs (views file topics + trigger + outcome)
    ros2 bag record -s mcap -o trials_01 /viewsel/task_done /viewsel/outcome \\
        /viewsel/view_00/image /viewsel/view_01/image /viewsel/view_02/image
    # 3. run trials: per trial the task executive publishes the trigger and then the outcome
    ros2 topic pub --once /task_done std_msgs/msg/Header "{frame_id: trial_0001}"
    ros2 topic pub --once /outcome std_msgs/msg/String "{data: success}"
    #    (or replay recorded trials: ros2 run viewsel_ros replay_rig --ros-args -p bags:=[old_bag]
    #     -p views_file:=views.yaml -p camera_topic:=/arm_camera/image_raw
    #     -p pose_service:=/arm/request_pose -p trigger_topic:=task_done -p outcome_topic:=outcome
    #     -p autoplay:=true)
    # 4. stop the recorder (Ctrl-C), then train
    viewsel train trials_01 --views views.yaml --out model/
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from nav_msgs.srv import GetPlan
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header, String

from viewsel_ros.contract import View, ViewsConfig
from viewsel_ros.errors import ImageError
from viewsel_ros.io.images import check_image_fields, compressed_kind
from viewsel_ros.nodes.ros import (set_up_or_destroy, as_string_list, string_list, EVENT_QOS, camera_qos, declare, integer_in, non_negative, now_ns, one_of, pose_stamped,
                  positive, run_node, sleep, stamp_ns, to_stamp, validate_on_set, wait_for)

NODE_NAME = "viewsel_collector"
IMAGE_MSG = {"raw": Image, "compressed": CompressedImage}


def image_problem(msg: Image | CompressedImage, where: str = "") -> str:
    """A cheap check of a live image message (fields, codec name; no decoding); "" when it looks fine."""
    try:
        if isinstance(msg, Image):
            check_image_fields(msg.encoding, msg.height, msg.width, msg.step, len(msg.data), where)
        else:
            compressed_kind(msg.format, msg.data, where)
            if len(msg.data) == 0:
                return "compressed image without data"
    except ImageError as exc:
        return exc.problem
    return ""


# ============================================================================ the node
@dataclass
class _Waiter:
    min_ns: int
    future: Future


class CollectorNode(Node):
    """Capture one image per view on each trigger and republish it on the contract topics.

    See the module docstring for parameters, topics and faults.

    Args:
        node_name: the node name (default ``viewsel_collector``).
        **kwargs: passed to :class:`rclpy.node.Node` (``context``, ``namespace``,
            ``parameter_overrides``, ``cli_args``, ...).

    Raises:
        ValueError: a parameter is missing or invalid, or an input topic collides with an output.
        ConfigError: the views file cannot be loaded.
    """

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        set_up_or_destroy(self, self._setup)

    # ------------------------------------------------------------------ setup
    def _setup(self) -> None:
        self._declare_parameters()
        cfg = ViewsConfig.load(self._views_file)
        self.config = cfg
        self.moving = bool(self._camera_topic)
        if not self.moving:
            if not self._camera_topics:
                raise ValueError("parameter 'camera_topics' is empty: a fixed rig needs one input image topic per "
                                 f"view, in the views file's order ({cfg.names}); or set 'camera_topic' for a "
                                 "moving camera")
            if len(self._camera_topics) != len(cfg.views):
                raise ValueError(f"parameter 'camera_topics' has {len(self._camera_topics)} topic(s) but the views "
                                 f"file {cfg.source} has {len(cfg.views)} view(s) {cfg.names}: give one input topic "
                                 "per view, in the same order")
        else:
            no_pose = [v.name for v in cfg.views if v.pose is None]
            if no_pose:
                self.get_logger().warning(f"views {no_pose} have no pose in {cfg.source}: a moving camera cannot "
                                          "visit them; they will be skipped in every trial")

        msg_type = IMAGE_MSG[self._image_type]
        self._check_names()
        # callback groups: the trigger's coroutine must not hold the group of anything it awaits
        self._trigger_group = ReentrantCallbackGroup()
        self._client_group = MutuallyExclusiveCallbackGroup()
        self._timer_group = ReentrantCallbackGroup()
        self._camera_group = MutuallyExclusiveCallbackGroup()

        out_qos = QoSProfile(depth=max(10, len(cfg.views) + 2), history=HistoryPolicy.KEEP_LAST,
                             reliability=ReliabilityPolicy.RELIABLE)
        self._pub_trigger = self.create_publisher(Header, cfg.trigger_topic, EVENT_QOS)
        self._pub_outcome = self.create_publisher(String, cfg.outcome_topic, EVENT_QOS)
        self._pub_views = {v.name: self.create_publisher(msg_type, v.topic, out_qos) for v in cfg.views}
        self._pub_collected = self.create_publisher(DiagnosticStatus, "collected", EVENT_QOS)

        qos = camera_qos(self._camera_reliability, self._camera_depth)
        self._waiters: dict[str, list[_Waiter]] = {}
        self._last: dict[str, Any] = {}  # the newest message of each camera
        self._bad_image_warned: set[str] = set()
        self._lock = threading.Lock()
        if self.moving:
            self._inputs = {v.name: "camera" for v in cfg.views}
            self.create_subscription(msg_type, self._camera_topic, self._image_callback("camera"), qos,
                                     callback_group=self._camera_group)
            self._client = self.create_client(GetPlan, self._pose_service, callback_group=self._client_group)
        else:
            self._inputs = {v.name: v.name for v in cfg.views}
            for v, topic in zip(cfg.views, self._camera_topics):
                self.create_subscription(msg_type, topic, self._image_callback(v.name), qos,
                                         callback_group=self._camera_group)
            self._client = None
        self.create_subscription(Header, "task_done", self._on_trigger, EVENT_QOS,
                                 callback_group=self._trigger_group)
        self.create_subscription(String, "outcome", self._on_outcome, EVENT_QOS,
                                 callback_group=self._trigger_group)

        # state
        self._busy = False
        self._running = ""
        self._current_id: str | None = None  # id of the last trigger received
        self._current_accepted = False
        self._current_done = False
        self._pending_outcome: str | None = None
        self.trials = 0
        self.captured_total = 0
        self.skipped_total = 0
        self.rejected_total = 0
        self.last_status: DiagnosticStatus | None = None
        rig = (f"moving camera {self.resolve_topic_name(self._camera_topic)} via {self._pose_service}"
               if self.moving else f"fixed rig, {len(cfg.views)} camera topics")
        self.get_logger().info(f"collecting {len(cfg.views)} views ({rig}); trigger in "
                               f"{self.resolve_topic_name('task_done')} → out {cfg.trigger_topic}")

    def _declare_parameters(self) -> None:
        ro = dict(read_only=True)
        self._views_file = declare(self, "views_file", "", "views file (YAML): views, poses and the output topics",
                                   check=lambda v: "" if str(v).strip() else "is required (the views file)", **ro)
        self._camera_topic = declare(self, "camera_topic", "", "moving camera image topic; empty = fixed rig",
                                     **ro).strip()
        self._camera_topics = as_string_list(declare(
            self, "camera_topics", "", "fixed rig: input image topic of each view, in the views file's order",
            dynamic_typing=True, check=string_list, **ro))
        self._image_type = declare(self, "image_type", "raw", "input image type: raw | compressed",
                                   check=one_of("raw", "compressed"), **ro)
        self._pose_service = declare(self, "pose_service", "request_pose",
                                     "nav_msgs/srv/GetPlan service that moves the camera",
                                     check=lambda v: "" if str(v).strip() else "must be a service name", **ro)
        checks = {"pose_timeout_s": positive, "image_timeout_s": positive, "settle_s": non_negative,
                  "trigger_gap_s": non_negative}
        num = dict(dynamic_typing=True)  # -p settle_s:=1 (an integer) is fine too
        declare(self, "pose_timeout_s", 10.0, "longest wait for the pose service, per view (s)",
                check=checks["pose_timeout_s"], **num)
        declare(self, "image_timeout_s", 2.0, "longest wait for a fresh image (s)", check=checks["image_timeout_s"],
                **num)
        declare(self, "settle_s", 0.0, "moving camera: image must be stamped this long after the pose answer (s)",
                check=checks["settle_s"], **num)
        declare(self, "trigger_gap_s", 0.05, "pause between the republished trigger and the images (s)",
                check=checks["trigger_gap_s"], **num)
        self._camera_reliability = declare(self, "camera_reliability", "",
                                           "camera QoS reliability: '' (sensor data) | best_effort | reliable",
                                           check=one_of("", "best_effort", "reliable"), **ro)
        self._camera_depth = declare(self, "camera_depth", 0, "camera QoS depth (0 = sensor data default)",
                                     check=integer_in(0), **ro)
        validate_on_set(self, checks)

    def _resolve(self, topic: str, what: str) -> str:
        try:
            return self.resolve_topic_name(topic)
        except Exception as exc:  # rclpy raises RCLError for a bad name
            text = " ".join(str(exc).split()).split(", at ")[0]
            raise ValueError(f"{what} {topic!r} is not a valid topic name ({text})") from None

    def _check_names(self) -> None:
        cfg = self.config
        clashes = []
        for inp, out in (("task_done", cfg.trigger_topic), ("outcome", cfg.outcome_topic)):
            a, b = self._resolve(inp, "input"), self._resolve(out, "output")
            if a == b:
                clashes.append(f"input '{inp}' resolves to {a}, the views file's output topic")
        outputs = {self._resolve(t, "output") for t in [cfg.trigger_topic, cfg.outcome_topic, *cfg.topics]}
        inputs = [self._camera_topic] if self.moving else self._camera_topics
        for t in inputs:
            if self._resolve(t, "camera topic") in outputs:
                clashes.append(f"camera topic {self.resolve_topic_name(t)} is also an output topic")
        if clashes:
            raise ValueError("input and output topics collide: " + "; ".join(clashes) +
                             ". The collector republishes on the views file's topics; remap its inputs "
                             "(e.g. -r task_done:=/executive/task_done) or give the cameras other topics")

    def _param(self, name: str) -> float:
        return float(self.get_parameter(name).value)

    # ------------------------------------------------------------------ cameras
    def _image_callback(self, key: str) -> Callable[[Any], None]:
        def callback(msg: Any) -> None:
            with self._lock:
                self._last[key] = msg
                waiters = self._waiters.get(key)
                if not waiters:
                    return
                t = stamp_ns(msg.header.stamp)
                ready = [w for w in waiters if t > w.min_ns]
                if not ready:
                    return
            problem = image_problem(msg, key)
            if problem:
                if key not in self._bad_image_warned:
                    self._bad_image_warned.add(key)
                    self.get_logger().warning(f"camera {key}: unusable image ({problem}); waiting for the next one")
                return
            with self._lock:
                for w in ready:
                    if w in waiters:
                        waiters.remove(w)
            for w in ready:
                if not w.future.done():
                    w.future.set_result(msg)
        return callback

    def _expect(self, key: str, min_ns: int) -> _Waiter:
        """Wait for the first image of ``key`` stamped after ``min_ns`` (the newest one counts if it is)."""
        w = _Waiter(min_ns, Future())
        with self._lock:
            last = self._last.get(key)
            if last is not None and stamp_ns(last.header.stamp) > min_ns and not image_problem(last, key):
                w.future.set_result(last)
            else:
                self._waiters.setdefault(key, []).append(w)
        return w

    def _forget(self, key: str, w: _Waiter) -> None:
        with self._lock:
            lst = self._waiters.get(key, [])
            if w in lst:
                lst.remove(w)

    # ------------------------------------------------------------------ trigger and outcome
    async def _on_trigger(self, msg: Header) -> None:
        tid = msg.frame_id.strip()
        label = tid or f"#{self.trials + self.rejected_total}"
        with self._lock:
            busy = self._busy
            if not busy:
                self._busy = True
        if busy:
            self.rejected_total += 1
            self._current_id, self._current_accepted = tid, False
            reason = (f"trigger {label!r} rejected: trial {self._running!r} is still being collected "
                      "(send the next trigger after the 'collected' status)")
            self.get_logger().warning(reason)
            self._publish_status(label, DiagnosticStatus.ERROR, reason, [], {}, 0.0)
            return
        self._running = label
        self._current_id, self._current_accepted, self._current_done = tid, True, False
        self._pending_outcome = None
        try:
            await self._collect(msg, label)
        except Exception as exc:  # never let one trial kill the node
            self.get_logger().error(f"trial {label!r}: collection failed: {type(exc).__name__}: {exc}")
        finally:
            self._current_done = True
            with self._lock:
                self._busy = False
            if self._pending_outcome is not None:  # the outcome came during the collection
                self._pub_outcome.publish(String(data=self._pending_outcome))
                self._pending_outcome = None

    def _on_outcome(self, msg: String) -> None:
        if self._current_id is None:
            self.get_logger().warning(f"outcome {msg.data!r} before any trigger: dropped (publish it after "
                                      "task_done)")
            return
        if not self._current_accepted:
            self.get_logger().warning(f"outcome {msg.data!r} of the rejected trigger {self._current_id!r}: dropped")
            return
        if self._current_done:
            self._pub_outcome.publish(String(data=msg.data))
        else:  # published when the running trial's images are out
            self._pending_outcome = msg.data

    # ------------------------------------------------------------------ collection
    async def _collect(self, trigger: Header, label: str) -> None:
        t0 = time.monotonic()
        cfg = self.config
        trig_ns = stamp_ns(trigger.stamp) or now_ns(self)
        # fixed rig: wait for images from now on (or take the newest if it is stamped after the trigger),
        # also during the trigger gap
        waiters = ({} if self.moving else
                   {v.name: self._expect(self._inputs[v.name], trig_ns) for v in cfg.views})
        out = Header(stamp=to_stamp(trig_ns), frame_id=trigger.frame_id)
        self._pub_trigger.publish(out)
        self.trials += 1
        await sleep(self, self._param("trigger_gap_s"), self._timer_group)
        captured: list[str] = []
        skipped: dict[str, str] = {}
        if self.moving:
            await self._collect_moving(captured, skipped)
        else:
            await self._collect_fixed(waiters, captured, skipped)
        seconds = time.monotonic() - t0
        self.captured_total += len(captured)
        self.skipped_total += len(skipped)
        n = len(cfg.views)
        text = f"captured {len(captured)}/{n} views"
        if skipped:
            text += "; skipped: " + "; ".join(f"{k} ({r})" for k, r in skipped.items())
            for k, r in skipped.items():
                self.get_logger().warning(f"trial {label!r}: view {k!r} skipped: {r}")
        level = DiagnosticStatus.OK if not skipped else (DiagnosticStatus.WARN if captured else DiagnosticStatus.ERROR)
        self.get_logger().info(f"trial {label!r}: {text} in {seconds:.2f} s")
        self._publish_status(label, level, text, captured, skipped, seconds)

    def _publish_view(self, view: View, msg: Any, captured: list[str]) -> None:
        self._pub_views[view.name].publish(msg)
        captured.append(view.name)

    async def _collect_fixed(self, waiters: dict[str, _Waiter], captured: list[str], skipped: dict[str, str]) -> None:
        cfg = self.config
        timeout = self._param("image_timeout_s")
        deadline = time.monotonic() + timeout
        for v in cfg.views:
            w = waiters[v.name]
            ok = await wait_for(self, w.future, max(0.0, deadline - time.monotonic()), self._timer_group)
            if ok:
                self._publish_view(v, w.future.result(), captured)
            else:
                self._forget(self._inputs[v.name], w)
                skipped[v.name] = f"no image stamped after the trigger within image_timeout_s={timeout:g}"

    async def _collect_moving(self, captured: list[str], skipped: dict[str, str]) -> None:
        cfg = self.config
        service_missing = False
        for v in cfg.views:
            if v.pose is None:
                skipped[v.name] = "no pose in the views file"
                continue
            if service_missing:
                skipped[v.name] = f"pose service {self._client.srv_name} not available"
                continue
            reason = await self._move_to(v)
            if reason:
                skipped[v.name] = reason
                service_missing = reason.startswith("pose service") and "not available" in reason
                continue
            timeout = self._param("image_timeout_s")
            w = self._expect("camera", now_ns(self) + int(self._param("settle_s") * 1e9))
            if await wait_for(self, w.future, timeout, self._timer_group):
                self._publish_view(v, w.future.result(), captured)
            else:
                self._forget("camera", w)
                skipped[v.name] = (f"no image on {self.resolve_topic_name(self._camera_topic)} stamped after the "
                                   f"pose answer + settle_s within image_timeout_s={timeout:g}")

    async def _move_to(self, view: View) -> str:
        """Ask the pose service to move the camera to ``view``; "" when reached, else the reason."""
        client = self._client
        timeout = self._param("pose_timeout_s")
        deadline = time.monotonic() + timeout
        while not client.service_is_ready():
            if time.monotonic() >= deadline:
                return f"pose service {client.srv_name} not available within pose_timeout_s={timeout:g}"
            await sleep(self, min(0.05, max(0.0, deadline - time.monotonic())), self._timer_group)
        req = GetPlan.Request()
        req.goal = pose_stamped(view.pose, self.config.frame_id, now_ns(self))
        req.tolerance = 0.0
        future = client.call_async(req)
        if not await wait_for(self, future, max(0.0, deadline - time.monotonic()), self._timer_group):
            client.remove_pending_request(future)
            return f"pose service {client.srv_name} did not answer within pose_timeout_s={timeout:g}"
        try:
            resp = future.result()
        except Exception as exc:  # a failed call
            return f"pose service call failed: {exc}"
        if resp is None or not resp.plan.poses:
            return "unreachable (the pose service answered with an empty plan)"
        return ""

    def _publish_status(self, label: str, level: bytes, text: str, captured: list[str],
                        skipped: dict[str, str], seconds: float) -> None:
        values = {"trial": label, "captured": ",".join(captured),
                  "skipped": "; ".join(f"{k}: {r}" for k, r in skipped.items()),
                  "n_captured": str(len(captured)), "n_views": str(len(self.config.views)),
                  "seconds": f"{seconds:.3f}", "skipped_total": str(self.skipped_total),
                  "rejected_total": str(self.rejected_total)}
        status = DiagnosticStatus(level=level, name=f"viewsel/collect/{label}", message=text,
                                  hardware_id=self.get_fully_qualified_name(),
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        self.last_status = status
        self._pub_collected.publish(status)


def main(args: list[str] | None = None) -> int:
    """``ros2 run viewsel_ros collector`` / ``viewsel node collector``."""
    return run_node(CollectorNode, args)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
