"""Small real contract bags for tests (written with viewsel_ros.io.bags.ContractWriter / rosbags)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from viewsel_ros.io.bags import ContractWriter, typestore
from viewsel_ros.contract import ViewsConfig

H, W = 24, 32
INTEROP = Path(__file__).resolve().parents[2] / "shared" / "interop"


def views_config(n_views: int = 2, **extra: object) -> ViewsConfig:
    """A views config with views view_00.. on /viewsel/view_NN/image."""
    return ViewsConfig.from_dict({"views": [{"name": f"view_{i:02d}", "topic": f"/viewsel/view_{i:02d}/image"}
                                            for i in range(n_views)], **extra})


def trial_images(config: ViewsConfig, seed: int, h: int = H, w: int = W) -> dict[str, np.ndarray]:
    """Random RGB images, one per view, reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    return {name: rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for name in config.names}


def write_bag(path: Path, config: ViewsConfig, trials: Sequence[tuple[str, str | None]], *,
              storage: str = "mcap", image_format: str = "rgb8", seed: int = 0,
              compression: str = "none") -> dict[str, dict[str, np.ndarray]]:
    """Write complete trials ``[(trial id, label)]``; returns {trial id: images} (generated ids keyed by index)."""
    written: dict[str, dict[str, np.ndarray]] = {}
    with ContractWriter(path, config, storage=storage, image_format=image_format,
                        compression=compression) as w:
        for i, (tid, label) in enumerate(trials):
            imgs = trial_images(config, seed * 1000 + i)
            w.write_trial(tid, imgs, label)
            written[tid or f"#{i}"] = imgs
    return written


def header(t_ns: int, frame_id: str = "") -> object:
    ts = typestore()
    stamp = ts.types["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
    return ts.types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)


def string(text: str) -> object:
    return typestore().types["std_msgs/msg/String"](data=text)


def raw_image(fields: dict, t_ns: int = 0) -> object:
    """A sensor_msgs/msg/Image from explicit fields (for odd data)."""
    return typestore().types["sensor_msgs/msg/Image"](header=header(t_ns, "world"), **fields)


def interop_bags() -> list[Path]:
    """Every bag under shared/interop: rosbag2 dirs, and bare .mcap files outside such dirs."""
    if not INTEROP.is_dir():
        return []
    dirs = sorted({p.parent for p in INTEROP.rglob("metadata.yaml")})
    bare = sorted(p for p in INTEROP.rglob("*.mcap") if not (p.parent / "metadata.yaml").exists())
    return dirs + bare


def all_files(root: Path) -> Iterable[Path]:
    return sorted(p.relative_to(root) for p in root.rglob("*"))


def drawn_rig(base: Path, *, trials: int, seed: int, per_ring: int) -> dict:
    """A drawn-rig training bag (one ring of ``per_ring`` views + a generic one) in ``base``, its views
    file and a feature cache directory: {base, bag, views, cache, config, states}."""
    from viewsel_ros.sim.drawn.rig import default_views, write_drawn_bag

    views = default_views(n_rings=1, per_ring=per_ring, generic=True)
    config, states = write_drawn_bag(base / "bag", trials=trials, seed=seed, views=views)
    config.save(base / "views.yaml")
    return {"base": base, "bag": base / "bag", "views": base / "views.yaml", "cache": base / "cache",
            "config": config, "states": states}
