"""The learning core (scikit-learn's estimator contract) and its compiled kernels."""

from __future__ import annotations

import functools
import importlib
from contextlib import AbstractContextManager
from types import ModuleType
from typing import Any

from threadpoolctl import ThreadpoolController


def compiled(name: str, what: str) -> ModuleType:
    """The compiled extension ``viewsel_ros.learn.<name>`` (``viewsel_ros/learn/<name>.c``), or an
    ImportError that says how to build it (a source tree that was never installed)."""
    try:
        return importlib.import_module(f"viewsel_ros.learn.{name}")
    except ImportError as exc:
        raise ImportError(f"viewsel_ros.learn.{name}, {what} (viewsel_ros/learn/{name}.c), is not built ({exc}); "
                          "install the package, which compiles it: `make venv` (pip install -e .) or `colcon build`") from exc


@functools.cache
def _blas_controller() -> ThreadpoolController:
    import sklearn.base  # noqa: F401  (it loads scipy.linalg, whose own BLAS is then under control too)

    return ThreadpoolController()


def one_blas_thread() -> AbstractContextManager[Any]:
    """A context in which the BLAS libraries run on one thread (threadpoolctl).

    The libraries are enumerated once per process: ``threadpool_limits`` does it on every call (~3 ms,
    about 1.5 % of a forest fit). Used wherever results must not depend on the thread count (the
    forest's Gram products) or the caller parallelises already (views in workers, folds in threads)."""
    return _blas_controller().limit(limits=1, user_api="blas")
