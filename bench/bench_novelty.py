"""Abstaining on the unfamiliar, measured: does the novelty score tell shifted images from normal ones?

Train the novelty scorers exactly as ``viewsel train`` does (:func:`viewsel_ros.training.fit_novelty`,
quantile 0.99; ``--turns 4``: with the turn component, 4 synthetic camera turns per training image)
on ``bags/insertion_40`` (MuJoCo insertion, 21 views, 40 trials, seed 0), then
simulate held-out trials with ``viewsel simulate`` (:func:`viewsel_ros.sim.generate.generate`): 60
normal ones (seed 1) and the first 20 of them under each shift (``--shift camera_bump|dark|
overexposed|lens_covered|new_object``; the same seed, so trial i of a shifted bag is trial i of the
normal bag plus the shift). Per shift:

* **AUROC per view** — normal vs shifted images of that view (mean over the 21 views, and the worst);
* **AUROC of the worst view** — per trial the largest score / threshold over its views (what a rig
  that checks every view would see), normal vs shifted trials;
* **flagged** — the fraction of shifted images above their view's threshold (what the verifier
  distrusts), and of shifted trials with at least one view above;
* for ``new_object``, the AUROC over the images where the object covers at least 10 % of the image
  (the ground truth records its coverage per view: in far views it is a few pixels).

And the **false alarms** on the held-out normal trials: the fraction of their images above the
threshold (by construction at most 1/(n+1) = 2.4 % in expectation with n = 40 training trials),
and the fraction of trials with any of their 21 views above.

Goals (issue 11): AUROC >= 0.95 per shift, false alarms <= 2 %. Not a timed test: about 6 minutes
here (simulating 160 trials and their features; the bags and features are reused by a second run).

Run: .venv/bin/python bench/bench_novelty.py [--trials 20] [--normal-trials 60] [--seed 1] [--turns 4]
                                              [--work /tmp/bench_novelty] [--out /tmp/bench_novelty.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from viewsel_ros.training import LoadOptions, fit_novelty, load_dataset, novelty_features  # noqa: E402

SHIFTS = ("camera_bump", "dark", "overexposed", "lens_covered", "new_object")


def auroc(neg: np.ndarray, pos: np.ndarray) -> float:
    """P(a shifted score > a normal one) + ties / 2 (the Mann-Whitney statistic), computed directly."""
    neg, pos = np.asarray(neg, float).ravel(), np.asarray(pos, float).ravel()
    if neg.size == 0 or pos.size == 0:
        return float("nan")
    return float((pos[:, None] > neg[None, :]).mean() + 0.5 * (pos[:, None] == neg[None, :]).mean())


def simulate(work: Path, trials: int, normal_trials: int, seed: int) -> dict[str, Path]:
    """The held-out bags (reused when already there: same arguments, same bytes)."""
    from viewsel_ros.sim.generate import generate

    bags = {}
    for shift in (None, *SHIFTS):
        name = shift or "normal"
        n = normal_trials if shift is None else trials
        out = work / f"{name}_{n}_s{seed}"
        if not out.exists():
            t = time.perf_counter()
            generate("insertion", n, out, seed=seed, shift=shift)
            print(f"simulated {name}: {n} trials in {time.perf_counter() - t:.0f} s", flush=True)
        bags[name] = out
    return bags


def load(bag: Path, views: Path, cache: Path):
    return load_dataset(LoadOptions(bags=[bag], views=views, novelty=True, cache_dir=cache))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=20, help="held-out trials per shift (default 20)")
    p.add_argument("--normal-trials", type=int, default=60,
                   help="held-out normal trials (default 60; the shifted bags are their first --trials under a shift)")
    p.add_argument("--seed", type=int, default=1, help="seed of the held-out trials (default 1; training is seed 0)")
    p.add_argument("--quantile", type=float, default=0.99)
    p.add_argument("--turns", type=int, default=0,
                   help="synthetic camera turns per training image (default 0, as train; 4: the turn component)")
    p.add_argument("--work", type=Path, default=Path("/tmp/bench_novelty"))
    p.add_argument("--out", type=Path, default=None, help="write the figures as JSON")
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    args.work.mkdir(parents=True, exist_ok=True)
    cache = args.work / "cache"
    train = load(REPO / "bags" / "insertion_40", REPO / "bags" / "insertion_40.views.yaml", cache)
    t_fit = time.perf_counter()
    arrays, entry = fit_novelty(train, args.quantile, turns=args.turns)
    t_fit = time.perf_counter() - t_fit
    print(f"scorers fitted in {t_fit:.0f} s: components {entry['components']}"
          + (f" ({entry['turns']})" if "turns" in entry else f" (turn: {entry.get('turn_reason')})"), flush=True)
    from viewsel_ros.runtime.novelty import NoveltyScorer

    views = list(train.dataset.views)
    scorers = [NoveltyScorer.from_arrays(arrays[v]) for v in views]
    thr = np.array([s.threshold_ for s in scorers])
    bags = simulate(args.work, args.trials, args.normal_trials, args.seed)
    rel: dict[str, np.ndarray] = {}     # (trials, views) score / threshold
    fraction: np.ndarray | None = None
    for name, bag in bags.items():
        ld = load(bag, bag.with_name(bag.name + ".views.yaml"), cache)
        assert list(ld.dataset.views) == views
        X = novelty_features(ld)
        rel[name] = np.stack([scorers[j].score_samples(X[:, j]) for j in range(len(views))], axis=1) / thr
        if name == "new_object":
            import yaml

            truth = yaml.safe_load(bag.with_name(bag.name + ".truth.yaml").read_text())
            fraction = np.array([[s["shift"]["object_fraction"][v] for v in views] for s in truth["trial_states"]])
    normal = rel["normal"]
    figures: dict = {"training": {"bag": "bags/insertion_40", "trials": train.dataset.n_trials,
                                  "quantile": args.quantile, "false_alarm_bound": entry["false_alarm_bound"],
                                  "components": entry["components"], "turns": entry.get("turns"),
                                  "fit_seconds": round(t_fit, 1),
                                  "thresholds": {v: float(t) for v, t in zip(views, thr)}},
                     "held_out": {"normal_trials": args.normal_trials, "shifted_trials": args.trials, "seed": args.seed},
                     "false_alarms": {"per_image": float((normal > 1).mean()),
                                      "per_trial_any_view": float((normal > 1).any(axis=1).mean()),
                                      "per_view": {v: float(x) for v, x in zip(views, (normal > 1).mean(axis=0))}},
                     "shifts": {}}
    for shift in SHIFTS:
        s = rel[shift]
        per_view = [auroc(normal[:, j], s[:, j]) for j in range(len(views))]
        f = {"auroc_per_view_mean": float(np.mean(per_view)), "auroc_per_view_min": float(np.min(per_view)),
             "auroc_per_view_median": float(np.median(per_view)),
             "auroc_per_view": {v: round(a, 4) for v, a in zip(views, per_view)},
             "auroc_worst_view": auroc(normal.max(axis=1), s.max(axis=1)),
             "flagged_images": float((s > 1).mean()), "flagged_trials": float((s > 1).any(axis=1).mean())}
        if shift == "new_object" and fraction is not None:
            big = fraction >= 0.10
            f["auroc_covering_10pct"] = auroc(normal, s[big])
            f["images_covering_10pct"] = int(big.sum())
            f["flagged_covering_10pct"] = float((s[big] > 1).mean())
        figures["shifts"][shift] = f
    figures["seconds"] = round(time.perf_counter() - t0, 1)
    fa = figures["false_alarms"]
    print(f"\nnovelty scorers fitted on bags/insertion_40 ({train.dataset.n_trials} trials, quantile {args.quantile}); "
          f"held out: {args.normal_trials} normal trials (seed {args.seed}) and the first {args.trials} of them under "
          "each shift\n")
    print("| shift | AUROC per view: mean (worst view) | AUROC, trial's worst view | shifted images flagged | "
          "shifted trials with a flagged view |")
    print("| --- | --- | --- | --- | --- |")
    for shift, f in figures["shifts"].items():
        extra = (f"; images >= 10 % covered ({f['images_covering_10pct']}): AUROC {f['auroc_covering_10pct']:.3f}, "
                 f"flagged {100 * f['flagged_covering_10pct']:.0f} %") if "auroc_covering_10pct" in f else ""
        print(f"| {shift} | {f['auroc_per_view_mean']:.3f} ({f['auroc_per_view_min']:.3f}) | "
              f"{f['auroc_worst_view']:.3f} | {100 * f['flagged_images']:.0f} %{extra} | "
              f"{100 * f['flagged_trials']:.0f} % |")
    print(f"\nfalse alarms on held-out normal trials: {100 * fa['per_image']:.1f} % of images "
          f"(bound {100 * entry['false_alarm_bound']:.1f} %), {100 * fa['per_trial_any_view']:.0f} % of trials "
          f"with any of {len(views)} views flagged ({figures['seconds']:.0f} s)")
    if args.out:
        args.out.write_text(json.dumps(figures, indent=1))
        print(f"figures written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
