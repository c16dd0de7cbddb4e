"""The cross-validation protocol: R x k stratified splits shared by every view, detector and
method (paired comparison), and every view's out-of-fold predictions on them (paper section IV).

Every trial is predicted once per repeat by a detector trained on the other folds
(:func:`cross_val_view_predictions`). A view's ``accuracy`` is the fraction of its R x m
out-of-fold predictions that are correct (= the mean over repeats of the repeat accuracy, each
trial counted once per repeat); its ``std`` is the sample std (ddof=1) of the R repeat accuracies
(0 for R = 1). The nested estimates built on these are in :mod:`viewsel_ros.evaluate.static` and
:mod:`viewsel_ros.evaluate.active`; the detectors' fold functions in :mod:`viewsel_ros.evaluate.deciders`.
"""

from __future__ import annotations

import os
import zlib
from concurrent.futures import ThreadPoolExecutor, as_completed
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from sklearn.model_selection import RepeatedStratifiedKFold

from viewsel_ros.errors import ConfigError, DataError
from viewsel_ros.learn import check_jobs, one_blas_thread
from viewsel_ros.progress import Progress
from viewsel_ros.evaluate.deciders import (
    detector_tag,
    fold_decider,
)

__all__ = [
    "Ticker",
    "ViewPredictions",
    "assemble",
    "check_features",
    "cross_val_view_predictions",
    "encode_labels",
    "inner_seed_base",
    "inner_splits",
    "make_splits",
    "mean_std",
    "repeat_structure",
    "resolve_jobs",
    "run_folds",
    "view_scores",
]

Splits = Sequence[tuple[np.ndarray, np.ndarray]]


def encode_labels(y: Any, where: str = "labels") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Labels as str, sorted classes and class indices."""
    labels = np.asarray(y)
    if labels.ndim != 1:
        raise DataError(where, f"labels must be 1-D, got shape {labels.shape}", "pass one class name per trial")
    labels = labels.astype(str)
    classes, y_idx = np.unique(labels, return_inverse=True)
    return labels, classes, y_idx.astype(np.intp)


def make_splits(y: Any, folds: int = 10, repeats: int = 10, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Repeated stratified k-fold splits, identical for every view and method.

    Args:
        y: (m,) class names.
        folds: k (>= 2); every class needs at least k trials.
        repeats: R (>= 1).
        seed: random seed of the shuffles.

    Returns:
        R * k ``(train_idx, test_idx)`` pairs, repeat by repeat; within a repeat the test parts
        partition the trials.

    Raises:
        ConfigError: folds < 2 or repeats < 1.
        DataError: fewer than 2 classes, or a class with fewer trials than folds.
    """
    if isinstance(folds, bool) or not isinstance(folds, (int, np.integer)) or folds < 2:
        raise ConfigError("--folds", f"must be an integer >= 2, got {folds!r}", "use e.g. --folds 10")
    if isinstance(repeats, bool) or not isinstance(repeats, (int, np.integer)) or repeats < 1:
        raise ConfigError("--repeats", f"must be an integer >= 1, got {repeats!r}", "use e.g. --repeats 10")
    labels, classes, y_idx = encode_labels(y)
    if classes.size < 2:
        found = classes.tolist()
        raise DataError("labels", f"{labels.size} trials but only {len(found)} class {found}; "
                        "telling outcomes apart needs at least 2 classes",
                        "record trials of the other outcome(s) too")
    counts = np.bincount(y_idx)
    smallest = int(counts.min())
    if smallest < folds:
        few = ", ".join(f"class {str(classes[c])!r} has {counts[c]} trial{'s' if counts[c] != 1 else ''}"
                        for c in np.flatnonzero(counts < folds))
        fix = (f"use --folds {smallest} (the largest valid), or record more trials" if smallest >= 2 else
               "record at least 2 trials of every class (then --folds 2 works)")
        raise DataError("labels", f"{few}: fewer than the {folds} folds (every fold must test every class)", fix)
    rskf = RepeatedStratifiedKFold(n_splits=int(folds), n_repeats=int(repeats), random_state=int(seed))
    return [(tr.astype(np.intp), te.astype(np.intp)) for tr, te in rskf.split(np.zeros((labels.size, 1)), y_idx)]


def repeat_structure(splits: Splits, m: int) -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray, np.ndarray]:
    """Validate splits; return them as intp arrays, the repeat of each split and each repeat's fold count.

    Consecutive splits form a repeat once their test parts cover every trial exactly once.
    """
    where = "splits"
    out, rep_of = [], []
    covered = np.zeros(m, dtype=np.int64)
    r = 0
    fold_counts = []
    k = 0
    for f, (tr, te) in enumerate(splits):
        tr = np.asarray(tr, dtype=np.intp).ravel()
        te = np.asarray(te, dtype=np.intp).ravel()
        if tr.size == 0 or te.size == 0:
            raise DataError(where, f"split {f} has an empty training or test part", "build splits with make_splits")
        if min(tr.min(), te.min()) < 0 or max(tr.max(), te.max()) >= m:
            raise DataError(where, f"split {f} indexes trials outside 0..{m - 1}", "build splits with make_splits")
        if np.intersect1d(tr, te).size:
            raise DataError(where, f"split {f} tests trials it also trains on", "build splits with make_splits")
        covered[te] += 1
        if covered.max() > 1:
            raise DataError(where, f"split {f} tests a trial twice within repeat {r}",
                            "pass splits whose test parts partition the trials, repeat by repeat")
        out.append((tr, te))
        rep_of.append(r)
        k += 1
        if covered.min() == 1:
            covered[:] = 0
            fold_counts.append(k)
            r, k = r + 1, 0
    if not out:
        raise DataError(where, "no splits given", "build splits with make_splits")
    if k:
        raise DataError(where, f"the last {k} split(s) do not test every trial once",
                        "pass whole repeats (every trial tested once per repeat)")
    return out, np.asarray(rep_of, dtype=np.intp), np.asarray(fold_counts, dtype=np.intp)


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True)
class ViewPredictions:
    """Out-of-fold predictions of every view, every trial, every repeat (a first-class result).

    Attributes:
        classes: sorted class names.
        y_idx: (m,) true class index of each trial.
        pred: (R, m, n_views) predicted class index of trial i by view v in repeat r.
        decision: (R, m, n_views, n_outputs) out-of-fold decision values (margins), or ``None``
            for a detector without ``decision_function``.
        fold: (R, m) index (into the splits) of the fold that tested trial i in repeat r.
        fold_repeat: (F,) repeat of each split.
    """

    classes: tuple[str, ...]
    y_idx: np.ndarray
    pred: np.ndarray
    decision: np.ndarray | None
    fold: np.ndarray
    fold_repeat: np.ndarray

    @property
    def correct(self) -> np.ndarray:
        """(R, m, n_views) bool: was view v right about trial i in repeat r."""
        return self.pred == self.y_idx[None, :, None]

    def repeat_accuracy(self) -> np.ndarray:
        """(R, n_views) accuracy of each view in each repeat."""
        return self.correct.sum(axis=1) / self.y_idx.size

    def fold_accuracy(self) -> np.ndarray:
        """(F, n_views) accuracy of each view on each split's test part."""
        c = self.correct
        out = np.empty((self.fold_repeat.size, c.shape[2]))
        for f, r in enumerate(self.fold_repeat):
            out[f] = c[r, self.fold[r] == f].mean(axis=0)
        return out


def mean_std(counts: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Accuracy and its std across repeats from correct counts (R, ...) out of m per repeat.

    Mean: all correct / (R m). Std: sample std (ddof=1) of the R repeat accuracies, 0 for R = 1.
    Computed from integer counts, so equal counts give exactly equal figures.
    """
    counts = np.asarray(counts, dtype=np.float64)
    R = counts.shape[0]
    mean = counts.sum(axis=0) / (R * m)
    std = counts.std(axis=0, ddof=1) / m if R > 1 else np.zeros_like(mean)
    return mean, std


def view_scores(vp: ViewPredictions) -> tuple[np.ndarray, np.ndarray]:
    """Each view's CV accuracy (all out-of-fold predictions) and std across repeats (ddof=1)."""
    return mean_std(vp.correct.sum(axis=1), vp.y_idx.size)



class Ticker:
    """Thread-safe progress over ``total`` forest fits (they take ~1 s each)."""

    def __init__(self, total: int, progress: Progress | None, tag: str) -> None:
        import threading

        self.total, self.progress, self.tag, self.done = total, progress, tag, 0
        self._lock = threading.Lock()

    def __call__(self) -> None:
        with self._lock:
            self.done += 1
            done = self.done
        if self.progress is not None:
            self.progress(done, self.total, f"{self.tag}: {done}/{self.total} forests")


def check_features(X: Any, m: int | None = None, views: Sequence[str] | None = None) -> np.ndarray:
    where = "features"
    try:
        A = np.asarray(X)
    except (TypeError, ValueError):
        raise DataError(where, "features are not an array", "pass float32 features shaped (trials, views, D)") from None
    if A.ndim != 3 or A.dtype.kind not in "fiu":
        raise DataError(where, f"features must be a numeric array shaped (trials, views, D), got {A.dtype} {A.shape}",
                        "stack the per-view features into one (m, n, D) array")
    if m is not None and A.shape[0] != m:
        raise DataError(where, f"{A.shape[0]} trials of features but {m} labels", "pass one label per trial")
    if views is not None and A.shape[1] != len(views):
        raise DataError(where, f"{A.shape[1]} views of features but {len(views)} view names",
                        "pass one name per view, in feature order")
    if A.shape[2] == 0:
        raise DataError(where, "features have 0 dimensions", "extract features first")
    bad = ~np.isfinite(A).all(axis=2)
    if bad.any():
        t, v = (int(i) for i in np.argwhere(bad)[0])
        name = views[v] if views is not None else f"view {v}"
        raise DataError(where, f"trial {t}, {name}: features contain NaN or infinity",
                        "re-extract that trial's features or drop the trial")
    return A


def resolve_jobs(n_jobs: int | None) -> int:
    check_jobs(n_jobs, "n_jobs", "use None (auto) or 1")
    if n_jobs is None:
        return max(1, min(2, os.cpu_count() or 1))
    return int(n_jobs)


def run_folds(X: np.ndarray, labels: np.ndarray, y_idx: np.ndarray, n_classes: int,
         fold_list: list[tuple[np.ndarray, np.ndarray]], decider: Callable, names: Sequence[str],
         progress: Progress | None, tag: str, n_jobs: int | None) -> tuple[list, list | None, list]:
    """Predictions (and decisions) of every view on every fold: ``[view][fold] -> (n_test, ...)``,
    and per view what else the decider returned (the forest's out-of-bag outputs; else None).

    Views run in ``n_jobs`` threads (numpy releases the GIL in its loops and matrix products), or
    for the forest's decider (``detector="forest"``) in ``n_jobs`` worker processes
    (:mod:`viewsel_ros.evaluate.forest_workers`), always with BLAS limited to one thread, so results
    do not depend on ``n_jobs``.
    """
    n = X.shape[1]
    jobs = resolve_jobs(n_jobs)

    # the forest reads float32 maps (and copies float64 ones): no 8-byte copy of a 62720-d map
    dtype = np.float32 if getattr(decider, "float32", False) else np.float64

    def view(v: int) -> np.ndarray:
        return np.ascontiguousarray(X[:, v, :], dtype=dtype)

    def one(v: int) -> tuple[Any, ...]:
        return decider(view(v), labels, y_idx, n_classes, fold_list)

    out: list[Any] = [None] * n
    spec = getattr(decider, "spec", None)
    if spec is not None and jobs > 1 and n > 1:
        # the forest: views in worker processes (threads queue for the GIL between its small numpy calls)
        from viewsel_ros.evaluate.forest_workers import grow_views

        finished = 0

        def done(v: int) -> None:
            nonlocal finished
            finished += 1
            if progress is not None:
                progress(finished, n, f"{tag}: {names[v]}")

        out = grow_views(view, n, labels, y_idx, n_classes, fold_list, spec, jobs, getattr(decider, "tick", None), done)
        return [o[0] for o in out], [o[1] for o in out], [o[2] for o in out]
    with one_blas_thread():
        if jobs == 1 or n == 1:
            for v in range(n):
                out[v] = one(v)
                if progress is not None:
                    progress(v + 1, n, f"{tag}: {names[v]}")
        else:
            with ThreadPoolExecutor(max_workers=min(jobs, n)) as pool:
                futures = {pool.submit(one, v): v for v in range(n)}
                for done, fut in enumerate(as_completed(futures), start=1):
                    out[futures[fut]] = fut.result()
                    if progress is not None:
                        progress(done, n, f"{tag}: {names[futures[fut]]}")
    preds = [o[0] for o in out]
    decs = None if any(o[1] is None for o in out) else [o[1] for o in out]
    return preds, decs, [o[2] if len(o) > 2 else None for o in out]


def assemble(classes: np.ndarray, y_idx: np.ndarray, outer: list[tuple[np.ndarray, np.ndarray]],
              rep_of: np.ndarray, preds: list, decs: list | None) -> ViewPredictions:
    R = int(rep_of.max()) + 1
    m, n = y_idx.size, len(preds)
    pred = np.empty((R, m, n), dtype=np.int16)
    fold = np.empty((R, m), dtype=np.intp)
    n_out = None if decs is None else decs[0][0].shape[1]
    dec = None if decs is None else np.empty((R, m, n, n_out), dtype=np.float32)
    for f, (_, te) in enumerate(outer):
        r = rep_of[f]
        fold[r, te] = f
        for v in range(n):
            pred[r, te, v] = preds[v][f]
            if dec is not None:
                dec[r, te, v] = decs[v][f]
    return ViewPredictions(classes=tuple(str(c) for c in classes), y_idx=y_idx, pred=pred, decision=dec,
                           fold=fold, fold_repeat=rep_of)


def cross_val_view_predictions(X: np.ndarray, y: Any, splits: Splits, *, detector: Any = "svm",
                               params: Mapping[str, Any] | None = None,
                               progress: Progress | None = None, n_jobs: int | None = None) -> ViewPredictions:
    """Out-of-fold predictions of every view on the given splits.

    Args:
        X: (m, n_views, D) features.
        y: (m,) class names.
        splits: whole repeats of ``(train, test)`` folds (see :func:`make_splits`).
        detector: ``"svm"`` or an unfitted scikit-learn classifier.
        params: detector parameters for a named detector (``{"C": 1.0, "tol": 1e-3}``).
        progress: ``progress(done, total, text)`` after each view.
        n_jobs: views processed in parallel (threads; a named ``"forest"``: worker processes; None:
            min(2, CPUs)); results do not depend on it.

    Returns:
        A :class:`ViewPredictions`.

    Raises:
        DataError: bad shapes or values, invalid splits.
        ConfigError: unknown detector or parameter.
    """
    labels, classes, y_idx = encode_labels(y)
    A = check_features(X, labels.size)
    outer, rep_of, _ = repeat_structure(splits, labels.size)
    decider = fold_decider(detector, params)
    names = [f"view {v}" for v in range(A.shape[1])]
    preds, decs, _ = run_folds(A, labels, y_idx, classes.size, outer, decider, names, progress, detector_tag(detector), n_jobs)
    return assemble(classes, y_idx, outer, rep_of, preds, decs)


def inner_seed_base(outer: list[tuple[np.ndarray, np.ndarray]]) -> int:
    """A seed determined by the outer splits (so by their seed) when no seed is given."""
    crc = 0
    for _, te in outer:
        crc = zlib.crc32(np.ascontiguousarray(te, dtype=np.int64).tobytes(), crc)
    return crc


def inner_splits(y_idx: np.ndarray, classes: np.ndarray, outer: list[tuple[np.ndarray, np.ndarray]],
                  rep_of: np.ndarray, fold_counts: np.ndarray, inner_repeats: int, seed_base: int
                  ) -> tuple[list[list[tuple[np.ndarray, np.ndarray]]], list[int]]:
    """Inner stratified splits of every outer training part, in global trial indices."""
    inner, ks = [], []
    for f, (tr, _) in enumerate(outer):
        counts = np.bincount(y_idx[tr], minlength=classes.size)
        k_in = int(min(fold_counts[rep_of[f]], counts.min()))
        if k_in < 2:
            c = int(np.argmin(counts))
            raise DataError("nested selection", f"the training part of outer fold {f} holds {counts[c]} trial(s) "
                            f"of class {str(classes[c])!r}; choosing a view inside it needs an inner CV with >= 2 "
                            "trials of every class", "record more trials of that class, or use more folds")
        seed = int(np.random.SeedSequence([seed_base, f]).generate_state(1)[0])
        sp = make_splits(classes[y_idx[tr]], folds=k_in, repeats=inner_repeats, seed=seed)
        inner.append([(tr[a], tr[b]) for a, b in sp])
        ks.append(k_in)
    return inner, ks
