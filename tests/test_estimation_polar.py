"""The paper's polar Gaussian program: closed forms of its prediction and update."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robopursuit.estimation import PolarEstimator
from robopursuit.estimation.polar import polar_predict, polar_update
from robopursuit.sensors import Measurements, OwnState


def _product_moments(mu: float, var: float, z: float, var_z: float) -> tuple[float, float]:
    """Mean and variance of N(x; mu, var)·N(z; x, var_z), by brute-force integration."""
    sd = math.sqrt(min(var, var_z))
    x = np.linspace(mu - 40 * sd - abs(z - mu), mu + 40 * sd + abs(z - mu), 400_001)
    w = np.exp(-0.5 * (x - mu) ** 2 / var - 0.5 * (z - x) ** 2 / var_z)
    w /= w.sum()
    m = float((w * x).sum())
    return m, float((w * (x - m) ** 2).sum())


@pytest.mark.parametrize(("mu", "var", "z", "var_z"),
                         [(5.0, 0.4, 5.6, 0.09), (2.0, 1e-3, 1.0, 0.5), (0.3, 2.0, 0.31, 2.0)])
def test_update_is_the_gaussian_product(mu: float, var: float, z: float, var_z: float) -> None:
    m, v, y, s = polar_update(np.array(mu), np.array(var), np.array(z), np.array(var_z))
    m_ref, v_ref = _product_moments(mu, var, z, var_z)
    assert float(m) == pytest.approx(m_ref, rel=1e-6, abs=1e-9)
    assert float(v) == pytest.approx(v_ref, rel=1e-4)
    assert float(y) == pytest.approx(z - mu) and float(s) == pytest.approx(var + var_z)


def test_direction_update_wraps_the_innovation_and_the_result() -> None:
    mu, z = 3.05, -3.05  # 0.183 rad apart across the ±π cut
    m, v, y, _ = polar_update(np.array(mu), np.array(0.01), np.array(z), np.array(0.01),
                              angle=True)
    assert float(y) == pytest.approx(2 * math.pi - 6.1)
    m_ref, v_ref = _product_moments(mu, 0.01, z + 2 * math.pi, 0.01)
    expected = (m_ref + math.pi) % (2 * math.pi) - math.pi
    assert float(m) == pytest.approx(expected, abs=1e-9) or float(m) == pytest.approx(
        expected + 2 * math.pi, abs=1e-9)
    assert -math.pi < float(m) <= math.pi
    assert float(v) == pytest.approx(v_ref, rel=1e-4)


def test_prediction_moves_the_belief_with_the_observer_and_adds_the_process_sigma() -> None:
    d, th = np.array(4.0), np.array(0.3)
    var_d, var_th = np.array(0.04), np.array(0.0025)
    # No motion: the mean is unchanged and each variance grows by the process σ².
    d2, vd2, th2, vth2 = polar_predict(d, var_d, th, var_th, np.zeros(2), 0.12)
    assert float(d2) == pytest.approx(4.0) and float(th2) == pytest.approx(0.3)
    assert float(vd2) == pytest.approx(0.04 + 0.12 ** 2)
    assert float(vth2) == pytest.approx(0.0025 + (0.12 / 4.0) ** 2)
    # Moving straight at the target: 1 m closer, same direction (eq. 17–18).
    toward = -np.array([math.cos(0.3), math.sin(0.3)])
    d3, _, th3, _ = polar_predict(d, var_d, th, var_th, toward, 0.0)
    assert float(d3) == pytest.approx(3.0) and float(th3) == pytest.approx(0.3)


def test_a_still_target_stays_put_while_the_observer_drives_around(small) -> None:
    n = small.n_robots
    est = PolarEstimator(small)
    target = np.array([6.5, 3.5])
    pos = np.array([[1.5, 1.5], target, [10.5, 5.5]])[:n]
    own = OwnState(pos.copy(), np.zeros((n, 2)))
    est.reset(own)
    delta = target - pos[0]
    r = float(np.hypot(*delta))
    rng = np.full((n, n), np.nan)
    brg = np.full((n, n), np.nan)
    sig = np.full((n, n), np.nan)
    status = np.full((n, n), 4, np.int8)
    np.fill_diagonal(status, 1)
    rng[0, 1], brg[0, 1], sig[0, 1], status[0, 1] = r, math.atan2(delta[1], delta[0]), 0.2, 0
    est.update(own, Measurements(rng, brg, sig, 0.05, status))
    before = est.beliefs().mean_m[0, 1].copy()
    unseen = Measurements(np.full((n, n), np.nan), np.full((n, n), np.nan),
                          np.full((n, n), np.nan), 0.05, np.where(np.eye(n, dtype=bool), 1, 4)
                          .astype(np.int8))
    for k in range(40):  # the observer drives a loop around the target
        a = 2 * math.pi * (k + 1) / 40
        pos = pos.copy()
        pos[0] = target + r * np.array([math.cos(a + math.pi), math.sin(a + math.pi)])
        own = OwnState(pos, np.zeros((n, 2)))
        est.predict(own, 0.1)
        est.update(own, unseen)
        np.testing.assert_allclose(est.beliefs().mean_m[0, 1], before, atol=1e-9)
        assert -math.pi < est.mu_th[0, 1] <= math.pi
    assert est.beliefs().cov_m2[0, 1].trace() > 0.04
