"""The gymnasium adapters: API conformance, determinism, options, and what they observe."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import robopursuit.envs
from robopursuit.behaviors import BehaviorSet
from robopursuit.contract import Controller, Decision
from robopursuit.envs import ENV_IDS
from robopursuit.features import FeatureMap
from robopursuit.navigation import Move, NavigationGrid
from robopursuit.world import ESTIMATORS, WorldError

MOTION_IDS = ["robopursuit/PursuerMotion-v0", "robopursuit/EvaderMotion-v0"]
BEHAVIOR_IDS = ["robopursuit/Pursuer-v0", "robopursuit/Evader-v0"]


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


def test_every_id_is_registered_by_importing_the_envs() -> None:
    assert robopursuit.envs is not None
    for env_id in ENV_IDS:
        assert env_id in gym.registry


@pytest.mark.parametrize("module", ["robopursuit.envs", "robopursuit"])
def test_module_prefix_makes_an_env_without_a_prior_import(module: str) -> None:
    # "robopursuit.envs:" is the documented prefix; "robopursuit:" is the older spelling,
    # which keeps working (the package registers the ids when gymnasium is loaded already).
    code = ("import gymnasium as gym, sys\n"
            "assert 'robopursuit' not in sys.modules\n"
            f"env = gym.make('{module}:robopursuit/EvaderMotion-v0', world='small')\n"
            "obs, info = env.reset(seed=0)\n"
            "print(obs.shape[0] == env.observation_space.shape[0])\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120)
    assert out.stdout.strip() == "True"


@pytest.mark.parametrize("env_id", MOTION_IDS)
@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
def test_motion_envs_pass_check_env_without_warnings(env_id: str, action_type: str) -> None:
    env = gym.make(env_id, world="small", action_type=action_type, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


def test_check_env_on_a_non_square_world() -> None:
    env = gym.make("robopursuit/EvaderMotion-v0", world="corridors", action_type="continuous",
                   render_mode="rgb_array")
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


def test_rgb_array_frames_follow_the_arena_shape() -> None:
    env = gym.make("robopursuit/PursuerMotion-v0", world="corridors", render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    for _ in range(10):
        env.step(int(Move.EAST))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    w, h = env.unwrapped.world.arena.width_m, env.unwrapped.world.arena.height_m
    assert frame.shape[1] > frame.shape[0]  # 26 x 7 m: wider than tall
    assert frame.shape[1] / frame.shape[0] == pytest.approx(w / h, rel=0.02)
    assert not np.array_equal(first, frame)  # the robots moved
    plain = gym.make("robopursuit/PursuerMotion-v0", world="small").unwrapped
    with pytest.warns(UserWarning, match="render_mode"):
        assert plain.render() is None


class _Scripted(Controller):
    """A controller that replays a list of moves (to drive a bare `Simulation`)."""

    def __init__(self, moves: list[int]) -> None:
        self.moves = moves

    def reset(self, rng: np.random.Generator) -> None:
        self.k = 0

    def decide(self, obs) -> int:
        self.k += 1
        return self.moves[self.k - 1]

    def feedback(self, reward: float, obs, done: bool) -> None:
        pass


def test_the_env_is_the_simulation_the_cli_runs(worlds) -> None:
    """Same seed, same moves: the env's episode is a bare Simulation's, bit for bit."""
    moves = [int(m) for m in np.random.default_rng(0).integers(0, 5, 400)]
    env = gym.make("robopursuit/PursuerMotion-v0", world="small").unwrapped
    env.reset(seed=9)
    sim_seed = int(np.random.default_rng(9).integers(0, 2**63 - 1, size=2)[0])
    sim = robopursuit.Simulation(worlds["small"], controllers={0: _Scripted(moves)})
    sim.reset(sim_seed)
    for move in moves:
        _, reward, terminated, truncated, info = env.step(move)
        rec = sim.step()
        np.testing.assert_array_equal(info["positions_m"], rec.positions_m)
        np.testing.assert_array_equal(env.sim.record.beliefs.mean_m, rec.beliefs.mean_m)
        assert reward == rec.rewards[0]
        if terminated or truncated:
            assert rec.done
            break


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_every_estimator_gives_observations_inside_the_bounds(estimator: str) -> None:
    env = gym.make("robopursuit/EvaderMotion-v0", world="small", estimator=estimator)
    obs, _ = env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(60):
        assert env.observation_space.contains(obs), estimator
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            break
    assert env.observation_space.contains(obs)


# -- the behavior level ------------------------------------------------------------------

@pytest.mark.parametrize("env_id", BEHAVIOR_IDS)
def test_behavior_envs_pass_check_env_with_render(env_id: str) -> None:
    env = gym.make(env_id, world="small", render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


def test_behavior_check_env_on_a_non_square_world() -> None:
    env = gym.make("robopursuit/Pursuer-v0", world="corridors", robot="pursuer_2",
                   estimator="raw", render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    assert env.unwrapped.index == 2


@pytest.mark.parametrize("env_id", BEHAVIOR_IDS)
def test_behavior_env_same_seed_same_rollout(env_id: str) -> None:
    a = rollout(gym.make(env_id, world="small"), seed=11, steps=700)
    b = rollout(gym.make(env_id, world="small"), seed=11, steps=700)
    assert_same(a, b)
    assert any(t or u for _, _, t, u, _ in a)


@pytest.mark.parametrize("env_id", BEHAVIOR_IDS)
def test_spaces_follow_the_world_lists_and_features(env_id: str, small) -> None:
    env = gym.make(env_id, world=small).unwrapped
    role = env.role
    assert env.behavior_names == tuple(small.params["behaviors"][role])
    assert env.action_space.n == len(env.behavior_names)
    assert env.observation_names == FeatureMap(small, env.sim.navigation, env.index).names
    assert env.observation_space.shape == (len(env.observation_names),)
    assert env.observation_space is env.observation_space
    assert (env.observation_space.low == 0).all() and (env.observation_space.high == 1).all()
    obs, _ = env.reset(seed=0)
    done = False
    env.action_space.seed(0)
    while not done:
        assert env.observation_space.contains(obs)
        assert obs[-1] == 1.0  # the bias feature
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        done = terminated or truncated


def test_the_chosen_behavior_is_reported_and_recorded() -> None:
    env = gym.make("robopursuit/Evader-v0", world="small", behaviors=["flee", "collect"])
    env.reset(seed=0)
    _, _, _, _, info = env.step(1)
    assert info["behavior"] == "collect"
    assert env.unwrapped.sim.record.decisions[env.unwrapped.index] == Decision("collect")
    with pytest.raises(ValueError, match="unknown evader behavior"):
        gym.make("robopursuit/Evader-v0", world="small", behaviors=["chase"])


class _FixedBehavior(Controller):
    """One behavior all the time, as a controller of a bare `Simulation`."""

    def __init__(self, behaviors: BehaviorSet, b: int, seed: int) -> None:
        self.behaviors, self.b, self.seed = behaviors, b, seed

    def reset(self, rng: np.random.Generator) -> None:
        self.behaviors.reset(np.random.default_rng(self.seed))

    def decide(self, obs):
        return self.behaviors.command(self.b, obs)

    def feedback(self, reward: float, obs, done: bool) -> None:
        pass


def test_the_env_is_the_simulation_with_a_behavior_controller(small) -> None:
    """Always `intercept` through the env = a bare Simulation whose pursuer intercepts."""
    env = gym.make("robopursuit/Pursuer-v0", world=small).unwrapped
    b = env.behavior_names.index("intercept")
    obs, _ = env.reset(seed=4)
    sim_seed, part_seed = (int(s) for s in np.random.default_rng(4).integers(0, 2**63 - 1, 2))
    sim = robopursuit.Simulation(small)
    fixed = _FixedBehavior(BehaviorSet(small, sim.navigation, 0), b, part_seed)
    sim = robopursuit.Simulation(small, controllers={0: fixed})
    fixed.behaviors = BehaviorSet(small, sim.navigation, 0)
    sim.reset(sim_seed)
    features = FeatureMap(small, sim.navigation, 0)
    np.testing.assert_array_equal(obs, features(sim.observation(0)).astype(np.float32))
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(b)
        rec = sim.step()
        np.testing.assert_array_equal(info["positions_m"], rec.positions_m)
        np.testing.assert_array_equal(obs, features(sim.observation(0)).astype(np.float32))
        assert reward == rec.rewards[0]
        done = terminated or truncated
    assert rec.done and info["score"] == sim.result().score


def test_teammates_and_the_evader_can_be_given(small) -> None:
    env = gym.make("robopursuit/Pursuer-v0", world=small,
                   opponents={"pursuer_1": "random", "evader": "random"}).unwrapped
    assert type(env.sim.controllers[1]).__name__ == "RandomMover"
    assert type(env.sim.controllers[2]).__name__ == "RandomMover"
    env.reset(seed=0)
    env.step(0)


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_behavior_envs(mode: str) -> None:
    venv = gym.make_vec("robopursuit/Pursuer-v0", num_envs=2, vectorization_mode=mode,
                        world="small")
    try:
        obs, _ = venv.reset(seed=0)
        assert obs.shape == (2, venv.single_observation_space.shape[0])
        for _ in range(30):
            obs, rewards, *_ = venv.step(venv.action_space.sample())
        assert obs.dtype == np.float32 and rewards.shape == (2,)
        assert ((obs >= 0) & (obs <= 1)).all()
    finally:
        venv.close()


def test_hold_steps_carries_a_behavior_out_for_k_control_steps(small) -> None:
    one = gym.make("robopursuit/Pursuer-v0", world=small).unwrapped
    five = gym.make("robopursuit/Pursuer-v0", world=small, hold_steps=5).unwrapped
    one.reset(seed=3)
    five.reset(seed=3)
    for _ in range(6):
        rewards = [one.step(2)[1] for _ in range(5)]
        _, reward, _, _, info = five.step(2)
        assert info["step"] == one.sim.record.step
        assert reward == pytest.approx(sum(rewards))
        np.testing.assert_array_equal(info["positions_m"], one.sim.record.positions_m)
    with pytest.raises(ValueError, match="hold_steps"):
        gym.make("robopursuit/Pursuer-v0", world=small, hold_steps=0)


def test_info_seed_replays_the_episode_with_the_world_controllers(small) -> None:
    env = gym.make("robopursuit/Pursuer-v0", world=small).unwrapped
    _, info = env.reset(seed=21)
    assert info["seed"] == env.sim.seed
    result = robopursuit.Simulation(small).run_episode(info["seed"])
    assert result.seed == info["seed"]


def test_spec_to_json_works_with_a_world_object_and_rebuilds_the_env(small) -> None:
    env = gym.make("robopursuit/Evader-v0", world=small, hold_steps=2)
    text = env.spec.to_json()
    again = gym.make(gym.envs.registration.EnvSpec.from_json(text))
    assert again.unwrapped.world.name == "small"
    assert_same(rollout(env, seed=3, steps=30), rollout(again, seed=3, steps=30))


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_reset_options_are_an_error_not_ignored(env_id: str) -> None:
    env = gym.make(env_id, world="small")
    env.reset(seed=0, options={})  # none given: fine
    with pytest.raises(ValueError, match="takes no options"):
        env.reset(seed=0, options={"sim_seed": 1})


@pytest.mark.parametrize("hold_steps", [1, 3, 5])
def test_render_fps_is_real_time_at_any_hold_steps(hold_steps: int) -> None:
    """One frame per `step` stands for `hold_steps` control steps: a video of them at
    `render_fps` (RecordVideo) plays in real time."""
    env = gym.make("robopursuit/Pursuer-v0", world="small", hold_steps=hold_steps)
    dt_s = env.unwrapped.world.physics.control_dt_s
    assert env.metadata["render_fps"] * hold_steps * dt_s == pytest.approx(1.0)


@pytest.mark.parametrize("env_id", BEHAVIOR_IDS)
def test_the_action_mask_marks_behaviors_that_act_on_something(env_id: str) -> None:
    """``info["action_mask"]``: 1 where a behavior has something to act on. Masked
    evader behaviors (flee with nobody near, power with none left) move like their
    fallback, collect-safe."""
    env = gym.make(env_id, world="small", hold_steps=5)
    names = env.unwrapped.behavior_names
    _, info = env.reset(seed=0)
    masks = [info["action_mask"]]
    done = False
    while not done:
        action = env.action_space.sample(mask=info["action_mask"])
        _, _, terminated, truncated, info = env.step(action)
        masks.append(info["action_mask"])
        done = terminated or truncated
    masks = np.array(masks)
    assert masks.dtype == np.int8 and masks.shape[1] == len(names)
    assert masks.any(axis=1).all()
    if env_id == "robopursuit/Pursuer-v0":
        assert masks.all()
    else:
        always = [names.index(n) for n in ("collect", "collect-safe") if n in names]
        assert masks[:, always].all()
        sometimes = [names.index(n) for n in ("flee", "hunt") if n in names]
        assert not masks[:, sometimes].all(), "flee and hunt need a pursuer near / scared"


def test_the_lone_pursuer_decides_the_game() -> None:
    """LonePursuer-v0: one pursuer against the evader, so what it does changes the
    outcome (on Pursuer-v0 its three directional teammates mostly decide it)."""
    outcomes = {}
    for behavior in ("chase", "retreat"):
        env = gym.make("robopursuit/LonePursuer-v0", world="small", hold_steps=5)
        assert env.unwrapped.world.pursuer_indices == (0,)
        action = env.unwrapped.behavior_names.index(behavior)
        env.reset(seed=1)
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        outcomes[behavior] = info["outcome"]
    assert outcomes["chase"] == "captured" and outcomes["retreat"] != "captured"
    with pytest.raises(WorldError, match="count"):
        gym.make("robopursuit/Pursuer-v0", world="small", n_pursuers=9)


@pytest.mark.parametrize(("world", "estimator"), [("small", "ukf"), ("corridors", "grid"),
                                                  ("open", "raw")])
def test_the_compiled_motion_encoding_equals_the_array_formulation(world: str,
                                                                  estimator: str) -> None:
    from robopursuit.envs import MotionParallelEnv

    env = MotionParallelEnv(world, estimator=estimator)
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(60):
        for i, encoder in enumerate(env._encoders):
            obs = env.sim.observation(i)
            assert encoder(obs).tobytes() == encoder.reference(obs).tobytes()  # same bits
        env.step({a: int(rng.integers(5)) for a in env.agents})
        if not env.agents:
            env.reset()
