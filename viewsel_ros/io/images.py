"""Image message codecs: ``sensor_msgs/msg/Image`` and ``CompressedImage`` fields ⇄ numpy RGB.

One place for every supported encoding, used for messages read from bags (``rosbags`` dataclasses,
whose ``data`` is a numpy ``uint8`` array) and for live ``rclpy`` messages (``data`` is an
``array.array('B')``); ``bytes``, ``bytearray``, ``memoryview`` and lists are accepted too. The
functions only look at the message *fields* (duck typing), so they never import ROS.

The core's image convention is a numpy ``uint8`` array shaped ``(H, W, 3)`` in RGB order and
C-contiguous.

Raw encodings (:data:`RAW_ENCODINGS`): ``rgb8``, ``bgr8``, ``rgba8``, ``bgra8`` (alpha dropped),
``mono8`` (grey copied to three channels) and ``mono16`` (byte order from ``is_bigendian``; scaled
to 8 bit by ``value >> 8``, i.e. the most significant byte is kept, so a full-range 16-bit image
maps to the full 8-bit range; depth images in millimetres therefore look dark). Row padding
(``step`` > ``width`` × bytes per pixel) is honoured.

Compressed formats: JPEG and PNG, with the ``format`` strings ROS publishers write (``"jpeg"``,
``"png"``, ``"rgb8; jpeg compressed bgr8"``, ``"bgr8; png compressed bgr8"``, ...; an empty format
is sniffed from the data). ``compressedDepth`` and video codecs are refused.

Memory: :func:`decode_image` never copies the input buffer to read it (``np.frombuffer`` on the
buffer). For ``rgb8`` without row padding the result is a *view* of the message data (zero copy;
read-only when the source is read-only, e.g. ``bytes``); copy it before writing into it. Every other
case returns a new array.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np

from viewsel_ros.errors import ImageError

#: Bytes per pixel of every supported raw encoding.
RAW_ENCODINGS: dict[str, int] = {
    "rgb8": 3,
    "bgr8": 3,
    "rgba8": 4,
    "bgra8": 4,
    "mono8": 1,
    "mono16": 2,
}
#: Compressed formats :func:`encode_compressed` writes and :func:`decode_compressed` reads.
COMPRESSED_FORMATS: tuple[str, ...] = ("jpeg", "png")

_JPEG_MAGIC = b"\xff\xd8"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _label(where: str) -> str:
    return where or "image"


def as_uint8_buffer(data: Any, where: str = "") -> np.ndarray:
    """The bytes of a message ``data`` field as a 1-D ``uint8`` array, without copying if possible.

    Args:
        data: a numpy array (any shape; ``uint8`` or viewable as bytes), ``bytes``, ``bytearray``,
            ``memoryview``, ``array.array`` or a sequence of ints (the last one is copied).
        where: names the message in errors.

    Returns:
        A 1-D ``uint8`` array sharing memory with ``data`` where the buffer protocol allows it.

    Raises:
        ImageError: ``data`` is not a byte buffer.
    """
    if isinstance(data, np.ndarray):
        if data.dtype == np.uint8:
            return data.reshape(-1)
        if data.dtype.itemsize == 1 or data.flags.c_contiguous:
            return np.ascontiguousarray(data).reshape(-1).view(np.uint8)
        raise ImageError(_label(where), f"image data has dtype {data.dtype} and is not contiguous",
                         "pass the message data as a uint8 buffer")
    if isinstance(data, (bytes, bytearray, memoryview)):
        mv = memoryview(data)
        if mv.ndim != 1 or mv.itemsize != 1:
            mv = mv.cast("B")
        return np.frombuffer(mv, dtype=np.uint8)
    try:
        mv = memoryview(data)  # array.array and anything else with the buffer protocol
    except TypeError:
        pass
    else:
        return np.frombuffer(mv.cast("B") if (mv.itemsize != 1 or mv.ndim != 1) else mv, dtype=np.uint8)
    if isinstance(data, Sequence):
        try:
            return np.asarray(data, dtype=np.uint8).reshape(-1)
        except (TypeError, ValueError, OverflowError):
            pass
    raise ImageError(_label(where), f"image data of type {type(data).__name__} is not a byte buffer",
                     "pass bytes, a uint8 numpy array or array.array('B')")


def check_image_fields(encoding: str, height: int, width: int, step: int, nbytes: int,
                       where: str = "") -> int:
    """Check the fields of a raw image message without decoding it.

    Args:
        encoding: the ``encoding`` field.
        height, width, step: the size fields (step = bytes per row, padding included).
        nbytes: the length of ``data`` in bytes.
        where: names the message in errors (topic, trial, view).

    Returns:
        The number of bytes per pixel of ``encoding``.

    Raises:
        ImageError: unknown encoding, zero size, ``step`` shorter than a row, or too little data.
    """
    enc = str(encoding).strip().lower()
    bpp = RAW_ENCODINGS.get(enc)
    if bpp is None:
        raise ImageError(_label(where), f"unsupported image encoding {encoding!r}",
                         f"publish one of {sorted(RAW_ENCODINGS)} or a jpeg/png CompressedImage")
    height, width, step = int(height), int(width), int(step)
    if height <= 0 or width <= 0:
        raise ImageError(_label(where), f"{encoding} image has zero size ({width}x{height})",
                         "check the camera driver: height and width must be positive")
    if step < width * bpp:
        raise ImageError(_label(where), f"step {step} is shorter than one row of {width} {encoding} "
                         f"pixels ({width * bpp} bytes)",
                         "set step = width * bytes per pixel (+ padding) in the publisher")
    if nbytes < step * height:
        raise ImageError(_label(where), f"{encoding} image {width}x{height} with step {step} needs "
                         f"{step * height} bytes, data has {nbytes}",
                         "the message is truncated or its height/step fields are wrong")
    return bpp


def decode_image(encoding: str, height: int, width: int, step: int, data: Any,
                 is_bigendian: int = 0, where: str = "") -> np.ndarray:
    """Decode raw ``sensor_msgs/msg/Image`` fields to an RGB array.

    Args:
        encoding: one of :data:`RAW_ENCODINGS` (case-insensitive).
        height, width: image size in pixels.
        step: bytes per row, row padding included.
        data: the pixel bytes (see :func:`as_uint8_buffer`); extra bytes after
            ``step * height`` are ignored.
        is_bigendian: byte order of 16-bit encodings (``mono16``).
        where: names the message in errors.

    Returns:
        ``(height, width, 3)`` ``uint8`` RGB, C-contiguous (a view of ``data`` for unpadded
        ``rgb8``; see the module docstring). ``mono16`` is scaled to 8 bit by ``>> 8``.

    Raises:
        ImageError: unknown encoding, zero size, step < width × bytes per pixel, or data shorter
            than ``step * height``.
    """
    buf = as_uint8_buffer(data, where)
    bpp = check_image_fields(encoding, height, width, step, buf.size, where)
    enc = str(encoding).strip().lower()
    height, width, step = int(height), int(width), int(step)
    row_bytes = width * bpp
    if step == row_bytes:
        rows = buf[: step * height].reshape(height, row_bytes)
    else:
        rows = buf[: step * height].reshape(height, step)[:, :row_bytes]
    if enc == "rgb8":
        img = rows.reshape(height, width, 3)
        return img if img.flags.c_contiguous else np.ascontiguousarray(img)
    if enc == "mono16":
        # keep the most significant byte of each pixel (== value >> 8)
        msb = rows[:, 0::2] if is_bigendian else rows[:, 1::2]
        return cv2.cvtColor(np.ascontiguousarray(msb), cv2.COLOR_GRAY2RGB)
    if enc == "mono8":
        return cv2.cvtColor(np.ascontiguousarray(rows), cv2.COLOR_GRAY2RGB)
    code = {"bgr8": cv2.COLOR_BGR2RGB, "rgba8": cv2.COLOR_RGBA2RGB,
            "bgra8": cv2.COLOR_BGRA2RGB}[enc]
    src = rows.reshape(height, width, bpp)
    if not src.flags.c_contiguous:
        src = np.ascontiguousarray(src)
    return cv2.cvtColor(src, code)


def compressed_kind(fmt: str, data: Any = b"", where: str = "") -> str:
    """Which codec a ``CompressedImage.format`` string names: ``"jpeg"`` or ``"png"``.

    Args:
        fmt: the ``format`` field, e.g. ``"jpeg"`` or ``"rgb8; jpeg compressed bgr8"``; when it is
            empty the codec is sniffed from the first bytes of ``data``.
        data: the compressed bytes (only used when ``fmt`` is empty).
        where: names the message in errors.

    Raises:
        ImageError: compressedDepth, another codec, or an empty format with unknown data.
    """
    text = str(fmt).strip().lower()
    if "compresseddepth" in text:
        raise ImageError(_label(where), f"compressed depth images are not supported (format {fmt!r})",
                         "record a colour or mono camera topic for each view")
    if not text:
        head = bytes(as_uint8_buffer(data, where)[:8])
        if head.startswith(_JPEG_MAGIC):
            return "jpeg"
        if head.startswith(_PNG_MAGIC):
            return "png"
        raise ImageError(_label(where), "CompressedImage has an empty format and the data is neither "
                         "JPEG nor PNG", "publish jpeg or png compressed images")
    codec = text.split(";")[-1]
    if "jpeg" in codec or "jpg" in codec:
        return "jpeg"
    if "png" in codec:
        return "png"
    raise ImageError(_label(where), f"unsupported CompressedImage format {fmt!r}",
                     f"publish one of {list(COMPRESSED_FORMATS)} (e.g. image_transport 'compressed')")


def decode_compressed(fmt: str, data: Any, where: str = "") -> np.ndarray:
    """Decode ``sensor_msgs/msg/CompressedImage`` fields (JPEG or PNG) to an RGB array.

    Args:
        fmt: the ``format`` field (see :func:`compressed_kind`).
        data: the compressed bytes (see :func:`as_uint8_buffer`).
        where: names the message in errors.

    Returns:
        ``(H, W, 3)`` ``uint8`` RGB, C-contiguous. Grey or alpha images become 3-channel RGB;
        16-bit PNGs are reduced to 8 bit.

    Raises:
        ImageError: unsupported format, empty, truncated or corrupt data.
    """
    buf = as_uint8_buffer(data, where)
    kind = compressed_kind(fmt, buf, where)
    if buf.size == 0:
        raise ImageError(_label(where), f"{kind} CompressedImage has no data",
                         "check the publisher; the message is empty")
    if kind == "jpeg" and bytes(buf[-64:]).rstrip(b"\x00")[-2:] != b"\xff\xd9":
        raise ImageError(_label(where), f"{kind} data is truncated (no end-of-image marker, "
                         f"{buf.size} bytes)", "the message is corrupt; re-record it")
    try:
        bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    except cv2.error:
        bgr = None
    if bgr is None or bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.size == 0:
        raise ImageError(_label(where), f"{kind} data ({buf.size} bytes, format {fmt!r}) cannot be "
                         "decoded: corrupt or truncated", "the message is corrupt; re-record it")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def msg_to_rgb(msg: Any, where: str = "") -> np.ndarray:
    """Decode an Image or CompressedImage message (rosbags dataclass or rclpy message) to RGB.

    Dispatches on the fields: ``encoding, height, width, step, data, is_bigendian`` for raw
    images, ``format, data`` for compressed ones.

    Raises:
        ImageError: the object is not an image message, or it cannot be decoded.
    """
    if hasattr(msg, "encoding") and hasattr(msg, "height"):
        return decode_image(msg.encoding, msg.height, msg.width, msg.step, msg.data,
                            getattr(msg, "is_bigendian", 0), where)
    if hasattr(msg, "format") and hasattr(msg, "data"):
        return decode_compressed(msg.format, msg.data, where)
    raise ImageError(_label(where), f"{type(msg).__name__} is not an Image or CompressedImage message",
                     "subscribe the view to a sensor_msgs/msg/Image or CompressedImage topic")


def _check_rgb(rgb: Any, where: str) -> np.ndarray:
    if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        desc = f"{rgb.dtype} array of shape {rgb.shape}" if isinstance(rgb, np.ndarray) else type(rgb).__name__
        raise ImageError(where, f"expected a (H, W, 3) uint8 RGB array, got {desc}",
                         "convert the image to uint8 RGB first")
    if rgb.shape[0] == 0 or rgb.shape[1] == 0:
        raise ImageError(where, f"image has zero size {rgb.shape}", "pass a non-empty image")
    return np.ascontiguousarray(rgb)


def encode_image(rgb: np.ndarray, encoding: str = "rgb8") -> dict[str, Any]:
    """Encode an RGB array as the fields of a raw ``sensor_msgs/msg/Image``.

    Args:
        rgb: ``(H, W, 3)`` ``uint8`` RGB.
        encoding: one of :data:`RAW_ENCODINGS`. ``mono8`` is the cv2 grey value; ``mono16`` is
            grey × 257 (little-endian), so that decoding (``>> 8``) gives the grey value back.

    Returns:
        ``dict(height, width, encoding, is_bigendian, step, data)`` with ``data`` a 1-D ``uint8``
        array without padding.

    Raises:
        ImageError: ``rgb`` is not ``(H, W, 3)`` uint8, or the encoding is unknown.
    """
    rgb = _check_rgb(rgb, "encode_image")
    enc = str(encoding).strip().lower()
    if enc not in RAW_ENCODINGS:
        raise ImageError("encode_image", f"unsupported image encoding {encoding!r}",
                         f"use one of {sorted(RAW_ENCODINGS)}")
    h, w = rgb.shape[:2]
    if enc == "rgb8":
        out = rgb
    elif enc in ("mono8", "mono16"):
        grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        out = grey if enc == "mono8" else (grey.astype("<u2") * 257).view(np.uint8)
    else:
        code = {"bgr8": cv2.COLOR_RGB2BGR, "rgba8": cv2.COLOR_RGB2RGBA, "bgra8": cv2.COLOR_RGB2BGRA}[enc]
        out = cv2.cvtColor(rgb, code)
    step = w * RAW_ENCODINGS[enc]
    return {"height": int(h), "width": int(w), "encoding": enc, "is_bigendian": 0,
            "step": int(step), "data": np.ascontiguousarray(out).reshape(-1)}


def encode_compressed(rgb: np.ndarray, fmt: str = "jpeg", quality: int = 90) -> tuple[str, np.ndarray]:
    """Encode an RGB array as the fields of a ``sensor_msgs/msg/CompressedImage``.

    Args:
        rgb: ``(H, W, 3)`` ``uint8`` RGB.
        fmt: ``"jpeg"`` or ``"png"``.
        quality: JPEG quality 1..100 (ignored for PNG).

    Returns:
        ``(format, data)``: the format string as image_transport writes it
        (``"rgb8; jpeg compressed bgr8"`` / ``"rgb8; png compressed bgr8"``) and the bytes as a
        1-D ``uint8`` array.

    Raises:
        ImageError: bad image, unknown format or quality out of range.
    """
    rgb = _check_rgb(rgb, "encode_compressed")
    kind = str(fmt).strip().lower()
    if kind == "jpg":
        kind = "jpeg"
    if kind not in COMPRESSED_FORMATS:
        raise ImageError("encode_compressed", f"unsupported compressed format {fmt!r}",
                         f"use one of {list(COMPRESSED_FORMATS)}")
    if isinstance(quality, bool) or not isinstance(quality, (int, np.integer)) or not 1 <= quality <= 100:
        raise ImageError("encode_compressed", f"JPEG quality must be an integer in 1..100, got {quality!r}",
                         "pass e.g. quality=90")
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if kind == "jpeg":
        ok, enc = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    else:
        ok, enc = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:  # pragma: no cover - cv2 fails only on impossible input
        raise ImageError("encode_compressed", f"cv2 could not encode a {rgb.shape} image as {kind}", "")
    return f"rgb8; {kind} compressed bgr8", enc.reshape(-1)


def resize_to(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """``image`` resized to ``width`` x ``height`` (returned as is when it has that size).

    The one size rule of a view: training resizes every image of a view to the size of that view's
    first image (:class:`viewsel_ros.io.bags.TrialReader`), and the verifier resizes a live image to
    the size the view was trained on (:class:`viewsel_ros.runtime.model.VerifierModel`), both with
    this function: ``cv2.INTER_AREA`` when shrinking (fewer pixels), ``cv2.INTER_LINEAR`` when
    enlarging. The aspect ratio is not kept (a roi keeps its meaning in pixels of the trained size).
    """
    height, width = int(height), int(width)
    if image.shape[0] == height and image.shape[1] == width:
        return image
    shrink = image.shape[0] * image.shape[1] > height * width
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
