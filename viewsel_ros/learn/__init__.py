"""The learning core (scikit-learn's estimator contract) and its compiled kernels."""

from __future__ import annotations

import importlib
from types import ModuleType


def compiled(name: str, what: str) -> ModuleType:
    """The compiled extension ``viewsel_ros.learn.<name>`` (``viewsel_ros/learn/<name>.c``), or an
    ImportError that says how to build it (a source tree that was never installed)."""
    try:
        return importlib.import_module(f"viewsel_ros.learn.{name}")
    except ImportError as exc:
        raise ImportError(f"viewsel_ros.learn.{name}, {what} (viewsel_ros/learn/{name}.c), is not built ({exc}); "
                          "install the package, which compiles it: `make venv` (pip install -e .) or `colcon build`") from exc
