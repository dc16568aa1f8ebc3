"""The map as robots use it: grid cells, shortest-path distances, and the five moves.

Shared by the baselines, the behaviors and the grid filter. Path distances are computed
once per arena by a breadth-first search from every free cell over the 4-connected free
cells (the five moves go North, South, East, West or nowhere, so 4-connectivity is the
move graph), and the nearest free cell of each blocked cell by the exact Euclidean feature
transform. Both give what scipy's `shortest_path` (Dijkstra) and
`ndimage.distance_transform_edt(..., return_indices=True)` give, bit for bit and ties
included (tests/test_navigation.py checks every bundled world and random grids), without
importing scipy.sparse and scipy.ndimage, which cost ≈ 0.1 s CPU at each start of a command
(they pull in scipy.special and scipy.linalg). `navigation_grid` builds one
`NavigationGrid` per arena content and hands the same one to the simulation, its
controllers, features, behaviors and estimators.
"""

from __future__ import annotations

import functools
import math
import weakref
from collections import OrderedDict
from collections.abc import Callable
from typing import TypeVar

import numpy as np

from robopursuit.compiling import njit
from robopursuit.contract import Move as Move  # the contract's five moves, named here too
from robopursuit.world import Arena

T = TypeVar("T")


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

        self.distance_m = path_distances_m(neighbours, self.cell_m)

        # A robot centre can sit in a cell marked blocked (within its radius of a wall in an
        # open arena); it then navigates from the nearest free cell.
        ny_idx, nx_idx = nearest_free_cells(arena.blocked)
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
        # Clipped with comparisons, not min(max(...)): the loop asks about ten times a step,
        # and the two builtin calls were half of each ask.
        ny, nx = self.shape
        ix = int(x_m * self._inv_cell)
        iy = int(y_m * self._inv_cell)
        ix = 0 if ix < 0 else (nx - 1 if ix >= nx else ix)
        iy = 0 if iy < 0 else (ny - 1 if iy >= ny else iy)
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
        if move == 0:  # Move.STAY (a plain int compares faster than the enum member)
            return 0.0, 0.0
        dx, dy = _DIRECTION_ROWS[move]
        lateral = x_m if dx == 0 else y_m
        centre = (math.floor(lateral * self._inv_cell) + 0.5) * self.cell_m
        correction = LANE_GAIN * (centre - lateral) * self._inv_cell
        correction = -1.5 if correction < -1.5 else (1.5 if correction > 1.5 else correction)
        if dx == 0:
            vx, vy = correction, dy
        else:
            vx, vy = dx, correction
        scale = speed_mps / math.hypot(vx, vy)
        return vx * scale, vy * scale


def arena_key(arena: Arena) -> tuple:
    """What identifies an arena's content for the tables built from it: its extent, grid
    and occupancy, the edges that block sight, and the pellets (two arenas with equal
    keys get the same `navigation_grid`, and so the same tables keyed by it)."""
    return (arena.width_m, arena.height_m, arena.cell_m, arena.blocked.shape,
            arena.blocked.tobytes(), arena.sight_edges_m.tobytes(),
            arena.pellets_m.tobytes(), arena.power_pellets_m.tobytes())


def per_arena_content(kept: int) -> Callable[[Callable[[Arena], T]], Callable[[Arena], T]]:
    """Decorator: `build(arena)` runs once per arena content (`arena_key`), and its tables
    are shared by every `Arena` with that content.

    Worlds are immutable and every `World.with_overrides` builds a new `Arena`, so tables
    built from a map (path distances, transition matrices, lane tables) are looked up by
    content: a simulation, an env, an experiment's configurations and the estimators of
    one map share them. The `kept` most recently used contents are kept.
    """
    def decorate(build: Callable[[Arena], T]) -> Callable[[Arena], T]:
        tables: OrderedDict[tuple, T] = OrderedDict()
        of_arena: weakref.WeakKeyDictionary[Arena, T] = weakref.WeakKeyDictionary()

        @functools.wraps(build)
        def shared(arena: Arena) -> T:
            made = of_arena.get(arena)  # the same Arena again: no key to compute
            if made is not None:
                return made
            key = arena_key(arena)
            made = tables.get(key)
            if made is None:
                made = tables[key] = build(arena)
                while len(tables) > kept:
                    tables.popitem(last=False)
            else:
                tables.move_to_end(key)
            of_arena[arena] = made
            return made

        return shared

    return decorate


@per_arena_content(kept=16)
def navigation_grid(arena: Arena) -> NavigationGrid:
    """The `NavigationGrid` of an arena, built once per arena content and shared
    (`per_arena_content`). Do not modify it."""
    return NavigationGrid(arena)


@njit(cache=True)
def _hop_counts(neighbours: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """(F, F) int32 moves on a shortest path from cell i to cell j (-1: unreachable).

    One breadth-first search per source over `neighbours` ((F, M) free-cell index reached
    by each move, -1 where blocked; column 0, STAY, is skipped).
    """
    n = neighbours.shape[0]
    hops = np.full((n, n), -1, dtype=np.int32)
    queue = np.empty(max(n, 1), dtype=np.int64)
    for source in range(n):
        row = hops[source]
        row[source] = 0
        queue[0] = source
        head, tail = 0, 1
        while head < tail:
            cell = queue[head]
            head += 1
            reached = row[cell] + 1
            for move in range(1, neighbours.shape[1]):
                to = neighbours[cell, move]
                if to >= 0 and row[to] < 0:
                    row[to] = reached
                    queue[tail] = to
                    tail += 1
    return hops


def path_distances_m(neighbours: np.ndarray, cell_m: float) -> np.ndarray:
    """All-pairs path distances in metres over the move graph, as scipy's Dijkstra gives them.

    Every move costs `cell_m`, so a path of k moves is k cells long; Dijkstra reaches its end
    by adding `cell_m` k times in double precision (d(v) = d(u) + w), which is what the table
    of lengths below holds, entry by entry, rather than k · `cell_m` (in double precision they
    differ in the last bit for most k when `cell_m` is not a power of two).

    Args:
        neighbours: (F, 5) free-cell index reached by each `Move`, -1 where blocked.
        cell_m: cell edge in metres.

    Returns:
        (F, F) float32 distances, inf between cells that do not connect.
    """
    hops = _hop_counts(np.ascontiguousarray(neighbours, dtype=np.int64))
    longest = int(hops.max()) if hops.size else 0
    lengths = [0.0]
    for _ in range(longest):
        lengths.append(lengths[-1] + cell_m)
    lengths.append(math.inf)  # hops of -1: unreachable
    return np.array(lengths, dtype=np.float64).astype(np.float32)[hops]


def _voronoi_line(rows: list[int], cols: list[int], axis: int, fixed: int
                  ) -> tuple[list[int], list[int]] | None:
    """One line of the Euclidean feature transform (Maurer, Qi and Raghavan 2003).

    A statement-for-statement port of `_VoronoiFT` in scipy's ``ni_morphology.c`` for two
    dimensions: the same tests in the same order, so ties go the same way. The coordinates
    are small integers, exact in Python as in the C code's doubles.

    Args:
        rows, cols: the feature (nearest free cell found so far) of each cell on the line;
            a row below 0 means none.
        axis: 0 for a column (the line runs over rows), 1 for a row.
        fixed: the line's coordinate on the other axis.

    Returns:
        The new (rows, cols) of the line's cells, or None when no cell had a feature.
    """
    along, across = (rows, cols) if axis == 0 else (cols, rows)
    hull: list[int] = []
    for i in range(len(rows)):
        if rows[i] < 0:
            continue
        w = across[i] - fixed
        w2 = w * w
        while len(hull) >= 2:
            i1, i2 = hull[-1], hull[-2]
            a = along[i1] - along[i2]
            b = along[i] - along[i1]
            c = a + b
            u = across[i2] - fixed
            v = across[i1] - fixed
            if c * (v * v) - b * (u * u) - a * w2 - a * b * c <= 0:
                break
            hull.pop()
        hull.append(i)
    if not hull:
        return None
    new_rows, new_cols = [], []
    last = len(hull) - 1
    k = 0
    for i in range(len(rows)):
        j = hull[k]
        t, s = along[j] - i, across[j] - fixed
        delta1 = t * t + s * s
        while k < last:
            j = hull[k + 1]
            t, s = along[j] - i, across[j] - fixed
            delta2 = t * t + s * s
            if delta1 <= delta2:
                break
            delta1 = delta2
            k += 1
        j = hull[k]
        new_rows.append(rows[j])
        new_cols.append(cols[j])
    return new_rows, new_cols


def nearest_free_cells(blocked: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(row, column) of the free cell nearest to each cell (itself when free), in Euclidean
    distance between cell indices; ties go as in scipy's
    ``ndimage.distance_transform_edt(blocked, return_indices=True)``.

    Args:
        blocked: (ny, nx) bool occupancy grid.

    Returns:
        Two (ny, nx) int arrays of row and column indices.
    """
    ny, nx = blocked.shape
    free = (~np.asarray(blocked, dtype=bool)).tolist()
    # scipy's first pass: along each column (axis 0), features start at the free cells.
    rows = [[-1] * nx for _ in range(ny)]
    cols = [[0] * nx for _ in range(ny)]
    for x in range(nx):
        line = _voronoi_line([y if free[y][x] else -1 for y in range(ny)],
                             [x if free[y][x] else 0 for y in range(ny)], 0, x)
        if line is not None:
            for y in range(ny):
                rows[y][x], cols[y][x] = line[0][y], line[1][y]
    # The second pass: along each row (axis 1), from the columns' features.
    for y in range(ny):
        line = _voronoi_line(rows[y], cols[y], 1, y)
        if line is not None:
            rows[y], cols[y] = line
    return np.array(rows, dtype=np.int64).reshape(ny, nx), \
        np.array(cols, dtype=np.int64).reshape(ny, nx)
