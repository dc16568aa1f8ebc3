"""The PettingZoo adapters: API tests (warnings as errors), AEC conversion, determinism."""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np
import pytest
from pettingzoo.utils.conversions import parallel_to_aec

from robopursuit.envs import MotionParallelEnv

with warnings.catch_warnings():
    # `import pettingzoo.test` imports connect_four, which warns about its deprecation.
    warnings.simplefilter("ignore", DeprecationWarning)
    from pettingzoo.test import api_test, parallel_api_test

CONSTRUCTORS: dict[str, Callable[..., object]] = {"motion": MotionParallelEnv}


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
def test_parallel_api_test_passes_with_no_arguments(level: str) -> None:
    env = CONSTRUCTORS[level]()
    assert env.world.name == "classic"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(env, num_cycles=1000)


@pytest.mark.parametrize("level", sorted(CONSTRUCTORS))
def test_parallel_api_test_passes_on_a_non_square_world(level: str) -> None:
    kwargs = {"action_type": "continuous"} if level == "motion" else {}
    env = CONSTRUCTORS[level]("corridors", estimator="raw", sensor_noise=2.0, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(env, num_cycles=1000)


@pytest.mark.parametrize("level", sorted(CONSTRUCTORS))
def test_the_aec_conversion_passes_api_test(level: str) -> None:
    env = parallel_to_aec(CONSTRUCTORS[level]("small"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # The world names its robots pursuer_0, ..., evader; PettingZoo only recommends
        # `<name>_<number>` for every agent, and the evader is one of a kind.
        warnings.filterwarnings("ignore", message="We recommend agents to be named")
        api_test(env, num_cycles=1000)


@pytest.mark.parametrize("level", sorted(CONSTRUCTORS))
def test_same_seed_same_rollout_over_many_steps(level: str) -> None:
    a = rollout(CONSTRUCTORS[level]("small"), seed=4, steps=700)
    b = rollout(CONSTRUCTORS[level]("small"), seed=4, steps=700)
    assert_same(a, b)
    assert sum(len(x) == 2 for x in a) >= 2, "the rollout should cross an episode end"
    c = rollout(CONSTRUCTORS[level]("small"), seed=5, steps=40)
    assert any(not np.array_equal(x[0]["evader"], y[0]["evader"])
               for x, y in zip(a[1:41], c[1:41], strict=True))


def test_agents_are_the_world_robots_and_spaces_are_cached() -> None:
    env = MotionParallelEnv("corridors")
    assert env.possible_agents == ["pursuer_0", "pursuer_1", "pursuer_2", "evader"]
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
        assert rewards["evader"] == pytest.approx(-rewards["pursuer_0"])
        assert rewards["pursuer_0"] == rewards["pursuer_1"]
    assert all(terminations.values()) or all(truncations.values())
    assert infos["evader"]["outcome"] in ("captured", "cleared", "timeout")
    assert steps == infos["evader"]["step"]


def test_step_needs_an_action_for_every_live_agent() -> None:
    env = MotionParallelEnv("small")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="missing"):
        env.step({"evader": 0})
