"""package.xml declares a rosdep key for every module the package imports; requirements/robot.txt
gives the pip-only ones floors and pins nothing that apt provides.

The imports are read from the source with ``ast`` (every ``import`` and ``from ... import``, at module
level and inside functions, guarded or not): the installed code (``viewsel_ros/`` and ``launch/``)
needs an ``exec_depend`` (or ``depend``), the tests (``test/``) any declared dependency, ``setup.py``
a build one. A third-party import maps to its rosdep key through :data:`IMPORT_KEYS`; any other import
that is not in the standard library (``sys.stdlib_module_names``) nor the package itself is a ROS
package, and its key is its own name (``rclpy``, ``std_msgs``, ``launch_ros``, ...).
"""

from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "viewsel_ros"

#: Import name -> rosdep key, for every import whose key is not its own name. A dotted name (a
#: namespace package) matches that module and its submodules.
IMPORT_KEYS: dict[str, str] = {
    "numpy": "python3-numpy",
    "sklearn": "python3-sklearn",
    # threadpoolctl comes with scikit-learn (it requires it; apt python3-sklearn Depends: python3-threadpoolctl)
    "threadpoolctl": "python3-sklearn",
    "scipy": "python3-scipy",
    "cv2": "python3-opencv",
    "yaml": "python3-yaml",
    "skimage": "python3-skimage",
    "onnxruntime": "python3-onnxruntime-pip",
    "rosbags": "python3-rosbags-pip",
    # rosbags >= 0.11.9 requires backports.zstd on Python < 3.14 (its wheel metadata); viewsel_ros.io.bags
    # imports it there (compression.zstd from 3.14 on)
    "backports.zstd": "python3-rosbags-pip",
    "mujoco": "python3-mujoco-pip",
    "mcap_ros2": "mcap-ros2-support",
    "mcap": "mcap-ros2-support",  # mcap-ros2-support requires mcap
    "pytest": "python3-pytest",
    "setuptools": "python3-setuptools",
}

#: Standard-library modules newer than the oldest Python we run on (``sys.stdlib_module_names`` of an
#: older Python does not list them): name -> the first version that has it.
LATER_STDLIB: dict[str, tuple[int, int]] = {"compression": (3, 14)}

#: rosdep pip keys -> the PyPI distributions they install (rosdistro's rosdep/python.yaml).
PIP_KEYS: dict[str, tuple[str, ...]] = {
    "python3-onnxruntime-pip": ("onnxruntime",),
    "python3-rosbags-pip": ("rosbags",),
    "python3-mujoco-pip": ("mujoco",),
    "mcap-ros2-support": ("mcap-ros2-support",),
}
#: Distributions the code imports directly that a pip key's package brings as its own dependency.
PIP_EXTRAS: dict[str, str] = {"backports.zstd": "python3-rosbags-pip", "mcap": "mcap-ros2-support"}
#: What apt provides on Ubuntu 24.04: requirements/robot.txt must never pin (or name) these.
APT_PROVIDED = {"numpy", "scipy", "scikit-learn", "sklearn", "opencv-python", "opencv-python-headless",
                "opencv-contrib-python", "opencv-contrib-python-headless", "pyyaml", "scikit-image"}

EXEC_TAGS = ("depend", "exec_depend")
BUILD_TAGS = ("depend", "build_depend", "buildtool_depend")
ALL_TAGS = ("depend", "exec_depend", "build_depend", "buildtool_depend", "build_export_depend", "test_depend")


@dataclass(frozen=True)
class Import:
    module: str  # dotted, absolute
    path: Path
    line: int
    names: tuple[str, ...] = ()  # `from module import a, b`: a, b (each may be a submodule)

    def where(self, root: Path) -> str:
        return f"{self.path.relative_to(root)}:{self.line}"


def imports_of(path: Path) -> list[Import]:
    """Every absolute import in ``path`` (module level and inside functions, guarded or not)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    found: list[Import] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [Import(alias.name, path, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append(Import(node.module, path, node.lineno, tuple(alias.name for alias in node.names)))
    return found


def declared(package_xml: Path) -> dict[str, set[str]]:
    """package.xml's dependencies: tag -> rosdep keys."""
    root = ET.parse(package_xml).getroot()
    deps: dict[str, set[str]] = {tag: set() for tag in ALL_TAGS}
    for tag in ALL_TAGS:
        deps[tag] = {(el.text or "").strip() for el in root.findall(tag)}
    return deps


def is_stdlib(module: str) -> bool:
    top = module.split(".")[0]
    return top in sys.stdlib_module_names or top in LATER_STDLIB


def rosdep_key(module: str, table: dict[str, str]) -> tuple[str, str | None]:
    """(the table entry that matched or the top-level name, the rosdep key)."""
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        name = ".".join(parts[:n])
        if name in table:
            return name, table[name]
    if any(name.startswith(parts[0] + ".") for name in table):
        return parts[0], None  # e.g. `import backports` alone: only its submodules are known
    return parts[0], parts[0]


def local_modules(*dirs: Path) -> set[str]:
    """Top-level names that are this repository's own code (the package, test helpers, benchmarks)."""
    names = {PACKAGE}
    for d in dirs:
        names |= {p.stem for p in d.glob("*.py")}
    return names


def check(package_xml: Path, *, root: Path = REPO, table: dict[str, str] | None = None) -> list[str]:
    """Every missing declaration (and stale table entry), one line each; empty when all is declared."""
    table = IMPORT_KEYS if table is None else table
    deps = declared(package_xml)
    any_dep = set().union(*deps.values())
    scopes = [  # (files, the tags that cover them, who, the tag to add)
        (sorted((root / PACKAGE).rglob("*.py")) + sorted((root / "launch").glob("*.py")), EXEC_TAGS,
         "the installed code imports", "exec_depend"),
        (sorted((root / "test").rglob("*.py")), ALL_TAGS, "the tests import", "test_depend"),
        ([root / "setup.py"], BUILD_TAGS, "setup.py imports", "buildtool_depend"),
    ]
    local = local_modules(root / "test", root / "bench")
    problems: list[str] = []
    used: set[str] = set()
    for files, tags, who, tag in scopes:
        allowed = set().union(*(deps[t] for t in tags))
        for imp in (i for f in files if f.is_file() for i in imports_of(f)):
            top = imp.module.split(".")[0]
            if is_stdlib(imp.module) or top in local:
                continue
            entry, key = rosdep_key(imp.module, table)
            if key is None:  # `from backports import zstd`: the imported names are the modules
                resolved = [(f"{imp.module}.{name}", *rosdep_key(f"{imp.module}.{name}", table))
                            for name in imp.names]
            else:
                resolved = [(imp.module, entry, key)]
            for module, entry, key in resolved:
                used.add(entry)
                if key is None or key in allowed:
                    continue
                elsewhere = " (it declares that key as another kind of dependency)" if key in any_dep else ""
                hint = "" if entry in table else (f"; if '{key}' is not the rosdep key of {entry}, map {entry} to "
                                                  f"its key in IMPORT_KEYS of test/test_package_deps.py")
                problems.append(f"{imp.where(root)}: {who} {module}: package.xml has no <{tag}>{key}</{tag}>"
                                f"{elsewhere} (fix: add it{hint})")
    for name in sorted(set(table) - used):
        problems.append(f"IMPORT_KEYS maps {name!r}, which no module imports (fix: remove the entry from "
                        f"test/test_package_deps.py, or correct the import name)")
    return problems


def test_every_import_has_a_declared_rosdep_key():
    problems = check(REPO / "package.xml")
    assert not problems, "\n".join(problems)


def test_ros_packages_map_to_themselves_and_stdlib_needs_nothing():
    assert rosdep_key("std_msgs.msg", IMPORT_KEYS) == ("std_msgs", "std_msgs")
    assert rosdep_key("launch_ros.actions", IMPORT_KEYS) == ("launch_ros", "launch_ros")
    assert rosdep_key("cv2", IMPORT_KEYS) == ("cv2", "python3-opencv")
    assert rosdep_key("backports.zstd", IMPORT_KEYS) == ("backports.zstd", "python3-rosbags-pip")
    assert rosdep_key("backports", IMPORT_KEYS) == ("backports", None)
    assert is_stdlib("xml.etree.ElementTree") and is_stdlib("compression.zstd") and not is_stdlib("numpy")


def _write_package(tmp_path: Path, drop: str = "", move_to_test: str = "") -> Path:
    text = (REPO / "package.xml").read_text(encoding="utf-8")
    if drop:
        text, n = re.subn(rf"\s*<exec_depend[^>]*>{re.escape(drop)}</exec_depend>", "", text)
        assert n == 1, drop
    if move_to_test:
        text, n = re.subn(rf"<exec_depend>{re.escape(move_to_test)}</exec_depend>",
                          f"<test_depend>{move_to_test}</test_depend>", text)
        assert n == 1, move_to_test
    path = tmp_path / "package.xml"
    path.write_text(text, encoding="utf-8")
    return path


def test_a_missing_dependency_is_named_with_the_importing_module(tmp_path):
    problems = check(_write_package(tmp_path, drop="python3-opencv"))
    assert problems and all(re.search(r" imports? cv2: ", p) and "python3-opencv" in p for p in problems), problems
    line = next(p for p in problems if p.startswith("viewsel_ros/io/images.py:"))
    assert line.endswith(": the installed code imports cv2: package.xml has no "
                         "<exec_depend>python3-opencv</exec_depend> (fix: add it)"), line
    assert any(p.startswith("test/") and "<test_depend>python3-opencv</test_depend>" in p for p in problems)
    # a ROS message package maps to itself; a namespace package's module is named in full
    problems = check(_write_package(tmp_path, drop="rcl_interfaces"))
    assert any(p.startswith("viewsel_ros/nodes/ros.py:") and "imports rcl_interfaces.msg: " in p
               and "<exec_depend>rcl_interfaces</exec_depend>" in p and "IMPORT_KEYS" in p for p in problems), problems
    problems = check(_write_package(tmp_path, drop="python3-rosbags-pip"))
    assert any(p.startswith("viewsel_ros/io/bags/storage.py:") and "imports backports.zstd: " in p
               for p in problems), problems


def test_a_test_only_declaration_does_not_cover_the_installed_code(tmp_path):
    problems = check(_write_package(tmp_path, move_to_test="python3-skimage"))
    assert any(p.startswith("viewsel_ros/sim/textures.py:") and "imports skimage" in p
               and "it declares that key as another kind of dependency" in p for p in problems), problems
    assert not any(p.startswith("test/") for p in problems), "the tests may use a test_depend"


def test_a_table_entry_for_an_unknown_import_is_named():
    problems = check(REPO / "package.xml", table={**IMPORT_KEYS, "no_such_module": "python3-no-such-pip"})
    assert problems == ["IMPORT_KEYS maps 'no_such_module', which no module imports (fix: remove the entry "
                        "from test/test_package_deps.py, or correct the import name)"]


def test_an_undeclared_import_in_new_code_is_found(tmp_path):
    """A copy of the tree with one new module that imports an undeclared ROS package."""
    for name in ("package.xml", "setup.py"):
        (tmp_path / name).write_text((REPO / name).read_text(encoding="utf-8"), encoding="utf-8")
    for d in (PACKAGE, "launch", "test"):
        (tmp_path / d).mkdir()
    (tmp_path / PACKAGE / "managed.py").write_text("def f():\n    from tf2_msgs.msg import TFMessage\n")
    (tmp_path / "test" / "test_x.py").write_text("import numpy\nimport rigs\n")
    (tmp_path / "test" / "rigs.py").write_text("")
    problems = check(tmp_path / "package.xml", root=tmp_path,
                     table={k: v for k, v in IMPORT_KEYS.items() if k in ("numpy", "setuptools")})
    assert problems == [
        "viewsel_ros/managed.py:2: the installed code imports tf2_msgs.msg: package.xml has no "
        "<exec_depend>tf2_msgs</exec_depend> (fix: add it; if 'tf2_msgs' is not the rosdep key of "
        "tf2_msgs, map tf2_msgs to its key in IMPORT_KEYS of test/test_package_deps.py)"]


# ---- requirements/robot.txt: the pip-only dependencies' floors ----------------------------------------

_REQ = re.compile(r"^(?P<name>[A-Za-z0-9][A-Za-z0-9._-]*)\s*(?P<spec>[^;]*?)\s*(;\s*(?P<marker>.+))?$")


def robot_requirements(path: Path) -> list[tuple[str, str, str]]:
    """(normalised name, version specifier, marker) per requirement line."""
    out = []
    for raw in path.read_text(encoding="utf-8").splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = _REQ.match(line)
        assert m, f"{path.name}: cannot read {raw!r}"
        out.append((re.sub(r"[-_.]+", "-", m["name"]).lower(), m["spec"].replace(" ", ""), m["marker"] or ""))
    return out


def _version(text: str) -> tuple[int, ...]:
    return tuple(int(re.match(r"\d+", part)[0]) for part in text.split(".") if re.match(r"\d+", part))


def test_robot_requirements_are_floors_of_exactly_the_pip_keys():
    reqs = robot_requirements(REPO / "requirements" / "robot.txt")
    names = [name for name, _, _ in reqs]
    assert len(names) == len(set(names)), names
    assert not set(names) & {re.sub(r"[-_.]+", "-", n) for n in APT_PROVIDED}, \
        f"robot.txt must not name what apt provides: {sorted(set(names) & APT_PROVIDED)}"
    for name, spec, _ in reqs:
        assert re.fullmatch(r">=[0-9][0-9a-z.]*", spec), f"robot.txt: {name}{spec} must be a floor (>=X) only"
    pip_keys = {k for k in set().union(*declared(REPO / "package.xml").values())
                if k.endswith("-pip") or k in PIP_KEYS}
    unknown = pip_keys - set(PIP_KEYS)
    assert not unknown, f"pip keys without a PyPI distribution in PIP_KEYS: {sorted(unknown)}"
    wanted = {d for k in pip_keys for d in PIP_KEYS[k]} | {re.sub(r"[-_.]+", "-", d).lower()
                                                          for d, k in PIP_EXTRAS.items() if k in pip_keys}
    assert set(names) == wanted, f"robot.txt names {sorted(names)}, the pip keys need {sorted(wanted)}"


def test_this_environment_satisfies_the_robot_floors():
    """The suite runs (make test, make test-noble) on versions at or above every floor."""
    for name, spec, marker in robot_requirements(REPO / "requirements" / "robot.txt"):
        if "python_version" in marker:
            bound = re.search(r'python_version\s*<\s*"(\d+)\.(\d+)"', marker)
            assert bound, f"robot.txt: unsupported marker {marker!r}"
            if sys.version_info[:2] >= (int(bound[1]), int(bound[2])):
                continue
        installed = metadata.version(name)
        assert _version(installed) >= _version(spec[2:]), f"{name} {installed} is below robot.txt's floor {spec}"


def test_no_robot_floor_needs_a_newer_numpy_than_this_environment():
    """No robot.txt distribution (as installed here) requires a newer numpy than this environment has:
    the check that matters in .venv-noble (Noble's numpy 1.26.4), read from the installed metadata."""
    have = _version(metadata.version("numpy"))
    checked = 0
    for dist, _, _ in robot_requirements(REPO / "requirements" / "robot.txt"):
        for req in metadata.requires(dist) or []:
            m = _REQ.match(req)
            if not m or m["name"].lower() != "numpy" or "extra ==" in (m["marker"] or ""):
                continue
            checked += 1
            for floor in re.findall(r">=?\s*([0-9][0-9.]*)", m["spec"]):
                assert have >= _version(floor), f"{dist} requires numpy{m['spec']}, this environment has {have}"
    assert checked, "no robot.txt distribution declares numpy: the check read nothing"
