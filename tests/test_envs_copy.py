"""Every env pickles and deep-copies, and the copy continues bit for bit (STYLE rule 18).

SuperSuit's `concat_vec_envs_v1` pickles the env it is given once per copy; a copy must
play the episode in progress exactly as the original, and replay the original's seeded
episodes; its unseeded resets start a stream of its own, so that vector copies differ.
"""

from __future__ import annotations

import copy
import pickle
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import pytest

import robopursuit.envs  # noqa: F401  (registers the ids)
from robopursuit.envs import ENV_IDS, BehaviorParallelEnv, MotionParallelEnv

COPIES: dict[str, Callable[[object], object]] = {
    "pickle": lambda env: pickle.loads(pickle.dumps(env)),
    "deepcopy": copy.deepcopy,
}
STEPS = 200


def assert_same_values(a: object, b: object) -> None:
    """Equal observations, rewards, flags and infos, arrays compared bit for bit."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys()
        for k in a:
            assert_same_values(a[k], b[k])
    elif isinstance(a, tuple | list):
        assert len(a) == len(b)  # type: ignore[arg-type]
        for x, y in zip(a, b, strict=True):  # type: ignore[call-overload]
            assert_same_values(x, y)
    else:
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
@pytest.mark.parametrize("how", sorted(COPIES))
@pytest.mark.parametrize("after", [0, 37])
def test_a_copied_gymnasium_env_continues_bit_for_bit(env_id: str, how: str,
                                                      after: int) -> None:
    for seed in (0, 1):
        env = gym.make(env_id, world="small")
        env.reset(seed=seed)
        env.action_space.seed(seed)
        actions = [env.action_space.sample() for _ in range(after + STEPS)]
        for action in actions[:after]:
            *_, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        twin = COPIES[how](env)
        assert twin is not env
        for k, action in enumerate(actions[after:]):
            out, twin_out = env.step(action), twin.step(action)
            assert_same_values(out, twin_out)
            if out[2] or out[3]:
                assert_same_values(env.reset(seed=k), twin.reset(seed=k))


def random_actions(env, rng: np.random.Generator) -> dict[str, int]:
    """One random action for each live agent of a parallel env."""
    return {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}


@pytest.mark.parametrize("constructor", [BehaviorParallelEnv, MotionParallelEnv],
                         ids=["behavior", "motion"])
@pytest.mark.parametrize("how", sorted(COPIES))
@pytest.mark.parametrize("after", [0, 37])
def test_a_copied_parallel_env_continues_bit_for_bit(constructor, how: str, after: int) -> None:
    for seed in (0, 1):
        env = constructor("small")
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        for _ in range(after):
            env.step(random_actions(env, rng))
            if not env.agents:
                env.reset()
        twin = COPIES[how](env)
        assert twin.agents == env.agents
        for k in range(STEPS):
            step = random_actions(env, rng)
            assert_same_values(env.step(step), twin.step(step))
            np.testing.assert_array_equal(env.state(), twin.state())
            if not env.agents:
                assert_same_values(env.reset(seed=k), twin.reset(seed=k))


@pytest.mark.parametrize("how", sorted(COPIES))
def test_copies_reset_without_a_seed_play_episodes_of_their_own(how: str) -> None:
    """The copies a vector wrapper makes of one env must not all play the same game."""
    for env in (gym.make("robopursuit/Evader-v0", world="small").unwrapped,
                MotionParallelEnv("small")):
        env.reset(seed=0)
        copies = [COPIES[how](env) for _ in range(3)]
        firsts = [c.reset()[1] for c in (env, *copies)]
        firsts = [f.get("evader_0", f) for f in firsts]
        assert len({f["seed"] for f in firsts}) == 4
