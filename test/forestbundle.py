"""A real forest model bundle for tests: drawn-rig bag → real backbone maps → fitted forests → Bundle.

Built without ``viewsel train`` (whose own tests cover that path), so the runtime side (verifier,
heat-map command) is tested against a bundle whose every number came from a real fit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from viewsel_ros.bundle import Bundle
from viewsel_ros.learn.forest import DiscriminativeForest
from viewsel_ros.sim.drawn.rig import default_views, write_drawn_bag
from viewsel_ros.training import LoadOptions, load_dataset


def make_forest_bundle(base: Path, *, trials: int = 16, n_estimators: int = 8, seed: int = 5,
                       align: dict | None = None) -> dict:
    """Write a drawn-rig bag (4 views) and a static forest bundle trained on it.

    Args:
        base: an empty directory.
        trials: trials in the bag (balanced).
        n_estimators: trees per view (small: a test needs the path, not the accuracy).
        seed: seed of the rig and the forests.
        align: {view: ViewAlignment arrays} to store in the bundle (None: no alignment).

    Returns:
        {"bundle": bundle dir, "bag": bag dir, "views": views file, "config": ViewsConfig,
         "loaded": the Loaded data set (fmap + pooled), "states": per-trial drawn states}
    """
    base = Path(base)
    views = default_views(n_rings=1, per_ring=3, generic=True)
    config, states = write_drawn_bag(base / "bag", trials=trials, seed=seed, views=views)
    config.save(base / "views.yaml")
    loaded = load_dataset(LoadOptions(bags=[base / "bag"], views=base / "views.yaml", kinds=("fmap", "pooled"),
                                      cache_dir=base / "cache"))
    ds = loaded.dataset
    X = ds.X("fmap")
    detectors, scores = {}, {}
    for j, view in enumerate(ds.views):
        forest = DiscriminativeForest(n_estimators=n_estimators, oob_score=True, random_state=seed + j)
        forest.fit(X[:, j], ds.labels)
        detectors[view] = forest.to_arrays()
        scores[view] = float(forest.oob_score_)
    ranking = sorted(ds.views, key=lambda v: (-scores[v], ds.views.index(v)))
    spec = loaded.backbone.spec
    bundle = Bundle(
        views=loaded.config, classes=ds.classes,
        backbone={"name": spec.name, "sha256": loaded.backbone.sha256, "input_size": spec.input_size,
                  "resize_short": spec.resize_short, "scale": spec.scale, "offset": spec.offset},
        feature_kind="fmap",
        detector={"type": "forest", "params": {"n_estimators": n_estimators, "random_state": seed}},
        detectors=detectors,
        selection={"mode": "static", "ranking": ranking, "best_view": ranking[0], "scores": scores},
        training={"trials": ds.n_trials, "class_counts": ds.class_counts(), "fingerprint": ds.fingerprint},
        alignments=dict(align or {}),
    )
    path = bundle.save(base / "forest_model")
    return {"bundle": path, "bag": base / "bag", "views": base / "views.yaml", "config": loaded.config,
            "loaded": loaded, "states": states, "labels": np.asarray(ds.labels)}
