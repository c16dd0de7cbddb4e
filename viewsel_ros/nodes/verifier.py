"""The verifier node: on a trigger, judge the task's outcome from the best view(s) of a trained bundle.

Start it with ``ros2 run viewsel_ros verifier --ros-args -p model_dir:=DIR`` (colcon install),
``viewsel node verifier --ros-args ...`` or ``python -m viewsel_ros.nodes.verifier --ros-args ...``
(the project's ``.venv``, nothing sourced). Parameter files: ``config/verifier.yaml`` (every
parameter, documented), ``config/verifier.fixed_rig.yaml``, ``config/verifier.moving_camera.yaml``.

A managed node (``rclpy.lifecycle``: the standard ``lifecycle_msgs`` services ``~/change_state``,
``~/get_state``, ``~/get_available_transitions``, ... and ``~/transition_event``; ``ros2 lifecycle
set /viewsel_verifier configure``). The states:

* **unconfigured** — no bundle: only ``/diagnostics`` (the state, ``model_dir`` and, after a failed
  transition, its reason) and the parameter services. ``model_dir`` may be changed here (and only
  here: while inactive or active a change is refused with the reason), so one process verifies
  with one bundle per task.
* **configure** (→ inactive) — the bundle is loaded and validated (``load_model``: checksums,
  arrays, views), one synthetic image runs through every stage (backbone, novelty, ranking,
  detectors: the first verification does not pay onnxruntime's first run), the bundle's parameters ``mode``, ``max_views``, ``max_miss_rate`` are declared with the
  bundle's defaults and checks (values given at start, ``-p`` or a parameter file, apply at every
  configure), the ``verdict``, ``ocv_pose``, ``view_markers`` (and ``heatmap``) lifecycle publishers
  are created. A bad bundle or value fails the transition: the one-line reason is logged (error)
  and on ``/diagnostics`` (level ERROR, message ``unconfigured: configure failed: <reason>``); the
  node keeps running, unconfigured, and a later configure may succeed.
* **inactive** — the bundle is loaded; no camera subscription (nothing received or decoded), no
  pose client, no ``task_done`` subscription, no ``verify`` service.
* **activate** (→ active) — the camera subscriptions, the pose client, ``task_done`` and ``verify``
  are created, the publishers enabled and the markers published.
* **deactivate** (→ inactive) — all of those destroyed. Refused (the transition fails, the node
  stays active, the reason is logged and on ``/diagnostics``) while a verification runs, is queued
  or a ``verify`` call waits for its answer: a verification is never cut short.
* **cleanup** (→ unconfigured) — the model and the publishers released, the bundle's parameters
  undeclared.
* **shutdown** (→ finalized) — everything released; if a verification runs, after it (its verdict
  and any ``verify`` answer still go out; new triggers are rejected).

``autostart`` (default true) configures and activates in the constructor, so ``ros2 run
viewsel_ros verifier ...`` verifies at once and a node that cannot configure or activate does not
start (``main()`` prints one line ``viewsel_ros: cannot start: ...`` and returns 1); with
``autostart:=false`` the node starts unconfigured for a lifecycle manager (``launch_ros``'s
``LifecycleNode``, nav2's lifecycle manager, or ``ros2 lifecycle set``).

Contract while active (names are relative, so a namespace or ``-r`` remapping moves them):

* node ``viewsel_verifier``;
* subscribes ``task_done`` (``std_msgs/msg/Header``: ``frame_id`` = trial id, ``stamp`` = when the
  task ended; an empty id becomes ``trial_<n>``, a zero stamp the arrival time — or, under
  ``use_sim_time`` before the first ``/clock``, the time the clock starts) and the camera
  topic(s): a fixed rig's view topics as the bundle names them (one per view), or ``camera_topic``
  for a moving camera; per topic ``sensor_msgs/msg/CompressedImage`` when the view says
  ``compressed: true`` in the views file (``false``: ``Image``), else when the topic is named the
  image_transport way (``<base>/compressed``), else ``image_type``; QoS
  ``camera_reliability``/``camera_depth`` (default = sensor-data QoS: best effort, depth 5);
* calls ``pose_service`` (``nav_msgs/srv/GetPlan``; moving camera only) with ``goal`` = the view's
  pose (PoseStamped in the bundle's frame), empty ``start``, ``tolerance`` 0; the server answers
  when the camera is there; a non-empty ``plan`` = reached, an empty one = unreachable;
* publishes ``verdict`` (``diagnostic_msgs/msg/DiagnosticStatus``, reliable, depth 10): name
  ``viewsel/<trial id>``; level OK = the success class, ERROR = another class, WARN = abstained
  (final confidence below ``min_confidence``, or an uncertain success under ``max_miss_rate`` with
  ``on_uncertain:=abstain``), STALE = could not verify; message = the outcome class
  (OK/ERROR) or the reason (WARN/STALE); values ``trial outcome confidence iov ocv views_used
  latency_ms wait_ms model_ms mode ranking p_<class>... [reason] [faults] decided_by
  [max_miss_rate risk_level success_threshold] rig cnn_images stage_<name>_ms...
  stamp_<view>...`` (``latency_ms`` = from the trigger's arrival — the middleware's reception of
  the ``task_done``, the service callback for ``verify`` — to just before the verdict is published;
  ``wait_ms`` = the part spent waiting for the world: per view, from the request (the pose call on a
  moving camera, the start of the wait for an image on a fixed rig) to the middleware's reception of
  the image that counts (0 when it was there already), or to the view's failure; ``latency_ms -
  wait_ms`` is the processing, split into ``stage_<name>_ms``: ``hops`` (from an image's arrival to
  the verification resuming with it: the executor), ``decode``, the model's ``prepare``,
  ``features``, ``novelty``, ``rank``, ``classify``, ``conclude`` (``VerifierModel.timings``) and
  ``publish`` (from the conclusion to the message built); ``model_ms`` = the part spent in the model;
  ``cnn_images`` = images through the CNN; ``stamp_<view>`` = the header stamp, ns, of the image
  used for that view, ``receipt_<view>`` = when it arrived, ns of the node's clock; ``queued_ms``,
  for a trigger that was queued, the time it waited for the previous verification, part of
  ``latency_ms``; ``warning``, when a classified view's image raised one, e.g. ``<view>: the image was not aligned to the training reference (<why>)``: the outcome and
  level stand, the ``verify`` answer ends with `` warning: <text>``, the log line is a warning and
  ``/diagnostics`` goes WARN until a verdict without one);
* publishes ``ocv_pose`` (``geometry_msgs/msg/PoseStamped``) each time a view becomes the OCV
  candidate (before its image is waited for — on a moving camera right after its pose request is
  sent, so that it goes out while the camera moves; again if it fails and the next one takes its place);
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
  verdict's; level WARN while the last verdict carried one), for a bundle with novelty scorers
  ``check_novelty`` and ``unfamiliar_views`` (level WARN, message ``camera <view> moved or blocked?
  its last 3 images were unfamiliar (novelty <s> > <t>)``, while a view's last 3 checked images were
  all unfamiliar), for a forest bundle the heat maps
  published and failed (with the last error), the clock (``system time``, ``sim time``, or
  ``waiting for /clock (use_sim_time is true)``: then level WARN with that message), ``stamp_source``,
  ``max_image_age_s``, and per camera topic the images received, the age of the newest and the
  message type subscribed; in every state (a plain publisher, there before configure) ``state``
  (the lifecycle state; the message is ``inactive`` / ``unconfigured`` when nothing is wrong) and
  ``last_transition_error`` (the last failed transition's reason, until a transition succeeds);
* serves ``verify`` (``std_srvs/srv/Trigger``): runs one verification now (trial ``verify_<n>``,
  images stamped after the call) and answers when it is done: ``success`` = level OK (the outcome
  is the success class), ``message`` = ``<outcome> iov=<v> ocv=<v> confidence=<c>``,
  ``abstain: iov=<v> ocv=<v> confidence=<c> (<reason>)`` or ``stale: <reason>`` (``<v>`` is ``-``
  when there is none), then always `` trial=<id>``, the trial whose verdict it is
  (:func:`viewsel_ros.runtime.verify.verify_answer`; :func:`~viewsel_ros.runtime.verify.parse_verify_message`
  reads it back). The verdict is published on ``verdict`` as well. **Paired with a task_done:** a
  call that arrives ``pair_window_s`` (default 2 s; 0 = never) or less after a ``task_done`` (the
  latest one, each at most once) starts no verification: it waits for that trial's verdict (its
  only verification, queued or rejected as that trigger was) and answers with it, ``trial=`` naming
  that trial. So an executive that publishes ``task_done`` and then calls ``verify`` gets one
  verification of the trial, under its id.

Which image is used (:mod:`viewsel_ros.runtime.freshness`): an image's time is its header stamp
(``stamp_source:=header``) or the node-clock time it arrived (``receipt``). Moving camera — the first
image on ``camera_topic`` whose time is at or after the pose answer's arrival plus ``settle_s``; fixed
rig — the first image of the view's topic whose time is at or after the trigger's stamp (the node
keeps the last ``camera_depth`` messages of each topic, so an image that arrived before the node
asked for it counts; when more arrived since, the oldest one kept that counts). An image older than
``max_image_age_s`` (default 1 s; 0 = no limit) does not count (a newer one may); an image stamped 0
(``header``: "the camera does not stamp its images; set stamp_source:=receipt") or stamped more than
0.1 s after its arrival (the camera's clock is ahead) is refused: that view fails at once with the
reason and the next one is tried. Time 0 is never "now": while ``use_sim_time`` is true and no
``/clock`` came, a verification waits for it (at most ``image_timeout_s``, then STALE ``waiting for
/clock (use_sim_time is true): ...``). A live image whose size differs from the view's trained size
is resized to it as training does (``VerifierModel``), and the verdict carries a ``warning``.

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
``success=False`` with message ``stale: rejected: busy with trial ... trial=verify_<n>``). Queueing one keeps a
task executive that triggers right after the previous verdict from losing a trial; rejecting the
rest bounds the backlog.

Parameters (validated at start and on every runtime change; a bad value is refused with the
reason; ``read_only`` ones need a restart): ``model_dir`` (required to configure; changed only while
unconfigured), ``autostart`` (true, read only), ``providers`` (``cpu``; a comma list of ``cpu``,
``cuda``, ``tensorrt`` in order of preference, checked at configure, read only), ``pair_window_s``
(2; 0 = never pair), ``mode``
(``active``|``static``; default: the bundle's choice — active when ``train`` chose active or
active+fallback, else static; ``active`` is refused for a bundle without an IOV), ``camera_topic`` (read only; empty = fixed rig),
``image_type`` (``raw``|``compressed``: the type of the views that do not say, read only),
``pose_service`` (``request_pose``, read only), ``pose_timeout_s`` (10), ``image_timeout_s`` (2),
``settle_s`` (0), ``stamp_source`` (``header``|``receipt``), ``max_image_age_s`` (1; 0 = no
limit), ``min_confidence`` (0, in [0, 1]), ``max_views`` (fallback budget: views classified per verification; 0 = the
bundle's), ``max_miss_rate`` (default the bundle's certified one, 0 = off; a rate the bundle did not
certify for the current mode and budget — nor any below it — is refused with the reason; a mode or
``max_views`` change that leaves the current rate uncertified is refused too), ``on_uncertain``
(``abstain``|``failure``: how a success below the certified threshold is answered once the budget
is spent), ``camera_reliability`` (``best_effort``|``reliable``, read only), ``camera_depth`` (5,
read only), ``publish_heatmap`` (true; forest bundles only), ``check_novelty`` (true: an image
unlike its view's training images is not trusted, :mod:`viewsel_ros.runtime.verify`; ignored for a
bundle without novelty scorers). ``mode``, ``max_views`` and
``max_miss_rate`` exist while configured (see the states). A missing or invalid model or a bad
start value: with ``autostart`` the node does not start and ``main()`` prints one line
``viewsel_ros: cannot start: ...`` and returns 1; without it a bad bundle or bundle parameter
fails ``configure`` (a bad value of any other parameter still stops the start).

Threading: every callback may run in a ``SingleThreadedExecutor`` (what ``main`` uses); the
verification is an ``async def`` coroutine that awaits rclpy futures (pose answers, images) with
steady-clock deadline timers (``ros.wait_for``), so the executor keeps receiving images meanwhile.
Inference (~15 ms per image) runs in the executor thread, with onnxruntime's intra-op threads =
the cores this process may use (``runtime.model.default_threads``); configure runs one synthetic
image through every stage (``VerifierModel.warm_up``). The heat map is a task of the executor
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
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import ColorRGBA, Header
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from viewsel_ros.bundle import load_model
from viewsel_ros.vision.backbone import parse_providers
from viewsel_ros.contract import COMPRESSED_TYPE, IMAGE_TYPE, topic_image_type
from viewsel_ros.runtime.freshness import (CLOCK_WAIT, DEFAULT_MAX_AGE_S, REFUSE, STAMP_SOURCES, WAIT, Freshness,
                                           Judgement, clock_running)
from viewsel_ros.runtime.model import VerifierModel, default_threads
from viewsel_ros.errors import ConfigError, ImageError, ViewselError
from viewsel_ros.runtime.verify import (ERROR, MODES, OK, ON_UNCERTAIN, STALE, WARN, AcquireFailed, Verdict, stale,
                                        verify, verify_answer)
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
#: a view whose last this many images were all unfamiliar makes /diagnostics WARN ("moved or blocked?")
NOVELTY_STREAK = 3
#: the lifecycle states, as ``~/get_state`` labels them (lifecycle_msgs/msg/State)
UNCONFIGURED, INACTIVE, ACTIVE, FINALIZED = "unconfigured", "inactive", "active", "finalized"
#: the parameters whose default and check come from the bundle: declared at configure, undeclared at cleanup
MODEL_PARAMETERS = ("mode", "max_views", "max_miss_rate")
#: seconds after a ``task_done`` within which a ``verify`` call is answered with that trial's verdict
DEFAULT_PAIR_WINDOW_S = 2.0
SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


@dataclass
class _Camera:
    """One subscribed image topic: a short buffer of messages and the coroutines waiting for one."""

    topic: str
    lock: threading.Lock = field(default_factory=threading.Lock)
    #: (header stamp ns, receipt ns on the node's clock, message, arrival: perf_counter s), oldest first
    buffer: deque = field(default_factory=lambda: deque(maxlen=5))
    waiters: list = field(default_factory=list)  # of _Waiter
    count: int = 0
    last_rx: float = 0.0  # time.monotonic() of the newest message
    last_stamp: int = 0  # header stamp (ns) of the newest message
    last_receipt: int = 0  # node-clock time (ns) the newest message arrived (0: the clock was not running)
    incompatible: str = ""  # the last QoS/type incompatibility reported by the middleware
    sub: Any = None
    msg_type: Any = None  # Image or CompressedImage
    type_source: str = "image_type"  # what chose msg_type: image_type, the views file or the topic's name


@dataclass(eq=False)
class _Waiter:
    """A coroutine waiting on a camera for an image that counts (:mod:`viewsel_ros.runtime.freshness`),
    with a tally of the images that arrived meanwhile and did not count (for the timeout's reason)."""

    since: int
    rule: Freshness
    future: Future
    early: int = 0  # arrived stamped (or received) before ``since``
    old: int = 0  # arrived older than max_image_age_s
    old_age_s: float = 0.0  # the age of the newest of those

    def note(self, judgement: Judgement) -> None:
        if judgement.why == "old":
            self.old += 1
            self.old_age_s = judgement.age_s
        else:
            self.early += 1


@dataclass
class _Settings:
    """The runtime parameters, read once per verification."""

    mode: str
    pose_timeout_s: float
    image_timeout_s: float
    settle_s: float
    min_confidence: float
    max_views: int
    freshness: Freshness = field(default_factory=Freshness)
    #: the miss-rate bound (0: off) and how an uncertain conclusion is answered
    max_miss_rate: float = 0.0
    on_uncertain: str = "abstain"


@dataclass
class _Record:
    """What one verification's ``acquire`` calls measured."""

    #: waiting for the world: per view from the request (pose call, or the image wait) to the arrival
    #: of the image that counts (the middleware's reception time), or to the view's failure
    wait_s: float = 0.0
    #: from an image's arrival (or the start of the wait, if later) to the verification resuming with it
    hops_s: float = 0.0
    #: message -> RGB array
    decode_s: float = 0.0
    stamps: dict[str, int] = field(default_factory=dict)
    service_missing: str = ""
    #: per view the decoded RGB image and its header frame_id (the OCV's heat map is drawn on it)
    images: dict[str, Any] = field(default_factory=dict)
    frames: dict[str, str] = field(default_factory=dict)
    #: per view the node-clock time (ns) its image arrived
    receipts: dict[str, int] = field(default_factory=dict)
    #: set when use_sim_time is true and no /clock came: the verification's reason
    clock_missing: str = ""
    #: a moving camera's OCV candidate whose pose is published once its pose request is sent
    ocv_pending: str = ""


@dataclass(eq=False)
class _Pairing:
    """The last ``task_done``: a ``verify`` call within ``pair_window_s`` of it is answered with its
    verdict instead of running a verification of its own (once per ``task_done``)."""

    trial: str
    at: float  # time.monotonic() of its arrival
    verdict: Future  # done with the trial's Verdict (None if its verification was abandoned)
    claimed: bool = False


class VerifierNode(LifecycleNode):
    """The ``viewsel_verifier`` managed node (see the module docstring for the contract and the states).

    Args:
        node_name: the node's name.
        context: the rclpy context (default: the global one).
        namespace: the node's namespace.
        parameter_overrides: parameters as if given with ``-p`` (tests).

    Raises:
        ValueError: a parameter is missing or invalid (the message names it and the reason).
        ViewselError: the model bundle is missing or invalid (``BundleError``, ``BackboneError``).
        With ``autostart`` true (the default) the constructor configures and activates the node and
        raises what made a transition fail; with ``autostart`` false it raises only for the
        parameters every state has, and a bad bundle fails the ``configure`` transition instead.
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

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """unconfigured → inactive: load and validate the bundle, warm the backbone, declare the
        bundle's parameters (``mode``, ``max_views``, ``max_miss_rate``), create the publishers."""
        return self._transition("configure", self._configure, INACTIVE, super().on_configure, state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """inactive → active: camera subscriptions, the pose client, ``task_done`` and ``verify``."""
        result = self._transition("activate", self._activate, ACTIVE, super().on_activate, state)
        if result == SUCCESS:
            with self._lock:
                self._accepting = True
            self._publish_markers(None)
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """active → inactive: no camera subscriptions (no decoding), no pose client, no triggers.
        Refused while a verification runs or is queued (it is never cut short)."""
        return self._transition("deactivate", self._deactivate, INACTIVE, super().on_deactivate, state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """inactive → unconfigured: the model and the publishers released, the bundle's parameters
        undeclared; ``model_dir`` may be changed again."""
        return self._transition("cleanup", self._unload, UNCONFIGURED, super().on_cleanup, state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """any → finalized: everything released (after the running verification, if one runs)."""
        return self._transition("shutdown", self._shutdown, FINALIZED, super().on_shutdown, state)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition callback raised (ours catch what they raise: this is the last resort):
        release everything and go back to unconfigured."""
        try:
            self._disconnect()
            self._unload()
        except Exception:
            self.get_logger().error(f"error processing: release failed\n{traceback.format_exc()}")
        self.lifecycle_state = UNCONFIGURED
        return SUCCESS

    def _transition(self, name: str, work: Any, target: str, base: Any, state: LifecycleState
                    ) -> TransitionCallbackReturn:
        """Run one transition's ``work`` and then rclpy's own step (``base``: enables or disables the
        lifecycle publishers). A failure is logged and kept for ``/diagnostics`` as one line, and
        the state stays what it was (``work`` undoes what it did)."""
        try:
            work()
            result = base(state)
        except Exception as exc:
            if self._starting:  # for autostart to raise (kept no longer: its traceback holds frames)
                self._failure = exc
            if name == "shutdown":  # rclpy finalizes the node whatever the callback returns
                self.lifecycle_state = FINALIZED
            reason = " ".join(str(exc).split()) or type(exc).__name__
            with self._lock:
                self.stats["last_transition_error"] = f"{name} failed: {reason}"
            if not self._starting:  # autostart raises it: main() prints the one line
                if not isinstance(exc, (ValueError, ViewselError)):
                    reason += "\n" + traceback.format_exc()
                self.get_logger().error(f"{name} failed, still {self.lifecycle_state}: {reason}")
            return FAILURE
        if result != SUCCESS:
            return result
        self.lifecycle_state = target
        self._failure = None
        with self._lock:
            self.stats["last_transition_error"] = ""
        if not self._starting:
            self.get_logger().info(f"{name}: now {target}")
        return SUCCESS

    def _autostart(self) -> None:
        """``autostart``: configure and activate now; a failed transition raises its error (the node
        cannot start: ``main()`` prints it as one line)."""
        self._starting = True
        try:
            for transition in (self.trigger_configure, self.trigger_activate):
                if transition() != SUCCESS:
                    # not kept on the node: its traceback holds the node (a cycle only the GC breaks)
                    failure, self._failure = self._failure, None
                    raise failure or RuntimeError(f"autostart: {transition.__name__} failed")
        finally:
            self._starting = False
        self._announce()

    def destroy_node(self) -> None:
        """Also destroy the lifecycle state machine: it holds the rcl node, which rclpy's LifecycleNode
        (7.1) leaves alive until the Python object is collected — until then the node's name keeps its
        ``/rosout`` publisher, and a later node of that name in the process logs nowhere."""
        super().destroy_node()
        machine = getattr(self, "_state_machine", None)
        if machine is not None:
            machine.destroy_when_not_in_use()

    def _configure(self) -> None:
        model_dir = str(self.get_parameter("model_dir").value)
        if not model_dir.strip():
            raise ValueError("parameter 'model_dir' is required: pass -p model_dir:=<bundle directory> "
                             "(made by `viewsel train ... --out DIR`), or set it before configure: "
                             f"ros2 param set {self.get_fully_qualified_name()} model_dir <bundle directory>")
        self.model_dir = str(Path(model_dir).expanduser())
        try:
            self._load()
        except BaseException:
            self._unload()
            raise
        if not self._starting:
            self._announce()

    def _activate(self) -> None:
        try:
            self._connect()
        except BaseException:
            self._disconnect()
            raise

    def _deactivate(self) -> None:
        with self._lock:
            busy = self._busy()
            if not busy:
                self._accepting = False
        if busy:
            raise ConfigError(f"deactivate {self.get_fully_qualified_name()}", f"{busy}: a verification is never cut "
                              "short", "deactivate again after its verdict (on 'verdict', or the verify answer)")
        self._disconnect()

    def _shutdown(self) -> None:
        with self._lock:
            self._accepting = False
            busy = self._busy()
            self._retiring = bool(busy)
        if busy:  # rclpy finalizes the node whatever this returns: release once the verification is out
            self.get_logger().warning(f"shutdown while {busy}: it ends first (its verdict and any verify answer "
                                      "go out), then the cameras and the model are released")
            return
        self._disconnect()
        self._unload()

    def _busy(self) -> str:
        """What keeps the node from letting go of its cameras, "" when nothing (call with the lock held)."""
        if self._active is not None:
            return f"busy with trial {self._active}" + (f" (trial {self._queued} is queued)" if self._queued else "")
        if self._verify_calls:
            return f"{self._verify_calls} verify call(s) not answered yet"
        return ""

    def _model_dir_problem(self) -> str:
        if self.lifecycle_state == UNCONFIGURED:
            return ""
        if self.lifecycle_state == FINALIZED:
            return "cannot change: the node is finalized (start a new verifier)"
        name = self.get_fully_qualified_name()
        return (f"cannot change while {self.lifecycle_state} (bundle {self.model_dir} is loaded): take the node back "
                f"to unconfigured first (ros2 lifecycle set {name} deactivate, then cleanup), set model_dir, "
                "then configure")

    def _tick(self) -> None:
        """The 1 Hz steady timer: a shutdown that came during a verification releases after it; diagnostics."""
        if self._retiring:
            with self._lock:
                done = not self._busy()
            if done:
                self._retiring = False
                self._disconnect()
                self._unload()
        self._publish_diagnostics()

    # ------------------------------------------------------------------ setup
    def _setup(self) -> None:
        """What every state has: the parameters that do not depend on the bundle (a bad start value
        raises), ``/diagnostics``, the bookkeeping; then, with ``autostart``, configure and activate."""
        self.model: VerifierModel | None = None
        self.views_config: Any = None
        self.lifecycle_state = UNCONFIGURED
        self._lock = threading.Lock()
        self._starting = False  # inside autostart: a failed transition raises instead of logging
        self._failure: BaseException | None = None  # what made the last transition fail

        checks: dict[str, Check] = {
            "model_dir": lambda v: a_string(v) or self._model_dir_problem(),
            "pair_window_s": non_negative,
            "pose_timeout_s": positive,
            "image_timeout_s": positive,
            "settle_s": non_negative,
            "min_confidence": probability,
            "on_uncertain": one_of(*ON_UNCERTAIN),
            "publish_heatmap": boolean,
            "check_novelty": boolean,
            "stamp_source": one_of(*STAMP_SOURCES),
            "max_image_age_s": non_negative,
        }
        self._checks = checks  # the bundle's parameters' checks join at configure and leave at cleanup
        model_dir = declare(self, "model_dir", "", "Model bundle directory (from `viewsel train --out DIR`). "
                            "Required to configure; may be changed while unconfigured (a bundle per task).",
                            check=a_string, dynamic_typing=True)
        self.model_dir = str(Path(model_dir).expanduser()) if model_dir.strip() else ""
        autostart = declare(self, "autostart", True, "Configure and activate at start (false: start unconfigured, "
                            "for a lifecycle manager: ros2 lifecycle set <node> configure).", read_only=True,
                            check=boolean, dynamic_typing=True)
        declare(self, "providers", "cpu", "onnxruntime execution providers of the backbone, a comma list in "
                "order of preference: cpu, cuda, tensorrt (e.g. cuda,cpu; the CPU is always the last fallback). "
                "Checked at configure against the installed onnxruntime.", read_only=True, check=a_string,
                dynamic_typing=True)
        declare(self, "pair_window_s", DEFAULT_PAIR_WINDOW_S, "A verify call this many seconds or less after a "
                "task_done is answered with that trial's verdict (no second verification); 0 = never.",
                check=checks["pair_window_s"], dynamic_typing=True)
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
        declare(self, "stamp_source", "header", "The time of an image: header (its stamp, the camera's clock) or "
                "receipt (this node's clock when it arrived: for cameras that stamp 0 or with their own clock).",
                check=checks["stamp_source"], dynamic_typing=True)
        declare(self, "max_image_age_s", DEFAULT_MAX_AGE_S, "An image older than this (seconds, by stamp_source) "
                "does not count; 0 = no limit.", check=checks["max_image_age_s"], dynamic_typing=True)
        declare(self, "min_confidence", 0.0, "Below this final confidence the verdict abstains (WARN).",
                check=probability, dynamic_typing=True)
        declare(self, "on_uncertain", "abstain", "Answer to a success below the certified success threshold once the "
                "budget is spent: abstain (WARN) or failure (ERROR, the most probable other class).",
                check=checks["on_uncertain"], dynamic_typing=True)
        reliability = declare(self, "camera_reliability", "best_effort", "Camera subscription reliability: "
                              "best_effort (sensor-data QoS) or reliable.", read_only=True,
                              check=one_of(*RELIABILITIES), dynamic_typing=True)
        depth = declare(self, "camera_depth", 5, "Camera subscription queue depth (sensor-data QoS: 5), "
                        "also the number of messages kept per camera topic.",
                        read_only=True, check=integer_in(1, 1000), dynamic_typing=True)
        declare(self, "publish_heatmap", True, "Publish the forest's heat map of the OCV image on 'heatmap' "
                "(rgb8) after each verdict; ignored for an SVM bundle (no heat maps).",
                check=checks["publish_heatmap"], dynamic_typing=True)
        declare(self, "check_novelty", True, "Do not trust an image unlike its view's training images (novelty "
                "above the bundle's threshold): take the next view, abstain when none is familiar; ignored for a "
                "bundle without novelty scorers.", check=checks["check_novelty"], dynamic_typing=True)
        validate_on_set(self, checks)

        self.moving = bool(camera_topic.strip())
        self._camera_topic = camera_topic.strip()
        self._pose_service = pose_service
        self._default_type = COMPRESSED_TYPE if image_type == "compressed" else IMAGE_TYPE
        self._camera_qos = camera_qos(reliability, depth)

        self._trigger_group = ReentrantCallbackGroup()
        self._pose_group = MutuallyExclusiveCallbackGroup()
        self._io_group = ReentrantCallbackGroup()

        # made by configure (the publishers: lifecycle ones, enabled while active) and by activate (the rest)
        self._cameras: dict[str, _Camera] = {}
        self._view_camera: dict[str, _Camera] = {}
        self._pose_client: Any = None
        self._trigger_sub: Any = None
        self._verify_srv: Any = None
        self._verdict_pub: Any = None
        self._ocv_pub: Any = None
        self._marker_pub: Any = None
        self._heatmap_pub: Any = None
        # in every state (a plain publisher): the state and a failed transition's reason are reported here
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
        # steady time: diagnostics also come while use_sim_time waits for /clock (a ROS-time timer would not fire)
        self._diag_timer = self.create_timer(1.0, self._tick, clock=ros.steady_clock())

        self._active: str | None = None
        self._queued: str | None = None
        self._gate: Future | None = None
        self._counter = 0
        self._accepting = False  # triggers are taken: active, and not deactivating or shutting down
        self._retiring = False  # a shutdown came during a verification: release after it
        self._pairing: _Pairing | None = None  # the last task_done, for a verify call within pair_window_s
        self._verify_calls = 0  # verify calls not answered yet
        self.stats: dict[str, Any] = {"verifications": 0, "stale": 0, "rejected": 0, "last_trial": "",
                                      "last_level": "", "last_message": "", "last_latency_ms": 0.0,
                                      "last_wait_ms": 0.0, "warnings": 0, "last_warning": "", "heatmaps": 0,
                                      "heatmap_errors": 0, "last_heatmap_error": "", "paired": 0,
                                      "last_transition_error": ""}
        self.last_verdict: Verdict | None = None
        #: per view whether its last NOVELTY_STREAK checked images were unfamiliar, with their scores
        self._novelty_seen: dict[str, deque] = {}
        if autostart:
            self._autostart()

    def _load(self) -> None:
        """configure: the bundle loaded and validated, the backbone warmed, the bundle's parameters
        declared, the publishers created (undone by :meth:`_unload`)."""
        providers = str(self.get_parameter("providers").value)
        parse_providers(providers, where="parameter 'providers'")  # unknown / not installed: one line naming both
        # intra-op threads = the cores this process may use (runtime.model.default_threads)
        self.model = load_model(self.model_dir, threads=default_threads(), providers=providers)
        self._novelty_seen = {}  # a new bundle: its views' novelty history starts afresh
        bundle = self.model.bundle
        # one synthetic image through every stage now (backbone, novelty, ranking, detectors), so that
        # the first verification pays none of onnxruntime's or numpy's first-call allocations
        self.model.warm_up()
        self.views_config = bundle.views
        n_views = len(self.model.views)

        checks: dict[str, Check] = {
            "mode": lambda v: self._check_mode(v) or self._risk_problem(mode=v),
            "max_views": lambda v: integer_in(0, n_views)(v) or self._risk_problem(max_views=v),
            "max_miss_rate": self._check_max_miss_rate,
        }
        d = "default: active when the bundle has an IOV, else static"
        declare(self, "mode", self.model.default_mode,
                f"active (IOV image first, then the views it ranks) or static (views by CV accuracy); {d}.",
                check=checks["mode"], dynamic_typing=True)
        declare(self, "max_views", 0, f"Views classified per verification (fallback budget), 0..{n_views}; "
                "0 = the bundle's.", check=checks["max_views"], dynamic_typing=True)
        declare(self, "max_miss_rate", self.model.max_miss_rate, "Largest acceptable fraction of failed trials "
                "called success, in [0, 1); 0 = off; default the bundle's (viewsel train --max-miss-rate). Only a "
                "rate the bundle certified (or one above it: its threshold is used) is accepted.",
                check=checks["max_miss_rate"], dynamic_typing=True)
        self._checks.update(checks)

        if self.moving:
            missing = [v.name for v in self.views_config.views if v.pose is None]
            if missing:
                raise ValueError(f"parameter 'camera_topic' = {self._camera_topic!r}: a moving camera needs every "
                                 f"view's pose, the bundle has none for {missing} (give poses in the views "
                                 "file and retrain, or use a fixed rig: camera_topic:='')")

        self._verdict_pub = self.create_lifecycle_publisher(DiagnosticStatus, "verdict", EVENT_QOS)
        self._ocv_pub = self.create_lifecycle_publisher(PoseStamped, "ocv_pose", EVENT_QOS)
        self._marker_pub = self.create_lifecycle_publisher(MarkerArray, "view_markers", LATCHED_QOS)
        # only a forest explains itself with a heat map: for an SVM bundle there is no such topic
        self._heatmap_pub = (self.create_lifecycle_publisher(Image, "heatmap", HEATMAP_QOS)
                             if self.model.has_heatmaps else None)

    def _unload(self) -> None:
        """cleanup (and a failed configure): the publishers and the model released, the bundle's
        parameters undeclared (values given at start apply again at the next configure)."""
        for name in MODEL_PARAMETERS:
            self._checks.pop(name, None)
            if self.has_parameter(name):
                self.undeclare_parameter(name)
        for attr in ("_verdict_pub", "_ocv_pub", "_marker_pub", "_heatmap_pub"):
            pub = getattr(self, attr)
            if pub is not None:
                self.destroy_lifecycle_publisher(pub)
                setattr(self, attr, None)
        self.model = None
        self.views_config = None

    def _connect(self) -> None:
        """activate: the camera subscriptions, the pose client, ``task_done`` and ``verify`` (undone
        by :meth:`_disconnect`)."""
        qos = self._camera_qos
        # the triggers first: rclpy's executor takes ready entities in creation order, so a task_done that
        # arrives with a burst of camera images is dispatched before them (not after every image's copy)
        self._trigger_sub = self.create_subscription(Header, "task_done", self._on_task_done, EVENT_QOS,
                                                     callback_group=self._trigger_group)  # (msg, info)
        self._verify_srv = self.create_service(Trigger, "verify", self._on_verify,
                                               callback_group=self._trigger_group)
        # per topic its message type: the view's `compressed`, else <base>/compressed, else image_type
        types = ({self._camera_topic: (topic_image_type(self._camera_topic, None, self._default_type), None)}
                 if self.moving else
                 {v.topic: (v.image_type(self._default_type), v.compressed) for v in self.views_config.views})
        for topic in types:
            self._cameras[topic] = self._subscribe_camera(topic, qos, *types[topic])
        for v in self.views_config.views:
            self._view_camera[v.name] = self._cameras[self._camera_topic if self.moving else v.topic]
        if self.moving:
            try:
                self._pose_client = self.create_client(GetPlan, self._pose_service, callback_group=self._pose_group)
            except Exception as exc:  # rclpy's InvalidServiceNameException and relatives
                raise ValueError(f"parameter 'pose_service' = {self._pose_service!r}: not a valid service name "
                                 f"({exc})") from None

    def _disconnect(self) -> None:
        """deactivate: no camera subscription (nothing received, nothing decoded), no pose client, no
        ``task_done`` or ``verify``."""
        with self._lock:
            self._accepting = False
            self._pairing = None
        for cam in self._cameras.values():
            if cam.sub is not None:
                self.destroy_subscription(cam.sub)
                cam.sub = None
        self._cameras, self._view_camera = {}, {}
        for attr, destroy in (("_pose_client", self.destroy_client), ("_trigger_sub", self.destroy_subscription),
                              ("_verify_srv", self.destroy_service)):
            entity = getattr(self, attr)
            if entity is not None:
                destroy(entity)
                setattr(self, attr, None)

    def _announce(self) -> None:
        """Log what configure loaded (after autostart's activate: a node that cannot start logs nothing)."""
        model, bundle = self.model, self.model.bundle
        if self.moving:
            try:
                service = self.resolve_service_name(self._pose_service)
            except Exception:  # an invalid name: activate says so
                service = self._pose_service
            rig = f"moving camera on {self.resolve_topic_name(self._camera_topic)} via {service}"
        else:
            rig = f"fixed rig of {len({v.topic for v in self.views_config.views})} camera topics"
        self.get_logger().info(
            f"model {self.model_dir}: {len(model.views)} views, classes {list(bundle.classes)}, bundle mode "
            f"{model.mode}, iov {model.iov or '-'}; mode {self.get_parameter('mode').value}; {rig}")
        risk = model.risk
        if risk and not risk.get("certified"):
            self.get_logger().warning(
                f"the bundle's max_miss_rate {risk.get('max_miss_rate')} was not certified for its mode "
                f"({risk.get('reason')}): verdicts are not risk-gated unless max_miss_rate is set to a certified rate")
        elif float(self.get_parameter("max_miss_rate").value):
            self.get_logger().info(f"max_miss_rate {self.get_parameter('max_miss_rate').value:g} (delta "
                                   f"{risk.get('delta'):g}), on_uncertain {self.get_parameter('on_uncertain').value}")

    def _subscribe_camera(self, topic: str, qos: QoSProfile, type_name: str = IMAGE_TYPE,
                          compressed: bool | None = None) -> _Camera:
        source = ("the views file (compressed: " + str(compressed).lower() + ")" if compressed is not None else
                  "the topic's name (<base>/compressed)" if type_name == topic_image_type(topic, None, "") else
                  "image_type")
        cam = _Camera(topic=topic, buffer=deque(maxlen=max(1, int(qos.depth))),
                      msg_type=CompressedImage if type_name == COMPRESSED_TYPE else Image, type_source=source)
        events = SubscriptionEventCallbacks(incompatible_qos=lambda e, c=cam: self._on_incompatible(c, "QoS", e),
                                            incompatible_type=lambda e, c=cam: self._on_incompatible(c, "type", e))
        try:
            cam.sub = self.create_subscription(cam.msg_type, topic, lambda m, i, c=cam: self._on_image(c, m, i), qos,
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

    def _check_max_miss_rate(self, value: Any) -> str:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value < 1:
            return "must be a number in [0, 1) (0 = off)"
        return self._risk_problem(max_miss_rate=float(value))

    def _risk_problem(self, *, mode: Any = None, max_views: Any = None, max_miss_rate: float | None = None) -> str:
        """Why this mode, budget and miss rate (the current ones for those not given) have no certified
        success threshold in the bundle ("" when they do, or the bound is off)."""
        def current(name: str, given: Any) -> Any:
            return given if given is not None else (self.get_parameter(name).value if self.has_parameter(name)
                                                    else None)

        alpha = current("max_miss_rate", max_miss_rate)
        if not alpha:
            return ""
        mode, max_views = current("mode", mode), current("max_views", max_views)
        ranking = "active" if mode == "active" and self.model.iov else "static"
        budget = int(max_views or 0) or self.model.max_views
        reason = self.model.success_gate(ranking, budget, float(alpha)).reason
        if reason:
            return (f"{reason}: use a certified rate, another mode or max_views, max_miss_rate 0 (off), or retrain "
                    f"with `viewsel train --max-miss-rate {float(alpha):g}`")
        return ""

    def _settings(self) -> _Settings:
        p = {name: self.get_parameter(name).value for name in
             ("mode", "pose_timeout_s", "image_timeout_s", "settle_s", "min_confidence", "max_views")}
        freshness = Freshness(stamp_source=str(self.get_parameter("stamp_source").value),
                              max_age_s=float(self.get_parameter("max_image_age_s").value))
        return _Settings(mode=str(p["mode"]), pose_timeout_s=float(p["pose_timeout_s"]),
                         image_timeout_s=float(p["image_timeout_s"]), settle_s=float(p["settle_s"]),
                         min_confidence=float(p["min_confidence"]), max_views=int(p["max_views"]),
                         freshness=freshness, max_miss_rate=float(self.get_parameter("max_miss_rate").value),
                         on_uncertain=str(self.get_parameter("on_uncertain").value))

    # ------------------------------------------------------------------ cameras
    def _on_image(self, cam: _Camera, msg: Any, info: Any = None) -> None:
        arrival = _arrival(info)
        stamp = stamp_ns(msg.header.stamp)
        receipt = now_ns(self)
        with cam.lock:
            cam.count += 1
            cam.last_rx = time.monotonic()
            cam.last_stamp = stamp
            cam.last_receipt = receipt
            cam.buffer.append((stamp, receipt, msg, arrival))
            ready = []
            for w in list(cam.waiters):
                judgement = w.rule.judge(stamp, receipt, w.since, receipt)
                if judgement.kind == WAIT:
                    w.note(judgement)
                    continue
                cam.waiters.remove(w)
                ready.append((w, judgement))
        for w, judgement in ready:
            w.future.set_result((judgement, stamp, receipt, msg, arrival))

    def _on_incompatible(self, cam: _Camera, what: str, event: Any) -> None:
        cam.incompatible = f"incompatible {what} with a publisher ({event})"
        self.get_logger().warning(f"{cam.topic}: {cam.incompatible}")

    async def _fresh_image(self, cam: _Camera, since_ns: int, timeout_s: float, rec: _Record,
                           after: str, rule: Freshness) -> tuple[int, int, Any, float]:
        """The first message on ``cam`` that counts by ``rule`` against ``since_ns`` (the oldest one
        buffered, or the first to come): ``(header stamp, receipt, message, arrival)`` (arrival:
        ``time.perf_counter()`` when the middleware received it). A refused image (stamp
        0, stamped in the future) or none within ``timeout_s`` raises AcquireFailed with the reason."""
        fut: Future | None = None
        now = now_ns(self)
        with cam.lock:
            hit = None
            for stamp, receipt, msg, arrival in cam.buffer:
                judgement = rule.judge(stamp, receipt, since_ns, now)
                if judgement.kind != WAIT:
                    hit = (judgement, stamp, receipt, msg, arrival)
                    break
            count0 = cam.count
            if hit is None:
                fut = Future()
                waiter = _Waiter(since_ns, rule, fut)
                cam.waiters.append(waiter)
        if hit is None:
            assert fut is not None
            try:
                done = await wait_for(self, fut, timeout_s, self._io_group)
            finally:
                with cam.lock:
                    if waiter in cam.waiters:
                        cam.waiters.remove(waiter)
            if not done:
                raise AcquireFailed(self._no_image_reason(cam, waiter, timeout_s, after, count0))
            hit = fut.result()
        judgement, stamp, receipt, msg, arrival = hit
        if judgement.kind == REFUSE:
            raise AcquireFailed(f"refused the image on {cam.topic}: {judgement.why}")
        return stamp, receipt, msg, arrival

    def _no_image_reason(self, cam: _Camera, waiter: _Waiter, timeout_s: float, after: str, count0: int) -> str:
        with cam.lock:
            count, last_rx, last_stamp, last_receipt = cam.count, cam.last_rx, cam.last_stamp, cam.last_receipt
        if count == 0:
            return f"no image on {cam.topic} within {timeout_s:g} s: none received since start ({self._hint(cam)})"
        if count == count0:
            return (f"camera on {cam.topic} stalled: no image within {timeout_s:g} s "
                    f"(last one {time.monotonic() - last_rx:.1f} s ago)")
        rule = waiter.rule
        header = rule.stamp_source == "header"
        skew = (last_receipt - last_stamp) / 1e9 if header and last_receipt and last_stamp else 0.0
        hint = (f"; its stamp is {skew:.2f} s behind its arrival: the camera stamps with another clock? sync it "
                "with this node's or set stamp_source:=receipt" if abs(skew) > 1.0 else "")
        if waiter.old:
            return (f"stale images on {cam.topic}: {waiter.old} arrived within {timeout_s:g} s, all older than "
                    f"max_image_age_s {rule.max_age_s:g} s (the newest {waiter.old_age_s:.2f} s old{hint})")
        what = "stamped" if header else "received"
        early = (waiter.since - rule.time_of(last_stamp, last_receipt)) / 1e9
        return (f"stale images on {cam.topic}: none {what} after {after} within {timeout_s:g} s "
                f"(the newest is {what} {early:.2f} s too early{hint})")

    def _hint(self, cam: _Camera) -> str:
        try:
            infos = self.get_publishers_info_by_topic(cam.topic)
        except Exception:
            infos = []
        want = IMAGE_TYPE if cam.msg_type is Image else COMPRESSED_TYPE
        types = sorted({i.topic_type for i in infos})
        if types and want not in types:  # first: it says which rule chose the type, and the fix
            return (f"the publisher sends {', '.join(types)}, {cam.type_source} wants {want} (set the view's "
                    "compressed field in the views file, or image_type)")
        if cam.incompatible:
            return cam.incompatible
        if not infos:
            return "no publisher"
        return f"{len(infos)} publisher(s): check their QoS against camera_reliability"

    # ------------------------------------------------------------------ acquiring a view
    async def _acquire(self, view: str, trigger_ns: int, s: _Settings, rec: _Record) -> Any:
        """``view``'s image that counts, as RGB. The time from the request (the pose call, or the start
        of the wait for an image) to the arrival of that image is waiting for the world
        (``rec.wait_s``: the whole of it for a view that fails); from its arrival (or the start, if it
        was there already) to this coroutine resuming is the executor's (``rec.hops_s``), then the
        decoding (``rec.decode_s``): both are processing."""
        cam = self._view_camera[view]
        start = time.perf_counter()
        try:
            if self.moving:
                answered = await self._move_camera(view, s, rec)
                since, timeout = answered + int(s.settle_s * 1e9), s.settle_s + s.image_timeout_s
                after = "the pose answer" + (f" + settle_s {s.settle_s:g} s" if s.settle_s else "")
            else:
                since, timeout, after = trigger_ns, s.image_timeout_s, "the trigger"
            stamp, receipt, msg, arrival = await self._fresh_image(cam, since, timeout, rec, after, s.freshness)
        except AcquireFailed:
            rec.wait_s += time.perf_counter() - start
            raise
        finally:
            self._flush_ocv_pose(rec)  # a view that failed before its pose request was sent
        resumed = time.perf_counter()
        ready = min(max(start, arrival), resumed)
        rec.wait_s += ready - start
        rec.hops_s += resumed - ready
        try:
            rgb = image_to_rgb(msg, where=f"{cam.topic} ({view})")
            # read-only: the model then knows it unchanged when asked again (no checksum: VerifierModel)
            rgb.flags.writeable = False
        except ImageError as exc:
            raise AcquireFailed(f"undecodable image on {cam.topic}: {exc.problem}") from None
        finally:
            rec.decode_s += time.perf_counter() - resumed
        rec.stamps[view] = stamp
        rec.receipts[view] = receipt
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
        t = time.perf_counter()  # (the caller, _acquire, counts all of this as waiting for the world)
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
        self._flush_ocv_pose(rec)  # the OCV's pose goes out while the camera moves
        done = await wait_for(self, fut, s.pose_timeout_s, self._io_group)
        if not done:
            client.remove_pending_request(fut)
            fut.cancel()
            raise AcquireFailed(f"pose service {name} did not answer within {s.pose_timeout_s:g} s")
        if fut.cancelled() or fut.exception() is not None:
            raise AcquireFailed(f"pose service {name} call failed: {fut.exception()}")
        if not fut.result().plan.poses:
            raise AcquireFailed(f"unreachable: pose service {name} answered an empty plan")
        return now_ns(self)

    def _on_choice(self, view: str, role: str, rec: _Record | None = None) -> None:
        """The OCV candidate's pose on ``ocv_pose``: now on a fixed rig; on a moving camera right after
        its pose request is sent (:meth:`_move_camera`), so that publishing overlaps the motion."""
        if role != "ocv":
            return
        if self.moving and rec is not None:
            rec.ocv_pending = view
            return
        self._publish_ocv_pose(view)

    def _publish_ocv_pose(self, view: str) -> None:
        pose = self.model.pose(view)
        if pose is not None:
            self._ocv_pub.publish(pose_stamped(pose, self.views_config.frame_id, now_ns(self)))

    def _flush_ocv_pose(self, rec: _Record) -> None:
        """Publish the OCV pose :meth:`_on_choice` left for the moving camera's request (if any)."""
        view, rec.ocv_pending = rec.ocv_pending, ""
        if view:
            self._publish_ocv_pose(view)

    # ------------------------------------------------------------------ triggers
    def _next_trial(self, prefix: str) -> str:
        with self._lock:
            self._counter += 1
            return f"{prefix}_{self._counter:04d}"

    async def _on_task_done(self, msg: Header, info: Any) -> None:
        t0 = _arrival(info)  # the trigger's arrival: from the middleware's reception, not the callback
        trial = msg.frame_id.strip() or self._next_trial("trial")
        pairing = _Pairing(trial, time.monotonic(), Future())
        with self._lock:
            self._pairing = pairing
        verdict: Verdict | None = None
        try:
            verdict = await self._run(trial, stamp_ns(msg.stamp) or now_ns(self), t0)
        finally:  # a verify call paired with this trial answers with its verdict
            pairing.verdict.set_result(verdict)
            if self.executor is not None:
                self.executor.wake()

    async def _on_verify(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        t0 = time.perf_counter()
        window = float(self.get_parameter("pair_window_s").value)
        with self._lock:
            self._verify_calls += 1
            pairing = self._pairing
            if (pairing is None or pairing.claimed or window <= 0
                    or time.monotonic() - pairing.at > window):
                pairing = None
            else:  # the trial's one verification answers this call: claimed, once per task_done
                pairing.claimed = True
                self.stats["paired"] += 1
        try:
            if pairing is not None:
                verdict = await pairing.verdict
                if verdict is None:  # its verification was abandoned (the node is going down)
                    verdict = stale(pairing.trial, self._mode(), "the verification of this trial was abandoned", t0)
            else:
                verdict = await self._run(self._next_trial("verify"), now_ns(self), t0)
        finally:
            with self._lock:
                self._verify_calls -= 1
        response.success = verdict.level == OK
        response.message = verify_answer(verdict)
        return response

    def _mode(self) -> str:
        """The ``mode`` parameter, "" while unconfigured (it is the bundle's)."""
        return str(self.get_parameter("mode").value) if self.has_parameter("mode") else ""

    async def run_verification(self, trial: str, trigger_ns: int | None = None) -> Verdict:
        """Run (or queue, or reject: see the busy policy) one verification; publishes and returns
        its verdict. For use from another ``async`` callback of this node's executor."""
        return await self._run(trial, now_ns(self) if trigger_ns is None else trigger_ns, time.perf_counter())

    async def _run(self, trial: str, trigger_ns: int, t0: float) -> Verdict:
        gate: Future | None = None
        rejection = ""
        with self._lock:
            if not self._accepting:  # a trigger that raced a deactivate or shutdown
                rejection = f"rejected: the verifier is not active ({self.lifecycle_state})"
                self.stats["rejected"] += 1
            elif self._active is None:
                self._active = trial
            elif self._queued is None:
                self._queued = trial
                gate = self._gate = Future()
            else:
                rejection = f"rejected: busy with trial {self._active} (trial {self._queued} is queued)"
                self.stats["rejected"] += 1
        if rejection:
            verdict = stale(trial, self._mode(), rejection, t0)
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
                self._publish_verdict(verdict, t0=t0)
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

        # never take time 0 for "now": with use_sim_time and no /clock yet, wait for it (bounded)
        if not await self._wait_for_clock(s.image_timeout_s, rec):
            verdict = stale(trial, s.mode, rec.clock_missing, t0)
            verdict.wait_ms = 1000 * rec.wait_s
            verdict.extra["rig"] = "moving" if self.moving else "fixed"
            return verdict, rec
        if not clock_running(trigger_ns):  # a trigger stamped 0 that arrived before the clock ran: now
            trigger_ns = now_ns(self)

        verdict = await verify(self.model, acquire, trial=trial, mode=s.mode, min_confidence=s.min_confidence,
                               max_views=s.max_views or None, t0=t0,
                               on_choice=lambda view, role: self._on_choice(view, role, rec),
                               max_miss_rate=s.max_miss_rate, on_uncertain=s.on_uncertain,
                               check_novelty=bool(self.get_parameter("check_novelty").value))
        verdict.wait_ms = 1000 * rec.wait_s
        verdict.stages_ms.update(hops=1000 * rec.hops_s, decode=1000 * rec.decode_s)
        verdict.extra["rig"] = "moving" if self.moving else "fixed"
        if cnn0 is not None:  # images that went through the CNN for this verdict
            verdict.extra["cnn_images"] = str(extractor.forward_images_ - cnn0)
        for view, ns in rec.stamps.items():
            verdict.extra[f"stamp_{view}"] = str(ns)
        for view, ns in rec.receipts.items():
            verdict.extra[f"receipt_{view}"] = str(ns)
        return verdict, rec

    async def _wait_for_clock(self, timeout_s: float, rec: _Record) -> bool:
        """Whether the node's clock runs, waiting up to ``timeout_s`` (steady time) for it: with
        ``use_sim_time`` it reads 0 until the first ``/clock`` message. On a timeout
        ``rec.clock_missing`` holds the verdict's reason."""
        if clock_running(now_ns(self)):
            return True
        t = time.perf_counter()
        try:
            while not clock_running(now_ns(self)) and time.perf_counter() - t < timeout_s:
                await sleep(self, 0.02, self._io_group)
        finally:
            rec.wait_s += time.perf_counter() - t
        if clock_running(now_ns(self)):
            return True
        rec.clock_missing = (f"{CLOCK_WAIT}: no /clock message within {timeout_s:g} s (start the simulator or "
                             "its /clock bridge, or set use_sim_time:=false)")
        return False

    def clock_state(self) -> str:
        """``system time``, ``sim time`` or, while use_sim_time is true and no /clock came,
        :data:`viewsel_ros.runtime.freshness.CLOCK_WAIT`."""
        if not self.get_clock().ros_time_is_active:
            return "system time"
        return "sim time" if clock_running(now_ns(self)) else CLOCK_WAIT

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
    def _publish_verdict(self, verdict: Verdict, record: bool = True, t0: float | None = None) -> None:
        """Publish ``verdict``; ``record`` = it counts as the last verification (not a rejection).
        With ``t0`` (the trigger's arrival) ``latency_ms`` is measured just before the message goes out
        (the message built), and ``stage_publish_ms`` is the part after the verification concluded."""
        status = DiagnosticStatus(level=LEVELS[verdict.level], name=f"viewsel/{verdict.trial}",
                                  message=verdict.status_message, hardware_id=self.get_fully_qualified_name())
        pairs = verdict.values()
        if t0 is not None:
            pairs.setdefault("stage_publish_ms", "")
        kvs = [KeyValue(key=k, value=v) for k, v in pairs.items()]
        if t0 is not None:
            latency = 1000 * (time.perf_counter() - t0)
            verdict.stages_ms["publish"] = max(0.0, latency - verdict.latency_ms)
            verdict.latency_ms = latency
            for kv in kvs:
                if kv.key == "latency_ms":
                    kv.value = f"{latency:.1f}"
                elif kv.key == "stage_publish_ms":
                    kv.value = f"{verdict.stages_ms['publish']:.2f}"
        status.values = kvs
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
            unfamiliar = set(verdict.extra.get("unfamiliar", "").split(","))
            for key, score in verdict.extra.items():  # novelty_<view>: every image checked
                if key.startswith("novelty_"):
                    view = key[len("novelty_"):]
                    seen = self._novelty_seen.setdefault(view, deque(maxlen=NOVELTY_STREAK))
                    seen.append((view in unfamiliar, float(score)))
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

    def _publish_idle_diagnostics(self) -> None:
        """``/diagnostics`` without a bundle (unconfigured, finalized): the state, ``model_dir`` and why
        the last transition failed (level ERROR while a failed one is the last word)."""
        with self._lock:
            stats = dict(self.stats)
        error = stats["last_transition_error"]
        model_dir = str(self.get_parameter("model_dir").value)
        values = {"state": self.lifecycle_state, "model_dir": model_dir, "last_transition_error": error,
                  "verifications": str(stats["verifications"]), "rejected": str(stats["rejected"]),
                  "clock": self.clock_state()}
        status = DiagnosticStatus(level=DiagnosticStatus.ERROR if error else DiagnosticStatus.OK,
                                  name=f"{self.get_name()}: verifier", hardware_id=model_dir,
                                  message=f"{self.lifecycle_state}: {error}" if error else self.lifecycle_state,
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        header = Header(stamp=ros.to_stamp(now_ns(self)))
        self._diag_pub.publish(DiagnosticArray(header=header, status=[status]))

    def _publish_diagnostics(self) -> None:
        if self.model is None:  # unconfigured or finalized: no bundle, no cameras
            self._publish_idle_diagnostics()
            return
        with self._lock:
            stats, active, queued = dict(self.stats), self._active, self._queued
        level = DiagnosticStatus.OK
        message = f"busy with trial {active}" if active else "ready"
        if stats["last_level"] == STALE:
            level, message = DiagnosticStatus.WARN, f"last verification could not verify: {stats['last_message']}"
        elif stats["last_warning"]:
            level, message = DiagnosticStatus.WARN, f"last verdict carried a warning: {stats['last_warning']}"
        with self._lock:  # a view that keeps being unfamiliar: a camera moved, covered or in the dark?
            streaks = {v: list(seen) for v, seen in self._novelty_seen.items()
                       if len(seen) == NOVELTY_STREAK and all(u for u, _ in seen)}
        if streaks:
            note = "; ".join(f"camera {v} moved or blocked? its last {NOVELTY_STREAK} images were unfamiliar "
                             f"(novelty {seen[-1][1]:.2f} > {self.model.novelty_threshold(v) or 0:.2f})"
                             for v, seen in sorted(streaks.items()))
            message = note if level == DiagnosticStatus.OK else f"{message}; {note}"
            level = max(level, DiagnosticStatus.WARN)
        values = {"model_dir": self.model_dir, "bundle_mode": self.model.mode, "iov": self.model.iov or "",
                  "mode": str(self.get_parameter("mode").value), "views": ",".join(self.model.views),
                  "rig": "moving" if self.moving else "fixed", "busy_with": active or "", "queued": queued or "",
                  "verifications": str(stats["verifications"]), "stale": str(stats["stale"]),
                  "rejected": str(stats["rejected"]), "last_trial": stats["last_trial"],
                  "last_verdict": stats["last_message"], "last_latency_ms": f"{stats['last_latency_ms']:.1f}",
                  "last_wait_ms": f"{stats['last_wait_ms']:.1f}", "warnings": str(stats["warnings"]),
                  "last_warning": stats["last_warning"]}
        if self.model.has_novelty:
            values.update(check_novelty=str(bool(self.get_parameter("check_novelty").value)).lower(),
                          unfamiliar_views=",".join(sorted(streaks)))
        if self._heatmap_pub is not None:
            values.update(publish_heatmap=str(bool(self.get_parameter("publish_heatmap").value)).lower(),
                          heatmaps=str(stats["heatmaps"]), heatmap_errors=str(stats["heatmap_errors"]),
                          last_heatmap_error=stats["last_heatmap_error"])
        clock = self.clock_state()  # use_sim_time without /clock: nothing can be fresh, say so first
        values.update(clock=clock, stamp_source=str(self.get_parameter("stamp_source").value),
                      max_image_age_s=f"{float(self.get_parameter('max_image_age_s').value):g}")
        if clock == CLOCK_WAIT:
            level, message = DiagnosticStatus.WARN, CLOCK_WAIT
        now = time.monotonic()
        for cam in self._cameras.values():
            with cam.lock:
                count, last_rx = cam.count, cam.last_rx
            values[f"images {cam.topic}"] = str(count)
            values[f"image_age_s {cam.topic}"] = f"{now - last_rx:.1f}" if count else "never"
            values[f"image_type {cam.topic}"] = IMAGE_TYPE if cam.msg_type is Image else COMPRESSED_TYPE
        # the lifecycle: inactive = the bundle loaded, no camera subscribed, no trigger taken
        values.update(state=self.lifecycle_state, last_transition_error=stats["last_transition_error"],
                      pair_window_s=f"{float(self.get_parameter('pair_window_s').value):g}", paired=str(stats["paired"]))
        if self.lifecycle_state != ACTIVE and level == DiagnosticStatus.OK:
            message = self.lifecycle_state
        if stats["last_transition_error"]:  # e.g. a deactivate refused while a verification ran
            level, message = max(level, DiagnosticStatus.WARN), stats["last_transition_error"]
        status = DiagnosticStatus(level=level, name=f"{self.get_name()}: verifier", message=message,
                                  hardware_id=self.model_dir,
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        header = Header(stamp=ros.to_stamp(now_ns(self)))
        self._diag_pub.publish(DiagnosticArray(header=header, status=[status]))


def _arrival(info: Any) -> float:
    """When the middleware received a message, as ``time.perf_counter()``: from the subscription's
    MessageInfo (``received_timestamp``, ns of the system clock); the time of the callback itself
    when the middleware gives none (0) or one that does not fit (in the future, or > 10 s ago)."""
    now = time.perf_counter()
    received = info.get("received_timestamp", 0) if isinstance(info, dict) else 0
    if received:
        lag = (time.time_ns() - int(received)) / 1e9
        if 0.0 <= lag < 10.0:
            return now - lag
    return now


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
