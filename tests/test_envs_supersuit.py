"""The PettingZoo → SuperSuit path: both module-style envs into SuperSuit's vector envs,
as PettingZoo's Stable-Baselines3 tutorial builds them (no padding wrappers needed)."""

from __future__ import annotations

import numpy as np
import pytest

from robopursuit.envs import pursuit_motion_v0, pursuit_v0

ss = pytest.importorskip("supersuit", reason="SuperSuit is in the test extra")

MODULES = {"behavior": pursuit_v0, "motion": pursuit_motion_v0}
COPIES, STEPS = 3, 40


@pytest.mark.parametrize("level", sorted(MODULES))
def test_concat_vec_envs_steps_and_its_copies_play_different_episodes(level: str) -> None:
    env = MODULES[level].parallel_env(world="small")
    env.reset(seed=0)  # as the tutorial does, before the copies are made
    venv = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(env), COPIES,
                                 num_cpus=0, base_class="gymnasium")
    agents = len(env.possible_agents)
    assert venv.num_envs == COPIES * agents
    assert venv.observation_space == env.observation_space("evader_0")
    observations, _ = venv.reset(seed=0)
    assert observations.shape == (COPIES * agents, env.observation_space("evader_0").shape[0])
    rng = np.random.default_rng(0)
    seen = []
    for _ in range(STEPS):
        actions = rng.integers(venv.action_space.n, size=venv.num_envs)
        observations, rewards, *_ = venv.step(actions)
        assert rewards.shape == (venv.num_envs,)
        seen.append(observations.reshape(COPIES, agents, -1))
    seen = np.array(seen)  # (steps, copy, agent, entry)
    for k in range(1, COPIES):
        assert not np.array_equal(seen[:, 0], seen[:, k]), f"copy {k} plays copy 0's game"
    # the role entry, first, tells the shared policy whom it drives
    np.testing.assert_array_equal(seen[0, 0, :, 0], [0.0] * (agents - 1) + [1.0])


@pytest.mark.parametrize("level", sorted(MODULES))
def test_agent_indicator_reads_the_role_from_the_agent_names(level: str) -> None:
    env = ss.agent_indicator_v0(MODULES[level].parallel_env(world="small"), type_only=True)
    observations, _ = env.reset(seed=0)
    size = MODULES[level].parallel_env(world="small").observation_space("evader_0").shape[0]
    assert observations["evader_0"].shape == (size + 2,)  # two types: pursuer, evader
    assert observations["evader_0"][-2:].tolist() != observations["pursuer_0"][-2:].tolist()
