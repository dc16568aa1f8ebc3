"""Path distances and the five moves; scipy's answers, bit for bit, without scipy."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import shortest_path

from robopursuit.navigation import Move, NavigationGrid, nearest_free_cells
from robopursuit.world import parse_world

MAZE = '''
[arena]
map = """
%%%%%%%
%P.%.G%
%.%%%.%
%.....%
%%%%%%%
"""
'''


@pytest.fixture
def nav() -> NavigationGrid:
    return NavigationGrid(parse_world(MAZE, "<maze>").arena)


def test_path_distance_goes_around_walls(nav: NavigationGrid) -> None:
    a, b = np.array([1.5, 3.5]), np.array([4.5, 3.5])  # 3 m apart through the wall
    assert nav.path_distance(a, b) == pytest.approx(9.0)  # down 2, east 4, up 2, west 1
    assert nav.path_distance(a, a) == 0.0
    assert nav.distance_m.shape == (nav.n_free, nav.n_free)
    np.testing.assert_allclose(nav.distance_m, nav.distance_m.T)


def test_distances_are_shortest_paths(worlds) -> None:
    nav = NavigationGrid(worlds["classic"].arena)
    # Triangle inequality along every edge: d(a, c) <= 1 cell + d(b, c) for neighbours a, b.
    for move in (Move.NORTH, Move.SOUTH, Move.EAST, Move.WEST):
        nb = nav.neighbours[:, move]
        ok = nb >= 0
        assert (nav.distance_m[ok] <= nav.cell_m + nav.distance_m[nb[ok]] + 1e-6).all()
    assert np.isfinite(nav.distance_m).all()  # the maze is connected
    # and Dijkstra's from scipy agrees on a few sources with an unweighted BFS count.
    unweighted = shortest_path((nav.distance_m == nav.cell_m).astype(float), unweighted=True)
    np.testing.assert_allclose(nav.distance_m, unweighted * nav.cell_m, atol=1e-5)


def test_moves_and_values(nav: NavigationGrid) -> None:
    here = np.array([1.5, 3.5])
    legal = nav.legal_moves(here)
    assert legal[Move.STAY] and legal[Move.EAST] and legal[Move.SOUTH]
    assert not legal[Move.NORTH] and not legal[Move.WEST]
    values = nav.move_values(here, np.array([1.5, 1.5]))
    assert values[Move.SOUTH] == pytest.approx(1.0) and values[Move.NORTH] == np.inf


def test_move_velocity_keeps_speed_and_steers_to_the_lane(nav: NavigationGrid) -> None:
    v = nav.move_velocity(Move.SOUTH, np.array([1.2, 3.5]), 2.0)
    assert np.linalg.norm(v) == pytest.approx(2.0)
    assert v[1] < 0 and v[0] > 0  # down, and back towards x = 1.5
    assert nav.move_velocity(Move.STAY, np.array([1.2, 3.5]), 2.0) == pytest.approx([0, 0])
    centred = nav.move_velocity(Move.EAST, np.array([2.0, 1.5]), 1.0)
    assert centred == pytest.approx([1.0, 0.0])


def test_positions_in_blocked_cells_map_to_the_nearest_free_one(worlds) -> None:
    nav = NavigationGrid(worlds["open"].arena)
    corner = nav.cell_of(np.array([0.01, 0.01]))
    assert corner >= 0
    assert np.linalg.norm(nav.free_centres_m[corner] - [0.0, 0.0]) < 1.5


# -- the same tables as scipy's, which navigation.py no longer imports ---------------------


def _scipy_distances(nav: NavigationGrid) -> np.ndarray:
    """What navigation.py computed before: Dijkstra over the move graph, as float32."""
    n = nav.n_free
    src = np.repeat(np.arange(n), 4)
    dst = nav.neighbours[:, 1:].ravel()
    keep = dst >= 0
    graph = coo_matrix((np.full(int(keep.sum()), nav.cell_m), (src[keep], dst[keep])),
                       shape=(n, n)).tocsr()
    return shortest_path(graph, method="D", directed=False,
                         unweighted=False).astype(np.float32)


def _assert_as_scipy(nav: NavigationGrid, blocked: np.ndarray) -> None:
    distances = _scipy_distances(nav)
    assert nav.distance_m.dtype == distances.dtype
    np.testing.assert_array_equal(nav.distance_m, distances)  # inf included, every bit
    _, (rows, cols) = ndimage.distance_transform_edt(blocked, return_indices=True)
    mine_rows, mine_cols = nearest_free_cells(blocked)
    np.testing.assert_array_equal(mine_rows, rows)  # ties included
    np.testing.assert_array_equal(mine_cols, cols)


@pytest.mark.parametrize("name", ["classic", "corridors", "open", "small", "warren"])
def test_every_bundled_world_gets_scipys_tables(worlds, name: str) -> None:
    assert set(worlds) == {"classic", "corridors", "open", "small", "warren"}  # all of them
    arena = worlds[name].arena
    _assert_as_scipy(NavigationGrid(arena), arena.blocked)


#: Cell edges whose multiples are not all exact in binary (0.1 · 3 != 0.3), and exact ones.
CELL_EDGES_M = [1.0, 0.5, 0.1, 0.3, 1 / 3, 0.45, 0.7, 2.5, 0.37]


@st.composite
def _grids(draw: st.DrawFn) -> tuple[np.ndarray, float]:
    ny = draw(st.integers(1, 14))
    nx = draw(st.integers(1, 14))
    density = draw(st.sampled_from([0.0, 0.1, 0.3, 0.5, 0.7, 0.9]))
    seed = draw(st.integers(0, 2**32 - 1))
    blocked = np.random.default_rng(seed).random((ny, nx)) < density
    blocked[draw(st.integers(0, ny - 1)), draw(st.integers(0, nx - 1))] = False  # one free
    return blocked, draw(st.sampled_from(CELL_EDGES_M))


@settings(max_examples=150, deadline=None)
@given(_grids())
def test_random_grids_get_scipys_tables(grid: tuple[np.ndarray, float]) -> None:
    # Random occupancy makes plenty of disconnected pieces (inf distances) and of ties
    # between equally near free cells.
    blocked, cell_m = grid
    arena = SimpleNamespace(cell_m=cell_m, blocked=blocked, shape=blocked.shape)
    _assert_as_scipy(NavigationGrid(arena), blocked)


def test_long_paths_keep_dijkstras_sums() -> None:
    # A serpentine corridor: paths of up to ~200 moves. In double precision k additions of
    # 0.1 and k · 0.1 part in the last bit for most k (the float32 tables happen to agree
    # at these lengths); the table follows Dijkstra's additions either way.
    rows = []
    for i in range(15):
        if i % 2 == 0:
            rows.append([False] * 27)
        else:
            wall = [True] * 27
            wall[26 if i % 4 == 1 else 0] = False
            rows.append(wall)
    blocked = np.array(rows)
    for cell_m in (0.1, 0.3, 1 / 3):
        arena = SimpleNamespace(cell_m=cell_m, blocked=blocked, shape=blocked.shape)
        nav = NavigationGrid(arena)
        assert np.isfinite(nav.distance_m).all() and nav.distance_m.max() > 150 * cell_m
        _assert_as_scipy(nav, blocked)
