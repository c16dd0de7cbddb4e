"""Offline training and evaluation from recordings: bags → data set → CV report → model bundle.

The glue the CLI calls; it knows no ROS and no argument parsing. Each step is a core module:
``bags.TrialReader`` (recording contract), ``features.FeatureExtractor`` (CNN, cache),
``dataset.build_dataset``, ``evaluation`` (R×k CV, nested static selection), ``detectors``
(final per-view detectors) and ``bundle.Bundle``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .contract import ViewsConfig, load_labels_csv
from .dataset import Dataset, build_dataset
from .errors import ConfigError

Progress = Callable[[int, int, str], None]

DEFAULT_FEATURES = "pooled"
DETECTORS = ("svm",)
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


@dataclass
class Loaded:
    config: ViewsConfig
    dataset: Dataset
    dropped: list[tuple[str, str]]
    warnings: list[str]
    backbone: Any
    extractor: Any
    seconds: float


def load_dataset(opts: LoadOptions, progress: Progress | None = None) -> Loaded:
    """Read the bags, cut trials, compute (or fetch cached) features.

    Raises:
        ViewselError: any contract, bag, image or backbone problem (see those modules).
    """
    from .backbone import DEFAULT_BACKBONE, Backbone, get_spec
    from .bags import TrialReader
    from .features import FeatureExtractor

    t0 = time.perf_counter()
    config = ViewsConfig.load(opts.views) if opts.views else None
    labels = load_labels_csv(opts.labels) if opts.labels else None
    backbone = Backbone(get_spec(opts.backbone or DEFAULT_BACKBONE), threads=opts.threads)
    extractor = FeatureExtractor(backbone, kinds=tuple(opts.kinds), cache_dir=opts.cache_dir)
    reader = TrialReader(list(opts.bags), config, labels=labels, strict=opts.strict)
    config = reader.config
    total = reader.expected_trials
    dataset = build_dataset(reader, config, extractor, kinds=opts.kinds, total=total, progress=progress)
    return Loaded(config=config, dataset=dataset, dropped=list(reader.dropped), warnings=list(reader.warnings),
                  backbone=backbone, extractor=extractor, seconds=time.perf_counter() - t0)


def evaluate(loaded: Loaded, *, folds: int = 10, repeats: int = 10, seed: int = 0,
             detectors: Sequence[str] = DETECTORS, kinds: Sequence[str] | None = None, active: bool = True,
             max_views: int = DEFAULT_MAX_VIEWS, progress: Progress | None = None) -> dict[str, Any]:
    """The cross-validation report (schema ``viewsel.report/1``) of a loaded data set.

    The first feature kind fills ``detectors`` (static selection) and ``active`` (two-stage
    IOV → OCV selection with fallback, nested, on the same splits) and ``mode`` (which of
    static / active / active+fallback the figures support, with at most ``max_views`` images
    classified per verification); when several kinds were loaded,
    every kind's static figures are also given under ``features_compared`` (same paired splits).
    """
    from .evaluation import build_report, evaluate_active, evaluate_static, make_splits

    ds = loaded.dataset
    kinds = list(kinds or ds.features)
    for d in detectors:
        if d not in DETECTORS:
            raise ConfigError("--detector", f"unknown detector {d!r}", f"one of {DETECTORS}")
    ds.require_trainable()
    splits = make_splits(ds.labels, folds=folds, repeats=repeats, seed=seed)
    t0 = time.perf_counter()
    per_kind: dict[str, dict[str, Any]] = {}
    for kind in kinds:
        per_kind[kind] = {d: evaluate_static(ds.X(kind), ds.labels, list(ds.views), splits, detector=d,
                                             seed=seed, progress=progress) for d in detectors}
    t_static = time.perf_counter() - t0
    active_results: dict[str, Any] = {}
    if active and len(ds.views) >= 2:
        X = ds.X(kinds[0])
        for d in detectors:
            active_results[d] = evaluate_active(X, ds.labels, list(ds.views), splits, detector=d,
                                                static_result=per_kind[kinds[0]][d],
                                                generic_views=loaded.config.generic_views, seed=seed,
                                                mode_max_budget=max_views, progress=progress)
    report = build_report(per_kind[kinds[0]], trials=ds.n_trials, classes=list(ds.classes), views=list(ds.views),
                          protocol={"folds": folds, "repeats": repeats, "seed": seed},
                          active=active_results or None)
    if active_results:
        det = detectors[0]
        m = active_results[det]["mode"]
        report["mode"] = {"chosen": m["mode"], "budget": int(m["budget"]), "reason": m["reason"], "detector": det}
    else:
        report["mode"] = {"chosen": "static", "budget": 1, "detector": detectors[0],
                          "reason": "active selection not evaluated" if len(ds.views) >= 2 else "one view only"}
    report["features"] = kinds[0]
    report["class_counts"] = ds.class_counts()
    report["generic_views"] = loaded.config.generic_views
    report["dropped_trials"] = [{"trial": t, "reason": r} for t, r in loaded.dropped]
    report["fingerprint"] = ds.fingerprint
    report["backbone"] = {"name": loaded.backbone.spec.name, "sha256": loaded.backbone.sha256}
    if len(kinds) > 1:
        report["features_compared"] = {
            k: {d: {"best_view": r["best_view"], "best_view_accuracy": r["best_view_accuracy"],
                    "mean_view_accuracy": r["mean_view_accuracy"], "static_accuracy": r["static"]["accuracy"]}
                for d, r in per_kind[k].items()} for k in kinds}
    report["timing"] = {"load_s": round(loaded.seconds, 3), "static_cv_s": round(t_static, 3),
                        "cv_s": round(time.perf_counter() - t0, 3)}
    report["note"] = (f"accuracies are means over {repeats} repeats of the same (paired) stratified "
                      f"{folds}-fold splits; with a few dozen trials one repeat swings by about ±5 points")
    return report


def train(loaded: Loaded, out: str | Path, *, folds: int = 10, repeats: int = 10, seed: int = 0,
          detector: str = "svm", force: bool = False, active: bool = True, max_views: int = DEFAULT_MAX_VIEWS,
          progress: Progress | None = None) -> tuple[Path, dict]:
    """Evaluate (for the CV figures and the static ranking), fit every view's detector on all
    trials, and write the bundle. Returns the bundle path and the report."""
    from .bundle import Bundle
    from .detectors import SVMDetector

    kind = next(iter(loaded.dataset.features))
    report = evaluate(loaded, folds=folds, repeats=repeats, seed=seed, detectors=[detector], kinds=[kind],
                      active=active, max_views=max_views, progress=progress)
    ds = loaded.dataset
    X = ds.X(kind)
    det_report = report["detectors"][detector]
    detectors = {}
    for j, view in enumerate(ds.views):
        det = SVMDetector(random_state=seed).fit(X[:, j, :], ds.labels)
        detectors[view] = det.to_arrays()
    per_view = det_report["per_view"]
    ranking = list(det_report["ranking"])
    params = SVMDetector(random_state=seed).get_params()
    mode = report["mode"]
    selection: dict[str, Any] = {
        "mode": mode["chosen"], "mode_reason": mode["reason"], "fallback_budget": int(mode["budget"]),
        "ranking": ranking, "best_view": ranking[0],
        "scores": {v: per_view[v]["accuracy"] for v in ds.views},
        "static_accuracy": det_report["static"]["accuracy"]}
    active_arrays: dict[str, np.ndarray] = {}
    if "active" in report:
        from .evaluation import fit_active

        selector, _ = fit_active(X, ds.labels, folds=folds, seed=seed, detector=detector)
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
        feature_kind=kind,
        detector={"type": detector, "params": _plain_params(params)},
        detectors=detectors,
        selection=selection,
        active=active_arrays,
        training={"trials": ds.n_trials, "class_counts": ds.class_counts(), "fingerprint": ds.fingerprint,
                  "sources": sorted(set(ds.sources.tolist())), "cv": report["detectors"][detector],
                  "protocol": report["protocol"], "dropped_trials": report["dropped_trials"],
                  "active": _active_summary(report.get("active", {}).get(detector)), "mode": report["mode"]},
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
