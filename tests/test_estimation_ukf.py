"""The UKF: batched implementations against the filterpy reference and closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.common import Q_discrete_white_noise

from robopursuit.estimation import initial_beliefs
from robopursuit.estimation.ukf import (
    BatchedUKF,
    FilterpyUKFBank,
    UKFEstimator,
    UKFParams,
    cv_process_noise,
    cv_transition,
    merwe_weights,
    unscented_update,
)
from robopursuit.estimator_quality import record_episodes
from robopursuit.geometry import wrap_angle
from robopursuit.sensors import Measurements, OwnState

BATCHED = ["numpy", "numba"]
DT = 0.1


def _circling_scenario(steps: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Targets circling their observers (bearings cross ±π) or wandering; 25 % missing."""
    rng = np.random.default_rng(seed)
    t = np.arange(1, steps + 1) * DT
    own = np.array([[0.0, 0.0], [5.0, 5.0], [1.0, -2.0], [0.0, 0.0], [3.0, 3.0], [-1.0, 1.0]])
    n = len(own)
    pos = np.empty((steps, n, 2))
    for k, (radius, omega) in enumerate([(3.0, 0.7), (1.5, -1.2), (6.0, 0.35)]):
        pos[:, k] = own[k] + radius * np.stack([np.cos(omega * t + 3.0), np.sin(omega * t + 3.0)],
                                               axis=1)
    walk = np.cumsum(rng.normal(0, 0.15, (steps, n - 3, 2)), axis=0)
    pos[:, 3:] = own[3:] + np.array([[-4.0, 0.1], [2.0, -3.0], [-2.5, -0.2]]) + walk
    d = np.hypot(*(pos - own).transpose(2, 0, 1))
    th = np.arctan2(pos[..., 1] - own[:, 1], pos[..., 0] - own[:, 0])
    sd = 0.15 + 0.02 * d
    zr = d + sd * rng.standard_normal(d.shape)
    zb = wrap_angle(th + 0.05 * rng.standard_normal(d.shape))
    mask = rng.random(d.shape) > 0.25
    mask[100:130, 0] = False  # a long gap on a target crossing the cut
    x0 = np.zeros((n, 4))
    x0[:, :2] = pos[0] + 0.1
    p0 = np.tile(np.diag([0.2, 0.3, 2.0, 2.0]), (n, 1, 1))
    p0[:, 0, 2] = p0[:, 2, 0] = 0.05
    return {"own": own, "pos": pos, "zr": zr, "zb": zb, "vr": sd ** 2, "mask": mask,
            "x0": x0, "p0": p0}


@pytest.mark.parametrize("backend", BATCHED)
@pytest.mark.parametrize("params", [UKFParams(2.0), UKFParams(3.0, 0.5, 2.0, 1.0, 0.8)],
                         ids=["cv", "decay-alpha0.5"])
def test_batched_ukf_matches_filterpy_over_hundreds_of_steps(backend: str,
                                                             params: UKFParams) -> None:
    sc = _circling_scenario(300)
    assert (sc["zb"][sc["mask"]] > 3.0).any() and (sc["zb"][sc["mask"]] < -3.0).any()
    n = sc["x0"].shape[0]
    ref, fast = FilterpyUKFBank(n, params), BatchedUKF(n, params, backend)
    for bank in (ref, fast):
        bank.set_state(np.ones(n, bool), sc["x0"], sc["p0"])
    worst_x = worst_p = 0.0
    for k in range(sc["zr"].shape[0]):
        nis = []
        for bank in (ref, fast):
            bank.predict(DT)
            nis.append(bank.update(sc["own"], sc["zr"][k], sc["zb"][k], sc["vr"][k], 0.05 ** 2,
                                   sc["mask"][k]).copy())
        np.testing.assert_allclose(nis[1], nis[0], rtol=1e-9, atol=1e-9)
        worst_x = max(worst_x, float(np.abs(fast.x - ref.x).max()))
        worst_p = max(worst_p, float(np.abs(fast.P - ref.P).max()))
    assert worst_x <= 1e-9 and worst_p <= 1e-9
    err = np.hypot(*(fast.x[:, :2] - sc["pos"][-1]).T)
    assert err.max() < 1.5  # and the filters track (circling targets included)


@pytest.mark.parametrize("backend", BATCHED)
def test_robust_square_root_path_matches_filterpy(backend: str) -> None:
    """A rank-deficient P makes Cholesky fail: both take the clipped eigen route."""
    params = UKFParams(0.0)  # no process noise: P stays singular into the update
    n = 3
    x0 = np.array([[3.0, 0.0, 1.0, 0.0], [0.0, -2.0, 0.0, 0.5], [-4.0, -0.1, 0.0, 0.0]])
    p0 = np.zeros((n, 4, 4))
    p0[:, :2, :2] = [[0.2, 0.2], [0.2, 0.2]]  # rank 1, velocity exactly known
    banks = [FilterpyUKFBank(n, params), BatchedUKF(n, params, backend)]
    for bank in banks:
        bank.set_state(np.ones(n, bool), x0, p0)
        bank.predict(DT)
        bank.update(np.zeros((n, 2)), np.array([3.1, 2.0, 4.0]), np.array([0.01, -1.6, -3.1]),
                    np.full(n, 0.04), 0.05 ** 2, np.ones(n, bool))
    np.testing.assert_allclose(banks[1].x, banks[0].x, atol=1e-9)
    np.testing.assert_allclose(banks[1].P, banks[0].P, atol=1e-9)
    assert np.isfinite(banks[1].P).all()


def test_every_estimator_backend_agrees_on_a_recorded_game(small) -> None:
    """Track management (start, gate, forget) on top: same decisions, same numbers."""
    world = small.with_overrides(game={"time_limit_s": 25.0}, pursuers={"controller": "random"})
    trace = record_episodes(world, 1, seed=1)[0]  # 230 steps, occlusions and a respawn
    assert trace.steps > 200 and trace.respawned.any()
    ests = {b: UKFEstimator(world, backend=b) for b in ["filterpy", *BATCHED]}
    for k in range(len(trace.own)):
        for est in ests.values():
            if k == 0:
                est.reset(trace.own[0])
            else:
                est.predict(trace.own[k], trace.dt_s)
            est.update(trace.own[k], trace.measurements[k])
        x_ref, p_ref = ests["filterpy"].state()
        for b in BATCHED:
            x, p = ests[b].state()
            assert np.abs(x - x_ref).max() <= 1e-9 and np.abs(p - p_ref).max() <= 1e-9, (b, k)
            np.testing.assert_array_equal(ests[b].initialized, ests["filterpy"].initialized)
            np.testing.assert_allclose(ests[b].innovation_nis(),
                                       ests["filterpy"].innovation_nis(), rtol=1e-9,
                                       atol=1e-9)
            b_ref, b_fast = ests["filterpy"].beliefs(), ests[b].beliefs()
            np.testing.assert_allclose(b_fast.mean_m, b_ref.mean_m, atol=1e-9)
            np.testing.assert_allclose(b_fast.cov_m2, b_ref.cov_m2, atol=1e-9)
    assert ests["numpy"].initialized.sum() > 0


@pytest.mark.parametrize("params", [UKFParams(1.5), UKFParams(1.5, 0.3, 2.0, 1.0, 0.5)])
def test_on_a_linear_measurement_the_ukf_is_the_kalman_filter(params: UKFParams) -> None:
    rng = np.random.default_rng(7)
    k = 5
    x = rng.normal(0, 2, (k, 4))
    a = rng.normal(0, 1, (k, 4, 4))
    p = a @ np.swapaxes(a, 1, 2) + np.eye(4) * 0.1
    bank = BatchedUKF(k, params, "numpy")
    bank.set_state(np.ones(k, bool), x, p)
    x_kf, p_kf = x.copy(), p.copy()
    f = cv_transition(DT, params.decay(DT))
    q = cv_process_noise(DT, params.accel_sigma_mps2)
    h = np.hstack([np.eye(2), np.zeros((2, 2))])
    wm, wc, scale = merwe_weights(params)
    for _ in range(40):
        bank.predict(DT)
        x_kf = x_kf @ f.T
        p_kf = f @ p_kf @ f.T + q
        np.testing.assert_allclose(bank.x, x_kf, atol=1e-10)
        np.testing.assert_allclose(bank.P, p_kf, atol=1e-10)
        z = x_kf[:, :2] + rng.normal(0, 0.3, (k, 2))
        r = np.array([0.09, 0.04])
        x_u, p_u, nis = unscented_update(bank.x, bank.P, z, np.tile(r, (k, 1)),
                                         lambda s: s[..., :2], wm, wc, scale)
        s = h @ p_kf @ h.T + np.diag(r)
        gain = p_kf @ h.T @ np.linalg.inv(s)
        y = z - x_kf[:, :2]
        x_kf = x_kf + (gain @ y[:, :, None])[:, :, 0]
        p_kf = (np.eye(4) - gain @ h) @ p_kf
        np.testing.assert_allclose(x_u, x_kf, atol=1e-9)
        np.testing.assert_allclose(p_u, p_kf, atol=1e-9)
        np.testing.assert_allclose(nis, np.einsum("ki,kij,kj->k", y, np.linalg.inv(s), y),
                                   rtol=1e-9)
        bank.set_state(np.ones(k, bool), x_u, p_u)


def test_process_noise_is_filterpys_discrete_white_noise() -> None:
    q = cv_process_noise(0.1, 3.0)
    ref = Q_discrete_white_noise(dim=2, dt=0.1, var=9.0, block_size=2, order_by_dim=False)
    np.testing.assert_allclose(q, ref, atol=1e-15)
    assert UKFParams(1.0).decay(0.1) == 1.0
    assert UKFParams(1.0, velocity_tau_s=0.5).decay(0.1) == pytest.approx(math.exp(-0.2))


def _meas(n: int, seen: dict[tuple[int, int], tuple[float, float]]) -> Measurements:
    rng = np.full((n, n), np.nan)
    brg = np.full((n, n), np.nan)
    sig = np.full((n, n), np.nan)
    status = np.full((n, n), 4, dtype=np.int8)
    np.fill_diagonal(status, 1)
    for (i, j), (r, b) in seen.items():
        rng[i, j], brg[i, j], sig[i, j], status[i, j] = r, b, 0.15 + 0.02 * r, 0
    return Measurements(rng, brg, sig, 0.05, status)


@pytest.mark.parametrize("backend", BATCHED)
def test_tracks_start_from_their_first_measurement(small, backend: str) -> None:
    n = small.n_robots
    own = OwnState(np.array([[1.5, 1.5], [5.5, 3.5], [8.5, 1.5]])[:n], np.zeros((n, 2)))
    est = UKFEstimator(small, backend=backend)
    est.reset(own)
    est.update(own, _meas(n, {}))
    prior = initial_beliefs(small, own)
    np.testing.assert_allclose(est.beliefs().mean_m, prior.mean_m)
    np.testing.assert_allclose(est.beliefs().cov_m2, prior.cov_m2)
    est.predict(own, DT)
    est.update(own, _meas(n, {(0, 1): (4.0, 0.5)}))
    b = est.beliefs()
    np.testing.assert_allclose(b.mean_m[0, 1], own.position_m[0] + 4.0 * np.array(
        [np.cos(0.5), np.sin(0.5)]))
    # Along the ray: the range σ; across it: range × bearing σ.
    u = np.array([np.cos(0.5), np.sin(0.5)])
    assert u @ b.cov_m2[0, 1] @ u == pytest.approx((0.15 + 0.08) ** 2, rel=1e-6)
    w = np.array([-u[1], u[0]])
    assert w @ b.cov_m2[0, 1] @ w == pytest.approx((4.0 * 0.05) ** 2, rel=1e-6)
    assert est.initialized[0, 1] and not est.initialized[1, 0]
    np.testing.assert_allclose(b.mean_m[1, 0], prior.mean_m[1, 0])


@pytest.mark.parametrize("backend", BATCHED)
def test_an_implausible_innovation_restarts_the_track(small, backend: str) -> None:
    n = small.n_robots
    own = OwnState(np.array([[1.5, 1.5], [5.5, 3.5], [8.5, 1.5]])[:n], np.zeros((n, 2)))
    est = UKFEstimator(small, backend=backend)
    est.reset(own)
    for _ in range(20):  # a target standing 3 m east
        est.update(own, _meas(n, {(0, 1): (3.0, 0.0)}))
        est.predict(own, DT)
    est.update(own, _meas(n, {(0, 1): (3.0, math.pi / 2)}))  # teleported 3 m north
    assert est.innovation_nis()[0, 1] > est.gate_nis
    np.testing.assert_allclose(est.beliefs().mean_m[0, 1], own.position_m[0] + [0.0, 3.0],
                               atol=1e-9)


@pytest.mark.parametrize("backend", BATCHED)
def test_a_track_unseen_for_long_goes_back_to_the_arena_prior(small, backend: str) -> None:
    n = small.n_robots
    own = OwnState(np.array([[1.5, 1.5], [5.5, 3.5], [8.5, 1.5]])[:n], np.zeros((n, 2)))
    est = UKFEstimator(small, backend=backend)
    est.reset(own)
    est.update(own, _meas(n, {(0, 1): (3.0, 0.0)}))
    steps = 0
    while est.initialized[0, 1]:
        est.predict(own, DT)
        est.update(own, _meas(n, {}))
        steps += 1
        assert steps < 10_000
    prior = initial_beliefs(small, own)
    np.testing.assert_allclose(est.beliefs().cov_m2[0, 1], prior.cov_m2[0, 1])
    trace = np.trace(prior.cov_m2[0, 1])
    assert steps > 5 and np.isfinite(trace)
