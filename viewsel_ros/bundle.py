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
  settings; :class:`viewsel_ros.vision.alignment.ViewAlignment`) and, for a model with a novelty
  check, each view's novelty scorer (``novelty/<view>/...``: reference features, layout directions,
  threshold; :class:`viewsel_ros.runtime.novelty.NoveltyScorer`), summarised in the manifest's
  ``novelty`` entry (bundles without it are valid and skip the check).

Loading validates every field and refuses a bundle whose schema version, backbone checksum,
weights checksum or array shapes do not match, naming the field and the fix. Classifying from a
bundle (:class:`VerifierModel`) needs only numpy and onnxruntime.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from viewsel_ros.contract import ViewsConfig
from viewsel_ros.fsutil import staged_dir
from viewsel_ros.errors import BundleError, ViewselError
from viewsel_ros.runtime.model import VerifierModel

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
        novelty: {view name: ``NoveltyScorer.to_arrays()``} of every view (empty: no novelty check).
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
    novelty: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)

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
            **({"novelty": novelty_manifest(self.novelty)} if self.novelty else {}),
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
        with staged_dir(directory) as tmp:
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
            for view, arrs in self.novelty.items():
                for key, value in arrs.items():
                    arrays[f"novelty/{view}/{key}"] = np.asarray(value)
            for key, value in arrays.items():
                if value.dtype == object:
                    raise BundleError(key, "is an object array, which cannot be stored without pickle",
                                      "store plain numeric or string arrays")
            np.savez(tmp / WEIGHTS, **arrays)
            manifest = self.manifest(sha256_bytes_of(tmp / WEIGHTS))
            (tmp / MANIFEST).write_text(yaml.safe_dump(manifest, sort_keys=False), encoding="utf-8")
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
        from viewsel_ros.vision.backbone import get_spec, locate_model_file

        try:
            spec = get_spec(backbone["name"])
        except ViewselError as exc:
            raise BundleError(f"{where}: backbone.name", exc.problem,
                              "install the viewsel_ros version the bundle was trained with, or retrain") from None
        if spec.sha256 != backbone["sha256"]:
            raise BundleError(f"{where}: backbone.sha256", f"the bundle was trained on backbone "
                              f"{backbone['name']} with sha256 {backbone['sha256'][:16]}…, this install has "
                              f"{spec.sha256[:16]}…", "retrain the bundle with this install's backbone")
        for key in ("input_size", "resize_short"):  # the preprocessing the detectors were trained on
            if key in backbone and backbone[key] != getattr(spec, key):
                raise BundleError(f"{where}: backbone.{key}", f"is {backbone[key]!r}, backbone {spec.name} "
                                  f"preprocesses with {getattr(spec, key)}", "retrain with `viewsel train`")
        try:
            locate_model_file(spec)
        except ViewselError as exc:
            raise BundleError(f"{where}: backbone.name", f"the bundle's backbone {spec.name!r} is not installed "
                              f"here: {exc.problem}", "reinstall viewsel_ros (the model files are package data), or "
                              "retrain the bundle with an installed backbone (--backbone)") from None
        kind = m["features"]
        from viewsel_ros.vision.features import feature_dims, kind_parts

        def check_kind(value: Any, field_name: str) -> None:
            try:
                kind_parts(value, spec, f"{where}: {field_name}")
            except ViewselError as exc:
                raise BundleError(exc.where, exc.problem, "retrain with `viewsel train`") from None

        check_kind(kind, "features")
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
        novelty: dict[str, dict[str, np.ndarray]] = {}
        active: dict[str, np.ndarray] = {}
        extra: dict[str, np.ndarray] = {}
        for key, value in arrays.items():
            head, _, rest = key.partition("/")
            if head in ("detector", "align"):
                view, _, name = rest.partition("/")
                (detectors if head == "detector" else alignments).setdefault(view, {})[name] = value
            elif head == "active":
                active[rest] = value
            elif head == "novelty":
                view, _, name = rest.partition("/")
                novelty.setdefault(view, {})[name] = value
            elif head == "extra":
                extra[rest] = value
        from viewsel_ros.runtime.forest import check_forest_arrays
        from viewsel_ros.runtime.linear import check_detector_arrays

        if (detector["type"] == "forest") != (kind == "fmap"):
            raise BundleError(f"{where}: features", f"a {detector['type']} detector cannot use {kind!r} features "
                              "(the forest reads the feature map 'fmap', the SVM a vector kind)",
                              "retrain with `viewsel train`")
        dim = feature_dims(spec, [kind])[kind]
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
        from viewsel_ros.vision.alignment import ViewAlignment

        for view, arrs in alignments.items():
            if view not in views.names:
                raise BundleError(f"{wpath}: align/{view}", f"{view!r} is not a view of the model",
                                  "retrain with `viewsel train`")
            ViewAlignment.from_arrays(arrs, where=f"{wpath}: align/{view}")
        check_novelty(m.get("novelty"), novelty, views.names, feature_dims(spec), where, str(wpath))
        iov = selection.get("iov")
        if selection["mode"] != "static" and not active:
            raise BundleError(f"{where}: selection.mode", f"is {selection['mode']!r} but {WEIGHTS} holds no active "
                              "selector", "retrain with `viewsel train`")
        if active:
            from viewsel_ros.runtime.active import check_active_arrays

            iov_kind = selection.get("iov_features", kind)
            check_kind(iov_kind, "selection.iov_features")
            check_active_arrays(active, n_views=len(views.names), n_features=feature_dims(spec, [iov_kind])[iov_kind],
                                where=f"{wpath}: active")
            if iov != views.names[int(active["iov"])]:
                raise BundleError(f"{where}: selection.iov", f"{iov!r} differs from the stored selector's IOV "
                                  f"{views.names[int(active['iov'])]!r}", "retrain with `viewsel train`")
        if selection.get("risk") is not None:
            check_risk_selection(selection["risk"], views.names, classes, views.success_class, bool(active),
                                 f"{where}: selection.risk")
        if selection.get("verdict_calibration") is not None:  # older bundles have none: raw confidences
            from viewsel_ros.runtime.verdict_calibration import VerdictCalibration

            VerdictCalibration.from_manifest(selection["verdict_calibration"], len(views.names),
                                             f"{where}: selection.verdict_calibration")
        return cls(views=views, classes=tuple(classes), backbone=dict(backbone), feature_kind=kind,
                   detector=dict(detector), detectors=detectors, selection=dict(selection),
                   training=dict(m.get("training") or {}), active=active, alignments=alignments, extra_arrays=extra,
                   created=str(m.get("created", "")), novelty=novelty)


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


def novelty_manifest(novelty: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, Any]:
    """The manifest's ``novelty`` entry: the feature kind the scorers read, the quantile, and per
    view the threshold and the number of training trials (the arrays are in ``novelty/<view>/``)."""
    from viewsel_ros.runtime.novelty import NOVELTY_FORMAT, NOVELTY_KIND

    quantiles = {float(np.asarray(a["quantile"])) for a in novelty.values()}
    return {"format": NOVELTY_FORMAT, "features": NOVELTY_KIND,
            "quantile": quantiles.pop() if len(quantiles) == 1 else sorted(quantiles),
            "score": ("max(global, layout" + (", turn" if any("turn_mean" in a for a in novelty.values()) else "")
                      + ") distance in units of the median out-of-fold distance"),
            "views": {v: {"threshold": round(float(np.asarray(a["threshold"])), 6),
                          "trials": int(np.asarray(a["oof_scores"]).shape[0])} for v, a in novelty.items()}}


def check_novelty(entry: Any, arrays: Mapping[str, Mapping[str, np.ndarray]], views: list[str],
                  dims: Mapping[str, int], where: str, wpath: str) -> None:
    """Validate the novelty scorers of a bundle: the manifest's ``novelty`` entry and the
    ``novelty/<view>/`` arrays go together (both or neither), name exactly the bundle's views, and
    every scorer's arrays are usable (:func:`viewsel_ros.runtime.novelty.check_novelty_arrays`) with
    thresholds equal to the manifest's.

    Raises:
        BundleError: naming the field or array and the fix.
    """
    from viewsel_ros.runtime.novelty import NOVELTY_FORMAT, NOVELTY_KIND, check_novelty_arrays

    fix = "retrain with `viewsel train`"
    if entry is None and not arrays:
        return  # a bundle without novelty scorers: valid, the verifier skips the check
    if entry is None:
        raise BundleError(f"{where}: novelty", f"is missing but {WEIGHTS} holds novelty arrays for "
                          f"{sorted(arrays)}", fix)
    if not isinstance(entry, Mapping) or entry.get("format") != NOVELTY_FORMAT \
            or entry.get("features") != NOVELTY_KIND or not isinstance(entry.get("views"), Mapping):
        raise BundleError(f"{where}: novelty", f"must give format {NOVELTY_FORMAT!r}, features {NOVELTY_KIND!r} "
                          "and views", fix)
    listed = list(entry["views"])
    if sorted(listed) != sorted(views) or sorted(arrays) != sorted(views):
        raise BundleError(f"{where}: novelty.views", f"lists {sorted(listed)} and {WEIGHTS} holds "
                          f"{sorted(arrays)}; both must be every view of the model {views}", fix)
    for v in views:
        check_novelty_arrays(arrays[v], dims[NOVELTY_KIND], f"{wpath}: novelty/{v}")
        info = entry["views"][v]
        thr = info.get("threshold") if isinstance(info, Mapping) else None
        stored = float(np.asarray(arrays[v]["threshold"]))
        if (isinstance(thr, bool) or not isinstance(thr, (int, float))
                or abs(float(thr) - stored) > 1e-5 * max(1.0, stored)):
            raise BundleError(f"{where}: novelty.views.{v}.threshold", f"is {thr!r}, the stored scorer's is "
                              f"{stored:.6g}", fix)
#: the rankings a stored success threshold applies to (the verifier's active or static path)
RISK_RANKINGS = ("active", "static")


def check_risk_selection(risk: Any, views: list[str], classes: list[str], success_class: str, has_active: bool,
                         where: str = "selection.risk") -> None:
    """Validate a manifest's ``selection.risk`` (written by ``viewsel train --max-miss-rate``).

    ``max_miss_rate``, ``delta`` in (0, 1); ``max_error`` null or in (0, 1]; ``success_class`` the
    bundle's; ``certified`` bool; ``ranking`` ``active``|``static`` and ``budget`` 1..n (the
    bundle's own path); ``n_fail``, ``failures_needed`` integers >= 0; ``lambda`` and every entry
    of ``levels`` ({miss rate: ...}) map a ranking to {budget: success threshold in [0, 1]}
    (``active`` only with an active selector); ``levels`` holds the user's miss rate with the
    thresholds of ``lambda``; a certified bundle has a threshold for its own ranking and budget.

    Raises:
        BundleError: naming the field.
    """
    fix = "retrain with `viewsel train --max-miss-rate A`"

    def bad(field: str, problem: str) -> BundleError:
        return BundleError(f"{where}.{field}" if field else where, problem, fix)

    def unit(v: Any, low_open: bool = True, high_open: bool = True) -> bool:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(float(v)):
            return False
        return (0 < v if low_open else 0 <= v) and (v < 1 if high_open else v <= 1)

    if not isinstance(risk, Mapping):
        raise bad("", f"must be a mapping, got {risk!r}")
    for key in ("max_miss_rate", "delta"):
        if not unit(risk.get(key)):
            raise bad(key, f"must be a number in (0, 1), got {risk.get(key)!r}")
    if risk.get("max_error") is not None and not unit(risk["max_error"], high_open=False):
        raise bad("max_error", f"must be null or a number in (0, 1], got {risk['max_error']!r}")
    if risk.get("success_class") != success_class or success_class not in classes:
        raise bad("success_class", f"is {risk.get('success_class')!r}, the bundle's success class is "
                  f"{success_class!r} (classes {list(classes)})")
    if not isinstance(risk.get("certified"), bool):
        raise bad("certified", f"must be true or false, got {risk.get('certified')!r}")
    n = len(views)
    if risk.get("ranking") not in RISK_RANKINGS:
        raise bad("ranking", f"must be one of {RISK_RANKINGS}, got {risk.get('ranking')!r}")
    b = risk.get("budget")
    if isinstance(b, bool) or not isinstance(b, int) or not 1 <= b <= n:
        raise bad("budget", f"must be an integer in 1..{n}, got {b!r}")
    for key in ("n_fail", "failures_needed"):
        v = risk.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise bad(key, f"must be an integer >= 0, got {v!r}")

    def table(field: str, t: Any) -> None:
        if not isinstance(t, Mapping):
            raise bad(field, f"must map rankings to {{budget: threshold}}, got {t!r}")
        for r, per in t.items():
            if r not in RISK_RANKINGS or (r == "active" and not has_active):
                raise bad(f"{field}.{r}", f"is not a ranking this bundle has (it has "
                          f"{list(RISK_RANKINGS) if has_active else ['static']})")
            if not isinstance(per, Mapping):
                raise bad(f"{field}.{r}", f"must map budgets to thresholds, got {per!r}")
            for bud, lam in per.items():
                if not (str(bud).isdigit() and 1 <= int(bud) <= n):
                    raise bad(f"{field}.{r}", f"budget {bud!r} is not in 1..{n}")
                if not unit(lam, low_open=False, high_open=False):
                    raise bad(f"{field}.{r}.{bud}", f"must be a threshold in [0, 1], got {lam!r}")

    table("lambda", risk.get("lambda"))
    levels = risk.get("levels")
    if not isinstance(levels, Mapping):
        raise bad("levels", f"must map miss rates to thresholds, got {levels!r}")
    for a, t in levels.items():
        try:
            ok = unit(float(a))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise bad("levels", f"miss rate {a!r} is not a number in (0, 1)")
        table(f"levels.{a}", t)
    own = f"{float(risk['max_miss_rate']):g}"
    if _plain(levels.get(own)) != _plain(risk["lambda"]):
        raise bad("levels", f"must hold the thresholds of lambda under the bundle's miss rate {own}")
    if risk["certified"] and str(b) not in (risk["lambda"].get(risk["ranking"]) or {}):
        raise bad("lambda", f"is certified but holds no threshold for its {risk['ranking']} ranking at budget {b}")


def load_model(bundle: Bundle | str | Path, threads: int = 2, providers: str | list[str] = "cpu") -> VerifierModel:
    """Load (and validate) a bundle directory and wrap it for classification.

    Args:
        bundle: a bundle directory, or an already loaded :class:`Bundle`.
        threads: onnxruntime intra-op threads.
        providers: the backbone's execution providers in order of preference (``"cpu"``,
            ``"cuda,cpu"``; the bundle does not depend on them).

    Raises:
        BundleError: the bundle is missing or invalid (naming the field and the fix).
    """
    return VerifierModel(bundle if isinstance(bundle, Bundle) else Bundle.load(bundle), threads=threads,
                         providers=providers)
