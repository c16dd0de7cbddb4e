"""How each detector is fitted and scored on a batch of folds (the evaluation's detector adapters).

A *decider* is a function ``(X, labels, y_idx, n_classes, folds) -> (preds, decisions[, extra])``
for one view: the SVM's fast path (every fold's dual solved at once,
:func:`viewsel_ros.learn.smo.oof_decisions`), any scikit-learn classifier (cloned per fold), or the
discriminative forest (its out-of-bag outputs ride along as ``extra``).

The discriminative forest (``detector="forest"``)
    Scored on the same outer splits as the SVM (its forest of outer fold f seeded
    :func:`forest_fold_seed`), but without inner folds: inside each outer training part, the view
    of the nested static estimate is the one with the best out-of-bag accuracy, and the active
    selector's correctness labels, static order and fallback probabilities are the forests'
    out-of-bag outputs (the trees that did not see a training trial judge it; a trial inside every
    bootstrap sample gets the forest's in-sample output and is counted in ``oob_filled``). An inner
    CV would grow ten times as many forests; out-of-bag estimates are the forest's own honest
    held-out estimate.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from sklearn.base import clone

from viewsel_ros.errors import ConfigError, DataError
from viewsel_ros.learn.smo import oof_decisions
from viewsel_ros.learn.static import rank_views
from viewsel_ros.runtime.linear import decisions_to_index

__all__ = [
    "DETECTORS",
    "SVM_CV_PARAMS",
    "SVM_IGNORED",
    "detector_tag",
    "fold_decider",
    "forest_decider",
    "forest_fold_seed",
    "forest_settings",
    "oob_inputs",
    "svm_settings",
]

#: Detector names with a fast cross-validation path.
DETECTORS = ("svm", "forest")
SVM_CV_PARAMS = ("C", "tol")
#: SVMDetector parameters that do not change its predictions (only predict_proba).
SVM_IGNORED = ("calibration", "calibration_folds", "random_state")


def fold_decider(detector: Any, params: Mapping[str, Any] | None
                  ) -> Callable[[np.ndarray, np.ndarray, np.ndarray, int, list], tuple[list, list | None]]:
    """A function ``(X2d, labels, y_idx, n_classes, folds) -> (pred_idx per fold, decisions per fold | None)``."""
    if isinstance(detector, str):
        if detector == "forest":
            return forest_decider(forest_settings(params, None))
        if detector != "svm":
            raise ConfigError("--detector", f"unknown detector {detector!r}", f"one of {DETECTORS}")
        p = dict(params or {})
        unknown = sorted(set(p) - set(SVM_CV_PARAMS) - set(SVM_IGNORED))
        if unknown:
            raise ConfigError("detector params", f"unknown SVM parameter(s) {unknown}", f"use {SVM_CV_PARAMS}")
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


def forest_settings(params: Mapping[str, Any] | None, seed: int | None) -> dict[str, Any]:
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


def forest_decider(settings: Mapping[str, Any], *, all_data: bool = False, heat_trials: Sequence[int] = (),
                    keep_models: bool = False, tick: Callable[[], None] | None = None) -> Callable:
    """The forest's fold function for :func:`run_folds`: ``(preds, decisions, extra)`` per view.

    ``extra`` holds per fold the out-of-bag class probabilities of the training part (``oob``,
    (n_train, k); a trial that was in every tree's bootstrap sample, rare with 100 trees, gets the
    whole forest's in-sample probabilities instead, and is counted in ``oob_filled``), the test
    probabilities (``proba``), with ``heat_trials`` the heat maps and probabilities of those
    trials in the first fold that tests them (``heat`` {trial: (cells, proba)}), and with
    ``keep_models`` the fitted forests. ``all_data``: the forest of fold 0 is seeded with
    ``random_state`` itself (the model a bundle stores), otherwise fold f with
    :func:`forest_fold_seed`.
    """
    from viewsel_ros.learn.forest import DiscriminativeForest, ForestMaps

    base = {k: v for k, v in settings.items() if k not in ("random_state", "oob_score")}
    rs = int(settings["random_state"])
    wanted = set(int(t) for t in heat_trials)

    def forest(X2, labels, y_idx, k, folds):
        preds, decs = [], []
        extra: dict[str, Any] = {"oob": [], "proba": [], "oob_filled": 0, "heat": {}, "models": []}
        # the view's maps prepared once (integral images, rectangle Gram matrices): every fold's forest
        # takes its training rows from them
        maps = ForestMaps(X2, base["grid_size"], base["max_gram_mb"], where="forest cross-validation")
        for f, (tr, te) in enumerate(folds):
            counts = np.bincount(y_idx[tr], minlength=k)
            if counts.min() < 2:
                c = int(np.argmin(counts))
                raise DataError("forest cross-validation", f"{'the trials hold' if all_data else f'the training part of fold {f} holds'} "
                                f"{counts[c]} trial(s) of class {str(np.unique(labels)[c])!r}; the forest scores its "
                                "splits on held-out trials and needs >= 2 of every class",
                                "record more trials of that class, or use fewer --folds")
            seed = rs if all_data else forest_fold_seed(rs, f)
            est = DiscriminativeForest(**base, oob_score=True, random_state=seed).fit(maps.take(tr), labels[tr])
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
    forest.tick = tick  # type: ignore[attr-defined]
    # how a worker process builds the same decider (evaluate/forest_workers.py): plain JSON values
    forest.spec = {"settings": {k: v.item() if isinstance(v, np.generic) else v for k, v in settings.items()},  # type: ignore[attr-defined]
                   "all_data": bool(all_data), "heat_trials": sorted(wanted), "keep_models": bool(keep_models)}
    return forest


def oob_inputs(oob: np.ndarray, y_loc: np.ndarray) -> dict[str, np.ndarray]:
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




def svm_settings(detector: Any, params: Mapping[str, Any] | None, seed: int | None) -> dict[str, Any]:
    """The SVM detector settings the active path needs (validated like the static path)."""
    if not (isinstance(detector, str) and detector == "svm"):
        raise ConfigError("--detector", f"active selection supports the 'svm' and 'forest' detectors, got "
                          f"{detector_tag(detector)!r}", "use --detector svm or --detector forest")
    fold_decider(detector, params)  # validates the names and values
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


def detector_tag(detector: Any) -> str:
    return detector if isinstance(detector, str) else type(detector).__name__
