"""Path distances and the five moves."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse.csgraph import shortest_path

from robopursuit.navigation import Move, NavigationGrid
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
