"""Commands are checked where they enter the simulation (STYLE rule 18): the Python API's
`Simulation.step` and every env. A bad command is one error naming the robot and the
value, before anything moves; never a NaN state, never a game verdict."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from robopursuit import CommandError, Simulation
from robopursuit.envs import BehaviorParallelEnv, MotionParallelEnv
from robopursuit.navigation import Move


@pytest.fixture(scope="module")
def sim() -> Simulation:
    return Simulation.from_world("small", seed=0)


@pytest.mark.parametrize(("commands", "match"), [
    ({0: np.array([np.nan, 0.0])}, r"robot 0 \(pursuer_0\).*nan"),
    ({2: (0.0, np.inf)}, r"robot 2 \(evader\).*inf"),
    ({0: [1.0, 2.0, 3.0]}, r"robot 0 \(pursuer_0\).*\[1.0, 2.0, 3.0\]"),
    ({0: "north"}, r"robot 0 .*'north'"),
    ({0: 7}, r"robot 0 \(pursuer_0\): move 7 is not one of the five"),
    ({0: -1}, r"move -1"),
    ({0: 1.5}, r"command 1.5"),
    ({99: int(Move.NORTH)}, r"no robot 99.*0 \(pursuer_0\)"),
    ({-1: int(Move.NORTH)}, r"no robot -1"),
    ({"evader": int(Move.NORTH)}, r"no robot 'evader'"),
])
def test_a_bad_command_is_one_error_naming_the_robot_and_nothing_moves(
        sim: Simulation, commands: dict, match: str) -> None:
    before = sim.reset(seed=3)
    with pytest.raises(CommandError, match=match):
        sim.step(commands)
    assert sim.record is before  # refused before any robot decided or moved
    sim.step()  # and the episode goes on
    assert np.isfinite(sim.record.positions_m).all()


def test_tuples_lists_and_arrays_are_velocities_and_integers_moves(sim: Simulation) -> None:
    """The manual says "move or velocity": every spelling of one gives the same step."""
    steps = []
    for command in ((1.0, 0.5), [1.0, 0.5], np.array([1.0, 0.5], dtype=np.float32)):
        sim.reset(seed=4)
        steps.append(sim.step({0: command}).positions_m)
    for other in steps[1:]:
        np.testing.assert_array_equal(other, steps[0])
    moves = []
    for move in (Move.EAST, 3, np.int64(3), np.array(3)):
        sim.reset(seed=4)
        rec = sim.step({0: move})
        assert rec.moves[0] == 3
        moves.append(rec.positions_m)
    for other in moves[1:]:
        np.testing.assert_array_equal(other, moves[0])


@pytest.mark.parametrize("env_id", ["robopursuit/PursuerMotion-v0",
                                    "robopursuit/EvaderMotion-v0"])
@pytest.mark.parametrize("action", [[np.nan, 0.0], [0.0, np.inf], [1.5, 0.0], [0.2]])
def test_a_continuous_action_outside_the_box_is_an_error_not_a_win(env_id: str,
                                                                    action: list) -> None:
    env = gym.make(env_id, world="small", action_type="continuous").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match=rf"{env.robot}: a continuous motion action .*"
                                         r"\[-1, 1\]"):
        env.step(np.array(action, dtype=np.float32))
    assert env.sim.record.step == 0 and np.isfinite(env.sim.record.positions_m).all()


@pytest.mark.parametrize(("env_id", "action"), [
    ("robopursuit/PursuerMotion-v0", 5), ("robopursuit/PursuerMotion-v0", 1.0),
    ("robopursuit/PursuerMotion-v0", np.nan), ("robopursuit/Pursuer-v0", -1),
    ("robopursuit/Pursuer-v0", 2.5),
])
def test_a_discrete_action_must_be_an_integer_of_the_space(env_id: str, action: object) -> None:
    env = gym.make(env_id, world="small").unwrapped
    env.reset(seed=0)
    assert not env.action_space.contains(action)
    with pytest.raises(ValueError, match=rf"{env.robot}: a .* action is"):
        env.step(action)


@pytest.mark.parametrize(("env", "bad"), [
    (lambda: MotionParallelEnv(world="small", action_type="continuous"), np.array([np.nan, 0])),
    (lambda: MotionParallelEnv(world="small"), 9),
    (lambda: BehaviorParallelEnv(world="small"), 0.5),
])
def test_parallel_envs_name_the_agent_of_a_bad_action(env, bad: object) -> None:
    env = env()
    env.reset(seed=0)
    actions = {a: env.action_space(a).sample() for a in env.agents}
    actions["evader"] = bad
    with pytest.raises(ValueError, match="evader"):
        env.step(actions)
