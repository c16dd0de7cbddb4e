"""What the nodes share: QoS from parameters, message ⇄ numpy/core conversions, parameter checks.

Only this package's shell (``viewsel_ros.nodes``) imports rclpy; the core never does.
"""

from __future__ import annotations

import array
import math
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import Pose as PoseMsg
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header

from viewsel_ros.contract import Pose
from viewsel_ros.io.images import encode_compressed, encode_image, msg_to_rgb

RELIABILITY = {"best_effort": ReliabilityPolicy.BEST_EFFORT, "reliable": ReliabilityPolicy.RELIABLE}
DURABILITY = {"volatile": DurabilityPolicy.VOLATILE, "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}

#: A latched topic (markers): late joiners get the last message.
LATCHED_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Contract topics (trigger, outcome, verdict): reliable, a few messages deep.
EVENT_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)


def camera_qos(reliability: str = "", depth: int = 0) -> QoSProfile:
    """Sensor-data QoS (best effort, depth 5), with the reliability and depth overridable.

    ``reliability`` is ``""`` (keep sensor-data's), ``best_effort`` or ``reliable``;
    ``depth`` 0 keeps sensor-data's depth.
    """
    qos = QoSProfile(history=qos_profile_sensor_data.history, depth=qos_profile_sensor_data.depth,
                     reliability=qos_profile_sensor_data.reliability,
                     durability=qos_profile_sensor_data.durability)
    if reliability:
        qos.reliability = RELIABILITY[reliability]
    if depth:
        qos.depth = int(depth)
    return qos


# ----------------------------------------------------------------------------- time
def stamp_ns(stamp: TimeMsg) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def to_stamp(ns: int) -> TimeMsg:
    return TimeMsg(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def now_ns(node: Node) -> int:
    return int(node.get_clock().now().nanoseconds)


# ----------------------------------------------------------------------------- images
def image_to_rgb(msg: Image | CompressedImage, where: str = "") -> np.ndarray:
    """A live Image/CompressedImage as an (H, W, 3) uint8 RGB array (raises ImageError)."""
    return msg_to_rgb(msg, where=where)


def rgb_to_image(rgb: np.ndarray, stamp_ns_: int, frame_id: str, encoding: str = "rgb8") -> Image:
    """An (H, W, 3) RGB array as a ``sensor_msgs/msg/Image`` (the data is copied once)."""
    f = encode_image(rgb, encoding)
    msg = Image(header=Header(stamp=to_stamp(stamp_ns_), frame_id=frame_id), height=int(f["height"]),
                width=int(f["width"]), encoding=str(f["encoding"]), is_bigendian=int(f["is_bigendian"]),
                step=int(f["step"]))
    msg.data = _byte_array(f["data"])
    return msg


def rgb_to_compressed(rgb: np.ndarray, stamp_ns_: int, frame_id: str, fmt: str = "jpeg") -> CompressedImage:
    fmt_str, data = encode_compressed(rgb, fmt)
    msg = CompressedImage(header=Header(stamp=to_stamp(stamp_ns_), frame_id=frame_id), format=fmt_str)
    msg.data = _byte_array(data)
    return msg


def _byte_array(data: np.ndarray) -> array.array:
    """``array.array('B')`` of ``data``'s bytes in one memcpy (``array.array('B', memoryview)``
    iterates per byte: ~100× slower for a 640×480 image)."""
    out = array.array("B")
    out.frombytes(memoryview(np.ascontiguousarray(data)).cast("B"))
    return out


# ----------------------------------------------------------------------------- poses
def pose_to_msg(pose: Pose) -> PoseMsg:
    msg = PoseMsg()
    msg.position.x, msg.position.y, msg.position.z = (float(v) for v in pose.position)
    (msg.orientation.x, msg.orientation.y, msg.orientation.z,
     msg.orientation.w) = (float(v) for v in pose.orientation)
    return msg


def msg_to_pose(msg: PoseMsg) -> Pose:
    p, q = msg.position, msg.orientation
    return Pose((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))


def pose_stamped(pose: Pose, frame_id: str, stamp_ns_: int) -> PoseStamped:
    return PoseStamped(header=Header(stamp=to_stamp(stamp_ns_), frame_id=frame_id), pose=pose_to_msg(pose))


# ----------------------------------------------------------------------------- parameters
def pose_distance(a: Pose, b: Pose) -> tuple[float, float]:
    """Position distance (m) and rotation angle (rad) between two poses."""
    d = math.dist(a.position, b.position)
    qa, qb = np.asarray(a.orientation, float), np.asarray(b.orientation, float)
    na, nb = np.linalg.norm(qa), np.linalg.norm(qb)
    if na < 1e-9 or nb < 1e-9:
        return d, math.pi
    dot = abs(float(np.dot(qa / na, qb / nb)))
    return d, 2.0 * math.acos(min(1.0, dot))


def as_string_list(value: Any) -> list[str]:
    """A dynamically typed string-array parameter as a list: None/"" → [], ``"a"`` → ["a"], lists kept."""
    if value is None:
        return []
    if isinstance(value, str):
        return [value] if value.strip() else []
    return [str(v) for v in value]


def string_list(value: Any) -> str:
    """Check: one string or a list of non-empty strings ("" when fine, else the reason)."""
    if isinstance(value, str):
        return ""
    if isinstance(value, (list, tuple)) and all(isinstance(v, str) and v.strip() for v in value):
        return ""
    return "must be a list of non-empty strings, e.g. [a, b]"


Check = Callable[[Any], str]  # returns "" when the value is fine, else the reason


def declare(node: Node, name: str, default: Any, description: str, *, read_only: bool = False,
            check: Check | None = None, dynamic_typing: bool = False) -> Any:
    """Declare a parameter with a descriptor; returns its value. A bad start value raises
    ``ValueError`` with the parameter name and the reason.

    ``dynamic_typing`` lets the value's type differ from the default's (e.g. ``-p timeout:=5``, an
    integer, for a float parameter); ``check`` must then check the type. A value of the wrong type
    for a statically typed parameter is also reported as ``ValueError`` (not rclpy's exception).
    """
    from rclpy.exceptions import ParameterException

    kwargs: dict[str, Any] = {}
    if default is None or dynamic_typing:
        kwargs["dynamic_typing"] = True
    try:
        node.declare_parameter(name, default if default is not None else Parameter.Type.NOT_SET,
                               ParameterDescriptor(description=description, read_only=read_only, **kwargs))
    except ParameterException as exc:
        raise ValueError(f"parameter {name!r}: {exc}") from None
    value = node.get_parameter(name).value
    if check is not None:
        reason = check(value)
        if reason:
            raise ValueError(f"parameter {name!r} = {value!r}: {reason}")
    return value


def validate_on_set(node: Node, checks: dict[str, Check]) -> None:
    """Reject runtime parameter changes that fail their check, with the reason."""

    def callback(params: Iterable[Parameter]) -> SetParametersResult:
        for p in params:
            check = checks.get(p.name)
            if check is not None:
                reason = check(p.value)
                if reason:
                    return SetParametersResult(successful=False, reason=f"{p.name}: {reason}")
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(callback)


def one_of(*values: str) -> Check:
    return lambda v: "" if v in values else f"must be one of {list(values)}"


def non_negative(v: Any) -> str:
    return "" if isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0 else "must be a number >= 0"


def positive(v: Any) -> str:
    return "" if isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 else "must be a number > 0"


def probability(v: Any) -> str:
    return "" if isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v <= 1 else "must be in [0, 1]"


def integer_in(low: int, high: int | None = None) -> Check:
    """An integer (not bool) in ``[low, high]`` (no upper bound when ``high`` is None)."""
    def check(v: Any) -> str:
        ok = isinstance(v, int) and not isinstance(v, bool) and v >= low and (high is None or v <= high)
        return "" if ok else (f"must be an integer in [{low}, {high}]" if high is not None
                              else f"must be an integer >= {low}")
    return check


def a_string(v: Any) -> str:
    return "" if isinstance(v, str) else "must be a string"


def boolean(v: Any) -> str:
    return "" if isinstance(v, bool) else "must be true or false"


# ----------------------------------------------------------------------------- waiting (async)
_steady_clock: Any = None


def steady_clock() -> Any:
    """A steady (monotonic) rclpy clock: timeouts that neither sim time nor clock jumps stretch."""
    global _steady_clock
    if _steady_clock is None:
        from rclpy.clock import Clock, ClockType

        _steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
    return _steady_clock


async def wait_for(node: Node, future: Any, timeout_s: float, callback_group: Any = None) -> bool:
    """Await an rclpy ``Future`` for at most ``timeout_s`` seconds (steady clock), inside an
    ``async def`` callback. Returns whether the future is done; on a timeout the future is left
    as it is (cancel it if no answer is wanted any more).

    The deadline is a one-shot timer of ``node`` in ``callback_group`` (which must be able to run
    while the awaiting callback runs: not that callback's mutually exclusive group). Both the timer
    and the future's completion wake the executor, so nothing polls.
    """
    from rclpy.task import Future

    if future.done() or timeout_s <= 0:
        return bool(future.done())
    gate = Future()

    def release(*_: Any) -> None:
        if not gate.done():
            gate.set_result(None)
        executor = node.executor
        if executor is not None:
            executor.wake()

    timer = node.create_timer(float(timeout_s), release, callback_group=callback_group, clock=steady_clock())
    future.add_done_callback(release)
    try:
        await gate
    finally:
        # also runs when an abandoned coroutine is closed at shutdown (GeneratorExit), when the
        # timer or the node may already be destroyed: then there is nothing left to clean
        try:
            timer.cancel()
            node.destroy_timer(timer)
        except Exception:
            pass
        future.remove_done_callback(release)
    return bool(future.done())


async def sleep(node: Node, seconds: float, callback_group: Any = None) -> None:
    """``await sleep(node, s)`` inside an ``async def`` callback: lets the executor run other
    callbacks meanwhile (``time.sleep`` would block it). See :func:`wait_for` for the group."""
    from rclpy.task import Future

    await wait_for(node, Future(), seconds, callback_group)


def declare_image_output(node: Node, **kwargs: Any) -> tuple[str, str]:
    """Declare a rig's ``image_type`` (raw | compressed) and ``encoding`` (empty = rgb8 / jpeg)
    parameters; returns (image_type, encoding). An encoding that does not fit the type raises
    ``ValueError`` naming both."""
    from viewsel_ros.io.images import COMPRESSED_FORMATS, RAW_ENCODINGS

    image_type = declare(node, "image_type", "raw", "published image type: raw | compressed",
                         check=one_of("raw", "compressed"), **kwargs)
    enc = declare(node, "encoding", "", "raw: rgb8 bgr8 rgba8 bgra8 mono8 mono16; compressed: jpeg png",
                  check=one_of("", *RAW_ENCODINGS, *COMPRESSED_FORMATS), **kwargs)
    allowed = tuple(COMPRESSED_FORMATS) if image_type == "compressed" else tuple(RAW_ENCODINGS)
    if enc and enc not in allowed:
        raise ValueError(f"parameter 'encoding' = {enc!r} does not fit image_type {image_type!r}: "
                         f"use one of {list(allowed)}")
    return image_type, enc or ("jpeg" if image_type == "compressed" else "rgb8")


def set_up_or_destroy(node: Node, setup: Callable[[], None]) -> None:
    """Run a node's ``setup``; on any error destroy the half-built node and re-raise. A bad topic or
    service name given in a parameter becomes a one-line ``ValueError`` (``run_node`` prints it)."""
    from rclpy.exceptions import NameValidationException

    try:
        try:
            setup()
        except NameValidationException as exc:
            raise ValueError(" ".join(str(exc).split())) from None
    except BaseException:
        node.destroy_node()
        raise


class TrialTimers:
    """A rig's two timers — image publishing at ``rate_hz`` and autoplay every ``period_s`` — kept
    in step with those parameters (and ``autoplay``) when they change at run time."""

    def __init__(self, node: Node, publish_timer: Any, autoplay_timer: Any) -> None:
        self.node, self.publish_timer, self.autoplay_timer = node, publish_timer, autoplay_timer
        node.add_post_set_parameters_callback(self.on_set)

    def on_set(self, params: list[Parameter]) -> None:
        names = {p.name for p in params}
        value = lambda name: self.node.get_parameter(name).value  # noqa: E731
        if "rate_hz" in names:
            self.publish_timer.timer_period_ns = int(1e9 / float(value("rate_hz")))
            self.publish_timer.reset()
        if "period_s" in names:
            self.autoplay_timer.timer_period_ns = int(float(value("period_s")) * 1e9)
        if names & {"period_s", "autoplay"}:
            if value("autoplay"):
                self.autoplay_timer.reset()
            else:
                self.autoplay_timer.cancel()


def run_node(factory: Callable[..., Node], args: list[str] | None = None) -> int:
    """The small ``main()`` every node uses: init, build, spin; exit 0 on Ctrl-C (SIGINT), SIGTERM
    or shutdown, 1 with one clear line when the node cannot start (bad model, bad parameter).

    Signals are Python's, not rclpy's (``SignalHandlerOptions.NO``): SIGINT and SIGTERM raise
    ``KeyboardInterrupt`` in the main thread, which spins in short slices so it sees the signal
    within 0.1 s wherever it arrives (while the model loads, before or during spinning). rclpy's
    own handler raced with start-up: a SIGINT between node construction and the first spin
    could end the process by the signal instead of with status 0.
    """
    import signal
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from viewsel_ros.errors import ViewselError

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, interrupt)
    signal.signal(signal.SIGTERM, interrupt)
    context = rclpy.Context()
    node = None
    executor = None
    try:
        rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
        try:
            node = factory(context=context)
        except (ViewselError, ValueError) as exc:
            print(f"viewsel_ros: cannot start: {exc}", file=sys.stderr, flush=True)
            return 1
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        while context.ok():
            executor.spin_once(timeout_sec=0.1)
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
