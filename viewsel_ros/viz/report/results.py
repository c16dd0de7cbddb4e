"""The report dict as the page reads it: its check, and each detector's results with the gaps filled."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from viewsel_ros.contract import ViewsConfig
from viewsel_ros.errors import DataError
from viewsel_ros.evaluate.report import REPORT_SCHEMA
from viewsel_ros.viz.report.formatting import num

_DETECTOR_NAMES = {
    "svm": "linear support-vector machine",
    "forest": "fine-grained discriminative forest",
    "logreg": "logistic regression",
}


def sorted_counts(counts: Mapping[str, Any] | None) -> dict[str, int]:
    out: dict[str, int] = {}
    for k, v in (counts or {}).items():
        n = num(v)
        if n is not None:
            out[str(k)] = int(round(n))
    return out


def budgets(mapping: Mapping[str, Any] | None) -> list[tuple[int, float]]:
    """``{"1": acc, "2": acc}`` → sorted ``[(1, acc), (2, acc)]`` (non-numeric keys skipped)."""
    out = []
    for k, v in (mapping or {}).items():
        try:
            b = int(str(k))
        except ValueError:
            continue
        val = num(v)
        if val is not None:
            out.append((b, val))
    return sorted(out)


def check_report(report: Any) -> None:
    if not isinstance(report, Mapping):
        raise DataError("report", f"must be a mapping (the parsed report JSON), got {type(report).__name__}",
                        "pass the dict `viewsel evaluate --report` writes")
    schema = report.get("schema")
    if schema != REPORT_SCHEMA:
        raise DataError("report", f"schema is {schema!r}, expected {REPORT_SCHEMA!r}",
                        "pass a report written by this version of `viewsel evaluate`")
    dets = report.get("detectors")
    if not isinstance(dets, Mapping) or not dets:
        raise DataError("report: detectors", "the report holds no detector results",
                        "evaluate with at least one detector")
    views = report.get("views")
    if not isinstance(views, Sequence) or isinstance(views, str) or not views:
        raise DataError("report: views", "the report names no views", "pass a complete report")
    for name, det in dets.items():
        if not isinstance(det, Mapping) or not isinstance(det.get("per_view"), Mapping):
            raise DataError(f"report: detectors.{name}", "lacks 'per_view' accuracies", "pass a complete report")
        missing = [v for v in views if v not in det["per_view"]]
        if missing:
            raise DataError(f"report: detectors.{name}.per_view", f"has no accuracy for view(s) {missing}",
                            "pass a complete report")


class Detector:
    """Convenience view of one detector's results."""

    def __init__(self, name: str, data: Mapping[str, Any], views: list[str], active: Mapping[str, Any] | None):
        self.name = name
        self.data = data
        self.views = views
        self.acc = {v: num(data["per_view"][v].get("accuracy")) if isinstance(data["per_view"][v], Mapping)
                    else None for v in views}
        self.std = {v: num(data["per_view"][v].get("std")) if isinstance(data["per_view"][v], Mapping)
                    else None for v in views}
        known = [v for v in views if self.acc[v] is not None]
        best = data.get("best_view")
        if best not in self.acc and known:
            best = max(known, key=lambda v: self.acc[v])
        self.best = best
        self.best_acc = num(data.get("best_view_accuracy"))
        if self.best_acc is None and best in self.acc:
            self.best_acc = self.acc[best]
        self.best_std = num(data.get("best_view_std"))
        if self.best_std is None and best in self.std:
            self.best_std = self.std[best]
        self.mean_acc = num(data.get("mean_view_accuracy"))
        if self.mean_acc is None and known:
            self.mean_acc = float(np.mean([self.acc[v] for v in known]))
        self.chance = num(data.get("majority_rate"))
        static = data.get("static") if isinstance(data.get("static"), Mapping) else {}
        self.static_acc = num(static.get("accuracy"))
        self.static_std = num(static.get("std"))
        self.static_chosen = sorted_counts(static.get("chosen"))
        self.active = active if isinstance(active, Mapping) else None
        order = {v: i for i, v in enumerate(views)}
        self.ranked = sorted(views, key=lambda v: (-(self.acc[v] if self.acc[v] is not None else -1), order[v]))

    @property
    def label(self) -> str:
        long = _DETECTOR_NAMES.get(self.name)
        return f"{self.name} ({long})" if long else self.name


def generic_views(report: Mapping[str, Any], views: ViewsConfig | None, names: list[str]) -> list[str]:
    gen = report.get("generic_views")
    if isinstance(gen, Sequence) and not isinstance(gen, str):
        out = [str(g) for g in gen if str(g) in names]
    else:
        out = []
    if not out and views is not None:
        out = [v.name for v in views.views if v.generic and v.name in names]
    return out


def best_fallback(act: Mapping[str, Any]) -> tuple[int, float] | None:
    fb = budgets(act.get("fallback"))
    if not fb:
        return None
    top = max(a for _, a in fb)
    return next((b, a) for b, a in fb if a >= top - 1e-12)
