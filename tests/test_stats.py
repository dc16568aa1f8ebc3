"""The statistics results are reported with, against scipy and closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from robopursuit.stats import mean_ci, paired_test, pooled_mean_ci

finite = st.floats(-1e3, 1e3, allow_nan=False)


def test_mean_ci_is_scipys_t_interval() -> None:
    x = np.array([1.0, 4.0, 2.5, -0.5, 3.0])
    low, high = stats.t.interval(0.95, x.size - 1, loc=x.mean(), scale=stats.sem(x))
    ci = mean_ci(x)
    assert ci.low == pytest.approx(low, rel=1e-12) and ci.high == pytest.approx(high, rel=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(finite, min_size=3, max_size=3), min_size=2, max_size=8))
def test_pooled_over_groups_of_one_size_is_the_ci_of_the_group_means(groups) -> None:
    x = np.array(groups)
    pooled = pooled_mean_ci(x.sum(axis=1), [x.shape[1]] * x.shape[0])
    of_means = mean_ci(x.mean(axis=1))
    assert pooled.mean == pytest.approx(x.mean(), abs=1e-9)
    assert pooled.half_width == pytest.approx(of_means.half_width, rel=1e-9, abs=1e-9)
    assert pooled.n == x.shape[0]


def test_pooled_weighs_groups_by_their_samples() -> None:
    # groups of 1, 2 and 5 samples: the mean of all 8, and the ratio estimator's variance
    groups = [np.array([4.0]), np.array([1.0, 3.0]), np.array([0.0, 1.0, 2.0, 2.0, 0.0])]
    sums, counts = [g.sum() for g in groups], [g.size for g in groups]
    ci = pooled_mean_ci(sums, counts)
    everything = np.concatenate(groups)
    assert ci.mean == pytest.approx(everything.mean())
    residuals = [g.sum() - everything.mean() * g.size for g in groups]
    variance = 3 / 2 * sum(r * r for r in residuals) / everything.size ** 2
    assert ci.half_width == pytest.approx(stats.t.ppf(0.975, 2) * math.sqrt(variance))


def test_pooled_with_fewer_than_two_groups_has_no_interval() -> None:
    one = pooled_mean_ci([6.0, 0.0], [3, 0])  # an empty group does not count
    assert one.mean == 2.0 and math.isnan(one.half_width) and one.n == 1
    none = pooled_mean_ci([], [])
    assert math.isnan(none.mean) and none.n == 0


def test_paired_test_is_scipys_on_the_differences() -> None:
    a, b = [-360.0, -340.0, -371.0, -355.0, -349.0], [-352.0, -338.0, -360.0, -350.0, -341.0]
    diff, p = paired_test(a, b)
    d = np.subtract(a, b)
    assert diff.mean == pytest.approx(d.mean()) and diff.n == 5
    assert diff.half_width == pytest.approx(stats.t.ppf(0.975, 4) * stats.sem(d))
    assert p == pytest.approx(stats.ttest_rel(a, b).pvalue)
    assert p < stats.ttest_ind(a, b, equal_var=False).pvalue  # pairing takes out the seeds'
    assert paired_test([1.0, 2.0], [0.0, 1.0])[1] == 0.0  # the same difference every time
    assert math.isnan(paired_test([1.0], [0.0])[1])
