"""One rule, one place: the live verifier takes the views, stops and decides exactly as the
evaluation scored it; the one Platt fit agrees with an independent logistic regression.

The first test trains a real bundle (`viewsel train`, the real ONNX backbone) on a drawn two-sided
scene, then runs held-out trials through (a) the verifier's own coroutine
(:func:`viewsel_ros.runtime.verify.verify`, what the node awaits, with stored images as its
cameras) and (b) the evaluation's scored path (:func:`viewsel_ros.evaluate.active.fallback_outcomes`,
what the nested CV scores per outer fold), fed the same features, and requires the same views in
the same order, the same stopping point and the same verdict for every trial — without and with the
success gate of a bounded miss rate (then also the same uncertain trials and their answers).
"""

from __future__ import annotations

import asyncio
import warnings
from pathlib import Path

import numpy as np
import pytest
from sklearn.linear_model import LogisticRegression

from viewsel_ros.bundle import load_model
from viewsel_ros.cli.main import main as cli_main
from viewsel_ros.errors import BundleError
from viewsel_ros.evaluate.active import fallback_outcomes
from viewsel_ros.io.bags import TrialReader
from viewsel_ros.learn.active import ActiveSelector
from viewsel_ros.learn.smo import platt
from viewsel_ros.learn.svm import SVMDetector
from viewsel_ros.runtime.linear import decisions_to_index
from viewsel_ros.runtime.model import VerifierModel
from viewsel_ros.runtime.fallback import fallback_predict
from viewsel_ros.runtime.verify import ERROR, OK, WARN, verify
from viewsel_ros.sim.drawn.two_sided import write_two_sided_bag


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    base = tmp_path_factory.mktemp("one_rule")
    config, _ = write_two_sided_bag(base / "train", trials=40, seed=0)
    config.save(base / "views.yaml")
    write_two_sided_bag(base / "held_out", trials=24, seed=7)
    assert cli_main(["train", str(base / "train"), "--views", str(base / "views.yaml"), "--out", str(base / "model"),
                     "--folds", "3", "--repeats", "1", "--cache", str(base / "cache")]) == 0
    model = load_model(base / "model")
    trials = list(TrialReader([base / "held_out"], config))
    assert len(trials) == 24
    return model, trials


def evaluation_inputs(model: VerifierModel, trials: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The held-out trials as the evaluation sees them: IOV features (T, D), every view's
    calibrated probabilities (T, n, k) and decided class (T, n), from the bundle's detectors."""
    b = model.bundle
    dets = [SVMDetector.from_arrays(b.detectors[v]) for v in model.views]
    x_iov = np.stack([model.features(model.iov, t.images[model.iov], kind=model.iov_kind) for t in trials])
    feats = [[model.features(v, t.images[v]) for v in model.views] for t in trials]
    proba = np.stack([[d.predict_proba(f[None])[0] for d, f in zip(dets, row)] for row in feats])
    pred = np.stack([[int(decisions_to_index(d.decision_function(f[None]))[0]) for d, f in zip(dets, row)]
                     for row in feats])
    return x_iov, proba, pred


def test_live_verification_makes_the_decisions_the_evaluation_scored(trained) -> None:
    model, trials = trained
    assert model.iov is not None, "the bundle stores an active selector"
    n = len(model.views)
    selector = ActiveSelector.from_arrays(model.bundle.active)
    x_iov, proba, pred = evaluation_inputs(model, trials)
    classes = [str(c) for c in model.bundle.classes]
    # a threshold inside the spread of first-view confidences, so that some trials stop after one
    # view and others fall back: the same threshold goes to both paths
    first = np.take_along_axis(proba.max(axis=2), selector.rank(x_iov)[:, :1], axis=1)[:, 0]
    threshold = float(np.median(first))
    for budget in (1, 2, n):
        selector.thresholds_[budget - 1] = threshold if budget > 1 else 0.0
        scored = fallback_outcomes(selector, x_iov, proba, pred, [budget])
        used_counts = set()
        for t, trial in enumerate(trials):
            async def acquire(view: str, images=trial.images) -> np.ndarray:
                return images[view]

            # the novelty gate (which by construction distrusts ~1/(n+1) of normal images) is not part of
            # the fallback rule the evaluation scores: it is off here and tested in test_novelty.py
            live = asyncio.run(verify(model, acquire, trial=trial.trial_id, mode="active", max_views=budget,
                                      fallback_threshold=selector.thresholds_[budget - 1], check_novelty=False))
            k = int(scored.n_used[0, t])
            want_views = [model.views[i] for i in scored.views[0][t, :k]]
            assert live.views_used == want_views, (budget, trial.trial_id)
            assert live.ranking == [model.views[i] for i in scored.rank[t]]
            assert live.outcome == classes[int(scored.pred[0, t])], (budget, trial.trial_id)
            assert live.iov == model.iov
            used_counts.add(k)
        if budget > 1:
            assert len(used_counts) > 1, f"budget {budget}: every trial stopped after {used_counts} views"


def test_live_verification_with_the_success_gate_makes_the_decisions_the_evaluation_scored(trained) -> None:
    """The same with a success threshold λ (the miss-rate gate): the same views, the same stop, the
    same uncertain trials, and the verdict each ``on_uncertain`` gives them."""
    model, trials = trained
    n = len(model.views)
    selector = ActiveSelector.from_arrays(model.bundle.active)
    x_iov, proba, pred = evaluation_inputs(model, trials)
    classes = [str(c) for c in model.bundle.classes]
    s = classes.index(model.success_class)
    rank = selector.rank(x_iov)
    rows = np.arange(len(trials))
    first_pred = pred[rows, rank[:, 0]]
    first_conf = proba[rows, rank[:, 0], first_pred]
    threshold = float(np.median(first_conf))
    # λ inside the spread of the successes' first confidences that reach the fallback threshold:
    # some pass the gate, the others fall back (or end uncertain) where they would have stopped
    lam = float(np.median(first_conf[(first_pred == s) & (first_conf >= threshold)]))
    exercised = {"uncertain": 0, "more views": 0}
    for budget in (1, 2, n):
        thr = threshold if budget > 1 else 0.0
        selector.thresholds_[budget - 1] = thr
        scored = fallback_outcomes(selector, x_iov, proba, pred, [budget], success=s, success_thresholds={budget: lam})
        plain = fallback_outcomes(selector, x_iov, proba, pred, [budget])
        fused = fallback_predict(scored.rank, proba, thr, budget, preds_per_view=pred, fusion=selector.fusion,
                                 success=s, success_threshold=lam)
        for t, trial in enumerate(trials):
            async def acquire(view: str, images=trial.images) -> np.ndarray:
                return images[view]

            k = int(scored.n_used[0, t])
            for how in ("abstain", "failure"):
                live = asyncio.run(verify(model, acquire, trial=trial.trial_id, mode="active", max_views=budget,
                                          fallback_threshold=thr, success_threshold=lam, on_uncertain=how,
                                          check_novelty=False))  # the novelty gate: test_novelty.py
                assert live.views_used == [model.views[i] for i in scored.views[0][t, :k]], (budget, t)
                assert live.ranking == [model.views[i] for i in scored.rank[t]]
                np.testing.assert_allclose([live.probabilities[c] for c in classes], fused.proba[t], atol=1e-9)
                if scored.uncertain[0, t]:
                    assert live.decided_by == "on_uncertain", (budget, t)
                    if how == "abstain":
                        assert live.level == WARN and live.outcome == classes[s]
                    else:
                        other = max((c for c in range(len(classes)) if c != s), key=lambda c: fused.proba[t, c])
                        assert live.level == ERROR and live.outcome == classes[other]
                else:
                    assert live.decided_by != "on_uncertain"
                    assert live.outcome == classes[int(scored.pred[0, t])], (budget, t)
                    assert live.level == (OK if int(scored.pred[0, t]) == s else ERROR)
        exercised["uncertain"] += int(scored.uncertain.sum())
        exercised["more views"] += int((scored.n_used > plain.n_used).sum())
    assert exercised["uncertain"] and exercised["more views"], f"the gate changed nothing: {exercised}"


def test_verifier_model_wants_a_loaded_bundle(trained, tmp_path: Path) -> None:
    with pytest.raises(BundleError, match=r"takes a loaded bundle, not the path .*load_model\(path\)"):
        VerifierModel(tmp_path)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- the one Platt fit
def reference_platt(f: np.ndarray, pos: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """Platt's fit computed independently: an unpenalised logistic regression of his smoothed
    targets t on the margins, the soft targets written as a weighted pair of hard ones per sample
    (label 1 with weight w t, label 0 with weight w (1 - t)). Returns the fitted P(pos | f)."""
    w = np.ones_like(f) if w is None else w
    n1, n0 = (w * pos).sum(), (w * ~pos).sum()
    t = np.where(pos, (n1 + 1) / (n1 + 2), 1 / (n0 + 2))
    X = np.concatenate([f, f])[:, None]
    y = np.concatenate([np.ones(f.size), np.zeros(f.size)])
    sw = np.concatenate([w * t, w * (1 - t)])
    with warnings.catch_warnings():  # penalty=None: deprecated spelling in scikit-learn >= 1.8, the only one in 1.4
        warnings.simplefilter("ignore", FutureWarning)
        lr = LogisticRegression(penalty=None, tol=1e-10, max_iter=10_000).fit(X, y, sample_weight=sw)
    return lr.predict_proba(f[:, None])[:, 1]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_platt_equals_an_independent_logistic_regression(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m = int(rng.integers(12, 60))
    pos = rng.random(m) < 0.4
    f = rng.normal(0, 1, m) + 1.5 * pos * rng.uniform(0.3, 1.5)   # informative margins, some overlap
    a, b = platt(f, pos)
    p = 1 / (1 + np.exp(-(a * f + b)))
    np.testing.assert_allclose(p, reference_platt(f, pos), atol=1e-3)
    assert a > 0


def test_batched_weighted_platt_equals_the_reference_problem_by_problem() -> None:
    rng = np.random.default_rng(5)
    P, m = 6, 30
    f = rng.normal(0, 1, (P, m))
    pos = rng.random((P, m)) < 0.5
    f += 1.2 * pos
    w = rng.uniform(0.2, 2.0, (P, m))
    w[:, -5:] = 0.0  # padding, as the forest's nodes use it
    a, b = platt(f, pos, w)
    for i in range(P):
        keep = w[i] > 0
        p = 1 / (1 + np.exp(-(a[i] * f[i, keep] + b[i])))
        np.testing.assert_allclose(p, reference_platt(f[i, keep], pos[i, keep], w[i, keep]), atol=1e-3)


def test_platt_keeps_the_slope_non_negative() -> None:
    """Margins that point the wrong way give a flat sigmoid at the smoothed base rate."""
    f = np.array([-2.0, -1.5, -1.0, 1.0, 1.5, 2.0])
    pos = f < 0  # larger margin, less often positive
    a, b = platt(f, pos)
    t = np.where(pos, 4 / 5, 1 / 5)
    assert a == 0.0 and b == pytest.approx(np.log(t.mean() / (1 - t.mean())))
