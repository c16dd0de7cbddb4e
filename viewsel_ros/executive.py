"""A task-executive client of the verifier: a py_trees behaviour that verifies the task's outcome.

Optional: it needs ``py_trees`` (``pip install py_trees``; on ROS 2 Jazzy ``sudo apt install
ros-jazzy-py-trees``, rosdep key ``py_trees``). Nothing else in the package imports this module,
so the verifier, the CLI and the core run without py_trees.

:class:`VerifyOutcome` is a ``py_trees.behaviour.Behaviour``. In ``setup()`` it creates, on the
rclpy node it is given, a client of the verifier's ``verify`` service (``std_srvs/srv/Trigger``) and
a subscription to its ``verdict`` topic (``diagnostic_msgs/msg/DiagnosticStatus``). On its first tick
(each time the tree enters it) it calls ``verify`` asynchronously and returns at once; it never
blocks. The caller ticks the tree (e.g. from a timer of that node) and spins the node:

* RUNNING while the call runs (and while it waits for the service to appear, at most
  ``server_wait_s``);
* SUCCESS when the answer says the outcome is the success class (``response.success``);
* FAILURE otherwise: another class, an abstention (WARN), a verification that could not be made
  (STALE), no answer within ``timeout_s`` (reason ``timeout after <timeout_s> s``; the call is
  cancelled), no ``verify`` service within ``server_wait_s``, or an answer that is not a verifier
  answer. The reason is on the blackboard.

The structured verdict goes to the blackboard key ``blackboard_key`` (and :attr:`VerifyOutcome.verdict`)
when the behaviour finishes: a dict with ``outcome`` (the class; None unless ``kind`` is
``verdict``), ``confidence``, ``iov``, ``ocv`` (None for none), ``views`` (the views classified,
in order), ``reason`` (abstain / stale / timeout / error; None for a verdict), ``trial`` (the
verifier's trial id), ``kind`` (``verdict``, ``abstain``, ``stale``, ``timeout``, ``unavailable``,
``error``), ``success`` (bool), ``level`` (``OK`` / ``ERROR`` / ``WARN`` / ``STALE`` or None),
``warning`` (an image's warning, e.g. not aligned; None when none) and ``message`` (the raw answer).

**Where views and trial come from.** The answer's message
(:func:`viewsel_ros.runtime.verify.parse_verify_message`) gives outcome, confidence, IOV, OCV, the
reason, the warning and the trial id (the verifier ends every answer with `` trial=<id>``: its own
``verify_<n>``, or the ``task_done`` trial the call was paired with within its ``pair_window_s``).
The views classified come from the verifier's verdict on the ``verdict`` topic (published just before
it answers), and so does the trial id when the answer has none (a verifier before the trial field).
The matching verdict is the newest one received between ``verdict_lookback_s`` before the call and
the answer that this behaviour has not matched before and that is named ``viewsel/<trial>`` — or,
without a trial id, says the same thing: the same level (OK/ERROR for a verdict, WARN, STALE),
outcome, IOV, OCV, confidence (within the message's three decimals) and, for abstain and stale, the
same reason. If none has arrived by the answer, the first such verdict within ``verdict_wait_s``
after it (the behaviour stays RUNNING meanwhile); with none, ``views`` is None. The look-back covers
a paired call, whose verdict may have been published before the call: keep it at least the
verifier's ``pair_window_s`` (2 s by default).

**Timeout.** ``timeout_s`` counts from the call. The verifier always answers, within about
``n × (pose_timeout_s + settle_s + image_timeout_s)`` plus inference for a bundle of n views (each
view is asked for at most once; when none gives an image the answer is ``stale``), and twice that
when the call is queued behind a running verification; a timeout shorter than that abandons
verifications the verifier would have finished. :func:`worst_case_s` is that bound, and the
default :data:`DEFAULT_TIMEOUT_S` is it for 21 views at the moving-camera parameters
(``config/verifier.moving_camera.yaml``: 10 + 0.2 + 2 s per view). On a timeout, and when the tree
halts the behaviour while the call runs (``terminate``), the pending call is cancelled: its answer
is dropped (the verifier still finishes that verification and publishes its verdict).

Works with py_trees 2.2.x to 2.6 (ROS 2 Jazzy ships 2.3.0): it uses only ``Behaviour``
(``setup``/``initialise``/``update``/``terminate``/``shutdown``), ``attach_blackboard_client``,
``blackboard.Client.register_key``/``set``, ``common.Access`` and ``common.Status``.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from typing import Any

try:
    import py_trees
except ImportError as exc:  # the one line a user needs, instead of a bare ModuleNotFoundError
    raise ImportError(
        "viewsel_ros.executive: needs py_trees, which cannot be imported "
        f"({type(exc).__name__}: {exc}) (fix: pip install py_trees, or on ROS 2 Jazzy "
        "sudo apt install ros-jazzy-py-trees, rosdep key py_trees)", name="py_trees") from exc

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from std_srvs.srv import Trigger

from viewsel_ros.errors import ConfigError, ViewselError
from viewsel_ros.nodes.ros import EVENT_QOS
from viewsel_ros.runtime.verify import parse_verify_message

#: Seconds of model time per view tried (a backbone pass is ~10 ms here; generous for a robot's CPU).
INFERENCE_S = 0.05
#: Verdict levels by DiagnosticStatus level.
LEVEL_NAMES = {DiagnosticStatus.OK: "OK", DiagnosticStatus.ERROR: "ERROR", DiagnosticStatus.WARN: "WARN",
               DiagnosticStatus.STALE: "STALE"}
#: Which levels each kind of answer comes with.
KIND_LEVELS = {"verdict": ("OK", "ERROR"), "abstain": ("WARN",), "stale": ("STALE",)}
VERDICT_KEYS = ("outcome", "confidence", "iov", "ocv", "views", "reason", "trial", "kind", "success", "level",
                "warning", "message")


def worst_case_s(n_views: int, pose_timeout_s: float = 10.0, settle_s: float = 0.0, image_timeout_s: float = 2.0,
                 inference_s: float = INFERENCE_S) -> float:
    """The longest a verification of a bundle with ``n_views`` views takes: every view tried once,
    each failing only at its deadlines, ``n_views × (pose_timeout_s + settle_s + image_timeout_s +
    inference_s)`` (a fixed rig has no motion: pass ``pose_timeout_s=0``)."""
    return float(n_views) * (float(pose_timeout_s) + float(settle_s) + float(image_timeout_s) + float(inference_s))


#: 21 views at the moving-camera parameters: 21 × (10 + 0.2 + 2 + 0.05) s = 257.25 s, rounded up.
DEFAULT_TIMEOUT_S = float(math.ceil(worst_case_s(21, 10.0, 0.2, 2.0) / 10.0) * 10)


def _seconds(where: str, value: Any, *, positive: bool) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not math.isfinite(v) or v < 0 or (positive and v == 0):
        raise ConfigError(where, f"must be a finite number of seconds {'> 0' if positive else '>= 0'}, got {value!r}",
                          f"e.g. {where.rsplit(' ', 1)[-1]}=" + ("60.0" if positive else "1.0"))
    return v


def _verdict_topic(service: str) -> str:
    """The verdict topic beside ``service``: its last name replaced by ``verdict``."""
    head, sep, _ = service.rpartition("/")
    return f"{head}{sep}verdict"


class VerifyOutcome(py_trees.behaviour.Behaviour):
    """Ask the verifier whether the task succeeded (module docstring).

    Args:
        name: the behaviour's name.
        node: the rclpy node that carries the client and the subscription (it may also come as
            ``setup(node=...)``, as py_trees_ros passes it). The caller spins it.
        service: the verifier's ``verify`` service (relative names resolve in the node's namespace).
        timeout_s: seconds from the call to the answer before FAILURE ``timeout after <timeout_s> s``.
        blackboard_key: where the structured verdict is written (a dict, see the module docstring).
        verdict_topic: the verifier's verdict topic (default: ``verdict`` beside ``service``).
        server_wait_s: how long the first tick waits for the service to appear before FAILURE.
        verdict_wait_s: how long after the answer to wait for its verdict on the topic.
        verdict_lookback_s: how long before the call a verdict may have been published and still be
            this call's (at least the verifier's ``pair_window_s``).

    Raises:
        ConfigError: a bad argument (the message names it).
    """

    def __init__(self, name: str = "VerifyOutcome", node: Any = None, service: str = "verify",
                 timeout_s: float = DEFAULT_TIMEOUT_S, blackboard_key: str = "viewsel_verdict", *,
                 verdict_topic: str | None = None, server_wait_s: float = 5.0, verdict_wait_s: float = 1.0,
                 verdict_lookback_s: float = 5.0) -> None:
        super().__init__(name)
        where = f"VerifyOutcome {name!r}"
        if not isinstance(service, str) or not service.strip("/"):
            raise ConfigError(f"{where} service", f"must name the verify service, got {service!r}",
                              "e.g. service='verify' or '/robot/verify'")
        if not isinstance(blackboard_key, str) or not blackboard_key.strip("/"):
            raise ConfigError(f"{where} blackboard_key", f"must be a non-empty key, got {blackboard_key!r}",
                              "e.g. blackboard_key='viewsel_verdict'")
        self.node = node
        self.service = service
        self.verdict_topic = _verdict_topic(service) if verdict_topic is None else str(verdict_topic)
        self.timeout_s = _seconds(f"{where} timeout_s", timeout_s, positive=True)
        self.server_wait_s = _seconds(f"{where} server_wait_s", server_wait_s, positive=False)
        self.verdict_wait_s = _seconds(f"{where} verdict_wait_s", verdict_wait_s, positive=False)
        self.verdict_lookback_s = _seconds(f"{where} verdict_lookback_s", verdict_lookback_s, positive=False)
        self.blackboard_key = blackboard_key
        self.blackboard = self.attach_blackboard_client(name=name)
        self.blackboard.register_key(key=blackboard_key, access=py_trees.common.Access.WRITE)
        #: the structured verdict of the last finished run (None before)
        self.verdict: dict[str, Any] | None = None
        #: the Future of the call in flight (None when no call runs)
        self.pending: Any = None
        self.client: Any = None
        self._subscription: Any = None
        self._lock = threading.Lock()
        self._verdicts: deque[tuple[int, float, DiagnosticStatus]] = deque(maxlen=64)  # (seq, receipt, msg)
        self._seq = 0
        self._matched: set[int] = set()  # seq of the verdicts matched already
        self._answer_t: float | None = None
        self._t_start = self._t_sent = 0.0
        self._answer: Any = None

    # ------------------------------------------------------------------ py_trees lifecycle
    def setup(self, **kwargs: Any) -> None:
        """Create the service client and the verdict subscription on the node.

        Raises:
            ConfigError: no node was given (neither ``node=`` nor ``setup(node=...)``).
        """
        if kwargs.get("node") is not None and self.node is None:
            self.node = kwargs["node"]
        if self.node is None:
            raise ConfigError(f"VerifyOutcome {self.name!r}", "has no rclpy node to call the verifier from",
                              "pass node= to VerifyOutcome, or tree.setup(node=node)")
        if self.client is not None:
            return
        group = MutuallyExclusiveCallbackGroup()
        self.client = self.node.create_client(Trigger, self.service, callback_group=group)
        self._subscription = self.node.create_subscription(DiagnosticStatus, self.verdict_topic, self._on_verdict,
                                                           EVENT_QOS, callback_group=group)

    def initialise(self) -> None:
        self._cancel()
        with self._lock:
            self._answer_t, self._answer = None, None
        self._t_start = time.monotonic()
        self.feedback_message = "calling " + self.service

    def update(self) -> py_trees.common.Status:
        if self.client is None:
            return self._finish({"kind": "error", "reason": f"VerifyOutcome {self.name!r}: setup() was not called "
                                 "(fix: tree.setup(...) before ticking)"})
        now = time.monotonic()
        if self.pending is None and self._answer is None:
            if not self.client.service_is_ready():
                if now - self._t_start >= self.server_wait_s:
                    return self._finish({"kind": "unavailable", "reason": (
                        f"service {self.client.service_name} not available within {self.server_wait_s:g} s "
                        "(is the verifier running and active?)")})
                self.feedback_message = f"waiting for {self.client.service_name}"
                return py_trees.common.Status.RUNNING
            self._t_sent = time.monotonic()
            self.pending = self.client.call_async(Trigger.Request())
            self.pending.add_done_callback(self._on_answer)
            self.feedback_message = f"verifying ({self.client.service_name})"
            return py_trees.common.Status.RUNNING
        with self._lock:
            answer_t = self._answer_t
        if answer_t is None:
            if now - self._t_sent >= self.timeout_s:
                self._cancel()
                return self._finish({"kind": "timeout", "reason": f"timeout after {self.timeout_s:g} s"})
            return py_trees.common.Status.RUNNING
        if self._answer is None:  # first tick after the answer: read it
            future, self.pending = self.pending, None
            error = future.exception()
            if error is not None:
                return self._finish({"kind": "error", "reason": f"verify call failed: {type(error).__name__}: {error}"})
            response = future.result()
            try:
                parsed = parse_verify_message(response.message)
            except ViewselError as exc:
                return self._finish({"kind": "error", "reason": exc.one_line(), "message": response.message,
                                     "success": bool(response.success)})
            self._answer = (response, parsed)
        response, parsed = self._answer
        status = self._match(parsed, answer_t)
        if status is None and now - answer_t < self.verdict_wait_s:
            self.feedback_message = "answered; waiting for its verdict on " + self.verdict_topic
            return py_trees.common.Status.RUNNING
        ok = bool(response.success) and parsed["kind"] == "verdict"
        fields = {**parsed, "message": response.message,
                  "level": ("OK" if ok else "ERROR") if parsed["kind"] == "verdict" else KIND_LEVELS[parsed["kind"]][0]}
        if status is not None:
            values = {kv.key: kv.value for kv in status.values}
            if fields.get("views") is None:
                fields["views"] = [v for v in values.get("views_used", "").split(",") if v]
            fields["trial"] = fields.get("trial") or values.get("trial") or None
        return self._finish(fields, ok)

    def terminate(self, new_status: py_trees.common.Status) -> None:
        """Cancel a call still pending (the tree halted the behaviour, or it timed out)."""
        self._cancel()

    def shutdown(self) -> None:
        """Destroy the client and the subscription (``tree.shutdown()``)."""
        self._cancel()
        if self.node is not None:
            if self.client is not None:
                self.node.destroy_client(self.client)
            if self._subscription is not None:
                self.node.destroy_subscription(self._subscription)
        self.client = self._subscription = None

    # ------------------------------------------------------------------ internals
    def _on_verdict(self, msg: DiagnosticStatus) -> None:
        with self._lock:
            self._seq += 1
            self._verdicts.append((self._seq, time.monotonic(), msg))
            oldest = self._verdicts[0][0]
            self._matched = {s for s in self._matched if s >= oldest}

    def _on_answer(self, future: Any) -> None:
        with self._lock:
            if future is self.pending and not future.cancelled():
                self._answer_t = time.monotonic()

    def _cancel(self) -> None:
        future, self.pending = self.pending, None
        if future is not None and not future.done():
            if self.client is not None:
                self.client.remove_pending_request(future)
            future.cancel()

    def _match(self, parsed: dict[str, Any], answer_t: float) -> DiagnosticStatus | None:
        """The verdict on the topic that this answer reports (module docstring), or None yet."""
        levels = KIND_LEVELS[parsed["kind"]]
        trial = parsed.get("trial")
        with self._lock:
            same = [(s, t, m) for s, t, m in self._verdicts
                    if t >= self._t_sent - self.verdict_lookback_s and s not in self._matched
                    and (m.name == f"viewsel/{trial}" if trial else _says(m, parsed, levels))]
            before = [x for x in same if x[1] <= answer_t]
            after = [x for x in same if x[1] > answer_t]
            found = before[-1] if before else (after[0] if after else None)
            if found is None:
                return None
            self._matched.add(found[0])
            return found[2]

    def _finish(self, fields: dict[str, Any], success: bool = False) -> py_trees.common.Status:
        verdict = {k: fields.get(k) for k in VERDICT_KEYS}
        verdict["success"] = bool(success)
        self.verdict = verdict
        self.blackboard.set(self.blackboard_key, verdict, overwrite=True)
        self.feedback_message = verdict["reason"] or verdict["message"] or ""
        return py_trees.common.Status.SUCCESS if success else py_trees.common.Status.FAILURE


def _says(status: DiagnosticStatus, parsed: dict[str, Any], levels: tuple[str, ...]) -> bool:
    """Whether a verdict message says what the parsed answer says (module docstring)."""
    if LEVEL_NAMES.get(status.level) not in levels:
        return False
    values = {kv.key: kv.value for kv in status.values}
    if parsed["kind"] == "stale":
        return status.message == parsed["reason"]
    if (values.get("iov") or None) != parsed["iov"] or (values.get("ocv") or None) != parsed["ocv"]:
        return False
    try:
        if abs(float(values.get("confidence", "nan")) - parsed["confidence"]) > 0.0006:
            return False
    except ValueError:
        return False
    if parsed["kind"] == "abstain":
        return status.message == parsed["reason"]
    return values.get("outcome") == parsed["outcome"]


__all__ = ["VerifyOutcome", "DEFAULT_TIMEOUT_S", "worst_case_s", "parse_verify_message"]
