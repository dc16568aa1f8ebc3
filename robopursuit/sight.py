"""Line of sight: which sight lines cross a wall edge, for every pair of robots every step.

Plain arrays in, plain arrays out, so that sensing, estimation and behaviors agree on what
"visible" means without any of them importing the physics engine. The test runs for every
pair of robots every step, so its core is compiled with numba;
`segment_crosses_reference` is the readable scalar version the tests hold it to.
"""

from __future__ import annotations

import numpy as np

from robopursuit.compiling import njit


def segments_cross(
    start_m: np.ndarray, end_m: np.ndarray, edges_m: np.ndarray
) -> np.ndarray:
    """Which sight lines cross at least one wall edge.

    Args:
        start_m: (M, 2) sight-line starts.
        end_m: (M, 2) sight-line ends.
        edges_m: (E, 4) wall edges as rows (x0, y0, x1, y1).

    Returns:
        (M,) bool, True where the segment start→end touches any edge (endpoints
        included, so a line grazing a wall corner counts as blocked).
    """
    start_m = np.ascontiguousarray(start_m, dtype=np.float64).reshape(-1, 2)
    end_m = np.ascontiguousarray(end_m, dtype=np.float64).reshape(-1, 2)
    edges_m = np.ascontiguousarray(edges_m, dtype=np.float64).reshape(-1, 4)
    out = np.zeros(start_m.shape[0], dtype=np.bool_)
    _segments_cross_kernel(start_m, end_m, edges_m, out)
    return out


@njit(cache=True)
def _segments_cross_kernel(start_m: np.ndarray, end_m: np.ndarray, edges_m: np.ndarray,
                           out: np.ndarray) -> None:
    for k in range(start_m.shape[0]):
        out[k] = crosses_any(start_m[k, 0], start_m[k, 1], end_m[k, 0], end_m[k, 1], edges_m)


@njit(cache=True)
def crosses_any(px: float, py: float, qx: float, qy: float, edges_m: np.ndarray) -> bool:
    """Compiled core of `segments_cross` for one sight line (p → q) against all edges."""
    rx, ry = qx - px, qy - py
    for e in range(edges_m.shape[0]):
        ax, ay = edges_m[e, 0], edges_m[e, 1]
        sx, sy = edges_m[e, 2] - ax, edges_m[e, 3] - ay
        denom = rx * sy - ry * sx
        if abs(denom) <= 1e-12:
            continue  # parallel: a collinear graze is left to the neighbouring edges
        apx, apy = ax - px, ay - py
        t = (apx * sy - apy * sx) / denom
        u = (apx * ry - apy * rx) / denom
        if 0.0 <= t <= 1.0 and 0.0 <= u <= 1.0:
            return True
    return False


def segment_crosses_reference(
    start: tuple[float, float], end: tuple[float, float], edge: tuple[float, float, float, float]
) -> bool:
    """Scalar reference for `segments_cross` on one sight line and one edge (for tests)."""
    px, py = start
    rx, ry = end[0] - px, end[1] - py
    ax, ay, bx, by = edge
    sx, sy = bx - ax, by - ay
    denom = rx * sy - ry * sx
    if abs(denom) <= 1e-12:
        return False
    t = ((ax - px) * sy - (ay - py) * sx) / denom
    u = ((ax - px) * ry - (ay - py) * rx) / denom
    return 0.0 <= t <= 1.0 and 0.0 <= u <= 1.0


__all__ = ["crosses_any", "segment_crosses_reference", "segments_cross"]
