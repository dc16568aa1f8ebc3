"""The baselines behave like the Berkeley agents they copy."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from robopursuit import Simulation
from robopursuit.controllers import (
    EVADER_FACTORIES,
    PURSUER_FACTORIES,
    ControllerContext,
    DirectionalPursuer,
    GreedyEvader,
)
from robopursuit.estimation import truth_beliefs
from robopursuit.navigation import Move
from robopursuit.world import EVADER_CONTROLLERS, PURSUER_CONTROLLERS, parse_world

CROSS = '''
[arena]
map = """
%%%%%%%
%%%.%%%
%.....%
%%%G%%%
%%%P%%%
%%%.%%%
%%%%%%%
"""
'''


def test_registries_match_the_world_vocabulary() -> None:
    assert set(PURSUER_FACTORIES) == set(PURSUER_CONTROLLERS)
    assert set(EVADER_FACTORIES) == set(EVADER_CONTROLLERS)


def observation_at(sim: Simulation, index: int, positions: np.ndarray):
    for i, p in enumerate(positions):
        sim.physics.place(i, p)
    sim.own = sim.sensor.own_state(positions, np.zeros_like(positions))
    rec = sim.record
    sim.record = dataclasses.replace(rec, beliefs=truth_beliefs(positions,
                                                                np.zeros_like(positions)))
    return sim.observation(index)


def test_directional_distribution_is_berkeleys() -> None:
    world = parse_world(CROSS, "<cross>")
    sim = Simulation(world, seed=0)
    ctx = ControllerContext(world, sim.navigation, 0)
    ghost = DirectionalPursuer(ctx, greed=0.8)
    # Pursuer at the junction (3.5, 4.5), evader straight south: best move is SOUTH,
    # legal moves are N, S, E, W.
    obs = observation_at(sim, 0, np.array([[3.5, 4.5], [3.5, 2.5]]))
    ghost.reset(np.random.default_rng(1))
    cell = sim.navigation.cell_of(obs.position_m)
    counts = np.bincount([ghost.choose(obs, int(cell)) for _ in range(20000)], minlength=5)
    p = counts / counts.sum()
    assert p[Move.SOUTH] == pytest.approx(0.8 + 0.2 / 4, abs=0.015)
    for m in (Move.NORTH, Move.EAST, Move.WEST):
        assert p[m] == pytest.approx(0.05, abs=0.01)
    # Scared: the best move is the one that lengthens the path (north, away).
    sim.game.scared_s[0] = 3.0
    sim.record = dataclasses.replace(sim.record, scared_s=sim.game.scared_s.copy())
    obs = sim.observation(0)
    counts = np.bincount([ghost.choose(obs, int(cell)) for _ in range(4000)], minlength=5)
    assert counts[Move.SOUTH] / 4000 < 0.1


def test_greedy_evader_heads_for_the_nearest_pellet_and_flees(worlds) -> None:
    world = worlds["classic"]
    sim = Simulation(world, seed=0)
    e = world.evader_index
    ctx = ControllerContext(world, sim.navigation, e)
    evader = GreedyEvader(ctx, danger_radius_m=3.0)
    evader.reset(np.random.default_rng(0))
    positions = np.array([r.start_m for r in world.robots], dtype=float)
    positions[e] = [1.5, 1.5]  # bottom-left corner; pellets at (2.5, 1.5) and (1.5, 2.5)
    far = np.array([[17.5, 9.5], [18.5, 9.5], [17.5, 7.5], [18.5, 7.5]])
    positions[list(world.pursuer_indices)] = far
    obs = observation_at(sim, e, positions)
    cell = int(sim.navigation.cell_of(obs.position_m))
    assert {evader.choose(obs, cell) for _ in range(50)} <= {Move.EAST, Move.NORTH}
    # A pursuer right to the east: flee north.
    positions[world.pursuer_indices[0]] = [3.5, 1.5]
    obs = observation_at(sim, e, positions)
    assert {evader.choose(obs, cell) for _ in range(50)} == {Move.NORTH}


def test_omniscient_pursuers_see_the_truth(worlds) -> None:
    world = worlds["small"].with_overrides(pursuers={"controller": "omniscient"},
                                           sensor={"dropout_prob": 1.0})
    sim = Simulation(world, seed=0)
    sim.step()
    obs = sim.observation(0)
    np.testing.assert_array_equal(obs.beliefs.mean_m[world.evader_index],
                                  sim.record.positions_m[world.evader_index])
    # With every measurement dropped, the directional ghosts' raw belief stays the prior,
    # but omniscient ones still catch the evader more often than blind directional ones.
    blind = worlds["small"].with_overrides(sensor={"dropout_prob": 1.0})
    omni = np.mean([Simulation(world, seed=s).run_episode(seed=s).captured for s in range(6)])
    dir_ = np.mean([Simulation(blind, seed=s).run_episode(seed=s).captured for s in range(6)])
    assert omni >= dir_
    assert omni >= 0.5
