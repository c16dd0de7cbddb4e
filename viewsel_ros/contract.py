"""The recording contract: what a training bag must hold, and how it is cut into trials.

A bag follows the contract when it has

* one image topic per viewpoint (``sensor_msgs/msg/Image`` or ``sensor_msgs/msg/CompressedImage``;
  legacy names such as ``sensor_msgs/Image`` are accepted),
* a trigger topic (default ``/viewsel/task_done``, ``std_msgs/msg/Header``; ``frame_id`` = trial id,
  may be empty): each message starts a trial,
* an outcome topic (default ``/viewsel/outcome``, ``std_msgs/msg/String``: a class name) that
  belongs to the current trial, or a sidecar CSV ``trial,label`` that overrides it.

The last image of each view received after a trigger and before the next trigger belongs to that
trial (:class:`TrialSegmenter`). A views file (YAML, :class:`ViewsConfig`) names the views, their
topics and poses; without one every image topic is a view named after its topic, with no pose.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar

import yaml

from viewsel_ros.errors import ConfigError

DEFAULT_TRIGGER_TOPIC = "/viewsel/task_done"
DEFAULT_OUTCOME_TOPIC = "/viewsel/outcome"
DEFAULT_SUCCESS_CLASS = "success"
DEFAULT_FRAME_ID = "world"

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_TYPE = "sensor_msgs/msg/CompressedImage"
TRIGGER_TYPE = "std_msgs/msg/Header"
OUTCOME_TYPE = "std_msgs/msg/String"
IMAGE_TYPES = (IMAGE_TYPE, COMPRESSED_TYPE)

_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_TOPIC_RE = re.compile(r"^/?[A-Za-z_~{][A-Za-z0-9_/{}~]*$")


def normalize_type(name: str) -> str:
    """Return the ROS 2 type name for ``name``, accepting legacy ``pkg/Type`` spellings.

    ``sensor_msgs/Image`` and ``sensor_msgs/msg/Image`` both give ``sensor_msgs/msg/Image``.
    """
    parts = name.strip().split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name.strip()


def view_name_for_topic(topic: str) -> str:
    """A view name made from a topic: ``/cam/left/image_raw`` → ``cam_left_image_raw``."""
    name = re.sub(r"[^A-Za-z0-9_]", "_", topic.strip("/")) or "view"
    if not name[0].isalpha():
        name = "v_" + name
    return name


@dataclass(frozen=True)
class Pose:
    """A camera pose in the views file's frame: position (m) and unit quaternion (x, y, z, w)."""

    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)

    def to_dict(self) -> dict[str, list[float]]:
        return {"position": [float(v) for v in self.position],
                "orientation": [float(v) for v in self.orientation]}


def topic_image_type(topic: str, compressed: bool | None = None, default: str = IMAGE_TYPE) -> str:
    """The message type a live camera topic carries: ``compressed`` true → CompressedImage, false →
    Image; not said (None) → CompressedImage for a topic named the image_transport way
    (``<base>/compressed``), else ``default`` (the verifier's ``image_type`` parameter)."""
    if compressed is not None:
        return COMPRESSED_TYPE if compressed else IMAGE_TYPE
    if topic.rstrip("/").endswith("/compressed"):
        return COMPRESSED_TYPE
    return default


@dataclass(frozen=True)
class View:
    """One viewpoint: its name, the topic its images arrive on, and optionally pose, roi, generic,
    compressed.

    ``roi`` is a pixel crop ``(x, y, w, h)`` applied before the CNN; ``generic`` marks the
    far, whole-scene baseline view of the paper; ``compressed`` says which message type the live
    camera publishes (true: CompressedImage, false: Image, None: not said, see
    :func:`topic_image_type`). Bags are read by the type they hold, whatever it says.
    """

    name: str
    topic: str
    pose: Pose | None = None
    generic: bool = False
    roi: tuple[int, int, int, int] | None = None
    compressed: bool | None = None

    def image_type(self, default: str = IMAGE_TYPE) -> str:
        """The live message type of this view's topic (:func:`topic_image_type`)."""
        return topic_image_type(self.topic, self.compressed, default)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name, "topic": self.topic}
        if self.pose is not None:
            out["pose"] = self.pose.to_dict()
        out["generic"] = bool(self.generic)
        if self.roi is not None:
            out["roi"] = [int(v) for v in self.roi]
        if self.compressed is not None:
            out["compressed"] = bool(self.compressed)
        return out


@dataclass(frozen=True)
class ViewsConfig:
    """The views file: frame, contract topics, success class and the list of views."""

    views: tuple[View, ...]
    frame_id: str = DEFAULT_FRAME_ID
    trigger_topic: str = DEFAULT_TRIGGER_TOPIC
    outcome_topic: str = DEFAULT_OUTCOME_TOPIC
    success_class: str = DEFAULT_SUCCESS_CLASS
    source: str = field(default="<views>", compare=False)

    # ----------------------------------------------------------------- construction
    @classmethod
    def load(cls, path: str | Path) -> ViewsConfig:
        """Read and validate a views file.

        Raises:
            ConfigError: the file is missing, not YAML, or any field is invalid (the message
                names the file and the field).
        """
        path = Path(path)
        if not path.is_file():
            raise ConfigError(str(path), "views file not found",
                              "pass an existing YAML file with --views (see config/views.example.yaml)")
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (yaml.YAMLError, UnicodeDecodeError) as exc:
            raise ConfigError(str(path), f"not valid YAML: {str(exc).splitlines()[0]}",
                              "fix the syntax (see config/views.example.yaml)") from None
        return cls.from_dict(data, source=str(path))

    @classmethod
    def from_dict(cls, data: Any, source: str = "<views>") -> ViewsConfig:
        """Validate a parsed views mapping (see :meth:`load`)."""
        if not isinstance(data, Mapping):
            raise ConfigError(source, "the views file must be a mapping with a 'views:' list",
                              "see config/views.example.yaml")
        known = {"frame_id", "trigger_topic", "outcome_topic", "success_class", "views"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(source, f"unknown key(s) {unknown}",
                              f"use only {sorted(known)}")
        raw_views = data.get("views")
        if not isinstance(raw_views, list) or not raw_views:
            raise ConfigError(f"{source}: views", "must be a non-empty list of views",
                              "add entries like {name: view_00, topic: /viewsel/view_00/image}")
        views = tuple(_parse_view(item, f"{source}: views[{i}]") for i, item in enumerate(raw_views))
        _check_unique([v.name for v in views], source, "view name")
        _check_unique([v.topic for v in views], source, "view topic")
        cfg = cls(
            views=views,
            frame_id=_str_field(data, "frame_id", DEFAULT_FRAME_ID, source),
            trigger_topic=_topic_field(data, "trigger_topic", DEFAULT_TRIGGER_TOPIC, source),
            outcome_topic=_topic_field(data, "outcome_topic", DEFAULT_OUTCOME_TOPIC, source),
            success_class=_str_field(data, "success_class", DEFAULT_SUCCESS_CLASS, source),
            source=source,
        )
        clash = {cfg.trigger_topic, cfg.outcome_topic} & {v.topic for v in views}
        if clash or cfg.trigger_topic == cfg.outcome_topic:
            raise ConfigError(source, f"topic(s) {sorted(clash) or [cfg.trigger_topic]} used twice "
                              "(views, trigger and outcome need distinct topics)",
                              "give every view, the trigger and the outcome its own topic")
        return cfg

    @classmethod
    def for_topics(cls, topics: Iterable[str], *, trigger_topic: str = DEFAULT_TRIGGER_TOPIC,
                   outcome_topic: str = DEFAULT_OUTCOME_TOPIC) -> ViewsConfig:
        """The default when no views file is given: every image topic is a view named after it."""
        topics = sorted(set(topics) - {trigger_topic, outcome_topic})
        names = [view_name_for_topic(t) for t in topics]
        _check_unique(names, "<image topics>", "view name made from a topic")
        return cls(views=tuple(View(n, t) for n, t in zip(names, topics)),
                   trigger_topic=trigger_topic, outcome_topic=outcome_topic, source="<image topics>")

    # ----------------------------------------------------------------- access
    @property
    def names(self) -> list[str]:
        return [v.name for v in self.views]

    @property
    def topics(self) -> list[str]:
        return [v.topic for v in self.views]

    def view(self, name: str) -> View:
        for v in self.views:
            if v.name == name:
                return v
        raise ConfigError(self.source, f"no view named {name!r}", f"known views: {self.names}")

    def view_for_topic(self, topic: str) -> View | None:
        for v in self.views:
            if v.topic == topic:
                return v
        return None

    @property
    def generic_views(self) -> list[str]:
        return [v.name for v in self.views if v.generic]

    def to_dict(self) -> dict[str, Any]:
        return {"frame_id": self.frame_id, "trigger_topic": self.trigger_topic,
                "outcome_topic": self.outcome_topic, "success_class": self.success_class,
                "views": [v.to_dict() for v in self.views]}

    def save(self, path: str | Path) -> None:
        """Write the views file as YAML (atomically)."""
        from viewsel_ros.fsutil import atomic_write

        atomic_write(path, yaml.safe_dump(self.to_dict(), sort_keys=False))


def _check_unique(values: list[str], source: str, what: str) -> None:
    seen: set[str] = set()
    for v in values:
        if v in seen:
            raise ConfigError(source, f"duplicate {what} {v!r}", f"give every view a unique {what.split()[-1]}")
        seen.add(v)


def _str_field(data: Mapping[str, Any], key: str, default: str, source: str) -> str:
    value = data.get(key, default)
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(f"{source}: {key}", f"must be a non-empty string, got {value!r}", "")
    return value.strip()


def _topic_field(data: Mapping[str, Any], key: str, default: str, source: str) -> str:
    value = _str_field(data, key, default, source)
    if not _TOPIC_RE.match(value) or "//" in value or value.endswith("/"):
        raise ConfigError(f"{source}: {key}", f"{value!r} is not a valid ROS topic name",
                          "use letters, digits, '_' and '/' separators, e.g. /viewsel/task_done")
    return value


def _floats(value: Any, n: int, where: str) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ConfigError(where, f"must be a list of {n} numbers, got {value!r}", "")
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(where, f"must be a list of {n} numbers, got {value!r}", "") from None
    if not all(math.isfinite(v) for v in out) or any(isinstance(v, bool) for v in value):
        raise ConfigError(where, f"must hold finite numbers, got {value!r}", "")
    return out


def _parse_pose(value: Any, where: str) -> Pose:
    if not isinstance(value, Mapping) or "position" not in value:
        raise ConfigError(where, "must be {position: [x, y, z], orientation: [x, y, z, w]}", "")
    pos = _floats(value["position"], 3, f"{where}.position")
    quat = _floats(value.get("orientation", [0.0, 0.0, 0.0, 1.0]), 4, f"{where}.orientation")
    norm = math.sqrt(sum(q * q for q in quat))
    if abs(norm - 1.0) > 1e-3:
        raise ConfigError(f"{where}.orientation", f"quaternion {list(quat)} has norm {norm:.4f}, not 1",
                          "give a unit quaternion [x, y, z, w] (normalise it)")
    return Pose(pos, tuple(q / norm for q in quat))  # type: ignore[arg-type]


def _parse_view(item: Any, where: str) -> View:
    if not isinstance(item, Mapping):
        raise ConfigError(where, f"must be a mapping with name and topic, got {item!r}", "")
    unknown = sorted(set(item) - {"name", "topic", "pose", "generic", "roi", "compressed"})
    if unknown:
        raise ConfigError(where, f"unknown key(s) {unknown}", "use name, topic, pose, generic, roi, compressed")
    name = item.get("name")
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise ConfigError(f"{where}.name", f"{name!r} is not a valid view name",
                          "start with a letter; use letters, digits and '_'")
    topic = _topic_field(item, "topic", "", where) if item.get("topic") else None
    if topic is None:
        raise ConfigError(f"{where}.topic", f"view {name!r} has no topic", "add topic: /some/image/topic")
    pose = _parse_pose(item["pose"], f"{where}.pose") if item.get("pose") is not None else None
    generic = item.get("generic", False)
    if not isinstance(generic, bool):
        raise ConfigError(f"{where}.generic", f"must be true or false, got {generic!r}", "")
    compressed = item.get("compressed")
    if compressed is not None and not isinstance(compressed, bool):
        raise ConfigError(f"{where}.compressed", f"must be true or false, got {compressed!r}",
                          "true = the camera publishes sensor_msgs/msg/CompressedImage, false = Image")
    roi = None
    if item.get("roi") is not None:
        vals = _floats(item["roi"], 4, f"{where}.roi")
        if any(v != int(v) for v in vals) or vals[0] < 0 or vals[1] < 0 or vals[2] < 1 or vals[3] < 1:
            raise ConfigError(f"{where}.roi", f"{item['roi']!r} is not [x, y, w, h] in whole pixels "
                              "with x, y >= 0 and w, h >= 1", "")
        roi = tuple(int(v) for v in vals)
    return View(name=name, topic=topic, pose=pose, generic=generic, roi=roi,  # type: ignore[arg-type]
                compressed=compressed)


# --------------------------------------------------------------------------- labels
def load_labels_csv(path: str | Path) -> dict[str, str]:
    """Read a sidecar CSV ``trial,label`` (header optional) into {trial id: class name}.

    Raises:
        ConfigError: missing file, a row without two fields, an empty label or a trial listed twice.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(str(path), "labels CSV not found", "pass an existing file with --labels")
    out: dict[str, str] = {}
    with path.open(newline="", encoding="utf-8") as fh:
        for lineno, row in enumerate(csv.reader(fh), start=1):
            if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
                continue
            if lineno == 1 and [c.strip().lower() for c in row[:2]] == ["trial", "label"]:
                continue
            if len(row) != 2 or not row[1].strip():
                raise ConfigError(f"{path}:{lineno}", f"expected 'trial,label', got {row!r}",
                                  "write one 'trial,label' pair per line")
            trial, label = row[0].strip(), row[1].strip()
            if trial in out:
                raise ConfigError(f"{path}:{lineno}", f"trial {trial!r} is listed twice", "keep one label per trial")
            out[trial] = label
    if not out:
        raise ConfigError(str(path), "labels CSV holds no 'trial,label' rows", "add one row per trial")
    return out


# --------------------------------------------------------------------------- segmentation
T = TypeVar("T")


@dataclass
class Trial(Generic[T]):
    """One trial cut from a recording: its id, label (or None) and one item per view.

    The items are whatever the reader stores per view: raw messages while reading, decoded
    images (H, W, 3 uint8 RGB) once :meth:`TrialSegmenter` hands the trial out.
    """

    trial_id: str
    index: int
    stamp_ns: int
    label: str | None = None
    images: dict[str, T] = field(default_factory=dict)
    source: str = ""

    def missing_views(self, names: Iterable[str]) -> list[str]:
        return [n for n in names if n not in self.images]


class TrialSegmenter(Generic[T]):
    """The contract's segmentation rule as a state machine (no I/O, no ROS).

    Feed it the messages of a recording in log (recording) time order; it yields each trial when the next
    trigger (or :meth:`finish`) closes it. Within a trial, a later image of a view replaces
    an earlier one ("the last image of each view after the trigger"); images and outcomes
    before the first trigger belong to no trial and are counted in ``orphans``.

    Args:
        source: a name for messages (e.g. the bag path) used in generated trial ids.
    """

    def __init__(self, source: str = "") -> None:
        self.source = source
        self._current: Trial[T] | None = None
        self._count = 0
        self.orphan_images = 0
        self.orphan_outcomes = 0
        self.relabelled: list[str] = []

    def trigger(self, trial_id: str, stamp_ns: int) -> Iterator[Trial[T]]:
        """A trigger message: closes the open trial (yielded) and opens a new one."""
        if self._current is not None:
            yield self._current
        tid = trial_id.strip() or f"trial_{self._count:04d}"
        self._current = Trial(trial_id=tid, index=self._count, stamp_ns=stamp_ns, source=self.source)
        self._count += 1

    def image(self, view: str, item: T) -> None:
        """An image of ``view``: replaces any earlier image of that view in the open trial."""
        if self._current is None:
            self.orphan_images += 1
            return
        self._current.images[view] = item

    def outcome(self, label: str) -> None:
        """An outcome message: the class name of the open trial (a second one replaces it)."""
        if self._current is None:
            self.orphan_outcomes += 1
            return
        label = label.strip()
        if self._current.label is not None and self._current.label != label:
            self.relabelled.append(self._current.trial_id)
        self._current.label = label

    def finish(self) -> Iterator[Trial[T]]:
        """End of the recording: yields the open trial, if any."""
        if self._current is not None:
            yield self._current
            self._current = None
