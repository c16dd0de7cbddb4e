"""The paper's ablation (Tables I-III): every backbone x layer scored on the same paired splits, and
the nested choice among them (``train --features auto``).

A *combination* is one backbone and one vector feature kind (``efficientnet_lite0/pooled``,
``efficientnet_lite2/pooled+stage6``). :func:`ablation_table` takes, per combination, the SVM's
:func:`~viewsel_ros.evaluate.static.evaluate_static` result (with its predictions) and optionally
its :func:`~viewsel_ros.evaluate.active.evaluate_active` result, all on the same outer splits, and
builds the table: rows the views, columns the combinations, the mean view, the best view, nested
static and nested active at the bottom, and every column's paired difference to the first (the
reference) with its standard error.

**Paired differences.** The same splits give every combination's figure in every repeat, so the
difference per repeat removes the split-to-split variation they share; the standard error is that
of the mean of the R per-repeat differences (:func:`~viewsel_ros.learn.mode.paired_gain`, the rule
the mode choice uses). Repeats reuse the same trials, so it is optimistic: a difference within two
standard errors is not established.

**The nested choice** (``auto``, :func:`choose_combination`). Inside each outer training part, the
view of every combination was chosen by an inner CV (:mod:`viewsel_ros.evaluate.static`). The
combination is the one with the highest inner accuracy *averaged over the views*, kept over the
first (the default: list it first, and the cheaper ones before the dearer) only when it beats it
by more than :data:`AUTO_MARGIN`; then its view by the static rule. The mean over views is a much
steadier figure than any single view's: choosing the best of all (combination, view) pairs at once
is the winner's curse (on ``bags/insertion_40``, 12 combinations × 21 views, it scored 73.5 %
nested against the default's 82.2 %). The chosen pair's detector, trained on the outer training
part, is scored on the outer test part, so the figure is honest about having chosen. On all trials
the same rule over the full CV picks what ``train`` keeps (``choice``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from viewsel_ros.errors import DataError
from viewsel_ros.evaluate.cv import Splits, mean_std, repeat_structure
from viewsel_ros.learn.mode import paired_gain
from viewsel_ros.learn.static import choose_view

__all__ = ["ABLATION_NOTE", "AUTO_MARGIN", "ablation_table", "choose_combination", "combination_name",
           "kept_combination"]

#: the gain in mean-over-views accuracy another combination needs over the first to be chosen
#: (one point, as the mode choice's margin)
AUTO_MARGIN = 0.01

ABLATION_NOTE = ("paired differences are to the first column, per repeat of the same splits; ± is the standard "
                 "error of their mean across repeats (optimistic: repeats share trials; within 2 SE is not "
                 "established)")


def combination_name(backbone: str, kind: str) -> str:
    """``backbone/kind``: how a combination is named in the report and on the command line's output."""
    return f"{backbone}/{kind}"


def choose_combination(acc: np.ndarray, std: np.ndarray, margin: float = AUTO_MARGIN) -> tuple[int, int]:
    """The nested choice's rule: (combination, view) from per-view CV figures ``acc``, ``std`` (C, n).

    The combination with the highest mean accuracy over views (ties: the earlier) if it beats the
    first by more than ``margin``, else the first; then that combination's view by
    :func:`~viewsel_ros.learn.static.choose_view`.
    """
    means = np.round(np.asarray(acc, dtype=np.float64).mean(axis=1), 12)
    c = int(np.argmax(means))
    if not means[c] > means[0] + margin:
        c = 0
    return c, choose_view(acc[c], std[c])


def kept_combination(static: Mapping[str, Mapping[str, Any]]) -> tuple[int, int]:
    """What ``train`` keeps: :func:`choose_combination` over every combination's per-view CV
    figures on all trials ({combination: evaluate_static result}, in column order)."""
    acc = np.array([[v["accuracy"] for v in r["per_view"].values()] for r in static.values()], dtype=np.float64)
    std = np.array([[v["std"] for v in r["per_view"].values()] for r in static.values()], dtype=np.float64)
    return choose_combination(acc, std)


def _diff(x: Sequence[float], ref: Sequence[float]) -> dict[str, float]:
    g, se = paired_gain(x, ref)
    return {"mean": g, "se": se}


def ablation_table(static: Mapping[str, Mapping[str, Any]], views: Sequence[str], splits: Splits, *,
                   active: Mapping[str, Mapping[str, Any]] | None = None,
                   dims: Mapping[str, int] | None = None) -> dict[str, Any]:
    """The ablation table and the nested choice among combinations.

    Args:
        static: {combination: evaluate_static result with ``return_predictions=True``}, in column
            order (the first is the reference of the paired differences), all on ``splits``.
        views: the view names (rows).
        splits: the outer splits every result was computed on.
        active: {combination: evaluate_active result} on the same splits (the ``active`` row;
            combinations without one show none).
        dims: {combination: feature length}, reported per column.

    Returns:
        A JSON-ready dict: ``columns`` [{name, dim, per_view {view: acc}, mean_view, best_view {view,
        accuracy}, static {accuracy, std}, active {accuracy, std} or None, difference {mean_view,
        best_view, static[, active]: {mean, se}}}], ``reference``, ``auto`` {accuracy, std,
        repeat_accuracies, chosen {combination: outer folds}, choice, choice_view, reason}, ``note``.

    Raises:
        DataError: a result without its predictions, or results of other views or splits.
    """
    names = list(static)
    if not names:
        raise DataError("ablation", "no combination to compare", "pass at least one evaluate_static result")
    views = [str(v) for v in views]
    for c in names:
        r = static[c]
        if "_predictions" not in r or "_inner" not in r:
            raise DataError(f"ablation: {c}", "the static result has no predictions",
                            "call evaluate_static with return_predictions=True")
        if list(r["per_view"]) != views:
            raise DataError(f"ablation: {c}", f"views {list(r['per_view'])} differ from {views}",
                            "evaluate every combination on the same views")
    vps = [static[c]["_predictions"] for c in names]
    m = vps[0].y_idx.size
    outer, rep_of, _ = repeat_structure(splits, m)
    R = vps[0].pred.shape[0]
    if any(vp.pred.shape != vps[0].pred.shape or not np.array_equal(vp.fold, vps[0].fold) for vp in vps):
        raise DataError("ablation", "the combinations were not evaluated on the same splits",
                        "evaluate every combination with the same splits")
    n = len(views)

    def per_repeat(c: str, vp: Any) -> dict[str, np.ndarray]:  # (R,) figures of each summary row
        rep = vp.correct.sum(axis=1) / m  # (R, n) accuracy of each view in each repeat
        r = static[c]
        return {"mean_view": rep.mean(axis=1), "best_view": rep[:, views.index(r["best_view"])],
                "static": np.asarray(r["static"]["repeat_accuracies"])}

    rows = [per_repeat(c, vp) for c, vp in zip(names, vps)]
    ref_active = (active or {}).get(names[0])
    columns = []
    for c, row in zip(names, rows):
        r = static[c]
        diff = {k: _diff(row[k], rows[0][k]) for k in row}
        act = (active or {}).get(c)
        if act is not None and ref_active is not None:
            diff["active"] = _diff(act["repeat_accuracies"], ref_active["repeat_accuracies"])
        columns.append({
            "name": c, "dim": None if dims is None else int(dims[c]),
            "per_view": {v: float(r["per_view"][v]["accuracy"]) for v in views},
            "mean_view": float(r["mean_view_accuracy"]),
            "best_view": {"view": r["best_view"], "accuracy": float(r["best_view_accuracy"])},
            "static": {"accuracy": float(r["static"]["accuracy"]), "std": float(r["static"]["std"])},
            "active": None if act is None else {"accuracy": float(act["accuracy"]), "std": float(act["std"])},
            "difference": diff})

    # The nested choice among (combination, view) pairs, fold by fold.
    C = len(names)
    inner_acc = np.stack([static[c]["_inner"]["accuracy"] for c in names], axis=1)  # (F, C, n)
    inner_sd = np.stack([static[c]["_inner"]["std"] for c in names], axis=1)
    auto_pred = np.empty((R, m), dtype=np.int16)
    chosen = np.empty(len(outer), dtype=np.intp)
    for f, (_, te) in enumerate(outer):
        chosen[f], v = choose_combination(inner_acc[f], inner_sd[f])
        auto_pred[rep_of[f], te] = vps[chosen[f]].pred[rep_of[f], te, v]
    counts = (auto_pred == vps[0].y_idx[None, :]).sum(axis=1)
    a_acc, a_std = mean_std(counts[:, None], m)
    c_all, v_all = kept_combination(static)
    choice, choice_view = names[c_all], views[v_all]
    n_chosen = np.bincount(chosen, minlength=C)
    auto_rep = counts / m
    means = [float(static[c]["mean_view_accuracy"]) for c in names]
    top = int(np.argmax(np.round(means, 12)))
    why = (f"the highest mean accuracy over views ({100 * means[c_all]:.1f} % vs {100 * means[0]:.1f} % for "
           f"{names[0]})" if c_all != 0 else
           f"the first, as no combination's mean accuracy over views beat its {100 * means[0]:.1f} % by more than "
           f"{100 * AUTO_MARGIN:g} point" + (f" (best: {names[top]} {100 * means[top]:.1f} %)" if top != 0 else ""))
    reason = (f"{choice} with view {choice_view}: {why}; the same choice made inside each outer training part "
              f"scores {100 * float(a_acc[0]):.1f} % nested (static {100 * float(static[names[0]]['static']['accuracy']):.1f} % "
              f"with {names[0]}) and kept {choice} in {int(n_chosen[c_all])} of {len(outer)} outer folds")
    auto = {"accuracy": float(a_acc[0]), "std": float(a_std[0]), "repeat_accuracies": [float(a) for a in auto_rep],
            "difference": _diff(auto_rep, rows[0]["static"]),
            "chosen": {names[i]: int(n_chosen[i]) for i in sorted(np.flatnonzero(n_chosen),
                                                                  key=lambda i: (-n_chosen[i], i))},
            "choice": choice, "choice_view": choice_view, "reason": reason}
    return {"reference": names[0], "views": views, "columns": columns, "auto": auto,
            "detector": "svm", "note": ABLATION_NOTE}
