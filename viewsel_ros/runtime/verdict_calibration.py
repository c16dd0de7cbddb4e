"""The verdict calibration map: the confidence a verdict reports (numpy only, what the robot runs).

A verdict's *raw* confidence is the probability the one fallback rule
(:mod:`viewsel_ros.runtime.fallback`) gives the class it concludes after the views it took: the
calibrated probability of the first view's decided class, or the fused probability after several.
The rule's thresholds (the fallback threshold of each budget, the success threshold λ of a bounded
miss rate) were chosen on that scale and keep deciding on it. But as a statement about the verdict
it is not calibrated: the per-view Platt sigmoids were fitted on weaker fold models, and active
selection picks the view predicted to be right on *this* trial, whose confidence was calibrated
over all trials (README, *Calibrated confidence*). So the confidence a verdict **reports** is

    reported = sigmoid(a · logit(raw) + b),    a >= 0,

one map per ranking the verification followed (``active``: the selector's, ``static``: the
bundle's) and fallback budget, fitted by :class:`viewsel_ros.learn.verdict_calibration.VerdictCalibrator`
(Platt scaling, :func:`viewsel_ros.learn.smo.platt`) of "the verdict was right" on the logit of the
raw confidence of the training trials' out-of-fold conclusions. The slope is never negative, so the
map is monotone: it never changes a decision (no decision reads the reported value except the
user's ``min_confidence``, which is documented to compare it) and never reorders two verdicts of
one ranking and budget. A raw confidence is clipped to ``[RAW_CLIP, 1 - RAW_CLIP]`` before its
logit (fused confidences come within 1e-12 of 1).

The manifest form (``selection.verdict_calibration``, written by ``viewsel train``, validated by
:meth:`VerdictCalibration.from_manifest` when a bundle is loaded)::

    verdict_calibration:
      active: {"1": {a: 1.31, b: 0.75, n: 60}, "2": {...}, ...}

``n``: the training trials the map was fitted on. ``train`` fits maps for the active ranking only
(:data:`viewsel_ros.learn.verdict_calibration.CALIBRATED_RANKINGS` says why); the format also
takes ``static``. A bundle without the entry (older bundles, static-only ones: the map needs the
active pass's out-of-fold conclusions) reports the raw confidence, as does a ranking and budget
the entry has no map for (a static verdict, or an active bundle's verdict ranked statically because
the IOV image could not be had).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from viewsel_ros.errors import BundleError

__all__ = ["RANKINGS", "RAW_CLIP", "VerdictCalibration", "VerdictMap", "apply_map", "logit"]

#: The rankings a verification can follow (the verifier's ``active`` path or the ``static`` one).
RANKINGS = ("active", "static")
#: A raw confidence is clipped to [RAW_CLIP, 1 - RAW_CLIP] before its logit.
RAW_CLIP = 1e-9
_FIX = "retrain with `viewsel train`"


def logit(raw: Any) -> np.ndarray:
    """``log(p / (1 - p))`` of the raw confidences, clipped to ``[RAW_CLIP, 1 - RAW_CLIP]`` first."""
    p = np.clip(np.asarray(raw, dtype=np.float64), RAW_CLIP, 1.0 - RAW_CLIP)
    return np.log(p) - np.log1p(-p)


def apply_map(raw: Any, a: Any, b: Any) -> np.ndarray:
    """The reported confidence ``sigmoid(a · logit(raw) + b)`` (elementwise; ``a``, ``b`` broadcast)."""
    z = np.asarray(a, dtype=np.float64) * logit(raw) + np.asarray(b, dtype=np.float64)
    return np.exp(-np.logaddexp(0.0, -z))


@dataclass(frozen=True)
class VerdictMap:
    """One ranking and budget's map: ``sigmoid(a · logit(raw) + b)``, fitted on ``n`` training trials."""

    a: float
    b: float
    n: int

    def __call__(self, raw: Any) -> np.ndarray:
        return apply_map(raw, self.a, self.b)

    def to_manifest(self) -> dict[str, Any]:
        return {"a": float(self.a), "b": float(self.b), "n": int(self.n)}


def _number(v: Any) -> bool:
    return isinstance(v, (int, float, np.number)) and not isinstance(v, bool) and bool(np.isfinite(float(v)))


class VerdictCalibration:
    """The maps of every ranking and budget a bundle stores (see the module doc).

    Args:
        maps: ``{ranking: {budget: VerdictMap}}``.
    """

    def __init__(self, maps: Mapping[str, Mapping[int, VerdictMap]]) -> None:
        self.maps = {str(r): {int(b): m for b, m in per.items()} for r, per in maps.items()}

    @classmethod
    def from_manifest(cls, entry: Any, n_views: int, where: str = "selection.verdict_calibration"
                      ) -> VerdictCalibration:
        """Validate and read a manifest's ``selection.verdict_calibration``.

        Rankings ``active`` and ``static`` (a map of a ranking the verifier never follows, such as
        ``active`` in a bundle whose selector was removed, is checked and never used); budgets
        ``"1"`` .. ``n_views``; per budget ``a`` a finite number >= 0, ``b`` a finite number and
        ``n`` an integer >= 1, nothing else.

        Raises:
            BundleError: naming the field, ``where: problem (fix: retrain with `viewsel train`)``.
        """
        if not isinstance(entry, Mapping):
            raise BundleError(where, f"must map rankings to {{budget: {{a, b, n}}}}, got {entry!r}", _FIX)
        maps: dict[str, dict[int, VerdictMap]] = {}
        for ranking, per in entry.items():
            if ranking not in RANKINGS:
                raise BundleError(f"{where}.{ranking}", f"is not a ranking (one of {list(RANKINGS)})", _FIX)
            if not isinstance(per, Mapping):
                raise BundleError(f"{where}.{ranking}", f"must map budgets to {{a, b, n}}, got {per!r}", _FIX)
            maps[ranking] = {}
            for bud, m in per.items():
                here = f"{where}.{ranking}.{bud}"
                if not (isinstance(bud, (str, int)) and not isinstance(bud, bool) and str(bud).isdigit()
                        and 1 <= int(bud) <= n_views):
                    raise BundleError(f"{where}.{ranking}", f"budget {bud!r} is not in 1..{n_views}", _FIX)
                if not isinstance(m, Mapping) or set(m) != {"a", "b", "n"}:
                    raise BundleError(here, f"must be {{a, b, n}}, got {m!r}", _FIX)
                if not _number(m["a"]) or float(m["a"]) < 0:
                    raise BundleError(f"{here}.a", f"must be a finite number >= 0 (the map is monotone), got "
                                      f"{m['a']!r}", _FIX)
                if not _number(m["b"]):
                    raise BundleError(f"{here}.b", f"must be a finite number, got {m['b']!r}", _FIX)
                if isinstance(m["n"], bool) or not isinstance(m["n"], int) or m["n"] < 1:
                    raise BundleError(f"{here}.n", f"must be an integer >= 1 (training trials), got {m['n']!r}", _FIX)
                maps[ranking][int(bud)] = VerdictMap(float(m["a"]), float(m["b"]), int(m["n"]))
        return cls(maps)

    def to_manifest(self) -> dict[str, dict[str, dict[str, Any]]]:
        return {r: {str(b): m.to_manifest() for b, m in sorted(per.items())} for r, per in self.maps.items()}

    def get(self, ranking: str, budget: int) -> VerdictMap | None:
        """The map of ``ranking`` at ``budget`` (None when there is none)."""
        return self.maps.get(str(ranking), {}).get(int(budget))

    def apply(self, raw: Any, ranking: str, budget: int) -> np.ndarray:
        """The reported confidences of raw ones (any shape) of ``ranking`` at ``budget``: the raw ones
        themselves when there is no map for it."""
        m = self.get(ranking, budget)
        r = np.asarray(raw, dtype=np.float64)
        return r.copy() if m is None else m(r)

    def confidence(self, raw: float, ranking: str, budget: int) -> float:
        """The reported confidence of a verdict with raw confidence ``raw`` (``raw`` when no map)."""
        return float(self.apply(raw, ranking, budget))
