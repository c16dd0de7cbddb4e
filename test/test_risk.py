"""A miss rate the user chooses: Learn then Test, the success gate of the one rule, and where they run.

The statistics are checked against independent computations (exact binomial sums in rational
arithmetic; a Monte-Carlo run of the guarantee on a rule whose true miss rate is known, with a
negative control that breaks it); the gate against the fallback's other entry points; the
pipeline end to end with a real `viewsel train` on a drawn two-sided scene (the real ONNX
backbone): what the bundle stores, the one line for too few failures, tampered risk fields,
the CLI's bad options, the verifier coroutine's answers, and the node's parameters over real DDS.
"""

from __future__ import annotations

import asyncio
import json
import math
import shutil
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter

from viewsel_ros.bundle import Bundle, load_model
from viewsel_ros.cli.main import main as cli_main
from viewsel_ros.errors import BundleError, ConfigError, DataError
from viewsel_ros.io.bags import TrialReader
from viewsel_ros.learn.risk import (
    LAMBDA_GRID,
    RiskControl,
    binom_cdf,
    certify,
    check_risk_params,
    failures_needed,
    grid_counts,
)
from viewsel_ros.nodes.verifier import VerifierNode
from viewsel_ros.runtime.fallback import fallback_path, fallback_predict, fallback_step, gated, views_used
from viewsel_ros.runtime.model import NEVER
from viewsel_ros.runtime.verify import ERROR, WARN, verify
from viewsel_ros.sim.drawn.two_sided import write_two_sided_bag

sys.path.insert(0, str(Path(__file__).resolve().parent))
from rigs import Executive, FixedRigCamera, RosHarness, Scene, values  # noqa: E402


# ----------------------------------------------------------------------------- the statistics
def exact_cdf(k: int, n: int, p: Fraction) -> Fraction:
    return sum((Fraction(math.comb(n, i)) * p ** i * (1 - p) ** (n - i) for i in range(k + 1)), Fraction(0))


@pytest.mark.parametrize("k, n, p", [(0, 22, "1/10"), (3, 100, "1/20"), (17, 400, "1/50"), (9, 40, "1/5"),
                                     (0, 1, "1/2"), (39, 40, "9/10")])
def test_binomial_tail_equals_exact_rational_sums(k: int, n: int, p: str) -> None:
    assert binom_cdf(k, n, float(Fraction(p))) == pytest.approx(float(exact_cdf(k, n, Fraction(p))), rel=1e-9)


@pytest.mark.parametrize("alpha", [0.01, 0.02, 0.05, 0.1, 0.2, 0.37])
@pytest.mark.parametrize("delta", [0.05, 0.1, 0.2])
def test_failures_needed_is_the_fewest_that_can_certify(alpha: float, delta: float) -> None:
    n = failures_needed(alpha, delta)
    assert (1 - alpha) ** n <= delta < (1 - alpha) ** (n - 1)

    def zero_misses(n_fail: int):
        y = np.array([0] * n_fail + [1] * 5)
        pred = np.where(y == 1, 1, 0)[:, None]  # every failure called failure: never a miss
        return grid_counts(pred, np.ones((y.size, 1)), y, success=1)

    short = certify(zero_misses(n - 1), alpha, delta)
    assert not short.certified and short.threshold is None and short.too_few_failures
    assert f"needs at least {n} even with no miss" in short.reason and f"failed trials: {n - 1}," in short.reason
    enough = certify(zero_misses(n), alpha, delta)
    assert enough.certified and enough.threshold == LAMBDA_GRID[-1]


def _draw(rng: np.random.Generator, m: int, q: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """m trials, half failures; a failure is concluded "success" with probability q and a success
    always; confidences uniform on [0.5, 1]. The true miss rate at λ >= 0.5 is q (1 − λ) / 0.5."""
    y = (rng.random(m) < 0.5).astype(np.intp)
    pred = np.where(y == 1, 1, (rng.random(m) < q).astype(np.intp))
    conf = rng.uniform(0.5, 1.0, m)
    return pred[:, None], conf[:, None], y


def true_miss(lam: float | None, q: float) -> float:
    return 0.0 if lam is None else q * min(1.0, max(0.0, (1.0 - lam) / 0.5))


def test_the_guarantee_holds_over_training_sets_and_a_naive_rule_breaks_it() -> None:
    """P(true miss rate at the chosen λ > α) <= δ over 400 training sets (within Monte-Carlo error),
    with real power (a threshold is found nearly always, and it is not trivially strict); the
    naive rule "the smallest λ whose training miss rate is <= α" violates far more often."""
    rng = np.random.default_rng(0)
    alpha, delta, q, m, runs = 0.1, 0.1, 0.4, 200, 400
    lts, naive_bad, found, used = 0, 0, 0, []
    for _ in range(runs):
        pred, conf, y = _draw(rng, m, q)
        rc = RiskControl(max_miss_rate=alpha, delta=delta).fit(pred, conf, y, success=1)
        found += rc.certified_
        used.append(true_miss(rc.threshold_, q))
        lts += true_miss(rc.threshold_, q) > alpha
        c = rc.counts_
        ok = c.misses <= alpha * c.n_fail
        first_bad = int(np.argmin(ok)) if not ok.all() else ok.size
        naive = None if first_bad == 0 else float(c.grid[first_bad - 1])
        naive_bad += true_miss(naive, q) > alpha
    slack = 3 * math.sqrt(delta * (1 - delta) / runs)
    assert lts / runs <= delta + slack, f"violations {lts}/{runs}"
    assert found >= 0.95 * runs
    assert np.mean(used) > alpha / 3, "the certified thresholds are not trivially strict"
    assert naive_bad / runs > 0.3, f"the negative control should violate often, got {naive_bad}/{runs}"


def test_max_error_is_tested_with_the_miss_rate() -> None:
    rng = np.random.default_rng(1)
    pred, conf, y = _draw(rng, 400, 0.4)
    wrong_failures = (y == 1) & (rng.random(y.size) < 0.3)  # some successes concluded "failure": errors λ cannot fix
    pred[wrong_failures, 0] = 0
    counts = grid_counts(pred, conf, y, success=1)
    alone = certify(counts, 0.1, 0.1)
    both = certify(counts, 0.1, 0.1, max_error=0.05)
    assert alone.certified
    assert not both.certified and "verdicts given are wrong" in both.reason and "max_error 0.05" in both.reason
    loose = certify(counts, 0.1, 0.1, max_error=0.5)
    assert loose.certified and loose.threshold >= alone.threshold
    assert loose.wrong <= binom_inverse_bound(loose.answered, 0.5, 0.1)


def binom_inverse_bound(n: int, e: float, d: float) -> int:
    """The largest count w with P(Binom(n, e) <= w) <= d (-1: none), by exact rational sums."""
    p = Fraction(e).limit_denominator(1000)
    term, total, w = (1 - p) ** n, Fraction(0), -1
    for i in range(n + 1):
        total += term
        if total > d:
            return w
        w = i
        term = term * (n - i) / (i + 1) * p / (1 - p)
    return w


@pytest.mark.parametrize("args, needle", [
    ((0.0,), "max_miss_rate: must be a number in (0, 1), got 0.0"),
    ((1.5,), "max_miss_rate: must be a number in (0, 1), got 1.5"),
    ((0.05, 0.0), "delta: must be a number in (0, 1), got 0.0"),
    ((0.05, 0.1, 0.0), "max_error: must be a number in (0, 1], got 0.0"),
])
def test_bad_risk_levels_are_refused_with_the_reason(args, needle) -> None:
    with pytest.raises(ConfigError) as err:
        check_risk_params(*args)
    assert needle in str(err.value) and "fix:" in err.value.one_line()


# ----------------------------------------------------------------------------- the gate of the one rule
def _random_problem(seed: int, T: int = 60, n: int = 4, k: int = 2):
    rng = np.random.default_rng(seed)
    P = rng.dirichlet(np.ones(k) * 0.7, size=(T, n))
    rank = np.argsort(rng.random((T, n)), axis=1)
    preds = np.argmax(P, axis=2)
    preds[rng.random((T, n)) < 0.1] = 0  # a detector's margin may disagree with its calibrated argmax
    y = rng.integers(0, k, T)
    return P, rank, preds, y


def test_the_gate_takes_more_views_for_a_doubtful_success_and_ends_uncertain() -> None:
    conf = np.array([[0.7, 0.8, 0.9]])
    pred = np.array([[1, 1, 1]])
    assert views_used(conf, 0.6, 3)[0] == 1
    assert views_used(conf, 0.6, 3, pred=pred, success=1, success_threshold=0.85)[0] == 3
    assert views_used(conf, 0.6, 3, pred=np.array([[0, 0, 0]]), success=1, success_threshold=0.85)[0] == 1
    assert views_used(conf, 0.6, 2, pred=pred, success=1, success_threshold=0.85)[0] == 2
    assert gated(pred[:, 1], conf[:, 1], 1, 0.85).tolist() == [True]
    assert gated(pred, conf, 1, None).sum() == 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_batched_and_live_entry_points_agree_with_the_gate(seed: int) -> None:
    P, rank, preds, _ = _random_problem(seed)
    T, n, _ = P.shape
    for lam in (0.55, 0.8, 0.97):
        batch = fallback_predict(rank, P, 0.75, 3, preds_per_view=preds, success=1, success_threshold=lam)
        ungated = fallback_predict(rank, P, 0.75, 3, preds_per_view=preds)
        assert (batch.n_used >= ungated.n_used).all()
        assert np.array_equal(batch.uncertain, (batch.pred == 1) & (batch.confidence < lam))
        for t in range(T):
            taken = []
            for j in range(n):
                taken.append(P[t, rank[t, j]])
                step = fallback_step(np.array(taken), 0.75, 3, first_pred=int(preds[t, rank[t, 0]]), success=1,
                                     success_threshold=lam)
                if step.stop:
                    break
            assert len(taken) == batch.n_used[t]
            assert step.pred == batch.pred[t] and step.uncertain == bool(batch.uncertain[t])


def test_grid_counts_are_the_gated_rule_at_each_threshold() -> None:
    P, rank, preds, y = _random_problem(3, T=80)
    path = fallback_path(rank, P, preds)
    counts = grid_counts(path.pred, path.confidence, y, success=1, threshold=0.8, budget=3)
    for g in (0, 100, 400, 600, len(LAMBDA_GRID) - 1):
        lam = LAMBDA_GRID[g]
        r = fallback_predict(rank, P, 0.8, 3, preds_per_view=preds, success=1, success_threshold=lam)
        ans = ~r.uncertain
        assert counts.misses[g] == int((ans & (r.pred == 1) & (y != 1)).sum())
        assert counts.answered[g] == int(ans.sum())
        assert counts.wrong[g] == int((ans & (r.pred != y)).sum())
    assert counts.n_fail == int((y != 1).sum())


@pytest.mark.parametrize("kw, needle", [
    ({"success": None, "success_threshold": 0.9}, "a success threshold needs the success class index"),
    ({"success": 5, "success_threshold": 0.9}, "a success threshold needs the success class index"),
    ({"success": 1, "success_threshold": -0.5}, "success threshold must be a number >= 0"),
])
def test_a_bad_gate_is_refused(kw, needle) -> None:
    P, rank, preds, _ = _random_problem(0, T=5)
    with pytest.raises(DataError, match=needle):
        fallback_predict(rank, P, 0.8, 2, preds_per_view=preds, **kw)


# ----------------------------------------------------------------------------- the pipeline
@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """`viewsel train --max-miss-rate 0.2` on 40 trials of the drawn two-sided scene (≈ 20 failures:
    0.2 needs 11, so it can be certified), with its report; and 24 held-out trials."""
    base = tmp_path_factory.mktemp("risk")
    config, _ = write_two_sided_bag(base / "train", trials=40, seed=0)
    config.save(base / "views.yaml")
    write_two_sided_bag(base / "held_out", trials=24, seed=7)
    args = ["train", str(base / "train"), "--views", str(base / "views.yaml"), "--folds", "3", "--repeats", "1",
            "--cache", str(base / "cache")]
    return {"base": base, "args": args, "config": config, "trials": list(TrialReader([base / "held_out"], config))}


def test_train_stores_the_certified_thresholds_and_says_so(trained, capsys) -> None:
    base = trained["base"]
    assert cli_main(trained["args"] + ["--out", str(base / "model"), "--max-miss-rate", "0.2",
                                       "--report", str(base / "r.json"), "--force"]) == 0
    out = capsys.readouterr().out
    line = [ln for ln in out.splitlines() if ln.startswith("risk:")]
    assert len(line) == 1 and "miss rate <= 0.2 certified at delta 0.1" in line[0], out
    risk = yaml.safe_load((base / "model" / "manifest.yaml").read_text())["selection"]["risk"]
    assert risk["certified"] is True and risk["max_miss_rate"] == 0.2 and risk["delta"] == 0.1
    n_fail = sum(1 for t in TrialReader([base / "train"], trained["config"]) if t.label != "success")
    assert risk["n_fail"] == n_fail
    assert risk["lambda"][risk["ranking"]][str(risk["budget"])] == pytest.approx(
        float(line[0].split("confidence >= ")[1].split(" ")[0]), abs=1e-3)
    assert set(risk["levels"]) == {"0.01", "0.02", "0.05", "0.1", "0.2"}
    # a level the data cannot certify stores no threshold
    for a, table in risk["levels"].items():
        if n_fail < failures_needed(float(a), 0.1):
            assert table == {"active": {}, "static": {}}, a
    model = load_model(base / "model")
    assert model.max_miss_rate == 0.2
    gate = model.success_gate(risk["ranking"], risk["budget"])
    assert gate.threshold == risk["lambda"][risk["ranking"]][str(risk["budget"])] and gate.level == 0.2
    # a larger rate uses the largest certified one below it; a smaller uncertified one has none
    assert model.success_gate(risk["ranking"], risk["budget"], 0.3).level == 0.2
    below = model.success_gate(risk["ranking"], risk["budget"], 0.015)
    assert below.threshold == NEVER and "certified no success threshold for max_miss_rate 0.015" in below.reason


def test_the_report_has_honest_risk_coverage_figures(trained) -> None:
    base = trained["base"]
    if not (base / "r.json").exists():
        pytest.skip("needs test_train_stores_the_certified_thresholds_and_says_so")
    report = json.loads((base / "r.json").read_text())
    r = report["risk"]["svm"]
    assert r["alphas"] == ["0.01", "0.02", "0.05", "0.1", "0.2"] and r["max_miss_rate"] == 0.2
    names = [(e["mode"], e["budget"]) for e in r["modes"]]
    assert names[:2] == [("static", 1), ("active", 1)] and all(m == "active+fallback" for m, _ in names[2:])
    certified_any = False
    for e in r["modes"]:
        for a, lv in e["levels"].items():
            assert lv["folds"] == 3 and 0 <= lv["folds_certified"] <= 3
            assert len(lv["certified_in_fold"]) == 3 and sum(lv["certified_in_fold"]) == lv["folds_certified"]
            if lv["train_failed_median"] < lv["failures_needed"]:
                assert lv["folds_certified"] == 0 and lv["miss_rate"] is None
            if lv["folds_certified"]:
                certified_any = True
                assert lv["misses"] <= lv["test_failed"] and 0 <= lv["answered"] <= 1
                assert lv["miss_rate"] == pytest.approx(lv["misses"] / lv["test_failed"])
                lo, hi = lv["lambda_range"]
                assert 0 <= lo <= lv["lambda_median"] <= hi <= 1
    assert certified_any, "α = 0.2 needs 11 failed trials: each training part of ~13 certifies it"
    from viewsel_ros.viz.report import render_html

    page = render_html(report, None)
    assert '<section id="risk"><h2>Verdicts with a bounded miss rate</h2>' in page
    assert "not certifiable" in page and "α = 0.2 (yours)" in page


def test_too_few_failures_is_said_in_one_line_and_nothing_is_stored(trained, capsys) -> None:
    base = trained["base"]
    assert cli_main(trained["args"] + ["--out", str(base / "strict"), "--max-miss-rate", "0.01", "--force"]) == 0
    out = capsys.readouterr().out
    lines = [ln for ln in out.splitlines() if ln.startswith("risk:")]
    n_fail = sum(1 for t in TrialReader([base / "train"], trained["config"]) if t.label != "success")
    need = next(n for n in range(1, 10_000) if 0.99 ** n <= 0.1)
    assert len(lines) == 1, out
    assert lines[0].startswith(f"risk: --max-miss-rate 0.01 cannot be certified at delta 0.1: {n_fail} failed trials, "
                               f"at least {need} needed even with no miss (record {need - n_fail} more failed trials")
    assert lines[0].endswith("no threshold stored for it")
    risk = Bundle.load(base / "strict").selection["risk"]
    assert risk["certified"] is False and risk["lambda"] == {"active": {}, "static": {}}
    assert load_model(base / "strict").max_miss_rate == 0.0


@pytest.mark.parametrize("edit, needle", [
    (lambda r: r.update(max_miss_rate=1.5), "selection.risk.max_miss_rate: must be a number in (0, 1), got 1.5"),
    (lambda r: r.update(ranking="sideways"), "selection.risk.ranking: must be one of ('active', 'static')"),
    (lambda r: r["lambda"].setdefault("static", {}).update({"1": 1.7}), "must be a threshold in [0, 1], got 1.7"),
    (lambda r: r["lambda"].setdefault("static", {}).update({"99": 0.9}), "budget '99' is not in 1..5"),
    (lambda r: r["levels"].pop("0.2"), "selection.risk.levels: must hold the thresholds of lambda"),
    (lambda r: r.update(success_class="failure"), "selection.risk.success_class: is 'failure'"),
])
def test_tampered_risk_fields_are_refused(trained, tmp_path, edit, needle) -> None:
    src = trained["base"] / "model"
    if not src.exists():
        pytest.skip("needs test_train_stores_the_certified_thresholds_and_says_so")
    bad = tmp_path / "bad"
    shutil.copytree(src, bad)
    m = yaml.safe_load((bad / "manifest.yaml").read_text())
    edit(m["selection"]["risk"])
    (bad / "manifest.yaml").write_text(yaml.safe_dump(m, sort_keys=False))
    with pytest.raises(BundleError) as err:
        Bundle.load(bad)
    assert needle in str(err.value) and "retrain with `viewsel train --max-miss-rate A`" in str(err.value)


@pytest.mark.parametrize("extra, needle", [
    (["--max-error", "0.1"], "--max-error: is certified together with a miss rate (fix: give --max-miss-rate too)"),
    (["--max-miss-rate", "1.5"], "--max-miss-rate: max_miss_rate: must be a number in (0, 1), got 1.5"),
    (["--max-miss-rate", "-0.1"], "--max-miss-rate: must be in [0, 1), got -0.1"),
    (["--max-miss-rate", "0.1", "--risk-delta", "0"], "--max-miss-rate: delta: must be a number in (0, 1), got 0.0"),
    (["--max-miss-rate", "0.1", "--static-only"], "the out-of-fold conclusions of the active pass, which "
                                                  "--static-only skips (fix: drop --static-only)"),
])
def test_bad_risk_options_are_one_line_errors(trained, capsys, tmp_path, extra, needle) -> None:
    assert cli_main(trained["args"] + ["--out", str(tmp_path / "m")] + extra) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("viewsel: error: ") and needle in err[0], err


def _gated_bundle(trained, tmp_path: Path, lam: float) -> Path:
    """A copy of the trained bundle whose certified thresholds are all ``lam`` (a valid manifest: the
    thresholds a stricter data set could have certified), so that live success conclusions end uncertain."""
    src = trained["base"] / "model"
    if not src.exists():
        pytest.skip("needs test_train_stores_the_certified_thresholds_and_says_so")
    out = tmp_path / "gated"
    shutil.copytree(src, out)
    m = yaml.safe_load((out / "manifest.yaml").read_text())
    r = m["selection"]["risk"]
    n = len(m["views"]["views"])
    table = {rk: {str(b): lam for b in range(1, n + 1)} for rk in ("active", "static")}
    r["lambda"], r["levels"], r["certified"] = table, {"0.2": table}, True
    (out / "manifest.yaml").write_text(yaml.safe_dump(m, sort_keys=False))
    return out


def _run(model, trial, **kw):
    async def acquire(view: str, images=trial.images) -> np.ndarray:
        return images[view]

    kw.setdefault("mode", model.default_mode)  # what the node runs by default
    return asyncio.run(verify(model, acquire, trial=trial.trial_id, **kw))


def test_the_verifier_answers_an_uncertain_success_per_on_uncertain(trained, tmp_path) -> None:
    model = load_model(_gated_bundle(trained, tmp_path, 0.9999))
    uncertain = 0
    for trial in trained["trials"]:
        off = _run(model, trial, max_miss_rate=0.0)
        assert off.decided_by in ("confidence", "budget") and "success_threshold" not in off.values()
        runs = {how: _run(model, trial, on_uncertain=how) for how in ("abstain", "failure")}
        a, f = runs["abstain"], runs["failure"]
        assert a.views_used == f.views_used and a.decided_by == f.decided_by  # the answer moves no view
        for how, v in runs.items():
            vals = v.values()
            assert vals["max_miss_rate"] == "0.2" and vals["success_threshold"] == "0.9999"
            if vals["decided_by"] != "on_uncertain":
                # nothing is called success below λ: the gate let only confident successes through
                assert v.outcome != "success" or (v.confidence >= 0.9999 and vals["decided_by"] == "risk_threshold")
                continue
            # a success below λ took every view it could, then was answered per on_uncertain
            assert len(v.views_used) == min(model.max_views, len(model.views)) or v.views_used == v.ranking
            assert v.reason.startswith("uncertain: success confidence ") and "< success threshold 0.9999" in v.reason
            fused = v.probabilities
            assert fused["success"] == max(fused.values())
            if how == "abstain":
                assert v.level == WARN and v.message.startswith("abstain: ") and v.outcome == "success"
            else:
                assert v.level == ERROR and v.outcome == max((c for c in fused if c != "success"), key=fused.get)
                assert v.confidence == pytest.approx(fused[v.outcome])
        uncertain += a.decided_by == "on_uncertain"
        if off.outcome == "success" and off.confidence < 0.9999 and off.views_used == a.views_used:
            assert a.decided_by == "on_uncertain"  # the same views and conclusion: the gate alone decides
    assert uncertain > 0, "no held-out success fell below the threshold: the test exercised nothing"


def test_verify_rejects_an_unknown_on_uncertain(trained) -> None:
    src = trained["base"] / "model"
    if not src.exists():
        pytest.skip("needs test_train_stores_the_certified_thresholds_and_says_so")

    async def acquire(view: str) -> np.ndarray:
        return trained["trials"][0].images[view]

    with pytest.raises(ValueError, match="on_uncertain must be one of"):
        asyncio.run(verify(load_model(src), acquire, on_uncertain="retry"))


# ----------------------------------------------------------------------------- the node's parameters
def test_node_risk_parameters_over_dds(trained, tmp_path) -> None:
    gated_dir = _gated_bundle(trained, tmp_path, 0.9999)
    model = load_model(gated_dir)
    # a held-out trial the coroutine (what the node awaits) ends uncertain on
    trial = next(t for t in trained["trials"] if _run(model, t).decided_by == "on_uncertain")
    with RosHarness() as h:
        with pytest.raises(ValueError) as err:
            VerifierNode(context=h.context, parameter_overrides=[
                Parameter("model_dir", value=str(gated_dir)), Parameter("max_miss_rate", value=0.05)])
        assert "parameter 'max_miss_rate' = 0.05: the bundle certified no success threshold for max_miss_rate 0.05" \
            in str(err.value) and "retrain with `viewsel train --max-miss-rate 0.05`" in str(err.value)
        with pytest.raises(ValueError, match=r"parameter 'on_uncertain' = 'retry': must be one of \['abstain', "
                                             r"'failure'\]"):
            VerifierNode(context=h.context, parameter_overrides=[
                Parameter("model_dir", value=str(gated_dir)), Parameter("on_uncertain", value="retry")])
        verifier = h.own(VerifierNode(context=h.context, parameter_overrides=[
            Parameter("model_dir", value=str(gated_dir)), Parameter("image_timeout_s", value=2.0)]))
        assert verifier.get_parameter("max_miss_rate").value == 0.2  # the bundle's
        cam = FixedRigCamera(Bundle.load(gated_dir).views, Scene(trial.images), context=h.context)
        ex = Executive(context=h.context)
        h.spin(verifier)
        h.spin(cam, ex)
        ex.wait_connected(timeout=30.0, cameras=list(cam.pubs.values()))
        refused = ex.set_parameter("max_miss_rate", 0.05)
        assert not refused.successful and "certified no success threshold" in refused.reason
        for i, how in enumerate(("abstain", "failure")):
            assert ex.set_parameter("on_uncertain", how).successful
            ex.trigger(f"risk{i}")
            status = ex.wait_verdict(f"risk{i}", 20.0)
            v = values(status)
            assert v["max_miss_rate"] == "0.2" and v["success_threshold"] == "0.9999"
            assert v["decided_by"] == "on_uncertain", status.message
            if how == "abstain":
                assert status.level == DiagnosticStatus.WARN and status.message.startswith("uncertain: success")
            else:
                assert status.level == DiagnosticStatus.ERROR and status.message != "success"
        assert ex.set_parameter("max_miss_rate", 0.0).successful
        ex.trigger("risk_off")
        v = values(ex.wait_verdict("risk_off", 20.0))
        assert "success_threshold" not in v and v["decided_by"] in ("confidence", "budget")
        assert not h.errors


def test_evaluate_adds_the_users_rate_to_the_risk_section(trained, tmp_path) -> None:
    args = [a for a in trained["args"] if a != "train"]
    assert cli_main(["evaluate", *args, "--report", str(tmp_path / "e.json"), "--html", str(tmp_path / "e.html"),
                     "--max-miss-rate", "0.15", "--risk-delta", "0.2"]) == 0
    r = json.loads((tmp_path / "e.json").read_text())["risk"]["svm"]
    assert r["max_miss_rate"] == 0.15 and r["delta"] == 0.2 and "0.15" in r["alphas"]
    assert all(lv["failures_needed"] == failures_needed(float(a), 0.2)
               for e in r["modes"] for a, lv in e["levels"].items())
    assert "α = 0.15 (yours)" in (tmp_path / "e.html").read_text()
