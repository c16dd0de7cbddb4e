"""Inspection of bags: what :func:`inspect_bags` reports and what keeps a bag from the contract.

Reads every message of the image, trigger and outcome topics once; problems are listed in the
:class:`BagReport` (one :class:`BagSummary` per bag, one :class:`TopicSummary` per topic), not
raised. What ``viewsel inspect`` prints.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from viewsel_ros.contract import (
    COMPRESSED_TYPE,
    DEFAULT_OUTCOME_TOPIC,
    DEFAULT_TRIGGER_TOPIC,
    IMAGE_TYPE,
    IMAGE_TYPES,
    OUTCOME_TYPE,
    TRIGGER_TYPE,
    Trial,
    TrialSegmenter,
    ViewsConfig,
)
from viewsel_ros.errors import BagError, ImageError
from viewsel_ros.io.bags.storage import Bag, as_paths, examples, open_bag, unique_names
from viewsel_ros.io.images import as_uint8_buffer, check_image_fields, msg_to_rgb


@dataclass
class TopicSummary:
    """One topic in a :class:`BagSummary`.

    ``sizes`` are ``(height, width)`` of the images seen (raw images: all messages, from their
    header fields; compressed images: the first message); ``encodings`` the raw encodings or
    compressed formats seen.
    """

    topic: str
    msgtype: str
    stored_type: str
    count: int
    sizes: list[tuple[int, int]] = field(default_factory=list)
    encodings: list[str] = field(default_factory=list)
    undecodable: int = 0
    first_error: str = ""

    @property
    def is_image(self) -> bool:
        return self.msgtype in IMAGE_TYPES


@dataclass
class BagSummary:
    """What :func:`inspect_bags` found in one bag."""

    path: str
    storage: str
    message_count: int
    duration_s: float
    topics: list[TopicSummary]
    trigger_topic: str
    outcome_topic: str
    trigger_count: int = 0
    trials: int = 0
    complete_trials: int = 0
    label_counts: dict[str, int] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)

    @property
    def image_topics(self) -> list[str]:
        return [t.topic for t in self.topics if t.is_image]

    def topic(self, name: str) -> TopicSummary | None:
        return next((t for t in self.topics if t.topic == name), None)


@dataclass
class BagReport:
    """The result of :func:`inspect_bags`: one :class:`BagSummary` per bag."""

    bags: list[BagSummary]
    config: ViewsConfig | None = None

    @property
    def problems(self) -> list[str]:
        """Every problem of every bag, as ``<bag>: <problem>``."""
        return [f"{b.path}: {p}" for b in self.bags for p in b.problems]

    @property
    def ok(self) -> bool:
        """True when no bag has a problem (it can be used for training as is)."""
        return not self.problems

    def to_dict(self) -> dict[str, Any]:
        """The report as plain JSON-able data (``viewsel inspect --json``); sizes as ``[height, width]``."""
        return {"ok": self.ok,
                "bags": [{**asdict(b), "image_topics": b.image_topics} for b in self.bags],
                "problems": self.problems}

    def to_text(self) -> str:
        """A human-readable report (what ``viewsel inspect`` prints)."""
        lines: list[str] = []
        for b in self.bags:
            lines.append(f"bag {b.path}  ({b.storage}, {b.message_count} messages, {b.duration_s:.1f} s)")
            width = max([len(t.topic) for t in b.topics] + [5])
            for t in b.topics:
                extra = ""
                if t.is_image:
                    sizes = ", ".join(f"{w}x{h}" for h, w in t.sizes) or "?"
                    extra = f"  {sizes} {'/'.join(t.encodings)}"
                    if t.undecodable:
                        extra += f"  ({t.undecodable} undecodable)"
                stored = f" (stored as {t.stored_type})" if t.stored_type != t.msgtype else ""
                lines.append(f"  {t.topic:<{width}}  {t.msgtype}{stored}  {t.count} msgs{extra}")
            labels = ", ".join(f"{k}: {v}" for k, v in sorted(b.label_counts.items())) or "none"
            lines.append(f"  trials: {b.trials} triggered on {b.trigger_topic}, {b.complete_trials} "
                         f"complete; labels ({b.outcome_topic}): {labels}")
            if b.problems:
                lines.append("  problems:")
                lines.extend(f"    - {p}" for p in b.problems)
            else:
                lines.append("  no problems: follows the recording contract")
        n_ok = sum(1 for b in self.bags if not b.problems)
        lines.append(f"{len(self.bags)} bag(s), {n_ok} without problems, "
                     f"{sum(b.complete_trials for b in self.bags)} complete trial(s)")
        return "\n".join(lines)


def inspect_bags(paths: str | Path | Iterable[str | Path], config: ViewsConfig | None = None) -> BagReport:
    """Summarise bags and list what keeps them from following the recording contract.

    Reads every message of the image, trigger and outcome topics once, but decodes no raw image
    (only its header fields are checked) and only the first compressed image of each topic.

    Args:
        paths: one bag or several (see :func:`open_bag`).
        config: the views file; without it every image topic counts as a view and the default
            trigger and outcome topics are expected.

    Returns:
        A :class:`BagReport`; problems are listed, not raised.

    Raises:
        BagError: a bag cannot be opened or read.
    """
    plist = as_paths(paths)
    names = unique_names(plist)
    summaries: list[BagSummary] = []
    seen_ids: dict[str, str] = {}
    for path, bagname in zip(plist, names):
        with open_bag(path) as bag:
            summaries.append(_inspect_one(bag, bagname, config, seen_ids))
    return BagReport(bags=summaries, config=config)


def _inspect_one(bag: Bag, bagname: str, config: ViewsConfig | None,
                 seen_ids: dict[str, str]) -> BagSummary:
    trigger = config.trigger_topic if config else DEFAULT_TRIGGER_TOPIC
    outcome = config.outcome_topic if config else DEFAULT_OUTCOME_TOPIC
    topics = {t: TopicSummary(t, i.msgtype, i.stored_type, i.count) for t, i in bag.topics.items()}
    summary = BagSummary(path=str(bag.path), storage=bag.storage, message_count=bag.message_count,
                         duration_s=max(0, bag.end_ns - bag.start_ns) / 1e9, topics=list(topics.values()),
                         trigger_topic=trigger, outcome_topic=outcome)
    problems = summary.problems
    image_topics = bag.image_topics
    for t, info in bag.topics.items():
        if info.other_types:
            problems.append(f"topic {t} has several types: {[info.stored_type, *info.other_types]}")

    # which topics are views
    if config is not None:
        views = {}
        for v in config.views:
            if v.topic not in bag.topics:
                problems.append(f"view {v.name!r}: topic {v.topic} is not in the bag "
                                f"(image topics: {image_topics})")
            elif bag.topics[v.topic].msgtype not in IMAGE_TYPES:
                problems.append(f"view {v.name!r}: topic {v.topic} has type {bag.topics[v.topic].msgtype}, "
                                "not an image type")
            else:
                views[v.topic] = v.name
    else:
        views = {t: t for t in image_topics if t not in (trigger, outcome)}
    problems.extend(f"view topic {t} has no messages" for t in views if bag.topics[t].count == 0)
    if not image_topics:
        problems.append("no image topics (sensor_msgs/msg/Image or CompressedImage)")
    has_trigger = _control_topic(bag, "trigger", trigger, TRIGGER_TYPE, "no trials can be cut", problems)
    has_outcome = _control_topic(bag, "outcome", outcome, OUTCOME_TYPE, "labels need a CSV", problems)

    # one pass over the messages
    seg: TrialSegmenter[bool] = TrialSegmenter(source=str(bag.path))
    trials: list[Trial[bool]] = []
    n_trig = 0
    decoded_first: set[str] = set()
    wanted = set(image_topics) | ({trigger} if has_trigger else set()) | ({outcome} if has_outcome else set())
    bad_control = 0
    for topic, msgtype, stamp, raw in bag.messages(wanted):
        if topic == trigger:
            try:
                hdr = bag.deserialize(raw, msgtype)
            except BagError:
                bad_control += 1
                continue
            tid = hdr.frame_id.strip() or f"{bagname}/trial_{n_trig:04d}"
            n_trig += 1
            trials.extend(seg.trigger(tid, stamp))
            continue
        if topic == outcome:
            try:
                seg.outcome(bag.deserialize(raw, msgtype).data)
            except BagError:
                bad_control += 1
            continue
        ts = topics[topic]
        ok = _inspect_image(bag, ts, msgtype, raw, decode_compressed=topic not in decoded_first)
        if msgtype == COMPRESSED_TYPE:
            decoded_first.add(topic)
        if topic in views and ok:
            seg.image(views[topic], True)
    trials.extend(seg.finish())
    if bad_control:
        problems.append(f"{bad_control} corrupt trigger/outcome message(s)")

    summary.trigger_count = n_trig
    summary.trials = len(trials)
    view_names = list(dict.fromkeys(views.values()))
    missing_view = [f"{t.trial_id} ({', '.join(t.missing_views(view_names))})"
                    for t in trials if t.missing_views(view_names)]
    no_label = [t.trial_id for t in trials if not t.label]
    summary.complete_trials = sum(1 for t in trials if t.label and not t.missing_views(view_names))
    summary.label_counts = dict(Counter(t.label for t in trials if t.label))
    if has_trigger and not trials:
        problems.append(f"trigger topic {trigger} has no messages: the bag holds no trials")
    if missing_view:
        problems.append(f"{len(missing_view)} of {len(trials)} trial(s) miss a view (no image after "
                        f"the trigger): {examples(missing_view)}")
    if no_label and has_outcome:
        problems.append(f"{len(no_label)} of {len(trials)} trial(s) have no outcome message: "
                        f"{examples(no_label)}")
    if seg.orphan_outcomes:
        problems.append(f"{seg.orphan_outcomes} outcome message(s) before the first trigger (ignored; "
                        "publish the outcome after the trigger of its trial)")
    id_counts = Counter(t.trial_id for t in trials)
    dups = [t.trial_id for t in trials if t.trial_id in seen_ids or id_counts[t.trial_id] > 1]
    if dups:
        problems.append(f"duplicate trial id(s): {examples(sorted(set(dups)))} (give every trial a "
                        "unique trigger frame_id, or leave it empty for generated ids)")
    for t in trials:
        seen_ids.setdefault(t.trial_id, str(bag.path))
    for ts in summary.topics:
        if ts.is_image and len(ts.sizes) > 1:
            sizes = ", ".join(f"{w}x{h}" for h, w in ts.sizes)
            problems.append(f"topic {ts.topic} has images of different sizes ({sizes}); training resizes "
                            "them to the first")
        if ts.undecodable:
            problems.append(f"topic {ts.topic}: {ts.undecodable} undecodable image(s): {ts.first_error}")
    return summary


def _control_topic(bag: Bag, kind: str, topic: str, msgtype: str, if_missing: str, problems: list[str]) -> bool:
    """True when the ``kind`` (trigger/outcome) topic is in ``bag`` with type ``msgtype``; else a problem."""
    info = bag.topics.get(topic)
    if info is None:
        problems.append(f"no {kind} topic {topic} ({msgtype}): {if_missing}")
    elif info.msgtype != msgtype:
        problems.append(f"{kind} topic {topic} has type {info.msgtype}, expected {msgtype}")
    return info is not None and info.msgtype == msgtype


def _inspect_image(bag: Bag, ts: TopicSummary, msgtype: str, raw: bytes, decode_compressed: bool) -> bool:
    """Record size/encoding of one image message in ``ts``; False when it cannot be decoded."""
    try:
        msg = bag.deserialize(raw, msgtype, ts.topic)
        if msgtype == IMAGE_TYPE:
            check_image_fields(msg.encoding, msg.height, msg.width, msg.step,
                               as_uint8_buffer(msg.data).size, ts.topic)
            size, enc = (int(msg.height), int(msg.width)), str(msg.encoding)
        else:
            enc = str(msg.format)
            size = None
            if decode_compressed:
                size = tuple(msg_to_rgb(msg, ts.topic).shape[:2])
    except (ImageError, BagError) as exc:
        ts.undecodable += 1
        if not ts.first_error:
            ts.first_error = exc.problem
        return False
    if size is not None and size not in ts.sizes:
        ts.sizes.append(size)  # type: ignore[arg-type]
    if enc not in ts.encodings:
        ts.encodings.append(enc)
    return True
