"""PettingZoo `ParallelEnv`s: every robot of a world is an agent, all act at once.

Two levels, as in the gymnasium envs: `MotionParallelEnv` (moves or velocities, beliefs
as observations) and `BehaviorParallelEnv` (behaviors, features as observations). Both
translate one `step(actions)` into one `Simulation.step(commands=...)` for all robots.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from robopursuit.controllers import Command, Observation
from robopursuit.envs._adapter import (
    SEED_BOUND,
    ActionType,
    MotionObservation,
    build_simulation,
    configure_world,
    motion_action_space,
    motion_command,
    render_fps,
    step_info,
)
from robopursuit.envs.base import FRAME_SIZE_PX
from robopursuit.world import World


class RobotsParallelEnv(ParallelEnv):
    """What both parallel envs share; subclasses define the spaces and the translation.

    Agents are the world's robots by name (``pursuer_0``, ..., ``evader``). The episode
    ends for every agent at once (capture, board cleared, time limit), and all agents are
    then removed from `agents`.
    """

    metadata: ClassVar[dict[str, Any]] = {"name": "robopursuit_v0", "render_modes": [],
                                          "render_fps": 10, "is_parallelizable": True}

    def __init__(self, world: str | Path | World = "classic", estimator: str | None = None,
                 sensor_noise: float = 1.0, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of "
                             f"{self.metadata['render_modes']}; got {render_mode!r}")
        self.world = configure_world(world, estimator=estimator, sensor_noise=sensor_noise)
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": render_fps(self.world)}
        self.possible_agents = [r.name for r in self.world.robots]
        self.agent_index = {name: i for i, name in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        self.sim = build_simulation(self.world, range(self.world.n_robots))
        self._np_random: np.random.Generator | None = None
        # Spaces are built once and returned as the same objects (PettingZoo's API test
        # checks `action_space(a) is action_space(a)`, and seeding a space relies on it).
        self._observation_spaces: dict[str, spaces.Space] = {}
        self._action_spaces: dict[str, spaces.Space] = {}

    # -- what subclasses define ------------------------------------------------------------

    def _encode(self, index: int, obs: Observation) -> np.ndarray:
        raise NotImplementedError

    def _command(self, index: int, action: Any, obs: Observation) -> Command:
        raise NotImplementedError

    def _reset_parts(self, rngs: list[np.random.Generator]) -> None:
        del rngs

    # -- PettingZoo API ----------------------------------------------------------------------

    def observation_space(self, agent: str) -> spaces.Space:
        """The (cached) observation space of `agent`."""
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        """The (cached) action space of `agent`."""
        return self._action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        """Start an episode; its simulation seed is drawn from the env's generator.

        `seed` re-seeds that generator (as gymnasium's ``reset(seed=...)``); without it,
        each reset continues the generator's stream, so episodes differ.
        """
        del options  # no reset options: the world file holds every setting
        if seed is not None or self._np_random is None:
            self._np_random, _ = seeding.np_random(seed)
        seeds = self._np_random.integers(0, SEED_BOUND, size=1 + self.world.n_robots)
        self.sim.reset(int(seeds[0]))
        self._reset_parts([np.random.default_rng(int(s)) for s in seeds[1:]])
        self.agents = self.possible_agents[:]
        return self._observations(), {a: self._info(a) for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """One control step with an action for every live agent."""
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self.agents]
        if missing or unknown:
            raise ValueError(f"step() needs one action for each live agent {self.agents}"
                             + (f"; missing {missing}" if missing else "")
                             + (f"; not live: {unknown}" if unknown else ""))
        commands = {}
        for agent, action in actions.items():
            i = self.agent_index[agent]
            commands[i] = self._command(i, action, self.sim.observation(i))
        rec = self.sim.step(commands=commands)
        assert rec.game is not None
        observations = self._observations()
        rewards = {a: float(rec.rewards[self.agent_index[a]]) for a in self.agents}
        terminations = dict.fromkeys(self.agents, bool(rec.game.terminated))
        truncations = dict.fromkeys(self.agents, bool(rec.game.truncated))
        infos = {a: self._info(a) for a in self.agents}
        if rec.done:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _observations(self) -> dict[str, np.ndarray]:
        return {a: self._encode(self.agent_index[a], self.sim.observation(self.agent_index[a]))
                for a in self.agents}

    def _info(self, agent: str) -> dict[str, object]:
        return step_info(self.sim, self.agent_index[agent])

    def render(self) -> np.ndarray | None:
        """An (H, W, 3) uint8 frame of the arena and the true state (``rgb_array``)."""
        if self.render_mode is None:
            return None
        from robopursuit.rendering import render_frame  # pygame: imported only to render

        assert self.sim.record is not None
        return render_frame(self.world, self.sim.record, size=FRAME_SIZE_PX)

    def close(self) -> None:
        """Nothing to release (no window is ever opened)."""


class MotionParallelEnv(RobotsParallelEnv):
    """Every robot an agent, under primitive control.

    ## Description

    The robopursuit Pac-Man game with all robots driven by the caller, one move (or
    velocity) each per control step, in one `Simulation` (the CLI's). Each agent
    observes its own odometry and its estimator's beliefs of the others.

    ## Action Space

    Per agent, as `MotionEnv`: `Discrete(5)` (`Move`: STAY, NORTH, SOUTH, EAST, WEST),
    or with ``action_type="continuous"`` a `Box(-1, 1, (2,), float32)` velocity in
    units of the agent's current top speed.

    ## Observation Space

    Per agent, the `MotionEnv` vector of that robot (own state, beliefs of the others:
    means, velocities, σx, σy, ρ; scared times, elapsed time, pellets), float32, with
    the bounds in its `Box`. `observation_names[agent]` names every entry.

    ## Rewards

    The evader gets the game's score change; every pursuer its negative.

    ## Episode End

    For every agent at once: terminated on capture or a cleared board, truncated at the
    world's ``[game] time_limit_s``. All agents are then removed from `agents`.

    ## Arguments

    ``MotionParallelEnv(world="classic", action_type="discrete", estimator=None,
    sensor_noise=1.0, render_mode=None)``; the arguments mean what they mean for
    `MotionEnv`.

    ## Version History

    * v0: initial version.
    """

    metadata: ClassVar[dict[str, Any]] = {**RobotsParallelEnv.metadata,
                                          "name": "robopursuit_motion_v0"}

    def __init__(self, world: str | Path | World = "classic",
                 action_type: ActionType = "discrete", estimator: str | None = None,
                 sensor_noise: float = 1.0, render_mode: str | None = None) -> None:
        super().__init__(world, estimator, sensor_noise, render_mode)
        self.action_type = action_type
        self._encoders = [MotionObservation(self.world, i) for i in range(self.world.n_robots)]
        self.observation_names = {a: self._encoders[i].names
                                  for a, i in self.agent_index.items()}
        for agent, i in self.agent_index.items():
            self._observation_spaces[agent] = self._encoders[i].space
            self._action_spaces[agent] = motion_action_space(action_type)

    def _encode(self, index: int, obs: Observation) -> np.ndarray:
        return self._encoders[index](obs)

    def _command(self, index: int, action: Any, obs: Observation) -> Command:
        return motion_command(action, self.action_type, obs.max_speed_mps)
