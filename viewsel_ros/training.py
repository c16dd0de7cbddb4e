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
#: the candidates of ``--features auto`` (cheapest first: ties go to the earlier), per backbone
AUTO_FEATURES = ("pooled", "pooled+stage6", "pooled+stage7")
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
    #: the backbone by name (a key of ``viewsel_ros.vision.backbone.BACKBONES``; None: the default);
    #: the bundle records it and the verifier runs it
    backbone: str | None = None
    #: feature kinds (``viewsel_ros.vision.features.kind_parts``: pooled, pyramid, fmap, stages, + joins)
    kinds: Sequence[str] = (DEFAULT_FEATURES,)
    cache_dir: Path | None = None
    threads: int = 2
    #: align each view's images before features (ECC motion model ``translation`` or ``euclidean``; None: no)
    align: str | None = None
    #: trials the alignment reference and common crop are chosen from (the first ones)
    align_trials: int = 60
    #: also load the features the novelty scorers read (``pyramid``, :mod:`viewsel_ros.runtime.novelty`)
    novelty: bool = False
    #: onnxruntime execution providers of the backbone, in order of preference (``"cpu"``,
    #: ``"cuda,cpu"``, ...; :func:`viewsel_ros.vision.backbone.parse_providers`)
    providers: str | Sequence[str] = "cpu"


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
    #: kinds loaded only for the novelty scorers (LoadOptions.novelty): never a detector's features
    extra_kinds: tuple[str, ...] = ()
    #: how the data set was loaded (the novelty scorers read the bags' images again to turn them)
    options: LoadOptions | None = None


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
    backbone = Backbone(get_spec(opts.backbone or DEFAULT_BACKBONE), threads=opts.threads,
                        providers=opts.providers)
    from viewsel_ros.runtime.novelty import NOVELTY_KIND

    extra = (NOVELTY_KIND,) if opts.novelty and NOVELTY_KIND not in opts.kinds else ()
    kinds = tuple(opts.kinds) + extra
    extractor = FeatureExtractor(backbone, kinds=kinds, cache_dir=opts.cache_dir)
    # Without alignment the images stay encoded and are decoded only on a feature cache miss (and
    # for the report's thumbnails when not cached): a warm cache decodes nothing. The keys are the
    # messages' digests with or without a cache, so the data set's fingerprint does not depend on it.
    lazy = None
    if not opts.align:
        rois = {v.name: v.roi for v in config.views} if config is not None else {}
        lazy = ((lambda view, image: extractor.cached(image, rois.get(view), f"roi of view {view!r}"))
                if opts.cache_dir is not None else (lambda view, image: False))
    reader = TrialReader(list(opts.bags), config, labels=labels, strict=opts.strict, lazy=lazy)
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
    dataset = build_dataset(trials, config, extractor, kinds=kinds, total=total, progress=progress)
    return Loaded(config=config, dataset=dataset, dropped=list(reader.dropped), warnings=list(reader.warnings),
                  backbone=backbone, extractor=extractor, seconds=time.perf_counter() - t0,
                  alignments=alignments, alignment=summary, extra_kinds=extra, options=opts)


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


def _forest_grid(loaded: Loaded, detectors: Sequence[str], params: dict[str, Any] | None) -> dict[str, Any] | None:
    """The forest's parameters with the grid of the backbone's map (7x7 for Lite0, 9x9 for Lite2)."""
    if "forest" not in detectors:
        return params
    return {"grid_size": int(loaded.backbone.spec.fmap_size), **(params or {})}


def check_backbone_names(names: Sequence[str], text: Any = None) -> None:
    """The rule of a list of backbones (``--backbone A,B``): at least one, none named twice.

    Raises:
        ConfigError: an empty list (``text``: what the user wrote) or a name given twice.
    """
    if not names:
        raise ConfigError("--backbone", f"no backbone name in {text!r}", "use e.g. --backbone efficientnet_lite0")
    twice = sorted({n for n in names if list(names).count(n) > 1})
    if twice:
        raise ConfigError("--backbone", f"{twice[0]!r} is named twice", "name each backbone once")


def as_loads(loaded: Loaded | Sequence[Loaded]) -> list[Loaded]:
    """One data set or one per backbone (the same trials, in the same order) as a list.

    Raises:
        ConfigError: no data set, a backbone given twice (:func:`check_backbone_names`), or data
            sets of different trials.
    """
    loads = [loaded] if isinstance(loaded, Loaded) else list(loaded)
    names = [ld.backbone.spec.name for ld in loads]
    check_backbone_names(names, loaded)
    ref = loads[0].dataset
    for ld in loads[1:]:
        ds = ld.dataset
        if (not np.array_equal(ds.trial_ids, ref.trial_ids) or not np.array_equal(ds.labels, ref.labels)
                or ds.views != ref.views):
            raise ConfigError("--backbone", f"the data sets of {names[0]} and {ld.backbone.spec.name} hold different "
                              "trials or views", "load every backbone from the same recordings and options")
    return loads


def evaluate(loaded: Loaded | Sequence[Loaded], *, folds: int = 10, repeats: int = 10, seed: int = 0,
             detectors: Sequence[str] = ("svm",), kinds: Sequence[str] | None = None, active: bool = True,
             max_views: int = DEFAULT_MAX_VIEWS, forest_params: dict[str, Any] | None = None,
             models: dict[str, Any] | None = None, risk: dict[str, Any] | None = None,
             choose_features: bool = False, ablation_active: bool = True,
             progress: Progress | None = None) -> dict[str, Any]:
    """The cross-validation report (schema ``viewsel.report/1``) of a loaded data set.

    Every detector is scored on the same splits (paired). The SVM reads the first vector feature
    kind, the forest the feature map ``fmap``; both fill ``detectors`` (static selection) and
    ``active`` (two-stage IOV → OCV selection with fallback, nested, on the same splits; the IOV
    classifier is always the SVM on the vector features, so ``active.forest`` is the paper's
    SVM-on-CNN IOV with forest OCVs). ``mode`` (which of static / active / active+fallback the
    figures support, with at most ``max_views`` images classified per verification) comes from
    the first detector. With the forest, ``heatmaps`` holds out-of-fold heat maps of the example
    trials (for the HTML report).

    **Combinations.** ``loaded`` may be one data set per backbone (the same trials); with several
    backbones or several vector kinds, every backbone × kind (a *combination*) gets the SVM's
    static figures — and, with ``active`` and ``ablation_active``, its nested active figure — on
    the same splits, under ``ablation`` (:func:`viewsel_ros.evaluate.ablation.ablation_table`:
    the paper's Tables I-III with paired differences, and ``auto``, the choice among them nested in
    each outer fold). The rest of the report is about the *primary* combination: the first, or with
    ``choose_features`` the ``auto`` choice on all trials (``report["features"]``,
    ``report["backbone"]`` and ``report["features_choice"]`` say which and why).

    With the active pass, ``risk`` holds per detector the risk–coverage figures of the success
    threshold on the outer held-out folds (:func:`viewsel_ros.evaluate.active.evaluate_active`'s
    ``risk``: per mode and miss rate α, the realized miss rate, error among answered and answered
    fraction, and the folds where α could be certified).

    Args:
        models: if given, filled with what was fitted on all trials: ``{"active": {detector:
            (ActiveSelector, info)}}`` (info of the forest holds the all-trial forests), so
            :func:`train` does not fit them again.
        risk: the user's level ``{"max_miss_rate": α or None, "delta": δ, "max_error": E or None}``
            (added to the report's miss rates; None: the report's standard ones only).
    """
    from viewsel_ros.evaluate.ablation import ablation_table, combination_name, kept_combination
    from viewsel_ros.evaluate.active import evaluate_active
    from viewsel_ros.evaluate.cv import make_splits
    from viewsel_ros.evaluate.report import build_report
    from viewsel_ros.evaluate.static import evaluate_static

    loads = as_loads(loaded)
    ds = loads[0].dataset
    detectors = detector_names(list(detectors))
    vector = [k for k in (kinds or ds.features) if k != FOREST_FEATURES]
    if not vector and ("svm" in detectors or (active and len(ds.views) >= 2)):
        raise ConfigError("--features", "no vector feature kind (pooled or pyramid) was loaded",
                          "load pooled features too (the SVM and the active selector's IOV use them)")
    ds.require_trainable()
    splits = make_splits(ds.labels, folds=folds, repeats=repeats, seed=seed)
    t0 = time.perf_counter()
    combos = {combination_name(ld.backbone.spec.name, k): (ld, k) for ld in loads for k in (vector or [FOREST_FEATURES])}
    if choose_features and len(combos) < 2:
        choose_features = False  # one candidate: nothing to choose

    def static_of(ld: Loaded, det: str, kind: str, params: dict[str, Any] | None) -> dict[str, Any]:
        X = ld.dataset.X(FOREST_FEATURES if det == "forest" else kind)
        return evaluate_static(X, ds.labels, list(ds.views), splits, detector=det, seed=seed,
                               params=params if det == "forest" else None, progress=progress,
                               return_predictions=det == "svm",
                               heat_trials=range(EXAMPLES_PER_VIEW) if det == "forest" else ())

    svm_static: dict[str, dict[str, Any]] = {}
    if len(combos) > 1:
        svm_static = {c: static_of(ld, "svm", k, None) for c, (ld, k) in combos.items()}
    primary = list(combos)[kept_combination(svm_static)[0]] if choose_features else next(iter(combos))
    pl, kind = combos[primary]
    forest_params = _forest_grid(pl, detectors, forest_params)
    per_det = {d: (svm_static[primary] if d == "svm" and primary in svm_static else static_of(pl, d, kind, forest_params))
               for d in detectors}
    t_static = time.perf_counter() - t0

    def active_of(ld: Loaded, d: str, k: str, st: dict[str, Any], main: bool) -> dict[str, Any]:
        X = ld.dataset.X(FOREST_FEATURES if d == "forest" else k)
        return evaluate_active(
            X, ds.labels, list(ds.views), splits, detector=d, X_iov=ld.dataset.X(k) if d == "forest" else None,
            params=forest_params if d == "forest" else None, static_result=st,
            static_outputs=st.get("_outputs"), generic_views=ld.config.generic_views, seed=seed,
            mode_max_budget=max_views, progress=progress, return_model=main and models is not None,
            success_class=ld.config.success_class if main else None, risk=risk if main else None)

    active_results: dict[str, Any] = {}
    if active and len(ds.views) >= 2:
        for d in detectors:
            active_results[d] = active_of(pl, d, kind, per_det[d], True)
            if models is not None:
                models.setdefault("active", {})[d] = active_results[d]["_model"]
    ablation = None
    if svm_static:
        act = None
        if active_results and ablation_active:
            act = {c: (active_results["svm"] if c == primary and "svm" in active_results
                       else active_of(ld, "svm", k, svm_static[c], False)) for c, (ld, k) in combos.items()}
        ablation = ablation_table(svm_static, list(ds.views), splits, active=act,
                                  dims={c: int(ld.dataset.X(k).shape[2]) for c, (ld, k) in combos.items()})
    risk_entries = {d: r.pop("risk") for d, r in active_results.items() if "risk" in r}
    report = build_report(per_det, trials=ds.n_trials, classes=list(ds.classes), views=list(ds.views),
                          protocol={"folds": folds, "repeats": repeats, "seed": seed},
                          active=active_results or None)
    det0 = detectors[0]
    if active_results:
        m = active_results[det0]["mode"]
        report["mode"] = {"chosen": m["mode"], "budget": int(m["budget"]), "reason": m["reason"], "detector": det0}
    else:
        report["mode"] = {"chosen": "static", "budget": 1, "detector": det0,
                          "reason": "active selection not evaluated" if len(ds.views) >= 2 else "one view only"}
    if risk_entries:
        report["risk"] = risk_entries
    report["features"] = kind
    report["detector_features"] = {d: (FOREST_FEATURES if d == "forest" else kind) for d in detectors}
    report["class_counts"] = ds.class_counts()
    report["generic_views"] = pl.config.generic_views
    report["dropped_trials"] = [{"trial": t, "reason": r} for t, r in pl.dropped]
    report["fingerprint"] = pl.dataset.fingerprint
    report["backbone"] = {"name": pl.backbone.spec.name, "sha256": pl.backbone.sha256}
    if pl.alignment:
        report["alignment"] = pl.alignment
    if ablation is not None:
        report["ablation"] = ablation
        if choose_features:
            report["features_choice"] = {"combination": primary, "backbone": pl.backbone.spec.name, "features": kind,
                                         "reason": ablation["auto"]["reason"],
                                         "candidates": list(combos)}
    if "forest" in detectors:
        entry = _heatmap_entry(pl, per_det["forest"], report["detectors"]["forest"]["ranking"])
        if entry:
            report["heatmaps"] = entry
    report["timing"] = {"load_s": round(sum(ld.seconds for ld in loads), 3), "static_cv_s": round(t_static, 3),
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


def train(loaded: Loaded | Sequence[Loaded], out: str | Path, *, kinds: Sequence[str] | None = None,
          folds: int = 10, repeats: int = 10, seed: int = 0,
          detector: str = "svm", force: bool = False, active: bool = True, max_views: int = DEFAULT_MAX_VIEWS,
          forest_params: dict[str, Any] | None = None, risk: dict[str, Any] | None = None,
          novelty_quantile: float | None = None, novelty_turns: int = 0,
          progress: Progress | None = None) -> tuple[Path, dict]:
    """Evaluate (for the CV figures and the static ranking), fit every view's detector on all
    trials, and write the bundle. Returns the bundle path and the report.

    ``novelty_quantile`` (default :data:`viewsel_ros.runtime.novelty.DEFAULT_QUANTILE`, 0: off):
    every view's novelty scorer (:func:`fit_novelty`) is fitted and stored in the bundle, when the
    data set holds the features it reads (``LoadOptions(novelty=True)``, or the forest's map); the
    report's ``novelty`` says what was fitted (or why not). ``novelty_turns`` > 0 adds the
    synthetic camera-turn component (:func:`fit_novelty` ``turns``; ``viewsel train --novelty-turns``).

    ``loaded`` may be one data set per backbone (the same trials) and ``kinds`` several vector
    kinds (default: the data set's): with more than one backbone × kind, the one kept is chosen by
    :func:`evaluate`'s ``choose_features`` (the nested ``auto`` choice of the ablation, its reason in
    the report's ``features_choice`` and the manifest's ``training.features_choice``).

    ``detector`` may name several (``"all"``, ``"svm,forest"``): all are evaluated on the same
    paired splits and the bundle keeps the one whose chosen mode has the highest nested accuracy
    (:func:`choose_detector`; the reason is in the manifest's ``training.mode``).

    ``risk`` (``{"max_miss_rate": α, "delta": δ, "max_error": E}``; α 0 or None: off, δ still sets
    the report's risk section): the success thresholds
    of every ranking and budget are chosen by Learn then Test on the chosen detector's out-of-fold
    conclusions (:func:`_risk_selection`) and the certified ones are stored in the manifest's
    ``selection.risk``; the report's ``risk_bundle`` says what was certified, with a one-line
    ``message`` (the number of failed trials needed when there are too few).

    With an active selector, the verdict calibration map of every ranking and budget (the confidence
    a verdict reports, :mod:`viewsel_ros.runtime.verdict_calibration`) is fitted on the same
    out-of-fold conclusions (:func:`_verdict_calibration`) and stored as ``selection.verdict_calibration``."""
    from viewsel_ros.bundle import Bundle
    from viewsel_ros.learn.svm import SVMDetector
    from viewsel_ros.evaluate.deciders import forest_settings

    names = detector_names(detector)
    loads = as_loads(loaded)
    wanted = _check_train_risk(risk, active, loads[0])
    vector = [k for k in (kinds or loads[0].dataset.features)
              if k != FOREST_FEATURES and k not in loads[0].extra_kinds]
    models: dict[str, Any] = {}
    report = evaluate(loads, folds=folds, repeats=repeats, seed=seed, detectors=names, kinds=vector or None,
                      active=active, max_views=max_views, forest_params=forest_params, models=models,
                      risk=wanted or ({"delta": risk.get("delta")} if risk else None), choose_features=True,
                      ablation_active=False, progress=progress)
    loaded = next(ld for ld in loads if ld.backbone.spec.name == report["backbone"]["name"])
    kind = report["features"] if vector else FOREST_FEATURES
    forest_params = _forest_grid(loaded, names, forest_params)
    novelty_arrays, novelty_entry = fit_novelty(loaded, novelty_quantile, seed=seed, turns=novelty_turns,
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
        selection["verdict_calibration"] = _verdict_calibration(fitted, ranking, list(ds.views))
    if wanted is not None:
        selection["risk"], message = _risk_selection(fitted, ranking, list(ds.views), list(ds.classes), mode, wanted,
                                                     loaded.config.success_class)
        report["risk_bundle"] = {**selection["risk"], "message": message}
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
        novelty=novelty_arrays,
        training={"trials": ds.n_trials, "class_counts": ds.class_counts(), "fingerprint": ds.fingerprint,
                  "sources": sorted(set(ds.sources.tolist())), "cv": report["detectors"][detector],
                  "protocol": report["protocol"], "dropped_trials": report["dropped_trials"],
                  "active": _active_summary(report.get("active", {}).get(detector)), "mode": report["mode"],
                  "image_sizes": trained_image_sizes(loaded),
                  **({"features_choice": report["features_choice"]} if "features_choice" in report else {}),
                  **({"calibration": _calibration_summary(report["calibration"][detector])}
                     if detector in report.get("calibration", {}) else {}),
                  **({"alignment": loaded.alignment} if loaded.alignment else {})},
    )
    report["novelty"] = novelty_entry
    path = bundle.save(out, overwrite=force)
    return path, report


def novelty_features(loaded: Loaded) -> np.ndarray | None:
    """The (m, n, 14 C) features the novelty scorers read (:data:`~viewsel_ros.runtime.novelty.NOVELTY_KIND`)
    of a loaded data set: loaded as such, or pooled from the forest's map; None when neither is there."""
    from viewsel_ros.runtime.novelty import NOVELTY_KIND
    from viewsel_ros.vision.features import pyramid_pool

    ds = loaded.dataset
    if NOVELTY_KIND in ds.features:
        return ds.X(NOVELTY_KIND)
    if FOREST_FEATURES in ds.features:
        spec = loaded.backbone.spec
        X = ds.X(FOREST_FEATURES)
        m, n = X.shape[:2]
        maps = X.reshape(m * n, spec.fmap_channels, spec.fmap_size, spec.fmap_size)
        return pyramid_pool(maps).reshape(m, n, -1)
    return None


def check_novelty_turns(turns: Any) -> int:
    """``turns`` as an int >= 0 (None: 0), or a one-line :class:`ConfigError` naming ``--novelty-turns``."""
    from viewsel_ros.learn.camera_turn import DEFAULT_TURNS

    turns = 0 if turns is None else turns
    if isinstance(turns, bool) or not isinstance(turns, (int, np.integer)) or turns < 0:
        raise ConfigError("--novelty-turns", f"must be an integer >= 0, got {turns!r}",
                          f"use 0 (no turn component) or e.g. {DEFAULT_TURNS}")
    return int(turns)


def fit_novelty(loaded: Loaded, quantile: float | None = None, *, seed: int = 0, turns: int | None = None,
                fovy_deg: float | None = None, progress: Progress | None = None
                ) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, Any]]:
    """Every view's novelty scorer (:class:`viewsel_ros.runtime.novelty.NoveltyScorer`) on all trials.

    Opt-in, ``turns`` > 0 (e.g. :data:`viewsel_ros.learn.camera_turn.DEFAULT_TURNS`; default 0, not
    adopted: README "Abstaining on the unfamiliar"): the bags are read again and every training
    image is turned that many times by a synthetic camera rotation (:func:`novelty_turned_features`),
    and each scorer gets the turn component as a third one — unless the data set was aligned
    (alignment registers a turned image back), has fewer than
    :data:`~viewsel_ros.runtime.novelty.MIN_TURN_TRIALS` trials, or its bags are not known (a
    ``Loaded`` not made by :func:`load_dataset`). The entry's ``components`` and ``turn_reason`` say
    which and why.

    Args:
        loaded: the training data set (with the novelty features: :func:`novelty_features`).
        quantile: the threshold's quantile of the out-of-fold scores (None: the default 0.99; 0: off).
        seed: seed of the reference subsample (more than ``max_reference`` trials only), the
            synthetic turns and the turn component's folds.
        turns: synthetic turns per training image (None or 0: none, the global and layout components).
        fovy_deg: the cameras' vertical field of view for the turns (None: the nominal 50°).

    Returns:
        ``({view: scorer arrays}, report entry)``: the arrays go to the bundle (empty when off or
        when the features were not loaded: the entry says why), the entry to the report's ``novelty``.

    Raises:
        ConfigError: a quantile outside [0.5, 1), a negative ``turns``.
    """
    from viewsel_ros.learn.camera_turn import DEFAULT_FOVY_DEG, TURN_RANGE_DEG
    from viewsel_ros.runtime.novelty import (DEFAULT_QUANTILE, MIN_TURN_TRIALS, NOVELTY_KIND, NoveltyScorer,
                                             check_quantile)

    q = DEFAULT_QUANTILE if quantile is None else quantile
    if q == 0:
        return {}, {"fitted": False, "reason": "off (novelty_quantile 0)"}
    q = check_quantile(q, "--novelty-quantile")
    turns = check_novelty_turns(turns)
    fovy = DEFAULT_FOVY_DEG if fovy_deg is None else float(fovy_deg)
    X = novelty_features(loaded)
    if X is None:
        return {}, {"fitted": False, "reason": f"the {NOVELTY_KIND!r} features were not loaded "
                    "(LoadOptions(novelty=True)); the bundle has no novelty check"}
    views = list(loaded.dataset.views)
    n = loaded.dataset.n_trials
    why = None
    if turns == 0:
        why = "off (turns 0)"
    elif loaded.alignments:
        why = "the images were aligned (alignment registers a turned camera's image back)"
    elif n < MIN_TURN_TRIALS:
        why = f"{n} trials (the turn component needs {MIN_TURN_TRIALS})"
    elif loaded.options is None:
        why = "the bags are not known (a data set not loaded by load_dataset)"
    T = None
    if why is None:
        T = novelty_turned_features(loaded, turns, seed=seed, fovy_deg=fovy, progress=progress)
    arrays, entry = {}, {"fitted": True, "quantile": q, "features": NOVELTY_KIND, "views": {},
                         "components": ["global", "layout"] + (["turn"] if T is not None else [])}
    if T is not None:
        entry["turns"] = {"per_image": int(turns), "angle_deg": list(TURN_RANGE_DEG), "fovy_deg": fovy}
    else:
        entry["turn_reason"] = why
    for j, v in enumerate(views):
        scorer = NoveltyScorer(quantile=q, random_state=seed).fit(X[:, j], X_turned=None if T is None else T[:, j])
        arrays[v] = scorer.to_arrays()
        entry["views"][v] = {"threshold": round(float(scorer.threshold_), 4),
                             "median_oof": round(float(np.median(scorer.oof_scores_)), 4),
                             "max_oof": round(float(scorer.oof_scores_.max()), 4), "trials": int(scorer.n_train_)}
    rank = min(n, int(np.ceil(q * (n + 1))))
    entry["false_alarm_bound"] = round(1.0 - rank / (n + 1), 4)
    return arrays, entry


def novelty_turned_features(loaded: Loaded, turns: int, *, seed: int = 0, fovy_deg: float | None = None,
                            progress: Progress | None = None) -> np.ndarray:
    """(m, n, turns, 14 C) novelty features of every training image turned ``turns`` times by a
    synthetic camera rotation (:func:`viewsel_ros.learn.camera_turn.turned_features`): the bags
    of ``loaded.options`` are read again (the same trials, checked by id), each image is turned and
    cropped to its view's roi, and goes through the backbone (``turns`` extra passes per image, not cached).

    Raises:
        DataError: the bags no longer give the data set's trials.
    """
    from viewsel_ros.errors import DataError
    from viewsel_ros.io.bags import TrialReader
    from viewsel_ros.learn.camera_turn import DEFAULT_FOVY_DEG, turned_features
    from viewsel_ros.runtime.novelty import NOVELTY_KIND
    from viewsel_ros.vision.features import FeatureExtractor

    opts = loaded.options
    assert opts is not None
    labels = load_labels_csv(opts.labels) if opts.labels else None
    reader = TrialReader(list(opts.bags), loaded.config, labels=labels, strict=opts.strict)
    names = list(loaded.dataset.views)
    want = [str(t) for t in loaded.dataset.trial_ids]
    got: list[str] = []

    def images():
        for trial in reader:
            got.append(trial.trial_id)
            if progress is not None:
                progress(len(got), len(want), f"novelty: {turns} camera turns of {trial.trial_id}")
            yield trial.images

    rois = [v.roi for v in loaded.config.views]
    extractor = FeatureExtractor(loaded.backbone, kinds=(NOVELTY_KIND,))
    T = turned_features(images(), names, rois, extractor, NOVELTY_KIND, turns=turns, seed=seed,
                        fovy_deg=DEFAULT_FOVY_DEG if fovy_deg is None else fovy_deg)
    if got != want:
        raise DataError("novelty", f"reading the bags again gave {len(got)} trials, the data set has {len(want)} "
                        "(the recordings changed while training?)", "train again")
    return T


def bundle_novelty(loaded: Loaded, bundle_dir: str | Path, *, bags: Sequence[str | Path] = (),
                   threads: int = 2, progress: Progress | None = None, providers: str = "cpu") -> dict[str, Any]:
    """The trials' novelty against a bundle's scorers (``viewsel evaluate BAG --bundle MODEL``): per
    view the scores, the fraction above the threshold and the trials flagged
    (:func:`viewsel_ros.runtime.novelty.novelty_summary`), to check new recordings before trusting a
    model on them.

    The data set's features are used when they are what the bundle would compute (the same views,
    rois and image sizes, no alignment); otherwise the ``bags`` are read again with the bundle's
    views and every image goes through the bundle's own path (:meth:`VerifierModel.novelty`).

    Raises:
        BundleError: the bundle is invalid or has no novelty scorers.
        ConfigError: the data set lacks a view of the bundle.
    """
    from viewsel_ros.bundle import Bundle
    from viewsel_ros.errors import BundleError
    from viewsel_ros.runtime.novelty import NoveltyScorer, novelty_summary

    bundle = Bundle.load(bundle_dir)
    if not bundle.novelty:
        raise BundleError(str(bundle_dir), "has no novelty scorers (trained before they existed, or with "
                          "--novelty-quantile 0)", "retrain it with this version of `viewsel train`")
    ds = loaded.dataset
    names = bundle.views.names
    missing = [v for v in names if v not in ds.views]
    if missing:
        raise ConfigError("--bundle", f"the bundle's views {missing} are not views of the recordings "
                          f"({list(ds.views)})", "pass the views file the bundle was trained with (--views)")
    scorers = {v: NoveltyScorer.from_arrays(bundle.novelty[v], where=f"{bundle_dir}: novelty/{v}") for v in names}
    rois = {v.name: v.roi for v in loaded.config.views}
    sizes = (bundle.training or {}).get("image_sizes") or {}
    same = (not bundle.alignments and not loaded.alignments
            and bundle.backbone.get("sha256") == loaded.backbone.sha256  # --backbone may differ from the bundle's
            and all(rois.get(v.name) == v.roi for v in bundle.views.views)
            and all(list(ds.image_sizes.get(v, ())) == list(sizes.get(v, ds.image_sizes.get(v, ()))) for v in names))
    X = novelty_features(loaded) if same else None
    how = "the recordings' features"
    if X is None:
        X, ids = _novelty_by_model(bundle, bags, threads, progress, providers)
        how = "the bundle's own path (views, rois, sizes and alignment of the bundle)"
    else:
        X = X[:, [list(ds.views).index(v) for v in names]]
        ids = [str(t) for t in ds.trial_ids]
    out = novelty_summary(scorers, X, names, ids)
    out.update(bundle=str(bundle_dir), computed_with=how)
    return out


def _novelty_by_model(bundle: Any, bags: Sequence[str | Path], threads: int, progress: Progress | None,
                      providers: str = "cpu") -> tuple[np.ndarray, list[str]]:
    """The bags read with the bundle's views, every image's novelty features through the bundle's model."""
    from viewsel_ros.bundle import load_model
    from viewsel_ros.io.bags import TrialReader
    from viewsel_ros.runtime.novelty import NOVELTY_KIND

    if not bags:
        raise ConfigError("--bundle", "the recordings' features differ from the bundle's and no bags were given "
                          "to read again", "pass the bags")
    model = load_model(bundle, threads=threads, providers=providers)
    reader = TrialReader(list(bags), bundle.views)
    rows, ids = [], []
    for trial in reader:
        rows.append(np.stack([model.features(v, trial.images[v], kind=NOVELTY_KIND) for v in model.views]))
        ids.append(trial.trial_id)
        if progress is not None:
            progress(len(ids), reader.expected_trials or 0, f"novelty {trial.trial_id}")
    if not rows:
        raise ConfigError("--bundle", "no complete trial in the bags for the bundle's views", "check the recordings")
    return np.stack(rows), ids


def trained_image_sizes(loaded: Loaded) -> dict[str, list[int]]:
    """Per view ``[width, height]`` of the images training read (every image of a view has the
    size of its first one, :func:`viewsel_ros.io.images.resize_to`): before alignment and roi, so
    the size a live camera image must have. Stored as the manifest's ``training.image_sizes``; the
    verifier resizes a live image of another size to it (:class:`viewsel_ros.runtime.model.VerifierModel`)."""
    sizes = {v: [int(w), int(h)] for v, (w, h) in loaded.dataset.image_sizes.items()}
    for v, arrays in loaded.alignments.items():  # the dataset saw the aligned crop: the raw size is the reference's
        h, w = np.asarray(arrays["reference"]).shape[:2]
        sizes[v] = [int(w), int(h)]
    return {v: sizes[v] for v in loaded.dataset.views if v in sizes}


def _check_train_risk(risk: dict[str, Any] | None, active: bool, loaded: Loaded) -> dict[str, Any] | None:
    """The user's risk level for ``train`` (None when off), validated before any CV work.

    Raises:
        ConfigError: a bad level, or no active pass to take out-of-fold conclusions from.
    """
    from viewsel_ros.learn.risk import DEFAULT_DELTA, check_risk_params

    r = dict(risk or {})
    alpha = r.get("max_miss_rate") or None
    if alpha is None:
        if r.get("max_error") is not None:
            raise ConfigError("--max-error", "is certified together with a miss rate", "give --max-miss-rate too")
        return None
    delta = r.get("delta")
    delta = DEFAULT_DELTA if delta is None else delta
    check_risk_params(alpha, delta, r.get("max_error"), "--max-miss-rate")
    if not active or len(loaded.dataset.views) < 2:
        why = "--static-only skips it" if not active else "a data set of one view has none"
        raise ConfigError("--max-miss-rate", "the success threshold is learned from the out-of-fold conclusions of "
                          f"the active pass, and {why}",
                          "drop --static-only" if not active else "record at least two views")
    return {"max_miss_rate": float(alpha), "delta": float(delta),
            "max_error": None if r.get("max_error") is None else float(r["max_error"])}


def _risk_selection(fitted: tuple[Any, dict[str, Any]], ranking: list[str], views: list[str], classes: list[str],
                    mode: dict[str, Any], risk: dict[str, Any], success_class: str) -> tuple[dict[str, Any], str]:
    """The manifest's ``selection.risk`` and the one line ``train`` prints.

    Learn then Test (:mod:`viewsel_ros.learn.risk`) on the out-of-fold conclusions of the fitted
    selector's inputs (:func:`viewsel_ros.evaluate.active.oof_paths`) for both rankings the verifier
    can follow — ``active`` (the selector's) and ``static`` (the bundle's ``ranking``) — at every
    budget, for the user's α and the report's standard levels. Only certified thresholds are stored:
    ``lambda`` {ranking: {budget: λ}} at the user's α, ``levels`` {α: the same} for the verifier's
    ``max_miss_rate`` parameter; ``certified`` says whether the bundle's own mode and budget is.
    """
    import math

    from viewsel_ros.errors import DataError
    from viewsel_ros.evaluate.active import fit_risk, risk_levels
    from viewsel_ros.learn.risk import achievable_alpha

    sel, info = fitted
    if success_class not in classes:
        raise DataError("--max-miss-rate", f"the success class {success_class!r} is not among the classes {classes}",
                        "set success_class in the views file to the class a verified task has")
    n = len(views)
    alpha, delta, max_error = risk["max_miss_rate"], risk["delta"], risk["max_error"]
    levels = risk_levels(alpha)
    paths = _oof_paths(fitted, ranking, views)
    budgets = list(range(1, n + 1))
    certs = fit_risk(paths, info["y_idx"], classes.index(success_class), sel.thresholds_,
                     {"active": budgets, "static": budgets}, levels, delta, max_error)
    used = "static" if mode["chosen"] == "static" or sel.context_free_ else "active"
    budget = int(mode["budget"])
    own = certs[used][budget][alpha]

    def table(a: float) -> dict[str, dict[str, float]]:
        return {r: {str(b): float(c[a].threshold) for b, c in per.items() if c[a].certified}
                for r, per in certs.items()}

    entry = {"max_miss_rate": alpha, "delta": delta, "max_error": max_error, "success_class": success_class,
             "certified": bool(own.certified), "ranking": used, "budget": budget, "n_fail": int(own.n_fail),
             "failures_needed": int(own.failures_needed), "lambda": table(alpha),
             "levels": {f"{a:g}": table(a) for a in levels}, "reason": own.reason,
             "procedure": "Learn then Test, binomial tail p-values, fixed-sequence over the success threshold"}
    what = f"{mode['chosen']} (budget {budget})"
    err = f" and error among verdicts <= {max_error:g}" if max_error is not None else ""
    if own.certified:
        message = (f"risk: miss rate <= {alpha:g}{err} certified at delta {delta:g} for {what}: success needs "
                   f"confidence >= {own.threshold:.4g} (training trials, out of fold: {own.misses} of {own.n_fail} "
                   f"failed called success, {own.answered} of {own.trials} answered)")
    elif own.too_few_failures:
        best = math.ceil(1000 * achievable_alpha(own.n_fail, delta)) / 1000
        message = (f"risk: --max-miss-rate {alpha:g} cannot be certified at delta {delta:g}: {own.n_fail} failed "
                   f"trials, at least {own.failures_needed} needed even with no miss (record "
                   f"{own.failures_needed - own.n_fail} more failed trials, or allow a miss rate >= {best:g}); "
                   "no threshold stored for it")
    else:
        message = (f"risk: --max-miss-rate {alpha:g}{err} not certified at delta {delta:g} for {what}: "
                   f"{own.reason}; no threshold stored for it")
    return entry, message


def _oof_paths(fitted: tuple[Any, dict[str, Any]], ranking: list[str], views: list[str]) -> dict[str, Any]:
    """The fitted selector's out-of-fold conclusions on the training trials for both rankings the
    verifier can follow (:func:`viewsel_ros.evaluate.active.oof_paths`; ``static``: the bundle's
    ``ranking``): what the success thresholds and the verdict calibration map are fitted on."""
    from viewsel_ros.evaluate.active import oof_paths

    sel, info = fitted
    static_rank = np.array([views.index(v) for v in ranking], dtype=np.intp)
    return oof_paths(sel, info["oof_pred"], info["oof_proba"], static_rank)


def _verdict_calibration(fitted: tuple[Any, dict[str, Any]], ranking: list[str], views: list[str]
                         ) -> dict[str, dict[str, dict[str, Any]]]:
    """The manifest's ``selection.verdict_calibration``: per ranking of
    :data:`~viewsel_ros.learn.verdict_calibration.CALIBRATED_RANKINGS` (``active``) and budget 1..n,
    the verdict calibration map ``{a, b, n}`` (:mod:`viewsel_ros.learn.verdict_calibration`)
    fitted on the out-of-fold conclusions the risk control uses (:func:`_oof_paths`), stopped by the
    one rule at each budget's fallback threshold (:func:`viewsel_ros.evaluate.active.fit_verdict_calibration`)."""
    from viewsel_ros.evaluate.active import fit_verdict_calibration
    from viewsel_ros.learn.verdict_calibration import CALIBRATED_RANKINGS

    sel, info = fitted
    budgets = list(range(1, len(views) + 1))
    return fit_verdict_calibration(_oof_paths(fitted, ranking, views), info["y_idx"], sel.thresholds_,
                                   {r: budgets for r in CALIBRATED_RANKINGS}).to_manifest()


def _active_summary(act: dict[str, Any] | None) -> dict[str, Any] | None:
    """The nested active figures worth keeping in a bundle's manifest."""
    if not act:
        return None
    keys = ("accuracy", "std", "iov", "iov_chosen", "ocv_counts", "oracle_accuracy", "static_accuracy",
            "fallback", "mean_views_used", "generic_view_accuracy", "stay_bonus", "stay_bonus_median",
            "static_ocv_rate")
    return {k: act[k] for k in keys if k in act}


def _calibration_summary(entry: dict[str, Any]) -> dict[str, Any]:
    """The calibration figures worth keeping in a bundle's manifest: ECE, MCE and N per mode, of
    the reported confidences and (``raw``) of the raw ones (the reliability bins stay in the report)."""
    def brief(e: dict[str, Any]) -> dict[str, Any]:
        out = {k: e[k] for k in ("ece", "mce", "n", "mean_confidence", "accuracy") if k in e}
        if isinstance(e.get("raw"), dict):
            out["raw"] = brief(e["raw"])
        return out

    out: dict[str, Any] = {k: brief(entry[k]) for k in ("static", "active") if k in entry}
    if "fallback" in entry:
        out["fallback"] = {b: brief(e) for b, e in entry["fallback"].items()}
    out["bins"] = entry.get("bins")
    return out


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
