"""Plane geometry shared by every stage: angle wrapping and batched line of sight.

Plain arrays in, plain arrays out, so that sensing, estimation and behaviors agree on what
"visible" means without any of them importing the physics engine. The line-of-sight test
runs for every pair of robots every step, so its core is compiled with numba;
`segment_crosses_reference` is the readable scalar version the tests hold it to.
"""

from __future__ import annotations

import numpy as np
from numba import njit

TWO_PI = 2.0 * np.pi


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to the half-open interval (-pi, pi].

    Args:
        angle_rad: any angle(s) in radians.

    Returns:
        The same angle(s) in (-pi, pi]; +pi stays +pi and -pi maps to +pi.
    """
    return np.pi - np.mod(np.pi - angle_rad, TWO_PI)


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


def point_in_polygon(points_m: np.ndarray, polygon_m: np.ndarray) -> np.ndarray:
    """Even-odd rule: which points lie inside a simple polygon.

    Args:
        points_m: (M, 2) query points.
        polygon_m: (K, 2) polygon vertices in order (not repeated at the end).

    Returns:
        (M,) bool.
    """
    x, y = points_m[:, 0:1], points_m[:, 1:2]
    xi, yi = polygon_m[:, 0], polygon_m[:, 1]
    xj, yj = np.roll(xi, 1), np.roll(yi, 1)
    straddles = (yi > y) != (yj > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = (xj - xi) * (y - yi) / (yj - yi) + xi
    return np.logical_and(straddles, x < x_cross).sum(axis=1) % 2 == 1


def distance_to_segments(points_m: np.ndarray, segments_m: np.ndarray) -> np.ndarray:
    """Euclidean distance from each point to the nearest of the segments.

    Args:
        points_m: (M, 2).
        segments_m: (K, 4) rows (x0, y0, x1, y1).

    Returns:
        (M,) distances in metres (inf when there are no segments).
    """
    if segments_m.shape[0] == 0:
        return np.full(points_m.shape[0], np.inf)
    a = segments_m[None, :, :2]
    ab = segments_m[None, :, 2:] - a
    ap = points_m[:, None, :] - a
    len2 = np.maximum((ab * ab).sum(-1), 1e-18)
    t = np.clip((ap * ab).sum(-1) / len2, 0.0, 1.0)
    closest = a + t[..., None] * ab
    return np.linalg.norm(points_m[:, None, :] - closest, axis=-1).min(axis=1)
