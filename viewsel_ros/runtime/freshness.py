"""Which live image counts: the verifier's freshness rule (no ROS).

Every received image has two times: its header ``stamp`` (the camera's clock) and its ``receipt``
time (the verifier node's clock when the message arrived; 0 when that clock was not running yet,
e.g. ``use_sim_time`` before the first ``/clock``). ``stamp_source`` picks the image's time ``t``:
``header`` (the stamp: capture time, exact when the camera and the node share a clock) or ``receipt``
(for cameras that stamp 0 or with a clock of their own; transport latency then counts as age).

An image is judged against ``since`` (the trigger's stamp, or the pose answer + ``settle_s`` for a
moving camera) at node time ``now`` (its arrival, or the moment a buffered one is looked at), in this
order (:meth:`Freshness.judge`):

1. ``header`` and stamp 0 → **refused** when it was received at or after ``since`` (the camera does
   not stamp its images), else **wait** (an unstamped frame from before the trigger, e.g. a
   simulator's very first one at time 0, says nothing about later ones);
2. ``header`` and stamp more than :data:`FUTURE_TOLERANCE_S` after its receipt → **refused**: stamped
   in the future, the camera's clock is ahead of the node's (a stamp in the future would pass every
   "stamped after the trigger" test, so such a camera would make any old image look fresh);
3. ``t`` before ``since`` → **wait**: not fresh yet (a later image may be);
4. ``max_age_s`` > 0 and ``now - t`` > ``max_age_s`` → **wait**: too old (a newer one may come);
5. otherwise → **use**.

A refusal is a fact about the camera (waiting cannot help): the view fails at once with the reason.
A wait lets the caller look at the next image until its timeout; it then reports why none counted.
"""

from __future__ import annotations

from dataclasses import dataclass

#: header stamp vs node clock: how far (s) a stamp may lie after its receipt before it counts as "in
#: the future". Cameras stamp the capture time, before the receipt; what remains is clock offset
#: (NTP/chrony between machines: milliseconds) and, with ``use_sim_time``, the node's clock lagging
#: the simulator by up to one ``/clock`` period (simulators publish it at 30–1000 Hz). 0.1 s covers
#: both and bounds how early an image from a clock-ahead camera can be while still counting.
FUTURE_TOLERANCE_S = 0.1
#: the default ``max_image_age_s`` (see README, "Which image counts")
DEFAULT_MAX_AGE_S = 1.0
STAMP_SOURCES = ("header", "receipt")
USE, WAIT, REFUSE = "use", "wait", "refuse"
#: what the node says while ``use_sim_time`` is true and its clock still reads 0
CLOCK_WAIT = "waiting for /clock (use_sim_time is true)"
STAMP_ZERO = "stamp 0: the camera does not stamp its images; set stamp_source:=receipt"


@dataclass(frozen=True)
class Judgement:
    """What :meth:`Freshness.judge` decided: ``kind`` (use | wait | refuse), ``why`` (wait:
    ``early`` or ``old``; refuse: the reason) and the image's age at ``now`` in seconds."""

    kind: str
    why: str = ""
    age_s: float = 0.0


@dataclass(frozen=True)
class Freshness:
    """The freshness settings of one verification (see the module docstring).

    Args:
        stamp_source: ``header`` or ``receipt``.
        max_age_s: the largest age (s) of a usable image; 0 = no limit.
        future_tolerance_s: see :data:`FUTURE_TOLERANCE_S`.
    """

    stamp_source: str = "header"
    max_age_s: float = DEFAULT_MAX_AGE_S
    future_tolerance_s: float = FUTURE_TOLERANCE_S

    def time_of(self, stamp_ns: int, receipt_ns: int) -> int:
        """The image's time (ns) under ``stamp_source``."""
        return int(receipt_ns if self.stamp_source == "receipt" else stamp_ns)

    def judge(self, stamp_ns: int, receipt_ns: int, since_ns: int, now_ns: int) -> Judgement:
        """Judge one image (module docstring, rules 1–5). All times in ns of the node's clock,
        except ``stamp_ns`` (the camera's)."""
        header = self.stamp_source != "receipt"
        if header and stamp_ns == 0:
            if receipt_ns > 0 and receipt_ns >= since_ns:
                return Judgement(REFUSE, STAMP_ZERO)
            return Judgement(WAIT, "early", (now_ns - receipt_ns) / 1e9 if receipt_ns > 0 else 0.0)
        if header and receipt_ns > 0 and stamp_ns - receipt_ns > self.future_tolerance_s * 1e9:
            ahead = (stamp_ns - receipt_ns) / 1e9
            return Judgement(REFUSE, f"stamped {ahead:.2f} s in the future (beyond the {self.future_tolerance_s:g} s "
                             "tolerance): the camera's clock is ahead of this node's; sync the clocks or set "
                             "stamp_source:=receipt")
        t = self.time_of(stamp_ns, receipt_ns)
        age = (now_ns - t) / 1e9
        if t < since_ns:
            return Judgement(WAIT, "early", age)
        if self.max_age_s > 0 and age > self.max_age_s:
            return Judgement(WAIT, "old", age)
        return Judgement(USE, "", age)


def clock_running(now_ns: int) -> bool:
    """Whether a node clock reading is a time: 0 is the ROS clock before its first ``/clock``
    message (``use_sim_time``), never "now"."""
    return int(now_ns) != 0
