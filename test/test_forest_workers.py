"""The forest's worker processes (viewsel_ros.evaluate.forest_workers): the same outputs as one
process, bit for bit (fits, out-of-bag outputs, kept forests, heat maps); progress per forest;
an error of the data raised again in the caller with its message; a worker that dies named; and
a caller's unguarded script never re-run (the reason multiprocessing's spawn was not used)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from viewsel_ros.errors import DataError
from viewsel_ros.evaluate import forest_workers
from viewsel_ros.evaluate.cv import Ticker, make_splits, run_folds
from viewsel_ros.evaluate.deciders import forest_decider, forest_settings

from test_forest_scale import planted

REPO = Path(__file__).resolve().parents[1]


def three_views(m: int = 30) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    maps = [planted(m, s, C=6)[0].reshape(m, -1) for s in (20, 21, 22)]
    _, y = planted(m, 20, C=6)
    return np.stack(maps, axis=1), y, np.searchsorted(np.unique(y), y)


def test_workers_give_what_one_process_gives() -> None:
    X, y, y_idx = three_views()
    folds = list(make_splits(y, folds=3, repeats=1, seed=1))
    settings = forest_settings({"n_estimators": 5}, 3)
    ticks: list[tuple[int, int]] = []

    def run(jobs: int) -> tuple:
        ticker = Ticker(3 * len(folds), lambda d, t, _: ticks.append((d, t)), "forest")
        decider = forest_decider(settings, heat_trials=[0, 7], keep_models=True, tick=ticker)
        return run_folds(X, y, y_idx, 2, folds, decider, ["a", "b", "c"], None, "forest", jobs)

    one = run(1)
    assert ticks[-1] == (9, 9)
    ticks.clear()
    two = run(2)
    assert [d for d, _ in ticks] == list(range(1, 10))  # every forest ticked, in this process
    for v in range(3):
        for f in range(len(folds)):
            np.testing.assert_array_equal(one[0][v][f], two[0][v][f])
            np.testing.assert_array_equal(one[1][v][f], two[1][v][f])
            for key in ("oob", "proba"):
                np.testing.assert_array_equal(one[2][v][key][f], two[2][v][key][f])
            a, b = one[2][v]["models"][f].to_arrays(), two[2][v]["models"][f].to_arrays()
            assert a.keys() == b.keys()
            for key in a:
                np.testing.assert_array_equal(a[key], b[key])
        assert one[2][v]["oob_filled"] == two[2][v]["oob_filled"]
        assert one[2][v]["heat"].keys() == two[2][v]["heat"].keys() == {0, 7}
        for t in (0, 7):
            for i in range(2):
                np.testing.assert_array_equal(one[2][v]["heat"][t][i], two[2][v]["heat"][t][i])


def test_an_error_of_the_data_comes_back_with_its_message() -> None:
    X, y, y_idx = three_views()
    ones = np.flatnonzero(y_idx == 1)
    tr = np.concatenate([np.flatnonzero(y_idx == 0), ones[:1]])  # a training part with 1 trial of a class
    folds = [(tr, ones[1:])]
    decider = forest_decider(forest_settings({"n_estimators": 2}, 0))
    with pytest.raises(DataError) as serial:
        run_folds(X, y, y_idx, 2, folds, decider, ["a", "b", "c"], None, "forest", 1)
    with pytest.raises(DataError) as workers:
        run_folds(X, y, y_idx, 2, folds, decider, ["a", "b", "c"], None, "forest", 2)
    assert str(workers.value) == str(serial.value)
    assert "holds 1 trial(s) of class 'ok'" in str(workers.value) and "fix:" in str(workers.value)
    # the workers that reported it are still usable
    good = list(make_splits(y, folds=2, repeats=1, seed=0))
    run_folds(X, y, y_idx, 2, good, decider, ["a", "b", "c"], None, "forest", 2)


def test_a_worker_that_dies_is_named_and_replaced() -> None:
    X, y, y_idx = three_views()
    folds = list(make_splits(y, folds=3, repeats=1, seed=1))
    settings = forest_settings({"n_estimators": 3}, 0)

    def kill_one() -> None:  # the first forest done: one worker is killed mid-view
        forest_workers._POOL.workers[0].proc.kill()

    with pytest.raises(RuntimeError, match=r"forest worker process \(pid \d+\) exited with code -9 while fitting view"):
        run_folds(X, y, y_idx, 2, folds, forest_decider(settings, tick=kill_one), ["a", "b", "c"], None, "forest", 2)
    again = run_folds(X, y, y_idx, 2, folds, forest_decider(settings), ["a", "b", "c"], None, "forest", 2)
    serial = run_folds(X, y, y_idx, 2, folds, forest_decider(settings), ["a", "b", "c"], None, "forest", 1)
    for v in range(3):
        for f in range(3):
            np.testing.assert_array_equal(again[1][v][f], serial[1][v][f])


def test_an_unguarded_script_is_not_run_again(tmp_path) -> None:
    """A plain script (no ``if __name__ == "__main__":``) that evaluates a forest on 2 jobs runs its
    top level once: the workers import the package, not the script."""
    script = tmp_path / "plain.py"
    script.write_text(textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(REPO / "test")!r})
        print("top level ran", flush=True)
        from test_forest_scale import planted
        import numpy as np
        from viewsel_ros.evaluate.static import evaluate_static
        Xa, y = planted(24, 1, C=4)
        Xb, _ = planted(24, 2, C=4)
        X = np.stack([Xa.reshape(24, -1), Xb.reshape(24, -1)], axis=1)
        kw = dict(detector="forest", params={{"n_estimators": 3}}, folds=3, repeats=1, seed=0)
        a = evaluate_static(X, y, ["a", "b"], n_jobs=2, **kw)
        b = evaluate_static(X, y, ["a", "b"], n_jobs=1, **kw)
        print("same", a["per_view"] == b["per_view"] and a["static"] == b["static"], flush=True)
    """))
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.splitlines() == ["top level ran", "same True"], (proc.stdout, proc.stderr[-2000:])


def test_workers_import_the_callers_package_not_the_working_directorys(tmp_path, monkeypatch) -> None:
    """Run from a directory that holds another (here: broken) ``viewsel_ros``: the workers still
    import the caller's package (``python -P``: the working directory is not put on sys.path)."""
    other = tmp_path / "viewsel_ros"
    other.mkdir()
    (other / "__init__.py").write_text('raise ImportError("the checkout in the working directory was imported")\n')
    X, y, y_idx = three_views()
    folds = list(make_splits(y, folds=3, repeats=1, seed=1))
    decider = forest_decider(forest_settings({"n_estimators": 3}, 0))
    serial = run_folds(X, y, y_idx, 2, folds, decider, ["a", "b", "c"], None, "forest", 1)
    forest_workers._POOL.close()  # workers started from here on
    monkeypatch.chdir(tmp_path)
    two = run_folds(X, y, y_idx, 2, folds, decider, ["a", "b", "c"], None, "forest", 2)
    for v in range(3):
        for f in range(3):
            np.testing.assert_array_equal(two[1][v][f], serial[1][v][f])
