"""The verifier's latency accounting and what issue 13 removed from a verification: per-stage timings
that add up, waiting that ends when the image arrived, read-only images that go through the CNN once,
the warm-up, the thread count. Real bundle (trained from a drawn-rig bag), real backbone, real rclpy
nodes over DDS (test/rigs.py). No speed figure is asserted: only how the time is accounted."""

from __future__ import annotations

import asyncio
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter

from viewsel_ros.bundle import Bundle, load_model
from viewsel_ros.cli.main import main as cli_main
from viewsel_ros.nodes.verifier import VerifierNode
from viewsel_ros.runtime.model import STAGES, default_threads
from viewsel_ros.runtime.verify import verify
from viewsel_ros.sim.drawn.rig import DrawnRig, default_views, write_drawn_bag

sys.path.insert(0, str(Path(__file__).resolve().parent))
from rigs import Executive, FixedRigCamera, MovingCamera, RosHarness, Scene, values  # noqa: E402

VIEWS = default_views(n_rings=1, per_ring=4, generic=True)  # 5 views
NODE_STAGES = ("hops", "decode", *STAGES, "publish")
#: the values are formatted with 1 (latency, wait) and 2 (stages) decimals
ROUNDING_MS = 0.05 + 0.005 * len(NODE_STAGES)


@pytest.fixture(scope="module")
def active_bundle(tmp_path_factory) -> Path:
    """A 5-view bundle in mode active, budget 1: two images per verification unless OCV = IOV."""
    base = tmp_path_factory.mktemp("latency")
    config, _ = write_drawn_bag(base / "bag", trials=24, seed=3, views=VIEWS)
    config.save(base / "views.yaml")
    assert cli_main(["train", str(base / "bag"), "--views", str(base / "views.yaml"), "--out", str(base / "model"),
                     "--folds", "3", "--repeats", "1", "--no-cache"]) == 0
    d = base / "active"
    shutil.copytree(base / "model", d)
    m = yaml.safe_load((d / "manifest.yaml").read_text())
    m["selection"].update(mode="active", fallback_budget=1)
    (d / "manifest.yaml").write_text(yaml.safe_dump(m, sort_keys=False))
    assert load_model(d).iov
    return d


def _scene(seed: int) -> dict[str, np.ndarray]:
    return DrawnRig(VIEWS, occlusion_rate=0.25, seed=seed).trial()[1]


def _check_accounting(v: dict[str, str]) -> float:
    """The invariants of one verdict's timing values; returns the processing (latency - wait, ms)."""
    latency, wait = float(v["latency_ms"]), float(v["wait_ms"])
    stages = {k: float(v[f"stage_{k}_ms"]) for k in NODE_STAGES}
    assert all(ms >= 0.0 for ms in stages.values()), stages
    assert 0.0 <= wait <= latency, (wait, latency)
    # the stages are disjoint intervals of the processing: they cannot add up to more than it
    processing = latency - wait
    assert sum(stages.values()) <= processing + ROUNDING_MS, (stages, processing)
    assert stages["features"] > 0.0 and int(v["cnn_images"]) >= 1
    return processing


def _world(h: RosHarness, bundle: Path, images: dict[str, np.ndarray], rig: str, **rig_kw):
    views = Bundle.load(bundle).views
    overrides = {"model_dir": str(bundle), "image_timeout_s": 2.0, "pose_timeout_s": 5.0}
    if rig == "moving":
        overrides["camera_topic"] = "camera/image"
    verifier = h.own(VerifierNode(context=h.context,
                                  parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()]))
    scene = Scene(images)
    if rig == "moving":
        cam = MovingCamera(views, scene, context=h.context, **rig_kw)
        pubs = [cam.pub]
    else:
        cam = FixedRigCamera(views, scene, context=h.context, **rig_kw)
        pubs = list(cam.pubs.values())
    ex = Executive(context=h.context)
    h.spin(verifier)
    h.spin(cam, ex)
    ex.wait_connected(cameras=pubs)
    return verifier, ex


def test_fixed_rig_timings_add_up_and_waiting_ends_at_the_arrival(active_bundle):
    with RosHarness() as h:
        verifier, ex = _world(h, active_bundle, _scene(1), "fixed", rate_hz=10.0)
        for i in range(4):
            ex.trigger(f"f{i}")
            status = ex.wait_verdict(f"f{i}", 15.0)
            assert status.level in (DiagnosticStatus.OK, DiagnosticStatus.ERROR), status.message
            v = values(status)
            _check_accounting(v)
            used = [u for u in v["views_used"].split(",") if u]
            images = len(set(used) | {v["iov"]})
            # one CNN pass per image: the IOV's serves its novelty, the ranking and (OCV = IOV) the verdict
            assert int(v["cnn_images"]) == images
            # the diagnostics' last latency is the published one (measured just before publishing)
            assert verifier.stats["last_latency_ms"] == pytest.approx(float(v["latency_ms"]), abs=0.06)
        assert not h.errors, "\n".join(h.errors)


def test_moving_camera_motion_is_waiting_and_the_ocv_pose_still_goes_out(active_bundle):
    motion = 0.3
    with RosHarness() as h:
        verifier, ex = _world(h, active_bundle, _scene(2), "moving", rate_hz=30.0, motion_s=motion)
        for i in range(3):
            n_poses = len(ex.ocv_poses)
            ex.trigger(f"m{i}")
            status = ex.wait_verdict(f"m{i}", 20.0)
            assert status.level in (DiagnosticStatus.OK, DiagnosticStatus.ERROR), status.message
            v = values(status)
            _check_accounting(v)
            moves = len({u for u in v["views_used"].split(",") if u} | {v["iov"]})
            # every move (and the camera's next frame) is waiting for the world, not processing
            assert float(v["wait_ms"]) >= 1000 * motion * moves - 1.0, (v["wait_ms"], moves)
            # the OCV's pose is announced (now while the camera moves to it), once per OCV candidate
            assert ex.wait_for(lambda: len(ex.ocv_poses) == n_poses + 1, 2.0)
            want = verifier.model.pose(v["ocv"]).position
            got = ex.ocv_poses[-1].pose.position
            assert np.allclose((got.x, got.y, got.z), want)
        assert not h.errors, "\n".join(h.errors)


def test_read_only_images_go_through_the_cnn_once_with_the_same_verdict(active_bundle):
    model = load_model(active_bundle)
    images = _scene(3)

    def run(read_only: bool):
        async def acquire(view: str) -> np.ndarray:
            img = images[view].copy()
            img.flags.writeable = not read_only
            return img

        before = model.extractor.forward_images_
        verdict = asyncio.run(verify(model, acquire, trial="t", mode="active"))
        return verdict, model.extractor.forward_images_ - before

    (a, cnn_a), (b, cnn_b) = run(False), run(True)
    taken = len(set(a.views_used) | {a.iov})
    assert cnn_a == cnn_b == taken
    assert (a.outcome, a.iov, a.ocv, a.ranking, a.raw_confidence) == (b.outcome, b.iov, b.ocv, b.ranking,
                                                                        b.raw_confidence)
    assert set(b.stages_ms) == set(STAGES) and b.stages_ms["features"] > 0
    assert all(f"stage_{k}_ms" in b.values() for k in STAGES)
    # a writable array refilled in place is still seen as another image (the checksum path)
    view = model.views[0]
    img = images[view].copy()
    first = model.features(view, img).copy()
    img[...] = images[model.views[1]] if images[model.views[1]].shape == img.shape else 255 - img
    assert not np.array_equal(model.features(view, img), first)


def test_warm_up_leaves_no_trace(active_bundle):
    warmed, cold = load_model(active_bundle), load_model(active_bundle)
    warmed.warm_up()
    assert warmed.extractor.forward_images_ == 0 and all(t == 0.0 for t in warmed.timings.values())
    images = _scene(4)
    for view in warmed.views:
        assert warmed.classify(view, images[view]) == cold.classify(view, images[view])
    assert warmed.rank_views(images[warmed.iov]) == cold.rank_views(images[cold.iov])


def test_default_threads_are_the_cores_this_process_may_use():
    assert default_threads() == len(os.sched_getaffinity(0))
    code = ("import os; os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]}); "
            "from viewsel_ros.runtime.model import default_threads; print(default_threads())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         cwd=Path(__file__).resolve().parents[1])
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "1"
