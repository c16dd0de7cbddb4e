"""Tests of viewsel_ros.io.images: raw and compressed image codecs."""

from __future__ import annotations

import array

import cv2
import numpy as np
import pytest

from viewsel_ros.errors import ImageError
from viewsel_ros.io.images import (
    RAW_ENCODINGS,
    as_uint8_buffer,
    check_image_fields,
    compressed_kind,
    decode_compressed,
    decode_image,
    encode_compressed,
    encode_image,
    msg_to_rgb,
)

H, W = 24, 32


@pytest.fixture(scope="module")
def rgb() -> np.ndarray:
    rng = np.random.default_rng(7)
    return rng.integers(0, 256, (H, W, 3), dtype=np.uint8)


def _grey3(rgb: np.ndarray) -> np.ndarray:
    g = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    return np.repeat(g[:, :, None], 3, axis=2)


def _expected(rgb: np.ndarray, enc: str) -> np.ndarray:
    return _grey3(rgb) if enc.startswith("mono") else rgb


def _check_rgb(img: np.ndarray, h: int = H, w: int = W) -> None:
    assert img.shape == (h, w, 3) and img.dtype == np.uint8 and img.flags.c_contiguous


# ------------------------------------------------------------------------------------ raw
@pytest.mark.parametrize("enc", sorted(RAW_ENCODINGS))
def test_raw_round_trip(rgb: np.ndarray, enc: str) -> None:
    f = encode_image(rgb, enc)
    assert (f["height"], f["width"], f["encoding"], f["step"]) == (H, W, enc, W * RAW_ENCODINGS[enc])
    assert f["data"].dtype == np.uint8 and f["data"].ndim == 1 and f["data"].size == H * f["step"]
    out = decode_image(f["encoding"], f["height"], f["width"], f["step"], f["data"], f["is_bigendian"])
    _check_rgb(out)
    np.testing.assert_array_equal(out, _expected(rgb, enc))


def test_channel_order_follows_ros_definitions() -> None:
    red = np.zeros((1, 2, 3), np.uint8)
    red[..., 0] = 255
    assert list(encode_image(red, "bgr8")["data"][:3]) == [0, 0, 255]
    assert list(encode_image(red, "rgba8")["data"][:4]) == [255, 0, 0, 255]
    assert list(encode_image(red, "bgra8")["data"][:4]) == [0, 0, 255, 255]
    # decoding a hand-made bgr8 pixel (blue first) gives RGB
    out = decode_image("bgr8", 1, 1, 3, bytes([10, 20, 30]))
    assert list(out[0, 0]) == [30, 20, 10]


@pytest.mark.parametrize("enc", sorted(RAW_ENCODINGS))
def test_row_padding_is_skipped(rgb: np.ndarray, enc: str) -> None:
    f = encode_image(rgb, enc)
    pad = 7
    rows = f["data"].reshape(H, f["step"])
    padded = np.concatenate([rows, np.full((H, pad), 0xAB, np.uint8)], axis=1).reshape(-1)
    out = decode_image(enc, H, W, f["step"] + pad, padded, 0)
    _check_rgb(out)
    np.testing.assert_array_equal(out, _expected(rgb, enc))


@pytest.mark.parametrize("kind", ["numpy", "bytes", "bytearray", "memoryview", "array", "list"])
def test_every_data_container_gives_the_same_image(rgb: np.ndarray, kind: str) -> None:
    data = encode_image(rgb, "bgr8")["data"]
    container = {"numpy": lambda d: d, "bytes": bytes, "bytearray": bytearray,
                 "memoryview": lambda d: memoryview(bytes(d)), "array": lambda d: array.array("B", bytes(d)),
                 "list": lambda d: d.tolist()}[kind](data)
    out = decode_image("bgr8", H, W, W * 3, container)
    np.testing.assert_array_equal(out, rgb)


def test_rgb8_is_zero_copy_for_buffers(rgb: np.ndarray) -> None:
    data = encode_image(rgb, "rgb8")["data"]
    assert np.shares_memory(decode_image("rgb8", H, W, W * 3, data), data)
    arr = array.array("B", bytes(data))  # what rclpy gives
    assert np.shares_memory(as_uint8_buffer(arr), np.frombuffer(arr, np.uint8))
    out = decode_image("rgb8", H, W, W * 3, arr)
    np.testing.assert_array_equal(out, rgb)


@pytest.mark.parametrize("bigendian", [0, 1])
def test_mono16_byte_order_and_scaling(bigendian: int) -> None:
    values = np.array([[0x0000, 0x00FF, 0x1234], [0x8000, 0xFF00, 0xFFFF]], dtype=">u2" if bigendian else "<u2")
    out = decode_image("mono16", 2, 3, 6, values.tobytes(), is_bigendian=bigendian)
    _check_rgb(out, 2, 3)
    np.testing.assert_array_equal(out[..., 0], [[0x00, 0x00, 0x12], [0x80, 0xFF, 0xFF]])
    assert (out[..., 0] == out[..., 1]).all() and (out[..., 1] == out[..., 2]).all()


def test_mono16_is_grey_times_257(rgb: np.ndarray) -> None:
    f = encode_image(rgb, "mono16")
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    np.testing.assert_array_equal(f["data"].view("<u2").reshape(H, W), grey.astype(np.uint16) * 257)


def test_extra_trailing_bytes_are_ignored(rgb: np.ndarray) -> None:
    data = np.concatenate([encode_image(rgb, "rgb8")["data"], np.zeros(5, np.uint8)])
    np.testing.assert_array_equal(decode_image("rgb8", H, W, W * 3, data), rgb)


def test_unknown_encoding_lists_supported_ones() -> None:
    with pytest.raises(ImageError) as err:
        decode_image("yuv422", H, W, W * 2, bytes(H * W * 2), where="/cam/left")
    text = str(err.value)
    assert "/cam/left" in text and "yuv422" in text and "rgb8" in text and "mono16" in text


def test_short_data_is_refused() -> None:
    with pytest.raises(ImageError, match=r"needs 2304 bytes, data has 100"):
        decode_image("rgb8", H, W, W * 3, bytes(100), where="v")


def test_step_shorter_than_a_row_is_refused() -> None:
    with pytest.raises(ImageError, match=r"step 10 is shorter than one row of 32 bgr8 pixels \(96 bytes\)"):
        decode_image("bgr8", H, W, 10, bytes(H * W * 3), where="v")


@pytest.mark.parametrize("h,w", [(0, W), (H, 0)])
def test_zero_size_is_refused(h: int, w: int) -> None:
    with pytest.raises(ImageError, match="zero size"):
        decode_image("rgb8", h, w, w * 3, b"", where="v")


def test_check_image_fields_gives_bytes_per_pixel() -> None:
    assert check_image_fields("MONO16", 2, 2, 4, 8) == 2
    with pytest.raises(ImageError, match="unsupported image encoding"):
        check_image_fields("32FC1", 2, 2, 8, 16)


def test_non_buffer_data_is_refused() -> None:
    with pytest.raises(ImageError, match="not a byte buffer"):
        decode_image("rgb8", 1, 1, 3, object())


# ----------------------------------------------------------------------------- compressed
def test_png_round_trip_is_exact(rgb: np.ndarray) -> None:
    fmt, data = encode_compressed(rgb, "png")
    assert fmt == "rgb8; png compressed bgr8" and data.dtype == np.uint8 and data.ndim == 1
    out = decode_compressed(fmt, data)
    _check_rgb(out)
    np.testing.assert_array_equal(out, rgb)


def test_jpeg_round_trip_keeps_colours() -> None:
    img = np.zeros((H, W, 3), np.uint8)
    img[:, : W // 2] = (200, 30, 40)  # red half
    img[:, W // 2:] = (20, 40, 220)  # blue half
    fmt, data = encode_compressed(img, "jpeg", quality=95)
    assert fmt == "rgb8; jpeg compressed bgr8"
    out = decode_compressed(fmt, data)
    _check_rgb(out)
    assert np.abs(out.astype(int) - img).mean() < 6
    assert out[H // 2, 2, 0] > 150 and out[H // 2, W - 3, 2] > 150  # not swapped to BGR


@pytest.mark.parametrize("fmt", ["jpeg", "JPEG", "jpg", "rgb8; jpeg compressed bgr8", "bgr8; jpeg compressed bgr8",
                                 "mono8; jpeg compressed mono8", ""])
def test_jpeg_format_strings(rgb: np.ndarray, fmt: str) -> None:
    _, data = encode_compressed(rgb, "jpeg")
    assert compressed_kind(fmt, data) == "jpeg"
    _check_rgb(decode_compressed(fmt, bytes(data)))


@pytest.mark.parametrize("fmt", ["png", "bgr8; png compressed bgr8", "rgb8; png compressed bgr8", ""])
def test_png_format_strings(rgb: np.ndarray, fmt: str) -> None:
    _, data = encode_compressed(rgb, "png")
    np.testing.assert_array_equal(decode_compressed(fmt, array.array("B", bytes(data))), rgb)


def test_grey_and_16bit_png_become_rgb() -> None:
    grey = np.arange(H * W, dtype=np.uint16).reshape(H, W) % 256
    ok, png8 = cv2.imencode(".png", grey.astype(np.uint8))
    assert ok
    out = decode_compressed("mono8; png compressed mono8", png8)
    _check_rgb(out)
    np.testing.assert_array_equal(out[..., 1], grey)
    ok, png16 = cv2.imencode(".png", (grey * 257).astype(np.uint16))
    assert ok
    np.testing.assert_array_equal(decode_compressed("png", png16)[..., 0], grey)


@pytest.mark.parametrize("kind", ["jpeg", "png"])
def test_truncated_compressed_data_is_refused(rgb: np.ndarray, kind: str) -> None:
    fmt, data = encode_compressed(rgb, kind)
    with pytest.raises(ImageError, match="truncated|corrupt") as err:
        decode_compressed(fmt, data[: data.size // 2], where="/cam/c")
    assert "/cam/c" in str(err.value)


def test_garbage_and_empty_compressed_data_are_refused() -> None:
    with pytest.raises(ImageError, match="cannot be decoded"):
        decode_compressed("png", b"\x89PNG\r\n\x1a\n" + b"garbage" * 20, where="v")
    with pytest.raises(ImageError, match="no data"):
        decode_compressed("jpeg", b"", where="v")
    with pytest.raises(ImageError, match="neither JPEG nor PNG"):
        decode_compressed("", b"garbage", where="v")


@pytest.mark.parametrize("fmt,msg", [("16UC1; compressedDepth png", "compressed depth"),
                                     ("h264", "unsupported CompressedImage format 'h264'")])
def test_unsupported_compressed_formats(fmt: str, msg: str) -> None:
    with pytest.raises(ImageError, match=msg):
        decode_compressed(fmt, b"\x00" * 10, where="v")


# ----------------------------------------------------------------------------- encoding errors
def test_encode_refuses_bad_images() -> None:
    with pytest.raises(ImageError, match=r"expected a \(H, W, 3\) uint8 RGB array, got float64"):
        encode_image(np.zeros((4, 4, 3)))
    with pytest.raises(ImageError, match="got uint8 array of shape"):
        encode_compressed(np.zeros((4, 4), np.uint8))
    with pytest.raises(ImageError, match="zero size"):
        encode_image(np.zeros((0, 4, 3), np.uint8))
    with pytest.raises(ImageError, match="unsupported image encoding 'yuv422'"):
        encode_image(np.zeros((4, 4, 3), np.uint8), "yuv422")
    with pytest.raises(ImageError, match="unsupported compressed format 'tiff'"):
        encode_compressed(np.zeros((4, 4, 3), np.uint8), "tiff")
    with pytest.raises(ImageError, match="quality must be an integer in 1..100"):
        encode_compressed(np.zeros((4, 4, 3), np.uint8), "jpeg", quality=0)


def test_encode_accepts_non_contiguous_input(rgb: np.ndarray) -> None:
    flipped = rgb[:, ::-1]
    f = encode_image(flipped, "rgb8")
    np.testing.assert_array_equal(decode_image("rgb8", H, W, W * 3, f["data"]), flipped)


# ----------------------------------------------------------------------------- messages
def test_msg_to_rgb_on_rosbags_messages(rgb: np.ndarray) -> None:
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    hdr = ts.types["std_msgs/msg/Header"](stamp=ts.types["builtin_interfaces/msg/Time"](sec=1, nanosec=2),
                                          frame_id="world")
    f = encode_image(rgb, "bgra8")
    raw = ts.types["sensor_msgs/msg/Image"](header=hdr, **f)
    # through CDR and back, as read from a bag
    raw = ts.deserialize_cdr(ts.serialize_cdr(raw, "sensor_msgs/msg/Image"), "sensor_msgs/msg/Image")
    np.testing.assert_array_equal(msg_to_rgb(raw), rgb)
    fmt, data = encode_compressed(rgb, "png")
    comp = ts.types["sensor_msgs/msg/CompressedImage"](header=hdr, format=fmt, data=data)
    np.testing.assert_array_equal(msg_to_rgb(comp), rgb)
    with pytest.raises(ImageError, match="Header is not an Image or CompressedImage"):
        msg_to_rgb(hdr, where="/viewsel/task_done")


def test_msg_to_rgb_on_rclpy_messages(rgb: np.ndarray) -> None:
    sensor_msgs = pytest.importorskip("sensor_msgs.msg")
    f = encode_image(rgb, "mono8")
    msg = sensor_msgs.Image(height=H, width=W, encoding="mono8", is_bigendian=0, step=f["step"],
                            data=f["data"].tobytes())
    assert isinstance(msg.data, array.array)
    np.testing.assert_array_equal(msg_to_rgb(msg), _grey3(rgb))
    fmt, data = encode_compressed(rgb, "png")
    comp = sensor_msgs.CompressedImage(format=fmt, data=data.tobytes())
    np.testing.assert_array_equal(msg_to_rgb(comp), rgb)
