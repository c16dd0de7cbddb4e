#!/usr/bin/env python3
"""Throughput of the backbone and the feature extractor (prints figures, asserts nothing).

Run from the repository root::

    .venv/bin/python bench/bench_features.py [--images 160] [--threads 2]

Prints

(a) raw batched onnxruntime throughput on ready-made (N, 3, 224, 224) tensors (batch 16),
(b) end-to-end :class:`FeatureExtractor` throughput from 640x480 uint8 RGB images without a cache
    (per-trial ``extract`` calls of 20 images, and ``extract_many`` across trials), and the
    ratio (b)/(a) (goal >= 0.8),
(c) the per-image CPU cost of the steps around the CNN: preprocessing, pooling, cache keying,
    cache write and cache read, plus the warm-cache throughput,

and, for reference, the raw throughput at other batch sizes.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from viewsel_ros.vision.backbone import Backbone  # noqa: E402
from viewsel_ros.vision.features import FeatureExtractor  # noqa: E402


def make_images(n: int, seed: int = 0) -> list[np.ndarray]:
    """``n`` distinct natural-looking 640x480 RGB images (shifted/flipped scikit-image photos)."""
    import skimage.data as data

    bases = [cv2.resize(np.ascontiguousarray(getattr(data, name)()), (800, 600), interpolation=cv2.INTER_AREA)
             for name in ("chelsea", "coffee", "astronaut", "rocket")]
    rng = np.random.default_rng(seed)
    images = []
    for i in range(n):
        base = bases[i % len(bases)]
        y, x = rng.integers(0, 120), rng.integers(0, 160)
        img = base[y:y + 480, x:x + 640]
        if rng.random() < 0.5:
            img = img[:, ::-1]
        images.append(np.ascontiguousarray(img))
    return images


def timed(fn, repeat: int = 1) -> float:
    """Best wall time of ``repeat`` calls of ``fn`` in seconds."""
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def cpu_and_wall(fn) -> tuple[float, float]:
    """(process CPU seconds, wall seconds) of one call of ``fn``."""
    t0, c0 = time.perf_counter(), os.times()
    fn()
    t1, c1 = time.perf_counter(), os.times()
    return (c1.user - c0.user) + (c1.system - c0.system), t1 - t0


def main() -> int:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--images", type=int, default=80, help="images per measurement (multiple of 20)")
    parser.add_argument("--threads", type=int, default=2, help="onnxruntime intra-op threads")
    parser.add_argument("--repeat", type=int, default=6, help="repetitions, best one counts")
    args = parser.parse_args()
    n = max(20, args.images // 20 * 20)

    backbone = Backbone(threads=args.threads)
    images = make_images(n)
    trials = [images[i:i + 20] for i in range(0, n, 20)]
    print(f"cpu count {os.cpu_count()}, onnxruntime threads {args.threads}, cv2 threads {cv2.getNumThreads()}, "
          f"{n} images 640x480, backbone {backbone.spec.name}")

    # (a) and (b) are measured in interleaved rounds and the best round of each counts, so
    # that a slow spell of the (shared, 2-core) machine does not bias the ratio; the median
    # process CPU time per image is printed too, as it depends less on other load.
    rng = np.random.default_rng(0)
    tensors = {b: rng.uniform(-1, 1, size=(b, 3, 224, 224)).astype(np.float32) for b in (16, 8, 4, 1)}
    extractors = {b: FeatureExtractor(backbone, kinds=("pooled", "pyramid"), batch_size=b) for b in (16, 8)}
    pooled_only = FeatureExtractor(backbone, kinds=("pooled",), batch_size=16)
    for x in tensors.values():
        backbone.run(x)
    for fx in (*extractors.values(), pooled_only):
        fx.extract(trials[0])

    def raw_run(batch: int):
        x = tensors[batch]
        reps = max(1, n // batch)
        return lambda: [backbone.run(x) for _ in range(reps)], reps * batch

    jobs = {f"raw batch {b}": raw_run(b) for b in (16, 8, 4, 1)}
    for b, fx in extractors.items():
        jobs[f"extract per trial of 20, batch {b}"] = (lambda fx=fx: [fx.extract(t) for t in trials], n)
        jobs[f"extract_many across trials, batch {b}"] = (lambda fx=fx: fx.extract_many(iter(trials)), n)
    jobs["pooled only, per trial, batch 16"] = (lambda: [pooled_only.extract(t) for t in trials], n)
    best: dict[str, float] = {}
    cpu: dict[str, list[float]] = {}
    for _ in range(args.repeat):
        for key, (fn, count) in jobs.items():
            cpu_s, wall_s = cpu_and_wall(fn)
            best[key] = max(best.get(key, 0.0), count / wall_s)
            cpu.setdefault(key, []).append(cpu_s / count * 1e3)
    med = {key: float(np.median(v)) for key, v in cpu.items()}
    a = best["raw batch 16"]
    print(f"(a) raw onnxruntime, batch 16: {a:7.1f} images/s ({1e3 / a:.2f} ms/image wall, "
          f"{med['raw batch 16']:.2f} ms/image CPU)")
    print("    raw at other batch sizes: " + ", ".join(
        f"batch {b}: {best[f'raw batch {b}']:.1f}/s" for b in (8, 4, 1)))
    for name, rate in best.items():
        if not name.startswith("raw"):
            print(f"(b) {name:38s}: {rate:7.1f} images/s   ratio (b)/(a) = {rate / a:.3f}   "
                  f"(CPU {med[name]:.2f} ms/image, CPU ratio {med['raw batch 16'] / med[name]:.3f})")

    # (c) per-image costs around the CNN
    buf = backbone.empty_batch(16)
    reps = 400
    img = images[0]
    dt = timed(lambda: [backbone.preprocess_into(images[i % n], buf[i % 16]) for i in range(reps)], args.repeat)
    print(f"(c) preprocess 640x480 -> (3,224,224) float32: {dt / reps * 1e3:.3f} ms/image")
    side = backbone.crop_box(480, 640)[2]
    sq = img[(480 - side) // 2:(480 + side) // 2, (640 - side) // 2:(640 + side) // 2]
    dt = timed(lambda: [cv2.resize(sq, (224, 224), interpolation=cv2.INTER_AREA) for _ in range(reps)], args.repeat)
    print(f"    (for comparison: one direct cv2.INTER_AREA {side}->224: {dt / reps * 1e3:.3f} ms/image)")
    fmap = backbone.run(buf[:1])["fmap"][0]
    dest = {"pooled": np.empty((1, 1280), np.float32), "pyramid": np.empty((1, 17920), np.float32)}
    fx = FeatureExtractor(backbone)
    dt = timed(lambda: [fx._emit(fmap, dest, 0) for _ in range(reps)], args.repeat)
    print(f"(c) pooled + pyramid from fmap (numpy): {dt / reps * 1e3:.3f} ms/image")

    with tempfile.TemporaryDirectory() as tmp:
        fx = FeatureExtractor(backbone, batch_size=16, cache_dir=tmp)
        dt = timed(lambda: [fx._key(images[i % n], None) for i in range(reps)], 1)
        print(f"(c) cache key (sha256 of 640x480x3 bytes): {dt / reps * 1e3:.3f} ms/image")
        dt_cold = timed(lambda: [fx.extract(t) for t in trials], 1)
        dt_warm = timed(lambda: [fx.extract(t) for t in trials], args.repeat)
        files = [f for f in Path(tmp).rglob("*.npy") if not f.name.startswith(".")]
        size = sum(f.stat().st_size for f in files)
        print(f"(c) cold cache (CNN + write): {n / dt_cold:7.1f} images/s; warm cache: {n / dt_warm:7.1f} images/s "
              f"({dt_warm / n * 1e3:.2f} ms/image, CNN images {fx.forward_images_} of {n * (1 + args.repeat)} "
              f"requested)")
        print(f"    cache entries: {len(files)} files, {size / len(files) / 1e3:.1f} kB/image on average "
              f"-> {size / len(files) * 20000 / 1e9:.2f} GB for 20 views x 1000 trials")
    return 0


if __name__ == "__main__":
    sys.exit(main())
