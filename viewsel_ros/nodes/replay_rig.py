"""The replay rig node: plays recorded trials from contract bags as if they were live.

It stands in for the robot and its cameras, so a bundle can be validated against held-out
recordings (run the verifier against it and score its verdicts with the published outcomes), and
the collector and verifier can be tested without hardware.

Run it with ``ros2 run viewsel_ros replay_rig --ros-args --params-file config/replay_rig.yaml``
or ``viewsel node replay_rig --ros-args -p bags:=[held_out.mcap] ...``.

Parameters (read-only unless marked *runtime*; bad values are rejected with a reason)
    ``bags`` (string array, required; one string is taken as one bag)
        Contract bags (rosbag2 directories or ``.mcap``/``.db3`` files), played in this order.
    ``views_file`` (string, default ``""`` = every image topic of the bags is a view)
        The views file; a moving camera needs it for the poses.
    ``labels`` (string, default ``""``): a sidecar CSV ``trial,label`` that overrides the outcomes.
    ``camera_topic`` (string, default ``""``)
        Non-empty: moving camera: the image of the view the camera is at is published on this
        topic, and ``pose_service`` moves the camera. Empty: fixed rig: every view's image is
        published on its own topic (the views file's topics).
    ``image_type`` (``raw`` | ``compressed``, default ``raw``) and ``encoding`` (default ``""`` =
        ``rgb8`` for raw, ``jpeg`` for compressed; raw: rgb8 bgr8 rgba8 bgra8 mono8 mono16; compressed:
        jpeg png): what is published.
    ``rate_hz`` (double > 0, default 10, *runtime*): image publishing rate.
    ``pose_service`` (string, default ``request_pose``; moving camera): a ``nav_msgs/srv/GetPlan``
        server. The goal pose is matched to the nearest stored view pose (goal frame empty or the
        views file's ``frame_id``); within ``pose_tolerance_m`` (position distance, or the request's
        ``tolerance`` if larger) and ``pose_tolerance_rad`` (rotation angle) the camera moves there
        (after ``move_delay_s``, during which the old view's image is still published) and the
        answer holds one PoseStamped (the stored view's pose); otherwise the plan is empty
        (unreachable) and the camera stays.
    ``pose_tolerance_m`` (double >= 0, default 0.05), ``pose_tolerance_rad`` (double >= 0, default
        0.1), ``move_delay_s`` (double >= 0, default 0): *runtime*.
    ``trigger_topic`` (default ``""`` = the views file's, ``/viewsel/task_done``) and
        ``outcome_topic`` (default ``""`` = ``/viewsel/outcome``): where the trial's trigger and
        recorded outcome go; relative names (``task_done``) resolve in the node's namespace and are
        remappable. To drive a collector, use ``trigger_topic:=task_done outcome_topic:=outcome``.
    ``autoplay`` (bool, default false, *runtime*): start the next trial every ``period_s``
        (double > 0, default 2, *runtime*) seconds; the first one ``period_s`` after the start.
    ``loop`` (bool, default false, *runtime*): after the last trial start again from the first.
    ``camera_reliability`` (``reliable`` | ``best_effort``, default ``reliable``: matches both kinds of
        subscriber) and ``camera_depth`` (int >= 1, default 5): QoS of the image publishers.

Publishes
    Fixed rig: each view's image on the view's topic; moving camera: the current view's image on
    ``camera_topic``; at ``rate_hz``, once a trial has started (nothing before), each message
    stamped with the time it is published (``frame_id`` = the view's name). Each view's image is
    converted to a message once per trial and only re-stamped afterwards.
    ``trigger_topic`` (``std_msgs/msg/Header``): per trial, ``frame_id`` = trial id, stamp = now.
    ``outcome_topic`` (``std_msgs/msg/String``): the trial's recorded outcome, right after the
    trigger.

Services
    ``next_trial`` (``std_srvs/srv/Trigger``): start the next trial now: switch the published
    images to that trial's, publish the trigger, then the outcome. ``success`` false when no trial
    is left (``loop`` false) or a bag cannot be read; ``message`` ``trial=<id> truth=<class>
    index=<n>`` (n counts every trial started, from 0), so a test or benchmark can score a verdict.
    ``pose_service`` (moving camera), above.

Memory
    Only the current trial is held (its image messages); the bags are streamed with a lazily
    iterated :class:`viewsel_ros.io.bags.TrialReader`, restarted for ``loop``.

Validating a bundle against held-out recordings (moving camera; a fixed rig leaves out
``camera_topic`` on both)::

    ros2 run viewsel_ros replay_rig --ros-args -p bags:=[held_out_01] -p views_file:=views.yaml \
        -p camera_topic:=/camera/image -p rate_hz:=30.0
    ros2 run viewsel_ros verifier --ros-args -p model_dir:=model/ -p camera_topic:=/camera/image
    ros2 service call /next_trial std_srvs/srv/Trigger   # message: trial=<id> truth=<class> index=<n>
    ros2 service call /verify std_srvs/srv/Trigger       # message: <class> iov=... ocv=... confidence=...
    # or hands-off: the rig starts a trial every period_s and the verifier answers on /verdict,
    # to be scored against /outcome:
    #   replay_rig ... -p autoplay:=true -p period_s:=3.0 -p trigger_topic:=task_done -p outcome_topic:=outcome
"""

from __future__ import annotations

import array
import math
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np
from nav_msgs.srv import GetPlan
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger

from viewsel_ros.io.bags import TrialReader
from viewsel_ros.contract import Pose, Trial, View, ViewsConfig, load_labels_csv
from viewsel_ros.errors import ViewselError
from viewsel_ros.io.images import encode_compressed, encode_image
from viewsel_ros.nodes.ros import (TrialTimers, as_string_list, pose_distance, string_list, declare_image_output, set_up_or_destroy, EVENT_QOS, RELIABILITY, declare, integer_in, msg_to_pose, non_negative, now_ns, one_of,
                  pose_stamped, positive, run_node, sleep, to_stamp, validate_on_set)

NODE_NAME = "viewsel_replay_rig"


class ReplayRigNode(Node):
    """Play recorded trials as a live rig (fixed cameras or one moving camera).

    See the module docstring for parameters, topics and services.

    Args:
        node_name: the node name (default ``viewsel_replay_rig``).
        **kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ...).

    Raises:
        ValueError: a parameter is missing or invalid.
        ViewselError: a bag, the views file or the labels CSV cannot be used (checked at start).
    """

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        set_up_or_destroy(self, self._setup)

    # ------------------------------------------------------------------ setup
    def _setup(self) -> None:
        self._declare_parameters()
        config = ViewsConfig.load(self._views_file) if self._views_file else None
        labels = load_labels_csv(self._labels) if self._labels else None
        self._reader = TrialReader(self._bags, config, labels=labels)  # checks every bag now
        cfg = self.config = self._reader.config
        self.moving = bool(self._camera_topic)
        if self.moving:
            posed = [v for v in cfg.views if v.pose is not None]
            if not posed:
                raise ValueError(f"camera_topic is set (moving camera) but no view has a pose"
                                 f"{' in ' + cfg.source if config else ' (no views_file given)'}: pass a "
                                 "views file with a pose for every view")
            missing = [v.name for v in cfg.views if v.pose is None]
            if missing:
                self.get_logger().warning(f"views {missing} have no pose: the moving camera cannot reach them")
            self._current_view: View = posed[0]
        self._trigger_topic = self._trigger_topic or cfg.trigger_topic
        self._outcome_topic = self._outcome_topic or cfg.outcome_topic

        self._lock = threading.RLock()
        self._iter: Iterator[Trial[Any]] | None = None
        self._msgs: dict[str, Image | CompressedImage] = {}
        self.trial_id: str | None = None
        self.truth: str | None = None
        self.trials_started = 0
        self._warned = 0
        self._ended = False

        self._publish_group = MutuallyExclusiveCallbackGroup()
        self._pose_group = MutuallyExclusiveCallbackGroup()
        self._timer_group = ReentrantCallbackGroup()
        msg_type = CompressedImage if self._image_type == "compressed" else Image
        qos = QoSProfile(depth=self._camera_depth, history=HistoryPolicy.KEEP_LAST,
                         reliability=RELIABILITY[self._camera_reliability])
        if self.moving:
            self._pub_images = {"camera": self.create_publisher(msg_type, self._camera_topic, qos)}
            self.create_service(GetPlan, self._pose_service, self._on_get_plan, callback_group=self._pose_group)
        else:
            self._pub_images = {v.name: self.create_publisher(msg_type, v.topic, qos) for v in cfg.views}
        self._pub_trigger = self.create_publisher(Header, self._trigger_topic, EVENT_QOS)
        self._pub_outcome = self.create_publisher(String, self._outcome_topic, EVENT_QOS)
        self.create_service(Trigger, "next_trial", self._on_next_trial)
        self._publish_timer = self.create_timer(1.0 / float(self._param("rate_hz")), self._publish_images,
                                                callback_group=self._publish_group)
        self._autoplay_timer = self.create_timer(float(self._param("period_s")), self._on_autoplay,
                                                 autostart=bool(self.get_parameter("autoplay").value))
        self._trial_timers = TrialTimers(self, self._publish_timer, self._autoplay_timer)
        rig = (f"moving camera on {self.resolve_topic_name(self._camera_topic)}, pose service "
               f"{self.resolve_service_name(self._pose_service)}" if self.moving
               else f"fixed rig, {len(cfg.views)} view topics")
        self.get_logger().info(f"replaying {self._reader.expected_trials} trial(s) of {len(self._bags)} bag(s), "
                               f"{len(cfg.views)} views ({rig}); trigger {self.resolve_topic_name(self._trigger_topic)}")

    def _declare_parameters(self) -> None:
        ro = dict(read_only=True)
        self._bags = as_string_list(declare(
            self, "bags", "", "contract bags to play, in order (rosbag2 dirs or .mcap/.db3 files)",
            dynamic_typing=True, **ro,
            check=lambda v: string_list(v) or ("" if as_string_list(v) else "is required: at least one bag")))
        self._views_file = declare(self, "views_file", "", "views file (YAML); empty = every image topic", **ro)
        self._labels = declare(self, "labels", "", "labels CSV 'trial,label' overriding the outcomes", **ro)
        self._camera_topic = declare(self, "camera_topic", "", "moving camera topic; empty = fixed rig", **ro).strip()
        self._image_type, self._encoding = declare_image_output(self, **ro)
        self._pose_service = declare(self, "pose_service", "request_pose", "GetPlan service that moves the camera",
                                     check=lambda v: "" if str(v).strip() else "must be a service name", **ro)
        self._trigger_topic = declare(self, "trigger_topic", "", "trigger topic; empty = the views file's", **ro)
        self._outcome_topic = declare(self, "outcome_topic", "", "outcome topic; empty = the views file's", **ro)
        self._camera_reliability = declare(self, "camera_reliability", "reliable", "image QoS: reliable | best_effort",
                                           check=one_of("reliable", "best_effort"), **ro)
        self._camera_depth = declare(self, "camera_depth", 5, "image QoS depth", check=integer_in(1), **ro)
        boolean = (lambda v: "" if isinstance(v, bool) else "must be true or false")
        checks = {"rate_hz": positive, "pose_tolerance_m": non_negative, "pose_tolerance_rad": non_negative,
                  "move_delay_s": non_negative, "period_s": positive, "autoplay": boolean, "loop": boolean}
        num = dict(dynamic_typing=True)  # -p rate_hz:=100 (an integer) is fine too
        declare(self, "rate_hz", 10.0, "image publishing rate (Hz)", check=positive, **num)
        declare(self, "pose_tolerance_m", 0.05, "goal-to-view position tolerance (m)", check=non_negative, **num)
        declare(self, "pose_tolerance_rad", 0.1, "goal-to-view rotation tolerance (rad)", check=non_negative, **num)
        declare(self, "move_delay_s", 0.0, "simulated camera motion time (s)", check=non_negative, **num)
        declare(self, "autoplay", False, "start the next trial every period_s", check=boolean)
        declare(self, "period_s", 2.0, "autoplay period (s)", check=positive, **num)
        declare(self, "loop", False, "start again from the first trial after the last", check=boolean)
        validate_on_set(self, checks)

    def _param(self, name: str) -> Any:
        return self.get_parameter(name).value


    # ------------------------------------------------------------------ trials
    @property
    def held_messages(self) -> int:
        """How many image messages the rig holds (one per view of the current trial)."""
        return len(self._msgs)

    @property
    def held_bytes(self) -> int:
        """Bytes of image data the rig holds."""
        return sum(len(m.data) for m in self._msgs.values())

    def _read_next(self) -> Trial[Any] | None:
        """The next trial of the bags (None at the end without ``loop``); reads lazily."""
        for _ in range(2):
            if self._iter is None:
                if self._ended and not self._param("loop"):
                    return None
                self._iter = iter(self._reader)  # (re)start the pass over the bags
            try:
                trial = next(self._iter)
            except StopIteration:
                self._iter = None
                self._ended = True
                if self._param("loop") and self.trials_started:
                    continue
                return None
            finally:
                self._forward_warnings()
            return trial
        return None

    def _forward_warnings(self) -> None:
        warnings = self._reader.warnings
        if len(warnings) < self._warned:  # a new pass over the bags started
            self._warned = 0
        for text in warnings[self._warned:]:
            self.get_logger().warning(text)
        self._warned = len(warnings)

    def _to_message(self, view: View, rgb: np.ndarray) -> Image | CompressedImage:
        """The view's image as a message (done once per trial; publishing only re-stamps it)."""
        header = Header(frame_id=view.name)
        if self._image_type == "compressed":
            fmt, data = encode_compressed(rgb, self._encoding)
            msg: Image | CompressedImage = CompressedImage(header=header, format=fmt)
        else:
            f = encode_image(rgb, self._encoding)
            msg = Image(header=header, height=int(f["height"]), width=int(f["width"]), encoding=str(f["encoding"]),
                        is_bigendian=int(f["is_bigendian"]), step=int(f["step"]))
            data = f["data"]
        # array.array.frombytes is one memcpy; array.array("B", memoryview) (ros.rgb_to_image) iterates
        # per byte: 39 ms instead of 0.35 ms for 640x480 rgb8
        buf = array.array("B")
        buf.frombytes(memoryview(np.ascontiguousarray(data)).cast("B"))
        msg.data = buf
        return msg

    def start_next_trial(self) -> tuple[bool, str]:
        """Start the next trial now (what ``next_trial`` and autoplay call).

        Returns:
            (started, message): ``message`` is ``trial=<id> truth=<class> index=<n>`` or the reason.
        """
        with self._lock:
            try:
                trial = self._read_next()
            except ViewselError as exc:
                self.get_logger().error(f"cannot read the next trial: {exc}")
                self._iter = None
                return False, f"cannot read the next trial: {exc}"
            if trial is None:
                return False, (f"no more trials: all {self.trials_started} trial(s) played "
                               "(set loop:=true to start again)")
            msgs = {v.name: self._to_message(v, trial.images[v.name]) for v in self.config.views}
            trial.images = {}  # the messages hold the pixels now; drop the arrays
            self._msgs = msgs
            self.trial_id, self.truth = trial.trial_id, trial.label
            index = self.trials_started
            self.trials_started += 1
            t = now_ns(self)
            self._pub_trigger.publish(Header(stamp=to_stamp(t), frame_id=trial.trial_id))
            self._pub_outcome.publish(String(data=str(trial.label)))
            self._publish_images(min_ns=t + 1)
        return True, f"trial={trial.trial_id} truth={trial.label} index={index}"

    def _on_next_trial(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self.start_next_trial()
        if self._param("autoplay") and response.success:
            self._autoplay_timer.reset()
        return response

    def _on_autoplay(self) -> None:
        ok, message = self.start_next_trial()
        if ok:
            self.get_logger().info(f"autoplay: {message}")
        else:
            self.get_logger().info(f"autoplay stopped: {message}")
            self._autoplay_timer.cancel()

    # ------------------------------------------------------------------ images
    def _publish_images(self, min_ns: int = 0) -> None:
        with self._lock:
            if not self._msgs:
                return
            stamp = to_stamp(max(now_ns(self), min_ns))
            if self.moving:
                msg = self._msgs[self._current_view.name]
                msg.header.stamp = stamp
                self._pub_images["camera"].publish(msg)
            else:
                for name, pub in self._pub_images.items():
                    msg = self._msgs[name]
                    msg.header.stamp = stamp
                    pub.publish(msg)

    # ------------------------------------------------------------------ moving camera
    def nearest_view(self, goal: Pose, tolerance_m: float = 0.0) -> tuple[View | None, str]:
        """The stored view within tolerance of ``goal`` (nearest by position), or None and the reason."""
        tol_m = max(float(self._param("pose_tolerance_m")), float(tolerance_m))
        tol_rad = float(self._param("pose_tolerance_rad"))
        best: tuple[float, View] | None = None
        closest = (math.inf, math.inf, "")
        for v in self.config.views:
            if v.pose is None:
                continue
            d, ang = pose_distance(goal, v.pose)
            if d < closest[0]:
                closest = (d, ang, v.name)
            if d <= tol_m and ang <= tol_rad and (best is None or d < best[0]):
                best = (d, v)
        if best is not None:
            return best[1], ""
        return None, (f"no stored view within {tol_m:g} m and {tol_rad:g} rad (closest: {closest[2]} at "
                      f"{closest[0]:.3f} m, {closest[1]:.3f} rad)")

    async def _on_get_plan(self, request: GetPlan.Request, response: GetPlan.Response) -> GetPlan.Response:
        frame = self.config.frame_id
        response.plan.header.frame_id = frame
        goal = request.goal
        if goal.header.frame_id not in ("", frame):
            self.get_logger().warning(f"pose request in frame {goal.header.frame_id!r}, expected {frame!r}: "
                                      "unreachable")
            response.plan.header.stamp = to_stamp(now_ns(self))
            return response
        view, reason = self.nearest_view(msg_to_pose(goal.pose), request.tolerance)
        if view is None:
            self.get_logger().warning(f"pose request unreachable: {reason}")
            response.plan.header.stamp = to_stamp(now_ns(self))
            return response
        if view.name != self._current_view.name:
            await sleep(self, float(self._param("move_delay_s")), self._timer_group)
            with self._lock:
                self._current_view = view
        t = now_ns(self)
        response.plan.header.stamp = to_stamp(t)
        response.plan.poses = [pose_stamped(view.pose, frame, t)]
        return response

    @property
    def current_view(self) -> str | None:
        """Moving camera: the name of the view the camera is at."""
        return self._current_view.name if self.moving else None


def main(args: list[str] | None = None) -> int:
    """``ros2 run viewsel_ros replay_rig`` / ``viewsel node replay_rig``."""
    return run_node(ReplayRigNode, args)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
