"""Proper scores of beliefs (log-likelihood, HPD coverage) against closed forms, and their
place in `robopursuit estimate`."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats

from robopursuit.cli import main
from robopursuit.estimation.belief import Beliefs
from robopursuit.estimation.scores import (
    MIXTURE_DRAWS,
    belief_scores,
    gaussian_scores,
    mixture_scores,
    within_cell_variance,
)
from robopursuit.estimator_quality import evaluate, record_episodes


def _covariances(rng: np.random.Generator, k: int) -> np.ndarray:
    a = rng.normal(size=(k, 2, 2))
    return a @ np.swapaxes(a, 1, 2) + 0.05 * np.eye(2)


def test_gaussian_log_likelihood_is_the_bivariate_normal_density() -> None:
    rng = np.random.default_rng(0)
    mean, cov = rng.normal(size=(30, 2)), _covariances(rng, 30)
    x = rng.normal(size=(30, 2)) * 2
    log_f, _ = gaussian_scores(mean, cov, x)
    expect = [stats.multivariate_normal(m, c).logpdf(p) for m, c, p in zip(mean, cov, x,
                                                                          strict=True)]
    np.testing.assert_allclose(log_f, expect, rtol=1e-12)


def test_gaussian_hpd_level_is_the_chi2_cdf_of_the_mahalanobis_distance() -> None:
    rng = np.random.default_rng(1)
    mean, cov = rng.normal(size=(40, 2)), _covariances(rng, 40)
    x = mean + rng.normal(size=(40, 2))
    _, q = gaussian_scores(mean, cov, x)
    e = x - mean
    m2 = np.einsum("ki,kij,kj->k", e, np.linalg.inv(cov), e)
    np.testing.assert_allclose(q, stats.chi2.cdf(m2, 2), rtol=1e-12)
    # The 90 % region is the ellipse m² ≤ χ²₂(0.9) = −2 ln 0.1.
    assert stats.chi2.ppf(0.9, 2) == pytest.approx(-2 * math.log(0.1))
    np.testing.assert_array_equal(q < 0.9, m2 <= -2 * math.log(0.1))


def test_a_calibrated_gaussian_covers_half_and_nine_tenths() -> None:
    rng = np.random.default_rng(2)
    k = 20000
    mean, cov = rng.normal(size=(k, 2)), _covariances(rng, k)
    chol = np.linalg.cholesky(cov)
    truth = mean + np.einsum("kij,kj->ki", chol, rng.normal(size=(k, 2)))
    _, q = gaussian_scores(mean, cov, truth)
    assert np.mean(q < 0.5) == pytest.approx(0.5, abs=0.015)
    assert np.mean(q < 0.9) == pytest.approx(0.9, abs=0.01)


def test_a_one_component_mixture_scores_as_its_gaussian() -> None:
    rng = np.random.default_rng(3)
    k, var = 200, 0.3
    centres = rng.uniform(0, 5, (k, 1, 2))
    x = centres[:, 0] + rng.normal(size=(k, 2)) * 0.8
    log_f, q = mixture_scores(centres, np.ones((k, 1)), var, x)
    g_log, g_q = gaussian_scores(centres[:, 0], np.broadcast_to(np.eye(2) * var, (k, 2, 2)), x)
    np.testing.assert_allclose(log_f, g_log, rtol=1e-12)
    # q from the fixed draws: within the Monte Carlo error of its closed form.
    assert np.abs(q - g_q).max() < 4 * math.sqrt(0.25 / MIXTURE_DRAWS) + 1 / MIXTURE_DRAWS


def test_a_mixture_density_is_the_weighted_sum_of_its_components() -> None:
    centres = np.array([[[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]]])
    w = np.array([[0.5, 0.3, 0.2]])
    x = np.array([[1.0, 0.5]])
    log_f, _ = mixture_scores(centres, w, 0.4, x)
    dens = sum(wi * stats.multivariate_normal(c, 0.4 * np.eye(2)).pdf(x[0])
               for wi, c in zip(w[0], centres[0], strict=True))
    assert log_f[0] == pytest.approx(math.log(dens), rel=1e-12)
    far, _ = mixture_scores(centres, w, 0.01, np.array([[60.0, 60.0]]))
    assert np.isfinite(far[0])  # log-sum-exp: no underflow to −inf


def test_grid_beliefs_are_scored_as_their_cells_with_the_within_cell_variance() -> None:
    mass = np.zeros((2, 2, 3, 4))
    mass[0, 1, 1, 2] = 0.75
    mass[0, 1, 2, 0] = 0.25
    mass[1, 0, 0, 0] = 1.0
    b = Beliefs(np.zeros((2, 2, 2)), np.zeros((2, 2, 2)),
                np.broadcast_to(np.eye(2), (2, 2, 2, 2)).copy(), mass, 0.5)
    truth = np.array([[0.4, 0.3], [1.3, 0.8]])
    log_f, _ = belief_scores(b, truth, np.array([[0, 1]]))
    var = within_cell_variance(0.5)
    dens = (0.75 * stats.multivariate_normal([1.25, 0.75], var * np.eye(2)).pdf(truth[1])
            + 0.25 * stats.multivariate_normal([0.25, 1.25], var * np.eye(2)).pdf(truth[1]))
    assert log_f[0] == pytest.approx(math.log(dens), rel=1e-12)


def test_estimate_reports_the_proper_scores_for_every_estimator(small, capsys) -> None:
    world = small.with_overrides(game={"time_limit_s": 10.0})
    traces = record_episodes(world, 1, seed=5)
    reports = evaluate(world, ["raw", "ukf", "grid", "particle"], traces)
    for r in reports:
        assert np.isfinite(r.mean_log_likelihood) and np.isfinite(r.point_rmse_m)
        assert 0 <= r.hpd50_coverage <= r.hpd90_coverage <= 1
    assert reports[0].point_rmse_m == reports[0].rmse_m  # raw: the point is the mean
    assert main(["estimate", "small", "--episodes", "1", "--seed", "2", "--estimator",
                 "particle", "--json"]) == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert line["estimator"] == "particle" and line["nis_mean"] is None
    for key in ("point_rmse_m", "mean_log_likelihood", "median_log_likelihood",
                "hpd50_coverage", "hpd90_coverage"):
        assert isinstance(line[key], float)
    assert line["mean_log_likelihood_ci95"] is None  # one episode: no interval
