"""In-process peers of the verifier node for tests and the benchmark: real rclpy nodes, no mocks.

* :class:`RosHarness` — a private ``Context``, executors spinning in threads, clean shutdown
  (executors shut down and threads joined before the context goes), exceptions raised in a
  spin thread kept in ``errors`` so that a test can assert there were none.
* :class:`Scene` — the trial the cameras show: one RGB image per view (from the drawn rig).
* :class:`FixedRigCamera` — one camera per view, publishing the scene on the views' topics at a
  rate with fresh stamps; per-view faults ``stall``, ``stale`` (stamps ``stale_s`` in the past),
  ``corrupt`` (undecodable data).
* :class:`MovingCamera` — serves ``nav_msgs/srv/GetPlan``: "moves" a virtual camera to the stored
  view whose pose is nearest the goal (after ``motion_s``), answers with a one-pose plan, and
  publishes that view's image on one topic at a rate. Before the answer the camera still shows the
  previous view, as a real one would. Faults: ``serve=False`` (no service), ``delay_s`` per view or
  for all (slow answer), ``unreachable`` views (empty plan), ``camera_fault``
  (``stall``/``stale``/``corrupt``). A newer request pre-empts an older one still moving (the
  older one is answered with an empty plan and does not move the camera).
* :class:`Executive` — a task executive: publishes ``task_done``, records ``verdict`` and
  ``ocv_pose``, calls the ``verify`` service, sets parameters through the parameter service.
"""

from __future__ import annotations

import array
import math
import os
import subprocess
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.srv import GetPlan
from rcl_interfaces.srv import SetParameters
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from viewsel_ros.contract import ViewsConfig
from viewsel_ros.nodes.harness import LiveHarness, wait_until  # noqa: F401  (re-exported for the tests)
from viewsel_ros.nodes.ros import (EVENT_QOS, LATCHED_QOS, camera_qos, now_ns, rgb_to_compressed, rgb_to_image,
                                   sleep, to_stamp)


RosHarness = LiveHarness  # the package's in-process runner (viewsel_ros.nodes.harness)


class Scene:
    """The trial the cameras show: ``images[view]`` RGB arrays (swap them with :meth:`show`)."""

    def __init__(self, images: dict[str, np.ndarray] | None = None) -> None:
        self._lock = threading.Lock()
        self._images: dict[str, np.ndarray] = dict(images or {})
        self.version = 0

    def show(self, images: dict[str, np.ndarray]) -> None:
        with self._lock:
            self._images = dict(images)
            self.version += 1

    def get(self, view: str) -> tuple[int, np.ndarray | None]:
        with self._lock:
            return self.version, self._images.get(view)


class _Frames:
    """Ready-made messages of a scene (encoded once per scene version), restamped on publish."""

    def __init__(self, scene: Scene, image_type: str) -> None:
        self.scene = scene
        self.image_type = image_type
        self._cache: dict[str, tuple[int, Any]] = {}

    def message(self, view: str, stamp: int, fault: str = "", frame_id: str = "camera") -> Any:
        version, rgb = self.scene.get(view)
        if rgb is None:
            return None
        cached = self._cache.get(view)
        if cached is None or cached[0] != version:
            msg = (rgb_to_image(rgb, 0, frame_id) if self.image_type == "raw"
                   else rgb_to_compressed(rgb, 0, frame_id))
            cached = (version, msg)
            self._cache[view] = cached
        msg = cached[1]
        if fault == "corrupt":
            msg = _corrupt(msg)
        msg.header.stamp = to_stamp(stamp)
        return msg


def _corrupt(msg: Any) -> Any:
    if isinstance(msg, Image):
        bad = Image(header=Header(frame_id=msg.header.frame_id), height=msg.height, width=msg.width,
                    encoding=msg.encoding, step=msg.step, is_bigendian=0)
        bad.data = array.array("B", bytes(len(msg.data) // 3))  # truncated: too few bytes for the size
        return bad
    bad = CompressedImage(header=Header(frame_id=msg.header.frame_id), format=msg.format)
    bad.data = array.array("B", b"\xff\xd8" + bytes(range(256)) * 4)  # a JPEG header, then garbage
    return bad


class FixedRigCamera(Node):
    """One camera per view on the views' topics, publishing the scene at ``rate_hz``.

    Attributes:
        faults: ``{view: "stall" | "stale" | "corrupt"}`` (change it at any time).
        published: images published per view.
    """

    def __init__(self, views: ViewsConfig, scene: Scene, *, context: Context, rate_hz: float = 10.0,
                 image_type: str = "raw", reliability: str = "best_effort", stale_s: float = 5.0,
                 name: str = "fake_fixed_rig") -> None:
        super().__init__(name, context=context)
        self.views = views
        self.frames = _Frames(scene, image_type)
        self.faults: dict[str, str] = {}
        self.stale_s = stale_s
        self.published = {v.name: 0 for v in views.views}
        msg_type = Image if image_type == "raw" else CompressedImage
        qos = camera_qos(reliability)
        self.pubs = {v.name: self.create_publisher(msg_type, v.topic, qos) for v in views.views}
        self.timer = self.create_timer(1.0 / rate_hz, self._tick)

    def _tick(self) -> None:
        now = now_ns(self)
        for view, pub in self.pubs.items():
            fault = self.faults.get(view, "")
            if fault == "stall":
                continue
            stamp = now - int(self.stale_s * 1e9) if fault == "stale" else now
            msg = self.frames.message(view, stamp, fault)
            if msg is not None:
                pub.publish(msg)
                self.published[view] += 1


class MovingCamera(Node):
    """A pose server plus the camera it moves (see the module docstring).

    Attributes:
        requests: ``(view, goal PoseStamped, start PoseStamped, tolerance)`` per request received.
        answers: ``(view, node-clock ns of the answer, reached)`` per answer sent.
        delay_s: extra seconds before answering, per view (key ``"*"`` for every view).
        unreachable: views answered with an empty plan.
        camera_fault: ``""``, ``"stall"``, ``"stale"`` or ``"corrupt"``.
        current: the view the camera shows.
    """

    def __init__(self, views: ViewsConfig, scene: Scene, *, context: Context, camera_topic: str = "camera/image",
                 service: str = "request_pose", rate_hz: float = 20.0, motion_s: float = 0.05,
                 image_type: str = "raw", serve: bool = True, stale_s: float = 5.0,
                 name: str = "fake_moving_camera") -> None:
        super().__init__(name, context=context)
        self.views = views
        self.frames = _Frames(scene, image_type)
        self.motion_s = motion_s
        self.stale_s = stale_s
        self.delay_s: dict[str, float] = {}
        self.unreachable: set[str] = set()
        self.camera_fault = ""
        self.current = views.views[0].name
        self.requests: list[tuple[str, PoseStamped, PoseStamped, float]] = []
        self.answers: list[tuple[str, int, bool]] = []
        self.published = 0
        self._seq = 0
        self._group = ReentrantCallbackGroup()
        msg_type = Image if image_type == "raw" else CompressedImage
        self.pub = self.create_publisher(msg_type, camera_topic, camera_qos())
        self.srv = (self.create_service(GetPlan, service, self._on_request, callback_group=self._group)
                    if serve else None)
        self.timer = self.create_timer(1.0 / rate_hz, self._tick, callback_group=self._group)

    def nearest(self, goal: PoseStamped) -> str:
        p = goal.pose.position
        best, dist = "", math.inf
        for v in self.views.views:
            if v.pose is None:
                continue
            d = math.dist((p.x, p.y, p.z), v.pose.position)
            if d < dist:
                best, dist = v.name, d
        return best

    async def _on_request(self, request: GetPlan.Request, response: GetPlan.Response) -> GetPlan.Response:
        view = self.nearest(request.goal)
        self.requests.append((view, request.goal, request.start, float(request.tolerance)))
        self._seq += 1
        seq = self._seq
        response.plan.header.frame_id = request.goal.header.frame_id
        if view in self.unreachable:
            self.answers.append((view, now_ns(self), False))
            return response
        await sleep(self, self.motion_s + self.delay_s.get(view, self.delay_s.get("*", 0.0)), self._group)
        if seq != self._seq:  # pre-empted by a newer request: this motion was abandoned
            self.answers.append((view, now_ns(self), False))
            return response
        self.current = view
        response.plan.header.stamp = to_stamp(now_ns(self))
        response.plan.poses = [request.goal]
        self.answers.append((view, now_ns(self), True))
        return response

    def _tick(self) -> None:
        if self.camera_fault == "stall":
            return
        now = now_ns(self)
        stamp = now - int(self.stale_s * 1e9) if self.camera_fault == "stale" else now
        msg = self.frames.message(self.current, stamp, self.camera_fault)
        if msg is not None:
            self.pub.publish(msg)
            self.published += 1


class Executive(Node):
    """A task executive: triggers verifications and records what the verifier publishes.

    Args:
        target: the verifier's fully qualified node name (for its parameter service).
    """

    def __init__(self, *, context: Context, target: str = "/viewsel_verifier", name: str = "fake_executive") -> None:
        super().__init__(name, context=context)
        self._cond = threading.Condition()
        self.verdicts: list[DiagnosticStatus] = []
        self.ocv_poses: list[PoseStamped] = []
        self.diagnostics: list[DiagnosticArray] = []
        self.trigger_pub = self.create_publisher(Header, "task_done", EVENT_QOS)
        self.create_subscription(DiagnosticStatus, "verdict", self._record(self.verdicts), EVENT_QOS)
        self.create_subscription(PoseStamped, "ocv_pose", self._record(self.ocv_poses), EVENT_QOS)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._record(self.diagnostics), 10)
        self.verify_client = self.create_client(Trigger, "verify")
        self.param_client = self.create_client(SetParameters, f"{target}/set_parameters")

    def _record(self, into: list) -> Callable[[Any], None]:
        def callback(msg: Any) -> None:
            with self._cond:
                into.append(msg)
                self._cond.notify_all()
        return callback

    # --------------------------------------------------------------- discovery
    def wait_connected(self, timeout: float = 10.0, cameras: Iterable[Any] = ()) -> None:
        """Until the verifier's trigger subscription, verdict publisher and verify service are
        matched (and each given camera publisher has a subscriber)."""
        cams = list(cameras)
        ok = wait_until(lambda: (self.trigger_pub.get_subscription_count() > 0
                                 and self.count_publishers("verdict") > 0
                                 and self.verify_client.service_is_ready()
                                 and all(p.get_subscription_count() > 0 for p in cams)), timeout)
        assert ok, "the verifier was not discovered in time"
        time.sleep(0.05)  # let the reverse direction (verdict -> us) settle as well

    # --------------------------------------------------------------- triggers
    def trigger(self, trial: str, stamp: int | None = None) -> None:
        self.trigger_pub.publish(Header(frame_id=trial, stamp=to_stamp(now_ns(self) if stamp is None else stamp)))

    def wait_verdict(self, trial: str, timeout: float = 15.0) -> DiagnosticStatus:
        name = f"viewsel/{trial}"
        with self._cond:
            ok = self._cond.wait_for(lambda: any(v.name == name for v in self.verdicts), timeout)
            assert ok, f"no verdict for {trial} within {timeout} s (got {[v.name for v in self.verdicts]})"
            return next(v for v in self.verdicts if v.name == name)

    def wait_for(self, predicate: Callable[[], Any], timeout: float) -> Any:
        with self._cond:
            return self._cond.wait_for(predicate, timeout)

    def call_verify(self, timeout: float = 15.0) -> Trigger.Response:
        return self._call(self.verify_client, Trigger.Request(), timeout)

    def set_parameter(self, name: str, value: Any, timeout: float = 5.0) -> Any:
        """Set one verifier parameter through its parameter service; the SetParametersResult."""
        assert wait_until(self.param_client.service_is_ready, timeout), "no parameter service"
        req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        return self._call(self.param_client, req, timeout).results[0]

    @staticmethod
    def _call(client: Any, request: Any, timeout: float) -> Any:
        return call_service(client, request, timeout)


def call_service(client: Any, request: Any, timeout: float) -> Any:
    """Call ``client`` from a thread that is not spinning; the response (fails after ``timeout`` s)."""
    done = threading.Event()
    fut = client.call_async(request)
    fut.add_done_callback(lambda _: done.set())
    assert done.wait(timeout), f"{client.service_name}: no answer within {timeout} s"
    return fut.result()


def values(status: DiagnosticStatus) -> dict[str, str]:
    """A DiagnosticStatus' key/values as a dict."""
    return {kv.key: kv.value for kv in status.values}


def marker_subscriber(node: Node, into: list) -> Any:
    """Subscribe ``node`` to ``view_markers`` with the latched QoS (a late joiner)."""
    return node.create_subscription(MarkerArray, "view_markers", into.append, LATCHED_QOS)


__all__ = ["RosHarness", "Scene", "FixedRigCamera", "MovingCamera", "Executive", "values", "wait_until",
           "marker_subscriber"]


# ----------------------------------------------------------------------------- node subprocesses
REPO = Path(__file__).resolve().parents[1]


def node_env() -> dict[str, str]:
    """The environment of a node started as a real subprocess: this process's (LD_LIBRARY_PATH and
    conftest's ROS isolation, ROS_AUTOMATIC_DISCOVERY_RANGE and ROS_DOMAIN_ID, kept), the repo on
    PYTHONPATH, unbuffered output (so a test can wait for a line)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def wait_for_output(proc: subprocess.Popen, text: str, timeout_s: float = 30.0) -> str:
    """Read ``proc``'s stdout until a line holds ``text`` (or it exits, or ``timeout_s``); what was read."""
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout_s
    seen = ""
    while text not in seen and time.monotonic() < deadline and proc.poll() is None:
        seen += proc.stdout.readline()
    return seen


# ----------------------------------------------------------------------------- live accuracy bounds
def nested_accuracy(bundle: Any, mode: str, max_views: int = 0) -> tuple[float, int]:
    """The nested cross-validated accuracy that ``train`` measured for the configuration a verifier
    runs (``mode`` ``static`` or ``active``, ``max_views`` views at most; 0 = the bundle's fallback
    budget), read from the bundle manifest's training summary, and the number of trials it was
    measured on: ``(accuracy, trials)``."""
    training = bundle.training
    budget = int(max_views) or int(bundle.selection.get("fallback_budget", 1))
    if mode == "static":
        assert budget == 1, "static selection with fallback views was not evaluated by train"
        return float(training["cv"]["static"]["accuracy"]), int(training["trials"])
    active = training.get("active")
    assert active, "the bundle has no nested active figures (trained with active=False?)"
    return float(active["fallback"][str(budget)]), int(training["trials"])


def fewest_right(n: int, accuracy: float, trials: int, alpha: float = 1e-3) -> int:
    """The lower bound on right verdicts among ``n`` independent live trials of a verifier whose
    nested CV accuracy was ``accuracy`` on ``trials`` training trials: the largest ``k`` with
    ``P(Binomial(n, p) < k) <= alpha``, so a verifier as good as its CV figure falls short of ``k``
    at most once in 1/alpha runs.

    ``p`` is the CV figure with half a trial added to each side, ``(accuracy * trials + 0.5) /
    (trials + 1)`` (the Jeffreys-prior posterior mean): a CV that got all of 20 trials right does
    not show an accuracy of exactly 1, which would demand every live verdict right."""
    from scipy.stats import binom

    p = (accuracy * trials + 0.5) / (trials + 1)
    k = 0
    while k < n and binom.cdf(k, n, p) <= alpha:  # cdf(k) = P(X < k + 1)
        k += 1
    return k


def chance_passes(n: int, k: int, classes: int = 2) -> float:
    """P(at least ``k`` of ``n`` right) for a verifier guessing uniformly among ``classes`` classes:
    how often a bound ``k`` would be met by chance."""
    from scipy.stats import binom

    return float(binom.sf(k - 1, n, 1.0 / classes))


# ----------------------------------------------------------------------------- clocks, stamps, sizes, types
class SimClock(Node):
    """A simulator's clock: sim time starts at ``start_s`` when the node is made and runs with the
    steady clock, ticking at ``rate_hz``; ``rosgraph_msgs/msg/Clock`` is published on ``/clock`` only
    while ``running`` (:meth:`start`; before it, a simulator whose /clock bridge is missing).
    :attr:`last_ns` is the sim time of the last tick: what the simulator stamps its images with."""

    def __init__(self, *, context: Context, start_s: float = 1000.0, rate_hz: float = 100.0,
                 name: str = "fake_sim_clock") -> None:
        from rosgraph_msgs.msg import Clock

        super().__init__(name, context=context)
        self._msg = Clock
        self.start_ns = int(start_s * 1e9)
        self.running = False
        self._t0 = time.monotonic()
        self.last_ns = self.start_ns
        self.pub = self.create_publisher(Clock, "/clock", 10)
        self.timer = self.create_timer(1.0 / rate_hz, self._tick)

    def start(self) -> None:
        self.running = True

    def _tick(self) -> None:
        self.last_ns = self.start_ns + int((time.monotonic() - self._t0) * 1e9)
        if self.running:
            self.pub.publish(self._msg(clock=to_stamp(self.last_ns)))


class StampedRig(Node):
    """A fixed rig whose cameras misbehave as told, for the freshness rules.

    Each view publishes on its topic with the message type the views file gives it
    (:meth:`viewsel_ros.contract.View.image_type`, ``image_type`` for views that say nothing), at
    ``rate_hz``. Per view (change them at any time):

    * ``stamps[view]``: ``f(now_ns) -> stamp_ns`` (default: the node's clock, i.e. fresh), e.g.
      ``lambda now: 0`` (a camera that does not stamp) or ``lambda now: now + 5e9`` (a clock ahead);
    * ``sizes[view]``: ``(width, height)`` of the published image (default: the scene's), resized
      with ``cv2.resize`` (area when shrinking, linear when enlarging).

    Attributes:
        published: images published per view. types: the message type per view.
    """

    def __init__(self, views: ViewsConfig, scene: Scene, *, context: Context, rate_hz: float = 10.0,
                 image_type: str = "raw", name: str = "fake_stamped_rig") -> None:
        from viewsel_ros.contract import COMPRESSED_TYPE, IMAGE_TYPE

        super().__init__(name, context=context)
        self.views = views
        self.scene = scene
        self.stamps: dict[str, Callable[[int], int]] = {}
        self.sizes: dict[str, tuple[int, int]] = {}
        default = COMPRESSED_TYPE if image_type == "compressed" else IMAGE_TYPE
        self.types = {v.name: v.image_type(default) for v in views.views}
        self.published = {v.name: 0 for v in views.views}
        self._cache: dict[str, tuple[Any, Any]] = {}
        qos = camera_qos("best_effort")
        self.pubs = {v.name: self.create_publisher(CompressedImage if self.types[v.name] == COMPRESSED_TYPE
                                                   else Image, v.topic, qos) for v in views.views}
        self.timer = self.create_timer(1.0 / rate_hz, self._tick)

    def image(self, view: str) -> np.ndarray | None:
        """The RGB image ``view`` publishes now (the scene's, at ``sizes[view]`` if set)."""
        import cv2

        _, rgb = self.scene.get(view)
        size = self.sizes.get(view)
        if rgb is None or size is None or (rgb.shape[1], rgb.shape[0]) == tuple(size):
            return rgb
        shrink = size[0] * size[1] < rgb.shape[0] * rgb.shape[1]
        return cv2.resize(rgb, tuple(size), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)

    def _message(self, view: str) -> Any:
        from viewsel_ros.contract import COMPRESSED_TYPE

        key = (self.scene.get(view)[0], self.sizes.get(view))
        cached = self._cache.get(view)
        if cached is None or cached[0] != key:
            rgb = self.image(view)
            if rgb is None:
                return None
            msg = (rgb_to_compressed(rgb, 0, "camera") if self.types[view] == COMPRESSED_TYPE
                   else rgb_to_image(rgb, 0, "camera"))
            cached = (key, msg)
            self._cache[view] = cached
        return cached[1]

    def _tick(self) -> None:
        now = now_ns(self)
        for view, pub in self.pubs.items():
            msg = self._message(view)
            if msg is None:
                continue
            stamp = self.stamps.get(view)
            msg.header.stamp = to_stamp(int(stamp(now)) if stamp is not None else now)
            pub.publish(msg)
            self.published[view] += 1


def diagnostics_of(ex: Executive, name: str = "viewsel_verifier: verifier",
                   where: Callable[[DiagnosticStatus], bool] = lambda s: True) -> DiagnosticStatus | None:
    """The newest ``/diagnostics`` status named ``name`` that ``ex`` received and ``where`` accepts."""
    for arr in reversed(list(ex.diagnostics)):
        for s in arr.status:
            if s.name == name and where(s):
                return s
    return None


def diagnostics_after(ex: Executive, trial: str, timeout: float = 4.0) -> DiagnosticStatus:
    """The verifier's ``/diagnostics`` status once it reports ``trial`` as its last trial."""
    def ours() -> DiagnosticStatus | None:
        return diagnostics_of(ex, where=lambda s: values(s).get("last_trial") == trial)
    assert ex.wait_for(ours, timeout), f"no /diagnostics after trial {trial}"
    return ours()
