"""Risk control (beyond the paper): a success threshold whose miss rate is bounded with finite samples.

A *miss* is a trial whose true class is not the success class that the verifier calls success:
the robot moves on with a broken part. The user states the miss rate α they accept
(``viewsel train --max-miss-rate α``); this module chooses the success threshold λ of the one
fallback rule's success gate (:func:`viewsel_ros.runtime.fallback.gated`: a success conclusion
counts only with confidence ≥ λ, otherwise the next-ranked view is taken, and when the budget is
spent the verdict is *uncertain*) so that, with probability at least 1 − δ over the training
trials, the miss rate of the deployed rule is at most α.

**Procedure: Learn then Test** (Angelopoulos, Bates, Candès, Jordan and Lei, 2021) with a
binomial tail bound and fixed-sequence testing. For every λ of a grid fixed in advance
(:data:`LAMBDA_GRID`, from the most conservative, λ = 1, down) the null hypothesis "the miss rate
at λ exceeds α" is tested with the exact binomial p-value

    p(λ) = P(Binom(n_fail, α) ≤ misses(λ)),

where ``n_fail`` is the number of training trials whose true class is not the success class and
``misses(λ)`` the number of them the rule (run on out-of-fold conclusions) calls success. λ is
accepted while p(λ) ≤ δ; the first rejection stops the sequence and the last accepted λ is kept.
Testing in a fixed order needs no multiplicity correction, and the family-wise error is ≤ δ, so
the kept λ has a miss rate ≤ α with probability ≥ 1 − δ. With ``max_error`` E, the error among
the verdicts given (uncertain ones are not given) is tested at every λ as well, with
``P(Binom(n_answered(λ), E) ≤ wrong(λ))`` (exact given the number answered at that λ); λ is
accepted only when both hold.

**What the data can certify.** With zero misses p = (1 − α)^n_fail, so α can only be certified
with at least :func:`failures_needed` failed trials (about ln(1/δ)/α: 22 for α = 0.1, 45 for
α = 0.05, 230 for α = 0.01 at δ = 0.1); with fewer, :func:`certify` says so with that number and
gives no threshold.

**Several repeats** of out-of-fold conclusions (R, m, J): each trial is still one trial; the
counts are the mean over repeats, misses and errors rounded up, verdicts given rounded down.

The statistics are numpy and :mod:`math` (log-space binomial sums, no scipy): no new dependency.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator

from viewsel_ros.errors import ConfigError, DataError
from viewsel_ros.runtime.fallback import gated, views_used

__all__ = [
    "DEFAULT_DELTA",
    "LAMBDA_GRID",
    "REPORT_ALPHAS",
    "Certificate",
    "GridCounts",
    "RiskControl",
    "achievable_alpha",
    "binom_cdf",
    "binom_cdf_table",
    "certify",
    "check_risk_params",
    "failures_needed",
    "grid_counts",
]

#: Default δ: the guarantee holds with probability at least 1 − δ over the training trials.
DEFAULT_DELTA = 0.1
#: The miss rates every report states (besides the user's).
REPORT_ALPHAS = (0.01, 0.02, 0.05, 0.1)
#: The success thresholds tested, most conservative first (fixed before any data is seen):
#: 1, then 1 − 10^-6 … 1 − 10^-3 (fused confidences come close to 1), then 0.999 … 0 in steps of 0.001.
LAMBDA_GRID = tuple(round(float(v), 9) for v in np.unique(np.concatenate([np.linspace(0.0, 1.0, 1001),
                                                                1.0 - np.logspace(-6, -3, 13)]))[::-1])


def binom_cdf(k: int, n: int, p: float) -> float:
    """P(X ≤ k) for X ~ Binomial(n, p), summed in log space (exact for any n).

    Args:
        k: count (< 0 gives 0, >= n gives 1).
        n: trials (>= 0).
        p: success probability in [0, 1].
    """
    k, n, p = int(k), int(n), float(p)
    if k < 0:
        return 0.0
    if k >= n:
        return 1.0
    if p <= 0.0:
        return 1.0
    if p >= 1.0:
        return 0.0
    lp, lq = math.log(p), math.log1p(-p)
    lg = math.lgamma
    terms = [lg(n + 1) - lg(i + 1) - lg(n - i + 1) + i * lp + (n - i) * lq for i in range(k + 1)]
    top = max(terms)
    return float(min(1.0, math.exp(top) * math.fsum(math.exp(t - top) for t in terms)))


def binom_cdf_table(n: int, p: float) -> list[float]:
    """``[P(X <= k) for k in 0..n]`` for X ~ Binomial(n, p), summed in log space (one pass)."""
    n, p = int(n), float(p)
    if p <= 0.0 or p >= 1.0:
        return [binom_cdf(k, n, p) for k in range(n + 1)]
    lp, lq, lg = math.log(p), math.log1p(-p), math.lgamma
    logs = [lg(n + 1) - lg(i + 1) - lg(n - i + 1) + i * lp + (n - i) * lq for i in range(n + 1)]
    top = max(logs)
    out, acc = [], 0.0
    for t in logs:
        acc += math.exp(t - top)
        out.append(acc)
    scale = math.exp(top)
    return [min(1.0, v * scale) for v in out]


def failures_needed(alpha: float, delta: float = DEFAULT_DELTA) -> int:
    """The fewest failed trials with which ``alpha`` can be certified at all: the smallest n with
    (1 − α)^n ≤ δ (zero misses among them)."""
    a, d = float(alpha), float(delta)
    n = max(0, math.ceil(math.log(d) / math.log1p(-a)))
    while (1.0 - a) ** n > d:
        n += 1
    while n > 0 and (1.0 - a) ** (n - 1) <= d:
        n -= 1
    return n


def achievable_alpha(n_fail: int, delta: float = DEFAULT_DELTA) -> float:
    """The smallest miss rate ``n_fail`` failed trials can certify (with zero misses): 1 − δ^(1/n)."""
    return 1.0 if n_fail <= 0 else 1.0 - float(delta) ** (1.0 / int(n_fail))


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.number)) and not isinstance(v, bool) and math.isfinite(float(v))


def check_risk_params(alpha: Any, delta: Any = DEFAULT_DELTA, max_error: Any = None, where: str = "risk") -> None:
    """Validate a requested risk level.

    Raises:
        ConfigError: ``alpha`` not in (0, 1), ``delta`` not in (0, 1), ``max_error`` not None or in (0, 1].
    """
    if not _is_number(alpha) or not 0.0 < float(alpha) < 1.0:
        raise ConfigError(f"{where}: max_miss_rate", f"must be a number in (0, 1), got {alpha!r}",
                          "use e.g. 0.05 (5 % of failed trials called success at most), or 0 for off")
    if not _is_number(delta) or not 0.0 < float(delta) < 1.0:
        raise ConfigError(f"{where}: delta", f"must be a number in (0, 1), got {delta!r}",
                          f"use {DEFAULT_DELTA} (the guarantee holds with probability 1 - delta)")
    if max_error is not None and (not _is_number(max_error) or not 0.0 < float(max_error) <= 1.0):
        raise ConfigError(f"{where}: max_error", f"must be a number in (0, 1], got {max_error!r}",
                          "use e.g. 0.1 (at most 10 % of the verdicts given wrong), or leave it out")


@dataclass(frozen=True)
class GridCounts:
    """What the gated rule does on the training trials at every success threshold of a grid.

    Attributes:
        grid: (G,) thresholds, most conservative first.
        n_fail: training trials whose true class is not the success class.
        trials: training trials.
        misses: (G,) failed trials called success. answered: (G,) verdicts given (not uncertain).
        wrong: (G,) verdicts given whose class is wrong.
    """

    grid: np.ndarray
    n_fail: int
    trials: int
    misses: np.ndarray
    answered: np.ndarray
    wrong: np.ndarray


def grid_counts(pred: Any, confidence: Any, y: Any, *, success: int, threshold: float = 0.0, budget: int = 1,
                grid: Sequence[float] = LAMBDA_GRID) -> GridCounts:
    """Run the gated fallback rule on out-of-fold conclusions at every threshold of ``grid``.

    The stopping and the gate are the one rule's (:func:`viewsel_ros.runtime.fallback.views_used`,
    :func:`~viewsel_ros.runtime.fallback.gated`): what the verifier would do with each λ.

    Args:
        pred: ([R,] m, J) class index after 1..J ranked views (a :class:`FallbackPath`'s ``pred``).
        confidence: the matching confidences.
        y: (m,) true class indices.
        success: index of the success class.
        threshold: the fallback threshold of this budget (0 for budget 1).
        budget: views at most (1..J).
        grid: the thresholds, most conservative first.

    Raises:
        DataError: shapes do not match, a bad budget or success index.
    """
    P = np.asarray(pred)
    C = np.asarray(confidence, dtype=np.float64)
    yi = np.asarray(y)
    if P.ndim == 2:
        P, C = P[None], C[None]
    if P.ndim != 3 or C.shape != P.shape or yi.shape != P.shape[1:2] or P.dtype.kind not in "iu" \
            or yi.dtype.kind not in "iu":
        raise DataError("risk", f"pred {np.shape(pred)}, confidence {np.shape(confidence)} and y {np.shape(y)} "
                        "do not match", "pass ([R,] m, J) fallback paths and (m,) class indices")
    R, m, J = P.shape
    if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or not 1 <= budget <= J:
        raise DataError("risk", f"budget must be an integer in 1..{J}, got {budget!r}", f"use 1..{J}")
    if isinstance(success, bool) or not isinstance(success, (int, np.integer)) or success < 0:
        raise DataError("risk", f"success must be a class index, got {success!r}", "pass the success class's index")
    g = np.asarray(grid, dtype=np.float64)
    if g.ndim != 1 or g.size == 0 or not np.isfinite(g).all():
        raise DataError("risk", "the grid must be a non-empty list of finite thresholds", "use LAMBDA_GRID")
    Pf, Cf = P.reshape(R * m, J), C.reshape(R * m, J)
    lam = g[:, None]  # (G, 1) against the (G, T) leading dims
    used = views_used(Cf[None], float(threshold), int(budget), pred=Pf[None], success=int(success),
                      success_threshold=lam)  # (G, T)
    fp = np.take_along_axis(np.broadcast_to(Pf, (g.size, R * m, J)), (used - 1)[..., None], axis=2)[..., 0]
    fc = np.take_along_axis(np.broadcast_to(Cf, (g.size, R * m, J)), (used - 1)[..., None], axis=2)[..., 0]
    uncertain = gated(fp, fc, int(success), lam)
    truth = np.tile(yi, R)[None, :]
    answered = ~uncertain
    miss = answered & (fp == success) & (truth != success)
    wrong = answered & (fp != truth)

    def per_trial(a: np.ndarray, up: bool) -> np.ndarray:
        mean = a.reshape(g.size, R, m).sum(axis=2).mean(axis=1)
        return (np.ceil(mean - 1e-9) if up else np.floor(mean + 1e-9)).astype(np.int64)

    return GridCounts(grid=g, n_fail=int(np.count_nonzero(yi != success)), trials=int(m),
                      misses=per_trial(miss, True), answered=per_trial(answered, False), wrong=per_trial(wrong, True))


@dataclass(frozen=True)
class Certificate:
    """The outcome of Learn then Test for one risk level.

    Attributes:
        alpha, delta, max_error: the level asked for.
        certified: a threshold was found.
        threshold: the kept λ (None when not certified).
        n_fail: failed training trials; failures_needed: the fewest that could certify ``alpha``.
        misses, answered, wrong, trials: the training counts at the kept λ (at the first λ tested
            when none was kept).
        p_miss, p_error: their p-values (p_error None without ``max_error``).
        reason: one line saying why nothing was certified ("" when certified).
    """

    alpha: float
    delta: float
    max_error: float | None
    certified: bool
    threshold: float | None
    n_fail: int
    failures_needed: int
    misses: int
    answered: int
    wrong: int
    trials: int
    p_miss: float
    p_error: float | None
    reason: str = ""

    @property
    def too_few_failures(self) -> bool:
        return self.n_fail < self.failures_needed


@functools.lru_cache(maxsize=65536)
def _p_error(wrong: int, answered: int, max_error: float) -> float:
    return 1.0 if answered <= 0 else binom_cdf(wrong, answered, max_error)


def certify(counts: GridCounts, alpha: float, delta: float = DEFAULT_DELTA, max_error: float | None = None
            ) -> Certificate:
    """Learn then Test on ``counts``: fixed-sequence binomial tests from the first threshold down.

    Raises:
        ConfigError: a bad ``alpha``, ``delta`` or ``max_error`` (:func:`check_risk_params`).
    """
    check_risk_params(alpha, delta, max_error)
    a, d = float(alpha), float(delta)
    e = None if max_error is None else float(max_error)
    need = failures_needed(a, d)
    n = counts.n_fail

    def cert(i: int | None, ok: bool, reason: str) -> Certificate:
        j = 0 if i is None else i
        return Certificate(alpha=a, delta=d, max_error=e, certified=ok,
                           threshold=float(counts.grid[i]) if ok and i is not None else None,
                           n_fail=n, failures_needed=need, misses=int(counts.misses[j]),
                           answered=int(counts.answered[j]), wrong=int(counts.wrong[j]), trials=counts.trials,
                           p_miss=binom_cdf(int(counts.misses[j]), n, a),
                           p_error=None if e is None else _p_error(int(counts.wrong[j]), int(counts.answered[j]), e),
                           reason=reason)

    if n < need:
        return cert(None, False, f"too few failed trials: {n}, and a miss rate of {a:g} at delta {d:g} needs at "
                                 f"least {need} even with no miss")
    last = None
    cdf = binom_cdf_table(n, a)  # p(λ) depends on λ only through misses(λ) <= n
    for i in range(counts.grid.size):
        ok = cdf[min(int(counts.misses[i]), n)] <= d
        if ok and e is not None:
            ok = _p_error(int(counts.wrong[i]), int(counts.answered[i]), e) <= d
        if not ok:
            break
        last = i
    if last is not None:
        return cert(last, True, "")
    c = cert(None, False, "")
    if c.p_miss > d:
        why = (f"even at the strictest threshold ({counts.grid[0]:g}) the rule calls {c.misses} of {n} failed "
               f"trials success (p = {c.p_miss:.3f} > delta {d:g})")
    else:
        why = (f"even at the strictest threshold ({counts.grid[0]:g}) {c.wrong} of {c.answered} verdicts given are "
               f"wrong (p = {c.p_error:.3f} > delta {d:g} for max_error {e:g})")
    return replace(c, reason=why)


class RiskControl(BaseEstimator):
    """The success threshold λ of one mode and budget, chosen by Learn then Test (module doc).

    Args:
        max_miss_rate: α, the largest acceptable fraction of failed trials called success, in (0, 1).
        delta: δ, the guarantee holds with probability >= 1 − δ over the training trials.
        max_error: optional E, the largest acceptable error among the verdicts given.
        grid: thresholds to test, most conservative first.

    Attributes:
        counts_: the :class:`GridCounts` of the training conclusions.
        certificate_: the :class:`Certificate` at ``max_miss_rate``.
        threshold_: the kept λ, or None when nothing could be certified.
        certified_: bool. n_fail_: failed training trials. failures_needed_: see :func:`failures_needed`.
    """

    def __init__(self, max_miss_rate: float = 0.05, delta: float = DEFAULT_DELTA, max_error: float | None = None,
                 grid: Sequence[float] = LAMBDA_GRID) -> None:
        self.max_miss_rate = max_miss_rate
        self.delta = delta
        self.max_error = max_error
        self.grid = grid

    def fit(self, pred: Any, confidence: Any, y: Any, *, success: int, threshold: float = 0.0,
            budget: int = 1) -> RiskControl:
        """Choose λ from out-of-fold fallback paths (see :func:`grid_counts` for the arguments)."""
        check_risk_params(self.max_miss_rate, self.delta, self.max_error, "RiskControl")
        self.counts_ = grid_counts(pred, confidence, y, success=success, threshold=threshold, budget=budget,
                                   grid=self.grid)
        self.certificate_ = certify(self.counts_, self.max_miss_rate, self.delta, self.max_error)
        self.threshold_ = self.certificate_.threshold
        self.certified_ = self.certificate_.certified
        self.n_fail_ = self.certificate_.n_fail
        self.failures_needed_ = self.certificate_.failures_needed
        return self

    def certify(self, alpha: float) -> Certificate:
        """The certificate of another miss rate on the same training conclusions (same δ, max_error)."""
        if not hasattr(self, "counts_"):
            from sklearn.exceptions import NotFittedError

            raise NotFittedError("this RiskControl is not fitted yet; call fit first")
        return certify(self.counts_, alpha, self.delta, self.max_error)
