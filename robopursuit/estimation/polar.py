"""The ``polar`` estimator: the paper's Gaussian Bayesian program, literally (eq. 13–24).

For each (observer, target) pair the state is the distance S_d and the direction S_θ,
with independent Gaussian beliefs N(μ_d, σ_d²) and N(μ_θ, σ_θ²) (eq. 15–16).

*Prediction* (eq. 17–20). The observer moved by its own motion Δo (odometry: the change of
its own position since the last step; for noise-free odometry that is exactly the motion
its action U produced — velocity × dt would be off by up to ~0.1 m per step at a turn).
The target is assumed still (the paper's state has no target velocity). The relative
position rel = μ_d·u(μ_θ) becomes rel' = rel − Δo, and the expected distance and direction
are eq. 17 and 18 (atan2 keeps the quadrant):

    d = ‖rel'‖,   θ = atan2(rel'_y, rel'_x).

The prior variances are carried through the Jacobian of (d, θ) with respect to
(S_d, S_θ); the predicted joint is then replaced by the product of its marginals, which is
the paper's independence assumption (eq. 15). Eq. 19–20 add the process σ: a target
displacement of σ·dt per axis (``[estimation] polar_sigma_mps``, fitted by ``robopursuit
calibrate``), i.e. σ_d = σ·dt along the ray and σ_θ = σ·dt / d across it.

*Update* (eq. 21–22): the Gaussian product of each prior with its measurement likelihood,
N(z_d; S_d, σ_sd²) and N(z_θ; S_θ, σ_sθ²), with σ_sd and σ_sθ the measurement's own; the
direction's innovation is wrapped to (−π, π] and so is the posterior direction.

*Initial belief*: uniform (the paper, §5.1). The first measurement times a uniform prior
is the measurement's Gaussian, which is how a track starts; until then the belief reported
is the broad prior (`initial_beliefs`).

`Beliefs` gets the Cartesian mean o + μ_d·u(μ_θ) and the linearized covariance
J diag(σ_d², σ_θ²) Jᵀ; the velocity is zero (the model has none).
"""

from __future__ import annotations

import numpy as np

from robopursuit.estimation.base import VARIANCE_FLOOR, initial_beliefs, polar_to_cartesian
from robopursuit.estimation.belief import Beliefs
from robopursuit.estimation.params import EstimationParams
from robopursuit.geometry import wrap_angle
from robopursuit.sensors import Measurements, OwnState
from robopursuit.world import World

#: Smallest predicted distance (m) used to turn the lateral process σ into an angle.
_MIN_RANGE_M = 1e-3


def polar_predict(mu_d: np.ndarray, var_d: np.ndarray, mu_th: np.ndarray, var_th: np.ndarray,
                  motion_m: np.ndarray, sigma_m: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 17–20: predict (S_d, S_θ) after the observer moved by `motion_m`.

    Args:
        mu_d, var_d, mu_th, var_th: (...) the beliefs before.
        motion_m: (..., 2) relative motion of the target with respect to the observer
            (target displacement − observer displacement).
        sigma_m: process σ of the target's displacement per axis for this step.

    Returns:
        (mu_d, var_d, mu_th, var_th) predicted.
    """
    c, s = np.cos(mu_th), np.sin(mu_th)
    rx = mu_d * c + motion_m[..., 0]
    ry = mu_d * s + motion_m[..., 1]
    d = np.hypot(rx, ry)
    safe = np.maximum(d, _MIN_RANGE_M)
    uc, us = rx / safe, ry / safe
    # Jacobian of (d', θ') w.r.t. (d, θ): d rel'/d d = u(θ), d rel'/d θ = d·u⊥(θ).
    dd_dd = uc * c + us * s
    dd_dth = mu_d * (-uc * s + us * c)
    dth_dd = (-us * c + uc * s) / safe
    dth_dth = mu_d * (us * s + uc * c) / safe
    q_d = sigma_m * sigma_m
    q_th = q_d / (safe * safe)
    var_d2 = dd_dd ** 2 * var_d + dd_dth ** 2 * var_th + q_d
    var_th2 = dth_dd ** 2 * var_d + dth_dth ** 2 * var_th + q_th
    return d, var_d2, np.arctan2(ry, rx), var_th2


def polar_update(mu: np.ndarray, var: np.ndarray, z: np.ndarray, var_z: np.ndarray,
                 angle: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 21–22 with eq. 13: the product of N(mu, var) and the likelihood N(z; ·, var_z).

    Args:
        mu, var: (...) prior.
        z, var_z: (...) measurement and its variance.
        angle: wrap the innovation and the posterior mean to (−π, π].

    Returns:
        (mu, var, innovation, innovation variance) of the posterior.
    """
    y = z - mu
    if angle:
        y = wrap_angle(y)
    s = var + var_z
    gain = var / s
    mu2 = mu + gain * y
    if angle:
        mu2 = wrap_angle(mu2)
    return mu2, var * var_z / s, y, s


class PolarEstimator:
    """Independent distance and direction Gaussians per pair (see the module docstring).

    Args:
        world: the world (`[estimation] polar_sigma_mps`, arena for the prior).
        sigma_mps: process σ (m/s), default the world's.
    """

    name = "polar"

    def __init__(self, world: World, sigma_mps: float | None = None) -> None:
        self.world = world
        self.sigma_mps = (EstimationParams.from_world(world).polar_sigma_mps
                          if sigma_mps is None else sigma_mps)
        n = world.n_robots
        self.n = n
        self.mu_d = np.zeros((n, n))
        self.var_d = np.ones((n, n))
        self.mu_th = np.zeros((n, n))
        self.var_th = np.ones((n, n))
        self.initialized = np.zeros((n, n), dtype=bool)
        self._nis = np.full((n, n), np.nan)
        self._own: OwnState | None = None
        self._prior: Beliefs | None = None

    def reset(self, own: OwnState) -> None:
        self.initialized[:] = False
        self._nis[:] = np.nan
        self._own = own
        self._prior = initial_beliefs(self.world, own)

    def predict(self, own: OwnState, dt_s: float) -> None:
        assert self._own is not None, "reset() first"
        motion = -(own.position_m - self._own.position_m)[:, None, :]  # target still
        self.mu_d, self.var_d, self.mu_th, self.var_th = polar_predict(
            self.mu_d, self.var_d, self.mu_th, self.var_th, np.broadcast_to(motion, (
                self.n, self.n, 2)), self.sigma_mps * dt_s)
        self._own = own

    def update(self, own: OwnState, measurements: Measurements) -> None:
        self._own = own
        seen = measurements.seen
        upd = seen & self.initialized
        z_d = np.where(seen, measurements.range_m, 0.0)
        z_th = np.where(seen, measurements.bearing_rad, 0.0)
        vz_d = np.where(seen, measurements.range_sigma_m, 1.0) ** 2 + VARIANCE_FLOOR
        vz_th = measurements.bearing_sigma_rad ** 2 + VARIANCE_FLOOR
        d2, vd2, y_d, s_d = polar_update(self.mu_d, self.var_d, z_d, vz_d)
        t2, vt2, y_t, s_t = polar_update(self.mu_th, self.var_th, z_th, vz_th, angle=True)
        first = seen & ~self.initialized
        self.mu_d = np.where(upd, d2, np.where(first, z_d, self.mu_d))
        self.var_d = np.where(upd, vd2, np.where(first, vz_d, self.var_d))
        self.mu_th = np.where(upd, t2, np.where(first, z_th, self.mu_th))
        self.var_th = np.where(upd, vt2, np.where(first, vz_th, self.var_th))
        self._nis = np.where(upd, y_d * y_d / s_d + y_t * y_t / s_t, np.nan)
        self.initialized |= first

    def beliefs(self) -> Beliefs:
        own, prior = self._own, self._prior
        assert own is not None and prior is not None, "reset() first"
        mean, cov = polar_to_cartesian(own.position_m[:, None, :], self.mu_d, self.mu_th,
                                       self.var_d, self.var_th)
        cov += np.eye(2) * 1e-9  # positive-definite even at zero range
        init = self.initialized
        mean = np.where(init[..., None], mean, prior.mean_m)
        cov = np.where(init[..., None, None], cov, prior.cov_m2)
        return Beliefs(mean, np.zeros_like(mean), cov, None,
                       self.world.arena.cell_m).with_self(own)

    def innovation_nis(self) -> np.ndarray:
        return self._nis


__all__ = ["PolarEstimator", "polar_predict", "polar_update"]
