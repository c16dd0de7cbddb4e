"""The short text summary of a cross-validation report that ``viewsel evaluate`` / ``train`` / ``demo`` print."""

from __future__ import annotations

__all__ = ["summarize_report"]


def summarize_report(report: dict) -> str:
    """A few human lines about a report: per detector, the best view and the selection figures."""
    lines = []
    reps = report["protocol"]["repeats"]
    folds = report["protocol"]["folds"]
    for det, r in report["detectors"].items():
        kind = report.get("detector_features", {}).get(det, report.get("features", ""))
        lines.append(f"[{det}, {kind} features; {reps}×{folds}-fold CV on the same paired splits]")
        ranked = sorted(r["per_view"].items(), key=lambda kv: -kv[1]["accuracy"])
        for v, s in ranked[:5]:
            lines.append(f"  {v:<24} {100 * s['accuracy']:5.1f} % ± {100 * s['std']:.1f}")
        if len(ranked) > 5:
            lines.append(f"  ... {len(ranked) - 5} more views")
        lines.append(f"  best view {r['best_view']}: {100 * r['best_view_accuracy']:.1f} %   "
                     f"mean over views (random view): {100 * r['mean_view_accuracy']:.1f} %")
        lines.append(f"  static selection, nested CV: {100 * r['static']['accuracy']:.1f} %   chosen {r['static']['chosen']}")
        a = report.get("active", {}).get(det)
        if a:
            lines.append(f"  active selection (IOV {a['iov']} on all data), nested CV: {100 * a['accuracy']:.1f} %   "
                         f"oracle (any view right): {100 * a['oracle_accuracy']:.1f} %")
            fb = ", ".join(f"{b}: {100 * v:.1f} % ({a['mean_views_used'][b]:.1f} views)"
                           for b, v in list(a["fallback"].items())[:5])
            lines.append(f"  active+fallback by budget: {fb}")
    mode = report.get("mode")
    if mode:
        lines.append(f"mode chosen: {mode['chosen']} (budget {mode['budget']}): {mode['reason']}")
        if mode.get("detector_reason"):
            lines.append(f"detector kept: {mode['detector_reason']}")
    ab = report.get("ablation")
    if ab:
        lines.append(f"[ablation: SVM, every backbone/features on the same paired splits; ± = paired SE vs "
                     f"{ab['reference']}]")
        width = max(len(c["name"]) for c in ab["columns"])
        for c in ab["columns"]:
            d = c["difference"]
            act = (f", active {100 * c['active']['accuracy']:.1f} %" if c.get("active") else "")
            vs = "" if c["name"] == ab["reference"] else (
                f"   ({100 * d['static']['mean']:+.1f} ± {100 * d['static']['se']:.1f} static, "
                f"{100 * d['mean_view']['mean']:+.1f} ± {100 * d['mean_view']['se']:.1f} mean view)")
            lines.append(f"  {c['name']:<{width}}  mean view {100 * c['mean_view']:.1f} %, best view "
                         f"{c['best_view']['view']} {100 * c['best_view']['accuracy']:.1f} %, static (nested) "
                         f"{100 * c['static']['accuracy']:.1f} %{act}{vs}")
        a = ab["auto"]
        lines.append(f"  chosen inside each outer fold (nested): {100 * a['accuracy']:.1f} % static; {a['reason']}")
    choice = report.get("features_choice")
    if choice:
        lines.append(f"features kept: {choice['combination']} ({choice['reason']})")
    return "\n".join(lines)
