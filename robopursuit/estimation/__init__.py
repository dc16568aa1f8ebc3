"""Stage 3 — estimation: own motion + measurements → a `Beliefs` batch (paper eq. 24).

Every robot tracks every other robot. An `Estimator` holds the tracks of all
(observer, target) pairs of a simulation and advances them together:
``predict(own, dt_s)`` then ``update(own, measurements)``; a missing measurement skips
that pair's update. ``beliefs()`` returns the filtered beliefs as arrays.

Estimators by name (`make_estimator`): ``raw`` (believe the last measurement: the
no-filter ablation) and ``truth`` (the true state: the omniscient bound) live here; the
Bayesian filters live in their own modules.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from robopursuit.estimation.belief import Belief, Beliefs
from robopursuit.sensors import Measurements, OwnState
from robopursuit.world import World


class Estimator(Protocol):
    """A bank of tracks, one per (observer, target) pair."""

    name: str

    def reset(self, own: OwnState) -> None:
        """Forget everything: back to the broad initial belief."""

    def predict(self, own: OwnState, dt_s: float) -> None:
        """Advance every track by one control step of length `dt_s`."""

    def update(self, own: OwnState, measurements: Measurements) -> None:
        """Fuse this step's measurements; pairs without one keep their prediction."""

    def beliefs(self) -> Beliefs:
        """The current beliefs of every observer about every target."""


def initial_beliefs(world: World, own: OwnState) -> Beliefs:
    """The broad prior: the arena's centre with the covariance of a uniform over it.

    The paper starts from a uniform distribution (§5.1); a Gaussian filter takes its
    first two moments. A robot's belief of itself is its own state.
    """
    n = world.n_robots
    w, h = world.arena.width_m, world.arena.height_m
    mean = np.broadcast_to(np.array([w / 2, h / 2]), (n, n, 2)).copy()
    cov = np.broadcast_to(np.diag([w * w / 12, h * h / 12]), (n, n, 2, 2)).copy()
    vel = np.zeros((n, n, 2))
    return Beliefs(mean, vel, cov).with_self(own)


def truth_beliefs(positions_m: np.ndarray, velocities_mps: np.ndarray) -> Beliefs:
    """Everyone knows everyone's true state exactly (the `truth` estimator)."""
    n = positions_m.shape[0]
    mean = np.empty((n, n, 2))
    mean[:] = positions_m
    vel = np.empty((n, n, 2))
    vel[:] = velocities_mps
    cov = np.zeros((n, n, 2, 2))
    cov[..., 0, 0] = cov[..., 1, 1] = 1e-12
    return Beliefs(mean, vel, cov)


class RawEstimator:
    """Believe the last measurement, converted to a position (the no-filter ablation).

    The covariance is the measurement's, pushed through the polar-to-Cartesian Jacobian;
    it is kept unchanged while the target is not seen.
    """

    name = "raw"

    def __init__(self, world: World) -> None:
        self.world = world
        self._beliefs: Beliefs | None = None

    def reset(self, own: OwnState) -> None:
        self._beliefs = initial_beliefs(self.world, own)

    def predict(self, own: OwnState, dt_s: float) -> None:
        del dt_s  # the raw belief does not move between measurements

    def update(self, own: OwnState, measurements: Measurements) -> None:
        b = self._beliefs
        assert b is not None, "reset() first"
        seen = measurements.seen
        r = np.where(seen, measurements.range_m, 0.0)
        th = np.where(seen, measurements.bearing_rad, 0.0)
        c, s = np.cos(th), np.sin(th)
        fix = own.position_m[:, None, :] + np.stack([r * c, r * s], axis=-1)
        sr = np.where(seen, measurements.range_sigma_m, 0.0) ** 2
        sb = (measurements.bearing_sigma_rad * r) ** 2
        cov = np.empty((*r.shape, 2, 2))
        cov[..., 0, 0] = sr * c * c + sb * s * s
        cov[..., 1, 1] = sr * s * s + sb * c * c
        cov[..., 0, 1] = cov[..., 1, 0] = (sr - sb) * c * s
        cov += np.eye(2) * 1e-9  # keep it positive-definite at zero range
        mean = np.where(seen[..., None], fix, b.mean_m)
        cov = np.where(seen[..., None, None], cov, b.cov_m2)
        self._beliefs = Beliefs(mean, b.velocity_mps, cov).with_self(own)

    def beliefs(self) -> Beliefs:
        assert self._beliefs is not None, "reset() first"
        return self._beliefs


EstimatorFactory = Callable[[World, np.random.Generator], Estimator]
ESTIMATOR_FACTORIES: dict[str, EstimatorFactory] = {
    "raw": lambda world, rng: RawEstimator(world),
}


def make_estimator(name: str, world: World, rng: np.random.Generator) -> Estimator:
    """Build a registered estimator by name (``truth`` is handled by the simulation).

    Raises:
        KeyError: for an unknown name, listing the known ones.
    """
    if name not in ESTIMATOR_FACTORIES:
        raise KeyError(f"unknown estimator {name!r}; known: "
                       f"{', '.join(sorted([*ESTIMATOR_FACTORIES, 'truth']))}")
    return ESTIMATOR_FACTORIES[name](world, rng)


__all__ = [
    "ESTIMATOR_FACTORIES",
    "Belief",
    "Beliefs",
    "Estimator",
    "RawEstimator",
    "initial_beliefs",
    "make_estimator",
    "truth_beliefs",
]
