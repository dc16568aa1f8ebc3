"""Behaviors: the registry matches the world's names, every behavior makes a legal move
from random states, the simple ones move the way their definition says, and each plays a
whole episode."""

from __future__ import annotations

import numpy as np
import pytest

from robopursuit.behaviors import BEHAVIORS, BehaviorSet
from robopursuit.controllers import ControllerContext, Observation
from robopursuit.estimation import Beliefs, truth_beliefs
from robopursuit.learning import BehaviorController
from robopursuit.navigation import Move, NavigationGrid
from robopursuit.simulation import Simulation
from robopursuit.world import EVADER_BEHAVIORS, PURSUER_BEHAVIORS, WorldError, parse_world


def test_registry_matches_the_world_names() -> None:
    assert tuple(BEHAVIORS["pursuer"]) == PURSUER_BEHAVIORS
    assert tuple(BEHAVIORS["evader"]) == EVADER_BEHAVIORS


def _world_text(behaviors: str) -> str:
    return f'''
[arena]
map = """
%%%%%%
%P..G%
%%%%%%
"""
[behaviors]
{behaviors}
'''


def test_world_names_are_validated() -> None:
    w = parse_world(_world_text('pursuer = ["chase", "patrol"]'))
    assert w.params["behaviors"]["pursuer"] == ["chase", "patrol"]
    with pytest.raises(WorldError, match=r"unknown name 'sprint'.*known names are 'chase'"):
        parse_world(_world_text('pursuer = ["chase", "sprint"]'))
    with pytest.raises(WorldError, match="listed twice"):
        parse_world(_world_text('evader = ["flee", "flee"]'))
    with pytest.raises(WorldError, match="non-empty list"):
        parse_world(_world_text("evader = []"))
    with pytest.raises(WorldError, match="non-empty list"):
        parse_world(_world_text('evader = "flee"'))


def test_unknown_name_in_a_set_is_an_error(small) -> None:
    nav = NavigationGrid(small.arena)
    with pytest.raises(ValueError, match="unknown pursuer behavior 'flee'"):
        BehaviorSet(small, nav, small.pursuer_indices[0], ["chase", "flee"])


def _obs(world, nav, rng, index, scared=False):
    n = world.n_robots
    cells = rng.choice(nav.n_free, size=n, replace=False)
    pos = nav.free_centres_m[cells]
    vel = rng.normal(scale=1.5, size=(n, 2))
    beliefs = truth_beliefs(pos, vel)
    scared_s = np.zeros(n)
    if scared:
        scared_s[list(world.pursuer_indices)] = world.game.scared_time_s
    pellets = rng.random(len(world.arena.pellets_m)) < 0.5
    pellets[rng.integers(len(pellets))] = True
    power = rng.random(len(world.arena.power_pellets_m)) < 0.5
    return Observation(index, world.robots[index].role, pos[index], vel[index], beliefs,
                       pellets, power, scared_s, world.robots[index].max_speed_mps, 1.0)


@pytest.mark.parametrize("name", ["small", "classic", "open", "corridors", "warren"])
def test_every_behavior_makes_a_legal_move(worlds, name) -> None:
    world = worlds[name]
    nav = NavigationGrid(world.arena)
    rng = np.random.default_rng(5)
    for index in (world.pursuer_indices[0], world.evader_index):
        role = world.robots[index].role
        bs = BehaviorSet(world, nav, index, list(BEHAVIORS[role]))
        for trial in range(15):
            bs.reset(np.random.default_rng(trial))
            obs = _obs(world, nav, rng, index, scared=trial % 3 == 0)
            legal = nav.legal_moves(obs.position_m)
            for b in range(len(bs)):
                move = bs.command(b, obs)
                assert move in list(Move) and legal[move], (bs.names[b], move)


def _line_world():
    # A corridor: the evader is believed east of pursuer 0 with pellets on both sides.
    return parse_world('''
[arena]
map = """
%%%%%%%%%%%%
%...G.P...G%
%%%%%%%%%%%%
"""
''')


def test_chase_and_retreat_move_towards_and_away() -> None:
    world = _line_world()
    nav = NavigationGrid(world.arena)
    p = world.pursuer_indices[0]  # the western G
    pos = np.array([r.start_m for r in world.robots], dtype=float)
    n = world.n_robots
    obs = Observation(p, "pursuer", pos[p], np.zeros(2), truth_beliefs(pos, np.zeros((n, 2))),
                      np.ones(len(world.arena.pellets_m), bool), np.zeros(0, bool),
                      np.zeros(n), 2.0, 0.0)
    bs = BehaviorSet(world, nav, p, ["chase", "retreat", "intercept", "cut-off", "flank"])
    assert bs.command(0, obs) == Move.EAST
    assert bs.command(1, obs) == Move.WEST
    for b in (2, 3, 4):  # a standing evader in a corridor: all of them close in
        assert bs.command(b, obs) == Move.EAST


def test_behaviors_steer_by_the_mode_of_a_bimodal_grid_belief() -> None:
    """The evader is believed in one of two dead ends, a little more likely the western
    one. The belief's mean lies east of the pursuer, between the modes, where the evader
    is believed not to be; chase heads west, for the more probable end."""
    world = _line_world()
    nav = NavigationGrid(world.arena)
    p, e = world.pursuer_indices[0], world.evader_index  # p: the western G, at x cell 4
    pos = np.array([r.start_m for r in world.robots], dtype=float)
    n, (ny, nx), cell = world.n_robots, world.arena.shape, world.arena.cell_m
    row = int(pos[p, 1] / cell)
    mass = np.zeros((n, n, ny, nx))
    for i in range(n):
        for j in range(n):
            mass[i, j, row, int(pos[j, 0] / cell)] = 1.0
    mass[p, e, row] = 0.0
    mass[p, e, row, 1], mass[p, e, row, 10] = 0.55, 0.45
    mean = np.broadcast_to(pos, (n, n, 2)).copy()
    mean[p, e, 0] = (0.55 * 1.5 + 0.45 * 10.5) * cell
    beliefs = Beliefs(mean, np.zeros((n, n, 2)), np.tile(np.eye(2), (n, n, 1, 1)), mass, cell)
    assert mean[p, e, 0] > pos[p, 0] and beliefs.point_m[p, e, 0] < pos[p, 0]
    obs = Observation(p, "pursuer", pos[p], np.zeros(2), beliefs,
                      np.ones(len(world.arena.pellets_m), bool), np.zeros(0, bool),
                      np.zeros(n), 2.0, 0.0)
    bs = BehaviorSet(world, nav, p, ["chase", "retreat"])
    assert bs.command(0, obs) == Move.WEST
    assert bs.command(1, obs) == Move.EAST


def test_evader_behaviors_in_a_corridor() -> None:
    world = _line_world()
    nav = NavigationGrid(world.arena)
    e = world.evader_index
    pos = np.array([r.start_m for r in world.robots], dtype=float)
    n = world.n_robots
    # Only the western pursuer is a threat (the eastern one is scared).
    scared = np.zeros(n)
    scared[world.pursuer_indices[1]] = 5.0
    obs = Observation(e, "evader", pos[e], np.zeros(2), truth_beliefs(pos, np.zeros((n, 2))),
                      np.ones(len(world.arena.pellets_m), bool), np.zeros(0, bool), scared,
                      2.0, 0.0)
    bs = BehaviorSet(world, nav, e, ["collect", "flee", "hunt", "collect-safe"])
    assert bs.command(0, obs) in (Move.EAST, Move.WEST)
    assert bs.command(1, obs) == Move.EAST  # away from the active pursuer
    assert bs.command(2, obs) == Move.EAST  # towards the scared one
    assert bs.command(3, obs) == Move.EAST  # the pellets west are where the pursuer wins


@pytest.mark.parametrize("role", ["pursuer", "evader"])
def test_each_fixed_behavior_plays_an_episode(small, role) -> None:
    nav = NavigationGrid(small.arena)
    indices = small.pursuer_indices if role == "pursuer" else (small.evader_index,)
    for name in small.params["behaviors"][role] + [None]:
        ctrls = {i: BehaviorController(ControllerContext(small, nav, i), name)
                 for i in indices}
        sim = Simulation(small, controllers=ctrls)
        result = sim.run_episode(2)
        assert result.outcome in ("captured", "cleared", "timeout")
        again = Simulation(small, controllers={
            i: BehaviorController(ControllerContext(small, nav, i), name) for i in indices})
        assert again.run_episode(2) == result  # same seed, same episode


def test_flee_and_hide_collect_safely_when_nothing_threatens() -> None:
    world = parse_world('''
[arena]
map = """
%%%%%%%%%%%%%%%
%G........P..G%
%%%%%%%%%%%%%%%
"""
''')
    nav = NavigationGrid(world.arena)
    e = world.evader_index
    pos = np.array([r.start_m for r in world.robots], dtype=float)
    n = world.n_robots
    scared = np.zeros(n)
    scared[world.pursuer_indices[1]] = 5.0  # the eastern one cannot hurt
    obs = Observation(e, "evader", pos[e], np.zeros(2), truth_beliefs(pos, np.zeros((n, 2))),
                      np.ones(len(world.arena.pellets_m), bool), np.zeros(0, bool), scared,
                      2.0, 0.0)
    bs = BehaviorSet(world, nav, e, ["collect-safe", "flee", "hide"])
    # The active pursuer is 9 m away (threat radius 5 m): all three go for the pellets,
    # and the nearest pellets are west of the evader (the eastern ones are fewer).
    moves = {bs.command(b, obs) for b in range(3)}
    assert len(moves) == 1
    # Bring it within 2 m: flee now runs east, away from it.
    pos[world.pursuer_indices[0]] = [8.5, 1.5]
    near = Observation(e, "evader", pos[e], np.zeros(2), truth_beliefs(pos, np.zeros((n, 2))),
                       obs.pellets_left, obs.power_left, scared, 2.0, 0.0)
    assert bs.command(1, near) == Move.EAST


# ----------------------------------------------------------------------------------------
# Searching a spread or stale belief
# ----------------------------------------------------------------------------------------


def _line_distances(n: int) -> np.ndarray:
    cells = np.arange(n, dtype=float)
    return np.abs(cells[:, None] - cells[None, :])


def test_search_goes_for_the_most_mass_per_metre_of_path() -> None:
    from robopursuit.behaviors import assign_search_goals, mass_per_distance

    d = _line_distances(12)  # a corridor of 1 m cells, the searcher in cell 0
    pool = np.eye(12)  # no pooling: each cell's own mass
    mass = np.zeros(12)
    mass[2], mass[10] = 0.3, 0.7
    # 0.3 / (2 + 1) = 0.100 beats 0.7 / (10 + 1) = 0.064: the nearer, smaller mode.
    np.testing.assert_allclose(mass_per_distance(mass, d[0], 1.0)[[2, 10]], [0.1, 0.7 / 11])
    assert assign_search_goals(mass, pool, d, [0], 1.0, 1.0) == [2]
    mass[2], mass[10] = 0.2, 0.8
    # 0.2 / 3 = 0.067 loses to 0.8 / 11 = 0.073: the larger mode is worth the walk.
    assert assign_search_goals(mass, pool, d, [0], 1.0, 1.0) == [10]


def test_two_searchers_split_over_two_modes() -> None:
    from robopursuit.behaviors import assign_search_goals

    d = _line_distances(21)
    pool = np.eye(21)
    mass = np.zeros(21)
    mass[0], mass[20] = 0.6, 0.4
    # Alone, each of the searchers in cells 5 and 6 would go for the larger western mode.
    assert assign_search_goals(mass, pool, d, [5], 1.0, 2.0) == [0]
    assert assign_search_goals(mass, pool, d, [6], 1.0, 2.0) == [0]
    # Together, the one nearer to it takes it, and the other the eastern one.
    assert assign_search_goals(mass, pool, d, [6, 5], 1.0, 2.0) == [20, 0]
    assert assign_search_goals(mass, pool, d, [6, 5], 1.0, 2.0, stop_at=1) == [-1, 0]


def _shafts_world():
    # Two dead-end shafts out of sight of the corridor where the pursuers start.
    return parse_world('''
[arena]
map = """
%%%%%%%%%%%%%%%
%.%%%%%%%%%%%.%
%.%%%%%%%%%%%.%
%.....GG..P...%
%%%%%%%%%%%%%%%
"""
''')


def test_pursuers_search_two_modes_of_a_stale_belief_apart() -> None:
    """The evader was last seen long ago; it is believed at the top of one of the two
    shafts, a little more likely the western one. Both pursuers would go west alone; the
    team splits: the western pursuer goes west, the eastern one east."""
    world = _shafts_world()
    nav = NavigationGrid(world.arena)
    west, east = world.pursuer_indices
    e = world.evader_index
    pos = np.array([r.start_m for r in world.robots], dtype=float)
    n, (ny, nx), cell = world.n_robots, world.arena.shape, world.arena.cell_m
    mass = np.zeros((n, n, ny, nx))
    for i in range(n):
        for j in range(n):
            mass[i, j, int(pos[j, 1] / cell), int(pos[j, 0] / cell)] = 1.0
    top = ny - 2  # the shafts' top row (row 0 is the bottom wall)
    for p in (west, east):
        mass[p, e] = 0.0
        mass[p, e, top, 1], mass[p, e, top, 13] = 0.6, 0.4
    age = np.where(np.eye(n, dtype=bool), 0.0, 30.0)
    beliefs = Beliefs(np.broadcast_to(pos, (n, n, 2)).copy(), np.zeros((n, n, 2)),
                      np.tile(np.eye(2), (n, n, 1, 1)), mass, cell, age_s=age)

    def move(p: int, time_s: float = 40.0) -> int:
        obs = Observation(p, "pursuer", pos[p], np.zeros(2), beliefs,
                          np.ones(len(world.arena.pellets_m), bool), np.zeros(0, bool),
                          np.zeros(n), 2.0, time_s)
        return BehaviorSet(world, nav, p, ["chase"]).command(0, obs)

    assert move(west) == Move.WEST
    assert move(east) == Move.EAST
    # Measured just now, the same belief is a point to head for: its mode, west.
    fresh = Beliefs(beliefs.mean_m, beliefs.velocity_mps, beliefs.cov_m2, mass, cell,
                    age_s=np.zeros((n, n)))
    beliefs = fresh
    assert move(east) == Move.WEST


@pytest.mark.parametrize("estimator", ["ukf", "polar"])
def test_a_never_seen_evader_sends_the_team_searching_not_home(worlds, estimator) -> None:
    """On classic the broad prior of a Gaussian estimator sits at the arena centre, the
    pursuers' start box. Chasing it as a point keeps them home; searching it leaves."""
    world = worlds["classic"]
    nav = NavigationGrid(world.arena)
    starts = np.array([world.robots[p].start_m for p in world.pursuer_indices])
    ctrls = {i: BehaviorController(ControllerContext(world, nav, i), "chase")
             for i in world.pursuer_indices}
    sim = Simulation(world, estimator=estimator, controllers=ctrls)
    rec = sim.reset(0)
    e, pursuers = world.evader_index, list(world.pursuer_indices)
    assert np.isinf(rec.beliefs.age_s[pursuers, e]).all()
    farthest = 0.0
    while rec.time_s < 15.0 and not rec.done:
        rec = sim.step()
        if rec.measurements.seen[pursuers, e].any():
            break
        farthest = max(farthest, float(np.linalg.norm(
            rec.positions_m[pursuers] - starts, axis=1).max()))
    assert rec.measurements.seen[pursuers, e].any() or rec.done  # found within 15 s
    assert farthest > 3.0  # ... after leaving the start box (2 m wide)


@pytest.mark.parametrize("name", ["small", "classic", "corridors"])
def test_search_kernel_matches_its_numpy_reference(worlds, name) -> None:
    world = worlds[name]
    nav = NavigationGrid(world.arena)
    rng = np.random.default_rng(11)
    p = world.pursuer_indices[0]
    bs = BehaviorSet(world, nav, p, ["chase"])
    chase = bs.behaviors[0]
    for trial in range(30):
        obs = _obs(world, nav, rng, p)
        n = world.n_robots
        cov = np.tile(np.eye(2) * rng.uniform(0.1, 30.0), (n, n, 1, 1))
        age = np.where(np.eye(n, dtype=bool), 0.0, rng.uniform(0.0, 20.0))
        b = obs.beliefs  # the pursuer's own row, given to every observer
        beliefs = Beliefs(np.broadcast_to(b.mean_m, (n, n, 2)),
                          np.broadcast_to(b.velocity_mps, (n, n, 2)), cov, age_s=age)
        obs = Observation(p, "pursuer", obs.position_m, obs.velocity_mps, beliefs,
                          obs.pellets_left, obs.power_left, obs.scared_s, 2.0, 20.0)
        bs.memory.reset()
        for cell in rng.choice(nav.n_free, size=trial % 6, replace=False):
            bs.memory.look(int(cell), float(rng.uniform(0.0, 20.0)))
        here = nav.cell_at(*obs.position_m)
        assert chase.search_target(obs, here) == chase.search_target_reference(obs, here)
