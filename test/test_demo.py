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


@pytest.fixture(scope="module")
def forest_model(gl, tmp_path_factory):
    base = tmp_path_factory.mktemp("demo_forest")
    gen = generate("insertion", 12, base / "bag", seed=3)
    loaded = load_dataset(LoadOptions(bags=[base / "bag"], views=gen.views_file, kinds=("pooled", "fmap"),
                                      cache_dir=base / "cache"))
    path, _ = train(loaded, base / "model", folds=2, repeats=1, detector="forest", active=False,
                    forest_params={"n_estimators": 3})
    return path


def test_live_forest_verdicts_come_with_their_heat_maps(forest_model, tmp_path):
    rows = run_live(forest_model, live_trials=2, seed=7, heatmap_dir=tmp_path / "heat")
    assert len(rows) == 2
    b = Bundle.load(forest_model)
    for r in rows:
        assert r.verdict in b.classes and r.ocv in b.views.names
        assert r.heatmap == str(tmp_path / "heat" / f"{r.trial}_{r.ocv}.png")
        img = cv2.imread(r.heatmap)
        assert img is not None and img.shape == (240, 320, 3)  # the sim rig's images, no roi, no alignment
        assert np.unique(img.reshape(-1, 3), axis=0).shape[0] > 100
    assert sorted(p.name for p in (tmp_path / "heat").iterdir()) == sorted(f"{r.trial}_{r.ocv}.png" for r in rows)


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
