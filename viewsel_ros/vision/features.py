"""Image features from the CNN backbone: batched extraction, the feature kinds, on-disk cache.

No ROS here. A :class:`FeatureExtractor` turns uint8 RGB images (optionally cropped to a region of
interest first) into float32 feature vectors of one or more kinds (dimensions for
EfficientNet-Lite0; :func:`feature_dims` gives them for any backbone):

``pooled`` (1280-d)
    The global average of the backbone's last convolutional map ``fmap`` (C=1280, 7x7 for Lite0,
    9x9 for Lite2).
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

``stage1`` ... ``stage7`` (Lite0: 16, 24, 40, 80, 112, 192, 320-d; Lite2: 16, 24, 48, 88, 120, 208, 352)
    The mid-level layers: the global average of the output of the last block of each MBConv stage,
    the backbone's own outputs of the same forward pass (:attr:`BackboneSpec.stage_names`). Raw
    averages like ``pooled`` (the detectors standardise every feature).

``A+B`` (e.g. ``pooled+stage6``, 1280 + 192 = 1472-d)
    The concatenation of vector kinds (``pooled``, ``pyramid``, the stages), columns in the order
    named, each part exactly the kind of that name. ``fmap`` is a map and joins nothing.

:func:`kind_parts` is the one rule of which kinds a backbone gives; the vector kinds from the map are
computed in numpy from ``fmap`` (one (C, S*S) x (S*S, 14) product per image), so ``pooled`` agrees
with the network's own ``pooled`` output to float rounding (~1e-6).

Cache
-----
With ``cache_dir`` set, the backbone's activations of every image (its ``fmap`` and, when the
backbone has them, the pooled stage outputs) are stored in its own ``.npy`` file
(``allow_pickle=False``), content-addressed by a sha256 over the backbone file's sha256, the
preprocessing parameters, the roi and the image, where "the image" is either

* an *encoded* image (an object with ``digest()``, ``decode()`` and ``shape``, such as
  :class:`viewsel_ros.io.encoded_image.EncodedImage` from a bag): its digest of the message bytes,
  fields and target size. The key is computed without decoding, and ``decode()`` is called only on a
  miss, so a warm cache decodes no image; or
* a decoded uint8 RGB array: its shape, dtype and pixel bytes (the verifier, aligned images).

The two kinds of key never collide (a tag keeps them apart), so the same picture read from a bag and
passed as pixels has two entries::

    <cache_dir>/<backbone name>-<backbone sha256[:16]>/<key[:2]>/<key>.npy

Storing the map (and the stage vectors) rather than the kinds lets every kind, pyramid
normalisation or future pooling be derived from a warm cache without CNN work. An entry is one flat
vector, ``fmap`` in C order followed by ``stage1`` ... ``stage7``. The map comes out of a ReLU6 and is
~90 % zeros on natural images, so the entry is stored sparsely (one structured array of flat uint16
indices — uint32 when the vector is longer than 65536, Lite2's 9x9 map — and float32 values,
29-51 kB per image with Lite0, 60-118 kB with Lite2 on four scikit-image photos; a dense float32
vector if that is smaller): with Lite0, 20 views x 1000 trials
is ~0.8 GB in 20 000 files spread over 256 directories. A ``.npy`` loads in about half the time of
the ``.npz`` (a zip of three arrays) the first cache format used; those old entries are ignored
(another key format) and can be deleted. Entries are written to a temporary file in the same
directory and moved into place with ``os.replace``, so an interrupted run never leaves a
half-written entry under a real name; an unreadable or inconsistent entry is reported with a :class:`FeatureCacheWarning`, recomputed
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

#: The feature kinds every backbone gives, from its last convolutional map; a backbone's stage
#: outputs (:func:`backbone_kinds`) and ``+`` joins of vector kinds (:func:`kind_parts`) are kinds too.
FEATURE_KINDS = ("pooled", "pyramid", "fmap")
#: Joins vector kinds into one concatenated kind: ``pooled+stage6``.
KIND_JOIN = "+"
#: Grid sizes of the pyramid levels.
PYRAMID_LEVELS = (1, 2, 3)
#: Bump when preprocessing or the cached content changes, to invalidate old cache entries.
CACHE_FORMAT = "viewsel-act-v3"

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


def _is_encoded(image: object) -> bool:
    """An encoded image (``digest()``, ``decode()``, ``shape``), e.g. an ``io.encoded_image.EncodedImage``."""
    return not isinstance(image, np.ndarray) and hasattr(image, "digest") and hasattr(image, "decode")


def _check_source(image: object, where: str):
    """An RGB array checked, or an encoded image with a valid shape (not decoded)."""
    if _is_encoded(image):
        shape = tuple(image.shape)  # type: ignore[attr-defined]
        if len(shape) != 3 or shape[2] != 3 or shape[0] < 1 or shape[1] < 1:
            raise ImageError(where, f"encoded image has shape {shape}, expected (H, W, 3) with H, W >= 1",
                             "check the recording")
        return image
    return _check_image(image, where)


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


def backbone_kinds(spec) -> tuple[str, ...]:
    """The single feature kinds a backbone gives: :data:`FEATURE_KINDS`, then its stage outputs."""
    return FEATURE_KINDS + tuple(spec.stage_names)


def kind_parts(kind: object, spec, where: str = "feature kinds") -> tuple[str, ...]:
    """The one rule of feature kinds: which kinds a backbone gives, and what a kind is made of.

    A kind is one of :func:`backbone_kinds` (``pooled``, ``pyramid``, ``fmap``, ``stage1`` ...), or
    two or more distinct *vector* kinds (any but ``fmap``) joined with ``+``, e.g. ``pooled+stage6``:
    their concatenation, in the order named.

    Args:
        kind: the name.
        spec: the :class:`~viewsel_ros.vision.backbone.BackboneSpec` the features come from.
        where: names the option or field in errors (``--features``, a manifest field).

    Returns:
        The single kinds it is made of (one for a single kind).

    Raises:
        ConfigError: not a name, a kind the backbone does not give (a stage it has not), ``fmap`` in
            a join, a part named twice or an empty part; the message lists what the backbone gives.
    """
    single = backbone_kinds(spec)
    vectors = [k for k in single if k != "fmap"]
    last = spec.stage_names[-1] if spec.stage_names else "pyramid"
    fix = (f"use one of {', '.join(single)}, or vector kinds joined with '{KIND_JOIN}' "
           f"(e.g. pooled{KIND_JOIN}{last})")
    if not isinstance(kind, str) or not kind.strip():
        raise ConfigError(where, f"a feature kind must be a name, got {kind!r}", fix)
    parts = tuple(p.strip() for p in kind.split(KIND_JOIN))
    for part in parts:
        if not part:
            raise ConfigError(where, f"feature kind {kind!r} has an empty part", fix)
        if part not in single:
            if part.startswith("stage") and part[5:].isdigit():
                have = (f"its stages are {', '.join(spec.stage_names)}" if spec.stage_names
                        else "it gives no stage outputs")
                raise ConfigError(where, f"unknown feature kind {kind!r}: backbone {spec.name!r} has no output "
                                  f"{part!r} ({have})", fix)
            raise ConfigError(where, f"unknown feature kind {kind!r} (backbone {spec.name!r} gives "
                              f"{', '.join(single)})", fix)
    if len(parts) > 1:
        if "fmap" in parts:
            raise ConfigError(where, f"feature kind {kind!r} joins 'fmap', a map (the forest's input), not a vector",
                              f"join only vector kinds ({', '.join(vectors)})")
        twice = sorted({p for p in parts if parts.count(p) > 1})
        if twice:
            raise ConfigError(where, f"feature kind {kind!r} names {twice[0]!r} twice", "name each part once")
    return parts


def feature_dims(spec, kinds: Sequence[str] | None = None, where: str = "feature kinds") -> dict[str, int]:
    """Feature length per kind for a backbone spec, e.g. ``{"pooled": 1280, "pyramid": 17920}``.

    Args:
        spec: the backbone spec.
        kinds: the kinds wanted (validated with :func:`kind_parts`; joins allowed); default every
            single kind of the backbone (:func:`backbone_kinds`).
        where: names the option in errors.

    Raises:
        ConfigError: a kind the backbone does not give (see :func:`kind_parts`).
    """
    cells = sum(k * k for k in PYRAMID_LEVELS)
    base = {"pooled": spec.fmap_channels, "pyramid": spec.fmap_channels * cells,
            "fmap": spec.fmap_channels * spec.fmap_size * spec.fmap_size}
    base.update(zip(spec.stage_names, (int(c) for c in spec.stage_channels)))
    if kinds is None:
        return base
    return {k: sum(base[p] for p in kind_parts(k, spec, where)) for k in kinds}


class FeatureExtractor:
    """Batched CNN feature extraction with an optional content-addressed on-disk cache.

    Not thread-safe: one extractor owns one batch buffer.

    Args:
        backbone: a loaded :class:`~viewsel_ros.vision.backbone.Backbone`.
        kinds: which kinds to return (:func:`kind_parts`: :data:`FEATURE_KINDS`, the backbone's
            stages, ``+`` joins of vector kinds).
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
        ConfigError: unknown or duplicate kinds (or a kind the backbone does not give), a bad batch
            size, or an unusable cache directory.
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
        spec = backbone.spec
        if not kinds or len(set(kinds)) != len(kinds):
            raise ConfigError("feature kinds", f"invalid kinds {list(kinds)!r}",
                              f"choose one or more distinct kinds of {list(backbone_kinds(spec))}")
        parts = {k: kind_parts(k, spec) for k in kinds}
        if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
            raise ConfigError("feature batch_size", f"must be a positive integer, got {batch_size!r}",
                              "use e.g. batch_size=8")
        self.backbone = backbone
        self.kinds = kinds
        self.batch_size = int(batch_size)
        self.cache_dir = Path(cache_dir) if cache_dir is not None else None
        self.pyramid_l2 = bool(pyramid_l2)

        self._channels = spec.fmap_channels
        self._size = spec.fmap_size
        self._pool = pyramid_matrix(self._size, PYRAMID_LEVELS)
        # The (C, S*S) x (S*S, cells) product is done in channel chunks small enough that
        # OpenBLAS runs each on the calling thread (it threads a GEMM only above m*n*k = 262144).
        # A threaded GEMM leaves OpenBLAS worker threads busy-waiting after every call, which on
        # a 2-core machine steals a core from onnxruntime and made extraction up to 3x slower.
        self._chunk = max(1, _SINGLE_THREAD_GEMM // (self._pool.shape[0] * self._pool.shape[1]))
        base_dims = feature_dims(spec)
        self.dims: dict[str, int] = feature_dims(spec, kinds)
        #: per kind its parts and where each goes: [(part, start, stop)]
        self._layout: dict[str, list[tuple[str, int, int]]] = {}
        for k, ps in parts.items():
            start, self._layout[k] = 0, []
            for p in ps:
                self._layout[k].append((p, start, start + base_dims[p]))
                start += base_dims[p]
        self._needs_cells = any(p in ("pooled", "pyramid") for ps in parts.values() for p in ps)
        self._fmap_len = self._channels * self._size * self._size
        #: one image's activations (a cache entry): the flat map, then the stage vectors
        self._stages: dict[str, tuple[int, int]] = {}
        start = self._fmap_len
        for name, c in zip(spec.stage_names, spec.stage_channels):
            self._stages[name] = (start, start + int(c))
            start += int(c)
        self._act_len = start
        self._idx_dtype = np.uint16 if self._act_len <= np.iinfo(np.uint16).max + 1 else np.uint32
        #: a sparse cache entry: one record per non-zero of the activations vector
        self._sparse_dtype = np.dtype([("idx", np.dtype(self._idx_dtype).newbyteorder("<")), ("val", "<f4")])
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
            images: uint8 (H, W, 3) RGB images, or encoded images (see the module docstring:
                decoded only on a cache miss).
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
            img = _check_source(image, where)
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
                    img = _check_source(image, where)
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
            image: uint8 (H, W, 3) image, or an encoded image (not decoded).
            roi: the roi it is extracted with.

        Returns:
            The ``.npy`` path (which may not exist yet), or None if ``cache_dir`` is None.
        """
        if self._cache_root is None:
            return None
        img = _check_source(image, "image")
        return self._entry_path(self._key(img, _check_roi(roi, img, "roi")))

    def cached(self, image, roi: Roi | None = None, where: str = "roi") -> bool:
        """Whether the cache holds an entry for this image and roi (looked up, not read or decoded).

        An entry that turns out unreadable when :meth:`extract` reads it is recomputed then (for an
        encoded image by decoding it at that point). ``where`` names the roi in errors.

        Raises:
            ConfigError: the roi is malformed or not inside the image.
        """
        if self._cache_root is None:
            return False
        img = _check_source(image, "image")
        return self._entry_path(self._key(img, _check_roi(roi, img, where))).is_file()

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
        if _is_encoded(image):  # a miss: now the pixels are needed
            image = _check_image(image.decode(), getattr(image, "where", "") or "encoded image")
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
        outs = self.backbone.run(self._buf[:n])
        fmaps = outs["fmap"].reshape(n, -1)
        stages = [outs[name] for name in self._stages]
        self.forward_images_ += n
        pending = list(self._pending)
        self._reset()
        for i, (key, dest, row) in enumerate(pending):
            act = np.concatenate([fmaps[i]] + [s[i] for s in stages]) if stages else fmaps[i]
            if self._cache_root is not None:
                self._store(key, act)
            self._emit(act, dest, row)

    def _emit(self, act: np.ndarray, dest: dict[str, np.ndarray], row: int) -> None:
        """Write the features of one image's activations (flat map, then stages) into row ``row``."""
        c = self._channels
        flat = act[:self._fmap_len].reshape(c, -1)
        cells = None
        if self._needs_cells:
            cells = np.empty((c, self._pool.shape[1]), dtype=np.float32)  # (C, n_cells)
            for start in range(0, c, self._chunk):
                np.matmul(flat[start:start + self._chunk], self._pool, out=cells[start:start + self._chunk])
        for kind, layout in self._layout.items():
            vec = dest[kind][row]
            for part, a, b in layout:
                if part == "fmap":
                    vec[a:b] = act[:self._fmap_len]
                elif part == "pyramid":
                    vec[a:b].reshape(-1, c)[...] = cells.T
                elif part == "pooled":
                    vec[a:b] = cells[:, 0]
                else:
                    s0, s1 = self._stages[part]
                    vec[a:b] = act[s0:s1]

    def _finish(self, out: dict[str, np.ndarray]) -> None:
        for k, arr in out.items():
            self._finish_array(k, arr)

    def _finish_array(self, kind: str, arr: np.ndarray) -> None:
        if not (self.pyramid_l2 and arr.size):
            return
        for part, a, b in self._layout[kind]:
            if part == "pyramid":
                _l2_blocks(arr[:, a:b], self._channels, PYRAMID_LEVELS)

    # -- cache ----------------------------------------------------------------------------------

    def _key(self, image, roi: Roi | None) -> str:
        digest = hashlib.sha256(self._key_prefix)
        if _is_encoded(image):
            digest.update(f"encoded|{roi}|{image.digest()}".encode())
            return digest.hexdigest()
        digest.update(f"{image.shape}|{image.dtype.str}|{roi}|".encode())
        digest.update(memoryview(np.ascontiguousarray(image)).cast("B"))
        return digest.hexdigest()

    def _entry_path(self, key: str) -> Path:
        assert self._cache_root is not None
        return self._cache_root / key[:2] / f"{key}.npy"

    def _load(self, key: str) -> np.ndarray | None:
        """One image's activations (flat map, then stages) from its entry, or None on a miss."""
        path = self._entry_path(key)
        shape = (self._act_len,)
        try:
            data = np.load(path, allow_pickle=False)
            if not isinstance(data, np.ndarray):
                raise ValueError("not a single array")
            if data.dtype.names is None:  # dense
                if data.shape != shape or data.dtype != np.float32:
                    raise ValueError(f"dense entry {data.dtype} {data.shape}, expected float32 {shape}")
                return data
            if data.ndim != 1 or data.dtype != self._sparse_dtype:
                raise ValueError(f"sparse entry {data.dtype} {data.shape}, expected 1-D {self._sparse_dtype}")
            idx = data["idx"]
            if idx.size and int(idx.max()) >= self._act_len:
                raise ValueError("index out of range")
            flat = np.zeros(self._act_len, dtype=np.float32)
            flat[idx] = data["val"]
            return flat
        except FileNotFoundError:
            return None
        except Exception as exc:  # truncated zip, bad header, missing array, ...
            warnings.warn(f"feature cache entry {path} is unreadable ({type(exc).__name__}: {exc}); "
                          f"recomputing it", FeatureCacheWarning, stacklevel=4)
            return None

    def _store(self, key: str, act: np.ndarray) -> None:
        path = self._entry_path(key)
        flat = np.ascontiguousarray(act, dtype=np.float32).reshape(-1)
        idx = np.flatnonzero(flat)
        if idx.size * self._sparse_dtype.itemsize < flat.nbytes:
            array = np.empty(idx.size, dtype=self._sparse_dtype)
            array["idx"] = idx
            array["val"] = flat[idx]
        else:
            array = flat
        try:
            atomic_write(path, lambda fh: np.save(fh, array, allow_pickle=False))
        except OSError as exc:
            warnings.warn(f"cannot write feature cache entry {path} ({exc}); continuing without it",
                          FeatureCacheWarning, stacklevel=4)

    def __repr__(self) -> str:
        return (f"FeatureExtractor({self.backbone.spec.name!r}, kinds={self.kinds}, "
                f"batch_size={self.batch_size}, cache_dir={str(self.cache_dir) if self.cache_dir else None})")


__all__ = [
    "CACHE_FORMAT",
    "FEATURE_KINDS",
    "KIND_JOIN",
    "PYRAMID_LEVELS",
    "FeatureCacheWarning",
    "FeatureExtractor",
    "backbone_kinds",
    "feature_dims",
    "kind_parts",
    "pyramid_cells",
    "pyramid_matrix",
    "pyramid_pool",
]
