"""Small, explicit statistics for rollout comparisons, the intervals from scipy.stats: mean ± sd, Wilson
score intervals (`binomtest(k, n).proportion_ci("wilson")`), Cohen's d with a pooled sd (scipy has no
equal), and seeded BCa bootstraps (`scipy.stats.bootstrap`, each sample resampled independently; BCa
corrects the percentile interval's bias and skew, which matters at n = 10 rollouts). NaNs (failed
rollouts) are dropped, never imputed."""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np


def _clean(x) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64).ravel()
    return a[~np.isnan(a)]


def mean_sd(x) -> tuple[float, float, int]:
    """(mean, sample sd with ddof=1, n); sd is nan for n < 2, both nan for n = 0."""
    a = _clean(x)
    if len(a) == 0:
        return math.nan, math.nan, 0
    return float(a.mean()), float(a.std(ddof=1)) if len(a) > 1 else math.nan, len(a)


def wilson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval (no continuity correction) for k successes out of n; (nan, nan) for n = 0."""
    from scipy.stats import binomtest

    if n < 0 or not 0 <= k <= n:
        raise ValueError(f"wilson: need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return math.nan, math.nan
    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=level, method="wilson")
    return float(ci.low), float(ci.high)


def cohens_d(a, b) -> float:
    """(mean(a) - mean(b)) / pooled sd, pooled = sqrt(((na-1)sa² + (nb-1)sb²) / (na+nb-2)).
    nan when either group has < 2 values or both have zero spread and equal means; ±inf when the
    spread is zero but the means differ (an exact, infinitely 'large' effect: report it, don't hide it)."""
    a, b = _clean(a), _clean(b)
    na, nb = len(a), len(b)
    if na < 2 or nb < 2:
        return math.nan
    pooled = math.sqrt(((na - 1) * a.var(ddof=1) + (nb - 1) * b.var(ddof=1)) / (na + nb - 2))
    diff = float(a.mean() - b.mean())
    if pooled == 0:
        return math.nan if diff == 0 else math.copysign(math.inf, diff)
    return diff / pooled


def bootstrap_ci(stat: Callable[..., float], samples: Sequence, n_boot: int = 2000, level: float = 0.95,
                 seed: int = 0) -> tuple[float, float]:
    """BCa bootstrap CI of stat(*samples) (scipy.stats.bootstrap), each sample resampled independently
    with replacement (seeded: the same data and seed give the same interval). Where BCa is undefined
    (a sample of one, or a resample or leave-one-out sample whose statistic is not finite, e.g. a
    ratio over zero) the percentile interval of the finite replicates is given instead; nan where fewer
    than a tenth of them are finite (mostly degenerate resamples: no honest interval)."""
    import warnings

    from scipy.stats import bootstrap

    if not 0 < level < 1 or n_boot < 1:
        raise ValueError(f"bootstrap_ci: need 0 < level < 1 and n_boot >= 1, got {level}, {n_boot}")
    groups = [_clean(s) for s in samples]
    if any(len(g) == 0 for g in groups):
        return math.nan, math.nan
    if any(len(g) < 2 for g in groups):  # scipy resamples only samples of two or more
        rng = np.random.default_rng(seed)
        reps = np.array([stat(*(g[rng.integers(0, len(g), len(g))] for g in groups)) for _ in range(n_boot)])
        return _percentile(reps, n_boot, level)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")  # scipy warns on degenerate samples; the fallback below handles them
        res = bootstrap(tuple(groups), lambda *g: float(stat(*g)), n_resamples=n_boot, confidence_level=level,
                        method="BCa", vectorized=False, rng=np.random.default_rng(seed))
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    if math.isfinite(lo) and math.isfinite(hi):
        return lo, hi
    return _percentile(res.bootstrap_distribution, n_boot, level)


def _percentile(reps, n_boot: int, level: float) -> tuple[float, float]:
    reps = np.asarray(reps, dtype=np.float64)
    reps = reps[np.isfinite(reps)]
    if len(reps) < max(10, n_boot // 10):
        return math.nan, math.nan
    lo, hi = np.quantile(reps, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def permutation_p(a, b, n_resamples: int = 10000, seed: int = 0) -> float:
    """Two-sided permutation p-value of the difference of means of a and b (labels shuffled,
    `scipy.stats.permutation_test`, seeded); NaN when either side has fewer than two values."""
    from scipy.stats import permutation_test

    a, b = _clean(a), _clean(b)
    if len(a) < 2 or len(b) < 2:
        return math.nan
    res = permutation_test((a, b), lambda x, y, axis: np.mean(x, axis=axis) - np.mean(y, axis=axis),
                           vectorized=True, permutation_type="independent",
                           n_resamples=n_resamples, alternative="two-sided", random_state=seed)
    return float(res.pvalue)


def d_with_ci(a, b, n_boot: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """Cohen's d of a vs b and its bootstrap 95 % CI: (d, lo, hi)."""
    d = cohens_d(a, b)
    lo, hi = bootstrap_ci(cohens_d, [a, b], n_boot=n_boot, seed=seed) if math.isfinite(d) else (math.nan, math.nan)
    return d, lo, hi


def pooled_ratio(open_steps, closed_steps) -> float:
    """Σ open / Σ closed over rollouts (seed A's Fig. 3 y-axis); inf if nothing ever closed."""
    o, c = float(np.sum(open_steps)), float(np.sum(closed_steps))
    return o / c if c else (math.nan if o == 0 else math.inf)


def ratio_with_ci(open_steps, closed_steps, n_boot: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """Pooled open/closed ratio with a bootstrap CI over rollouts (pairs resampled together)."""
    o = np.asarray(open_steps, dtype=np.float64)
    c = np.asarray(closed_steps, dtype=np.float64)
    if len(o) == 0:
        return math.nan, math.nan, math.nan
    idx = np.arange(len(o), dtype=np.float64)
    lo, hi = bootstrap_ci(lambda i: pooled_ratio(o[i.astype(int)], c[i.astype(int)]), [idx], n_boot=n_boot, seed=seed)
    return pooled_ratio(o, c), lo, hi


def ratio_of_ratios_with_ci(a_open, a_closed, b_open, b_closed, n_boot: int = 2000,
                            seed: int = 0) -> tuple[float, float, float]:
    """Pooled open/closed ratio of group a divided by group b's (seed A's metric of a condition against its
    control), with a bootstrap CI: the rollouts of each group resampled independently, pairs together."""
    ao, ac = np.asarray(a_open, np.float64), np.asarray(a_closed, np.float64)
    bo, bc = np.asarray(b_open, np.float64), np.asarray(b_closed, np.float64)
    if len(ao) == 0 or len(bo) == 0:
        return math.nan, math.nan, math.nan

    def ratio(a: float, b: float) -> float:  # x/0 and inf/inf have no ratio: nan (dropped by bootstrap_ci)
        return math.nan if b == 0 or (math.isinf(a) and math.isinf(b)) else a / b

    def stat(i, j):
        i, j = i.astype(int), j.astype(int)
        return ratio(pooled_ratio(ao[i], ac[i]), pooled_ratio(bo[j], bc[j]))

    ia, ib = np.arange(len(ao), dtype=np.float64), np.arange(len(bo), dtype=np.float64)
    lo, hi = bootstrap_ci(stat, [ia, ib], n_boot=n_boot, seed=seed)
    return ratio(pooled_ratio(ao, ac), pooled_ratio(bo, bc)), lo, hi
