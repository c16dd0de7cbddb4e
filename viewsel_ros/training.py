"""Offline training and evaluation from recordings: bags → data set → CV report → model bundle.

The glue the CLI calls; it knows no ROS and no argument parsing. Each step is a core module:
``bags.TrialReader`` (recording contract), ``features.FeatureExtractor`` (CNN, cache),
``dataset.build_dataset``, ``evaluation`` (R×k CV, nested static selection), ``detectors`` and
``forest`` (final per-view detectors), ``alignment`` (opt-in image registration) and ``bundle.Bundle``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from viewsel_ros.contract import ViewsConfig, load_labels_csv
from viewsel_ros.vision.dataset import EXAMPLES_PER_VIEW, Dataset, build_dataset
from viewsel_ros.errors import ConfigError
from viewsel_ros.progress import Progress


DEFAULT_FEATURES = "pooled"
DETECTORS = ("svm", "forest")
#: the forest's input: the backbone's feature map
FOREST_FEATURES = "fmap"
#: the largest fallback budget `train` may choose by default (images classified per verification)
DEFAULT_MAX_VIEWS = 3


def default_cache_dir() -> Path:
    """``$VIEWSEL_CACHE`` or ``$XDG_CACHE_HOME/viewsel_ros/features`` (``~/.cache/...``)."""
    if os.environ.get("VIEWSEL_CACHE"):
        return Path(os.environ["VIEWSEL_CACHE"])
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "viewsel_ros" / "features"


@dataclass
class LoadOptions:
    """How to turn bags into a data set."""

    bags: Sequence[str | Path]
    views: str | Path | None = None
    labels: str | Path | None = None
    strict: bool = False
    backbone: str | None = None
    kinds: Sequence[str] = (DEFAULT_FEATURES,)
    cache_dir: Path | None = None
    threads: int = 2
    #: align each view's images before features (ECC motion model ``translation`` or ``euclidean``; None: no)
    align: str | None = None
    #: trials the alignment reference and common crop are chosen from (the first ones)
    align_trials: int = 60


@dataclass
class Loaded:
    config: ViewsConfig
    dataset: Dataset
    dropped: list[tuple[str, str]]
    warnings: list[str]
    backbone: Any
    extractor: Any
    seconds: float
    #: {view: ViewAlignment arrays} when the images were aligned (the bundle stores them)
    alignments: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    #: what alignment did, per view: reference, crop, and every image that failed, with the reason
    alignment: dict[str, Any] = field(default_factory=dict)


def load_dataset(opts: LoadOptions, progress: Progress | None = None) -> Loaded:
    """Read the bags, cut trials, compute (or fetch cached) features.

    Raises:
        ViewselError: any contract, bag, image or backbone problem (see those modules).
    """
    from viewsel_ros.vision.backbone import DEFAULT_BACKBONE, Backbone, get_spec
    from viewsel_ros.io.bags import TrialReader
    from viewsel_ros.vision.features import FeatureExtractor

    t0 = time.perf_counter()
    config = ViewsConfig.load(opts.views) if opts.views else None
    labels = load_labels_csv(opts.labels) if opts.labels else None
    backbone = Backbone(get_spec(opts.backbone or DEFAULT_BACKBONE), threads=opts.threads)
    extractor = FeatureExtractor(backbone, kinds=tuple(opts.kinds), cache_dir=opts.cache_dir)
    reader = TrialReader(list(opts.bags), config, labels=labels, strict=opts.strict)
    config = reader.config
    total = reader.expected_trials
    trials: Any = reader
    alignments: dict[str, Any] = {}
    summary: dict[str, Any] = {}
    if opts.align:
        models = _fit_alignments(reader, config, opts, progress)
        reader = TrialReader(list(opts.bags), config, labels=labels, strict=opts.strict)
        summary = {"motion": opts.align, "fitted_on_trials": int(opts.align_trials),
                   "views": {v: {"reference_trial": ref, "crop": list(mdl.crop), "aligned": 0, "failed": []}
                             for v, (mdl, ref) in models.items()}}
        alignments = {v: mdl.to_arrays() for v, (mdl, _) in models.items()}
        trials = _aligned_trials(reader, {v: mdl for v, (mdl, _) in models.items()}, summary)
    dataset = build_dataset(trials, config, extractor, kinds=opts.kinds, total=total, progress=progress)
    return Loaded(config=config, dataset=dataset, dropped=list(reader.dropped), warnings=list(reader.warnings),
                  backbone=backbone, extractor=extractor, seconds=time.perf_counter() - t0,
                  alignments=alignments, alignment=summary)


def _fit_alignments(reader: Any, config: ViewsConfig, opts: LoadOptions, progress: Progress | None
                    ) -> dict[str, tuple[Any, str]]:
    """First pass: each view's ECC reference and common crop from the first ``align_trials`` trials."""
    from viewsel_ros.vision.alignment import fit_alignment
    from viewsel_ros.errors import DataError

    with_roi = [v.name for v in config.views if v.roi is not None]
    if with_roi:
        raise ConfigError("--align", f"views {with_roi} have a roi; alignment crops each view to the common area "
                          "of its registered images, which a fixed pixel roi cannot follow",
                          "remove the roi of those views or train without --align")
    if isinstance(opts.align_trials, bool) or not isinstance(opts.align_trials, int) or opts.align_trials < 2:
        raise ConfigError("align_trials", f"must be an integer >= 2, got {opts.align_trials!r}", "use 60")
    images: dict[str, list[np.ndarray]] = {n: [] for n in config.names}
    ids: list[str] = []
    for trial in reader:
        for n in config.names:
            images[n].append(trial.images[n])
        ids.append(trial.trial_id)
        if progress is not None:
            progress(len(ids), min(opts.align_trials, reader.expected_trials or opts.align_trials),
                     f"alignment: reading {trial.trial_id}")
        if len(ids) >= opts.align_trials:
            break
    if len(ids) < 2:
        raise DataError("--align", f"found {len(ids)} complete trial(s); alignment needs at least 2",
                        "record more trials or train without --align")
    out = {}
    for n in config.names:
        res = fit_alignment(images[n], motion=opts.align)
        out[n] = (res.model, ids[res.model.reference_index])
        if progress is not None:
            progress(len(out), len(config.names), f"alignment of {n}: {res.summary()}")
    return out


def _aligned_trials(reader: Any, models: dict[str, Any], summary: dict[str, Any]):
    """Second pass: every trial with its images aligned; each failure is recorded in ``summary``."""
    from dataclasses import replace

    for trial in reader:
        images = dict(trial.images)
        for n, model in models.items():
            al = model.align(images[n])
            images[n] = al.image
            entry = summary["views"][n]
            if al.ok:
                entry["aligned"] += 1
            else:
                entry["failed"].append({"trial": trial.trial_id, "reason": al.reason})
        yield replace(trial, images=images)


def detector_names(text: str | Sequence[str]) -> list[str]:
    """``"svm"``, ``"forest"``, ``"all"`` or a comma list → detector names, in order, validated.

    Raises:
        ConfigError: an unknown name or an empty list.
    """
    items = [t.strip() for t in text.split(",")] if isinstance(text, str) else [str(t) for t in text]
    items = [t for t in items if t]
    out: list[str] = []
    for t in items:
        for d in (DETECTORS if t == "all" else (t,)):
            if d not in DETECTORS:
                raise ConfigError("--detector", f"unknown detector {d!r}", f"one of {', '.join(DETECTORS)} or all")
            if d not in out:
                out.append(d)
    if not out:
        raise ConfigError("--detector", "no detector given", f"one of {', '.join(DETECTORS)} or all")
    return out


def kinds_for(detectors: Sequence[str], vector_kinds: Sequence[str] = (DEFAULT_FEATURES,)) -> tuple[str, ...]:
    """The feature kinds to load for these detectors: the vector kinds (the SVM's and the IOV's)
    and the forest's feature map ``fmap``."""
    kinds = [k for k in vector_kinds if k != FOREST_FEATURES] or [DEFAULT_FEATURES]
    if "forest" in detectors:
        kinds.append(FOREST_FEATURES)
    return tuple(dict.fromkeys(kinds))


def _heatmap_entry(loaded: Loaded, static: dict[str, Any], views_order: Sequence[str]) -> dict[str, Any] | None:
    """The report's ``heatmaps``: out-of-fold forest heat maps of the example trials."""
    from viewsel_ros.vision.overlay import backbone_box

    ds = loaded.dataset
    heat = static.get("_heat") or {}
    rois = {v.name: v.roi for v in loaded.config.views}
    classes = list(ds.classes)
    views: dict[str, list[dict[str, Any]]] = {}
    vmax = 0.0
    for view in views_order:
        if view not in ds.image_sizes or view not in heat:
            continue
        W, H = ds.image_sizes[view]
        x0, y0, w, h = rois.get(view) or (0, 0, W, H)
        bx, by, bw, bh = backbone_box(loaded.backbone, h, w)
        entries = []
        for t in range(min(EXAMPLES_PER_VIEW, ds.n_trials)):
            if t not in heat[view]:
                continue
            cells, proba = heat[view][t]
            k = int(np.argmax(proba))
            vmax = max(vmax, float(np.max(cells)))
            entries.append({"trial": str(ds.trial_ids[t]), "label": str(ds.labels[t]), "predicted": classes[k],
                            "confidence": float(proba[k]), "cells": np.round(cells, 4).tolist(),
                            "box": [int(x0 + bx), int(y0 + by), int(bw), int(bh)], "image_size": [int(W), int(H)]})
        views[view] = entries
    if not views:
        return None
    return {"detector": "forest", "grid_size": int(loaded.backbone.spec.fmap_size), "vmax": vmax,
            "note": "Out-of-fold: each map comes from the forest of the first repeat's fold that did not "
                    "train on that trial",
            "views": views}


def evaluate(loaded: Loaded, *, folds: int = 10, repeats: int = 10, seed: int = 0,
             detectors: Sequence[str] = ("svm",), kinds: Sequence[str] | None = None, active: bool = True,
             max_views: int = DEFAULT_MAX_VIEWS, forest_params: dict[str, Any] | None = None,
             models: dict[str, Any] | None = None, progress: Progress | None = None) -> dict[str, Any]:
    """The cross-validation report (schema ``viewsel.report/1``) of a loaded data set.

    Every detector is scored on the same splits (paired). The SVM reads the first vector feature
    kind, the forest the feature map ``fmap``; both fill ``detectors`` (static selection) and
    ``active`` (two-stage IOV → OCV selection with fallback, nested, on the same splits; the IOV
    classifier is always the SVM on the vector features, so ``active.forest`` is the paper's
    SVM-on-CNN IOV with forest OCVs). ``mode`` (which of static / active / active+fallback the
    figures support, with at most ``max_views`` images classified per verification) comes from
    the first detector. When several vector kinds were loaded, every kind's SVM static figures
    are also given under ``features_compared``; with the forest, ``heatmaps`` holds out-of-fold
    heat maps of the example trials (for the HTML report).

    Args:
        models: if given, filled with what was fitted on all trials: ``{"active": {detector:
            (ActiveSelector, info)}}`` (info of the forest holds the all-trial forests), so
            :func:`train` does not fit them again.
    """
    from viewsel_ros.evaluate.active import evaluate_active
    from viewsel_ros.evaluate.cv import make_splits
    from viewsel_ros.evaluate.report import build_report
    from viewsel_ros.evaluate.static import evaluate_static

    ds = loaded.dataset
    detectors = detector_names(list(detectors))
    vector = [k for k in (kinds or ds.features) if k != FOREST_FEATURES]
    if not vector and ("svm" in detectors or (active and len(ds.views) >= 2)):
        raise ConfigError("--features", "no vector feature kind (pooled or pyramid) was loaded",
                          "load pooled features too (the SVM and the active selector's IOV use them)")
    ds.require_trainable()
    splits = make_splits(ds.labels, folds=folds, repeats=repeats, seed=seed)
    t0 = time.perf_counter()

    def X_of(det: str, kind: str) -> np.ndarray:
        return ds.X(FOREST_FEATURES) if det == "forest" else ds.X(kind)

    def static_of(det: str, kind: str) -> dict[str, Any]:
        return evaluate_static(X_of(det, kind), ds.labels, list(ds.views), splits, detector=det, seed=seed,
                               params=forest_params if det == "forest" else None, progress=progress,
                               heat_trials=range(EXAMPLES_PER_VIEW) if det == "forest" else ())

    per_kind: dict[str, dict[str, Any]] = {}
    first = vector[0] if vector else FOREST_FEATURES
    per_kind[first] = {d: static_of(d, first) for d in detectors}
    for kind in vector[1:]:
        per_kind[kind] = {d: static_of(d, kind) for d in detectors if d != "forest"}
    t_static = time.perf_counter() - t0
    active_results: dict[str, Any] = {}
    if active and len(ds.views) >= 2:
        for d in detectors:
            st = per_kind[first][d]
            active_results[d] = evaluate_active(
                X_of(d, first), ds.labels, list(ds.views), splits, detector=d,
                X_iov=ds.X(first) if d == "forest" else None,
                params=forest_params if d == "forest" else None, static_result=st,
                forest_outputs=st.get("_outputs"), generic_views=loaded.config.generic_views, seed=seed,
                mode_max_budget=max_views, progress=progress, return_model=models is not None)
            if models is not None:
                models.setdefault("active", {})[d] = active_results[d]["_model"]
    report = build_report(per_kind[first], trials=ds.n_trials, classes=list(ds.classes), views=list(ds.views),
                          protocol={"folds": folds, "repeats": repeats, "seed": seed},
                          active=active_results or None)
    det0 = detectors[0]
    if active_results:
        m = active_results[det0]["mode"]
        report["mode"] = {"chosen": m["mode"], "budget": int(m["budget"]), "reason": m["reason"], "detector": det0}
    else:
        report["mode"] = {"chosen": "static", "budget": 1, "detector": det0,
                          "reason": "active selection not evaluated" if len(ds.views) >= 2 else "one view only"}
    report["features"] = first
    report["detector_features"] = {d: (FOREST_FEATURES if d == "forest" else first) for d in detectors}
    report["class_counts"] = ds.class_counts()
    report["generic_views"] = loaded.config.generic_views
    report["dropped_trials"] = [{"trial": t, "reason": r} for t, r in loaded.dropped]
    report["fingerprint"] = ds.fingerprint
    report["backbone"] = {"name": loaded.backbone.spec.name, "sha256": loaded.backbone.sha256}
    if loaded.alignment:
        report["alignment"] = loaded.alignment
    if len(vector) > 1:
        report["features_compared"] = {
            k: {d: {"best_view": r["best_view"], "best_view_accuracy": r["best_view_accuracy"],
                    "mean_view_accuracy": r["mean_view_accuracy"], "static_accuracy": r["static"]["accuracy"]}
                for d, r in per_kind[k].items()} for k in vector}
    if "forest" in detectors:
        entry = _heatmap_entry(loaded, per_kind[first]["forest"], report["detectors"]["forest"]["ranking"])
        if entry:
            report["heatmaps"] = entry
    report["timing"] = {"load_s": round(loaded.seconds, 3), "static_cv_s": round(t_static, 3),
                        "cv_s": round(time.perf_counter() - t0, 3)}
    report["note"] = (f"accuracies are means over {repeats} repeats of the same (paired) stratified "
                      f"{folds}-fold splits; with a few dozen trials one repeat swings by about ±5 points")
    return report


def mode_accuracy(report: dict[str, Any], det: str) -> tuple[float, dict[str, Any]]:
    """The nested accuracy of the mode ``det``'s figures support, and that mode (report ``mode`` form)."""
    act = report.get("active", {}).get(det)
    static = float(report["detectors"][det]["static"]["accuracy"])
    if not act:
        return static, {"chosen": "static", "budget": 1, "detector": det,
                        "reason": report.get("mode", {}).get("reason", "active selection not evaluated")}
    m = act["mode"]
    acc = {"static": static, "active": float(act["accuracy"])}.get(m["mode"])
    if acc is None:
        acc = float(act["fallback"][str(m["budget"])])
    return acc, {"chosen": m["mode"], "budget": int(m["budget"]), "reason": m["reason"], "detector": det}


def choose_detector(report: dict[str, Any]) -> str:
    """With several detectors evaluated, the one whose chosen mode has the highest nested accuracy
    (ties: the first, the SVM before the forest); sets ``report["mode"]`` to that detector's mode
    and, with several, says why under ``report["mode"]["detector_reason"]``."""
    dets = list(report["detectors"])
    scored = [(mode_accuracy(report, d), d) for d in dets]
    (best_acc, mode), best = max(scored, key=lambda t: (t[0][0], -dets.index(t[1])))
    if len(dets) > 1:
        others = ", ".join(f"{d} {100 * a:.1f} % ({m['chosen']}, budget {m['budget']})"
                           for (a, m), d in scored if d != best)
        mode["detector_reason"] = (f"{best}: {100 * best_acc:.1f} % nested ({mode['chosen']}, budget "
                                   f"{mode['budget']}) vs {others}, on the same paired splits")
    report["mode"] = mode
    return best


def train(loaded: Loaded, out: str | Path, *, folds: int = 10, repeats: int = 10, seed: int = 0,
          detector: str = "svm", force: bool = False, active: bool = True, max_views: int = DEFAULT_MAX_VIEWS,
          forest_params: dict[str, Any] | None = None, progress: Progress | None = None) -> tuple[Path, dict]:
    """Evaluate (for the CV figures and the static ranking), fit every view's detector on all
    trials, and write the bundle. Returns the bundle path and the report.

    ``detector`` may name several (``"all"``, ``"svm,forest"``): all are evaluated on the same
    paired splits and the bundle keeps the one whose chosen mode has the highest nested accuracy
    (:func:`choose_detector`; the reason is in the manifest's ``training.mode``)."""
    from viewsel_ros.bundle import Bundle
    from viewsel_ros.learn.svm import SVMDetector
    from viewsel_ros.evaluate.deciders import forest_settings

    names = detector_names(detector)
    vector = [k for k in loaded.dataset.features if k != FOREST_FEATURES]
    kind = vector[0] if vector else FOREST_FEATURES
    models: dict[str, Any] = {}
    report = evaluate(loaded, folds=folds, repeats=repeats, seed=seed, detectors=names, kinds=vector or None,
                      active=active, max_views=max_views, forest_params=forest_params, models=models,
                      progress=progress)
    detector = choose_detector(report)
    ds = loaded.dataset
    det_report = report["detectors"][detector]
    fitted = models.get("active", {}).get(detector)
    detectors = {}
    if detector == "forest":
        settings = forest_settings(forest_params, seed)
        params = {k: v for k, v in settings.items() if k != "oob_score"}
        if fitted is not None:
            forests = fitted[1]["forests"]
        else:
            from viewsel_ros.learn.forest import DiscriminativeForest

            X = ds.X(FOREST_FEATURES)
            forests = [DiscriminativeForest(**params).fit(X[:, j], ds.labels) for j in range(len(ds.views))]
        detectors = {view: f.to_arrays() for view, f in zip(ds.views, forests)}
        det_kind = FOREST_FEATURES
    else:
        X = ds.X(kind)
        for j, view in enumerate(ds.views):
            detectors[view] = SVMDetector(random_state=seed).fit(X[:, j, :], ds.labels).to_arrays()
        params = SVMDetector(random_state=seed).get_params()
        det_kind = kind
    per_view = det_report["per_view"]
    ranking = list(det_report["ranking"])
    mode = report["mode"]
    selection: dict[str, Any] = {
        "mode": mode["chosen"], "mode_reason": mode["reason"], "fallback_budget": int(mode["budget"]),
        "ranking": ranking, "best_view": ranking[0],
        "scores": {v: per_view[v]["accuracy"] for v in ds.views},
        "static_accuracy": det_report["static"]["accuracy"]}
    active_arrays: dict[str, np.ndarray] = {}
    if "active" in report and fitted is not None:
        selector = fitted[0]
        active_arrays = selector.to_arrays()
        act = report["active"][detector]
        selection.update(iov=ds.views[selector.iov_], iov_features=kind, active_accuracy=act["accuracy"],
                         oracle_accuracy=act["oracle_accuracy"],
                         fallback_accuracy={k: float(v) for k, v in act["fallback"].items()})
        if int(mode["budget"]) >= 2:
            selection["fallback_threshold"] = float(selector.thresholds_[int(mode["budget"]) - 1])
    bundle = Bundle(
        views=loaded.config, classes=ds.classes,
        backbone={"name": loaded.backbone.spec.name, "sha256": loaded.backbone.sha256,
                  "input_size": loaded.backbone.spec.input_size, "resize_short": loaded.backbone.spec.resize_short,
                  "scale": loaded.backbone.spec.scale, "offset": loaded.backbone.spec.offset},
        feature_kind=det_kind,
        detector={"type": detector, "params": _plain_params(params)},
        detectors=detectors,
        selection=selection,
        active=active_arrays,
        alignments=dict(loaded.alignments),
        training={"trials": ds.n_trials, "class_counts": ds.class_counts(), "fingerprint": ds.fingerprint,
                  "sources": sorted(set(ds.sources.tolist())), "cv": report["detectors"][detector],
                  "protocol": report["protocol"], "dropped_trials": report["dropped_trials"],
                  "active": _active_summary(report.get("active", {}).get(detector)), "mode": report["mode"],
                  **({"alignment": loaded.alignment} if loaded.alignment else {})},
    )
    path = bundle.save(out, overwrite=force)
    return path, report


def _active_summary(act: dict[str, Any] | None) -> dict[str, Any] | None:
    """The nested active figures worth keeping in a bundle's manifest."""
    if not act:
        return None
    keys = ("accuracy", "std", "iov", "iov_chosen", "ocv_counts", "oracle_accuracy", "static_accuracy",
            "fallback", "mean_views_used", "generic_view_accuracy")
    return {k: act[k] for k in keys if k in act}


def _plain_params(params: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in params.items():
        if isinstance(v, np.generic):
            v = v.item()
        if v is None or isinstance(v, (int, float, str, bool)):
            out[k] = v
        else:
            out[k] = str(v)
    return out
