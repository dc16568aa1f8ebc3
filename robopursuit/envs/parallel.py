"""PettingZoo `ParallelEnv`s: every robot of a world is an agent, all act at once.

Two levels, as in the gymnasium envs: `MotionParallelEnv` (moves or velocities, beliefs
as observations) and `BehaviorParallelEnv` (behaviors, features as observations). Both
translate one `step(actions)` into one `Simulation.step(commands=...)` for all robots.

```python
from robopursuit.envs import BehaviorParallelEnv
env = BehaviorParallelEnv()                     # world "classic"
observations, infos = env.reset(seed=0)
while env.agents:
    actions = {a: env.action_space(a).sample() for a in env.agents}
    observations, rewards, terminations, truncations, infos = env.step(actions)
```
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from robopursuit.behaviors import BehaviorSet
from robopursuit.controllers import Command, Observation
from robopursuit.envs._adapter import (
    SEED_BOUND,
    ActionType,
    GlobalState,
    MotionObservation,
    action_index,
    build_simulation,
    configure_world,
    draw_scene,
    motion_action_space,
    motion_command,
    render_fps,
    step_info,
)
from robopursuit.features import FeatureMap
from robopursuit.world import World


class RobotsParallelEnv(ParallelEnv):
    """What both parallel envs share; subclasses define the spaces and the translation.

    Agents are the world's robots by name (``pursuer_0``, ..., ``evader``). The episode
    ends for every agent at once (capture, board cleared, time limit), and all agents are
    then removed from `agents`.
    """

    metadata: ClassVar[dict[str, Any]] = {"name": "robopursuit_v0",
                                          "render_modes": ["human", "rgb_array"],
                                          "render_fps": 10, "is_parallelizable": True}

    def __init__(self, world: str | Path | World = "classic", estimator: str | None = None,
                 sensor_noise: float = 1.0, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of "
                             f"{self.metadata['render_modes']}; got {render_mode!r}")
        self.world = configure_world(world, estimator=estimator, sensor_noise=sensor_noise)
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": render_fps(self.world)}
        self._window: Any = None  # human mode: a rendering.HumanRenderer, opened on first use
        self.possible_agents = [r.name for r in self.world.robots]
        self.agent_index = {name: i for i, name in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        self.sim = build_simulation(self.world, range(self.world.n_robots))
        self._state = GlobalState(self.world)
        #: Space of `state()` (see `GlobalState` for its layout and `state_names`).
        self.state_space = self._state.space
        self.state_names = self._state.names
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

    def state(self) -> np.ndarray:
        """The true global state, for centralized training (layout: `GlobalState`)."""
        assert self.sim.record is not None
        return self._state(self.sim.record)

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
        if self.render_mode == "human":
            self.render()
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
        if self.render_mode == "human":
            self.render()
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
        """The arena and the true state: an (H, W, 3) uint8 frame (``rgb_array``), or
        drawn into a pygame window (``human``: `reset` and `step` do it by themselves, at
        ``metadata["render_fps"]``; without a display it warns `NoDisplayWarning` and
        shows nothing); None otherwise."""
        if self.render_mode is None:
            return None
        assert self.sim.record is not None
        frame, self._window = draw_scene(self.world, self.sim.record, self.render_mode,
                                         self._window, fps=self.metadata["render_fps"],
                                         title=f"robopursuit {self.world.name}")
        return frame

    def close(self) -> None:
        """Close the ``human`` window, if one is open (idempotent)."""
        if self._window is not None:
            self._window.close()
            self._window = None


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
        return motion_command(action, self.action_type, obs.max_speed_mps,
                              self.possible_agents[index])


class BehaviorParallelEnv(RobotsParallelEnv):
    """Every robot an agent, choosing behaviors (the paper's multiagent setting).

    ## Description

    The robopursuit Pac-Man game with every robot choosing a behavior each control step
    (`BehaviorEnv`'s action, for all robots at once), in one `Simulation` (the CLI's).
    Each agent observes its own feature vector φ(s), computed from its beliefs.

    ## Action Space

    Per agent, `Discrete(n_role)`: an index into `behavior_names[agent]`, the world's
    ``[behaviors]`` list of the agent's role (or `behaviors[role]`).

    ## Observation Space

    Per agent, `Box(0, 1, (F_role,), float32)`: the features of its role, named in
    `observation_names[agent]` (see `features.py`; the last is ``bias``).

    ## Rewards

    The evader gets the game's score change; every pursuer its negative (a team reward).

    ## Episode End

    For every agent at once: terminated on capture or a cleared board, truncated at the
    world's ``[game] time_limit_s``. All agents are then removed from `agents`.

    ## Arguments

    ``BehaviorParallelEnv(world="classic", behaviors=None, estimator=None,
    sensor_noise=1.0, render_mode=None)``; `behaviors` maps a role ("pursuer",
    "evader") to the names its agents choose from; the rest mean what they mean for
    `MotionEnv`.

    ## Info

    Per agent, as `MotionEnv`, plus ``behavior``: the behavior it carried out.

    ## Version History

    * v0: initial version.
    """

    metadata: ClassVar[dict[str, Any]] = {**RobotsParallelEnv.metadata,
                                          "name": "robopursuit_behavior_v0"}

    def __init__(self, world: str | Path | World = "classic",
                 behaviors: Mapping[str, Sequence[str]] | None = None,
                 estimator: str | None = None, sensor_noise: float = 1.0,
                 render_mode: str | None = None) -> None:
        super().__init__(world, estimator, sensor_noise, render_mode)
        chosen = dict(behaviors or {})
        unknown = set(chosen) - {"pursuer", "evader"}
        if unknown:
            raise ValueError(f"behaviors: keys are roles 'pursuer' and 'evader'; got "
                             f"{sorted(unknown)}")
        nav = self.sim.navigation
        self._behaviors: list[BehaviorSet] = []
        self._features: list[FeatureMap] = []
        for i, robot in enumerate(self.world.robots):
            names = chosen.get(robot.role)
            self._behaviors.append(BehaviorSet(self.world, nav, i,
                                               None if names is None else tuple(names)))
            self._features.append(FeatureMap(self.world, nav, i))
        self.behavior_names = {a: tuple(self._behaviors[i].names)
                               for a, i in self.agent_index.items()}
        self.observation_names = {a: tuple(self._features[i].names)
                                  for a, i in self.agent_index.items()}
        for agent in self.possible_agents:
            self._observation_spaces[agent] = spaces.Box(
                0.0, 1.0, (len(self.observation_names[agent]),), np.float32)
            self._action_spaces[agent] = spaces.Discrete(len(self.behavior_names[agent]))
        self._chosen = [""] * self.world.n_robots

    def _reset_parts(self, rngs: list[np.random.Generator]) -> None:
        for behavior_set, rng in zip(self._behaviors, rngs, strict=True):
            behavior_set.reset(rng)
        self._chosen = [""] * self.world.n_robots

    def _encode(self, index: int, obs: Observation) -> np.ndarray:
        return self._features[index](obs).astype(np.float32)

    def _command(self, index: int, action: Any, obs: Observation) -> Command:
        names = self._behaviors[index].names
        b = action_index(action, len(names))
        if b is None:
            raise ValueError(f"{self.possible_agents[index]}: a behavior action is an index in "
                             f"0..{len(names) - 1} ({', '.join(names)}); got {action!r}")
        self._chosen[index] = names[b]
        self.sim.controllers[index].last_decision = {"behavior": names[b]}
        return self._behaviors[index].command(b, obs)

    def _info(self, agent: str) -> dict[str, object]:
        return {**super()._info(agent), "behavior": self._chosen[self.agent_index[agent]]}
