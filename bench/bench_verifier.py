"""Trigger-to-verdict latency of the verifier node, minus the waiting for the world, as a ratio of
two backbone forward passes measured in the same run; and the rclpy Image → numpy conversion.

Goals (issue 4): processing (latency − waiting) p50 ≤ 1.25 × (2 backbone forward passes);
conversion of a 640×480 rgb8 ``sensor_msgs/msg/Image`` (rclpy message, ``data`` an
``array.array``) to the RGB array ≤ 0.5 ms.

The verifier runs as its own process (``python -m viewsel_ros.nodes.verifier``, as on a robot);
this process holds the fake rigs of ``test/rigs.py`` (a fixed rig publishing every view at 10 Hz,
or a pose server + moving camera at 30 Hz that takes ``--motion`` s per move) and a task
executive that publishes ``task_done`` and reads each verdict's ``latency_ms`` (trigger arrival →
verdict, measured in the node) and ``wait_ms`` (time the node spent waiting for pose answers and
fresh images). "processing" = latency_ms − wait_ms: preprocessing, inference, decoding, fusion,
messages and executor overhead. Configurations: fixed rig and moving camera, each in static mode
(1 image classified) and active mode (IOV + OCV: 2 images, the case the 2-forward-pass reference
is for). Without an IOV in the trained bundle, the active bundle is the trained one with an IOV
added (its ranking is then the static one; the cost is the same: two images through the CNN).

    .venv/bin/python bench/bench_verifier.py [--trials 40] [--size 640x480] [--model DIR]
"""

from __future__ import annotations

import argparse
import array
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
# a domain of its own, away from the test suite's 10..99 (test/conftest.py): a verify call from another
# run on the same domain would be queued behind ours and spoil the figures
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import yaml  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "test"))

from viewsel_ros.bundle import Bundle, load_model  # noqa: E402
from viewsel_ros.sim.drawn.rig import DrawnRig, default_views, write_drawn_bag  # noqa: E402

VIEWS = default_views(n_rings=1, per_ring=4, generic=True)


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values, float), q)) if values else float("nan")


def make_bundles(base: Path, model: Path | None) -> tuple[Path, Path, bool]:
    """(static bundle, active bundle, whether the active one was derived by adding an IOV)."""
    from viewsel_ros.cli.main import main as cli_main

    if model is None:
        config, _ = write_drawn_bag(base / "bag", trials=30, seed=3, views=VIEWS)
        config.save(base / "views.yaml")
        model = base / "model"
        code = cli_main(["train", str(base / "bag"), "--views", str(base / "views.yaml"), "--out", str(model),
                         "--folds", "3", "--repeats", "1", "--no-cache"])
        if code != 0:
            raise SystemExit("training the benchmark bundle failed")
    # train stores the active selector in every bundle; fix each copy's mode (the verifier's default)
    static, active = base / "static", base / "active"
    shutil.copytree(model, static)
    _edit(static, lambda s: s | {"mode": "static", "fallback_budget": 1})
    shutil.copytree(model, active)
    _edit(active, lambda s: s | {"mode": "active", "fallback_budget": 1})
    return static, active, False


def _edit(bundle: Path, fn) -> None:
    m = yaml.safe_load((bundle / "manifest.yaml").read_text())
    m["selection"] = fn(dict(m["selection"]))
    (bundle / "manifest.yaml").write_text(yaml.safe_dump(m, sort_keys=False))


def forward_ms(model_dir: Path, image: np.ndarray, repeat: int = 60) -> dict[str, float]:
    """Median times (ms): one backbone forward pass (batch of 1) and one full classify()."""
    model = load_model(model_dir)
    bb = model.backbone
    batch = bb.empty_batch(1)
    bb.preprocess_into(image, batch[0])
    view = model.views[0]
    for _ in range(5):
        bb.run(batch)
        model.classify(view, image)
    fw, cl = [], []
    for _ in range(repeat):
        t = time.perf_counter()
        bb.run(batch)
        fw.append(time.perf_counter() - t)
        fresh = image.copy()  # a new image each time, as from a camera (the model keeps the last one's features)
        t = time.perf_counter()
        model.classify(view, fresh)
        cl.append(time.perf_counter() - t)
    return {"forward": 1e3 * statistics.median(fw), "classify": 1e3 * statistics.median(cl)}


def conversion_ms(repeat: int = 2000) -> dict[str, float]:
    """rclpy Image (640×480 rgb8, data an array.array) → RGB numpy array, median ms."""
    from viewsel_ros.nodes.ros import image_to_rgb, rgb_to_image

    rgb = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    msg = rgb_to_image(rgb, 0, "camera")
    assert isinstance(msg.data, array.array)
    out = {}
    for name, fn in (("view", lambda: image_to_rgb(msg)), ("copy", lambda: image_to_rgb(msg).copy())):
        fn()
        ts = []
        for _ in range(repeat):
            t = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t)
        out[name] = 1e3 * statistics.median(ts)
    assert np.array_equal(image_to_rgb(msg), rgb)
    bgr = rgb_to_image(rgb, 0, "camera", encoding="bgr8")
    ts = []
    for _ in range(200):
        t = time.perf_counter()
        image_to_rgb(bgr)
        ts.append(time.perf_counter() - t)
    out["bgr8"] = 1e3 * statistics.median(ts)
    return out


def run_config(bundle: Path, rig_kind: str, scenes: list[dict[str, np.ndarray]], trials: int,
               motion_s: float) -> dict[str, list[float]]:
    from rigs import Executive, FixedRigCamera, MovingCamera, RosHarness, Scene, values

    cmd = [sys.executable, "-m", "viewsel_ros.nodes.verifier", "--ros-args", "-p", f"model_dir:={bundle}",
           "-p", "image_timeout_s:=2.0", "--log-level", "warn"]
    if rig_kind == "moving":
        cmd += ["-p", "camera_topic:=camera/image"]
    proc = subprocess.Popen(cmd, env=dict(os.environ), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    out: dict[str, list[float]] = {"latency": [], "wait": [], "processing": [], "e2e": [], "views": [],
                                   "model": [], "cnn": [], "overhead": []}
    try:
        views = Bundle.load(bundle).views
        with RosHarness() as h:
            scene = Scene(scenes[0])
            if rig_kind == "moving":
                cam = MovingCamera(views, scene, context=h.context, rate_hz=30.0, motion_s=motion_s)
                pubs = [cam.pub]
            else:
                cam = FixedRigCamera(views, scene, context=h.context, rate_hz=10.0)
                pubs = list(cam.pubs.values())
            ex = Executive(context=h.context)
            h.spin(cam, ex)
            ex.wait_connected(timeout=60.0, cameras=pubs)
            time.sleep(0.5)
            for i in range(trials + 3):  # the first 3 warm up
                scene.show(scenes[i % len(scenes)])
                time.sleep(0.12)
                trial = f"b{i:04d}"
                t = time.perf_counter()
                ex.trigger(trial)
                status = ex.wait_verdict(trial, 30.0)
                e2e = 1e3 * (time.perf_counter() - t)
                v = values(status)
                if i < 3:
                    continue
                if status.level == status.STALE:
                    raise SystemExit(f"{rig_kind}: trial {trial} was STALE: {status.message}")
                lat, wait = float(v["latency_ms"]), float(v["wait_ms"])
                out["latency"].append(lat)
                out["wait"].append(wait)
                out["processing"].append(lat - wait)
                out["e2e"].append(e2e)
                used = v["views_used"].split(",")
                out["views"].append(len(used) + (v["iov"] not in ("", *used)))
                out["model"].append(float(v["model_ms"]))
                out["overhead"].append(lat - wait - float(v["model_ms"]))
                out["cnn"].append(float(v.get("cnn_images", "nan")))
            if h.errors:
                raise SystemExit("a spin thread died:\n" + "\n".join(h.errors))
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        if proc.returncode != 0:
            print(f"verifier exited {proc.returncode}: {err[-1500:]}", file=sys.stderr)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=40, help="verifications per configuration")
    ap.add_argument("--size", default="640x480", help="camera image size WxH (drawn images are resized)")
    ap.add_argument("--motion", type=float, default=0.2, help="seconds the fake camera takes per move")
    ap.add_argument("--model", type=Path, default=None, help="a trained bundle (default: train one)")
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.lower().split("x"))
    with tempfile.TemporaryDirectory(prefix="bench_verifier_") as tmp:
        static, active, derived = make_bundles(Path(tmp), args.model)
        rig = DrawnRig(VIEWS, occlusion_rate=0.25, seed=7)
        scenes = []
        for label in ("success", "failure", "success", "failure"):
            _, images = rig.trial(label)
            scenes.append({k: cv2.resize(v, (w, h), interpolation=cv2.INTER_LINEAR) for k, v in images.items()})
        ref0 = forward_ms(static, scenes[0][VIEWS[0].name])
        results = {}
        for name, bundle, kind in (("fixed rig, static", static, "fixed"), ("fixed rig, active", active, "fixed"),
                                   ("moving camera, static", static, "moving"),
                                   ("moving camera, active", active, "moving")):
            results[name] = run_config(bundle, kind, scenes, args.trials, args.motion)
        ref1 = forward_ms(static, scenes[0][VIEWS[0].name])
        conv = conversion_ms()
    fwd = (ref0["forward"] + ref1["forward"]) / 2
    two = 2 * fwd
    print(f"backbone forward pass (batch 1, median; before/after the runs): {ref0['forward']:.2f} / "
          f"{ref1['forward']:.2f} ms -> 2 passes = {two:.2f} ms; full classify() of one {w}x{h} image: "
          f"{(ref0['classify'] + ref1['classify']) / 2:.2f} ms")
    if derived:
        print("note: the trained bundle has no IOV; 'active' uses it with an IOV added (2 images per verification)")
    print(f"\n{args.trials} verifications per configuration, {w}x{h} rgb8, verifier in its own process; ms")
    print(f"{'configuration':<24}{'images':>7}{'cnn':>5}{'total p50':>11}{'p95':>8}{'wait p50':>10}"
          f"{'proc p50':>10}{'p95':>8}{'model p50':>11}{'rest p50':>10}{'ratio p50':>11}{'p95':>7}{'e2e p50':>9}")
    for name, r in results.items():
        print(f"{name:<24}{statistics.median(r['views']):>7.0f}{statistics.median(r['cnn']):>5.0f}"
              f"{pct(r['latency'], 50):>11.1f}{pct(r['latency'], 95):>8.1f}"
              f"{pct(r['wait'], 50):>10.1f}{pct(r['processing'], 50):>10.1f}{pct(r['processing'], 95):>8.1f}"
              f"{pct(r['model'], 50):>11.1f}{pct(r['overhead'], 50):>10.1f}"
              f"{pct(r['processing'], 50) / two:>11.2f}{pct(r['processing'], 95) / two:>7.2f}{pct(r['e2e'], 50):>9.1f}")
    print("images = images acquired, cnn = images through the CNN (the bundle's rank_views may not need the IOV's);")
    print("total = trigger arrival -> verdict in the node; wait = waiting for pose answers and fresh images;")
    print("proc = total - wait; model = time in the model (CNN, detectors); rest = proc - model (node overhead);")
    print("e2e = trigger published -> verdict received in this process (adds DDS transport)")
    print("ratio = proc / (2 forward passes); goal <= 1.25")
    print(f"\nImage -> RGB (640x480 rgb8, rclpy message, data array.array), median of 2000: "
          f"{conv['view'] * 1e3:.1f} us zero-copy view, {conv['copy'] * 1e3:.1f} us with a copy, "
          f"bgr8 {conv['bgr8'] * 1e3:.1f} us; goal <= 500 us")


if __name__ == "__main__":
    main()
