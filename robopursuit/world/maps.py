"""Stage 0 — map compiling: an ASCII map and the arena's tables → an `Arena`.

A map in the Berkeley Pac-Man alphabet (`MAP_ALPHABET`) gives the wall cells, the pellets
and the starts; walls, obstacles and pellets given as coordinates are added to it. The
arena's geometry is compiled once here (wall cells merged into few boxes, the edges that
block sight, the occupancy grid robots move on), and a world that can never be played as
meant is refused: starts inside walls or overlapping, pellets inside walls or out of the
evader's reach, robots too wide for the maze's passages (`WorldWarning` where the author
may mean it).

Coordinates: metres, x to the East, y to the North, origin at the arena's south-west
corner. The first text row of a map is its northern edge; grid arrays are indexed
``[iy, ix]`` with ``iy = 0`` the southern row.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from robopursuit.geometry import distance_to_segments, point_in_polygon
from robopursuit.world.errors import WorldError, WorldWarning
from robopursuit.world.schema import MAP_ALPHABET
from robopursuit.world.spec import Arena, RobotSpec
from robopursuit.world.validation import Checker, check_table_budget


@dataclass(frozen=True, eq=False)
class MapLayout:
    """What the ``[arena]`` map (or, without one, width and height) lays out.

    Attributes:
        width_m, height_m: extent of the arena.
        wall_cells: (ny, nx) bool, True for a map wall cell (all False without a map).
        pellets_m, power_pellets_m: the map's ``.`` and ``o`` cell centres, ``[x, y]`` each.
        evader_starts_m, pursuer_starts_m: the map's ``P`` and ``G`` cell centres.
    """

    width_m: float
    height_m: float
    wall_cells: np.ndarray
    pellets_m: list[list[float]]
    power_pellets_m: list[list[float]]
    evader_starts_m: list[list[float]]
    pursuer_starts_m: list[list[float]]


def read_map(check: Checker, arena: Mapping[str, Any]) -> MapLayout:
    """The layout of the validated ``[arena]`` table: its map's cells, or an open arena of
    ``width_m`` × ``height_m``. The map tables' budget is checked before the grid exists.

    Raises:
        WorldError: a character outside the alphabet, a border open for a tunnel, a map
            with width or height given too, a size <= 0, or a grid over the budget.
    """
    cell = arena["cell_m"]
    if not arena["map"].strip():
        width_m, height_m = arena["width_m"], arena["height_m"]
        if width_m <= 0 or height_m <= 0:
            raise check.fail("arena", "width_m" if width_m <= 0 else "height_m",
                             "expected a number > 0 (or give a `map`)")
        nx, ny = max(1, math.ceil(width_m / cell - 1e-9)), max(1, math.ceil(height_m / cell - 1e-9))
        check_table_budget(check, nx * ny, cell, False)  # before the grid is allocated
        return MapLayout(width_m, height_m, np.zeros((ny, nx), dtype=bool), [], [], [], [])
    rows = [r.rstrip("\r") for r in arena["map"].strip("\n").split("\n")]
    width = max(len(r) for r in rows)
    for i, r in enumerate(rows):
        bad = set(r) - set(MAP_ALPHABET)
        if bad:
            raise check.fail("arena", "map", f"row {i + 1} has {sorted(bad)!r}; the map "
                             "alphabet is " + ", ".join(f"{k!r} {v}" for k, v in
                                                        MAP_ALPHABET.items()))
    _check_closed_border(check, rows, width)
    layout = _map_cells([r.ljust(width) for r in rows], cell)
    wall_cells = layout.wall_cells
    check_table_budget(check, int(wall_cells.size - wall_cells.sum()), cell, True)
    if arena["width_m"] or arena["height_m"]:
        raise check.fail("arena", "width_m", "leave width_m and height_m out when a map "
                         "is given: the map sets the arena's size")
    return layout


def _map_cells(rows: list[str], cell: float) -> MapLayout:
    """The layout of map rows of equal width (the first row northernmost)."""
    ny, nx = len(rows), len(rows[0])
    wall_cells = np.zeros((ny, nx), dtype=bool)
    found: dict[str, list[list[float]]] = {ch: [] for ch in ".oPG"}
    for r, row in enumerate(rows):
        iy = ny - 1 - r
        for ix, ch in enumerate(row):
            if ch == "%":
                wall_cells[iy, ix] = True
            elif ch in found:
                found[ch].append([(ix + 0.5) * cell, (iy + 0.5) * cell])
    return MapLayout(nx * cell, ny * cell, wall_cells, found["."], found["o"], found["P"],
                     found["G"])


def _check_closed_border(check: Checker, rows: list[str], width: int) -> None:
    """Refuse a map that is open at its border.

    Berkeley layouts (and the arcade game) may leave a row open at both ends for a
    wrap-around tunnel; here the arena's wall would silently close it, so that the map
    would not mean what it shows. Wrap-around is not implemented (physics, sensing,
    navigation, estimation and rendering would all have to agree on it), so such a map
    is an error naming the row.
    """
    def fail(row: int, where: str, found: str) -> WorldError:
        return check.fail("arena", "map", f"row {row} is open at the {where} border ({found} "
                          "where a wall '%' must be): wrap-around tunnels are not supported; "
                          "close the map's border with '%'")

    for i, r in enumerate(rows):
        if i in (0, len(rows) - 1) and set(r.ljust(width)) != {"%"}:
            col = next(k for k, ch in enumerate(r.ljust(width)) if ch != "%")
            side = "northern" if i == 0 else "southern"
            raise fail(i + 1, side, f"{r.ljust(width)[col]!r} in column {col + 1}")
        if not r.startswith("%"):
            raise fail(i + 1, "western", f"{r[:1]!r} in column 1")
        if len(r) < width:
            raise fail(i + 1, "eastern", f"the row ends at column {len(r)} of {width}")
        if not r.endswith("%"):
            raise fail(i + 1, "eastern", f"{r[-1]!r} in column {width}")



def compile_arena(check: Checker, arena: Mapping[str, Any], layout: MapLayout,
                  robots: list[RobotSpec]) -> Arena:
    """The `Arena` of the validated ``[arena]`` table, its map's `layout` and the robots
    (the occupancy grid keeps the widest robot's centre off the walls), checked playable.

    Raises:
        WorldError: a non-convex obstacle, no free cell, a start inside a wall or two
            overlapping, a pellet inside a wall or unreachable, no pellets, or robots too
            wide for the maze's passages.
    """
    cell, thickness = arena["cell_m"], arena["wall_thickness_m"]
    width_m, height_m, wall_cells = layout.width_m, layout.height_m, layout.wall_cells
    segments = np.array(arena["walls"], dtype=float).reshape(-1, 4)
    obstacles = tuple(np.array(poly, dtype=float) for poly in arena["obstacles"])
    for i, poly in enumerate(obstacles):
        if not _is_convex(poly):
            raise check.fail("arena", "obstacles", f"obstacle {i + 1} is not a convex polygon "
                             "with non-zero area (split it into convex parts)")
    boxes = _merge_cells(wall_cells, cell)
    r_max = max(r.radius_m for r in robots)
    blocked = _occupancy(wall_cells, cell, width_m, height_m, segments, thickness,
                         obstacles, r_max)
    if blocked.all():
        raise check.fail("arena", "", "no free cell: every grid cell is a wall or too close to one")
    sight = np.concatenate([_cell_edges(wall_cells, cell), segments,
                            *[np.concatenate([poly, np.roll(poly, -1, axis=0)], axis=1)
                              for poly in obstacles]]).reshape(-1, 4)

    def clearance(points: np.ndarray) -> np.ndarray:
        return _clearance(points, width_m, height_m, segments, thickness, boxes, obstacles)

    _check_starts(check, robots, clearance)
    pellets = np.array(layout.pellets_m + arena["pellets"], dtype=float).reshape(-1, 2)
    power = np.array(layout.power_pellets_m + arena["power_pellets"], dtype=float).reshape(-1, 2)
    _check_pellets(check, pellets, power, clearance)
    _check_playable(check, robots, blocked, cell, pellets, power, pure_maze=bool(
        wall_cells.any() and not segments.size and not obstacles))
    return Arena(width_m, height_m, cell, _frozen(blocked), _frozen(boxes), _frozen(segments),
                 thickness, tuple(_frozen(p) for p in obstacles), _frozen(sight),
                 _frozen(pellets), _frozen(power))


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def _check_starts(check: Checker, robots: list[RobotSpec],
                  clearance: Callable[[np.ndarray], np.ndarray]) -> None:
    """Refuse a start inside (or touching) a wall, and two robots starting overlapping."""
    starts_m = np.array([r.start_m for r in robots])
    for r, c in zip(robots, clearance(starts_m), strict=True):
        if c < r.radius_m - 1e-9:
            table, key = ("evader", "start") if r.role == "evader" else ("pursuers", "starts")
            raise check.fail(table, key, f"{r.name} starts at ({r.start_m[0]:g}, "
                             f"{r.start_m[1]:g}), inside or touching a wall (clearance "
                             f"{c:.3g} m < radius {r.radius_m:g} m)")
    for i in range(len(robots)):
        for j in range(i + 1, len(robots)):
            d = float(np.hypot(*(starts_m[i] - starts_m[j])))
            if d < robots[i].radius_m + robots[j].radius_m:
                table = "evader" if "evader" in (robots[i].role, robots[j].role) else "pursuers"
                raise check.fail(table, "start" if table == "evader" else "starts",
                                 f"{robots[i].name} and {robots[j].name} start overlapping "
                                 f"({d:.3g} m apart, radii sum "
                                 f"{robots[i].radius_m + robots[j].radius_m:g} m)")


def _check_pellets(check: Checker, pellets: np.ndarray, power: np.ndarray,
                   clearance: Callable[[np.ndarray], np.ndarray]) -> None:
    """Refuse a pellet inside a wall or outside the arena, and a board without pellets."""
    for key, pts in (("pellets", pellets), ("power_pellets", power)):
        inside = clearance(pts) < 0
        if inside.any():
            k = int(np.argmax(inside))
            raise check.fail("arena", key, f"pellet at ({pts[k, 0]:g}, {pts[k, 1]:g}) lies "
                             "inside a wall or outside the arena")
    if len(pellets) == 0:
        raise check.fail("arena", "pellets", "no pellets: the evader needs something to "
                         "collect (`.` in the map or `pellets = [[x, y], ...]`; power "
                         "pellets alone do not make a board to clear)")


def _check_playable(check: Checker, robots: list[RobotSpec], blocked: np.ndarray, cell: float,
                    pellets: np.ndarray, power: np.ndarray, pure_maze: bool) -> None:
    """Refuse a world that can never be played as meant; warn where its author may mean it.

    On the navigation grid (4-connected free cells, which is where robots go):

    * a robot wider than the maze's one-cell passages: error (it would stick in them);
    * a pellet the evader cannot reach: error (the board can never be cleared);
    * a power pellet the evader cannot reach, or pursuers that cannot reach the evader
      (even all of them: then nobody can ever capture it): `WorldWarning`, since a
      world built to test one rule alone may mean it.
    """
    if pure_maze:
        # The grid of a pure maze is its map, whatever the robots' size: a cell with walls
        # on two opposite sides is a passage one cell wide.
        walls = np.pad(blocked, 1, constant_values=True)
        free = ~walls[1:-1, 1:-1]
        narrow = free & ((walls[:-2, 1:-1] & walls[2:, 1:-1])
                         | (walls[1:-1, :-2] & walls[1:-1, 2:]))
        widest = max(robots, key=lambda r: r.radius_m)
        if narrow.any() and 2 * widest.radius_m >= cell:
            table = "evader" if widest.role == "evader" else "pursuers"
            raise check.fail(table, "radius_m", f"{widest.name} is {2 * widest.radius_m:g} m "
                             f"wide and the map has passages one cell ({cell:g} m) wide: it "
                             f"would stick in them; choose radius_m < {cell / 2:g} (or a "
                             "larger cell_m)")
    ny, nx = blocked.shape

    def cells(points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The free cell (iy, ix) of each point: its own, or for a point in a blocked cell
        (near a wall in an open arena) the nearest free one, as `NavigationGrid.cell_of`
        has it."""
        pts = np.asarray(points_m, dtype=float).reshape(-1, 2)
        ix = np.clip((pts[:, 0] / cell).astype(np.int64), 0, nx - 1)
        iy = np.clip((pts[:, 1] / cell).astype(np.int64), 0, ny - 1)
        if blocked[iy, ix].any():
            # Rare (no bundled world has such a point), and scipy takes ~0.3 s to import:
            # loading a world imports it only then.
            from scipy import ndimage

            _, (near_y, near_x) = ndimage.distance_transform_edt(blocked, return_indices=True)
            iy, ix = near_y[iy, ix], near_x[iy, ix]
        return iy, ix

    evader = next(r for r in robots if r.role == "evader")
    (home_y,), (home_x,) = cells(np.array([evader.start_m]))
    reach = _reachable(~blocked, int(home_y), int(home_x))

    def connected(points_m: np.ndarray) -> np.ndarray:
        """Whether each point's free cell is connected to the evader's start."""
        return reach[cells(points_m)]

    why = (f"walled off from the evader's start on the {cell:g} m navigation grid (a passage "
           "narrower than the robots counts as a wall)")
    away = np.flatnonzero(~connected(pellets))
    if away.size:
        k = int(away[0])
        raise check.fail("arena", "pellets", f"pellet at ({pellets[k, 0]:g}, {pellets[k, 1]:g})"
                         f" cannot be reached: {why}, so the board can never be cleared"
                         + (f"; so are {away.size - 1} more" if away.size > 1 else ""))
    cut_off = [f"power pellet at ({x:g}, {y:g})" for (x, y), g in
               zip(power.tolist(), connected(power), strict=True) if not g]
    pursuers = [r for r in robots if r.role == "pursuer"]
    starts = connected(np.array([r.start_m for r in pursuers]))
    cut_off += [r.name for r, g in zip(pursuers, starts, strict=True) if not g]
    if cut_off:
        table, key = (("arena", "power_pellets") if cut_off[0].startswith("power")
                      else ("pursuers", "starts"))
        warnings.warn(str(check.fail(table, key, f"{', '.join(cut_off)} can never reach or "
                                     f"be reached by the evader: {why}")), WorldWarning,
                      stacklevel=2)


def _reachable(free: np.ndarray, iy: int, ix: int) -> np.ndarray:
    """The free cells 4-connected to cell (iy, ix) through free cells (a flood fill; the
    connectivity of `scipy.ndimage.label`'s default, which the navigation grid moves by).

    Args:
        free: (ny, nx) bool, True for a free cell.
        iy, ix: the start cell (a free one).

    Returns:
        (ny, nx) bool.
    """
    ny, nx = free.shape
    reached = np.zeros_like(free, dtype=bool)
    reached[iy, ix] = True
    todo = [(iy, ix)]
    while todo:
        y, x = todo.pop()
        for v, u in ((y - 1, x), (y + 1, x), (y, x - 1), (y, x + 1)):
            if 0 <= v < ny and 0 <= u < nx and free[v, u] and not reached[v, u]:
                reached[v, u] = True
                todo.append((v, u))
    return reached


def clearance_m(arena: Arena, points_m: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest solid (border, wall, obstacle); negative
    inside one. A robot of radius r at p is clear of every wall iff clearance >= r.

    Args:
        arena: the arena.
        points_m: (M, 2) points.

    Returns:
        (M,) signed clearances in metres.
    """
    return _clearance(np.asarray(points_m, dtype=float).reshape(-1, 2), arena.width_m,
                      arena.height_m, arena.wall_segments_m, arena.wall_thickness_m,
                      arena.wall_boxes_m, arena.obstacles_m)


def _clearance(points: np.ndarray, width_m: float, height_m: float, segments: np.ndarray,
               thickness: float, boxes: np.ndarray, obstacles: tuple[np.ndarray, ...]
               ) -> np.ndarray:
    return np.minimum.reduce([
        points[:, 0], width_m - points[:, 0], points[:, 1], height_m - points[:, 1],
        distance_to_segments(points, segments) - thickness / 2,
        _box_distance(points, boxes),
        *[np.where(point_in_polygon(points, poly), -1.0,
                   distance_to_segments(points, np.concatenate(
                       [poly, np.roll(poly, -1, axis=0)], axis=1))) for poly in obstacles],
    ])


def _is_convex(poly: np.ndarray) -> bool:
    d1 = np.roll(poly, -1, axis=0) - poly
    d2 = np.roll(d1, -1, axis=0)
    cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    return bool((cross > 1e-12).all() or (cross < -1e-12).all())


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs of True in a 1-D bool array, as half-open (start, stop) pairs."""
    padded = np.concatenate([[False], flags, [False]]).astype(np.int8)
    changes = np.flatnonzero(np.diff(padded))
    return list(zip(changes[::2].tolist(), changes[1::2].tolist(), strict=True))


def _merge_cells(cells: np.ndarray, cell: float) -> np.ndarray:
    """Cover wall cells with few rectangles: row runs, merged upwards when identical."""
    ny = cells.shape[0]
    boxes: list[list[float]] = []
    open_runs: dict[tuple[int, int], int] = {}  # (ix0, ix1) -> iy0 of the open box
    for iy in range(ny + 1):
        runs = set(_runs(cells[iy])) if iy < ny else set()
        for run in list(open_runs):
            if run not in runs:
                iy0 = open_runs.pop(run)
                boxes.append([run[0] * cell, iy0 * cell, run[1] * cell, iy * cell])
        for run in runs:
            open_runs.setdefault(run, iy)
    return np.array(boxes, dtype=float).reshape(-1, 4)


def _cell_edges(cells: np.ndarray, cell: float) -> np.ndarray:
    """The boundary between wall and free cells, merged into maximal straight edges."""
    padded = np.pad(cells, 1, constant_values=True)  # outside the map counts as wall
    horiz = padded[1:, 1:-1] != padded[:-1, 1:-1]  # (ny+1, nx): y = iy between rows
    vert = padded[1:-1, 1:] != padded[1:-1, :-1]  # (ny, nx+1): x = ix between columns
    edges = [[a * cell, iy * cell, b * cell, iy * cell]
             for iy in range(horiz.shape[0]) for a, b in _runs(horiz[iy])]
    edges += [[ix * cell, a * cell, ix * cell, b * cell]
              for ix in range(vert.shape[1]) for a, b in _runs(vert[:, ix])]
    return np.array(edges, dtype=float).reshape(-1, 4)


def _box_distance(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Distance from points to the nearest box (negative inside)."""
    if boxes.shape[0] == 0:
        return np.full(points.shape[0], np.inf)
    cx = (boxes[None, :, 0] + boxes[None, :, 2]) / 2
    cy = (boxes[None, :, 1] + boxes[None, :, 3]) / 2
    hx = (boxes[None, :, 2] - boxes[None, :, 0]) / 2
    hy = (boxes[None, :, 3] - boxes[None, :, 1]) / 2
    qx = np.abs(points[:, None, 0] - cx) - hx
    qy = np.abs(points[:, None, 1] - cy) - hy
    outside = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0))
    inside = np.minimum(np.maximum(qx, qy), 0)
    return (outside + inside).min(axis=1)


def _occupancy(wall_cells: np.ndarray, cell: float, width_m: float, height_m: float,
               segments: np.ndarray, thickness: float, obstacles: tuple[np.ndarray, ...],
               r_max: float) -> np.ndarray:
    """Blocked cells: map walls, or cells whose centre no robot centre can reach."""
    ny, nx = wall_cells.shape
    if wall_cells.any() and not segments.size and not obstacles:
        return wall_cells.copy()  # a pure maze: the map is the grid
    iy, ix = np.mgrid[0:ny, 0:nx]
    centres = np.stack([(ix.ravel() + 0.5) * cell, (iy.ravel() + 0.5) * cell], axis=1)
    clearance = np.minimum.reduce([
        centres[:, 0], width_m - centres[:, 0], centres[:, 1], height_m - centres[:, 1],
        distance_to_segments(centres, segments) - thickness / 2,
        *[np.where(point_in_polygon(centres, poly), -1.0, distance_to_segments(
            centres, np.concatenate([poly, np.roll(poly, -1, axis=0)], axis=1)))
          for poly in obstacles],
    ])
    return wall_cells | (clearance < r_max).reshape(ny, nx)

