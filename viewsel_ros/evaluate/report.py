"""The report (schema ``viewsel.report/1``): per-detector static and active results in one dict."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from viewsel_ros.errors import DataError

__all__ = [
    "REPORT_SCHEMA",
    "build_report",
]

REPORT_SCHEMA = "viewsel.report/1"


def build_report(results: Mapping[str, Mapping[str, Any]], *, trials: int, classes: Sequence[str],
                 views: Sequence[str], protocol: Mapping[str, Any], features: str | None = None,
                 active: Mapping[str, Mapping[str, Any]] | None = None) -> dict[str, Any]:
    """Wrap per-detector :func:`evaluate_static` results into a ``viewsel.report/1`` dict.

    Args:
        results: {detector name: evaluate_static result} (same splits for all).
        trials: number of trials m.
        classes: sorted class names.
        views: view names.
        protocol: ``{"folds": k, "repeats": R, "seed": s}`` (more keys are kept).
        features: feature kind (e.g. ``"pooled"``), stored under ``"features"`` if given.
        active: {detector name: :func:`evaluate_active` result} on the same splits, stored under
            ``"active"`` (private ``_`` keys dropped), its ``calibration`` entries under
            ``"calibration"`` {detector name: entry}.

    Returns:
        ``{"schema", "trials", "classes", "views", "protocol", "detectors"[, "features"][, "active"]
        [, "calibration"]}``.

    Raises:
        DataError: a result lacks a required key or names other views.
    """
    views = [str(v) for v in views]
    for name, r in results.items():
        missing = [k for k in ("per_view", "best_view", "best_view_accuracy", "mean_view_accuracy", "static")
                   if k not in r]
        if missing:
            raise DataError(f"report: detector {name}", f"result lacks {missing}", "pass evaluate_static results")
        if list(r["per_view"]) != views:
            raise DataError(f"report: detector {name}",
                            f"per_view names {list(r['per_view'])} differ from views {views}",
                            "evaluate with the same view list")
    report: dict[str, Any] = {
        "schema": REPORT_SCHEMA,
        "trials": int(trials),
        "classes": [str(c) for c in classes],
        "views": views,
        "protocol": {str(k): (v.item() if isinstance(v, np.generic) else v) for k, v in protocol.items()},
        "detectors": {str(k): {kk: vv for kk, vv in r.items() if not kk.startswith("_")} for k, r in results.items()},
    }
    if features is not None:
        report["features"] = str(features)
    if active is not None:
        for name, r in active.items():
            missing = [k for k in ("accuracy", "iov", "iov_chosen", "ocv_counts", "oracle_accuracy", "fallback")
                       if k not in r]
            if missing:
                raise DataError(f"report: active {name}", f"result lacks {missing}", "pass evaluate_active results")
        report["active"] = {str(k): {kk: vv for kk, vv in r.items() if not kk.startswith("_") and kk != "calibration"}
                            for k, r in active.items()}
        calibration = {str(k): r["calibration"] for k, r in active.items() if "calibration" in r}
        if calibration:
            report["calibration"] = calibration
    return report
