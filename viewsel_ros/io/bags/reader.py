"""Reading trials from contract bags (:class:`TrialReader`, :func:`read_trials`).

Several bags are read one after the other; each bag has its own
:class:`~viewsel_ros.contract.TrialSegmenter`, so trials of different bags never merge. While a
trial is open only the *raw* (serialised) last message of each view is kept; images are decoded
when the trial is complete, so memory holds one trial at a time. With ``lazy`` they are yielded as
:class:`~viewsel_ros.io.encoded_image.EncodedImage` and only the ones whose pixels are needed are
decoded (a warm feature cache needs none).

Trial ids: the trigger's ``frame_id``. An empty ``frame_id`` gives ``<bag name>/trial_NNNN``
(NNNN = the trigger's index in that bag; bag name = directory name or file stem, extended by
parent directory names when two bags given together share a name), so generated ids are unique
across bags. A trial id that occurs twice (within or across bags) is a
:class:`~viewsel_ros.errors.ContractError`. ``Trial.stamp_ns`` is the trigger's header stamp
(its log time when the stamp is zero).

Labels: a sidecar CSV (``labels``) entry overrides the outcome topic; trials the CSV does not
list keep their outcome-topic label. CSV ids not found in any bag give a warning.

Size policy: the first image of a view (over all bags of the reader) fixes that view's size
(read from the message's fields or compressed header, without decoding where they say it); a
later image of another size is resized to it (:func:`viewsel_ros.io.images.resize_to`:
``cv2.INTER_AREA`` when shrinking, ``INTER_LINEAR`` when enlarging; the verifier resizes a live
image to the trained size with the same function) and a warning is given once per view and size.
Features of one view are then always computed from images of one size.

Incomplete trials (a view or the label missing) and trials with an undecodable image are
dropped with a warning (logger ``viewsel_ros.io.bags`` and :attr:`TrialReader.warnings`);
``strict=True`` raises instead.
"""

from __future__ import annotations

import logging
from concurrent.futures import ThreadPoolExecutor
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from viewsel_ros.contract import (
    DEFAULT_OUTCOME_TOPIC,
    DEFAULT_TRIGGER_TOPIC,
    IMAGE_TYPES,
    OUTCOME_TYPE,
    TRIGGER_TYPE,
    Trial,
    TrialSegmenter,
    ViewsConfig,
)
from viewsel_ros.errors import BagError, ContractError, ImageError, ViewselError
from viewsel_ros.io.bags.storage import Bag, as_paths, examples, open_bag, unique_names
from viewsel_ros.io.encoded_image import EncodedImage
from viewsel_ros.io.images import msg_to_rgb, resize_to

log = logging.getLogger("viewsel_ros.io.bags")


def _require_images(bag: Bag, trig: str, outc: str) -> None:
    if not bag.image_topics:
        raise ContractError(str(bag.path), f"not a viewsel recording: no image topics (topics: "
                            f"{examples(list(bag.topics), 8) or 'none'})",
                            f"record one sensor_msgs/msg/Image or CompressedImage topic per view together "
                            f"with the trigger topic {trig} and the outcome topic {outc}")


def _check_contract(bag: Bag, config: ViewsConfig, has_labels: bool) -> None:
    """Raise ContractError when ``bag`` cannot give trials for ``config``."""
    where = str(bag.path)
    image_topics = bag.image_topics
    trig, outc = config.trigger_topic, config.outcome_topic
    _require_images(bag, trig, outc)
    for v in config.views:
        info = bag.topics.get(v.topic)
        if info is None:
            fix = (f"record {v.topic}, or correct the view's topic in {config.source}" if config.source != "<image topics>"
                   else "pass a views file that names only topics every bag has")
            raise ContractError(where, f"view {v.name!r}: topic {v.topic} is not in the bag; its image "
                                f"topics are {image_topics}", fix)
        if info.msgtype not in IMAGE_TYPES:
            raise ContractError(where, f"view {v.name!r}: topic {v.topic} has type {info.stored_type}, not "
                                "an image type", f"point the view at one of {image_topics}")
        if info.count == 0:
            raise ContractError(where, f"view {v.name!r}: topic {v.topic} has no messages",
                                f"check that the camera publishes while recording, or leave the view out of "
                                f"the views file ({config.source})")
    info = bag.topics.get(trig)
    if info is None:
        raise ContractError(where, f"not a viewsel recording: no trigger topic {trig}",
                            f"record the trigger topic {trig} (std_msgs/msg/Header, frame_id = trial id; one "
                            "message at the start of each trial) with the cameras, or set trigger_topic in "
                            "the views file")
    if info.msgtype != TRIGGER_TYPE:
        raise ContractError(where, f"trigger topic {trig} has type {info.stored_type}, expected {TRIGGER_TYPE}",
                            f"publish std_msgs/msg/Header on {trig}")
    if info.count == 0:
        raise ContractError(where, f"trigger topic {trig} has no messages: the bag holds no trials",
                            f"publish one message on {trig} at the start of each trial")
    info = bag.topics.get(outc)
    if info is not None and info.msgtype != OUTCOME_TYPE:
        raise ContractError(where, f"outcome topic {outc} has type {info.stored_type}, expected {OUTCOME_TYPE}",
                            f"publish std_msgs/msg/String class names on {outc}")
    if not has_labels and (info is None or info.count == 0):
        raise ContractError(where, f"not a viewsel recording: no outcome (topic {outc} is "
                            f"{'empty' if info is not None else 'missing'}) and no labels CSV",
                            f"record {outc} (std_msgs/msg/String, the class name, after each trigger) or pass "
                            "a labels CSV 'trial,label'")


class TrialReader:
    """Stream the complete trials of one or more contract bags, in recording order.

    Opening checks every bag against the contract (so errors come before any long read);
    iterating reads the bags one after the other and yields :class:`~viewsel_ros.contract.Trial`
    objects whose ``images`` are ``{view name: (H, W, 3) uint8 RGB}`` and whose ``label`` is set.
    See the module docstring for ids, labels and the size policy. Iterating again re-reads.
    Images are writable arrays that own their memory (the zero-copy ``rgb8`` view of
    :func:`~viewsel_ros.io.images.decode_image` is copied once, so the message bytes are freed).

    Args:
        paths: one bag or several (see :func:`open_bag`).
        config: the views file; None makes every image topic of the bags a view
            (:meth:`ViewsConfig.for_topics` over the union of their image topics).
        labels: ``{trial id: class name}`` from a sidecar CSV; overrides the outcome topic.
        strict: raise instead of dropping incomplete or undecodable trials.
        decode: False yields the image *messages* (rosbags dataclasses) instead of RGB arrays.
        lazy: None, or ``lazy(view, image) -> bool`` on an
            :class:`~viewsel_ros.io.encoded_image.EncodedImage`: then every image is yielded as an
            ``EncodedImage`` (size policy applied through its target size, no pixels touched), and
            decoded at once unless ``lazy`` says its pixels are not needed (the feature cache holds
            it); so an undecodable image still drops its trial, except one whose features are cached,
            which decoded fine before (same digest).

    Attributes (after iterating):
        dropped: ``[(trial id, reason)]``.
        warnings: every warning given (also logged to ``viewsel_ros.io.bags``).
        stats: counts ``bags, triggers, trials, dropped, orphan_images, orphan_outcomes,
            resized, relabelled, decoded`` (``decoded``: images decoded so far, including those a
            lazy ``EncodedImage`` decodes later).
        config: the views configuration in use. expected_trials: trigger count from the index.

    Raises:
        BagError: a bag cannot be opened or read.
        ContractError: a bag has no image topics, no trigger topic, a view topic missing, no
            outcome and no labels; while iterating: a duplicate trial id, or (strict) a dropped
            trial. ImageError (strict): an undecodable image.
    """

    def __init__(self, paths: str | Path | Iterable[str | Path], config: ViewsConfig | None = None,
                 labels: Mapping[str, str] | None = None, strict: bool = False, decode: bool = True,
                 lazy: Callable[[str, EncodedImage], bool] | None = None) -> None:
        self.paths = as_paths(paths)
        self.lazy = lazy
        self.labels = dict(labels) if labels is not None else None
        self.strict = bool(strict)
        self.decode = bool(decode)
        self.names = unique_names(self.paths)
        self.dropped: list[tuple[str, str]] = []
        self.warnings: list[str] = []
        self.stats: dict[str, int] = {}
        trig = config.trigger_topic if config else DEFAULT_TRIGGER_TOPIC
        outc = config.outcome_topic if config else DEFAULT_OUTCOME_TOPIC
        bags = []
        for p in self.paths:
            with open_bag(p) as bag:  # the index stays readable after closing
                bags.append(bag)
            _require_images(bag, trig, outc)
        if config is None:
            config = ViewsConfig.for_topics({t for b in bags for t in b.image_topics})
        self.config: ViewsConfig = config
        for bag in bags:
            _check_contract(bag, config, self.labels is not None)
        self.expected_trials = sum(b.topics[config.trigger_topic].count for b in bags)

    # ------------------------------------------------------------------ helpers
    def _warn(self, text: str) -> None:
        self.warnings.append(text)
        log.warning("%s", text)

    def _drop(self, trial: Trial[Any], reason: str, fix: str, error: ViewselError | None = None) -> None:
        where = f"{trial.source}: trial {trial.trial_id!r}"
        if self.strict:
            if error is not None:
                raise error
            raise ContractError(where, reason, fix)
        self.dropped.append((trial.trial_id, reason))
        self.stats["dropped"] += 1
        self._warn(f"{where} dropped: {reason}")

    def _fit(self, view: str, img: np.ndarray, where: str) -> np.ndarray:
        ref = self._ref_size(view, img.shape[:2], where)
        return img if ref is None else resize_to(img, ref[0], ref[1])

    def _ref_size(self, view: str, size: tuple[int, ...], where: str) -> tuple[int, ...] | None:
        """The size policy: None if ``size`` is the view's size, else the view's size (warned once)."""
        ref = self._sizes.setdefault(view, tuple(size))
        if tuple(size) == ref:
            return None
        self.stats["resized"] += 1
        key = (view, tuple(size))
        if key not in self._size_warned:
            self._size_warned.add(key)
            self._warn(f"{where}: image {size[1]}x{size[0]} differs from the view's first image "
                       f"{ref[1]}x{ref[0]}; resized to it (further images of this size are resized silently)")
        return ref

    def _count_decode(self) -> None:
        self.stats["decoded"] += 1

    def _encoded(self, view: str, msg: Any, where: str) -> EncodedImage:
        """``msg`` as an EncodedImage with the size policy applied (decoded only if its size is unknown)."""
        enc = EncodedImage(msg, where, on_decode=self._count_decode)
        if enc.native is None:  # a compressed image whose header does not give its size
            enc.decode()
        assert enc.native is not None
        ref = self._ref_size(view, enc.native, where)
        if ref is not None:
            enc.resize_to(ref[0], ref[1])
        return enc

    def _decode_needed(self, trial: Trial[Any], images: dict[str, Any]) -> bool:
        """Lazy mode: the trial's digests (hashed two at a time: hashlib lets go of the GIL), then the
        images ``lazy`` needs decoded now; False when one is undecodable and the trial was dropped."""
        encoded = list(images.values())
        if len(encoded) > 1:
            if self._hasher is None:
                self._hasher = ThreadPoolExecutor(max_workers=2, thread_name_prefix="viewsel-digest")
            for _ in self._hasher.map(EncodedImage.digest, encoded):
                pass
        for view, enc in images.items():
            if not self.lazy(view, enc):  # type: ignore[misc]
                try:
                    enc.decode()
                except ImageError as exc:
                    self._drop(trial, f"view {view!r}: undecodable image: {exc.problem}", exc.fix, exc)
                    return False
        return True

    # ------------------------------------------------------------------ iteration
    def __iter__(self) -> Iterator[Trial[Any]]:
        self.dropped, self.warnings = [], []
        self.stats = dict.fromkeys(("bags", "triggers", "trials", "dropped", "orphan_images",
                                    "orphan_outcomes", "resized", "relabelled", "decoded"), 0)
        self._sizes: dict[str, tuple[int, ...]] = {}
        self._size_warned: set[tuple[str, tuple[int, ...]]] = set()
        seen: dict[str, str] = {}
        self._hasher: ThreadPoolExecutor | None = None
        try:
            for path, name in zip(self.paths, self.names):
                with open_bag(path) as bag:
                    _check_contract(bag, self.config, self.labels is not None)
                    self.stats["bags"] += 1
                    yield from self._read_bag(bag, name, seen)
        finally:
            if self._hasher is not None:
                self._hasher.shutdown()
                self._hasher = None
        if self.labels:
            unknown = [k for k in self.labels if k not in seen]
            if unknown:
                self._warn(f"labels CSV: {len(unknown)} trial id(s) not found in the bags: {examples(unknown)} "
                           "(check the ids against 'viewsel inspect')")

    def _read_bag(self, bag: Bag, name: str, seen: dict[str, str]) -> Iterator[Trial[Any]]:
        cfg = self.config
        views = {v.topic: v.name for v in cfg.views}
        seg: TrialSegmenter[tuple[str, str, bytes]] = TrialSegmenter(source=str(bag.path))
        n_trig = 0
        wanted = set(views) | {cfg.trigger_topic, cfg.outcome_topic}
        for topic, msgtype, stamp, raw in bag.messages(wanted):
            if topic == cfg.trigger_topic:
                hdr = bag.deserialize(raw, msgtype, f"{bag.path}: {topic}")
                tid = hdr.frame_id.strip() or f"{name}/trial_{n_trig:04d}"
                n_trig += 1
                t_ns = int(hdr.stamp.sec) * 1_000_000_000 + int(hdr.stamp.nanosec) or stamp
                for trial in seg.trigger(tid, t_ns):
                    yield from self._complete(trial, bag, seen)
            elif topic == cfg.outcome_topic:
                seg.outcome(bag.deserialize(raw, msgtype, f"{bag.path}: {topic}").data)
            else:
                seg.image(views[topic], (topic, msgtype, raw))
        for trial in seg.finish():
            yield from self._complete(trial, bag, seen)
        self.stats["triggers"] += n_trig
        self.stats["orphan_images"] += seg.orphan_images
        self.stats["orphan_outcomes"] += seg.orphan_outcomes
        self.stats["relabelled"] += len(seg.relabelled)
        if seg.orphan_outcomes:
            self._warn(f"{bag.path}: {seg.orphan_outcomes} outcome message(s) before the first trigger were "
                       "ignored (publish the outcome after the trigger of its trial)")
        if seg.relabelled:
            self._warn(f"{bag.path}: trial(s) {examples(seg.relabelled)} got several different outcomes; "
                       "the last one is used")

    def _complete(self, trial: Trial[Any], bag: Bag, seen: dict[str, str]) -> Iterator[Trial[Any]]:
        cfg = self.config
        tid = trial.trial_id
        trial.source = str(bag.path)
        if tid in seen:
            other = seen[tid]
            raise ContractError(f"{bag.path}: trial {tid!r}",
                                f"trial id {tid!r} occurs twice ({'in this bag' if other == trial.source else 'also in ' + other})",
                                "publish a unique frame_id on the trigger for every trial (or leave it empty "
                                "to get ids <bag>/trial_NNNN), and key the labels CSV by those ids")
        seen[tid] = trial.source
        label = trial.label
        if self.labels is not None and tid in self.labels:
            label = self.labels[tid]
        label = label.strip() if label else None
        reasons = []
        missing = trial.missing_views(cfg.names)
        if missing:
            reasons.append(f"missing view(s) {missing} (no image after the trigger)")
        if not label:
            reasons.append("no label (no outcome message" + (" and not in the labels CSV)" if self.labels else ")"))
        if reasons:
            self._drop(trial, "; ".join(reasons),
                       "make every camera publish during each trial and publish the outcome after the "
                       "trigger (or list the trial in a labels CSV); or remove the view from the views file")
            return
        images: dict[str, Any] = {}
        for view in cfg.names:
            topic, msgtype, raw = trial.images[view]
            where = f"{bag.path}: trial {tid!r}, view {view!r} ({topic})"
            try:
                msg = bag.deserialize(raw, msgtype, where)
                if self.lazy is not None:
                    images[view] = self._encoded(view, msg, where)
                elif self.decode:
                    img = msg_to_rgb(msg, where)
                    self._count_decode()
                    img = self._fit(view, img, where)
                    images[view] = img if img.flags.writeable and img.base is None else img.copy()
                else:
                    images[view] = msg
            except (ImageError, BagError) as exc:
                self._drop(trial, f"view {view!r}: undecodable image: {exc.problem}", exc.fix, exc)
                return
        if self.lazy is not None and not self._decode_needed(trial, images):
            return
        trial.images = images
        trial.label = label
        self.stats["trials"] += 1
        yield trial


def read_trials(paths: str | Path | Iterable[str | Path], config: ViewsConfig | None = None,
                labels: Mapping[str, str] | None = None, strict: bool = False) -> list[Trial[np.ndarray]]:
    """All complete trials of ``paths`` as a list (convenience for small data; see :class:`TrialReader`)."""
    return list(TrialReader(paths, config, labels=labels, strict=strict))
