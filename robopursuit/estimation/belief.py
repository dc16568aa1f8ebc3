"""Beliefs: what estimators produce and everything downstream reads.

`Beliefs` is the batch (observer on axis 0, target on axis 1); `Belief` is one pair's
view with the probability queries that features are built from. Gaussian beliefs answer
probabilities with a fixed set of standard-normal samples (deterministic, no episode
randomness consumed); grid beliefs answer them exactly by summing cell masses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robopursuit.sensors import OwnState

#: Fixed standard-normal draws for Monte-Carlo probabilities of Gaussian beliefs. A fixed,
#: antithetic set makes every query deterministic and unbiased for symmetric predicates.
_N_SAMPLES = 256
_HALF = np.random.default_rng(20240613).standard_normal((_N_SAMPLES // 2, 2))
STANDARD_SAMPLES = np.concatenate([_HALF, -_HALF])


@dataclass(frozen=True, eq=False)
class Beliefs:
    """Every observer's belief about every target.

    Attributes:
        mean_m: (N, N, 2) believed position of target j by observer i.
        velocity_mps: (N, N, 2) believed velocity.
        cov_m2: (N, N, 2, 2) position covariance (symmetric positive-definite).
        cell_mass: (N, N, ny, nx) grid belief, or None for Gaussian estimators.
        cell_m: cell edge of `cell_mass`.
    """

    mean_m: np.ndarray
    velocity_mps: np.ndarray
    cov_m2: np.ndarray
    cell_mass: np.ndarray | None = None
    cell_m: float = 1.0

    @property
    def n(self) -> int:
        """Number of robots."""
        return self.mean_m.shape[0]

    def with_self(self, own: OwnState) -> Beliefs:
        """A copy in which each robot's belief of itself is its own state."""
        idx = np.arange(self.n)
        mean, vel, cov = self.mean_m.copy(), self.velocity_mps.copy(), self.cov_m2.copy()
        mean[idx, idx] = own.position_m
        vel[idx, idx] = own.velocity_mps
        cov[idx, idx] = np.eye(2) * 1e-12
        return Beliefs(mean, vel, cov, self.cell_mass, self.cell_m)

    def of(self, observer: int, target: int) -> Belief:
        """One observer's belief about one target."""
        mass = None if self.cell_mass is None else self.cell_mass[observer, target]
        return Belief(self.mean_m[observer, target], self.velocity_mps[observer, target],
                      self.cov_m2[observer, target], mass, self.cell_m)

    def samples(self, observer: int) -> np.ndarray:
        """(N, S, 2) deterministic samples of every target's position, for one observer."""
        chol = _safe_cholesky(self.cov_m2[observer])  # (N, 2, 2)
        return self.mean_m[observer][:, None, :] + STANDARD_SAMPLES @ np.swapaxes(chol, -1, -2)


@dataclass(frozen=True, eq=False)
class Belief:
    """One target as one observer believes it to be."""

    mean_m: np.ndarray
    velocity_mps: np.ndarray
    cov_m2: np.ndarray
    cell_mass: np.ndarray | None = None
    cell_m: float = 1.0

    def samples(self) -> np.ndarray:
        """(S, 2) deterministic position samples (cell centres weighted for grid beliefs
        are not samples; use `prob_*` for those)."""
        chol = _safe_cholesky(self.cov_m2[None])[0]
        return self.mean_m + STANDARD_SAMPLES @ chol.T

    def prob_within(self, point_m: np.ndarray, radius_m: float) -> float:
        """P(‖target − point‖ < radius)."""
        if self.cell_mass is not None:
            ny, nx = self.cell_mass.shape
            iy, ix = np.mgrid[0:ny, 0:nx]
            cx, cy = (ix + 0.5) * self.cell_m, (iy + 0.5) * self.cell_m
            inside = np.hypot(cx - point_m[0], cy - point_m[1]) < radius_m
            return float(self.cell_mass[inside].sum())
        s = self.samples()
        return float(np.mean(np.hypot(s[:, 0] - point_m[0], s[:, 1] - point_m[1]) < radius_m))

    def prob_nearer(self, a_m: np.ndarray, b_m: np.ndarray) -> float:
        """P(target is nearer to point a than to point b)."""
        s = self.samples() if self.cell_mass is None else None
        if s is None:
            ny, nx = self.cell_mass.shape  # type: ignore[union-attr]
            iy, ix = np.mgrid[0:ny, 0:nx]
            c = np.stack([(ix + 0.5) * self.cell_m, (iy + 0.5) * self.cell_m], axis=-1)
            nearer = np.linalg.norm(c - a_m, axis=-1) < np.linalg.norm(c - b_m, axis=-1)
            return float(self.cell_mass[nearer].sum())  # type: ignore[index]
        return float(np.mean(np.linalg.norm(s - a_m, axis=1) < np.linalg.norm(s - b_m, axis=1)))


def _safe_cholesky(cov: np.ndarray) -> np.ndarray:
    """Lower Cholesky factors of (K, 2, 2) covariances, jittered when near singular."""
    sym = 0.5 * (cov + np.swapaxes(cov, -1, -2)) + np.eye(2) * 1e-12
    a = np.maximum(sym[..., 0, 0], 1e-12)
    l11 = np.sqrt(a)
    l21 = sym[..., 1, 0] / l11
    l22 = np.sqrt(np.maximum(sym[..., 1, 1] - l21 * l21, 1e-12))
    out = np.zeros_like(sym)
    out[..., 0, 0], out[..., 1, 0], out[..., 1, 1] = l11, l21, l22
    return out
