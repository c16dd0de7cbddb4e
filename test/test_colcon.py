"""The layout `ros2 run` relies on: colcon build, the ament index marker, lib/viewsel_ros/<exe>."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXECUTABLES = ["viewsel"]


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory) -> Path:
    if shutil.which("colcon", path=os.path.dirname(sys.executable)) is None and shutil.which("colcon") is None:
        pytest.fail("colcon is not installed: run `make venv` (requirements/test.txt installs colcon-core)")
    base = tmp_path_factory.mktemp("colcon")
    cmd = [sys.executable, "-m", "colcon", "--log-base", str(base / "log"), "build", "--paths", str(REPO),
           "--build-base", str(base / "build"), "--install-base", str(base / "install")]
    proc = subprocess.run(cmd, cwd=base, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return base / "install"


def test_ament_index_finds_package_and_executables(colcon_install, monkeypatch):
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    monkeypatch.setenv("AMENT_PREFIX_PATH", str(colcon_install / "viewsel_ros"))
    prefix = Path(get_package_prefix("viewsel_ros"))
    assert prefix == colcon_install / "viewsel_ros"
    share = Path(get_package_share_directory("viewsel_ros"))
    assert (share / "package.xml").is_file()
    assert (share / "config" / "views.example.yaml").is_file()
    assert list((share / "models").glob("*.onnx")), "the backbone must be installed as a data file"
    for exe in EXECUTABLES:
        path = prefix / "lib" / "viewsel_ros" / exe
        assert path.is_file() and os.access(path, os.X_OK), f"{path} missing: ros2 run would not find {exe}"


def test_installed_executable_runs_from_install_space(colcon_install, tmp_path):
    site = next((colcon_install / "viewsel_ros" / "lib").glob("python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(colcon_install / "viewsel_ros"))
    exe = colcon_install / "viewsel_ros" / "lib" / "viewsel_ros" / "viewsel"
    proc = subprocess.run([str(exe), "inspect", str(tmp_path / "no_such_bag")], capture_output=True, text=True,
                          env=env, timeout=120)
    assert proc.returncode == 2
    assert "no_such_bag" in proc.stderr and "error" in proc.stderr
    # the module that ran is the installed copy, not the source tree
    probe = subprocess.run([sys.executable, "-c", "import viewsel_ros; print(viewsel_ros.__file__)"],
                           capture_output=True, text=True, env=env, cwd=tmp_path, timeout=60)
    assert str(site) in probe.stdout, probe.stdout + probe.stderr
