"""Trigger-to-verdict latency of the verifier node, minus the waiting for the world, as a ratio of
backbone forward passes measured in the same run; its per-stage breakdown; and the rclpy Image →
numpy conversion.

Goals (issue 13): processing (latency − waiting) p50 ≤ 1.25 × (2 backbone forward passes) for an
active verification (IOV + OCV: two images), ≤ 1.1 × (1 pass) for a static one; conversion of a
640×480 rgb8 ``sensor_msgs/msg/Image`` (rclpy message, ``data`` an ``array.array``) to the RGB
array ≤ 0.5 ms.

The verifier runs as its own process (``python -m viewsel_ros.nodes.verifier``, as on a robot);
this process holds the fake rigs of ``test/rigs.py`` (a fixed rig publishing every view at 10 Hz,
or a pose server + moving camera at 30 Hz that takes ``--motion`` s per move) and a task
executive that publishes ``task_done`` and reads each verdict's values, all the verifier's own
timestamps (``time.perf_counter`` in the node):

* ``latency_ms`` — from the trigger's arrival (the middleware's reception time of the
  ``task_done``) to just before the verdict is published (the message built);
* ``wait_ms`` — waiting for the world: per view, from the request (the pose call on the moving
  camera, the start of the wait for an image on the fixed rig) to the *arrival* of the image that
  counts (the middleware's reception time); 0 for an image that was there already. The executor's
  time from that arrival to the verification resuming is not waiting: it is ``stage_hops_ms``;
* ``stage_<name>_ms`` — the processing by stage: ``hops``, ``decode`` (message → RGB), ``prepare``
  (cache key, resize to the trained size), ``features`` (crop/resize to 224, backbone, pooling),
  ``novelty``, ``rank``, ``classify``, ``conclude`` (fallback rule + calibration map), ``publish``
  (the values and message built).

"processing" = latency_ms − wait_ms; "rest" = processing − the stages. The reference forward pass
(batch 1, the same thread count as the verifier: the cores) is measured in this process twice after
every verdict, while the cameras keep publishing, so that both sides of the ratio see the same
load; its median per configuration is the denominator. Configurations: fixed rig and moving camera,
each in static mode (1 image) and active mode (IOV + OCV: 2 images).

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


class Reference:
    """The reference backbone forward pass (batch 1) in this process, with the verifier's thread count."""

    def __init__(self, model_dir: Path, image: np.ndarray) -> None:
        from viewsel_ros.runtime.model import default_threads

        self.model = load_model(model_dir, threads=default_threads())
        self.batch = self.model.backbone.empty_batch(1)
        self.model.backbone.preprocess_into(image, self.batch[0])
        self.image = image
        for _ in range(5):
            self.model.backbone.run(self.batch)

    def forward(self, n: int = 1) -> list[float]:
        out = []
        for _ in range(n):
            t = time.perf_counter()
            self.model.backbone.run(self.batch)
            out.append(1e3 * (time.perf_counter() - t))
        return out

    def classify(self, n: int = 20) -> float:
        """Median ms of one full classify() of a fresh image (a copy: the model keeps the last one's features)."""
        view = self.model.views[0]
        ts = []
        for _ in range(n):
            fresh = self.image.copy()
            t = time.perf_counter()
            self.model.classify(view, fresh)
            ts.append(1e3 * (time.perf_counter() - t))
        return statistics.median(ts)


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


STAGES = ("hops", "decode", "prepare", "features", "novelty", "rank", "classify", "conclude", "publish")


def run_config(bundle: Path, rig_kind: str, scenes: list[dict[str, np.ndarray]], trials: int,
               motion_s: float, ref: Reference) -> dict[str, list[float]]:
    from rigs import Executive, FixedRigCamera, MovingCamera, RosHarness, Scene, values

    cmd = [sys.executable, "-m", "viewsel_ros.nodes.verifier", "--ros-args", "-p", f"model_dir:={bundle}",
           "-p", "image_timeout_s:=2.0", "--log-level", "warn"]
    if rig_kind == "moving":
        cmd += ["-p", "camera_topic:=camera/image"]
    proc = subprocess.Popen(cmd, env=dict(os.environ), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    out: dict[str, list[float]] = {"latency": [], "wait": [], "processing": [], "e2e": [], "views": [],
                                   "model": [], "cnn": [], "rest": [], "forward": []}
    out.update({f"stage_{k}": [] for k in STAGES})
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
                forward = ref.forward(2)  # the reference, under the same load (cameras publishing)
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
                out["forward"] += forward
                used = v["views_used"].split(",")
                out["views"].append(len(used) + (v["iov"] not in ("", *used)))
                out["model"].append(float(v["model_ms"]))
                out["cnn"].append(float(v.get("cnn_images", "nan")))
                stages = {k: float(v.get(f"stage_{k}_ms", "nan")) for k in STAGES}
                for k, ms in stages.items():
                    out[f"stage_{k}"].append(ms)
                out["rest"].append(lat - wait - sum(stages.values()))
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
    ap.add_argument("--configs", default="fixed-static,fixed-active,moving-static,moving-active",
                    help="comma list of <fixed|moving>-<static|active>")
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.lower().split("x"))
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bench_verifier_") as tmp:
        static, active, derived = make_bundles(Path(tmp), args.model)
        rig = DrawnRig(VIEWS, occlusion_rate=0.25, seed=7)
        scenes = []
        for label in ("success", "failure", "success", "failure"):
            _, images = rig.trial(label)
            scenes.append({k: cv2.resize(v, (w, h), interpolation=cv2.INTER_LINEAR) for k, v in images.items()})
        ref = Reference(static, scenes[0][VIEWS[0].name])
        quiet0 = statistics.median(ref.forward(60))
        classify0 = ref.classify()
        results = {}
        for name in args.configs.split(","):
            kind, mode = name.split("-")
            bundle = active if mode == "active" else static
            results[f"{'fixed rig' if kind == 'fixed' else 'moving camera'}, {mode}"] = run_config(
                bundle, kind, scenes, args.trials, args.motion, ref)
        quiet1 = statistics.median(ref.forward(60))
        conv = conversion_ms()
    load1 = os.getloadavg()
    from viewsel_ros.runtime.model import default_threads

    print(f"load average (1/5/15 min) before {load0[0]:.2f}/{load0[1]:.2f}/{load0[2]:.2f}, after "
          f"{load1[0]:.2f}/{load1[1]:.2f}/{load1[2]:.2f}; {os.cpu_count()} cores, onnxruntime intra-op threads "
          f"{default_threads()}")
    print(f"backbone forward pass (batch 1, median of 60, no camera running) before/after the runs: {quiet0:.2f} / "
          f"{quiet1:.2f} ms; full classify() of one {w}x{h} image: {classify0:.2f} ms")
    if derived:
        print("note: the trained bundle has no IOV; 'active' uses it with an IOV added (2 images per verification)")
    print(f"\n{args.trials} verifications per configuration, {w}x{h} rgb8, verifier in its own process; ms")
    print(f"{'configuration':<24}{'images':>7}{'cnn':>5}{'total p50':>11}{'wait p50':>10}{'proc p50':>10}{'p90':>8}"
          f"{'fwd p50':>9}{'ratio p50':>11}{'p90':>7}{'goal':>7}{'e2e p50':>9}")
    for name, r in results.items():
        n = 2 if name.endswith("active") else 1
        fwd = pct(r["forward"], 50)
        goal = 1.25 if n == 2 else 1.1
        print(f"{name:<24}{statistics.median(r['views']):>7.0f}{statistics.median(r['cnn']):>5.0f}"
              f"{pct(r['latency'], 50):>11.1f}{pct(r['wait'], 50):>10.1f}{pct(r['processing'], 50):>10.1f}"
              f"{pct(r['processing'], 90):>8.1f}{fwd:>9.2f}"
              f"{pct(r['processing'], 50) / (n * fwd):>11.2f}{pct(r['processing'], 90) / (n * fwd):>7.2f}"
              f"{'<= ' + str(goal):>7}{pct(r['e2e'], 50):>9.1f}")
    print("images = images acquired, cnn = images through the CNN;")
    print("total = trigger arrival -> verdict published, in the node; wait = waiting for the world (request ->")
    print("arrival of the image that counts); proc = total - wait; fwd = the reference backbone pass, measured here")
    print("twice after every verdict (same load); ratio = proc / (images through the CNN x fwd): active 2 passes,")
    print("static 1; e2e = trigger published -> verdict received in this process (adds DDS transport)")
    print("\nbreakdown of proc, p50 per stage (ms; 'rest' = proc - the stages):")
    print(f"{'configuration':<24}" + "".join(f"{k:>9}" for k in (*STAGES, "rest")))
    for name, r in results.items():
        print(f"{name:<24}" + "".join(f"{pct(r[f'stage_{k}'], 50):>9.2f}" for k in STAGES)
              + f"{pct(r['rest'], 50):>9.2f}")
    print(f"\nImage -> RGB (640x480 rgb8, rclpy message, data array.array), median of 2000: "
          f"{conv['view'] * 1e3:.1f} us zero-copy view, {conv['copy'] * 1e3:.1f} us with a copy, "
          f"bgr8 {conv['bgr8'] * 1e3:.1f} us; goal <= 500 us")


if __name__ == "__main__":
    main()
