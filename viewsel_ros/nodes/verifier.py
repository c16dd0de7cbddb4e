"""The verifier node: on a trigger, judge the task's outcome from the best view(s) of a trained bundle.

Start it with ``ros2 run viewsel_ros verifier --ros-args -p model_dir:=DIR`` (colcon install),
``viewsel node verifier --ros-args ...`` or ``python -m viewsel_ros.nodes.verifier --ros-args ...``
(the project's ``.venv``, nothing sourced). Parameter files: ``config/verifier.yaml`` (every
parameter, documented), ``config/verifier.fixed_rig.yaml``, ``config/verifier.moving_camera.yaml``.

Contract (names are relative, so a namespace or ``-r`` remapping moves them):

* node ``viewsel_verifier``;
* subscribes ``task_done`` (``std_msgs/msg/Header``: ``frame_id`` = trial id, ``stamp`` = when the
  task ended; an empty id becomes ``trial_<n>``, a zero stamp the arrival time) and the camera
  topic(s): a fixed rig's view topics as the bundle names them (one per view), or ``camera_topic``
  for a moving camera; ``sensor_msgs/msg/Image`` or ``CompressedImage`` (``image_type``), QoS
  ``camera_reliability``/``camera_depth`` (default = sensor-data QoS: best effort, depth 5);
* calls ``pose_service`` (``nav_msgs/srv/GetPlan``; moving camera only) with ``goal`` = the view's
  pose (PoseStamped in the bundle's frame), empty ``start``, ``tolerance`` 0; the server answers
  when the camera is there; a non-empty ``plan`` = reached, an empty one = unreachable;
* publishes ``verdict`` (``diagnostic_msgs/msg/DiagnosticStatus``, reliable, depth 10): name
  ``viewsel/<trial id>``; level OK = the success class, ERROR = another class, WARN = abstained
  (final confidence below ``min_confidence``), STALE = could not verify; message = the outcome class
  (OK/ERROR) or the reason (WARN/STALE); values ``trial outcome confidence iov ocv views_used
  latency_ms wait_ms model_ms mode ranking p_<class>... [reason] [faults] rig cnn_images
  stamp_<view>...`` (``latency_ms`` = trigger arrival → verdict; ``wait_ms`` = the part spent
  waiting for pose answers and fresh images; ``model_ms`` = the part spent in the model;
  ``cnn_images`` = images through the CNN; ``stamp_<view>`` = the header stamp, ns, of the image
  used for that view; ``queued_ms``, for a trigger that was queued, the time it waited for the
  previous verification, part of ``latency_ms``; ``warning``, when a classified view's image raised
  one, e.g. ``<view>: the image was not aligned to the training reference (<why>)``: the outcome and
  level stand, the ``verify`` answer ends with `` warning: <text>``, the log line is a warning and
  ``/diagnostics`` goes WARN until a verdict without one);
* publishes ``ocv_pose`` (``geometry_msgs/msg/PoseStamped``) each time a view becomes the OCV
  candidate (before its image is asked for; again if it fails and the next one takes its place);
* publishes ``heatmap`` (``sensor_msgs/msg/Image``, ``rgb8``, reliable, depth 1) — forest bundles
  only (an SVM has no heat map: no publisher is created) and while ``publish_heatmap`` is true: per
  verdict with an OCV, the forest's heat map of the OCV image for the class it predicted, drawn over
  the pixels the detector saw (the image aligned and cut to the view's roi, so of that size:
  ``VerifierModel.heatmap_overlay``); header = the OCV image's stamp and frame_id. Drawn after the
  verdict is published and the ``verify`` call answered (the next verification waits for it: a few
  ms); a drawing error is logged as a warning and counted in ``/diagnostics``
  (``heatmap_errors``), never a failed verification;
* publishes ``view_markers`` (``visualization_msgs/msg/MarkerArray``, transient local = latched):
  a DELETEALL, then per view with a pose an arrow coloured by its cross-validated accuracy (red
  ≤ 50 % … green 100 %) and a text label ``<view> <accuracy>``; after each verdict the IOV (blue
  sphere) and the OCV (yellow sphere) of that verdict are highlighted and named in the labels;
* publishes ``/diagnostics`` (``diagnostic_msgs/msg/DiagnosticArray``, 1 Hz): node health, model,
  rig, busy/queued trial, counts, the last trial, verdict and latency, warnings (count, the last
  verdict's; level WARN while the last verdict carried one), for a forest bundle the heat maps
  published and failed (with the last error), and per camera topic the images received and the age
  of the newest;
* serves ``verify`` (``std_srvs/srv/Trigger``): runs one verification now (trial ``verify_<n>``,
  images stamped after the call) and answers when it is done: ``success`` = level OK (the outcome
  is the success class), ``message`` = ``<outcome> iov=<v> ocv=<v> confidence=<c>``,
  ``abstain: iov=<v> ocv=<v> confidence=<c> (<reason>)`` or ``stale: <reason>`` (``<v>`` is ``-``
  when there is none). The verdict is published on ``verdict`` as well.

Which image is used: moving camera — the first image on ``camera_topic`` stamped at or after the
pose answer's arrival plus ``settle_s``; fixed rig — the first image of the view's topic stamped
at or after the trigger's stamp (the node keeps the last ``camera_depth`` messages of each topic,
so an image that arrived before the node asked for it counts; when more arrived since, the oldest
one kept that is stamped after the trigger). Stamps are compared with the node's clock.

Faults: no pose server (1 s grace for discovery, then every view of that verification fails at
once), no answer within ``pose_timeout_s`` (the request is cancelled), an empty plan, no image
within ``image_timeout_s`` (a stalled camera, only stale stamps, no publisher or a type/QoS
mismatch: the reason says which), an undecodable image (the first fresh one decides) — each makes
that view fail and the next-ranked view is tried (``viewsel_ros.runtime.verify.verify``); when no view gives an
image the verdict is STALE with the reasons. A view is asked for at most once per verification,
so a verification ends within about ``n_views × (pose_timeout_s + settle_s + image_timeout_s)``
plus inference. Anything unexpected inside a verification gives a STALE verdict
``internal error: ...`` (logged with its traceback); nothing is dropped silently.

Busy triggers (a ``task_done`` or ``verify`` call while a verification runs): the first one is
queued and runs as soon as the current one ends (its images still must be stamped after its own
trigger); further ones, while one is queued, are answered at once with a STALE verdict
``rejected: busy with trial <current> (trial <queued> is queued)`` (and, for ``verify``,
``success=False`` with message ``stale: rejected: busy with trial ...``). Queueing one keeps a
task executive that triggers right after the previous verdict from losing a trial; rejecting the
rest bounds the backlog.

Parameters (validated at start and on every runtime change; a bad value is refused with the
reason; ``read_only`` ones need a restart): ``model_dir`` (required, read only), ``mode``
(``active``|``static``; default: the bundle's choice — active when ``train`` chose active or
active+fallback, else static; ``active`` is refused for a bundle without an IOV), ``camera_topic`` (read only; empty = fixed rig),
``image_type`` (``raw``|``compressed``, read only), ``pose_service`` (``request_pose``, read
only), ``pose_timeout_s`` (10), ``image_timeout_s`` (2), ``settle_s`` (0), ``min_confidence``
(0, in [0, 1]), ``max_views`` (fallback budget: views classified per verification; 0 = the
bundle's), ``camera_reliability`` (``best_effort``|``reliable``, read only), ``camera_depth`` (5,
read only), ``publish_heatmap`` (true; forest bundles only). A missing or invalid model or a bad
start value: the node does not start and ``main()`` prints one line ``viewsel_ros: cannot start:
...`` and returns 1.

Threading: every callback may run in a ``SingleThreadedExecutor`` (what ``main`` uses); the
verification is an ``async def`` coroutine that awaits rclpy futures (pose answers, images) with
steady-clock deadline timers (``ros.wait_for``), so the executor keeps receiving images meanwhile.
Inference (~10 ms per image) runs in the executor thread. The heat map is a task of the executor
created after the verdict is published; the verification counts as running until it is drawn, so the
model is used by one verification (or its heat map) at a time, with any executor.
"""

from __future__ import annotations

import sys
import threading
import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, Vector3
from nav_msgs.srv import GetPlan
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import ColorRGBA, Header
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from viewsel_ros.bundle import load_model
from viewsel_ros.runtime.model import VerifierModel
from viewsel_ros.errors import ImageError
from viewsel_ros.runtime.verify import ERROR, MODES, OK, STALE, WARN, AcquireFailed, Verdict, stale, verify
from viewsel_ros.nodes import ros
from viewsel_ros.nodes.ros import (EVENT_QOS, LATCHED_QOS, Check, a_string, boolean, camera_qos, declare, image_to_rgb,
                  integer_in, non_negative, now_ns, one_of, pose_stamped, pose_to_msg, positive, probability,
                  rgb_to_image, sleep, stamp_ns, validate_on_set, wait_for)

NODE_NAME = "viewsel_verifier"
IMAGE_TYPES = ("raw", "compressed")
RELIABILITIES = ("best_effort", "reliable")
#: how long a missing pose server may take to be discovered before a view fails
SERVICE_GRACE_S = 1.0
LEVELS = {OK: DiagnosticStatus.OK, ERROR: DiagnosticStatus.ERROR, WARN: DiagnosticStatus.WARN,
          STALE: DiagnosticStatus.STALE}
DIAGNOSTICS_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
#: the heat map image: reliable (matches reliable and best-effort viewers), one image deep
HEATMAP_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)


@dataclass
class _Camera:
    """One subscribed image topic: a short buffer of messages and the coroutines waiting for one."""

    topic: str
    lock: threading.Lock = field(default_factory=threading.Lock)
    buffer: deque = field(default_factory=lambda: deque(maxlen=5))
    waiters: list = field(default_factory=list)
    count: int = 0
    last_rx: float = 0.0  # time.monotonic() of the newest message
    last_stamp: int = 0  # header stamp (ns) of the newest message
    incompatible: str = ""  # the last QoS/type incompatibility reported by the middleware
    sub: Any = None


@dataclass
class _Settings:
    """The runtime parameters, read once per verification."""

    mode: str
    pose_timeout_s: float
    image_timeout_s: float
    settle_s: float
    min_confidence: float
    max_views: int


@dataclass
class _Record:
    """What one verification's ``acquire`` calls measured."""

    wait_s: float = 0.0
    stamps: dict[str, int] = field(default_factory=dict)
    service_missing: str = ""
    #: per view the decoded RGB image and its header frame_id (the OCV's heat map is drawn on it)
    images: dict[str, Any] = field(default_factory=dict)
    frames: dict[str, str] = field(default_factory=dict)


class VerifierNode(Node):
    """The ``viewsel_verifier`` node (see the module docstring for the contract).

    Args:
        node_name: the node's name.
        context: the rclpy context (default: the global one).
        namespace: the node's namespace.
        parameter_overrides: parameters as if given with ``-p`` (tests).

    Raises:
        ValueError: a parameter is missing or invalid (the message names it and the reason).
        ViewselError: the model bundle is missing or invalid (``BundleError``, ``BackboneError``).
    """

    def __init__(self, node_name: str = NODE_NAME, *, context: Any = None, namespace: str | None = None,
                 parameter_overrides: list[Any] | None = None) -> None:
        super().__init__(node_name, context=context, namespace=namespace,
                         parameter_overrides=parameter_overrides)
        try:
            self._setup()
        except BaseException:
            self.destroy_node()
            raise

    # ------------------------------------------------------------------ setup
    def _setup(self) -> None:
        model_dir = declare(self, "model_dir", "", "Model bundle directory (from `viewsel train --out DIR`). "
                            "Required.", read_only=True, check=a_string, dynamic_typing=True)
        if not str(model_dir).strip():
            raise ValueError("parameter 'model_dir' is required: pass -p model_dir:=<bundle directory> "
                             "(made by `viewsel train ... --out DIR`)")
        self.model_dir = str(Path(str(model_dir)).expanduser())
        self.model = load_model(self.model_dir)
        bundle = self.model.bundle
        # one forward pass now, so that the first verification does not pay onnxruntime's first run
        warm = self.model.backbone.empty_batch(1)
        warm[:] = 0.0
        self.model.backbone.run(warm)
        self.views_config = bundle.views
        n_views = len(self.model.views)

        checks: dict[str, Check] = {
            "mode": self._check_mode,
            "pose_timeout_s": positive,
            "image_timeout_s": positive,
            "settle_s": non_negative,
            "min_confidence": probability,
            "max_views": integer_in(0, n_views),
            "publish_heatmap": boolean,
        }
        d = "default: active when the bundle has an IOV, else static"
        declare(self, "mode", self.model.default_mode,
                f"active (IOV image first, then the views it ranks) or static (views by CV accuracy); {d}.",
                check=checks["mode"], dynamic_typing=True)
        camera_topic = declare(self, "camera_topic", "", "A moving camera's image topic; empty = a fixed rig "
                               "(one topic per view, as in the bundle).", read_only=True, check=a_string,
                               dynamic_typing=True)
        image_type = declare(self, "image_type", "raw", "raw (sensor_msgs/msg/Image) or compressed "
                             "(sensor_msgs/msg/CompressedImage).", read_only=True,
                             check=one_of(*IMAGE_TYPES), dynamic_typing=True)
        pose_service = declare(self, "pose_service", "request_pose", "nav_msgs/srv/GetPlan service that moves "
                               "the camera (moving camera only).", read_only=True, check=_non_empty,
                               dynamic_typing=True)
        declare(self, "pose_timeout_s", 10.0, "Seconds to wait for the pose service's answer.",
                check=positive, dynamic_typing=True)
        declare(self, "image_timeout_s", 2.0, "Seconds to wait for a fresh image (after the pose answer "
                "plus settle_s, or after the trigger).", check=positive, dynamic_typing=True)
        declare(self, "settle_s", 0.0, "Seconds after the pose answer before an image counts.",
                check=non_negative, dynamic_typing=True)
        declare(self, "min_confidence", 0.0, "Below this final confidence the verdict abstains (WARN).",
                check=probability, dynamic_typing=True)
        declare(self, "max_views", 0, f"Views classified per verification (fallback budget), 0..{n_views}; "
                "0 = the bundle's.", check=checks["max_views"], dynamic_typing=True)
        reliability = declare(self, "camera_reliability", "best_effort", "Camera subscription reliability: "
                              "best_effort (sensor-data QoS) or reliable.", read_only=True,
                              check=one_of(*RELIABILITIES), dynamic_typing=True)
        depth = declare(self, "camera_depth", 5, "Camera subscription queue depth (sensor-data QoS: 5), "
                        "also the number of messages kept per camera topic.",
                        read_only=True, check=integer_in(1, 1000), dynamic_typing=True)
        declare(self, "publish_heatmap", True, "Publish the forest's heat map of the OCV image on 'heatmap' "
                "(rgb8) after each verdict; ignored for an SVM bundle (no heat maps).",
                check=checks["publish_heatmap"], dynamic_typing=True)
        validate_on_set(self, checks)

        self.moving = bool(camera_topic.strip())
        if self.moving:
            missing = [v.name for v in self.views_config.views if v.pose is None]
            if missing:
                raise ValueError(f"parameter 'camera_topic' = {camera_topic!r}: a moving camera needs every "
                                 f"view's pose, the bundle has none for {missing} (give poses in the views "
                                 "file and retrain, or use a fixed rig: camera_topic:='')")
        self._msg_type = Image if image_type == "raw" else CompressedImage

        self._trigger_group = ReentrantCallbackGroup()
        self._pose_group = MutuallyExclusiveCallbackGroup()
        self._io_group = ReentrantCallbackGroup()

        qos = camera_qos(reliability, depth)
        self._cameras: dict[str, _Camera] = {}
        self._view_camera: dict[str, _Camera] = {}
        topics = [camera_topic.strip()] if self.moving else [v.topic for v in self.views_config.views]
        for topic in topics:
            self._cameras[topic] = self._subscribe_camera(topic, qos)
        for v in self.views_config.views:
            self._view_camera[v.name] = self._cameras[camera_topic.strip() if self.moving else v.topic]

        self._pose_client = None
        if self.moving:
            try:
                self._pose_client = self.create_client(GetPlan, pose_service, callback_group=self._pose_group)
            except Exception as exc:  # rclpy's InvalidServiceNameException and relatives
                raise ValueError(f"parameter 'pose_service' = {pose_service!r}: not a valid service name "
                                 f"({exc})") from None

        self._verdict_pub = self.create_publisher(DiagnosticStatus, "verdict", EVENT_QOS)
        self._ocv_pub = self.create_publisher(PoseStamped, "ocv_pose", EVENT_QOS)
        self._marker_pub = self.create_publisher(MarkerArray, "view_markers", LATCHED_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
        # only a forest explains itself with a heat map: for an SVM bundle there is no such topic
        self._heatmap_pub = (self.create_publisher(Image, "heatmap", HEATMAP_QOS) if self.model.has_heatmaps
                             else None)
        self._trigger_sub = self.create_subscription(Header, "task_done", self._on_task_done, EVENT_QOS,
                                                     callback_group=self._trigger_group)
        self._verify_srv = self.create_service(Trigger, "verify", self._on_verify,
                                               callback_group=self._trigger_group)
        self._diag_timer = self.create_timer(1.0, self._publish_diagnostics)

        self._lock = threading.Lock()
        self._active: str | None = None
        self._queued: str | None = None
        self._gate: Future | None = None
        self._counter = 0
        self.stats: dict[str, Any] = {"verifications": 0, "stale": 0, "rejected": 0, "last_trial": "",
                                      "last_level": "", "last_message": "", "last_latency_ms": 0.0,
                                      "last_wait_ms": 0.0, "warnings": 0, "last_warning": "", "heatmaps": 0,
                                      "heatmap_errors": 0, "last_heatmap_error": ""}
        self.last_verdict: Verdict | None = None
        self._publish_markers(None)
        rig = (f"moving camera on {self._cameras[topics[0]].topic} via {self._pose_client.service_name}"
               if self.moving and self._pose_client is not None else f"fixed rig of {len(topics)} camera topics")
        self.get_logger().info(
            f"model {self.model_dir}: {n_views} views, classes {list(bundle.classes)}, bundle mode "
            f"{self.model.mode}, iov {self.model.iov or '-'}; mode {self.get_parameter('mode').value}; {rig}")

    def _subscribe_camera(self, topic: str, qos: QoSProfile) -> _Camera:
        cam = _Camera(topic=topic, buffer=deque(maxlen=max(1, int(qos.depth))))
        events = SubscriptionEventCallbacks(incompatible_qos=lambda e, c=cam: self._on_incompatible(c, "QoS", e),
                                            incompatible_type=lambda e, c=cam: self._on_incompatible(c, "type", e))
        try:
            cam.sub = self.create_subscription(self._msg_type, topic, lambda m, c=cam: self._on_image(c, m), qos,
                                               callback_group=self._io_group, event_callbacks=events)
        except Exception as exc:  # InvalidTopicNameException and relatives
            raise ValueError(f"camera topic {topic!r} is not a valid topic name ({exc})") from None
        cam.topic = cam.sub.topic_name
        return cam

    def _check_mode(self, value: Any) -> str:
        if value not in MODES:
            return f"must be one of {list(MODES)}"
        if value == "active" and not self.model.iov:
            return ("the bundle has no IOV (it was trained for static selection): use mode static or "
                    "retrain with active selection")
        return ""

    def _settings(self) -> _Settings:
        p = {name: self.get_parameter(name).value for name in
             ("mode", "pose_timeout_s", "image_timeout_s", "settle_s", "min_confidence", "max_views")}
        return _Settings(mode=str(p["mode"]), pose_timeout_s=float(p["pose_timeout_s"]),
                         image_timeout_s=float(p["image_timeout_s"]), settle_s=float(p["settle_s"]),
                         min_confidence=float(p["min_confidence"]), max_views=int(p["max_views"]))

    # ------------------------------------------------------------------ cameras
    def _on_image(self, cam: _Camera, msg: Any) -> None:
        stamp = stamp_ns(msg.header.stamp)
        with cam.lock:
            cam.count += 1
            cam.last_rx = time.monotonic()
            cam.last_stamp = stamp
            cam.buffer.append((stamp, msg))
            ready = [w for w in cam.waiters if stamp >= w[0]]
            for w in ready:
                cam.waiters.remove(w)
        for _, fut in ready:
            fut.set_result((stamp, msg))

    def _on_incompatible(self, cam: _Camera, what: str, event: Any) -> None:
        cam.incompatible = f"incompatible {what} with a publisher ({event})"
        self.get_logger().warning(f"{cam.topic}: {cam.incompatible}")

    async def _fresh_image(self, cam: _Camera, since_ns: int, timeout_s: float, rec: _Record,
                           after: str) -> tuple[int, Any]:
        """The first message on ``cam`` stamped at or after ``since_ns`` (buffered or to come)."""
        fut: Future | None = None
        with cam.lock:
            hit = next(((s, m) for s, m in cam.buffer if s >= since_ns), None)
            count0 = cam.count
            if hit is None:
                fut = Future()
                waiter = (since_ns, fut)
                cam.waiters.append(waiter)
        if hit is not None:
            return hit
        assert fut is not None
        t = time.perf_counter()
        try:
            done = await wait_for(self, fut, timeout_s, self._io_group)
        finally:
            rec.wait_s += time.perf_counter() - t
            with cam.lock:
                if waiter in cam.waiters:
                    cam.waiters.remove(waiter)
        if not done:
            raise AcquireFailed(self._no_image_reason(cam, since_ns, timeout_s, after, count0))
        return fut.result()

    def _no_image_reason(self, cam: _Camera, since_ns: int, timeout_s: float, after: str, count0: int) -> str:
        with cam.lock:
            count, last_rx, last_stamp = cam.count, cam.last_rx, cam.last_stamp
        if count == 0:
            return f"no image on {cam.topic} within {timeout_s:g} s: none received since start ({self._hint(cam)})"
        if count == count0:
            return (f"camera on {cam.topic} stalled: no image within {timeout_s:g} s "
                    f"(last one {time.monotonic() - last_rx:.1f} s ago)")
        return (f"stale images on {cam.topic}: none stamped after {after} within {timeout_s:g} s "
                f"(the newest is stamped {(since_ns - last_stamp) / 1e9:.2f} s too early)")

    def _hint(self, cam: _Camera) -> str:
        if cam.incompatible:
            return cam.incompatible
        try:
            infos = self.get_publishers_info_by_topic(cam.topic)
        except Exception:
            infos = []
        if not infos:
            return "no publisher"
        want = "sensor_msgs/msg/Image" if self._msg_type is Image else "sensor_msgs/msg/CompressedImage"
        types = sorted({i.topic_type for i in infos})
        if want not in types:
            return f"the publisher sends {', '.join(types)}, image_type wants {want}"
        return f"{len(infos)} publisher(s): check their QoS against camera_reliability"

    # ------------------------------------------------------------------ acquiring a view
    async def _acquire(self, view: str, trigger_ns: int, s: _Settings, rec: _Record) -> Any:
        cam = self._view_camera[view]
        if self.moving:
            answered = await self._move_camera(view, s, rec)
            since, timeout = answered + int(s.settle_s * 1e9), s.settle_s + s.image_timeout_s
            after = "the pose answer" + (f" + settle_s {s.settle_s:g} s" if s.settle_s else "")
        else:
            since, timeout, after = trigger_ns, s.image_timeout_s, "the trigger"
        stamp, msg = await self._fresh_image(cam, since, timeout, rec, after)
        try:
            rgb = image_to_rgb(msg, where=f"{cam.topic} ({view})")
        except ImageError as exc:
            raise AcquireFailed(f"undecodable image on {cam.topic}: {exc.problem}") from None
        rec.stamps[view] = stamp
        rec.images[view] = rgb
        rec.frames[view] = str(msg.header.frame_id)
        return rgb

    async def _move_camera(self, view: str, s: _Settings, rec: _Record) -> int:
        """Ask the pose service to move the camera to ``view``; the node-clock time of the answer."""
        client = self._pose_client
        assert client is not None
        name = client.service_name
        if rec.service_missing:
            raise AcquireFailed(rec.service_missing)
        t = time.perf_counter()
        try:
            if not client.service_is_ready():
                grace = min(s.pose_timeout_s, SERVICE_GRACE_S)
                while not client.service_is_ready() and time.perf_counter() - t < grace:
                    await sleep(self, 0.05, self._io_group)
                if not client.service_is_ready():
                    rec.service_missing = f"pose service {name} is not available (no server)"
                    raise AcquireFailed(rec.service_missing)
            pose = self.model.pose(view)
            req = GetPlan.Request()
            req.goal = pose_stamped(pose, self.views_config.frame_id, now_ns(self))
            req.tolerance = 0.0
            fut = client.call_async(req)
            done = await wait_for(self, fut, s.pose_timeout_s, self._io_group)
        finally:
            rec.wait_s += time.perf_counter() - t
        if not done:
            client.remove_pending_request(fut)
            fut.cancel()
            raise AcquireFailed(f"pose service {name} did not answer within {s.pose_timeout_s:g} s")
        if fut.cancelled() or fut.exception() is not None:
            raise AcquireFailed(f"pose service {name} call failed: {fut.exception()}")
        if not fut.result().plan.poses:
            raise AcquireFailed(f"unreachable: pose service {name} answered an empty plan")
        return now_ns(self)

    def _on_choice(self, view: str, role: str) -> None:
        if role != "ocv":
            return
        pose = self.model.pose(view)
        if pose is not None:
            self._ocv_pub.publish(pose_stamped(pose, self.views_config.frame_id, now_ns(self)))

    # ------------------------------------------------------------------ triggers
    def _next_trial(self, prefix: str) -> str:
        with self._lock:
            self._counter += 1
            return f"{prefix}_{self._counter:04d}"

    async def _on_task_done(self, msg: Header) -> None:
        t0 = time.perf_counter()
        trial = msg.frame_id.strip() or self._next_trial("trial")
        await self._run(trial, stamp_ns(msg.stamp) or now_ns(self), t0)

    async def _on_verify(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        t0 = time.perf_counter()
        verdict = await self._run(self._next_trial("verify"), now_ns(self), t0)
        response.success = verdict.level == OK
        response.message = verdict.message
        return response

    async def run_verification(self, trial: str, trigger_ns: int | None = None) -> Verdict:
        """Run (or queue, or reject: see the busy policy) one verification; publishes and returns
        its verdict. For use from another ``async`` callback of this node's executor."""
        return await self._run(trial, now_ns(self) if trigger_ns is None else trigger_ns, time.perf_counter())

    async def _run(self, trial: str, trigger_ns: int, t0: float) -> Verdict:
        gate: Future | None = None
        rejection = ""
        with self._lock:
            if self._active is None:
                self._active = trial
            elif self._queued is None:
                self._queued = trial
                gate = self._gate = Future()
            else:
                rejection = f"rejected: busy with trial {self._active} (trial {self._queued} is queued)"
                self.stats["rejected"] += 1
        if rejection:
            verdict = stale(trial, str(self.get_parameter("mode").value), rejection, t0)
            try:
                self._publish_verdict(verdict, record=False)
            except Exception:
                self.get_logger().error(f"trial {trial}: rejection not published\n{traceback.format_exc()}")
            return verdict
        queued_s = 0.0
        if gate is not None:
            tq = time.perf_counter()
            await gate  # the running verification hands over to this one when it ends
            queued_s = time.perf_counter() - tq
        handed_over = False
        try:
            rec: _Record | None = None
            try:
                verdict, rec = await self._verify_now(trial, trigger_ns, t0)
                if gate is not None:
                    verdict.extra["queued_ms"] = f"{1000 * queued_s:.1f}"
            except Exception as exc:  # never let a verification take the executor down
                self.get_logger().error(f"trial {trial}: internal error\n{traceback.format_exc()}")
                verdict = stale(trial, str(self.get_parameter("mode").value),
                                f"internal error: {type(exc).__name__}: {exc}", t0)
            try:
                self._publish_verdict(verdict)
            except Exception:  # e.g. the context is shutting down: say so, do not crash the executor
                self.get_logger().error(f"trial {trial}: verdict not published\n{traceback.format_exc()}")
            try:
                handed_over = self._schedule_heatmap(verdict, rec)
            except Exception:  # a courtesy output: the verdict is out, the node goes on
                self.get_logger().warning(f"trial {trial}: heatmap not scheduled\n{traceback.format_exc()}")
        finally:
            if not handed_over:
                self._release()
        return verdict

    def _release(self) -> None:
        """End the running verification: the queued one (if any) runs next."""
        with self._lock:
            nxt, self._gate = self._gate, None
            self._active, self._queued = self._queued, None
        if nxt is not None:
            nxt.set_result(None)
            if self.executor is not None:
                self.executor.wake()

    async def _verify_now(self, trial: str, trigger_ns: int, t0: float) -> tuple[Verdict, _Record]:
        s = self._settings()
        rec = _Record()
        extractor = getattr(self.model, "extractor", None)
        cnn0 = getattr(extractor, "forward_images_", None)

        async def acquire(view: str) -> Any:
            return await self._acquire(view, trigger_ns, s, rec)

        verdict = await verify(self.model, acquire, trial=trial, mode=s.mode, min_confidence=s.min_confidence,
                               max_views=s.max_views or None, t0=t0, on_choice=self._on_choice)
        verdict.wait_ms = 1000 * rec.wait_s
        verdict.extra["rig"] = "moving" if self.moving else "fixed"
        if cnn0 is not None:  # images that went through the CNN for this verdict
            verdict.extra["cnn_images"] = str(extractor.forward_images_ - cnn0)
        for view, ns in rec.stamps.items():
            verdict.extra[f"stamp_{view}"] = str(ns)
        return verdict, rec

    # ------------------------------------------------------------------ heat map
    def _schedule_heatmap(self, verdict: Verdict, rec: _Record | None) -> bool:
        """Draw and publish the OCV's heat map after this callback (a task of the executor), so the
        verdict and the ``verify`` answer go out first. Returns True when a task was created: it
        then ends the verification (:meth:`_release`) when it is done, so the model is never used
        by two verifications at once and a queued one waits for the drawing (a few ms)."""
        if (self._heatmap_pub is None or rec is None or verdict.level == STALE or not verdict.ocv
                or verdict.ocv not in rec.images):
            return False
        try:
            if not bool(self.get_parameter("publish_heatmap").value):
                return False
        except Exception:  # the node is being destroyed
            return False
        job = (verdict.trial, verdict.ocv, rec.images[verdict.ocv], rec.stamps.get(verdict.ocv, 0),
               rec.frames.get(verdict.ocv, ""))
        executor = self.executor
        if executor is None:  # not spun by an executor (cannot happen inside a callback): draw now
            self._publish_heatmap(*job)
            return False
        try:
            executor.create_task(self._heatmap_task, *job)
        except Exception as exc:  # an executor shutting down: draw now rather than lose the slot
            self.get_logger().warning(f"trial {verdict.trial}: heatmap not scheduled ({exc}); drawing it now")
            self._publish_heatmap(*job)
            return False
        return True

    def _heatmap_task(self, trial: str, view: str, image: Any, stamp: int, frame_id: str) -> None:
        try:
            self._publish_heatmap(trial, view, image, stamp, frame_id)
        finally:
            self._release()

    def _publish_heatmap(self, trial: str, view: str, image: Any, stamp: int, frame_id: str) -> None:
        """Publish ``view``'s heat map of ``image`` on ``heatmap``; never raises (a failure is
        logged and counted: the verdict is already out)."""
        pub = self._heatmap_pub
        if pub is None:
            return
        try:
            # the OCV is usually the last image classified: its features are cached (no CNN pass)
            rgb = self.model.heatmap_overlay(view, image)
            pub.publish(rgb_to_image(rgb, stamp, frame_id))
        except Exception as exc:  # a courtesy output: never fail or crash a verification for it
            problem = f"{type(exc).__name__}: {exc}"
            with self._lock:
                self.stats["heatmap_errors"] += 1
                self.stats["last_heatmap_error"] = f"trial {trial}: {problem}"
            self.get_logger().warning(f"trial {trial}: heatmap of {view} not published: {problem}")
            return
        with self._lock:
            self.stats["heatmaps"] += 1

    # ------------------------------------------------------------------ output
    def _publish_verdict(self, verdict: Verdict, record: bool = True) -> None:
        """Publish ``verdict``; ``record`` = it counts as the last verification (not a rejection)."""
        status = DiagnosticStatus(level=LEVELS[verdict.level], name=f"viewsel/{verdict.trial}",
                                  message=verdict.status_message, hardware_id=self.get_fully_qualified_name())
        status.values = [KeyValue(key=k, value=v) for k, v in verdict.values().items()]
        self._verdict_pub.publish(status)
        if not record:
            self.get_logger().warning(f"trial {verdict.trial}: {verdict.message}")
            return
        with self._lock:
            self.last_verdict = verdict
            self.stats["verifications"] += 1
            self.stats["stale"] += verdict.level == STALE
            self.stats["warnings"] += bool(verdict.warning)
            self.stats.update(last_trial=verdict.trial, last_level=verdict.level, last_message=verdict.message,
                              last_latency_ms=verdict.latency_ms, last_wait_ms=verdict.wait_ms,
                              last_warning=verdict.warning)
        if verdict.level != STALE:
            self._publish_markers(verdict)
        line = (f"trial {verdict.trial}: {verdict.message} ({verdict.latency_ms:.0f} ms, "
                f"waiting {verdict.wait_ms:.0f} ms, views {','.join(verdict.views_used) or '-'})")
        # (rclpy refuses one call site logging at different severities: two call sites)
        if verdict.level in (STALE, WARN) or verdict.warning:
            self.get_logger().warning(line)
        else:
            self.get_logger().info(line)

    def _publish_markers(self, verdict: Verdict | None) -> None:
        try:
            self._marker_pub.publish(self.markers(verdict))
        except Exception as exc:  # markers are a courtesy; never fail a verification for them
            self.get_logger().warning(f"view_markers not published: {exc}")

    def markers(self, verdict: Verdict | None = None) -> MarkerArray:
        """The ``view_markers`` array: arrows coloured by CV accuracy, labels, IOV/OCV highlights."""
        frame = self.views_config.frame_id
        accuracy = _view_accuracies(self.model)
        iov = verdict.iov if verdict is not None else ""
        ocv = verdict.ocv if verdict is not None else ""
        out = [Marker(header=Header(frame_id=frame), ns="", id=0, action=Marker.DELETEALL)]
        for i, v in enumerate(self.views_config.views):
            if v.pose is None:
                continue
            acc = accuracy.get(v.name, 0.0)
            t = min(1.0, max(0.0, (acc - 0.5) / 0.5))
            arrow = Marker(header=Header(frame_id=frame), ns="viewsel/views", id=i, type=Marker.ARROW,
                           action=Marker.ADD, pose=pose_to_msg(v.pose),
                           scale=Vector3(x=0.08, y=0.012, z=0.012),
                           color=ColorRGBA(r=1.0 - t, g=t, b=0.1, a=0.9))
            label_pose = pose_to_msg(v.pose)
            label_pose.position.z += 0.04
            tags = "".join(f" {tag}" for tag, name in (("IOV", iov), ("OCV", ocv)) if name == v.name)
            label = Marker(header=Header(frame_id=frame), ns="viewsel/labels", id=i,
                           type=Marker.TEXT_VIEW_FACING, action=Marker.ADD, pose=label_pose,
                           scale=Vector3(x=0.0, y=0.0, z=0.025), color=ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0),
                           text=f"{v.name} {acc:.0%}{tags}")
            out += [arrow, label]
        for k, (name, colour, size) in enumerate(((iov, ColorRGBA(r=0.2, g=0.4, b=1.0, a=0.6), 0.05),
                                                  (ocv, ColorRGBA(r=1.0, g=0.85, b=0.0, a=0.6), 0.07))):
            if not name or self.model.pose(name) is None:
                continue
            out.append(Marker(header=Header(frame_id=frame), ns="viewsel/chosen", id=k, type=Marker.SPHERE,
                              action=Marker.ADD, pose=pose_to_msg(self.model.pose(name)),
                              scale=Vector3(x=size, y=size, z=size), color=colour,
                              text="IOV" if k == 0 else "OCV"))
        return MarkerArray(markers=out)

    def _publish_diagnostics(self) -> None:
        with self._lock:
            stats, active, queued = dict(self.stats), self._active, self._queued
        level = DiagnosticStatus.OK
        message = f"busy with trial {active}" if active else "ready"
        if stats["last_level"] == STALE:
            level, message = DiagnosticStatus.WARN, f"last verification could not verify: {stats['last_message']}"
        elif stats["last_warning"]:
            level, message = DiagnosticStatus.WARN, f"last verdict carried a warning: {stats['last_warning']}"
        values = {"model_dir": self.model_dir, "bundle_mode": self.model.mode, "iov": self.model.iov or "",
                  "mode": str(self.get_parameter("mode").value), "views": ",".join(self.model.views),
                  "rig": "moving" if self.moving else "fixed", "busy_with": active or "", "queued": queued or "",
                  "verifications": str(stats["verifications"]), "stale": str(stats["stale"]),
                  "rejected": str(stats["rejected"]), "last_trial": stats["last_trial"],
                  "last_verdict": stats["last_message"], "last_latency_ms": f"{stats['last_latency_ms']:.1f}",
                  "last_wait_ms": f"{stats['last_wait_ms']:.1f}", "warnings": str(stats["warnings"]),
                  "last_warning": stats["last_warning"]}
        if self._heatmap_pub is not None:
            values.update(publish_heatmap=str(bool(self.get_parameter("publish_heatmap").value)).lower(),
                          heatmaps=str(stats["heatmaps"]), heatmap_errors=str(stats["heatmap_errors"]),
                          last_heatmap_error=stats["last_heatmap_error"])
        now = time.monotonic()
        for cam in self._cameras.values():
            with cam.lock:
                count, last_rx = cam.count, cam.last_rx
            values[f"images {cam.topic}"] = str(count)
            values[f"image_age_s {cam.topic}"] = f"{now - last_rx:.1f}" if count else "never"
        status = DiagnosticStatus(level=level, name=f"{self.get_name()}: verifier", message=message,
                                  hardware_id=self.model_dir,
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        header = Header(stamp=ros.to_stamp(now_ns(self)))
        self._diag_pub.publish(DiagnosticArray(header=header, status=[status]))


def _non_empty(v: Any) -> str:
    return "" if isinstance(v, str) and v.strip() else "must be a non-empty string"


def _view_accuracies(model: VerifierModel) -> dict[str, float]:
    """Per view cross-validated accuracy from the bundle (training cv, else the selection scores)."""
    per_view = (model.bundle.training.get("cv") or {}).get("per_view") or {}
    scores = model.bundle.selection.get("scores") or {}
    out = {}
    for v in model.views:
        entry = per_view.get(v)
        acc = entry.get("accuracy") if isinstance(entry, dict) else None
        out[v] = float(acc if acc is not None else scores.get(v, 0.0))
    return out


def main(args: list[str] | None = None) -> int:
    """Run the verifier node (console script ``verifier``); returns the exit code."""
    return ros.run_node(VerifierNode, args)


if __name__ == "__main__":
    sys.exit(main())
