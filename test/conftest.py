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
