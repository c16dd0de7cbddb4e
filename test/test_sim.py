"""The MuJoCo rig: camera conventions, physics-derived labels, determinism, generated bags, the sample bag.

Tests that need MuJoCo skip with the reason when it cannot be imported (``pip install -r
requirements/sim.txt``) or cannot render offscreen; the sample-bag tests need neither.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from viewsel_ros.io.bags import TrialReader
from viewsel_ros.contract import Pose, ViewsConfig
from viewsel_ros.errors import BagError, ConfigError
from viewsel_ros.sim import geometry as geo
from viewsel_ros.sim import scene as mr
from viewsel_ros.sim.geometry import look_at_quaternion

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "bags" / "insertion_40"

needs_mujoco = pytest.mark.skipif(mr.mujoco is None, reason=f"MuJoCo cannot be imported ({mr.MUJOCO_IMPORT_ERROR}); "
                                  "pip install -r requirements/sim.txt")




@pytest.fixture(scope="module")
def insertion(gl):
    from viewsel_ros.sim.insertion import InsertionScene

    with InsertionScene(seed=7) as scene:
        yield scene


@pytest.fixture(scope="module")
def two_sided(gl):
    from viewsel_ros.sim.two_sided import TwoSidedScene

    with TwoSidedScene(seed=7) as scene:
        yield scene


def _geom(scene, name: str) -> int:
    return mr.mujoco.mj_name2id(scene.model, mr.mujoco.mjtObj.mjOBJ_GEOM, name)


# ===================================================================================== camera poses
def test_pose_to_mujoco_maps_forward_to_minus_z_and_up_to_plus_y() -> None:
    pose = geo.look_at_pose((0.4, -0.3, 0.5), (0.0, 0.1, 0.05))
    pos, quat = geo.pose_to_mujoco(pose)
    w, x, y, z = quat
    r = geo.quaternion_to_matrix((x, y, z, w))  # MuJoCo camera axes in the world
    forward = np.array([-0.4, 0.4, -0.45]) / np.linalg.norm([-0.4, 0.4, -0.45])
    assert np.allclose(pos, [0.4, -0.3, 0.5])
    assert np.allclose(-r[:, 2], forward, atol=1e-9)  # MuJoCo looks along -z
    assert r[2, 1] > 0 and abs(r[2, 0]) < 1e-9  # +y (image up) has a positive world z, x (right) is level
    back = geo.mujoco_to_pose(pos, quat)
    assert np.allclose(geo.quaternion_to_matrix(back.orientation), geo.quaternion_to_matrix(pose.orientation))


def test_project_follows_rep103_left_is_left_up_is_up() -> None:
    pose = geo.look_at_pose((1.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # looking along -x: camera left = world -y
    u, v, depth = geo.project(pose, (0.0, 0.0, 0.0), 320, 240)
    assert (u, v) == pytest.approx((160.0, 120.0)) and depth == pytest.approx(1.0)
    u, v, _ = geo.project(pose, (0.0, -0.1, 0.1), 320, 240)
    assert u < 160 and v < 120  # left and up in the image


def test_views_file_poses_are_valid_and_look_at_their_points_of_interest(insertion, tmp_path: Path) -> None:
    path = tmp_path / "views.yaml"
    insertion.views_config().save(path)
    cfg = ViewsConfig.load(path)
    assert len(cfg.views) == 21 and cfg.generic_views == ["view_20"] and cfg.frame_id == "world"
    assert {s.ring for s in insertion.views} == {"close", "low", "mid", "high", "generic"}
    for view, spec in zip(cfg.views, insertion.views):
        assert view.name == spec.name and view.topic == f"/viewsel/{spec.name}/image"
        assert math.isclose(sum(q * q for q in view.pose.orientation), 1.0, abs_tol=1e-6)
        assert math.dist(view.pose.position, spec.poi) == pytest.approx(spec.distance, rel=1e-6)
        u, v, depth = geo.project(view.pose, spec.poi, 320, 240)
        assert (u, v) == pytest.approx((160, 120), abs=1e-3) and depth > 0
        # the same convention as the drawn rig
        assert view.pose.orientation == pytest.approx(look_at_quaternion(view.pose.position, spec.poi))


def test_camera_from_a_views_file_pose_sees_its_target_in_the_image_centre(insertion, tmp_path: Path) -> None:
    insertion.run_trial(0, offset_mm=(0.0, 0.0), tilt_deg=0.0, n_clutter=0)
    path = tmp_path / "views.yaml"
    insertion.views_config().save(path)
    cfg = ViewsConfig.load(path)
    wrist = _geom(insertion, "wrist")
    peg = {_geom(insertion, n) for n in ("leg", "screw", "finger_a", "finger_b", "palm")} | {wrist}
    for name in ("view_00", "view_03", "view_07", "view_12", "view_16"):  # close, low, mid and high rings
        seg = insertion.render_segmentation(cfg.view(name).pose)
        centre = seg[118:123, 158:163]
        assert set(centre.ravel()) <= peg, name  # the target (on the leg or the gripper) is at the centre
        if name == "view_12":  # mid ring: the wrist is above the target, in the upper half where projected
            d = insertion.data
            u, v, _ = geo.project(cfg.view(name).pose, d.geom_xpos[wrist], 320, 240)
            assert v < 120 and seg[int(v), int(u)] == wrist, name


def test_camera_handedness_the_left_side_appears_right_from_the_front(two_sided) -> None:
    front = geo.look_at_pose((1.6, 0.0, 0.4), (0.0, 0.0, 0.25))  # looking back along -x: image left = -y
    agent = {_geom(two_sided, n) for n in ("torso", "head", "leg_a", "leg_b")}
    for side, right_half in (("left", True), ("right", False)):
        two_sided.run_trial(0, side=side, n_clutter=0)
        seg = two_sided.render_segmentation(front)
        cols = np.nonzero(np.isin(seg, list(agent)))[1]
        assert cols.size > 100
        assert bool(cols.mean() > 160) is right_half, side


def test_render_from_any_pose_and_size(insertion) -> None:
    insertion.run_trial(1)
    pose = Pose((0.05, -0.25, 0.12), look_at_quaternion((0.05, -0.25, 0.12), (0.0, 0.0, 0.05)))
    img = insertion.render(pose, width=160, height=120)
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8 and img.flags.c_contiguous
    assert img.std() > 10
    other = insertion.render(insertion.views[-1].pose, width=160, height=120, noise=False)
    assert np.abs(other.astype(int) - img).mean() > 5
    with pytest.raises(ConfigError, match="image size 5000x10 is out of range"):
        insertion.render(pose, width=5000, height=10)


def test_another_thread_can_render_the_same_scene(insertion) -> None:
    import threading

    insertion.run_trial(3, n_clutter=1)
    pose = insertion.views[2].pose
    here = insertion.render(pose, width=160, height=120, noise=False)
    out: dict[str, object] = {}

    def worker() -> None:
        try:
            out["img"] = insertion.render(pose, width=160, height=120, noise=False)
        except Exception as exc:  # noqa: BLE001 - reported below
            out["error"] = exc

    t = threading.Thread(target=worker)
    t.start()
    t.join(30)
    assert "error" not in out, out.get("error")
    assert np.array_equal(out["img"], here)
    assert np.array_equal(insertion.render(pose, width=160, height=120, noise=False), here)  # and back


def test_trial_pose_before_any_trial_is_an_error(gl) -> None:
    from viewsel_ros.sim.two_sided import TwoSidedScene

    with TwoSidedScene(seed=0) as scene:
        with pytest.raises(ConfigError, match="no trial has been run"):
            scene.render_views()


# ===================================================================================== physics labels
def test_a_seated_peg_is_labelled_success_from_the_simulation_state(insertion) -> None:
    state = insertion.run_trial(2, intent="failure", offset_mm=(0.5, -0.5), tilt_deg=0.0, n_clutter=0)
    assert state.label == "success" and state.fine_label == "success"
    assert state.depth_mm == pytest.approx(30.0, abs=1.0) and state.tilt_deg < 1.0 and abs(state.leg_gap_mm) < 1.5
    assert state.settled


def test_offsets_and_tilts_fail_for_physical_reasons(gl) -> None:
    from viewsel_ros.sim.insertion import InsertionScene

    with InsertionScene(seed=3, fine_classes=True) as scene:
        assert scene.classes == ("failure", "rim", "success", "tilted")
        rim = scene.run_trial(0, intent="success", offset_mm=(7.0, 0.0), tilt_deg=0.0, n_clutter=0)
        assert rim.fine_label == "rim" and rim.depth_mm < 1.0 and rim.leg_gap_mm > 25.0
        miss = scene.run_trial(0, offset_mm=(14.0, 8.0), tilt_deg=0.0, n_clutter=0)
        assert miss.fine_label == "failure"
        tilted = scene.run_trial(0, offset_mm=(0.0, 0.0), tilt_deg=5.5, n_clutter=0)
        assert tilted.fine_label == "tilted" and tilted.depth_mm > 27.0 and tilted.tilt_deg > 2.0
        jammed = scene.run_trial(0, offset_mm=(0.0, 0.0), tilt_deg=8.0, n_clutter=0)
        assert jammed.fine_label == "rim"
        # a small offset slides in: the servos' compliance, not the command, decides
        slid = scene.run_trial(0, offset_mm=(2.5, 0.0), tilt_deg=0.0, n_clutter=0)
        assert slid.fine_label == "success" and abs(slid.tip_mm[0]) < 2.2


def test_binary_labels_of_the_insertion_scene(insertion) -> None:
    state = insertion.run_trial(4, offset_mm=(9.0, 0.0), tilt_deg=0.0)
    assert state.label == "failure" and state.fine_label == "rim"


def test_two_sided_label_is_the_hand_handle_contact(two_sided) -> None:
    touch = two_sided.run_trial(0, intent="failure", side="right", target_offset_mm=(0.0, -6.0, 0.0), n_clutter=0)
    assert touch.label == "success" and touch.touching and touch.hand_to_handle_mm < 1.0
    hover = two_sided.run_trial(0, intent="success", side="right", target_offset_mm=(90.0, 10.0, 0.0), n_clutter=0)
    assert hover.label == "failure" and not hover.touching and hover.hand_to_handle_mm > 20.0
    assert hover.hand_mm[1] < 0  # the right side is -y


def test_bad_trial_options_name_the_problem(insertion) -> None:
    with pytest.raises(ConfigError, match="unknown intent 'maybe'"):
        insertion.run_trial(0, intent="maybe")
    with pytest.raises(ConfigError, match="seed -1 and trial index 0 must be >= 0"):
        geo.trial_rng(-1, "insertion", 0)


# ===================================================================================== determinism
def test_same_seed_same_states_and_image_bytes_and_trials_are_independent(gl) -> None:
    from viewsel_ros.sim.insertion import InsertionScene

    with InsertionScene(seed=11, width=160, height=120) as a, InsertionScene(seed=11, width=160, height=120) as b:
        sa = a.run_trial(5)
        ia = a.render_views()
        b.run_trial(4)  # another trial first: trial 5 must not depend on it
        sb = b.run_trial(5)
        ib = b.render_views()
        assert sa.to_dict() == sb.to_dict()
        assert all(np.array_equal(ia[n], ib[n]) for n in a.view_names)  # software rendering is bit-exact here
        other = a.run_trial(6)
        assert other.to_dict() != sa.to_dict()


# ===================================================================================== generator
def test_generated_bag_follows_the_contract(gl, tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from viewsel_ros.sim.generate import generate, load_truth

    calls = []
    out = tmp_path / "sim"
    result = generate("insertion", 3, out, seed=2, width=160, height=120, image_format="jpeg",
                      progress=lambda d, t, text: calls.append((d, t, text)))
    assert result.views_file == tmp_path / "sim.views.yaml" and result.truth_file == tmp_path / "sim.truth.yaml"
    assert [c[:2] for c in calls] == [(1, 3), (2, 3), (3, 3)] and calls[0][2].startswith("trial_0000 ")
    cfg = ViewsConfig.load(result.views_file)
    truth = load_truth(result.truth_file)
    assert truth["scene"] == "insertion" and truth["seed"] == 2 and len(truth["views"]) == 21
    assert [s["label"] for s in truth["trial_states"]] == list(result.labels)
    trials = list(TrialReader(out, cfg, strict=True))
    assert [t.trial_id for t in trials] == ["trial_0000", "trial_0001", "trial_0002"]
    assert [t.label for t in trials] == list(result.labels)
    assert all(img.shape == (120, 160, 3) for t in trials for img in t.images.values())
    # the plain mcap reader with the ROS 2 decoder
    (mcap_file,) = out.glob("*.mcap")
    topics: dict[str, int] = {}
    with open(mcap_file, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _schema, channel, _msg, decoded in reader.iter_decoded_messages():
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
            if channel.topic == cfg.trigger_topic:
                assert decoded.frame_id.startswith("trial_")
            elif channel.topic == cfg.outcome_topic:
                assert decoded.data in ("success", "failure")
            else:
                assert decoded.format.endswith("jpeg compressed bgr8") and decoded.header.frame_id == "world"
    assert topics == {**{t: 3 for t in cfg.topics}, cfg.trigger_topic: 3, cfg.outcome_topic: 3}
    # a trial of the bag is reproduced by the scene from the seed, the index and the recorded intent
    from viewsel_ros.sim.insertion import InsertionScene

    with InsertionScene(seed=2, width=160, height=120) as scene:
        rec = truth["trial_states"][1]
        state = scene.run_trial(1, intent=rec["intent"])
        assert state.label == rec["label"] and state.to_dict()["depth_mm"] == rec["depth_mm"]
        assert np.array_equal(scene.render_views(["view_00"])["view_00"].shape, (120, 160, 3))
    # the same arguments give the same bytes
    again = generate("insertion", 3, tmp_path / "again", seed=2, width=160, height=120, image_format="jpeg")
    assert again.labels == result.labels
    first, second = (list(TrialReader(p, cfg)) for p in (out, tmp_path / "again"))
    assert all(np.array_equal(x.images[n], y.images[n]) for x, y in zip(first, second) for n in cfg.names)
    with pytest.raises(BagError, match="exists already; the generator never overwrites"):
        generate("insertion", 1, out, seed=2)


def test_generator_rejects_bad_arguments(tmp_path: Path) -> None:
    from viewsel_ros.sim.generate import generate, sidecar_paths

    with pytest.raises(ConfigError, match="unknown scene 'kitchen'"):
        generate("kitchen", 2, tmp_path / "x")
    with pytest.raises(ConfigError, match="must be a whole number >= 1, got 0"):
        generate("insertion", 0, tmp_path / "x")
    with pytest.raises(ConfigError, match="unknown image format 'gif'"):
        generate("insertion", 1, tmp_path / "x", image_format="gif")
    views, _truth = sidecar_paths(tmp_path / "y")
    views.write_text("views: []\n")
    with pytest.raises(BagError, match=r"y\.views\.yaml: exists already"):
        generate("insertion", 1, tmp_path / "y")
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


# ===================================================================================== the sample bag
def test_the_committed_sample_bag_matches_its_views_file_and_ground_truth() -> None:
    if not SAMPLE.is_dir():
        pytest.skip(f"{SAMPLE} is absent")
    size = sum(p.stat().st_size for p in SAMPLE.parent.rglob("*") if p.is_file())
    assert size <= 10 * 1024 * 1024, f"bags/ holds {size / 1e6:.1f} MB"
    cfg = ViewsConfig.load(SAMPLE.with_name(SAMPLE.name + ".views.yaml"))
    truth = yaml.safe_load(SAMPLE.with_name(SAMPLE.name + ".truth.yaml").read_text())
    trials = list(TrialReader(SAMPLE, cfg, strict=True))
    assert len(trials) == truth["trials"] == 40
    assert [t.label for t in trials] == [s["label"] for s in truth["trial_states"]]
    counts = {c: sum(t.label == c for t in trials) for c in truth["classes"]}
    assert counts == truth["class_counts"] and min(counts.values()) >= 15
    readme = (SAMPLE.parent / "README.md").read_text()
    assert all(f"{c}: {n}" in readme for c, n in counts.items())
