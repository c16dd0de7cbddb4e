"""The demo's live part with a forest bundle: the MuJoCo sim_rig node and the verifier node over real
DDS (in process, private context), heat maps arriving on the verifier's `heatmap` topic saved per trial."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from viewsel_ros.bundle import Bundle
from viewsel_ros.cli.main import main
from viewsel_ros.cli.demo import run_live
from viewsel_ros.sim.generate import generate
from viewsel_ros.training import LoadOptions, load_dataset, train


#: live trials scored against the bundle's own nested CV figure (~0.2 s each)
LIVE_TRIALS = 80


@pytest.fixture(scope="module")
def forest_model(gl, tmp_path_factory):
    """A static forest bundle from 40 generated insertion trials (seed 3) of the close ring and the
    generic view, 5-fold nested CV."""
    from viewsel_ros.sim.scenes import make_scene

    base = tmp_path_factory.mktemp("demo_forest")
    with make_scene("insertion") as scene:
        views = [v for v in scene.views if v.ring == "close" or v.generic]
    gen = generate("insertion", 40, base / "bag", seed=3, scene_options={"views": views})
    loaded = load_dataset(LoadOptions(bags=[base / "bag"], views=gen.views_file, kinds=("pooled", "fmap"),
                                      cache_dir=base / "cache"))
    path, _ = train(loaded, base / "model", folds=5, repeats=1, detector="forest", active=False,
                    forest_params={"n_estimators": 20})
    return path


def test_live_forest_verdicts_come_with_their_heat_maps(forest_model, tmp_path):
    from rigs import chance_passes, fewest_right, nested_accuracy

    rows = run_live(forest_model, live_trials=LIVE_TRIALS, seed=7, heatmap_dir=tmp_path / "heat")
    assert len(rows) == LIVE_TRIALS
    b = Bundle.load(forest_model)
    assert b.selection["mode"] == "static"  # trained without active selection: the verifier runs static
    for r in rows:
        assert r.verdict in b.classes and r.ocv in b.views.names
        assert r.heatmap == str(tmp_path / "heat" / f"{r.trial}_{r.ocv}.png")
        img = cv2.imread(r.heatmap)
        assert img is not None and img.shape == (240, 320, 3)  # the sim rig's images, no roi, no alignment
        assert np.unique(img.reshape(-1, 3), axis=0).shape[0] > 100
    assert sorted(p.name for p in (tmp_path / "heat").iterdir()) == sorted(f"{r.trial}_{r.ocv}.png" for r in rows)
    # How many must be right: the live trials are new draws (seed 7) of the generator the bundle was trained
    # on, so each is right with the bundle's nested CV accuracy p of static selection (manifest training
    # summary), and the number right of n live trials is ~ Binomial(n, p). fewest_right requires the largest
    # k with P(Binomial(n, p) < k) <= 1e-3 (p with half a trial added to each side, see rigs.fewest_right):
    # with this fixture p = 0.825 of 40 trials -> p' = 0.817 and n = 80 give k = 54 (67.5 %), where a coin
    # flip would get 40 +- 4.5.
    right = sum(r.verdict == r.truth for r in rows)
    p, trials = nested_accuracy(b, "static")
    need = fewest_right(len(rows), p, trials)
    assert chance_passes(len(rows), need) < 0.01, f"nested accuracy {p:.3f}: a bound of {need} means nothing"
    assert right >= need, (f"{right}/{len(rows)} live verdicts right; nested CV {p:.3f} on {trials} trials "
                           f"makes fewer than {need} a 1e-3 event")


def test_demo_refuses_bad_repeats(capsys):
    assert main(["demo", "--repeats", "0"]) == 2
    assert "--repeats: must be >= 1" in capsys.readouterr().err


def test_forest_cv_names_the_fold_whose_training_part_is_too_small():
    from viewsel_ros.errors import DataError
    from viewsel_ros.evaluate.static import evaluate_static

    rng = np.random.default_rng(0)
    X = rng.random((5, 2, 4 * 49)).astype(np.float32)
    y = np.array(["a", "a", "a", "b", "b"])
    splits = [(np.array([0, 1, 3]), np.array([2, 4])), (np.array([2, 4]), np.array([0, 1, 3]))]
    with pytest.raises(DataError) as err:
        evaluate_static(X, y, ["v0", "v1"], splits, detector="forest", params={"n_estimators": 2}, n_jobs=1)
    msg = str(err.value)
    assert "the training part of fold 0 holds 1 trial(s) of class 'b'" in msg and "fewer --folds" in msg
