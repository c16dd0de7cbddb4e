"""Speed of the nested active evaluation (IOV -> OCV, fallback budgets 1..n, oracle, all-data model)
on 20 views x 40 trials x 1280 features, 10 x 10 outer CV (goal < 60 s on 2 cores), next to
evaluate_static on the same splits; plus the cost of one ActiveSelector.fit.

Data: random features with a planted context: view 0's features tell the trial's "side"; on one
side views 1-4 see the outcome, on the other views 5-8; the other views are noise.

Run: .venv/bin/python bench/bench_active.py [--repeats 10] [--n-jobs N] [--score margin|calibrated]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from viewsel_ros.evaluate.active import evaluate_active  # noqa: E402
from viewsel_ros.evaluate.cv import make_splits  # noqa: E402
from viewsel_ros.evaluate.static import evaluate_static  # noqa: E402
from viewsel_ros.learn.active import ActiveSelector  # noqa: E402


def data(m: int = 40, n: int = 20, D: int = 1280, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    y = np.array(["failure", "success"] * (m // 2))
    rng.shuffle(y)
    side = rng.permutation(np.arange(m) % 2)
    X = rng.standard_normal((m, n, D)).astype(np.float32)
    k = D // 20
    X[:, 0, :k] += 1.5 * (2 * side[:, None] - 1)
    sg = np.where(y == "success", 1.0, -1.0)[:, None]
    for v in range(1, 5):
        X[side == 0, v, k:2 * k] += 1.2 * sg[side == 0]
        X[side == 1, v + 4, k:2 * k] += 1.2 * sg[side == 1]
    return X, y


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--n-jobs", type=int, default=None)
    ap.add_argument("--score", default="margin", choices=("margin", "calibrated"))
    args = ap.parse_args()
    print(f"cores: {os.cpu_count()}", flush=True)
    X, y = data()
    views = [f"view_{i:02d}" for i in range(X.shape[1])]
    splits = make_splits(y, folds=10, repeats=args.repeats, seed=0)

    lab = np.random.default_rng(1).random((36, 20)) < 0.6
    sel = ActiveSelector(score=args.score)
    with threadpool_limits(limits=1, user_api="blas"):  # as inside evaluate_active
        sel.fit(X[:36], lab)
        t0 = time.perf_counter()
        for _ in range(5):
            sel.fit(X[:36], lab)
    print(f"ActiveSelector.fit (1 BLAS thread), 36 trials x 20 candidates x 20 views x 1280 (5-fold error CV, "
          f"{20 * 20 * 5} + 20 SVMs): {1000 * (time.perf_counter() - t0) / 5:.0f} ms", flush=True)

    t0, c0 = time.perf_counter(), time.process_time()
    st = evaluate_static(X, y, views, splits, seed=0, n_jobs=args.n_jobs)
    ts, cs = time.perf_counter() - t0, time.process_time() - c0
    print(f"evaluate_static 20 views x 40 trials x 1280, 10x{args.repeats} CV: {ts:6.2f} s wall ({cs:6.2f} s CPU)"
          f"   nested static {100 * st['static']['accuracy']:.1f} %", flush=True)
    t0, c0 = time.perf_counter(), time.process_time()
    r = evaluate_active(X, y, views, splits, seed=0, static_result=st, n_jobs=args.n_jobs,
                        selector_params={"score": args.score})
    ta, ca = time.perf_counter() - t0, time.process_time() - c0
    print(f"evaluate_active 20 views x 40 trials x 1280, 10x{args.repeats} CV, budgets 1..20: {ta:6.2f} s wall "
          f"({ca:6.2f} s CPU)", flush=True)
    fb = ", ".join(f"{b}: {100 * a:.1f}" for b, a in list(r["fallback"].items())[:4])
    print(f"  active {100 * r['accuracy']:.1f} % (static {100 * r['static_accuracy']:.1f} %, oracle "
          f"{100 * r['oracle_accuracy']:.1f} %), iov {r['iov']}, iov chosen {dict(list(r['iov_chosen'].items())[:3])}, "
          f"fallback {{{fb}, ...}}, mode {r['mode']['mode']}")


if __name__ == "__main__":
    main()
