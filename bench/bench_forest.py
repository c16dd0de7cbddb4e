"""Speed and patch features of the discriminative random forest (issue 6).

Data: the committed simulated rig ``bags/insertion_40`` (40 trials, views view_00..view_19 = the
20 non-generic views; 320x240 JPEG), EfficientNet-Lite0 ``fmap`` (1280 x 7 x 7) per image.

Prints
  1. the time per tree: 100-tree forests on one 10-fold training part (36 images) of every view;
  2. the full evaluation of the goal: 20 views x 40 trials, 10-fold CV (one repeat of 10 folds,
     i.e. every trial predicted once; 20 x 10 x 100 outer trees + 20 x 100 on all trials), measured
     through ``evaluate.static.evaluate_static`` + ``evaluate.active.evaluate_active`` with ``detector="forest"`` (what
     ``viewsel evaluate --detector forest`` runs: per-view CV, nested static and nested active
     selection) unless ``--views`` reduces it, then projected linearly to 20 views; the goal is
     < 10 min on this 2-core machine;
  3. whether parallelism pays on 2 cores: threads (``n_jobs=2`` of the CV loop) and two joblib
     processes (one half of the views each) on the same views;
  4. the patch-feature comparison on the same paired splits: region-averaged backbone activations
     (the chosen feature) vs HOG maps of the same 7x7 cells of the same 224x224 network input
     (skimage ``hog``: 9 orientations, 16-px cells, 2x2-cell L2-Hys blocks taken every 32 px, so
     36 values per 32x32 cell; OpenCV 5 no longer ships ``cv2.HOGDescriptor``), with the SVM on
     pooled features (the project's baseline detector) for reference;
  5. with ``--align``, the same forest on images aligned by ``viewsel_ros.vision.alignment`` (ECC
     translation to the medoid, cropped to the common area), and the alignment time per image;
  6. with ``--profile``, where a forest fit's CPU time goes (the 10 outer forests of one view as
     ``evaluate`` fits them: the compiled node SVMs, the chosen patches' rectangle sums, the rest of the
     node numpy, the view's maps and Gram matrices (prepared once for its folds), out-of-bag outputs, the rest).

``--commands DIR`` only times ``viewsel evaluate --detector forest`` and ``viewsel train --detector
forest`` with their defaults (10 x 10 nested) on ``bags/insertion_40``, each in its own process.
``--repeats R`` runs item 2 with R repeats of 10 folds (the README's 10 x 10 protocol: ``--repeats 10``).
``--big M`` only fits one forest (``--big-trees``, default 4) on M synthetic trials of 1280 x 7 x 7
maps (uniform noise, a planted 2 x 2-cell patch) and prints its peak RSS and time: no trial cap.

    .venv/bin/python bench/bench_forest.py [--views 20] [--repeats 1] [--cache /tmp/forest_bench.npz] [--align]
                                           [--profile] [--skip-parallel]
    .venv/bin/python bench/bench_forest.py --commands DIR [--trees 100]   # the two commands, timed
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from viewsel_ros.evaluate.active import evaluate_active
from viewsel_ros.evaluate.cv import cross_val_view_predictions, make_splits, view_scores
from viewsel_ros.evaluate.static import evaluate_static
from viewsel_ros.learn.forest import DiscriminativeForest

REPO = Path(__file__).resolve().parents[1]
BAG = REPO / "bags" / "insertion_40"
VIEWS_FILE = REPO / "bags" / "insertion_40.views.yaml"


def load_images() -> tuple[np.ndarray, np.ndarray, list[str]]:
    from viewsel_ros.io.bags import read_trials
    from viewsel_ros.contract import ViewsConfig

    cfg = ViewsConfig.load(VIEWS_FILE)
    views = [v.name for v in cfg.views if not v.generic][:20]
    trials = read_trials(BAG, cfg)
    images = np.stack([np.stack([t.images[v] for v in views]) for t in trials])
    return images, np.array([t.label for t in trials]), views


def fmaps_of(backbone, images: np.ndarray) -> np.ndarray:
    """(m, n, 1280, 7, 7) float32 backbone maps of (m, n, H, W, 3) images."""
    m, n = images.shape[:2]
    out = np.empty((m, n, 1280, 7, 7), np.float32)
    for i in range(m):
        batch = np.stack([backbone.preprocess(im) for im in images[i]])
        out[i] = backbone.run(batch)["fmap"]
    return out


def hog_maps(backbone, images: np.ndarray) -> tuple[np.ndarray, float]:
    """(m, n, 36, 7, 7) HOG maps of the network input's 7x7 cells, and the seconds per image."""
    import cv2
    from skimage.feature import hog

    m, n, H, W, _ = images.shape
    y0, x0, side = backbone.crop_box(H, W)
    out = np.empty((m, n, 36, 7, 7), np.float32)
    t0 = time.perf_counter()
    for i in range(m):
        for v in range(n):
            sq = images[i, v, y0:y0 + side, x0:x0 + side]
            g = cv2.cvtColor(cv2.resize(sq, (224, 224), interpolation=cv2.INTER_AREA), cv2.COLOR_RGB2GRAY)
            h = hog(g, orientations=9, pixels_per_cell=(16, 16), cells_per_block=(2, 2), block_norm="L2-Hys",
                    feature_vector=False)  # (13, 13, 2, 2, 9) blocks every 16 px
            out[i, v] = h[::2, ::2].reshape(7, 7, 36).transpose(2, 0, 1)
    return out, (time.perf_counter() - t0) / (m * n)


def cv_forest(maps: np.ndarray, labels: np.ndarray, splits, n_jobs: int = 1, **kw) -> tuple[np.ndarray, float]:
    """Per-view 10-fold accuracy of the forest and the wall time."""
    m, n = maps.shape[:2]
    X = maps.reshape(m, n, -1)
    t0 = time.perf_counter()
    vp = cross_val_view_predictions(X, labels, splits, detector=DiscriminativeForest(**kw), n_jobs=n_jobs)
    dt = time.perf_counter() - t0
    return view_scores(vp)[0], dt


def _half(args: tuple) -> tuple[np.ndarray, float]:
    maps, labels, splits = args
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    return cv_forest(maps, labels, splits)


def profile_fits(fm: np.ndarray, labels: np.ndarray, view: int) -> None:
    """CPU time (``time.process_time``) of the 10 outer forests of one view, split by where it goes."""
    import collections

    import viewsel_ros.learn.forest as lf
    import viewsel_ros.runtime.forest as rf
    from viewsel_ros.evaluate.deciders import forest_decider, forest_settings

    spent: dict[str, float] = collections.defaultdict(float)
    saved = []

    def wrap(owner, name: str, label: str) -> None:
        f = getattr(owner, name)
        saved.append((owner, name, f))

        def timed(*a, **k):
            t0 = time.process_time()
            try:
                return f(*a, **k)
            finally:
                spent[label] += time.process_time() - t0

        setattr(owner, name, timed)

    wrap(lf, "_node_svms", "node SVMs")
    wrap(lf, "region_sums", "region sums")
    wrap(lf, "_rect_grams", "shared rectangle Gram matrices")
    wrap(lf._Builder, "split_nodes", "split_nodes")
    wrap(lf.ForestMaps, "__init__", "maps")
    wrap(lf._Builder, "__init__", "builder set-up")
    wrap(lf.DiscriminativeForest, "_fit_oob", "out-of-bag outputs")
    wrap(rf.ForestRuntime, "predict_proba", "test predictions")
    y_idx = np.searchsorted(np.unique(labels), labels)
    splits = make_splits(labels, folds=10, repeats=1, seed=0)
    decide = forest_decider(forest_settings(None, 0))
    t0 = time.process_time()
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            decide(np.ascontiguousarray(fm[:, view].reshape(fm.shape[0], -1)), labels, y_idx, 2, splits)
    finally:
        for owner, name, f in saved:
            setattr(owner, name, f)
    total = time.process_time() - t0
    svms, rm = spent["node SVMs"], spent["region sums"]
    rows = [("node SVMs (compiled: Gram centring, SMO, decisions)", svms),
            ("rectangle sums of the chosen patches", rm),
            ("split_nodes' numpy (node arrays, gains, Platt, routing)", spent["split_nodes"] - svms - rm),
            ("the view's rectangle Gram matrices (once for the 10 forests)", spent["shared rectangle Gram matrices"]),
            ("the view's integral maps and centred cells (once)", spent["maps"] - spent["shared rectangle Gram matrices"]),
            ("builder set-up", spent["builder set-up"]),
            ("out-of-bag outputs", spent["out-of-bag outputs"]),
            ("test predictions", spent["test predictions"])]
    rows.append(("the rest (levels' bookkeeping, arrays)", total - sum(v for _, v in rows)))
    print(f"\n6. CPU time of the 10 outer forests of view {view} (100 trees, 36 training trials each): "
          f"{total:.2f} s, {total / 10:.3f} s per forest")
    for name, v in rows:
        print(f"   {name:62s} {v / 10:6.3f} s  {100 * v / total:5.1f} %")


def big_forest(m: int, trees: int) -> None:
    """One forest on m synthetic trials of 1280 x 7 x 7 maps: peak memory and time."""
    import resource

    from viewsel_ros.learn.forest import gram_bytes

    r = np.random.default_rng(0)
    y = np.asarray(["fail", "ok"])[np.arange(m) % 2]
    r.shuffle(y)
    X = r.random((m, 1280, 7, 7), dtype=np.float32)
    X[y == "ok", :4, 2:4, 4:6] += 0.3
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    t0, c0 = time.perf_counter(), time.process_time()
    f = DiscriminativeForest(n_estimators=trees, random_state=0, oob_score=True).fit(X, y)
    print(f"forest on {m} trials (the shared Gram matrices would need {gram_bytes(m, 7) / 2**30:.1f} GiB): {trees} trees, "
          f"{f.n_splits_} splits, depth {f.depth_}; wall {time.perf_counter() - t0:.0f} s, CPU {time.process_time() - c0:.0f} s; "
          f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20:.2f} GiB (maps {X.nbytes / 2**30:.2f} GiB, "
          f"before the fit {rss0:.2f} GiB); out-of-bag accuracy {f.oob_score_:.3f}")


def time_commands(trees: int, workdir: Path) -> None:
    """Issue 13's goal: `viewsel evaluate --detector forest` and `viewsel train --detector forest` with
    their defaults (10 x 10 nested, 100 trees) on bags/insertion_40, each in its own process: wall, CPU
    (user + sys of the process and its threads), the load around it, and the report's figures."""
    import json
    import resource
    import subprocess
    import sys

    exe = str(Path(sys.executable).with_name("viewsel"))
    workdir.mkdir(parents=True, exist_ok=True)
    common = [str(BAG), "--views", str(VIEWS_FILE), "--detector", "forest", "--trees", str(trees)]
    for verb, extra in (("evaluate", ["--report", str(workdir / "evaluate.json")]),
                        ("train", ["--out", str(workdir / "model")])):
        load0 = os.getloadavg()[0]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run([exe, verb, *common, *extra], capture_output=True, text=True)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if proc.returncode != 0:
            raise SystemExit(f"viewsel {verb} failed:\n{proc.stderr[-2000:]}")
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        print(f"viewsel {verb} --detector forest ({trees} trees, 10 x 10 nested): wall {wall:.0f} s = {wall / 60:.1f} min "
              f"(goal < 5 min), CPU {cpu:.0f} s ({cpu / wall:.2f} cores), 1-min load {load0:.1f} before, "
              f"{os.getloadavg()[0]:.1f} after")
    rep = json.loads((workdir / "evaluate.json").read_text())
    d = rep["detectors"]["forest"]
    act = rep["active"]["forest"]
    print(f"   evaluate's figures (10 repeats x 10 folds, paired splits): mean view {100 * d['mean_view_accuracy']:.1f} %, "
          f"best view {d['best_view']} {100 * d['best_view_accuracy']:.1f} %, static (nested) "
          f"{100 * d['static']['accuracy']:.1f} %, active (nested) {100 * act['accuracy']:.1f} %; report {workdir / 'evaluate.json'}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--views", type=int, default=20, help="views in the measured full evaluation (<= 20)")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/viewsel_forest_bench.npz"),
                    help="where to keep the images' maps between runs")
    ap.add_argument("--align", action="store_true", help="also evaluate the forest on aligned images")
    ap.add_argument("--skip-parallel", action="store_true")
    ap.add_argument("--repeats", type=int, default=1, help="repeats of 10-fold CV in the full evaluation (item 2)")
    ap.add_argument("--profile", action="store_true", help="also print where a forest fit's time goes (item 6)")
    ap.add_argument("--figure", type=Path, default=None,
                    help="write heat-map overlays of the best view (a success and a failure trial) to this PNG")
    ap.add_argument("--big", type=int, default=0, metavar="M", help="only fit one forest on M synthetic trials")
    ap.add_argument("--big-trees", type=int, default=4)
    ap.add_argument("--commands", type=Path, default=None, metavar="DIR",
                    help="only time `viewsel evaluate` and `viewsel train` --detector forest with their defaults "
                         "(10 x 10 nested) on bags/insertion_40, writing into DIR (issue 13)")
    ap.add_argument("--trees", type=int, default=100, help="trees with --commands (default 100, the paper's)")
    args = ap.parse_args()
    if args.commands is not None:
        time_commands(args.trees, args.commands)
        return
    if args.big:
        big_forest(args.big, args.big_trees)
        return

    from viewsel_ros.vision.backbone import Backbone

    backbone = Backbone(threads=2)
    t0 = time.perf_counter()
    images, labels, views = load_images()
    counts = ", ".join(f"{c}: {k}" for c, k in zip(*np.unique(labels, return_counts=True)))
    print(f"data: {BAG.name}, {images.shape[0]} trials x {len(views)} views of {images.shape[3]}x{images.shape[2]}, "
          f"classes {counts} (read in {time.perf_counter() - t0:.1f} s)")
    if args.cache.exists():
        with np.load(args.cache, allow_pickle=False) as z:
            fm, hg, hog_s = z["fmap"], z["hog"], float(z["hog_s"])
    else:
        t0 = time.perf_counter()
        fm = fmaps_of(backbone, images)
        print(f"backbone maps: {1000 * (time.perf_counter() - t0) / (fm.shape[0] * fm.shape[1]):.1f} ms per image")
        hg, hog_s = hog_maps(backbone, images)
        np.savez(args.cache, fmap=fm, hog=hg, hog_s=np.array(hog_s))
    m, n = fm.shape[:2]
    splits = make_splits(labels, folds=10, repeats=1, seed=0)
    if args.profile:
        profile_fits(fm, labels, 14 if n > 14 else 0)

    # 1. time per tree on one training part of every view (BLAS on one thread, as in the CV loop)
    tr = splits[0][0]
    per_tree = []
    with threadpool_limits(limits=1, user_api="blas"):
        DiscriminativeForest(n_estimators=5).fit(fm[tr, 0], labels[tr])  # warm-up
        splits_n, depth = [], []
        for v in range(n):
            t0 = time.perf_counter()
            f = DiscriminativeForest(n_estimators=100, random_state=0).fit(fm[tr, v], labels[tr])
            per_tree.append((time.perf_counter() - t0) / 100)
            splits_n.append(f.n_splits_)
            depth.append(f.depth_)
    pt = np.asarray(per_tree) * 1000
    x1 = fm[splits[0][1][:1], 0]
    t0 = time.perf_counter()
    for _ in range(20):
        f.predict_proba(x1)
    t_pred = (time.perf_counter() - t0) / 20
    t0 = time.perf_counter()
    for _ in range(20):
        f.heatmap(x1[0])
    t_heat = (time.perf_counter() - t0) / 20
    size = sum(np.asarray(a).nbytes for a in f.to_arrays().values())
    print(f"\n1. per tree (100-tree forests, {tr.size} training images, 1280 x 7 x 7 maps, 25 patches per node, "
          f"3 node folds): mean {pt.mean():.1f} ms, min {pt.min():.1f}, max {pt.max():.1f} ms over {n} views "
          f"(goal <= 30 ms); splits per forest {np.mean(splits_n):.0f}, deepest path {max(depth)} splits")
    print(f"   run time (numpy only), one image: predict_proba {1000 * t_pred:.1f} ms, heat map "
          f"{1000 * t_heat:.1f} ms; stored arrays {size / 2**20:.2f} MB per view")

    # 2. the full evaluation through the package's protocol (what `viewsel evaluate --detector forest`
    #    runs): per-view 10-fold CV, the nested static selection (out-of-bag view choice inside each
    #    outer training part, no extra fits) and the nested active selection (the SVM IOV on pooled
    #    features with forest OCVs, from the same outer forests, plus the forests on all trials)
    nv = min(args.views, n)
    X = fm[:, :nv].reshape(m, nv, -1)
    pooled = np.ascontiguousarray(fm[:, :nv].mean(axis=(3, 4)))
    vnames = views[:nv]
    R = int(args.repeats)
    full_splits = make_splits(labels, folds=10, repeats=R, seed=0)
    t0 = time.perf_counter()
    st = evaluate_static(X, labels, vnames, full_splits, detector="forest", seed=0)
    t_static = time.perf_counter() - t0
    act = evaluate_active(X, labels, vnames, full_splits, detector="forest", X_iov=pooled, static_result=st,
                          static_outputs=st["_outputs"], seed=0)
    dt = time.perf_counter() - t0
    acc = np.array([st["per_view"][v]["accuracy"] for v in vnames])
    trees = (nv * len(full_splits) + nv) * 100
    proj = dt * 20 / nv
    print(f"\n2. full evaluation through evaluate_static + evaluate_active: {nv} views x {m} trials, "
          f"10-fold CV ({R} repeat(s) of 10 folds), 100 trees: {trees} trees ({nv} x {len(full_splits)} folds + {nv} on all trials) in "
          f"{dt:.1f} s (per-view CV and nested static {t_static:.1f} s, nested active {dt - t_static:.1f} s); "
          f"{'measured' if nv == 20 else 'projected to 20 views'}: {proj:.0f} s = {proj / 60:.1f} min (goal < 10 min)")
    print(f"   forest 10-fold accuracy per view: {' '.join(f'{a:.2f}' for a in acc)}")
    print(f"   mean over views {acc.mean():.3f}, best {st['best_view']} {acc.max():.3f}; static (nested, out-of-bag "
          f"choice) {st['static']['accuracy']:.3f}; active (nested) {act['accuracy']:.3f}; oracle "
          f"{act['oracle_accuracy']:.3f} ({R} repeat(s)" + ("; one repeat: +-5 points)" if R < 10 else ")"))
    if nv == 20 and n == 20 and R == 1:
        print("   (a 10 x 10 repeated CV, as the paper's Table II, grows 10x as many outer forests: "
              f"about {10 * proj / 60:.0f} min)")

    if args.figure is not None:
        from viewsel_ros.vision.overlay import backbone_box, overlay, write_png

        best = int(np.argmax(acc))
        full = DiscriminativeForest(random_state=0).fit(fm[:, best], labels)
        tiles = []
        for cls in np.unique(labels):
            i = int(np.flatnonzero(labels == cls)[0])
            img = images[i, best]
            box = backbone_box(backbone, *img.shape[:2])
            tiles += [img, overlay(img, full.heatmap(fm[i, best]), box=box)]
        write_png(args.figure, np.concatenate(tiles, axis=1))
        print(f"   heat maps of {views[best]} (forest on all 40 trials; per class: image, overlay) -> {args.figure}")

    # 3. parallelism on 2 cores
    if not args.skip_parallel:
        sub = fm[:, :4]
        acc1, t1 = cv_forest(sub, labels, splits, n_jobs=1)
        acc2, t2 = cv_forest(sub, labels, splits, n_jobs=2)
        from joblib import Parallel, delayed

        t0 = time.perf_counter()
        halves = Parallel(n_jobs=2, backend="loky")(delayed(_half)((sub[:, i:i + 2], labels, splits)) for i in (0, 2))
        tp = time.perf_counter() - t0
        accp = np.concatenate([h[0] for h in halves])
        assert np.array_equal(acc1, acc2) and np.array_equal(acc1, accp), "parallel runs must give the same result"
        print(f"\n3. 4 views x 10 folds: serial {t1:.1f} s, 2 threads (n_jobs=2) {t2:.1f} s, "
              f"2 joblib processes {tp:.1f} s (incl. worker start-up); identical predictions")

    # 4. patch features: fmap region means vs HOG maps, same forest, same splits
    acc_h, dt_h = cv_forest(hg, labels, splits)
    acc_f = acc if nv == 20 else cv_forest(fm, labels, splits)[0]
    from viewsel_ros.learn.smo import oof_decisions
    from viewsel_ros.runtime.linear import decisions_to_index

    pooled = fm.mean(axis=(3, 4))
    svm = []
    for v in range(n):
        y_idx = np.searchsorted(np.unique(labels), labels)
        dec = oof_decisions(pooled[:, v].astype(np.float64), y_idx, 2, splits)
        pred = np.empty(m, dtype=int)
        for (_, te), d in zip(splits, dec):
            pred[te] = decisions_to_index(d)
        svm.append((pred == y_idx).mean())
    svm = np.asarray(svm)
    print("\n4. patch features, 20 views, the same 10 folds (accuracy: mean over views / best view):")
    print(f"   forest on fmap region means (1280-d per patch): {acc_f.mean():.3f} / {acc_f.max():.3f}; "
          f"features: 0 ms extra per image (the backbone's map, {1280 * 49 * 4 // 1024} kB)")
    print(f"   forest on HOG cell maps (36-d per cell):        {acc_h.mean():.3f} / {acc_h.max():.3f}; "
          f"features: {1000 * hog_s:.1f} ms per image extra; CV {dt_h:.0f} s")
    print(f"   (SVM on pooled fmap, the baseline detector:    {svm.mean():.3f} / {svm.max():.3f})")
    better = int((acc_f > acc_h).sum()), int((acc_f < acc_h).sum())
    print(f"   fmap better on {better[0]} views, HOG better on {better[1]}, equal on {n - sum(better)}")

    # 5. alignment
    if args.align:
        from viewsel_ros.vision.alignment import fit_alignment

        t0 = time.perf_counter()
        aligned = []
        fails: dict[str, int] = {}
        crops = []
        for v in range(n):
            res = fit_alignment(list(images[:, v]))
            for r in res.failed:
                kind = ("correlation below min_correlation" if "min_correlation" in r.reason else
                        "shift exceeds max_shift" if "max_shift" in r.reason else r.reason.split(":")[0])
                fails[kind] = fails.get(kind, 0) + 1
            crops.append(res.model.crop)
            aligned.append(res.aligned)
        ta = (time.perf_counter() - t0) / (m * n)
        fa = np.empty_like(fm)
        for v in range(n):
            batch = np.stack([backbone.preprocess(im) for im in aligned[v]])
            fa[:, v] = backbone.run(batch)["fmap"]
        acc_a, _ = cv_forest(fa, labels, splits)
        area = np.mean([w * h for _, _, w, h in crops]) / (images.shape[2] * images.shape[3])
        print(f"\n5. alignment (ECC translation, medoid reference): {1000 * ta:.0f} ms per image, "
              f"{sum(fails.values())} of {m * n} images failed ({', '.join(f'{k}: {c}' for k, c in fails.items())}); "
              f"the common area keeps {100 * area:.0f} % of the image on average")
        print(f"   forest on aligned images: {acc_a.mean():.3f} / {acc_a.max():.3f} "
              f"(raw: {acc_f.mean():.3f} / {acc_f.max():.3f})")


if __name__ == "__main__":
    main()
