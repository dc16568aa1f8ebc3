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


def test_one_chosen_world_is_recorded_with_todays_entities(tmp_path) -> None:
    from robopursuit import Simulation, load_world
    from robopursuit.recording import Recorder
    from tests.test_recording import Store

    path = tmp_path / "batch.rrd"
    env = _vec(3, world="small", estimator="ukf", record=str(path), render_world=1)
    _, info = env.reset(seed=4)
    steps = [(0, info["positions_m"][1])]
    rng = np.random.default_rng(0)
    while True:
        _, _, terminated, truncated, info = env.step(rng.integers(0, 5, 3))
        steps.append((int(info["step"][1]), info["positions_m"][1]))
        if terminated[1] or truncated[1]:
            break
    env.close()
    store = Store(path)
    recorded = store.column("/world/robots/pursuer_0", "step")
    assert recorded == [s for s, _ in steps]
    positions = np.array(store.column("/world/robots/pursuer_0", "Points2D:positions"))[:, 0]
    np.testing.assert_allclose(positions, np.array([p[0] for _, p in steps]), atol=1e-5)
    single = tmp_path / "single.rrd"
    world = load_world("small")
    sim = Simulation(world, seed=0, estimator="ukf")
    with Recorder.open(world, single) as recorder:
        recorder.start_episode(0)
        recorder.log_step(sim.record)
        for _ in range(50):
            recorder.log_step(sim.step())
    assert Store(single).paths == store.paths


def test_a_copy_continues_bit_for_bit() -> None:
    import copy
    import pickle

    env = _vec(3, world="small", estimator="ukf")
    env.reset(seed=5)
    rng = np.random.default_rng(1)
    for _ in range(30):
        env.step(rng.integers(0, 5, 3))
    twin = pickle.loads(pickle.dumps(env))
    deep = copy.deepcopy(env)
    for _ in range(40):
        act = rng.integers(0, 5, 3)
        a, b, c = env.step(act), twin.step(act), deep.step(act)
        for x, y, z in zip(a[:4], b[:4], c[:4], strict=True):
            assert np.array_equal(x, y) and np.array_equal(x, z)


@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
def test_every_robot_an_agent_matches_the_parallel_env(action_type: str) -> None:
    """`MotionParallelVectorEnv` at B = 1 is `MotionParallelEnv`: observations, rewards,
    flags and the global state, bit for bit, to the episode's end."""
    from robopursuit.envs import MotionParallelEnv
    from robopursuit.envs.vector import MotionParallelVectorEnv

    batched = MotionParallelVectorEnv(1, world="small", estimator="ukf",
                                      action_type=action_type)
    single = MotionParallelEnv(world="small", estimator="ukf", action_type=action_type)
    obs_b, _ = batched.reset(seed=8)
    obs_s, _ = single.reset(seed=8)
    agents = single.possible_agents
    assert batched.possible_agents == agents
    rng = np.random.default_rng(3)
    for _ in range(700):
        for a in agents:
            np.testing.assert_array_equal(obs_b[a][0], obs_s[a])
        np.testing.assert_array_equal(batched.state()[0], single.state())
        if action_type == "discrete":
            acts = {a: rng.integers(0, 5, 1) for a in agents}
            one = {a: int(v[0]) for a, v in acts.items()}
        else:
            acts = {a: rng.uniform(-1, 1, (1, 2)).astype(np.float32) for a in agents}
            one = {a: v[0] for a, v in acts.items()}
        obs_b, rew_b, term_b, trunc_b, info_b = batched.step(acts)
        obs_s, rew_s, term_s, trunc_s, _ = single.step(one)
        for a in agents:
            assert rew_b[a][0] == rew_s[a]
            assert term_b[a][0] == term_s[a] and trunc_b[a][0] == trunc_s[a]
        if term_b[agents[0]][0] or trunc_b[agents[0]][0]:
            break
    else:
        pytest.fail("the episode did not end")
    obs_b, rew_b, *_ = batched.step({a: np.zeros(1, np.int64) if action_type == "discrete"
                                     else np.zeros((1, 2)) for a in agents})
    assert rew_b[agents[0]][0] == 0.0 and info_b[agents[0]]["step"][0] > 0
    with pytest.raises(ValueError, match="missing"):
        batched.step({})


def test_render_draws_the_chosen_world() -> None:
    env = _vec(2, world="small", estimator="truth", render_mode="rgb_array", render_world=1)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    with pytest.raises(ValueError, match="render_world"):
        _vec(2, world="small", render_world=2)


def test_the_vector_env_refuses_an_existing_recording_unless_told(tmp_path) -> None:
    from robopursuit.recording import RecordingError

    path = tmp_path / "existing.rrd"
    path.write_bytes(b"keep me")
    with pytest.raises(RecordingError, match="record_overwrite=True"):
        gym.make_vec("robopursuit/PursuerMotion-v0", num_envs=2, world="small",
                     record=str(path))
    assert path.read_bytes() == b"keep me"
    envs = gym.make_vec("robopursuit/PursuerMotion-v0", num_envs=2, world="small",
                        record=str(path), record_overwrite=True)
    envs.reset(seed=0)
    envs.close()
    assert path.read_bytes() != b"keep me"
