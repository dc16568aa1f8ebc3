"""Beliefs: what estimators produce and everything downstream reads.

`Beliefs` is the batch (observer on axis 0, target on axis 1); `Belief` is one pair's
view. Both answer the probability questions that features are built from:

* ``prob_within``: P(‖target − point‖ < r);
* ``prob_nearer``: P(target nearer to point a than to point b);
* ``prob_in_cells``: P(target in a set of grid cells);
* ``samples``: position samples;
* ``age_s``: how stale each belief is (seconds since the observer last measured the target).

The batched forms on `Beliefs` answer for every target of one observer in one call, which
is how features use them each step. Gaussian beliefs (``raw``, ``polar``, ``ukf``) answer
with deterministic numerical integration (`probability`: smooth in the inputs, absolute
error below 1e-9 for P(d < r)); grid beliefs (``grid``) answer by summing cell masses, each
cell split into 3×3 sub-cells for the disk and half-plane predicates. Nothing here draws
episode randomness unless a generator is passed to ``samples``.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np

from robopursuit.estimation.probability import (
    gaussian_cell_masses,
    gaussian_prob_nearer,
    gaussian_prob_within,
)
from robopursuit.sensors import OwnState

#: Fixed standard-normal draws for samples of Gaussian beliefs. A fixed, antithetic set
#: (128 draws, then their negatives) makes sample-based statistics deterministic and
#: unbiased for symmetric predicates.
_N_SAMPLES = 256
_HALF = np.random.default_rng(20240613).standard_normal((_N_SAMPLES // 2, 2))
STANDARD_SAMPLES = np.concatenate([_HALF, -_HALF])
#: Fixed offsets (in cells, in [-0.5, 0.5)) that spread grid samples over their cell.
_CELL_JITTER = np.random.default_rng(20240614).random((_N_SAMPLES, 2)) - 0.5
#: Sub-cell points, in cells from the centre, for the grid's disk and half-plane sums.
_SUB = (np.arange(3) + 0.5) / 3 - 0.5
_SUB_DX, _SUB_DY = (a.ravel() for a in np.meshgrid(_SUB, _SUB, indexing="xy"))


@dataclass(frozen=True, eq=False)
class Beliefs:
    """Every observer's belief about every target.

    Attributes:
        mean_m: (N, N, 2) believed position of target j by observer i.
        velocity_mps: (N, N, 2) believed velocity (zeros for estimators without one).
        cov_m2: (N, N, 2, 2) position covariance (symmetric positive-definite); for grid
            beliefs the covariance of the cell mass (plus the spread within a cell).
        cell_mass: (N, N, ny, nx) grid belief (sums to 1 over [i, j]), or None for Gaussian
            estimators.
        cell_m: cell edge of `cell_mass` (grid origin at (0, 0)).
        age_s: (N, N) seconds since observer i last measured target j; ``inf`` when it has
            not measured it since the episode started or since the target respawned (a
            respawn puts a robot somewhere no earlier measurement describes); 0 on the
            diagonal. The simulation fills it the same way whatever the estimator (see
            `Simulation`); truth beliefs are never stale (zeros). None when built without
            one (a `Beliefs` made outside a simulation): then every belief counts as fresh,
            so behaviors act on it as on a belief measured just now.
    """

    mean_m: np.ndarray
    velocity_mps: np.ndarray
    cov_m2: np.ndarray
    cell_mass: np.ndarray | None = None
    cell_m: float = 1.0
    age_s: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of robots."""
        return self.mean_m.shape[0]

    @functools.cached_property
    def point_m(self) -> np.ndarray:
        """(N, N, 2) the single point where each target is believed to be: what
        behaviors and baselines steer by.

        The mean of a Gaussian belief (its mode too). For a grid belief the centre of
        its most probable cell: a grid belief can have several modes, and the mean of
        two modes lies where the target is not (on `classic`, learned pursuers steering
        by the grid mean scored −175 over 3 seeds, by its mode −310, as well as with the
        true state). A robot's belief of itself is its own position either way.
        """
        if self.cell_mass is None:
            return self.mean_m
        n, m, _, nx = self.cell_mass.shape
        iy, ix = np.divmod(self.cell_mass.reshape(n, m, -1).argmax(axis=-1), nx)
        point = np.stack([(ix + 0.5) * self.cell_m, (iy + 0.5) * self.cell_m], axis=-1)
        own = np.arange(min(n, m))
        point[own, own] = self.mean_m[own, own]
        return point

    def with_self(self, own: OwnState) -> Beliefs:
        """A copy in which each robot's belief of itself is its own state."""
        idx = np.arange(self.n)
        mean, vel, cov = self.mean_m.copy(), self.velocity_mps.copy(), self.cov_m2.copy()
        mean[idx, idx] = own.position_m
        vel[idx, idx] = own.velocity_mps
        cov[idx, idx] = np.eye(2) * 1e-12
        return Beliefs(mean, vel, cov, self.cell_mass, self.cell_m, self.age_s)

    def age_of(self, observer: int, target: int) -> float:
        """Seconds since `observer` last measured `target` (0 when `age_s` is not kept)."""
        return 0.0 if self.age_s is None else float(self.age_s[observer, target])

    def with_age(self, age_s: np.ndarray) -> Beliefs:
        """A copy carrying `age_s` ((N, N) seconds since each pair's last measurement)."""
        return dataclasses.replace(self, age_s=age_s)

    def of(self, observer: int, target: int) -> Belief:
        """One observer's belief about one target."""
        mass = None if self.cell_mass is None else self.cell_mass[observer, target]
        return Belief(self.mean_m[observer, target], self.velocity_mps[observer, target],
                      self.cov_m2[observer, target], mass, self.cell_m)

    # -- batched queries: one observer, every target -----------------------------------

    def prob_within(self, observer: int, point_m: np.ndarray,
                    radius_m: float | np.ndarray) -> np.ndarray:
        """P(‖target − point‖ < radius) for every target of one observer.

        Args:
            observer: the observer's index.
            point_m: (2,) one point for all targets, or (N, 2) one per target.
            radius_m: a radius, or (N,) one per target.

        Returns:
            (N,) probabilities (the observer's own entry is about itself).
        """
        if self.cell_mass is not None:
            return _grid_prob_within(self.cell_mass[observer], self.cell_m,
                                     np.asarray(point_m, float), radius_m)
        return gaussian_prob_within(self.mean_m[observer], self.cov_m2[observer],
                                    point_m, radius_m)

    def prob_nearer(self, observer: int, a_m: np.ndarray, b_m: np.ndarray) -> np.ndarray:
        """P(target nearer to a than to b) (Euclidean) for every target of one observer.

        Args:
            observer: the observer's index.
            a_m, b_m: (2,) or (N, 2) points.

        Returns:
            (N,) probabilities.
        """
        if self.cell_mass is not None:
            return _grid_prob_nearer(self.cell_mass[observer], self.cell_m,
                                     np.asarray(a_m, float), np.asarray(b_m, float))
        return gaussian_prob_nearer(self.mean_m[observer], self.cov_m2[observer], a_m, b_m)

    def prob_in_cells(self, observer: int, cells: np.ndarray) -> np.ndarray:
        """P(target in a set of grid cells) for every target of one observer.

        Args:
            observer: the observer's index.
            cells: (ny, nx) bool mask over the arena grid (cells of edge `cell_m`, origin
                at (0, 0)); Gaussian beliefs are integrated over each cell's square.

        Returns:
            (N,) probabilities.
        """
        mask = np.asarray(cells, dtype=bool)
        if self.cell_mass is not None:
            return (self.cell_mass[observer] * mask).sum(axis=(-2, -1))
        return _gaussian_prob_in_cells(self.mean_m[observer], self.cov_m2[observer], mask,
                                       self.cell_m)

    def samples(self, observer: int, n_samples: int = _N_SAMPLES,
                rng: np.random.Generator | None = None) -> np.ndarray:
        """(N, S, 2) position samples of every target, for one observer.

        Deterministic (fixed draws) unless `rng` is given. Gaussian beliefs use the fixed
        antithetic standard-normal set; grid beliefs stratified inverse-CDF draws over the
        cells, spread uniformly within each cell.
        """
        if self.cell_mass is not None:
            return np.stack([_grid_samples(m, self.cell_m, n_samples, rng)
                             for m in self.cell_mass[observer]])
        z = _standard_normal(n_samples) if rng is None else rng.standard_normal((n_samples, 2))
        chol = _safe_cholesky(self.cov_m2[observer])  # (N, 2, 2)
        return self.mean_m[observer][:, None, :] + z @ np.swapaxes(chol, -1, -2)


@dataclass(frozen=True, eq=False)
class Belief:
    """One target as one observer believes it to be (see `Beliefs` for the queries)."""

    mean_m: np.ndarray
    velocity_mps: np.ndarray
    cov_m2: np.ndarray
    cell_mass: np.ndarray | None = None
    cell_m: float = 1.0

    def _batch(self) -> Beliefs:
        mass = None if self.cell_mass is None else self.cell_mass[None, None]
        return Beliefs(self.mean_m[None, None], self.velocity_mps[None, None],
                       self.cov_m2[None, None], mass, self.cell_m)

    def samples(self, n_samples: int = _N_SAMPLES,
                rng: np.random.Generator | None = None) -> np.ndarray:
        """(S, 2) position samples (deterministic unless `rng` is given)."""
        return self._batch().samples(0, n_samples, rng)[0]

    def prob_within(self, point_m: np.ndarray, radius_m: float) -> float:
        """P(‖target − point‖ < radius)."""
        return float(self._batch().prob_within(0, point_m, radius_m)[0])

    def prob_nearer(self, a_m: np.ndarray, b_m: np.ndarray) -> float:
        """P(target is nearer to point a than to point b)."""
        return float(self._batch().prob_nearer(0, a_m, b_m)[0])

    def prob_in_cells(self, cells: np.ndarray) -> float:
        """P(target in the cells of a (ny, nx) bool mask)."""
        return float(self._batch().prob_in_cells(0, cells)[0])


def _standard_normal(n_samples: int) -> np.ndarray:
    """`n_samples` fixed antithetic standard-normal draws (a prefix of the fixed set's
    halves, or a larger fixed set)."""
    half = _HALF if n_samples <= _N_SAMPLES else np.random.default_rng(
        20240613 + n_samples).standard_normal(((n_samples + 1) // 2, 2))
    k = n_samples // 2
    out = np.concatenate([half[:k], -half[:k]])
    return out if n_samples % 2 == 0 else np.concatenate([out, half[k:k + 1]])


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


def _gaussian_prob_in_cells(mean: np.ndarray, cov: np.ndarray, mask: np.ndarray,
                            cell_m: float) -> np.ndarray:
    if not mask.any():
        return np.zeros(mean.shape[0])
    rows, cols = np.nonzero(mask)
    y0, y1, x0, x1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    # Integrate only over the mask's bounding box.
    xe = np.arange(x0, x1 + 1) * cell_m
    ye = np.arange(y0, y1 + 1) * cell_m
    masses = gaussian_cell_masses(mean, cov, xe, ye)  # (N, h, w)
    return (masses * mask[y0:y1, x0:x1]).sum(axis=(-2, -1))


def _sub_points(shape: tuple[int, int], cell_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(ny, nx, 9) x and y of the 3×3 sub-cell points of every cell."""
    ny, nx = shape
    cx = (np.arange(nx) + 0.5) * cell_m
    cy = (np.arange(ny) + 0.5) * cell_m
    px = cx[None, :, None] + _SUB_DX * cell_m
    py = cy[:, None, None] + _SUB_DY * cell_m
    return np.broadcast_to(px, (ny, nx, 9)), np.broadcast_to(py, (ny, nx, 9))


def _grid_prob_within(mass: np.ndarray, cell_m: float, point_m: np.ndarray,
                      radius_m: float | np.ndarray) -> np.ndarray:
    k = mass.shape[0]
    px, py = _sub_points(mass.shape[-2:], cell_m)
    point = np.broadcast_to(point_m, (k, 2))
    radius = np.broadcast_to(np.asarray(radius_m, float), (k,))
    inside = ((px - point[:, 0, None, None, None]) ** 2 + (py - point[:, 1, None, None, None]) ** 2
              < (radius ** 2)[:, None, None, None])
    return (mass * inside.mean(axis=-1)).sum(axis=(-2, -1))


def _grid_prob_nearer(mass: np.ndarray, cell_m: float, a_m: np.ndarray,
                      b_m: np.ndarray) -> np.ndarray:
    k = mass.shape[0]
    px, py = _sub_points(mass.shape[-2:], cell_m)
    a = np.broadcast_to(a_m, (k, 2))
    b = np.broadcast_to(b_m, (k, 2))
    n = b - a
    c = 0.5 * ((b * b).sum(-1) - (a * a).sum(-1))
    side = (px * n[:, 0, None, None, None] + py * n[:, 1, None, None, None]
            < c[:, None, None, None])
    return (mass * side.mean(axis=-1)).sum(axis=(-2, -1))


def _grid_samples(mass: np.ndarray, cell_m: float, n_samples: int,
                  rng: np.random.Generator | None) -> np.ndarray:
    ny, nx = mass.shape
    cdf = np.cumsum(mass.ravel())
    if rng is None:
        u = (np.arange(n_samples) + 0.5) / n_samples * cdf[-1]
        jitter = _CELL_JITTER[np.arange(n_samples) % _N_SAMPLES]
    else:
        u = rng.random(n_samples) * cdf[-1]
        jitter = rng.random((n_samples, 2)) - 0.5
    idx = np.minimum(np.searchsorted(cdf, u, side="right"), ny * nx - 1)
    iy, ix = np.divmod(idx, nx)
    return np.stack([(ix + 0.5 + jitter[:, 0]) * cell_m, (iy + 0.5 + jitter[:, 1]) * cell_m], 1)


__all__ = ["STANDARD_SAMPLES", "Belief", "Beliefs"]
