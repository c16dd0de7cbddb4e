"""Choosing the verifier's mode: static, active or active+fallback, from paired nested-CV figures.

A more complex mode (more images per verification) must earn its cost: :func:`select_mode` keeps
the simplest mode that the figures do not clearly beat.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from viewsel_ros.errors import DataError

__all__ = ["MODES", "paired_gain", "select_mode"]

#: Modes :func:`select_mode` chooses from, simplest first.
MODES = ("static", "active", "active+fallback")


def paired_gain(complex_accs: Any, simple_accs: Any) -> tuple[float, float]:
    """Mean of the paired per-repeat differences ``complex - simple`` and its standard error
    (sample std / sqrt(repeats); 0 with one repeat): the same outer splits give both figures."""
    complex_accs, simple_accs = np.asarray(complex_accs, dtype=np.float64), np.asarray(simple_accs, dtype=np.float64)
    d = complex_accs - simple_accs
    se = float(d.std(ddof=1) / np.sqrt(d.size)) if d.size > 1 else 0.0
    return float(d.mean()), se


def _as_accs(a: Any, where: str) -> np.ndarray:
    v = np.atleast_1d(np.asarray(a, dtype=np.float64)).ravel()
    if v.size == 0 or not np.isfinite(v).all():
        raise DataError(where, f"accuracies must be finite numbers, got {a!r}", "pass per-repeat nested accuracies")
    return v


def select_mode(static_accs: Any, active_accs: Any, fallback_accs: Mapping[Any, Any] | None = None, *,
                margin: float = 0.01, z: float = 2.0) -> dict[str, Any]:
    """Choose static, active or active+fallback from paired nested-CV accuracies, preferring simple.

    The candidates are tried from the simplest (static: one image) to the most complex (active:
    one or two images; active+fallback with budget 2, 3, ...: more images). A candidate replaces the
    current choice only if its mean accuracy is at least that of every simpler candidate (also
    the rejected ones: a more complex mode that is worse than a simpler one is never preferred)
    and it beats the current choice by more than ``margin`` *and* by more than ``z`` standard
    errors of the paired per-repeat differences (the same outer splits give every mode's accuracy
    in every repeat, so the difference removes the split-to-split variation both modes share).
    Why both: repeats reuse the same trials, so the standard error across repeats is optimistic and
    alone would let a lucky +0.5 point win; a fixed margin alone ignores how noisy the data are.
    One point is the smallest gain worth a second camera pose, and below one trial per repeat for
    up to 100 trials. With one repeat (no standard error) only the margin applies.

    Args:
        static_accs: per-repeat nested accuracies of static selection (or one number).
        active_accs: the same for active selection (same splits, same order).
        fallback_accs: {budget: per-repeat accuracies} of active+fallback (budget 1 is active
            itself and is ignored).
        margin: smallest mean gain (accuracy fraction) that counts.
        z: standard errors the mean gain must exceed.

    Returns:
        ``{"mode", "budget", "reason", "gains"}``: the mode, the fallback budget (1 unless
        active+fallback), a one-sentence reason with the figures, and every comparison made.

    Raises:
        DataError: accuracies of different lengths or not finite.
    """
    s = _as_accs(static_accs, "select_mode: static")
    a = _as_accs(active_accs, "select_mode: active")
    cands: list[tuple[str, int, np.ndarray]] = [("active", 1, a)]
    for b, accs in sorted((fallback_accs or {}).items(), key=lambda kv: int(kv[0])):
        if int(b) >= 2:
            cands.append(("active+fallback", int(b), _as_accs(accs, f"select_mode: fallback {b}")))
    for name, _, v in cands:
        if v.size != s.size:
            raise DataError("select_mode", f"{name} has {v.size} accuracies but static has {s.size}",
                            "pass per-repeat accuracies of the same outer splits")
    cur_name, cur_b, cur = "static", 1, s
    gains = []
    reason = (f"static {100 * s.mean():.1f} %: no more complex mode beat it by > {100 * margin:.1f} points and "
              f"> {z:g} paired standard errors")
    best_simpler = float(s.mean())
    for name, b, v in cands:
        g, se = paired_gain(v, cur)
        label = name if name == "active" else f"{name} (budget {b})"
        cur_label = cur_name if cur_name != "active+fallback" else f"{cur_name} (budget {cur_b})"
        won = g > margin and g > z * se and float(v.mean()) >= best_simpler
        best_simpler = max(best_simpler, float(v.mean()))
        gains.append({"mode": name, "budget": b, "versus": cur_name, "versus_budget": cur_b, "gain": g, "se": se,
                      "won": bool(won)})
        if won:
            reason = (f"{label} {100 * v.mean():.1f} % beats {cur_label} {100 * cur.mean():.1f} % by "
                      f"{100 * g:.1f} points (paired SE {100 * se:.1f}; needs > {100 * margin:.1f} and > {z:g} SE)")
            cur_name, cur_b, cur = name, b, v
    return {"mode": cur_name, "budget": cur_b, "reason": reason, "gains": gains}
