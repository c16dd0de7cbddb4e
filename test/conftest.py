"""Test-wide isolation: every test process talks DDS on localhost only, on its own domain."""

from __future__ import annotations

import os
from pathlib import Path

# Before anything imports rclpy: keep DDS traffic on this machine and away from other runs.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 90))
os.environ.setdefault("OMP_NUM_THREADS", "2")

import pytest  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.skip(f"{SHARED} is absent (a fresh clone without ../shared)")
    return SHARED


@pytest.fixture(scope="session")
def gl() -> None:
    """Skip when MuJoCo cannot create an offscreen (EGL) context on this machine."""
    from viewsel_ros.sim import scene as mr

    if mr.mujoco is None:
        pytest.skip(f"MuJoCo cannot be imported ({mr.MUJOCO_IMPORT_ERROR})")
    try:
        m = mr.mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
        mr.mujoco.Renderer(m, 8, 8).close()
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"MuJoCo cannot render offscreen here ({exc}); needs EGL (libegl1) or MUJOCO_GL=osmesa")


#: training trials of the shared live-test bundle (:func:`sim_bundle`)
SIM_BUNDLE_TRIALS = 60


@pytest.fixture(scope="session")
def sim_bundle(tmp_path_factory, gl) -> Path:
    """The live tests' bundle (test_sim_rig, test_executive), trained once per session by `viewsel train`
    from a generated insertion bag: 6 views (the close ring and the generic view), 60 trials, seed 5,
    2 x 5-fold nested CV; the rigs' live trials use other seeds."""
    from viewsel_ros.bundle import Bundle
    from viewsel_ros.cli.main import main as cli_main
    from viewsel_ros.sim.generate import generate
    from viewsel_ros.sim.scenes import make_scene

    base = tmp_path_factory.mktemp("sim_bundle")
    with make_scene("insertion") as scene:
        views = [v for v in scene.views if v.ring == "close" or v.generic]
    bag = generate("insertion", SIM_BUNDLE_TRIALS, base / "bag", seed=5, scene_options={"views": views})
    assert cli_main(["train", str(bag.bag), "--views", str(bag.views_file), "--out", str(base / "model"),
                     "--folds", "5", "--repeats", "2", "--cache", str(base / "cache")]) == 0
    bundle = Bundle.load(base / "model")
    assert [v.name for v in bundle.views.views] == [v.name for v in views]
    assert bundle.selection.get("iov"), "the bundle has an IOV (active selection)"
    return base / "model"
