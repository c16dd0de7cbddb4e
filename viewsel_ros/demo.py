"""`viewsel demo`: the end-to-end job on the embedded default data.

Today: simulate a training bag with the drawn rig, evaluate every view (10×10 CV), train a
bundle and print what was learned. The live part (simulated rig + verifier node) arrives with
the MuJoCo rig; until then the demo says so.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path


def run_demo(out: Path, trials: int = 40, seed: int = 0) -> int:
    from .cli import ProgressBar, _write_json, summarize_report
    from .sim.drawn import write_drawn_bag
    from .training import LoadOptions, default_cache_dir, load_dataset, train

    print(f"viewsel demo: drawn insertion rig, {trials} trials × 11 views → train → evaluate "
          f"(about a minute on 2 cores); output in {out}/", flush=True)
    out.mkdir(parents=True, exist_ok=True)
    bag = out / "train_bag"
    if bag.exists():
        shutil.rmtree(bag)
    bar = ProgressBar("simulate")
    config, _ = write_drawn_bag(bag, trials=trials, seed=seed, progress=bar)
    bar.close()
    views = out / "views.yaml"
    config.save(views)
    bar = ProgressBar("features")
    loaded = load_dataset(LoadOptions(bags=[bag], views=views, cache_dir=default_cache_dir()), progress=bar)
    bar.close()
    bar = ProgressBar("cross-validation")
    path, report = train(loaded, out / "model", seed=seed, force=True, progress=bar)
    bar.close()
    _write_json(out / "report.json", report)
    from .report import write_html

    write_html(out / "report.html", report, loaded.config, loaded.dataset.examples,
               title="viewsel report — drawn insertion rig (demo)")
    print(summarize_report(report))
    print(f"bundle: {path}\nreport: {out / 'report.json'} and {out / 'report.html'}")
    print("live demo (simulated rig + verifier node): not yet — arrives with the MuJoCo rig", file=sys.stderr)
    return 0
