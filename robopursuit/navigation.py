"""The map as robots use it: grid cells, shortest-path distances, and the five moves.

Shared by the baselines, the behaviors and the grid filter. Path distances are computed
once per arena with scipy's graph shortest paths over the 4-connected free cells (the
five moves go North, South, East, West or nowhere, so 4-connectivity is the move graph):
`navigation_grid` builds one `NavigationGrid` per arena content and hands the same one to
the simulation, its controllers, features, behaviors and estimators.
"""

from __future__ import annotations

import math
import weakref
from collections import OrderedDict
from enum import IntEnum

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import shortest_path

from robopursuit.world import Arena


class Move(IntEnum):
    """The paper's five actions."""

    STAY = 0
    NORTH = 1
    SOUTH = 2
    EAST = 3
    WEST = 4


#: Unit direction of each move, indexed by `Move`, shape (5, 2).
MOVE_DIRECTIONS = np.array([[0, 0], [0, 1], [0, -1], [1, 0], [-1, 0]], dtype=float)
#: Grid offsets (diy, dix) of each move, indexed by `Move`.
MOVE_OFFSETS = np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]], dtype=int)

_DIRECTION_ROWS: list[tuple[float, float]] = [(0.0, 0.0), (0.0, 1.0), (0.0, -1.0), (1.0, 0.0),
                                              (-1.0, 0.0)]
#: Lateral error (in cells) at which lane keeping steers as hard as it drives forward.
LANE_GAIN = 4.0


class NavigationGrid:
    """Free cells of an arena and all-pairs path distances between them.

    Attributes:
        cell_m: cell edge in metres.
        blocked: (ny, nx) occupancy grid.
        free_index: (ny, nx) int, index of each free cell, -1 for blocked cells.
        free_centres_m: (F, 2) centres of the free cells.
        distance_m: (F, F) float32 path distance in metres between free cells (inf when
            unreachable).
        neighbours: (F, 5) free-cell index reached by each move, -1 where it is blocked.
    """

    def __init__(self, arena: Arena) -> None:
        self.cell_m = arena.cell_m
        self.blocked = arena.blocked
        ny, nx = arena.shape
        self.shape = (ny, nx)
        free = ~arena.blocked
        self.free_index = np.full((ny, nx), -1, dtype=np.int64)
        self.free_index[free] = np.arange(int(free.sum()))
        iy, ix = np.nonzero(free)
        self.free_cells = np.stack([iy, ix], axis=1)
        self.free_centres_m = np.stack([(ix + 0.5) * self.cell_m, (iy + 0.5) * self.cell_m], 1)
        n = len(iy)

        neighbours = np.full((n, 5), -1, dtype=np.int64)
        neighbours[:, 0] = np.arange(n)
        for move in (Move.NORTH, Move.SOUTH, Move.EAST, Move.WEST):
            dy, dx = MOVE_OFFSETS[move]
            jy, jx = iy + dy, ix + dx
            inside = (jy >= 0) & (jy < ny) & (jx >= 0) & (jx < nx)
            target = np.full(n, -1, dtype=np.int64)
            target[inside] = self.free_index[jy[inside], jx[inside]]
            neighbours[:, move] = target
        self.neighbours = neighbours

        src = np.repeat(np.arange(n), 4)
        dst = neighbours[:, 1:].ravel()
        keep = dst >= 0
        graph = coo_matrix((np.full(int(keep.sum()), self.cell_m), (src[keep], dst[keep])),
                           shape=(n, n)).tocsr()
        self.distance_m = shortest_path(graph, method="D", directed=False,
                                        unweighted=False).astype(np.float32)

        # A robot centre can sit in a cell marked blocked (within its radius of a wall in an
        # open arena); it then navigates from the nearest free cell.
        _, (ny_idx, nx_idx) = ndimage.distance_transform_edt(arena.blocked, return_indices=True)
        self._nearest_free = self.free_index[ny_idx, nx_idx]
        # Plain-Python copies for the scalar queries controllers make every step: indexing
        # a list is several times cheaper than indexing an ndarray with Python ints.
        self._nearest_rows: list[list[int]] = self._nearest_free.tolist()
        self._neighbour_rows: list[list[int]] = neighbours.tolist()
        self._inv_cell = 1.0 / self.cell_m

    @property
    def n_free(self) -> int:
        """Number of free cells."""
        return self.free_centres_m.shape[0]

    def cell_of(self, position_m: np.ndarray) -> np.ndarray:
        """Free-cell index of each position (the nearest free cell when in a blocked one).

        Args:
            position_m: (..., 2) positions.

        Returns:
            (...) int free-cell indices.
        """
        ny, nx = self.shape
        ix = np.clip((position_m[..., 0] / self.cell_m).astype(np.int64), 0, nx - 1)
        iy = np.clip((position_m[..., 1] / self.cell_m).astype(np.int64), 0, ny - 1)
        return self._nearest_free[iy, ix]

    def cell_at(self, x_m: float, y_m: float) -> int:
        """Free-cell index of one position given as floats (the scalar `cell_of`)."""
        ny, nx = self.shape
        ix = min(max(int(x_m * self._inv_cell), 0), nx - 1)
        iy = min(max(int(y_m * self._inv_cell), 0), ny - 1)
        return self._nearest_rows[iy][ix]

    def neighbours_of(self, cell: int) -> list[int]:
        """Free-cell index reached by each `Move` from `cell` (-1 where blocked)."""
        return self._neighbour_rows[cell]

    def path_distance(self, a_m: np.ndarray, b_m: np.ndarray) -> np.ndarray:
        """Shortest-path distance in metres between positions (broadcasting (..., 2))."""
        return self.distance_m[self.cell_of(a_m), self.cell_of(b_m)]

    def legal_moves(self, position_m: np.ndarray) -> np.ndarray:
        """(5,) bool: which moves lead to a free cell from this position (STAY always)."""
        return self.neighbours[self.cell_of(position_m)] >= 0

    def move_values(self, position_m: np.ndarray, target_m: np.ndarray) -> np.ndarray:
        """Path distance to the target after each move; inf for blocked moves.

        Args:
            position_m: (2,) where the robot is.
            target_m: (2,) where it wants to go.

        Returns:
            (5,) float, indexed by `Move`.
        """
        cell = self.cell_at(float(position_m[0]), float(position_m[1]))
        goal = self.cell_at(float(target_m[0]), float(target_m[1]))
        column = self.distance_m[:, goal]
        return np.array([float(column[c]) if c >= 0 else np.inf
                         for c in self._neighbour_rows[cell]])

    def move_velocity(self, move: int, position_m: np.ndarray, speed_mps: float) -> np.ndarray:
        """Desired velocity that carries out a move along the grid's lanes.

        Moving along one axis, the robot also steers towards the centre line of its cell
        on the other axis, so a disk about as wide as a corridor turns corners instead of
        catching on them. STAY brakes to rest.

        Args:
            move: a `Move`.
            position_m: (2,) current position.
            speed_mps: top speed for this robot now.

        Returns:
            (2,) desired velocity in m/s, of length `speed_mps` (0 for STAY).
        """
        return np.array(self.move_velocity_xy(move, float(position_m[0]),
                                              float(position_m[1]), speed_mps))

    def move_velocity_xy(self, move: int, x_m: float, y_m: float, speed_mps: float
                         ) -> tuple[float, float]:
        """`move_velocity` on plain floats, for the control loop."""
        if move == Move.STAY:
            return 0.0, 0.0
        dx, dy = _DIRECTION_ROWS[move]
        lateral = x_m if dx == 0 else y_m
        centre = (math.floor(lateral * self._inv_cell) + 0.5) * self.cell_m
        correction = min(max(LANE_GAIN * (centre - lateral) * self._inv_cell, -1.5), 1.5)
        if dx == 0:
            vx, vy = correction, dy
        else:
            vx, vy = dx, correction
        scale = speed_mps / math.hypot(vx, vy)
        return vx * scale, vy * scale


#: Arena contents whose grids are kept (the worlds of one process are few).
_GRIDS_KEPT = 16
_GRIDS: OrderedDict[tuple, NavigationGrid] = OrderedDict()
_GRID_OF: weakref.WeakKeyDictionary[Arena, NavigationGrid] = weakref.WeakKeyDictionary()


def arena_key(arena: Arena) -> tuple:
    """What identifies an arena's content for the tables built from it: its extent, grid
    and occupancy, the edges that block sight, and the pellets (two arenas with equal
    keys get the same `navigation_grid`, and so the same tables keyed by it)."""
    return (arena.width_m, arena.height_m, arena.cell_m, arena.blocked.shape,
            arena.blocked.tobytes(), arena.sight_edges_m.tobytes(),
            arena.pellets_m.tobytes(), arena.power_pellets_m.tobytes())


def navigation_grid(arena: Arena) -> NavigationGrid:
    """The `NavigationGrid` of an arena, built once per arena content and shared.

    Worlds are immutable and every `World.with_overrides` builds a new `Arena`, so the
    grid (all-pairs path distances) is looked up by content (`arena_key`): a simulation,
    an env, an experiment's configurations and the grid filter of one map share one. Do
    not modify it.
    """
    grid = _GRID_OF.get(arena)
    if grid is not None:
        return grid
    key = arena_key(arena)
    grid = _GRIDS.get(key)
    if grid is None:
        grid = NavigationGrid(arena)
        _GRIDS[key] = grid
        while len(_GRIDS) > _GRIDS_KEPT:
            _GRIDS.popitem(last=False)
    else:
        _GRIDS.move_to_end(key)
    _GRID_OF[arena] = grid
    return grid
