"""Soak: many verifications through the replay rig — time per verification, memory, errors.

Run: ``.venv/bin/python bench/bench_soak.py [--n 1000] [--warmup 100] [--rate 100] [--fixed]``.

In one process (private rclpy Context, one executor thread per node): a model bundle is trained on
a drawn-rig bag (20 trials, 3 views, 320x240), the replay rig plays that bag in a loop (moving
camera serving ``request_pose``, or a fixed rig with ``--fixed``) at ``--rate`` Hz, the verifier
loads the bundle, and an executive per verification calls the rig's ``next_trial`` (the answer
carries the recorded ``truth``) and then the verifier's ``verify``. Prints wall time, the
per-verification time (p50/p95; next_trial + verify, and the next_trial part alone), RSS after the warm-up and at the end, the verdict levels and the
accuracy against the recorded outcomes. ``test/test_soak.py`` runs the same :func:`run_soak`.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any, Callable

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 90))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def rss_mb() -> float:
    """This process's resident set size (VmRSS) in MB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def make_bundle(workdir: Path, trials: int = 20, seed: int = 0) -> tuple[Path, Path, Path]:
    """A drawn-rig bag with 3 posed views, its views file and a bundle trained on it."""
    from viewsel_ros.sim.drawn.rig import default_views, write_drawn_bag
    from viewsel_ros.training import LoadOptions, load_dataset, train

    bag = workdir / "drawn"
    config, _ = write_drawn_bag(bag, trials=trials, seed=seed,
                                views=default_views(n_rings=1, per_ring=3, generic=False), occlusion_rate=0.0)
    views_file = workdir / "views.yaml"
    config.save(views_file)
    loaded = load_dataset(LoadOptions(bags=[bag], views=views_file, cache_dir=workdir / "cache"))
    model, _ = train(loaded, workdir / "model", folds=5, repeats=1, seed=seed)
    return bag, views_file, model


def _percentile(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(round(q / 100 * (len(s) - 1))))] if s else float("nan")


def run_soak(workdir: Path, n: int = 1000, warmup: int = 100, rate_hz: float = 100.0, moving: bool = True,
             progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Run ``n`` verifications (after ``warmup`` more) through the replay rig; returns the figures.

    Raises:
        AssertionError: a service did not come up or answer within its timeout.
    """
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger

    from viewsel_ros.nodes.replay_rig import ReplayRigNode
    from viewsel_ros.nodes.ros import EVENT_QOS
    from viewsel_ros.nodes.verifier import VerifierNode

    t_setup = time.perf_counter()
    bag, views_file, model = make_bundle(workdir)
    train_s = time.perf_counter() - t_setup
    ctx = Context()
    rclpy.init(context=ctx)
    executors: list[Any] = []
    threads: list[threading.Thread] = []
    nodes: list[Any] = []
    errors: list[str] = []

    def spin(node: Any) -> None:
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)

        def run() -> None:
            try:
                ex.spin()
            except ExternalShutdownException:
                pass
            except BaseException as exc:
                errors.append(f"{node.get_name()}: {type(exc).__name__}: {exc}")

        th = threading.Thread(target=run, daemon=True)
        nodes.append(node)
        executors.append(ex)
        threads.append(th)
        th.start()

    try:
        rig_params = dict(bags=[str(bag)], views_file=str(views_file), rate_hz=float(rate_hz), loop=True)
        ver_params: dict[str, Any] = dict(model_dir=str(model), image_timeout_s=2.0, pose_timeout_s=5.0)
        if moving:
            rig_params["camera_topic"] = ver_params["camera_topic"] = "/soak/camera"
        spin(ReplayRigNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in rig_params.items()]))
        spin(VerifierNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in ver_params.items()]))
        exe = Node("soak_executive", context=ctx)
        levels: Counter[bytes] = Counter()
        exe.create_subscription(DiagnosticStatus, "verdict", lambda m: levels.update([m.level]), EVENT_QOS)
        spin(exe)
        next_trial = exe.create_client(Trigger, "next_trial")
        verify = exe.create_client(Trigger, "verify")
        for c in (next_trial, verify):
            assert c.wait_for_service(timeout_sec=20), f"service {c.srv_name} not available"

        def call(client: Any) -> Any:
            fut = client.call_async(Trigger.Request())
            deadline = time.monotonic() + 30
            while not fut.done():
                if time.monotonic() > deadline:
                    raise AssertionError(f"{client.srv_name}: no answer within 30 s")
                time.sleep(0.0005)
            return fut.result()

        times: list[float] = []
        t_next: list[float] = []
        outcomes: Counter[str] = Counter()
        failures: list[str] = []
        correct = 0
        rss_warm = rss_start = rss_mb()
        t_start = time.perf_counter()
        total = warmup + n
        for i in range(total):
            if i == warmup:
                rss_warm = rss_mb()
                t_start = time.perf_counter()
                times.clear()
                t_next.clear()
                outcomes.clear()
                failures.clear()
                correct = 0
            t0 = time.perf_counter()
            started = call(next_trial)
            t_next.append(time.perf_counter() - t0)
            if not started.success:
                failures.append(f"next_trial: {started.message}")
                continue
            truth = dict(re.findall(r"(\w+)=(\S+)", started.message)).get("truth", "")
            answer = call(verify)
            times.append(time.perf_counter() - t0)
            head = answer.message.split(" ", 1)[0]
            if head in ("stale:", "abstain:"):
                failures.append(answer.message)
                outcomes[head.rstrip(":")] += 1
                continue
            outcomes[head] += 1
            correct += int(head == truth)
            if progress is not None and (i + 1) % 100 == 0:
                progress(i + 1, total)
        seconds = time.perf_counter() - t_start
        deadline = time.monotonic() + 5
        while sum(levels.values()) < total and time.monotonic() < deadline:
            time.sleep(0.01)
        rss_end = rss_mb()
        done = max(1, len(times))
        names = {DiagnosticStatus.OK: "OK", DiagnosticStatus.WARN: "WARN", DiagnosticStatus.ERROR: "ERROR",
                 DiagnosticStatus.STALE: "STALE"}
        return {
            "n": n, "warmup": warmup, "mode": "moving" if moving else "fixed", "rate_hz": rate_hz,
            "train_s": round(train_s, 2), "seconds": round(seconds, 2),
            "per_verification_ms": {"p50": round(1e3 * _percentile(times, 50), 2),
                                    "p95": round(1e3 * _percentile(times, 95), 2),
                                    "max": round(1e3 * max(times, default=float("nan")), 2),
                                    "next_trial_p50": round(1e3 * _percentile(t_next, 50), 2)},
            "rss_mb": {"start": round(rss_start, 1), "after_warmup": round(rss_warm, 1), "end": round(rss_end, 1),
                       "growth": round(rss_end - rss_warm, 1)},
            "outcomes": dict(outcomes), "accuracy": round(correct / done, 4),
            "verdict_levels": {names.get(k, repr(k)): v for k, v in levels.items()},
            "failures": failures[:10], "n_failures": len(failures), "spin_errors": errors,
        }
    finally:
        for ex in executors:
            ex.shutdown(timeout_sec=5)
        for th in threads:
            th.join(timeout=10)
        for node in nodes:
            node.destroy_node()
        rclpy.shutdown(context=ctx)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000, help="verifications measured")
    ap.add_argument("--warmup", type=int, default=100, help="verifications before measuring")
    ap.add_argument("--rate", type=float, default=100.0, help="replay rig image rate (Hz)")
    ap.add_argument("--fixed", action="store_true", help="fixed rig instead of a moving camera")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = run_soak(Path(tmp), n=args.n, warmup=args.warmup, rate_hz=args.rate, moving=not args.fixed,
                       progress=lambda i, t: print(f"  {i}/{t}", file=sys.stderr, flush=True))
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
