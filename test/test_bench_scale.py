"""bench/bench_scale.py end to end at its smallest configuration (the real recorder, reader, CNN,
evaluation and forest, each stage in its own subprocess), plus its growth-exponent fit and its
refusal of bad options. Timing figures are not checked (they belong to the benchmark)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / "bench" / "bench_scale.py"
sys.path.insert(0, str(REPO / "bench"))

import bench_scale  # noqa: E402
import pytest  # noqa: E402


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(BENCH), *args], capture_output=True, text=True, timeout=580)


@pytest.mark.timeout(600)  # ~15 s of CPU in 7 processes; more wall time when others share the cores
def test_smallest_configuration_end_to_end(tmp_path: Path) -> None:
    work = tmp_path / "work"
    # every stage but `fold` (one outer fold of the evaluate stage's own work), to keep the suite short
    proc = run("--sizes", "8,12", "--stages", "read,evaluate,forest", "--repeats", "1", "--folds", "2", "--trees", "2",
               "--workdir", str(work))
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads((work / "scale.json").read_text())
    assert summary["sizes"] == [8, 12] and summary["stages"] == ["read", "evaluate", "forest"]
    for size in ("8", "12"):
        res = summary["results"][size]
        assert res["recording"]["images"] == int(size) * bench_scale.VIEWS
        read, ev, forest = res["read"], res["evaluate"], res["forest"]
        for stage in (read, ev, forest):
            assert "error" not in stage, stage
            assert stage["peak_mb"] >= stage["base_mb"] > 0
            assert len(stage["load_before"]) == 3
        assert read["images"] == int(size) * bench_scale.VIEWS
        assert all(st["cpu_s"] > 0 for st in (read, ev))
        assert 0 < read["seconds"] and 0 < ev["seconds"]
        assert 0.0 <= ev["figures"]["static"] <= 1.0 and ev["figures"]["mode"] in ("static", "active", "active+fallback")
        assert set(forest["fit_s"]) == {"1", "2"} and forest["per_tree_s"] == forest["seconds"]
        assert ev["protocol"] == {"repeats": 1, "folds": 2, "trees": 2}
    for stage in ("read", "evaluate"):
        e = summary["exponents"][stage]
        assert e["sizes"] == [8, 12] and math.isfinite(e["time"])
    assert (work / "scale.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(work.glob("cold_cache_*")), "the cold feature cache is removed after the read stage"
    assert "growth exponents" in proc.stdout


def test_growth_exponent_is_the_log_log_slope() -> None:
    xs = [40, 160, 640, 2000]
    assert math.isclose(bench_scale.slope(xs, [3.0 * x ** 1.5 for x in xs]), 1.5)
    assert math.isclose(bench_scale.slope(xs, [7.0] * 4), 0.0, abs_tol=1e-12)
    assert bench_scale.slope([40], [1.0]) is None  # one point has no slope
    assert bench_scale.slope([40, 160], [1.0, None]) is None


def test_bad_options_are_refused(tmp_path: Path) -> None:
    proc = run("--stages", "read,train", "--workdir", str(tmp_path))
    assert proc.returncode == 2 and "--stages: unknown stage(s) ['train']" in proc.stderr
    proc = run("--sizes", "6,12", "--folds", "10", "--workdir", str(tmp_path))
    assert proc.returncode == 2 and "6 trials cannot hold 10 trials of each class" in proc.stderr
    proc = run("--sizes", "forty", "--workdir", str(tmp_path))
    assert proc.returncode == 2 and "--sizes: expected comma-separated integers" in proc.stderr
