"""Each scoring rule of the game, on constructed situations."""

from __future__ import annotations

import numpy as np
import pytest

from robopursuit import Simulation
from robopursuit.game import Game, GameEvents, GameStep
from robopursuit.world import parse_world

# Two rooms: pellets at x = 2.5 and 3.5; a power pellet at 5.5 and a pursuer at 7.5. The
# rooms are walled off from each other on purpose (the tests place the robots), which the
# world validation warns about.
pytestmark = pytest.mark.filterwarnings("ignore::robopursuit.world.WorldWarning")
WORLD = '''
[arena]
map = """
%%%%%%%%%%
%P..%o G %
%%%%%%%%%%
"""
[evader]
max_speed_mps = 2.0
[game]
time_limit_s = 1.0
'''


@pytest.fixture
def world():
    return parse_world(WORLD, "<game>")


def positions(world, evader, pursuer=(7.5, 1.5)):
    p = np.zeros((world.n_robots, 2))
    p[world.evader_index] = evader
    p[world.pursuer_indices[0]] = pursuer
    return p


def test_time_penalty_is_one_point_per_move(world) -> None:
    game = Game(world)
    step = game.step(positions(world, (1.5, 1.5)))
    # One move = one cell at top speed = 0.5 s; a 0.1 s step costs 0.2 points.
    assert world.move_time_s == pytest.approx(0.5)
    assert step.score_delta == pytest.approx(-0.2)
    assert not step.terminated and step.outcome is None


def test_pellet_is_ten_points_and_eaten_once(world) -> None:
    game = Game(world)
    step = game.step(positions(world, (2.5, 1.6)))
    assert step.events.pellets_eaten == (0,)
    assert step.score_delta == pytest.approx(10 - 0.2)
    again = game.step(positions(world, (2.5, 1.6)))
    assert again.events.pellets_eaten == () and again.score_delta == pytest.approx(-0.2)


def test_pellet_needs_the_centre_within_the_evader_radius(world) -> None:
    game = Game(world)
    assert game.step(positions(world, (2.5 + 0.36, 1.5))).events.pellets_eaten == ()


def test_clearing_the_board_wins_500(world) -> None:
    game = Game(world)
    game.step(positions(world, (2.5, 1.5)))
    step = game.step(positions(world, (3.5, 1.5)))
    assert step.terminated and step.outcome == "cleared"
    assert step.score_delta == pytest.approx(10 + 500 - 0.2)
    assert step.score == pytest.approx(2 * 10 + 500 - 0.4)
    with pytest.raises(RuntimeError):
        game.step(positions(world, (3.5, 1.5)))


def test_capture_costs_500_and_ends(world) -> None:
    game = Game(world)
    step = game.step(positions(world, (6.9, 1.5), (7.5, 1.5)))  # 0.6 m < 0.7 m radii sum
    assert step.terminated and step.outcome == "captured"
    assert step.events.captured_by == world.pursuer_indices[0]
    assert step.score_delta == pytest.approx(-500 - 0.2)
    np.testing.assert_allclose(step.rewards(tuple(r.role for r in world.robots)),
                               [500.2, -500.2])


@pytest.mark.parametrize("delta", [-500.2, 10.0 - 0.2, 0.0, -0.0, 1e-300])
def test_rewards_are_the_delta_for_the_evader_and_its_negative_for_pursuers(delta) -> None:
    roles = ("pursuer", "evader", "pursuer")
    rewards = GameStep(delta, 0.0, GameEvents(), False, False, None).rewards(roles)
    expected = np.array([-delta, delta, -delta])  # the definition, sign bits included
    assert rewards.tobytes() == expected.tobytes()
    assert rewards.flags.writeable  # a new array each time, not the cached signs
    assert list(GameStep(delta, 0.0, GameEvents(), False, False, None).rewards(
        list(roles))) == list(rewards)  # any sequence of roles


def test_no_capture_just_outside_contact(world) -> None:
    game = Game(world)
    assert not game.step(positions(world, (6.79, 1.5), (7.5, 1.5))).terminated


def test_power_pellet_scares_and_slows_then_wears_off(world) -> None:
    game = Game(world)
    step = game.step(positions(world, (5.5, 1.5)))
    assert step.events.power_pellets_eaten == (0,)
    p = world.pursuer_indices[0]
    assert game.scared_s[p] == pytest.approx(world.game.scared_time_s)
    assert game.max_speeds_mps()[p] == pytest.approx(0.5 * world.robots[p].max_speed_mps)
    assert game.max_speeds_mps()[world.evader_index] == world.robots[-1].max_speed_mps


def test_touching_a_scared_pursuer_gives_200_and_respawns_it() -> None:
    text = WORLD.replace("time_limit_s = 1.0", "time_limit_s = 30.0")
    sim = Simulation(parse_world(text, "<game>"), seed=0)
    world = sim.world
    p, e = world.pursuer_indices[0], world.evader_index
    sim.game.scared_s[p] = 5.0
    sim.physics.place(e, np.array([6.5, 1.5]))
    sim.physics.place(p, np.array([7.0, 1.5]))
    rec = sim.step({e: np.zeros(2), p: np.zeros(2)})
    assert rec.game.events.pursuers_eaten == (p,)
    assert rec.game.score_delta == pytest.approx(200 - 0.2)
    assert not rec.done and rec.scared_s[p] == 0
    assert rec.positions_m[p] == pytest.approx(world.robots[p].start_m)


def test_time_limit_truncates(world) -> None:
    game = Game(world)
    steps = [game.step(positions(world, (1.5, 1.5))) for _ in range(10)]
    assert [s.truncated for s in steps] == [False] * 9 + [True]
    assert steps[-1].outcome == "timeout" and not steps[-1].terminated


def test_pursuers_share_the_negative_reward(worlds) -> None:
    sim = Simulation(worlds["classic"], seed=0)
    rec = sim.step()
    ev = sim.world.evader_index
    assert rec.rewards[ev] == pytest.approx(rec.game.score_delta)
    for p in sim.world.pursuer_indices:
        assert rec.rewards[p] == pytest.approx(-rec.game.score_delta)
