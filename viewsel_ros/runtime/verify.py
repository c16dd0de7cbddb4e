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
    3. while the one fallback rule (:mod:`viewsel_ros.runtime.fallback`, through
       ``model.conclude``) says go on — the fused confidence is below the threshold and fewer
       than ``max_views`` views were classified — classify the next-ranked view.
Mode ``static`` (or an IOV image that cannot be had) ranks views by cross-validated accuracy.
The verdict abstains (WARN) when the final confidence is below ``min_confidence``.

A view whose image could not be had is not asked for again in the same verification (an IOV that
failed is not retried as a ranked view), so one verification makes at most one ``acquire`` call per
view. ``on_choice(view, role)`` (optional) is called before each view is asked for, with role
``iov``, ``ocv`` (the best-ranked view not yet failed, while no view has been classified: the node
publishes its pose) or ``fallback``.

Messages (:attr:`Verdict.message`, what a task executive reads in the ``verify`` service answer):
``<outcome> iov=<v> ocv=<v> confidence=<c>``, ``abstain: iov=<v> ocv=<v> confidence=<c> (<reason>)``
or ``stale: <reason>``; ``<v>`` is ``-`` for none (static mode has no IOV) and ``<c>`` has three
decimals. When a classified view's image raised a warning (:attr:`Verdict.warning`, e.g. the live
image did not align to the model's stored reference) the outcome and abstain messages end with
`` warning: <text>``; the outcome and level are unchanged (the detector still judged the image),
but the warning is never dropped.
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
OnChoice = Callable[[str, str], None]


class RuntimeModel(Protocol):
    """What :func:`verify` needs of a model (:class:`viewsel_ros.runtime.model.VerifierModel` provides it)."""

    iov: str | None
    success_class: str
    max_views: int

    def threshold_for(self, budget: int) -> float: ...

    def rank_views(self, iov_image: np.ndarray | None = None) -> list[Any]: ...

    def classify(self, view: str, image: np.ndarray) -> Any: ...

    def conclude(self, outcomes: list[Any], threshold: float, budget: int) -> tuple[Any, bool]: ...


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
    #: time spent waiting for the world (camera motion, fresh images) inside ``acquire``, if the
    #: caller measured it (the node does); ``latency_ms - wait_ms`` is the processing time
    wait_ms: float = 0.0
    #: time spent in the model (ranking, classifying: the CNN and the detectors, fusing)
    model_ms: float = 0.0
    #: further key/values the caller adds (e.g. the stamp of each image used)
    extra: dict[str, str] = field(default_factory=dict)
    #: the classified views' warnings joined with ``; `` (``Outcome.warning``: e.g. a live image
    #: that did not align to the stored reference); "" when none
    warning: str = ""

    @property
    def message(self) -> str:
        """``<outcome> iov=.. ocv=.. confidence=..``, ``abstain: iov=.. ocv=.. confidence=.. (reason)``
        or ``stale: <reason>`` (see the module docstring)."""
        tail = f"iov={self.iov or '-'} ocv={self.ocv or '-'} confidence={self.confidence:.3f}"
        if self.level == STALE:
            return f"stale: {self.reason}"
        note = f" warning: {self.warning}" if self.warning else ""
        if self.level == WARN:
            return f"abstain: {tail} ({self.reason}){note}"
        return f"{self.outcome} {tail}{note}"

    @property
    def status_message(self) -> str:
        """The DiagnosticStatus message: the outcome class (OK/ERROR), else the reason (WARN/STALE)."""
        return self.reason if self.level in (WARN, STALE) else self.outcome

    def values(self) -> dict[str, str]:
        """Key/values for the DiagnosticStatus (all strings)."""
        out = {"trial": self.trial, "outcome": self.outcome, "confidence": f"{self.confidence:.4f}",
               "iov": self.iov, "ocv": self.ocv, "views_used": ",".join(self.views_used),
               "latency_ms": f"{self.latency_ms:.1f}", "wait_ms": f"{self.wait_ms:.1f}", "model_ms": f"{self.model_ms:.1f}",
               "mode": self.mode,
               "ranking": ",".join(self.ranking)}
        for c, p in sorted(self.probabilities.items()):
            out[f"p_{c}"] = f"{p:.4f}"
        if self.reason:
            out["reason"] = self.reason
        if self.faults:
            out["faults"] = "; ".join(self.faults)
        if self.warning:
            out["warning"] = self.warning
        for k, v in self.extra.items():
            out.setdefault(k, v)
        return out


def stale(trial: str, mode: str, reason: str, t0: float, faults: list[str] | None = None) -> Verdict:
    """A STALE verdict (could not verify) with ``reason``; the latency is measured from ``t0``."""
    return Verdict(trial=trial, level=STALE, outcome="", confidence=0.0, mode=mode, reason=reason,
                   faults=list(faults or []), latency_ms=1000 * (time.perf_counter() - t0))


async def verify(model: RuntimeModel, acquire: Acquire, *, trial: str = "", mode: str = "active",
                 min_confidence: float = 0.0, max_views: int | None = None,
                 fallback_threshold: float | None = None, t0: float | None = None,
                 on_choice: OnChoice | None = None) -> Verdict:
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
        on_choice: called as ``on_choice(view, role)`` before a view is asked for (see the module
            docstring); an exception it raises is not caught.

    Returns:
        The verdict (never raises for an :class:`AcquireFailed`; other exceptions propagate).
    """
    t0 = time.perf_counter() if t0 is None else t0
    budget = max(1, int(max_views if max_views is not None else model.max_views))
    threshold = model.threshold_for(budget) if fallback_threshold is None else float(fallback_threshold)
    faults: list[str] = []
    failed: set[str] = set()
    iov = model.iov if mode == "active" else None
    iov_image: np.ndarray | None = None
    if iov:
        if on_choice is not None:
            on_choice(iov, "iov")
        try:
            iov_image = await acquire(iov)
        except AcquireFailed as exc:
            faults.append(f"{iov}: {exc}")
            failed.add(iov)
            iov = None  # no context image: rank statically and say so
    tm = time.perf_counter()
    ranked = [r.view for r in model.rank_views(iov_image)]
    # the IOV image may itself have failed to align (its warning is not in any classified outcome)
    rank_warning = str(getattr(model, "last_rank_warning", "") or "") if iov_image is not None else ""
    model_s = time.perf_counter() - tm
    outcomes: list[Any] = []
    for view in ranked:
        if len(outcomes) >= budget:
            break
        if view in failed:
            continue
        if on_choice is not None:
            on_choice(view, "fallback" if outcomes else "ocv")
        if view == iov and iov_image is not None:
            image = iov_image  # OCV = IOV: one image serves both stages
        else:
            try:
                image = await acquire(view)
            except AcquireFailed as exc:
                faults.append(f"{view}: {exc}")
                failed.add(view)
                continue
        tm = time.perf_counter()
        outcomes.append(model.classify(view, image))
        fused, stop = model.conclude(outcomes, threshold, budget)
        model_s += time.perf_counter() - tm
        if stop:
            break
    used_mode = "active" if iov else "static"
    if not outcomes:
        verdict = stale(trial, used_mode, "no view gave a usable image: " + "; ".join(faults), t0, faults)
        verdict.model_ms = 1000 * model_s
        return verdict
    level = (OK if fused.outcome == model.success_class else ERROR)
    reason = ""
    if fused.confidence < min_confidence:
        level = WARN
        reason = f"confidence {fused.confidence:.3f} < min_confidence {min_confidence:.3f} after {len(outcomes)} view(s)"
    # each warning once: the IOV image's (ranking) and the classified images' (an IOV that is also the OCV has one)
    warnings = [w for text in (rank_warning, str(getattr(fused, "warning", "") or "")) for w in text.split("; ") if w]
    return Verdict(trial=trial, level=level, outcome=fused.outcome, confidence=float(fused.confidence),
                   mode=used_mode, iov=iov or "", ocv=outcomes[0].view, views_used=[o.view for o in outcomes],
                   ranking=ranked, probabilities=dict(fused.probabilities),
                   latency_ms=1000 * (time.perf_counter() - t0), reason=reason, faults=faults,
                   model_ms=1000 * model_s, warning="; ".join(dict.fromkeys(warnings)))
