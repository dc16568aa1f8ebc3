"""What every estimator shares: the protocol, the broad prior, truth and the raw estimator.

Split out of the package's ``__init__`` so that the filter modules can import these without
importing each other; `robopursuit.estimation` re-exports every name.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from robopursuit.estimation.belief import Beliefs
from robopursuit.sensors import Measurements, OwnState
from robopursuit.world import World

#: Variance floor (m², rad²) added to measurement variances so a world with a noise-free
#: sensor still gives invertible innovation covariances.
VARIANCE_FLOOR = 1e-12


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


@runtime_checkable
class ReportsInnovations(Protocol):
    """An estimator that can say how surprising its last measurements were (for NIS)."""

    def innovation_nis(self) -> np.ndarray:
        """(N, N) normalized innovation squared yᵀS⁻¹y of the last update (2 dof: range
        and bearing), NaN for pairs that were not updated with a measurement."""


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
    """Everyone knows everyone's true state exactly (the `truth` estimator; never stale)."""
    n = positions_m.shape[0]
    mean = np.empty((n, n, 2))
    mean[:] = positions_m
    vel = np.empty((n, n, 2))
    vel[:] = velocities_mps
    cov = np.zeros((n, n, 2, 2))
    cov[..., 0, 0] = cov[..., 1, 1] = 1e-12
    return Beliefs(mean, vel, cov, age_s=np.zeros((n, n)))


def polar_to_cartesian(own_m: np.ndarray, range_m: np.ndarray, bearing_rad: np.ndarray,
                       range_var_m2: np.ndarray, bearing_var_rad2: np.ndarray | float
                       ) -> tuple[np.ndarray, np.ndarray]:
    """A range/bearing Gaussian seen from `own_m`, as a Cartesian Gaussian (linearized).

    Args:
        own_m: (..., 2) observer positions.
        range_m, bearing_rad: (...) polar means.
        range_var_m2, bearing_var_rad2: (...) polar variances (independent).

    Returns:
        (mean (..., 2), cov (..., 2, 2)): mean = own + r·u(θ), cov = J diag(σ_r², σ_θ²) Jᵀ
        with J = [u(θ), r·u⊥(θ)].
    """
    c, s = np.cos(bearing_rad), np.sin(bearing_rad)
    mean = np.stack([own_m[..., 0] + range_m * c, own_m[..., 1] + range_m * s], axis=-1)
    lateral = np.asarray(bearing_var_rad2) * range_m * range_m  # variance across the ray
    cov = np.empty((*np.broadcast_shapes(np.shape(range_m), np.shape(range_var_m2)), 2, 2))
    cov[..., 0, 0] = range_var_m2 * c * c + lateral * s * s
    cov[..., 1, 1] = range_var_m2 * s * s + lateral * c * c
    cov[..., 0, 1] = cov[..., 1, 0] = (range_var_m2 - lateral) * c * s
    return mean, cov


class RawEstimator:
    """Believe the last measurement, converted to a position (the no-filter ablation).

    The covariance is the measurement's, pushed through the polar-to-Cartesian Jacobian;
    it is kept unchanged while the target is not seen. Before the first sighting the
    belief is the broad prior. Having no prediction, it has no innovation (NIS is NaN).
    """

    name = "raw"

    def __init__(self, world: World) -> None:
        self.world = world
        self._beliefs: Beliefs | None = None
        n = world.n_robots
        self._nis = np.full((n, n), np.nan)

    def reset(self, own: OwnState) -> None:
        self._beliefs = initial_beliefs(self.world, own)

    def predict(self, own: OwnState, dt_s: float) -> None:
        del own, dt_s  # the raw belief does not move between measurements

    def update(self, own: OwnState, measurements: Measurements) -> None:
        b = self._beliefs
        assert b is not None, "reset() first"
        seen = measurements.seen
        r = np.where(seen, measurements.range_m, 0.0)
        th = np.where(seen, measurements.bearing_rad, 0.0)
        var_r = np.where(seen, measurements.range_sigma_m, 0.0) ** 2 + VARIANCE_FLOOR
        var_b = measurements.bearing_sigma_rad ** 2 + VARIANCE_FLOOR
        fix, cov = polar_to_cartesian(own.position_m[:, None, :], r, th, var_r, var_b)
        cov += np.eye(2) * 1e-9  # keep it positive-definite at zero range
        mean = np.where(seen[..., None], fix, b.mean_m)
        cov = np.where(seen[..., None, None], cov, b.cov_m2)
        self._beliefs = Beliefs(mean, b.velocity_mps, cov).with_self(own)

    def beliefs(self) -> Beliefs:
        assert self._beliefs is not None, "reset() first"
        return self._beliefs

    def innovation_nis(self) -> np.ndarray:
        return self._nis


__all__ = [
    "VARIANCE_FLOOR",
    "Estimator",
    "RawEstimator",
    "ReportsInnovations",
    "initial_beliefs",
    "polar_to_cartesian",
    "truth_beliefs",
]
