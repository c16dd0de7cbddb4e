"""Does the confidence mean what it says? Calibration of held-out verdicts, measured independently.

The held-out tests train a real bundle (`viewsel train`, the real ONNX backbone) on a drawn
two-sided scene (60 trials), draw a second bag of N_HELD trials from another seed, and run every
held-out trial through the bundle: the static view's detector (:meth:`VerifierModel.classify`, the
Platt-calibrated probability of the class its margin decides) and the verifier's own coroutine
(:func:`viewsel_ros.runtime.verify.verify`, in the bundle's mode: its confidence is the verdict
calibration map's). The expected calibration error is computed here, with this file's own binning
(:func:`independent_reliability`), not with :mod:`viewsel_ros.evaluate.calibration`, and compared
against a bound that a perfectly calibrated confidence passes with probability >= 1 - DELTA
(:func:`noise_bound`, derived there). A confidence forced to 0.99 on the same verdicts must fail
the same bound, so the bound can fail.

The verdict calibration map changes no decision: every held-out trial is also verified by the same
bundle without the map (its manifest entry removed: what an older bundle is), with and without a
success gate, and the verdicts must agree in everything but the reported confidence, which must be
this file's own computation of the stored map. The stored map is recomputed independently from the
out-of-fold conclusions (the one rule's batched path and a logistic regression); a tampered map is
refused in one line.

The other tests check :mod:`viewsel_ros.evaluate.calibration` against hand-computed bins, that the
report's ``calibration`` entry equals the independent computation on the nested evaluation's own
(confidence, correct) pairs (reported and raw), that the evaluation's map never reorders two
held-out verdicts of one outer fold, and that the HTML report draws it.
"""

from __future__ import annotations

import asyncio
import math
import re
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from viewsel_ros.bundle import Bundle, load_model
from viewsel_ros.cli.main import main as cli_main
from viewsel_ros.errors import BundleError, ConfigError, DataError
from viewsel_ros.evaluate.active import evaluate_active, fit_active
from viewsel_ros.evaluate.calibration import bin_index, calibration_entry, reliability
from viewsel_ros.evaluate.cv import make_splits
from viewsel_ros.evaluate.report import build_report
from viewsel_ros.evaluate.static import evaluate_static
from viewsel_ros.io.bags import TrialReader
from viewsel_ros.learn.active import ActiveSelector
from viewsel_ros.learn.verdict_calibration import VerdictCalibrator, conclusions
from viewsel_ros.runtime.fallback import fallback_path, fallback_predict
from viewsel_ros.runtime.verify import verify
from viewsel_ros.sim.drawn.two_sided import write_two_sided_bag
from viewsel_ros.training import LoadOptions, load_dataset
from viewsel_ros.viz.report import render_html
from viewsel_ros.viz.report.formatting import pct
from viewsel_ros.viz.report.reliability import BAR_COLOUR

BINS = 10
#: held-out trials: the bound below shrinks like 1/sqrt(N); 300 resolve a calibration error of ~0.14
N_HELD = 300
#: probability that a perfectly calibrated confidence fails the bound
DELTA = 0.01
#: held-out trials also verified with a success gate (with and without the map), at this raw threshold
N_GATED = 60
GATE = 0.8


# ----------------------------------------------------------------------------- the independent figures
def independent_reliability(conf: np.ndarray, ok: np.ndarray, bins: int = BINS) -> dict:
    """Reliability bins, ECE, MCE and over-confidence of (conf, ok), written without the package.

    Bin b holds b/B <= c < (b+1)/B (the last bin also c = 1). ECE = sum_b (n_b/N)|acc_b - conf_b|;
    MCE = max_b |acc_b - conf_b|; the over-confidence error OCE = sum_b (n_b/N) max(0, conf_b - acc_b)
    (the part of the ECE where the confidence promises more than it delivers).
    """
    conf = np.asarray(conf, dtype=float).ravel()
    ok = np.asarray(ok, dtype=float).ravel()
    N = conf.size
    out = {"count": [], "conf": [], "acc": [], "ece": 0.0, "mce": 0.0, "oce": 0.0}
    for b in range(bins):
        lo, hi = b / bins, (b + 1) / bins
        inside = (conf >= lo) & ((conf < hi) if b < bins - 1 else (conf <= 1.0))
        n = int(inside.sum())
        out["count"].append(n)
        if n == 0:
            out["conf"].append(None)
            out["acc"].append(None)
            continue
        c, a = float(conf[inside].mean()), float(ok[inside].mean())
        out["conf"].append(c)
        out["acc"].append(a)
        out["ece"] += n / N * abs(a - c)
        out["oce"] += n / N * max(0.0, c - a)
        out["mce"] = max(out["mce"], abs(a - c))
    return out


def noise_bound(conf: np.ndarray, bins: int = BINS, delta: float = DELTA, one_sided: bool = False) -> float:
    """An ECE (or OCE) that a perfectly calibrated confidence stays below with probability >= 1 - delta.

    Derivation. Held-out trials are independent draws (a separate bag, a fixed model), so given the
    confidences c_1..c_N the correctness flags Y_i are independent, and "calibrated" means
    P(Y_i = 1 | c_i) = c_i. In bin b let S_b = sum of its Y_i: E[S_b] = sum of its c_i = n_b conf_b and
    Var[S_b] = V_b = sum of its c_i (1 - c_i). Hence
        ECE = (1/N) sum_b |S_b - E S_b|,   E[ECE] <= (1/N) sum_b sqrt(V_b)   (Jensen),
    and for the over-confidence part, E[(E S_b - S_b)_+] = E|S_b - E S_b| / 2 (a mean-zero variable's
    positive and negative parts have equal means), so E[OCE] <= (1/2N) sum_b sqrt(V_b).
    Flipping one Y_i moves one S_b by 1, so either error moves by at most 1/N: McDiarmid's inequality
    gives P(error >= E[error] + t) <= exp(-2 N t^2), i.e. t = sqrt(ln(1/delta) / (2N)).
    (The per-bin normal approximation sqrt(2 V_b / pi) would be tighter in expectation but is no bound.)
    The bound depends on the confidences only, never on whether the verdicts were right.

    What it resolves: with N = 300 and confidences spread over 5 bins the bound is about 0.14
    (ECE) / 0.11 (OCE); a confidence forced to 0.99 on verdicts that are right 75 % of the time has an
    ECE of 0.24 and fails it; a smaller miscalibration can pass.
    """
    conf = np.asarray(conf, dtype=float).ravel()
    N = conf.size
    idx = np.minimum((conf * bins).astype(int), bins - 1)
    spread = sum(math.sqrt(float(np.sum(conf[idx == b] * (1 - conf[idx == b])))) for b in range(bins)) / N
    return (spread / 2 if one_sided else spread) + math.sqrt(math.log(1 / delta) / (2 * N))


# ----------------------------------------------------------------------------- held-out verdicts
@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    base = tmp_path_factory.mktemp("calibration")
    config, _ = write_two_sided_bag(base / "train", trials=60, seed=0)
    config.save(base / "views.yaml")
    write_two_sided_bag(base / "held_out", trials=N_HELD, seed=7)
    assert cli_main(["train", str(base / "train"), "--views", str(base / "views.yaml"), "--out", str(base / "model"),
                     "--folds", "10", "--repeats", "1", "--cache", str(base / "cache"),
                     "--novelty-quantile", "0"]) == 0  # calibration only: no novelty scorers to fit
    return base, config, load_model(base / "model")


def _without_map(trained) -> Path:
    """A copy of the trained bundle whose manifest has no ``selection.verdict_calibration``: what a
    bundle written before the map existed is (everything else identical, still valid)."""
    base = trained[0]
    out = base / "model_without_map"
    if not out.exists():
        shutil.copytree(base / "model", out)
        m = yaml.safe_load((out / "manifest.yaml").read_text())
        assert "verdict_calibration" in m["selection"]
        del m["selection"]["verdict_calibration"]
        (out / "manifest.yaml").write_text(yaml.safe_dump(m, sort_keys=False))
    return out


@pytest.fixture(scope="module")
def raw_model(trained):
    return load_model(_without_map(trained))


def _run(model, trial, **kw):
    async def acquire(view: str, images=trial.images) -> np.ndarray:
        return images[view]

    return asyncio.run(verify(model, acquire, trial=trial.trial_id, **kw))


@pytest.fixture(scope="module")
def held_out(trained, raw_model):
    """Every held-out trial's verdict: the static view's detector and the live coroutine (bundle's
    mode), by the bundle and by the same bundle without the map; with a success gate on the first
    N_GATED trials as well."""
    base, config, model = trained
    static_view = model.bundle.selection["ranking"][0]
    classes = [str(c) for c in model.bundle.classes]
    static, live, pairs, gated = [], [], [], []
    for i, trial in enumerate(TrialReader([base / "held_out"], config)):  # streamed: 300 trials x 5 views
        o = model.classify(static_view, trial.images[static_view])
        static.append((o.confidence, o.outcome == trial.label))
        v = _run(model, trial, mode=model.default_mode)
        assert v.outcome in classes, f"{trial.trial_id}: no verdict ({v.level} {v.reason})"
        live.append((v.confidence, v.outcome == trial.label, v.raw_confidence))
        pairs.append((v, _run(raw_model, trial, mode=raw_model.default_mode)))
        if i < N_GATED:
            for how in ("abstain", "failure"):
                kw = dict(mode=model.default_mode, success_threshold=GATE, on_uncertain=how)
                gated.append((_run(model, trial, **kw), _run(raw_model, trial, **kw)))
    assert len(static) == N_HELD
    return {"static": np.array(static), "live": np.array(live), "mode": model.default_mode,
            "static_view": static_view, "pairs": pairs, "gated": gated}


def test_static_confidence_is_calibrated_within_binomial_noise(held_out) -> None:
    conf, ok = held_out["static"][:, 0], held_out["static"][:, 1].astype(bool)
    assert 0.55 < ok.mean() < 0.95, "the static view must be informative but not perfect for this test to mean much"
    rel = independent_reliability(conf, ok)
    bound = noise_bound(conf)
    assert rel["ece"] <= bound, (f"static view {held_out['static_view']}: ECE {rel['ece']:.3f} > {bound:.3f} on "
                                 f"{ok.size} held-out trials (bins {rel['count']}, accuracy {rel['acc']}, "
                                 f"confidence {rel['conf']})")
    # the same verdicts with a deliberately miscalibrated confidence fail the same kind of bound
    forced = np.full_like(conf, 0.99)
    bad = independent_reliability(forced, ok)
    assert bad["ece"] > noise_bound(forced), (bad["ece"], noise_bound(forced))
    # and so does an under-confident one (every verdict said to be a coin flip)
    flat = np.full_like(conf, 0.5)
    assert independent_reliability(flat, ok)["ece"] > noise_bound(flat)


def test_no_verdict_overstates_its_confidence_beyond_noise(held_out) -> None:
    """One-sided: the verdicts a robot acts on (static view and the live coroutine in the bundle's
    mode) are never more confident than they are right, beyond binomial noise."""
    for key in ("static", "live"):
        conf, ok = held_out[key][:, 0], held_out[key][:, 1].astype(bool)
        rel = independent_reliability(conf, ok)
        bound = noise_bound(conf, one_sided=True)
        assert rel["oce"] <= bound, (f"{key} ({held_out['mode']}): over-confidence {rel['oce']:.3f} > {bound:.3f} "
                                     f"(bins {rel['count']}, accuracy {rel['acc']}, confidence {rel['conf']})")
        forced = np.full_like(conf, 0.99)
        assert independent_reliability(forced, ok)["oce"] > noise_bound(forced, one_sided=True), key


def independent_map(raw: float, a: float, b: float) -> float:
    """The stored map ``sigmoid(a logit(raw) + b)`` written here (raw clipped to [1e-9, 1 - 1e-9], as documented)."""
    p = min(max(float(raw), 1e-9), 1.0 - 1e-9)
    return 1.0 / (1.0 + math.exp(-(a * math.log(p / (1.0 - p)) + b)))


def test_live_verdicts_are_calibrated_within_binomial_noise(trained, held_out) -> None:
    """The verdicts the verifier reports (the coroutine in the bundle's active mode: the OCV's or the
    fused confidence through the verdict calibration map) meet the two-sided bound; their raw
    confidences (ECE about 0.19 here, the selection effect) did not."""
    _, _, model = trained
    assert held_out["mode"] == "active", "the two-sided scene's bundle must choose active selection"
    budget = model.max_views
    assert model.verdict_calibration is not None and model.verdict_calibration.get("active", budget) is not None
    conf, ok, raw = held_out["live"][:, 0], held_out["live"][:, 1].astype(bool), held_out["live"][:, 2]
    assert 0.55 < ok.mean() < 0.97
    rel, raw_rel = independent_reliability(conf, ok), independent_reliability(raw, ok)
    bound = noise_bound(conf)
    assert rel["ece"] <= bound, (f"live {held_out['mode']} verdicts (budget {budget}): ECE {rel['ece']:.3f} > {bound:.3f} "
                                 f"on {ok.size} held-out trials (raw ECE {raw_rel['ece']:.3f}; bins {rel['count']}, "
                                 f"accuracy {rel['acc']}, confidence {rel['conf']})")
    # the same verdicts said to be right 99 % of the time fail the same bound
    forced = np.full_like(conf, 0.99)
    assert independent_reliability(forced, ok)["ece"] > noise_bound(forced)


def test_the_map_changes_no_decision_only_the_reported_confidence(trained, held_out) -> None:
    """On every held-out trial (and with a success gate, both answers to an uncertain success) the
    bundle and the same bundle without the map take the same views, stop at the same view and give
    the same verdict, level, rule and probabilities; only the reported confidence differs: the stored
    map of the raw one (the old bundle reports the raw one)."""
    _, _, model = trained
    maps = model.bundle.selection["verdict_calibration"]
    success = model.success_class
    assert len(model.bundle.classes) == 2
    seen = {"on_uncertain": 0, "risk_threshold": 0, "moved": 0, "static": 0}
    by_raw: dict[tuple[str, int], list[tuple[float, float]]] = {}
    for mapped, plain in held_out["pairs"] + held_out["gated"]:
        for key in ("trial", "level", "outcome", "mode", "iov", "ocv", "views_used", "ranking", "decided_by",
                    "reason", "warning", "raw_confidence"):
            assert getattr(mapped, key) == getattr(plain, key), (key, mapped.trial, getattr(mapped, key),
                                                                 getattr(plain, key))
        assert mapped.probabilities == pytest.approx(plain.probabilities, abs=1e-12)
        assert plain.confidence == plain.raw_confidence  # an old bundle reports the raw confidence
        # the ranking followed: active, or static when the IOV image was not trusted (no map: raw)
        m = maps.get(mapped.mode, {}).get(str(model.max_views), {"a": 1.0, "b": 0.0})
        seen["static"] += mapped.mode == "static"
        if mapped.decided_by == "on_uncertain" and mapped.outcome != success:  # on_uncertain failure
            want = 1.0 - independent_map(mapped.probabilities[success], m["a"], m["b"])
        else:
            want = independent_map(mapped.raw_confidence, m["a"], m["b"])
            by_raw.setdefault((mapped.mode, len(mapped.views_used)), []).append((mapped.raw_confidence,
                                                                                mapped.confidence))
        assert mapped.confidence == pytest.approx(want, abs=1e-12), mapped.trial
        vals = mapped.values()
        assert vals["confidence"] == f"{mapped.confidence:.4f}" and vals["raw_confidence"] == f"{mapped.raw_confidence:.4f}"
        assert f"confidence={mapped.confidence:.3f}" in mapped.message
        seen["on_uncertain"] += mapped.decided_by == "on_uncertain"
        seen["risk_threshold"] += mapped.decided_by == "risk_threshold"
        seen["moved"] += abs(mapped.confidence - mapped.raw_confidence) > 0.02
    assert all(seen[k] for k in ("on_uncertain", "risk_threshold", "moved")), f"not every case was exercised: {seen}"
    # monotone: a larger raw confidence never reports less
    for pts in by_raw.values():
        pts.sort()
        assert all(c1 <= c2 + 1e-12 for (_, c1), (_, c2) in zip(pts, pts[1:]))


def test_a_bundle_without_the_map_reports_the_raw_confidence(raw_model, trained) -> None:
    _, _, model = trained
    assert raw_model.verdict_calibration is None
    assert raw_model.verdict_confidence(0.7123, "active", 2) == 0.7123
    # a ranking the bundle has no map for reports the raw confidence too (the static ranking)
    assert model.verdict_confidence(0.7123, "static", 1) == 0.7123
    m = model.bundle.selection["verdict_calibration"]["active"]["2"]
    assert model.verdict_confidence(0.7123, "active", 2) == pytest.approx(independent_map(0.7123, m["a"], m["b"]))
    # a budget above the number of views is the largest budget
    n = len(model.views)
    assert model.verdict_confidence(0.9, "active", n + 3) == model.verdict_confidence(0.9, "active", n)
    with pytest.raises(BundleError, match=r"verdict_confidence: mode must be one of \('active', 'static'\) .*got "
                                          r"'active\+fallback' \(fix: pass the verdict's mode\)"):
        model.verdict_confidence(0.9, "active+fallback", 2)


def reference_platt(f: np.ndarray, pos: np.ndarray) -> tuple[float, float]:
    """Platt's fit computed independently: an unpenalised logistic regression of his smoothed targets
    on f (each soft target as a weighted pair of hard labels), its slope kept >= 0. Returns (a, b)."""
    from sklearn.linear_model import LogisticRegression

    n1, n0 = pos.sum(), (~pos).sum()
    t = np.where(pos, (n1 + 1) / (n1 + 2), 1 / (n0 + 2))
    X = np.concatenate([f, f])[:, None]
    y = np.concatenate([np.ones(f.size), np.zeros(f.size)])
    with warnings.catch_warnings():  # penalty=None: deprecated spelling in scikit-learn >= 1.8, the only one in 1.4
        warnings.simplefilter("ignore", FutureWarning)
        lr = LogisticRegression(penalty=None, tol=1e-10, max_iter=10_000).fit(X, y, sample_weight=np.concatenate([t, 1 - t]))
    a, b = float(lr.coef_[0, 0]), float(lr.intercept_[0])
    if a < 0:  # the documented rule: a map never turns around; flat at the mean target instead
        a, b = 0.0, math.log(t.mean() / (1 - t.mean()))
    return a, b


def test_stored_map_is_platt_on_the_out_of_fold_conclusions(trained, evaluation) -> None:
    """Recomputed here: the selector fitted on all trials as train fits it, its out-of-fold
    conclusions along the active ranking run through the one rule's batched path
    (``fallback_predict``) at each budget's fallback threshold, and a logistic regression of "the
    verdict was right" on the logit of their confidence: the bundle's stored a, b."""
    _, _, model = trained
    ds = evaluation[0]
    sel, info = fit_active(ds.X("pooled"), ds.labels, folds=10, seed=0)
    np.testing.assert_allclose(sel.thresholds_, ActiveSelector.from_arrays(model.bundle.active).thresholds_)
    y = info["y_idx"]
    rank = sel.oof_rank()
    stored = model.bundle.selection["verdict_calibration"]
    assert set(stored) == {"active"}  # no map for the static ranking (learn/verdict_calibration.py says why)
    assert set(stored["active"]) == {str(b) for b in range(1, len(model.views) + 1)}
    for b in range(1, len(model.views) + 1):
        res = fallback_predict(rank, info["oof_proba"][0], float(sel.thresholds_[b - 1]), b,
                               preds_per_view=info["oof_pred"][0], fusion=sel.fusion)
        p = np.clip(res.confidence, 1e-9, 1 - 1e-9)
        a, bb = reference_platt(np.log(p / (1 - p)), res.pred == y)
        got = stored["active"][str(b)]
        assert got["n"] == ds.n_trials
        assert got["a"] == pytest.approx(a, abs=2e-3) and got["b"] == pytest.approx(bb, abs=2e-3), (b, got, a, bb)


@pytest.mark.parametrize("edit, needle", [
    (lambda v: v["active"]["1"].update(a=-0.5),
     "selection.verdict_calibration.active.1.a: must be a finite number >= 0 (the map is monotone), got -0.5"),
    (lambda v: v["active"]["2"].update(a=float("nan")), "selection.verdict_calibration.active.2.a: must be a finite number"),
    (lambda v: v["active"]["1"].update(b="high"), "selection.verdict_calibration.active.1.b: must be a finite number, "
                                                  "got 'high'"),
    (lambda v: v["active"]["1"].update(n=0), "selection.verdict_calibration.active.1.n: must be an integer >= 1"),
    (lambda v: v["active"]["1"].pop("b"), "selection.verdict_calibration.active.1: must be {a, b, n}, got"),
    (lambda v: v["active"].update({"9": {"a": 1.0, "b": 0.0, "n": 60}}),
     "selection.verdict_calibration.active: budget '9' is not in 1..5"),
    (lambda v: v.update(sideways={}), "selection.verdict_calibration.sideways: is not a ranking (one of ['active', "
                                      "'static'])"),
    (lambda v: v.update(active=[1, 2]), "selection.verdict_calibration.active: must map budgets to {a, b, n}, got [1, 2]"),
])
def test_tampered_verdict_calibration_is_refused_in_one_line(trained, tmp_path, edit, needle) -> None:
    bad = tmp_path / "bad"
    shutil.copytree(trained[0] / "model", bad)
    m = yaml.safe_load((bad / "manifest.yaml").read_text())
    edit(m["selection"]["verdict_calibration"])
    (bad / "manifest.yaml").write_text(yaml.safe_dump(m, sort_keys=False))
    with pytest.raises(BundleError) as err:
        Bundle.load(bad)
    text = str(err.value)
    assert needle in text and text.endswith("(fix: retrain with `viewsel train`)") and "\n" not in text, text


def test_a_manifest_entry_that_is_not_a_mapping_is_refused(trained, tmp_path) -> None:
    bad = tmp_path / "bad"
    shutil.copytree(trained[0] / "model", bad)
    m = yaml.safe_load((bad / "manifest.yaml").read_text())
    m["selection"]["verdict_calibration"] = [1, 2]
    (bad / "manifest.yaml").write_text(yaml.safe_dump(m, sort_keys=False))
    with pytest.raises(BundleError, match=r"selection\.verdict_calibration: must map rankings to \{budget: \{a, b, n\}\}, "
                                          r"got \[1, 2\] \(fix: retrain with `viewsel train`\)"):
        Bundle.load(bad)


def test_package_reliability_equals_the_independent_one_on_held_out_verdicts(held_out) -> None:
    for key in ("static", "live"):
        conf, ok = held_out[key][:, 0], held_out[key][:, 1].astype(bool)
        mine, theirs = independent_reliability(conf, ok), reliability(conf, ok)
        assert theirs["ece"] == pytest.approx(mine["ece"], abs=1e-12)
        assert theirs["mce"] == pytest.approx(mine["mce"], abs=1e-12)
        assert [b["count"] for b in theirs["bins"]] == mine["count"]


def test_bundle_keeps_the_calibration_figures(trained) -> None:
    _, _, model = trained
    cal = model.bundle.training["calibration"]
    for key in ("static", "active"):
        assert cal[key]["n"] == 60  # one repeat: every training trial held out once
        assert 0.0 <= cal[key]["ece"] <= cal[key]["mce"] <= 1.0
    assert cal["bins"] == BINS and set(cal["fallback"]) >= {"2"}
    # the reported confidences' figures, and the raw ones' beside them
    for e in (cal["static"], cal["active"], cal["fallback"]["2"]):
        assert e["raw"]["n"] == e["n"] and 0.0 <= e["raw"]["ece"] <= e["raw"]["mce"] <= 1.0
        assert e["raw"]["accuracy"] == e["accuracy"]  # the same verdicts


# ----------------------------------------------------------------------------- the report's entry
@pytest.fixture(scope="module")
def evaluation(trained):
    base, config, _ = trained
    ds = load_dataset(LoadOptions(bags=[base / "train"], views=base / "views.yaml", cache_dir=base / "cache")).dataset
    X, views = ds.X("pooled"), list(ds.views)
    splits = make_splits(ds.labels, folds=10, repeats=2, seed=0)
    static = evaluate_static(X, ds.labels, views, splits, seed=0)
    active = evaluate_active(X, ds.labels, views, splits, seed=0, static_result=static, return_predictions=True)
    report = build_report({"svm": static}, trials=ds.n_trials, classes=list(ds.classes), views=views,
                          protocol={"folds": 10, "repeats": 2, "seed": 0}, active={"svm": active})
    return ds, active, report, config, splits


def test_report_calibration_equals_the_independent_computation(evaluation) -> None:
    ds, active, report, _, _ = evaluation
    y = np.unique(ds.labels, return_inverse=True)[1]
    p = active["_predictions"]
    entry = report["calibration"]["svm"]
    assert "calibration" not in report["active"]["svm"]
    assert entry["bins"] == BINS and entry["note"]
    raw = p["raw_confidence"]
    pairs = {"static": (p["confidence"]["static"], raw["static"], p["static_pred"] == y),
             "active": (p["confidence"]["active"], raw["active"], p["active_pred"] == y)}
    for b, conf in p["confidence"]["fallback"].items():
        if b >= 2:
            pairs[f"fallback {b}"] = (conf, raw["fallback"][b], p["fallback_pred"][b] == y)
    assert set(entry["fallback"]) == {k.split()[1] for k in pairs if k.startswith("fallback")}
    for key, (conf, raw_conf, ok) in pairs.items():
        top = entry[key] if " " not in key else entry["fallback"][key.split()[1]]
        for got, c_ in ((top, conf), (top["raw"], raw_conf)):  # the reported confidences, then the raw ones
            mine = independent_reliability(c_, ok)
            assert got["n"] == c_.size == 2 * ds.n_trials, key   # every trial once per repeat
            assert got["ece"] == pytest.approx(mine["ece"], abs=1e-12), key
            assert got["mce"] == pytest.approx(mine["mce"], abs=1e-12), key
            assert got["accuracy"] == pytest.approx(ok.mean()), key
            assert [b["count"] for b in got["bins"]] == mine["count"], key
            for b, c, a in zip(got["bins"], mine["conf"], mine["acc"]):
                assert (b["confidence"] is None) == (c is None)
                if c is not None:
                    assert b["confidence"] == pytest.approx(c) and b["accuracy"] == pytest.approx(a)
    # the static ranking has no verdict map: a static verdict reports its view's Platt confidence
    np.testing.assert_array_equal(p["confidence"]["static"], raw["static"])
    assert not np.allclose(p["confidence"]["active"], raw["active"], atol=0.01)
    # the scored verdicts are the ones the report's accuracies count
    assert entry["static"]["accuracy"] == pytest.approx(active["static_accuracy"])
    assert entry["active"]["accuracy"] == pytest.approx(active["accuracy"])
    # a verdict's confidence is a probability of the class it decided: never below 1/k for the fused
    # verdicts (their class is the argmax), and static/active from the calibrated sigmoid in (0, 1)
    for b, conf in raw["fallback"].items():
        if b >= 2:
            used = p["views_used"][b] >= 2
            assert (conf[used] >= 0.5 - 1e-12).all()
    assert ((p["confidence"]["static"] > 0) & (p["confidence"]["static"] < 1)).all()
    for conf in [p["confidence"]["active"], *p["confidence"]["fallback"].values()]:
        assert ((conf > 0) & (conf < 1)).all()  # a sigmoid


def test_evaluation_map_never_reorders_the_verdicts_of_a_fold(evaluation) -> None:
    """Each outer fold applies one monotone map per mode to its held-out trials: within a fold, a
    verdict with the larger raw confidence never reports the smaller one."""
    ds, active, _, _, splits = evaluation
    p = active["_predictions"]
    k = len(splits) // 2
    modes = [("active", p["confidence"]["active"], p["raw_confidence"]["active"])]
    modes += [(f"fallback {b}", c, p["raw_confidence"]["fallback"][b]) for b, c in p["confidence"]["fallback"].items()]
    pairs = 0
    for q, (_, te) in enumerate(splits):
        r = q // k
        for name, conf, raw in modes:
            order = np.argsort(raw[r, te], kind="stable")
            got = conf[r, te][order]
            assert (np.diff(got) >= -1e-12).all(), (name, q, raw[r, te][order], got)
            pairs += te.size - 1
    assert pairs > 100


def test_html_report_draws_a_reliability_diagram_per_mode(evaluation) -> None:
    _, _, report, config, _ = evaluation
    page = render_html(report, config)
    m = re.search(r'<section id="calibration">(.*?)</section>', page, re.S)
    assert m, "the page has a calibration section"
    sec = m.group(1)
    entry = report["calibration"]["svm"]
    shown = [entry["static"], entry["active"], entry["fallback"][str(entry["budget"])]]
    charts = re.findall(r'<svg class="chart"[^>]*aria-label="reliability diagram[^"]*"[^>]*>(.*?)</svg>', sec, re.S)
    assert len(charts) == 3
    assert "through the verdict calibration map" in sec
    assert [e["verdict_map"] for e in shown] == [False, True, True]  # no map for the static ranking
    assert sec.count("No verdict calibration map for this mode") == 1
    for e, svg in zip(shown, charts):
        assert f"ECE {pct(e['ece'])}" in sec
        if e["verdict_map"]:
            assert ("Before the verdict calibration map (the raw confidence the fallback rule decides on): "
                    f"ECE {pct(e['raw']['ece'])}") in sec
        full = [b for b in e["bins"] if b["count"]]
        # one accuracy bar, one dot and one count bar per non-empty bin, and the diagonal
        assert svg.count(f'fill="{BAR_COLOUR}"') == len(full)
        assert svg.count('<circle ') == len(full)
        assert [int(n) for n in re.findall(r"<title>(\d+) verdicts</title>", svg)] == [b["count"] for b in full]
        assert 'stroke-dasharray="5 4"' in svg
    assert "perfectly calibrated" in sec


def test_html_report_without_calibration_says_so(evaluation) -> None:
    _, _, report, config, _ = evaluation
    bare = {k: v for k, v in report.items() if k != "calibration"}
    page = render_html(bare, config)
    assert '<section id="calibration">' in page and "has no calibration figures" in page
    # malformed bins are skipped, not an error
    broken = dict(report, calibration={"svm": {"static": {"bins": [{"lo": "x"}, 3], "ece": 0.1}}})
    assert "has no calibration figures" not in render_html(broken, config)


# ----------------------------------------------------------------------------- hand-computed bins
def test_reliability_against_hand_computed_bins() -> None:
    conf = [0.05, 0.15, 0.15, 0.62, 0.68, 0.91, 0.95, 0.99]
    ok = [False, False, True, True, False, True, True, True]
    r = reliability(conf, ok)
    # bin 0: {.05} right 0/1; bin 1: {.15, .15} 1/2; bin 6: {.62, .68} 1/2; bin 9: {.91, .95, .99} 3/3
    counts = [b["count"] for b in r["bins"]]
    assert counts == [1, 2, 0, 0, 0, 0, 2, 0, 0, 3]
    b = r["bins"]
    assert (b[0]["confidence"], b[0]["accuracy"]) == pytest.approx((0.05, 0.0))
    assert (b[1]["confidence"], b[1]["accuracy"]) == pytest.approx((0.15, 0.5))
    assert (b[6]["confidence"], b[6]["accuracy"]) == pytest.approx((0.65, 0.5))
    assert (b[9]["confidence"], b[9]["accuracy"]) == pytest.approx((0.95, 1.0))
    assert b[2]["confidence"] is None and b[2]["accuracy"] is None
    assert (b[3]["lo"], b[3]["hi"]) == pytest.approx((0.3, 0.4))
    # ECE = (1 * .05 + 2 * .35 + 2 * .15 + 3 * .05) / 8 = 1.2 / 8; MCE = .35
    assert r["ece"] == pytest.approx(0.15)
    assert r["mce"] == pytest.approx(0.35)
    assert r["n"] == 8 and r["accuracy"] == pytest.approx(5 / 8) and r["mean_confidence"] == pytest.approx(4.5 / 8)
    # two bins: [0, .5) {.05, .15, .15} conf .35/3, right 1/3; [.5, 1] the rest: conf 4.15/5, right 4/5
    r2 = reliability(conf, ok, bins=2)
    assert [x["count"] for x in r2["bins"]] == [3, 5]
    assert r2["ece"] == pytest.approx((3 * abs(1 / 3 - 0.35 / 3) + 5 * abs(0.8 - 0.83)) / 8)
    assert r2["mce"] == pytest.approx(abs(1 / 3 - 0.35 / 3))
    # the noise floor: sum_b sqrt(2 n_b conf_b (1 - conf_b) / pi) / N
    want = sum(math.sqrt(2 * n * c * (1 - c) / math.pi) for n, c in ((3, 0.35 / 3), (5, 0.83))) / 8
    assert r2["ece_noise"] == pytest.approx(want)


def test_bin_edges_and_perfect_calibration() -> None:
    assert bin_index([0.0, 0.09999, 0.1, 0.5, 0.99, 1.0], 10).tolist() == [0, 0, 1, 5, 9, 9]
    assert bin_index([0.0, 0.49, 0.5, 1.0], 2).tolist() == [0, 0, 1, 1]
    assert bin_index([0.3, 1.0], 1).tolist() == [0, 0]
    # 3 of 4 right at confidence .75, 1 of 4 at .25: calibrated, ECE 0
    r = reliability([0.75] * 4 + [0.25] * 4, [1, 1, 1, 0, 1, 0, 0, 0])
    assert r["ece"] == pytest.approx(0.0) and r["mce"] == pytest.approx(0.0)
    # over-confident: always 0.99, right half the time
    r = reliability(np.full(10, 0.99), np.arange(10) % 2 == 0)
    assert r["ece"] == pytest.approx(0.49) and r["mce"] == pytest.approx(0.49)
    # 2-D inputs are flattened (e.g. repeats x trials)
    r = reliability(np.full((2, 3), 0.8), np.ones((2, 3), dtype=bool))
    assert r["n"] == 6 and r["ece"] == pytest.approx(0.2)


def test_calibration_entry_holds_every_mode() -> None:
    conf = np.array([[0.6, 0.9], [0.7, 0.8]])
    ok = np.array([[True, True], [False, True]])
    e = calibration_entry((conf, ok), (conf, ok), {2: (conf, ok), 3: (conf, ok)}, budget=3, confidence_from="x")
    assert e["bins"] == BINS and e["budget"] == 3 and e["confidence_from"] == "x"
    assert set(e["fallback"]) == {"2", "3"}
    assert e["static"] == reliability(conf, ok) == e["fallback"]["3"]
    assert "static" not in calibration_entry(None, (conf, ok))


@pytest.mark.parametrize("conf, ok, bins, error, message", [
    ([0.5, 0.6], [True], 10, DataError, r"calibration: 2 confidences \(2,\) but 1 correctness flags .*fix: pass one"),
    ([], [], 10, DataError, r"calibration: no \(confidence, correct\) pairs \(fix: score at least one"),
    ([0.5, 1.2], [1, 0], 10, DataError, r"1 confidence\(s\) outside \[0, 1\] or not finite \(first: 1\.2\).*fix: pass"),
    ([0.5, float("nan")], [1, 0], 10, DataError, r"outside \[0, 1\] or not finite \(first: nan\)"),
    ([0.5, 0.6], [1, 2], 10, DataError, r"correctness flags must be booleans or 0/1 \(fix: pass `predicted == truth`\)"),
    ([0.5], [1], 0, ConfigError, r"calibration bins: must be an integer >= 1, got 0 \(fix: use 10\)"),
    ([0.5], [1], True, ConfigError, r"calibration bins: must be an integer >= 1, got True"),
    ([0.5], [1], 2.5, ConfigError, r"calibration bins: must be an integer >= 1, got 2.5"),
])
def test_bad_input_is_named(conf, ok, bins, error, message) -> None:
    with pytest.raises(error, match=message):
        reliability(conf, ok, bins=bins)


# ----------------------------------------------------------------------------- the verdict map's fit
def test_verdict_calibrator_recovers_a_known_map() -> None:
    """Verdicts right with probability sigmoid(2 logit(raw) - 0.5): the fit finds a = 2, b = -0.5."""
    rng = np.random.default_rng(3)
    m = 20_000
    raw = rng.uniform(0.5, 0.99, m)
    right = rng.random(m) < np.array([independent_map(c, 2.0, -0.5) for c in raw])
    y = np.where(right, 1, 0)  # the conclusion is class 1: right where the truth is 1
    cal = VerdictCalibrator().fit(np.ones((m, 1), dtype=np.intp), raw[:, None], y)
    assert cal.a_ == pytest.approx(2.0, abs=0.1) and cal.b_ == pytest.approx(-0.5, abs=0.1)
    assert cal.n_ == cal.conclusions_ == m and cal.accuracy_ == pytest.approx(right.mean())
    assert cal.transform(0.8) == pytest.approx(independent_map(0.8, cal.a_, cal.b_))
    assert cal.map_.to_manifest() == {"a": cal.a_, "b": cal.b_, "n": m}


def test_verdict_calibrator_never_turns_the_map_around() -> None:
    """Wrong verdicts with the larger raw confidences: the slope is kept at 0 (a constant, the share right)."""
    raw = np.array([0.55, 0.6, 0.65, 0.9, 0.95, 0.97])
    y = np.array([1, 1, 1, 0, 0, 1])
    cal = VerdictCalibrator().fit(np.ones((6, 1), dtype=np.intp), raw[:, None], y)
    assert cal.a_ == 0.0
    assert cal.transform(0.55) == cal.transform(0.99) == pytest.approx((4 + 1) / (4 + 2) * 4 / 6 + 1 / (2 + 2) * 2 / 6)


def test_verdict_calibrator_stops_where_the_one_rule_stops_and_counts_each_trial_once() -> None:
    rng = np.random.default_rng(11)
    T, n, k = 200, 4, 2
    proba = rng.dirichlet([1.0, 1.0], size=(T, n))
    pred = proba.argmax(axis=2)
    rank = np.argsort(rng.random((T, n)), axis=1)
    y = rng.integers(0, k, T)
    path = fallback_path(rank, proba, pred)
    for budget, thr in ((1, 0.0), (2, 0.8), (4, 0.9)):
        got_p, got_c, used = conclusions(path.pred, path.confidence, threshold=thr, budget=budget)
        ref = fallback_predict(rank, proba, thr, budget, preds_per_view=pred)
        np.testing.assert_array_equal(got_p[0], ref.pred)
        np.testing.assert_array_equal(used[0], ref.n_used)
        np.testing.assert_allclose(got_c[0], ref.confidence)
    one = VerdictCalibrator().fit(path.pred, path.confidence, y, threshold=0.8, budget=2)
    twice = VerdictCalibrator().fit(np.stack([path.pred] * 2), np.stack([path.confidence] * 2), y, threshold=0.8,
                                    budget=2)
    assert (twice.a_, twice.b_, twice.n_) == pytest.approx((one.a_, one.b_, one.n_))  # two repeats: each trial once
    assert twice.conclusions_ == 2 * T


@pytest.mark.parametrize("args, message", [
    ((np.ones((4, 2), dtype=np.intp), np.full((4, 3), 0.6), np.ones(4, dtype=int)),
     r"verdict calibration: pred \(4, 2\) and confidence \(4, 3\) do not match \(fix: pass \(\[R,\] m, J\) fallback"),
    ((np.ones((4, 2)), np.full((4, 2), 0.6), np.ones(4, dtype=int)), r"pred \(4, 2\) and confidence \(4, 2\) do not match"),
    ((np.ones((4, 2), dtype=np.intp), np.full((4, 2), 0.6), np.ones(3, dtype=int)),
     r"verdict calibration: y has shape \(3,\), the paths hold 4 trials \(fix: pass one true class index"),
])
def test_verdict_calibrator_bad_input_is_named(args, message) -> None:
    with pytest.raises(DataError, match=message):
        VerdictCalibrator().fit(*args)


def test_verdict_calibrator_bad_budget_is_named() -> None:
    with pytest.raises(DataError, match=r"verdict calibration: budget must be an integer in 1\.\.2, got 3 \(fix: use 1\.\.2\)"):
        VerdictCalibrator().fit(np.ones((4, 2), dtype=np.intp), np.full((4, 2), 0.6), np.ones(4, dtype=int), budget=3)
