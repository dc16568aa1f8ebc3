"""robopursuit.envs.sb3: a gymnasium vector env as an SB3 VecEnv, checked against SB3's own
`DummyVecEnv` over the same envs (skipped without Stable-Baselines3)."""

from __future__ import annotations

import subprocess
import sys
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, SyncVectorEnv

pytest.importorskip("stable_baselines3", reason="Stable-Baselines3 is an optional extra "
                    "(pip install torch==2.13.0 && pip install stable-baselines3)")

from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecCheckNan, VecMonitor

import robopursuit.envs  # noqa: F401  (registers the ids)
from robopursuit.envs.sb3 import SB3VecEnv, make_sb3_vec_env, unbatch_infos

#: Steps of the toy env after which it truncates.
TOY_LIMIT = 5


class Toy(gym.Env):
    """Dict observations, random terminations (action 1 ends with probability 0.4) and a
    time limit, so a few steps cover every path of the adapter."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self) -> None:
        self.observation_space = spaces.Dict({
            "t": spaces.Box(0.0, TOY_LIMIT, (1,), np.float32),
            "x": spaces.Box(-1.0, 1.0, (2,), np.float32)})
        self.action_space = spaces.Discrete(2)
        self.t = 0

    def _obs(self) -> dict[str, np.ndarray]:
        return {"t": np.array([self.t], np.float32),
                "x": self.np_random.uniform(-1, 1, 2).astype(np.float32)}

    def reset(self, *, seed: int | None = None, options: dict | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {"reset": True, "start": self.np_random.integers(100)}

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        self.t += 1
        terminated = bool(action == 1 and self.np_random.random() < 0.4)
        truncated = self.t >= TOY_LIMIT
        return self._obs(), float(self.t), terminated, truncated, {"t": self.t}


def assert_obs_equal(a: Any, b: Any) -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])
    else:
        np.testing.assert_array_equal(a, b)


def assert_same_steps(ours: Any, reference: DummyVecEnv, steps: int, seed: int,
                      keys: tuple[str, ...]) -> int:
    """Step both with the same actions; every return and every info key in `keys` (plus
    SB3's own two) agree. Returns how many episodes ended."""
    rng = np.random.default_rng(seed)
    ours.seed(seed)
    reference.seed(seed)
    assert_obs_equal(ours.reset(), reference.reset())
    for a, b in zip(ours.reset_infos, reference.reset_infos, strict=True):
        for k in keys:
            if k in b:
                assert np.array_equal(a[k], b[k]), k
    ended = 0
    n = ours.num_envs
    for _ in range(steps):
        space = reference.action_space
        actions = (rng.integers(space.n, size=n) if isinstance(space, spaces.Discrete)
                   else rng.uniform(-1, 1, (n, *space.shape)).astype(np.float32))
        o1, r1, d1, i1 = ours.step(actions)
        o2, r2, d2, i2 = reference.step(actions)
        assert_obs_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        assert r1.dtype == np.float32 and d1.dtype == bool
        np.testing.assert_array_equal(d1, d2)
        for e, (a, b) in enumerate(zip(i1, i2, strict=True)):
            assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"]
            assert ("terminal_observation" in a) == ("terminal_observation" in b) == d2[e]
            if d2[e]:
                assert_obs_equal(a["terminal_observation"], b["terminal_observation"])
                for k in keys:
                    if k in reference.reset_infos[e]:
                        assert np.array_equal(ours.reset_infos[e][k],
                                              reference.reset_infos[e][k]), k
            for k in keys:
                if k in b:
                    assert np.array_equal(a[k], b[k]), k
        ended += int(d2.sum())
    return ended


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.DISABLED])
def test_the_adapter_steps_as_sb3s_dummy_vec_env_does_on_dict_observations(mode) -> None:
    ours = SB3VecEnv(SyncVectorEnv([Toy for _ in range(3)], autoreset_mode=mode))
    reference = DummyVecEnv([Toy for _ in range(3)])
    ended = assert_same_steps(ours, reference, 40, seed=7, keys=("t", "reset", "start"))
    assert ended >= 10  # both terminations and truncations happened
    assert isinstance(ours.observation_space, spaces.Dict)


def test_the_adapter_steps_as_sb3s_dummy_vec_env_does_on_the_motion_env() -> None:
    # captures within the steps below on `small` with random moves, seed 3: checked on
    # every world's info keys
    keys = ("score", "outcome", "seed", "step", "positions_m", "pellets_left")
    ours = make_sb3_vec_env("robopursuit/PursuerMotion-v0", 3, vectorization_mode="sync",
                            world="small", monitor=False)
    reference = DummyVecEnv([lambda: gym.make("robopursuit/PursuerMotion-v0", world="small")
                             for _ in range(3)])
    ended = assert_same_steps(ours, reference, 60, seed=3, keys=keys)
    assert ended >= 1
    ours.close()


def test_a_next_step_vector_env_is_refused_with_the_fix() -> None:
    with pytest.raises(ValueError, match="SAME_STEP"):
        SB3VecEnv(SyncVectorEnv([Toy, Toy]))
    with pytest.raises(TypeError, match="VectorEnv"):
        SB3VecEnv(Toy())  # type: ignore[arg-type]


def test_attributes_methods_and_wrappers_reach_each_world() -> None:
    venv = SB3VecEnv(SyncVectorEnv([lambda: Monitor(Toy()), Toy],
                                   autoreset_mode=AutoresetMode.SAME_STEP))
    assert venv.env_is_wrapped(Monitor) == [True, False]
    assert venv.env_is_wrapped(Monitor, indices=1) == [False]
    venv.reset()
    venv.set_attr("t", 4, indices=[1])
    assert venv.get_attr("t") == [0, 4]
    assert venv.env_method("_obs", indices=1)[0]["t"].tolist() == [4.0]
    assert venv.has_attr("t") and not venv.has_attr("nowhere")
    assert venv.render_mode is None


def test_async_vector_envs_work_through_their_own_attribute_calls() -> None:
    venv = make_sb3_vec_env("robopursuit/PursuerMotion-v0", 2, vectorization_mode="async",
                            world="small", monitor=False, seed=0)
    try:
        assert venv.get_attr("robot") == ["pursuer_0", "pursuer_0"]
        assert venv.get_attr("robot", indices=[1]) == ["pursuer_0"]
        with pytest.raises(ValueError, match="every world at once"):
            venv.set_attr("robot", "x", indices=[0])
        obs = venv.reset()
        assert obs.shape == (2, *venv.observation_space.shape)
        obs, rewards, _, infos = venv.step(np.zeros(2, dtype=np.int64))
        assert obs.shape[0] == rewards.shape[0] == 2 and len(infos) == 2
    finally:
        venv.close()


def test_info_keys_keep_only_what_is_asked_and_sb3s_own_keys() -> None:
    venv = SB3VecEnv(SyncVectorEnv([Toy, Toy], autoreset_mode=AutoresetMode.SAME_STEP),
                     info_keys=())
    venv.seed(0)
    venv.reset()
    for _ in range(TOY_LIMIT):
        _, _, dones, infos = venv.step(np.zeros(2, dtype=np.int64))
    assert dones.all()
    assert all(set(i) == {"TimeLimit.truncated", "terminal_observation"} for i in infos)
    assert all(i["TimeLimit.truncated"] for i in infos)


def test_unbatch_infos_follows_the_masks_and_nested_dicts() -> None:
    infos = {"a": np.array([1, 2, 3]), "_a": np.array([True, False, True]),
             "f": {"b": np.array([[0.5], [1.5], [2.5]]), "_b": np.array([False, True, False])},
             "_f": np.array([False, True, False])}
    out = unbatch_infos(infos, 3)
    assert out[0] == {"a": 1} and out[2] == {"a": 3}
    assert out[1]["f"]["b"].tolist() == [1.5] and "a" not in out[1]


def test_seed_options_and_nan_check_pass_through() -> None:
    venv = make_sb3_vec_env("robopursuit/PursuerMotion-v0", 2, vectorization_mode="sync",
                            world="small", monitor=False)
    venv.seed(11)
    first = venv.reset()
    venv.seed(11)
    np.testing.assert_array_equal(venv.reset(), first)
    assert [i["seed"] for i in venv.reset_infos] == [
        gym.make("robopursuit/PursuerMotion-v0", world="small").reset(seed=s)[1]["seed"]
        for s in (11, 12)]
    venv.set_options({"unknown": 1})
    with pytest.raises(ValueError, match="options"):
        venv.reset()  # the env's own error: the motion envs take no reset options
    checked = VecCheckNan(venv, raise_exception=True)
    checked.reset()
    checked.step(np.array([1, 2]))
    venv.close()


def test_ppo_trains_on_the_vector_env_and_logs_episodes(tmp_path) -> None:
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    venv = make_sb3_vec_env("robopursuit/PursuerMotion-v0", 4, vectorization_mode="sync",
                            world="small", seed=0, info_keys=("outcome",))
    assert isinstance(venv, VecMonitor)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, verbose=0)
    model.learn(total_timesteps=256)
    assert model.num_timesteps >= 256
    actions, _ = model.predict(venv.reset(), deterministic=True)
    assert actions.shape == (4,)
    model.save(tmp_path / "ppo.zip")
    assert (tmp_path / "ppo.zip").is_file()
    venv.close()


def test_the_module_says_what_to_install_without_sb3_and_nothing_else_loads_it() -> None:
    code = ("import sys; sys.modules['stable_baselines3'] = None\n"
            "import robopursuit.envs, robopursuit.envs.parallel\n"
            "try:\n    import robopursuit.envs.sb3\n"
            "except ImportError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)
    assert "needs Stable-Baselines3" in out.stdout and "pip install" in out.stdout
    code = ("import sys, robopursuit, robopursuit.envs, robopursuit.envs.motion\n"
            "print('stable_baselines3' in sys.modules, 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)
    assert out.stdout.split() == ["False", "False"]


@pytest.mark.parametrize("worlds", [1, 3])
def test_the_batched_env_in_same_step_mode_steps_as_the_sync_one(worlds: int) -> None:
    # One world: bit for bit; several: tiled physics rounds differently (1e-9 m at most).
    batched = make_sb3_vec_env("robopursuit/PursuerMotion-v0", worlds, world="small",
                               monitor=False, seed=5)
    sync = make_sb3_vec_env("robopursuit/PursuerMotion-v0", worlds, vectorization_mode="sync",
                            world="small", monitor=False, seed=5)
    assert batched.mode == AutoresetMode.SAME_STEP
    assert type(batched.venv).__name__ == "SameStepMotionVectorEnv"
    tol = 0.0 if worlds == 1 else 1e-6
    np.testing.assert_allclose(batched.reset(), sync.reset(), rtol=0, atol=tol)
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(120):
        actions = rng.integers(5, size=worlds)
        o1, r1, d1, i1 = batched.step(actions)
        o2, r2, d2, i2 = sync.step(actions)
        np.testing.assert_allclose(o1, o2, rtol=0, atol=tol)
        np.testing.assert_allclose(r1, r2, rtol=0, atol=tol)
        np.testing.assert_array_equal(d1, d2)
        for k in np.flatnonzero(d1).tolist():
            ended += 1
            np.testing.assert_allclose(i1[k]["terminal_observation"],
                                       i2[k]["terminal_observation"], rtol=0, atol=tol)
            assert i1[k]["outcome"] == i2[k]["outcome"] != ""
            assert i1[k]["TimeLimit.truncated"] == i2[k]["TimeLimit.truncated"]
            assert batched.reset_infos[k]["seed"] == sync.reset_infos[k]["seed"]
            assert batched.reset_infos[k]["step"] == 0
    assert ended >= 1
    batched.close()
    sync.close()
