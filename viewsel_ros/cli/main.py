"""The ``viewsel`` command: argument parsing and progress display only; every verb calls the core.

Verbs: ``inspect``, ``train``, ``evaluate``, ``heatmap``, ``simulate``, ``node``, ``demo``. Exit status 0 on success, 2 with a
one-line error (where, problem, fix) on bad input, 130 on Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Sequence

from viewsel_ros.errors import ConfigError, ViewselError
from viewsel_ros.cli.summary import summarize_report
from viewsel_ros.fsutil import write_json
from viewsel_ros.progress import ProgressBar
from viewsel_ros.training import AUTO_FEATURES, check_backbone_names

log = logging.getLogger("viewsel_ros")


def _add_data_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 directories (MCAP or sqlite3) or .mcap files")
    p.add_argument("--views", metavar="FILE", help="views file (YAML); default: every image topic is a view")
    p.add_argument("--labels", metavar="CSV", help="sidecar CSV 'trial,label' overriding the outcome topic")
    p.add_argument("--strict", action="store_true", help="a trial with a missing view or label is an error")
    p.add_argument("--backbone", default=None, metavar="NAME",
                   help="CNN backbone: efficientnet_lite0 (default; 224 px) or efficientnet_lite2 (260 px, about "
                        "2.1x the CPU time per image), or a comma list of both: every backbone x --features kind is "
                        "scored on the same splits (the report's ablation table; train keeps the nested choice); "
                        "the bundle records the one kept and the verifier runs it")
    p.add_argument("--cache", metavar="DIR", default=None,
                   help="feature cache directory (default $VIEWSEL_CACHE or ~/.cache/viewsel_ros/features)")
    p.add_argument("--no-cache", action="store_true", help="do not read or write the feature cache")
    p.add_argument("--folds", type=int, default=10, help="k of k-fold CV (default 10)")
    p.add_argument("--repeats", type=int, default=10, help="repeats of k-fold CV (default 10)")
    p.add_argument("--seed", type=int, default=0, help="seed of the CV splits and detectors (default 0)")
    p.add_argument("--threads", type=int, default=2, help="onnxruntime threads (default 2)")
    p.add_argument("--providers", default="cpu", metavar="LIST",
                   help="onnxruntime execution providers of the backbone, in order of preference: cpu, cuda, "
                        "tensorrt, comma separated (e.g. cuda,cpu; the CPU is always the last fallback; default cpu)")
    p.add_argument("--static-only", action="store_true", help="skip the two-stage active selection")
    p.add_argument("--max-views", type=int, default=3,
                   help="largest fallback budget (images classified per verification) the mode choice may pick "
                        "(default 3; every budget is still evaluated and reported)")
    p.add_argument("--trees", type=int, default=None, metavar="N",
                   help="trees of the discriminative forest (default 100, the paper's; fewer for a quick look)")
    p.add_argument("--align", choices=("translation", "euclidean"), default=None,
                   help="register each view's images to a reference (ECC) and crop them to the common area "
                        "before features; stored in the bundle, applied to live images (default: off)")
    p.add_argument("--align-trials", type=int, default=60, metavar="N",
                   help="trials the alignment reference and crop are chosen from (default 60)")
    p.add_argument("--max-miss-rate", type=float, default=0.0, metavar="A",
                   help="largest acceptable fraction of failed trials called success: the success threshold is "
                        "chosen so that this holds with probability 1 - delta (Learn then Test); train stores it "
                        "in the bundle, evaluate adds it to the report's risk section (default 0 = off)")
    p.add_argument("--max-error", type=float, default=None, metavar="E",
                   help="with --max-miss-rate: also bound the error among the verdicts given (default: not bounded)")
    p.add_argument("--risk-delta", type=float, default=None, metavar="D",
                   help="the risk guarantees hold with probability 1 - D over the training trials (default 0.1)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="viewsel", description=(
        "Viewpoint selection for visual failure detection: learn from recorded multi-view trials "
        "which view tells success from failure best, and verify outcomes on the robot."))
    parser.add_argument("-v", "--verbose", action="store_true", help="log details")
    sub = parser.add_subparsers(dest="verb", required=True, metavar="VERB")

    p = sub.add_parser("inspect", help="what a recording holds: topics, types, counts, trials, labels, problems")
    p.add_argument("bags", nargs="+", metavar="BAG")
    p.add_argument("--views", metavar="FILE")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")

    p = sub.add_parser("train", help="train a model bundle from recordings")
    _add_data_args(p)
    p.add_argument("--out", required=True, metavar="DIR", help="bundle directory to write")
    p.add_argument("--force", action="store_true", help="replace an existing bundle at --out")
    p.add_argument("--features", default="pooled",
                   help="feature kind: pooled, pyramid, a mid-level stage (stage1 .. stage7) or vector kinds joined "
                        "with + (e.g. pooled+stage6); a comma list of kinds, or auto (" + ", ".join(AUTO_FEATURES)
                        + "), to choose among them (and the --backbone list) by nested CV (default pooled)")
    p.add_argument("--detector", default="svm",
                   help="per-view detector: svm (linear SVM on pooled CNN features), forest (discriminative "
                        "random forest on the CNN's feature map; heat maps), or all (both evaluated on the same "
                        "splits, the better kept) (default svm)")
    p.add_argument("--report", metavar="FILE.json", help="also write the CV report")
    p.add_argument("--novelty-quantile", type=float, default=0.99, metavar="Q",
                   help="per view, images scoring above this quantile of the training images' out-of-fold novelty "
                        "scores are unfamiliar: the verifier does not trust them (default 0.99: about 1 %% of normal "
                        "images; 0 = no novelty check)")
    p.add_argument("--novelty-turns", type=int, default=0, metavar="N",
                   help="also teach every view's novelty check what a bumped camera looks like: each training image "
                        "turned N times by a synthetic 5-10 degree camera rotation (README 'Abstaining on the "
                        "unfamiliar': camera bump AUROC 0.74 -> 0.91 at N=4, N more backbone passes per image; "
                        "default 0 = off)")

    p = sub.add_parser("evaluate", help="cross-validate every view and the selection procedure")
    _add_data_args(p)
    p.add_argument("--report", required=True, metavar="FILE.json", help="where to write the JSON report")
    p.add_argument("--features", default="pooled",
                   help="pooled, pyramid, a stage (stage1 .. stage7), a + join (pooled+stage6), a comma list "
                        "of kinds to compare on the same splits (with a --backbone list: every backbone x kind; the "
                        "report's ablation table), or auto (" + ", ".join(AUTO_FEATURES) + ") (default pooled)")
    p.add_argument("--detector", default="svm",
                   help="svm, forest, all, or a comma list, scored on the same splits (default svm)")
    p.add_argument("--html", metavar="FILE.html", help="also write a self-contained HTML page of the report")
    p.add_argument("--bundle", metavar="MODEL", default=None,
                   help="also score the trials' novelty against this model bundle (per view: scores, the fraction "
                        "above its threshold, the trials flagged; the report's 'novelty'): check new recordings "
                        "before trusting a model on them")

    p = sub.add_parser("heatmap", help="PNG heat maps of a forest bundle's detectors over recorded trials, per view",
                       description="For every trial and view: the discriminative forest's heat map over the pixels "
                                   "its detector saw, DIR/<view>/<trial>.png (one colour scale per view), "
                                   "DIR/heatmaps.json and a gallery DIR/index.html.")
    p.add_argument("bundle", metavar="BUNDLE", help="model bundle directory (trained with --detector forest)")
    p.add_argument("bags", nargs="+", metavar="BAG", help="recordings to draw (read with the bundle's views)")
    p.add_argument("--out", required=True, metavar="DIR", help="directory to write (new, or an earlier heat-map DIR)")
    p.add_argument("--views", metavar="V1,V2", help="comma list of view names (default every view, best first)")
    p.add_argument("--limit", type=int, metavar="N", help="draw only the first N trials")
    p.add_argument("--class", dest="class_", metavar="NAME",
                   help="class whose probability weighs the patches (default each image's predicted class)")
    p.add_argument("--labels", metavar="CSV", help="sidecar CSV 'trial,label' overriding the outcome topic")
    p.add_argument("--strict", action="store_true", help="a trial with a missing view or label is an error")
    p.add_argument("--threads", type=int, default=2, help="onnxruntime threads (default 2)")
    p.add_argument("--providers", default="cpu", metavar="LIST",
                   help="onnxruntime execution providers of the backbone, in order of preference: cpu, cuda, "
                        "tensorrt, comma separated (e.g. cuda,cpu; the CPU is always the last fallback; default cpu)")

    p = sub.add_parser("simulate", help="generate a training bag from the MuJoCo simulated rig")
    from viewsel_ros.sim.generate import add_arguments

    add_arguments(p)

    p = sub.add_parser("node", help="run a ROS node (same main() as `ros2 run viewsel_ros NAME`)",
                       description="Run a node in this environment, e.g. "
                                   "`viewsel node verifier --ros-args -p model_dir:=model/`.")
    p.add_argument("name", choices=sorted(NODES), help="the node")
    p.add_argument("ros_args", nargs=argparse.REMAINDER, help="--ros-args ... (passed to rclpy)")

    p = sub.add_parser("demo", help="the end-to-end demo on the embedded default data")
    p.add_argument("--out", default="demo_out", metavar="DIR", help="working directory (default ./demo_out)")
    p.add_argument("--trials", type=int, default=40, help="training trials to simulate (default 40)")
    p.add_argument("--live", type=int, default=10, help="live trials through the verifier (default 10)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--detector", default="svm",
                   help="svm, forest (the live heat maps are saved in DIR/heatmaps/) or all (default svm)")
    p.add_argument("--repeats", type=int, default=None,
                   help="repeats of 10-fold CV (default 10; 2 with the forest, to stay within minutes)")
    p.add_argument("--trees", type=int, default=None, metavar="N", help="forest trees (default 100)")
    return parser


def _backbones(text: str | None) -> list[str]:
    """``--backbone`` as a list of backbone names (None: the default), checked before any work."""
    from viewsel_ros.vision.backbone import DEFAULT_BACKBONE, get_spec

    names = [b.strip() for b in (text or DEFAULT_BACKBONE).split(",") if b.strip()]
    check_backbone_names(names, text)
    for b in names:
        get_spec(b, where="--backbone")
    return names


def _kinds(text: str, backbones: Sequence[str]) -> list[str]:
    """``--features`` as a list of kinds (``auto``: :data:`AUTO_FEATURES`), checked against every
    backbone (before any work)."""
    from viewsel_ros.vision.backbone import get_spec
    from viewsel_ros.vision.features import backbone_kinds, kind_parts

    specs = [get_spec(b, where="--backbone") for b in backbones]
    kinds = [k.strip() for k in text.split(",") if k.strip()]
    kinds = list(dict.fromkeys(a for k in kinds for a in (AUTO_FEATURES if k == "auto" else (k,))))
    if not kinds:
        raise ConfigError("--features", f"no feature kind in {text!r}",
                          f"use {', '.join(backbone_kinds(specs[0]))} or auto")
    for spec in specs:
        for k in kinds:
            kind_parts(k, spec, "--features")
    return kinds


def _load(args: argparse.Namespace, kinds: list[str], novelty: bool = False) -> list:
    """One loaded data set per ``--backbone`` (the same trials), with progress and a line each."""
    from viewsel_ros.training import LoadOptions, default_cache_dir, load_dataset

    from viewsel_ros.vision.backbone import parse_providers

    parse_providers(args.providers, where="--providers")  # before any reading: one line naming what is available
    cache = None if args.no_cache else Path(args.cache) if args.cache else default_cache_dir()
    loads = []
    backbones = _backbones(args.backbone)
    for backbone in backbones:
        bar = ProgressBar("features" if len(backbones) == 1 else f"features {backbone}")
        try:
            loaded = load_dataset(LoadOptions(bags=args.bags, views=args.views, labels=args.labels, strict=args.strict,
                                              backbone=backbone, kinds=kinds, cache_dir=cache,
                                              threads=args.threads, align=args.align, align_trials=args.align_trials,
                                              novelty=novelty, providers=args.providers),
                                  progress=bar)
        finally:
            bar.close()
        if not loads:
            _print_reader_problems(loaded.warnings, loaded.dropped)
        ds = loaded.dataset
        print(f"{ds.n_trials} trials × {len(ds.views)} views, classes {ds.class_counts()} "
              f"({loaded.backbone.spec.name}: {loaded.seconds:.1f} s, {loaded.extractor.forward_images_} images "
              f"through the CNN, {ds.decoded_images} decoded)", file=sys.stderr)
        loads.append(loaded)
    return loads


def _print_reader_problems(warnings: list[str], dropped: list[tuple[str, str]]) -> None:
    """What the bag reader warned about and which trials it dropped, on stderr."""
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    for trial, reason in dropped:
        print(f"warning: dropped trial {trial}: {reason}", file=sys.stderr)


def _risk(args: argparse.Namespace) -> dict | None:
    """The user's risk level from --max-miss-rate, --max-error, --risk-delta (validated by the core)."""
    from viewsel_ros.learn.risk import DEFAULT_DELTA, check_risk_params

    if args.max_miss_rate < 0:
        raise ConfigError("--max-miss-rate", f"must be in [0, 1), got {args.max_miss_rate:g}",
                          "use e.g. --max-miss-rate 0.05, or 0 for off")
    delta = DEFAULT_DELTA if args.risk_delta is None else args.risk_delta
    if not args.max_miss_rate:
        if args.max_error is not None:
            raise ConfigError("--max-error", "is certified together with a miss rate", "give --max-miss-rate too")
        check_risk_params(0.05, delta, None, "--risk-delta")
        return {"max_miss_rate": None, "delta": delta, "max_error": None}
    check_risk_params(args.max_miss_rate, delta, args.max_error, "--max-miss-rate")
    return {"max_miss_rate": args.max_miss_rate, "delta": delta, "max_error": args.max_error}


def _forest_params(args: argparse.Namespace) -> dict | None:
    if args.trees is None:
        return None
    if args.trees < 1:
        raise ConfigError("--trees", f"must be >= 1, got {args.trees}", "use --trees 100 (the paper's forest)")
    return {"n_estimators": int(args.trees)}


def _alignment_lines(loaded) -> None:
    """Say what alignment did, per view, with every image that failed (never hidden)."""
    for view, a in (loaded.alignment or {}).get("views", {}).items():
        x, y, w, h = a["crop"]
        print(f"alignment {view}: {a['aligned']} images aligned to trial {a['reference_trial']}, common area "
              f"{w}x{h} at ({x}, {y}); {len(a['failed'])} failed", file=sys.stderr)
        for f in a["failed"][:5]:
            print(f"  {f['trial']}: {f['reason']}", file=sys.stderr)
        if len(a["failed"]) > 5:
            print(f"  ... {len(a['failed']) - 5} more (all listed in the report's alignment entry)", file=sys.stderr)


def cmd_inspect(args: argparse.Namespace) -> int:
    from viewsel_ros.io.bags import inspect_bags
    from viewsel_ros.contract import ViewsConfig

    config = ViewsConfig.load(args.views) if args.views else None
    report = inspect_bags(args.bags, config)
    if args.json:
        print(json.dumps(report.to_dict(), indent=2))
    else:
        print(report.to_text())
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from viewsel_ros.training import detector_names, evaluate, kinds_for

    detectors = detector_names(args.detector)
    kinds = _kinds(args.features, _backbones(args.backbone))
    risk = _risk(args)
    if args.bundle:  # the bundle is checked before any feature work
        from viewsel_ros.bundle import Bundle

        Bundle.load(args.bundle)
    loads = _load(args, list(kinds_for(detectors, kinds)), novelty=bool(args.bundle))
    loaded = loads[0]
    _alignment_lines(loaded)
    bar = ProgressBar("cross-validation")
    try:
        report = evaluate(loads, folds=args.folds, repeats=args.repeats, seed=args.seed, detectors=detectors,
                          kinds=kinds, active=not args.static_only, max_views=args.max_views,
                          forest_params=_forest_params(args), risk=risk, progress=bar)
    finally:
        bar.close()
    if args.bundle:
        from viewsel_ros.training import bundle_novelty

        report["novelty"] = bundle_novelty(loaded, args.bundle, bags=args.bags, threads=args.threads,
                                           providers=args.providers)
    write_json(args.report, report)
    if args.html:
        from viewsel_ros.viz.report import write_html

        write_html(args.html, report, loaded.config, loaded.dataset.examples)
    print(summarize_report(report))
    if args.bundle:
        print(novelty_line(report["novelty"]))
    print(f"report written to {args.report}" + (f" and {args.html}" if args.html else ""))
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    from viewsel_ros.training import detector_names, kinds_for, train

    kinds = _kinds(args.features, _backbones(args.backbone))
    detectors = detector_names(args.detector)
    risk = _risk(args)
    if risk["max_miss_rate"] and args.static_only:
        raise ConfigError("--max-miss-rate", "the success threshold is learned from the out-of-fold conclusions "
                          "of the active pass, which --static-only skips", "drop --static-only")
    from viewsel_ros.training import check_novelty_turns

    check_novelty_turns(args.novelty_turns)  # checked before any feature work
    if args.novelty_quantile:  # checked before any feature work
        from viewsel_ros.runtime.novelty import check_quantile

        check_quantile(args.novelty_quantile, "--novelty-quantile")
    loads = _load(args, list(kinds_for(detectors, kinds)), novelty=bool(args.novelty_quantile))
    _alignment_lines(loads[0])
    bar = ProgressBar("cross-validation")
    try:
        path, report = train(loads, args.out, kinds=kinds, folds=args.folds, repeats=args.repeats, seed=args.seed,
                             detector=",".join(detectors), force=args.force, active=not args.static_only,
                             max_views=args.max_views, forest_params=_forest_params(args),
                             risk=risk, novelty_quantile=args.novelty_quantile,
                             novelty_turns=args.novelty_turns, progress=bar)
    finally:
        bar.close()
    if args.report:
        write_json(args.report, report)
    print(summarize_report(report))
    if "risk_bundle" in report:
        print(report["risk_bundle"]["message"])
    print(novelty_line(report.get("novelty") or {}))
    print(f"bundle written to {path}")
    return 0


def novelty_line(entry: dict) -> str:
    """One line about the novelty check: what ``train`` fitted, or what ``evaluate --bundle`` found."""
    if "trials" in entry and "views" in entry and "fraction_above" in entry:  # evaluate --bundle
        views = entry["views"]
        worst = max(views, key=lambda v: views[v]["fraction_above"])
        flagged = entry.get("trials_flagged", [])
        shown = ", ".join(flagged[:5]) + (", ..." if len(flagged) > 5 else "")
        n_img = sum(len(v["scores"]) for v in views.values())
        above = sum(v["n_flagged"] for v in views.values())
        return (f"novelty against {entry.get('bundle')}: {above} of {n_img} images ({100 * entry['fraction_above']:.1f} %) "
                f"above their view's threshold; {len(flagged)} of {entry['trials']} trials have an unfamiliar view"
                + (f" ({shown})" if flagged else "")
                + (f"; most unfamiliar view {worst} ({100 * views[worst]['fraction_above']:.0f} % of its images)"
                   if views[worst]["fraction_above"] > 0 else ""))
    if entry.get("fitted"):
        thr = [v["threshold"] for v in entry["views"].values()]
        return (f"novelty: every view's threshold set at the {entry['quantile']:g} quantile of its out-of-fold scores "
                f"({min(thr):.2f} .. {max(thr):.2f}); a normal image is flagged with probability <= "
                f"{entry['false_alarm_bound']:.3f}")
    return f"novelty: not fitted ({entry.get('reason', 'off')})"


def cmd_heatmap(args: argparse.Namespace) -> int:
    from viewsel_ros.io.bags import TrialReader
    from viewsel_ros.bundle import Bundle, load_model
    from viewsel_ros.contract import load_labels_csv
    from viewsel_ros.errors import BundleError
    from viewsel_ros.viz.heatmaps import check_heatmap_limit, check_heatmap_out, heatmap_views, write_heatmaps

    from viewsel_ros.vision.backbone import parse_providers

    check_heatmap_limit(args.limit)
    parse_providers(args.providers, where="--providers")
    out = check_heatmap_out(args.out)
    bundle = Bundle.load(args.bundle)
    if bundle.detector.get("type") != "forest":
        raise BundleError(str(args.bundle), f"is a {bundle.detector.get('type')} bundle and has no heat maps",
                          "train with --detector forest")
    model = load_model(bundle, threads=args.threads, providers=args.providers)
    views = heatmap_views(model, args.views.split(",") if args.views is not None else None, args.class_)
    labels = load_labels_csv(args.labels) if args.labels else None
    reader = TrialReader(args.bags, bundle.views, labels=labels, strict=args.strict)
    total = reader.expected_trials if args.limit is None else min(args.limit, reader.expected_trials)
    bar = ProgressBar("heat maps")
    try:
        summary = write_heatmaps(model, reader, out, views=views, limit=args.limit, class_=args.class_,
                                 bundle_path=args.bundle, source=", ".join(str(b) for b in args.bags),
                                 total=total, progress=bar)
    finally:
        bar.close()
    _print_reader_problems(reader.warnings, reader.dropped)
    for v in summary.views:
        print(f"  {v:<24} forest right on {summary.correct[v]}/{summary.trials} of these trials   "
              f"colour scale 0 .. {summary.vmax[v]:.3g}")
    print(f"{summary.images} heat maps ({summary.trials} trials × {len(summary.views)} views) written to "
          f"{summary.out_dir}: open {summary.index_path} ({summary.seconds:.1f} s)")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from viewsel_ros.cli.demo import run_demo

    if args.repeats is not None and args.repeats < 1:
        raise ConfigError("--repeats", f"must be >= 1, got {args.repeats}", "use --repeats 10")
    forest = _forest_params(args)  # validates --trees
    return run_demo(Path(args.out), trials=args.trials, seed=args.seed, live_trials=args.live,
                    detector=args.detector, repeats=args.repeats, trees=forest["n_estimators"] if forest else None)


def cmd_simulate(args: argparse.Namespace) -> int:
    from viewsel_ros.sim.generate import run_from_args

    print(run_from_args(args).summary())
    return 0


NODES = {"verifier": "viewsel_ros.nodes.verifier", "collector": "viewsel_ros.nodes.collector",
         "replay_rig": "viewsel_ros.nodes.replay_rig", "sim_rig": "viewsel_ros.nodes.sim_rig"}


def cmd_node(args: argparse.Namespace) -> int:
    import importlib

    module = importlib.import_module(NODES[args.name])
    return int(module.main([f"viewsel_{args.name}", *args.ros_args]) or 0)


COMMANDS = {"simulate": cmd_simulate, "node": cmd_node, "inspect": cmd_inspect, "train": cmd_train, "evaluate": cmd_evaluate, "demo": cmd_demo}
COMMANDS["heatmap"] = cmd_heatmap


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return COMMANDS[args.verb](args)
    except ViewselError as exc:
        print(f"viewsel: error: {exc.one_line()}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("viewsel: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
