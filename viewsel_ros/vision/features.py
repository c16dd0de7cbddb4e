"""Image features from the CNN backbone: batched extraction, pooled/pyramid vectors, on-disk cache.

No ROS here. A :class:`FeatureExtractor` turns uint8 RGB images (optionally cropped to a region of
interest first) into float32 feature vectors of one or more kinds:

``pooled`` (1280-d)
    The global average of the backbone's last convolutional map ``fmap`` (C=1280, 7x7).
``pyramid`` (17920-d = 1280 x 14)
    Region average pooling of ``fmap`` on the levels 1x1, 2x2 and 3x3, concatenated
    level by level, cell by cell in row-major order, channels fastest::

        [ L1 (1280) | L2 cell(0,0) .. cell(1,1) (4 x 1280) | L3 cell(0,0) .. cell(2,2) (9 x 1280) ]

    so ``pyramid[:, :1280] == pooled``. On a 7x7 map the cells overlap like adaptive average
    pooling: cell ``i`` of level ``k`` spans ``floor(i*7/k) .. ceil((i+1)*7/k)`` (exclusive), i.e.
    rows/columns 0-3 and 3-6 for k=2, 0-2, 2-4 and 4-6 for k=3. By default the blocks are *not*
    normalised (``pyramid_l2=False``): raw averages keep the relative activation strength of the
    regions, and the detectors standardise features anyway. ``pyramid_l2=True`` scales each level
    block to unit L2 norm instead; which is better for failure detection is to be measured.

``fmap`` (62720-d = 1280 x 7 x 7)
    The map itself, flattened in C order (channel, row, column): the input of the
    discriminative random forest (:mod:`viewsel_ros.learn.forest`), which pools its own random patches
    of it. 245 kB per image as float32: 20 views x 40 trials hold ~200 MB, 20 x 1000 ~5 GB, so
    load it only for the forest.

The vector kinds are computed in numpy from ``fmap`` (one (C, 49) x (49, 14) product per image), so
``pooled`` agrees with the network's own ``pooled`` output to float rounding (~1e-6).

Cache
-----
With ``cache_dir`` set, the backbone's ``fmap`` of every image is stored in its own ``.npz`` file
(``allow_pickle=False``), content-addressed by the sha256 of the image bytes, its shape, the roi,
the backbone file's sha256 and the preprocessing parameters::

    <cache_dir>/<backbone name>-<backbone sha256[:16]>/<key[:2]>/<key>.npz

Storing the map rather than the vectors lets every kind, pyramid normalisation or future pooling
be derived from a warm cache without CNN work. The map comes out of a ReLU6 and is ~90 % zeros on
natural images, so it is stored sparsely (flat uint16 indices + float32 values, ~35 kB per image;
dense if that is smaller): 20 views x 1000 trials is ~0.7 GB in 20 000 files spread over 256
directories. Entries are written to a temporary file in the same directory and moved into place
with ``os.replace``, so an interrupted run never leaves a half-written entry under a real name;
an unreadable or inconsistent entry is reported with a :class:`FeatureCacheWarning`, recomputed
and overwritten. Stale ``.tmp-*`` files of killed runs can be deleted at any time.
"""

from __future__ import annotations

import hashlib
import math
import os
import warnings
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from viewsel_ros.vision.backbone import Backbone
from viewsel_ros.fsutil import atomic_write
from viewsel_ros.errors import ConfigError, ContractError, ImageError

#: The feature kinds a :class:`FeatureExtractor` can produce.
FEATURE_KINDS = ("pooled", "pyramid", "fmap")
#: Grid sizes of the pyramid levels.
PYRAMID_LEVELS = (1, 2, 3)
#: Bump when preprocessing or the cached content changes, to invalidate old cache entries.
CACHE_FORMAT = "viewsel-fmap-v1"

Roi = tuple[int, int, int, int]

# m*n*k below which OpenBLAS computes a GEMM on the calling thread only (it uses threads from
# 65536 * GEMM_MULTITHREAD_THRESHOLD(4) = 262144 on); kept below that with a margin.
_SINGLE_THREAD_GEMM = 200_000


class FeatureCacheWarning(RuntimeWarning):
    """A cache entry was unreadable or inconsistent and has been recomputed (or not written)."""


def pyramid_cells(size: int, levels: Sequence[int] = PYRAMID_LEVELS) -> list[tuple[int, int, int, int]]:
    """The pyramid cells on a ``size`` x ``size`` map, in feature order.

    Args:
        size: spatial side of the map (7 for EfficientNet-Lite0 at 224).
        levels: grid sizes, e.g. (1, 2, 3).

    Returns:
        ``(y0, y1, x0, x1)`` per cell (end exclusive), level by level, row-major within a level.
    """
    cells = []
    for k in levels:
        bounds = [(math.floor(i * size / k), math.ceil((i + 1) * size / k)) for i in range(k)]
        for y0, y1 in bounds:
            for x0, x1 in bounds:
                cells.append((y0, y1, x0, x1))
    return cells


def pyramid_matrix(size: int, levels: Sequence[int] = PYRAMID_LEVELS) -> np.ndarray:
    """The (size*size, n_cells) float32 matrix whose columns average the pyramid cells.

    Args:
        size: spatial side of the map.
        levels: grid sizes.

    Returns:
        ``P`` such that ``fmap.reshape(C, size*size) @ P`` are the cell averages, shape (C, n_cells).
    """
    cells = pyramid_cells(size, levels)
    mat = np.zeros((size * size, len(cells)), dtype=np.float64)
    for j, (y0, y1, x0, x1) in enumerate(cells):
        mask = np.zeros((size, size), dtype=np.float64)
        mask[y0:y1, x0:x1] = 1.0 / ((y1 - y0) * (x1 - x0))
        mat[:, j] = mask.reshape(-1)
    return mat.astype(np.float32)


def pyramid_pool(fmap: np.ndarray, levels: Sequence[int] = PYRAMID_LEVELS, l2: bool = False) -> np.ndarray:
    """Region average pooling of feature maps into pyramid vectors.

    Args:
        fmap: (C, S, S) or (N, C, S, S) feature map(s).
        levels: grid sizes.
        l2: scale each level block to unit L2 norm.

    Returns:
        float32 (C * n_cells,) or (N, C * n_cells), ordered level, cell, channel (see module doc).
    """
    fmap = np.asarray(fmap, dtype=np.float32)
    single = fmap.ndim == 3
    if single:
        fmap = fmap[None]
    if fmap.ndim != 4 or fmap.shape[2] != fmap.shape[3]:
        raise ValueError(f"fmap must be (C, S, S) or (N, C, S, S), got {fmap.shape}")
    n, c, s, _ = fmap.shape
    mat = pyramid_matrix(s, levels)
    out = np.empty((n, c * mat.shape[1]), dtype=np.float32)
    chunk = max(1, _SINGLE_THREAD_GEMM // (mat.shape[0] * mat.shape[1]))
    for i in range(n):
        flat = np.ascontiguousarray(fmap[i]).reshape(c, s * s)
        cells = np.empty((c, mat.shape[1]), dtype=np.float32)
        for start in range(0, c, chunk):
            np.matmul(flat[start:start + chunk], mat, out=cells[start:start + chunk])
        out[i] = cells.T.reshape(-1)
    if l2:
        _l2_blocks(out, c, levels)
    return out[0] if single else out


def _l2_blocks(vectors: np.ndarray, channels: int, levels: Sequence[int]) -> None:
    """Scale each level block of pyramid vectors (N, D) to unit L2 norm, in place."""
    start = 0
    for k in levels:
        stop = start + k * k * channels
        block = vectors[:, start:stop]
        norm = np.sqrt(np.einsum("ij,ij->i", block, block, dtype=np.float64))
        block /= np.maximum(norm, 1e-12).astype(np.float32)[:, None]
        start = stop


def _check_image(image: object, where: str) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        desc = f"a {image.dtype} array of shape {image.shape}" if isinstance(image, np.ndarray) else type(image).__name__
        raise ImageError(where, f"expected a uint8 (H, W, 3) RGB image, got {desc}",
                         "decode images with viewsel_ros.io.images before feature extraction")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise ImageError(where, f"image is empty ({image.shape[1]}x{image.shape[0]})",
                         "check the recording")
    return image


def _check_roi(roi: object, image: np.ndarray, where: str) -> Roi | None:
    if roi is None:
        return None
    height, width = image.shape[:2]
    try:
        values = tuple(roi)  # type: ignore[arg-type]
        ok = len(values) == 4 and all(
            isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in values)
    except TypeError:
        values, ok = (), False
    if not ok:
        raise ConfigError(where, f"roi must be four integers [x, y, w, h], got {roi!r}",
                          "write the roi as [x, y, width, height] in pixels")
    x, y, w, h = (int(v) for v in values)
    if w < 1 or h < 1 or x < 0 or y < 0 or x + w > width or y + h > height:
        raise ConfigError(
            where,
            f"roi [x, y, w, h] = [{x}, {y}, {w}, {h}] is not inside the {width}x{height} image "
            f"(width x height)",
            f"make the roi satisfy 0 <= x, 0 <= y, w >= 1, h >= 1, x + w <= {width}, y + h <= {height}",
        )
    return (x, y, w, h)


def feature_dims(spec) -> dict[str, int]:
    """Feature length per kind for a backbone spec, e.g. ``{"pooled": 1280, "pyramid": 17920}``."""
    cells = sum(k * k for k in PYRAMID_LEVELS)
    return {"pooled": spec.fmap_channels, "pyramid": spec.fmap_channels * cells,
            "fmap": spec.fmap_channels * spec.fmap_size * spec.fmap_size}


class FeatureExtractor:
    """Batched CNN feature extraction with an optional content-addressed on-disk cache.

    Not thread-safe: one extractor owns one batch buffer.

    Args:
        backbone: a loaded :class:`~viewsel_ros.vision.backbone.Backbone`.
        kinds: which of :data:`FEATURE_KINDS` to return.
        batch_size: images per onnxruntime call.
        cache_dir: directory of the feature-map cache, or None for no cache.
        pyramid_l2: L2-normalise each pyramid level block (see module doc).
        record_keys: keep each image's content key in ``last_keys_`` even without a cache (the
            data set's fingerprint uses them; at run time hashing would only cost time).

    Attributes:
        dims: feature length per kind, e.g. ``{"pooled": 1280, "pyramid": 17920}``.
        forward_images_: images that went through the CNN so far.
        cache_hits_: images whose feature map came from the cache so far.

    Raises:
        ConfigError: unknown or duplicate kinds, a bad batch size, or an unusable cache directory.
    """

    def __init__(
        self,
        backbone: Backbone,
        kinds: Sequence[str] = ("pooled", "pyramid"),
        batch_size: int = 16,
        cache_dir: str | os.PathLike[str] | None = None,
        pyramid_l2: bool = False,
        record_keys: bool = False,
    ) -> None:
        self.record_keys = bool(record_keys)
        if isinstance(kinds, str):
            kinds = (kinds,)
        kinds = tuple(kinds)
        unknown = [k for k in kinds if k not in FEATURE_KINDS]
        if not kinds or unknown or len(set(kinds)) != len(kinds):
            raise ConfigError("feature kinds", f"invalid kinds {list(kinds)!r}",
                              f"choose one or more distinct kinds of {list(FEATURE_KINDS)}")
        if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
            raise ConfigError("feature batch_size", f"must be a positive integer, got {batch_size!r}",
                              "use e.g. batch_size=8")
        self.backbone = backbone
        self.kinds = kinds
        self.batch_size = int(batch_size)
        self.cache_dir = Path(cache_dir) if cache_dir is not None else None
        self.pyramid_l2 = bool(pyramid_l2)

        spec = backbone.spec
        self._channels = spec.fmap_channels
        self._size = spec.fmap_size
        self._pool = pyramid_matrix(self._size, PYRAMID_LEVELS)
        # The (C, S*S) x (S*S, cells) product is done in channel chunks small enough that
        # OpenBLAS runs each on the calling thread (it threads a GEMM only above m*n*k = 262144).
        # A threaded GEMM leaves OpenBLAS worker threads busy-waiting after every call, which on
        # a 2-core machine steals a core from onnxruntime and made extraction up to 3x slower.
        self._chunk = max(1, _SINGLE_THREAD_GEMM // (self._pool.shape[0] * self._pool.shape[1]))
        all_dims = feature_dims(spec)
        self.dims: dict[str, int] = {k: all_dims[k] for k in kinds}
        self._fmap_len = self._channels * self._size * self._size
        self._idx_dtype = np.uint16 if self._fmap_len <= np.iinfo(np.uint16).max + 1 else np.uint32
        self._key_prefix = (
            f"{CACHE_FORMAT}|{spec.name}|{backbone.sha256}|{spec.input_size}|{spec.resize_short}|"
            f"{spec.scale!r}|{spec.offset!r}|"
        ).encode()
        self._cache_root: Path | None = None
        if self.cache_dir is not None:
            self._cache_root = self.cache_dir / f"{spec.name}-{backbone.sha256[:16]}"
            try:
                self._cache_root.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise ConfigError(str(self.cache_dir), f"cannot create the feature cache directory: "
                                  f"{exc.strerror or exc}", "pass a writable cache_dir or None") from None

        self.forward_images_ = 0
        self.cache_hits_ = 0
        #: content keys (sha256 of image, roi, backbone) of the images of the last call, in order
        self.last_keys_: list[str] = []
        self._buf: np.ndarray | None = None
        self._fill = 0
        self._pending: list[tuple[str | None, dict[str, np.ndarray], int]] = []

    # -- public API -----------------------------------------------------------------------------

    def extract(
        self,
        images: Sequence[np.ndarray],
        rois: Sequence[Roi | None] | None = None,
    ) -> dict[str, np.ndarray]:
        """Features of a list of images.

        Args:
            images: uint8 (H, W, 3) RGB images.
            rois: per image an ``(x, y, w, h)`` pixel crop applied before preprocessing, or None
                (for one image or for all).

        Returns:
            ``{kind: float32 array (len(images), dims[kind])}`` for every configured kind.

        Raises:
            ImageError: an image is not a non-empty uint8 (H, W, 3) array.
            ConfigError: an roi is malformed or not inside its image; ``rois`` has the wrong length.
            BackboneError: inference failed.
        """
        n = len(images)
        if rois is not None and len(rois) != n:
            raise ConfigError("rois", f"got {len(rois)} rois for {n} images",
                              "pass one roi (or None) per image")
        checked = []
        for i, image in enumerate(images):
            where = f"images[{i}]"
            img = _check_image(image, where)
            roi = _check_roi(rois[i] if rois is not None else None, img, f"roi of {where}")
            checked.append((img, roi))
        out = {k: np.empty((n, d), dtype=np.float32) for k, d in self.dims.items()}
        self.last_keys_ = []
        self._reset()
        try:
            for i, (img, roi) in enumerate(checked):
                self._submit(img, roi, out, i)
            self._flush()
        finally:
            self._reset()
        self._finish(out)
        return out

    def extract_many(
        self,
        trials: Iterable[Sequence[np.ndarray]],
        rois: Sequence[Roi | None] | None = None,
    ) -> dict[str, np.ndarray]:
        """Features of many trials of ``n_views`` images each, batching across trials.

        Images are consumed as the iterator yields them and preprocessed straight into the
        batch buffer, so only one batch of inputs is held in memory.

        Args:
            trials: per trial a sequence of ``n_views`` uint8 RGB images (the same view order and
                count in every trial).
            rois: per view an ``(x, y, w, h)`` crop or None, used for every trial.

        Returns:
            ``{kind: float32 array (m_trials, n_views, dims[kind])}``.

        Raises:
            ContractError: trials have different numbers of images.
            ImageError, ConfigError, BackboneError: as for :meth:`extract`.
        """
        try:
            m_hint: int | None = len(trials)  # type: ignore[arg-type]
        except TypeError:
            m_hint = None
        n_views: int | None = None
        stacked: dict[str, np.ndarray] | None = None
        per_trial: list[dict[str, np.ndarray]] = []
        m = 0
        self.last_keys_ = []
        self._reset()
        try:
            for t, images in enumerate(trials):
                if n_views is None:
                    n_views = len(images)
                    if rois is not None and len(rois) != n_views:
                        raise ConfigError("rois", f"got {len(rois)} rois for {n_views} views",
                                          "pass one roi (or None) per view")
                    if m_hint is not None:
                        stacked = {k: np.empty((m_hint, n_views, d), dtype=np.float32)
                                   for k, d in self.dims.items()}
                elif len(images) != n_views:
                    raise ContractError(f"trial {t}", f"has {len(images)} images, trial 0 has {n_views}",
                                        "give every trial one image per view, in the same order")
                if stacked is not None:
                    if t >= next(iter(stacked.values())).shape[0]:
                        raise ContractError("trials", f"yielded more than its len() = {m_hint} trials",
                                            "pass a list of trials or a plain iterator")
                    dest = {k: v[t] for k, v in stacked.items()}
                else:
                    dest = {k: np.empty((n_views, d), dtype=np.float32) for k, d in self.dims.items()}
                    per_trial.append(dest)
                for v, image in enumerate(images):
                    where = f"trial {t} view {v}"
                    img = _check_image(image, where)
                    roi = _check_roi(rois[v] if rois is not None else None, img, f"roi of {where}")
                    self._submit(img, roi, dest, v)
                m += 1
            self._flush()
        finally:
            self._reset()
        if stacked is not None:
            out = {k: v[:m] for k, v in stacked.items()}
        else:
            out = {k: (np.stack([p[k] for p in per_trial]) if per_trial
                       else np.empty((0, n_views or 0, d), dtype=np.float32))
                   for k, d in self.dims.items()}
        for k, arr in out.items():
            self._finish_array(k, arr.reshape(-1, self.dims[k]))
        return out

    def cache_file(self, image: np.ndarray, roi: Roi | None = None) -> Path | None:
        """Where the cache entry of an image (and roi) lives, or None without a cache.

        Args:
            image: uint8 (H, W, 3) image.
            roi: the roi it is extracted with.

        Returns:
            The ``.npz`` path (which may not exist yet), or None if ``cache_dir`` is None.
        """
        if self._cache_root is None:
            return None
        img = _check_image(image, "image")
        return self._entry_path(self._key(img, _check_roi(roi, img, "roi")))

    # -- batching -------------------------------------------------------------------------------

    def _reset(self) -> None:
        self._fill = 0
        self._pending.clear()

    def _submit(self, image: np.ndarray, roi: Roi | None, dest: dict[str, np.ndarray], row: int) -> None:
        key = self._key(image, roi) if (self._cache_root is not None or self.record_keys) else ""
        if self.record_keys:
            self.last_keys_.append(key)
        if self._cache_root is not None:
            fmap = self._load(key)
            if fmap is not None:
                self.cache_hits_ += 1
                self._emit(fmap, dest, row)
                return
        if roi is not None:
            x, y, w, h = roi
            image = image[y:y + h, x:x + w]
        if self._buf is None:
            self._buf = self.backbone.empty_batch(self.batch_size)
        self.backbone.preprocess_into(image, self._buf[self._fill])
        self._pending.append((key, dest, row))
        self._fill += 1
        if self._fill == self.batch_size:
            self._flush()

    def _flush(self) -> None:
        n = self._fill
        if n == 0:
            return
        assert self._buf is not None
        fmaps = self.backbone.run(self._buf[:n])["fmap"]
        self.forward_images_ += n
        pending = list(self._pending)
        self._reset()
        for i, (key, dest, row) in enumerate(pending):
            fmap = fmaps[i]
            if self._cache_root is not None:
                self._store(key, fmap)
            self._emit(fmap, dest, row)

    def _emit(self, fmap: np.ndarray, dest: dict[str, np.ndarray], row: int) -> None:
        """Write the features of one (C, S, S) map into row ``row`` of the ``dest`` arrays."""
        c = self._channels
        flat = np.ascontiguousarray(fmap).reshape(c, -1)
        if "fmap" in dest:
            dest["fmap"][row] = flat.reshape(-1)
            if len(dest) == 1:
                return
        cells = np.empty((c, self._pool.shape[1]), dtype=np.float32)  # (C, n_cells)
        for start in range(0, c, self._chunk):
            np.matmul(flat[start:start + self._chunk], self._pool, out=cells[start:start + self._chunk])
        if "pyramid" in dest:
            vec = dest["pyramid"][row]
            vec.reshape(-1, c)[...] = cells.T
            if "pooled" in dest:
                dest["pooled"][row] = vec[:c]
        elif "pooled" in dest:
            dest["pooled"][row] = cells[:, 0]

    def _finish(self, out: dict[str, np.ndarray]) -> None:
        for k, arr in out.items():
            self._finish_array(k, arr)

    def _finish_array(self, kind: str, arr: np.ndarray) -> None:
        if kind == "pyramid" and self.pyramid_l2 and arr.size:
            _l2_blocks(arr, self._channels, PYRAMID_LEVELS)

    # -- cache ----------------------------------------------------------------------------------

    def _key(self, image: np.ndarray, roi: Roi | None) -> str:
        digest = hashlib.sha256(self._key_prefix)
        digest.update(f"{image.shape}|{image.dtype.str}|{roi}|".encode())
        digest.update(memoryview(np.ascontiguousarray(image)).cast("B"))
        return digest.hexdigest()

    def _entry_path(self, key: str) -> Path:
        assert self._cache_root is not None
        return self._cache_root / key[:2] / f"{key}.npz"

    def _load(self, key: str) -> np.ndarray | None:
        path = self._entry_path(key)
        try:
            with np.load(path, allow_pickle=False) as data:
                shape = tuple(int(v) for v in data["shape"])
                if shape != (self._channels, self._size, self._size):
                    raise ValueError(f"map shape {shape}, expected {(self._channels, self._size, self._size)}")
                if "dense" in data.files:
                    fmap = np.array(data["dense"], dtype=np.float32)
                    if fmap.shape != shape:
                        raise ValueError(f"dense map of shape {fmap.shape}")
                    return fmap
                idx = data["idx"]
                val = data["val"]
                if idx.ndim != 1 or val.shape != idx.shape or val.dtype != np.float32 or idx.dtype.kind != "u":
                    raise ValueError("inconsistent sparse arrays")
                if idx.size and int(idx.max()) >= self._fmap_len:
                    raise ValueError("index out of range")
                flat = np.zeros(self._fmap_len, dtype=np.float32)
                flat[idx] = val
                return flat.reshape(shape)
        except FileNotFoundError:
            return None
        except Exception as exc:  # truncated zip, bad header, missing array, ...
            warnings.warn(f"feature cache entry {path} is unreadable ({type(exc).__name__}: {exc}); "
                          f"recomputing it", FeatureCacheWarning, stacklevel=4)
            return None

    def _store(self, key: str, fmap: np.ndarray) -> None:
        path = self._entry_path(key)
        flat = np.ascontiguousarray(fmap, dtype=np.float32).reshape(-1)
        idx = np.flatnonzero(flat)
        if idx.size * (4 + np.dtype(self._idx_dtype).itemsize) < flat.nbytes:
            arrays = {"idx": idx.astype(self._idx_dtype), "val": flat[idx]}
        else:
            arrays = {"dense": flat.reshape(fmap.shape)}
        arrays["shape"] = np.asarray(fmap.shape, dtype=np.int64)
        try:
            atomic_write(path, lambda fh: np.savez(fh, **arrays))
        except OSError as exc:
            warnings.warn(f"cannot write feature cache entry {path} ({exc}); continuing without it",
                          FeatureCacheWarning, stacklevel=4)

    def __repr__(self) -> str:
        return (f"FeatureExtractor({self.backbone.spec.name!r}, kinds={self.kinds}, "
                f"batch_size={self.batch_size}, cache_dir={str(self.cache_dir) if self.cache_dir else None})")


__all__ = [
    "CACHE_FORMAT",
    "FEATURE_KINDS",
    "PYRAMID_LEVELS",
    "FeatureCacheWarning",
    "FeatureExtractor",
    "pyramid_cells",
    "pyramid_matrix",
    "pyramid_pool",
]
