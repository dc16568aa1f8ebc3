"""Sensing (paper eq. 21–22): the batched model against the per-pair reference, and the
statistics of its noise."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robopursuit.geometry import wrap_angle
from robopursuit.sensors import Sensor, Status, measure_pair_reference, measurements_from
from robopursuit.sight import segment_crosses_reference, segments_cross
from robopursuit.world import SensorSpec


def spec(**kw) -> SensorSpec:
    base = dict(range_sigma_m=0.1, range_sigma_per_m=0.05, bearing_sigma_rad=0.2,
                max_range_m=6.0, occlusion=True, dropout_prob=0.3,
                own_position_sigma_m=0.0, own_velocity_sigma_mps=0.0)
    base.update(kw)
    return SensorSpec(**base)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 7))
def test_batched_model_equals_the_per_pair_reference(worlds, seed: int, n: int) -> None:
    world = worlds["classic"]
    rng = np.random.default_rng(seed)
    free = world.arena.blocked == 0
    iy, ix = np.nonzero(free)
    pick = rng.choice(len(iy), n, replace=False)
    positions = np.stack([(ix[pick] + rng.random(n)) * 1.0, (iy[pick] + rng.random(n))], 1)
    noise, uniform = rng.standard_normal((2, n, n)), rng.random((n, n))
    s = spec()
    m = measurements_from(positions, s, world.arena.sight_edges_m, noise, uniform)
    for i in range(n):
        for j in range(n):
            if i == j:
                assert m.status[i, j] == Status.SELF and np.isnan(m.range_m[i, j])
                continue
            r, b, status = measure_pair_reference(
                tuple(positions[i]), tuple(positions[j]), s, world.arena.sight_edges_m,
                noise[0, i, j], noise[1, i, j], uniform[i, j])
            assert m.status[i, j] == status
            if status == Status.SEEN:
                assert m.range_m[i, j] == pytest.approx(r, abs=1e-12)
                assert m.bearing_rad[i, j] == pytest.approx(b, abs=1e-12)
            else:
                assert np.isnan(m.range_m[i, j]) and np.isnan(m.bearing_rad[i, j])
                assert np.isnan(m.range_sigma_m[i, j])


@settings(max_examples=200, deadline=None)
@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_angle_lands_in_half_open_interval(angle: float) -> None:
    w = wrap_angle(angle)
    assert -np.pi < w <= np.pi
    assert np.isclose(np.cos(w), np.cos(angle), atol=1e-6)
    assert np.isclose(np.sin(w), np.sin(angle), atol=1e-6)


def test_wrap_angle_edges() -> None:
    assert wrap_angle(np.pi) == np.pi
    assert wrap_angle(-np.pi) == np.pi
    assert wrap_angle(3 * np.pi) == pytest.approx(np.pi)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-5, 5), min_size=8, max_size=8))
def test_line_of_sight_kernel_matches_scalar_reference(c: list[float]) -> None:
    start, end = np.array([c[:2]]), np.array([c[2:4]])
    edge = tuple(c[4:])
    got = segments_cross(start, end, np.array([edge]))[0]
    assert got == segment_crosses_reference(tuple(c[:2]), tuple(c[2:4]), edge)


def test_walls_occlude_and_range_limits(worlds) -> None:
    world = worlds["classic"]
    # Both in the bottom corridor, 3 m apart, and one behind the wall row above it.
    positions = np.array([[1.5, 1.5], [4.5, 1.5], [1.5, 3.5], [1.5, 9.5]])
    n = len(positions)
    m = measurements_from(positions, spec(dropout_prob=0.0, max_range_m=7.0),
                          world.arena.sight_edges_m, np.zeros((2, n, n)), np.ones((n, n)))
    assert m.status[0, 1] == m.status[1, 0] == Status.SEEN
    assert m.range_m[0, 1] == pytest.approx(3.0)
    assert m.bearing_rad[0, 1] == pytest.approx(0.0) and m.bearing_rad[1, 0] == pytest.approx(np.pi)
    assert m.status[0, 2] == Status.SEEN  # the left column (x=1.5) is an open corridor
    assert m.status[1, 2] == Status.OCCLUDED
    assert m.status[0, 3] == Status.OUT_OF_RANGE  # 8 m away, the range is 7 m
    unblocked = measurements_from(positions, spec(dropout_prob=0.0, occlusion=False,
                                                  max_range_m=np.inf),
                                  world.arena.sight_edges_m, np.zeros((2, n, n)), np.ones((n, n)))
    assert unblocked.seen.sum() == n * (n - 1)


def test_noise_statistics_match_the_model() -> None:
    """Range σ grows with distance; bearing σ is constant; dropout has its rate."""
    s = spec(occlusion=False, max_range_m=np.inf, dropout_prob=0.2)
    sensor = Sensor(s, np.zeros((0, 4)), np.random.default_rng(1))
    positions = np.array([[0.0, 0.0], [3.0, 4.0]])  # 5 m apart, bearing atan2(4, 3)
    r, b, seen = [], [], []
    for _ in range(20000):
        m = sensor.measure(positions)
        seen.append(m.seen[0, 1])
        if m.seen[0, 1]:
            r.append(m.range_m[0, 1])
            b.append(m.bearing_rad[0, 1])
    r, b = np.array(r), np.array(b)
    assert np.mean(seen) == pytest.approx(0.8, abs=0.015)
    assert r.mean() == pytest.approx(5.0, abs=0.01)
    assert r.std() == pytest.approx(0.1 + 0.05 * 5.0, rel=0.03)
    assert np.angle(np.exp(1j * (b - np.arctan2(4, 3)))).std() == pytest.approx(0.2, rel=0.03)


def test_odometry_noise_only_when_asked() -> None:
    pos, vel = np.ones((3, 2)), np.zeros((3, 2))
    exact = Sensor(spec(), np.zeros((0, 4)), np.random.default_rng(0)).own_state(pos, vel)
    assert (exact.position_m == pos).all() and (exact.velocity_mps == vel).all()
    noisy = Sensor(spec(own_position_sigma_m=0.1), np.zeros((0, 4)),
                   np.random.default_rng(0)).own_state(pos, vel)
    assert not (noisy.position_m == pos).all()
