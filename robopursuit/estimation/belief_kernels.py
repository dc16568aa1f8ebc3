"""The compiled kernel behind `Beliefs.point_m` of particle beliefs: the most probable
place of each belief. Apart from `belief` so that the belief types (and the controller
contract built on them) load without numba; `belief` imports this on the first particle
belief asked for its point.
"""

from __future__ import annotations

import numpy as np

from robopursuit.compiling import njit


def particle_modes(particles_m: np.ndarray, weights: np.ndarray, cell_m: float) -> np.ndarray:
    """The most probable place of each of K particle beliefs.

    Args:
        particles_m: (K, P, 2) positions (inside the arena: coordinates ≥ 0).
        weights: (K, P) weights.
        cell_m: edge of the cells over which the weight is summed.

    Returns:
        (K, 2): in the cell of edge `cell_m` holding the largest weight (the first such
        cell in particle order on a tie), the weighted mean of its particles.
    """
    out = np.empty((particles_m.shape[0], 2))
    _modes_kernel(np.ascontiguousarray(particles_m, dtype=np.float64),
                  np.ascontiguousarray(weights, dtype=np.float64), 1.0 / cell_m, out)
    return out


@njit(cache=True)
def _modes_kernel(parts, weights, inv_cell, out):  # pragma: no cover - compiled
    """`particle_modes`: per belief, sum the weight per cell, keep the best cell."""
    k_n, p_n = weights.shape
    width = 1
    height = 1
    for k in range(k_n):
        for p in range(p_n):
            width = max(width, int(parts[k, p, 0] * inv_cell) + 1)
            height = max(height, int(parts[k, p, 1] * inv_cell) + 1)
    mass = np.zeros(width * height)
    sx = np.zeros(width * height)
    sy = np.zeros(width * height)
    keys = np.empty(p_n, dtype=np.int64)
    for k in range(k_n):
        for p in range(p_n):
            c = (max(int(parts[k, p, 1] * inv_cell), 0) * width
                 + max(int(parts[k, p, 0] * inv_cell), 0))
            keys[p] = c
            mass[c] += weights[k, p]
            sx[c] += weights[k, p] * parts[k, p, 0]
            sy[c] += weights[k, p] * parts[k, p, 1]
        best = -1.0
        best_key = keys[0]
        for p in range(p_n):
            if mass[keys[p]] > best:
                best = mass[keys[p]]
                best_key = keys[p]
        if best > 0.0:
            out[k, 0] = sx[best_key] / best
            out[k, 1] = sy[best_key] / best
        else:  # no weight at all: the plain mean
            out[k, 0] = 0.0
            out[k, 1] = 0.0
            for p in range(p_n):
                out[k, 0] += parts[k, p, 0] / p_n
                out[k, 1] += parts[k, p, 1] / p_n
        for p in range(p_n):
            mass[keys[p]] = 0.0
            sx[keys[p]] = 0.0
            sy[keys[p]] = 0.0


__all__ = ["particle_modes"]
