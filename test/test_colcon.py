"""The layout `ros2 run` relies on: colcon build, the ament index marker, lib/viewsel_ros/<exe>."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXECUTABLES = ["viewsel", "verifier", "collector", "replay_rig", "sim_rig"]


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
    from viewsel_ros.vision.backbone import BACKBONES, sha256_file

    site = next((colcon_install / "viewsel_ros" / "lib").glob("python3*/site-packages"))
    for spec in BACKBONES.values():  # every backbone, in both places locate_model_file looks
        for folder in (share / "models", site / "viewsel_ros" / "models"):
            assert sha256_file(folder / spec.filename) == spec.sha256, f"{folder / spec.filename}"
    for exe in EXECUTABLES:
        path = prefix / "lib" / "viewsel_ros" / exe
        assert path.is_file() and os.access(path, os.X_OK), f"{path} missing: ros2 run would not find {exe}"


def test_launch_files_are_installed(colcon_install):
    """`ros2 launch viewsel_ros <file>` finds share/viewsel_ros/launch/<file>: every launch file, as is."""
    installed = colcon_install / "viewsel_ros" / "share" / "viewsel_ros" / "launch"
    sources = sorted((REPO / "launch").glob("*.launch.py"))
    assert {p.name for p in sources} >= {"verifier.launch.py", "sim_demo.launch.py"}
    assert sorted(p.name for p in installed.glob("*.launch.py")) == [p.name for p in sources]
    for src in sources:
        assert (installed / src.name).read_bytes() == src.read_bytes(), f"{src.name} installed differs"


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


def train_small_model(tmp_path: Path):
    """A drawn 2-view bag trained into ``tmp_path / "model"`` by `viewsel train`; returns (config, views)."""
    from viewsel_ros.cli.main import main as cli_main
    from viewsel_ros.sim.drawn.rig import default_views, write_drawn_bag

    views = default_views(n_rings=1, per_ring=2, generic=False)
    config, _ = write_drawn_bag(tmp_path / "bag", trials=12, seed=5, views=views)
    config.save(tmp_path / "views.yaml")
    assert cli_main(["train", str(tmp_path / "bag"), "--views", str(tmp_path / "views.yaml"), "--out",
                     str(tmp_path / "model"), "--folds", "3", "--repeats", "1", "--cache", str(tmp_path / "c")]) == 0
    return config, views


@contextmanager
def verdict_from_a_running_verifier(config, views, trial: str, connect_timeout: float, verdict_timeout: float):
    """Drive a verifier running in another process over DDS: a fake fixed rig shows one success trial,
    an executive triggers ``trial`` and waits for its verdict (checked), then yields the executive for
    more calls; the harness must have seen no error."""
    from diagnostic_msgs.msg import DiagnosticStatus

    from rigs import Executive, FixedRigCamera, RosHarness, Scene
    from viewsel_ros.sim.drawn.rig import DrawnRig

    _, images = DrawnRig(views, occlusion_rate=0.0, seed=8).trial("success")
    with RosHarness() as h:
        cam = FixedRigCamera(config, Scene(images), context=h.context)
        ex = Executive(context=h.context)
        h.spin(cam, ex)
        ex.wait_connected(timeout=connect_timeout, cameras=list(cam.pubs.values()))
        ex.trigger(trial)
        status = ex.wait_verdict(trial, verdict_timeout)
        assert status.name == f"viewsel/{trial}"
        assert status.level in (DiagnosticStatus.OK, DiagnosticStatus.ERROR), status.message
        yield ex
        assert not h.errors


def test_installed_verifier_runs_over_dds_and_stops_on_sigint(colcon_install, tmp_path):
    """`ros2 run viewsel_ros verifier` = lib/viewsel_ros/verifier: start that file as a real process
    (from the install space, not the source tree) and drive it from this process over DDS."""
    import signal

    config, views = train_small_model(tmp_path)
    site = next((colcon_install / "viewsel_ros" / "lib").glob("python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(colcon_install / "viewsel_ros"),
               PYTHONUNBUFFERED="1")
    exe = colcon_install / "viewsel_ros" / "lib" / "viewsel_ros" / "verifier"
    share = colcon_install / "viewsel_ros" / "share" / "viewsel_ros"
    proc = subprocess.Popen([str(exe), "--ros-args", "--params-file", str(share / "config" / "verifier.yaml"),
                             "-p", f"model_dir:={tmp_path / 'model'}"],
                            env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        with verdict_from_a_running_verifier(config, views, "installed_1", 30.0, 20.0) as ex:
            reply = ex.call_verify(timeout=20.0)
            assert reply.message.split()[0] in ("success", "failure"), reply.message
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
