"""``render_mode="human"`` in the gymnasium and PettingZoo adapters.

The window path runs on SDL's dummy driver (conftest asks for it, so no test opens a
real window); the headless path unsets it and must warn, not fail.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import robopursuit.envs  # noqa: F401 - registers the ids
from robopursuit.envs import ENV_IDS, BehaviorParallelEnv, MotionParallelEnv
from robopursuit.envs.base import FRAME_SIZE_PX
from robopursuit.rendering import NoDisplayWarning, render_frame

with warnings.catch_warnings():
    warnings.simplefilter("ignore", DeprecationWarning)  # pettingzoo.test's connect_four
    from pettingzoo.test import render_test
from pettingzoo.utils.conversions import parallel_to_aec


def _headless(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(name, raising=False)


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_human_mode_draws_every_control_step(env_id: str) -> None:
    env = gym.make(env_id, world="small", render_mode="human")
    base = env.unwrapped
    assert base.metadata["render_modes"] == ["human", "rgb_array"]
    assert base.metadata["render_fps"] == round(1 / base.world.physics.control_dt_s) == 10
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the dummy driver was asked for: no warning
        env.reset(seed=1)
    window = base._window
    assert window is not None and not window.visible
    drawn = []
    original = window.render
    window.render = lambda record, beliefs_of=None: (drawn.append(record.step),
                                                     original(record, beliefs_of))
    for _ in range(3):
        *_, terminated, truncated, _ = env.step(env.action_space.sample())
        assert not (terminated or truncated)
        assert env.render() is None  # human mode returns nothing
    assert drawn == [1, 1, 2, 2, 3, 3]  # each step by itself, then the explicit render()
    # What the window shows is the rgb_array frame of the same step.
    np.testing.assert_array_equal(window.frame(), render_frame(
        base.world, base.sim.record, size=FRAME_SIZE_PX, beliefs_of=base.index))
    env.close()
    assert base._window is None and window.closed
    env.close()  # twice is fine


def test_behavior_env_holding_a_behavior_draws_each_held_step() -> None:
    env = gym.make("robopursuit/Pursuer-v0", world="small", hold_steps=4, render_mode="human")
    env.reset(seed=2)
    window = env.unwrapped._window
    drawn = []
    original = window.render
    window.render = lambda record, beliefs_of=None: (drawn.append(record.step),
                                                     original(record, beliefs_of))
    env.step(0)
    env.step(1)
    assert drawn == list(range(1, 9))
    env.close()


@pytest.mark.parametrize("env_id", ["robopursuit/PursuerMotion-v0", "robopursuit/Evader-v0"])
def test_check_env_passes_with_human_mode(env_id: str) -> None:
    # check_env also makes an env in every declared render mode and renders it.
    env = gym.make(env_id, world="small", render_mode="human")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    env.close()


def test_human_mode_without_a_display_warns_and_keeps_working(monkeypatch) -> None:
    _headless(monkeypatch)
    env = gym.make("robopursuit/PursuerMotion-v0", world="small", render_mode="human")
    with pytest.warns(NoDisplayWarning, match="no display.*rgb_array"):
        env.reset(seed=0)
    assert not env.unwrapped._window.visible
    env.step(env.action_space.sample())
    env.close()
    # check_env passes headless too; its only warnings are about the missing display.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make("robopursuit/Evader-v0", world="small",
                           render_mode="rgb_array").unwrapped)
    assert caught and all(issubclass(w.category, NoDisplayWarning) for w in caught)


def test_a_bad_render_mode_is_refused() -> None:
    with pytest.raises(ValueError, match="human"), pytest.warns(UserWarning, match="render_mode"):
        gym.make("robopursuit/Pursuer-v0", world="small", render_mode="window")
    with pytest.raises(ValueError, match="human"):
        BehaviorParallelEnv("small", render_mode="window")


@pytest.mark.parametrize("cls", [BehaviorParallelEnv, MotionParallelEnv])
def test_parallel_envs_render_human_and_pass_pettingzoo_render_test(cls) -> None:
    env = cls("small", render_mode="human")
    assert env.metadata["render_modes"] == ["human", "rgb_array"]
    assert env.metadata["render_fps"] == 10
    env.reset(seed=3)
    for _ in range(2):
        env.step({a: env.action_space(a).sample() for a in env.agents})
    assert env.render() is None
    np.testing.assert_array_equal(env._window.frame(), render_frame(
        env.world, env.sim.record, size=FRAME_SIZE_PX))
    env.close()
    env.close()
    render_test(lambda render_mode=None: parallel_to_aec(cls("small", render_mode=render_mode)))
