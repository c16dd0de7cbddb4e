"""The nested estimate of static selection (paper III-C.1 scored honestly).

For each outer fold, the view is chosen by an inner stratified CV on the outer training part
only (inner folds = min(k, smallest class count in that part), ``inner_repeats`` repeats, seeded
from the outer seed and the fold index); the chosen view's detector trained on the whole outer
training part (the same fit the per-view CV already made) predicts the outer test part. Its
accuracy and std are defined as for a view; ``chosen`` counts how often each view was chosen.
``best_view_accuracy`` (the paper's figure) is optimistic: the view was picked on the same folds it
is scored on. ``mean_view_accuracy`` is the expected accuracy of a random view.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from viewsel_ros.errors import ConfigError, DataError
from viewsel_ros.learn.static import choose_view, rank_views
from viewsel_ros.progress import Progress
from viewsel_ros.evaluate.cv import (
    Splits,
    Ticker,
    assemble,
    check_features,
    encode_labels,
    inner_seed_base,
    inner_splits,
    make_splits,
    mean_std,
    repeat_structure,
    run_folds,
    view_scores,
)
from viewsel_ros.evaluate.deciders import (
    detector_tag,
    fold_decider,
    forest_decider,
    forest_settings,
)

__all__ = [
    "evaluate_static",
]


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
        n_jobs: views processed in parallel (threads; the forest: worker processes; None: min(2, CPUs));
            results do not depend on it.
        return_predictions: also return the :class:`ViewPredictions` under ``"_predictions"``
            and, under ``"_inner"``, ``{"accuracy", "std"}`` (F, n): the figures each outer fold's
            view was chosen from (the inner CV's; the forest's out-of-bag accuracy, std 0), so a
            choice among several feature kinds can be nested the same way
            (:mod:`viewsel_ros.evaluate.ablation`). Not JSON-serialisable.

    The forest's result, and with ``return_predictions`` the SVM's, also hold ``"_outputs"`` (not
    JSON-serialisable): the ``(preds, decisions, extras)`` of every view on every fold it fitted
    (the outer folds, then each outer fold's inner folds), which
    :func:`~viewsel_ros.evaluate.active.evaluate_active` takes as ``static_outputs`` so that it does
    not fit them again.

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
    labels, classes, y_idx = encode_labels(y)
    views = [str(v) for v in views]
    if len(set(views)) != len(views):
        raise DataError("views", f"view names are not unique: {views}", "give every view its own name")
    A = check_features(X, labels.size, views)
    if splits is None:
        splits = make_splits(labels, folds=folds, repeats=repeats, seed=0 if seed is None else seed)
    if classes.size < 2:
        raise DataError("labels", f"only one class {classes.tolist()}", "record trials of the other outcome(s) too")
    if isinstance(inner_repeats, bool) or not isinstance(inner_repeats, (int, np.integer)) or inner_repeats < 1:
        raise ConfigError("inner_repeats", f"must be an integer >= 1, got {inner_repeats!r}", "use 1")
    outer, rep_of, fold_counts = repeat_structure(splits, labels.size)
    forest = isinstance(detector, str) and detector == "forest"
    n = len(views)
    F = len(outer)
    if forest:
        # The forest chooses the view inside each outer training part by its out-of-bag accuracy
        # (free with the outer fit) instead of an inner CV, which would multiply its cost tenfold.
        settings = forest_settings(params, seed)
        ticker = Ticker(n * F, progress, "forest")
        decider = forest_decider(settings, heat_trials=heat_trials, tick=ticker)
        fold_list = list(outer)
        inner, inner_ks, inner_pos = [], [], []
    else:
        decider = fold_decider(detector, params)
        base = inner_seed_base(outer) if seed is None else int(seed)
        inner, inner_ks = inner_splits(y_idx, classes, outer, rep_of, fold_counts, int(inner_repeats), base)
        # One pass per view over every fold: the outer folds, then each outer fold's inner folds.
        fold_list = list(outer)
        inner_pos = []
        for sp in inner:
            inner_pos.append((len(fold_list), len(fold_list) + len(sp)))
            fold_list.extend(sp)
    preds, decs, extras = run_folds(A, labels, y_idx, classes.size, fold_list, decider, views,
                               None if forest else progress, detector_tag(detector), n_jobs)
    vp = assemble(classes, y_idx, outer, rep_of, [p[:F] for p in preds],
                   None if decs is None else [d[:F] for d in decs])
    acc, std = view_scores(vp)
    ranking = rank_views(acc, std)
    best = int(ranking[0])

    # Nested static selection: choose on the inner CV (forest: the out-of-bag accuracy) of each
    # outer training part.
    chosen = np.empty(F, dtype=np.intp)
    inner_acc, inner_sd = np.zeros((F, n)), np.zeros((F, n))  # what each outer fold chose from
    for f, (tr, _) in enumerate(outer):
        if forest:
            inner_acc[f] = [float(np.mean(np.argmax(extras[v]["oob"][f], axis=1) == y_idx[tr])) for v in range(n)]
            chosen[f] = choose_view(inner_acc[f])
            continue
        a, b = inner_pos[f]
        inner_correct = np.zeros((inner_repeats, n))
        for q, (_, te) in enumerate(inner[f]):
            r_in = q // inner_ks[f]
            for v in range(n):
                inner_correct[r_in, v] += np.count_nonzero(preds[v][a + q] == y_idx[te])
        inner_acc[f], inner_sd[f] = mean_std(inner_correct, tr.size)
        chosen[f] = choose_view(inner_acc[f], inner_sd[f])
    R = vp.pred.shape[0]
    static_pred = np.empty((R, labels.size), dtype=np.int16)
    for f, (_, te) in enumerate(outer):
        static_pred[rep_of[f], te] = vp.pred[rep_of[f], te, chosen[f]]
    static_counts = (static_pred == y_idx[None, :]).sum(axis=1)
    static_rep = static_counts / labels.size
    s_acc, s_std = mean_std(static_counts[:, None], labels.size)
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
    if forest or (return_predictions and isinstance(detector, str)):
        result["_outputs"] = (preds, decs, extras)
    if return_predictions:
        result["_predictions"] = vp
        result["_inner"] = {"accuracy": inner_acc, "std": inner_sd}
    return result
