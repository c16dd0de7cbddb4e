"""Soak (issue 4): 1,000 verifications through the replay rig, with no error and flat memory.

One process, private Context: the replay rig (moving camera, 100 Hz, looping over a 20-trial drawn
bag) serves ``request_pose`` and ``next_trial``; the verifier (a bundle trained on that bag) is
driven through its ``verify`` service. The driver is ``bench/bench_soak.py`` (which also prints the
figures); here only correctness and memory are asserted, never speed.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from bench_soak import run_soak  # noqa: E402

N = 1000
WARMUP = 100
#: RSS growth between the end of the warm-up and the end that still counts as flat
FLAT_MB = 30.0


def test_soak_1000_verifications_through_the_replay_rig(tmp_path: Path) -> None:
    out = run_soak(tmp_path, n=N, warmup=WARMUP, rate_hz=100.0, moving=True)
    print("\nsoak:", json.dumps(out))
    assert out["spin_errors"] == [], "a callback raised in a spin thread"
    assert out["n_failures"] == 0, out["failures"]
    assert sum(out["outcomes"].values()) == N
    levels = out["verdict_levels"]
    assert set(levels) <= {"OK", "ERROR"}, f"STALE/WARN verdicts: {levels}"
    assert sum(levels.values()) == N + WARMUP, f"every verification publishes one verdict: {levels}"
    # the bundle was trained on these very trials: a verdict about the wrong trial's images would show
    assert out["accuracy"] >= 0.9, out
    assert out["rss_mb"]["growth"] < FLAT_MB, f"memory is not flat: {out['rss_mb']}"
