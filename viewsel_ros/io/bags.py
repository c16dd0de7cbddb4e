"""Read and write recording-contract bags with ``rosbags`` (no rclpy).

What is read
    A bag is a rosbag2 directory (``metadata.yaml`` + MCAP or sqlite3 storage, any number of
    files, uncompressed or zstd file/message compression), a bare ``.mcap`` file or a bare
    ``.db3`` file. Messages are read in recording (log time) order; the header stamps of images
    are not used for segmentation, because cameras may stamp with another clock. Messages are
    matched to topics by topic name and type only, not by QoS: rosbags' directory reader drops
    every message whose channel QoS differs from ``metadata.yaml`` (real rosbag2 bags do that, e.g.
    ``deadline`` 0 vs. 2147483647), so this module reads the storage files itself. Per-message zstd
    frames are also decompressed in bare ``.mcap`` files cut out of a compressed bag. Legacy type
    names (``sensor_msgs/Image``) are normalised with :func:`viewsel_ros.contract.normalize_type`.

Trials (:class:`TrialReader`)
    Several bags are read one after the other; each bag has its own
    :class:`~viewsel_ros.contract.TrialSegmenter`, so trials of different bags never merge. While a
    trial is open only the *raw* (serialised) last message of each view is kept; images are decoded
    when the trial is complete, so memory holds one trial at a time.

    Trial ids: the trigger's ``frame_id``. An empty ``frame_id`` gives ``<bag name>/trial_NNNN``
    (NNNN = the trigger's index in that bag; bag name = directory name or file stem, extended by
    parent directory names when two bags given together share a name), so generated ids are unique
    across bags. A trial id that occurs twice (within or across bags) is a
    :class:`~viewsel_ros.errors.ContractError`. ``Trial.stamp_ns`` is the trigger's header stamp
    (its log time when the stamp is zero).

    Labels: a sidecar CSV (``labels``) entry overrides the outcome topic; trials the CSV does not
    list keep their outcome-topic label. CSV ids not found in any bag give a warning.

    Size policy: the first decoded image of a view (over all bags of the reader) fixes that view's
    size; a later image of another size is resized to it (``cv2.INTER_AREA`` when shrinking,
    ``INTER_LINEAR`` when enlarging) and a warning is given once per view and size. Features of one
    view are then always computed from images of one size.

    Incomplete trials (a view or the label missing) and trials with an undecodable image are
    dropped with a warning (logger ``viewsel_ros.io.bags`` and :attr:`TrialReader.warnings`);
    ``strict=True`` raises instead.

Writing (:class:`ContractWriter`)
    Writes contract bags (trigger, one image per view, outcome) into a temporary sibling directory
    that is renamed to the target path only when the writer closes without error.
"""

from __future__ import annotations

import functools
import logging
import os
import secrets
import shutil
import sys
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import cv2
import numpy as np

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
    normalize_type,
)
from viewsel_ros.errors import BagError, ConfigError, ContractError, ImageError, ViewselError
from viewsel_ros.io.images import (
    COMPRESSED_FORMATS,
    RAW_ENCODINGS,
    as_uint8_buffer,
    check_image_fields,
    encode_compressed,
    encode_image,
    msg_to_rgb,
)

if sys.version_info >= (3, 14):  # pragma: no cover
    from compression import zstd
else:
    from backports import zstd

log = logging.getLogger("viewsel_ros.io.bags")

#: Storage plugins :class:`ContractWriter` can write.
STORAGES: tuple[str, ...] = ("mcap", "sqlite3")
#: Compression modes of :class:`ContractWriter` (zstd): none, per message, whole file, MCAP chunks.
COMPRESSIONS: tuple[str, ...] = ("none", "message", "file", "storage")
_SUFFIXES = (".mcap", ".db3")
_ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"
_FIX_PATH = "pass a rosbag2 directory (with metadata.yaml) or a .mcap / .db3 file"
_FIX_CORRUPT = ("the file is truncated or corrupt (an interrupted recording?): repair it with "
                "'ros2 bag reindex <bag dir>' or 'mcap recover <file> -o fixed.mcap', or record it again")
#: Spacing of the messages :meth:`ContractWriter.write_trial` writes (1 ms).
WRITE_STEP_NS = 1_000_000
#: First stamp :class:`ContractWriter` uses when none is given (2023-11-14T22:13:20Z).
WRITE_START_NS = 1_700_000_000_000_000_000


@functools.cache
def typestore() -> Any:
    """The ROS 2 Jazzy type store of rosbags (created once)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


# =========================================================================== opening bags
@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag: its (normalised) type, the type name as stored, and message count."""

    topic: str
    msgtype: str
    stored_type: str
    count: int
    other_types: tuple[str, ...] = ()


def _resolve(path: str | Path) -> Path:
    p = Path(path)
    if not p.exists():
        raise BagError(str(p), "bag not found", _FIX_PATH)
    if p.is_file() and p.name == "metadata.yaml":
        p = p.parent
    if p.is_dir():
        if (p / "metadata.yaml").is_file():
            return p
        entries = sorted(x.name for x in p.iterdir())
        if not entries:
            raise BagError(str(p), "empty directory, not a bag", _FIX_PATH)
        files = [n for n in entries if n.endswith(_SUFFIXES)]
        if files:
            raise BagError(str(p), f"directory has no metadata.yaml (it holds {files[:5]})",
                           "pass the .mcap/.db3 file itself, or rebuild metadata.yaml with "
                           f"'ros2 bag reindex {p}'")
        raise BagError(str(p), f"not a rosbag2 directory: no metadata.yaml and no .mcap/.db3 file "
                       f"(it holds {entries[:5]})", _FIX_PATH)
    if p.suffix not in _SUFFIXES:
        hint = " (a ROS 1 bag: convert it with 'rosbags-convert')" if p.suffix == ".bag" else ""
        raise BagError(str(p), f"unsupported file type {p.suffix or '(no suffix)'!r}{hint}", _FIX_PATH)
    if p.stat().st_size == 0:
        raise BagError(str(p), "file is empty", "record the bag again")
    return p


def _fix_for(text: str) -> str:
    low = text.lower()
    if "storage plugin" in low:
        return "convert the bag to mcap or sqlite3 with 'ros2 bag convert'"
    if "serialization format" in low:
        return "only CDR-serialised bags (the ROS 2 default) can be read; record with the default rmw"
    if "compression format" in low:
        return "only zstd compression is supported; decompress the bag with 'ros2 bag decompress'"
    if "database files are missing" in low:
        return "copy the whole bag directory (every file metadata.yaml lists)"
    if "profile is not ros2" in low:
        return "the MCAP file was not written by rosbag2; record with 'ros2 bag record -s mcap'"
    if "yaml" in low or "metadata key" in low or "metadata" in low:
        return "metadata.yaml is damaged; rebuild it with 'ros2 bag reindex <bag dir>'"
    if "version" in low and "not supported" in low:
        return "update rosbags (pip install -U rosbags)"
    return _FIX_CORRUPT


def _wrap(path: Path, exc: BaseException, doing: str) -> BagError:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return BagError(str(path), f"{doing}: {text}", _fix_for(text))


class Bag:
    """An open bag (from :func:`open_bag`); use it as a context manager.

    Attributes:
        path: the bag directory or file.
        name: directory name or file stem (used in generated trial ids).
        storage: ``"mcap"`` or ``"sqlite3"``.
        topics: {topic: :class:`TopicInfo`}.
        message_count, start_ns, end_ns: from the bag's index.
    """

    def __init__(self, path: str | Path) -> None:
        from rosbags.rosbag2 import Reader

        self.path = _resolve(path)
        self.name = self.path.name if self.path.is_dir() else self.path.stem
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except ViewselError:
            raise
        except Exception as exc:  # rosbags raises many types for damaged files
            raise _wrap(self.path, exc, "cannot open the bag") from None
        try:
            self.storage = self._storage_name()
            self.message_count = int(self._reader.message_count)
            self.start_ns = int(self._reader.start_time) if self.message_count else 0
            self.end_ns = int(self._reader.end_time) if self.message_count else 0
            self.topics = self._topics()
        except Exception as exc:
            self.close()
            raise _wrap(self.path, exc, "cannot read the bag index") from None

    def _storage_name(self) -> str:
        from rosbags.rosbag2.storage_mcap import McapReader

        storage = self._reader.storage
        subs = getattr(storage, "storages", None) or [storage]
        return "mcap" if isinstance(subs[0], McapReader) else "sqlite3"

    def _topics(self) -> dict[str, TopicInfo]:
        types: dict[str, list[str]] = {}
        counts: Counter[str] = Counter()
        for conn in self._reader.connections:
            types.setdefault(conn.topic, [])
            if conn.msgtype not in types[conn.topic]:
                types[conn.topic].append(conn.msgtype)
            counts[conn.topic] += int(conn.msgcount)
        return {t: TopicInfo(t, normalize_type(ts[0]), ts[0], counts[t], tuple(ts[1:]))
                for t, ts in sorted(types.items())}

    # ------------------------------------------------------------------ access
    @property
    def image_topics(self) -> list[str]:
        """Topics of type ``sensor_msgs/msg/Image`` or ``CompressedImage`` (legacy names too)."""
        return [t for t, info in self.topics.items() if info.msgtype in IMAGE_TYPES]

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, str, int, bytes]]:
        """Raw messages in recording order.

        Args:
            topics: only these topics (all when None).

        Yields:
            ``(topic, normalised type, log time ns, serialised CDR bytes)``.

        Raises:
            BagError: the storage is damaged (truncated chunk, bad checksum, bad compression).
        """
        wanted = None if topics is None else set(topics)
        reader = self._reader
        if reader is None:
            raise BagError(str(self.path), "the bag is closed", "read it inside 'with open_bag(path) as bag:'")
        storage = reader.storage
        subs = getattr(storage, "storages", None)
        if subs is None:
            subs = [storage]
        per_message = reader.compression_mode == "message"
        try:
            for sub in subs:
                conns = [c for c in sub.connections if wanted is None or c.topic in wanted]
                if not conns:
                    continue
                for conn, stamp, data in sub.messages(conns):
                    if per_message or data[:4] == _ZSTD_MAGIC:
                        data = zstd.decompress(data)
                    yield conn.topic, normalize_type(conn.msgtype), int(stamp), data
        except ViewselError:
            raise
        except Exception as exc:
            raise _wrap(self.path, exc, "cannot read messages") from None

    def deserialize(self, raw: bytes, msgtype: str, where: str = "") -> Any:
        """Deserialise one CDR message of ``msgtype`` (normalised name) into a rosbags dataclass.

        Raises:
            BagError: the bytes are not a valid ``msgtype`` message.
        """
        try:
            return typestore().deserialize_cdr(raw, normalize_type(msgtype))
        except Exception as exc:
            raise BagError(where or str(self.path), f"corrupt {msgtype} message: "
                           f"{' '.join(str(exc).split()) or type(exc).__name__}",
                           "the message cannot be deserialised; re-record the bag") from None

    def close(self) -> None:
        """Close the bag (idempotent)."""
        reader, self._reader = getattr(self, "_reader", None), None
        if reader is not None and reader.is_open:
            try:
                reader.close()
            except Exception:  # pragma: no cover - closing a damaged file
                pass

    def __enter__(self) -> Bag:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Bag({str(self.path)!r}, storage={getattr(self, 'storage', '?')!r})"


def open_bag(path: str | Path) -> Bag:
    """Open a bag for reading.

    Args:
        path: a rosbag2 directory (``metadata.yaml``; MCAP or sqlite3), a bare ``.mcap`` or ``.db3``
            file, or the ``metadata.yaml`` of a bag.

    Returns:
        The open :class:`Bag` (a context manager; close it when done).

    Raises:
        BagError: missing path, empty directory, unsupported file type or storage, truncated or
            corrupt file; the message names the path, the problem and the fix.
    """
    return Bag(path)


def count_messages(path: str | Path, topic: str) -> int:
    """Messages on ``topic`` in a bag, from its index (no message is read; 0 when absent).

    Raises:
        BagError: the bag cannot be opened.
    """
    with open_bag(path) as bag:
        info = bag.topics.get(topic)
        return info.count if info is not None else 0


def _as_paths(paths: str | Path | Iterable[str | Path]) -> list[Path]:
    if isinstance(paths, (str, Path)):
        return [Path(paths)]
    out = [Path(p) for p in paths]
    if not out:
        raise BagError("bags", "no bag given", "pass at least one bag directory or .mcap/.db3 file")
    return out


def _unique_names(paths: list[Path]) -> list[str]:
    """Bag names for ids: the stem, extended by parent names while two bags share one."""
    resolved = [p.resolve() for p in paths]
    parts = [[p.name if p.is_dir() else p.stem] + [q.name for q in p.parents if q.name] for p in resolved]
    depth = [1] * len(paths)
    for _ in range(64):
        names = ["/".join(reversed(pp[:d])) for pp, d in zip(parts, depth)]
        dup = {n for n, c in Counter(names).items() if c > 1}
        if not dup:
            return names
        depth = [d + 1 if n in dup and d < len(pp) else d for n, d, pp in zip(names, depth, parts)]
    return [f"{n}#{i}" for i, n in enumerate(names)]  # same path given twice


# =========================================================================== inspection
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


def _examples(items: list[str], n: int = 5) -> str:
    text = ", ".join(items[:n])
    return text + (f", ... ({len(items) - n} more)" if len(items) > n else "")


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
    plist = _as_paths(paths)
    names = _unique_names(plist)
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
    has_trigger = trigger in bag.topics and bag.topics[trigger].msgtype == TRIGGER_TYPE
    if trigger not in bag.topics:
        problems.append(f"no trigger topic {trigger} (std_msgs/msg/Header): no trials can be cut")
    elif not has_trigger:
        problems.append(f"trigger topic {trigger} has type {bag.topics[trigger].msgtype}, "
                        f"expected {TRIGGER_TYPE}")
    has_outcome = outcome in bag.topics and bag.topics[outcome].msgtype == OUTCOME_TYPE
    if outcome not in bag.topics:
        problems.append(f"no outcome topic {outcome} (std_msgs/msg/String): labels need a CSV")
    elif not has_outcome:
        problems.append(f"outcome topic {outcome} has type {bag.topics[outcome].msgtype}, "
                        f"expected {OUTCOME_TYPE}")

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
                        f"the trigger): {_examples(missing_view)}")
    if no_label and has_outcome:
        problems.append(f"{len(no_label)} of {len(trials)} trial(s) have no outcome message: "
                        f"{_examples(no_label)}")
    if seg.orphan_outcomes:
        problems.append(f"{seg.orphan_outcomes} outcome message(s) before the first trigger (ignored; "
                        "publish the outcome after the trigger of its trial)")
    id_counts = Counter(t.trial_id for t in trials)
    dups = [t.trial_id for t in trials if t.trial_id in seen_ids or id_counts[t.trial_id] > 1]
    if dups:
        problems.append(f"duplicate trial id(s): {_examples(sorted(set(dups)))} (give every trial a "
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


# =========================================================================== trials
def _require_images(bag: Bag, trig: str, outc: str) -> None:
    if not bag.image_topics:
        raise ContractError(str(bag.path), f"not a viewsel recording: no image topics (topics: "
                            f"{_examples(list(bag.topics), 8) or 'none'})",
                            f"record one sensor_msgs/msg/Image or CompressedImage topic per view together "
                            f"with the trigger topic {trig} and the outcome topic {outc}")


def _check_contract(bag: Bag, config: ViewsConfig, has_labels: bool) -> None:
    """Raise ContractError when ``bag`` cannot give trials for ``config``."""
    where = str(bag.path)
    image_topics = bag.image_topics
    trig, outc = config.trigger_topic, config.outcome_topic
    _require_images(bag, trig, outc)
    for v in config.views:
        info = bag.topics.get(v.topic)
        if info is None:
            fix = (f"record {v.topic}, or correct the view's topic in {config.source}" if config.source != "<image topics>"
                   else "pass a views file that names only topics every bag has")
            raise ContractError(where, f"view {v.name!r}: topic {v.topic} is not in the bag; its image "
                                f"topics are {image_topics}", fix)
        if info.msgtype not in IMAGE_TYPES:
            raise ContractError(where, f"view {v.name!r}: topic {v.topic} has type {info.stored_type}, not "
                                "an image type", f"point the view at one of {image_topics}")
        if info.count == 0:
            raise ContractError(where, f"view {v.name!r}: topic {v.topic} has no messages",
                                f"check that the camera publishes while recording, or leave the view out of "
                                f"the views file ({config.source})")
    info = bag.topics.get(trig)
    if info is None:
        raise ContractError(where, f"not a viewsel recording: no trigger topic {trig}",
                            f"record the trigger topic {trig} (std_msgs/msg/Header, frame_id = trial id; one "
                            "message at the start of each trial) with the cameras, or set trigger_topic in "
                            "the views file")
    if info.msgtype != TRIGGER_TYPE:
        raise ContractError(where, f"trigger topic {trig} has type {info.stored_type}, expected {TRIGGER_TYPE}",
                            f"publish std_msgs/msg/Header on {trig}")
    if info.count == 0:
        raise ContractError(where, f"trigger topic {trig} has no messages: the bag holds no trials",
                            f"publish one message on {trig} at the start of each trial")
    info = bag.topics.get(outc)
    if info is not None and info.msgtype != OUTCOME_TYPE:
        raise ContractError(where, f"outcome topic {outc} has type {info.stored_type}, expected {OUTCOME_TYPE}",
                            f"publish std_msgs/msg/String class names on {outc}")
    if not has_labels and (info is None or info.count == 0):
        raise ContractError(where, f"not a viewsel recording: no outcome (topic {outc} is "
                            f"{'empty' if info is not None else 'missing'}) and no labels CSV",
                            f"record {outc} (std_msgs/msg/String, the class name, after each trigger) or pass "
                            "a labels CSV 'trial,label'")


class TrialReader:
    """Stream the complete trials of one or more contract bags, in recording order.

    Opening checks every bag against the contract (so errors come before any long read);
    iterating reads the bags one after the other and yields :class:`~viewsel_ros.contract.Trial`
    objects whose ``images`` are ``{view name: (H, W, 3) uint8 RGB}`` and whose ``label`` is set.
    See the module docstring for ids, labels and the size policy. Iterating again re-reads.
    Images are writable arrays that own their memory (the zero-copy ``rgb8`` view of
    :func:`~viewsel_ros.io.images.decode_image` is copied once, so the message bytes are freed).

    Args:
        paths: one bag or several (see :func:`open_bag`).
        config: the views file; None makes every image topic of the bags a view
            (:meth:`ViewsConfig.for_topics` over the union of their image topics).
        labels: ``{trial id: class name}`` from a sidecar CSV; overrides the outcome topic.
        strict: raise instead of dropping incomplete or undecodable trials.
        decode: False yields the image *messages* (rosbags dataclasses) instead of RGB arrays.

    Attributes (after iterating):
        dropped: ``[(trial id, reason)]``.
        warnings: every warning given (also logged to ``viewsel_ros.io.bags``).
        stats: counts ``bags, triggers, trials, dropped, orphan_images, orphan_outcomes,
            resized, relabelled``.
        config: the views configuration in use. expected_trials: trigger count from the index.

    Raises:
        BagError: a bag cannot be opened or read.
        ContractError: a bag has no image topics, no trigger topic, a view topic missing, no
            outcome and no labels; while iterating: a duplicate trial id, or (strict) a dropped
            trial. ImageError (strict): an undecodable image.
    """

    def __init__(self, paths: str | Path | Iterable[str | Path], config: ViewsConfig | None = None,
                 labels: Mapping[str, str] | None = None, strict: bool = False, decode: bool = True) -> None:
        self.paths = _as_paths(paths)
        self.labels = dict(labels) if labels is not None else None
        self.strict = bool(strict)
        self.decode = bool(decode)
        self.names = _unique_names(self.paths)
        self.dropped: list[tuple[str, str]] = []
        self.warnings: list[str] = []
        self.stats: dict[str, int] = {}
        trig = config.trigger_topic if config else DEFAULT_TRIGGER_TOPIC
        outc = config.outcome_topic if config else DEFAULT_OUTCOME_TOPIC
        bags = []
        for p in self.paths:
            with open_bag(p) as bag:  # the index stays readable after closing
                bags.append(bag)
            _require_images(bag, trig, outc)
        if config is None:
            config = ViewsConfig.for_topics({t for b in bags for t in b.image_topics})
        self.config: ViewsConfig = config
        for bag in bags:
            _check_contract(bag, config, self.labels is not None)
        self.expected_trials = sum(b.topics[config.trigger_topic].count for b in bags)

    # ------------------------------------------------------------------ helpers
    def _warn(self, text: str) -> None:
        self.warnings.append(text)
        log.warning("%s", text)

    def _drop(self, trial: Trial[Any], reason: str, fix: str, error: ViewselError | None = None) -> None:
        where = f"{trial.source}: trial {trial.trial_id!r}"
        if self.strict:
            if error is not None:
                raise error
            raise ContractError(where, reason, fix)
        self.dropped.append((trial.trial_id, reason))
        self.stats["dropped"] += 1
        self._warn(f"{where} dropped: {reason}")

    def _fit(self, view: str, img: np.ndarray, where: str) -> np.ndarray:
        ref = self._sizes.setdefault(view, img.shape[:2])
        if img.shape[:2] == ref:
            return img
        self.stats["resized"] += 1
        key = (view, img.shape[:2])
        if key not in self._size_warned:
            self._size_warned.add(key)
            self._warn(f"{where}: image {img.shape[1]}x{img.shape[0]} differs from the view's first image "
                       f"{ref[1]}x{ref[0]}; resized to it (further images of this size are resized silently)")
        shrink = img.shape[0] * img.shape[1] > ref[0] * ref[1]
        return cv2.resize(img, (ref[1], ref[0]), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)

    # ------------------------------------------------------------------ iteration
    def __iter__(self) -> Iterator[Trial[Any]]:
        self.dropped, self.warnings = [], []
        self.stats = dict.fromkeys(("bags", "triggers", "trials", "dropped", "orphan_images",
                                    "orphan_outcomes", "resized", "relabelled"), 0)
        self._sizes: dict[str, tuple[int, ...]] = {}
        self._size_warned: set[tuple[str, tuple[int, ...]]] = set()
        seen: dict[str, str] = {}
        for path, name in zip(self.paths, self.names):
            with open_bag(path) as bag:
                _check_contract(bag, self.config, self.labels is not None)
                self.stats["bags"] += 1
                yield from self._read_bag(bag, name, seen)
        if self.labels:
            unknown = [k for k in self.labels if k not in seen]
            if unknown:
                self._warn(f"labels CSV: {len(unknown)} trial id(s) not found in the bags: {_examples(unknown)} "
                           "(check the ids against 'viewsel inspect')")

    def _read_bag(self, bag: Bag, name: str, seen: dict[str, str]) -> Iterator[Trial[Any]]:
        cfg = self.config
        views = {v.topic: v.name for v in cfg.views}
        seg: TrialSegmenter[tuple[str, str, bytes]] = TrialSegmenter(source=str(bag.path))
        n_trig = 0
        wanted = set(views) | {cfg.trigger_topic, cfg.outcome_topic}
        for topic, msgtype, stamp, raw in bag.messages(wanted):
            if topic == cfg.trigger_topic:
                hdr = bag.deserialize(raw, msgtype, f"{bag.path}: {topic}")
                tid = hdr.frame_id.strip() or f"{name}/trial_{n_trig:04d}"
                n_trig += 1
                t_ns = int(hdr.stamp.sec) * 1_000_000_000 + int(hdr.stamp.nanosec) or stamp
                for trial in seg.trigger(tid, t_ns):
                    yield from self._complete(trial, bag, seen)
            elif topic == cfg.outcome_topic:
                seg.outcome(bag.deserialize(raw, msgtype, f"{bag.path}: {topic}").data)
            else:
                seg.image(views[topic], (topic, msgtype, raw))
        for trial in seg.finish():
            yield from self._complete(trial, bag, seen)
        self.stats["triggers"] += n_trig
        self.stats["orphan_images"] += seg.orphan_images
        self.stats["orphan_outcomes"] += seg.orphan_outcomes
        self.stats["relabelled"] += len(seg.relabelled)
        if seg.orphan_outcomes:
            self._warn(f"{bag.path}: {seg.orphan_outcomes} outcome message(s) before the first trigger were "
                       "ignored (publish the outcome after the trigger of its trial)")
        if seg.relabelled:
            self._warn(f"{bag.path}: trial(s) {_examples(seg.relabelled)} got several different outcomes; "
                       "the last one is used")

    def _complete(self, trial: Trial[Any], bag: Bag, seen: dict[str, str]) -> Iterator[Trial[Any]]:
        cfg = self.config
        tid = trial.trial_id
        trial.source = str(bag.path)
        if tid in seen:
            other = seen[tid]
            raise ContractError(f"{bag.path}: trial {tid!r}",
                                f"trial id {tid!r} occurs twice ({'in this bag' if other == trial.source else 'also in ' + other})",
                                "publish a unique frame_id on the trigger for every trial (or leave it empty "
                                "to get ids <bag>/trial_NNNN), and key the labels CSV by those ids")
        seen[tid] = trial.source
        label = trial.label
        if self.labels is not None and tid in self.labels:
            label = self.labels[tid]
        label = label.strip() if label else None
        reasons = []
        missing = trial.missing_views(cfg.names)
        if missing:
            reasons.append(f"missing view(s) {missing} (no image after the trigger)")
        if not label:
            reasons.append("no label (no outcome message" + (" and not in the labels CSV)" if self.labels else ")"))
        if reasons:
            self._drop(trial, "; ".join(reasons),
                       "make every camera publish during each trial and publish the outcome after the "
                       "trigger (or list the trial in a labels CSV); or remove the view from the views file")
            return
        images: dict[str, Any] = {}
        for view in cfg.names:
            topic, msgtype, raw = trial.images[view]
            where = f"{bag.path}: trial {tid!r}, view {view!r} ({topic})"
            try:
                msg = bag.deserialize(raw, msgtype, where)
                if self.decode:
                    img = self._fit(view, msg_to_rgb(msg, where), where)
                    images[view] = img if img.flags.writeable and img.base is None else img.copy()
                else:
                    images[view] = msg
            except (ImageError, BagError) as exc:
                self._drop(trial, f"view {view!r}: undecodable image: {exc.problem}", exc.fix, exc)
                return
        trial.images = images
        trial.label = label
        self.stats["trials"] += 1
        yield trial


def read_trials(paths: str | Path | Iterable[str | Path], config: ViewsConfig | None = None,
                labels: Mapping[str, str] | None = None, strict: bool = False) -> list[Trial[np.ndarray]]:
    """All complete trials of ``paths`` as a list (convenience for small data; see :class:`TrialReader`)."""
    return list(TrialReader(paths, config, labels=labels, strict=strict))


# =========================================================================== writing
class ContractWriter:
    """Write a contract bag: per trial a trigger, one image per view, and the outcome.

    Use it as a context manager. Everything is written into a hidden temporary sibling
    directory that is renamed to ``path`` when the writer closes without error; after an
    exception nothing is left at ``path``. A topic's connection is created when its first message
    is written (like ``ros2 bag record``, a topic without messages is not in the bag).

    Args:
        path: the rosbag2 directory to create (must not exist).
        config: the views file (topics, frame_id).
        storage: ``"mcap"`` or ``"sqlite3"``.
        image_format: a raw encoding (:data:`viewsel_ros.io.images.RAW_ENCODINGS`, written as
            ``sensor_msgs/msg/Image``) or ``"jpeg"``/``"png"`` (``CompressedImage``).
        jpeg_quality: quality of JPEG images.
        compression: zstd compression, one of :data:`COMPRESSIONS` (``"storage"`` = compressed
            MCAP chunks, mcap only).

    Raises:
        BagError: ``path`` exists already.
        ConfigError: unknown storage, image format or compression.
    """

    def __init__(self, path: str | Path, config: ViewsConfig, storage: str = "mcap",
                 image_format: str = "rgb8", jpeg_quality: int = 90, compression: str = "none") -> None:
        self.path = Path(path)
        self.config = config
        if storage not in STORAGES:
            raise ConfigError("storage", f"unknown bag storage {storage!r}", f"use one of {list(STORAGES)}")
        fmt = str(image_format).strip().lower()
        if fmt not in RAW_ENCODINGS and fmt not in COMPRESSED_FORMATS:
            raise ConfigError("image_format", f"unknown image format {image_format!r}",
                              f"use a raw encoding {sorted(RAW_ENCODINGS)} or one of {list(COMPRESSED_FORMATS)}")
        if compression not in COMPRESSIONS or (compression == "storage" and storage != "mcap"):
            raise ConfigError("compression", f"unknown compression {compression!r} for {storage} storage",
                              f"use one of {list(COMPRESSIONS)} ('storage' needs mcap)")
        self.storage = storage
        self.compression = compression
        self.image_format = fmt
        self.jpeg_quality = jpeg_quality
        self._check_target()
        self._writer: Any = None
        self._tmpdir: Path | None = None
        self._conns: dict[tuple[str, str], Any] = {}
        self._last_ns = -1
        self.trials_written = 0

    def _check_target(self) -> None:
        if self.path.exists() or self.path.is_symlink():
            raise BagError(str(self.path), "exists already; the writer never overwrites",
                           "choose a new output path or delete the old bag")

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> ContractWriter:
        """Create the temporary bag and its contract topics."""
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

        if self._writer is not None:
            return self
        self._check_target()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmpdir = self.path.parent / f".{self.path.name}.partial-{os.getpid()}-{secrets.token_hex(4)}"
        self._tmpdir.mkdir()
        plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
        try:
            self._writer = Writer(self._tmpdir / self.path.name, version=9, storage_plugin=plugin)
            if self.compression != "none":
                self._writer.set_compression(CompressionMode[self.compression.upper()], CompressionFormat.ZSTD)
            self._writer.open()
        except BaseException:
            self._abort()
            raise
        return self

    def close(self) -> None:
        """Finish the bag and move it to ``path``.

        Raises:
            BagError: ``path`` appeared meanwhile (nothing is overwritten) or the bag cannot be written.
        """
        writer, self._writer = self._writer, None
        if writer is None:
            return
        tmpdir = self._tmpdir
        assert tmpdir is not None
        try:
            writer.close()
        except Exception as exc:
            self._writer = writer
            self._abort()
            raise BagError(str(self.path), f"cannot finish the bag: {exc}", "check free disk space") from None
        if self.path.exists():
            shutil.rmtree(tmpdir, ignore_errors=True)
            raise BagError(str(self.path), "appeared while the bag was written; the new bag was discarded",
                           "choose a new output path")
        os.replace(tmpdir / self.path.name, self.path)
        shutil.rmtree(tmpdir, ignore_errors=True)
        self._tmpdir = None

    def _abort(self) -> None:
        writer, self._writer = self._writer, None
        if writer is not None:
            try:
                writer.abort()
            except Exception:  # pragma: no cover
                pass
        if self._tmpdir is not None:
            shutil.rmtree(self._tmpdir, ignore_errors=True)
            self._tmpdir = None

    def __enter__(self) -> ContractWriter:
        return self.open()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        else:
            self._abort()

    # ------------------------------------------------------------------ writing
    def _connection(self, topic: str, msgtype: str) -> Any:
        key = (topic, msgtype)
        conn = self._conns.get(key)
        if conn is None:
            ts = typestore()
            norm = normalize_type(msgtype)
            if norm in ts.types:
                msgdef, _ = ts.generate_msgdef(norm, ros_version=2)
                rihs01 = ts.hash_rihs01(norm)
            else:  # an unknown type, written as raw bytes by a test
                msgdef, rihs01 = "", "RIHS01_" + "0" * 64
            conn = self._writer.add_connection(topic, msgtype, msgdef=msgdef, rihs01=rihs01)
            self._conns[key] = conn
        return conn

    def write(self, topic: str, msgtype: str, msg: Any, t_ns: int) -> None:
        """Write one message (low level; any topic, type name and time, for odd test data).

        Args:
            topic: topic name.
            msgtype: type name as it should be stored (legacy ``pkg/Type`` names allowed).
            msg: a rosbags message object of that type, or serialised CDR ``bytes``.
            t_ns: log time in ns.
        """
        if self._writer is None:
            raise BagError(str(self.path), "the writer is not open", "use 'with ContractWriter(...) as w:'")
        conn = self._connection(topic, msgtype)
        if isinstance(msg, (bytes, bytearray, memoryview)):
            data = bytes(msg)
        else:
            data = typestore().serialize_cdr(msg, normalize_type(msgtype))
        self._writer.write(conn, int(t_ns), data)
        self._last_ns = max(self._last_ns, int(t_ns))

    @property
    def next_stamp_ns(self) -> int:
        """The next free stamp: 1 ms after the last written message (or :data:`WRITE_START_NS`)."""
        return self._last_ns + WRITE_STEP_NS if self._last_ns >= 0 else WRITE_START_NS

    def header(self, t_ns: int, frame_id: str) -> Any:
        """A ``std_msgs/msg/Header`` message with stamp ``t_ns``."""
        ts = typestore()
        stamp = ts.types["builtin_interfaces/msg/Time"](sec=int(t_ns // 1_000_000_000),
                                                         nanosec=int(t_ns % 1_000_000_000))
        return ts.types[TRIGGER_TYPE](stamp=stamp, frame_id=frame_id)

    def image_message(self, rgb: np.ndarray, t_ns: int, image_format: str | None = None) -> Any:
        """An Image or CompressedImage message of ``rgb`` in ``image_format`` (default: the writer's)."""
        ts = typestore()
        fmt = (image_format or self.image_format).lower()
        hdr = self.header(t_ns, self.config.frame_id)
        if fmt in COMPRESSED_FORMATS:
            fstr, data = encode_compressed(rgb, fmt, self.jpeg_quality)
            return ts.types[COMPRESSED_TYPE](header=hdr, format=fstr, data=data)
        f = encode_image(rgb, fmt)
        return ts.types[IMAGE_TYPE](header=hdr, height=f["height"], width=f["width"], encoding=f["encoding"],
                                    is_bigendian=f["is_bigendian"], step=f["step"], data=f["data"])

    def write_trial(self, trial_id: str, images: Mapping[str, np.ndarray], label: str | None = None,
                    stamp_ns: int | None = None) -> int:
        """Write one trial: trigger (frame_id = ``trial_id``), then each view's image, then the outcome.

        Messages are 1 ms apart (:data:`WRITE_STEP_NS`), images in the views file's order. Views
        missing from ``images`` are not written (to record incomplete trials); ``label=None``
        writes no outcome.

        Args:
            trial_id: the trigger's frame_id (may be empty: the reader then generates an id).
            images: ``{view name: (H, W, 3) uint8 RGB}``.
            label: the class name published on the outcome topic.
            stamp_ns: the trigger time; default: the next free stamp.

        Returns:
            The next free stamp (ns), to pass as ``stamp_ns`` of the next trial.

        Raises:
            ContractError: an unknown view name, or ``stamp_ns`` before an already written message.
            ImageError: an image is not (H, W, 3) uint8.
        """
        cfg = self.config
        unknown = sorted(set(images) - set(cfg.names))
        if unknown:
            raise ContractError(f"{self.path}: trial {trial_id!r}", f"unknown view(s) {unknown}",
                                f"use the views file's names {cfg.names}")
        t = self.next_stamp_ns if stamp_ns is None else int(stamp_ns)
        if t <= self._last_ns:
            raise ContractError(f"{self.path}: trial {trial_id!r}", f"stamp_ns {t} is not after the last "
                                f"written message ({self._last_ns}); trials must be written in time order",
                                "pass stamp_ns=None or the value write_trial returned")
        msgs = [(cfg.trigger_topic, TRIGGER_TYPE, self.header(t, trial_id))]
        img_type = COMPRESSED_TYPE if self.image_format in COMPRESSED_FORMATS else IMAGE_TYPE
        k = 1
        for v in cfg.views:
            if v.name in images:
                msgs.append((v.topic, img_type, self.image_message(images[v.name], t + k * WRITE_STEP_NS)))
                k += 1
        if label is not None:
            msgs.append((cfg.outcome_topic, OUTCOME_TYPE, typestore().types[OUTCOME_TYPE](data=str(label))))
        for i, (topic, mtype, msg) in enumerate(msgs):
            self.write(topic, mtype, msg, t + i * WRITE_STEP_NS)
        self.trials_written += 1
        return self.next_stamp_ns
