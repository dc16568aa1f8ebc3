"""Small statistics used to report results honestly: means with confidence intervals and
tests of difference (scipy does the distributions; scipy.stats, ~0.8-1.5 s to import, is
imported where a test needs it, not with this module; a confidence interval needs only
Student's t quantile, `scipy.special.stdtrit`, which is what ``scipy.stats.t.ppf`` computes
it with, bit for bit, at a fraction of the import)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class MeanCI:
    """A sample mean with the half-width of its two-sided confidence interval."""

    mean: float
    half_width: float
    n: int
    level: float = 0.95

    @property
    def low(self) -> float:
        """Lower end of the interval."""
        return self.mean - self.half_width

    @property
    def high(self) -> float:
        """Upper end of the interval."""
        return self.mean + self.half_width

    def __str__(self) -> str:
        return f"{self.mean:.1f} ± {self.half_width:.1f}"


def t_quantile(q: float, df: int) -> float:
    """The `q` quantile of Student's t distribution with `df` degrees of freedom: the value
    of ``scipy.stats.t.ppf(q, df)`` (which calls the same `scipy.special.stdtrit`; checked
    identical for df 1-4999 at five levels in tests), without importing scipy.stats."""
    from scipy.special import stdtrit

    return float(stdtrit(df, q))


def mean_ci(values: Sequence[float] | np.ndarray, level: float = 0.95) -> MeanCI:
    """Mean and Student-t confidence half-width (0 for fewer than two values)."""
    x = np.asarray(values, dtype=float)
    n = x.size
    if n == 0:
        return MeanCI(float("nan"), float("nan"), 0, level)
    if n < 2:
        return MeanCI(float(x.mean()), float("nan"), 1, level)
    sem = x.std(ddof=1) / np.sqrt(n)
    return MeanCI(float(x.mean()), float(t_quantile(0.5 + level / 2, n - 1) * sem), n, level)


def pooled_mean_ci(sums: Sequence[float] | np.ndarray, counts: Sequence[int] | np.ndarray,
                   level: float = 0.95) -> MeanCI:
    """The mean over every sample of several groups (e.g. the steps of an episode, which
    are not independent of each other) and its Student-t half-width with the groups as
    the independent units: the cluster-robust variance of a ratio estimator,
    G/(G−1) · Σ_g (S_g − x̄ n_g)² / (Σ_g n_g)², with G − 1 degrees of freedom. With groups of
    equal size it is `mean_ci` of the group means.

    Args:
        sums: per group, the sum S_g of its samples; counts: their number n_g.
    """
    s, n = np.asarray(sums, dtype=float), np.asarray(counts, dtype=float)
    s, n = s[n > 0], n[n > 0]
    groups, total = s.size, n.sum()
    if groups == 0:
        return MeanCI(float("nan"), float("nan"), 0, level)
    mean = float(s.sum() / total)
    if groups < 2:
        return MeanCI(mean, float("nan"), 1, level)
    variance = groups / (groups - 1) * float(((s - mean * n) ** 2).sum()) / total ** 2
    half = float(t_quantile(0.5 + level / 2, groups - 1) * math.sqrt(variance))
    return MeanCI(mean, half, groups, level)


def welch_test(a: Sequence[float], b: Sequence[float]) -> float:
    """Two-sided p-value of Welch's t-test that the means of `a` and `b` differ."""
    from scipy import stats

    result = stats.ttest_ind(np.asarray(a, float), np.asarray(b, float), equal_var=False)
    return float(result.pvalue)


def paired_test(a: Sequence[float], b: Sequence[float]) -> tuple[MeanCI, float]:
    """The mean difference a − b of paired samples (the same seeds, the same episodes)
    with its Student-t CI, and the two-sided p-value of the paired t-test that it is 0.
    Pairing takes out what the pairs share (which episodes a seed drew), so it tells apart
    differences that two CIs side by side cannot."""
    from scipy import stats

    d = np.asarray(a, float) - np.asarray(b, float)
    if d.size < 2:
        return mean_ci(d), float("nan")
    if np.all(d == d[0]):  # no spread: the t statistic is undefined
        return mean_ci(d), (1.0 if d[0] == 0 else 0.0)
    return mean_ci(d), float(stats.ttest_rel(np.asarray(a, float), np.asarray(b, float)).pvalue)


def strict_json(value: Any) -> Any:
    """`value` with every non-finite float (a CI of one sample, a mean of nothing) replaced
    by None: ``null`` in JSON, which has no NaN. Dicts, lists and tuples are walked."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [strict_json(v) for v in value]
    return value


def format_mean_ci(mean: float, half_width: float | None) -> str:
    """``mean ± half_width`` to one decimal, or the mean alone when there is no interval
    (None or NaN: one sample), never ``± nan``."""
    if half_width is None or not math.isfinite(half_width):
        return f"{mean:.1f}"
    return f"{mean:.1f} ± {half_width:.1f}"
