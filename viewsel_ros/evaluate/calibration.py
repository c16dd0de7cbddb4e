"""Does a confidence mean what it says? Reliability bins and calibration errors of held-out verdicts.

A verdict comes with a confidence ``c`` (the calibrated probability of the class it decided). It is
*calibrated* when, among the verdicts given with confidence about ``c``, a share ``c`` is right.
:func:`reliability` measures that on (confidence, correct) pairs:

* **bins**: ``bins`` equal-width intervals of [0, 1]; a confidence ``c`` falls in bin
  ``min(floor(c * bins), bins - 1)`` (so bin ``b`` is ``[b/B, (b+1)/B)`` and the last one also holds
  ``c = 1``). Per bin: the number of verdicts ``n_b``, their mean confidence ``conf_b`` and the share
  of them that were right ``acc_b``.
* **ECE**, the expected calibration error: ``sum_b (n_b / N) |acc_b - conf_b|`` over the non-empty bins
  (the gap between the diagonal and the reliability diagram, weighted by how many verdicts it concerns).
* **MCE**, the maximum calibration error: ``max_b |acc_b - conf_b|`` over the non-empty bins.

Both are 0 for perfect calibration, but not for a perfectly calibrated model scored on a finite
sample: with ``n_b`` verdicts in a bin ``acc_b`` is a binomial share and differs from ``conf_b`` by
about ``sqrt(conf_b (1 - conf_b) / n_b)``. ``ece_noise`` is that floor: the expected ECE of a
perfectly calibrated predictor with the same bins, ``sum_b (n_b / N) sqrt(2 conf_b (1 - conf_b) / (pi n_b))``
(the mean absolute deviation of a binomial share, normal approximation), treating the pairs as
independent (``test/test_calibration.py`` derives the high-probability bound it asserts).

:func:`calibration_entry` is the report's ``calibration`` entry of one detector: the reliability of
the verdicts that the outer held-out trials of the nested cross-validation got in each mode (static,
active, active+fallback at every budget), of the confidence each verdict reports and (``raw``) of
the raw confidence the fallback rule decided on. :func:`viewsel_ros.evaluate.active.evaluate_active`
builds it (:func:`held_out_calibration`) from the same calibrated probabilities of the held-out
trials it scores (``proba_te`` of each outer fold), the verdict calibration maps each outer training
part fits (:func:`~viewsel_ros.evaluate.active.fit_verdict_calibration`) and the same verdicts its
accuracies count; nothing here computes a probability.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from viewsel_ros.errors import ConfigError, DataError

__all__ = [
    "DEFAULT_BINS",
    "bin_index",
    "calibration_entry",
    "held_out_calibration",
    "reliability",
]

#: Equal-width bins of [0, 1] of the reliability diagram.
DEFAULT_BINS = 10


def _check_bins(bins: Any) -> int:
    if isinstance(bins, bool) or not isinstance(bins, (int, np.integer)) or bins < 1:
        raise ConfigError("calibration bins", f"must be an integer >= 1, got {bins!r}", f"use {DEFAULT_BINS}")
    return int(bins)


def bin_index(confidence: Any, bins: int = DEFAULT_BINS) -> np.ndarray:
    """The reliability bin of each confidence: ``min(floor(c * bins), bins - 1)`` (intp, same shape).

    Raises:
        ConfigError: ``bins`` is not an integer >= 1.
    """
    B = _check_bins(bins)
    c = np.asarray(confidence, dtype=np.float64)
    return np.minimum(np.floor(c * B), B - 1).astype(np.intp)


def reliability(confidence: Any, correct: Any, bins: int = DEFAULT_BINS, *, where: str = "calibration"
                ) -> dict[str, Any]:
    """Reliability bins, ECE and MCE of (confidence, correct) pairs (see the module doc).

    Args:
        confidence: confidences in [0, 1], any shape (flattened).
        correct: whether each verdict was right (bool or 0/1), the same shape.
        bins: equal-width bins of [0, 1].
        where: names the pairs in an error message.

    Returns:
        A JSON-ready dict: ``n``, ``bins`` (a list of ``bins`` entries ``{"lo", "hi", "count",
        "confidence", "accuracy"}``; the last two are None for an empty bin), ``ece``, ``mce``,
        ``ece_noise`` (see the module doc), ``mean_confidence`` and ``accuracy`` (over all pairs).

    Raises:
        DataError: no pairs, shapes that differ, a confidence outside [0, 1] or not finite.
        ConfigError: ``bins`` is not an integer >= 1.
    """
    B = _check_bins(bins)
    c = np.asarray(confidence, dtype=np.float64)
    ok = np.asarray(correct)
    if c.shape != ok.shape:
        raise DataError(where, f"{c.size} confidences {c.shape} but {ok.size} correctness flags {ok.shape}",
                        "pass one correctness flag per confidence")
    c, ok = c.ravel(), ok.ravel()
    if c.size == 0:
        raise DataError(where, "no (confidence, correct) pairs", "score at least one held-out verdict")
    if ok.dtype != bool:
        if ok.dtype.kind not in "iuf" or not np.isin(ok, (0, 1)).all():
            raise DataError(where, "correctness flags must be booleans or 0/1", "pass `predicted == truth`")
        ok = ok.astype(bool)
    bad = ~np.isfinite(c) | (c < 0.0) | (c > 1.0)
    if bad.any():
        raise DataError(where, f"{int(bad.sum())} confidence(s) outside [0, 1] or not finite "
                        f"(first: {float(c[np.argmax(bad)])!r})", "pass the calibrated probability of the decided class")
    idx = bin_index(c, B)
    count = np.bincount(idx, minlength=B)
    sum_c = np.bincount(idx, weights=c, minlength=B)
    sum_ok = np.bincount(idx, weights=ok.astype(np.float64), minlength=B)
    full = count > 0
    conf_b = np.divide(sum_c, count, out=np.zeros(B), where=full)
    acc_b = np.divide(sum_ok, count, out=np.zeros(B), where=full)
    gap = np.abs(acc_b - conf_b)
    n = int(c.size)
    return {
        "n": n,
        "bins": [{"lo": b / B, "hi": (b + 1) / B, "count": int(count[b]),
                  "confidence": float(conf_b[b]) if full[b] else None,
                  "accuracy": float(acc_b[b]) if full[b] else None} for b in range(B)],
        "ece": float(np.sum(count[full] * gap[full]) / n),
        "mce": float(gap[full].max()),
        "ece_noise": float(np.sum(np.sqrt(2.0 * count[full] * conf_b[full] * (1.0 - conf_b[full]) / np.pi)) / n),
        "mean_confidence": float(c.mean()),
        "accuracy": float(ok.mean()),
    }


def calibration_entry(static: tuple[Any, Any] | None, active: tuple[Any, Any] | None,
                      fallback: Mapping[int, tuple[Any, Any]] | None = None, *, bins: int = DEFAULT_BINS,
                      budget: int | None = None, confidence_from: str = "",
                      raw: Mapping[str, Any] | None = None, mapped: Mapping[str, bool] | None = None
                      ) -> dict[str, Any]:
    """The report's ``calibration`` entry of one detector.

    Args:
        static, active: ``(confidence, correct)`` of the outer held-out verdicts of static and plain
            active selection (e.g. (R, m) arrays: every trial once per repeat), or None: the
            confidence each verdict reports.
        fallback: {budget: (confidence, correct)} of active+fallback.
        bins: equal-width bins of [0, 1].
        budget: the fallback budget the report shows (the mode's, or the largest a robot is offered).
        confidence_from: how the confidences were made (written under ``"confidence_from"``).
        raw: the same verdicts' raw confidences (before the verdict calibration map),
            ``{"static": c, "active": c, "fallback": {budget: c}}`` (any part may be missing);
            each given one is binned against the same correctness flags under the mode's ``"raw"``.
        mapped: ``{"static", "active", "fallback": bool}``: whether the mode's reported confidence went
            through a verdict calibration map (written as the mode's ``"verdict_map"``; None: not said).

    Returns:
        ``{"bins", "static", "active", "fallback" {budget: reliability}, "budget", "confidence_from",
        "note"}`` (each mode a :func:`reliability` dict, with ``"raw"`` a :func:`reliability` dict of
        the raw confidences when given and ``"verdict_map"`` when ``mapped`` says; absent modes left out).
    """
    B = _check_bins(bins)
    raw = dict(raw or {})
    raw_fb = dict(raw.get("fallback") or {})
    mapped = dict(mapped or {})

    def rel(pair: tuple[Any, Any], raw_conf: Any, key: str, where: str) -> dict[str, Any]:
        out = reliability(*pair, bins=B, where=where)
        if raw_conf is not None:
            out["raw"] = reliability(raw_conf, pair[1], bins=B, where=f"{where} (raw)")
        if key in mapped:
            out["verdict_map"] = bool(mapped[key])
        return out

    out: dict[str, Any] = {"bins": B}
    if static is not None:
        out["static"] = rel(static, raw.get("static"), "static", "calibration: static")
    if active is not None:
        out["active"] = rel(active, raw.get("active"), "active", "calibration: active")
    if fallback:
        out["fallback"] = {str(b): rel(fallback[b], raw_fb.get(b), "fallback", f"calibration: fallback budget {b}")
                           for b in sorted(fallback)}
    if budget is not None:
        out["budget"] = int(budget)
    if confidence_from:
        out["confidence_from"] = str(confidence_from)
    out["note"] = ("outer held-out folds of the nested cross-validation: every trial once per repeat, the "
                   "confidence of the verdict it got against whether it was right; " +
                   ("the confidence reported (the raw one — static, active: the calibrated probability of the "
                    "class the view's detector decided; active+fallback: the fused confidence at the view the "
                    "fallback stopped at — through the verdict calibration map fitted on the outer training "
                    "part's out-of-fold conclusions), the raw one's figures under 'raw'; " if raw else
                    "static, active: the calibrated probability of the class the view's detector decided; "
                    "active+fallback: the fused confidence at the view the fallback stopped at; ")
                   + f"{B} equal-width bins")
    return out


def held_out_calibration(y_idx: Any, static: tuple[Any, Any], active: tuple[Any, Any],
                         fallback: Mapping[int, tuple[Any, Any]], *, mode: Mapping[str, Any], cap: int,
                         forest: bool = False, bins: int = DEFAULT_BINS,
                         raw: Mapping[str, Any] | None = None, mapped: Mapping[str, bool] | None = None
                         ) -> dict[str, Any]:
    """:func:`calibration_entry` of the nested evaluation's outer held-out verdicts.

    Args:
        y_idx: (m,) true class indices.
        static, active: ``(confidence, predicted)``, each (R, m): every trial's verdict in every repeat,
            with the confidence it reports.
        fallback: {budget: (confidence, predicted)} (budgets >= 2 are kept).
        mode: the mode choice (``{"mode", "budget", ...}``); its budget is the one shown when it is
            active+fallback, otherwise the largest budget <= ``cap``.
        cap: the largest budget the mode choice was offered.
        forest: the raw confidences are forest probabilities (not Platt sigmoids).
        bins: equal-width bins of [0, 1].
        raw: the raw confidences ``{"static", "active": (R, m), "fallback": {budget: (R, m)}}`` when the
            reported ones went through the verdict calibration map (see :func:`calibration_entry`).
        mapped: which modes' reported confidences went through a map (see :func:`calibration_entry`).
    """
    y = np.asarray(y_idx)[None, :]
    shown = [int(b) for b in fallback if 2 <= int(b) <= cap]
    budget = int(mode["budget"]) if mode.get("mode") == "active+fallback" else (max(shown) if shown else None)
    source = ("the forests' class probabilities (mean of the trees' leaves)" if forest else
              "Platt sigmoids fitted on out-of-fold margins inside each outer training part")
    if raw is not None:
        source = (f"{source} (raw), then, where the mode has one, the verdict calibration map of its ranking and "
                  "budget, fitted on the outer training part's out-of-fold conclusions as train fits it")
    return calibration_entry(
        (static[0], np.asarray(static[1]) == y), (active[0], np.asarray(active[1]) == y),
        {int(b): (c, np.asarray(p) == y) for b, (c, p) in fallback.items() if int(b) >= 2}, bins=bins, budget=budget,
        confidence_from=source, raw=raw, mapped=mapped)
