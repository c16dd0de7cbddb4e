"""One verification, as the verifier node runs it: IOV → ranked views → OCV (→ fallback views).

The procedure knows no ROS. It is a coroutine that awaits an ``acquire(view)`` coroutine the
caller supplies (the node moves a camera and waits for a fresh image; a test can return stored
images), so the same code runs inside an rclpy executor (``async def`` callbacks) and under
``asyncio.run``. It never raises for a fault of the world: a view whose image cannot be had is
skipped for the next-ranked one, and when no view gives an image the verdict is STALE with the
reasons.

Flow (mode ``active`` with an IOV in the model):
    1. acquire the IOV image; the model ranks all views from it (Algorithm 2's scores);
    2. classify the top-ranked view (the OCV) — reusing the IOV image when OCV = IOV;
    3. while the fused confidence is below the fallback threshold and fewer than ``max_views``
       views were classified, classify the next-ranked view and fuse.
Mode ``static`` (or an IOV image that cannot be had) ranks views by cross-validated accuracy.
The verdict abstains (WARN) when the final confidence is below ``min_confidence``.
"""

from __future__ import annotations

import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

OK, ERROR, WARN, STALE = "OK", "ERROR", "WARN", "STALE"
MODES = ("active", "static")


class AcquireFailed(Exception):
    """Raised by an ``acquire`` coroutine when a view's image cannot be had (with the reason)."""


Acquire = Callable[[str], Awaitable[np.ndarray]]


class RuntimeModel(Protocol):
    """What :func:`verify` needs of a model (``bundle.VerifierModel`` provides it)."""

    iov: str | None
    success_class: str
    fallback_threshold: float
    max_views: int

    def rank_views(self, iov_image: np.ndarray | None = None) -> list[Any]: ...

    def classify(self, view: str, image: np.ndarray) -> Any: ...

    def fuse(self, outcomes: list[Any]) -> Any: ...


@dataclass
class Verdict:
    """The result of one verification (what the node publishes as a DiagnosticStatus)."""

    trial: str
    level: str
    outcome: str
    confidence: float
    mode: str
    iov: str = ""
    ocv: str = ""
    views_used: list[str] = field(default_factory=list)
    ranking: list[str] = field(default_factory=list)
    probabilities: dict[str, float] = field(default_factory=dict)
    latency_ms: float = 0.0
    reason: str = ""
    faults: list[str] = field(default_factory=list)

    @property
    def message(self) -> str:
        """``<outcome> iov=.. ocv=.. confidence=..``, ``abstain: ...`` or ``stale: <reason>``."""
        tail = f"iov={self.iov or '-'} ocv={self.ocv or '-'} confidence={self.confidence:.3f}"
        if self.level == STALE:
            return f"stale: {self.reason}"
        if self.level == WARN:
            return f"abstain: {self.outcome} {tail} ({self.reason})"
        return f"{self.outcome} {tail}"

    def values(self) -> dict[str, str]:
        """Key/values for the DiagnosticStatus (all strings)."""
        out = {"trial": self.trial, "outcome": self.outcome, "confidence": f"{self.confidence:.4f}",
               "iov": self.iov, "ocv": self.ocv, "views_used": ",".join(self.views_used),
               "latency_ms": f"{self.latency_ms:.1f}", "mode": self.mode, "ranking": ",".join(self.ranking)}
        for c, p in sorted(self.probabilities.items()):
            out[f"p_{c}"] = f"{p:.4f}"
        if self.reason:
            out["reason"] = self.reason
        if self.faults:
            out["faults"] = "; ".join(self.faults)
        return out


def stale(trial: str, mode: str, reason: str, t0: float, faults: list[str] | None = None) -> Verdict:
    return Verdict(trial=trial, level=STALE, outcome="", confidence=0.0, mode=mode, reason=reason,
                   faults=list(faults or []), latency_ms=1000 * (time.perf_counter() - t0))


async def verify(model: RuntimeModel, acquire: Acquire, *, trial: str = "", mode: str = "active",
                 min_confidence: float = 0.0, max_views: int | None = None,
                 fallback_threshold: float | None = None, t0: float | None = None) -> Verdict:
    """Run one verification (see the module docstring).

    Args:
        model: the runtime model.
        acquire: ``await acquire(view)`` → RGB image, or raises :class:`AcquireFailed`.
        trial: trial id for the verdict.
        mode: ``active`` (IOV first, when the model has one) or ``static``.
        min_confidence: below this final confidence the verdict abstains (WARN).
        max_views: how many views may be classified (default: the model's fallback budget).
        fallback_threshold: confidence below which the next view is taken (default: the model's).
        t0: ``time.perf_counter()`` at the trigger, for the latency (default: now).
    """
    t0 = time.perf_counter() if t0 is None else t0
    budget = max(1, int(max_views if max_views is not None else model.max_views))
    threshold = model.fallback_threshold if fallback_threshold is None else float(fallback_threshold)
    faults: list[str] = []
    iov = model.iov if mode == "active" else None
    iov_image: np.ndarray | None = None
    if iov:
        try:
            iov_image = await acquire(iov)
        except AcquireFailed as exc:
            faults.append(f"{iov}: {exc}")
            iov = None  # no context image: rank statically and say so
    ranked = [r.view for r in model.rank_views(iov_image)]
    outcomes: list[Any] = []
    for view in ranked:
        if len(outcomes) >= budget:
            break
        if view == iov and iov_image is not None:
            image = iov_image  # OCV = IOV: one image serves both stages
        else:
            try:
                image = await acquire(view)
            except AcquireFailed as exc:
                faults.append(f"{view}: {exc}")
                continue
        outcomes.append(model.classify(view, image))
        if model.fuse(outcomes).confidence >= threshold:
            break
    used_mode = "active" if iov else "static"
    if not outcomes:
        return stale(trial, used_mode, "no view gave a usable image: " + "; ".join(faults), t0, faults)
    fused = model.fuse(outcomes)
    level = (OK if fused.outcome == model.success_class else ERROR)
    reason = ""
    if fused.confidence < min_confidence:
        level = WARN
        reason = f"confidence {fused.confidence:.3f} < min_confidence {min_confidence:.3f} after {len(outcomes)} view(s)"
    return Verdict(trial=trial, level=level, outcome=fused.outcome, confidence=float(fused.confidence),
                   mode=used_mode, iov=iov or "", ocv=outcomes[0].view, views_used=[o.view for o in outcomes],
                   ranking=ranked, probabilities=dict(fused.probabilities),
                   latency_ms=1000 * (time.perf_counter() - t0), reason=reason, faults=faults)
