"""The PettingZoo adapters: API tests (warnings as errors), AEC conversion, determinism."""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from pettingzoo.utils.conversions import parallel_to_aec

from robopursuit.contract import Decision
from robopursuit.envs import (
    BehaviorParallelEnv,
    MotionParallelEnv,
    pursuit_motion_v0,
    pursuit_v0,
)

with warnings.catch_warnings():
    # `import pettingzoo.test` imports connect_four, which warns about its deprecation.
    warnings.simplefilter("ignore", DeprecationWarning)
    from pettingzoo.test import (
        api_test,
        max_cycles_test,
        parallel_api_test,
        parallel_seed_test,
        render_test,
        seed_test,
    )

CONSTRUCTORS: dict[str, Callable[..., object]] = {"behavior": BehaviorParallelEnv,
                                                  "motion": MotionParallelEnv}
MODULES = {"behavior": pursuit_v0, "motion": pursuit_motion_v0}


@contextlib.contextmanager
def strict_warnings() -> Iterator[None]:
    """Every warning an error, with no filter (PettingZoo's API tests reset with an
    arbitrary option, ``{"options": 1}``, which the envs accept and ignore)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def rollout(env, seed: int, steps: int) -> list[tuple]:
    """Every return value of `steps` steps with seeded random actions (new episodes reset
    without a seed, so the generator's stream continues)."""
    obs, infos = env.reset(seed=seed)
    for k, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(seed + k)
    out: list[tuple] = [(obs, infos)]
    for _ in range(steps):
        if not env.agents:
            obs, infos = env.reset()
            out.append((obs, infos))
        actions = {a: env.action_space(a).sample() for a in env.agents}
        out.append(env.step(actions))
    return out


def assert_same(a, b) -> None:
    assert len(a) == len(b)
    for xa, xb in zip(a, b, strict=True):
        for da, db in zip(xa, xb, strict=True):
            assert da.keys() == db.keys()
            for agent in da:
                va, vb = da[agent], db[agent]
                if isinstance(va, dict):
                    assert va.keys() == vb.keys()
                    for k in va:
                        np.testing.assert_array_equal(va[k], vb[k])
                else:
                    np.testing.assert_array_equal(va, vb)


@pytest.mark.parametrize("level", sorted(CONSTRUCTORS))
def test_both_levels_construct_with_no_arguments(level: str) -> None:
    env = CONSTRUCTORS[level]()
    assert env.world.name == "classic"
    observations, _ = env.reset(seed=0)
    assert set(observations) == set(env.possible_agents)
    for _ in range(20):
        env.step({a: env.action_space(a).sample() for a in env.agents})


@pytest.mark.parametrize(("level", "world", "kwargs"), [
    ("motion", None, {}),  # no arguments: the default world, classic
    ("behavior", "small", {}),
    ("motion", "corridors", {"action_type": "continuous", "estimator": "raw",
                             "sensor_noise": 2.0}),
    ("behavior", "corridors", {"estimator": "raw", "sensor_noise": 2.0}),
])
def test_parallel_api_test_passes(level: str, world: str | None, kwargs: dict) -> None:
    env = CONSTRUCTORS[level]() if world is None else CONSTRUCTORS[level](world, **kwargs)
    with strict_warnings():
        parallel_api_test(env, num_cycles=1000)


@pytest.mark.parametrize("level", sorted(CONSTRUCTORS))
def test_the_aec_conversion_passes_api_test(level: str) -> None:
    env = parallel_to_aec(CONSTRUCTORS[level]("small"))
    with strict_warnings():
        # A recommendation that does not fit a game of two roles: a pursuer's features
        # differ from the evader's, and so do their sizes (`shared_spaces` pads them).
        warnings.filterwarnings("ignore", message="Agents have different observation space")
        warnings.filterwarnings("ignore", message="Observations are different shapes")
        api_test(env, num_cycles=1000)


@pytest.mark.parametrize("level", sorted(CONSTRUCTORS))
def test_same_seed_same_rollout_over_many_steps(level: str) -> None:
    a = rollout(CONSTRUCTORS[level]("small"), seed=4, steps=700)
    b = rollout(CONSTRUCTORS[level]("small"), seed=4, steps=700)
    assert_same(a, b)
    assert sum(len(x) == 2 for x in a) >= 2, "the rollout should cross an episode end"
    c = rollout(CONSTRUCTORS[level]("small"), seed=5, steps=40)
    assert any(not np.array_equal(x[0]["evader_0"], y[0]["evader_0"])
               for x, y in zip(a[1:41], c[1:41], strict=True))


def test_agents_are_the_world_robots_and_spaces_are_cached() -> None:
    env = MotionParallelEnv("corridors")
    assert env.possible_agents == ["pursuer_0", "pursuer_1", "pursuer_2", "evader_0"]
    assert env.robot_names == {"pursuer_0": "pursuer_0", "pursuer_1": "pursuer_1",
                               "pursuer_2": "pursuer_2", "evader_0": "evader"}
    for agent in env.possible_agents:
        assert env.observation_space(agent) is env.observation_space(agent)
        assert env.action_space(agent) is env.action_space(agent)
        assert len(env.observation_names[agent]) == env.observation_space(agent).shape[0]


def test_every_agent_leaves_when_the_episode_ends_and_rewards_are_zero_sum() -> None:
    env = MotionParallelEnv("small")
    env.reset(seed=1)
    steps = 0
    while env.agents:
        actions = {a: env.action_space(a).sample() for a in env.agents}
        _, rewards, terminations, truncations, infos = env.step(actions)
        steps += 1
        assert rewards["evader_0"] == pytest.approx(-rewards["pursuer_0"])
        assert rewards["pursuer_0"] == rewards["pursuer_1"]
    assert all(terminations.values()) or all(truncations.values())
    assert infos["evader_0"]["outcome"] in ("captured", "cleared", "timeout")
    assert steps == infos["evader_0"]["step"]


@pytest.mark.parametrize("level", sorted(CONSTRUCTORS))
def test_state_is_the_true_global_state_in_its_space(level: str) -> None:
    """`state()` for centralized training: every robot's true state, the scare timers,
    the time and the board, inside `state_space`, through a whole episode."""
    env = CONSTRUCTORS[level]("small")
    env.reset(seed=2)
    assert len(env.state_names) == env.state_space.shape[0]
    world, size = env.world, np.array([env.world.arena.width_m, env.world.arena.height_m])
    while True:
        state = env.state()
        assert state.dtype == np.float32 and env.state_space.contains(state)
        rec = env.sim.record
        named = dict(zip(env.state_names, state.tolist(), strict=True))
        for i, robot in enumerate(world.robots):
            xy = np.array([named[f"{robot.name}.x"], named[f"{robot.name}.y"]])
            np.testing.assert_allclose(xy * size, rec.positions_m[i], atol=1e-5)
        assert named["time"] == pytest.approx(rec.time_s / world.game.time_limit_s)
        assert sum(named[f"pellet_{k}"] for k in range(len(world.arena.pellets_m))) \
            == rec.pellets_left.sum()
        if not env.agents:
            break
        env.step({a: env.action_space(a).sample() for a in env.agents})


def test_step_needs_an_action_for_every_live_agent() -> None:
    env = MotionParallelEnv("small")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="missing"):
        env.step({"evader_0": 0})


def test_rgb_array_render() -> None:
    env = MotionParallelEnv("corridors", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.shape[1] > frame.shape[0]
    assert MotionParallelEnv("small").render() is None


def test_behavior_agents_choose_from_their_role_list(worlds) -> None:
    env = BehaviorParallelEnv(worlds["small"], behaviors={"evader": ["flee", "collect"]})
    assert env.behavior_names["evader_0"] == ("flee", "collect")
    pursuer_list = tuple(worlds["small"].params["behaviors"]["pursuer"])
    assert env.behavior_names["pursuer_0"] == pursuer_list
    assert env.action_space("evader_0").n == 2
    env.reset(seed=0)
    assert env.observation_names["evader_0"][-1] == "bias"
    _, _, _, _, infos = env.step({"pursuer_0": 0, "pursuer_1": 1, "evader_0": 1})
    assert [infos[a]["behavior"] for a in env.possible_agents] == ["chase", "intercept",
                                                                    "collect"]
    assert env.sim.record.decisions[2] == Decision("collect")
    with pytest.raises(ValueError, match="roles"):
        BehaviorParallelEnv("small", behaviors={"ghost": ["chase"]})


@pytest.mark.parametrize("level", sorted(MODULES))
def test_the_module_style_envs_pass_every_pettingzoo_test(level: str) -> None:
    """`pursuit_v0` / `pursuit_motion_v0`: PettingZoo's API (parallel and AEC), seed,
    max-cycles and render tests, warnings as errors; shared spaces need no filters."""
    mod = MODULES[level]
    assert mod.raw_env is CONSTRUCTORS[level]
    with strict_warnings():
        parallel_api_test(mod.parallel_env(world="small"), num_cycles=300)
        api_test(mod.env(world="small"), num_cycles=300)
        parallel_seed_test(lambda: mod.parallel_env(world="small"))
        seed_test(lambda: mod.env(world="small"), num_cycles=100)
        max_cycles_test(mod)
        render_test(lambda render_mode=None: mod.env(world="small", render_mode=render_mode))


@pytest.mark.parametrize("level", sorted(MODULES))
def test_max_cycles_truncates_every_agent(level: str) -> None:
    env = MODULES[level].parallel_env(world="small", max_cycles=7)
    env.reset(seed=0)
    steps = 0
    while env.agents:
        _, _, terminations, truncations, infos = env.step(
            {a: env.action_space(a).sample() for a in env.agents})
        steps += 1
    assert not any(terminations.values()), "captured within 7 steps: pick another seed"
    assert all(truncations.values()) and steps == 7
    assert infos["evader_0"]["step"] == 7 * env.hold_steps
    with pytest.raises(ValueError, match="max_cycles"):
        MODULES[level].parallel_env(world="small", max_cycles=0)


@pytest.mark.parametrize("level", sorted(MODULES))
def test_shared_spaces_give_every_agent_one_space_with_a_role_entry(level: str) -> None:
    own = CONSTRUCTORS[level]("small")
    env = MODULES[level].parallel_env(world="small")
    assert env.shared_spaces and not own.shared_spaces
    first = env.possible_agents[0]
    for agent in env.possible_agents:  # one object each, as SuperSuit asks
        assert env.observation_space(agent) is env.observation_space(first)
        assert env.action_space(agent) is env.action_space(first)
    observations, _ = env.reset(seed=3)
    own_observations, _ = own.reset(seed=3)
    for agent, vector in observations.items():
        assert env.observation_names[agent][0] == "role"
        assert vector[0] == (1.0 if agent.startswith("evader") else 0.0)
        size = own.observation_space(agent).shape[0]
        np.testing.assert_array_equal(vector[1:1 + size], own_observations[agent])
        assert not vector[1 + size:].any()
        assert len(env.observation_names[agent]) == vector.shape[0]


def test_a_padded_behavior_action_carries_out_the_first_behavior_and_is_masked() -> None:
    env = pursuit_v0.parallel_env(world="small", behaviors={"evader": ["flee", "collect"]})
    n = env.action_space("evader_0").n
    assert n == len(env.behavior_names["pursuer_0"]) > 2
    _, infos = env.reset(seed=0)
    assert infos["evader_0"]["action_mask"].dtype == np.int8
    assert not infos["evader_0"]["action_mask"][2:].any()
    _, _, _, _, infos = env.step({"pursuer_0": 0, "pursuer_1": 0, "evader_0": n - 1})
    assert infos["evader_0"]["behavior"] == "flee"
    with pytest.raises(ValueError, match="evader_0"):
        env.step({"pursuer_0": 0, "pursuer_1": 0, "evader_0": n})


def test_hold_steps_carry_the_behaviors_out_and_sum_the_rewards() -> None:
    held = BehaviorParallelEnv("small", hold_steps=4)
    single = BehaviorParallelEnv("small")
    held.reset(seed=2)
    single.reset(seed=2)
    actions = {"pursuer_0": 0, "pursuer_1": 1, "evader_0": 0}
    _, held_rewards, _, _, held_infos = held.step(actions)
    total = dict.fromkeys(actions, 0.0)
    for _ in range(4):
        _, rewards, _, _, infos = single.step(actions)
        total = {a: total[a] + rewards[a] for a in actions}
    assert held_infos["evader_0"]["step"] == 4
    assert held_rewards == pytest.approx(total)
    np.testing.assert_array_equal(held_infos["evader_0"]["positions_m"],
                                  infos["evader_0"]["positions_m"])
    assert held.metadata["render_fps"] == pytest.approx(single.metadata["render_fps"] / 4)
    with pytest.raises(ValueError, match="hold_steps"):
        BehaviorParallelEnv("small", hold_steps=0)


def test_reset_options_are_accepted_and_ignored_without_a_warning() -> None:
    """PettingZoo's convention (its own API tests pass an arbitrary option): the same
    episode as without options, and no warning at all (`-W error` CI passes)."""
    with_options, without = MotionParallelEnv("small"), MotionParallelEnv("small")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        obs, _ = with_options.reset(seed=0, options={"sim_seed": 3, "options": 1})
    plain, _ = without.reset(seed=0)
    assert obs.keys() == plain.keys()
    for agent in obs:
        np.testing.assert_array_equal(obs[agent], plain[agent])
