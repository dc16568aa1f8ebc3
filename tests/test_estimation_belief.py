"""Belief probability queries: exact forms, references and Monte Carlo."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate, stats
from scipy.special import ndtr

from robopursuit.estimation import Beliefs
from robopursuit.estimation.belief import STANDARD_SAMPLES
from robopursuit.estimation.probability import (
    gaussian_cell_masses,
    gaussian_prob_nearer,
    gaussian_prob_within,
)
from robopursuit.sensors import OwnState


def _rotated(l1: float, l2: float, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    r = np.array([[c, -s], [s, c]])
    return r @ np.diag([l1, l2]) @ r.T


@pytest.mark.parametrize("sigma", [1e-6, 1e-3, 0.1, 1.0, 30.0])
def test_prob_within_matches_noncentral_chi2_for_isotropic_gaussians(sigma: float) -> None:
    dist = np.array([0.0, 0.01, 0.5, 1.0, 3.0, 10.0])
    radius = np.array([0.01, 0.3, 1.0, 2.0, 5.0, 20.0])
    d, r = np.meshgrid(dist, radius)
    mean = np.stack([d.ravel(), np.zeros(d.size)], axis=1)
    p = gaussian_prob_within(mean, np.eye(2) * sigma ** 2, np.zeros(2), r.ravel())
    lam = (d.ravel() / sigma) ** 2
    x = (r.ravel() / sigma) ** 2
    with np.errstate(all="ignore"):
        exact = np.where(lam > 0, stats.ncx2.cdf(x, 2, np.maximum(lam, 1e-300)),
                         stats.chi2.cdf(x, 2))
    ok = np.isfinite(exact)  # scipy's ncx2 gives NaN for some extreme (λ, x) ≥ 1e12
    assert ok.mean() > 0.9
    np.testing.assert_allclose(p[ok], exact[ok], atol=1e-9)
    assert np.isfinite(p).all()


def test_prob_within_matches_adaptive_quadrature_for_elongated_gaussians() -> None:
    rng = np.random.default_rng(2)
    for _ in range(25):
        cov = _rotated(10 ** rng.uniform(-6, 1), 10 ** rng.uniform(-6, 1), rng.uniform(0, np.pi))
        mean, r = rng.normal(0, 2, 2), rng.uniform(0.05, 4)
        vx, cxy = cov[0, 0], cov[0, 1]
        sy = np.sqrt(max(cov[1, 1] - cxy * cxy / vx, 1e-30))

        def f(x: float, mean=mean, r=r, vx=vx, cxy=cxy, sy=sy) -> float:
            h = np.sqrt(max(r * r - x * x, 0.0))
            mu = mean[1] + cxy / vx * (x - mean[0])
            return float(np.exp(-0.5 * (x - mean[0]) ** 2 / vx) / np.sqrt(2 * np.pi * vx)
                         * (ndtr((h - mu) / sy) - ndtr((-h - mu) / sy)))

        pts = [mean[0]] if abs(mean[0]) < r else None
        ref, _ = integrate.quad(f, -r, r, points=pts, limit=500, epsabs=1e-13, epsrel=1e-12)
        assert gaussian_prob_within(mean, cov, np.zeros(2), r) == pytest.approx(ref, abs=1e-9)


def _draw(rng: np.random.Generator, mean: np.ndarray, cov: np.ndarray, n: int) -> np.ndarray:
    return mean + rng.standard_normal((n, 2)) @ np.linalg.cholesky(cov).T


def test_prob_within_agrees_with_a_large_monte_carlo() -> None:
    rng = np.random.default_rng(1)
    n = 400_000
    for _ in range(6):
        cov = _rotated(rng.uniform(0.01, 2), rng.uniform(0.01, 2), rng.uniform(0, np.pi))
        mean, centre, r = rng.normal(0, 1, 2), rng.normal(0, 1, 2), rng.uniform(0.3, 3)
        x = _draw(rng, mean, cov, n)
        mc = np.mean(np.hypot(*(x - centre).T) < r)
        se = np.sqrt(max(mc * (1 - mc), 1e-6) / n)
        assert abs(gaussian_prob_within(mean, cov, centre, r) - mc) < 5 * se


def test_prob_nearer_is_the_exact_half_plane_probability() -> None:
    rng = np.random.default_rng(3)
    cov = _rotated(0.5, 0.05, 0.7)
    mean = np.array([1.0, 2.0])
    a, b = np.array([0.0, 0.0]), np.array([3.0, 1.0])
    x = _draw(rng, mean, cov, 400_000)
    mc = np.mean(np.linalg.norm(x - a, axis=1) < np.linalg.norm(x - b, axis=1))
    assert gaussian_prob_nearer(mean, cov, a, b) == pytest.approx(mc, abs=4e-3)
    assert gaussian_prob_nearer(mean, cov, a, a) == 0.0


def test_cell_masses_sum_to_the_box_probability_and_match_monte_carlo() -> None:
    rng = np.random.default_rng(4)
    cov = _rotated(0.8, 0.1, 0.4)
    mean = np.array([3.2, 2.1])
    xe, ye = np.arange(0, 7.0), np.arange(0, 5.0)
    m = gaussian_cell_masses(mean[None], cov[None], xe, ye)[0]
    x = _draw(rng, mean, cov, 400_000)
    hist, _, _ = np.histogram2d(x[:, 1], x[:, 0], bins=[ye, xe])
    np.testing.assert_allclose(m, hist / len(x), atol=4e-3)
    narrow = gaussian_cell_masses(np.array([[2.5, 1.5]]), np.eye(2)[None] * 1e-8, xe, ye)[0]
    assert narrow[1, 2] == pytest.approx(1.0, abs=1e-9)


def _grid_beliefs(mass: np.ndarray, cell_m: float) -> Beliefs:
    n = mass.shape[0]
    return Beliefs(np.zeros((n, n, 2)), np.zeros((n, n, 2)), np.tile(np.eye(2), (n, n, 1, 1)),
                   mass, cell_m)


def test_grid_queries_sum_cell_masses() -> None:
    mass = np.zeros((2, 2, 4, 5))
    mass[0, 1, 2, 3] = 0.75  # cell centre (3.5, 2.5) with cell_m = 1
    mass[0, 1, 0, 0] = 0.25  # (0.5, 0.5)
    b = _grid_beliefs(mass, 1.0)
    mask = np.zeros((4, 5), bool)
    mask[2, 3] = True
    assert b.prob_in_cells(0, mask)[1] == pytest.approx(0.75)
    assert b.prob_within(0, np.array([3.5, 2.5]), 0.1)[1] == pytest.approx(0.75 / 9)
    assert b.prob_within(0, np.array([3.5, 2.5]), 1.0)[1] == pytest.approx(0.75)
    assert b.prob_nearer(0, np.array([0.0, 0.0]), np.array([5.0, 4.0]))[1] == pytest.approx(0.25)
    s = b.samples(0, 128)[1]
    assert np.mean((s[:, 0] > 3) & (s[:, 0] < 4) & (s[:, 1] > 2) & (s[:, 1] < 3)) == 0.75


def test_gaussian_beliefs_batch_and_single_views_agree() -> None:
    n = 3
    rng = np.random.default_rng(5)
    mean = rng.uniform(0, 5, (n, n, 2))
    cov = np.stack([[_rotated(*rng.uniform(0.01, 1, 2), rng.uniform(0, 3)) for _ in range(n)]
                    for _ in range(n)])
    b = Beliefs(mean, np.zeros((n, n, 2)), cov)
    point = np.array([2.0, 2.0])
    batch = b.prob_within(1, point, 1.5)
    single = [b.of(1, j).prob_within(point, 1.5) for j in range(n)]
    np.testing.assert_allclose(batch, single)
    mask = np.zeros((6, 6), bool)
    mask[1:4, 2:5] = True
    np.testing.assert_allclose(b.prob_in_cells(1, mask),
                               [b.of(1, j).prob_in_cells(mask) for j in range(n)])
    a_pt, b_pt = np.array([0.0, 1.0]), np.array([4.0, 3.0])
    np.testing.assert_allclose(b.prob_nearer(1, a_pt, b_pt),
                               [b.of(1, j).prob_nearer(a_pt, b_pt) for j in range(n)])
    per_target = b.prob_within(1, mean[1], np.full(n, 1e3))
    np.testing.assert_allclose(per_target, 1.0)


def test_samples_are_deterministic_antithetic_and_have_the_belief_moments() -> None:
    assert np.allclose(STANDARD_SAMPLES[:128], -STANDARD_SAMPLES[128:])
    cov = _rotated(0.5, 0.1, 0.3)
    b = Beliefs(np.full((1, 1, 2), 2.0), np.zeros((1, 1, 2)), cov[None, None])
    s1, s2 = b.samples(0), b.samples(0)
    np.testing.assert_array_equal(s1, s2)
    np.testing.assert_allclose(s1[0].mean(axis=0), [2.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(np.cov(s1[0].T), cov, rtol=0.25)
    few = b.samples(0, 64)[0]
    np.testing.assert_allclose(few.mean(axis=0), [2.0, 2.0], atol=1e-12)  # still antithetic
    assert b.samples(0, 1001).shape == (1, 1001, 2)
    drawn = b.samples(0, 1000, np.random.default_rng(0))
    assert drawn.shape == (1, 1000, 2)


def test_point_estimate_is_the_mean_of_a_gaussian_and_the_mode_of_a_grid_belief() -> None:
    """A bimodal grid belief: its mean lies between the modes, where the target is not;
    `point_m` is the centre of the heavier mode. A robot's point of itself is its own
    position."""
    n, ny, nx, cell = 2, 4, 6, 0.5
    mean = np.array([[[0.3, 0.4], [1.0, 1.0]], [[0.0, 0.0], [2.9, 1.6]]])
    gaussian = Beliefs(mean, np.zeros((n, n, 2)), np.tile(np.eye(2), (n, n, 1, 1)))
    assert gaussian.point_m is gaussian.mean_m
    mass = np.zeros((n, n, ny, nx))
    mass[0, 1, 0, 0], mass[0, 1, 3, 5] = 0.45, 0.55  # cells (ix 0, iy 0) and (ix 5, iy 3)
    mass[1, 0, 2, 1] = 1.0
    grid = Beliefs(mean, np.zeros((n, n, 2)), np.tile(np.eye(2), (n, n, 1, 1)), mass, cell)
    np.testing.assert_array_equal(grid.point_m[0, 1], [5.5 * cell, 3.5 * cell])
    np.testing.assert_array_equal(grid.point_m[1, 0], [1.5 * cell, 2.5 * cell])
    np.testing.assert_array_equal(grid.point_m[[0, 1], [0, 1]], mean[[0, 1], [0, 1]])


def test_age_counts_time_since_the_last_measurement_and_a_respawn_forgets() -> None:
    from robopursuit.simulation import advance_age

    never = np.full((3, 3), np.inf)
    np.fill_diagonal(never, 0.0)
    seen = np.zeros((3, 3), bool)
    seen[0, 1] = seen[2, 1] = True
    age = advance_age(never, 0.0, seen, ())  # reset: only what is measured is known
    assert age[0, 1] == 0.0 and age[0, 2] == np.inf and (np.diag(age) == 0).all()
    later = age
    for _ in range(3):
        later = advance_age(later, 0.1, np.zeros((3, 3), bool), ())
    assert later[0, 1] == pytest.approx(0.3) and later[1, 0] == np.inf
    assert age[0, 1] == 0.0  # a new array: earlier beliefs keep their age
    assert (np.diag(later) == 0).all()
    seen_again = np.zeros((3, 3), bool)
    seen_again[2, 1] = True
    respawned = advance_age(later, 0.1, seen_again, (1,))
    # Target 1 respawned: observer 0's old measurement no longer describes it; observer 2
    # measured it where it reappeared.
    assert respawned[0, 1] == np.inf and respawned[2, 1] == 0.0 and respawned[1, 1] == 0.0


def test_every_estimator_carries_the_age_of_its_measurements(small) -> None:
    from robopursuit.simulation import Simulation

    dt = small.physics.control_dt_s
    diag = np.eye(small.n_robots, dtype=bool)
    respawns = 0
    for name in ("raw", "polar", "ukf", "grid", "truth"):
        sim = Simulation(small, seed=8, estimator=name)
        rec = sim.reset(8)
        if name == "truth":
            assert (rec.beliefs.age_s == 0).all()  # the truth is never stale
            continue
        seen = rec.measurements.seen
        assert (rec.beliefs.age_s[seen | diag] == 0).all()
        assert (rec.beliefs.age_s[~seen & ~diag] == np.inf).all()
        for _ in range(80):  # with ukf beliefs, pursuer 0 is eaten at step 60
            before = rec.beliefs.age_s
            rec = sim.step()
            age, seen = rec.beliefs.age_s, rec.measurements.seen
            assert (age[seen | diag] == 0).all(), name
            gone = np.zeros_like(seen)
            gone[:, list(rec.game.events.pursuers_eaten)] = True
            respawns += gone.any()
            assert (age[gone & ~seen & ~diag] == np.inf).all(), name
            kept = ~seen & ~diag & ~gone
            np.testing.assert_allclose(age[kept], before[kept] + dt, err_msg=name)
    assert respawns  # the respawn rule was exercised


def test_beliefs_built_without_an_age_are_fresh() -> None:
    b = Beliefs(np.zeros((2, 2, 2)), np.zeros((2, 2, 2)), np.tile(np.eye(2), (2, 2, 1, 1)))
    assert b.age_s is None and b.age_of(0, 1) == 0.0
    aged = b.with_age(np.array([[0.0, 4.0], [np.inf, 0.0]]))
    assert aged.age_of(0, 1) == 4.0 and aged.age_of(1, 0) == np.inf
    own = OwnState(np.ones((2, 2)), np.zeros((2, 2)))
    assert aged.with_self(own).age_of(0, 1) == 4.0


def _grid_and_particle_batch() -> list[Beliefs]:
    rng = np.random.default_rng(3)
    n = 3
    mean = rng.random((n, n, 2)) * 4
    cov = np.tile(np.eye(2) * 0.3, (n, n, 1, 1))
    vel = rng.standard_normal((n, n, 2))
    mass = rng.random((n, n, 4, 5))
    mass /= mass.sum(axis=(-2, -1), keepdims=True)
    parts = rng.random((n, n, 16, 2)) * 4
    weights = rng.random((n, n, 16))
    weights /= weights.sum(axis=-1, keepdims=True)
    age = rng.random((n, n))
    return [Beliefs(mean, vel, cov, age_s=age),
            Beliefs(mean, vel, cov, cell_mass=mass, cell_m=1.0, age_s=age),
            Beliefs(mean, vel, cov, particles_m=parts, particle_weights=weights, age_s=age)]


@pytest.mark.parametrize("kind", ["gaussian", "grid", "particle"])
def test_rows_and_pairs_are_views_of_the_batch_with_its_fields(kind: str) -> None:
    from dataclasses import fields

    from robopursuit.estimation.belief import VIEW_FIELDS, Belief, BeliefRow

    batch = _grid_and_particle_batch()[["gaussian", "grid", "particle"].index(kind)]
    # The fields are declared once, by the batch: the views take theirs from it.
    assert tuple("point_m" if f.name == "points_m" else f.name
                                for f in fields(Beliefs)) == VIEW_FIELDS
    assert BeliefRow._fields == ("observer", *VIEW_FIELDS) and Belief._fields == VIEW_FIELDS
    point = np.asarray(batch.point_m)
    for i in range(batch.n):
        row = batch.row(i)
        assert isinstance(row, BeliefRow) and row.observer == i
        for name in VIEW_FIELDS:
            whole = point if name == "point_m" else getattr(batch, name)
            if isinstance(whole, np.ndarray):
                assert np.shares_memory(getattr(row, name), whole)  # a view, not a copy
                np.testing.assert_array_equal(getattr(row, name), whole[i])
        for j in range(batch.n):
            pair = batch.of(i, j)
            assert isinstance(pair, Belief)
            np.testing.assert_array_equal(pair.point_m, point[i, j])
            assert pair.age_s == batch.age_s[i, j]
            # one pair against all of a row at once: equal but for the last bit
            np.testing.assert_allclose(pair.prob_within(np.ones(2), 1.5),
                                       batch.prob_within(i, np.ones(2), 1.5)[j], rtol=1e-12)
            assert row.of(j).prob_nearer(np.zeros(2), np.ones(2)) == pair.prob_nearer(
                np.zeros(2), np.ones(2))
        np.testing.assert_array_equal(row.prob_in_cells(np.ones((4, 5), bool)),
                                      batch.prob_in_cells(i, np.ones((4, 5), bool)))


def test_a_row_or_pair_built_by_hand_gets_its_point() -> None:
    from robopursuit.estimation.belief import Belief, BeliefRow

    grid = _grid_and_particle_batch()[1]
    by_hand = BeliefRow(1, grid.mean_m[1], grid.velocity_mps[1], grid.cov_m2[1],
                        cell_mass=grid.cell_mass[1])
    np.testing.assert_array_equal(by_hand.point_m[0], grid.point_m[1, 0])  # a grid's mode
    pair = Belief(grid.mean_m[0, 2], grid.velocity_mps[0, 2], grid.cov_m2[0, 2])
    np.testing.assert_array_equal(pair.point_m, grid.mean_m[0, 2])  # a Gaussian's mean
    assert pair.age_s is None and pair.cell_m == 1.0
