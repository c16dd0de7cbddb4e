"""Writing contract bags (:class:`ContractWriter`).

Writes contract bags (trigger, one image per view, outcome) into a temporary sibling directory
that is renamed to the target path only when the writer closes without error.
"""

from __future__ import annotations

import os
import secrets
import shutil
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from viewsel_ros.contract import (
    COMPRESSED_TYPE,
    IMAGE_TYPE,
    OUTCOME_TYPE,
    TRIGGER_TYPE,
    ViewsConfig,
    normalize_type,
)
from viewsel_ros.errors import BagError, ConfigError, ContractError
from viewsel_ros.io.bags.storage import typestore
from viewsel_ros.io.images import COMPRESSED_FORMATS, RAW_ENCODINGS, encode_compressed, encode_image

#: Storage plugins :class:`ContractWriter` can write.
STORAGES: tuple[str, ...] = ("mcap", "sqlite3")
#: Compression modes of :class:`ContractWriter` (zstd): none, per message, whole file, MCAP chunks.
COMPRESSIONS: tuple[str, ...] = ("none", "message", "file", "storage")
#: Spacing of the messages :meth:`ContractWriter.write_trial` writes (1 ms).
WRITE_STEP_NS = 1_000_000
#: First stamp :class:`ContractWriter` uses when none is given (2023-11-14T22:13:20Z).
WRITE_START_NS = 1_700_000_000_000_000_000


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
