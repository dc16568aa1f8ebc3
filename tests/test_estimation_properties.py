"""Invariants of every estimator over long random runs (hypothesis).

Robots wander the maze (`small`: occlusions everywhere) or the open arena (`open`: a range
limit) with persistent random velocities and the odd teleport (a respawn), measured by the
real sensor model with random noise levels and dropout rates. At every step: covariances
symmetric positive-definite, nothing NaN or infinite, bearings wrapped to (−π, π], grid
masses non-negative and summing to one.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robopursuit.estimation import GridEstimator, PolarEstimator, RawEstimator, UKFEstimator
from robopursuit.sensors import Measurements, OwnState, measurements_from
from robopursuit.world import World

SENSOR = st.fixed_dictionaries({
    "dropout_prob": st.floats(0.0, 0.6),
    "bearing_sigma_rad": st.floats(1e-3, 0.3),
    "range_sigma_m": st.floats(0.0, 0.5),
    "range_sigma_per_m": st.floats(0.0, 0.05),
})


def wander(world: World, steps: int, rng: np.random.Generator
           ) -> Iterator[tuple[OwnState, Measurements]]:
    """Robots wandering with persistent random velocities, bouncing off blocked cells, and
    the odd respawn at the start; each step's own states and real-sensor measurements."""
    blocked = world.arena.blocked
    ny, nx = blocked.shape
    cell = world.arena.cell_m
    start = np.array([r.start_m for r in world.robots], dtype=float)
    pos, vel = start.copy(), rng.normal(0, 1, start.shape)
    n = len(pos)
    dt = world.physics.control_dt_s
    for _ in range(steps):
        vel = 0.9 * vel + rng.normal(0, 0.8, vel.shape)
        cand = pos + vel * dt
        ix = np.clip((cand[:, 0] / cell).astype(int), 0, nx - 1)
        iy = np.clip((cand[:, 1] / cell).astype(int), 0, ny - 1)
        ok = ~blocked[iy, ix]
        pos = np.where(ok[:, None], cand, pos)
        vel = np.where(ok[:, None], vel, -vel)
        if rng.random() < 0.01:  # a respawn
            j = rng.integers(n)
            pos[j] = start[j]
        own = OwnState(pos.copy(), vel.copy())
        meas = measurements_from(pos, world.sensor, world.arena.sight_edges_m,
                                 rng.standard_normal((2, n, n)), rng.random((n, n)))
        assert np.all(np.abs(meas.bearing_rad[meas.seen]) <= math.pi)
        yield own, meas


def _run(world: World, make, steps: int, seed: int, check) -> None:
    est = make(world)
    dt = world.physics.control_dt_s
    for k, (own, meas) in enumerate(wander(world, steps, np.random.default_rng(seed))):
        if k == 0:
            est.reset(own)
        else:
            est.predict(own, dt)
        est.update(own, meas)
        b = est.beliefs()
        _check_beliefs(b)
        nis = est.innovation_nis()
        assert not np.isinf(nis).any() and (nis[np.isfinite(nis)] >= 0).all()
        assert np.isnan(nis[~meas.seen]).all()
        check(est)


def _check_beliefs(b) -> None:
    c = b.cov_m2
    assert np.isfinite(b.mean_m).all() and np.isfinite(b.velocity_mps).all()
    assert np.isfinite(c).all()
    scale = np.abs(c).max(axis=(-2, -1), keepdims=True)
    assert (np.abs(c - np.swapaxes(c, -1, -2)) <= 1e-12 * scale).all()
    det = c[..., 0, 0] * c[..., 1, 1] - c[..., 0, 1] * c[..., 1, 0]
    assert (c[..., 0, 0] > 0).all() and (det > 0).all()


def _check_ukf(est: UKFEstimator) -> None:
    x, p = est.state()
    assert np.isfinite(x).all() and np.isfinite(p).all()
    scale = np.abs(p).max(axis=(-2, -1), keepdims=True)
    assert (np.abs(p - np.swapaxes(p, -1, -2)) <= 1e-12 * scale).all()
    assert (np.linalg.eigvalsh(p) > 0).all()


def _check_polar(est: PolarEstimator) -> None:
    init = est.initialized
    th = est.mu_th[init]
    assert ((th > -math.pi) & (th <= math.pi)).all()
    assert (est.var_d[init] > 0).all() and (est.var_th[init] > 0).all()


def _check_grid(est: GridEstimator) -> None:
    assert (est.mass >= 0).all()
    np.testing.assert_allclose(est.mass.sum(axis=1), 1.0, atol=1e-12)


@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 2**31), sensor=SENSOR, which=st.sampled_from(["small", "open"]))
def test_ukf_covariances_stay_positive_definite_over_10k_steps(worlds, seed, sensor,
                                                               which) -> None:
    world = worlds[which].with_overrides(sensor=sensor)
    _run(world, lambda w: UKFEstimator(w, backend="numba"), 2500, seed, _check_ukf)


@settings(max_examples=2, deadline=None)
@given(seed=st.integers(0, 2**31), sensor=SENSOR)
def test_numpy_ukf_keeps_the_same_invariants(worlds, seed, sensor) -> None:
    world = worlds["small"].with_overrides(sensor=sensor)
    _run(world, lambda w: UKFEstimator(w, backend="numpy"), 400, seed, _check_ukf)


@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 2**31), sensor=SENSOR, which=st.sampled_from(["small", "open"]))
def test_polar_beliefs_stay_valid_and_wrapped_over_10k_steps(worlds, seed, sensor,
                                                             which) -> None:
    world = worlds[which].with_overrides(sensor=sensor)
    _run(world, PolarEstimator, 2500, seed, _check_polar)


@settings(max_examples=3, deadline=None)
@given(seed=st.integers(0, 2**31), sensor=SENSOR, which=st.sampled_from(["small", "open"]))
def test_grid_mass_stays_a_distribution(worlds, seed, sensor, which) -> None:
    world = worlds[which].with_overrides(sensor=sensor)
    _run(world, GridEstimator, 300, seed, _check_grid)


@pytest.mark.parametrize("which", ["small", "open"])
def test_raw_beliefs_stay_valid(worlds, which) -> None:
    _run(worlds[which], RawEstimator, 500, 11, lambda est: None)
