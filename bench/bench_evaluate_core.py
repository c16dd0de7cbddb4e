"""Speed of the evaluation core: evaluate_static (per-view 10x10 CV + nested static selection) on
20 views x 40 trials, pooled (D=1280) and pyramid (D=17920) sized features, random and planted
labels; plus the per-fit cost of the SVM solvers that were considered.

Run: .venv/bin/python bench/bench_evaluate_core.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from sklearn.svm import SVC, LinearSVC  # noqa: E402

from viewsel_ros.learn.smo import oof_decisions  # noqa: E402
from viewsel_ros.evaluate.cv import make_splits  # noqa: E402
from viewsel_ros.evaluate.static import evaluate_static  # noqa: E402


def data(D: int, planted: bool, m: int = 40, n: int = 20, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    y = np.array(["fail"] * 18 + ["success"] * (m - 18))
    rng.shuffle(y)
    X = rng.standard_normal((m, n, D)).astype(np.float32)
    if planted:
        # view 13 carries the label in 5 % of its dimensions, view 12 more weakly
        k = D // 20
        X[y == "success", 13, :k] += 1.5
        X[y == "success", 12, :k] += 0.6
    return X, y


def bench_evaluate(D: int, planted: bool, repeats: int, n_jobs: int | None) -> None:
    X, y = data(D, planted)
    views = [f"view_{i:02d}" for i in range(X.shape[1])]
    splits = make_splits(y, folds=10, repeats=repeats, seed=0)
    t0, c0 = time.perf_counter(), time.process_time()
    r = evaluate_static(X, y, views, splits, seed=0, n_jobs=n_jobs)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    kind = "planted" if planted else "random "
    print(f"evaluate_static 20 views x 40 trials x D={D:<5} {kind} 10x{repeats} CV, n_jobs={n_jobs}: "
          f"{wall:6.2f} s wall ({cpu:6.2f} s CPU)   best {r['best_view']} {100 * r['best_view_accuracy']:.1f} %, "
          f"mean view {100 * r['mean_view_accuracy']:.1f} %, nested static {100 * r['static']['accuracy']:.1f} %, "
          f"chosen {dict(list(r['static']['chosen'].items())[:3])}", flush=True)


def bench_solvers() -> None:
    rng = np.random.default_rng(0)
    n, D = 36, 1280
    y = np.r_[np.zeros(16, int), np.ones(20, int)]
    Z = rng.standard_normal((n, D))
    Z[y == 1, :10] += 1.0
    K = Z @ Z.T
    reps = 200
    t = time.perf_counter()
    for _ in range(reps):
        SVC(kernel="precomputed", C=1.0, class_weight="balanced").fit(K, y)
    svc = (time.perf_counter() - t) / reps
    t = time.perf_counter()
    for _ in range(reps // 4):
        LinearSVC(C=1.0, class_weight="balanced", dual=True).fit(Z, y)
    lin = (time.perf_counter() - t) / (reps // 4)
    # the batched SMO, via the fast path: 1100 folds of one view (Gram building included)
    X = rng.standard_normal((40, D))
    yy = np.r_[np.zeros(18, int), np.ones(22, int)]
    folds = make_splits(np.array(["a", "b"])[yy], folds=10, repeats=110, seed=0)
    t = time.perf_counter()
    oof_decisions(X, yy, 2, folds)
    fast = (time.perf_counter() - t) / len(folds)
    print(f"per SVM fit on 36 trials x 1280: SVC(precomputed) {1e6 * svc:7.0f} us, LinearSVC(dual) {1e6 * lin:7.0f} us, "
          f"oof_decisions (standardize + Gram + batched SMO + predict) {1e6 * fast:5.0f} us", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 repeats instead of 10")
    args = ap.parse_args()
    repeats = 3 if args.quick else 10
    print(f"cores: {os.cpu_count()}", flush=True)
    bench_solvers()
    for D in (1280, 17920):
        for planted in (False, True):
            bench_evaluate(D, planted, repeats, None)
    bench_evaluate(1280, True, repeats, 1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
