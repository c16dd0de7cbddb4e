"""The cross-validation protocol: per-view accuracy, the best view, and an honest estimate of
static viewpoint selection (paper section IV).

Protocol
    :func:`make_splits` gives R repeats of stratified k-fold splits, seeded; every view and every
    detector is scored on the *same* splits (paired comparison).

Per-view accuracy
    Every trial is predicted once per repeat by a detector trained on the other folds
    (:func:`cross_val_view_predictions`). A view's ``accuracy`` is the fraction of its R x m
    out-of-fold predictions that are correct (= the mean over repeats of the repeat accuracy, each
    trial counted once per repeat); its ``std`` is the sample std (ddof=1) of the R repeat
    accuracies (0 for R = 1). ``best_view`` is the top of the ranking (highest accuracy, then lower
    std, then view order) and ``best_view_accuracy`` its accuracy: the paper's figure, which is
    optimistic because the view was picked on the same folds it is scored on.
    ``mean_view_accuracy`` is the mean over views: the expected accuracy of a random view.

Nested estimate of static selection
    For each outer fold, the view is chosen by an inner stratified CV on the outer training part
    only (inner folds = min(k, smallest class count in that part), ``inner_repeats`` repeats, seeded
    from the outer seed and the fold index); the chosen view's detector trained on the whole outer
    training part (the same fit the per-view CV already made) predicts the outer test part. Its
    accuracy and std are defined as for a view; ``chosen`` counts how often each view was chosen.

Nested estimate of active selection (:func:`evaluate_active`)
    The whole IOV -> OCV procedure is re-run inside every outer training part, on the *same* outer
    splits (so static, active, fallback and oracle compare paired, repeat by repeat): the inner
    CV's out-of-fold predictions (the same inner splits as the static estimate) give the
    correctness labels and the static tie-break order; the detectors' calibration is fitted as
    :class:`~viewsel_ros.learn.svm.SVMDetector` fits it (Platt on its own stratified
    ``calibration_folds`` of the outer training part); the IOV, all ``S_{v,c}`` and the fallback
    thresholds are learned from those (:class:`~viewsel_ros.learn.active.ActiveSelector`); then each
    outer test trial gets IOV -> OCV -> outcome from the detectors trained on the whole outer
    training part. The oracle counts a trial as right when any view's outer out-of-fold detector
    is right on it (an upper bound no selector can beat). :func:`fit_active` is the same procedure
    on all trials (the model a bundle stores).

The discriminative forest (``detector="forest"``)
    Scored on the same outer splits as the SVM (its forest of outer fold f seeded
    :func:`forest_fold_seed`), but without inner folds: inside each outer training part, the view
    of the nested static estimate is the one with the best out-of-bag accuracy, and the active
    selector's correctness labels, static order and fallback probabilities are the forests'
    out-of-bag outputs (the trees that did not see a training trial judge it; a trial inside every
    bootstrap sample gets the forest's in-sample output and is counted in ``oob_filled``). An inner
    CV would grow ten times as many forests; out-of-bag estimates are the forest's own honest
    held-out estimate. The IOV classifier stays the selector's linear SVM, on ``X_iov`` (pooled CNN
    features), so the active forest is the paper's SVM-on-CNN IOV with forest OCVs.
"""

from __future__ import annotations

import os
import zlib
from concurrent.futures import ThreadPoolExecutor, as_completed
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from sklearn.base import clone
from sklearn.model_selection import RepeatedStratifiedKFold, StratifiedKFold
from threadpoolctl import threadpool_limits

from viewsel_ros.learn.smo import oof_decisions, platt
from viewsel_ros.errors import ConfigError, DataError
from viewsel_ros.runtime.fallback import fallback_predict
from viewsel_ros.runtime.linear import decisions_to_index, proba_from_decisions
from viewsel_ros.learn.active import ActiveSelector, majority_correct
from viewsel_ros.learn.mode import select_mode
from viewsel_ros.learn.static import choose_view, rank_views
from viewsel_ros.progress import Progress

__all__ = [
    "DETECTORS",
    "REPORT_SCHEMA",
    "ViewPredictions",
    "build_report",
    "cross_val_view_predictions",
    "evaluate_active",
    "evaluate_static",
    "fit_active",
    "forest_fold_seed",
    "make_splits",
    "view_scores",
]

REPORT_SCHEMA = "viewsel.report/1"
#: Detector names with a fast cross-validation path.
DETECTORS = ("svm", "forest")
_SVM_CV_PARAMS = ("C", "tol")
# SVMDetector parameters that do not change its predictions (only predict_proba).
_SVM_IGNORED = ("calibration", "calibration_folds", "random_state")

Splits = Sequence[tuple[np.ndarray, np.ndarray]]


# ----------------------------------------------------------------------------- splits
def _labels(y: Any, where: str = "labels") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
    labels, classes, y_idx = _labels(y)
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


def _repeat_structure(splits: Splits, m: int) -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray, np.ndarray]:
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


def _mean_std(counts: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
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
    return _mean_std(vp.correct.sum(axis=1), vp.y_idx.size)


# ----------------------------------------------------------------------------- detectors
def _fold_decider(detector: Any, params: Mapping[str, Any] | None
                  ) -> Callable[[np.ndarray, np.ndarray, np.ndarray, int, list], tuple[list, list | None]]:
    """A function ``(X2d, labels, y_idx, n_classes, folds) -> (pred_idx per fold, decisions per fold | None)``."""
    if isinstance(detector, str):
        if detector == "forest":
            return _forest_decider(_forest_settings(params, None))
        if detector != "svm":
            raise ConfigError("--detector", f"unknown detector {detector!r}", f"one of {DETECTORS}")
        p = dict(params or {})
        unknown = sorted(set(p) - set(_SVM_CV_PARAMS) - set(_SVM_IGNORED))
        if unknown:
            raise ConfigError("detector params", f"unknown SVM parameter(s) {unknown}", f"use {_SVM_CV_PARAMS}")
        C = float(p.get("C", 1.0))
        tol = float(p.get("tol", 1e-3))
        if not C > 0 or not tol > 0:
            raise ConfigError("detector params", f"C and tol must be > 0, got C={C!r}, tol={tol!r}",
                              "use C=1.0, tol=1e-3")

        def svm(X2, labels, y_idx, k, folds):
            dec = oof_decisions(X2, y_idx, k, folds, C=C, tol=tol)
            return [decisions_to_index(d) for d in dec], dec

        return svm
    if params:
        raise ConfigError("detector params", "params are only for named detectors", "set them on the estimator")
    if not (hasattr(detector, "fit") and hasattr(detector, "predict")):
        raise ConfigError("--detector", f"{detector!r} is neither a detector name nor an estimator",
                          f"one of {DETECTORS} or a scikit-learn classifier")

    def generic(X2, labels, y_idx, k, folds):
        classes = np.unique(labels)
        preds, decs = [], []
        for tr, te in folds:
            est = clone(detector).fit(X2[tr], labels[tr])
            preds.append(np.searchsorted(classes, np.asarray(est.predict(X2[te])).astype(str)).astype(np.intp))
            if hasattr(est, "decision_function") and decs is not None:
                d = np.asarray(est.decision_function(X2[te]), dtype=np.float64)
                decs.append(d.reshape(len(te), -1))
            else:
                decs = None
        return preds, decs

    return generic


def _forest_settings(params: Mapping[str, Any] | None, seed: int | None) -> dict[str, Any]:
    """Validated :class:`~viewsel_ros.learn.forest.DiscriminativeForest` parameters (``oob_score`` on:
    the forest's out-of-bag outputs replace the inner CV; ``random_state`` defaults to ``seed``)."""
    from viewsel_ros.learn.forest import DiscriminativeForest

    p = dict(params or {})
    allowed = sorted(set(DiscriminativeForest().get_params()) - {"oob_score"})
    unknown = sorted(set(p) - set(allowed))
    if unknown:
        raise ConfigError("detector params", f"unknown forest parameter(s) {unknown}", f"use {allowed}")
    p.setdefault("random_state", 0 if seed is None else int(seed))
    if p["random_state"] is None:
        raise ConfigError("detector params", "the forest's random_state must be an integer in cross-validation "
                          "(every fold's forest is seeded from it)", "use random_state=0")
    est = DiscriminativeForest(**p, oob_score=True)
    est._check_params()
    if not est.bootstrap:
        raise ConfigError("detector params", "cross-validating the forest needs bootstrap=True (its out-of-bag "
                          "outputs choose views and make the active selector's correctness labels)",
                          "drop bootstrap=False")
    return est.get_params()


def forest_fold_seed(random_state: int, fold: int) -> int:
    """The seed of the forest trained on fold ``fold`` of a cross-validation (fold order of the
    splits); the forest on all trials (the bundle's) uses ``random_state`` itself."""
    return int(np.random.SeedSequence([int(random_state), int(fold)]).generate_state(1)[0])


def _forest_decider(settings: Mapping[str, Any], *, all_data: bool = False, heat_trials: Sequence[int] = (),
                    keep_models: bool = False, tick: Callable[[], None] | None = None) -> Callable:
    """The forest's fold function for :func:`_run`: ``(preds, decisions, extra)`` per view.

    ``extra`` holds per fold the out-of-bag class probabilities of the training part (``oob``,
    (n_train, k); a trial that was in every tree's bootstrap sample, rare with 100 trees, gets the
    whole forest's in-sample probabilities instead, and is counted in ``oob_filled``), the test
    probabilities (``proba``), with ``heat_trials`` the heat maps and probabilities of those
    trials in the first fold that tests them (``heat`` {trial: (cells, proba)}), and with
    ``keep_models`` the fitted forests. ``all_data``: the forest of fold 0 is seeded with
    ``random_state`` itself (the model a bundle stores), otherwise fold f with
    :func:`forest_fold_seed`.
    """
    from viewsel_ros.learn.forest import DiscriminativeForest

    base = {k: v for k, v in settings.items() if k not in ("random_state", "oob_score")}
    rs = int(settings["random_state"])
    wanted = set(int(t) for t in heat_trials)

    def forest(X2, labels, y_idx, k, folds):
        preds, decs = [], []
        extra: dict[str, Any] = {"oob": [], "proba": [], "oob_filled": 0, "heat": {}, "models": []}
        for f, (tr, te) in enumerate(folds):
            counts = np.bincount(y_idx[tr], minlength=k)
            if counts.min() < 2:
                c = int(np.argmin(counts))
                raise DataError("forest cross-validation", f"{'the trials hold' if all_data else f'the training part of fold {f} holds'} "
                                f"{counts[c]} trial(s) of class {str(np.unique(labels)[c])!r}; the forest scores its "
                                "splits on held-out trials and needs >= 2 of every class",
                                "record more trials of that class, or use fewer --folds")
            seed = rs if all_data else forest_fold_seed(rs, f)
            est = DiscriminativeForest(**base, oob_score=True, random_state=seed).fit(X2[tr], labels[tr])
            oob = np.array(est.oob_decision_function_, dtype=np.float64)
            miss = ~np.isfinite(oob).all(axis=1)
            if miss.any():
                oob[miss] = est.predict_proba(X2[tr[miss]])
                extra["oob_filled"] += int(miss.sum())
            extra["oob"].append(oob)
            if te.size:
                P = est.predict_proba(X2[te])
            else:
                P = np.zeros((0, k))
            extra["proba"].append(P)
            preds.append(np.argmax(P, axis=1).astype(np.intp))
            decs.append((P[:, 1:2] - P[:, 0:1]) if k == 2 else P - 1.0 / k)
            for i in np.flatnonzero(np.isin(te, list(wanted))):
                t = int(te[i])
                if t not in extra["heat"]:
                    extra["heat"][t] = (est.heatmap(X2[te[i]]), P[i])
            if keep_models:
                extra["models"].append(est)
            if tick is not None:
                tick()
        return preds, decs, extra

    forest.float32 = True  # type: ignore[attr-defined]
    return forest


def _oob_inputs(oob: np.ndarray, y_loc: np.ndarray) -> dict[str, np.ndarray]:
    """What :class:`ActiveSelector` learns from, from the forests' out-of-bag outputs.

    Args:
        oob: (t, n, k) out-of-bag class probabilities of every view's forest on the t training trials.
        y_loc: (t,) true class indices.

    Returns:
        ``correct`` (1, t, n), ``pred`` (1, t, n), ``static_rank`` (n,) (by out-of-bag accuracy),
        ``proba`` (1, t, n, k).
    """
    pred = np.argmax(oob, axis=2)
    correct = pred == y_loc[:, None]
    return {"correct": correct[None], "pred": pred[None], "static_rank": rank_views(correct.mean(axis=0)),
            "proba": oob[None]}


class _Ticker:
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


def _check_X(X: Any, m: int | None = None, views: Sequence[str] | None = None) -> np.ndarray:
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


# ----------------------------------------------------------------------------- core CV
def _n_jobs(n_jobs: int | None) -> int:
    if n_jobs is None:
        return max(1, min(2, os.cpu_count() or 1))
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, (int, np.integer)) or n_jobs < 1:
        raise ConfigError("n_jobs", f"must be an integer >= 1 or None, got {n_jobs!r}", "use None (auto) or 1")
    return int(n_jobs)


def _run(X: np.ndarray, labels: np.ndarray, y_idx: np.ndarray, n_classes: int,
         fold_list: list[tuple[np.ndarray, np.ndarray]], decider: Callable, names: Sequence[str],
         progress: Progress | None, tag: str, n_jobs: int | None) -> tuple[list, list | None, list]:
    """Predictions (and decisions) of every view on every fold: ``[view][fold] -> (n_test, ...)``,
    and per view what else the decider returned (the forest's out-of-bag outputs; else None).

    Views run in ``n_jobs`` threads (numpy releases the GIL in its loops and matrix products) with
    BLAS limited to one thread, so results do not depend on ``n_jobs``.
    """
    n = X.shape[1]
    jobs = _n_jobs(n_jobs)

    def one(v: int) -> tuple[Any, ...]:
        # the forest reads float32 maps (and copies float64 ones): no 8-byte copy of a 62720-d map
        dtype = np.float32 if getattr(decider, "float32", False) else np.float64
        return decider(np.ascontiguousarray(X[:, v, :], dtype=dtype), labels, y_idx, n_classes, fold_list)

    out: list[Any] = [None] * n
    with threadpool_limits(limits=1, user_api="blas"):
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


def _assemble(classes: np.ndarray, y_idx: np.ndarray, outer: list[tuple[np.ndarray, np.ndarray]],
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
        n_jobs: views processed in parallel threads (None: min(2, CPUs)); results do not depend on it.

    Returns:
        A :class:`ViewPredictions`.

    Raises:
        DataError: bad shapes or values, invalid splits.
        ConfigError: unknown detector or parameter.
    """
    labels, classes, y_idx = _labels(y)
    A = _check_X(X, labels.size)
    outer, rep_of, _ = _repeat_structure(splits, labels.size)
    decider = _fold_decider(detector, params)
    names = [f"view {v}" for v in range(A.shape[1])]
    preds, decs, _ = _run(A, labels, y_idx, classes.size, outer, decider, names, progress, _tag(detector), n_jobs)
    return _assemble(classes, y_idx, outer, rep_of, preds, decs)


def _tag(detector: Any) -> str:
    return detector if isinstance(detector, str) else type(detector).__name__


def _inner_seed_base(outer: list[tuple[np.ndarray, np.ndarray]]) -> int:
    """A seed determined by the outer splits (so by their seed) when no seed is given."""
    crc = 0
    for _, te in outer:
        crc = zlib.crc32(np.ascontiguousarray(te, dtype=np.int64).tobytes(), crc)
    return crc


def _inner_splits(y_idx: np.ndarray, classes: np.ndarray, outer: list[tuple[np.ndarray, np.ndarray]],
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


def evaluate_static(X: np.ndarray, y: Any, views: Sequence[str], splits: Splits | None = None, *,
                    detector: Any = "svm", params: Mapping[str, Any] | None = None, folds: int = 10,
                    repeats: int = 10, seed: int | None = None, inner_repeats: int = 1,
                    progress: Progress | None = None, n_jobs: int | None = None,
                    return_predictions: bool = False, heat_trials: Sequence[int] = ()) -> dict[str, Any]:
    """Per-view CV accuracy, the best view, the random-view mean and the nested static estimate.

    Args:
        X: (m, n_views, D) features (float32 is fine).
        y: (m,) class names.
        views: the n_views view names, in feature order.
        splits: outer folds (whole repeats); default ``make_splits(y, folds, repeats, seed or 0)``.
        detector: ``"svm"``, ``"forest"`` or an unfitted scikit-learn classifier.
        params: parameters of a named detector (SVM: ``{"C": ..., "tol": ...}``; forest: any
            :class:`~viewsel_ros.learn.forest.DiscriminativeForest` parameter but ``oob_score``).
        folds, repeats: protocol used when ``splits`` is None.
        seed: seed of the default splits and of the inner splits (inner fold f uses
            ``SeedSequence([seed, f])``); ``None`` derives the inner seeds from the outer splits.
            The forest of outer fold f is seeded ``forest_fold_seed(random_state, f)`` with
            ``random_state`` from ``params``, default ``seed`` (0 when None).
        inner_repeats: repeats of the inner CV that chooses the view in each outer training part
            (the forest has no inner CV: it chooses by out-of-bag accuracy on the training part).
        heat_trials: (forest) trial indices whose out-of-fold heat maps to return under ``"_heat"``
            {view: {trial: (cells (S, S), proba (k,))}}, from the first outer fold testing each.
        progress: ``progress(done, total, text)`` after each view.
        n_jobs: views processed in parallel threads (None: min(2, CPUs)); results do not depend on it.
        return_predictions: also return the :class:`ViewPredictions` under ``"_predictions"``
            (not JSON-serialisable).

    Returns:
        A JSON-ready dict: ``per_view`` {view: {accuracy, std}}, ``ranking``, ``best_view``,
        ``best_view_accuracy``, ``best_view_std``, ``mean_view_accuracy``, ``majority_rate``,
        ``best_view_confusion`` {classes, counts (rows true, columns predicted, summed over
        repeats)}, ``static`` {accuracy, std, chosen {view: outer folds}, repeat_accuracies,
        inner_folds, inner_repeats}, ``repeats``, ``folds``. The same inputs give an identical
        dict (no timing inside; time the call if needed).

    Raises:
        DataError: the data cannot support the protocol (too few trials per class, one class,
            bad shapes or values).
        ConfigError: unknown detector or parameter, bad protocol numbers.
    """
    labels, classes, y_idx = _labels(y)
    views = [str(v) for v in views]
    if len(set(views)) != len(views):
        raise DataError("views", f"view names are not unique: {views}", "give every view its own name")
    A = _check_X(X, labels.size, views)
    if splits is None:
        splits = make_splits(labels, folds=folds, repeats=repeats, seed=0 if seed is None else seed)
    if classes.size < 2:
        raise DataError("labels", f"only one class {classes.tolist()}", "record trials of the other outcome(s) too")
    if isinstance(inner_repeats, bool) or not isinstance(inner_repeats, (int, np.integer)) or inner_repeats < 1:
        raise ConfigError("inner_repeats", f"must be an integer >= 1, got {inner_repeats!r}", "use 1")
    outer, rep_of, fold_counts = _repeat_structure(splits, labels.size)
    forest = isinstance(detector, str) and detector == "forest"
    n = len(views)
    F = len(outer)
    if forest:
        # The forest chooses the view inside each outer training part by its out-of-bag accuracy
        # (free with the outer fit) instead of an inner CV, which would multiply its cost tenfold.
        settings = _forest_settings(params, seed)
        ticker = _Ticker(n * F, progress, "forest")
        decider = _forest_decider(settings, heat_trials=heat_trials, tick=ticker)
        fold_list = list(outer)
        inner, inner_ks, inner_pos = [], [], []
    else:
        decider = _fold_decider(detector, params)
        base = _inner_seed_base(outer) if seed is None else int(seed)
        inner, inner_ks = _inner_splits(y_idx, classes, outer, rep_of, fold_counts, int(inner_repeats), base)
        # One pass per view over every fold: the outer folds, then each outer fold's inner folds.
        fold_list = list(outer)
        inner_pos = []
        for sp in inner:
            inner_pos.append((len(fold_list), len(fold_list) + len(sp)))
            fold_list.extend(sp)
    preds, decs, extras = _run(A, labels, y_idx, classes.size, fold_list, decider, views,
                               None if forest else progress, _tag(detector), n_jobs)
    vp = _assemble(classes, y_idx, outer, rep_of, [p[:F] for p in preds],
                   None if decs is None else [d[:F] for d in decs])
    acc, std = view_scores(vp)
    ranking = rank_views(acc, std)
    best = int(ranking[0])

    # Nested static selection: choose on the inner CV (forest: the out-of-bag accuracy) of each
    # outer training part.
    chosen = np.empty(F, dtype=np.intp)
    for f, (tr, _) in enumerate(outer):
        if forest:
            oob_acc = [float(np.mean(np.argmax(extras[v]["oob"][f], axis=1) == y_idx[tr])) for v in range(n)]
            chosen[f] = choose_view(oob_acc)
            continue
        a, b = inner_pos[f]
        inner_correct = np.zeros((inner_repeats, n))
        for q, (_, te) in enumerate(inner[f]):
            r_in = q // inner_ks[f]
            for v in range(n):
                inner_correct[r_in, v] += np.count_nonzero(preds[v][a + q] == y_idx[te])
        i_acc, i_std = _mean_std(inner_correct, tr.size)
        chosen[f] = choose_view(i_acc, i_std)
    R = vp.pred.shape[0]
    static_pred = np.empty((R, labels.size), dtype=np.int16)
    for f, (_, te) in enumerate(outer):
        static_pred[rep_of[f], te] = vp.pred[rep_of[f], te, chosen[f]]
    static_counts = (static_pred == y_idx[None, :]).sum(axis=1)
    static_rep = static_counts / labels.size
    s_acc, s_std = _mean_std(static_counts[:, None], labels.size)
    counts = np.bincount(chosen, minlength=n)
    order = sorted(np.flatnonzero(counts), key=lambda v: (-counts[v], v))

    conf = np.zeros((classes.size, classes.size), dtype=np.int64)
    np.add.at(conf, (np.broadcast_to(y_idx, vp.pred.shape[:2]), vp.pred[:, :, best].astype(np.intp)), 1)
    result: dict[str, Any] = {
        "per_view": {views[v]: {"accuracy": float(acc[v]), "std": float(std[v])} for v in range(n)},
        "ranking": [views[v] for v in ranking],
        "best_view": views[best],
        "best_view_accuracy": float(acc[best]),
        "best_view_std": float(std[best]),
        "mean_view_accuracy": float(acc.mean()),
        "majority_rate": float(np.bincount(y_idx).max() / labels.size),
        "best_view_confusion": {"classes": [str(c) for c in classes], "counts": conf.tolist()},
        "static": {
            "accuracy": float(s_acc[0]),
            "std": float(s_std[0]),
            "chosen": {views[v]: int(counts[v]) for v in order},
            "repeat_accuracies": [float(a) for a in static_rep],
            "inner_folds": sorted({int(k) for k in inner_ks}),
            "inner_repeats": 0 if forest else int(inner_repeats),
            "chosen_by": "out-of-bag accuracy" if forest else "inner cross-validation",
        },
        "repeats": int(R),
        "folds": sorted({int(k) for k in fold_counts}),
    }
    if forest:
        result["params"] = {k: v for k, v in settings.items() if k != "oob_score"}
        result["oob_filled"] = int(sum(e["oob_filled"] for e in extras))
        result["_heat"] = {views[v]: extras[v]["heat"] for v in range(n)}
        result["_outputs"] = (preds, decs, extras)
    if return_predictions:
        result["_predictions"] = vp
    return result


def build_report(results: Mapping[str, Mapping[str, Any]], *, trials: int, classes: Sequence[str],
                 views: Sequence[str], protocol: Mapping[str, Any], features: str | None = None,
                 active: Mapping[str, Mapping[str, Any]] | None = None) -> dict[str, Any]:
    """Wrap per-detector :func:`evaluate_static` results into a ``viewsel.report/1`` dict.

    Args:
        results: {detector name: evaluate_static result} (same splits for all).
        trials: number of trials m.
        classes: sorted class names.
        views: view names.
        protocol: ``{"folds": k, "repeats": R, "seed": s}`` (more keys are kept).
        features: feature kind (e.g. ``"pooled"``), stored under ``"features"`` if given.
        active: {detector name: :func:`evaluate_active` result} on the same splits, stored under
            ``"active"`` (private ``_`` keys dropped).

    Returns:
        ``{"schema", "trials", "classes", "views", "protocol", "detectors"[, "features"][, "active"]}``.

    Raises:
        DataError: a result lacks a required key or names other views.
    """
    views = [str(v) for v in views]
    for name, r in results.items():
        missing = [k for k in ("per_view", "best_view", "best_view_accuracy", "mean_view_accuracy", "static")
                   if k not in r]
        if missing:
            raise DataError(f"report: detector {name}", f"result lacks {missing}", "pass evaluate_static results")
        if list(r["per_view"]) != views:
            raise DataError(f"report: detector {name}",
                            f"per_view names {list(r['per_view'])} differ from views {views}",
                            "evaluate with the same view list")
    report: dict[str, Any] = {
        "schema": REPORT_SCHEMA,
        "trials": int(trials),
        "classes": [str(c) for c in classes],
        "views": views,
        "protocol": {str(k): (v.item() if isinstance(v, np.generic) else v) for k, v in protocol.items()},
        "detectors": {str(k): {kk: vv for kk, vv in r.items() if not kk.startswith("_")} for k, r in results.items()},
    }
    if features is not None:
        report["features"] = str(features)
    if active is not None:
        for name, r in active.items():
            missing = [k for k in ("accuracy", "iov", "iov_chosen", "ocv_counts", "oracle_accuracy", "fallback")
                       if k not in r]
            if missing:
                raise DataError(f"report: active {name}", f"result lacks {missing}", "pass evaluate_active results")
        report["active"] = {str(k): {kk: vv for kk, vv in r.items() if not kk.startswith("_")}
                            for k, r in active.items()}
    return report


# ----------------------------------------------------------------------------- active selection
def _svm_settings(detector: Any, params: Mapping[str, Any] | None, seed: int | None) -> dict[str, Any]:
    """The SVM detector settings the active path needs (validated like the static path)."""
    if not (isinstance(detector, str) and detector == "svm"):
        raise ConfigError("--detector", f"active selection supports the 'svm' and 'forest' detectors, got "
                          f"{_tag(detector)!r}", "use --detector svm or --detector forest")
    _fold_decider(detector, params)  # validates the names and values
    p = dict(params or {})
    calibration = str(p.get("calibration", "sigmoid"))
    if calibration not in ("sigmoid", "none"):
        raise ConfigError("detector params", f"unknown calibration {calibration!r}", "one of ('sigmoid', 'none')")
    cf = p.get("calibration_folds", 3)
    if isinstance(cf, bool) or not isinstance(cf, (int, np.integer)) or cf < 2:
        raise ConfigError("detector params", f"calibration_folds must be an integer >= 2, got {cf!r}", "use 3")
    rs = p.get("random_state", 0 if seed is None else int(seed))
    return {"C": float(p.get("C", 1.0)), "tol": float(p.get("tol", 1e-3)), "calibration": calibration,
            "calibration_folds": int(cf), "random_state": rs}


def _calibration_folds(y_loc: np.ndarray, settings: Mapping[str, Any]) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """The folds :class:`SVMDetector` calibrates on for these training labels (local indices), or None."""
    if settings["calibration"] == "none":
        return None
    nfold = min(int(settings["calibration_folds"]), int(np.bincount(y_loc).min()))
    if nfold < 2:
        return None
    skf = StratifiedKFold(n_splits=nfold, shuffle=True, random_state=settings["random_state"])
    return [(a.astype(np.intp), b.astype(np.intp)) for a, b in skf.split(np.zeros(len(y_loc)), y_loc)]


def _platt_views(oof_dec: np.ndarray | None, y_loc: np.ndarray, n: int, n_out: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-view sigmoid parameters (n, n_out) from out-of-fold margins (t, n, n_out), as SVMDetector fits them."""
    a, b = np.ones((n, n_out)), np.zeros((n, n_out))
    if oof_dec is None:
        return a, b
    for v in range(n):
        for o in range(n_out):
            a[v, o], b[v, o] = platt(oof_dec[:, v, o], (y_loc == 1) if n_out == 1 else (y_loc == o))
    return a, b


def _selector_inputs(pred_in: np.ndarray, dec_in: np.ndarray, y_loc: np.ndarray, calib_dec: np.ndarray | None
                     ) -> dict[str, np.ndarray]:
    """What :class:`ActiveSelector` learns from, from inner out-of-fold detector outputs.

    Args:
        pred_in: (R, t, n) inner out-of-fold class indices of every view on the t training trials.
        dec_in: (R, t, n, n_out) the matching margins.
        y_loc: (t,) true class indices.
        calib_dec: (t, n, n_out) out-of-fold margins on the detectors' calibration folds (None: uncalibrated).

    Returns:
        ``correct`` (R, t, n), ``static_rank`` (n,), ``calib_a``/``calib_b`` (n, n_out), ``proba`` (R, t, n, k).
    """
    R, t, n = pred_in.shape
    correct = pred_in == y_loc[None, :, None]
    acc, std = _mean_std(correct.sum(axis=1), t)
    a, b = _platt_views(calib_dec, y_loc, n, dec_in.shape[-1])
    return {"correct": correct, "static_rank": rank_views(acc, std), "calib_a": a, "calib_b": b,
            "proba": proba_from_decisions(dec_in, a, b)}


def _selector(selector_params: Mapping[str, Any] | None) -> ActiveSelector:
    try:
        return ActiveSelector(**dict(selector_params or {}))
    except TypeError as exc:
        raise ConfigError("selector params", f"invalid ActiveSelector parameters: {exc}",
                          f"use {sorted(ActiveSelector().get_params())}") from None


def _oof_arrays(splits: list[tuple[np.ndarray, np.ndarray]], k: int, preds: list, decs: list, start: int,
                loc: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
    """Stack the out-of-fold outputs of ``splits`` (repeats of k folds) into (R, t, n) and (R, t, n, n_out)."""
    n = len(preds)
    R = len(splits) // k
    n_out = decs[0][start].shape[1]
    pred = np.empty((R, t, n), dtype=np.intp)
    dec = np.empty((R, t, n, n_out))
    for q, (_, te) in enumerate(splits):
        r, rows = q // k, loc[te]
        for v in range(n):
            pred[r, rows, v] = preds[v][start + q]
            dec[r, rows, v] = decs[v][start + q]
    return pred, dec


def fit_active(X_det: np.ndarray, y: Any, *, X_iov: np.ndarray | None = None, folds: int = 10,
               inner_repeats: int = 1, seed: int = 0, detector: str = "svm", params: Mapping[str, Any] | None = None,
               selector_params: Mapping[str, Any] | None = None, n_jobs: int | None = None,
               progress: Progress | None = None) -> tuple[ActiveSelector, dict[str, Any]]:
    """Fit the active selector on all trials: the model a bundle stores (Algorithm 1 + thresholds).

    The correctness labels and the static tie-break order come from ``inner_repeats`` x k-fold
    out-of-fold detector predictions (k = min(folds, smallest class count), ``make_splits`` with
    ``seed``); the fallback probabilities from those margins through the calibration that
    ``SVMDetector(random_state=seed).fit(X_det[:, v], y)`` fits (so the bundle's detectors and
    the selector's thresholds agree). The same steps as every outer fold of :func:`evaluate_active`.

    With ``detector="forest"`` every view's forest is fitted once on all trials
    (``DiscriminativeForest(random_state=...)``, the bundle's detectors, returned in
    ``info["forests"]``) and its out-of-bag outputs replace the out-of-fold predictions and the
    calibration (forest probabilities are used as they are); the IOV classifier is the selector's
    SVM on ``X_iov`` (e.g. pooled CNN features: the paper's SVM-on-CNN IOV with forest OCVs).

    Args:
        X_det: (m, n, D) detector features.
        y: (m,) class names.
        X_iov: (m, n, D') features the IOV sees (default ``X_det``).
        folds, inner_repeats, seed: the out-of-fold protocol.
        detector: ``"svm"`` or ``"forest"``.
        params: SVM parameters (``C``, ``tol``, ``calibration``, ``calibration_folds``, ``random_state``),
            or forest parameters.
        selector_params: :class:`ActiveSelector` parameters.
        n_jobs: views in parallel threads.
        progress: (forest) ``progress(done, total, text)`` after each view's forest.

    Returns:
        ``(selector, info)``; info holds ``correct`` (m, n) majority labels, ``static_rank``,
        ``calib_a``/``calib_b`` (n, n_out) and ``folds`` (the k used).

    Raises:
        DataError: too few trials per class, bad shapes or values.
        ConfigError: unknown detector or parameters.
    """
    labels, classes, y_idx = _labels(y)
    A = _check_X(X_det, labels.size)
    Xi = A if X_iov is None else _check_X(X_iov, labels.size)
    if Xi.shape[1] != A.shape[1]:
        raise DataError("IOV features", f"{Xi.shape[1]} views of IOV features but {A.shape[1]} of detector features",
                        "give both feature arrays the same views, in the same order")
    forest = detector == "forest"
    settings = _forest_settings(params, seed) if forest else _svm_settings(detector, params, seed)
    if classes.size < 2:
        raise DataError("labels", f"only one class {classes.tolist()}", "record trials of the other outcome(s) too")
    if forest:
        return _fit_active_forest(A, Xi, labels, y_idx, settings, selector_params, n_jobs, progress)
    k = int(min(folds, np.bincount(y_idx).min()))
    if k < 2:
        c = int(np.argmin(np.bincount(y_idx)))
        raise DataError("active selection", f"class {str(classes[c])!r} has {np.bincount(y_idx)[c]} trial(s); "
                        "out-of-fold correctness labels need >= 2 trials of every class", "record more trials")
    splits = make_splits(labels, folds=k, repeats=int(inner_repeats), seed=int(seed))
    cal = _calibration_folds(y_idx, settings)
    fold_list = list(splits) + (cal or [])
    decider = _fold_decider(detector, {"C": settings["C"], "tol": settings["tol"]})
    preds, decs, _ = _run(A, labels, y_idx, classes.size, fold_list, decider,
                          [f"view {v}" for v in range(A.shape[1])], None, "svm", n_jobs)
    m = labels.size
    loc = np.arange(m)
    pred_in, dec_in = _oof_arrays(splits, k, preds, decs, 0, loc, m)
    calib_dec = None if cal is None else _oof_arrays(cal, len(cal), preds, decs, len(splits), loc, m)[1][0]
    inp = _selector_inputs(pred_in, dec_in, y_idx, calib_dec)
    sel = _selector(selector_params)
    with threadpool_limits(limits=1, user_api="blas"):
        sel.fit(Xi, inp["correct"], inp["static_rank"], y_idx=y_idx, oof_pred=pred_in, oof_proba=inp["proba"])
    info = {"correct": majority_correct(inp["correct"]), "static_rank": inp["static_rank"], "calib_a": inp["calib_a"],
            "calib_b": inp["calib_b"], "folds": k}
    return sel, info


def _fit_active_forest(A: np.ndarray, Xi: np.ndarray, labels: np.ndarray, y_idx: np.ndarray,
                       settings: Mapping[str, Any], selector_params: Mapping[str, Any] | None,
                       n_jobs: int | None, progress: Progress | None) -> tuple[ActiveSelector, dict[str, Any]]:
    """:func:`fit_active` for forest detectors (see there)."""
    m, n = A.shape[:2]
    ticker = _Ticker(n, progress, "forest on all trials")
    decider = _forest_decider(settings, all_data=True, keep_models=True, tick=ticker)
    every = np.arange(m, dtype=np.intp)
    _, _, extras = _run(A, labels, y_idx, int(y_idx.max()) + 1, [(every, every[:0])], decider,
                        [f"view {v}" for v in range(n)], None, "forest", n_jobs)
    inp = _oob_inputs(np.stack([e["oob"][0] for e in extras], axis=1), y_idx)
    sel = _selector(selector_params)
    with threadpool_limits(limits=1, user_api="blas"):
        sel.fit(Xi, inp["correct"], inp["static_rank"], y_idx=y_idx, oof_pred=inp["pred"], oof_proba=inp["proba"])
    info = {"correct": inp["correct"][0], "static_rank": inp["static_rank"], "folds": 0,
            "forests": [e["models"][0] for e in extras], "oob_filled": int(sum(e["oob_filled"] for e in extras))}
    return sel, info


def _check_budgets(budgets: Sequence[int] | None, n: int) -> list[int]:
    if budgets is None:
        return list(range(1, n + 1))
    out = set()
    for b in budgets:
        if isinstance(b, bool) or not isinstance(b, (int, np.integer)) or not 1 <= b <= n:
            raise ConfigError("budgets", f"fallback budgets must be integers in 1..{n}, got {b!r}",
                              f"use e.g. budgets=(1, 2, 3) (at most {n} views)")
        out.add(int(b))
    out.add(1)
    return sorted(out)


@dataclass(frozen=True)
class FallbackOutcomes:
    """What the evaluation scores for held-out trials under each fallback budget.

    Attributes:
        rank: (T, n) views best first. pred: (B, T) class index. n_used: (B, T) views classified.
        views: list of B (T, budget) arrays of the views classified (-1 beyond ``n_used``).
        images: (B, T) images acquired (the IOV's included when it was not classified).
    """

    rank: np.ndarray
    pred: np.ndarray
    n_used: np.ndarray
    views: list[np.ndarray]
    images: np.ndarray


def fallback_outcomes(selector: ActiveSelector, x_iov: np.ndarray, proba: np.ndarray, pred: np.ndarray,
                      budgets: Sequence[int]) -> FallbackOutcomes:
    """The scored path of active selection + fallback on held-out trials: IOV -> ranking -> the
    one fallback rule (:func:`viewsel_ros.runtime.fallback.fallback_predict`) at each budget.

    Args:
        selector: a fitted :class:`~viewsel_ros.learn.active.ActiveSelector`.
        x_iov: (T, D) the trials' IOV features.
        proba: (T, n, k) every view's calibrated probabilities.
        pred: (T, n) every view's decided class index.
        budgets: fallback budgets (1 = plain active selection).
    """
    rank = selector.rank(x_iov)
    T = rank.shape[0]
    needs_iov = not selector.context_free_
    nb = len(budgets)
    out_pred = np.empty((nb, T), dtype=np.intp)
    out_used = np.empty((nb, T), dtype=np.intp)
    images = np.empty((nb, T), dtype=np.intp)
    views = []
    for i, b in enumerate(budgets):
        res = fallback_predict(rank, proba, float(selector.thresholds_[b - 1]), int(b), preds_per_view=pred,
                               fusion=selector.fusion)
        out_pred[i], out_used[i] = res.pred, res.n_used
        took_iov = (res.views == selector.iov_).any(axis=1)
        images[i] = res.n_used + (needs_iov & ~took_iov)
        views.append(res.views)
    return FallbackOutcomes(rank=rank, pred=out_pred, n_used=out_used, views=views, images=images)


def evaluate_active(X_det: np.ndarray, y: Any, views: Sequence[str], splits: Splits | None = None, *,
                    X_iov: np.ndarray | None = None, detector: str = "svm", params: Mapping[str, Any] | None = None,
                    static_result: Mapping[str, Any] | None = None, generic_views: Sequence[str] = (),
                    budgets: Sequence[int] | None = None, mode_max_budget: int | None = None,
                    folds: int = 10, repeats: int = 10,
                    seed: int | None = None, inner_repeats: int = 1,
                    selector_params: Mapping[str, Any] | None = None, mode_margin: float = 0.01,
                    mode_z: float = 2.0, progress: Progress | None = None, n_jobs: int | None = None,
                    return_predictions: bool = False, forest_outputs: tuple | None = None,
                    return_model: bool = False) -> dict[str, Any]:
    """Nested CV of two-stage active selection (IOV -> OCV), its fallback, the oracle and baselines.

    See the module doc (*Nested estimate of active selection*). Paired with
    :func:`evaluate_static` when both get the same ``splits`` (and ``seed``: then the static
    figures here equal its ``static`` ones).

    Args:
        X_det: (m, n, D) detector features.
        y: (m,) class names.
        views: view names in feature order.
        splits: outer folds (whole repeats); default ``make_splits(y, folds, repeats, seed or 0)``.
        X_iov: (m, n, D') features the IOV sees (another backbone or kind); default ``X_det``.
        detector: ``"svm"`` or ``"forest"`` (the OCV detectors; the IOV classifier is always the
            selector's linear SVM on ``X_iov``). With the forest, each outer training part's
            correctness labels, static order and fallback probabilities come from its forests'
            out-of-bag outputs (no inner CV), and the test probabilities are the forests' own.
        params: SVM parameters (``C``, ``tol``, ``calibration``, ``calibration_folds``, ``random_state``;
            ``random_state`` defaults to ``seed`` as in ``viewsel train``), or forest parameters.
        static_result: an :func:`evaluate_static` result on the same splits; its per-repeat static
            accuracies are then the static side of the mode choice.
        generic_views: names of the views marked generic (their accuracy is reported as a baseline).
        budgets: fallback budgets to evaluate (default 1..n; 1 is always included: plain active).
        mode_max_budget: the largest fallback budget the mode choice may pick (default n): every
            budget is still evaluated and reported, but a robot that may take at most this many
            images per verification is only offered modes within it.
        folds, repeats: protocol when ``splits`` is None.
        seed: seed of the default splits, the inner splits (as :func:`evaluate_static`) and of
            :func:`fit_active` on all data; ``None`` derives inner seeds from the outer splits.
        inner_repeats: repeats of the inner CV that makes the correctness labels.
        selector_params: :class:`~viewsel_ros.learn.active.ActiveSelector` parameters.
        mode_margin, mode_z: the rule of :func:`~viewsel_ros.learn.active.select_mode`.
        progress: ``progress(done, total, text)`` after each view of the CV pass and each outer fold.
        n_jobs: parallel threads for the per-view CV pass (None: min(2, CPUs)); the outer folds'
            selectors are fitted one after the other (their many small array operations hold
            the GIL, so threads would only slow them down). Results do not depend on it.
        forest_outputs: (forest) the ``(preds, decisions, extras)`` of the outer folds from a previous
            :func:`evaluate_static` on the same splits and parameters (its ``"_outputs"``), so the
            forests are not grown twice.
        return_model: also return :func:`fit_active`'s ``(selector, info)`` on all trials under
            ``"_model"`` (what ``viewsel train`` stores; info of the forest holds its forests).
        return_predictions: also return, under ``"_predictions"`` (not JSON-serialisable), the
            outer :class:`ViewPredictions` (``vp``) and (R, m) arrays ``ocv``, ``active_pred``,
            ``static_pred``, ``fallback_pred``/``views_used``/``images`` {budget: (R, m)}, and
            ``iov_per_fold`` (F,).

    Returns:
        A JSON-ready dict with (at least) ``accuracy`` (nested active), ``std`` (across repeats),
        ``repeat_accuracies``, ``iov`` (the IOV of the all-data model), ``iov_errors``,
        ``iov_chosen`` {view: outer folds}, ``ocv_counts`` {view: test predictions},
        ``one_image_rate``, ``oracle_accuracy``/``oracle_std``, ``static_accuracy``/``static_std``/
        ``static_repeat_accuracies``, ``fallback`` {budget: accuracy}, ``fallback_std``,
        ``fallback_repeat_accuracies``, ``mean_views_used`` and ``mean_images`` {budget: mean},
        ``fallback_threshold`` {budget: threshold of the all-data model}, ``fallback_thresholds_chosen``
        {budget: {threshold: outer folds}}, ``generic_view_accuracy`` {view: accuracy} (when generic
        views exist), ``mean_view_accuracy``, ``mode`` {mode, budget, reason, gains}, ``repeats``,
        ``folds``, ``inner_folds``, ``selector`` (its parameters), ``iov_features_separate``.

    Raises:
        DataError: the data cannot support the protocol, bad shapes or values, unknown generic views.
        ConfigError: unknown detector or parameters, bad budgets.
    """
    labels, classes, y_idx = _labels(y)
    views = [str(v) for v in views]
    if len(set(views)) != len(views):
        raise DataError("views", f"view names are not unique: {views}", "give every view its own name")
    A = _check_X(X_det, labels.size, views)
    Xi = A if X_iov is None else _check_X(X_iov, labels.size, views)
    forest = detector == "forest"
    settings = _forest_settings(params, seed) if forest else _svm_settings(detector, params, seed)
    unknown = [g for g in generic_views if g not in views]
    if unknown:
        raise DataError("generic views", f"{unknown} are not among the views {views}",
                        "mark views of the views file as generic")
    if classes.size < 2:
        raise DataError("labels", f"only one class {classes.tolist()}", "record trials of the other outcome(s) too")
    if isinstance(inner_repeats, bool) or not isinstance(inner_repeats, (int, np.integer)) or inner_repeats < 1:
        raise ConfigError("inner_repeats", f"must be an integer >= 1, got {inner_repeats!r}", "use 1")
    n = len(views)
    blist = _check_budgets(budgets, n)
    if splits is None:
        splits = make_splits(labels, folds=folds, repeats=repeats, seed=0 if seed is None else seed)
    outer, rep_of, fold_counts = _repeat_structure(splits, labels.size)
    _selector(selector_params)._check_params()
    F = len(outer)
    fold_list = list(outer)
    if forest:
        # no inner folds: the outer forests' out-of-bag outputs on the training part stand in for
        # the inner out-of-fold predictions and the calibration (see fit_active)
        inner, inner_ks, cal = [], [], []
        decider = _forest_decider(settings, tick=_Ticker(n * F, progress, "active forest"))
    else:
        base = _inner_seed_base(outer) if seed is None else int(seed)
        inner, inner_ks = _inner_splits(y_idx, classes, outer, rep_of, fold_counts, int(inner_repeats), base)
        cal = [_calibration_folds(y_idx[tr], settings) for tr, _ in outer]
        # One pass per view over every fold: outer, then per outer fold its inner and calibration folds.
        pos_inner, pos_cal = [], []
        for f, (tr, _) in enumerate(outer):
            pos_inner.append(len(fold_list))
            fold_list.extend(inner[f])
            pos_cal.append(len(fold_list))
            fold_list.extend([(tr[a], tr[b]) for a, b in (cal[f] or [])])
        decider = _fold_decider(detector, {"C": settings["C"], "tol": settings["tol"]})
    if forest and forest_outputs is not None:
        preds, decs, extras = forest_outputs
    else:
        preds, decs, extras = _run(A, labels, y_idx, classes.size, fold_list, decider, views,
                                   None if forest else progress, f"active {detector}", n_jobs)
    vp = _assemble(classes, y_idx, outer, rep_of, [p[:F] for p in preds], [d[:F] for d in decs])
    R, m = vp.pred.shape[:2]
    nb = len(blist)

    def fold_inputs(f: int) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
        """The selector's training inputs in outer fold f, its inner predictions, and the
        outer test trials' calibrated probabilities (t_te, n, k)."""
        tr, _ = outer[f]
        y_loc = y_idx[tr]
        if forest:
            inp = _oob_inputs(np.stack([extras[v]["oob"][f] for v in range(n)], axis=1), y_loc)
            return inp, inp["pred"], np.stack([extras[v]["proba"][f] for v in range(n)], axis=1)
        loc = np.full(m, -1, dtype=np.intp)
        loc[tr] = np.arange(tr.size)
        pred_in, dec_in = _oof_arrays(inner[f], inner_ks[f], preds, decs, pos_inner[f], loc, tr.size)
        calib_dec = None
        if cal[f] is not None:
            calib_dec = _oof_arrays([(tr[a], tr[b]) for a, b in cal[f]], len(cal[f]), preds, decs, pos_cal[f],
                                    loc, tr.size)[1][0]
        inp = _selector_inputs(pred_in, dec_in, y_loc, calib_dec)
        dec_te = np.stack([decs[v][f] for v in range(n)], axis=1)  # (t_te, n, n_out)
        return inp, pred_in, proba_from_decisions(dec_te, inp["calib_a"], inp["calib_b"])

    def one_fold(f: int) -> dict[str, Any]:
        tr, te = outer[f]
        y_loc = y_idx[tr]
        inp, pred_in, proba_te = fold_inputs(f)
        sel = _selector(selector_params).fit(Xi[tr], inp["correct"], inp["static_rank"], y_idx=y_loc,
                                             oof_pred=pred_in, oof_proba=inp["proba"])
        r = rep_of[f]
        rank = sel.rank(Xi[te, sel.iov_])
        pred_te = vp.pred[r, te].astype(np.intp)  # (t_te, n)
        rows = np.arange(te.size)
        fb = fallback_outcomes(sel, Xi[te, sel.iov_], proba_te, pred_te, blist)
        return {"iov": sel.iov_, "ocv": rank[:, 0], "static": int(inp["static_rank"][0]),
                "active": pred_te[rows, rank[:, 0]], "fb_pred": fb.pred, "fb_used": fb.n_used, "fb_img": fb.images,
                "thresholds": sel.thresholds_[np.asarray(blist) - 1]}

    results: list[dict[str, Any] | None] = [None] * F
    with threadpool_limits(limits=1, user_api="blas"):
        for f in range(F):
            results[f] = one_fold(f)
            if progress is not None:
                progress(f + 1, F, f"active: outer fold {f + 1}")

    active_pred = np.empty((R, m), dtype=np.intp)
    static_pred = np.empty((R, m), dtype=np.intp)
    ocv = np.empty((R, m), dtype=np.intp)
    fb_pred = np.empty((nb, R, m), dtype=np.intp)
    fb_used = np.empty((nb, R, m), dtype=np.intp)
    fb_img = np.empty((nb, R, m), dtype=np.intp)
    iovs = np.empty(F, dtype=np.intp)
    thr = np.empty((F, nb))
    for f, (_, te) in enumerate(outer):
        res, r = results[f], rep_of[f]
        assert res is not None
        active_pred[r, te] = res["active"]
        static_pred[r, te] = vp.pred[r, te, res["static"]]
        ocv[r, te] = res["ocv"]
        fb_pred[:, r, te] = res["fb_pred"]
        fb_used[:, r, te] = res["fb_used"]
        fb_img[:, r, te] = res["fb_img"]
        iovs[f] = res["iov"]
        thr[f] = res["thresholds"]

    def figures(pred: np.ndarray) -> tuple[float, float, list[float]]:
        counts = (pred == y_idx[None, :]).sum(axis=1)
        mean, std = _mean_std(counts[:, None], m)
        return float(mean[0]), float(std[0]), [float(c / m) for c in counts]

    a_acc, a_std, a_rep = figures(active_pred)
    s_acc, s_std, s_rep = figures(static_pred)
    oracle_counts = vp.correct.any(axis=2).sum(axis=1)
    o_mean, o_std = _mean_std(oracle_counts[:, None], m)
    fb = {b: figures(fb_pred[i]) for i, b in enumerate(blist)}
    acc, _ = view_scores(vp)

    full, full_info = fit_active(A, labels, X_iov=None if X_iov is None else Xi, folds=int(max(fold_counts)),
                                 inner_repeats=int(inner_repeats), seed=0 if seed is None else int(seed),
                                 detector=detector, params=params, selector_params=selector_params, n_jobs=n_jobs,
                                 progress=progress)

    def counts_of(idx: np.ndarray) -> dict[str, int]:
        c = np.bincount(idx.ravel(), minlength=n)
        return {views[v]: int(c[v]) for v in sorted(np.flatnonzero(c), key=lambda v: (-c[v], v))}

    static_side = s_rep
    if static_result is not None:
        sr = list(static_result.get("static", {}).get("repeat_accuracies", []))
        if len(sr) != R:
            raise DataError("static_result", f"has {len(sr)} static repeat accuracies, the splits have {R} repeats",
                            "pass an evaluate_static result on the same splits")
        static_side = [float(v) for v in sr]
    cap = n if mode_max_budget is None else int(mode_max_budget)
    mode = select_mode(static_side, a_rep, {b: fb[b][2] for b in blist if 2 <= b <= cap}, margin=mode_margin,
                       z=mode_z)

    thr_chosen = {}
    for i, b in enumerate(blist):
        if b >= 2:
            vals, cnt = np.unique(thr[:, i], return_counts=True)
            thr_chosen[str(b)] = {f"{v:g}": int(c) for v, c in zip(vals, cnt)}
    result: dict[str, Any] = {
        "accuracy": a_acc,
        "std": a_std,
        "repeat_accuracies": a_rep,
        "iov": views[full.iov_],
        "iov_errors": {views[c]: float(full.errors_[c]) for c in range(n)},
        "iov_chosen": counts_of(iovs),
        "ocv_counts": counts_of(ocv),
        "one_image_rate": float(np.mean(fb_img[0] == 1)),
        "oracle_accuracy": float(o_mean[0]),
        "oracle_std": float(o_std[0]),
        "static_accuracy": s_acc,
        "static_std": s_std,
        "static_repeat_accuracies": s_rep,
        "mean_view_accuracy": float(acc.mean()),
        "fallback": {str(b): fb[b][0] for b in blist},
        "fallback_std": {str(b): fb[b][1] for b in blist},
        "fallback_repeat_accuracies": {str(b): fb[b][2] for b in blist},
        "mean_views_used": {str(b): float(fb_used[i].mean()) for i, b in enumerate(blist)},
        "mean_images": {str(b): float(fb_img[i].mean()) for i, b in enumerate(blist)},
        "fallback_threshold": {str(b): float(full.thresholds_[b - 1]) for b in blist if b >= 2},
        "fallback_thresholds_chosen": thr_chosen,
        "fusion": str(full.fusion),
        "mode": mode,
        "repeats": int(R),
        "folds": sorted({int(k) for k in fold_counts}),
        "inner_folds": sorted({int(k) for k in inner_ks}),
        "inner_repeats": 0 if forest else int(inner_repeats),
        "correctness_from": "out-of-bag forest outputs" if forest else "inner cross-validation",
        "selector": {k: (list(v) if isinstance(v, tuple) else v) for k, v in full.get_params().items()},
        "iov_features_separate": X_iov is not None,
    }
    if return_model:
        result["_model"] = (full, full_info)
    gen = [g for g in views if g in set(generic_views)]
    if gen:
        _, std_v = view_scores(vp)
        result["generic_view_accuracy"] = {g: float(acc[views.index(g)]) for g in gen}
        result["generic_view_std"] = {g: float(std_v[views.index(g)]) for g in gen}
    if return_predictions:
        result["_predictions"] = {
            "vp": vp, "ocv": ocv, "active_pred": active_pred, "static_pred": static_pred,
            "fallback_pred": {b: fb_pred[i] for i, b in enumerate(blist)},
            "views_used": {b: fb_used[i] for i, b in enumerate(blist)},
            "images": {b: fb_img[i] for i, b in enumerate(blist)}, "iov_per_fold": iovs}
    return result
