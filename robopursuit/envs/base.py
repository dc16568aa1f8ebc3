"""The machinery the single-robot gymnasium envs share: reset, step, info, render.

Rendering: ``rgb_array`` returns frames from `rendering.render_frame`, one a `step`, and
``metadata["render_fps"]`` is the frames per simulated second that makes (1 / (control
step × `hold_steps`)), so a video of them (gymnasium's `RecordVideo`) plays in real time;
``human`` shows every control step in a pygame window (`rendering.HumanRenderer`, opened on
the first reset) at the control rate (real time); without a display it warns
`rendering.NoDisplayWarning` and shows nothing.

A subclass says how an action becomes a `Command` (`_command`) and how an `Observation`
becomes the observation vector (`_encode`); everything else, in particular the one step
loop (`Simulation.decide`, `advance`, `learn`), is here and identical for every env.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec

from robopursuit.contract import Command, Observation
from robopursuit.envs.arguments import (
    SEED_BOUND,
    WorldArg,
    check_reset_options,
    check_role_and_render_mode,
    configure_world,
    json_world,
    robot_index,
)
from robopursuit.envs.info import episode_flags, step_info
from robopursuit.envs.opponents import Opponents, build_simulation
from robopursuit.envs.viewing import FRAME_SIZE_PX, draw_scene, open_recording, render_fps

if TYPE_CHECKING:
    from robopursuit.rendering import HumanRenderer

__all__ = ["FRAME_SIZE_PX", "SingleRobotEnv"]


class SingleRobotEnv(gym.Env[np.ndarray, Any]):
    """One robot driven by the caller in a `Simulation`; the others by their controllers.

    Subclasses set `observation_space`, `action_space` and implement `_encode` and
    `_command`; see `MotionEnv` and `BehaviorEnv` for the user manual.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"],
                                          "render_fps": 10}
    #: Control steps one `step` carries an action out for (see `BehaviorEnv`).
    hold_steps = 1

    def __init__(self, role: str, world: WorldArg = "classic",
                 robot: str | None = None, estimator: str | None = None,
                 sensor_noise: float = 1.0, opponents: Opponents = None,
                 render_mode: str | None = None, record: str | Path | None = None,
                 n_pursuers: int | None = None, record_overwrite: bool = False) -> None:
        check_role_and_render_mode(role, render_mode, self.metadata["render_modes"])
        self.world = configure_world(world, estimator=estimator, sensor_noise=sensor_noise,
                                     n_pursuers=n_pursuers)
        self.role = role
        #: Index in `world.robots` of the robot the caller drives.
        self.index = robot_index(self.world, robot, role)
        self.robot = self.world.robots[self.index].name
        self.sim = build_simulation(self.world, [self.index], opponents)
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata,
                         "render_fps": render_fps(self.world, self.hold_steps)}
        self._window: HumanRenderer | None = None  # human mode, opened on first render
        self._recorder = open_recording(self.world, record, record_overwrite)

    _spec: EnvSpec | None = None

    @property
    def spec(self) -> EnvSpec | None:  # type: ignore[override]
        """The gymnasium spec `gym.make` made this env from; a `World` object passed as
        `world` is stored as its tables, so ``spec.to_json()`` works and
        ``gym.make(spec)`` rebuilds the same env."""
        return self._spec

    @spec.setter
    def spec(self, spec: EnvSpec | None) -> None:
        if spec is not None and "world" in spec.kwargs:
            spec = dataclasses.replace(spec, kwargs={**spec.kwargs,
                                                     "world": json_world(spec.kwargs["world"])})
        self._spec = spec

    def __getstate__(self) -> dict[str, Any]:
        """Pickling and `copy.deepcopy`: everything but a ``human`` window (a copy opens
        its own) and a recording (a copy does not record)."""
        return {**self.__dict__, "_window": None, "_recorder": None}

    def __setstate__(self, state: dict[str, Any]) -> None:
        """A copy continues the episode in progress bit for bit, and ``reset(seed=s)``
        gives it the original's episodes; its resets *without* a seed start a stream of
        its own (fresh entropy, as a new env's do), so the copies a vector wrapper makes
        of one env play different episodes."""
        self.__dict__.update(state)
        self._np_random = None

    # -- what subclasses define ------------------------------------------------------------

    def _encode(self, obs: Observation) -> np.ndarray:
        """The observation vector of the driven robot."""
        raise NotImplementedError

    def _command(self, action: Any, obs: Observation) -> Command:
        """The simulation command for `action`."""
        raise NotImplementedError

    def _reset_parts(self, rng: np.random.Generator) -> None:
        """Reset the subclass's own per-episode state (behaviors) from `rng`."""
        del rng

    def _extra_info(self) -> dict[str, object]:
        return {}

    # -- gymnasium API -----------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, object]]:
        """Start an episode; its simulation seed is drawn from `self.np_random`.

        Raises:
            ValueError: for any `options` (the envs take none; see `check_reset_options`).
        """
        check_reset_options(options)
        super().reset(seed=seed)
        sim_seed, part_seed = self.np_random.integers(0, SEED_BOUND, size=2)
        self.sim.reset(int(sim_seed))
        self._reset_parts(np.random.default_rng(int(part_seed)))
        if self._recorder is not None:
            self._recorder.start_episode(self.sim.seed)
            self._recorder.log_step(self.sim.record)
        if self.render_mode == "human":
            self.render()
        obs = self.sim.observation(self.index)
        return self._encode(obs), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, object]]:
        """Carry out `action` for `hold_steps` control steps (fewer when the episode ends);
        the other robots ask their controllers. The reward is the sum over those steps."""
        reward = 0.0
        terminated = truncated = False
        for _ in range(self.hold_steps):
            command = self._command(action, self.sim.observation(self.index))
            # The loop's seam: the opponents decide, the world advances, their learners
            # learn (`Simulation.step` is these three calls).
            commands = self.sim.decide((self.index,))
            commands[self.index] = command
            rec = self.sim.advance(commands)
            self.sim.learn(rec)
            reward += float(rec.rewards[self.index])
            if self._recorder is not None:
                self._recorder.log_step(rec)
            if self.render_mode == "human":
                self.render()  # every control step: the window plays in real time
            terminated, truncated = episode_flags(rec)
            if terminated or truncated:
                break
        obs = self.sim.observation(self.index)
        return self._encode(obs), reward, terminated, truncated, self._info()

    def _info(self) -> dict[str, object]:
        return {**step_info(self.sim, self.index), **self._extra_info()}

    def render(self) -> np.ndarray | None:
        """The arena with this robot's beliefs: an (H, W, 3) uint8 frame (``rgb_array``),
        or drawn into the window (``human``, which `reset` and `step` do by themselves;
        returns None)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass "
                            "render_mode='rgb_array' (or 'human') to gym.make")
            return None
        assert self.sim.record is not None
        frame, self._window = draw_scene(
            self.world, self.sim.record, self.render_mode, self._window,
            fps=self.metadata["render_fps"],
            title=f"robopursuit {self.world.name}: {self.robot}", beliefs_of=self.index)
        return frame

    def close(self) -> None:
        """Close the ``human`` window and finish the recording, if any (idempotent)."""
        if self._window is not None:
            self._window.close()
            self._window = None
        if self._recorder is not None:
            self._recorder.close()
            self._recorder = None
        super().close()
