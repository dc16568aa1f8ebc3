"""Proper scores of any belief against the truth: log-likelihood and HPD coverage.

RMSE and NEES judge a belief by its mean and covariance, which is fair to a Gaussian and
unfair to a belief with several modes. These scores use the whole belief as a density f
over the plane (1/m²):

* a Gaussian belief (``raw``, ``polar``, ``ukf``): f = N(μ, Σ);
* a grid belief: the mixture Σ_c m_c N(centre_c, v I) over its cells, with v = cell_m²/12
  the variance of a position uniform within a cell — the within-cell floor the grid filter
  already adds to its covariance (a cell is an area, not a point);
* a particle belief: the kernel density Σ_k w_k N(x_k, h² I) over its particles, with the
  kernel the belief states (`belief.particle_kernel_variance`: Silverman's bandwidth, at
  least `belief.PARTICLE_KERNEL_FLOOR_M`²) — the same the filter adds to its covariance.

*Log-likelihood*: log f(x) at the true position x (`log_density`; larger is better; a
proper scoring rule: it is maximized in expectation by reporting the true distribution).

*HPD level*: q = P_f(f(X) > f(x)), the probability mass of the places the belief finds
more likely than the truth (`hpd_level`). The truth lies in the belief's highest-density
region of probability p exactly when q < p, so the fraction of samples with q < 0.5 and
q < 0.9 is the coverage of the 50 % and 90 % regions; a calibrated belief has q uniform
on [0, 1] and covers p of the samples. For a Gaussian f(X) > f(x) means a smaller
Mahalanobis distance, and in 2-D m² = (X − μ)ᵀΣ⁻¹(X − μ) is χ²₂, P(m² ≤ a) = 1 − e^(−a/2),
so q = 1 − exp(−m(x)²/2) in closed form (the 90 % region is the ellipse
m² ≤ χ²₂(0.9) = −2 ln 0.1). For a mixture, q is estimated with `MIXTURE_DRAWS` fixed,
stratified draws from f (deterministic; the coverage over many samples has a Monte Carlo
error far below its sampling error).
"""

from __future__ import annotations

import math

import numpy as np

from robopursuit.compiling import njit
from robopursuit.estimation.belief import Beliefs, particle_kernel_variance

#: Draws from a mixture belief per HPD level (stratified over the components).
MIXTURE_DRAWS = 128
_Z = np.random.default_rng(20261216).standard_normal((MIXTURE_DRAWS // 2, 2))
#: Fixed antithetic standard-normal offsets of the mixture draws.
MIXTURE_OFFSETS = np.ascontiguousarray(np.concatenate([_Z, -_Z]))


def within_cell_variance(cell_m: float) -> float:
    """v = cell²/12: the variance per axis of a position uniform within a cell."""
    return cell_m * cell_m / 12.0


def gaussian_scores(mean_m: np.ndarray, cov_m2: np.ndarray, positions_m: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Log-density and HPD level of positions under Gaussian beliefs (closed forms).

    Args:
        mean_m: (..., 2); cov_m2: (..., 2, 2); positions_m: (..., 2).

    Returns:
        (log N(x; μ, Σ), 1 − exp(−m²/2)), each (...).
    """
    a, b = cov_m2[..., 0, 0], cov_m2[..., 0, 1]
    c, d = cov_m2[..., 1, 0], cov_m2[..., 1, 1]
    det = a * d - b * c
    ex, ey = positions_m[..., 0] - mean_m[..., 0], positions_m[..., 1] - mean_m[..., 1]
    m2 = (ex * ex * d - ex * ey * (b + c) + ey * ey * a) / det
    log_f = -math.log(2 * math.pi) - 0.5 * np.log(det) - 0.5 * m2
    return log_f, -np.expm1(-0.5 * m2)


def mixture_scores(centres_m: np.ndarray, weights: np.ndarray,
                   variance_m2: float | np.ndarray, positions_m: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Log-density and HPD level of positions under isotropic Gaussian mixtures.

    Args:
        centres_m: (K, C, 2) component centres; weights: (K, C), each row summing to 1
            (zero-weight components are skipped).
        variance_m2: the components' variance per axis, one for all or (K,) one per
            mixture.
        positions_m: (K, 2) one true position per mixture.

    Returns:
        (log f(x), q = P_f(f(X) > f(x)) estimated with the fixed draws), each (K,).
    """
    k = centres_m.shape[0]
    log_f, q = np.empty(k), np.empty(k)
    _mixture_kernel(np.ascontiguousarray(centres_m, dtype=np.float64),
                    np.ascontiguousarray(weights, dtype=np.float64),
                    np.ascontiguousarray(np.broadcast_to(variance_m2, (k,)), dtype=np.float64),
                    np.ascontiguousarray(positions_m, dtype=np.float64), MIXTURE_OFFSETS,
                    log_f, q)
    return log_f, q


@njit(cache=True)
def _mixture_log_density(x, y, centres, weights, row, inv_var, log_norm):
    """log Σ_c w_c N((x, y); centre_c, v I) of mixture `row`, by log-sum-exp."""
    best = -np.inf
    c_n = weights.shape[1]
    for c in range(c_n):
        if weights[row, c] > 0.0:
            dx = x - centres[row, c, 0]
            dy = y - centres[row, c, 1]
            e = -0.5 * (dx * dx + dy * dy) * inv_var
            if e > best:
                best = e
    if best == -np.inf:
        return -np.inf
    s = 0.0
    for c in range(c_n):
        if weights[row, c] > 0.0:
            dx = x - centres[row, c, 0]
            dy = y - centres[row, c, 1]
            s += weights[row, c] * math.exp(-0.5 * (dx * dx + dy * dy) * inv_var - best)
    return math.log(s) + best + log_norm


@njit(cache=True)
def _mixture_kernel(centres, weights, var, positions, offsets, log_f,
                    q):  # pragma: no cover - compiled
    """`mixture_scores` for every mixture: the truth's log-density, then the share of
    stratified draws X_s = centre_(c_s) + √v·z_s with a higher log-density."""
    k_n, c_n = weights.shape
    s_n = offsets.shape[0]
    for k in range(k_n):
        inv_var = 1.0 / var[k]
        log_norm = -math.log(2.0 * math.pi * var[k])
        sd = math.sqrt(var[k])
        lf = _mixture_log_density(positions[k, 0], positions[k, 1], centres, weights, k,
                                  inv_var, log_norm)
        log_f[k] = lf
        total = 0.0
        for c in range(c_n):
            total += weights[k, c]
        acc = weights[k, 0]
        c = 0
        above = 0
        for s in range(s_n):
            u = (s + 0.5) / s_n * total
            while u >= acc and c < c_n - 1:
                c += 1
                acc += weights[k, c]
            x = centres[k, c, 0] + sd * offsets[s, 0]
            y = centres[k, c, 1] + sd * offsets[s, 1]
            if _mixture_log_density(x, y, centres, weights, k, inv_var, log_norm) > lf:
                above += 1
        q[k] = above / s_n


def belief_scores(beliefs: Beliefs, positions_m: np.ndarray, pairs: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Log-density and HPD level of the true positions for chosen (observer, target) pairs.

    Args:
        beliefs: any estimator's beliefs.
        positions_m: (N, 2) true positions of the robots.
        pairs: (K, 2) int (observer, target) indices.

    Returns:
        (log f(x), HPD level q), each (K,) (see the module docstring).
    """
    obs, tgt = pairs[:, 0], pairs[:, 1]
    truth = positions_m[tgt]
    var = within_cell_variance(beliefs.cell_m)
    if beliefs.particles_m is not None and beliefs.particle_weights is not None:
        parts, weights = beliefs.particles_m[obs, tgt], beliefs.particle_weights[obs, tgt]
        return mixture_scores(parts, weights, particle_kernel_variance(parts, weights),
                              truth)
    if beliefs.cell_mass is not None:
        mass = beliefs.cell_mass[obs, tgt]  # (K, ny, nx)
        ny, nx = mass.shape[-2:]
        iy, ix = np.mgrid[0:ny, 0:nx]
        centres = np.stack([(ix + 0.5) * beliefs.cell_m, (iy + 0.5) * beliefs.cell_m], -1)
        flat = mass.reshape(len(obs), -1)
        used = flat.max(axis=0) > 0  # cells with mass in any of these beliefs
        return mixture_scores(np.broadcast_to(centres.reshape(-1, 2)[used],
                                              (len(obs), int(used.sum()), 2)),
                              flat[:, used], var, truth)
    return gaussian_scores(beliefs.mean_m[obs, tgt], beliefs.cov_m2[obs, tgt], truth)


__all__ = [
    "MIXTURE_DRAWS",
    "MIXTURE_OFFSETS",
    "belief_scores",
    "gaussian_scores",
    "mixture_scores",
    "within_cell_variance",
]
