"""Numpy-only prediction and heat maps of a discriminative random forest (``viewsel.forest/1`` arrays).

The estimator that *learns* these arrays is :class:`viewsel_ros.learn.forest.DiscriminativeForest`; it
predicts through :class:`ForestRuntime` on the very same arrays, so a bundle's forest gives at run
time exactly what it gave in training. Nothing in this module's import chain imports scikit-learn
(``viewsel_ros.errors`` is its only package import).

Input: feature maps
    One image is the backbone's last convolutional map ``fmap`` shaped (C, S, S) (1280 x 7 x 7 for
    EfficientNet-Lite0), or that map flattened in C order (``fmap.reshape(-1)``: channel-major,
    then rows, then columns). A patch is a rectangle of cells ``[r0, r1) x [c0, c1)`` of the S x S
    grid; its features are the C channel averages over the rectangle, taken from the map's integral
    image (:func:`integral_maps`) with four look-ups.

Model
    Every internal node ("split") holds one linear classifier on its patch features *plus* the
    decision values of all its ancestors on the path from the root (Yao, Khosla & Fei-Fei's
    discriminative decision trees)::

        d = region_mean(fmap, rect) @ coef + d_ancestors @ anc_coef[:depth] + intercept

    A sample goes right when ``d > 0``. The split's class probability (for heat maps) is
    ``sigmoid(calib_a * d + calib_b)``: the probability of the split's *positive group* of classes
    (``pos_group``; with two classes the group is ``{classes[1]}``). Each leaf holds a class
    distribution; the forest's probabilities are the mean of its trees' leaf distributions.

Heat map (the paper's definition, section III-A)
    The weight of a cell is the sum, over every tree and every split on the image's path through it
    whose patch covers the cell, of that split's probability of the chosen class (its positive group
    probability if the class is in the group, else one minus it). :meth:`ForestRuntime.heatmap`
    gives it on the cell grid; :mod:`viewsel_ros.viz.heatmaps` maps it onto image pixels.

Arrays (``viewsel.forest/1``; plain numeric or unicode arrays, no object dtype, ``allow_pickle=False``)
    ``format`` str; ``classes`` (k,) unicode; ``n_channels`` and ``grid_size`` int scalars;
    per tree ``tree_root`` (T,) int32; per node (N nodes) ``left``, ``right`` (N,) int32 (-1 at
    leaves), ``split`` (N,) int32 (row in the split arrays, -1 at leaves), ``depth`` (N,) int16,
    ``value`` (N, k) float64 (class distribution of the node's training samples); per split
    (Ns splits) ``rect`` (Ns, 4) int16 ``[r0, r1, c0, c1]``, ``coef`` (Ns, C) float32, ``anc_coef``
    (Ns, max_depth) float64 (zero beyond the split's depth), ``intercept``, ``calib_a``,
    ``calib_b`` (Ns,) float64, ``pos_group`` (Ns, k) bool. The estimator adds its
    hyper-parameters as scalars (see :meth:`DiscriminativeForest.to_arrays`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from viewsel_ros.errors import BundleError, DataError

__all__ = [
    "FOREST_ARRAYS_FORMAT",
    "ForestRuntime",
    "as_fmaps",
    "check_forest_arrays",
    "integral_maps",
    "patch_decisions",
    "region_means",
    "region_sums",
]

#: ``format`` entry of a forest's arrays.
FOREST_ARRAYS_FORMAT = "viewsel.forest/1"

_NEED = ("format", "classes", "n_channels", "grid_size", "tree_root", "left", "right", "split", "depth", "value",
         "rect", "coef", "anc_coef", "intercept", "calib_a", "calib_b", "pos_group")


# ----------------------------------------------------------------------------- inputs
def as_fmaps(X: Any, grid_size: int | None = None, n_channels: int | None = None,
             where: str = "forest features") -> tuple[np.ndarray, bool]:
    """Feature maps as a float32 (n, C, S, S) array, from maps or flattened maps.

    Args:
        X: (n, C, S, S) maps, one (C, S, S) map, (n, C*S*S) flattened maps or one (C*S*S,) vector.
        grid_size: S (needed for flattened input; checked for maps when given).
        n_channels: C, checked when given.
        where: what to name in errors.

    Returns:
        ``(maps, single)``: the maps and whether the input was one image.

    Raises:
        DataError: not numeric, wrong shape, empty, or NaN/infinite values.
    """
    try:
        A = np.asarray(X, dtype=np.float32)
    except (TypeError, ValueError):
        raise DataError(where, "feature maps are not numeric",
                        "pass the backbone's fmap, shaped (n, C, S, S) or flattened (n, C*S*S)") from None
    single = A.ndim in (1, 3)
    if single:
        A = A[None]
    if A.ndim == 2:
        if grid_size is None:
            raise DataError(where, f"flattened feature maps {A.shape} need the grid size",
                            "pass maps shaped (n, C, S, S) or set grid_size")
        S = int(grid_size)
        if S < 1 or A.shape[1] % (S * S) or A.shape[1] == 0:
            raise DataError(where, f"{A.shape[1]} features per image is not C x {S} x {S} (a flattened {S}x{S} map)",
                            f"pass fmap.reshape(n, -1) of (n, C, {S}, {S}) maps, or the maps themselves")
        A = A.reshape(A.shape[0], A.shape[1] // (S * S), S, S)
    if A.ndim != 4 or A.shape[2] != A.shape[3] or A.shape[1] == 0 or A.shape[2] == 0:
        raise DataError(where, f"feature maps must be (n, C, S, S) with square S x S cells, got shape {np.shape(X)}",
                        "pass the backbone's fmap output (e.g. (n, 1280, 7, 7))")
    if A.shape[0] == 0:
        raise DataError(where, "no images given", "pass at least one feature map")
    if grid_size is not None and A.shape[2] != int(grid_size):
        raise DataError(where, f"feature maps have a {A.shape[2]}x{A.shape[3]} grid, the forest uses "
                        f"{int(grid_size)}x{int(grid_size)}", "use the backbone the forest was trained with")
    if n_channels is not None and A.shape[1] != int(n_channels):
        raise DataError(where, f"feature maps have {A.shape[1]} channels, the forest expects {int(n_channels)}",
                        "use the backbone the forest was trained with")
    if not np.isfinite(A).all():
        bad = int(np.flatnonzero(~np.isfinite(A.reshape(A.shape[0], -1)).all(axis=1))[0])
        raise DataError(where, f"feature map of image {bad} contains NaN or infinity",
                        "re-extract that image's features")
    return np.ascontiguousarray(A), single


def integral_maps(fmaps: np.ndarray) -> np.ndarray:
    """Integral images of feature maps, channels last: (n, S+1, S+1, C) float64.

    ``I[i, r, c] = sum(fmaps[i, :, :r, :c])`` per channel, so a rectangle's sum is four look-ups.

    Args:
        fmaps: (n, C, S, S) maps.
    """
    n, C, S, _ = fmaps.shape
    out = np.zeros((n, S + 1, S + 1, C), dtype=np.float64)
    out[:, 1:, 1:, :] = np.asarray(fmaps).transpose(0, 2, 3, 1)
    # running sums row by row, then column by column, on contiguous channel vectors: the same
    # additions in the same order as cumsum along each axis (bitwise equal), ~6x faster
    for r in range(2, S + 1):
        out[:, r, 1:] += out[:, r - 1, 1:]
    for c in range(2, S + 1):
        out[:, :, c] += out[:, :, c - 1]
    return out


def region_sums(II: np.ndarray, rows: np.ndarray, rects: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Channel sums of rectangles and their areas: ``(sums, area)``, ``sums[q]`` =
    ``fmaps[rows[q], :, r0:r1, c0:c1].sum((1, 2))`` in ``II``'s dtype (q, C) and ``area`` (q,) int.

    Args:
        II: (n, S+1, S+1, C) integral images (:func:`integral_maps`).
        rows: (q,) image index of each rectangle.
        rects: (q, 4) ``[r0, r1, c0, c1]`` (ends exclusive).
    """
    n, S1, _, C = II.shape
    rows = np.asarray(rows, dtype=np.intp)
    rc = np.asarray(rects, dtype=np.intp)
    r0, r1, c0, c1 = rc[:, 0], rc[:, 1], rc[:, 2], rc[:, 3]
    # the four corners as rows of the flattened maps: one index array per corner (`take` on one axis
    # is ~2x faster than indexing three)
    flat = II.reshape(n * S1 * S1, C)
    top, bottom = (rows * S1 + r0) * S1, (rows * S1 + r1) * S1
    s = flat.take(bottom + c1, axis=0)
    s -= flat.take(top + c1, axis=0)
    s -= flat.take(bottom + c0, axis=0)
    s += flat.take(top + c0, axis=0)
    return s, (r1 - r0) * (c1 - c0)


def patch_decisions(II: np.ndarray, rows: np.ndarray, rects: np.ndarray, coef: np.ndarray,
                    intercept: np.ndarray | float) -> np.ndarray:
    """A split's decision without its ancestors' terms, ``coef[q] . mean_R(fmaps[rows[q]]) + intercept[q]``
    (q,) float64, for the rectangles ``rects`` (arguments as :func:`region_sums`; ``coef`` (q, C) as
    stored, float32). The mean's division comes after the dot product: one pass over (q, C) less."""
    f, area = region_sums(II, rows, rects)
    return np.einsum("qc,qc->q", f, coef, dtype=np.float64) / area + intercept


def region_means(II: np.ndarray, rows: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """Channel averages of rectangles: ``fmaps[rows[q], :, r0:r1, c0:c1].mean((1, 2))`` for every q,
    (q, C) float64 (arguments as :func:`region_sums`)."""
    s, area = region_sums(II, rows, rects)
    return s / area.astype(np.float64)[:, None]


# ----------------------------------------------------------------------------- arrays
def _fix() -> str:
    return "retrain with `viewsel train`"


def check_forest_arrays(d: Mapping[str, np.ndarray], classes: Sequence[str] | None = None,
                        n_channels: int | None = None, where: str = "forest",
                        keys: Sequence[str] | None = None) -> None:
    """Check that ``d`` (``viewsel.forest/1`` arrays) describes a usable forest.

    Args:
        d: the arrays.
        classes: expected class names, if known.
        n_channels: expected feature-map channels, if known.
        where: what to name in errors (e.g. ``weights.npz: forest/view_03``).
        keys: keys that must be present (default: the ones prediction needs).

    Raises:
        BundleError: a key is missing, or a shape, dtype, index or value is inconsistent.
    """
    fix = _fix()
    need = tuple(keys) if keys is not None else _NEED
    missing = [k for k in need if k not in d]
    if missing:
        raise BundleError(where, f"lacks the arrays {missing}", fix)
    fmt = str(np.asarray(d["format"]))
    if fmt != FOREST_ARRAYS_FORMAT:
        raise BundleError(where, f"has format {fmt!r}, expected {FOREST_ARRAYS_FORMAT!r}", fix)
    for key, arr in d.items():
        if np.asarray(arr).dtype.kind == "O":
            raise BundleError(where, f"array {key!r} has object dtype", fix)
    cl = np.asarray(d["classes"])
    if cl.dtype.kind != "U" or cl.ndim != 1 or cl.size < 2:
        raise BundleError(where, f"classes must be a 1-D unicode array of >= 2 names, got {cl.dtype} {cl.shape}", fix)
    if classes is not None and [str(c) for c in cl] != [str(c) for c in classes]:
        raise BundleError(where, f"classes {cl.tolist()} differ from the model's {list(classes)}", fix)
    k = cl.size
    C = int(np.asarray(d["n_channels"]))
    S = int(np.asarray(d["grid_size"]))
    if C < 1 or S < 1:
        raise BundleError(where, f"n_channels = {C} and grid_size = {S} must be >= 1", fix)
    if n_channels is not None and C != int(n_channels):
        raise BundleError(where, f"the forest expects {C}-channel maps, the model's backbone gives {n_channels}", fix)

    def arr(key: str, kinds: str, ndim: int) -> np.ndarray:
        a = np.asarray(d[key])
        if a.dtype.kind not in kinds or a.ndim != ndim:
            raise BundleError(where, f"{key} has dtype {a.dtype} and shape {a.shape}, expected a {ndim}-D "
                              f"{'integer' if kinds == 'iu' else 'float' if kinds == 'f' else 'bool'} array", fix)
        return a

    roots = arr("tree_root", "iu", 1)
    left, right, split = arr("left", "iu", 1), arr("right", "iu", 1), arr("split", "iu", 1)
    depth, value = arr("depth", "iu", 1), arr("value", "f", 2)
    N = left.size
    if roots.size < 1:
        raise BundleError(where, "holds no trees", fix)
    for key, a in (("right", right), ("split", split), ("depth", depth)):
        if a.shape != (N,):
            raise BundleError(where, f"{key} has shape {a.shape}, expected ({N},) like left", fix)
    if value.shape != (N, k):
        raise BundleError(where, f"value has shape {value.shape}, expected ({N}, {k})", fix)
    rect, coef, anc = arr("rect", "iu", 2), arr("coef", "f", 2), arr("anc_coef", "f", 2)
    Ns = rect.shape[0]
    if rect.shape != (Ns, 4) or coef.shape != (Ns, C) or anc.shape[0] != Ns:
        raise BundleError(where, f"split arrays disagree: rect {rect.shape}, coef {coef.shape} (expected ({Ns}, {C})), "
                          f"anc_coef {anc.shape}", fix)
    for key in ("intercept", "calib_a", "calib_b"):
        a = arr(key, "f", 1)
        if a.shape != (Ns,):
            raise BundleError(where, f"{key} has shape {a.shape}, expected ({Ns},)", fix)
        if not np.isfinite(a).all():
            raise BundleError(where, f"{key} contains NaN or infinity", fix)
    pos = arr("pos_group", "b", 2)
    if pos.shape != (Ns, k):
        raise BundleError(where, f"pos_group has shape {pos.shape}, expected ({Ns}, {k})", fix)
    for key, a in (("coef", coef), ("anc_coef", anc), ("value", value)):
        if not np.isfinite(a).all():
            raise BundleError(where, f"{key} contains NaN or infinity", fix)
    if roots.min() < 0 or roots.max() >= N:
        raise BundleError(where, f"tree_root indexes nodes outside 0..{N - 1}", fix)
    internal = split >= 0
    if split.max(initial=-1) >= Ns or (internal & ((left < 0) | (right < 0) | (left >= N) | (right >= N))).any():
        raise BundleError(where, "a split node has a child or split index out of range", fix)
    if ((~internal) & ((left != -1) | (right != -1))).any():
        raise BundleError(where, "a leaf node has children", fix)
    idx = np.flatnonzero(internal)
    if idx.size and ((depth[left[idx]] != depth[idx] + 1).any() or (depth[right[idx]] != depth[idx] + 1).any()):
        raise BundleError(where, "child depths are not their parent's depth + 1 (the trees are not trees)", fix)
    if (depth[roots] != 0).any():
        raise BundleError(where, "a tree root has a non-zero depth", fix)
    if idx.size and int(depth[idx].max()) >= anc.shape[1]:
        raise BundleError(where, f"a split at depth {int(depth[idx].max())} has only {anc.shape[1]} ancestor weights",
                          fix)
    if Ns and ((rect[:, 0] < 0) | (rect[:, 2] < 0) | (rect[:, 1] > S) | (rect[:, 3] > S)
               | (rect[:, 1] <= rect[:, 0]) | (rect[:, 3] <= rect[:, 2])).any():
        raise BundleError(where, f"a patch rectangle is empty or outside the {S}x{S} grid", fix)
    if (np.asarray(d["calib_a"]) < 0).any():
        raise BundleError(where, "calib_a has negative entries (a larger margin must never mean less confidence)", fix)


# ----------------------------------------------------------------------------- runtime
class ForestRuntime:
    """Predict-only discriminative forest from ``viewsel.forest/1`` arrays (numpy only).

    Attributes:
        classes_: (k,) class names. n_channels, grid_size: C and S of the maps it reads.
        n_trees, n_nodes, n_splits, max_depth: sizes.
    """

    def __init__(self, d: Mapping[str, np.ndarray], where: str = "forest") -> None:
        check_forest_arrays(d, where=where)
        self.classes_ = np.asarray(d["classes"], dtype=str).copy()
        self.n_channels = int(np.asarray(d["n_channels"]))
        self.grid_size = int(np.asarray(d["grid_size"]))
        self.tree_root = np.asarray(d["tree_root"], dtype=np.intp).copy()
        self.left = np.asarray(d["left"], dtype=np.intp).copy()
        self.right = np.asarray(d["right"], dtype=np.intp).copy()
        self.split = np.asarray(d["split"], dtype=np.intp).copy()
        self.depth = np.asarray(d["depth"], dtype=np.intp).copy()
        self.value = np.asarray(d["value"], dtype=np.float64).copy()
        self.rect = np.asarray(d["rect"], dtype=np.intp).copy()
        self.coef = np.asarray(d["coef"], dtype=np.float32).copy()
        self.anc_coef = np.asarray(d["anc_coef"], dtype=np.float64).copy()
        self.intercept = np.asarray(d["intercept"], dtype=np.float64).copy()
        self.calib_a = np.asarray(d["calib_a"], dtype=np.float64).copy()
        self.calib_b = np.asarray(d["calib_b"], dtype=np.float64).copy()
        self.pos_group = np.asarray(d["pos_group"], dtype=bool).copy()

    @classmethod
    def from_arrays(cls, d: Mapping[str, np.ndarray], where: str = "forest") -> ForestRuntime:
        """Rebuild from :meth:`DiscriminativeForest.to_arrays` output.

        Raises:
            BundleError: the arrays are incomplete or inconsistent.
        """
        return cls(d, where=where)

    @property
    def n_trees(self) -> int:
        return int(self.tree_root.size)

    @property
    def n_nodes(self) -> int:
        return int(self.left.size)

    @property
    def n_splits(self) -> int:
        return int(self.rect.shape[0])

    @property
    def max_depth(self) -> int:
        return int(self.anc_coef.shape[1])

    def _maps(self, X: Any) -> tuple[np.ndarray, bool]:
        return as_fmaps(X, self.grid_size, self.n_channels)

    # -- traversal
    def decision_path(self, X: Any) -> tuple[np.ndarray, np.ndarray]:
        """Every image's path through every tree and the split decisions on it.

        Args:
            X: feature maps (see :func:`as_fmaps`).

        Returns:
            ``(nodes, decisions)``: (n, T, max_depth + 1) int node indices along the path (the root
            first, -1 after the leaf) and (n, T, max_depth) float64 decision values of the splits
            on it (NaN after the leaf). ``decisions[..., j]`` is the value the split at depth j
            computed; deeper splits read the earlier ones as their ancestor features.

        Raises:
            DataError: the maps do not fit the forest.
        """
        F, _ = self._maps(X)
        return self._paths(integral_maps(F))

    def _paths(self, II: np.ndarray, active: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Paths of every image through every tree (``active`` (n, T) bool: only those pairs; the
        others stay at their tree's root, undescended)."""
        n, T, L = II.shape[0], self.n_trees, self.max_depth
        nodes = np.full((n, T, L + 1), -1, dtype=np.intp)
        dec = np.full((n, T, L), np.nan)
        cur = np.broadcast_to(self.tree_root, (n, T)).copy()
        nodes[:, :, 0] = cur
        go = None if active is None else np.asarray(active, dtype=bool)
        for j in range(L):
            s = self.split[cur]
            ii, tt = np.nonzero(s >= 0) if go is None else np.nonzero((s >= 0) & go)
            if ii.size == 0:
                break
            sp = s[ii, tt]
            d = patch_decisions(II, ii, self.rect[sp], self.coef[sp], self.intercept[sp])
            if j:
                d += np.einsum("qa,qa->q", dec[ii, tt, :j], self.anc_coef[sp, :j])
            dec[ii, tt, j] = d
            c = cur[ii, tt]
            nxt = np.where(d > 0, self.right[c], self.left[c])
            cur[ii, tt] = nxt
            nodes[ii, tt, j + 1] = nxt
        return nodes, dec

    def apply(self, X: Any) -> np.ndarray:
        """Leaf index of every image in every tree: (n, T) (or (T,) for one image)."""
        F, single = self._maps(X)
        nodes, _ = self._paths(integral_maps(F))
        leaf = self._leaves(nodes)
        return leaf[0] if single else leaf

    @staticmethod
    def _leaves(nodes: np.ndarray) -> np.ndarray:
        last = (nodes >= 0).sum(axis=2) - 1
        return np.take_along_axis(nodes, last[..., None], axis=2)[..., 0]

    # -- prediction
    def predict_proba(self, X: Any) -> np.ndarray:
        """Class probabilities (n, k): the mean of the trees' leaf distributions (rows sum to 1)."""
        F, single = self._maps(X)
        P = self._proba(integral_maps(F))
        return P[0] if single else P

    def _proba(self, II: np.ndarray) -> np.ndarray:
        nodes, _ = self._paths(II)
        P = self.value[self._leaves(nodes)].mean(axis=1)
        return P / P.sum(axis=1, keepdims=True)

    def decision_function(self, X: Any) -> np.ndarray:
        """Two classes: ``p(classes[1]) - p(classes[0])``, (n,) (positive means ``classes[1]``).
        More classes: ``proba - 1/k``, (n, k)."""
        P = np.atleast_2d(self.predict_proba(X))
        d = P[:, 1] - P[:, 0] if P.shape[1] == 2 else P - 1.0 / P.shape[1]
        return d[0] if np.ndim(X) in (1, 3) else d

    def predict(self, X: Any) -> np.ndarray:
        """Class names: the most probable class (ties: the first in ``classes_``)."""
        P = np.atleast_2d(self.predict_proba(X))
        out = self.classes_[np.argmax(P, axis=1)]
        return out[0] if np.ndim(X) in (1, 3) else out

    # -- heat maps
    def heatmap(self, X: Any, class_: str | None = None) -> np.ndarray:
        """The paper's heat map on the cell grid (see module doc).

        Args:
            X: feature maps of one image (C, S, S) or several (n, C, S, S) (or flattened).
            class_: the class whose probability weighs the patches; None: each image's predicted class.

        Returns:
            (S, S) float64 cell weights for one image, (n, S, S) for several (>= 0; the sum over
            all trees of the covering path patches' class probabilities).

        Raises:
            DataError: the maps do not fit, or ``class_`` is not one of ``classes_``.
        """
        F, single = self._maps(X)
        if class_ is not None and str(class_) not in set(self.classes_.tolist()):
            raise DataError("heat map", f"unknown class {class_!r}", f"one of {self.classes_.tolist()}")
        II = integral_maps(F)
        nodes, dec = self._paths(II)
        n, S = F.shape[0], self.grid_size
        if class_ is None:
            P = self.value[self._leaves(nodes)].mean(axis=1)
            cls = np.argmax(P, axis=1)
        else:
            cls = np.full(n, int(np.flatnonzero(self.classes_ == str(class_))[0]))
        ii, tt, jj = np.nonzero(~np.isnan(dec))
        node = nodes[ii, tt, jj]
        sp = self.split[node]
        z = self.calib_a[sp] * dec[ii, tt, jj] + self.calib_b[sp]
        p = np.exp(-np.logaddexp(0.0, -z))
        w = np.where(self.pos_group[sp, cls[ii]], p, 1.0 - p)
        rc = self.rect[sp]
        diff = np.zeros((n, S + 1, S + 1))
        np.add.at(diff, (ii, rc[:, 0], rc[:, 2]), w)
        np.add.at(diff, (ii, rc[:, 0], rc[:, 3]), -w)
        np.add.at(diff, (ii, rc[:, 1], rc[:, 2]), -w)
        np.add.at(diff, (ii, rc[:, 1], rc[:, 3]), w)
        H = np.cumsum(np.cumsum(diff, axis=1), axis=2)[:, :S, :S]
        H = np.maximum(H, 0.0)  # exact zeros where no patch covers (cumsum rounding)
        return H[0] if single else H
