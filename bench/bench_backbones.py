#!/usr/bin/env python3
"""Cost per image of ONNX backbones side by side (prints figures, asserts nothing).

Run from the repository root with the model files to compare::

    .venv/bin/python bench/bench_backbones.py [MODEL.onnx ...] [--threads 2] [--batches 1 8] [--rounds 7]

Without a path it measures the shipped ``viewsel_ros/models/efficientnet_lite0.onnx`` (and every
other ``*.onnx`` in that folder). Each file is read on its own terms: the input side from the
graph's ``image`` input, the crop from its ``preprocessing`` metadata (``short side -> R``; else
``input + 32``, TensorFlow's ``CROP_PADDING``), the outputs from the graph.

For each model and batch size it prints, per image:

* ``net``: wall time of one onnxruntime run on a ready-made float32 batch, asking for the three
  outputs the package reads (``logits``, ``pooled``, ``fmap``), through
  :meth:`viewsel_ros.vision.backbone.Backbone.run` with the package's own session options
  (``threads`` intra-op threads, 1 inter-op thread, no spinning);
* ``all``: the same session asked for every output of the graph (the pooled stage outputs too),
  to show what the extra outputs cost;
* ``cpu``: process CPU time of a ``net`` run (user + system over all threads);
* ``prep``: :meth:`Backbone.preprocess_into` of a 640x480 RGB photo into the model's input.

The models are measured in interleaved rounds (every model and batch size once per round), so a
busy spell of the shared machine hits all of them alike; the median over rounds is printed, with
the best round in brackets. The load average is printed before and after: figures taken under
load are pessimistic.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from viewsel_ros.vision.backbone import PACKAGE_MODELS_DIR, Backbone, BackboneSpec, sha256_file  # noqa: E402


def spec_of(path: Path) -> tuple[BackboneSpec, list[str]]:
    """A :class:`BackboneSpec` read from an ONNX file itself, and the names of all its outputs."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    sess = ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
    size = int(sess.get_inputs()[0].shape[2])
    outputs = {o.name: o.shape for o in sess.get_outputs()}
    match = re.search(r"short side -> (\d+)", sess.get_modelmeta().custom_metadata_map.get("preprocessing", ""))
    resize_short = int(match.group(1)) if match else size + 32
    fmap = outputs["fmap"]
    spec = BackboneSpec(
        name=path.stem, filename=path.name, sha256=sha256_file(path), input_size=size,
        resize_short=resize_short, pooled_dim=int(outputs["pooled"][1]), fmap_channels=int(fmap[1]),
        fmap_size=int(fmap[2]) if isinstance(fmap[2], int) else 0,
    )
    return spec, list(outputs)


def photo_640x480() -> np.ndarray:
    """A 640x480 RGB photograph (scikit-image's ``chelsea``, resized)."""
    import cv2
    import skimage.data

    return np.ascontiguousarray(cv2.resize(skimage.data.chelsea(), (640, 480), interpolation=cv2.INTER_AREA))


def cpu_and_wall(fn) -> tuple[float, float]:
    """(process CPU seconds, wall seconds) of one call of ``fn``."""
    t0, c0 = time.perf_counter(), os.times()
    fn()
    t1, c1 = time.perf_counter(), os.times()
    return (c1.user - c0.user) + (c1.system - c0.system), t1 - t0


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="*", type=Path,
                        help="ONNX files (default: every *.onnx in viewsel_ros/models)")
    parser.add_argument("--threads", type=int, default=2, help="onnxruntime intra-op threads (default 2)")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 8], help="batch sizes (default 1 8)")
    parser.add_argument("--rounds", type=int, default=7, help="interleaved rounds (default 7)")
    parser.add_argument("--images", type=int, default=32, help="images per measurement (default 32)")
    args = parser.parse_args(argv)
    paths = args.models or sorted(PACKAGE_MODELS_DIR.glob("*.onnx"))
    print(f"cpu count {os.cpu_count()}, onnxruntime threads {args.threads}, load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")

    import onnxruntime as ort

    photo = photo_640x480()
    rng = np.random.default_rng(0)
    models = []
    for path in paths:
        spec, outputs = spec_of(path)
        backbone = Backbone(spec, threads=args.threads, verify=False, path=path)
        # a second session with the same options as the package's, asked for every output
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = args.threads
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.log_severity_level = 3
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        every = ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
        size = spec.input_size
        batches = {b: rng.uniform(-1, 1, size=(b, 3, size, size)).astype(np.float32) for b in args.batches}
        for x in batches.values():  # warm-up
            backbone.run(x)
            every.run(None, {"image": x})
        print(f"{path}: {path.stat().st_size / 1e6:.1f} MB, sha256 {spec.sha256[:16]}..., input {size}, "
              f"crop {size}/{spec.resize_short}, outputs {', '.join(outputs)}")
        label = path.stem if all(m[0] != path.stem for m in models) else f"{path.stem} ({path.parent.name}/)"
        models.append((label, backbone, every, batches))

    wall: dict[tuple[str, int, str], list[float]] = {}
    cpu: dict[tuple[str, int], list[float]] = {}
    for _ in range(args.rounds):
        for name, backbone, every, batches in models:
            for b, x in batches.items():
                reps = max(1, args.images // b)
                c, w = cpu_and_wall(lambda: [backbone.run(x) for _ in range(reps)])
                wall.setdefault((name, b, "net"), []).append(w / (reps * b) * 1e3)
                cpu.setdefault((name, b), []).append(c / (reps * b) * 1e3)
                _, w = cpu_and_wall(lambda: [every.run(None, {"image": x}) for _ in range(reps)])
                wall.setdefault((name, b, "all"), []).append(w / (reps * b) * 1e3)
            buf = backbone.empty_batch(1)
            _, w = cpu_and_wall(lambda: [backbone.preprocess_into(photo, buf[0]) for _ in range(50)])
            wall.setdefault((name, 0, "prep"), []).append(w / 50 * 1e3)

    def fmt(values: list[float]) -> str:
        return f"{np.median(values):7.2f} ({min(values):6.2f})"

    print(f"\nms per image, median of {args.rounds} interleaved rounds (best round in brackets)")
    print(f"{'model':32s} {'batch':>5s} {'net':>16s} {'all outputs':>16s} {'cpu':>16s} {'prep 640x480':>16s}")
    for name, _, _, batches in models:
        for b in batches:
            print(f"{name:32s} {b:5d} {fmt(wall[(name, b, 'net')])} {fmt(wall[(name, b, 'all')])} "
                  f"{fmt(cpu[(name, b)])} {fmt(wall[(name, 0, 'prep')])}")
    if len(models) > 1:
        base = models[0][0]
        for name, _, _, batches in models[1:]:
            for b in batches:
                ratio = np.median(wall[(name, b, "net")]) / np.median(wall[(base, b, "net")])
                cpu_ratio = np.median(cpu[(name, b)]) / np.median(cpu[(base, b)])
                print(f"{name} / {base}, batch {b}: {ratio:.2f}x net wall time, {cpu_ratio:.2f}x CPU time per image")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
