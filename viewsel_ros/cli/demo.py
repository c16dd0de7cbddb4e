"""`viewsel demo`: the main job, end to end, on the embedded default (the simulated MuJoCo rig).

1. simulate a training bag (insertion scene, physics-derived labels) — ``viewsel simulate``;
2. evaluate every view and the selection procedures (10 × 10 CV, nested) and train a bundle —
   ``viewsel train``, with the JSON and HTML report;
3. start the ``sim_rig`` node (fresh physics trials, a camera that goes to any pose) and the
   ``verifier`` node in this process (a private ROS context, real DDS on localhost), run N live
   trials through the rig's ``run_trial`` service and score each verdict against the true outcome;
4. print a table (trial, truth, verdict, IOV, OCV, views, latency) and the live accuracy.

``--detector forest`` trains the discriminative forest instead (2 repeats of 10-fold CV by default,
to stay within a few minutes: the forest grows one forest per view and fold) and saves the
verifier's live ``heatmap`` images of every verdict's OCV image in ``<out>/heatmaps/``.
"""

from __future__ import annotations

import os
import shutil
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from viewsel_ros.errors import ViewselError


@dataclass
class LiveRow:
    trial: str
    truth: str
    verdict: str
    level: str
    iov: str
    ocv: str
    views: str
    confidence: float
    latency_ms: float
    heatmap: str = ""

    @property
    def correct(self) -> bool:
        return self.verdict == self.truth


def run_demo(out: Path, trials: int = 40, seed: int = 0, live_trials: int = 10, detector: str = "svm",
             repeats: int | None = None, trees: int | None = None) -> int:
    from viewsel_ros.cli.summary import summarize_report
    from viewsel_ros.fsutil import write_json
    from viewsel_ros.progress import ProgressBar
    from viewsel_ros.viz.report import write_html
    from viewsel_ros.sim.generate import generate, sidecar_paths
    from viewsel_ros.training import LoadOptions, default_cache_dir, detector_names, kinds_for, load_dataset, train

    detectors = detector_names(detector)
    forest = "forest" in detectors
    repeats = int(repeats) if repeats is not None else (2 if forest else 10)

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    print(f"viewsel demo: MuJoCo insertion rig, {trials} training trials × 21 views → train → "
          f"{live_trials} live trials through the sim_rig and verifier nodes.\n"
          f"It takes about 1-2 minutes on 2 cores (plus building .venv the first time); output in {out}/",
          flush=True)
    t_start = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    bag = out / "train_bag"
    for p in (bag, *sidecar_paths(bag)):
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
    print("\n[1/4] simulating the training bag", flush=True)
    bar = ProgressBar("simulate")
    try:
        gen = generate("insertion", trials, bag, seed=seed, progress=bar)
    finally:
        bar.close()
    print(gen.summary(), flush=True)

    print(f"\n[2/4] features, cross-validation ({repeats} × 10-fold: static, active, fallback) and training "
          f"({', '.join(detectors)})", flush=True)
    bar = ProgressBar("features")
    try:
        loaded = load_dataset(LoadOptions(bags=[bag], views=gen.views_file, cache_dir=default_cache_dir(),
                                          kinds=kinds_for(detectors)), progress=bar)
    finally:
        bar.close()
    bar = ProgressBar("cross-validation")
    try:
        model_dir, report = train(loaded, out / "model", seed=seed, force=True, repeats=repeats,
                                  detector=",".join(detectors),
                                  forest_params={"n_estimators": int(trees)} if trees else None, progress=bar)
    finally:
        bar.close()
    write_json(out / "report.json", report)
    write_html(out / "report.html", report, loaded.config, loaded.dataset.examples,
               title="viewsel report — simulated insertion rig (demo)")
    print(summarize_report(report), flush=True)
    print(f"bundle: {model_dir}\nreport: {out / 'report.json'}, {out / 'report.html'}", flush=True)

    print(f"\n[3/4] live: sim_rig + verifier, {live_trials} fresh trials (seed {seed + 1})", flush=True)
    heat_dir = out / "heatmaps"
    if heat_dir.exists():
        shutil.rmtree(heat_dir)
    rows = run_live(model_dir, live_trials=live_trials, seed=seed + 1, heatmap_dir=heat_dir)

    print("\n[4/4] results", flush=True)
    print(format_table(rows))
    n_ok = sum(r.correct for r in rows)
    print(f"\nlive accuracy: {n_ok}/{len(rows)} = {100 * n_ok / max(1, len(rows)):.0f} % "
          f"(fresh trials, a single run: with {len(rows)} trials one mistake is {100 / max(1, len(rows)):.0f} points)")
    if any(r.heatmap for r in rows):
        print(f"heat maps of the OCV images (the verifier's 'heatmap' topic): {heat_dir}/")
    print(f"demo finished in {time.perf_counter() - t_start:.0f} s", flush=True)
    return 0


def format_table(rows: list[LiveRow]) -> str:
    head = f"{'trial':<10} {'truth':<8} {'verdict':<8} {'ok':<3} {'IOV':<8} {'OCV':<8} {'views':<24} {'conf':>5} {'latency':>9}"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r.trial:<10} {r.truth:<8} {r.verdict or r.level:<8} {'✓' if r.correct else '✗':<3} "
                     f"{r.iov or '-':<8} {r.ocv or '-':<8} {r.views:<24} {r.confidence:5.2f} {r.latency_ms:7.0f} ms")
    return "\n".join(lines)


def run_live(model_dir: Path, *, live_trials: int, seed: int, scene: str = "insertion",
             timeout_s: float = 60.0, heatmap_dir: Path | None = None) -> list[LiveRow]:
    """Run ``live_trials`` simulated trials through the verifier; returns one row per trial.

    With ``heatmap_dir`` and a forest bundle, the verifier's ``heatmap`` image of each verdict
    (matched by the OCV image's stamp) is saved as ``<heatmap_dir>/<trial>_<ocv>.png``.

    Raises:
        ViewselError: a node cannot start, or a trial gets no verdict in ``timeout_s``.
    """
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Image
    from std_srvs.srv import Trigger

    from viewsel_ros.nodes.harness import LiveHarness
    from viewsel_ros.nodes.ros import EVENT_QOS
    from viewsel_ros.nodes.sim_rig import SimRigNode
    from viewsel_ros.nodes.verifier import VerifierNode

    rows: list[LiveRow] = []
    with LiveHarness() as h:
        rig = SimRigNode(context=h.context, parameter_overrides=[
            Parameter("scene", value=scene), Parameter("seed", value=int(seed))])
        verifier = VerifierNode(context=h.context, parameter_overrides=[
            Parameter("model_dir", value=str(model_dir)), Parameter("camera_topic", value="camera/image")])
        client = Node("viewsel_demo", context=h.context)
        h.spin(rig)
        h.spin(verifier)
        h.spin(client)
        verdicts: dict[str, DiagnosticStatus] = {}
        arrived = threading.Condition()

        def on_verdict(msg: DiagnosticStatus) -> None:
            with arrived:
                verdicts[msg.name] = msg
                arrived.notify_all()

        client.create_subscription(DiagnosticStatus, "verdict", on_verdict, EVENT_QOS)
        heatmaps: dict[int, Image] = {}
        if heatmap_dir is not None and verifier.model.has_heatmaps:
            def on_heatmap(msg: Image) -> None:
                with arrived:
                    heatmaps[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = msg
                    arrived.notify_all()

            from viewsel_ros.nodes.verifier import HEATMAP_QOS

            client.create_subscription(Image, "heatmap", on_heatmap, HEATMAP_QOS)
        run_trial = client.create_client(Trigger, "run_trial")
        if not run_trial.wait_for_service(timeout_sec=20.0):
            raise ViewselError("sim_rig", "the run_trial service did not appear", "check the sim_rig log above")
        for i in range(live_trials):
            future = run_trial.call_async(Trigger.Request())
            deadline = time.monotonic() + timeout_s
            while not future.done() and time.monotonic() < deadline:
                time.sleep(0.01)
            reply = future.result() if future.done() else None
            if reply is None or not reply.success:
                raise ViewselError("sim_rig", f"run_trial failed: {reply.message if reply else 'no answer'}", "")
            fields = dict(kv.split("=", 1) for kv in reply.message.split() if "=" in kv)
            trial, truth = fields["trial"], fields["truth"]
            with arrived:
                arrived.wait_for(lambda: f"viewsel/{trial}" in verdicts, timeout=timeout_s)
                status = verdicts.get(f"viewsel/{trial}")
            if status is None:
                raise ViewselError("verifier", f"no verdict for {trial} within {timeout_s:.0f} s", "")
            v = {kv.key: kv.value for kv in status.values}
            level = {DiagnosticStatus.OK: "OK", DiagnosticStatus.ERROR: "ERROR", DiagnosticStatus.WARN: "WARN",
                     DiagnosticStatus.STALE: "STALE"}[status.level]
            row = LiveRow(trial=trial, truth=truth, verdict=v.get("outcome", ""), level=level, iov=v.get("iov", ""),
                          ocv=v.get("ocv", ""), views=v.get("views_used", ""),
                          confidence=float(v.get("confidence", 0.0) or 0.0),
                          latency_ms=float(v.get("latency_ms", 0.0) or 0.0))
            if heatmap_dir is not None and verifier.model.has_heatmaps and row.ocv:
                row.heatmap = _save_heatmap(heatmaps, arrived, int(v.get(f"stamp_{row.ocv}", 0) or 0),
                                            heatmap_dir / f"{trial}_{row.ocv}.png")
            rows.append(row)
            print(f"  {trial}: truth {truth:<8} verdict {row.verdict or level:<8} "
                  f"({'right' if row.correct else 'wrong'}; {row.latency_ms:.0f} ms)", flush=True)
        if h.errors:
            print("\n".join(h.errors), file=sys.stderr)
    return rows


def _save_heatmap(heatmaps: dict, arrived: threading.Condition, stamp: int, path: Path,
                  timeout_s: float = 10.0) -> str:
    """Wait for the heat map stamped ``stamp`` and write it as PNG; "" if none came."""
    from viewsel_ros.vision.overlay import write_png
    from viewsel_ros.nodes.ros import image_to_rgb

    with arrived:
        arrived.wait_for(lambda: stamp in heatmaps, timeout=timeout_s)
        msg = heatmaps.pop(stamp, None)
    if msg is None:
        return ""
    return str(write_png(path, image_to_rgb(msg)))
