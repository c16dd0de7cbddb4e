"""The runtime face of a model bundle: what the verifier node calls (no ROS, no scikit-learn).

:class:`VerifierModel` wraps a loaded :class:`viewsel_ros.bundle.Bundle` (load one with
:func:`viewsel_ros.bundle.load_model`): ``rank_views(iov_image)`` orders the views,
``classify(view, image)`` is one view's detector, ``fuse`` combines several views' outcomes with
the one fallback rule (:mod:`viewsel_ros.runtime.fallback`), ``heatmap`` explains a forest's
verdict, ``novelty(view, image)`` says how unlike the view's training images an image is
(:mod:`viewsel_ros.runtime.novelty`), ``verdict_confidence`` is the confidence a verdict reports
(:mod:`viewsel_ros.runtime.verdict_calibration`). Needs only numpy, OpenCV and onnxruntime.

**Per-stage timings** (:attr:`VerifierModel.timings`, seconds since :meth:`VerifierModel.reset_timings`;
the verifier resets them per verification and publishes them, :mod:`viewsel_ros.runtime.verify`):
``prepare`` (the cache key, the resize to the trained size, alignment), ``features`` (the crop and
resize to the backbone's input, the backbone pass, the pooling: :class:`~viewsel_ros.vision.features.FeatureExtractor`),
``novelty``, ``rank`` (the active selector's scores), ``classify`` (the view's detector),
``conclude`` (the one fallback rule and the verdict calibration map). One image goes through the
backbone once whatever asks for it (novelty, ranking, classifying, a heat map).

**Threads.** onnxruntime's intra-op threads default to the cores this process may run on
(:func:`default_threads`: ``os.sched_getaffinity``), inter-op 1, no spinning between runs
(:class:`~viewsel_ros.vision.backbone.Backbone`). :meth:`VerifierModel.warm_up` runs one synthetic
image through every stage, so the first verification pays no first-call allocation.
"""

from __future__ import annotations

import os
import time
import zlib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from viewsel_ros.errors import BundleError
from viewsel_ros.io.images import resize_to
from viewsel_ros.runtime.active import ActiveRuntime, rank_by_scores
from viewsel_ros.runtime.fallback import fallback_step
from viewsel_ros.runtime.forest import ForestRuntime
from viewsel_ros.runtime.linear import LinearDetectorRuntime, decisions_to_index
from viewsel_ros.runtime.novelty import NOVELTY_KIND, NoveltyScorer
from viewsel_ros.runtime.verdict_calibration import RANKINGS, VerdictCalibration
from viewsel_ros.vision.alignment import ViewAlignment
from viewsel_ros.vision.backbone import Backbone, get_spec
from viewsel_ros.vision.features import FeatureExtractor
from viewsel_ros.vision.overlay import backbone_box, overlay

if TYPE_CHECKING:
    from viewsel_ros.bundle import Bundle

__all__ = ["NEVER", "STAGES", "Outcome", "RankedView", "SuccessGate", "VerifierModel", "default_threads"]

#: The stages :attr:`VerifierModel.timings` measures (module docstring).
STAGES = ("prepare", "features", "novelty", "rank", "classify", "conclude")


def default_threads() -> int:
    """onnxruntime intra-op threads for the verifier: the cores this process may run on (its CPU
    affinity, so a container or ``taskset`` limit counts), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # no sched_getaffinity (not Linux)
        return max(1, os.cpu_count() or 1)

#: The success threshold of a gate that is on but has no certified threshold: above any confidence,
#: so no conclusion is called success (the miss rate is then 0, trivially within any bound).
NEVER = 2.0


@dataclass(frozen=True)
class Outcome:
    """What one view's detector says about one image."""

    view: str
    outcome: str
    confidence: float
    probabilities: dict[str, float]
    #: a problem the verdict should carry (e.g. the live image did not align); "" when none
    warning: str = ""
    #: (a conclusion) the success class with a confidence below the success threshold: if no
    #: further view is taken it may not be reported as success (:func:`~viewsel_ros.runtime.fallback.gated`)
    uncertain: bool = False


@dataclass(frozen=True)
class RankedView:
    view: str
    score: float


@dataclass(frozen=True)
class SuccessGate:
    """The success threshold a verification uses (:meth:`VerifierModel.success_gate`).

    Attributes:
        max_miss_rate: the miss rate asked for (0: off).
        level: the certified miss rate whose threshold is used (<= ``max_miss_rate``; 0 when none).
        threshold: λ (None: off; :data:`NEVER` when on without a certified threshold).
        reason: why no certified threshold applies ("" when one does or the gate is off).
    """

    max_miss_rate: float
    level: float
    threshold: float | None
    reason: str = ""

    @property
    def on(self) -> bool:
        return self.threshold is not None


class VerifierModel:
    """The runtime face of a bundle: what the verifier node calls (no ROS, no scikit-learn inside).

    ``rank_views(iov_image)`` orders the views (Algorithm 2's scores from the IOV image in an
    active bundle, cross-validated accuracy otherwise); ``classify(view, image)`` is that view's
    detector; ``conclude`` / ``fuse`` combine several views' calibrated probabilities with the one
    fallback rule the evaluation scores (:mod:`viewsel_ros.runtime.fallback`).

    Args:
        bundle: a loaded :class:`~viewsel_ros.bundle.Bundle` (:func:`viewsel_ros.bundle.load_model`
            loads a directory).
        threads: onnxruntime intra-op threads (None: :func:`default_threads`, the cores).
        providers: the backbone's execution providers in order of preference (``"cpu"``,
            ``"cuda,cpu"``, ...: :func:`viewsel_ros.vision.backbone.parse_providers`).
    """

    def __init__(self, bundle: Bundle, threads: int | None = 2, providers: str | list[str] = "cpu") -> None:
        if isinstance(bundle, (str, Path)):
            raise BundleError("VerifierModel", f"takes a loaded bundle, not the path {str(bundle)!r}",
                              "use viewsel_ros.bundle.load_model(path) (or VerifierModel(Bundle.load(path)))")
        self.bundle = bundle
        b = self.bundle
        self.backbone = Backbone(get_spec(b.backbone["name"]), threads=default_threads() if threads is None else threads,
                                 providers=providers)
        self.iov_kind = str(b.selection.get("iov_features", b.feature_kind))
        #: per view the novelty scorer (empty: the bundle has none and the check is skipped)
        self._novelty = {v: NoveltyScorer.from_arrays(a, where=f"novelty/{v}") for v, a in b.novelty.items()}
        # the novelty scorers read the pyramid: the same map as the detectors', pooled a little further
        kinds = tuple(dict.fromkeys([b.feature_kind, self.iov_kind] + ([NOVELTY_KIND] if self._novelty else [])))
        self.extractor = FeatureExtractor(self.backbone, kinds=kinds)
        self.detector_type = str(b.detector["type"])
        runtime = ForestRuntime if self.detector_type == "forest" else LinearDetectorRuntime
        self._detectors = {v: runtime.from_arrays(a, where=f"detector/{v}") for v, a in b.detectors.items()}
        self._align = {v: ViewAlignment.from_arrays(a, where=f"align/{v}") for v, a in b.alignments.items()}
        self._active = ActiveRuntime.from_arrays(b.active) if b.active else None
        self._rois = {v.name: v.roi for v in b.views.views}
        self._names = b.views.names
        # fixed for the bundle's life: asked for several times per verification
        self._iov = (self._names[self._active.iov] if self._active is not None and self._active.needs_iov_image
                     else None)
        #: per view the (height, width) its images had in training; a live image of another size is
        #: resized to it (older bundles without ``training.image_sizes``: aligned views only)
        self.trained_sizes = _trained_sizes(b, self._align)
        self.fusion = self._active.fusion if self._active is not None else "logsum"
        vc = b.selection.get("verdict_calibration")
        #: the verdict calibration maps (manifest ``selection.verdict_calibration``), None for a bundle
        #: without them (it reports raw confidences): :meth:`verdict_confidence`
        self.verdict_calibration = None if vc is None else VerdictCalibration.from_manifest(
            vc, len(self._names), "manifest.yaml: selection.verdict_calibration")
        self._last: tuple[tuple, dict[str, np.ndarray], np.ndarray, str] | None = None
        self._last_image: np.ndarray | None = None
        #: the alignment warning of the IOV image of the last :meth:`rank_views` ("" when none)
        self.last_rank_warning = ""
        #: seconds spent per stage (:data:`STAGES`) since the last :meth:`reset_timings`
        self.timings: dict[str, float] = dict.fromkeys(STAGES, 0.0)

    def reset_timings(self) -> None:
        """Zero :attr:`timings` (the verifier does it at the start of each verification)."""
        self.timings = dict.fromkeys(STAGES, 0.0)

    def _timed(self, stage: str, t0: float) -> None:
        self.timings[stage] += time.perf_counter() - t0

    def warm_up(self) -> None:
        """Run one synthetic image through every stage the verifier uses (the backbone once, the
        novelty scorers, the ranking, every view's detector, the fallback rule), so the first
        verification pays none of onnxruntime's or numpy's first-call allocations; then forget it
        (no cached features, zeroed timings, the CNN counter unchanged)."""
        counted = self.extractor.forward_images_
        view = self.iov or self._names[0]
        height, width = self.trained_sizes.get(view, (480, 640))
        image = np.full((height, width, 3), 127, np.uint8)
        if self._novelty:
            self.novelty(view, image)
        self.rank_views(image)
        self.conclude([self.classify(view, image)], 1.0, 1)
        feats = self._prepared(view, image)[0]
        for v in self._names:  # the other views' detectors and scorers, on these features
            self._detectors[v].predict_proba(feats[self.bundle.feature_kind])
            if v in self._novelty:
                self._novelty[v].score_samples(feats[NOVELTY_KIND])
        self._last = self._last_image = None
        self.extractor.forward_images_ = counted
        self.last_rank_warning = ""
        self.reset_timings()

    @property
    def mode(self) -> str:
        """The mode ``train`` chose: ``static``, ``active`` or ``active+fallback``."""
        return str(self.bundle.selection["mode"])

    @property
    def default_mode(self) -> str:
        """The verifier's default: ``active`` when train chose active (with or without fallback)."""
        return "static" if self.mode == "static" or self.iov is None else "active"

    @property
    def success_class(self) -> str:
        return self.bundle.success_class

    @property
    def iov(self) -> str | None:
        """The information-optimizing view, or None for a static-only bundle."""
        return self._iov

    @property
    def max_views(self) -> int:
        """Default fallback budget (views classified per verification): the bundle's choice."""
        return int(self.bundle.selection.get("fallback_budget", 1))

    def threshold_for(self, budget: int) -> float:
        """Fused confidence below which the next-ranked view is taken, for ``budget`` views."""
        if budget <= 1:
            return 0.0
        if self._active is not None:
            return self._active.threshold(min(int(budget), len(self._names)))
        # a static-only bundle learned no threshold: a budget raised by the user is used in full
        return float(self.bundle.selection.get("fallback_threshold", 1.0))

    @property
    def risk(self) -> dict[str, Any]:
        """The manifest's ``selection.risk`` (``viewsel train --max-miss-rate``), or {} when none."""
        return dict(self.bundle.selection.get("risk") or {})

    @property
    def max_miss_rate(self) -> float:
        """The bundle's miss rate when ``train`` certified it for the bundle's own mode and budget, else 0 (off)."""
        r = self.risk
        return float(r["max_miss_rate"]) if r.get("certified") else 0.0

    def risk_levels(self, mode: str, budget: int) -> dict[float, float]:
        """``{miss rate: success threshold}`` certified for the ``active`` or ``static`` ranking at ``budget``."""
        out = {}
        for a, table in (self.risk.get("levels") or {}).items():
            lam = (table.get(mode) or {}).get(str(int(budget)))
            if lam is not None:
                out[float(a)] = float(lam)
        return dict(sorted(out.items()))

    def success_gate(self, mode: str, budget: int, max_miss_rate: float | None = None) -> SuccessGate:
        """The success threshold for a verification along the ``mode`` ranking with ``budget`` views.

        ``max_miss_rate``: None = the bundle's (:attr:`max_miss_rate`), 0 = off. The threshold of
        the largest certified miss rate at or below it is used (a bound certified for a smaller
        miss rate holds for a larger one); without one the gate stays on with :data:`NEVER` and
        ``reason`` says why (nothing is then called success).
        """
        alpha = self.max_miss_rate if max_miss_rate is None else float(max_miss_rate)
        if alpha <= 0.0:
            return SuccessGate(0.0, 0.0, None)
        levels = {a: lam for a, lam in self.risk_levels(mode, budget).items() if a <= alpha + 1e-12}
        if levels:
            a = max(levels)
            return SuccessGate(alpha, a, levels[a])
        have = self.risk_levels(mode, budget)
        certified = (f"certified there: {', '.join(f'{a:g}' for a in have)}" if have
                     else "none certified there")
        delta = self.risk.get("delta")
        return SuccessGate(alpha, 0.0, NEVER,
                           f"the bundle certified no success threshold for max_miss_rate {alpha:g} on the {mode} "
                           f"ranking with {int(budget)} view(s) ({certified}"
                           + (f"; delta {delta:g}" if delta is not None else "") + ")")

    def verdict_confidence(self, raw: float, mode: str, budget: int) -> float:
        """The confidence a verdict reports: its raw confidence (the one fallback rule's, what every
        threshold decides on) through the bundle's verdict calibration map of the ranking followed
        (``mode``: ``active`` or ``static``) and the budget (``max_views``, at most the number of
        views): ``sigmoid(a · logit(raw) + b)`` with ``a >= 0``, monotone
        (:mod:`viewsel_ros.runtime.verdict_calibration`). ``raw`` itself for a bundle without the map
        (older or static-only bundles) or a ranking and budget it has none for.

        Raises:
            BundleError: ``mode`` is not a ranking.
        """
        if mode not in RANKINGS:
            raise BundleError("verdict_confidence", f"mode must be one of {RANKINGS} (the ranking followed), got "
                              f"{mode!r}", "pass the verdict's mode")
        if self.verdict_calibration is None:
            return float(raw)
        t = time.perf_counter()
        out = self.verdict_calibration.confidence(raw, mode, min(max(1, int(budget)), len(self._names)))
        self._timed("conclude", t)
        return out

    @property
    def views(self) -> list[str]:
        return list(self._names)

    def pose(self, view: str):
        """The view's pose in the bundle's frame (None when unknown)."""
        return self.bundle.views.view(view).pose

    @property
    def has_novelty(self) -> bool:
        """True when the bundle scores the novelty of every view's images (:meth:`novelty`)."""
        return bool(self._novelty)

    def novelty(self, view: str, image: np.ndarray) -> tuple[float, float]:
        """How unlike ``view``'s training images ``image`` is: ``(score, threshold)``; above the
        threshold the image is unfamiliar (:mod:`viewsel_ros.runtime.novelty`: about 1 for a typical
        training image). Reuses the features of the image's other uses (one CNN pass per image).

        Raises:
            BundleError: the bundle has no novelty scorers (``has_novelty`` is False), or an unknown view.
        """
        if not self._novelty:
            raise BundleError("novelty", "this bundle has no novelty scorers",
                              "retrain with this version of `viewsel train` (or skip the check)")
        feats = self._prepared(view, image)[0]
        scorer = self._novelty[view]
        t = time.perf_counter()
        score = float(scorer.score_samples(feats[NOVELTY_KIND])[0])
        self._timed("novelty", t)
        return score, float(scorer.threshold_)

    def novelty_threshold(self, view: str) -> float | None:
        """``view``'s novelty threshold (None when the bundle has no novelty scorers)."""
        scorer = self._novelty.get(view)
        return None if scorer is None else float(scorer.threshold_)

    @property
    def has_heatmaps(self) -> bool:
        """True when the detectors can explain themselves with heat maps (the forest)."""
        return self.detector_type == "forest"

    def _prepared(self, view: str, image: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, str]:
        """Features, the pixels they came from (aligned, roi-cropped) and an alignment warning.

        The last image's results are kept, so the IOV image that also turns out to be the OCV
        (or is ranked and then classified, or explained by a heat map) goes through the CNN once.
        The same array object again is the same image when it is read-only (the verifier passes its
        decoded images read-only); a writable one is also compared by a checksum of sampled pixels
        (an array refilled in place differs)."""
        if view not in self._rois:
            raise BundleError("view", f"{view!r} is not a view of this model", f"one of {self.views}")
        t = time.perf_counter()
        last = self._last
        if (last is not None and last[0][0] == view and self._last_image is image and not image.flags.writeable
                and last[0][2] == image.shape):
            self._timed("prepare", t)
            return last[1], last[2], last[3]
        # same view, same array object, same sampled pixels (an array refilled in place differs)
        key = (view, id(image), image.shape, zlib.crc32(np.ascontiguousarray(image[::7, ::7]).data))
        if last is not None and last[0] == key:
            self._timed("prepare", t)
            return last[1], last[2], last[3]
        warnings = []
        seen = image
        size = self.trained_sizes.get(view)
        if size is not None and image.ndim == 3 and image.shape[:2] != size:
            # as training did with a view's images of another size (io.images.resize_to)
            seen = resize_to(image, *size)
            warnings.append(f"{view}: image {image.shape[1]}x{image.shape[0]} differs from the trained size "
                            f"{size[1]}x{size[0]}; resized to it, as training does")
        if view in self._align:
            al = self._align[view].align(seen)
            seen = al.image
            if not al.ok:
                warnings.append(f"{view}: the image was not aligned to the training reference ({al.reason})")
        warning = "; ".join(warnings)
        roi = self._rois[view]
        self._timed("prepare", t)
        t = time.perf_counter()
        out = self.extractor.extract([seen], rois=[roi])
        self._timed("features", t)
        if roi is not None:
            x, y, w, h = roi
            seen = seen[y:y + h, x:x + w]
        self._last = (key, out, seen, warning)
        self._last_image = image  # held, so that its id is not reused while it is the cached one
        return out, seen, warning

    def features(self, view: str, image: np.ndarray, kind: str | None = None) -> np.ndarray:
        """The (D,) feature vector of ``image`` as seen by ``view`` (resized to the view's trained
        size when it differs — the returned outcomes carry a warning then —, aligned when the model
        aligns that view, then its roi applied)."""
        return self._prepared(view, image)[0][kind or self.bundle.feature_kind][0]

    def classify(self, view: str, image: np.ndarray) -> Outcome:
        """Judge the outcome from ``view``'s image: the detector's decision (what cross-validation
        scored) and the calibrated probability of that class as its confidence (the forest: the
        most probable class and its probability, the mean of its trees' leaves)."""
        feats, _, warning = self._prepared(view, image)
        t = time.perf_counter()
        x = feats[self.bundle.feature_kind]
        det = self._detectors[view]
        proba = det.predict_proba(x)[0]
        if self.detector_type == "forest":
            k = int(np.argmax(proba))
        else:
            k = int(decisions_to_index(det.decision_function(x))[0])
        classes = [str(c) for c in det.classes_]
        self._timed("classify", t)
        return Outcome(view=view, outcome=classes[k], confidence=float(proba[k]),
                       probabilities={c: float(p) for c, p in zip(classes, proba)}, warning=warning)

    def heatmap(self, view: str, image: np.ndarray, class_: str | None = None) -> tuple[np.ndarray, np.ndarray,
                                                                                        tuple[int, int, int, int]]:
        """The forest's heat map of ``image`` from ``view`` (paper Fig. 4).

        Args:
            view: a view of the model.
            image: its uint8 RGB image.
            class_: the class whose probability weighs the patches (None: the predicted class).

        Returns:
            ``(cells, seen, box)``: the (S, S) cell weights, the RGB pixels the detector saw (the
            image aligned and cut to the view's roi, as trained) and the ``(x, y, w, h)`` box of
            ``seen`` the cells cover (the backbone's centre square); draw it with
            ``viewsel_ros.vision.overlay.overlay(seen, cells, box=box)``.

        Raises:
            BundleError: the model's detector is not the forest, or an unknown view.
        """
        if not self.has_heatmaps:
            raise BundleError("heat map", f"the model's {self.detector_type} detector has no heat maps",
                              "train with `viewsel train --detector forest`")
        feats, seen, _ = self._prepared(view, image)
        cells = self._detectors[view].heatmap(feats[self.bundle.feature_kind][0], class_)
        return cells, seen, backbone_box(self.backbone, seen.shape[0], seen.shape[1])

    def heatmap_overlay(self, view: str, image: np.ndarray, class_: str | None = None, **kw: Any) -> np.ndarray:
        """:meth:`heatmap` drawn over the pixels the detector saw: (h, w, 3) uint8 RGB.
        ``kw`` goes to :func:`viewsel_ros.vision.overlay.overlay` (alpha, colormap, vmax, interpolation)."""
        cells, seen, box = self.heatmap(view, image, class_)
        return overlay(seen, cells, box=box, **kw)

    def rank_views(self, iov_image: np.ndarray | None = None) -> list[RankedView]:
        """Views best first: by the active selector's scores on the IOV image when given (and the
        bundle has one), else by cross-validated accuracy (no image needed)."""
        self.last_rank_warning = ""
        if iov_image is not None and self._active is not None and self.iov is not None:
            feats, _, self.last_rank_warning = self._prepared(self.iov, iov_image)
            t = time.perf_counter()
            x = feats[self.iov_kind][0]
            scores = self._active.scores(x)
            order = rank_by_scores(scores, self._active.static_rank)  # = ActiveRuntime.rank, scored once
            ranked = [RankedView(self._names[int(i)], float(scores[int(i)])) for i in order]
            self._timed("rank", t)
            return ranked
        scores = self.bundle.selection.get("scores", {})
        return [RankedView(v, float(scores.get(v, 0.0))) for v in self.bundle.selection["ranking"]]

    def conclude(self, outcomes: list[Outcome], threshold: float, budget: int,
                 success_threshold: float | None = None) -> tuple[Outcome, bool]:
        """The fallback's conclusion after the views classified so far, and whether to stop.

        The one fallback rule (:func:`viewsel_ros.runtime.fallback.fallback_step`, with the
        model's fusion): one view gives its own outcome; several are fused. ``stop`` is True once
        the confidence reaches ``threshold`` or ``budget`` views were used. With
        ``success_threshold`` λ (the bundle's, from :meth:`success_gate`) a success conclusion
        only stops with a confidence >= max(threshold, λ), and the returned outcome's
        ``uncertain`` says it is a success below λ.
        """
        if not outcomes:
            raise BundleError("fallback", "no outcome to conclude from", "classify at least one view first")
        t = time.perf_counter()
        try:
            return self._conclude(outcomes, threshold, budget, success_threshold)
        finally:
            self._timed("conclude", t)

    def _conclude(self, outcomes: list[Outcome], threshold: float, budget: int,
                  success_threshold: float | None) -> tuple[Outcome, bool]:
        classes = sorted(outcomes[0].probabilities)
        probas = np.array([[o.probabilities[c] for c in classes] for o in outcomes])
        gate = {} if success_threshold is None else {"success": classes.index(self.success_class),
                                                     "success_threshold": float(success_threshold)}
        step = fallback_step(probas, threshold, budget, first_pred=classes.index(outcomes[0].outcome),
                             fusion=self.fusion, **gate)
        if len(outcomes) == 1:
            return (replace(outcomes[0], uncertain=True) if step.uncertain else outcomes[0]), step.stop
        k = step.pred
        fused = Outcome(view="+".join(o.view for o in outcomes), outcome=classes[k], confidence=step.confidence,
                        probabilities={c: float(v) for c, v in zip(classes, step.proba)},
                        warning="; ".join(o.warning for o in outcomes if o.warning), uncertain=step.uncertain)
        return fused, step.stop

    def fuse(self, outcomes: list[Outcome]) -> Outcome:
        """Fuse several views' calibrated probabilities (the model's fusion rule; default the
        product rule, a sum of clipped log-probabilities). One view: its own outcome."""
        return self.conclude(outcomes, threshold=1.0, budget=len(outcomes))[0]


def _trained_sizes(bundle: Bundle, alignments: dict[str, ViewAlignment]) -> dict[str, tuple[int, int]]:
    """``{view: (height, width)}`` from the manifest's ``training.image_sizes`` (``{view: [width,
    height]}``, written by ``train``); for a bundle without it, the aligned views' reference size.

    Raises:
        BundleError: an entry is not two positive integers or names no view of the model.
    """
    out = {v: al.image_shape for v, al in alignments.items()}
    given = (bundle.training or {}).get("image_sizes")
    if given is None:
        return out
    where = "manifest.yaml: training.image_sizes"
    if not isinstance(given, dict):
        raise BundleError(where, f"must map views to [width, height], got {given!r}", "retrain with `viewsel train`")
    names = set(bundle.views.names)
    for view, wh in given.items():
        ok = (isinstance(wh, (list, tuple)) and len(wh) == 2
              and all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in wh))
        if view not in names or not ok:
            raise BundleError(f"{where}.{view}", f"must be [width, height] in pixels of a view of the model, "
                              f"got {wh!r}", "retrain with `viewsel train`")
        out[str(view)] = (int(wh[1]), int(wh[0]))
    return out
