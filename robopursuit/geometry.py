"""Plane geometry shared by every stage: angle wrapping, points in polygons, distances to
segments. NumPy only (loading a world uses it, and needs no compiler); the compiled line
of sight is `robopursuit.sight`.
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to the half-open interval (-pi, pi].

    Args:
        angle_rad: any angle(s) in radians.

    Returns:
        The same angle(s) in (-pi, pi]; +pi stays +pi and -pi maps to +pi.
    """
    return np.pi - np.mod(np.pi - angle_rad, TWO_PI)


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
