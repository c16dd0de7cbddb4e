"""Fine-grained discriminative random forest (paper section III-A; Yao, Khosla & Fei-Fei, CVPR 2011).

A *discriminative decision tree* puts a strong classifier at every node: the node samples
``n_patches`` random patches (random position, width and height), trains a linear SVM on each
patch's features *together with the decision values of all the node's ancestors* (the augmented
state), and keeps the patch whose split has the highest information gain. A forest grows
``n_estimators`` such trees on bootstrap samples; its probabilities are the mean of the trees'
leaf distributions. Paper defaults (section IV-A): 100 trees, depth 10, at least 11 samples per
node. Prediction, heat maps and the plain-array format live in :mod:`viewsel_ros.runtime.forest`
(numpy only); this module learns.

Patch features: region-averaged backbone activations (chosen)
    An image is the backbone's last convolutional map ``fmap`` (C=1280 channels on a 7x7 grid for
    EfficientNet-Lite0, already computed and cached for the SVM detectors). A patch is a rectangle
    of grid cells (each cell is 32x32 pixels of the 224x224 network input; 784 rectangles exist on
    7x7) and its features are the C channel averages over the rectangle (O(1) per patch from an
    integral image). The alternative the issue names, HOG on the pixels of the same rectangles, was
    measured on the same data and splits by ``bench/bench_forest.py`` (``bags/insertion_40``, 20
    views x 40 trials, 10-fold CV; HOG maps with 36 values per 32x32 cell of the same 224x224
    network input, the same forest): mean accuracy over the views 0.814 with the activations vs
    0.745 with HOG (best view 0.925 vs 0.950; the SVM on pooled activations: 0.730 / 0.925), and
    HOG costs 5.3 ms more per image while the activations cost nothing extra: the verifier has
    the map from the backbone anyway. So the activations are the forest's features.

How a node is trained (all nodes of one depth of all trees at once)
    * Patch features and their scaling: a patch's features are the raw region means, centred on
      the node's (bootstrap weighted) mean and scaled by one number per patch so that their mean
      squared norm is 1; each ancestor decision value is standardized on the node's samples and
      weighted by ``ancestor_weight`` (so one ancestor counts as much as the whole patch block).
      Channels are not rescaled: dividing each by its std over the training cells (the rule
      before issue 13's shared matrices) was 1.0 +- 0.4 points *less* accurate over the views
      (``bags/insertion_40``, 10 x 10 paired, static and active nested within noise) and made every
      fit's Gram matrices its own.
    * Shared Gram matrices: the Gram matrix of any patch on any set of images is then a centred,
      scaled slice of one raw Gram matrix per rectangle, ``K_R[i, j] = <mean_R(fmap_i),
      mean_R(fmap_j)>``. All 784 of them come from 28 float32 products, one per row interval, of
      the cells summed over its rows, each contracted with the column intervals (:func:`_rect_grams`,
      ~40 ms for 36 images), so a node's candidate patches cost no feature work at all, and
      :class:`ForestMaps` computes them once for all the folds of a cross-validation (each fold's
      forest reads its training rows). They take 784 m^2 float32; past ``max_gram_mb`` (2 GiB,
      ~830 trials) each chunk of candidates gets its Gram matrices from region means of the cells
      instead (the same numbers up to float rounding, ``test/test_forest_scale.py``), so no trial
      count is refused.
    * Big nodes: a node with more than ``max_node_samples`` distinct images trains and scores its
      candidates on a random subsample of that many (topped up to 2 per class), so its SVMs do not
      grow with the recording; every image still descends, those outside the subsample by the
      chosen (refitted) SVM's decision, which did not train on them. Forests on <= 128 trials are
      unaffected.
    * Compiled node SVMs: every candidate of every open node of every tree goes through one call of
      the forest's node kernel (``viewsel_ros/learn/forest_node.c``, :func:`_node_svms`): its Gram
      matrix centred and scaled on its node's own images, then its fold SVMs solved by the project's
      SMO (``smo_core.h``, libsvm's algorithm, the one :func:`viewsel_ros.learn.smo.smo` runs) and
      their held-out decisions; bootstrap duplicates are box constraints ``C * count`` (exactly
      equivalent to repeating the sample), classes are balanced on the weighted counts
      (``class_weight="balanced"``).
    * Honest split scoring and routing (beyond the paper): a linear SVM on ~1280 patch features
      separates the few dozen training images of a node perfectly on *any* patch, so in-sample
      information gain cannot tell patches apart and every child would be pure. Each candidate is
      therefore scored by the information gain of its *out-of-fold* decisions (``node_folds``
      stratified folds of the node's distinct images, all solved in the same batched call), the
      chosen patch's SVM is then refitted on all the node's images, and the training images
      descend by their out-of-fold decisions, which are also the ancestor values the children
      see. The leaves' class distributions are thus estimated on decisions the images did not
      train, like the ones test images get.
    * Multi-class (Yao et al.): each candidate splits the classes present at the node into two
      random groups; the gain is measured on the real classes.
    * The node's class probability (heat maps) is a Platt sigmoid of its decision value, fitted
      on the out-of-fold decisions of the chosen patch.
    * Speed (``bench/bench_forest.py --profile``, this 2-core machine): ~0.16-0.23 s of CPU per
      100-tree forest of 36 images in a cross-validation (25 patches x 3 folds per node, ~3 splits
      per tree): about two fifths the node kernel (mostly its SMO), a fifth the numpy of a level's
      nodes (arrays, gains, Platt, routing), a sixth the levels' bookkeeping, the rest the chosen
      patches' rectangle sums and the out-of-bag outputs; the view's maps and Gram matrices are
      prepared once for its folds. The trees are grown serially, vectorised over all nodes of a
      depth; the CV loop grows views in worker processes (:mod:`viewsel_ros.evaluate.forest_workers`).
      A level's arrays are built in chunks of nodes of at most ``_CHUNK_BYTES`` (chunks depend on
      the data only: a seed gives one forest on any thread count).
    * A node becomes a leaf at ``max_depth``, below ``min_samples_split`` (bootstrap-weighted)
      samples, when pure, when a class present has fewer than 2 distinct images (no held-out
      scoring possible) or when no candidate has a positive gain.

Input of :meth:`DiscriminativeForest.fit`: one view's maps, float (m, C, S, S), or flattened
``fmap.reshape(m, -1)`` (m, C*S*S) with ``grid_size`` = S (so the estimator also runs through
:func:`viewsel_ros.evaluate.cv.cross_val_view_predictions` on (m, n_views, C*S*S) features).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin

from viewsel_ros.learn import compiled, one_blas_thread
from viewsel_ros.learn.smo import default_max_iter, platt, warn_unconverged
from viewsel_ros.errors import ConfigError, DataError
from viewsel_ros.runtime.forest import (
    FOREST_ARRAYS_FORMAT,
    ForestRuntime,
    as_fmaps,
    check_forest_arrays,
    integral_maps,
    patch_decisions,
    region_means,
    region_sums,
)

forest_node = compiled("forest_node", "the forest's compiled node SVMs")

__all__ = ["FOREST_ARRAYS_FORMAT", "DiscriminativeForest", "ForestMaps", "gram_bytes", "rectangles"]

_MIN_GAIN = 1e-9
# Memory of one block of a row interval's Gram matrix and its contraction in _rect_grams.
_GRAM_BLOCK_BYTES = 64 * 2**20
# Memory of one chunk of a level's batched node arrays (candidate Gram matrices, fold problems).
_CHUNK_BYTES = 256 * 2**20


def rectangles(S: int) -> tuple[np.ndarray, np.ndarray]:
    """All cell rectangles of an S x S grid and the interval index table.

    Args:
        S: grid side.

    Returns:
        ``(rects, interval_id)``: (R, 4) int ``[r0, r1, c0, c1]`` with ``R = (S(S+1)/2)^2``; rectangle
        ``rid = interval_id[r0, r1] * n_intervals + interval_id[c0, c1]``.
    """
    ivals = [(a, b) for a in range(S) for b in range(a + 1, S + 1)]
    iid = np.full((S + 1, S + 1), -1, dtype=np.intp)
    for t, (a, b) in enumerate(ivals):
        iid[a, b] = t
    iv = np.asarray(ivals, dtype=np.intp)
    rows = np.repeat(iv, len(ivals), axis=0)
    cols = np.tile(iv, (len(ivals), 1))
    return np.concatenate([rows, cols], axis=1), iid


def _rect_grams(M: np.ndarray, S: int) -> np.ndarray:
    """Raw Gram matrices of the region means of every rectangle: (R, m, m) float32.

    ``M``: (m*S*S, C) float32, the cells of m maps on an S x S grid, channels last (row
    ``(i*S + r)*S + c`` is cell (r, c) of map i). ``K[rid, i, j] = <mean_R(map_i), mean_R(map_j)>``
    with the rectangle order of :func:`rectangles`.

    Rows first: for each row interval the cells are summed over its rows, (m*S, C) per interval;
    the Gram matrix of those sums (a symmetric product, at most ~64 MB at a time: blocks of images
    beyond) is then contracted with the column intervals. That is S(S+1)/2 products of (m*S)^2
    entries instead of one of (m*S*S)^2: about half the multiply-adds of the symmetric cell Gram
    matrix, ~40 % less time on a few dozen images.
    """
    m = M.shape[0] // (S * S)
    C = M.shape[1]
    X = M.reshape(m, S, S, C)
    ivals = [(a, b) for a in range(S) for b in range(a + 1, S + 1)]
    nI = len(ivals)
    E = np.zeros((S, S, nI), dtype=np.float32)
    for t, (a, b) in enumerate(ivals):
        E[a:b, a:b, t] = 1.0
    E = E.reshape(S * S, nI)
    ln = np.asarray([b - a for a, b in ivals], dtype=np.float64)
    inv_area2 = (1.0 / np.square(ln[:, None] * ln[None, :])).astype(np.float32)  # (row interval, column interval)
    K = np.empty((nI * nI, m, m), dtype=np.float32)
    step = max(1, min(m, int(_GRAM_BLOCK_BYTES // (4 * 3 * S * S * m))))  # images per block of the product
    t = 0
    for a in range(S):
        H = np.zeros((m, S, C), dtype=np.float32)
        for b in range(a + 1, S + 1):
            H += X[:, b - 1]  # rows a..b-1 summed, per column: (m, S, C)
            Hm = H.reshape(m * S, C)
            for i0 in range(0, m, step):
                i1 = min(m, i0 + step)
                # <sum of column c of image i, sum of column c' of image j>; one block: the symmetric product
                G = Hm @ Hm.T if step >= m else Hm[i0 * S:i1 * S] @ Hm.T
                Gt = G.reshape(i1 - i0, S, m, S).transpose(0, 2, 1, 3).reshape((i1 - i0) * m, S * S)
                T2 = (Gt @ E).reshape(i1 - i0, m, nI) * inv_area2[t]  # (i, j, column interval)
                K[t * nI:(t + 1) * nI, i0:i1] = T2.transpose(2, 0, 1)
            t += 1
    return K


def gram_bytes(m: int, S: int) -> int:
    """Bytes of the shared rectangle Gram matrices of m images on an S x S grid (float32)."""
    return ((S * (S + 1)) // 2) ** 2 * int(m) * int(m) * 4


def _entropy(counts: np.ndarray) -> np.ndarray:
    """Entropy (nats) of weighted class counts along the last axis."""
    tot = counts.sum(axis=-1, keepdims=True)
    p = np.divide(counts, tot, out=np.zeros_like(counts), where=tot > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        lg = np.where(p > 0, np.log(np.where(p > 0, p, 1.0)), 0.0)
    return -(p * lg).sum(axis=-1)


class ForestMaps:
    """Feature maps prepared once for many forest fits (the folds of a cross-validation).

    Holds, for all m maps: the raw maps' integral images (float64, and float32 for the chosen
    patches' coefficients and the out-of-bag outputs) and the shared rectangle Gram matrices of the
    cells (:func:`_rect_grams`; past ``max_gram_mb``, the cells' integral images instead, from which
    each node's candidates get theirs). A forest's fit depends on its images only through these,
    so :meth:`take` gives a training part without any feature work: it indexes the same arrays.
    :meth:`DiscriminativeForest.fit` accepts either maps, which it prepares itself, or a
    ``ForestMaps`` (as scikit-learn's SVC accepts a precomputed kernel).

    The cells are centred on the mean over all m maps before the float32 products: that changes no
    node's centred Gram matrix (a common shift of all feature vectors), only the rounding, and keeps
    the products free of cancellation. So a forest fitted on ``ForestMaps(X).take(rows)`` is the one
    fitted on ``X[rows]`` up to that rounding: its SVMs within the SMO's tolerance, and rarely a
    borderline split (``test/test_forest.py``). For given maps a seed gives one forest, bit for bit.

    Args:
        X: (m, C, S, S) maps, or flattened (m, C*S*S) with ``grid_size`` = S.
        grid_size: S of flattened maps.
        max_gram_mb: memory (MiB) the shared Gram matrices may take (``784 m^2`` float32 on 7x7).
    """

    def __init__(self, X: Any, grid_size: int = 7, max_gram_mb: float = 2048.0, where: str = "ForestMaps") -> None:
        F, _ = as_fmaps(X, int(grid_size), where=where)
        if np.ndim(X) in (1, 3):
            raise DataError(where, "got the map of a single image", "pass (m, C, S, S) maps of m >= 4 trials")
        m, C, S, _ = F.shape
        self.n_channels, self.grid_size = int(C), int(S)
        Fl = np.ascontiguousarray(F.transpose(0, 2, 3, 1), dtype=np.float64)  # (m, S, S, C), one copy
        # raw maps' integral images: the stored coefficients act on raw region means
        self.II = integral_maps(Fl.transpose(0, 3, 1, 2))
        # the same in float32 for the chosen patches' coefficients (stored in float32) and the out-of-bag
        # outputs: half the bytes, so a few dozen images' integral maps stay in cache (~1.5x faster
        # gathers); the routing of a big node's other images uses the float64 maps, as prediction does
        self.II32 = self.II.astype(np.float32)
        X2 = Fl.reshape(m * S * S, C)
        X2 -= X2.mean(axis=0)
        cells = X2.astype(np.float32)
        del X2, Fl
        if gram_bytes(m, S) <= float(max_gram_mb) * 2**20:
            # BLAS on one thread: the products round the same way whatever threads the caller allows
            with one_blas_thread():
                self.K: np.ndarray | None = _rect_grams(cells, S)
            self.IIs: np.ndarray | None = None
        else:
            self.K = None
            self.IIs = integral_maps(cells.reshape(m, S, S, C).transpose(0, 3, 1, 2))
        #: the maps' rows in the arrays above (:meth:`take` narrows it)
        self.rows = np.arange(m)

    def __len__(self) -> int:
        return int(self.rows.size)

    def take(self, rows: Any) -> ForestMaps:
        """The maps ``rows`` (indices into these maps, e.g. a fold's training part): the same
        arrays, no copy."""
        sub = object.__new__(ForestMaps)
        sub.__dict__.update(self.__dict__)
        sub.rows = self.rows[np.asarray(rows, dtype=np.intp)]
        return sub


def _node_svms(Kraw: np.ndarray, gid: np.ndarray, node_of: np.ndarray, rows: np.ndarray, nimg: np.ndarray,
               W: np.ndarray, fold: np.ndarray, kf: np.ndarray, Ka: np.ndarray, ypm: np.ndarray,
               est: DiscriminativeForest) -> tuple[np.ndarray, ...]:
    """Candidates' node SVMs (``viewsel_ros/learn/forest_node.c``, whose header specifies them).

    Candidate b (of node ``node_of[b]``, raw Gram matrix ``Kraw[gid[b]]`` on the node's ``rows``):
    its Gram matrix centred and scaled on the node's images plus the ancestors' ``Ka``, then one
    balanced, bootstrap-weighted SVM per fold on the images the fold leaves in (``fold`` -1: never
    held out). Returns ``(oof, nu, ok, alpha, bias)``: the held-out decisions (B, n_max), the
    patch scales (B,), non-degenerate patches (B,) bool, dual coefficients (B, kfm, n_max) and
    intercepts (B, kfm).
    """
    B, n_max = ypm.shape
    J, kfm = rows.shape[0], int(kf.max())
    i64 = lambda a: np.ascontiguousarray(a, dtype=np.int64)  # noqa: E731
    oof, nu, ok = np.empty((B, n_max)), np.empty(B), np.empty(B, dtype=np.uint8)
    alpha, bias = np.empty((B, kfm, n_max)), np.empty((B, kfm))
    max_iter = default_max_iter(n_max)
    left = forest_node.candidates(np.ascontiguousarray(Kraw, dtype=np.float32), i64(gid), i64(node_of), i64(rows),
                                  i64(nimg), np.ascontiguousarray(W, dtype=np.float64), i64(fold), i64(kf),
                                  np.ascontiguousarray(Ka, dtype=np.float64), np.ascontiguousarray(ypm, dtype=np.float64),
                                  float(est.C), float(est.tol), max_iter, oof, nu, ok, alpha, bias,
                                  Kraw.shape[0], Kraw.shape[1], B, J, n_max, kfm)
    warn_unconverged(left, max_iter, est.tol)
    return oof, nu, ok.astype(bool), alpha, bias


class _Builder:
    """Grows all trees of one forest level by level (one batched SVM call per level, phase and chunk)."""

    def __init__(self, est: DiscriminativeForest, maps: ForestMaps, y_idx: np.ndarray, k: int) -> None:
        self.est = est
        m, C, S = len(maps), maps.n_channels, maps.grid_size
        self.m, self.C, self.S, self.k = m, C, S, k
        self.y = y_idx
        Y1 = np.zeros((m, k))
        Y1[np.arange(m), y_idx] = 1.0
        self.Y1 = Y1
        # the training images' rows in the maps' arrays: every image index below (0..m-1) goes through g
        self.maps, self.g = maps, maps.rows
        self.rects, self.iid = rectangles(S)
        self.nI = (S * (S + 1)) // 2
        self.L = int(est.max_depth)
        self.cap = int(est.max_node_samples)
        # output
        self.nodes: list[dict[str, Any]] = []
        self.splits: list[dict[str, Any]] = []

    # -- node bookkeeping
    def new_node(self, depth: int, idx: np.ndarray, w: np.ndarray) -> int:
        counts = (self.Y1[idx] * w[:, None]).sum(axis=0)
        self.nodes.append({"depth": depth, "left": -1, "right": -1, "split": -1,
                           "value": counts / counts.sum()})
        return len(self.nodes) - 1

    def grow(self, rngs: list[np.random.Generator]) -> None:
        est = self.est
        open_: list[dict[str, Any]] = []
        self.inbag = np.zeros((len(rngs), self.m), dtype=bool)
        for t, rng in enumerate(rngs):
            if est.bootstrap:
                cnt = np.bincount(rng.integers(0, self.m, self.m), minlength=self.m)
            else:
                cnt = np.ones(self.m, dtype=np.int64)
            idx = np.flatnonzero(cnt)
            self.inbag[t, idx] = True
            w = cnt[idx].astype(np.float64)
            nid = self.new_node(0, idx, w)
            open_.append({"node": nid, "tree": t, "idx": idx, "w": w, "anc": np.zeros((idx.size, 0))})
        self.roots = [o["node"] for o in open_]
        for depth in range(self.L + 1):
            if not open_:
                break
            open_ = self.level(open_, depth, rngs)

    # -- one level
    def subsample(self, rng: np.random.Generator, yl: np.ndarray, present: np.ndarray) -> np.ndarray:
        """Sorted positions of the ``max_node_samples`` images a big node trains its SVMs on: a
        random draw, topped up so that every class present keeps >= 2 images (held-out scoring)."""
        perm = rng.permutation(yl.size)
        take = np.zeros(yl.size, dtype=bool)
        take[perm[:self.cap]] = True
        for c in present:
            have = int(np.count_nonzero(take & (yl == c)))
            if have < 2:
                extra = [p for p in perm[self.cap:] if yl[p] == c][:2 - have]
                take[extra] = True
        return np.flatnonzero(take)

    def level(self, open_: list[dict[str, Any]], depth: int, rngs: list[np.random.Generator]) -> list[dict[str, Any]]:
        est, S, k = self.est, self.S, self.k
        P = int(est.n_patches)
        cand: list[dict[str, Any]] = []
        two_class = np.tile(np.array([False, True]), (P, 1))  # every patch: classes[1] is the positive group
        for o in open_:
            idx, w = o["idx"], o["w"]
            yl = self.y[idx]
            ucount = np.bincount(yl, minlength=k)
            present = np.flatnonzero(ucount)
            if (depth >= self.L or w.sum() < est.min_samples_split or present.size < 2
                    or (k == 2 and ucount.min() < 2)):
                continue
            rng = rngs[o["tree"]]
            hs = rng.integers(1, S + 1, P)
            r0 = rng.integers(0, S - hs + 1)
            ws = rng.integers(1, S + 1, P)
            c0 = rng.integers(0, S - ws + 1)
            rid = self.iid[r0, r0 + hs] * self.nI + self.iid[c0, c0 + ws]
            if k == 2:
                pos_group = two_class  # read only
            else:
                pos_group = np.zeros((P, k), dtype=bool)
                for p in range(P):
                    perm = rng.permutation(present)
                    cut = int(rng.integers(1, present.size))
                    pos_group[p, perm[:cut]] = True
            node = {**o, "rid": rid, "pos_group": pos_group, "sub": None}
            if idx.size > self.cap:
                # a big node: its candidates train (and are scored) on a random subsample; every
                # image still descends, the others by the chosen SVM's decision (held out from it)
                sub = self.subsample(rng, yl, present)
                node.update(sub=sub, all_idx=idx, all_w=w, all_anc=o["anc"], idx=idx[sub], w=w[sub],
                            anc=o["anc"][sub])
                yl = yl[sub]
                ucount = np.bincount(yl, minlength=k)
            kf = int(min(est.node_folds, max(2, ucount[present].min())))
            fold = np.empty(yl.size, dtype=np.intp)
            for c in present:
                mem = np.flatnonzero(yl == c)
                fold[rng.permutation(mem)] = (int(rng.integers(kf)) + np.arange(mem.size)) % kf
            node.update(kf=kf, fold=fold)
            cand.append(node)
        nxt: list[dict[str, Any]] = []
        # chunks of nodes (in order) so that a level's batched arrays stay within _CHUNK_BYTES
        start = 0
        while start < len(cand):
            stop, n_max, kfm = start, 0, 0
            while stop < len(cand):
                n2, k2 = max(n_max, cand[stop]["idx"].size), max(kfm, cand[stop]["kf"])
                # the node's ancestor Gram matrix; per candidate its dual coefficients, decisions, targets,
                # class weights and (without the shared matrices) its own raw Gram matrix
                per = n2 * n2 * 8 + P * (n2 * 8 * (k2 + 6 + self.k) + (n2 * n2 * 4 if self.maps.K is None else 0))
                if stop > start and (stop + 1 - start) * per > _CHUNK_BYTES:
                    break
                n_max, kfm, stop = n2, k2, stop + 1
            nxt.extend(self.split_nodes(cand[start:stop], depth))
            start = stop
        return nxt

    def gram_source(self, Iidx: np.ndarray, ridf: np.ndarray, P: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The candidates' raw rectangle Gram matrices, as :func:`_node_svms` reads them: ``(Kraw, gid, rows)``,
        candidate b's matrix being ``Kraw[gid[b]][rows[j], rows[j]]`` on its node j's images.

        With the shared matrices these are the maps' ``K``, the rectangles and the images' rows; else each
        candidate's matrix on its node's images (padded to ``n_max``) from region means of the cells."""
        if self.maps.K is not None:
            return self.maps.K, ridf, self.g[Iidx]
        J, n = Iidx.shape
        B = ridf.size
        Ib = np.repeat(self.g[Iidx], P, axis=0)
        Kr = np.empty((B, n, n), dtype=np.float32)
        step = max(1, int(_CHUNK_BYTES // (8 * n * self.C * 2)))
        for b0 in range(0, B, step):
            b1 = min(B, b0 + step)
            r = np.repeat(self.rects[ridf[b0:b1]], n, axis=0)
            f = region_means(self.maps.IIs, Ib[b0:b1].ravel(), r).reshape(b1 - b0, n, self.C)
            Kr[b0:b1] = np.matmul(f, f.transpose(0, 2, 1))
        return Kr, np.arange(B), np.broadcast_to(np.arange(n), (J, n))

    def split_nodes(self, cand: list[dict[str, Any]], depth: int) -> list[dict[str, Any]]:
        est, k = self.est, self.k
        P = int(est.n_patches)
        J = len(cand)
        n_max = max(c["idx"].size for c in cand)
        B = J * P
        Iidx = np.zeros((J, n_max), dtype=np.intp)
        mask = np.zeros((J, n_max), dtype=bool)
        W = np.zeros((J, n_max))
        fold = np.full((J, n_max), -1, dtype=np.intp)
        Ka = np.zeros((J, n_max, n_max))
        node_std = []  # per node: normalised bootstrap weights, ancestors' mean, std, standardized values
        rid = np.empty((J, P), dtype=np.intp)
        posg = np.empty((J, P, k), dtype=bool)
        for j, c in enumerate(cand):
            n = c["idx"].size
            Iidx[j, :n] = c["idx"]
            mask[j, :n] = True
            W[j, :n] = c["w"]
            fold[j, :n] = c["fold"]
            rid[j] = c["rid"]
            posg[j] = c["pos_group"]
            A = c["anc"]
            wn = c["w"] / c["w"].sum()
            am = wn @ A if A.shape[1] else np.zeros(0)
            asd = np.sqrt(np.maximum(wn @ np.square(A - am), 0.0)) if A.shape[1] else np.zeros(0)
            asd = np.where(asd > 1e-12, asd, np.inf)  # a constant ancestor carries nothing: weight 0
            Az = (A - am) / asd
            node_std.append((wn, am, asd, Az))
            if A.shape[1]:
                Ka[j, :n, :n] = float(est.ancestor_weight) * (Az @ Az.T)
        nimg = mask.sum(axis=1)
        kf = np.asarray([c["kf"] for c in cand])
        ridf = rid.reshape(B)
        Ib = np.repeat(Iidx, P, axis=0)
        mb = np.repeat(mask, P, axis=0)
        # targets (B, n_max): +1 for the positive group
        ycls = self.y[Iidx]  # (J, n_max), padding reads image 0 (unused)
        ypm = np.where(np.take_along_axis(np.repeat(posg, n_max, axis=1).reshape(J, P, n_max, k),
                                          ycls[:, None, :, None], axis=3)[..., 0], 1.0, -1.0).reshape(B, n_max)
        # every candidate's centred, scaled Gram matrix (+ ancestors) and its out-of-fold SVMs, compiled
        Kraw, gid, rows = self.gram_source(Iidx, ridf, P)
        oof, nu, okc, _, _ = _node_svms(Kraw, gid, np.repeat(np.arange(J), P), rows, nimg, W, fold, kf, Ka, ypm, est)
        # information gain of the out-of-fold split on the real classes
        Wb = np.repeat(W, P, axis=0)
        Yw = self.Y1[Ib] * (Wb * mb)[:, :, None]
        right = (oof > 0) & mb
        cR = np.einsum("bi,bik->bk", right.astype(np.float64), Yw)
        call = Yw.sum(axis=1)
        cL = call - cR
        tot = call.sum(axis=1)
        gain = _entropy(call) - (cR.sum(1) / tot) * _entropy(cR) - (cL.sum(1) / tot) * _entropy(cL)
        gain = np.where(okc, gain, -np.inf).reshape(J, P)
        best = np.argmax(gain, axis=1)
        split_j = np.flatnonzero(gain[np.arange(J), best] > _MIN_GAIN)
        if split_j.size == 0:
            return []
        bsel = split_j * P + best[split_j]
        # refit the chosen patches on all the node's (sampled) images: one fold, which holds out none
        _, _, _, a_all, b_all = _node_svms(Kraw, gid[bsel], split_j, rows, nimg, W, np.full_like(fold, -1),
                                           np.ones_like(kf), Ka, ypm[bsel], est)
        a_all, b_all = a_all[:, 0], b_all[:, 0]
        v_all = mb[bsel]
        # node probabilities: Platt on the out-of-fold decisions of the chosen patch
        ca, cb = platt(oof[bsel], ypm[bsel] > 0, Wb[bsel] * v_all)
        nxt: list[dict[str, Any]] = []
        for q, j in enumerate(split_j):
            c = cand[j]
            b = int(bsel[q])
            n = c["idx"].size
            ay = (a_all[q] * ypm[b])[:n]
            r = self.rects[ridf[b]]
            # the raw region means' weighted mean mu and sum(ay f) (= ay (f - mu): sum(ay) = 0, the SVM's
            # equality constraint), both from the rectangle sums in one product
            f, area = region_sums(self.maps.II32, self.g[c["idx"]], np.broadcast_to(r, (n, 4)))
            wn, am, asd, Az = node_std[j]
            mu, coef = (np.stack([wn, ay]) @ f) / float(area[0])
            coef /= nu[b]
            anc = np.zeros(self.L)
            anc[:depth] = float(est.ancestor_weight) * (ay @ Az) / asd
            inter = float(b_all[q]) - float(mu @ coef) - float(am @ anc[:depth])
            sid = len(self.splits)
            self.splits.append({"rect": r.copy(), "coef": coef, "anc_coef": anc, "intercept": inter,
                                "calib_a": float(ca[q]), "calib_b": float(cb[q]), "pos_group": posg[j, best[j]].copy()})
            node = self.nodes[c["node"]]
            node["split"] = sid
            d = oof[b, :n]
            idx_n, w_n, anc_n = c["idx"], c["w"], c["anc"]
            if c["sub"] is not None:
                # the images outside the subsample: the chosen SVM's decision (as at run time)
                idx_n, w_n, anc_n = c["all_idx"], c["all_w"], c["all_anc"]
                rest = np.ones(idx_n.size, dtype=bool)
                rest[c["sub"]] = False
                ir = idx_n[rest]
                dr = patch_decisions(self.maps.II, self.g[ir], np.broadcast_to(r, (ir.size, 4)),
                                     np.broadcast_to(coef.astype(np.float32), (ir.size, self.C)), inter)
                if depth:
                    dr += anc_n[rest] @ anc[:depth]
                d_all = np.empty(idx_n.size)
                d_all[c["sub"]] = d
                d_all[rest] = dr
                d = d_all
            go = d > 0
            for side, sel in (("left", ~go), ("right", go)):
                idx = idx_n[sel]
                w = w_n[sel]
                child = self.new_node(depth + 1, idx, w)
                node[side] = child
                anc_c = np.concatenate([anc_n[sel], d[sel][:, None]], axis=1)
                nxt.append({"node": child, "tree": c["tree"], "idx": idx, "w": w, "anc": anc_c})
        return nxt

    def arrays(self) -> dict[str, np.ndarray]:
        N, Ns, k = len(self.nodes), len(self.splits), self.k
        d = {
            "tree_root": np.asarray(self.roots, dtype=np.int32),
            "left": np.asarray([n["left"] for n in self.nodes], dtype=np.int32),
            "right": np.asarray([n["right"] for n in self.nodes], dtype=np.int32),
            "split": np.asarray([n["split"] for n in self.nodes], dtype=np.int32),
            "depth": np.asarray([n["depth"] for n in self.nodes], dtype=np.int16),
            "value": np.asarray([n["value"] for n in self.nodes], dtype=np.float64).reshape(N, k),
        }
        sp = self.splits
        d["rect"] = np.asarray([s["rect"] for s in sp], dtype=np.int16).reshape(Ns, 4)
        d["coef"] = np.asarray([s["coef"] for s in sp], dtype=np.float32).reshape(Ns, self.C)
        d["anc_coef"] = np.asarray([s["anc_coef"] for s in sp], dtype=np.float64).reshape(Ns, self.L)
        for key in ("intercept", "calib_a", "calib_b"):
            d[key] = np.asarray([s[key] for s in sp], dtype=np.float64).reshape(Ns)
        d["pos_group"] = np.asarray([s["pos_group"] for s in sp], dtype=bool).reshape(Ns, k)
        return d


class DiscriminativeForest(ClassifierMixin, BaseEstimator):
    """Random forest of discriminative decision trees on feature-map patches (see module doc).

    Args:
        n_estimators: trees (paper: 100).
        max_depth: deepest split depth + 1, i.e. the longest root-to-leaf path (paper: 10).
        min_samples_split: nodes with fewer (bootstrap-weighted) training samples are leaves (paper: 11).
        n_patches: random patches tried per node (on ``bags/insertion_40``, 20 views, 10-fold CV,
            mean accuracy: 10 -> 0.789, 15 -> 0.805, 25 -> 0.806, 50 -> 0.809 at 1.6x the time).
        node_folds: folds of the out-of-fold scoring of a node's candidates (>= 2; 2 was as accurate
            there, 0.808, and 20 % faster).
        C: SVM regularisation on the normalised patch features (see module doc; 0.1 -> 0.694,
            1 -> 0.806, 10 -> 0.809 there).
        ancestor_weight: weight of each standardized ancestor decision value in the node SVMs
            (0 switches the augmentation off).
        max_node_samples: a node with more distinct training images trains and scores its
            candidate SVMs on a random subsample of this many (topped up to >= 2 per class); all
            its images still descend, the others by the chosen SVM's decision, which is held out
            for them. With the default no node of a forest on up to 128 trials is subsampled.
        max_gram_mb: memory (MiB) the shared per-rectangle Gram matrices (784 m^2 float32 on 7x7,
            i.e. 2 GiB at ~830 trials) may take; beyond it every node's Gram matrices are computed
            from region means instead (the same forest up to float rounding, slower).
        bootstrap: grow each tree on a bootstrap sample (False: every tree on all samples).
        oob_score: also compute the out-of-bag probabilities and accuracy of the training trials
            (each trial through the ~37 % of trees whose bootstrap sample left it out; ~20 ms for
            40 trials): an estimate of the forest's accuracy without any extra fit, e.g. to choose
            a view inside a training part instead of an inner cross-validation.
        grid_size: S of flattened input maps (and the grid every input must have).
        tol: SMO stopping tolerance.
        random_state: seed (int) of everything random; None: fresh entropy (not reproducible).

    Attributes:
        classes_: sorted class names. n_features_in_: C * S * S. n_channels_: C. grid_size_: S.
        n_nodes_, n_splits_: totals over the trees. depth_: deepest split depth reached + 1.
        oob_decision_function_: (m, k) out-of-bag class probabilities of the training trials (NaN
        rows for trials in every tree's sample); oob_score_: their accuracy (with ``oob_score``).
        runtime_: the :class:`~viewsel_ros.runtime.forest.ForestRuntime` on the learned arrays (all
        prediction goes through it, so :meth:`to_arrays` / :meth:`from_arrays` round trips predict
        identically).
    """

    def __init__(self, n_estimators: int = 100, max_depth: int = 10, min_samples_split: int = 11,
                 n_patches: int = 25, node_folds: int = 3, C: float = 1.0, ancestor_weight: float = 1.0,
                 bootstrap: bool = True, oob_score: bool = False, grid_size: int = 7, tol: float = 1e-3,
                 random_state: int | None = 0, max_node_samples: int = 128, max_gram_mb: float = 2048.0) -> None:
        self.n_estimators = n_estimators
        self.max_depth = max_depth
        self.min_samples_split = min_samples_split
        self.n_patches = n_patches
        self.node_folds = node_folds
        self.C = C
        self.ancestor_weight = ancestor_weight
        self.bootstrap = bootstrap
        self.oob_score = oob_score
        self.grid_size = grid_size
        self.tol = tol
        self.random_state = random_state
        self.max_node_samples = max_node_samples
        self.max_gram_mb = max_gram_mb

    # -- fitting
    def _check_params(self) -> None:
        def pos_int(name: str, lo: int) -> None:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ConfigError(f"DiscriminativeForest.{name}", f"must be an integer >= {lo}, got {v!r}",
                                  f"use e.g. {name}={DiscriminativeForest().get_params()[name]!r}")

        for name, lo in (("n_estimators", 1), ("max_depth", 1), ("min_samples_split", 2), ("n_patches", 1),
                         ("node_folds", 2), ("grid_size", 1), ("max_node_samples", 4)):
            pos_int(name, lo)
        for name in ("C", "tol", "max_gram_mb"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.number)) or not float(v) > 0:
                raise ConfigError(f"DiscriminativeForest.{name}", f"must be a positive number, got {v!r}",
                                  "use e.g. C=1.0, tol=1e-3, max_gram_mb=2048")
        v = self.ancestor_weight
        if isinstance(v, bool) or not isinstance(v, (int, float, np.number)) or not float(v) >= 0:
            raise ConfigError("DiscriminativeForest.ancestor_weight", f"must be a number >= 0, got {v!r}",
                              "use 1.0 (0 switches the ancestor augmentation off)")
        if self.oob_score and not self.bootstrap:
            raise ConfigError("DiscriminativeForest.oob_score", "out-of-bag estimates need bootstrap=True",
                              "set bootstrap=True or oob_score=False")
        rs = self.random_state
        if rs is not None and (isinstance(rs, bool) or not isinstance(rs, (int, np.integer)) or rs < 0):
            raise ConfigError("DiscriminativeForest.random_state",
                              f"must be a non-negative integer or None, got {rs!r}", "use e.g. random_state=0")

    def fit(self, X: Any, y: Any) -> DiscriminativeForest:
        """Grow the forest.

        Args:
            X: one view's feature maps, (m, C, S, S) or flattened (m, C*S*S) (see module doc), or
                their :class:`ForestMaps` (or a part of them, :meth:`ForestMaps.take`), which were
                prepared with their own ``max_gram_mb``.
            y: (m,) class names.

        Returns:
            self.

        Raises:
            DataError: bad shapes or values, fewer labels than maps, one class only, a class with
                fewer than 2 trials, or ForestMaps on another grid than ``grid_size``.
            ConfigError: invalid hyper-parameters.
        """
        self._check_params()
        where = "DiscriminativeForest.fit"
        if isinstance(X, ForestMaps):
            maps = X
            if maps.grid_size != int(self.grid_size):
                raise DataError(where, f"the ForestMaps are on a {maps.grid_size}x{maps.grid_size} grid, the forest's "
                                f"grid_size is {self.grid_size}", f"set grid_size={maps.grid_size}")
        else:
            maps = ForestMaps(X, int(self.grid_size), float(self.max_gram_mb), where=where)
        labels = np.asarray(y).astype(str).ravel()
        m = len(maps)
        if labels.shape[0] != m:
            raise DataError(where, f"{m} feature maps but {labels.shape[0]} labels", "pass one label per trial")
        classes, y_idx = np.unique(labels, return_inverse=True)
        if classes.size < 2:
            raise DataError(where, f"the training labels hold a single class {classes.tolist()} ({m} trials); "
                            "a detector needs at least two", "record trials of the other outcome(s) too")
        counts = np.bincount(y_idx)
        if counts.min() < 2:
            few = [str(classes[c]) for c in np.flatnonzero(counts < 2)]
            raise DataError(where, f"too few samples: class(es) {few} have a single trial; the forest scores "
                            "its splits on held-out trials and needs at least 2 trials of every class",
                            "record more trials of that class")
        ss = np.random.SeedSequence(None if self.random_state is None else int(self.random_state))
        rngs = [np.random.default_rng(s) for s in ss.spawn(int(self.n_estimators))]
        # BLAS on one thread (as for the maps' Gram products): a seed gives the same forest whatever
        # threads the caller allows (and the CV loop runs views in parallel anyway).
        with one_blas_thread():
            builder = _Builder(self, maps, y_idx.astype(np.intp), classes.size)
            builder.grow(rngs)
        self.classes_ = classes
        self.n_channels_ = maps.n_channels
        self.grid_size_ = maps.grid_size
        self.n_features_in_ = maps.n_channels * maps.grid_size ** 2
        arrays = builder.arrays()
        self._set_runtime({**self._meta(), **arrays})
        if self.oob_score:
            self._fit_oob(maps, y_idx, builder.inbag)
        return self

    def _fit_oob(self, maps: ForestMaps, y_idx: np.ndarray, inbag: np.ndarray) -> None:
        """Out-of-bag outputs from the fit's own maps (their float32 integral images: ~1.5x faster gathers
        than float64 on a few dozen images; the decisions move by ~1e-7, the paths not at all on
        ``bags/insertion_40``)."""
        rt = self.runtime_
        oob = ~inbag.T  # (m, T)
        active = np.zeros((maps.II32.shape[0], oob.shape[1]), dtype=bool)  # the maps' other rows stay at the roots
        active[maps.rows] = oob
        nodes, _ = rt._paths(maps.II32, active=active)  # only the ~37 % of pairs that count
        val = rt.value[rt._leaves(nodes[maps.rows])]  # (m, T, k)
        n_oob = oob.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            P = (val * oob[:, :, None]).sum(axis=1) / n_oob[:, None]
        self.oob_decision_function_ = P
        have = n_oob > 0
        self.oob_score_ = float(np.mean(np.argmax(P[have], axis=1) == y_idx[have])) if have.any() else float("nan")

    def _meta(self) -> dict[str, np.ndarray]:
        return {"format": np.array(FOREST_ARRAYS_FORMAT), "classes": np.asarray(self.classes_, dtype=str),
                "n_channels": np.array(int(self.n_channels_)), "grid_size": np.array(int(self.grid_size_))}

    def _set_runtime(self, d: Mapping[str, np.ndarray]) -> None:
        self.runtime_ = ForestRuntime(d, where="DiscriminativeForest")
        self._arrays = {key: np.asarray(v).copy() for key, v in d.items() if key in _ARRAY_KEYS}
        rt = self.runtime_
        self.n_nodes_ = rt.n_nodes
        self.n_splits_ = rt.n_splits
        internal = rt.split >= 0
        self.depth_ = int(rt.depth[internal].max()) + 1 if internal.any() else 0

    # -- prediction
    def _check_fitted(self) -> None:
        if not hasattr(self, "runtime_"):
            from sklearn.exceptions import NotFittedError

            raise NotFittedError("this DiscriminativeForest is not fitted yet; call fit or from_arrays first")

    def predict_proba(self, X: Any) -> np.ndarray:
        """Class probabilities (n, k), columns in ``classes_`` order, rows sum to 1."""
        self._check_fitted()
        return self.runtime_.predict_proba(X)

    def predict(self, X: Any) -> np.ndarray:
        """Class names (the most probable class)."""
        self._check_fitted()
        return self.runtime_.predict(X)

    def decision_function(self, X: Any) -> np.ndarray:
        """Two classes: ``p(classes_[1]) - p(classes_[0])`` (n,); more: ``proba - 1/k`` (n, k)."""
        self._check_fitted()
        return self.runtime_.decision_function(X)

    def apply(self, X: Any) -> np.ndarray:
        """Leaf index (into the node arrays) of every image in every tree: (n, n_estimators)."""
        self._check_fitted()
        return self.runtime_.apply(X)

    def decision_path(self, X: Any) -> tuple[np.ndarray, np.ndarray]:
        """Nodes and split decisions on every image's paths (:meth:`ForestRuntime.decision_path`)."""
        self._check_fitted()
        return self.runtime_.decision_path(X)

    def heatmap(self, X: Any, class_: str | None = None) -> np.ndarray:
        """The paper's heat map on the cell grid: (S, S) for one image, (n, S, S) for several.

        See :meth:`viewsel_ros.runtime.forest.ForestRuntime.heatmap`; :mod:`viewsel_ros.viz.heatmaps`
        maps it to pixels and draws overlays.
        """
        self._check_fitted()
        return self.runtime_.heatmap(X, class_)

    # -- plain arrays (model bundle)
    _PARAMS = ("n_estimators", "max_depth", "min_samples_split", "n_patches", "node_folds", "C", "ancestor_weight",
               "bootstrap", "oob_score", "grid_size", "tol", "random_state", "max_node_samples", "max_gram_mb")
    #: parameters added after the first bundles: optional in the arrays (the default when absent)
    _LATER = ("max_node_samples", "max_gram_mb")

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The fitted forest as plain numpy arrays (``viewsel.forest/1``; no object dtype, no pickle).

        Holds the model arrays of :mod:`viewsel_ros.runtime.forest` plus the
        hyper-parameters as ``param_<name>`` scalars (``param_random_state`` = -1 for None).
        """
        self._check_fitted()
        out = {key: v.copy() for key, v in self._arrays.items()}
        for name in self._PARAMS:
            v = getattr(self, name)
            if name == "random_state":
                v = -1 if v is None else int(v)
            elif name in ("bootstrap", "oob_score"):
                v = bool(v)
            elif name in ("C", "ancestor_weight", "tol", "max_gram_mb"):
                v = float(v)
            else:
                v = int(v)
            out[f"param_{name}"] = np.array(v)
        return out

    @classmethod
    def check_arrays(cls, d: Mapping[str, np.ndarray], classes: Sequence[str] | None = None,
                     n_channels: int | None = None, where: str = "forest") -> None:
        """Check that ``d`` (from :meth:`to_arrays`) describes a usable forest.

        Raises:
            BundleError: a key is missing, a shape or value is inconsistent.
        """
        keys = _ARRAY_KEYS + tuple(f"param_{p}" for p in cls._PARAMS if p not in cls._LATER)
        check_forest_arrays(d, classes, n_channels, where, keys=keys)

    @classmethod
    def from_arrays(cls, d: Mapping[str, np.ndarray]) -> DiscriminativeForest:
        """Rebuild a predict-capable forest from :meth:`to_arrays` output (no refit).

        Raises:
            BundleError: the arrays are incomplete or inconsistent.
        """
        cls.check_arrays(d)
        kw: dict[str, Any] = {}
        for name in cls._PARAMS:
            if name in cls._LATER and f"param_{name}" not in d:
                continue
            v = np.asarray(d[f"param_{name}"]).item()
            if name == "random_state":
                v = None if int(v) < 0 else int(v)
            kw[name] = v
        est = cls(**kw)
        est.classes_ = np.asarray(d["classes"], dtype=str).copy()
        est.n_channels_ = int(np.asarray(d["n_channels"]))
        est.grid_size_ = int(np.asarray(d["grid_size"]))
        est.n_features_in_ = est.n_channels_ * est.grid_size_ ** 2
        est._set_runtime(d)
        return est


_ARRAY_KEYS = ("format", "classes", "n_channels", "grid_size", "tree_root", "left", "right", "split", "depth",
               "value", "rect", "coef", "anc_coef", "intercept", "calib_a", "calib_b", "pos_group")
