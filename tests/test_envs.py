"""The gymnasium adapters: API conformance, determinism, options, and what they observe."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import robopursuit
from robopursuit.envs import ENV_IDS
from robopursuit.navigation import Move, NavigationGrid
from robopursuit.world import WorldError

MOTION_IDS = ["robopursuit/PursuerMotion-v0", "robopursuit/EvaderMotion-v0"]


def rollout(env: gym.Env, seed: int, steps: int) -> list[tuple]:
    """(obs, reward, terminated, truncated, info) of `steps` steps with seeded random actions,
    resetting (without a seed) when an episode ends."""
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    out: list[tuple] = [(obs, 0.0, False, False, info)]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        out.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            obs, info = env.reset()
            out.append((obs, 0.0, False, False, info))
    return out


def assert_same(a: list[tuple], b: list[tuple]) -> None:
    assert len(a) == len(b)
    for (oa, ra, ta, ua, ia), (ob, rb, tb, ub, ib) in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        assert (ra, ta, ua) == (rb, tb, ub)
        assert ia.keys() == ib.keys()
        for k in ia:
            np.testing.assert_array_equal(ia[k], ib[k])


def test_every_id_is_registered_by_importing_the_package() -> None:
    assert robopursuit.envs is not None
    for env_id in ENV_IDS:
        assert env_id in gym.registry


def test_module_prefix_makes_an_env_without_a_prior_import() -> None:
    code = ("import gymnasium as gym, sys\n"
            "assert 'robopursuit' not in sys.modules\n"
            "env = gym.make('robopursuit:robopursuit/EvaderMotion-v0', world='small')\n"
            "obs, info = env.reset(seed=0)\n"
            "print(obs.shape[0] == env.observation_space.shape[0])\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120)
    assert out.stdout.strip() == "True"


@pytest.mark.parametrize("env_id", MOTION_IDS)
@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
def test_motion_envs_pass_check_env_without_warnings(env_id: str, action_type: str) -> None:
    env = gym.make(env_id, world="small", action_type=action_type)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


def test_check_env_on_a_non_square_world() -> None:
    env = gym.make("robopursuit/EvaderMotion-v0", world="corridors", action_type="continuous")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


@pytest.mark.parametrize("env_id", MOTION_IDS)
def test_same_seed_same_rollout_over_many_steps_and_episodes(env_id: str) -> None:
    a = rollout(gym.make(env_id, world="small"), seed=7, steps=700)
    b = rollout(gym.make(env_id, world="small"), seed=7, steps=700)
    assert_same(a, b)
    assert any(t or u for _, _, t, u, _ in a), "the rollout should cross an episode end"
    c = rollout(gym.make(env_id, world="small"), seed=8, steps=50)
    assert not all(np.array_equal(x[0], y[0]) for x, y in zip(a[:51], c, strict=True))


def test_reseeding_the_same_env_repeats_its_rollout() -> None:
    env = gym.make("robopursuit/PursuerMotion-v0", world="corridors", action_type="continuous")
    first = rollout(env, seed=3, steps=200)
    assert_same(first, rollout(env, seed=3, steps=200))


def test_observations_stay_in_the_space_for_a_whole_episode() -> None:
    env = gym.make("robopursuit/EvaderMotion-v0", world="corridors", action_type="continuous",
                   sensor_noise=3.0)
    space = env.observation_space
    env.action_space.seed(1)
    obs, _ = env.reset(seed=1)
    done = False
    while not done:
        assert space.contains(obs)
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        done = terminated or truncated
    assert space.contains(obs)
    assert space.low.dtype == np.float32
    assert (space.low >= -1).all() and (space.high <= 1).all()


def test_the_observation_is_the_belief_and_info_the_truth() -> None:
    env = gym.make("robopursuit/PursuerMotion-v0", world="corridors", sensor_noise=2.0,
                   estimator="raw").unwrapped
    names = env.observation_names
    ex, ey = names.index("evader.x"), names.index("evader.y")
    w, h = env.world.arena.width_m, env.world.arena.height_m
    obs, info = env.reset(seed=2)
    errors = []
    for _ in range(30):
        obs, *_, info = env.step(int(Move.STAY))
        true = info["positions_m"][env.world.evader_index]
        believed = np.array([obs[ex] * w, obs[ey] * h])
        errors.append(np.hypot(*(believed - true)))
        # The env's observation is exactly the simulation's belief, normalized.
        mean = env.sim.record.beliefs.mean_m[env.index, env.world.evader_index]
        np.testing.assert_allclose(believed, np.clip(mean, 0, [w, h]), atol=1e-4)
    assert np.mean(errors) > 0.05  # noisy beliefs, not the truth

    truth = gym.make("robopursuit/PursuerMotion-v0", world="corridors",
                     estimator="truth").unwrapped
    obs, info = truth.reset(seed=2)
    for _ in range(30):
        obs, *_, info = truth.step(int(Move.EAST))
        x, y = info["positions_m"][truth.world.evader_index]
        # Non-square arena: x is scaled by the width and y by the height, in this order.
        np.testing.assert_allclose([obs[ex], obs[ey]], [x / w, y / h], atol=1e-6)
        own = info["positions_m"][truth.index]
        np.testing.assert_allclose(obs[:2], [own[0] / w, own[1] / h], atol=1e-6)


def test_a_discrete_move_goes_where_it_says(worlds) -> None:
    env = gym.make("robopursuit/EvaderMotion-v0", world="corridors",
                   opponents="random").unwrapped
    _, info = env.reset(seed=0)
    nav = NavigationGrid(env.world.arena)
    start = info["positions_m"][env.index].copy()
    legal = nav.legal_moves(start)
    move = next(m for m in (Move.EAST, Move.WEST, Move.NORTH, Move.SOUTH) if legal[m])
    for _ in range(4):
        _, _, terminated, truncated, info = env.step(int(move))
        assert not (terminated or truncated)
    shift = info["positions_m"][env.index] - start
    direction = {Move.EAST: (1, 0), Move.WEST: (-1, 0), Move.NORTH: (0, 1),
                 Move.SOUTH: (0, -1)}[move]
    assert float(np.dot(shift, direction)) > 0.3
    assert abs(shift[0] * direction[1] - shift[1] * direction[0]) < 0.2


def test_a_continuous_action_is_a_velocity_in_units_of_top_speed() -> None:
    env = gym.make("robopursuit/PursuerMotion-v0", world="small", action_type="continuous",
                   opponents={"evader": lambda obs: int(Move.STAY)}).unwrapped
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.array([0.0, 0.0], dtype=np.float32))
    v = env.sim.record.desired_velocity_mps[env.index]
    np.testing.assert_allclose(v, 0.0)
    env.step(np.array([1.0, 1.0], dtype=np.float32))  # longer than 1: shortened
    v = env.sim.record.desired_velocity_mps[env.index]
    top = env.world.robots[env.index].max_speed_mps
    np.testing.assert_allclose(v, [top / np.sqrt(2), top / np.sqrt(2)])


def test_evader_rewards_add_up_to_the_score_in_info() -> None:
    env = gym.make("robopursuit/EvaderMotion-v0", world="small")
    env.action_space.seed(0)
    env.reset(seed=5)
    total, done, info = 0.0, False, {}
    while not done:
        _, reward, terminated, truncated, info = env.step(env.action_space.sample())
        total += reward
        done = terminated or truncated
    assert info["outcome"] in ("captured", "cleared", "timeout")
    assert total == pytest.approx(info["score"])
    pursuer = gym.make("robopursuit/PursuerMotion-v0", world="small")
    _, info = pursuer.reset(seed=5)
    _, reward, *_, info = pursuer.step(0)
    assert reward == pytest.approx(-info["score"])  # pursuers get the negative


def test_options_choose_world_estimator_noise_and_opponents(tmp_path, worlds) -> None:
    path = tmp_path / "tiny.toml"
    path.write_text('[arena]\nmap = """\n%%%%%%\n%P..G%\n%%%%%%\n"""\n')
    env = gym.make("robopursuit/PursuerMotion-v0", world=str(path), estimator="raw",
                   sensor_noise=0.5, opponents={"evader": "random"}).unwrapped
    assert env.world.params["estimation"]["method"] == "raw"
    assert env.world.sensor.bearing_sigma_rad == pytest.approx(
        0.5 * worlds["classic"].sensor.bearing_sigma_rad)
    env.reset(seed=0)
    env.step(0)
    obj = gym.make("robopursuit/EvaderMotion-v0", world=worlds["small"]).unwrapped
    assert obj.world is worlds["small"]


def test_noiseless_sensor_gives_exact_beliefs_of_seen_robots() -> None:
    env = gym.make("robopursuit/PursuerMotion-v0", world="small", estimator="raw",
                   sensor_noise=0.0).unwrapped
    env.reset(seed=0)
    for _ in range(10):
        _, _, _, _, info = env.step(0)
        seen = env.sim.record.measurements.seen[env.index]
        np.testing.assert_allclose(info["belief_error_m"][seen], 0.0, atol=1e-9)


def test_a_policy_callable_drives_an_opponent() -> None:
    env = gym.make("robopursuit/PursuerMotion-v0", world="small",
                   opponents={"evader": lambda obs: int(Move.STAY), "pursuer": "random"})
    _, info = env.reset(seed=0)
    start = info["positions_m"][-1].copy()
    for _ in range(20):
        _, _, terminated, _, info = env.step(0)
        if terminated:
            break
    np.testing.assert_allclose(info["positions_m"][-1], start, atol=1e-6)


@pytest.mark.parametrize(("kwargs", "error", "match"), [
    ({"world": "no_such_world"}, WorldError, "bundled worlds are"),
    ({"world": "small", "estimator": "bogus"}, WorldError, "estimation"),
    ({"world": "small", "sensor_noise": -1.0}, WorldError, "sensor_noise"),
    ({"world": "small", "sensor_noise": 1e6}, WorldError, r"range_sigma_m.*sensor_noise=1e\+06"),
    ({"world": "small", "opponents": "bogus"}, WorldError, "known: "),
    ({"world": "small", "opponents": {"nobody": "random"}}, ValueError, "no robot 'nobody'"),
    ({"world": "small", "opponents": {"pursuer_0": "random"}}, ValueError, "driven"),
    ({"world": "small", "robot": "evader"}, ValueError, "drives a pursuer"),
    ({"world": "small", "action_type": "joystick"}, ValueError, "action_type"),
])
def test_bad_options_raise_clear_errors(kwargs: dict, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        gym.make("robopursuit/PursuerMotion-v0", **kwargs)


def test_a_bad_world_file_is_a_world_error(tmp_path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("[sensor]\ndropout_prob = 2.0\n")
    with pytest.raises(WorldError, match="dropout_prob"):
        gym.make("robopursuit/EvaderMotion-v0", world=str(path))


def test_spaces_are_cached() -> None:
    env = gym.make("robopursuit/EvaderMotion-v0", world="small").unwrapped
    assert env.observation_space is env.observation_space
    assert env.action_space is env.action_space
    assert len(env.observation_names) == env.observation_space.shape[0]


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_envs_match_single_envs(mode: str) -> None:
    venv = gym.make_vec("robopursuit/EvaderMotion-v0", num_envs=2, vectorization_mode=mode,
                        world="small")
    try:
        obs, info = venv.reset(seed=[10, 11])
        assert obs.shape == (2, *venv.single_observation_space.shape)
        single = [gym.make("robopursuit/EvaderMotion-v0", world="small") for _ in range(2)]
        singles = [e.reset(seed=s)[0] for e, s in zip(single, (10, 11), strict=True)]
        np.testing.assert_array_equal(obs, np.stack(singles))
        for step in range(25):
            actions = np.array([step % 5, (step + 2) % 5])
            obs, rewards, terminated, truncated, info = venv.step(actions)
            expected = [e.step(int(a)) for e, a in zip(single, actions, strict=True)]
            np.testing.assert_array_equal(obs, np.stack([x[0] for x in expected]))
            np.testing.assert_array_equal(rewards, [x[1] for x in expected])
            if terminated.any() or truncated.any():
                break  # the vector env autoresets; the single envs would need a reset
        assert info["positions_m"].shape == (2, 3, 2)
    finally:
        venv.close()
