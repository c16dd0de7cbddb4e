"""An image message not decoded yet: its size and a content digest without decoding, pixels on demand.

:class:`EncodedImage` wraps one deserialised ``sensor_msgs/msg/Image`` or ``CompressedImage``
(rosbags dataclass or rclpy message) as a bag gives it. Without touching a pixel it knows

* its size: the ``height`` / ``width`` fields of a raw image, or for a compressed one the size in
  the PNG ``IHDR`` chunk or the JPEG start-of-frame segment (:func:`encoded_size`; ``None`` when the
  header cannot say it for sure, e.g. a JPEG with an Exif segment, which OpenCV may rotate: such an
  image is decoded to learn its size);
* a content digest (:meth:`EncodedImage.digest`): sha256 over a format tag, the message kind, its
  fields (encoding, height, width, step, is_bigendian / format), the size the image is resized to
  (the view's size, see the reader's size policy) and every byte of ``data``. Two messages with the
  same digest decode to the same RGB array; one changed byte, field or target size changes it.

:meth:`EncodedImage.decode` decodes (with :func:`viewsel_ros.io.images.msg_to_rgb`), resizes to the
target size (:func:`viewsel_ros.io.images.resize_to`) and keeps the pixels, so an image is decoded at
most once; every decode is counted (``decoded`` and the optional ``on_decode`` hook, which the
:class:`~viewsel_ros.io.bags.TrialReader` uses for its ``stats["decoded"]``). The feature cache keys
entries by the digest, so a warm run reads features without decoding (``viewsel_ros.vision.features``).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from typing import Any

import numpy as np

from viewsel_ros.errors import ImageError
from viewsel_ros.io.images import as_uint8_buffer, compressed_kind, msg_to_rgb, resize_to

#: Bump when what a digest covers, or how a message decodes, changes.
DIGEST_FORMAT = "viewsel-image-v1"

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# JPEG start-of-frame markers (baseline, progressive, lossless, ...): 0xC0-0xCF except DHT (C4),
# JPG (C8) and DAC (CC)
_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def encoded_size(fmt: str, data: Any) -> tuple[int, int] | None:
    """``(height, width)`` of a compressed image from its header, or None if the header cannot say.

    PNG: the ``IHDR`` chunk. JPEG: the first start-of-frame segment, scanning the segments before
    it; None when an Exif ``APP1`` segment comes first (OpenCV applies the Exif orientation, which
    may swap the sides), when the data is not JPEG or PNG, or when the header is cut short.

    Args:
        fmt: the ``format`` field (see :func:`viewsel_ros.io.images.compressed_kind`).
        data: the compressed bytes.
    """
    try:
        buf = as_uint8_buffer(data)
        kind = compressed_kind(fmt, buf)
    except ImageError:
        return None
    mv = memoryview(buf)
    n = len(mv)
    if kind == "png":
        if n < 24 or bytes(mv[:8]) != _PNG_MAGIC or bytes(mv[12:16]) != b"IHDR":
            return None
        width = int.from_bytes(mv[16:20], "big")
        height = int.from_bytes(mv[20:24], "big")
        return (height, width) if height > 0 and width > 0 else None
    if n < 4 or mv[0] != 0xFF or mv[1] != 0xD8:
        return None
    i = 2
    while i + 3 < n:
        if mv[i] != 0xFF:
            return None
        marker = mv[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:  # markers without a length
            i += 2
            continue
        if marker in (0xD9, 0xDA):  # end of image / start of scan before any frame header
            return None
        length = int.from_bytes(mv[i + 2:i + 4], "big")
        if length < 2:
            return None
        if marker == 0xE1 and bytes(mv[i + 4:i + 10]) == b"Exif\x00\x00":
            return None
        if marker in _SOF:
            if i + 9 > n:
                return None
            height = int.from_bytes(mv[i + 5:i + 7], "big")
            width = int.from_bytes(mv[i + 7:i + 9], "big")
            return (height, width) if height > 0 and width > 0 else None
        i += 2 + length
    return None


def _is_raw(msg: Any) -> bool:
    return hasattr(msg, "encoding") and hasattr(msg, "height")


class EncodedImage:
    """One image message, decoded only when its pixels are asked for.

    Args:
        msg: an Image or CompressedImage message (fields as :func:`~viewsel_ros.io.images.msg_to_rgb`
            reads them).
        where: names the message in errors (bag, trial, view, topic).
        on_decode: called once when the image is decoded (a counter).

    Attributes:
        native: ``(height, width)`` the message decodes to, or None until decoded when the header
            does not say (see :func:`encoded_size`).
        target: ``(height, width)`` :meth:`decode` resizes to, or None for the native size.
        decoded: whether the pixels were decoded.

    Raises:
        ImageError: ``msg`` is not an Image or CompressedImage message.
    """

    __slots__ = ("msg", "where", "native", "target", "decoded", "_on_decode", "_pixels", "_digest")

    def __init__(self, msg: Any, where: str = "", on_decode: Callable[[], None] | None = None) -> None:
        if _is_raw(msg):
            native: tuple[int, int] | None = (int(msg.height), int(msg.width))
        elif hasattr(msg, "format") and hasattr(msg, "data"):
            native = encoded_size(msg.format, msg.data)
        else:
            raise ImageError(where or "image", f"{type(msg).__name__} is not an Image or CompressedImage "
                             "message", "subscribe the view to a sensor_msgs/msg/Image or CompressedImage topic")
        self.msg = msg
        self.where = where
        self.native = native
        self.target: tuple[int, int] | None = None
        self.decoded = False
        self._on_decode = on_decode
        self._pixels: np.ndarray | None = None
        self._digest: str | None = None

    @property
    def size(self) -> tuple[int, int] | None:
        """``(height, width)`` of what :meth:`decode` returns (None: unknown until decoded)."""
        return self.target or self.native

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(height, width, 3)`` of what :meth:`decode` returns, decoding first if the size is unknown."""
        size = self.size
        if size is None:
            self.decode()
            size = self.size
        assert size is not None
        return (size[0], size[1], 3)

    def resize_to(self, height: int, width: int) -> None:
        """Make :meth:`decode` return the image resized to ``height`` x ``width`` (the view's size)."""
        target = (int(height), int(width))
        target = None if target == self.native else target
        if target != self.target:
            self.target = target
            self._digest = None
            if self._pixels is not None:
                self._pixels = resize_to(self._pixels, *target) if target else self._pixels

    def digest(self) -> str:
        """Hex sha256 of what decides the decoded pixels (see the module docstring); no decoding."""
        if self._digest is None:
            m = self.msg
            if _is_raw(m):
                fields = (f"raw|{str(m.encoding).strip().lower()}|{int(m.height)}|{int(m.width)}|{int(m.step)}|"
                          f"{int(getattr(m, 'is_bigendian', 0) or 0)}")
            else:
                fields = f"compressed|{str(m.format).strip().lower()}"
            size = self.size if self.target is not None else "native"
            h = hashlib.sha256(f"{DIGEST_FORMAT}|{fields}|{size}|".encode())
            h.update(memoryview(as_uint8_buffer(m.data, self.where)))
            self._digest = h.hexdigest()
        return self._digest

    def decode(self) -> np.ndarray:
        """The ``(H, W, 3)`` uint8 RGB pixels (resized to :attr:`target`), decoded once and kept.

        Returns a writable array that owns its memory (the caller may write into it).

        Raises:
            ImageError: the message cannot be decoded, or decodes to another size than its header says.
        """
        if self._pixels is None:
            img = msg_to_rgb(self.msg, self.where)
            if self.native is not None and img.shape[:2] != self.native:
                raise ImageError(self.where or "image", f"decodes to {img.shape[1]}x{img.shape[0]}, but its "
                                 f"header says {self.native[1]}x{self.native[0]}",
                                 "the message is inconsistent; re-record it")
            self.decoded = True
            if self._on_decode is not None:
                self._on_decode()
            if self.native is None:
                self.native = (int(img.shape[0]), int(img.shape[1]))
                if self.target == self.native:
                    self.target, self._digest = None, None
            if self.target is not None:
                img = resize_to(img, *self.target)
            self._pixels = img if img.flags.writeable and img.base is None else img.copy()
        return self._pixels

    def __repr__(self) -> str:
        size = self.size
        text = f"{size[1]}x{size[0]}" if size else "size unknown"
        return f"EncodedImage({self.where or 'image'}, {text}, {'decoded' if self.decoded else 'not decoded'})"


__all__ = ["DIGEST_FORMAT", "EncodedImage", "encoded_size"]
