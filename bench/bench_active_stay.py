"""Active selection with and without the learned stay bonus (issue 14 part 5), on real data.

Nested static vs nested active (and active + fallback at budgets 2 and 3) with the selector's
``stay="off"`` (the paper's Algorithm 2) and ``stay="auto"`` (the learned stay bonus; one run per
``--stay-se`` value, default the selector's), on the same paired R x 10-fold splits
(``make_splits(labels, 10, R, seed=0)``), as ``training.evaluate`` runs them: the SVM on pooled
features; the forest on the feature map with the SVM-on-pooled IOV (its forests are grown once, by
the static pass, and their outputs reused by every active pass; ``--trees`` of them, the product
default is 100).

Scenes: ``insertion`` (``bags/insertion_40``, features from the warm cache) and ``two_sided``
(``write_two_sided_bag(/tmp/viewsel_two_sided_60, trials=60, seed=0)``, written once).

Every figure is the mean over the R repeats; a paired difference is given with the standard
error of its per-repeat differences (std / sqrt(R)).

Run: .venv/bin/python bench/bench_active_stay.py [--scene insertion two_sided] [--detector svm forest]
     [--repeats 10] [--trees 30] [--selector '{"score": "calibrated"}'] [--stay-se 0.8 1.0]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from viewsel_ros.evaluate.active import evaluate_active  # noqa: E402
from viewsel_ros.evaluate.cv import make_splits  # noqa: E402
from viewsel_ros.evaluate.static import evaluate_static  # noqa: E402
from viewsel_ros.training import DEFAULT_FEATURES, FOREST_FEATURES, LoadOptions, kinds_for, load_dataset  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TWO_SIDED = Path("/tmp/viewsel_two_sided_60")
BUDGETS = (1, 2, 3)


def load(scene: str, detectors: list[str]):
    kinds = kinds_for(detectors)
    if scene == "insertion":
        bag, views = REPO / "bags/insertion_40", REPO / "bags/insertion_40.views.yaml"
    else:
        from viewsel_ros.sim.drawn.two_sided import write_two_sided_bag

        bag, views = TWO_SIDED / "bag", TWO_SIDED / "views.yaml"
        if not bag.exists():
            TWO_SIDED.mkdir(parents=True, exist_ok=True)
            config, _ = write_two_sided_bag(bag, trials=60, seed=0)
            config.save(views)
    return load_dataset(LoadOptions(bags=[str(bag)], views=str(views), kinds=kinds))


def pm(diff: np.ndarray) -> str:
    return f"{100 * diff.mean():+5.1f} ± {100 * diff.std(ddof=1) / np.sqrt(diff.size):.1f}"


def run(scene: str, detector: str, repeats: int, trees: int, selector: dict, stay_se: list[float]) -> None:
    loaded = load(scene, [detector])
    ds = loaded.dataset
    labels, views = ds.labels, list(ds.views)
    splits = make_splits(labels, folds=10, repeats=repeats, seed=0)
    forest = detector == "forest"
    X = ds.X(FOREST_FEATURES if forest else DEFAULT_FEATURES)
    params = {"grid_size": int(loaded.backbone.spec.fmap_size), "n_estimators": trees} if forest else None
    t0 = time.perf_counter()
    st = evaluate_static(X, labels, views, splits, detector=detector, seed=0, params=params)
    s_rep = np.array(st["static"]["repeat_accuracies"])
    head = f"{scene} ({ds.n_trials} trials, {len(views)} views), {detector}" + (f" {trees} trees" if forest else "")
    head += f", selector {selector}" if selector else ""
    print(f"\n== {head}, {repeats}x10 paired: nested static {100 * s_rep.mean():.1f} % "
          f"({time.perf_counter() - t0:.0f} s)", flush=True)
    reps = {}
    for stay, se in [("off", None)] + [("auto", v) for v in stay_se]:
        t0 = time.perf_counter()
        sp = {**selector, "stay": stay, **({} if se is None else {"stay_se": se})}
        r = evaluate_active(X, labels, views, splits, detector=detector,
                            X_iov=ds.X(DEFAULT_FEATURES) if forest else None, params=params, static_result=st,
                            static_outputs=st.get("_outputs"), seed=0, budgets=BUDGETS, selector_params=sp)
        a_rep = np.array(r["repeat_accuracies"])
        fb = {b: np.array(r["fallback_repeat_accuracies"][str(b)]) for b in (2, 3)}
        name = stay if se is None else f"auto/{se:g}se"
        reps[name] = a_rep
        print(f"stay={name:9s}: active {100 * a_rep.mean():.1f} % (active - static {pm(a_rep - s_rep)}), "
              f"fallback 2: {100 * fb[2].mean():.1f} % ({pm(fb[2] - s_rep)}), "
              f"3: {100 * fb[3].mean():.1f} % ({pm(fb[3] - s_rep)}); OCV = static view on "
              f"{100 * r['static_ocv_rate']:.0f} % of test trials, stay bonus median {r['stay_bonus_median']:.3g} "
              f"(all-data {r['stay_bonus']:.3g}); mode {r['mode']['mode']}/{r['mode']['budget']}  "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    for name in reps:
        if name != "off":
            print(f"{name} - off (active): {pm(reps[name] - reps['off'])}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scene", nargs="+", default=["insertion", "two_sided"], choices=("insertion", "two_sided"))
    ap.add_argument("--detector", nargs="+", default=["svm"], choices=("svm", "forest"))
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--trees", type=int, default=30, help="forest trees (the product's default is 100)")
    ap.add_argument("--selector", type=json.loads, default={}, help="other ActiveSelector parameters (JSON)")
    ap.add_argument("--stay-se", type=float, nargs="+", default=[None],
                    help="stay_se values of the stay='auto' runs (default: the selector's default)")
    args = ap.parse_args()
    for det in args.detector:
        for scene in args.scene:
            run(scene, det, args.repeats, args.trees, args.selector, args.stay_se)


if __name__ == "__main__":
    main()
