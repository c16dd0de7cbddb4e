"""Read and write recording-contract bags with ``rosbags`` (no rclpy).

One module per concept; every public name is re-exported here, so ``from viewsel_ros.io.bags
import X`` works for all of them:

- :mod:`~viewsel_ros.io.bags.storage`: opening bags (rosbag2 directories, bare ``.mcap`` /
  ``.db3`` files), the type store, :class:`Bag`, and wrapping ``rosbags`` failures in
  :class:`~viewsel_ros.errors.BagError`.
- :mod:`~viewsel_ros.io.bags.inspect`: :func:`inspect_bags` and its report (:class:`BagReport`,
  :class:`BagSummary`, :class:`TopicSummary`).
- :mod:`~viewsel_ros.io.bags.reader`: trials out of contract bags (:class:`TrialReader`,
  :func:`read_trials`); ids, labels and the size policy are described there.
- :mod:`~viewsel_ros.io.bags.writer`: contract bags written (:class:`ContractWriter`).
"""

from __future__ import annotations

from viewsel_ros.io.bags.inspect import BagReport, BagSummary, TopicSummary, inspect_bags
from viewsel_ros.io.bags.reader import TrialReader, read_trials
from viewsel_ros.io.bags.storage import Bag, TopicInfo, count_messages, open_bag, typestore
from viewsel_ros.io.bags.writer import (
    COMPRESSIONS,
    STORAGES,
    WRITE_START_NS,
    WRITE_STEP_NS,
    ContractWriter,
)

__all__ = [
    "COMPRESSIONS",
    "STORAGES",
    "WRITE_START_NS",
    "WRITE_STEP_NS",
    "Bag",
    "BagReport",
    "BagSummary",
    "ContractWriter",
    "TopicInfo",
    "TopicSummary",
    "TrialReader",
    "count_messages",
    "inspect_bags",
    "open_bag",
    "read_trials",
    "typestore",
]
