"""The paper's ablation (Tables I-III) on the two measured data sets, with the cost per image of
each backbone (prints figures, asserts nothing).

For `bags/insertion_40` and the drawn two-sided scene (bench_risk's two recordings), every backbone
x feature kind is scored by the same code as
``viewsel evaluate --backbone efficientnet_lite0,efficientnet_lite2 --features K1,K2,...``
(:func:`viewsel_ros.training.evaluate`, SVM, 10 repeats x 10-fold CV on the same paired splits): per
combination the mean view, the best view, nested static and nested active, each with its paired
difference to the first column (± the standard error of the per-repeat differences), and the
nested ``auto`` choice among them; then ``train --features auto``'s own choice (its candidates,
:data:`viewsel_ros.training.AUTO_FEATURES`) with the first backbone and with all, nested. The features are extracted into an
empty cache, so the load time is the backbone's: images per second, every kind from one forward
pass per image (the stage outputs are further outputs of the same graph).

Run from the repository root::

    .venv/bin/python bench/bench_ablation.py [--kinds pooled,stage6,...] [--repeats 10] [--html-dir DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from bench_risk import datasets  # noqa: E402

from viewsel_ros.training import AUTO_FEATURES, evaluate, kinds_for, load_dataset  # noqa: E402

BACKBONES = ("efficientnet_lite0", "efficientnet_lite2")
KINDS = "pooled,stage5,stage6,stage7,pooled+stage6,pooled+stage7"


def pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.1f} %"


def pm(d: dict | None) -> str:
    return "—" if not d else f"{100 * d['mean']:+.1f} ± {100 * d['se']:.1f}"


def table(name: str, report: dict, cost: dict[str, float]) -> list[str]:
    ab = report["ablation"]
    out = [f"\n### {name} ({report['trials']} trials × {len(report['views'])} views; SVM; 10 × 10 paired splits)",
           "", "| backbone / features | dim | mean view | best view | static (nested) | active (nested) | "
               "Δ mean view | Δ static | Δ active | images/s |",
           "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for c in ab["columns"]:
        d = c["difference"]
        ref = c["name"] == ab["reference"]
        backbone = c["name"].split("/")[0]
        out.append(f"| `{c['name']}` | {c['dim']} | {pct(c['mean_view'])} | {pct(c['best_view']['accuracy'])} "
                   f"({c['best_view']['view']}) | {pct(c['static']['accuracy'])} | "
                   f"{pct((c.get('active') or {}).get('accuracy'))} | "
                   + " | ".join("ref." if ref else pm(d.get(k)) for k in ("mean_view", "static", "active"))
                   + f" | {cost[backbone]:.0f} |")
    a = ab["auto"]
    out += ["", f"auto (chosen inside each outer fold): {pct(a['accuracy'])} nested static, {pm(a['difference'])} "
                f"vs the first column's static; folds per column {a['chosen']}", f"on all trials: {a['reason']}"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kinds", default=KINDS, help=f"comma list of feature kinds (default {KINDS})")
    ap.add_argument("--backbones", default=",".join(BACKBONES))
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--html-dir", default=None, help="also write each data set's HTML report there")
    args = ap.parse_args()
    kinds = [k for k in args.kinds.split(",") if k]
    print(f"cores: {os.cpu_count()}, load average before: {os.getloadavg()[0]:.1f}", flush=True)
    lines: list[str] = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, opts in datasets(Path(tmp)):
            loads, cost = [], {}
            for i, backbone in enumerate(args.backbones.split(",")):
                o = dataclasses.replace(opts, backbone=backbone, kinds=kinds_for(["svm"], [*kinds, *AUTO_FEATURES]),
                                        cache_dir=Path(tmp) / f"cache_{i}_{len(lines)}")
                ld = load_dataset(o)
                n_img = ld.extractor.forward_images_
                cost[backbone] = n_img / ld.seconds
                print(f"{name}: {backbone}: {n_img} images in {ld.seconds:.1f} s (read, decode, every kind) = "
                      f"{cost[backbone]:.1f} images/s", flush=True)
                loads.append(ld)
            t0 = time.perf_counter()
            report = evaluate(loads, folds=10, repeats=args.repeats, seed=0, kinds=kinds)
            part = table(name, report, cost) + [f"(evaluate {time.perf_counter() - t0:.0f} s, load average "
                                                 f"{os.getloadavg()[0]:.1f})"]
            # the candidates of `train --features auto`, with the first backbone and with all (static only)
            for subset in (loads[:1], loads):
                auto = evaluate(subset, folds=10, repeats=args.repeats, seed=0, kinds=AUTO_FEATURES,
                                active=False)["ablation"]["auto"]
                part.append(f"auto over {', '.join(AUTO_FEATURES)} of {', '.join(ld.backbone.spec.name for ld in subset)}: "
                            f"{pct(auto['accuracy'])} nested ({pm(auto['difference'])} vs the first); {auto['reason']}")
            print("\n".join(part), flush=True)
            lines += part
            if args.html_dir:
                from viewsel_ros.viz.report import write_html

                Path(args.html_dir).mkdir(parents=True, exist_ok=True)
                safe = "".join(ch if ch.isalnum() else "_" for ch in name)
                write_html(Path(args.html_dir) / f"ablation_{safe}.html", report, loads[0].config,
                           loads[0].dataset.examples, title=f"ablation: {name}")
    print("\n== all ==" + "\n".join(lines))


if __name__ == "__main__":
    main()
