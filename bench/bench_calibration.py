"""Does the confidence mean what it says? Reported vs raw verdict confidence on the outer held-out folds.

On ``bags/insertion_40`` (views file ``bags/insertion_40.views.yaml``) and the drawn two-sided scene
(``viewsel_ros.sim.drawn.two_sided.write_two_sided_bag(trials=60, seed=0)``): the same nested 10 × 10
evaluation as ``viewsel evaluate`` (SVM; the report's ``calibration`` entry). In every outer fold the
verdict calibration maps are fitted on the training part's out-of-fold conclusions, exactly as
``viewsel train`` fits them on all trials, and applied to the held-out trials' raw confidences.
Printed per data set and mode: the ECE of the reported confidence with its mean confidence and share
right, its over-confident part (Σ_b (n_b/N)·max(0, conf_b − acc_b)), the same for the raw confidence,
and the binomial noise floor. Every trial is judged once per repeat by models that never saw it.

Not a timed test: about 1.5 minutes here (features cached after the first run).

Run: .venv/bin/python bench/bench_calibration.py [--repeats 10] [--out /tmp/bench_calibration.json]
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

sys.path.insert(0, str(REPO / "bench"))
from bench_risk import datasets  # noqa: E402  (the same two recordings as the risk benchmark)

from viewsel_ros.training import evaluate, load_dataset  # noqa: E402


def over(e: dict) -> float:
    """The over-confident part of an ECE: the bins below the diagonal."""
    return sum(b["count"] * max(0.0, b["confidence"] - b["accuracy"]) for b in e["bins"] if b["count"]) / e["n"]


def table(name: str, report: dict, out: list[str]) -> None:
    cal = report["calibration"]["svm"]
    out.append(f"\n{name}: {report['trials']} trials; {report['protocol']['repeats']} x {report['protocol']['folds']}"
               f"-fold nested CV, SVM; mode chosen {report['mode']['chosen']} (budget {report['mode']['budget']})")
    out.append(f"{'mode':<14} {'map':>4} {'ECE':>6} {'conf/right':>13} {'over':>6} | {'raw ECE':>7} {'raw conf':>8} "
               f"{'over':>6} | {'noise':>5} {'N':>5}")
    rows = [("static", cal["static"]), ("active", cal["active"])]
    rows += [(f"fallback b={b}", e) for b, e in cal["fallback"].items()]
    for mode, e in rows:
        r = e.get("raw", e)
        out.append(f"{mode:<14} {'yes' if e.get('verdict_map') else 'no':>4} {100 * e['ece']:>5.1f}% "
                   f"{100 * e['mean_confidence']:>5.1f}/{100 * e['accuracy']:>5.1f}% {100 * over(e):>5.1f}% | "
                   f"{100 * r['ece']:>6.1f}% {100 * r['mean_confidence']:>7.1f}% {100 * over(r):>5.1f}% | "
                   f"{100 * e['ece_noise']:>4.1f}% {e['n']:>5}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--folds", type=int, default=10)
    ap.add_argument("--out", default=None, help="also write the calibration entries as JSON")
    args = ap.parse_args()
    lines: list[str] = []
    dump = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, opts in datasets(Path(tmp)):
            t0 = time.perf_counter()
            report = evaluate(load_dataset(opts), folds=args.folds, repeats=args.repeats, seed=0)
            table(name, report, lines)
            lines.append(f"({time.perf_counter() - t0:.0f} s)")
            dump[name] = report["calibration"]
    print("\n".join(lines))
    if args.out:
        Path(args.out).write_text(json.dumps(dump, indent=1))


if __name__ == "__main__":
    main()
