"""Novelty: how unlike a view's training images an image is, and when that is too unlike to trust.

A detector trained on a few dozen trials of one rig says nothing useful about an image from a
bumped camera, a dark room or a covered lens — yet it still answers, often confidently. Per view, a
:class:`NoveltyScorer` scores an image against that view's training images, on the features the
verifier computes anyway (the backbone's feature-map pyramid, :mod:`viewsel_ros.vision.features`),
and flags it above an out-of-fold threshold. Numpy only (the runtime layer); ``fit`` lives here too.

The score (chosen by measurement: ``bench/bench_novelty.py``, README "Abstaining on the unfamiliar")
is the larger of two distances (three with the opt-in turn component), each in units of the
typical distance of a training image:

* **global** — the pooled 1280-d features (the pyramid's 1×1 level) scaled to unit length; the
  distance to the nearest training image. Flags light that is off or saturated, a covered lens,
  anything that changes what the image shows as a whole.
* **layout** — the pyramid's 3×3 level (nine region averages of the map) with each region
  projected on the :data:`LAYOUT_COMPONENTS` principal directions of the training images' regions,
  concatenated and scaled to unit length; the distance to the nearest training image. Keeps *where*
  things are, which pooled features average away: flags a camera that was turned.
* **turn** (opt-in: :meth:`NoveltyScorer.fit` with turned images; measured, not adopted by
  ``viewsel train``: it helps a bumped camera and costs the other shifts) — the 3×3 level scaled
  to unit length and projected on the :data:`TURN_COMPONENTS` directions that a synthetic camera
  turn of 5–10° (:mod:`viewsel_ros.learn.camera_turn`: each training image warped by ``K R K⁻¹``)
  moves most *relative to* the rig's own variation between training images (the generalized
  eigenvectors of the turns' displacement second moment against the normal images' ridged
  covariance, within the :data:`TURN_DIMS` principal directions of both); the distance from the
  training images' mean along them (each scaled to unit normal variance).

The turn component's out-of-fold distances are **cross-fitted**: the trials are split into
:data:`TURN_FOLDS` seeded folds, and a trial's distance is taken along directions fitted on the
other folds only (their images and their turns), so it is the distance of an image the directions
never saw — what a new image is at run time. (The directions are fitted on all trials for run time.)

Each distance is divided by the median of the training images' own out-of-fold distances (each
training image against the others without it), so a typical training image scores about 1, and the
score is the largest. The **threshold** is the conformal quantile of the training images'
out-of-fold scores: the ``⌈q (n + 1)⌉``-th smallest of the ``n`` (the largest when that rank exceeds
``n``). If a new image of the view and the training images are exchangeable (the same rig, the same
conditions), it scores above the threshold with probability at most ``1 - ⌈q (n + 1)⌉ / (n + 1)``
— about ``1 - q`` = 1 % at the default ``q`` = 0.99 once ``n`` >= 99, and ``1 / (n + 1)`` with
fewer training trials (the threshold is then the largest out-of-fold score). A new image is scored
against all ``n`` references, one more than an out-of-fold score, so that bound is, if anything,
conservative. It says nothing about how often a *shifted* image is flagged: that is measured.

The principal directions of the layout block are fitted on all training images at once (the
out-of-fold distances leave the image out of the neighbours, not out of those 8 directions; one
image of dozens moves them little); the turn directions are supervised, hence the cross-fitting.
At most ``max_reference`` trials are kept as neighbours (a seeded subsample beyond that), which
bounds the bundle's size and the time per image.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from viewsel_ros.errors import BundleError, ConfigError, DataError
from viewsel_ros.vision.features import PYRAMID_LEVELS

__all__ = [
    "DEFAULT_QUANTILE",
    "LAYOUT_COMPONENTS",
    "MIN_TURN_TRIALS",
    "TURN_COMPONENTS",
    "NOVELTY_FORMAT",
    "NOVELTY_KIND",
    "NoveltyScorer",
    "check_novelty_arrays",
    "check_quantile",
    "conformal_threshold",
    "novelty_summary",
]

#: ``format`` entry of a scorer's arrays (:meth:`NoveltyScorer.to_arrays`).
NOVELTY_FORMAT = "viewsel.novelty/1"
#: The feature kind the scorer reads (:mod:`viewsel_ros.vision.features`): pooled = its 1×1 level.
NOVELTY_KIND = "pyramid"
#: Default quantile of the out-of-fold scores that sets the threshold.
DEFAULT_QUANTILE = 0.99
#: Principal directions each 3×3 region of the layout block is projected on.
LAYOUT_COMPONENTS = 8
#: Training trials kept as neighbours at most (a seeded subsample beyond).
DEFAULT_MAX_REFERENCE = 500
#: Directions of the turn component (the ones a camera turn moves most against the rig's own variation).
TURN_COMPONENTS = 8
#: Principal directions of the normal and turned 3×3 vectors the turn directions are sought in.
TURN_DIMS = 64
#: Ridge of the normal images' covariance, as a fraction of its mean eigenvalue.
TURN_RIDGE = 0.1
#: Folds of the turn component's cross-fitting (its out-of-fold scores).
TURN_FOLDS = 5
#: Training trials the turn component needs at least (each fold must estimate a covariance).
MIN_TURN_TRIALS = 10
_LAYOUT_KEYS = ("layout_mean", "layout_components", "layout_ref")
#: the turn component's arrays (both or neither)
_TURN_KEYS = ("turn_mean", "turn_projection")
RETRAIN = "retrain with `viewsel train`"
_EPS = 1e-12


def conformal_threshold(scores: np.ndarray, quantile: float) -> float:
    """The ``⌈quantile·(n+1)⌉``-th smallest of ``n`` out-of-fold scores (the largest when the rank
    exceeds ``n``): under exchangeability a new score exceeds it with probability at most
    ``1 - rank / (n + 1)``."""
    s = np.sort(np.asarray(scores, dtype=np.float64).ravel())
    if s.size == 0:
        raise DataError("novelty", "no out-of-fold scores to set a threshold from", "train on at least 2 trials")
    rank = min(s.size, max(1, math.ceil(float(quantile) * (s.size + 1))))
    return float(s[rank - 1])


def _unit(a: np.ndarray) -> np.ndarray:
    return a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), _EPS)


def _sq_dists(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Squared Euclidean distances (len(a), len(b)), clipped at 0."""
    d = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (a @ b.T)
    return np.maximum(d, 0.0)


def _levels(X: np.ndarray, channels: int) -> tuple[np.ndarray, np.ndarray]:
    """The pyramid vectors' 1×1 level (n, C) and 3×3 level (n, 9, C)."""
    start, out = 0, {}
    for k in PYRAMID_LEVELS:
        stop = start + k * k * channels
        out[k] = X[:, start:stop]
        start = stop
    return out[1], out[3].reshape(X.shape[0], 9, channels)


def _fit_turn(A: np.ndarray, B: np.ndarray, dims: int, k: int, ridge: float) -> tuple[np.ndarray, np.ndarray]:
    """The turn component's mean (d,) and projection (d, k) from normal unit vectors ``A`` (n, d) and
    their turned copies ``B`` (n, t, d): the generalized eigenvectors of the turn displacements'
    second moment against the normal images' (ridged) covariance, within the ``dims`` principal
    directions of both, scaled so the normal images have unit variance along each."""
    n, t = B.shape[:2]
    mu = A.mean(axis=0)
    M = np.concatenate([A - mu, B.reshape(n * t, -1) - mu])
    ev, Q = np.linalg.eigh(M @ M.T)                      # the thin SVD of M through its Gram matrix
    ev, Q = ev[::-1], Q[:, ::-1]
    r = int(min(dims, np.count_nonzero(ev > max(float(ev[0]), _EPS) * 1e-10)))
    U = (Q[:, :r].T @ M) / np.sqrt(ev[:r])[:, None]      # (r, d) orthonormal rows
    Z = (A - mu) @ U.T
    Zt = ((B.reshape(n * t, -1) - mu) @ U.T).reshape(n, t, r)
    Sw = Z.T @ Z / n
    Sw += (ridge * float(np.trace(Sw)) / r + _EPS) * np.eye(r)
    D = (Zt - Z[:, None]).reshape(n * t, r)
    Sb = D.T @ D / D.shape[0]
    Li = np.linalg.inv(np.linalg.cholesky(Sw))
    w, V = np.linalg.eigh(Li @ Sb @ Li.T)
    V = Li.T @ V[:, ::-1][:, :min(k, r)]
    V *= np.where(V.sum(axis=0, keepdims=True) < 0, -1.0, 1.0)   # a deterministic sign
    return mu, U.T @ V


def _turn_dist(vec: np.ndarray, mean: np.ndarray, proj: np.ndarray) -> np.ndarray:
    return np.linalg.norm((vec - mean) @ proj, axis=1)


class NoveltyScorer:
    """One view's novelty score and threshold (see the module docstring); scikit-learn style.

    Args:
        quantile: quantile of the out-of-fold scores that sets ``threshold_`` (0.5 .. 1).
        n_components: principal directions per region of the layout block.
        max_reference: training trials kept as neighbours at most.
        random_state: seed of the subsample when there are more trials than ``max_reference``, and
            of the turn component's folds.
        turn_components, turn_dims, turn_ridge, turn_folds: the turn component (:meth:`fit` with
            ``X_turned``): its directions, the principal directions they are sought in, the ridge of
            the normal covariance (fraction of its mean eigenvalue), the cross-fitting folds.

    Attributes (after :meth:`fit`):
        channels_: feature channels C (the pyramid vectors have 14 C entries).
        components_: ``("global", "layout")``, and ``"turn"`` third when fitted with turned images.
        pooled_ref_: (r, C) unit-length pooled features of the reference trials.
        layout_mean_: (C,) mean of the training regions; layout_components_: (k, C) directions;
        layout_ref_: (r, 9 k) unit-length layout vectors of the reference trials (layout only).
        turn_mean_: (9 C,) mean unit-length 3×3 vector; turn_projection_: (9 C, k) (turn only).
        unit_: (2,) the median out-of-fold distance of each component (the score's units).
        oof_scores_: (n,) every training trial's out-of-fold score; threshold_: the threshold.
        oof_parts_: (n, 2) the out-of-fold distances behind them (not stored in a bundle).
        n_train_: trials fitted on.
    """

    def __init__(self, quantile: float = DEFAULT_QUANTILE, n_components: int = LAYOUT_COMPONENTS,
                 max_reference: int = DEFAULT_MAX_REFERENCE, random_state: int = 0,
                 turn_components: int = TURN_COMPONENTS, turn_dims: int = TURN_DIMS,
                 turn_ridge: float = TURN_RIDGE, turn_folds: int = TURN_FOLDS) -> None:
        self.quantile = quantile
        self.n_components = n_components
        self.max_reference = max_reference
        self.random_state = random_state
        self.turn_components = turn_components
        self.turn_dims = turn_dims
        self.turn_ridge = turn_ridge
        self.turn_folds = turn_folds

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        return {"quantile": self.quantile, "n_components": self.n_components,
                "max_reference": self.max_reference, "random_state": self.random_state,
                "turn_components": self.turn_components, "turn_dims": self.turn_dims,
                "turn_ridge": self.turn_ridge, "turn_folds": self.turn_folds}

    # ------------------------------------------------------------------ fit
    def fit(self, X: Any, y: Any = None, X_turned: Any = None) -> NoveltyScorer:
        """Fit on one view's training features ``X``: (n, 14 C) pyramid vectors (``y`` is ignored).

        ``X_turned`` (n, t, 14 C): the same images turned by synthetic camera rotations
        (:mod:`viewsel_ros.learn.camera_turn`); given, the turn component is a third one in the max,
        and its out-of-fold distances are cross-fitted: trial i is scored by the directions fitted
        on the ``turn_folds`` - 1 folds without it (and their turns).

        Raises:
            DataError: fewer than 2 trials (10 with ``X_turned``), features that are not pyramid
                vectors, NaN, turned features of other trials or sizes.
            ConfigError: a quantile outside [0.5, 1) or bad sizes.
        """
        check_quantile(self.quantile, "novelty_quantile")
        A = _pyramid_2d(X, None, "novelty fit")
        n = A.shape[0]
        if n < 2:
            raise DataError("novelty", f"needs at least 2 training trials per view, got {n}", "record more trials")
        C = A.shape[1] // sum(k * k for k in PYRAMID_LEVELS)
        pooled, cells = _levels(A, C)
        g = _unit(pooled)
        dg = np.sqrt(_sq_dists(g, g))
        np.fill_diagonal(dg, np.inf)
        (mean, comps, lay), oof_layout = self._fit_layout(cells, C)
        parts = [dg.min(axis=1), oof_layout]
        if X_turned is not None:
            turn, oof_turn = self._fit_turns(cells, X_turned, C, A.shape[1])
            parts.append(oof_turn)
        oof = np.stack(parts, axis=1)   # each trial against (or, the turn, fitted without) the others
        unit = np.maximum(np.median(oof, axis=0), _EPS)
        self.oof_parts_ = oof
        self.oof_scores_ = (oof / unit).max(axis=1)
        self.threshold_ = conformal_threshold(self.oof_scores_, float(self.quantile))
        keep = np.arange(n)
        if n > int(self.max_reference):
            keep = np.sort(np.random.default_rng(self.random_state).choice(n, int(self.max_reference), replace=False))
        self.channels_ = C
        self.pooled_ref_ = g[keep]
        self.layout_mean_, self.layout_components_, self.layout_ref_ = mean, comps, lay[keep]
        for name in ("turn_mean_", "turn_projection_"):
            self.__dict__.pop(name, None)
        self.components_ = ("global", "layout")
        if X_turned is not None:
            self.components_ = ("global", "layout", "turn")
            self.turn_mean_, self.turn_projection_ = turn
        self.unit_ = unit
        self.n_train_ = n
        return self

    def _fit_layout(self, cells: np.ndarray, C: int) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
        k = int(self.n_components)
        if k < 1 or k > C:
            raise DataError("novelty", f"n_components must be in 1..{C}, got {self.n_components!r}", "use 8")
        flat = cells.reshape(-1, C)
        mean = flat.mean(axis=0)
        centred = flat - mean
        if centred.shape[0] <= C:  # the thin SVD of the regions, or the covariance's eigenvectors
            comps = np.linalg.svd(centred, full_matrices=False)[2][:k].copy()
        else:
            comps = np.linalg.eigh(centred.T @ centred)[1][:, ::-1][:, :k].T.copy()
        # (k, C), largest variance first, with a deterministic sign
        comps *= np.where(comps.sum(axis=1, keepdims=True) < 0, -1.0, 1.0)  # a deterministic sign
        lay = self._layout(cells, mean, comps)
        dl = np.sqrt(_sq_dists(lay, lay))
        np.fill_diagonal(dl, np.inf)
        return (mean, comps, lay), dl.min(axis=1)

    def _fit_turns(self, cells: np.ndarray, X_turned: Any, C: int, width: int
                   ) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray]:
        n = cells.shape[0]
        try:
            T = np.asarray(X_turned, dtype=np.float64)
        except (TypeError, ValueError):
            raise DataError("novelty fit", "turned features are not numeric", "pass pyramid feature vectors") from None
        if T.ndim != 3 or T.shape[0] != n or T.shape[1] < 1 or T.shape[2] != width:
            raise DataError("novelty fit", f"turned features must be shaped ({n}, turns, {width}) for {n} trials, "
                            f"got {T.shape}", "pass every training trial's turned images, in the same order")
        if not np.isfinite(T).all():
            raise DataError("novelty fit", "turned features contain NaN or infinity", "re-extract them")
        if n < MIN_TURN_TRIALS:
            raise DataError("novelty", f"the turn component needs at least {MIN_TURN_TRIALS} training trials, got {n}",
                            "record more trials or fit without turned images (the layout block)")
        k, dims, folds = int(self.turn_components), int(self.turn_dims), int(self.turn_folds)
        if k < 1 or dims < k or folds < 2 or not 0 < float(self.turn_ridge):
            raise DataError("novelty", "turn settings must have 1 <= turn_components <= turn_dims, "
                            f"turn_folds >= 2 and turn_ridge > 0, got {k}, {dims}, {folds}, {self.turn_ridge!r}", "use the defaults")
        t = T.shape[1]
        a = _unit(cells.reshape(n, -1))
        b = _unit(_levels(T.reshape(n * t, width), C)[1].reshape(n * t, 9 * C)).reshape(n, t, 9 * C)
        ridge = float(self.turn_ridge)
        oof = np.empty(n)
        order = np.random.default_rng(self.random_state).permutation(n)
        for f in range(min(folds, n)):
            held = order[f::min(folds, n)]
            fit_on = np.setdiff1d(np.arange(n), held)
            mean, proj = _fit_turn(a[fit_on], b[fit_on], dims, k, ridge)
            oof[held] = _turn_dist(a[held], mean, proj)
        return _fit_turn(a, b, dims, k, ridge), oof

    @staticmethod
    def _layout(cells: np.ndarray, mean: np.ndarray, comps: np.ndarray) -> np.ndarray:
        proj = (cells - mean) @ comps.T                          # (n, 9, k)
        return _unit(proj.reshape(proj.shape[0], -1))

    # ------------------------------------------------------------------ score
    def parts(self, X: Any) -> np.ndarray:
        """(n, 2) global and layout distances (n, 3 with the turn's), in units of ``unit_``."""
        A = _pyramid_2d(X, self.channels_, "novelty")
        pooled, cells = _levels(A, self.channels_)
        dg = np.sqrt(_sq_dists(_unit(pooled), self.pooled_ref_).min(axis=1))
        d = [dg, np.sqrt(_sq_dists(self._layout(cells, self.layout_mean_, self.layout_components_),
                                   self.layout_ref_).min(axis=1))]
        if "turn" in self.components_:
            d.append(_turn_dist(_unit(cells.reshape(cells.shape[0], -1)), self.turn_mean_, self.turn_projection_))
        return np.stack(d, axis=1) / self.unit_

    def score_samples(self, X: Any) -> np.ndarray:
        """(n,) novelty scores of pyramid vectors (n, 14 C) or one (14 C,) vector: about 1 for a
        typical training image; above :attr:`threshold_` = unfamiliar."""
        return self.parts(X).max(axis=1)

    def is_unfamiliar(self, X: Any) -> np.ndarray:
        return self.score_samples(X) > self.threshold_

    # ------------------------------------------------------------------ arrays
    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain arrays for a bundle (``novelty/<view>/<key>``; no pickle)."""
        out = {"format": np.asarray(NOVELTY_FORMAT), "pooled_ref": self.pooled_ref_.astype(np.float32),
               "layout_mean": self.layout_mean_.astype(np.float32),
               "layout_components": self.layout_components_.astype(np.float32),
               "layout_ref": self.layout_ref_.astype(np.float32), "unit": self.unit_.astype(np.float64),
               "threshold": np.asarray(self.threshold_, dtype=np.float64),
               "quantile": np.asarray(float(self.quantile), dtype=np.float64),
               "oof_scores": self.oof_scores_.astype(np.float64)}
        if "turn" in self.components_:
            out.update(turn_mean=self.turn_mean_.astype(np.float32),
                       turn_projection=self.turn_projection_.astype(np.float32))
        return out

    @classmethod
    def from_arrays(cls, d: Mapping[str, np.ndarray], where: str = "novelty",
                    n_features: int | None = None) -> NoveltyScorer:
        """Rebuild from :meth:`to_arrays` output.

        Raises:
            BundleError: the arrays are incomplete or inconsistent (naming the array and the fix).
        """
        check_novelty_arrays(d, n_features, where)
        s = cls(quantile=float(np.asarray(d["quantile"])),
                n_components=int(np.asarray(d["layout_components"]).shape[0]))
        s.components_ = ("global", "layout")
        if "turn_mean" in d:
            s.components_ = ("global", "layout", "turn")
            s.turn_components = int(np.asarray(d["turn_projection"]).shape[1])
            s.turn_mean_ = np.asarray(d["turn_mean"], dtype=np.float64)
            s.turn_projection_ = np.asarray(d["turn_projection"], dtype=np.float64)
        s.pooled_ref_ = np.asarray(d["pooled_ref"], dtype=np.float64)
        s.layout_mean_ = np.asarray(d["layout_mean"], dtype=np.float64)
        s.layout_components_ = np.asarray(d["layout_components"], dtype=np.float64)
        s.layout_ref_ = np.asarray(d["layout_ref"], dtype=np.float64)
        s.unit_ = np.asarray(d["unit"], dtype=np.float64)
        s.threshold_ = float(np.asarray(d["threshold"]))
        s.oof_scores_ = np.asarray(d["oof_scores"], dtype=np.float64)
        s.channels_ = int(s.pooled_ref_.shape[1])
        s.n_train_ = int(s.oof_scores_.shape[0])
        return s


def check_quantile(q: Any, where: str = "novelty_quantile") -> float:
    """``q`` as a float in [0.5, 1).

    Raises:
        ConfigError: anything else.
    """
    if isinstance(q, bool) or not isinstance(q, (int, float, np.floating)) or not (0.5 <= float(q) < 1.0):
        raise ConfigError(where, f"must be a number in [0.5, 1), got {q!r}",
                          "use the default 0.99 (or e.g. 0.995 to flag fewer images); 0 turns the check off in train")
    return float(q)


def _pyramid_2d(X: Any, channels: int | None, where: str) -> np.ndarray:
    try:
        A = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(where, "features are not numeric", "pass pyramid feature vectors") from None
    if A.ndim == 1:
        A = A[None]
    cells = sum(k * k for k in PYRAMID_LEVELS)
    if (A.ndim != 2 or A.shape[0] == 0 or A.shape[1] % cells
            or (channels is not None and A.shape[1] != cells * channels)):
        want = f"(n, {cells * channels})" if channels is not None else f"(n, {cells} x channels)"
        raise DataError(where, f"expects pyramid feature vectors shaped {want}, got {np.shape(X)}",
                        f"pass the {NOVELTY_KIND!r} features of the view's images")
    if not np.isfinite(A).all():
        raise DataError(where, "features contain NaN or infinity", "re-extract the image's features")
    return A


def check_novelty_arrays(d: Mapping[str, np.ndarray], n_features: int | None = None, where: str = "novelty") -> None:
    """Check that ``d`` (``viewsel.novelty/1`` arrays, with the layout or the turn arrays) is a usable scorer.

    Args:
        d: the arrays.
        n_features: the pyramid length (14 C) the backbone gives, if known.
        where: what to name in the error (e.g. ``weights.npz: novelty/view_03``).

    Raises:
        BundleError: a key is missing, a shape, dtype or value is wrong.
    """
    need = ("format", "pooled_ref", *_LAYOUT_KEYS, "unit", "threshold", "quantile", "oof_scores")
    present = [k for k in _TURN_KEYS if k in d]
    if present and len(present) != len(_TURN_KEYS):
        raise BundleError(where, f"holds {present} of the turn arrays {list(_TURN_KEYS)}: both or neither", RETRAIN)
    has_turn = bool(present)
    need = need + (_TURN_KEYS if has_turn else ())
    missing = [k for k in need if k not in d]
    if missing:
        raise BundleError(where, f"lacks the arrays {missing}", RETRAIN)
    fmt = np.asarray(d["format"])
    if fmt.dtype.kind != "U" or str(fmt) != NOVELTY_FORMAT:
        raise BundleError(where, f"has format {str(fmt)!r}, expected {NOVELTY_FORMAT!r}", RETRAIN)
    arr = {k: np.asarray(d[k]) for k in need[1:]}
    for k, a in arr.items():
        if a.dtype.kind != "f":
            raise BundleError(where, f"{k} has dtype {a.dtype}, expected floats", RETRAIN)
        if not np.isfinite(a).all():
            raise BundleError(where, f"{k} contains NaN or infinity", RETRAIN)
    ref = arr["pooled_ref"]
    if ref.ndim != 2 or ref.shape[0] < 1:
        raise BundleError(where, f"pooled_ref has shape {ref.shape}, expected (references, channels)", RETRAIN)
    r, C = ref.shape
    cells = sum(k * k for k in PYRAMID_LEVELS)
    if n_features is not None and cells * C != int(n_features):
        raise BundleError(where, f"pooled_ref has {C} channels, the backbone's features have "
                          f"{int(n_features) // cells}", RETRAIN)
    comps = arr["layout_components"]
    if comps.ndim != 2 or comps.shape[1] != C or not 1 <= comps.shape[0] <= C:
        raise BundleError(where, f"layout_components has shape {comps.shape}, expected (k, {C})", RETRAIN)
    k = comps.shape[0]
    shapes: list[tuple[str, tuple[int, ...]]] = [("layout_mean", (C,)), ("layout_ref", (r, 9 * k)),
                                                 ("unit", (3,) if has_turn else (2,)), ("threshold", ()),
                                                 ("quantile", ())]
    if has_turn:
        proj = arr["turn_projection"]
        if proj.ndim != 2 or proj.shape[0] != 9 * C or not 1 <= proj.shape[1] <= 9 * C:
            raise BundleError(where, f"turn_projection has shape {proj.shape}, expected ({9 * C}, k)", RETRAIN)
        shapes.append(("turn_mean", (9 * C,)))
    for key, shape in shapes:
        if arr[key].shape != shape:
            raise BundleError(where, f"{key} has shape {arr[key].shape}, expected {shape}", RETRAIN)
    oof = arr["oof_scores"]
    if oof.ndim != 1 or oof.shape[0] < r:
        raise BundleError(where, f"oof_scores has shape {oof.shape}, expected ({r} or more,)", RETRAIN)
    if (arr["unit"] <= 0).any() or float(arr["threshold"]) <= 0:
        raise BundleError(where, "unit and threshold must be positive", RETRAIN)
    if not 0.5 <= float(arr["quantile"]) < 1.0:
        raise BundleError(where, f"quantile {float(arr['quantile'])!r} is not in [0.5, 1)", RETRAIN)


def novelty_summary(scorers: Mapping[str, NoveltyScorer], X: np.ndarray, views: list[str],
                    trial_ids: list[str], flagged_limit: int = 50) -> dict[str, Any]:
    """The ``novelty`` entry of a report: trials' novelty against a bundle's scorers.

    Args:
        scorers: {view: fitted scorer} (the bundle's).
        X: (m, n, 14 C) pyramid features of the trials, views in ``views`` order.
        views: the view names of axis 1.
        trial_ids: the m trial ids.
        flagged_limit: at most this many flagged trials are listed per view (all are counted).

    Returns:
        ``{"views": {view: {"threshold", "quantile", "scores" [m], "fraction_above", "flagged"
        [trial ids], "median", "max"}}, "trials": m, "fraction_above": over all images,
        "trials_flagged": [trials with any view above], "worst": {trial: view}}``, for the views
        the scorers know (in ``views`` order).
    """
    out: dict[str, Any] = {"views": {}, "trials": len(trial_ids)}
    rel = []
    names = []
    for j, v in enumerate(views):
        s = scorers.get(v)
        if s is None:
            continue
        sc = s.score_samples(X[:, j])
        above = sc > s.threshold_
        flagged = [str(trial_ids[i]) for i in np.flatnonzero(above)]
        out["views"][v] = {"threshold": round(float(s.threshold_), 4), "quantile": float(s.quantile),
                           "scores": [round(float(x), 4) for x in sc], "fraction_above": float(above.mean()),
                           "median": round(float(np.median(sc)), 4), "max": round(float(sc.max()), 4),
                           "flagged": flagged[:flagged_limit], "n_flagged": len(flagged)}
        rel.append(sc / s.threshold_)
        names.append(v)
    if rel:
        R = np.stack(rel, axis=1)
        out["fraction_above"] = float((R > 1).mean())
        out["trials_flagged"] = [str(trial_ids[i]) for i in np.flatnonzero((R > 1).any(axis=1))]
        out["worst"] = {str(trial_ids[i]): names[int(np.argmax(R[i]))] for i in range(R.shape[0])}
    return out
