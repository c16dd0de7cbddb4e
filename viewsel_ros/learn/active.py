"""Active viewpoint selection (paper III-C.2, IOV -> OCV, Algorithms 1 and 2).

:class:`ActiveSelector` learns the information-optimizing view (IOV) and, per view v, a linear
SVM ``S_{v,iov}`` that predicts from the IOV image whether v's failure detector will be right; at
test time the view with the largest margin is the outcome-classification view (OCV). Its labels
are the detectors' out-of-fold correctness (:func:`majority_correct` reduces repeats). Its
prediction math lives in :mod:`viewsel_ros.runtime.active` (numpy only, shared with the runtime).
Beyond the paper, the same ranking drives a sequential fallback whose thresholds are chosen here
on out-of-fold probabilities with the one fallback rule (:mod:`viewsel_ros.runtime.fallback`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.model_selection import RepeatedKFold

from viewsel_ros.errors import BundleError, ConfigError, DataError
from viewsel_ros.learn import check_jobs
from viewsel_ros.learn.mode import paired_gain
from viewsel_ros.learn.smo import fold_grams_views, platt, solve_shared_grams, standardize_stats
from viewsel_ros.runtime.active import (
    ACTIVE_ARRAYS_FORMAT,
    DEGENERATE_SCORE,
    STAY_BONUS,
    ActiveRuntime,
    active_scores,
    check_active_arrays,
    rank_by_scores,
)
from viewsel_ros.runtime.fallback import FUSIONS, fallback_path, views_used

__all__ = [
    "DEFAULT_STAY_SE",
    "DEFAULT_THRESHOLD",
    "IOV_CRITERIA",
    "SCORES",
    "STAY_RULES",
    "THRESHOLD_GRID",
    "ActiveSelector",
    "majority_correct",
]


#: Fallback thresholds tried on the training data (0: never fall back; 1.0: always use the whole
#: budget, since a fused confidence stays below 1 - PROBA_FLOOR).
THRESHOLD_GRID = (0.0, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99, 1.0)
#: Fallback threshold when no out-of-fold probabilities are given to :meth:`ActiveSelector.fit`.
DEFAULT_THRESHOLD = 0.9
#: IOV criteria of :class:`ActiveSelector` (``"error"``: the paper's).
IOV_CRITERIA = ("error", "ocv_accuracy")
#: Score rules of :class:`ActiveSelector` (``"margin"``: the paper's).
SCORES = ("margin", "calibrated")
#: Named stay rules of :class:`ActiveSelector` (``"off"``: the paper's Algorithm 2; a number >= 0 is a fixed bonus).
STAY_RULES = ("auto", "off")
#: Default ``stay_se``: ``stay="auto"`` stays when the static view's out-of-fold hits beat Algorithm
#: 2's by more than this many standard errors of their per-trial paired difference.
DEFAULT_STAY_SE = 0.9
#: Memory budget (bytes) of one block of candidates' fold Gram matrices in ActiveSelector.fit.
_GRAM_BLOCK_BYTES = 64 * 2**20


def majority_correct(correct: Any, where: str = "correct") -> np.ndarray:
    """Reduce correctness labels (m, n) or (R, m, n) to (m, n) bool: right in more than half the repeats.

    With one repeat this is the identity. A tie (an even R, right in exactly half) counts as not
    right: such a view is not reliably right on that trial.

    Raises:
        DataError: not 2-D or 3-D, or not boolean/0-1 values.
    """
    c = np.asarray(correct)
    if c.ndim not in (2, 3) or c.size == 0:
        raise DataError(where, f"must be shaped (trials, views) or (repeats, trials, views), got {c.shape}",
                        "pass ViewPredictions.correct or one bool per trial and view")
    if c.dtype != bool:
        if c.dtype.kind not in "iuf" or not np.isin(c, (0, 1)).all():
            raise DataError(where, f"must hold booleans, got {c.dtype}", "pass pred == y (bool)")
        c = c.astype(bool)
    if c.ndim == 3:
        c = 2 * c.sum(axis=0) > c.shape[0]
    return np.ascontiguousarray(c)


def _check_iov_features(X: Any, where: str) -> np.ndarray:
    try:
        A = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(where, "IOV features are not numeric",
                        "pass float features shaped (trials, views, D)") from None
    if A.ndim != 3 or min(A.shape) == 0:
        raise DataError(where, f"IOV features must be shaped (trials, views, D), got {A.shape}",
                        "stack every view's features into one (m, n, D) array")
    bad = ~np.isfinite(A).all(axis=2)
    if bad.any():
        t, v = (int(i) for i in np.argwhere(bad)[0])
        raise DataError(where, f"trial {t}, view {v}: IOV features contain NaN or infinity",
                        "re-extract that trial's features or drop the trial")
    return A


def _check_static_rank(static_rank: Any, n: int, where: str) -> np.ndarray:
    if static_rank is None:
        return np.arange(n, dtype=np.intp)
    sr = np.asarray(static_rank)
    if sr.shape != (n,) or sr.dtype.kind not in "iu" or sorted(sr.tolist()) != list(range(n)):
        raise DataError(where, f"static_rank must be a permutation of the {n} view indices, got {sr.tolist()}",
                        "pass rank_views(static accuracies) or None")
    return sr.astype(np.intp)


class ActiveSelector(BaseEstimator):
    """Two-stage active viewpoint selection (paper III-C.2): Algorithm 1 in ``fit``, 2 in ``rank``/``ocv``.

    **Algorithm 1 (COMPUTE_IOV).** For every candidate IOV c and every view v, a linear SVM
    ``S_{v,c}`` maps the (standardized) features of c's image to ``correct[:, v]`` ("view v's failure
    detector is right on this trial"). The IOV is the candidate whose n SVMs have the lowest error
    averaged over v (ties: the better static view, so IOV and OCV coincide more often and one image
    suffices). The n SVMs of a candidate share that candidate's features, so each fold's Gram matrix
    is built once and all n (and all candidates') duals are solved in one batched SMO call.

    *Departure from the paper:* its ``trainSVM`` returns the SVM's error, read as the training
    error. A linear SVM on ~1000-d features fits a few dozen trials perfectly, so every candidate's
    training error is ~0 and the argmin would be arbitrary. The error here is estimated by
    ``error_repeats`` x ``error_folds``-fold cross-validation inside the training trials (plain
    shuffled k-fold, the same folds for every candidate and view so the candidates compare paired;
    not stratified because every view has its own labels). 5 folds keep 80 % of a few dozen trials
    for each SVM while giving every trial one held-out prediction; the errors are counted exactly
    (integers), so equal errors tie exactly.

    *Beyond the paper* (``iov_criterion="ocv_accuracy"``): the misclassification error of
    ``S_{v,c}`` cannot reward context when a view's detector is right about half the time in the
    context that hides the outcome: "always correct" is then as good a prediction as any, so the
    error stays at the view's error rate whatever c shows, and the argmin follows noise. The
    alternative scores every candidate by what Algorithm 2 would achieve with it: the fraction of
    training trials on which the view with the largest out-of-fold margin ``S_{v,c}`` (ties: static
    rank) has a right detector (ties: the lower mean SVM error, then the static rank). It uses the
    same out-of-fold margins, so it costs nothing extra. ``ocv_accuracy_`` holds it for every
    candidate under either criterion.

    Only ``S_{v,iov}`` is needed at test time, so only the chosen candidate's n SVMs are refitted on
    all training trials and kept; the other candidates appear through ``errors_`` and
    ``view_errors_``.

    **Algorithm 2 (COMPUTE_OUTCOME).** ``scores(x_iov)[v]`` is ``S_{v,iov}``'s margin toward
    "correct" on the IOV image; ``rank`` orders the views by it (ties: static rank) and ``ocv`` is
    the first. The caller runs the OCV's detector on the OCV image (when ``ocv == iov_`` that is the
    IOV image itself: one capture).

    **Degenerate cases** (handled explicitly; a linear SVM needs both labels):

    * A view whose detector was *always* right on the training trials gets the constant score
      ``+DEGENERATE_SCORE`` (stored as coef 0, intercept +1e6): it was never wrong, so it should
      win over any view whose success is uncertain, whatever the IOV image shows; several such
      views tie and follow the static rank. A view *never* right gets ``-DEGENERATE_SCORE`` and is
      ranked last. In the error estimate such a view's "SVM" predicts its constant and is never
      wrong, so it does not favour any candidate.
    * The same rule applies inside a cross-validation fold whose training part holds one label only.
    * If every view is degenerate, every candidate ties at error 0, the IOV is the top static view,
      the ranking is constant (``context_free_``) and no IOV image is needed at run time: active
      selection reduces to static selection.
    * IOV == OCV: nothing special to compute, but :meth:`images_needed` tells the caller that one
      image suffices.

    **Scores** (``score``): ``"margin"`` is the paper's ``m_correct``, the raw SVM margin. Margins of
    different views' SVMs are not on one scale: a view whose correctness is pure noise gets an SVM
    that fits its random labels and produces test margins of the same size as an informative
    view's, so it wins the argmax about as often as it does not. ``"calibrated"`` (beyond the paper)
    maps each view's margin through a Platt sigmoid fitted on its *out-of-fold* margins from the
    error estimate (slope >= 0), i.e. ranks the views by the estimated probability that their
    detector is right; an uninformative view's sigmoid is flat at its correctness rate. Both are
    stored as ``score = score_a * margin + score_b`` (the logit of that probability; ``a = 1, b = 0``
    for ``"margin"`` and for degenerate views), so the runtime formula is the same.

    **Stay bonus** (``stay``; *departure from the paper*). Algorithm 2 moves to whichever view has
    the largest score, even where one view (the static top view, ``static_rank[0]``) is informative
    in almost every trial: there the noise of the other views' scores only costs accuracy. The
    ranking therefore adds a bonus to the static top view's score (:func:`~viewsel_ros.runtime.active.active_scores`,
    the one formula the runtime ranks by): another view becomes the OCV only when its score beats
    the static view's by more than the bonus. ``stay="auto"`` chooses, inside the training trials
    and with no extra SVM fit, between bonus 0 (Algorithm 2) and ``STAY_BONUS`` (the static view
    first, unless another view was always right): on the out-of-fold scores (``oof_scores_``
    through the score transform), count per training trial whether the first view's detector is
    right (``correct``) under each; stay when the static view's hits exceed Algorithm 2's by more
    than ``stay_se`` standard errors of the per-trial paired difference, else keep Algorithm 2.
    The rule leans to Algorithm 2 because the static view's training hits are optimistic: it is the
    view with the most hits on these very labels (the winner's curse), while Algorithm 2's view is
    chosen per trial from held-out margins. (A per-trial bonus between the two, chosen by the
    out-of-fold hits over the sorted score gaps, was tried and lost on both real scenes: there the
    held-out accuracy at a fixed bonus moved monotonically from one end to the other.)
    ``stay_accuracy_`` holds both out-of-fold accuracies. ``stay="off"`` (or 0) is the paper's rule;
    a number is a fixed bonus. The bonus is chosen before the fallback thresholds, which are
    simulated on the same ranking; the IOV criterion (Algorithm 1) is unchanged. The bonus is part
    of the one ranking every budget follows, so a staying selector's fallback also starts at the
    static view (and its thresholds, chosen on the same optimistic labels, stop there more often):
    on ``bags/insertion_40`` that costs the larger fallback budgets accuracy (README, *Static,
    active and fallback selection*); ``stay="off"`` keeps the paper's ranking for them.

    **Fallback thresholds.** When ``fit`` also gets the training trials' out-of-fold calibrated
    probabilities (``oof_proba``), predictions (``oof_pred``) and labels (``y_idx``), and
    ``threshold="auto"``, the threshold of every budget b is chosen from ``threshold_grid`` by the
    fallback's accuracy on the training trials, simulated with out-of-fold pieces only (the S
    margins of the error CV rank the views, the detectors' out-of-fold probabilities are fused);
    ties go to fewer views used on average, then to the lower threshold. Without them (or with a
    number) every budget uses ``DEFAULT_THRESHOLD`` (or that number).

    Args:
        C: regularisation of the S SVMs.
        tol: solver tolerance.
        class_weight: ``None`` (plain C-SVM, as the paper's Matlab default) or ``"balanced"``.
        error_folds: k of the cross-validated error estimate (reduced to m when m < k).
        error_repeats: repeats of that estimate (a fresh shuffle each).
        threshold: ``"auto"`` (choose per budget, see above) or a fixed number.
        threshold_grid: thresholds ``"auto"`` chooses from.
        fusion: fusion rule of the fallback (``"logsum"`` or ``"mean"``, see :mod:`viewsel_ros.runtime.linear`).
        score: ``"margin"`` (the paper) or ``"calibrated"`` (see above).
        iov_criterion: ``"error"`` (the paper: mean cross-validated SVM error) or
            ``"ocv_accuracy"`` (see above).
        stay: ``"auto"`` (learn the stay bonus, see above), ``"off"`` (the paper's Algorithm 2,
            bonus 0) or a fixed bonus >= 0 in score units.
        stay_se: (``stay="auto"``) standard errors by which the static view's out-of-fold hits must
            beat Algorithm 2's for the selector to stay.
        random_state: seed of the error-estimate folds.
        n_jobs: threads for the error estimate's fold Gram matrices and SVM duals (None: 1); the
            result does not depend on it (set it from the caller's ``n_jobs`` when the selector is
            fitted with BLAS on one thread, as the evaluation does).

    Attributes:
        n_views_, n_features_in_: n and the IOV feature dimension D.
        iov_: index of the information-optimizing view.
        errors_: (n,) cross-validated error of each candidate, averaged over the n views.
        view_errors_: (n, n) error of ``S_{v,c}`` (row c = candidate, column v = view).
        ocv_accuracy_: (n,) out-of-fold accuracy of Algorithm 2 with each candidate as the IOV.
        candidate_ranking_: (n,) candidates best first (the IOV first).
        degenerate_: (n,) int8: +1 always right, -1 never right, 0 an SVM was trained.
        correct_rate_: (n,) fraction of training trials each view's detector was right on.
        context_free_: every view's score is a constant (all degenerate, or flat calibrated scores):
            the ranking does not depend on the image, so no IOV image is needed.
        mean_, scale_: (D,) standardization of the IOV's features.
        coef_: (n, D), intercept_: (n,): ``S_{v,iov}`` on standardized features (degenerate rows:
            coef 0, intercept ±DEGENERATE_SCORE).
        score_a_, score_b_: (n,) the score transform (see ``score``).
        static_rank_: (n,) the tie-break order.
        oof_scores_: (m, n) out-of-fold ``S_{v,iov}`` margins on the training trials (mean over
            error repeats), before the score transform.
        stay_bonus_: the bonus added to the static top view's score (0: the paper's rule).
        stay_accuracy_: (2,) out-of-fold accuracy of the first-ranked view on the training trials
            with bonus 0 (Algorithm 2) and with ``STAY_BONUS`` (the static view; NaN when loaded from
            arrays without them).
        thresholds_: (n,) fallback threshold of each budget (``thresholds_[b - 1]``).
        threshold_accuracy_: (n, len(grid)) simulated training accuracy per budget and threshold
            (NaN when thresholds were not chosen from data).
    """

    def __init__(self, C: float = 1.0, tol: float = 1e-3, class_weight: str | None = None, error_folds: int = 5,
                 error_repeats: int = 1, threshold: float | str = "auto",
                 threshold_grid: Sequence[float] = THRESHOLD_GRID, fusion: str = "logsum", score: str = "margin",
                 iov_criterion: str = "error", stay: float | str = "auto", stay_se: float = DEFAULT_STAY_SE,
                 random_state: int | None = 0, n_jobs: int | None = None) -> None:
        self.C = C
        self.tol = tol
        self.class_weight = class_weight
        self.error_folds = error_folds
        self.error_repeats = error_repeats
        self.threshold = threshold
        self.threshold_grid = threshold_grid
        self.fusion = fusion
        self.score = score
        self.iov_criterion = iov_criterion
        self.stay = stay
        self.stay_se = stay_se
        self.random_state = random_state
        self.n_jobs = n_jobs

    # -- fitting
    def _check_params(self) -> None:
        w = "ActiveSelector"
        if not (isinstance(self.C, (int, float, np.number)) and not isinstance(self.C, bool) and float(self.C) > 0):
            raise ConfigError(f"{w}.C", f"must be a positive number, got {self.C!r}", "use e.g. C=1.0")
        if not (isinstance(self.tol, (int, float, np.number)) and float(self.tol) > 0):
            raise ConfigError(f"{w}.tol", f"must be > 0, got {self.tol!r}", "use e.g. 1e-3")
        if self.class_weight not in (None, "balanced"):
            raise ConfigError(f"{w}.class_weight", f"must be None or 'balanced', got {self.class_weight!r}",
                              "use None")
        for name in ("error_folds", "error_repeats"):
            v = getattr(self, name)
            low = 2 if name == "error_folds" else 1
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                raise ConfigError(f"{w}.{name}", f"must be an integer >= {low}, got {v!r}",
                                  "use error_folds=5, error_repeats=1")
        if self.iov_criterion not in IOV_CRITERIA:
            raise ConfigError(f"{w}.iov_criterion", f"unknown criterion {self.iov_criterion!r}",
                              f"one of {IOV_CRITERIA}")
        if self.score not in SCORES:
            raise ConfigError(f"{w}.score", f"unknown score {self.score!r}", f"one of {SCORES}")
        if self.fusion not in FUSIONS:
            raise ConfigError(f"{w}.fusion", f"unknown fusion {self.fusion!r}", f"one of {FUSIONS}")
        if isinstance(self.threshold, str):
            if self.threshold != "auto":
                raise ConfigError(f"{w}.threshold", f"must be 'auto' or a number, got {self.threshold!r}",
                                  "use 'auto' or e.g. 0.9")
        elif not (isinstance(self.threshold, (int, float, np.number)) and np.isfinite(float(self.threshold))):
            raise ConfigError(f"{w}.threshold", f"must be 'auto' or a finite number, got {self.threshold!r}",
                              "use 'auto' or e.g. 0.9")
        if not _valid_stay(self.stay):
            raise ConfigError(f"{w}.stay", f"must be 'auto', 'off' or a finite number >= 0, got {self.stay!r}",
                              "use stay='auto' (learned), 'off' (the paper's rule) or e.g. 0.5")
        if isinstance(self.stay_se, bool) or not isinstance(self.stay_se, (int, float, np.number)) or \
                not (np.isfinite(float(self.stay_se)) and float(self.stay_se) >= 0):
            raise ConfigError(f"{w}.stay_se", f"must be a finite number >= 0, got {self.stay_se!r}",
                              f"use e.g. stay_se={DEFAULT_STAY_SE}")
        check_jobs(self.n_jobs, f"{w}.n_jobs", "use n_jobs=None (one thread) or e.g. 2")
        g = np.asarray(self.threshold_grid, dtype=np.float64) if len(self.threshold_grid) else np.empty(0)
        if g.ndim != 1 or g.size == 0 or not np.isfinite(g).all():
            raise ConfigError(f"{w}.threshold_grid",
                              f"must be a non-empty list of numbers, got {self.threshold_grid!r}",
                              f"use e.g. {THRESHOLD_GRID}")

    def fit(self, X_iov: Any, correct: Any, static_rank: Any = None, *, y_idx: Any = None, oof_pred: Any = None,
            oof_proba: Any = None) -> ActiveSelector:
        """Algorithm 1: choose the IOV and train ``S_{v,iov}`` (and the fallback thresholds).

        Args:
            X_iov: (m, n, D) features of every view's image, as the IOV would see them (may come
                from another backbone than the detectors' features).
            correct: (m, n) bool, or (R, m, n) (reduced by :func:`majority_correct`): view v's
                detector was right on trial i, judged OUT OF FOLD (:func:`oof_correctness`).
            static_rank: (n,) view indices best first by static accuracy (ties); default view order.
            y_idx: (m,) true class index of each trial (for the fallback thresholds).
            oof_pred: (m, n) or (R, m, n) out-of-fold class index decided by each view's detector.
            oof_proba: (m, n, k) or (R, m, n, k) the matching calibrated probabilities.

        Returns:
            self.

        Raises:
            DataError: bad shapes or values, fewer than 4 trials.
            ConfigError: invalid hyper-parameters.
        """
        self._check_params()
        where = "ActiveSelector.fit"
        X = _check_iov_features(X_iov, where)
        lab = majority_correct(correct, f"{where}: correct")
        m, n, D = X.shape
        if lab.shape != (m, n):
            raise DataError(where, f"correct has shape {lab.shape} but the IOV features have {m} trials and {n} views",
                            "pass one label per trial and view, in the features' order")
        if m < 4:
            raise DataError(where, f"{m} trials; estimating the S SVMs' errors needs at least 4",
                            "record more trials")
        sr = _check_static_rank(static_rank, n, where)
        pos = np.empty(n, dtype=np.intp)
        pos[sr] = np.arange(n)

        rate = lab.mean(axis=0)
        degenerate = np.where(lab.all(axis=0), 1, np.where(~lab.any(axis=0), -1, 0)).astype(np.int8)

        k = min(int(self.error_folds), m)
        rkf = RepeatedKFold(n_splits=k, n_repeats=int(self.error_repeats), random_state=self.random_state)
        folds = [(tr.astype(np.intp), te.astype(np.intp)) for tr, te in rkf.split(np.zeros((m, 1)))]
        oof = self._cv_margins(X, lab, folds, k)  # (n_cand, R_e, m, n)
        wrong = (oof > 0) != lab[None, None]
        wrong_counts = wrong.sum(axis=(1, 2))  # (n_cand, n) integers
        total = wrong_counts.sum(axis=1)
        R_e = len(folds) // k
        hits = np.empty(n, dtype=np.int64)  # Algorithm 2's out-of-fold hits with each candidate
        for c in range(n):
            first = rank_by_scores(oof[c].reshape(R_e * m, n), sr)[:, 0]
            hits[c] = int(np.tile(lab, (R_e, 1))[np.arange(R_e * m), first].sum())
        if self.iov_criterion == "error":
            order = np.lexsort((pos, total)).astype(np.intp)  # fewest errors, then static rank
        else:
            order = np.lexsort((pos, total, -hits)).astype(np.intp)
        iov = int(order[0])
        denom = float(R_e * m)

        self.n_views_ = n
        self.n_features_in_ = D
        self.iov_ = iov
        self.errors_ = total / (denom * n)
        self.ocv_accuracy_ = hits / denom
        self.view_errors_ = wrong_counts / denom
        self.candidate_ranking_ = order
        self.degenerate_ = degenerate
        self.correct_rate_ = rate
        self.static_rank_ = sr
        self.oof_scores_ = oof[iov].mean(axis=0)
        self._fit_score_transform(lab, degenerate)
        self._fit_stay(lab)
        self._fit_iov_svms(X[:, iov, :], lab, degenerate)
        self.thresholds_ = np.full(n, DEFAULT_THRESHOLD)
        self.context_free_ = not self.runtime().needs_iov_image
        self._fit_thresholds(y_idx, oof_pred, oof_proba, m, n)
        return self

    def _cv_margins(self, X: np.ndarray, lab: np.ndarray, folds: list, k: int) -> np.ndarray:
        """Out-of-fold margins of every S_{v,c}: (n_cand, R_e, m, n).

        Candidates are processed in blocks (all of them at once for a few dozen trials) whose fold
        Gram matrices fit in ``_GRAM_BLOCK_BYTES``; each block's n SVMs per (candidate, fold) are
        solved in one batched SMO call on the shared Gram matrices.
        """
        m, n, _ = X.shape
        F = len(folds)
        R_e = F // k
        threads = self._threads()
        ypm_all = np.where(lab, 1.0, -1.0)  # (m, n)
        nmax = max(tr.size for tr, _ in folds)
        # problems: one per (candidate, fold, view) whose fold-training labels hold both values
        fold_y = np.zeros((F, n, nmax))
        fold_valid = np.zeros((F, nmax), dtype=bool)
        const = np.zeros((F, n))  # +1 / -1: the fold's training labels are all one value; 0: train
        for f, (tr, _) in enumerate(folds):
            t = tr.size
            fold_y[f, :, :t] = ypm_all[tr].T
            fold_valid[f, :t] = True
            const[f] = np.where(lab[tr].all(axis=0), 1.0, np.where(~lab[tr].any(axis=0), -1.0, 0.0))
        fi, vi = np.nonzero(const == 0)  # the same problems for every candidate
        n_p = fi.size
        out = np.empty((n, R_e, m, n))
        block = max(1, int(_GRAM_BLOCK_BYTES // (8 * F * nmax * nmax)))
        for c0 in range(0, n, block):
            cs = np.arange(c0, min(n, c0 + block))
            nb = cs.size
            Ktr_f, Kte_f = fold_grams_views(X[:, cs, :], folds, threads)  # per fold: (nb, t, t), (nb, t_te, t)
            if n_p:
                Kb = np.zeros((nb, F, nmax, nmax))
                for f, K in enumerate(Ktr_f):
                    Kb[:, f, :K.shape[1], :K.shape[1]] = K
                kof = (np.arange(nb)[:, None] * F + fi[None, :]).ravel()  # candidate-major
                ypm = np.tile(fold_y[fi, vi], (nb, 1))
                alpha, b0 = solve_shared_grams(Kb.reshape(nb * F, nmax, nmax), kof, ypm,
                                               np.tile(fold_valid[fi], (nb, 1)), C=float(self.C),
                                               tol=float(self.tol), balanced=self.class_weight == "balanced",
                                               threads=threads)
                dual = (alpha * ypm).reshape(nb, n_p, nmax)
                b0 = b0.reshape(nb, n_p)
            for f, (tr, te) in enumerate(folds):
                sel = np.flatnonzero(fi == f)
                for j, c in enumerate(cs):
                    dec = np.broadcast_to(const[f] * DEGENERATE_SCORE, (te.size, n)).copy()
                    if sel.size:
                        dec[:, vi[sel]] = Kte_f[f][j] @ dual[j, sel, :tr.size].T + b0[j, sel]
                    out[c, f // k, te] = dec
        return out

    def _threads(self) -> int:
        return 1 if self.n_jobs is None else int(self.n_jobs)

    def _fit_iov_svms(self, Xc: np.ndarray, lab: np.ndarray, degenerate: np.ndarray) -> None:
        m, n = lab.shape
        mean, scale = standardize_stats(Xc)
        Z = (Xc - mean) / scale
        coef = np.zeros((n, Z.shape[1]))
        intercept = degenerate.astype(np.float64) * DEGENERATE_SCORE
        live = np.flatnonzero(degenerate == 0)
        if live.size:
            ypm = np.where(lab[:, live].T, 1.0, -1.0)
            alpha, b0 = solve_shared_grams((Z @ Z.T)[None], np.zeros(live.size, dtype=np.intp), ypm,
                                           np.ones_like(ypm, dtype=bool), C=float(self.C), tol=float(self.tol),
                                           balanced=self.class_weight == "balanced", threads=self._threads())
            coef[live] = (alpha * ypm) @ Z
            intercept[live] = b0
        self.mean_ = mean
        self.scale_ = scale
        self.coef_ = coef
        self.intercept_ = intercept

    def _fit_score_transform(self, lab: np.ndarray, degenerate: np.ndarray) -> None:
        n = lab.shape[1]
        a, b = np.ones(n), np.zeros(n)
        if self.score == "calibrated":
            for v in np.flatnonzero(degenerate == 0):
                s = self.oof_scores_[:, v]
                # margins of folds whose training labels were one value are constants, not margins
                ok = np.abs(s) < DEGENERATE_SCORE / 2
                if ok.sum() >= 2 and np.unique(lab[ok, v]).size == 2:
                    a[v], b[v] = platt(s[ok], lab[ok, v])
                else:
                    r = (lab[:, v].sum() + 1.0) / (lab.shape[0] + 2.0)
                    a[v], b[v] = 0.0, float(np.log(r / (1.0 - r)))
        self.score_a_ = a
        self.score_b_ = b

    def _fit_stay(self, lab: np.ndarray) -> None:
        """The stay bonus (see the class doc) from the out-of-fold scores of the training trials."""
        rows = np.arange(lab.shape[0])

        def hits(bonus: float) -> np.ndarray:  # (m,) the first-ranked view's detector was right
            return lab[rows, self._oof_rank(bonus)[:, 0]]

        move, stay = hits(0.0), hits(STAY_BONUS)
        if self.stay == "off":
            bonus = 0.0
        elif self.stay != "auto":
            bonus = float(self.stay)
        else:
            gain, se = paired_gain(stay, move)  # over the training trials
            bonus = STAY_BONUS if gain > float(self.stay_se) * se else 0.0
        self.stay_bonus_ = float(bonus)
        self.stay_accuracy_ = np.array([move.mean(), stay.mean()], dtype=np.float64)

    def oof_rank(self) -> np.ndarray:
        """(m, n) the training trials' views best first by their out-of-fold scores (:func:`active_scores`,
        the stay bonus included): the ranking the fallback thresholds and :func:`~viewsel_ros.evaluate.active.oof_paths`
        simulate."""
        self._check_fitted()
        return self._oof_rank(self.stay_bonus_)

    def _oof_rank(self, bonus: float) -> np.ndarray:
        return rank_by_scores(active_scores(self.oof_scores_, self.score_a_, self.score_b_, self.static_rank_, bonus),
                              self.static_rank_)

    def _fit_thresholds(self, y_idx: Any, oof_pred: Any, oof_proba: Any, m: int, n: int) -> None:
        grid = np.asarray(self.threshold_grid, dtype=np.float64)
        self.threshold_accuracy_ = np.full((n, grid.size), np.nan)
        if not isinstance(self.threshold, str):
            self.thresholds_ = np.full(n, float(self.threshold))
            return
        given = [a is not None for a in (y_idx, oof_pred, oof_proba)]
        if not any(given):
            self.thresholds_ = np.full(n, DEFAULT_THRESHOLD)
            return
        where = "ActiveSelector.fit (fallback)"
        if not all(given):
            raise DataError(where, "y_idx, oof_pred and oof_proba must be given together",
                            "pass all three (out-of-fold detector outputs) or none")
        yi = np.asarray(y_idx)
        P = np.asarray(oof_proba, dtype=np.float64)
        pr = np.asarray(oof_pred)
        if P.ndim == 3:
            P, pr = P[None], pr[None]
        if yi.shape != (m,) or yi.dtype.kind not in "iu" or P.ndim != 4 or P.shape[1:3] != (m, n) or \
                pr.shape != P.shape[:3] or pr.dtype.kind not in "iu" or yi.min() < 0 or yi.max() >= P.shape[3]:
            raise DataError(where, f"y_idx {yi.shape}, oof_pred {np.shape(oof_pred)} and oof_proba "
                            f"{np.shape(oof_proba)} do not match {m} trials and {n} views",
                            "pass y_idx (m,), oof_pred ([R,] m, n) ints and oof_proba ([R,] m, n, k)")
        R = P.shape[0]
        rank = np.tile(self.oof_rank(), (R, 1))
        path = fallback_path(rank, P.reshape(R * m, n, -1), pr.reshape(R * m, n), self.fusion)
        right = path.pred == np.tile(yi, R)[:, None]  # (T, n): right after j+1 views
        T = R * m
        thresholds = np.empty(n)
        for b in range(1, n + 1):
            used = views_used(path.confidence[None], grid[:, None], b)  # (G, T)
            hits = right[np.arange(T)[None, :], used - 1].sum(axis=1)
            views = used.sum(axis=1)
            self.threshold_accuracy_[b - 1] = hits / T
            g = int(np.lexsort((grid, views, -hits))[0])
            thresholds[b - 1] = grid[g]
        self.thresholds_ = thresholds

    # -- prediction (Algorithm 2): the math is viewsel_ros.runtime.linear's
    def _check_fitted(self) -> None:
        if not hasattr(self, "coef_"):
            from sklearn.exceptions import NotFittedError

            raise NotFittedError("this ActiveSelector is not fitted yet; call fit or from_arrays first")

    def runtime(self) -> ActiveRuntime:
        """The numpy-only runtime twin (same arrays, same math)."""
        self._check_fitted()
        return ActiveRuntime(self.iov_, self.mean_, self.scale_, self.coef_, self.intercept_, self.static_rank_,
                             self.thresholds_, self.fusion, self.score_a_, self.score_b_, self.stay_bonus_)

    def scores(self, x_iov: Any) -> np.ndarray:
        """Ranking scores of "view v is right" (``S_{v,iov}`` margins through the score transform, the
        stay bonus on the static top view): (n,) for a (D,) vector, (T, n) for (T, D)."""
        return self.runtime().scores(x_iov)

    def rank(self, x_iov: Any) -> np.ndarray:
        """View indices best first (ties: static rank): (n,) or (T, n)."""
        return self.runtime().rank(x_iov)

    def ocv(self, x_iov: Any) -> int | np.ndarray:
        """The outcome-classification view: int for one vector, (T,) for several."""
        return self.runtime().ocv(x_iov)

    def images_needed(self, ocv: int) -> int:
        """1 when the OCV is the IOV (or the ranking needs no image), else 2."""
        return self.runtime().images_needed(ocv)

    # -- plain arrays (model bundle); the stay entries are optional (older arrays: the paper's rule)
    _ARRAY_KEYS = ("format", "iov", "mean", "scale", "coef", "intercept", "score_a", "score_b", "static_rank",
                   "thresholds", "fusion", "score",
                   "errors", "view_errors", "ocv_accuracy", "candidate_ranking", "iov_criterion", "degenerate",
                   "correct_rate", "oof_scores",
                   "threshold_accuracy", "C", "tol", "class_weight", "error_folds", "error_repeats", "threshold",
                   "threshold_grid", "random_state")

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The fitted selector as plain numpy arrays (no object dtype, no '/' in keys; savez without pickle)."""
        self._check_fitted()
        return {
            "format": np.array(ACTIVE_ARRAYS_FORMAT),
            "iov": np.array(int(self.iov_), dtype=np.int64),
            "mean": np.asarray(self.mean_, dtype=np.float64),
            "scale": np.asarray(self.scale_, dtype=np.float64),
            "coef": np.asarray(self.coef_, dtype=np.float64),
            "intercept": np.asarray(self.intercept_, dtype=np.float64),
            "score_a": np.asarray(self.score_a_, dtype=np.float64),
            "score_b": np.asarray(self.score_b_, dtype=np.float64),
            "score": np.array(str(self.score)),
            "static_rank": np.asarray(self.static_rank_, dtype=np.int64),
            "thresholds": np.asarray(self.thresholds_, dtype=np.float64),
            "fusion": np.array(str(self.fusion)),
            "errors": np.asarray(self.errors_, dtype=np.float64),
            "view_errors": np.asarray(self.view_errors_, dtype=np.float64),
            "ocv_accuracy": np.asarray(self.ocv_accuracy_, dtype=np.float64),
            "iov_criterion": np.array(str(self.iov_criterion)),
            "candidate_ranking": np.asarray(self.candidate_ranking_, dtype=np.int64),
            "degenerate": np.asarray(self.degenerate_, dtype=np.int8),
            "correct_rate": np.asarray(self.correct_rate_, dtype=np.float64),
            "oof_scores": np.asarray(self.oof_scores_, dtype=np.float64),
            "threshold_accuracy": np.asarray(self.threshold_accuracy_, dtype=np.float64),
            "C": np.array(float(self.C)),
            "tol": np.array(float(self.tol)),
            "class_weight": np.array("none" if self.class_weight is None else str(self.class_weight)),
            "error_folds": np.array(int(self.error_folds)),
            "error_repeats": np.array(int(self.error_repeats)),
            "threshold": np.array(str(self.threshold)),
            "threshold_grid": np.asarray(self.threshold_grid, dtype=np.float64),
            "random_state": np.array(-1 if self.random_state is None else int(self.random_state)),
            "stay": np.array(str(self.stay)),
            "stay_se": np.array(float(self.stay_se)),
            "stay_bonus": np.array(float(self.stay_bonus_)),
            "stay_accuracy": np.asarray(self.stay_accuracy_, dtype=np.float64),
        }

    @classmethod
    def check_arrays(cls, d: Mapping[str, np.ndarray], n_views: int | None = None, n_features: int | None = None,
                     where: str = "active") -> None:
        """Check that ``d`` (from :meth:`to_arrays`) describes a usable selector.

        Raises:
            BundleError: a key is missing, a shape or value is inconsistent.
        """
        missing = [k for k in cls._ARRAY_KEYS if k not in d]
        if missing:
            raise BundleError(where, f"lacks the arrays {missing}", "retrain with `viewsel train`")
        check_active_arrays(d, n_views, n_features, where)
        n = np.asarray(d["coef"]).shape[0]
        for key in ("errors", "ocv_accuracy", "degenerate", "correct_rate", "candidate_ranking"):
            if np.asarray(d[key]).shape != (n,):
                raise BundleError(where, f"{key} has shape {np.asarray(d[key]).shape}, expected ({n},)",
                                  "retrain with `viewsel train`")
        if "stay" in d:
            text = str(np.asarray(d["stay"]))
            try:
                ok = _valid_stay(_stay_param(d["stay"]))
            except ValueError:
                ok = False
            if not ok:
                raise BundleError(where, f"stay is {text!r}, expected 'auto', 'off' or a number >= 0",
                                  "retrain with `viewsel train`")
        if "stay_se" in d:
            se = np.asarray(d["stay_se"])
            if se.shape != () or se.dtype.kind != "f" or not np.isfinite(se) or float(se) < 0:
                raise BundleError(where, f"stay_se is {se.tolist()!r}, expected one finite float >= 0",
                                  "retrain with `viewsel train`")
        if "stay_accuracy" in d and np.asarray(d["stay_accuracy"]).shape != (2,):
            raise BundleError(where, f"stay_accuracy has shape {np.asarray(d['stay_accuracy']).shape}, expected (2,)",
                              "retrain with `viewsel train`")

    @classmethod
    def from_arrays(cls, d: Mapping[str, np.ndarray]) -> ActiveSelector:
        """Rebuild a predict-capable selector from :meth:`to_arrays` output (no refit).

        Raises:
            BundleError: the arrays are incomplete or inconsistent.
        """
        cls.check_arrays(d)
        cw = str(np.asarray(d["class_weight"]))
        th = str(np.asarray(d["threshold"]))
        rs = int(np.asarray(d["random_state"]))
        sel = cls(C=float(np.asarray(d["C"])), tol=float(np.asarray(d["tol"])),
                  class_weight=None if cw == "none" else cw, error_folds=int(np.asarray(d["error_folds"])),
                  error_repeats=int(np.asarray(d["error_repeats"])), threshold=th if th == "auto" else float(th),
                  threshold_grid=tuple(float(v) for v in np.asarray(d["threshold_grid"])),
                  fusion=str(np.asarray(d["fusion"])), score=str(np.asarray(d["score"])),
                  iov_criterion=str(np.asarray(d["iov_criterion"])),
                  stay=_stay_param(d.get("stay")), stay_se=float(np.asarray(d.get("stay_se", DEFAULT_STAY_SE))),
                  random_state=None if rs < 0 else rs)
        sel.iov_ = int(np.asarray(d["iov"]))
        for key in ("mean", "scale", "coef", "intercept", "score_a", "score_b", "thresholds", "errors", "view_errors",
                    "ocv_accuracy", "correct_rate",
                    "oof_scores", "threshold_accuracy"):
            setattr(sel, key + "_", np.asarray(d[key], dtype=np.float64).copy())
        sel.static_rank_ = np.asarray(d["static_rank"], dtype=np.intp).copy()
        sel.candidate_ranking_ = np.asarray(d["candidate_ranking"], dtype=np.intp).copy()
        sel.degenerate_ = np.asarray(d["degenerate"], dtype=np.int8).copy()
        sel.stay_bonus_ = float(np.asarray(d.get("stay_bonus", 0.0)))
        sel.stay_accuracy_ = np.asarray(d.get("stay_accuracy", np.full(2, np.nan)), dtype=np.float64).copy()
        sel.n_views_, sel.n_features_in_ = sel.coef_.shape
        sel.context_free_ = not sel.runtime().needs_iov_image
        return sel


def _valid_stay(stay: Any) -> bool:
    """The rule of the ``stay`` parameter: a name of :data:`STAY_RULES` or a finite number >= 0."""
    if isinstance(stay, str):
        return stay in STAY_RULES
    return isinstance(stay, (int, float, np.number)) and not isinstance(stay, bool) and \
        bool(np.isfinite(float(stay))) and float(stay) >= 0


def _stay_param(value: Any) -> float | str:
    """The ``stay`` parameter from its stored text (arrays without it predate the bonus: ``"off"``)."""
    if value is None:
        return "off"
    text = str(np.asarray(value))
    return text if text in STAY_RULES else float(text)
