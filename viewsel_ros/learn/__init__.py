"""The learning core (scikit-learn's estimator contract) and its compiled kernels."""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from contextlib import AbstractContextManager
from types import ModuleType
from typing import Any, TypeVar

import numpy as np

from threadpoolctl import ThreadpoolController

from viewsel_ros.errors import ConfigError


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


T = TypeVar("T")


def check_jobs(n_jobs: Any, where: str, fix: str) -> None:
    """The one rule for an ``n_jobs`` setting: None or an integer >= 1 (ConfigError at ``where``)."""
    if n_jobs is not None and (isinstance(n_jobs, bool) or not isinstance(n_jobs, (int, np.integer)) or n_jobs < 1):
        raise ConfigError(where, f"must be None or an integer >= 1, got {n_jobs!r}", fix)


def thread_map(fn: Callable[..., T], threads: int, *args: Iterable[Any]) -> list[T]:
    """``[fn(*a) for a in zip(*args)]``, on ``threads`` threads when that is > 1 (for work that
    releases the GIL: the compiled kernels, one-thread BLAS products). Results in order."""
    if threads <= 1:
        return [fn(*a) for a in zip(*args)]
    with ThreadPoolExecutor(max_workers=int(threads)) as pool:
        return list(pool.map(fn, *args))
