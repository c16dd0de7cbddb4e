"""The nested estimate of active selection + fallback, and the same procedure on all trials.

The whole IOV -> OCV procedure is re-run inside every outer training part, on the *same* outer
splits (so static, active, fallback and oracle compare paired, repeat by repeat): the inner CV's
out-of-fold predictions (the same inner splits as the static estimate) give the correctness labels
and the static tie-break order; the detectors' calibration is fitted as
:class:`~viewsel_ros.learn.svm.SVMDetector` fits it (Platt on its own stratified
``calibration_folds`` of the outer training part); the IOV, all ``S_{v,c}`` and the fallback
thresholds are learned from those (:class:`~viewsel_ros.learn.active.ActiveSelector`); then each
outer test trial gets IOV -> OCV -> outcome (:func:`fallback_outcomes`, the one fallback rule of
:mod:`viewsel_ros.runtime.fallback`) from the detectors trained on the whole outer training part.
The oracle counts a trial as right when any view's outer out-of-fold detector is right on it (an
upper bound no selector can beat). :func:`fit_active` is the same procedure on all trials (the
model a bundle stores), which is why it lives here beside :func:`evaluate_active`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from sklearn.model_selection import StratifiedKFold
from threadpoolctl import threadpool_limits

from viewsel_ros.errors import ConfigError, DataError
from viewsel_ros.learn.active import ActiveSelector, majority_correct
from viewsel_ros.learn.mode import select_mode
from viewsel_ros.learn.smo import platt
from viewsel_ros.learn.static import rank_views
from viewsel_ros.progress import Progress
from viewsel_ros.runtime.fallback import fallback_predict
from viewsel_ros.runtime.linear import proba_from_decisions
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
    fold_decider,
    forest_decider,
    forest_settings,
    oob_inputs,
    svm_settings,
)

__all__ = [
    "FallbackOutcomes",
    "evaluate_active",
    "fallback_outcomes",
    "fit_active",
]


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
    acc, std = mean_std(correct.sum(axis=1), t)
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
    labels, classes, y_idx = encode_labels(y)
    A = check_features(X_det, labels.size)
    Xi = A if X_iov is None else check_features(X_iov, labels.size)
    if Xi.shape[1] != A.shape[1]:
        raise DataError("IOV features", f"{Xi.shape[1]} views of IOV features but {A.shape[1]} of detector features",
                        "give both feature arrays the same views, in the same order")
    forest = detector == "forest"
    settings = forest_settings(params, seed) if forest else svm_settings(detector, params, seed)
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
    decider = fold_decider(detector, {"C": settings["C"], "tol": settings["tol"]})
    preds, decs, _ = run_folds(A, labels, y_idx, classes.size, fold_list, decider,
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
    ticker = Ticker(n, progress, "forest on all trials")
    decider = forest_decider(settings, all_data=True, keep_models=True, tick=ticker)
    every = np.arange(m, dtype=np.intp)
    _, _, extras = run_folds(A, labels, y_idx, int(y_idx.max()) + 1, [(every, every[:0])], decider,
                        [f"view {v}" for v in range(n)], None, "forest", n_jobs)
    inp = oob_inputs(np.stack([e["oob"][0] for e in extras], axis=1), y_idx)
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
    labels, classes, y_idx = encode_labels(y)
    views = [str(v) for v in views]
    if len(set(views)) != len(views):
        raise DataError("views", f"view names are not unique: {views}", "give every view its own name")
    A = check_features(X_det, labels.size, views)
    Xi = A if X_iov is None else check_features(X_iov, labels.size, views)
    forest = detector == "forest"
    settings = forest_settings(params, seed) if forest else svm_settings(detector, params, seed)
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
    outer, rep_of, fold_counts = repeat_structure(splits, labels.size)
    _selector(selector_params)._check_params()
    F = len(outer)
    fold_list = list(outer)
    if forest:
        # no inner folds: the outer forests' out-of-bag outputs on the training part stand in for
        # the inner out-of-fold predictions and the calibration (see fit_active)
        inner, inner_ks, cal = [], [], []
        decider = forest_decider(settings, tick=Ticker(n * F, progress, "active forest"))
    else:
        base = inner_seed_base(outer) if seed is None else int(seed)
        inner, inner_ks = inner_splits(y_idx, classes, outer, rep_of, fold_counts, int(inner_repeats), base)
        cal = [_calibration_folds(y_idx[tr], settings) for tr, _ in outer]
        # One pass per view over every fold: outer, then per outer fold its inner and calibration folds.
        pos_inner, pos_cal = [], []
        for f, (tr, _) in enumerate(outer):
            pos_inner.append(len(fold_list))
            fold_list.extend(inner[f])
            pos_cal.append(len(fold_list))
            fold_list.extend([(tr[a], tr[b]) for a, b in (cal[f] or [])])
        decider = fold_decider(detector, {"C": settings["C"], "tol": settings["tol"]})
    if forest and forest_outputs is not None:
        preds, decs, extras = forest_outputs
    else:
        preds, decs, extras = run_folds(A, labels, y_idx, classes.size, fold_list, decider, views,
                                   None if forest else progress, f"active {detector}", n_jobs)
    vp = assemble(classes, y_idx, outer, rep_of, [p[:F] for p in preds], [d[:F] for d in decs])
    R, m = vp.pred.shape[:2]
    nb = len(blist)

    def fold_inputs(f: int) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
        """The selector's training inputs in outer fold f, its inner predictions, and the
        outer test trials' calibrated probabilities (t_te, n, k)."""
        tr, _ = outer[f]
        y_loc = y_idx[tr]
        if forest:
            inp = oob_inputs(np.stack([extras[v]["oob"][f] for v in range(n)], axis=1), y_loc)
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
        mean, std = mean_std(counts[:, None], m)
        return float(mean[0]), float(std[0]), [float(c / m) for c in counts]

    a_acc, a_std, a_rep = figures(active_pred)
    s_acc, s_std, s_rep = figures(static_pred)
    oracle_counts = vp.correct.any(axis=2).sum(axis=1)
    o_mean, o_std = mean_std(oracle_counts[:, None], m)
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
