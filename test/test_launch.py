"""The launch files (launch/*.launch.py, installed to share/viewsel_ros/launch/).

Always: each file is read with ``ast`` (``launch`` and ``launch_ros`` are not on PyPI, so they cannot
be imported here) and checked against what ``setup.py`` really installs (its ``setup()`` arguments,
captured by running it as colcon does): every ``executable=`` is an installed console script, every
parameter or launch file it names under the package's share directory is installed there, the
declared arguments are exactly the documented ones, every ``LaunchConfiguration`` it reads is declared,
every argument it passes to an included launch file is declared there, and setup.py installs it.

Where ``launch_ros`` imports (a robot with apt Jazzy sourced): each installed file (a colcon build
into a temporary directory) is loaded and its actions checked, and ``ros2 launch`` starts the verifier
from ``verifier.launch.py``, which then answers a verification over DDS.
"""

from __future__ import annotations

import ast
import importlib.util
import os
import runpy
import shutil
import signal
import subprocess
from pathlib import Path

import pytest

from test_colcon import colcon_install  # noqa: F401 - the colcon build fixture (an install tree)
from test_colcon import train_small_model, verdict_from_a_running_verifier

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "viewsel_ros"
LAUNCH = REPO / "launch"
#: The documented arguments of each launch file (issue 12 for the verifier's).
ARGUMENTS = {
    "verifier.launch.py": {"model_dir", "namespace", "params_file", "camera_topic", "use_sim_time", "autostart",
                           "log_level"},
    "sim_demo.launch.py": {"model_dir", "namespace", "scene", "seed", "autoplay", "period_s", "log_level"},
}
NODE_ACTIONS = {"Node", "LifecycleNode"}
HAVE_LAUNCH_ROS = importlib.util.find_spec("launch_ros") is not None
NO_LAUNCH_ROS = ("launch_ros is not installed (not on PyPI; it comes with apt's ros-jazzy-ros-base): "
                 "the launch files are checked statically here")


# ---- what setup.py installs ---------------------------------------------------------------------------

def setup_arguments(monkeypatch) -> dict:
    """The keyword arguments setup.py passes to ``setup()``: the file is run, with ``setup`` capturing."""
    import setuptools

    captured: dict = {}
    monkeypatch.setattr(setuptools, "setup", lambda **kwargs: captured.update(kwargs))
    monkeypatch.chdir(REPO)
    runpy.run_path(str(REPO / "setup.py"), run_name="__main__")
    assert captured, "setup.py did not call setup()"
    return captured


def installed(setup_args: dict) -> dict[str, Path]:
    """Install path (relative to the prefix, e.g. share/viewsel_ros/config/verifier.yaml) -> source file."""
    out = {}
    for dest, files in setup_args["data_files"]:
        for f in files:
            out[f"{dest}/{Path(f).name}"] = REPO / f
    return out


def console_scripts(setup_args: dict) -> set[str]:
    return {line.split("=", 1)[0].strip() for line in setup_args["entry_points"]["console_scripts"]}


# ---- what a launch file says (ast) --------------------------------------------------------------------

def _name(func: ast.expr) -> str:
    return func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else ""


def _kwarg(call: ast.Call, name: str) -> ast.expr | None:
    return next((k.value for k in call.keywords if k.arg == name), None)


class LaunchFile:
    """The facts of one launch file, read from its source."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        # module constants (PACKAGE = "viewsel_ros") and aliases of LaunchConfiguration (arg = LaunchConfiguration)
        self.constants: dict[str, str] = {}
        config_names = {"LaunchConfiguration"}
        for node in ast.walk(self.tree):
            if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
                if isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
                    self.constants[node.targets[0].id] = node.value.value
                elif isinstance(node.value, ast.Name) and node.value.id == "LaunchConfiguration":
                    config_names.add(node.targets[0].id)
        self.calls = [n for n in ast.walk(self.tree) if isinstance(n, ast.Call)]
        arguments = [c for c in self.calls if _name(c.func) == "DeclareLaunchArgument"]
        self.declared = [self.text(c.args[0] if c.args else _kwarg(c, "name")) for c in arguments]
        self.required = {n for n, c in zip(self.declared, arguments) if _kwarg(c, "default_value") is None}
        self.read = {self.text(c.args[0]) for c in self.calls if _name(c.func) in config_names and c.args}
        self.nodes = [c for c in self.calls if _name(c.func) in NODE_ACTIONS]
        self.includes = [c for c in self.calls if _name(c.func) == "IncludeLaunchDescription"]

    def text(self, node: ast.expr | None) -> str | None:
        """A string constant, or a module constant's value; None for anything computed."""
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            return node.value
        if isinstance(node, ast.Name):
            return self.constants.get(node.id)
        return None

    def share_paths(self) -> list[tuple[str, int]]:
        """Files named under the package's share directory: ``os.path.join(share, "config", "x.yaml")``
        where ``share = get_package_share_directory(PACKAGE)`` -> ("config/x.yaml", line)."""
        share_vars = {t.id for n in ast.walk(self.tree) if isinstance(n, ast.Assign)
                      and isinstance(n.value, ast.Call) and _name(n.value.func) == "get_package_share_directory"
                      and self.text(n.value.args[0]) == PACKAGE for t in n.targets if isinstance(t, ast.Name)}
        out = []
        for c in self.calls:
            if _name(c.func) == "join" and c.args and isinstance(c.args[0], ast.Name) and c.args[0].id in share_vars:
                parts = [self.text(a) for a in c.args[1:]]
                assert None not in parts, f"{self.path.name}:{c.lineno}: a computed path under share/{PACKAGE}"
                out.append(("/".join(parts), c.lineno))
        return out

    def include_arguments(self, call: ast.Call) -> tuple[str, list[str]]:
        """(the included file's share path, the argument names passed to it)."""
        source = call.args[0] if call.args else _kwarg(call, "launch_description_source")
        assert isinstance(source, ast.Call) and source.args and isinstance(source.args[0], ast.Call), \
            f"{self.path.name}:{call.lineno}: include a PythonLaunchDescriptionSource(os.path.join(share, ...))"
        join = source.args[0]
        path = "/".join(self.text(a) or "?" for a in join.args[1:])
        args = _kwarg(call, "launch_arguments")
        if isinstance(args, ast.Call) and isinstance(args.func, ast.Attribute) and args.func.attr == "items":
            args = args.func.value
        names = [self.text(k) for k in args.keys] if isinstance(args, ast.Dict) else []
        return path, names


def launch_files() -> list[Path]:
    return sorted(LAUNCH.glob("*.launch.py"))


def test_the_documented_launch_files_exist():
    assert {p.name for p in launch_files()} == set(ARGUMENTS)


def launch_file_problems(path: Path, arguments: set[str], files: dict[str, Path], scripts: set[str]) -> list[str]:
    """Everything wrong with one launch file, one line each (empty when it is right)."""
    name = path.name
    try:
        lf = LaunchFile(path)
    except SyntaxError as exc:
        return [f"{name}:{exc.lineno}: does not parse: {exc.msg}"]
    problems = []
    if not any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in lf.tree.body):
        problems.append(f"{name}: no generate_launch_description()")
    if not lf.nodes:
        problems.append(f"{name}: starts no node")
    for call in lf.nodes:
        package, exe = lf.text(_kwarg(call, "package")), lf.text(_kwarg(call, "executable"))
        if package != PACKAGE:
            problems.append(f"{name}:{call.lineno}: package={package!r}, not {PACKAGE!r}")
        if exe not in scripts:
            problems.append(f"{name}:{call.lineno}: executable={exe!r} is not a console script of setup.py "
                            f"{sorted(scripts)}")
    paths = lf.share_paths()
    for rel, line in paths:
        if f"share/{PACKAGE}/{rel}" not in files:
            problems.append(f"{name}:{line}: share/{PACKAGE}/{rel} is not installed by setup.py's data_files")
    if not any(rel.startswith("config/") and rel.endswith(".yaml") for rel, _ in paths):
        problems.append(f"{name}: names no installed parameter file (config/*.yaml)")
    declared = set(lf.declared)
    if None in lf.declared or len(lf.declared) != len(declared):
        problems.append(f"{name}: argument names must be distinct string constants: {lf.declared}")
    if declared != arguments:
        problems.append(f"{name}: declares {sorted(declared - {None})}, documented {sorted(arguments)}")
    if lf.read - declared:
        problems.append(f"{name}: reads undeclared arguments {sorted(lf.read - declared)}")
    if declared - lf.read:
        problems.append(f"{name}: declares arguments it never reads {sorted(declared - lf.read - {None})}")
    for call in lf.includes:
        included, passed = lf.include_arguments(call)
        target_path = path.parent / Path(included).name
        if not included.startswith("launch/") or not target_path.is_file():
            problems.append(f"{name}:{call.lineno}: includes {included}, not one of this package's launch files")
            continue
        target = LaunchFile(target_path)
        if set(passed) - set(target.declared):
            problems.append(f"{name}:{call.lineno}: passes {sorted(set(passed) - set(target.declared) - {None})} "
                            f"that {target_path.name} does not declare")
        if target.required - set(passed):
            problems.append(f"{name}:{call.lineno}: does not pass {sorted(target.required - set(passed))} to "
                            f"{target_path.name}, which has no default for them")
    return problems


@pytest.mark.parametrize("name", sorted(ARGUMENTS))
def test_launch_file_is_consistent_with_what_setup_installs(name, monkeypatch):
    setup_args = setup_arguments(monkeypatch)
    problems = launch_file_problems(LAUNCH / name, ARGUMENTS[name], installed(setup_args),
                                    console_scripts(setup_args))
    assert not problems, "\n".join(problems)


def test_a_broken_launch_file_is_reported(tmp_path, monkeypatch):
    setup_args = setup_arguments(monkeypatch)
    files, scripts = installed(setup_args), console_scripts(setup_args)
    good = (LAUNCH / "verifier.launch.py").read_text(encoding="utf-8")
    bad = (good.replace('executable="verifier"', 'executable="verifer"')
               .replace('"config", "verifier.yaml"', '"config", "verifier.yml"')
               .replace('ParameterValue(arg("camera_topic")', 'ParameterValue(arg("camera")'))
    assert bad.count("verifer") == 1 and "verifier.yml" in bad and 'arg("camera")' in bad
    (tmp_path / "verifier.launch.py").write_text(bad, encoding="utf-8")
    problems = launch_file_problems(tmp_path / "verifier.launch.py", ARGUMENTS["verifier.launch.py"], files, scripts)
    assert [p.split(": ", 1)[1].split(" ", 2)[:2] for p in problems] == [
        ["executable='verifer'", "is"],
        ["share/viewsel_ros/config/verifier.yml", "is"],
        ["names", "no"],
        ["reads", "undeclared"],
        ["declares", "arguments"],
    ], problems
    assert "reads undeclared arguments ['camera']" in problems[3]
    assert "declares arguments it never reads ['camera_topic']" in problems[4]
    # an include that does not pass a required argument (sim_demo without model_dir)
    demo = (LAUNCH / "sim_demo.launch.py").read_text(encoding="utf-8")
    (tmp_path / "sim_demo.launch.py").write_text(demo.replace('"model_dir": arg("model_dir"),', ""),
                                                 encoding="utf-8")
    (tmp_path / "verifier.launch.py").write_text(good, encoding="utf-8")
    problems = launch_file_problems(tmp_path / "sim_demo.launch.py", ARGUMENTS["sim_demo.launch.py"], files, scripts)
    assert len(problems) == 2 and problems[0].endswith("declares arguments it never reads ['model_dir']"), problems
    assert "does not pass ['model_dir'] to verifier.launch.py, which has no default for them" in problems[1]
    (tmp_path / "x.launch.py").write_text("def generate_launch_description(:\n", encoding="utf-8")
    assert launch_file_problems(tmp_path / "x.launch.py", set(), files, scripts)[0].startswith(
        "x.launch.py:1: does not parse")


def test_verifier_launch_is_ready_for_the_managed_node():
    """name and namespace given (LifecycleNode requires both), autostart passed as a parameter, the
    parameter file first and the arguments after it (the arguments win)."""
    lf = LaunchFile(LAUNCH / "verifier.launch.py")
    (node,) = lf.nodes
    assert _kwarg(node, "name") is not None and _kwarg(node, "namespace") is not None
    params = _kwarg(node, "parameters")
    assert isinstance(params, ast.List) and len(params.elts) == 2 and isinstance(params.elts[1], ast.Dict)
    assert {lf.text(k) for k in params.elts[1].keys} == {"model_dir", "camera_topic", "use_sim_time", "autostart"}


def test_setup_installs_every_launch_file(monkeypatch):
    files = installed(setup_arguments(monkeypatch))
    for path in launch_files():
        assert files.get(f"share/{PACKAGE}/launch/{path.name}") == path, \
            f"setup.py does not install {path.name} to share/{PACKAGE}/launch (data_files)"


# ---- with launch_ros (apt Jazzy): load the installed files, and launch the verifier -------------------

def _load(path: Path):
    spec = importlib.util.spec_from_file_location(path.name.replace(".", "_"), path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.skipif(not HAVE_LAUNCH_ROS, reason=NO_LAUNCH_ROS)
def test_installed_launch_files_load_and_their_actions(colcon_install, monkeypatch):  # noqa: F811
    from launch import LaunchContext, LaunchDescription
    from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
    from launch.utilities import perform_substitutions
    from launch_ros.actions import Node

    prefix = colcon_install / PACKAGE
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join(filter(None, [str(prefix),
                                                                          os.environ.get("AMENT_PREFIX_PATH")])))
    share = prefix / "share" / PACKAGE
    context = LaunchContext()
    for name, expected in ARGUMENTS.items():
        ld = _load(share / "launch" / name).generate_launch_description()
        assert isinstance(ld, LaunchDescription)
        args = {e.name: e for e in ld.entities if isinstance(e, DeclareLaunchArgument)}
        assert set(args) == expected
        assert args["model_dir"].default_value is None, "model_dir is required"
        nodes = [e for e in ld.entities if isinstance(e, Node)]
        includes = [e for e in ld.entities if isinstance(e, IncludeLaunchDescription)]
        if name == "verifier.launch.py":
            assert len(nodes) == 1 and not includes
            default = perform_substitutions(context, args["params_file"].default_value)
            assert Path(default) == share / "config" / "verifier.yaml" and Path(default).is_file()
        else:
            assert len(nodes) == 1 and len(includes) == 1  # sim_rig, and the verifier's launch file
            source = includes[0].launch_description_source
            assert isinstance(source.get_launch_description(context), LaunchDescription)
            assert Path(source.location) == share / "launch" / "verifier.launch.py"


@pytest.mark.skipif(not HAVE_LAUNCH_ROS or shutil.which("ros2") is None,
                    reason="needs launch_ros and the ros2 command (apt's ros-jazzy-ros-base, sourced)")
def test_ros2_launch_starts_a_verifier_that_verifies(colcon_install, tmp_path):  # noqa: F811
    config, views = train_small_model(tmp_path)
    prefix = colcon_install / PACKAGE
    site = next((prefix / "lib").glob("python3*/site-packages"))
    env = dict(os.environ, PYTHONUNBUFFERED="1",
               PYTHONPATH=os.pathsep.join(filter(None, [str(site), os.environ.get("PYTHONPATH")])),
               AMENT_PREFIX_PATH=os.pathsep.join(filter(None, [str(prefix), os.environ.get("AMENT_PREFIX_PATH")])))
    proc = subprocess.Popen(["ros2", "launch", str(prefix / "share" / PACKAGE / "launch" / "verifier.launch.py"),
                             f"model_dir:={tmp_path / 'model'}"],
                            env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        with verdict_from_a_running_verifier(config, views, "launched_1", 60.0, 30.0):
            pass
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
        assert proc.returncode == 0, out[-3000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
