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
The verdict abstains (WARN) when its (reported) confidence is below ``min_confidence``.

**The confidence a verdict reports** (:attr:`Verdict.confidence`, the ``confidence`` of the message
and of the values) is the one fallback rule's raw confidence of the stated class through the
bundle's verdict calibration map of the ranking followed and the budget
(:meth:`~viewsel_ros.runtime.model.VerifierModel.verdict_confidence`: monotone, fitted on the
training trials' out-of-fold conclusions; a bundle without it reports the raw value). Every
decision of the rule — when to take another view, the success threshold λ — is taken on the raw
confidence, which the values carry as ``raw_confidence``; only ``min_confidence`` compares the
reported one. An ``on_uncertain`` ``failure`` answer reports 1 − the success conclusion's reported
confidence, shared among the other classes as their raw probabilities share it.

**A bounded miss rate** (``max_miss_rate``, default the bundle's: ``viewsel train --max-miss-rate``):
the model's certified success threshold λ for the ranking actually followed and the budget
(:meth:`~viewsel_ros.runtime.model.VerifierModel.success_gate`) gates the one rule — a success
conclusion only stops the fallback with a confidence >= λ, so a doubtful "success" takes the next
ranked view; when the budget (or the views) is spent on a success below λ the conclusion is
*uncertain* and ``on_uncertain`` answers it: ``abstain`` (WARN, the default) or ``failure`` (ERROR,
the most probable other class; ``min_confidence`` does not apply to it). The verdict's
``decided_by`` says which rule decided: ``confidence`` (the fallback threshold was reached),
``budget`` (the views or the budget ran out below it), ``risk_threshold`` (a success that cleared
λ), ``on_uncertain`` or ``min_confidence``; with a gate, ``max_miss_rate``, ``risk_level`` (the
certified miss rate used) and ``success_threshold`` are in its values as well.

**Unfamiliar images** (``check_novelty``, on by default; a bundle without novelty scorers skips
it): every image is scored against its view's training images right after it is had
(:class:`NoveltyCheck`, :meth:`~viewsel_ros.runtime.model.VerifierModel.novelty`); one above its
view's threshold is not trusted — the view counts as one that gave no usable image (a fault
``<view>: unfamiliar image: novelty <s> > threshold <t>``) and the next-ranked view is taken;
an unfamiliar IOV image means no context: the views are ranked statically and the verdict's warning
says so. When every image had was unfamiliar the verdict abstains (WARN, ``decided_by``
``novelty``) with the reason ``unfamiliar: <view> novelty <s> > <t>, ...``; when no image was had
at all it is STALE, as before. The values carry ``novelty_<view>`` (the score of every image
checked) and ``unfamiliar`` (the views whose image was).

**Where the time goes** (:attr:`Verdict.stages_ms`, the values' ``stage_<name>_ms``): the model's
per-stage timings of this verification (``VerifierModel.reset_timings`` at the start, its
``timings`` at the end: ``prepare``, ``features``, ``novelty``, ``rank``, ``classify``, ``conclude``),
to which the caller adds its own (the node: ``hops``, ``decode``, ``publish``). Each image goes
through the backbone once: its novelty check, the ranking (IOV) and its classification share the
features (:meth:`~viewsel_ros.runtime.model.VerifierModel.novelty` runs on them, nothing else is
computed for it).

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
#: How an uncertain conclusion (a success below the success threshold, budget spent) is answered.
ON_UNCERTAIN = ("abstain", "failure")


class AcquireFailed(Exception):
    """Raised by an ``acquire`` coroutine when a view's image cannot be had (with the reason)."""


class Unfamiliar(AcquireFailed):
    """A view's image was had but is unlike that view's training images (novelty above its
    threshold, :meth:`~viewsel_ros.runtime.model.VerifierModel.novelty`): it is not trusted, and the
    view counts as one that gave no usable image."""


class NoveltyCheck:
    """``acquire`` with the novelty check: an image whose novelty is above its view's threshold
    raises :class:`Unfamiliar` (so :func:`verify` takes the next-ranked view, as for any view that
    gives no usable image). Off (a plain pass-through) when ``on`` is false or the model has no
    novelty scorers. Records every score (:meth:`values`: ``novelty_<view>``, ``unfamiliar``)."""

    def __init__(self, model: Any, acquire: Acquire, on: bool = True) -> None:
        self.model = model
        self.acquire = acquire
        self.on = bool(on) and bool(getattr(model, "has_novelty", False))
        #: {view: (score, threshold)} of every image checked, in order
        self.scores: dict[str, tuple[float, float]] = {}
        #: ``<view> novelty <score> > <threshold>`` of every unfamiliar image, in order
        self.unfamiliar: list[str] = []
        #: time spent scoring (the CNN pass of an image happens here; classifying it reuses it)
        self.seconds = 0.0

    async def __call__(self, view: str) -> np.ndarray:
        image = await self.acquire(view)
        if self.on:
            t = time.perf_counter()
            score, thr = self.model.novelty(view, image)
            self.seconds += time.perf_counter() - t
            self.scores[view] = (float(score), float(thr))
            if score > thr:
                self.unfamiliar.append(f"{view} novelty {score:.2f} > {thr:.2f}")
                raise Unfamiliar(f"unfamiliar image: novelty {score:.2f} > threshold {thr:.2f}")
        return image

    def values(self) -> dict[str, str]:
        """The verdict's values: ``novelty_<view>`` per image checked, ``unfamiliar`` (views, comma separated)."""
        out = {f"novelty_{v}": f"{s:.3f}" for v, (s, _) in self.scores.items()}
        bad = [v for v, (s, t) in self.scores.items() if s > t]
        if bad:
            out["unfamiliar"] = ",".join(bad)
        return out

    def notes(self, iov: str | None) -> list[str]:
        """The warning when the IOV's image was unfamiliar (the views were then ranked statically)."""
        if iov and iov in self.scores and self.scores[iov][0] > self.scores[iov][1]:
            s, t = self.scores[iov]
            return [f"{iov} (IOV) unfamiliar, novelty {s:.2f} > {t:.2f}: views ranked by cross-validated accuracy"]
        return []


def unfamiliar_verdict(trial: str, mode: str, check: NoveltyCheck, ranking: list[str], faults: list[str],
                       t0: float, model_s: float) -> Verdict:
    """The verdict when every image had was unfamiliar: abstain (WARN), ``unfamiliar: <view> novelty
    <s> > <t>, ...`` (``decided_by`` ``novelty``)."""
    return Verdict(trial=trial, level=WARN, outcome="", confidence=0.0, mode=mode, ranking=list(ranking),
                   reason="unfamiliar: " + ", ".join(check.unfamiliar), faults=list(faults),
                   latency_ms=1000 * (time.perf_counter() - t0), model_ms=1000 * (model_s + check.seconds),
                   decided_by="novelty", extra=check.values())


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

    def conclude(self, outcomes: list[Any], threshold: float, budget: int,
                 success_threshold: float | None = None) -> tuple[Any, bool]: ...

    def success_gate(self, mode: str, budget: int, max_miss_rate: float | None = None) -> Any: ...

    def verdict_confidence(self, raw: float, mode: str, budget: int) -> float: ...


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
    #: which rule decided: ``confidence``, ``budget``, ``risk_threshold``, ``on_uncertain``,
    #: ``min_confidence`` or ``novelty`` (every image unfamiliar) (module docstring); "" for STALE
    decided_by: str = ""
    #: the raw confidence of the stated class (the one fallback rule's, what its thresholds decided
    #: on); :attr:`confidence` is it through the bundle's verdict calibration map. None for STALE
    raw_confidence: float | None = None
    #: milliseconds per stage of the processing: the model's (``VerifierModel.timings``: prepare,
    #: features, novelty, rank, classify, conclude) and what the caller adds (the node: ``decode``,
    #: ``hops``); the values carry each as ``stage_<name>_ms``
    stages_ms: dict[str, float] = field(default_factory=dict)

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
        if self.decided_by:
            out["decided_by"] = self.decided_by
        if self.raw_confidence is not None:
            out["raw_confidence"] = f"{self.raw_confidence:.4f}"
        for k, v in self.stages_ms.items():
            out[f"stage_{k}_ms"] = f"{v:.2f}"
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
                 on_choice: OnChoice | None = None, max_miss_rate: float | None = None,
                 on_uncertain: str = "abstain", success_threshold: float | None = None,
                 check_novelty: bool = True) -> Verdict:
    """Run one verification (see the module docstring).

    Args:
        model: the runtime model.
        acquire: ``await acquire(view)`` → RGB image, or raises :class:`AcquireFailed`.
        trial: trial id for the verdict.
        mode: ``active`` (IOV first, when the model has one) or ``static``.
        min_confidence: below this reported confidence (after the verdict calibration map) the
            verdict abstains (WARN).
        max_views: how many views may be classified (default: the model's fallback budget).
        fallback_threshold: confidence below which the next view is taken (default: the model's).
        t0: ``time.perf_counter()`` at the trigger, for the latency (default: now).
        on_choice: called as ``on_choice(view, role)`` before a view is asked for (see the module
            docstring); an exception it raises is not caught.
        max_miss_rate: the miss rate bound (None: the model's, 0: off); its certified success
            threshold for the ranking followed and the budget gates the rule (module docstring).
        on_uncertain: ``abstain`` (WARN) or ``failure`` (ERROR, the most probable other class).
        success_threshold: λ itself instead of the model's certified one (tests; None: the model's).
        check_novelty: do not trust an image whose novelty is above its view's threshold
            (:class:`NoveltyCheck`; models without novelty scorers skip the check).

    Returns:
        The verdict (never raises for an :class:`AcquireFailed`; other exceptions propagate).

    Raises:
        ValueError: ``on_uncertain`` is not one of :data:`ON_UNCERTAIN`.
    """
    if on_uncertain not in ON_UNCERTAIN:
        raise ValueError(f"on_uncertain must be one of {ON_UNCERTAIN}, got {on_uncertain!r}")
    t0 = time.perf_counter() if t0 is None else t0
    reset_timings = getattr(model, "reset_timings", None)
    if reset_timings is not None:  # the model's per-stage timings of this verification (Verdict.stages_ms)
        reset_timings()
    acquire = novelty = NoveltyCheck(model, acquire, check_novelty)  # an unfamiliar image: the view gives none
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
    gate = model.success_gate("active" if iov else "static", budget, max_miss_rate)
    lam = gate.threshold if success_threshold is None else float(success_threshold)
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
        fused, stop = model.conclude(outcomes, threshold, budget, success_threshold=lam)
        model_s += time.perf_counter() - tm
        if stop:
            break
    used_mode = "active" if iov else "static"
    if not outcomes:
        if novelty.unfamiliar:  # images were had, but none like the training images: abstain, saying which
            verdict = unfamiliar_verdict(trial, used_mode, novelty, ranked, faults, t0, model_s)
        else:
            verdict = stale(trial, used_mode, "no view gave a usable image: " + "; ".join(faults), t0, faults)
            verdict.model_ms = 1000 * model_s
        verdict.stages_ms = model_stages(model)
        return verdict
    level = (OK if fused.outcome == model.success_class else ERROR)
    # every rule above and below decides on the raw confidence; the verdict reports it through the
    # bundle's verdict calibration map of the ranking followed and the budget (raw without one)
    raw = float(fused.confidence)
    outcome, reason = fused.outcome, ""
    confidence = float(model.verdict_confidence(raw, used_mode, budget))
    if getattr(fused, "uncertain", False):
        decided_by = "on_uncertain"
        reason = (f"uncertain: {fused.outcome} confidence {raw:.3f} (raw) < success threshold {lam:.4g}"
                  + (f" (max_miss_rate {gate.max_miss_rate:g})" if success_threshold is None else "")
                  + f" after {len(outcomes)} view(s)" + (f"; {gate.reason}" if gate.reason else ""))
        if on_uncertain == "abstain":
            level = WARN
        else:  # the most probable class other than the success class
            others = {c: p for c, p in fused.probabilities.items() if c != model.success_class}
            outcome = max(sorted(others), key=lambda c: others[c])
            rest = sum(others.values())
            # the success conclusion is wrong with probability 1 - (its reported confidence), shared among
            # the other classes as their raw probabilities share it (two classes: exactly that)
            confidence = (1.0 - confidence) * (others[outcome] / rest if rest > 0 else 1.0 / len(others))
            raw, level = float(others[outcome]), ERROR
            reason += f"; answered {outcome} (on_uncertain failure)"
    elif lam is not None and fused.outcome == model.success_class:
        decided_by = "risk_threshold"
    else:
        decided_by = "confidence" if stop and fused.confidence >= threshold else "budget"
    if decided_by != "on_uncertain" and confidence < min_confidence:
        level, decided_by = WARN, "min_confidence"
        reason = f"confidence {confidence:.3f} < min_confidence {min_confidence:.3f} after {len(outcomes)} view(s)"
    # each warning once: the IOV image's (ranking) and the classified images' (an IOV that is also the OCV has one)
    warnings = [w for text in (rank_warning, str(getattr(fused, "warning", "") or "")) for w in text.split("; ") if w]
    extra = {}
    if lam is not None:
        extra = {"max_miss_rate": f"{gate.max_miss_rate:g}", "risk_level": f"{gate.level:g}",
                 "success_threshold": f"{lam:.4f}"}
    warnings += novelty.notes(model.iov if mode == "active" else None)
    extra.update(novelty.values())
    model_s += novelty.seconds
    return Verdict(trial=trial, level=level, outcome=outcome, confidence=confidence, raw_confidence=raw,
                   mode=used_mode, iov=iov or "", ocv=outcomes[0].view, views_used=[o.view for o in outcomes],
                   ranking=ranked, probabilities=dict(fused.probabilities),
                   latency_ms=1000 * (time.perf_counter() - t0), reason=reason, faults=faults,
                   model_ms=1000 * model_s, warning="; ".join(dict.fromkeys(warnings)), decided_by=decided_by,
                   extra=extra, stages_ms=model_stages(model))


def model_stages(model: Any) -> dict[str, float]:
    """The model's per-stage timings since its ``reset_timings()``, in ms ({} for a model without them)."""
    return {k: 1000.0 * float(v) for k, v in (getattr(model, "timings", None) or {}).items()}


# ----------------------------------------------------------------------------- reading the answer
#: The three forms of :attr:`Verdict.message` (the ``verify`` answer), for error messages.
VERIFY_MESSAGE_FORMS = ("'<outcome> iov=<v> ocv=<v> confidence=<c>[ warning: <text>]'",
                        "'abstain: iov=<v> ocv=<v> confidence=<c> (<reason>)[ warning: <text>]'",
                        "'stale: <reason>'")
_TAIL = r"iov=(?P<iov>\S+) ocv=(?P<ocv>\S+) confidence=(?P<confidence>\S+)"
_OUTCOME_RE = r"(?P<outcome>\S+) " + _TAIL + r"(?: warning: (?P<warning>.*))?"
_ABSTAIN_RE = r"abstain: " + _TAIL + r" \((?P<rest>.*)"
_NOTE = ") warning: "
#: The last field of every ``verify`` answer (:func:`verify_answer`): the trial the verdict is of.
TRIAL_FIELD = " trial="


def verify_answer(verdict: Verdict) -> str:
    """The ``verify`` service answer's message: :attr:`Verdict.message`, then `` trial=<id>``, the
    trial whose verdict it is (``verify_<n>``, or the ``task_done`` trial the call was paired with)."""
    return f"{verdict.message}{TRIAL_FIELD}{verdict.trial}"


def parse_verify_message(message: str) -> dict[str, Any]:
    """The inverse of :attr:`Verdict.message`: what a ``verify`` answer's ``message`` says, as fields.

    Returns ``{"kind", "outcome", "iov", "ocv", "confidence", "reason", "warning", "trial"}``: ``kind`` is
    ``verdict`` (an outcome class: OK or ERROR), ``abstain`` (WARN) or ``stale`` (could not verify);
    ``confidence`` a float (three decimals, as the message gives it); a field the message does not
    carry, and ``-`` (no IOV / OCV), is None — ``outcome`` for abstain and stale, ``iov``, ``ocv``,
    ``confidence`` for stale, ``reason`` for a verdict, ``warning`` when there is none. An abstain
    reason runs to the first ``) warning: `` (a reason never holds one), else to the final ``)``.
    ``trial`` is the answer's last field `` trial=<id>`` (:func:`verify_answer`: the verifier's answers
    end with it; the last such field counts, so a reason or warning may hold the text), None without it.

    Raises:
        ContractError: ``message`` is none of the three forms (the error names it and the forms).
    """
    import re

    from viewsel_ros.errors import ContractError

    whole = message

    def bad(problem: str) -> ContractError:
        shown = repr(whole) if len(repr(whole)) <= 200 else repr(whole)[:197] + "..."
        return ContractError(f"verify answer {shown}", problem + "; expected " + ", ".join(VERIFY_MESSAGE_FORMS[:2])
                             + " or " + VERIFY_MESSAGE_FORMS[2],
                             "pass the message of the verifier's verify answer (std_srvs/srv/Trigger) unchanged; "
                             "a verifier of another version may answer in another form")

    if not isinstance(message, str):
        raise bad(f"not a string but {type(message).__name__}")
    out: dict[str, Any] = dict.fromkeys(("kind", "outcome", "iov", "ocv", "confidence", "reason", "warning",
                                         "trial"))
    head, sep, trial = message.rpartition(TRIAL_FIELD)
    if sep and trial:
        out["trial"], message = trial, head
    if message.startswith("stale: "):
        out.update(kind="stale", reason=message[len("stale: "):])
        return out
    if message.startswith("abstain: "):
        m = re.fullmatch(_ABSTAIN_RE, message, flags=re.DOTALL)
        if m is None:
            raise bad("an abstain answer without 'iov=.. ocv=.. confidence=.. (reason)'")
        rest = m["rest"]
        cut = rest.find(_NOTE)
        if cut >= 0:
            out.update(reason=rest[:cut], warning=rest[cut + len(_NOTE):])
        elif rest.endswith(")"):
            out["reason"] = rest[:-1]
        else:
            raise bad("the abstain reason is not closed by ')'")
        out["kind"] = "abstain"
    else:
        m = re.fullmatch(_OUTCOME_RE, message, flags=re.DOTALL)
        if m is None:
            raise bad("not one of the verifier's answer forms")
        out.update(kind="verdict", outcome=m["outcome"], warning=m["warning"])
    try:
        out["confidence"] = float(m["confidence"])
    except ValueError:
        raise bad(f"confidence {m['confidence']!r} is not a number") from None
    out["iov"] = None if m["iov"] == "-" else m["iov"]
    out["ocv"] = None if m["ocv"] == "-" else m["ocv"]
    return out
