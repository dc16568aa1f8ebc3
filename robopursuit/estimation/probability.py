"""Probabilities of a bivariate Gaussian position belief, batched and deterministic.

These are what features are made of (docs/design.md, Mathematics): P(target within r of a point),
P(target nearer to a than to b), P(target in a set of grid cells). All functions broadcast
over leading axes, draw no random numbers and are smooth in their inputs (no Monte-Carlo
jitter in the features a learner sees).

* `gaussian_prob_within`: P(‖X − c‖ < r). In the eigenbasis of Σ the disk condition is
  λ₁ s₁² + λ₂ s₂² < r² with s ~ N(a, I); the inner integral over s₂ is two normal CDFs, the
  outer one over s₁ = (r/√λ₁) sin t is smooth in t and done by Gauss–Legendre on the part of
  [−π/2, π/2] where the Gaussian has mass (±9 σ). Checked against the exact noncentral χ² of
  the isotropic case and a 4·10⁶-sample Monte Carlo (tests/test_estimation_belief.py): the
  absolute error is below 1e-9 on every case tested.
* `gaussian_prob_halfplane` / `gaussian_prob_nearer`: the set nearer to a than to b is a
  half-plane, so the probability is one normal CDF, exactly.
* `gaussian_cell_masses`: the Gaussian's probability in each cell of a rectangular grid,
  integrating the conditional normal CDF of y over x after the substitution u = Φ(x), so
  narrow and wide Gaussians alike are integrated on the part of each column that carries
  their mass.

scipy.special (the normal CDF `ndtr` and its inverse) is imported inside the functions
that use it: importing it costs ≈ 0.15 s CPU, and `robopursuit run` with the baseline
controllers and the UKF never calls these functions. numpy has no `ndtr` whose values
agree to the last bit (an ``erfc`` of its own would differ), so scipy stays.
"""

from __future__ import annotations

import numpy as np

#: Gauss–Legendre nodes on [-1, 1] for the outer integral of `gaussian_prob_within`.
_DISK_NODES, _DISK_WEIGHTS = np.polynomial.legendre.leggauss(48)
#: Gauss–Legendre nodes for the per-column integral of `gaussian_cell_masses`.
_CELL_NODES, _CELL_WEIGHTS = np.polynomial.legendre.leggauss(12)
#: How many standard deviations of the outer variable the disk integral covers.
_WINDOW_SIGMAS = 9.0
#: Variance floor (m²) so a degenerate covariance (a robot's belief of itself) stays usable.
_VAR_FLOOR = 1e-24


def _ndtr_diff(hi: np.ndarray, lo: np.ndarray) -> np.ndarray:
    """Φ(hi) − Φ(lo) for hi ≥ lo without cancellation in the upper tail."""
    from scipy.special import ndtr

    upper = lo > 0
    return np.where(upper, ndtr(-lo) - ndtr(-hi), ndtr(hi) - ndtr(lo))


def _eig2(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Closed-form eigen-decomposition of symmetric 2×2 matrices.

    Returns:
        (small, large, cos φ, sin φ): eigenvalues (small ≤ large, floored) and the unit
        vector (cos φ, sin φ) of the *small* eigenvalue's axis.
    """
    a = cov[..., 0, 0]
    b = 0.5 * (cov[..., 0, 1] + cov[..., 1, 0])
    c = cov[..., 1, 1]
    mid = 0.5 * (a + c)
    rad = np.hypot(0.5 * (a - c), b)
    small = np.maximum(mid - rad, _VAR_FLOOR)
    large = np.maximum(mid + rad, _VAR_FLOOR)
    # The major axis is at angle ½·atan2(2b, a − c); the minor axis is perpendicular to it.
    phi = 0.5 * np.arctan2(2.0 * b, a - c) + 0.5 * np.pi
    return small, large, np.cos(phi), np.sin(phi)


def gaussian_prob_within(mean_m: np.ndarray, cov_m2: np.ndarray, centre_m: np.ndarray,
                         radius_m: np.ndarray | float) -> np.ndarray:
    """P(‖X − centre‖ < radius) for X ~ N(mean, cov), batched.

    Args:
        mean_m: (..., 2) Gaussian means.
        cov_m2: (..., 2, 2) covariances (symmetric positive semi-definite).
        centre_m: (..., 2) disk centres (broadcast against `mean_m`).
        radius_m: (...) disk radii (broadcast); radii ≤ 0 give 0.

    Returns:
        (...) probabilities in [0, 1].
    """
    mean_m = np.asarray(mean_m, dtype=float)
    d = mean_m - np.asarray(centre_m, dtype=float)
    small, large, cx, cy = _eig2(np.asarray(cov_m2, dtype=float))
    radius = np.asarray(radius_m, dtype=float)
    shape = np.broadcast_shapes(d.shape[:-1], small.shape, radius.shape)
    d = np.broadcast_to(d, (*shape, 2))
    small, large = np.broadcast_to(small, shape), np.broadcast_to(large, shape)
    cx, cy = np.broadcast_to(cx, shape), np.broadcast_to(cy, shape)
    r = np.maximum(np.broadcast_to(radius, shape), 0.0)
    s1, s2 = np.sqrt(small), np.sqrt(large)
    # Mean in standard units along the minor (outer) and major (inner) axes.
    a1 = (d[..., 0] * cx + d[..., 1] * cy) / s1
    a2 = (-d[..., 0] * cy + d[..., 1] * cx) / s2
    big1, big2 = r / s1, r / s2  # the disk's half-width along each axis, in standard units
    with np.errstate(divide="ignore", invalid="ignore"):
        lo = np.arcsin(np.clip((a1 - _WINDOW_SIGMAS) / big1, -1.0, 1.0))
        hi = np.arcsin(np.clip((a1 + _WINDOW_SIGMAS) / big1, -1.0, 1.0))
    lo = np.where(r > 0, lo, 0.0)
    hi = np.where(r > 0, hi, 0.0)
    half = 0.5 * (hi - lo)
    t = (0.5 * (hi + lo))[..., None] + half[..., None] * _DISK_NODES  # (..., Q)
    sin_t, cos_t = np.sin(t), np.cos(t)
    outer = np.exp(-0.5 * (big1[..., None] * sin_t - a1[..., None]) ** 2) / np.sqrt(2 * np.pi)
    reach = big2[..., None] * cos_t
    inner = _ndtr_diff(reach - a2[..., None], -reach - a2[..., None])
    integrand = outer * inner * big1[..., None] * cos_t
    p = half * (integrand @ _DISK_WEIGHTS)
    return np.clip(p, 0.0, 1.0)


def gaussian_prob_halfplane(mean_m: np.ndarray, cov_m2: np.ndarray, normal: np.ndarray,
                            offset: np.ndarray | float) -> np.ndarray:
    """P(normal · X < offset) for X ~ N(mean, cov), exactly (one normal CDF).

    Args:
        mean_m: (..., 2); cov_m2: (..., 2, 2); normal: (..., 2) (broadcast); offset: (...).

    Returns:
        (...) probabilities; 0 where the normal is zero (an empty strict half-plane with
        offset ≤ 0, the whole plane otherwise: decided by the sign of `offset`).
    """
    n = np.asarray(normal, dtype=float)
    mu = (np.asarray(mean_m) * n).sum(-1)
    cov = np.asarray(cov_m2, dtype=float)
    var = (n[..., 0] ** 2 * cov[..., 0, 0] + n[..., 1] ** 2 * cov[..., 1, 1]
           + n[..., 0] * n[..., 1] * (cov[..., 0, 1] + cov[..., 1, 0]))
    from scipy.special import ndtr

    offset = np.asarray(offset, dtype=float)
    sd = np.sqrt(np.maximum(var, _VAR_FLOOR))
    degenerate = (n[..., 0] == 0) & (n[..., 1] == 0)
    return np.where(degenerate, (offset > 0).astype(float), ndtr((offset - mu) / sd))


def gaussian_prob_nearer(mean_m: np.ndarray, cov_m2: np.ndarray, a_m: np.ndarray,
                         b_m: np.ndarray) -> np.ndarray:
    """P(‖X − a‖ < ‖X − b‖) for X ~ N(mean, cov): exact (the set is a half-plane).

    Args:
        mean_m: (..., 2); cov_m2: (..., 2, 2); a_m, b_m: (..., 2) points (broadcast).

    Returns:
        (...) probabilities; 0 where a and b coincide.
    """
    a = np.asarray(a_m, dtype=float)
    b = np.asarray(b_m, dtype=float)
    # ‖x − a‖² < ‖x − b‖²  ⇔  x · (b − a) < (‖b‖² − ‖a‖²) / 2.
    return gaussian_prob_halfplane(mean_m, cov_m2, b - a, 0.5 * ((b * b).sum(-1) - (a * a).sum(-1)))


def gaussian_cell_masses(mean_m: np.ndarray, cov_m2: np.ndarray, x_edges_m: np.ndarray,
                         y_edges_m: np.ndarray) -> np.ndarray:
    """Probability of each cell of a rectangular grid under Gaussians.

    Args:
        mean_m: (K, 2) means; cov_m2: (K, 2, 2) covariances.
        x_edges_m: (nx + 1,) increasing column edges; y_edges_m: (ny + 1,) row edges.

    Returns:
        (K, ny, nx) masses, indexed [k, iy, ix]; the sum is the probability of the grid's
        bounding box (less than 1 when the Gaussian reaches outside it).
    """
    from scipy.special import ndtr, ndtri

    mean = np.asarray(mean_m, dtype=float).reshape(-1, 2)
    cov = np.asarray(cov_m2, dtype=float).reshape(-1, 2, 2)
    xe = np.asarray(x_edges_m, dtype=float)
    ye = np.asarray(y_edges_m, dtype=float)
    vx = np.maximum(cov[:, 0, 0], _VAR_FLOOR)
    sx = np.sqrt(vx)
    cxy = 0.5 * (cov[:, 0, 1] + cov[:, 1, 0])
    sy_cond = np.sqrt(np.maximum(cov[:, 1, 1] - cxy * cxy / vx, _VAR_FLOOR))
    u_edges = ndtr((xe[None, :] - mean[:, :1]) / sx[:, None])  # (K, nx+1)
    u_lo, u_hi = u_edges[:, :-1], u_edges[:, 1:]
    u = 0.5 * (u_hi + u_lo)[..., None] + 0.5 * (u_hi - u_lo)[..., None] * _CELL_NODES
    x = mean[:, 0, None, None] + sx[:, None, None] * np.clip(ndtri(u), -40.0, 40.0)  # (K,nx,Q)
    mu_y = mean[:, 1, None, None] + (cxy / vx)[:, None, None] * (x - mean[:, 0, None, None])
    z = (ye[None, None, None, :] - mu_y[..., None]) / sy_cond[:, None, None, None]
    cdf = ndtr(z)  # (K, nx, Q, ny+1)
    rows = cdf[..., 1:] - cdf[..., :-1]  # (K, nx, Q, ny)
    col = 0.5 * (u_hi - u_lo)[..., None] * np.einsum("knqy,q->kny", rows, _CELL_WEIGHTS)
    return np.clip(np.swapaxes(col, 1, 2), 0.0, 1.0)


__all__ = [
    "gaussian_cell_masses",
    "gaussian_prob_halfplane",
    "gaussian_prob_nearer",
    "gaussian_prob_within",
]
