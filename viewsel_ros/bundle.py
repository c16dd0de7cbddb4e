"""The model bundle: a trained verifier on disk, and the runtime object a node calls.

A bundle is a directory with two files:

* ``manifest.yaml`` — schema version, the views (names, topics, poses), classes and success
  class, the backbone (name, sha256, preprocessing), the feature kind, the detector type and
  hyper-parameters, the selection result (static ranking and, later, the active IOV), and a
  training summary (trial and class counts, cross-validation figures, a fingerprint of the
  training data), plus the sha256 of ``weights.npz``;
* ``weights.npz`` — every learned number as a plain array (``allow_pickle=False``): per view the
  detector (``detector/<view>/...``: the SVM's scaler, weights and calibration, or the
  discriminative forest's node arrays), the active selector (``active/...``) and, for a model
  trained on aligned images, each view's alignment (``align/<view>/...``: reference, crop, ECC
  settings; :class:`viewsel_ros.alignment.ViewAlignment`).

Loading validates every field and refuses a bundle whose schema version, backbone checksum,
weights checksum or array shapes do not match, naming the field and the fix. Classifying from a
bundle (:class:`VerifierModel`) needs only numpy and onnxruntime.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import shutil
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .contract import ViewsConfig
from .errors import BundleError, ViewselError

SCHEMA = "viewsel.bundle/1"
MANIFEST = "manifest.yaml"
WEIGHTS = "weights.npz"
MODES = ("static", "active", "active+fallback")


def sha256_bytes_of(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass
class Bundle:
    """A trained model, in memory.

    Attributes:
        views: the views file the model was trained with (names, topics, poses, rois).
        classes: outcome classes, sorted.
        backbone: {name, sha256, ...} of the CNN the features came from.
        feature_kind: the detectors' features: ``pooled`` or ``pyramid`` (SVM), ``fmap`` (forest).
        detector: {type, params} of the per-view detectors (type ``svm`` or ``forest``).
        detectors: {view name: arrays of the fitted detector (``SVMDetector.to_arrays`` or
            ``DiscriminativeForest.to_arrays``)}.
        selection: {mode, ranking: [view, ...], scores: {view: accuracy}, best_view, ...}.
        training: summary (trials, class_counts, fingerprint, cv figures).
        active: arrays of the fitted active selector (``ActiveSelector.to_arrays``: the IOV, the
            S_{v,iov} SVMs, fallback thresholds); empty for a static-only bundle.
        alignments: {view name: ``ViewAlignment.to_arrays()``} for views whose images are aligned
            before features (empty: no alignment).
        extra_arrays: further named arrays, saved as they are.
    """

    views: ViewsConfig
    classes: tuple[str, ...]
    backbone: dict[str, Any]
    feature_kind: str
    detector: dict[str, Any]
    detectors: dict[str, dict[str, np.ndarray]]
    selection: dict[str, Any]
    training: dict[str, Any] = field(default_factory=dict)
    active: dict[str, np.ndarray] = field(default_factory=dict)
    alignments: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    extra_arrays: dict[str, np.ndarray] = field(default_factory=dict)
    created: str = ""

    @property
    def success_class(self) -> str:
        return self.views.success_class

    # --------------------------------------------------------------------- save
    def manifest(self, weights_sha256: str) -> dict[str, Any]:
        return {
            "schema": SCHEMA,
            "created": self.created or _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "classes": list(self.classes),
            "success_class": self.success_class,
            "views": self.views.to_dict(),
            "backbone": dict(self.backbone),
            "features": self.feature_kind,
            "detector": dict(self.detector),
            "selection": _plain(self.selection),
            "training": _plain(self.training),
            "weights": {"file": WEIGHTS, "sha256": weights_sha256},
        }

    def save(self, directory: str | Path, *, overwrite: bool = False) -> Path:
        """Write the bundle atomically: into a temporary sibling, renamed when complete.

        Raises:
            BundleError: ``directory`` exists and is not a bundle (never overwritten), or exists
                and ``overwrite`` is false.
        """
        directory = Path(directory)
        if directory.exists():
            if not overwrite:
                raise BundleError(str(directory), "already exists", "choose another --out or pass --force")
            if not (directory / MANIFEST).is_file():
                raise BundleError(str(directory), "exists and is not a viewsel bundle; refusing to replace it",
                                  "choose another --out")
        directory.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", dir=directory.parent))
        try:
            arrays: dict[str, np.ndarray] = {}
            for view, arrs in self.detectors.items():
                for key, value in arrs.items():
                    arrays[f"detector/{view}/{key}"] = np.asarray(value)
            for key, value in self.active.items():
                arrays[f"active/{key}"] = np.asarray(value)
            for view, arrs in self.alignments.items():
                for key, value in arrs.items():
                    arrays[f"align/{view}/{key}"] = np.asarray(value)
            for key, value in self.extra_arrays.items():
                arrays[f"extra/{key}"] = np.asarray(value)
            for key, value in arrays.items():
                if value.dtype == object:
                    raise BundleError(key, "is an object array, which cannot be stored without pickle",
                                      "store plain numeric or string arrays")
            np.savez(tmp / WEIGHTS, **arrays)
            manifest = self.manifest(sha256_bytes_of(tmp / WEIGHTS))
            (tmp / MANIFEST).write_text(yaml.safe_dump(manifest, sort_keys=False), encoding="utf-8")
            if directory.exists():
                shutil.rmtree(directory)
            tmp.replace(directory)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return directory

    # --------------------------------------------------------------------- load
    @classmethod
    def load(cls, directory: str | Path) -> Bundle:
        """Read and validate a bundle (see the module docstring for what is checked).

        Raises:
            BundleError: naming the file, the field and the fix.
        """
        directory = Path(directory)
        mpath, wpath = directory / MANIFEST, directory / WEIGHTS
        if not directory.is_dir():
            raise BundleError(str(directory), "model bundle directory not found",
                              "train one with `viewsel train ... --out DIR` and pass that DIR")
        for p in (mpath, wpath):
            if not p.is_file():
                raise BundleError(str(p), "missing from the bundle", "retrain with `viewsel train`")
        try:
            m = yaml.safe_load(mpath.read_text(encoding="utf-8"))
        except (yaml.YAMLError, UnicodeDecodeError) as exc:
            raise BundleError(str(mpath), f"not valid YAML ({str(exc).splitlines()[0]})",
                              "the bundle is damaged: retrain with `viewsel train`") from None
        where = str(mpath)
        if not isinstance(m, Mapping):
            raise BundleError(where, "is not a mapping", "retrain with `viewsel train`")
        if m.get("schema") != SCHEMA:
            raise BundleError(f"{where}: schema", f"is {m.get('schema')!r}, this viewsel_ros reads {SCHEMA!r}",
                              "retrain the bundle with this version of viewsel_ros")
        for key in ("classes", "views", "backbone", "features", "detector", "selection", "weights"):
            if key not in m:
                raise BundleError(f"{where}: {key}", "is missing", "retrain with `viewsel train`")
        try:
            views = ViewsConfig.from_dict(m["views"], source=f"{where}: views")
        except ViewselError as exc:
            raise BundleError(exc.where, exc.problem, "retrain with `viewsel train`") from None
        classes = m["classes"]
        if (not isinstance(classes, list) or len(classes) < 2 or not all(isinstance(c, str) for c in classes)
                or sorted(set(classes)) != classes):
            raise BundleError(f"{where}: classes", f"must be a sorted list of >= 2 distinct names, got {classes!r}",
                              "retrain with `viewsel train`")
        if m.get("success_class") != views.success_class:
            raise BundleError(f"{where}: success_class", f"{m.get('success_class')!r} differs from the views' "
                              f"{views.success_class!r}", "retrain with `viewsel train`")
        weights = m["weights"]
        if not isinstance(weights, Mapping) or weights.get("file") != WEIGHTS:
            raise BundleError(f"{where}: weights", f"must name {WEIGHTS}", "retrain with `viewsel train`")
        actual = sha256_bytes_of(wpath)
        if weights.get("sha256") != actual:
            raise BundleError(str(wpath), f"sha256 {actual[:16]}… does not match the manifest's "
                              f"{str(weights.get('sha256'))[:16]}…: the weights were changed or damaged",
                              "restore the bundle from its source or retrain with `viewsel train`")
        backbone = m["backbone"]
        if not isinstance(backbone, Mapping) or not isinstance(backbone.get("name"), str) \
                or not isinstance(backbone.get("sha256"), str):
            raise BundleError(f"{where}: backbone", "must give name and sha256", "retrain with `viewsel train`")
        from .backbone import get_spec

        try:
            spec = get_spec(backbone["name"])
        except ViewselError as exc:
            raise BundleError(f"{where}: backbone.name", exc.problem,
                              "install the viewsel_ros version the bundle was trained with, or retrain") from None
        if spec.sha256 != backbone["sha256"]:
            raise BundleError(f"{where}: backbone.sha256", f"the bundle was trained on backbone "
                              f"{backbone['name']} with sha256 {backbone['sha256'][:16]}…, this install has "
                              f"{spec.sha256[:16]}…", "retrain the bundle with this install's backbone")
        kind = m["features"]
        from .features import FEATURE_KINDS, feature_dims

        if kind not in FEATURE_KINDS:
            raise BundleError(f"{where}: features", f"unknown feature kind {kind!r}", f"one of {FEATURE_KINDS}")
        detector = m["detector"]
        if not isinstance(detector, Mapping) or detector.get("type") not in DETECTOR_TYPES:
            raise BundleError(f"{where}: detector", f"unknown detector {detector!r}", f"one of {DETECTOR_TYPES}")
        selection = m["selection"]
        if not isinstance(selection, Mapping) or selection.get("mode") not in MODES:
            raise BundleError(f"{where}: selection.mode", f"must be one of {MODES}, got "
                              f"{selection.get('mode') if isinstance(selection, Mapping) else selection!r}",
                              "retrain with `viewsel train`")
        ranking = selection.get("ranking")
        if not isinstance(ranking, list) or sorted(ranking) != sorted(views.names):
            raise BundleError(f"{where}: selection.ranking", "must list every view once", "retrain with `viewsel train`")
        try:
            with np.load(wpath, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except (ValueError, OSError) as exc:
            raise BundleError(str(wpath), f"cannot be read without pickle ({exc})", "retrain with `viewsel train`") from None
        detectors: dict[str, dict[str, np.ndarray]] = {}
        alignments: dict[str, dict[str, np.ndarray]] = {}
        active: dict[str, np.ndarray] = {}
        extra: dict[str, np.ndarray] = {}
        for key, value in arrays.items():
            head, _, rest = key.partition("/")
            if head in ("detector", "align"):
                view, _, name = rest.partition("/")
                (detectors if head == "detector" else alignments).setdefault(view, {})[name] = value
            elif head == "active":
                active[rest] = value
            elif head == "extra":
                extra[rest] = value
        from .forest_runtime import check_forest_arrays
        from .linear import check_detector_arrays

        if (detector["type"] == "forest") != (kind == "fmap"):
            raise BundleError(f"{where}: features", f"a {detector['type']} detector cannot use {kind!r} features "
                              "(the forest reads the feature map 'fmap', the SVM a vector kind)",
                              "retrain with `viewsel train`")
        dim = feature_dims(spec)[kind]
        for view in views.names:
            if view not in detectors:
                raise BundleError(f"{wpath}: detector/{view}", "is missing", "retrain with `viewsel train`")
            if detector["type"] == "forest":
                check_forest_arrays(detectors[view], classes, spec.fmap_channels, f"{wpath}: detector/{view}")
                grid = int(np.asarray(detectors[view]["grid_size"]))
                if grid != spec.fmap_size:
                    raise BundleError(f"{wpath}: detector/{view}", f"the forest expects a {grid}x{grid} map, the "
                                      f"backbone gives {spec.fmap_size}x{spec.fmap_size}", "retrain with `viewsel train`")
            else:
                check_detector_arrays(detectors[view], classes, dim, f"{wpath}: detector/{view}")
        from .alignment import ViewAlignment

        for view, arrs in alignments.items():
            if view not in views.names:
                raise BundleError(f"{wpath}: align/{view}", f"{view!r} is not a view of the model",
                                  "retrain with `viewsel train`")
            ViewAlignment.from_arrays(arrs, where=f"{wpath}: align/{view}")
        iov = selection.get("iov")
        if selection["mode"] != "static" and not active:
            raise BundleError(f"{where}: selection.mode", f"is {selection['mode']!r} but {WEIGHTS} holds no active "
                              "selector", "retrain with `viewsel train`")
        if active:
            from .linear import check_active_arrays

            iov_kind = selection.get("iov_features", kind)
            if iov_kind not in FEATURE_KINDS:
                raise BundleError(f"{where}: selection.iov_features", f"unknown feature kind {iov_kind!r}",
                                  f"one of {FEATURE_KINDS}")
            check_active_arrays(active, n_views=len(views.names), n_features=feature_dims(spec)[iov_kind],
                                where=f"{wpath}: active")
            if iov != views.names[int(active["iov"])]:
                raise BundleError(f"{where}: selection.iov", f"{iov!r} differs from the stored selector's IOV "
                                  f"{views.names[int(active['iov'])]!r}", "retrain with `viewsel train`")
        return cls(views=views, classes=tuple(classes), backbone=dict(backbone), feature_kind=kind,
                   detector=dict(detector), detectors=detectors, selection=dict(selection),
                   training=dict(m.get("training") or {}), active=active, alignments=alignments, extra_arrays=extra,
                   created=str(m.get("created", "")))


def _plain(obj: Any) -> Any:
    """Turn numpy scalars/arrays and tuples into YAML-safe builtins."""
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


DETECTOR_TYPES = ("svm", "forest")


# ------------------------------------------------------------------------- runtime
@dataclass(frozen=True)
class Outcome:
    """What one view's detector says about one image."""

    view: str
    outcome: str
    confidence: float
    probabilities: dict[str, float]
    #: a problem the verdict should carry (e.g. the live image did not align); "" when none
    warning: str = ""


@dataclass(frozen=True)
class RankedView:
    view: str
    score: float


class VerifierModel:
    """The runtime face of a bundle: what the verifier node calls (no ROS, no scikit-learn inside).

    ``rank_views(iov_image)`` orders the views (Algorithm 2's scores from the IOV image in an
    active bundle, cross-validated accuracy otherwise); ``classify(view, image)`` is that view's
    detector; ``fuse`` combines several views' calibrated probabilities exactly as the evaluated
    fallback does (:func:`viewsel_ros.linear.fuse_probas`).

    Args:
        bundle: a loaded :class:`Bundle` (or a path to one).
        threads: onnxruntime intra-op threads.
    """

    def __init__(self, bundle: Bundle | str | Path, threads: int = 2) -> None:
        from .backbone import Backbone, get_spec
        from .features import FeatureExtractor
        from .alignment import ViewAlignment
        from .forest_runtime import ForestRuntime
        from .linear import ActiveRuntime, LinearDetectorRuntime

        self.bundle = bundle if isinstance(bundle, Bundle) else Bundle.load(bundle)
        b = self.bundle
        self.backbone = Backbone(get_spec(b.backbone["name"]), threads=threads)
        self.iov_kind = str(b.selection.get("iov_features", b.feature_kind))
        kinds = tuple(dict.fromkeys([b.feature_kind, self.iov_kind]))
        self.extractor = FeatureExtractor(self.backbone, kinds=kinds)
        self.detector_type = str(b.detector["type"])
        runtime = ForestRuntime if self.detector_type == "forest" else LinearDetectorRuntime
        self._detectors = {v: runtime.from_arrays(a, where=f"detector/{v}") for v, a in b.detectors.items()}
        self._align = {v: ViewAlignment.from_arrays(a, where=f"align/{v}") for v, a in b.alignments.items()}
        self._active = ActiveRuntime.from_arrays(b.active) if b.active else None
        self._rois = {v.name: v.roi for v in b.views.views}
        self._names = b.views.names
        self.fusion = self._active.fusion if self._active is not None else "logsum"
        self._last: tuple[tuple, dict[str, np.ndarray], np.ndarray, str] | None = None
        #: the alignment warning of the IOV image of the last :meth:`rank_views` ("" when none)
        self.last_rank_warning = ""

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
        if self._active is None or not self._active.needs_iov_image:
            return None
        return self._names[self._active.iov]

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
    def views(self) -> list[str]:
        return list(self._names)

    def pose(self, view: str):
        """The view's pose in the bundle's frame (None when unknown)."""
        return self.bundle.views.view(view).pose

    @property
    def has_heatmaps(self) -> bool:
        """True when the detectors can explain themselves with heat maps (the forest)."""
        return self.detector_type == "forest"

    def _prepared(self, view: str, image: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, str]:
        """Features, the pixels they came from (aligned, roi-cropped) and an alignment warning.

        The last image's results are kept, so the IOV image that also turns out to be the OCV
        (or is ranked and then classified, or explained by a heat map) goes through the CNN once."""
        if view not in self._rois:
            raise BundleError("view", f"{view!r} is not a view of this model", f"one of {self.views}")
        import zlib

        # same view, same array object, same sampled pixels (an array refilled in place differs)
        key = (view, id(image), image.shape, zlib.crc32(np.ascontiguousarray(image[::7, ::7]).data))
        if self._last is not None and self._last[0] == key:
            return self._last[1], self._last[2], self._last[3]
        warning = ""
        seen = image
        if view in self._align:
            al = self._align[view].align(image)
            seen = al.image
            if not al.ok:
                warning = f"{view}: the image was not aligned to the training reference ({al.reason})"
        roi = self._rois[view]
        out = self.extractor.extract([seen], rois=[roi])
        if roi is not None:
            x, y, w, h = roi
            seen = seen[y:y + h, x:x + w]
        self._last = (key, out, seen, warning)
        return out, seen, warning

    def features(self, view: str, image: np.ndarray, kind: str | None = None) -> np.ndarray:
        """The (D,) feature vector of ``image`` as seen by ``view`` (aligned when the model
        aligns that view, then its roi applied)."""
        return self._prepared(view, image)[0][kind or self.bundle.feature_kind][0]

    def classify(self, view: str, image: np.ndarray) -> Outcome:
        """Judge the outcome from ``view``'s image: the detector's decision (what cross-validation
        scored) and the calibrated probability of that class as its confidence (the forest: the
        most probable class and its probability, the mean of its trees' leaves)."""
        feats, _, warning = self._prepared(view, image)
        x = feats[self.bundle.feature_kind]
        det = self._detectors[view]
        proba = det.predict_proba(x)[0]
        if self.detector_type == "forest":
            k = int(np.argmax(proba))
        else:
            from .linear import decisions_to_index

            k = int(decisions_to_index(det.decision_function(x))[0])
        classes = [str(c) for c in det.classes_]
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
            ``heatmap.overlay(seen, cells, box=box)``.

        Raises:
            BundleError: the model's detector is not the forest, or an unknown view.
        """
        if not self.has_heatmaps:
            raise BundleError("heat map", f"the model's {self.detector_type} detector has no heat maps",
                              "train with `viewsel train --detector forest`")
        from .heatmap import backbone_box

        feats, seen, _ = self._prepared(view, image)
        cells = self._detectors[view].heatmap(feats[self.bundle.feature_kind][0], class_)
        return cells, seen, backbone_box(self.backbone, seen.shape[0], seen.shape[1])

    def heatmap_overlay(self, view: str, image: np.ndarray, class_: str | None = None, **kw: Any) -> np.ndarray:
        """:meth:`heatmap` drawn over the pixels the detector saw: (h, w, 3) uint8 RGB.
        ``kw`` goes to :func:`viewsel_ros.heatmap.overlay` (alpha, colormap, vmax, interpolation)."""
        from .heatmap import overlay

        cells, seen, box = self.heatmap(view, image, class_)
        return overlay(seen, cells, box=box, **kw)

    def rank_views(self, iov_image: np.ndarray | None = None) -> list[RankedView]:
        """Views best first: by the active selector's scores on the IOV image when given (and the
        bundle has one), else by cross-validated accuracy (no image needed)."""
        self.last_rank_warning = ""
        if iov_image is not None and self._active is not None and self.iov is not None:
            feats, _, self.last_rank_warning = self._prepared(self.iov, iov_image)
            x = feats[self.iov_kind][0]
            scores = self._active.scores(x)
            order = self._active.rank(x)
            return [RankedView(self._names[int(i)], float(scores[int(i)])) for i in order]
        scores = self.bundle.selection.get("scores", {})
        return [RankedView(v, float(scores.get(v, 0.0))) for v in self.bundle.selection["ranking"]]

    def fuse(self, outcomes: list[Outcome]) -> Outcome:
        """Fuse several views' calibrated probabilities (the model's fusion rule; default the
        product rule, a sum of clipped log-probabilities). One view: its own outcome."""
        if len(outcomes) == 1:
            return outcomes[0]
        from .linear import fuse_probas

        classes = sorted(outcomes[0].probabilities)
        probas = np.array([[o.probabilities[c] for c in classes] for o in outcomes])
        p = fuse_probas(probas, fusion=self.fusion)
        k = int(np.argmax(p))
        return Outcome(view="+".join(o.view for o in outcomes), outcome=classes[k], confidence=float(p[k]),
                       probabilities={c: float(v) for c, v in zip(classes, p)},
                       warning="; ".join(o.warning for o in outcomes if o.warning))
