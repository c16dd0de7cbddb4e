"""Worker processes that grow the forest's views side by side (the CV loop's parallelism for forests).

Two threads kept only 1.77 of 2 cores busy on ``viewsel evaluate --detector forest`` (611 s): a
forest fit was then two thirds numpy work on small arrays, and the threads queue for the GIL between
those calls. Two processes keep 1.94-1.96 cores busy (523-535 s; 1.87-1.94 and 323-387 s since the
node SVMs are compiled), each forest taking ~3 % more CPU than alone. So :func:`viewsel_ros.evaluate.cv.run_folds` hands a forest decider's views to worker
processes instead of threads; the SVM keeps its threads (its folds are one batched solve, mostly in
the compiled SMO without the GIL).

A worker is ``python -m viewsel_ros.evaluate.forest_workers`` (this module's :func:`main`) started
with ``subprocess``: it imports this package only, never the caller's ``__main__`` (a
multiprocessing spawn or fork server re-runs a caller's unguarded script; a fork inherits the
threads of onnxruntime and DDS), and it runs the same :func:`~viewsel_ros.evaluate.deciders.forest_decider`
on the same arrays with BLAS on one thread, so every forest and every figure is the one a
serial run gives, bit for bit.

Protocol (one JSON object per line; the worker's stdout is the protocol, anything a library
prints goes to its stderr, which is the caller's):

* caller -> worker: ``{"job": DIR, "view": v}``; ``DIR`` holds ``job.json`` (the decider's spec,
  the labels, the class count), ``folds.npz`` (``tr_<f>``, ``te_<f>``) and ``X_<v>.npy`` (that
  view's (m, D) float32 maps);
* worker -> caller: ``{"tick": 1}`` after every forest (the progress bar), then ``{"done": v}``
  once ``DIR/out_<v>.npz`` is written (plain arrays, read with ``allow_pickle=False``; fitted
  forests as their :meth:`~viewsel_ros.learn.forest.DiscriminativeForest.to_arrays`), or
  ``{"error": class name, "args": [...]}`` (an error of :mod:`viewsel_ros.errors` is raised again in
  the caller with the same message; another names the worker's traceback on its stderr).

Workers live as long as the calling process (one per core used, started on first use, reused by
later evaluations, ended at exit); they end too when the caller's end of their stdin closes (the
caller died). They run in a session of their own, so a Ctrl-C reaches the caller only, which
then ends them.
"""

from __future__ import annotations

import atexit
import json
import os
import queue
import shutil
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["grow_views", "main"]

_MODULE = "viewsel_ros.evaluate.forest_workers"


class _Worker:
    def __init__(self, lines: queue.Queue) -> None:
        import viewsel_ros

        root = str(Path(viewsel_ros.__file__).resolve().parents[1])
        env = dict(os.environ)  # LD_LIBRARY_PATH and the rest kept as they are
        env["PYTHONPATH"] = os.pathsep.join([root] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
        env.setdefault("OMP_NUM_THREADS", "1")
        # -P: the working directory is not put first on sys.path (`-m` does that), so a worker imports
        # the caller's package (PYTHONPATH above), never another checkout the caller happens to run in
        self.proc = subprocess.Popen([sys.executable, "-P", "-m", _MODULE], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     env=env, start_new_session=True, text=True, bufsize=1)
        self.view: int | None = None
        threading.Thread(target=self._read, args=(lines,), daemon=True).start()

    def _read(self, lines: queue.Queue) -> None:
        """Every line the worker says, into the pool's queue ('' when it has gone)."""
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            lines.put((self, line))
        lines.put((self, ""))

    def send(self, job: Path, view: int) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps({"job": str(job), "view": int(view)}) + "\n")
        self.proc.stdin.flush()
        self.view = view

    def close(self) -> None:
        try:
            if self.proc.stdin is not None:
                self.proc.stdin.close()
            self.proc.wait(timeout=5)
        except Exception:
            self.proc.kill()
            self.proc.wait()


class _Pool:
    """The process's forest workers (see the module doc); one evaluation uses them at a time."""

    def __init__(self) -> None:
        self.workers: list[_Worker] = []
        self.lock = threading.Lock()
        self.lines: queue.Queue = queue.Queue()

    def get(self, n: int) -> list[_Worker]:
        self.workers = [w for w in self.workers if w.proc.poll() is None]
        while len(self.workers) < n:
            self.workers.append(_Worker(self.lines))
        return self.workers[:n]

    def drop(self, worker: _Worker) -> None:
        worker.proc.kill()
        worker.proc.wait()
        if worker in self.workers:
            self.workers.remove(worker)

    def close(self) -> None:
        for w in self.workers:
            w.close()
        self.workers = []


_POOL = _Pool()
atexit.register(_POOL.close)


def grow_views(view: Callable[[int], np.ndarray], n: int, labels: np.ndarray, y_idx: np.ndarray, n_classes: int,
               folds: Sequence[tuple[np.ndarray, np.ndarray]], spec: Mapping[str, Any], jobs: int,
               tick: Callable[[], None] | None, done: Callable[[int], None]) -> list[tuple[list, list, dict]]:
    """Every view's ``forest_decider(**spec)`` outputs, grown in ``jobs`` worker processes.

    Args:
        view: view index -> its (m, D) float32 maps (``run_folds``' own, so a memory map is read one
            view at a time); n: views.
        labels, y_idx, n_classes, folds: as :func:`viewsel_ros.evaluate.cv.run_folds` passes them.
        spec: the decider's keyword arguments (``forest_decider(...).spec``).
        jobs: worker processes (>= 2).
        tick: called after every forest (in this thread).
        done: called with a view's index when it is finished.

    Returns:
        Per view ``(preds, decisions, extra)``, exactly what the decider returns in this process.
    """
    with _POOL.lock:
        job = Path(tempfile.mkdtemp(prefix="viewsel-forest-"))
        try:
            (job / "job.json").write_text(json.dumps({"spec": dict(spec), "labels": [str(s) for s in labels],
                                                      "y_idx": [int(i) for i in y_idx], "k": int(n_classes)}))
            arrays = {}
            for f, (tr, te) in enumerate(folds):
                arrays[f"tr_{f}"], arrays[f"te_{f}"] = np.asarray(tr, np.int64), np.asarray(te, np.int64)
            np.savez(job / "folds.npz", **arrays)
            return _run(job, view, n, len(folds), jobs, tick, done)
        finally:
            shutil.rmtree(job, ignore_errors=True)


def _run(job: Path, view: Callable[[int], np.ndarray], n: int, n_folds: int, jobs: int, tick: Callable[[], None] | None,
         done: Callable[[int], None]) -> list[tuple[list, list, dict]]:
    out: list[Any] = [None] * n
    todo = list(range(n))
    busy: set[_Worker] = set()

    def dispatch(w: _Worker) -> None:
        v = todo.pop(0)
        np.save(job / f"X_{v}.npy", view(v))
        w.send(job, v)
        busy.add(w)

    try:
        for w in _POOL.get(min(jobs, n)):
            if todo:
                dispatch(w)
        while busy:
            w, line = _POOL.lines.get()
            if w not in busy:  # a line of a worker dropped earlier
                continue
            if not line:
                code = w.proc.wait()
                busy.discard(w)
                _POOL.drop(w)
                raise RuntimeError(f"forest worker process (pid {w.proc.pid}) exited with code {code} while "
                                   f"fitting view {w.view}; its error output is above")
            msg = json.loads(line)
            if "tick" in msg:
                if tick is not None:
                    tick()
                continue
            busy.discard(w)
            if "error" in msg:
                raise _error(msg)
            v = int(msg["done"])
            out[v] = _read(job / f"out_{v}.npz", n_folds)
            (job / f"X_{v}.npy").unlink(missing_ok=True)
            done(v)
            if todo:
                dispatch(w)
    except BaseException:
        for w in list(busy):  # a view half done: its worker goes (a fresh one next time)
            _POOL.drop(w)
        raise
    return out


def _error(msg: Mapping[str, Any]) -> BaseException:
    from viewsel_ros import errors

    cls = getattr(errors, str(msg["error"]), None)
    if isinstance(cls, type) and issubclass(cls, errors.ViewselError):
        return cls(*msg["args"])
    return RuntimeError(f"a forest worker process failed: {msg['error']}: {' '.join(map(str, msg['args']))} "
                        "(its traceback is above)")


# -- the results as plain arrays (no pickle)
def _write(path: Path, result: tuple[list, list, dict]) -> None:
    preds, decs, extra = result
    d: dict[str, np.ndarray] = {"oob_filled": np.array(int(extra["oob_filled"])),
                                "heat_trials": np.asarray(sorted(extra["heat"]), dtype=np.int64)}
    for f, (p, q) in enumerate(zip(preds, decs)):
        d[f"pred_{f}"], d[f"dec_{f}"] = p, q
        d[f"oob_{f}"], d[f"proba_{f}"] = extra["oob"][f], extra["proba"][f]
    for t, (cells, proba) in extra["heat"].items():
        d[f"heat_cells_{t}"], d[f"heat_proba_{t}"] = cells, proba
    for f, est in enumerate(extra["models"]):
        d.update({f"model_{f}__{key}": v for key, v in est.to_arrays().items()})
    np.savez(path, **d)  # read only after the worker says done, so no atomic write is needed


def _read(path: Path, n_folds: int) -> tuple[list, list, dict]:
    from viewsel_ros.learn.forest import DiscriminativeForest

    with np.load(path, allow_pickle=False) as z:
        d = {key: z[key] for key in z.files}
    extra: dict[str, Any] = {"oob": [d[f"oob_{f}"] for f in range(n_folds)],
                             "proba": [d[f"proba_{f}"] for f in range(n_folds)],
                             "oob_filled": int(d["oob_filled"]),
                             "heat": {int(t): (d[f"heat_cells_{t}"], d[f"heat_proba_{t}"]) for t in d["heat_trials"]},
                             "models": []}
    for f in range(n_folds):
        prefix = f"model_{f}__"
        arrays = {key[len(prefix):]: v for key, v in d.items() if key.startswith(prefix)}
        if arrays:
            extra["models"].append(DiscriminativeForest.from_arrays(arrays))
    return [d[f"pred_{f}"] for f in range(n_folds)], [d[f"dec_{f}"] for f in range(n_folds)], extra


# -- the worker
def main() -> int:
    """A worker's loop (see the module doc): jobs from stdin, results in the job's directory."""
    from viewsel_ros.errors import ViewselError
    from viewsel_ros.evaluate.deciders import forest_decider
    from viewsel_ros.learn import one_blas_thread

    proto = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # whatever else writes to stdout goes to stderr: the protocol stays clean
    sys.stdout = sys.stderr

    def say(**msg: Any) -> None:
        proto.write(json.dumps(msg) + "\n")
        proto.flush()

    jobs: dict[str, tuple[Any, ...]] = {}
    for line in sys.stdin:
        req = json.loads(line)
        job, v = Path(req["job"]), int(req["view"])
        try:
            if str(job) not in jobs:
                meta = json.loads((job / "job.json").read_text())
                with np.load(job / "folds.npz", allow_pickle=False) as z:
                    folds = [(z[f"tr_{f}"].astype(np.intp), z[f"te_{f}"].astype(np.intp))
                             for f in range(len(z.files) // 2)]
                decide = forest_decider(meta["spec"]["settings"], all_data=meta["spec"]["all_data"],
                                        heat_trials=meta["spec"]["heat_trials"],
                                        keep_models=meta["spec"]["keep_models"], tick=lambda: say(tick=1))
                jobs = {str(job): (decide, np.asarray(meta["labels"]), np.asarray(meta["y_idx"], dtype=np.intp),
                                   int(meta["k"]), folds)}
            decide, labels, y_idx, k, folds = jobs[str(job)]
            X2 = np.load(job / f"X_{v}.npy", allow_pickle=False)
            with one_blas_thread():
                result = decide(X2, labels, y_idx, k, folds)
            _write(job / f"out_{v}.npz", result)
            say(done=v)
        except ViewselError as exc:
            say(error=type(exc).__name__, args=[exc.where, exc.problem, exc.fix])
        except Exception as exc:
            import traceback

            traceback.print_exc()
            say(error=type(exc).__name__, args=[str(exc)])
    return 0


if __name__ == "__main__":
    sys.exit(main())
