"""Speed of the image codecs (viewsel_ros.io.images) and of reading trials from a bag.

Run: ``.venv/bin/python bench/bench_images.py [--size 640x480] [--repeat 200]``.
Prints the median time per call of decoding a message of every encoding, from numpy data (as
rosbags gives), from ``bytes`` and from ``array.array('B')`` (as rclpy gives); compressed decoding;
rosbags CDR deserialisation + decode; and TrialReader throughput on a small MCAP bag.
"""

from __future__ import annotations

import argparse
import array
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from viewsel_ros.io.bags import ContractWriter, TrialReader, typestore  # noqa: E402
from viewsel_ros.contract import ViewsConfig  # noqa: E402
from viewsel_ros.io.images import (  # noqa: E402
    RAW_ENCODINGS,
    decode_compressed,
    decode_image,
    encode_compressed,
    encode_image,
)


def timeit(fn: Callable[[], object], repeat: int) -> float:
    """Median wall time of ``fn`` in milliseconds."""
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="640x480", help="WxH")
    ap.add_argument("--repeat", type=int, default=200)
    ap.add_argument("--trials", type=int, default=40, help="trials in the bag read benchmark")
    ap.add_argument("--views", type=int, default=4)
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.lower().split("x"))
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    print(f"image {w}x{h}, median of {args.repeat} calls (ms)")
    print(f"{'encoding':<10} {'numpy':>8} {'bytes':>8} {'array.array':>12}")
    for enc in sorted(RAW_ENCODINGS):
        f = encode_image(rgb, enc)
        row = []
        for data in (f["data"], f["data"].tobytes(), array.array("B", f["data"].tobytes())):
            row.append(timeit(lambda d=data: decode_image(enc, f["height"], f["width"], f["step"], d,
                                                           f["is_bigendian"]), args.repeat))
        print(f"{enc:<10} {row[0]:>8.3f} {row[1]:>8.3f} {row[2]:>12.3f}")
    f = encode_image(rgb, "rgb8")
    padded = np.zeros((h, f["step"] + 64), np.uint8)
    padded[:, : f["step"]] = f["data"].reshape(h, -1)
    t = timeit(lambda: decode_image("rgb8", h, w, f["step"] + 64, padded.reshape(-1)), args.repeat)
    print(f"rgb8 with row padding (step + 64): {t:.3f}")
    smooth = np.ascontiguousarray(np.broadcast_to(np.linspace(0, 255, w, dtype=np.uint8)[None, :, None], (h, w, 3)))
    for kind in ("jpeg", "png"):
        fmt, data = encode_compressed(smooth, kind)
        t = timeit(lambda fmt=fmt, data=data: decode_compressed(fmt, data), max(20, args.repeat // 4))
        print(f"{kind} decode ({data.size} bytes, gradient image): {t:.3f}")
        t = timeit(lambda kind=kind: encode_compressed(smooth, kind), max(20, args.repeat // 4))
        print(f"{kind} encode: {t:.3f}")

    ts = typestore()
    hdr = ts.types["std_msgs/msg/Header"](stamp=ts.types["builtin_interfaces/msg/Time"](sec=0, nanosec=0),
                                          frame_id="world")
    raw = bytes(ts.serialize_cdr(ts.types["sensor_msgs/msg/Image"](header=hdr, **f), "sensor_msgs/msg/Image"))

    def cdr_decode() -> np.ndarray:
        m = ts.deserialize_cdr(raw, "sensor_msgs/msg/Image")
        return decode_image(m.encoding, m.height, m.width, m.step, m.data, m.is_bigendian)

    print(f"rosbags CDR deserialise + rgb8 decode: {timeit(cdr_decode, args.repeat):.3f}")

    cfg = ViewsConfig.from_dict({"views": [{"name": f"v{i}", "topic": f"/cam{i}/image"} for i in range(args.views)]})
    with tempfile.TemporaryDirectory() as tmp:
        for fmt in ("rgb8", "jpeg"):
            path = Path(tmp) / f"bench_{fmt}"
            with ContractWriter(path, cfg, image_format=fmt) as wr:
                for i in range(args.trials):
                    wr.write_trial(f"t{i}", {n: smooth for n in cfg.names}, "success" if i % 2 else "fail")
            t = time.perf_counter()
            n = sum(1 for _ in TrialReader(path, cfg))
            dt = time.perf_counter() - t
            mb = sum(p.stat().st_size for p in path.iterdir()) / 1e6
            print(f"TrialReader {fmt}: {n} trials x {args.views} views ({mb:.0f} MB) in {dt:.2f} s = "
                  f"{n * args.views / dt:.0f} images/s")


if __name__ == "__main__":
    main()
