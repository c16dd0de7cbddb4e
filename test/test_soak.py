"""Soak (issue 4): 1,000 verifications through the replay rig, with no error and flat memory.

One process, private Context: the replay rig (moving camera, 100 Hz, looping over a drawn bag) serves
``request_pose`` and ``next_trial``; the verifier (a bundle trained on *other* trials of the same drawn
rig) is driven through its ``verify`` service. The driver is ``bench/bench_soak.py`` (which also prints
the figures); here correctness and memory are asserted, never speed. The bench trains and soaks on
the same bag; here its ``make_bundle`` is wrapped so that the rig plays held-out trials instead.
"""

from __future__ import annotations

import asyncio
import json
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

import bench_soak  # noqa: E402
from bench_soak import run_soak  # noqa: E402

N = 1000
WARMUP = 100
#: RSS growth between the end of the warm-up and the end that still counts as flat
FLAT_MB = 30.0
#: held-out trials the rig loops over (a divisor of N and WARMUP: every trial is verified N / 50 times
#: in the measured part, so the soak's accuracy is that of the 50 distinct trials)
HELD_OUT = 50
HELD_OUT_SEED = 1  # the bench trains on seed 0


def _held_out(made: dict):
    """bench_soak.make_bundle, then a second drawn bag of the same views (another seed) for the rig."""
    from viewsel_ros.contract import ViewsConfig
    from viewsel_ros.sim.drawn.rig import default_views, write_drawn_bag

    train_bundle = bench_soak.make_bundle

    def make(workdir: Path, trials: int = 20, seed: int = 0) -> tuple[Path, Path, Path]:
        train_bag, views_file, model = train_bundle(workdir, trials=trials, seed=seed)
        assert seed != HELD_OUT_SEED
        bag = workdir / "held_out"
        # the views bench_soak.make_bundle records (3 posed views, no occlusion), checked against its file
        config, states = write_drawn_bag(bag, trials=HELD_OUT, seed=HELD_OUT_SEED, occlusion_rate=0.0,
                                         views=default_views(n_rings=1, per_ring=3, generic=False))
        assert config.to_dict() == ViewsConfig.load(views_file).to_dict(), "not the views the bundle knows"
        made.update(train_bag=train_bag, bag=bag, views=views_file, model=model, states=states)
        return bag, views_file, model

    return make


def _offline_verdicts(made: dict) -> tuple[str, list[tuple[str, str, str]]]:
    """The bundle's default mode (the verifier's) and (trial, truth, outcome) of each held-out trial,
    verified outside ROS with the recorded images by the procedure the node runs, in that mode."""
    from viewsel_ros.bundle import load_model
    from viewsel_ros.contract import ViewsConfig
    from viewsel_ros.io.bags import TrialReader
    from viewsel_ros.runtime.verify import verify

    model = load_model(made["model"])
    out = []
    for trial in TrialReader(made["bag"], ViewsConfig.load(made["views"])):
        async def acquire(view: str, images=trial.images):
            return images[view]

        verdict = asyncio.run(verify(model, acquire, trial=trial.trial_id, mode=model.default_mode))
        out.append((trial.trial_id, trial.label, verdict.outcome))
    return model.default_mode, out


def test_soak_1000_verifications_through_the_replay_rig(tmp_path: Path, monkeypatch) -> None:
    from rigs import chance_passes, fewest_right, nested_accuracy

    from viewsel_ros.bundle import Bundle

    made: dict = {}
    monkeypatch.setattr(bench_soak, "make_bundle", _held_out(made))
    out = run_soak(tmp_path, n=N, warmup=WARMUP, rate_hz=100.0, moving=True)
    print("\nsoak:", json.dumps(out))
    assert made["bag"] != made["train_bag"], "the rig must play the held-out bag"
    assert out["spin_errors"] == [], "a callback raised in a spin thread"
    assert out["n_failures"] == 0, out["failures"]
    assert sum(out["outcomes"].values()) == N
    levels = out["verdict_levels"]
    assert set(levels) <= {"OK", "ERROR"}, f"STALE/WARN verdicts: {levels}"
    assert sum(levels.values()) == N + WARMUP, f"every verification publishes one verdict: {levels}"
    assert out["rss_mb"]["growth"] < FLAT_MB, f"memory is not flat: {out['rss_mb']}"

    # Every live verdict is the one the same model gives the trial's recorded images: a verdict about
    # another trial's images (or a stale one) would change the count right. N / HELD_OUT passes over the
    # trials, so the live accuracy is exactly the offline accuracy of the held-out trials.
    mode, offline = _offline_verdicts(made)
    assert [t for t, *_ in offline] == [f"trial_{i:04d}" for i in range(HELD_OUT)]
    right = sum(truth == outcome for _, truth, outcome in offline)
    assert out["accuracy"] == pytest.approx(right / HELD_OUT, abs=1e-4), (out["accuracy"], offline)
    assert out["outcomes"] == {c: N // HELD_OUT * sum(o == c for *_, o in offline)
                               for c in {o for *_, o in offline}}

    # How many held-out trials must be right: they are new draws of the drawn rig the bundle was trained on,
    # so each is right with the bundle's nested CV accuracy p (its default mode, from the manifest's
    # training summary) and the number right of the n = 50 distinct trials is ~ Binomial(n, p).
    # fewest_right requires the largest k with P(Binomial(n, p) < k) <= 1e-3 (p with half a trial added to
    # each side, see rigs.fewest_right): the bench's bundle chooses active (budget 1) with p = 0.95 of 20
    # trials -> p' = 0.929, so k = 40 of 50 (80 %), where a coin flip would get 25 +- 3.5.
    p, trials = nested_accuracy(Bundle.load(made["model"]), mode)
    need = fewest_right(HELD_OUT, p, trials)
    assert chance_passes(HELD_OUT, need) < 0.01, f"nested accuracy {p:.3f}: a bound of {need} means nothing"
    assert right >= need, (f"{right}/{HELD_OUT} held-out trials right; nested CV {p:.3f} on {trials} trials "
                           f"makes fewer than {need} a 1e-3 event")
