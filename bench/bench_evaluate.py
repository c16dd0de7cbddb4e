"""Wall time of `viewsel evaluate` on 20 views × 40 trials of 640×480 images (10×10 CV).

Goal (issue 2, static selection: per-view CV + nested static estimate, `--static-only`): < 60 s with
a cold feature cache, < 5 s for the second run (warm cache). Goal (issue 3): the nested active
evaluation on the same data < 60 s with a warm cache (the default `evaluate`, static + active).
Also compares pooled and pyramid features on the same paired splits.

    .venv/bin/python bench/bench_evaluate.py [--trials 40] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2

from viewsel_ros.io.bags import ContractWriter
from viewsel_ros.sim.drawn.rig import DrawnRig, default_views, views_config


def make_bag(path: Path, trials: int, seed: int = 0) -> Path:
    views = default_views(n_rings=4, per_ring=5, generic=False)  # 20 views
    rig = DrawnRig(views, seed=seed)
    config = views_config(views)
    labels = ["success", "failure"] * (trials // 2)
    with ContractWriter(path / "bag", config) as w:
        for i, label in enumerate(labels):
            _, images = rig.trial(label)
            big = {k: cv2.resize(v, (640, 480), interpolation=cv2.INTER_LINEAR) for k, v in images.items()}
            w.write_trial(f"t{i:03d}", big, label)
    config.save(path / "views.yaml")
    return path


def run(cmd: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(proc.stderr)
    return dt


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--keep", type=Path, default=None)
    args = ap.parse_args()
    base = args.keep or Path(tempfile.mkdtemp(prefix="viewsel-bench-"))
    base.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    make_bag(base, args.trials)
    print(f"bag: 20 views × {args.trials} trials of 640×480 rgb8 written in {time.perf_counter() - t0:.1f} s")
    exe = str(Path(sys.executable).with_name("viewsel"))
    env = dict(os.environ)
    common = [str(base / "bag"), "--views", str(base / "views.yaml"), "--cache", str(base / "cache")]
    cold = run([exe, "evaluate", *common, "--static-only", "--report", str(base / "r1.json")], env)
    warm = run([exe, "evaluate", *common, "--static-only", "--report", str(base / "r2.json")], env)
    full = run([exe, "evaluate", *common, "--report", str(base / "r4.json")], env)
    timing = json.loads((base / "r4.json").read_text())["timing"]
    print(f"evaluate --static-only (pooled, 10×10 CV + nested static), cold cache: {cold:.1f} s  (goal < 60 s)")
    print(f"evaluate --static-only, second run with warm cache:                 {warm:.1f} s  (goal < 5 s)")
    print(f"evaluate (static + nested active + fallback), warm cache:           {full:.1f} s  "
          f"(active part {timing['cv_s'] - timing['static_cv_s']:.1f} s; goal < 60 s)")
    both = run([exe, "evaluate", *common, "--static-only", "--features", "pooled,pyramid",
                "--report", str(base / "r3.json")], env)
    rep = json.loads((base / "r3.json").read_text())
    print(f"evaluate --features pooled,pyramid (warm cache): {both:.1f} s")
    print("feature comparison, 10 repeats × 10-fold CV on the same (paired) splits:")
    for kind, per in rep["features_compared"].items():
        s = per["svm"]
        print(f"  {kind:<8} best view {s['best_view']} {100 * s['best_view_accuracy']:.1f} %  "
              f"static (nested) {100 * s['static_accuracy']:.1f} %  mean view {100 * s['mean_view_accuracy']:.1f} %")
    print(f"(files in {base})")


if __name__ == "__main__":
    main()
