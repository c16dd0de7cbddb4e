"""The data set: per-trial, per-view CNN features and outcome labels, built by streaming trials.

Images are turned into features as trials arrive (one trial's images at a time), so a recording
of 20 views × 1000 trials never has to sit in memory as pixels. What stays is, per feature kind,
a float32 array shaped (m trials, n views, D), the labels, the trial ids and a fingerprint of the
training data (a hash over every image's content key and every label), which the model bundle records.

Images may come decoded (RGB arrays) or encoded (``io.encoded_image.EncodedImage``, as a lazy
``TrialReader`` yields them). Encoded images are decoded only where pixels are needed: a feature
cache miss, and the report's example thumbnails of the first trials when those are not in the
thumbnail cache (``<cache_dir>/thumbnails/``, next to the feature maps, keyed by the image digest).
So a build over a warm cache decodes no image; :attr:`Dataset.decoded_images` says how many were.
"""

from __future__ import annotations

import hashlib
import warnings
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from viewsel_ros.contract import Trial, ViewsConfig
from viewsel_ros.errors import DataError
from viewsel_ros.fsutil import atomic_write
from viewsel_ros.progress import Progress
from viewsel_ros.vision.features import FeatureCacheWarning


#: how many example thumbnails per view the data set keeps for the HTML report
EXAMPLES_PER_VIEW = 3
#: a feature kind whose rows pass this many bytes goes to an unnamed temporary file (``$TMPDIR``)
#: and is memory-mapped read-only (the forest's ``fmap``: 245 kB per image, ~5 GB for 20 views x
#: 1000 trials); the readers take one view at a time, so it is never resident all at once
IN_MEMORY_MAX_BYTES = 2 * 2**30
THUMB_SIZE = 160


@dataclass
class Dataset:
    """Features and labels of m trials seen from n views.

    Attributes:
        views: view names, in the order of axis 1 of every feature array.
        trial_ids: (m,) trial ids.
        labels: (m,) class names.
        features: {kind: (m, n, D) float32}.
        fingerprint: sha256 hex over trial ids, labels and the images' content keys (which
            include the backbone checksum and roi), in trial order.
        sources: (m,) the bag each trial came from.
        examples: {view: [small RGB thumbnails]} of the first few trials, for reports.
        image_sizes: {view: (width, height)} of the images the features came from (before the
            roi crop; after alignment when the images were aligned), from the first trial.
        decoded_images: images whose pixels were decoded for this data set (images given as
            arrays count; an encoded image counts once, whoever decoded it: the reader, a feature
            cache miss or a thumbnail). 0 over a warm cache.
    """

    views: tuple[str, ...]
    trial_ids: np.ndarray
    labels: np.ndarray
    features: dict[str, np.ndarray]
    fingerprint: str
    sources: np.ndarray
    examples: dict[str, list[np.ndarray]] = field(default_factory=dict)
    image_sizes: dict[str, tuple[int, int]] = field(default_factory=dict)
    decoded_images: int = 0

    @property
    def classes(self) -> tuple[str, ...]:
        return tuple(sorted(set(self.labels.tolist())))

    @property
    def n_trials(self) -> int:
        return int(self.labels.shape[0])

    def class_counts(self) -> dict[str, int]:
        return dict(sorted(Counter(self.labels.tolist()).items()))

    def X(self, kind: str) -> np.ndarray:
        """The (m, n, D) features of ``kind``."""
        try:
            return self.features[kind]
        except KeyError:
            raise DataError("features", f"feature kind {kind!r} was not extracted",
                            f"choose one of {sorted(self.features)}") from None

    def require_trainable(self, folds: int | None = None) -> None:
        """Raise DataError unless there are >= 2 classes (and >= ``folds`` trials per class)."""
        counts = self.class_counts()
        if len(counts) < 2:
            raise DataError("labels", f"need at least 2 outcome classes to learn, found {counts or 'none'}",
                            "record trials of every outcome (e.g. success and failure)")
        if folds is not None:
            small = {c: k for c, k in counts.items() if k < folds}
            if small:
                raise DataError("labels", f"{folds}-fold cross-validation needs >= {folds} trials per class, "
                                f"found {small}", f"record more trials or pass --folds {max(2, min(counts.values()))}")


def _thumbnail_of(image, cache_dir) -> np.ndarray:
    """The report thumbnail of an RGB array, or of an encoded image (from the thumbnail cache if there)."""
    if isinstance(image, np.ndarray):
        return _thumbnail(image)
    path = None
    if cache_dir is not None:
        d = image.digest()
        path = Path(cache_dir) / "thumbnails" / d[:2] / f"{d}-{THUMB_SIZE}.npy"
        try:
            thumb = np.load(path, allow_pickle=False)
            if (isinstance(thumb, np.ndarray) and thumb.dtype == np.uint8 and thumb.ndim == 3
                    and thumb.shape[2] == 3 and 0 < max(thumb.shape[:2]) <= THUMB_SIZE):
                return thumb
            raise ValueError(f"{thumb.dtype} array of shape {thumb.shape}")
        except FileNotFoundError:
            pass
        except Exception as exc:  # truncated, not .npy, wrong content
            warnings.warn(f"thumbnail cache entry {path} is unreadable ({type(exc).__name__}: {exc}); "
                          "recomputing it", FeatureCacheWarning, stacklevel=3)
    thumb = _thumbnail(image.decode())
    if path is not None:
        try:
            atomic_write(path, lambda fh: np.save(fh, np.ascontiguousarray(thumb), allow_pickle=False))
        except OSError as exc:
            warnings.warn(f"cannot write thumbnail cache entry {path} ({exc}); continuing without it",
                          FeatureCacheWarning, stacklevel=3)
    return thumb


def _thumbnail(img: np.ndarray) -> np.ndarray:
    import cv2

    h, w = img.shape[:2]
    s = THUMB_SIZE / max(h, w)
    if s >= 1:
        return np.ascontiguousarray(img)
    return cv2.resize(img, (max(1, round(w * s)), max(1, round(h * s))), interpolation=cv2.INTER_AREA)


def build_dataset(trials: Iterable[Trial], config: ViewsConfig, extractor, *, kinds: Sequence[str] | None = None,
                  total: int | None = None, progress: Progress | None = None) -> Dataset:
    """Stream trials through the feature extractor into a :class:`Dataset`.

    Args:
        trials: complete, labelled trials with RGB arrays or encoded images (e.g. a
            ``bags.TrialReader``, lazy or not).
        config: the views (their order fixes axis 1; their ``roi`` crops are applied).
        extractor: a ``features.FeatureExtractor`` (its content keys feed the fingerprint).
        kinds: feature kinds to keep (default: all the extractor computes).
        total: number of trials expected, for progress only.
        progress: called as ``progress(done, total, text)`` after each trial.

    Raises:
        DataError: no trial at all.
    """
    previous = extractor.record_keys
    extractor.record_keys = True  # the fingerprint reuses the content keys the extractor computes
    try:
        return _build(trials, config, extractor, kinds, total, progress)
    finally:
        extractor.record_keys = previous


class _Rows:
    """The (1, n, D) float32 rows of one feature kind: in memory, or past IN_MEMORY_MAX_BYTES appended
    to an unnamed temporary file and memory-mapped at the end (same values, read-only)."""

    def __init__(self) -> None:
        self.chunks: list[np.ndarray] = []
        self.nbytes, self.rows, self.fh = 0, 0, None

    def append(self, row: np.ndarray) -> None:
        self.rows += 1
        self.shape = row.shape[1:]
        if self.fh is not None:
            self.fh.write(np.ascontiguousarray(row).tobytes())
            return
        self.chunks.append(row)
        self.nbytes += row.nbytes
        if self.nbytes > IN_MEMORY_MAX_BYTES:
            import tempfile

            self.fh = tempfile.TemporaryFile(prefix="viewsel-features-")
            for c in self.chunks:
                self.fh.write(np.ascontiguousarray(c).tobytes())
            self.chunks = []

    def array(self) -> np.ndarray:
        if self.fh is None:
            return np.concatenate(self.chunks, axis=0)
        self.fh.flush()
        return np.memmap(self.fh, dtype=np.float32, mode="r", shape=(self.rows, *self.shape))


def _build(trials: Iterable[Trial], config: ViewsConfig, extractor, kinds: Sequence[str] | None,
           total: int | None, progress: Progress | None) -> Dataset:
    names = config.names
    rois = [v.roi for v in config.views]
    ids: list[str] = []
    labels: list[str] = []
    sources: list[str] = []
    chunks: dict[str, _Rows] = {}
    examples: dict[str, list[np.ndarray]] = {n: [] for n in names}
    sizes: dict[str, tuple[int, int]] = {}
    digest = hashlib.sha256()
    decoded = 0
    cache_dir = getattr(extractor, "cache_dir", None)
    for i, trial in enumerate(trials):
        images = [trial.images[n] for n in names]
        feats = extractor.extract(images, rois=rois)
        for kind, arr in feats.items():
            if kinds is None or kind in kinds:
                chunks.setdefault(kind, _Rows()).append(np.asarray(arr, dtype=np.float32)[None])
        # the extractor has just hashed every image (its cache key): reuse those digests
        digest.update(trial.trial_id.encode() + b"\0" + str(trial.label).encode() + b"\0")
        digest.update("".join(extractor.last_keys_).encode())
        if len(ids) < EXAMPLES_PER_VIEW:
            for n, img in zip(names, images):
                examples[n].append(_thumbnail_of(img, cache_dir))
                sizes.setdefault(n, (int(img.shape[1]), int(img.shape[0])))
        decoded += sum(1 for img in images if isinstance(img, np.ndarray) or getattr(img, "decoded", True))
        ids.append(trial.trial_id)
        labels.append(str(trial.label))
        sources.append(trial.source)
        if progress is not None:
            progress(i + 1, total or 0, trial.trial_id)
    if not ids:
        raise DataError("bags", "no complete, labelled trial was found",
                        "run `viewsel inspect BAG` to see what the recording holds")
    features = {k: v.array() for k, v in chunks.items()}
    return Dataset(views=tuple(names), trial_ids=np.asarray(ids), labels=np.asarray(labels),
                   features=features, fingerprint=digest.hexdigest(), sources=np.asarray(sources),
                   examples=examples, image_sizes=sizes, decoded_images=decoded)
