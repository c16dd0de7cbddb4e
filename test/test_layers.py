"""The package's shape: no import cycle, and no layer imports a layer above it.

The import graph is built from the source (``ast``), not by importing: every ``import`` and
``from ... import`` of a ``viewsel_ros`` module counts, at module level and inside functions alike
(a function-level import is still a dependency, only a later one). Imports under
``if TYPE_CHECKING:`` are left out: they exist for annotations only and never run.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "viewsel_ros"

#: Layers, lowest first. A module may import its own package (folder) and any lower layer.
LAYERS: list[tuple[str, ...]] = [
    ("errors",),
    ("fsutil", "progress"),
    ("contract",),        # the recording contract (views file, labels, segmentation)
    ("io", "vision"),
    ("runtime", "sim"),   # what the robot runs (numpy + onnxruntime); the simulated rig
    ("learn",),           # scikit-learn estimators; predict through runtime
    ("evaluate",),        # the CV protocol over learn
    ("bundle", "viz"),
    ("training",),        # bags -> features -> evaluation -> bundle
    ("nodes",),           # the ROS shell: one node class per file
    ("executive",),       # the optional py_trees client of the verifier (uses nodes/ros.py)
    ("cli",),             # the `viewsel` command, its summaries and the demo
]
RANK = {name: i for i, names in enumerate(LAYERS) for name in names}


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or \
        (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imports_of(path: Path, modules: set[str]) -> set[str]:
    """The package modules ``path`` imports (resolved, TYPE_CHECKING blocks excluded)."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                for sub in child.orelse:
                    visit(sub)
                continue
            if isinstance(child, ast.Import):
                found.update(a.name for a in child.names if a.name.split(".")[0] == "viewsel_ros")
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package.split(".")[: len(package.split(".")) - (child.level - 1)]
                    target = ".".join(base + ([child.module] if child.module else []))
                else:
                    target = child.module or ""
                if target.split(".")[0] != "viewsel_ros":
                    continue
                for a in child.names:
                    sub = f"{target}.{a.name}"
                    found.add(sub if sub in modules else target)
            visit(child)

    visit(ast.parse(path.read_text(encoding="utf-8"), filename=str(path)))
    return {m for m in found if m in modules and m != name}


def import_graph() -> dict[str, set[str]]:
    paths = sorted(PACKAGE.rglob("*.py"))
    modules = {module_name(p) for p in paths}
    return {module_name(p): imports_of(p, modules) for p in paths}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as ``[a, b, ..., a]``, or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def dfs(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = dfs(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            found = dfs(node)
            if found:
                return found
    return None


def layer_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def test_the_graph_sees_function_level_imports_and_skips_type_checking(tmp_path: Path) -> None:
    """The parser the rules below rely on: a lazy import counts, a TYPE_CHECKING one does not."""
    pkg = tmp_path / "viewsel_ros"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from viewsel_ros import b\n"
                              "def f():\n    from viewsel_ros.sub import c\n")
    (pkg / "b.py").write_text("from . import a\n")
    (pkg / "sub" / "c.py").write_text("from ..b import x\n")
    global PACKAGE
    saved, PACKAGE = PACKAGE, pkg
    try:
        modules = {module_name(p) for p in pkg.rglob("*.py")}
        assert imports_of(pkg / "a.py", modules) == {"viewsel_ros.sub.c"}
        assert imports_of(pkg / "b.py", modules) == {"viewsel_ros.a"}
        assert imports_of(pkg / "sub" / "c.py", modules) == {"viewsel_ros.b"}
        graph = {m: imports_of(p, modules) for p in pkg.rglob("*.py") for m in [module_name(p)]}
        assert find_cycle(graph) == ["viewsel_ros.a", "viewsel_ros.sub.c", "viewsel_ros.b", "viewsel_ros.a"]
    finally:
        PACKAGE = saved


def test_no_import_cycle() -> None:
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_every_module_belongs_to_a_layer() -> None:
    unknown = sorted({layer_of(m) for m in import_graph() if layer_of(m) and layer_of(m) not in RANK
                      and layer_of(m) != "models"})
    assert not unknown, f"modules outside every layer of LAYERS: {unknown} (add them to a layer)"


def test_lower_layers_never_import_higher_ones() -> None:
    bad = []
    for module, deps in sorted(import_graph().items()):
        here = layer_of(module)
        if here not in RANK:
            continue
        for dep in sorted(deps):
            there = layer_of(dep)
            if there != here and RANK.get(there, -1) >= RANK[here]:
                bad.append(f"{module} (layer {RANK[here]}) imports {dep} (layer {RANK.get(there)})")
    assert not bad, "layering broken:\n" + "\n".join(bad)


@pytest.mark.parametrize("layer", ["runtime", "vision", "io"])
def test_robot_side_layers_never_import_scikit_learn(layer: str) -> None:
    """Source check of the rule the subprocess test proves at run time: what the verifier loads
    (runtime, vision, io) imports no scikit-learn or scipy."""
    bad = []
    for path in sorted((PACKAGE / layer).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            bad += [f"{path.name}: {n}" for n in names if n.split(".")[0] in ("sklearn", "scipy")]
    assert not bad, bad


def test_no_private_name_is_imported_across_modules() -> None:
    """A name starting with ``_`` belongs to its module: importing it elsewhere is an API nobody declared."""
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("viewsel_ros"):
                bad += [f"{module_name(path)}: {node.module}.{a.name}" for a in node.names
                        if a.name.startswith("_") and not a.name.startswith("__")]
    assert not bad, bad
