"""How the cost grows with the data (issue 13, part 2): wall time and peak memory per stage for
drawn recordings of 40, 160, 640 and 2,000 trials x 20 views, and each stage's growth exponent.

Recordings: the drawn insertion rig (``viewsel_ros.sim.drawn.rig``; 20 views on 4 rings, no generic
view, 320x240, JPEG, balanced labels, seed = the size), written once into ``WORKDIR/recordings/``
(with its views file) and reused when present. Every stage of every size runs in a fresh Python
subprocess, so its peak memory is that process's own ``ru_maxrss`` (the increment over the
process's peak right before the stage's work, i.e. after imports and input loading, is reported
beside it and is what the memory exponent is fitted on):

``read``     reading + features, cold: ``training.load_dataset`` (the bag reader, the CNN and the
             feature cache) into a fresh, empty feature cache; pooled features kept (the SVM's and the
             IOV's), saved to ``WORKDIR/features/`` for the next stage; the cold cache is deleted after.
``evaluate`` ``training.evaluate`` with the SVM, ``--repeats`` x ``--folds`` nested CV, active and
             fallback included (what ``viewsel evaluate`` runs after reading), on the saved features.
``fold``     one outer fold's share of the nested active pass: ``evaluate.active.fit_active`` on
             the first outer training part (inner CV, calibration folds, the selector's error
             estimate and S SVMs); the evaluation runs this 100 times at 10 x 10.
``forest``   the forest's public API on one view's ``fmap`` features (view_00, read through a
             warm cache ``WORKDIR/forest_cache``, not timed): ``DiscriminativeForest`` fitted on all
             trials with 1 and with ``--trees`` trees; per tree = the difference / (trees - 1), setup =
             the 1-tree fit minus one tree. Its error (e.g. today's cap on the trials) is reported as
             the stage's result. Run last.

Prints a table (size x stage: wall seconds, CPU seconds, peak RSS) and per stage the growth
exponent (the least-squares slope of log wall time, of log CPU time and of log memory, against log
trials); writes ``WORKDIR/scale.json`` and a log-log plot ``WORKDIR/scale.png``. The machine's load
average is recorded before and after every stage: other work on the cores stretches wall time, while
CPU time (user + system of the stage process, all its threads) hardly changes with it.

    .venv/bin/python bench/bench_scale.py [--sizes 40,160,640,2000] [--stages read,evaluate,fold,forest]
        [--repeats 10] [--folds 10] [--trees 4] [--workdir DIR] [--timeout SECONDS (3600; 0: none)]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

STAGES = ("read", "evaluate", "fold", "forest")
VIEWS = 20
FOREST_VIEW = "view_00"


# ----------------------------------------------------------------------------- inside a stage process
def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


def _cpu_s() -> float:
    """CPU seconds of this process so far (all threads, user + system): unlike wall time, hardly
    changed by other work on the cores."""
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


class _Ticker:
    """A progress callback that prints a line to stderr at most every 10 s."""

    def __init__(self, label: str) -> None:
        self.label, self.t0, self.last = label, time.perf_counter(), 0.0

    def __call__(self, done: int, total: int, text: str = "") -> None:
        now = time.perf_counter()
        if now - self.last >= 10 or (total and done == total):
            self.last = now
            of = f"/{total}" if total else ""
            print(f"    [{self.label}] {done}{of} {now - self.t0:6.1f} s  {text}", file=sys.stderr, flush=True)


def recording(workdir: Path, size: int) -> tuple[Path, Path]:
    base = workdir / "recordings" / f"drawn_{size}"
    return base / "bag", base / "views.yaml"


def make_recording(workdir: Path, size: int) -> dict[str, Any]:
    """Write the drawn recording of ``size`` trials (once; a complete one is reused)."""
    from viewsel_ros.io.bags import ContractWriter
    from viewsel_ros.sim.drawn.rig import DrawnRig, default_views, views_config

    bag, views_file = recording(workdir, size)
    done = bag.parent / "complete.json"
    if done.exists():
        return json.loads(done.read_text())
    shutil.rmtree(bag.parent, ignore_errors=True)
    bag.parent.mkdir(parents=True)
    views = default_views(n_rings=4, per_ring=5, generic=False)
    rig = DrawnRig(views, seed=size)
    config = views_config(views)
    labels = ["success", "failure"] * (size // 2) + ["success"] * (size % 2)
    rig.rng.shuffle(labels)
    tick = _Ticker(f"write {size}")
    t0 = time.perf_counter()
    with ContractWriter(bag, config, image_format="jpeg") as w:
        for i, label in enumerate(labels):
            _, images = rig.trial(label)
            w.write_trial(f"trial_{i:05d}", images, label)
            tick(i + 1, size)
    config.save(views_file)
    info = {"trials": size, "views": len(views), "images": size * len(views), "seconds": time.perf_counter() - t0,
            "bytes": sum(f.stat().st_size for f in bag.rglob("*") if f.is_file())}
    done.write_text(json.dumps(info))
    return info


def stage_read(workdir: Path, size: int, args: argparse.Namespace) -> dict[str, Any]:
    import numpy as np

    from viewsel_ros.training import LoadOptions, load_dataset

    bag, views_file = recording(workdir, size)
    cache = workdir / f"cold_cache_{size}"
    shutil.rmtree(cache, ignore_errors=True)
    base = _peak_mb()
    t0, c0 = time.perf_counter(), _cpu_s()
    loaded = load_dataset(LoadOptions(bags=[bag], views=views_file, kinds=("pooled",), cache_dir=cache, threads=2),
                          progress=_Ticker(f"read {size}"))
    seconds, cpu = time.perf_counter() - t0, _cpu_s() - c0
    peak = _peak_mb()
    ds = loaded.dataset
    out = workdir / "features" / f"drawn_{size}.npz"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp.npz")
    np.savez(tmp, X=ds.X("pooled"), labels=ds.labels.astype(str), views=np.asarray(ds.views, dtype=str),
             fingerprint=np.asarray(ds.fingerprint))
    os.replace(tmp, out)
    cache_bytes = sum(f.stat().st_size for f in cache.rglob("*") if f.is_file())
    shutil.rmtree(cache, ignore_errors=True)
    return {"seconds": seconds, "cpu_s": cpu, "peak_mb": peak, "base_mb": base, "trials": ds.n_trials, "images": ds.n_trials * len(ds.views),
            "ms_per_image": 1000 * seconds / (ds.n_trials * len(ds.views)), "cache_mb": cache_bytes / 2**20}


def stage_evaluate(workdir: Path, size: int, args: argparse.Namespace) -> dict[str, Any]:
    import numpy as np

    from viewsel_ros.contract import ViewsConfig
    from viewsel_ros.training import Loaded, evaluate
    from viewsel_ros.vision.backbone import DEFAULT_BACKBONE, Backbone, get_spec
    from viewsel_ros.vision.dataset import Dataset

    _, views_file = recording(workdir, size)
    with np.load(workdir / "features" / f"drawn_{size}.npz", allow_pickle=False) as z:
        X, labels, views, fp = z["X"], z["labels"], tuple(str(v) for v in z["views"]), str(z["fingerprint"])
    ds = Dataset(views=views, trial_ids=np.asarray([f"trial_{i:05d}" for i in range(labels.size)]), labels=labels,
                 features={"pooled": X}, fingerprint=fp, sources=np.full(labels.size, "bag"))
    loaded = Loaded(config=ViewsConfig.load(views_file), dataset=ds, dropped=[], warnings=[],
                    backbone=Backbone(get_spec(DEFAULT_BACKBONE), threads=1), extractor=None, seconds=0.0)
    base = _peak_mb()
    t0, c0 = time.perf_counter(), _cpu_s()
    report = evaluate(loaded, folds=args.folds, repeats=args.repeats, seed=0, detectors=("svm",), active=True,
                      progress=_Ticker(f"evaluate {size}"))
    seconds, cpu = time.perf_counter() - t0, _cpu_s() - c0
    svm, act = report["detectors"]["svm"], report["active"]["svm"]
    return {"seconds": seconds, "cpu_s": cpu, "peak_mb": _peak_mb(), "base_mb": base, "static_cv_s": report["timing"]["static_cv_s"],
            "figures": {"mean_view": svm["mean_view_accuracy"], "best_view": svm["best_view_accuracy"],
                        "static": svm["static"]["accuracy"], "active": act["accuracy"],
                        "fallback_2": act["fallback"].get("2"), "oracle": act["oracle_accuracy"],
                        "mode": report["mode"]["chosen"]}}


def stage_fold(workdir: Path, size: int, args: argparse.Namespace) -> dict[str, Any]:
    """One outer fold's share of the nested active pass: ``fit_active`` (inner CV, calibration folds,
    the selector's error estimate and S SVMs) on the first outer training part (90 % of the trials)."""
    import numpy as np

    from viewsel_ros.evaluate.active import fit_active
    from viewsel_ros.evaluate.cv import make_splits

    with np.load(workdir / "features" / f"drawn_{size}.npz", allow_pickle=False) as z:
        X, labels = z["X"], z["labels"]
    tr = make_splits(labels, folds=args.folds, repeats=1, seed=0)[0][0]
    base = _peak_mb()
    t0, c0 = time.perf_counter(), _cpu_s()
    fit_active(X[tr], labels[tr], folds=args.folds, seed=0)
    return {"seconds": time.perf_counter() - t0, "cpu_s": _cpu_s() - c0, "peak_mb": _peak_mb(), "base_mb": base,
            "trials": int(tr.size)}


def stage_forest(workdir: Path, size: int, args: argparse.Namespace) -> dict[str, Any]:
    import gc

    from viewsel_ros.contract import ViewsConfig
    from viewsel_ros.learn.forest import DiscriminativeForest
    from viewsel_ros.training import LoadOptions, load_dataset

    bag, views_file = recording(workdir, size)
    cfg = ViewsConfig.load(views_file)
    one = workdir / "recordings" / f"drawn_{size}" / f"{FOREST_VIEW}.views.yaml"
    ViewsConfig(views=tuple(v for v in cfg.views if v.name == FOREST_VIEW), frame_id=cfg.frame_id).save(one)
    loaded = load_dataset(LoadOptions(bags=[bag], views=one, kinds=("fmap",), cache_dir=workdir / "forest_cache",
                                      threads=2), progress=_Ticker(f"fmap {size}"))
    F = loaded.dataset.X("fmap")[:, 0, :]
    y = loaded.dataset.labels
    del loaded
    gc.collect()
    base = _peak_mb()
    out: dict[str, Any] = {"base_mb": base, "trees": args.trees, "view": FOREST_VIEW, "fmap_mb": F.nbytes / 2**20}
    times = {}
    try:  # warm-up on a few trials (first-call costs), not timed
        DiscriminativeForest(n_estimators=1, random_state=0).fit(F[:min(len(y), 24)], y[:min(len(y), 24)])
    except Exception:
        pass
    cpu = {}
    for trees in (1, args.trees):
        t0, c0 = time.perf_counter(), _cpu_s()
        try:
            DiscriminativeForest(n_estimators=trees, random_state=0).fit(F, y)
        except Exception as exc:  # the cap's error (or any other) is this stage's result
            out.update(error=f"{type(exc).__name__}: {exc}", peak_mb=_peak_mb(), seconds=time.perf_counter() - t0)
            return out
        times[trees] = time.perf_counter() - t0
        cpu[trees] = _cpu_s() - c0
        print(f"    [forest {size}] {trees} tree(s): {times[trees]:.1f} s", file=sys.stderr, flush=True)
    per_tree = (times[args.trees] - times[1]) / max(1, args.trees - 1)
    out.update(seconds=per_tree, per_tree_s=per_tree, setup_s=times[1] - per_tree, fit_s=times,
               cpu_s=(cpu[args.trees] - cpu[1]) / max(1, args.trees - 1), fit_cpu_s=cpu, peak_mb=_peak_mb())
    return out


def run_stage_here(args: argparse.Namespace) -> None:
    fn = {"make": lambda w, s, a: make_recording(w, s), "read": stage_read, "evaluate": stage_evaluate,
          "fold": stage_fold, "forest": stage_forest}[args.run_stage]
    res = fn(args.workdir, int(args.size), args)
    print("RESULT " + json.dumps(res), flush=True)


# ----------------------------------------------------------------------------- the driver
def load_average() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def run_stage(stage: str, size: int, args: argparse.Namespace) -> dict[str, Any]:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--run-stage", stage, "--size", str(size),
           "--workdir", str(args.workdir), "--repeats", str(args.repeats), "--folds", str(args.folds),
           "--trees", str(args.trees)]
    load0 = load_average()
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, stdout=subprocess.PIPE, text=True, timeout=args.timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {args.timeout:.0f} s", "load_before": load0, "load_after": load_average()}
    wall = time.perf_counter() - t0
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        return {"error": f"exit status {proc.returncode}", "load_before": load0, "load_after": load_average()}
    res = json.loads(lines[-1][len("RESULT "):])
    res.update(process_s=wall, load_before=load0, load_after=load_average())
    return res


def slope(xs: list[float], ys: list[float]) -> float | None:
    """Least-squares slope of log y against log x (None with fewer than 2 usable points)."""
    pts = [(math.log(x), math.log(y)) for x, y in zip(xs, ys) if x > 0 and y is not None and y > 0]
    if len(pts) < 2:
        return None
    mx = sum(p[0] for p in pts) / len(pts)
    my = sum(p[1] for p in pts) / len(pts)
    sxx = sum((p[0] - mx) ** 2 for p in pts)
    return sum((p[0] - mx) * (p[1] - my) for p in pts) / sxx if sxx > 0 else None


def exponents(results: dict[str, dict[str, Any]], sizes: list[int], stages: list[str]) -> dict[str, Any]:
    out = {}
    for st in stages:
        ok = [(s, results[str(s)][st]) for s in sizes if "error" not in results[str(s)].get(st, {"error": 1})]
        with_cpu = [(s, r) for s, r in ok if "cpu_s" in r]
        out[st] = {"time": slope([s for s, _ in ok], [r["seconds"] for _, r in ok]),
                   "cpu": slope([s for s, _ in with_cpu], [r["cpu_s"] for _, r in with_cpu]),
                   "memory": slope([s for s, _ in ok], [max(r["peak_mb"] - r["base_mb"], 1e-3) for _, r in ok]),
                   "sizes": [s for s, _ in ok]}
    return out


def plot(path: Path, results: dict[str, dict[str, Any]], sizes: list[int], stages: list[str]) -> None:
    """A log-log plot (CPU time left, memory increment right) drawn with OpenCV, written as PNG."""
    import cv2
    import numpy as np

    from viewsel_ros.fsutil import atomic_write, png_bytes

    W, H, pad = 520, 380, 60
    img = np.full((H, 2 * W, 3), 255, np.uint8)
    colours = {"read": (31, 119, 180), "evaluate": (214, 39, 40), "fold": (148, 103, 189), "forest": (44, 160, 44)}
    for panel, (key, title) in enumerate((("seconds", "CPU time [s] (wall where not measured)"),
                                          ("mem", "peak RSS increment [MB]"))):
        x0 = panel * W
        series = {}
        for st in stages:
            pts = []
            for s in sizes:
                r = results[str(s)].get(st, {})
                if "error" in r or not r:
                    continue
                v = r.get("cpu_s", r["seconds"]) if key == "seconds" else max(r["peak_mb"] - r["base_mb"], 1e-3)
                if v > 0:
                    pts.append((s, v))
            if pts:
                series[st] = pts
        vals = [v for pts in series.values() for _, v in pts]
        if not vals:
            continue
        lx0, lx1 = math.log10(min(sizes)) - 0.1, math.log10(max(sizes)) + 0.1
        ly0, ly1 = math.floor(math.log10(min(vals))), math.ceil(math.log10(max(vals)))
        ly1 = max(ly1, ly0 + 1)

        def xy(s: float, v: float) -> tuple[int, int]:
            px = x0 + pad + (math.log10(s) - lx0) / (lx1 - lx0) * (W - 2 * pad)
            py = H - pad - (math.log10(v) - ly0) / (ly1 - ly0) * (H - 2 * pad)
            return int(px), int(py)

        cv2.rectangle(img, (x0 + pad, pad), (x0 + W - pad, H - pad), (0, 0, 0), 1)
        for e in range(ly0, ly1 + 1):
            _, py = xy(min(sizes), 10.0 ** e)
            cv2.line(img, (x0 + pad, py), (x0 + W - pad, py), (220, 220, 220), 1)
            cv2.putText(img, f"1e{e}", (x0 + 8, py + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
        for s in sizes:
            px, _ = xy(s, 10.0 ** ly0)
            cv2.putText(img, str(s), (px - 12, H - pad + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
        cv2.putText(img, f"{title} vs trials (log-log)", (x0 + pad, pad - 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    (0, 0, 0), 1)
        for k, (st, pts) in enumerate(series.items()):
            c = colours.get(st, (0, 0, 0))
            for a, b in zip(pts, pts[1:]):
                cv2.line(img, xy(*a), xy(*b), c, 2)
            for p in pts:
                cv2.circle(img, xy(*p), 4, c, -1)
            label = {"forest": "forest per tree"}.get(st, st)
            cv2.putText(img, label, (x0 + pad + 8, pad + 18 + 16 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.45, c, 1)
    atomic_write(path, png_bytes(img, where="scale plot"))


def fmt_row(size: int, res: dict[str, Any], stages: list[str]) -> str:
    cells = [f"{size:>6}"]
    for st in stages:
        r = res.get(st)
        if r is None:
            cells.append(f"{'-':>34}")
        elif "error" in r:
            cells.append(f"{'error':>34}")
        else:
            cpu = f"{r['cpu_s']:.1f}" if "cpu_s" in r else "-"
            cells.append(f"{r['seconds']:>9.2f} s ({cpu:>7} cpu) {r['peak_mb']:>6.0f} MB")
    return " | ".join(cells)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="40,160,640,2000", help="trial counts, comma-separated")
    ap.add_argument("--stages", default=",".join(STAGES),
                    help=f"comma-separated subset of {','.join(STAGES)}; none: report WORKDIR's results only")
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--folds", type=int, default=10)
    ap.add_argument("--trees", type=int, default=4, help="trees of the larger forest fit (>= 2)")
    ap.add_argument("--workdir", type=Path, default=None, help="default: a new temporary directory")
    ap.add_argument("--timeout", type=float, default=3600.0,
                    help="seconds per stage process (default 3600: `make bench` ends; the SVM evaluation at 2,000 "
                         "trials takes hours and is then reported as timed out); 0: no limit")
    ap.add_argument("--run-stage", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--size", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.run_stage:
        run_stage_here(args)
        return
    try:
        sizes = sorted({int(s) for s in args.sizes.split(",") if s.strip()})
    except ValueError:
        ap.error(f"--sizes: expected comma-separated integers, got {args.sizes!r}")
    stages = [s.strip() for s in args.stages.split(",") if s.strip() and s.strip() != "none"]
    bad = [s for s in stages if s not in STAGES]
    if bad or (not stages and args.stages.strip() != "none"):
        ap.error(f"--stages: unknown stage(s) {bad}; choose from {','.join(STAGES)}")
    stages = [s for s in STAGES if s in stages]  # the forest last
    if min(sizes) < 2 * args.folds:
        ap.error(f"--sizes: {min(sizes)} trials cannot hold {args.folds} trials of each class; use --folds "
                 f"{max(2, min(sizes) // 2)} or larger sizes")
    if args.trees < 2:
        ap.error("--trees must be >= 2 (the per-tree time is the difference of two fits)")
    args.timeout = None if not args.timeout or args.timeout <= 0 else float(args.timeout)
    args.workdir = (args.workdir or Path(tempfile.mkdtemp(prefix="viewsel-scale-"))).resolve()
    args.workdir.mkdir(parents=True, exist_ok=True)
    out_json = args.workdir / "scale.json"
    # results of earlier runs in this workdir are kept (a stage measured again replaces its entry)
    previous = json.loads(out_json.read_text()).get("results", {}) if out_json.exists() else {}
    results: dict[str, dict[str, Any]] = {k: dict(v) for k, v in previous.items()}
    print(f"bench_scale: sizes {sizes}, stages {stages}, {args.repeats} x {args.folds} CV, workdir {args.workdir}",
          flush=True)
    for size in sizes if stages else []:  # --stages none: only the table, exponents and plot of WORKDIR's results
        t0 = time.perf_counter()
        info = run_stage("make", size, args)
        if "error" in info:
            sys.exit(f"bench_scale: writing the {size}-trial recording failed ({info['error']})")
        print(f"[{size} trials] recording: {info['images']} images, {info['bytes'] / 2**20:.0f} MB "
              f"({time.perf_counter() - t0:.1f} s here)", flush=True)
        results.setdefault(str(size), {})["recording"] = info
    # sizes in order within each stage; the forest last (it may fail at the cap)
    for st in stages:
        for size in sizes:
            need_features = st in ("evaluate", "fold") and not (args.workdir / "features" / f"drawn_{size}.npz").exists()
            if need_features and "read" not in results[str(size)]:
                results[str(size)]["read"] = run_stage("read", size, args)
            print(f"[{size} trials] {st} ...", flush=True)
            res = run_stage(st, size, args)
            res["measured_at"] = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
            res["protocol"] = {"repeats": args.repeats, "folds": args.folds, "trees": args.trees}
            results[str(size)][st] = res
            msg = res.get("error") or f"{res['seconds']:.2f} s, peak {res['peak_mb']:.0f} MB (+{res['peak_mb'] - res['base_mb']:.0f})"
            print(f"[{size} trials] {st}: {msg}  (load {res['load_before']} -> {res['load_after']})", flush=True)
            summary = {"sizes": sizes, "stages": stages, "repeats": args.repeats, "folds": args.folds,
                       "trees": args.trees, "views": VIEWS, "results": results}
            out_json.write_text(json.dumps(summary, indent=1))
    sizes = sorted(int(k) for k in results)
    stages = [s for s in STAGES if any(s in results[str(z)] for z in sizes)]
    exps = exponents(results, sizes, stages)
    print("\ntrials | " + " | ".join(f"{st + (' (per tree)' if st == 'forest' else ''):>34}" for st in stages))
    for size in sizes:
        print(fmt_row(size, results[str(size)], stages))
    for st in stages:
        for size in sizes:
            r = results[str(size)].get(st, {})
            if "error" in r:
                print(f"  {st} at {size} trials: {r['error']}")
    print("growth exponents (least-squares slope of log y vs log trials; memory: peak RSS above the stage's start):")
    for st in stages:
        e = exps[st]
        t = "-" if e["time"] is None else f"{e['time']:.2f}"
        mm = "-" if e["memory"] is None else f"{e['memory']:.2f}"
        c = "-" if e["cpu"] is None else f"{e['cpu']:.2f}"
        print(f"  {st:<9} wall time {t:>5}  cpu time {c:>5}  memory {mm:>5}  (sizes {e['sizes']})")
    summary = {"sizes": sizes, "stages": stages, "repeats": args.repeats, "folds": args.folds, "trees": args.trees,
               "views": VIEWS, "results": results, "exponents": exps, "cpus": os.cpu_count()}
    out_json.write_text(json.dumps(summary, indent=1))
    plot(args.workdir / "scale.png", results, sizes, stages)
    print(f"wrote {out_json} and {args.workdir / 'scale.png'}")


if __name__ == "__main__":
    main()
