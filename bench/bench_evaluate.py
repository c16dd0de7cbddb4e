"""Wall time of `viewsel evaluate` on 20 views × 40 trials of 640×480 images (10×10 CV).

Goal (issue 2, static selection: per-view CV + nested static estimate, `--static-only`): < 60 s with
a cold feature cache, < 5 s for the second run (warm cache; issue 13: it decodes no image, the cache
being keyed by the messages' bytes). Goal (issue 3): the nested active
evaluation on the same data < 60 s with a warm cache (the default `evaluate`, static + active).
Also compares pooled and pyramid features on the same paired splits.

    .venv/bin/python bench/bench_evaluate.py [--trials 40] [--keep DIR] [--image-format rgb8|jpeg]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2

from viewsel_ros.io.bags import ContractWriter
from viewsel_ros.sim.drawn.rig import DrawnRig, default_views, views_config


def make_bag(path: Path, trials: int, seed: int = 0, image_format: str = "rgb8") -> Path:
    views = default_views(n_rings=4, per_ring=5, generic=False)  # 20 views
    rig = DrawnRig(views, seed=seed)
    config = views_config(views)
    labels = ["success", "failure"] * (trials // 2)
    with ContractWriter(path / "bag", config, image_format=image_format) as w:
        for i, label in enumerate(labels):
            _, images = rig.trial(label)
            big = {k: cv2.resize(v, (640, 480), interpolation=cv2.INTER_LINEAR) for k, v in images.items()}
            w.write_trial(f"t{i:03d}", big, label)
    config.save(path / "views.yaml")
    return path


#: the data set line `viewsel` prints: "(efficientnet_lite0: 4.6 s, 0 images through the CNN, 0 decoded)"
LOAD_LINE = re.compile(r"\((?:[\w.-]+: )?([\d.]+) s, (\d+) images through the CNN(?:, (\d+) decoded)?\)")
RUNS: list[dict] = []


def run(cmd: list[str], env: dict, name: str = "", cwd: Path | None = None) -> float:
    """Wall time of one command; also keeps its CPU time, load step, CNN images, decodes and the load."""
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=cwd)
    dt = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        sys.exit(proc.stderr)
    m = LOAD_LINE.search(proc.stderr)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    RUNS.append({"run": name, "wall_s": dt, "cpu_s": cpu,
                 "load_step_s": float(m.group(1)) if m else None, "cnn": int(m.group(2)) if m else None,
                 "decoded": int(m.group(3)) if m and m.group(3) else None, "loadavg_1min": load})
    return dt


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--keep", type=Path, default=None)
    ap.add_argument("--image-format", default="rgb8", help="rgb8 (default) or jpeg: how the bag stores the images")
    ap.add_argument("--against", type=Path, default=None, metavar="DIR",
                    help="also time warm runs of another tree's viewsel_ros (DIR holds the package, e.g. "
                         "`git archive HEAD viewsel_ros | tar -x -C DIR`), alternating with this one, paired")
    ap.add_argument("--pairs", type=int, default=3, help="alternating warm pairs with --against (default 3)")
    args = ap.parse_args()
    base = args.keep or Path(tempfile.mkdtemp(prefix="viewsel-bench-"))
    base.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    make_bag(base, args.trials, image_format=args.image_format)
    print(f"bag: 20 views × {args.trials} trials of 640×480 {args.image_format} written in "
          f"{time.perf_counter() - t0:.1f} s")
    exe = str(Path(sys.executable).with_name("viewsel"))
    env = dict(os.environ)
    common = [str(base / "bag"), "--views", str(base / "views.yaml"), "--cache", str(base / "cache")]
    cold = run([exe, "evaluate", *common, "--static-only", "--report", str(base / "r1.json")], env, "cold")
    warm = run([exe, "evaluate", *common, "--static-only", "--report", str(base / "r2.json")], env, "warm")
    full = run([exe, "evaluate", *common, "--report", str(base / "r4.json")], env, "active, warm")
    timing = json.loads((base / "r4.json").read_text())["timing"]
    print(f"evaluate --static-only (pooled, 10×10 CV + nested static), cold cache: {cold:.1f} s  (goal < 60 s)")
    print(f"evaluate --static-only, second run with warm cache:                 {warm:.1f} s  (goal < 5 s)")
    print(f"evaluate (static + nested active + fallback), warm cache:           {full:.1f} s  "
          f"(active part {timing['cv_s'] - timing['static_cv_s']:.1f} s; goal < 60 s)")
    both = run([exe, "evaluate", *common, "--static-only", "--features", "pooled,pyramid",
                "--report", str(base / "r3.json")], env, "pooled,pyramid")
    rep = json.loads((base / "r3.json").read_text())
    print(f"evaluate --features pooled,pyramid (warm cache): {both:.1f} s")
    print("feature comparison, 10 repeats × 10-fold CV on the same (paired) splits:")
    for c in rep["ablation"]["columns"]:
        print(f"  {c['name']:<28} best view {c['best_view']['view']} {100 * c['best_view']['accuracy']:.1f} %  "
              f"static (nested) {100 * c['static']['accuracy']:.1f} %  mean view {100 * c['mean_view']:.1f} %")
    if args.against is not None:
        mine = str(Path(__file__).resolve().parents[1])
        trees = {"against": (str(args.against.resolve()), base / "cache_against"), "this tree": (mine, base / "cache")}
        code = "import sys; from viewsel_ros.cli.main import main; sys.exit(main())"
        for i in range(-1, args.pairs):  # -1: fill the other tree's cache (its own key format)
            for name, (tree, cache) in trees.items():
                if i < 0 and name == "this tree":
                    continue
                cmd = [sys.executable, "-c", code, "evaluate", str(base / "bag"), "--views", str(base / "views.yaml"),
                       "--cache", str(cache), "--static-only", "--report", str(base / "ab.json")]
                # cwd = the bench directory: `python -c` puts the cwd first on sys.path, before PYTHONPATH
                run(cmd, dict(env, PYTHONPATH=tree), f"{name} {'cold' if i < 0 else 'warm'}", cwd=base)
    print("per run: wall, CPU (user + sys of the process), the data set step (bag -> features), images "
          "through the CNN, images decoded, 1-min load average before it (2 cores):")
    for r in RUNS:
        print(f"  {r['run']:<14} wall {r['wall_s']:5.1f} s  cpu {r['cpu_s']:5.1f} s  data set {r['load_step_s']} s  "
              f"cnn {r['cnn']}  decoded {r['decoded']}  load {r['loadavg_1min']:.2f}")
    print(f"(files in {base})")


if __name__ == "__main__":
    main()
