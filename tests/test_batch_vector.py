"""The batched gymnasium vector env: `gym.make_vec(..., "vector_entry_point")`."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_match import check_environments_match
from gymnasium.vector import AutoresetMode

import robopursuit.envs  # noqa: F401  (registers the ids)
from robopursuit.envs.vector import MotionVectorEnv

ID = "robopursuit/PursuerMotion-v0"


def _vec(n: int, **kwargs: object) -> gym.vector.VectorEnv:
    return gym.make_vec(ID, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)


@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
def test_one_world_matches_the_sync_vector_env(action_type: str) -> None:
    """Observations, rewards, flags and infos of gymnasium's own sync vector env of one
    `MotionEnv`, through an autoreset (the small world with truth ends in < 200 steps)."""
    kwargs = {"world": "small", "estimator": "truth", "action_type": action_type}
    a, b = _vec(1, **kwargs), gym.make_vec(ID, num_envs=1, vectorization_mode="sync",
                                            **kwargs)
    assert isinstance(a.unwrapped, MotionVectorEnv)
    assert a.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    check_environments_match(a, b, num_steps=400, seed=3, info_comparison="equivalence")
    a.close()
    b.close()


def test_tiled_worlds_stay_close_to_the_sync_env_and_in_their_spaces() -> None:
    kwargs = {"world": "small", "estimator": "ukf"}
    a, b = _vec(3, **kwargs), gym.make_vec(ID, num_envs=3, vectorization_mode="sync",
                                            **kwargs)
    oa, _ = a.reset(seed=1)
    ob, _ = b.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(60):
        assert a.observation_space.contains(oa)
        np.testing.assert_allclose(oa, ob, atol=1e-6)
        act = rng.integers(0, 5, 3)
        oa, ra, ta, ua, _ = a.step(act)
        ob, rb, tb, ub, _ = b.step(act)
        assert np.array_equal(ra, rb) and np.array_equal(ta, tb) and np.array_equal(ua, ub)


def test_same_seed_same_rollout() -> None:
    def run() -> list[bytes]:
        env = _vec(4, world="small", estimator="ukf")
        obs, _ = env.reset(seed=11)
        out = [obs.tobytes()]
        rng = np.random.default_rng(2)
        for _ in range(80):
            obs, rew, *_ = env.step(rng.integers(0, 5, 4))
            out.append(obs.tobytes() + rew.tobytes())
        env.close()
        return out

    assert run() == run()


def test_bad_actions_name_the_world() -> None:
    env = _vec(3, world="small", estimator="truth")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(3,\) integer array"):
        env.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(ValueError, match=r"\(3,\) integer array"):
        env.step(np.zeros(4, dtype=np.int64))
    with pytest.raises(ValueError, match="world 2: pursuer_0: a discrete motion action"):
        env.step(np.array([0, 1, 9]))
    cont = _vec(2, world="small", estimator="truth", action_type="continuous")
    cont.reset(seed=0)
    with pytest.raises(ValueError, match="world 1: pursuer_0: a continuous motion action"):
        cont.step(np.array([[0.0, 0.0], [np.nan, 0.0]], dtype=np.float32))
    obs, *_ = cont.step(np.array([[2.0, 0.0], [0.5, 0.5]]) / 2)
    assert cont.observation_space.contains(obs)


def test_opponents_by_name_and_objects_refused() -> None:
    env = _vec(2, world="small", estimator="truth", opponents="random")
    env.reset(seed=0)
    env.step(np.array([1, 2]))
    with pytest.raises(ValueError, match="controller names"):
        _vec(2, world="small", opponents={"evader": lambda obs: 0})


def test_default_make_vec_is_batched_and_sync_still_works() -> None:
    env = gym.make_vec(ID, num_envs=2, world="small", estimator="truth")
    assert isinstance(env.unwrapped, MotionVectorEnv)
    sync = gym.make_vec("robopursuit/EvaderMotion-v0", num_envs=2, vectorization_mode="sync",
                        world="small", estimator="truth")
    obs, _ = sync.reset(seed=0)
    assert obs.shape == (2, sync.single_observation_space.shape[0])
