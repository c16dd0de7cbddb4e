"""A bounded miss rate, measured: realized held-out miss rate vs α, with the fraction of trials answered.

On ``bags/insertion_40`` (MuJoCo insertion, 21 views, 40 trials; views file
``bags/insertion_40.views.yaml``) and the drawn two-sided scene
(``viewsel_ros.sim.drawn.two_sided.write_two_sided_bag(trials=60, seed=0)``): the same nested
10 × 10 evaluation as ``viewsel evaluate`` (SVM detector; the report's ``risk`` section). In every
outer fold the success threshold is fitted by Learn then Test on the training part's out-of-fold
conclusions, exactly as ``viewsel train --max-miss-rate`` fits it on all trials, and applied to the
held-out trials. Printed per data set, mode and α: the outer folds where α was certifiable, the
realized miss rate (failed held-out trials called success / failed held-out trials, over those
folds; each trial once per repeat), the fraction answered, the error among the answered, and the
median threshold. The check: the realized miss rate is at most α for every certifiable α (the
guarantee itself is per training set, with probability 1 − δ).

Not a timed test: about 2 minutes here (features cached after the first run).

Run: .venv/bin/python bench/bench_risk.py [--alpha 0.2] [--repeats 10] [--out /tmp/bench_risk.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from viewsel_ros.training import LoadOptions, evaluate, load_dataset  # noqa: E402


def datasets(tmp: Path) -> list[tuple[str, LoadOptions]]:
    from viewsel_ros.sim.drawn.two_sided import write_two_sided_bag

    config, _ = write_two_sided_bag(tmp / "two_sided", trials=60, seed=0)
    config.save(tmp / "two_sided.views.yaml")
    return [("bags/insertion_40", LoadOptions(bags=[REPO / "bags" / "insertion_40"],
                                              views=REPO / "bags" / "insertion_40.views.yaml")),
            ("drawn two-sided (60 trials)", LoadOptions(bags=[tmp / "two_sided"], views=tmp / "two_sided.views.yaml"))]


def table(name: str, report: dict, out: list[str]) -> bool:
    risk = report["risk"]["svm"]
    ok = True
    out.append(f"\n{name}: {report['trials']} trials, classes {report['class_counts']}, delta {risk['delta']:g}; "
               f"{report['protocol']['repeats']} x {report['protocol']['folds']}-fold nested CV, SVM")
    out.append(f"{'mode':<22} {'alpha':>6} {'certified':>10} {'miss (held out)':>16} {'answered':>9} {'error':>7} "
               f"{'lambda med':>10} {'train fail':>10} {'needs':>6}")
    for e in risk["modes"]:
        mode = e["mode"] + (f" b={e['budget']}" if e["mode"] == "active+fallback" else "")
        u = e["ungated"]
        out.append(f"{mode:<22} {'none':>6} {'-':>10} {100 * u['miss_rate']:>15.1f}% {100.0:>8.1f}% "
                   f"{100 * u['error']:>6.1f}% {'-':>10} {'':>10} {'':>6}")
        for a, lv in e["levels"].items():
            cert = f"{lv['folds_certified']}/{lv['folds']}"
            if lv["folds_certified"]:
                good = lv["miss_rate"] <= float(a) + 1e-12
                ok &= good
                out.append(f"{'':<22} {a:>6} {cert:>10} {100 * lv['miss_rate']:>14.1f}%{' ' if good else '!'} "
                           f"{100 * lv['answered']:>8.1f}% {100 * lv['error_among_answered']:>6.1f}% "
                           f"{lv['lambda_median']:>10.3f} {lv['train_failed_median']:>10.0f} {lv['failures_needed']:>6}")
            else:
                out.append(f"{'':<22} {a:>6} {cert:>10} {'not certifiable':>16} {'':>9} {'':>7} {'':>10} "
                           f"{lv['train_failed_median']:>10.0f} {lv['failures_needed']:>6}")
    return ok


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--alpha", type=float, default=0.2, help="the user's α, added to 0.01 0.02 0.05 0.1 (default 0.2)")
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--folds", type=int, default=10)
    ap.add_argument("--max-views", type=int, default=3)
    ap.add_argument("--out", default=None, help="also write the risk sections as JSON")
    args = ap.parse_args()
    lines: list[str] = []
    ok = True
    dump = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, opts in datasets(Path(tmp)):
            t0 = time.perf_counter()
            loaded = load_dataset(opts)
            report = evaluate(loaded, folds=args.folds, repeats=args.repeats, seed=0, max_views=args.max_views,
                              risk={"max_miss_rate": args.alpha, "delta": 0.1, "max_error": None})
            part: list[str] = []
            ok &= table(name, report, part)
            part.append(f"({time.perf_counter() - t0:.0f} s)")
            print("\n".join(part), flush=True)
            lines += part
            dump[name] = report["risk"]
    print("\n== all ==" + "\n".join(lines))
    print("\nrealized miss rate <= alpha for every certifiable alpha:", "yes" if ok else "NO (marked !)")
    if args.out:
        Path(args.out).write_text(json.dumps(dump, indent=1))


if __name__ == "__main__":
    main()
