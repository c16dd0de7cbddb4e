"""Speed of the MuJoCo rig: physics, rendering and writing per trial (goal: <= 2 s per trial of 20 views).

Usage::

    .venv/bin/python bench/bench_sim.py [--scene insertion|two_sided|both] [--trials 10] [--width 320 --height 240]

Prints, per scene: scene build time (model compile + textures), first render (GL context), and per
trial the physics time, the render time of all views (incl. pixel noise), JPEG encoding + bag
writing, and the total; plus the cost of one render without shadows for comparison, and whether
rendering the same state twice gives the same bytes. Timings share the machine with whatever else
runs; take the median.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from viewsel_ros.sim.scenes import make_scene  # noqa: E402


def bench_scene(name: str, trials: int, width: int, height: int) -> None:
    from viewsel_ros.io.bags import ContractWriter

    t0 = time.perf_counter()
    scene = make_scene(name, seed=0, width=width, height=height)
    build = time.perf_counter() - t0
    config = scene.views_config()
    scene.run_trial(0)
    t0 = time.perf_counter()
    scene.render(scene.views[0].pose)
    first = time.perf_counter() - t0
    phys, rend, write, total = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp, ContractWriter(Path(tmp) / "b", config, image_format="jpeg") as w:
        for i in range(trials):
            t0 = time.perf_counter()
            state = scene.run_trial(i)
            t1 = time.perf_counter()
            images = scene.render_views()
            t2 = time.perf_counter()
            w.write_trial(f"trial_{i:04d}", images, label=state.label)
            t3 = time.perf_counter()
            phys.append(state.physics_s)
            rend.append(t2 - t1)
            write.append(t3 - t2)
            total.append(t3 - t0)
    pose = scene.views[0].pose
    a = scene.render(pose, noise=False)
    b = scene.render(pose, noise=False)
    t0 = time.perf_counter()
    for _ in range(5):
        scene.render(pose, noise=False)
    one = (time.perf_counter() - t0) / 5
    shadows = scene.model.light_castshadow.copy()
    scene.model.light_castshadow[:] = 0
    t0 = time.perf_counter()
    for _ in range(5):
        scene.render(pose, noise=False)
    one_noshadow = (time.perf_counter() - t0) / 5
    scene.model.light_castshadow[:] = shadows
    scene.close()
    n = len(scene.views)
    med = statistics.median
    print(f"{name}: {n} views at {width}x{height}, {trials} trials")
    print(f"  build {build:.2f} s, first render (GL context) {first:.2f} s")
    print(f"  per trial (median): physics {med(phys) * 1000:.1f} ms, render {med(rend):.3f} s "
          f"({med(rend) / n * 1000:.0f} ms/view), jpeg+write {med(write) * 1000:.0f} ms, total {med(total):.3f} s "
          f"(min {min(total):.3f}, max {max(total):.3f})")
    print(f"  one render: {one * 1000:.0f} ms with shadows, {one_noshadow * 1000:.0f} ms without")
    print(f"  same state rendered twice gives the same bytes: {bool(np.array_equal(a, b))}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", default="both", choices=["insertion", "two_sided", "both"])
    p.add_argument("--trials", type=int, default=10)
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=240)
    args = p.parse_args()
    for name in (["insertion", "two_sided"] if args.scene == "both" else [args.scene]):
        bench_scene(name, args.trials, args.width, args.height)
    return 0


if __name__ == "__main__":
    sys.exit(main())
