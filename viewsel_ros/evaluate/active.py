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
model a bundle stores), which is why it lives here beside :func:`evaluate_active`. The training
trials' out-of-fold conclusions (:func:`oof_paths`) are what the success thresholds of a bounded
miss rate (:func:`fit_risk`) and the verdict calibration maps (:func:`fit_verdict_calibration`) are
fitted on, in every outer training part as ``train`` fits them on all trials.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from sklearn.model_selection import StratifiedKFold

from viewsel_ros.errors import ConfigError, DataError
from viewsel_ros.learn import one_blas_thread
from viewsel_ros.learn.active import ActiveSelector, majority_correct
from viewsel_ros.learn.mode import select_mode
from viewsel_ros.learn.risk import (
    DEFAULT_DELTA,
    REPORT_ALPHAS,
    Certificate,
    certify,
    check_risk_params,
    failures_needed,
    grid_counts,
)
from viewsel_ros.learn.smo import platt
from viewsel_ros.learn.static import rank_views
from viewsel_ros.learn.verdict_calibration import CALIBRATED_RANKINGS, VerdictCalibrator
from viewsel_ros.progress import Progress
from viewsel_ros.runtime.fallback import FallbackPath, fallback_path, fallback_predict
from viewsel_ros.runtime.linear import proba_from_decisions
from viewsel_ros.runtime.verdict_calibration import VerdictCalibration
from viewsel_ros.evaluate.calibration import held_out_calibration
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
    resolve_jobs,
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
    "RANKINGS",
    "FallbackOutcomes",
    "evaluate_active",
    "fallback_outcomes",
    "fit_active",
    "fit_risk",
    "fit_verdict_calibration",
    "oof_paths",
    "risk_levels",
]

#: The two rankings a verification can follow: the active selector's (from the IOV image) and the static one.
RANKINGS = ("active", "static")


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


def _selector(selector_params: Mapping[str, Any] | None, threads: int | None = None) -> ActiveSelector:
    """The selector of ``selector_params``; its ``n_jobs`` defaults to ``threads``."""
    p = dict(selector_params or {})
    if threads is not None:
        p.setdefault("n_jobs", threads)
    try:
        return ActiveSelector(**p)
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
        n_jobs: views in parallel (threads; worker processes for the forest, see ``run_folds``), and
            the selector's threads (its ``n_jobs``, unless ``selector_params`` sets it).
        progress: (forest) ``progress(done, total, text)`` after each view's forest.

    Returns:
        ``(selector, info)``; info holds ``correct`` (m, n) majority labels, ``static_rank``,
        ``calib_a``/``calib_b`` (n, n_out), ``folds`` (the k used), ``y_idx`` (m,) and the
        out-of-fold detector outputs the selector learned from, ``oof_pred`` (R, m, n) and
        ``oof_proba`` (R, m, n, k) (what :func:`oof_paths` turns into the risk control's input).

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
    sel = _selector(selector_params, resolve_jobs(n_jobs))
    with one_blas_thread():
        sel.fit(Xi, inp["correct"], inp["static_rank"], y_idx=y_idx, oof_pred=pred_in, oof_proba=inp["proba"])
    info = {"correct": majority_correct(inp["correct"]), "static_rank": inp["static_rank"], "calib_a": inp["calib_a"],
            "calib_b": inp["calib_b"], "folds": k, "y_idx": y_idx, "oof_pred": pred_in, "oof_proba": inp["proba"]}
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
    sel = _selector(selector_params, resolve_jobs(n_jobs))
    with one_blas_thread():
        sel.fit(Xi, inp["correct"], inp["static_rank"], y_idx=y_idx, oof_pred=inp["pred"], oof_proba=inp["proba"])
    info = {"correct": inp["correct"][0], "static_rank": inp["static_rank"], "folds": 0,
            "forests": [e["models"][0] for e in extras], "oob_filled": int(sum(e["oob_filled"] for e in extras)),
            "y_idx": y_idx, "oof_pred": inp["pred"], "oof_proba": inp["proba"]}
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
        uncertain: (B, T) bool: the budget was spent on a success conclusion below the success
            threshold (all False without one).
        confidence: (B, T) the verdict's confidence (the fallback's, at the view it stopped at).
    """

    rank: np.ndarray
    pred: np.ndarray
    n_used: np.ndarray
    views: list[np.ndarray]
    images: np.ndarray
    uncertain: np.ndarray
    confidence: np.ndarray


def fallback_outcomes(selector: ActiveSelector, x_iov: np.ndarray, proba: np.ndarray, pred: np.ndarray,
                      budgets: Sequence[int], *, success: int | None = None,
                      success_thresholds: Mapping[int, float | None] | None = None) -> FallbackOutcomes:
    """The scored path of active selection + fallback on held-out trials: IOV -> ranking -> the
    one fallback rule (:func:`viewsel_ros.runtime.fallback.fallback_predict`) at each budget.

    Args:
        selector: a fitted :class:`~viewsel_ros.learn.active.ActiveSelector`.
        x_iov: (T, D) the trials' IOV features.
        proba: (T, n, k) every view's calibrated probabilities.
        pred: (T, n) every view's decided class index.
        budgets: fallback budgets (1 = plain active selection).
        success: index of the success class (with ``success_thresholds``).
        success_thresholds: {budget: λ} the success gate of each budget (:mod:`viewsel_ros.learn.risk`);
            a budget missing or None: no gate.
    """
    rank = selector.rank(x_iov)
    T = rank.shape[0]
    needs_iov = not selector.context_free_
    nb = len(budgets)
    out_pred = np.empty((nb, T), dtype=np.intp)
    out_used = np.empty((nb, T), dtype=np.intp)
    images = np.empty((nb, T), dtype=np.intp)
    uncertain = np.zeros((nb, T), dtype=bool)
    conf = np.empty((nb, T))
    views = []
    for i, b in enumerate(budgets):
        lam = None if success_thresholds is None else success_thresholds.get(int(b))
        res = fallback_predict(rank, proba, float(selector.thresholds_[b - 1]), int(b), preds_per_view=pred,
                               fusion=selector.fusion, success=success, success_threshold=lam)
        out_pred[i], out_used[i], uncertain[i], conf[i] = res.pred, res.n_used, res.uncertain, res.confidence
        took_iov = (res.views == selector.iov_).any(axis=1)
        images[i] = res.n_used + (needs_iov & ~took_iov)
        views.append(res.views)
    return FallbackOutcomes(rank=rank, pred=out_pred, n_used=out_used, views=views, images=images,
                            uncertain=uncertain, confidence=conf)


# ----------------------------------------------------------------------------- risk control
def risk_levels(max_miss_rate: float | None = None) -> list[float]:
    """The miss rates a report and a bundle certify: :data:`~viewsel_ros.learn.risk.REPORT_ALPHAS`
    and the user's (when set), ascending."""
    levels = {float(a) for a in REPORT_ALPHAS}
    if max_miss_rate:
        levels.add(float(max_miss_rate))
    return sorted(levels)


def oof_paths(selector: ActiveSelector, oof_pred: Any, oof_proba: Any, static_rank: Any) -> dict[str, FallbackPath]:
    """The fallback's out-of-fold conclusions on the training trials after 1..n views, per ranking.

    ``active``: ranked by the selector's out-of-fold ``S`` margins through its score transform and
    stay bonus (:meth:`~viewsel_ros.learn.active.ActiveSelector.oof_rank`: the ranking the
    selector chooses its fallback thresholds on);
    ``static``: ``static_rank`` for every trial. The probabilities and decisions are the detectors'
    out-of-fold ones the selector learned from (``fit_active``'s ``info["oof_pred"]``/``["oof_proba"]``).

    Args:
        selector: the fitted selector.
        oof_pred: ([R,] m, n) out-of-fold class indices. oof_proba: ([R,] m, n, k) their probabilities.
        static_rank: (n,) view indices, best first.

    Returns:
        {ranking: :class:`~viewsel_ros.runtime.fallback.FallbackPath` of R·m rows (repeat-major)}.
    """
    P = np.asarray(oof_proba, dtype=np.float64)
    pr = np.asarray(oof_pred)
    if P.ndim == 3:
        P, pr = P[None], pr[None]
    R, m, n, k = P.shape
    ranks = {"active": np.tile(selector.oof_rank(), (R, 1)),
             "static": np.tile(np.asarray(static_rank, dtype=np.intp), (R * m, 1))}
    return {name: fallback_path(r, P.reshape(R * m, n, k), pr.reshape(R * m, n).astype(np.intp), selector.fusion)
            for name, r in ranks.items()}


def fit_risk(paths: Mapping[str, FallbackPath], y_idx: Any, success: int, thresholds: Any,
             budgets: Mapping[str, Sequence[int]], alphas: Sequence[float], delta: float = DEFAULT_DELTA,
             max_error: float | None = None) -> dict[str, dict[int, dict[float, Certificate]]]:
    """Learn then Test (:mod:`viewsel_ros.learn.risk`) for every ranking, budget and miss rate.

    Args:
        paths: :func:`oof_paths`. y_idx: (m,) true class indices. success: the success class's index.
        thresholds: (n,) the fallback threshold of each budget (``ActiveSelector.thresholds_``).
        budgets: {ranking: budgets to certify}. alphas: miss rates. delta, max_error: see the module.

    Returns:
        {ranking: {budget: {alpha: Certificate}}}.
    """
    yi = np.asarray(y_idx)
    m = yi.size
    out: dict[str, dict[int, dict[float, Certificate]]] = {}
    for name, bs in budgets.items():
        path = paths[name]
        R, n = path.pred.shape[0] // m, path.pred.shape[1]
        out[name] = {}
        for b in bs:
            counts = grid_counts(path.pred.reshape(R, m, n), path.confidence.reshape(R, m, n), yi,
                                 success=int(success), threshold=float(np.asarray(thresholds)[int(b) - 1]),
                                 budget=int(b))
            out[name][int(b)] = {float(a): certify(counts, a, delta, max_error) for a in alphas}
    return out


def fit_verdict_calibration(paths: Mapping[str, FallbackPath], y_idx: Any, thresholds: Any,
                            budgets: Mapping[str, Sequence[int]]) -> VerdictCalibration:
    """The verdict calibration maps (:mod:`viewsel_ros.learn.verdict_calibration`) of the given rankings and budgets.

    Fitted on the same out-of-fold conclusions as :func:`fit_risk` (``paths``: :func:`oof_paths`),
    stopped by the one rule at each budget's fallback threshold: what ``train`` stores and what
    every outer fold of :func:`evaluate_active` fits on its training part (both for the rankings of
    :data:`~viewsel_ros.learn.verdict_calibration.CALIBRATED_RANKINGS`).

    Args:
        paths: :func:`oof_paths`. y_idx: (m,) true class indices.
        thresholds: (n,) the fallback threshold of each budget (``ActiveSelector.thresholds_``).
        budgets: {ranking: budgets to fit}.

    Returns:
        The runtime :class:`~viewsel_ros.runtime.verdict_calibration.VerdictCalibration` of the maps
        (what a bundle stores, ``to_manifest()``; ``apply`` reports raw confidences through them).
    """
    yi = np.asarray(y_idx)
    m = yi.size
    maps = {}
    for name, bs in budgets.items():
        path = paths[name]
        R, n = path.pred.shape[0] // m, path.pred.shape[1]
        maps[name] = {int(b): VerdictCalibrator().fit(path.pred.reshape(R, m, n), path.confidence.reshape(R, m, n), yi,
                                                      threshold=float(np.asarray(thresholds)[int(b) - 1]),
                                                      budget=int(b)).map_
                      for b in bs}
    return VerdictCalibration(maps)


def _risk_setup(success_class: str | None, classes: np.ndarray, risk: Mapping[str, Any] | None
                ) -> dict[str, Any] | None:
    """The risk section's settings, or None when there is no success class among the classes."""
    r = dict(risk or {})
    alpha = r.get("max_miss_rate") or None
    delta = float(r.get("delta", DEFAULT_DELTA) or DEFAULT_DELTA)
    max_error = r.get("max_error")
    names = [str(c) for c in classes]
    if success_class is None or str(success_class) not in names:
        if alpha is not None:
            raise DataError("--max-miss-rate", f"the success class {success_class!r} is not among the classes {names}",
                            "set success_class in the views file to the class a verified task has")
        return None
    if alpha is not None or max_error is not None:
        if alpha is None:
            raise ConfigError("--max-error", "is tested together with a miss rate", "give --max-miss-rate too")
        check_risk_params(alpha, delta, max_error, "--max-miss-rate")
    else:
        check_risk_params(REPORT_ALPHAS[0], delta, None, "--risk-delta")
    return {"success": names.index(str(success_class)), "success_class": str(success_class),
            "alphas": risk_levels(alpha), "alpha": None if alpha is None else float(alpha), "delta": delta,
            "max_error": None if max_error is None else float(max_error)}


def _risk_modes(blist: Sequence[int], cap: int) -> list[tuple[str, int]]:
    return [("static", 1), ("active", 1)] + [("active+fallback", b) for b in blist if 2 <= b <= cap]


def _fold_risk(sel: ActiveSelector, inp: Mapping[str, np.ndarray], paths: Mapping[str, FallbackPath],
               y_loc: np.ndarray, x_iov_te: np.ndarray, proba_te: np.ndarray, pred_te: np.ndarray, y_te: np.ndarray,
               modes: Sequence[tuple[str, int]], setup: Mapping[str, Any]) -> dict[str, Any]:
    """One outer fold: λ fitted on the training part exactly as ``train`` fits it (its out-of-fold
    conclusions ``paths``, :func:`oof_paths`), applied to the test trials; the test counts per mode and miss rate."""
    s = int(setup["success"])
    budgets = {"static": [1], "active": sorted({b for mode, b in modes if mode != "static"})}
    certs = fit_risk(paths, y_loc, s, sel.thresholds_, budgets, setup["alphas"], setup["delta"], setup["max_error"])
    static_rank_te = np.tile(np.asarray(inp["static_rank"], dtype=np.intp), (y_te.size, 1))

    def run(mode: str, b: int, lam: float | None) -> tuple[np.ndarray, np.ndarray]:
        if mode == "static":
            res = fallback_predict(static_rank_te, proba_te, float(sel.thresholds_[b - 1]), b, preds_per_view=pred_te,
                                   fusion=sel.fusion, success=s, success_threshold=lam)
            return res.pred, res.uncertain
        fo = fallback_outcomes(sel, x_iov_te, proba_te, pred_te, [b], success=s,
                               success_thresholds=None if lam is None else {b: lam})
        return fo.pred[0], fo.uncertain[0]

    fail = y_te != s

    def counts(pred: np.ndarray, unc: np.ndarray) -> dict[str, int]:
        ans = ~unc
        return {"trials": int(y_te.size), "failed": int(fail.sum()), "answered": int(ans.sum()),
                "misses": int((ans & fail & (pred == s)).sum()), "wrong": int((ans & (pred != y_te)).sum())}

    out: dict[str, Any] = {}
    for mode, b in modes:
        ranking = "static" if mode == "static" else "active"
        p0, u0 = run(mode, b, None)
        levels = {}
        for a in setup["alphas"]:
            c = certs[ranking][b][a]
            entry: dict[str, Any] = {"certified": c.certified, "lambda": c.threshold, "train_failed": c.n_fail}
            if c.certified:
                entry.update(counts(*run(mode, b, c.threshold)))
            levels[a] = entry
        out[f"{mode}/{b}"] = {"ungated": counts(p0, u0), "levels": levels}
    return out


def _ratio(a: int, b: int) -> float | None:
    return None if b == 0 else float(a / b)


def _risk_section(folds: Sequence[Mapping[str, Any]], modes: Sequence[tuple[str, int]], setup: Mapping[str, Any]
                  ) -> dict[str, Any]:
    """Pool the outer folds' risk counts into the report's ``risk`` entry of one detector."""
    F = len(folds)
    entries = []
    for mode, b in modes:
        key = f"{mode}/{b}"
        ung = {k: sum(f[key]["ungated"][k] for f in folds) for k in ("trials", "failed", "misses", "wrong")}
        levels = {}
        for a in setup["alphas"]:
            per = [f[key]["levels"][a] for f in folds]
            cert = [e for e in per if e["certified"]]
            tot = {k: sum(e[k] for e in cert) for k in ("trials", "failed", "answered", "misses", "wrong")}
            lams = [float(e["lambda"]) for e in cert]
            levels[f"{a:g}"] = {
                "folds": F, "folds_certified": len(cert),
                "certified_in_fold": [bool(e["certified"]) for e in per],
                "miss_rate": _ratio(tot["misses"], tot["failed"]),
                "answered": _ratio(tot["answered"], tot["trials"]),
                "error_among_answered": _ratio(tot["wrong"], tot["answered"]),
                "test_trials": tot["trials"], "test_failed": tot["failed"], "misses": tot["misses"],
                "lambda_median": float(np.median(lams)) if lams else None,
                "lambda_range": [float(min(lams)), float(max(lams))] if lams else None,
                "train_failed_median": float(np.median([e["train_failed"] for e in per])),
                "failures_needed": failures_needed(a, setup["delta"]),
            }
        entries.append({"mode": mode, "budget": int(b),
                        "ungated": {"miss_rate": _ratio(ung["misses"], ung["failed"]),
                                    "error": _ratio(ung["wrong"], ung["trials"]), "test_failed": ung["failed"],
                                    "test_trials": ung["trials"]},
                        "levels": levels})
    return {"success_class": setup["success_class"], "delta": setup["delta"], "max_error": setup["max_error"],
            "max_miss_rate": setup["alpha"], "alphas": [f"{a:g}" for a in setup["alphas"]],
            "procedure": "Learn then Test, binomial tail p-values, fixed-sequence over the success threshold",
            "note": ("on the outer held-out folds: the success threshold of each fold is fitted on its training "
                     "part's out-of-fold conclusions, as train fits it, and applied to its test trials; miss rate = "
                     "failed test trials called success / failed test trials, answered = verdicts given / test "
                     "trials, over the folds where the level was certified (each trial once per repeat)"),
            "modes": entries}


def evaluate_active(X_det: np.ndarray, y: Any, views: Sequence[str], splits: Splits | None = None, *,
                    X_iov: np.ndarray | None = None, detector: str = "svm", params: Mapping[str, Any] | None = None,
                    static_result: Mapping[str, Any] | None = None, generic_views: Sequence[str] = (),
                    budgets: Sequence[int] | None = None, mode_max_budget: int | None = None,
                    folds: int = 10, repeats: int = 10,
                    seed: int | None = None, inner_repeats: int = 1,
                    selector_params: Mapping[str, Any] | None = None, mode_margin: float = 0.01,
                    mode_z: float = 2.0, progress: Progress | None = None, n_jobs: int | None = None,
                    return_predictions: bool = False, static_outputs: tuple | None = None,
                    return_model: bool = False, success_class: str | None = None,
                    risk: Mapping[str, Any] | None = None) -> dict[str, Any]:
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
        n_jobs: parallel threads (forest: worker processes) for the per-view CV pass (None: min(2, CPUs)); the outer folds'
            selectors are fitted one after the other (their many small array operations hold
            the GIL, so threads would only slow them down), each with that many threads for its
            fold Gram matrices and SVM duals (its ``n_jobs``, unless ``selector_params`` sets it).
            Results do not depend on it.
        static_outputs: the ``(preds, decisions, extras)`` of a previous :func:`evaluate_static` on
            the same splits, seed, ``inner_repeats`` and detector parameters (its ``"_outputs"``):
            its fits are not repeated here. The forests of the outer folds are then not grown
            twice; the SVM's outer and inner folds are not fitted twice (only the calibration folds
            are), with the same results.
        return_model: also return :func:`fit_active`'s ``(selector, info)`` on all trials under
            ``"_model"`` (what ``viewsel train`` stores; info of the forest holds its forests).
        success_class: the class a verified task has; with it (and when it is one of the classes)
            the result gets ``risk``: per mode (static, active, active+fallback at each budget up to
            ``mode_max_budget``) and miss rate (:data:`~viewsel_ros.learn.risk.REPORT_ALPHAS` and
            the user's), the held-out miss rate, answered fraction and error among answered of the
            success threshold fitted in each outer training part (:func:`fit_risk`), with the folds
            where the level could be certified.
        risk: ``{"max_miss_rate": α or None, "delta": δ, "max_error": E or None}``: the user's level.
        return_predictions: also return, under ``"_predictions"`` (not JSON-serialisable), the
            outer :class:`ViewPredictions` (``vp``) and (R, m) arrays ``ocv``, ``active_pred``,
            ``static_pred``, ``fallback_pred``/``views_used``/``images`` {budget: (R, m)},
            ``iov_per_fold`` (F,), ``confidence`` {``static``, ``active``: (R, m), ``fallback``:
            {budget: (R, m)}} (each verdict's reported confidence: its raw one through the verdict
            calibration map fitted on the outer training part, as the ``calibration`` entry bins it)
            and ``raw_confidence`` (the same, raw: what the fallback rule decides on).

    Returns:
        A JSON-ready dict with (at least) ``accuracy`` (nested active), ``std`` (across repeats),
        ``repeat_accuracies``, ``iov`` (the IOV of the all-data model), ``iov_errors``,
        ``iov_chosen`` {view: outer folds}, ``ocv_counts`` {view: test predictions},
        ``one_image_rate``, ``stay_bonus`` (the all-data model's stay bonus), ``stay_bonus_median``
        (over the outer folds' selectors), ``static_ocv_rate`` (fraction of outer test predictions
        whose OCV is the fold's static top view), ``oracle_accuracy``/``oracle_std``,
        ``static_accuracy``/``static_std``/``static_repeat_accuracies``, ``fallback`` {budget:
        accuracy}, ``fallback_std``, ``fallback_repeat_accuracies``, ``mean_views_used`` and
        ``mean_images`` {budget: mean},
        ``fallback_threshold`` {budget: threshold of the all-data model}, ``fallback_thresholds_chosen``
        {budget: {threshold: outer folds}}, ``generic_view_accuracy`` {view: accuracy} (when generic
        views exist), ``mean_view_accuracy``, ``mode`` {mode, budget, reason, gains}, ``repeats``,
        ``folds``, ``inner_folds``, ``selector`` (its parameters), ``iov_features_separate``,
        ``calibration`` (:func:`~viewsel_ros.evaluate.calibration.calibration_entry`: reliability bins,
        ECE and MCE of the outer held-out verdicts' reported confidences — each outer training part
        fits the verdict calibration map (:func:`fit_verdict_calibration`) on its out-of-fold
        conclusions, as ``train`` does, and it is applied to its test trials — with the raw
        confidences' figures under ``raw``; static, active and fallback by budget).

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
    risk_setup = _risk_setup(success_class, classes, risk)
    cap = n if mode_max_budget is None else int(mode_max_budget)
    risk_modes = _risk_modes(blist, cap)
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
        # One pass per view over every fold: the outer folds and every outer fold's inner folds
        # (evaluate_static's list, in its order), then every outer fold's calibration folds.
        pos_inner, pos_cal = [], []
        for f in range(F):
            pos_inner.append(len(fold_list))
            fold_list.extend(inner[f])
        for f, (tr, _) in enumerate(outer):
            pos_cal.append(len(fold_list))
            fold_list.extend([(tr[a], tr[b]) for a, b in (cal[f] or [])])
        decider = fold_decider(detector, {"C": settings["C"], "tol": settings["tol"]})
    fitted = 0  # folds whose outputs come from static_outputs
    if static_outputs is not None:
        fitted = F if forest else (pos_cal[0] if F else 0)
        got = len(static_outputs[0][0]) if static_outputs[0] else 0
        if len(static_outputs[0]) != n or got != fitted or (not forest and static_outputs[1] is None):
            raise DataError("static_outputs", f"they hold {len(static_outputs[0])} views x {got} folds of "
                            f"{'decisions' if static_outputs[1] is not None else 'predictions only'}; these splits "
                            f"need {n} views x {fitted} folds with decisions",
                            "pass the '_outputs' of evaluate_static on the same splits, seed, inner_repeats and "
                            "detector parameters")
    if fitted == len(fold_list):
        preds, decs, extras = static_outputs
    else:
        preds, decs, extras = run_folds(A, labels, y_idx, classes.size, fold_list[fitted:], decider, views,
                                        None if forest else progress, f"active {detector}", n_jobs)
        if fitted:
            preds = [list(static_outputs[0][v]) + preds[v] for v in range(n)]
            decs = [list(static_outputs[1][v]) + decs[v] for v in range(n)]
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
        sel = _selector(selector_params, resolve_jobs(n_jobs))
        sel.fit(Xi[tr], inp["correct"], inp["static_rank"], y_idx=y_loc, oof_pred=pred_in, oof_proba=inp["proba"])
        r = rep_of[f]
        rank = sel.rank(Xi[te, sel.iov_])
        pred_te = vp.pred[r, te].astype(np.intp)  # (t_te, n)
        rows = np.arange(te.size)
        fb = fallback_outcomes(sel, Xi[te, sel.iov_], proba_te, pred_te, blist)
        st = int(inp["static_rank"][0])
        # the training part's out-of-fold conclusions: what the risk control and the verdict calibration
        # map are fitted on, exactly as train fits them on all trials
        paths = oof_paths(sel, pred_in, inp["proba"], inp["static_rank"])
        vc = fit_verdict_calibration(paths, y_loc, sel.thresholds_, {r: blist for r in CALIBRATED_RANKINGS})
        followed = "static" if sel.context_free_ else "active"  # the ranking the verifier reports as (no IOV image)
        raw = {"static_conf": proba_te[rows, st, pred_te[:, st]],
               "active_conf": proba_te[rows, rank[:, 0], pred_te[rows, rank[:, 0]]], "fb_conf": fb.confidence}
        out = {"iov": sel.iov_, "ocv": rank[:, 0], "static": st, "stay_bonus": sel.stay_bonus_,
               "active": pred_te[rows, rank[:, 0]], "fb_pred": fb.pred, "fb_used": fb.n_used, "fb_img": fb.images,
               "thresholds": sel.thresholds_[np.asarray(blist) - 1],
               # the verdicts' raw confidences (the calibrated probability of the decided class: static,
               # active; the fallback's fused confidence) and the reported ones (this part's verdict
               # calibration applied to them, as the verifier applies the bundle's), for the calibration entry
               "mapped": {"static": vc.get("static", 1) is not None, "active": vc.get(followed, 1) is not None},
               "raw": raw, "static_conf": vc.apply(raw["static_conf"], "static", 1),
               "active_conf": vc.apply(raw["active_conf"], followed, 1),
               "fb_conf": np.stack([vc.apply(raw["fb_conf"][i], followed, b) for i, b in enumerate(blist)])}
        if risk_setup is not None:  # the success threshold fitted on this training part, scored on its test trials
            out["risk"] = _fold_risk(sel, inp, paths, y_loc, Xi[te, sel.iov_], proba_te, pred_te, y_idx[te],
                                     risk_modes, risk_setup)
        return out

    results: list[dict[str, Any] | None] = [None] * F
    with one_blas_thread():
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
    conf = {"static": np.empty((R, m)), "active": np.empty((R, m)), "fallback": np.empty((nb, R, m))}
    raw_conf = {"static": np.empty((R, m)), "active": np.empty((R, m)), "fallback": np.empty((nb, R, m))}
    iovs = np.empty(F, dtype=np.intp)
    stayed = np.empty((R, m), dtype=bool)  # the OCV is the fold's static top view
    bonuses = np.empty(F)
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
        conf["static"][r, te], conf["active"][r, te] = res["static_conf"], res["active_conf"]
        conf["fallback"][:, r, te] = res["fb_conf"]
        raw_conf["static"][r, te], raw_conf["active"][r, te] = res["raw"]["static_conf"], res["raw"]["active_conf"]
        raw_conf["fallback"][:, r, te] = res["raw"]["fb_conf"]
        iovs[f] = res["iov"]
        stayed[r, te] = res["ocv"] == res["static"]
        bonuses[f] = res["stay_bonus"]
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
        "stay_bonus": float(full.stay_bonus_),
        "stay_bonus_median": float(np.median(bonuses)),
        "static_ocv_rate": float(stayed.mean()),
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
        "selector": {k: (list(v) if isinstance(v, tuple) else v) for k, v in full.get_params().items()
                     if k != "n_jobs"},  # the parameters that make the result
        "iov_features_separate": X_iov is not None,
        "calibration": held_out_calibration(
            y_idx, (conf["static"], static_pred), (conf["active"], active_pred),
            {b: (conf["fallback"][i], fb_pred[i]) for i, b in enumerate(blist)}, mode=mode, cap=cap, forest=forest,
            raw={"static": raw_conf["static"], "active": raw_conf["active"],
                 "fallback": {b: raw_conf["fallback"][i] for i, b in enumerate(blist)}},
            mapped={"static": any(r["mapped"]["static"] for r in results if r is not None),
                    **dict.fromkeys(("active", "fallback"), any(r["mapped"]["active"] for r in results if r is not None))}),
    }
    if risk_setup is not None:
        result["risk"] = _risk_section([r["risk"] for r in results if r is not None], risk_modes, risk_setup)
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
            "images": {b: fb_img[i] for i, b in enumerate(blist)}, "iov_per_fold": iovs,
            "confidence": {"static": conf["static"], "active": conf["active"],
                           "fallback": {b: conf["fallback"][i] for i, b in enumerate(blist)}},
            "raw_confidence": {"static": raw_conf["static"], "active": raw_conf["active"],
                               "fallback": {b: raw_conf["fallback"][i] for i, b in enumerate(blist)}}}
    return result
