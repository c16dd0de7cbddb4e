"""Storage access: open rosbag2 directories, bare ``.mcap`` and bare ``.db3`` files with ``rosbags``.

A bag is a rosbag2 directory (``metadata.yaml`` + MCAP or sqlite3 storage, any number of
files, uncompressed or zstd file/message compression), a bare ``.mcap`` file or a bare
``.db3`` file. Messages are read in recording (log time) order; the header stamps of images
are not used for segmentation, because cameras may stamp with another clock. Messages are
matched to topics by topic name and type only, not by QoS: rosbags' directory reader drops
every message whose channel QoS differs from ``metadata.yaml`` (real rosbag2 bags do that, e.g.
``deadline`` 0 vs. 2147483647), so this module reads the storage files itself. Per-message zstd
frames are also decompressed in bare ``.mcap`` files cut out of a compressed bag. Legacy type
names (``sensor_msgs/Image``) are normalised with :func:`viewsel_ros.contract.normalize_type`.

Every failure of ``rosbags`` on a damaged or unsupported file is wrapped in a
:class:`~viewsel_ros.errors.BagError` that names the path, the problem and the fix. Also here:
the ROS 2 type store (:func:`typestore`) and the helpers the inspection and the trial reader
share (:func:`as_paths`, :func:`unique_names`, :func:`examples`).
"""

from __future__ import annotations

import functools
import sys
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from viewsel_ros.contract import IMAGE_TYPES, normalize_type
from viewsel_ros.errors import BagError, ViewselError

if sys.version_info >= (3, 14):  # pragma: no cover
    from compression import zstd
else:
    from backports import zstd

_SUFFIXES = (".mcap", ".db3")
_ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"
_FIX_PATH = "pass a rosbag2 directory (with metadata.yaml) or a .mcap / .db3 file"
_FIX_CORRUPT = ("the file is truncated or corrupt (an interrupted recording?): repair it with "
                "'ros2 bag reindex <bag dir>' or 'mcap recover <file> -o fixed.mcap', or record it again")


@functools.cache
def typestore() -> Any:
    """The ROS 2 Jazzy type store of rosbags (created once)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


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


def as_paths(paths: str | Path | Iterable[str | Path]) -> list[Path]:
    """One bag (a path) or several as a list of paths.

    Raises:
        BagError: an empty iterable (no bag given).
    """
    if isinstance(paths, (str, Path)):
        return [Path(paths)]
    out = [Path(p) for p in paths]
    if not out:
        raise BagError("bags", "no bag given", "pass at least one bag directory or .mcap/.db3 file")
    return out


def unique_names(paths: list[Path]) -> list[str]:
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


def examples(items: list[str], n: int = 5) -> str:
    """The first ``n`` of ``items``, comma-separated, with ``, ... (N more)`` when there are more."""
    text = ", ".join(items[:n])
    return text + (f", ... ({len(items) - n} more)" if len(items) > n else "")
