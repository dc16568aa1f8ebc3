"""Stage 0 — the parts of a validated world: robots, arena, sensor, physics and game.

Plain frozen dataclasses that the later stages read (`World` holds one of each); units are
in the field names. Arrays in an `Arena` are read-only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robopursuit.world.schema import Role


@dataclass(frozen=True)
class RobotSpec:
    """One robot as the world file describes it."""

    name: str
    role: Role
    radius_m: float
    mass_kg: float
    max_speed_mps: float
    max_force_n: float
    start_m: tuple[float, float]
    controller: str


@dataclass(frozen=True, eq=False)
class Arena:
    """Walls, obstacles, pellets and the occupancy grid.

    Attributes:
        width_m, height_m: extent of the walled arena.
        cell_m: grid cell edge.
        blocked: (ny, nx) bool occupancy grid; a cell is blocked when no robot centre can be
            at its centre (a wall cell, or within the largest robot radius of a wall).
        wall_boxes_m: (B, 4) solid axis-aligned rectangles (x0, y0, x1, y1) from map walls.
        wall_segments_m: (S, 4) thin walls of thickness `wall_thickness_m`.
        obstacles_m: solid convex polygons, each (K, 2).
        sight_edges_m: (E, 4) every edge that blocks a line of sight.
        pellets_m: (P, 2); power_pellets_m: (Q, 2).
    """

    width_m: float
    height_m: float
    cell_m: float
    blocked: np.ndarray
    wall_boxes_m: np.ndarray
    wall_segments_m: np.ndarray
    wall_thickness_m: float
    obstacles_m: tuple[np.ndarray, ...]
    sight_edges_m: np.ndarray
    pellets_m: np.ndarray
    power_pellets_m: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape (ny, nx)."""
        return self.blocked.shape  # type: ignore[return-value]


@dataclass(frozen=True)
class SensorSpec:
    """Range/bearing sensor model (paper eq. 21–22) and odometry noise."""

    range_sigma_m: float
    range_sigma_per_m: float
    bearing_sigma_rad: float
    max_range_m: float
    occlusion: bool
    dropout_prob: float
    own_position_sigma_m: float
    own_velocity_sigma_mps: float


@dataclass(frozen=True)
class PhysicsSpec:
    """Fixed-step physics parameters."""

    control_dt_s: float
    substeps: int
    motor_time_constant_s: float
    damping: float
    wall_elasticity: float
    wall_friction: float


@dataclass(frozen=True)
class GameSpec:
    """Pac-Man scoring from the evader's side (docs/design.md, The game)."""

    pellet_points: float
    clear_points: float
    capture_points: float
    scared_pursuer_points: float
    time_penalty_per_move: float
    scared_time_s: float
    scared_speed_factor: float
    time_limit_s: float

