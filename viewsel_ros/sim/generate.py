"""The simulated-data generator: MuJoCo trials → a contract bag, its views file and its ground truth.

``generate("insertion", 40, "bags/insertion_40", seed=0)`` runs 40 trials of the scene and writes

* ``bags/insertion_40`` — a rosbag2 directory (MCAP) that follows the recording contract exactly
  (:class:`viewsel_ros.io.bags.ContractWriter`: per trial a trigger with ``frame_id`` =
  ``trial_NNNN``, one image per view, the outcome class name);
* ``bags/insertion_40.views.yaml`` — the views file (names, topics, nominal camera poses in frame
  ``world``, the generic view flagged), a *sibling* of the bag directory so the bag directory stays
  exactly what ``ros2 bag record`` would write;
* ``bags/insertion_40.truth.yaml`` — the ground truth: generator settings, MuJoCo version, the views'
  geometry (ring, point of interest, distance, azimuth, elevation) and per trial the true state
  (label, start offsets and tilt, final depth and tilt, ..., which views clutter hides the outcome
  detail from).

Nothing is written at these paths unless the whole run succeeds, and nothing is overwritten.

Shifted trials (``shift=``, ``viewsel simulate --shift camera_bump|dark|overexposed|lens_covered|new_object``):
the same trials rendered under a distribution shift (:data:`viewsel_ros.sim.scene.SHIFTS`: a bumped
camera, lights off or saturated, a covered lens, an unseen object in front of the detail), to check
that the verifier's novelty score flags what training never showed. The shift draws from its own
random streams, so trial ``i`` of a shifted bag is trial ``i`` of the normal bag with the same seed
(same physics and label) plus the shift; the ground truth records the shift and what it did per trial.

Labels come from the physics. With ``balance=True`` (default) the generator steers the classes
towards 50/50: each trial *aims* at the class that is behind so far (the scene's ``intent``); the
recorded label is still the simulated outcome, so the counts are close to, not exactly, balanced.

Determinism: the same arguments give the same trials, labels, states and — because MuJoCo's
physics and its software (EGL/llvmpipe) rendering are deterministic on a given machine — the same
image bytes. A different CPU or Mesa version may change the odd pixel, never a label.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from viewsel_ros.contract import ViewsConfig
from viewsel_ros.errors import BagError, ConfigError, ViewselError
from viewsel_ros.fsutil import atomic_write
from viewsel_ros.progress import Progress
from viewsel_ros.sim.scene import MujocoScene, check_shift
from viewsel_ros.sim.scenes import SCENE_NAMES, make_scene

#: Image formats :func:`generate` writes.
IMAGE_FORMATS: tuple[str, ...] = ("jpeg", "png", "rgb8")


def sidecar_paths(out: str | Path) -> tuple[Path, Path]:
    """The views file and ground-truth file written next to bag ``out``: ``<out>.views.yaml``, ``<out>.truth.yaml``."""
    out = Path(out)
    return out.with_name(out.name + ".views.yaml"), out.with_name(out.name + ".truth.yaml")


@dataclass(frozen=True)
class GeneratedBag:
    """What :func:`generate` wrote, and how long it took.

    Attributes:
        bag: the rosbag2 directory.
        views_file, truth_file: the sibling views file and ground-truth file.
        config: the views file's contents.
        scene: the scene name.
        seed: the seed.
        labels: the label of every trial, in order.
        class_counts: ``{class: number of trials}``.
        states: the per-trial true states (``to_dict()`` gives the ground-truth record).
        physics_s, render_s, write_s: total seconds of physics, rendering (incl. noise) and
            encoding + writing.
        seconds: wall time of the whole run.
    """

    bag: Path
    views_file: Path
    truth_file: Path
    config: ViewsConfig
    scene: str
    seed: int
    labels: tuple[str, ...]
    class_counts: dict[str, int]
    states: tuple[Any, ...]
    physics_s: float
    render_s: float
    write_s: float
    seconds: float
    #: the distribution shift the trials were rendered under (None: normal trials)
    shift: str | None = None

    @property
    def trials(self) -> int:
        return len(self.labels)

    def summary(self) -> str:
        """One paragraph for the CLI."""
        n = max(self.trials, 1)
        counts = ", ".join(f"{k} {v}" for k, v in sorted(self.class_counts.items()))
        shift = f", shift {self.shift!r}" if self.shift else ""
        return (f"{self.trials} trials of scene {self.scene!r} (seed {self.seed}{shift}) × {len(self.config.views)} views "
                f"→ {self.bag}\n  classes: {counts}\n  views file: {self.views_file}\n  ground truth: "
                f"{self.truth_file}\n  per trial: physics {self.physics_s / n:.3f} s, "
                f"render {self.render_s / n:.3f} s, "
                f"write {self.write_s / n:.3f} s; total {self.seconds:.1f} s")


def generate(scene: str, trials: int, out: str | Path, seed: int = 0, width: int = 320, height: int = 240,
             image_format: str = "jpeg", progress: Progress | None = None, *, jpeg_quality: int = 75,
             balance: bool = True, scene_options: Mapping[str, Any] | None = None,
             topic_prefix: str = "/viewsel", shift: str | None = None) -> GeneratedBag:
    """Simulate ``trials`` trials of ``scene`` and write the bag, its views file and its ground truth.

    Args:
        scene: a scene name (:data:`SCENE_NAMES`).
        trials: number of trials (>= 1).
        out: the bag directory to create; the views and truth files go next to it (:func:`sidecar_paths`).
        seed: seed of the run (>= 0); the same arguments give the same bag.
        width, height: image size.
        image_format: ``jpeg`` (CompressedImage, default: small bags), ``png`` (lossless
            CompressedImage) or ``rgb8`` (raw Image).
        progress: called as ``progress(done, total, text)`` after every trial.
        jpeg_quality: JPEG quality (1-100; default 75: a 40-trial bag of 21 views at 320×240 is about
            8 MB, and the CNN features hardly change against 90).
        balance: steer the classes towards 50/50 (see the module docstring); ``False``: every trial
            aims at success or failure with probability 1/2.
        scene_options: extra scene options (:func:`make_scene`), e.g. ``{"fine_classes": True}``.
        topic_prefix: image topics are ``<prefix>/<view>/image``.
        shift: render the trials under a distribution shift (:data:`viewsel_ros.sim.scene.SHIFTS`;
            None: normal trials); see the module docstring.

    Returns:
        A :class:`GeneratedBag`.

    Raises:
        ConfigError: bad arguments, an unknown scene or option, MuJoCo missing.
        BagError: ``out`` or one of its sidecar files exists already.
    """
    from viewsel_ros.io.bags import ContractWriter

    t_start = time.perf_counter()
    if not isinstance(trials, int) or isinstance(trials, bool) or trials < 1:
        raise ConfigError("--trials", f"must be a whole number >= 1, got {trials!r}", "pass e.g. --trials 40")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ConfigError("--seed", f"must be a whole number >= 0, got {seed!r}", "pass e.g. --seed 0")
    fmt = str(image_format).strip().lower()
    if fmt == "jpg":
        fmt = "jpeg"
    if fmt not in IMAGE_FORMATS:
        raise ConfigError("image_format", f"unknown image format {image_format!r}", f"use one of {list(IMAGE_FORMATS)}")
    if not 1 <= int(jpeg_quality) <= 100:
        raise ConfigError("jpeg_quality", f"must be 1..100, got {jpeg_quality!r}", "pass e.g. 90")
    shift = check_shift(shift)
    out = Path(out)
    views_file, truth_file = sidecar_paths(out)
    for p in (out, views_file, truth_file):
        if p.exists() or p.is_symlink():
            raise BagError(str(p), "exists already; the generator never overwrites",
                           "choose a new --out or delete the old bag and its .views.yaml/.truth.yaml files")
    options = dict(scene_options or {})
    if shift is not None:
        options["shift"] = shift
    sim = make_scene(scene, seed=seed, width=width, height=height, **options)
    try:
        config = sim.views_config(topic_prefix=topic_prefix)
        states: list[Any] = []
        labels: list[str] = []
        shifts: list[dict[str, Any]] = []
        physics_s = render_s = write_s = 0.0
        with ContractWriter(out, config, image_format=fmt, jpeg_quality=int(jpeg_quality)) as writer:
            for i in range(trials):
                intent = balancing_intent(labels) if balance else None
                state = sim.run_trial(i, intent=intent)  # type: ignore[attr-defined]
                t0 = time.perf_counter()
                images = sim.render_views()
                t1 = time.perf_counter()
                trial_id = f"trial_{i:04d}"
                writer.write_trial(trial_id, images, label=state.label)
                t2 = time.perf_counter()
                physics_s += state.physics_s
                render_s += t1 - t0
                write_s += t2 - t1
                states.append(state)
                labels.append(state.label)
                shifts.append(dict(sim.shift_record))
                if sim.shift == "new_object":  # how much of each view the object covers (for the benchmark)
                    shifts[-1]["object_fraction"] = {n: round(f, 4) for n, f in sim.shift_object_fractions().items()}
                if progress is not None:
                    progress(i + 1, trials, f"{trial_id} {state.label}")
        counts = dict(sorted(Counter(labels).items()))
        config.save(views_file)
        truth = _truth_document(sim, scene, seed, fmt, int(jpeg_quality), balance, out, views_file,
                                states, counts, scene_options, shifts)
        atomic_write(truth_file, yaml.safe_dump(truth, sort_keys=False, width=120, default_flow_style=None))
    finally:
        sim.close()
    return GeneratedBag(bag=out, views_file=views_file, truth_file=truth_file, config=config, scene=sim.key,
                        seed=seed, labels=tuple(labels), class_counts=counts, states=tuple(states),
                        physics_s=physics_s, render_s=render_s, write_s=write_s,
                        seconds=time.perf_counter() - t_start, shift=shift)


def balancing_intent(labels: list[str]) -> str | None:
    """Aim at the class that is behind (success vs. everything else); ``None`` (random) when even."""
    ok = sum(1 for lab in labels if lab == "success")
    bad = len(labels) - ok
    if ok == bad:
        return None
    return "success" if ok < bad else "failure"


def _truth_document(sim: MujocoScene, scene: str, seed: int, fmt: str, quality: int, balance: bool, out: Path,
                    views_file: Path, states: list[Any], counts: dict[str, int],
                    scene_options: Mapping[str, Any] | None, shifts: list[dict[str, Any]] | None = None
                    ) -> dict[str, Any]:
    import mujoco

    options = {k: (list(v) if isinstance(v, tuple) else v) for k, v in dict(scene_options or {}).items()
               if k not in ("views", "shift")}
    shift = sim.shift
    flag = f" --shift {shift}" if shift else ""
    doc = {
        "scene": sim.key,
        "seed": seed,
        "trials": len(states),
        "generator": {"module": "viewsel_ros.sim.generate", "mujoco": mujoco.__version__, "balance": balance,
                      "scene_options": options,
                      "command": (f"viewsel simulate --scene {sim.key} --trials {len(states)} --out {out} "
                                  f"--seed {seed}{flag}"),
                      "call": (f"generate({sim.key!r}, {len(states)}, {str(out)!r}, seed={seed}, width={sim.width}, "
                               f"height={sim.height}, image_format={fmt!r}, jpeg_quality={quality}, balance={balance}"
                               + (f", scene_options={options!r}" if options else "")
                               + (f", shift={shift!r}" if shift else "") + ")")},
        "image": {"width": sim.width, "height": sim.height, "format": fmt,
                  "jpeg_quality": quality if fmt == "jpeg" else None, "fovy_deg": sim.fovy,
                  "camera_jitter": {"position_std_mm": sim.jitter_mm, "angle_std_deg": sim.jitter_deg},
                  "noise_std_range": list(sim.noise_std)},
        "bag": out.name,
        "views_file": views_file.name,
        "classes": list(sim.classes),
        "class_counts": counts,
        "views": [v.to_dict() for v in sim.views],
        "trial_states": [{"trial": f"trial_{s.trial:04d}", **s.to_dict()} for s in states],
    }
    if shift:
        doc["shift"] = {"kind": shift, "note": "trial i is trial i of the unshifted bag of this seed plus the shift",
                        **({"bump_axis_deg": {n: {"axis": [round(a, 4) for a in ax], "deg": round(d, 3)}
                                              for n, (ax, d) in sim.bumps.items()}} if sim.bumps else {})}
        for entry, rec in zip(doc["trial_states"], shifts or []):
            if rec and shift != "camera_bump":  # the bumps are the same in every trial: recorded once above
                entry["shift"] = rec
    return doc


def load_truth(path: str | Path) -> dict[str, Any]:
    """Read a ground-truth file written by :func:`generate`.

    Raises:
        ConfigError: the file is missing or not a ground-truth mapping.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(str(path), "ground-truth file not found", "pass the <bag>.truth.yaml the generator wrote")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ConfigError(str(path), f"not valid YAML: {str(exc).splitlines()[0]}", "regenerate the bag") from None
    if not isinstance(data, dict) or not isinstance(data.get("trial_states"), list):
        raise ConfigError(str(path), "not a ground-truth file (no 'trial_states' list)",
                          "pass the <bag>.truth.yaml the generator wrote")
    return data


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The generator's command-line arguments (shared by ``viewsel simulate`` and ``python -m``)."""
    p.add_argument("--scene", default="insertion", help=f"one of {list(SCENE_NAMES)} (default insertion)")
    p.add_argument("--trials", type=int, default=40)
    p.add_argument("--out", required=True, metavar="BAG", help="bag directory to write (views and truth files "
                   "are written beside it as BAG.views.yaml and BAG.truth.yaml)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=240)
    p.add_argument("--format", default="jpeg", choices=IMAGE_FORMATS)
    p.add_argument("--jpeg-quality", type=int, default=75)
    p.add_argument("--fine-classes", action="store_true", help="insertion: label rim/tilted/failure separately")
    p.add_argument("--shift", default=None, metavar="KIND",
                   help="render the trials under a distribution shift, to test the novelty check: camera_bump "
                        "(each camera turned 5-10 deg), dark (lights off), overexposed (lights saturated), "
                        "lens_covered (black frames), new_object (an unseen object in front of the detail); "
                        "trial i is trial i of the unshifted bag of the same seed plus the shift")


def run_from_args(args: argparse.Namespace) -> GeneratedBag:
    """Generate what parsed :func:`add_arguments` arguments ask for, with a progress bar.

    Raises:
        ViewselError: bad arguments, an existing output, MuJoCo missing.
    """
    from viewsel_ros.progress import ProgressBar

    options = {"fine_classes": True} if args.fine_classes else {}
    bar = ProgressBar("simulate")
    try:
        return generate(args.scene, args.trials, args.out, seed=args.seed, width=args.width, height=args.height,
                        image_format=args.format, progress=bar, jpeg_quality=args.jpeg_quality,
                        scene_options=options, shift=args.shift)
    finally:
        bar.close()


def main(argv: list[str] | None = None) -> int:
    """``python -m viewsel_ros.sim.generate --scene insertion --trials 40 --out BAG [--seed S]``."""
    p = argparse.ArgumentParser(prog="python -m viewsel_ros.sim.generate", description=__doc__.splitlines()[0])
    add_arguments(p)
    try:
        result = run_from_args(p.parse_args(argv))
    except ViewselError as exc:
        print(f"error: {exc.one_line()}", file=sys.stderr)
        return 2
    print(result.summary())
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
