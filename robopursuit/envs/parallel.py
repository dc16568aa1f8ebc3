"""PettingZoo `ParallelEnv`s: every robot of a world is an agent, all act at once.

Two levels, as in the gymnasium envs: `MotionParallelEnv` (moves or velocities, beliefs
as observations) and `BehaviorParallelEnv` (behaviors, features as observations). Both
translate one `step(actions)` into `Simulation.step(commands=...)` for all robots (one
control step, or `hold_steps` of them for behaviors). PettingZoo's module-style entries
are `robopursuit.envs.pursuit_v0` (behaviors) and `robopursuit.envs.pursuit_motion_v0`.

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

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from robopursuit.behaviors import BehaviorSet
from robopursuit.contract import Command, Decision, Observation
from robopursuit.envs.actions import ActionType, action_index, motion_action_space, motion_command
from robopursuit.envs.arguments import (
    SEED_BOUND,
    WorldArg,
    agent_names,
    check_hold_steps,
    configure_world,
)
from robopursuit.envs.info import agents_info
from robopursuit.envs.observations import GlobalState, MotionObservation
from robopursuit.envs.opponents import build_simulation
from robopursuit.envs.viewing import draw_scene, open_recording, render_fps
from robopursuit.features import FeatureMap

#: The ``role`` entry that `shared_spaces` puts first in every observation.
ROLE_ENTRY: dict[str, float] = {"pursuer": 0.0, "evader": 1.0}


class RobotsParallelEnv(ParallelEnv):
    """What both parallel envs share; subclasses define the spaces and the translation.

    Agents are the world's robots, named ``<role>_<k>`` (``pursuer_0``, ...,
    ``evader_0``; `robot_names` maps an agent to the world's name of its robot, e.g.
    ``evader_0`` → ``evader``). The episode ends for every agent at once (capture, board
    cleared, time limit, `max_cycles`), and all agents are then removed from `agents`.

    Subclasses build their per-agent spaces in `_own_spaces`; with `shared_spaces` the
    base turns them into one observation and one action space for every agent (what
    SuperSuit's ``pettingzoo_env_to_vec_env_v1`` needs): a ``role`` entry first
    (`ROLE_ENTRY`: 0 for a pursuer, 1 for the evader), then the agent's own observation,
    zero-padded to the longest; ``Discrete`` actions padded to the largest, an action
    past an agent's own carrying out its action 0 (as SuperSuit's
    ``pad_action_space_v0`` does) and masked out in ``info["action_mask"]``.
    """

    metadata: ClassVar[dict[str, Any]] = {"name": "pursuit_v0",
                                          "render_modes": ["human", "rgb_array"],
                                          "render_fps": 10, "is_parallelizable": True}
    #: Control steps one `step` carries the actions out for.
    hold_steps = 1

    def __init__(self, world: WorldArg = "classic", estimator: str | None = None,
                 sensor_noise: float = 1.0, render_mode: str | None = None,
                 max_cycles: int | None = None, shared_spaces: bool = False,
                 record: str | Path | None = None, record_overwrite: bool = False) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of "
                             f"{self.metadata['render_modes']}; got {render_mode!r}")
        if max_cycles is not None and (isinstance(max_cycles, bool)
                                       or not isinstance(max_cycles, int) or max_cycles < 1):
            raise ValueError(f"max_cycles must be None (the world's time limit) or an "
                             f"integer >= 1; got {max_cycles!r}")
        self.world = configure_world(world, estimator=estimator, sensor_noise=sensor_noise)
        self.render_mode = render_mode
        #: `step`s after which every agent is truncated (None: the world's time limit).
        self.max_cycles = max_cycles
        self.shared_spaces = bool(shared_spaces)
        self.metadata = {**type(self).metadata,
                         "render_fps": render_fps(self.world, self.hold_steps)}
        self._window: Any = None  # human mode: a rendering.HumanRenderer, opened on first use
        self.possible_agents = agent_names(self.world)
        self.agent_index = {name: i for i, name in enumerate(self.possible_agents)}
        #: The world's name of each agent's robot (``evader_0`` → ``evader``).
        self.robot_names = {a: self.world.robots[i].name for a, i in self.agent_index.items()}
        self.agents: list[str] = []
        self.sim = build_simulation(self.world, range(self.world.n_robots))
        self._state = GlobalState(self.world)
        #: Space of `state()` (see `GlobalState` for its layout and `state_names`).
        self.state_space = self._state.space
        self.state_names = self._state.names
        self._np_random: np.random.Generator | None = None
        self._cycles = 0
        self._recorder = open_recording(self.world, record, record_overwrite)

    def _set_spaces(self, observation_spaces: list[spaces.Box], names: list[tuple[str, ...]],
                    action_spaces: list[spaces.Space]) -> None:
        """Cache each agent's spaces (PettingZoo's API test checks `action_space(a) is
        action_space(a)`, and seeding a space relies on it), shared if asked."""
        self._own_actions = [s.n if isinstance(s, spaces.Discrete) else 0 for s in action_spaces]
        self._padding = [0] * len(observation_spaces)
        if self.shared_spaces:
            size = max(s.shape[0] for s in observation_spaces)
            self._padding = [size - s.shape[0] for s in observation_spaces]
            low = np.zeros(size + 1, dtype=np.float32)
            high = np.ones(size + 1, dtype=np.float32)
            for s in observation_spaces:  # the widest bounds of each entry
                low[1:1 + s.shape[0]] = np.minimum(low[1:1 + s.shape[0]], s.low)
                high[1:1 + s.shape[0]] = np.maximum(high[1:1 + s.shape[0]], s.high)
            shared_obs = spaces.Box(low, high, dtype=np.float32)
            observation_spaces = [shared_obs] * len(observation_spaces)
            names = [("role", *n, *(f"padding_{k}" for k in range(p)))
                     for n, p in zip(names, self._padding, strict=True)]
            if all(isinstance(s, spaces.Discrete) for s in action_spaces):
                shared_act: spaces.Space = spaces.Discrete(max(self._own_actions))
            elif all(s == action_spaces[0] for s in action_spaces):
                shared_act = action_spaces[0]
            else:
                raise ValueError("shared_spaces needs Discrete actions or equal action spaces")
            action_spaces = [shared_act] * len(action_spaces)
        self._observation_spaces = dict(zip(self.possible_agents, observation_spaces,
                                            strict=True))
        self._action_spaces = dict(zip(self.possible_agents, action_spaces, strict=True))
        #: Name of each entry of each agent's observation.
        self.observation_names = dict(zip(self.possible_agents, names, strict=True))
        self._roles = np.array([ROLE_ENTRY[r.role] for r in self.world.robots],
                               dtype=np.float32)

    def __getstate__(self) -> dict[str, Any]:
        """Pickling and `copy.deepcopy`: everything but a ``human`` window and a
        recording (a copy does not record)."""
        return {**self.__dict__, "_window": None, "_recorder": None}

    def __setstate__(self, state: dict[str, Any]) -> None:
        """A copy continues the episode in progress bit for bit, and ``reset(seed=s)``
        gives it the original's episodes; its resets *without* a seed start a stream of
        its own (fresh entropy), so the copies SuperSuit's ``concat_vec_envs_v1`` makes
        (it pickles the env once per copy) play different episodes, seeded or not."""
        self.__dict__.update(state)
        self._np_random = None

    # -- what subclasses define ------------------------------------------------------------

    def _encode(self, index: int, obs: Observation) -> np.ndarray:
        raise NotImplementedError

    def _command(self, index: int, action: Any, obs: Observation) -> Command:
        raise NotImplementedError

    def _reset_parts(self, rngs: list[np.random.Generator]) -> None:
        del rngs

    def _agent_info(self, index: int) -> dict[str, object]:
        del index
        return {}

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
        each reset continues the generator's stream, so episodes differ (a copy's
        start a stream of their own: see `__setstate__`).

        `options` are accepted and not used, PettingZoo's convention: its envs take the
        options they know and ignore the rest, and its own API tests reset with an
        arbitrary one (``{"options": 1}``), so a warning would fail them under
        ``-W error``. (The gymnasium envs, whose checker resets with ``options={}`` only,
        refuse any option instead: `check_reset_options`.)
        """
        del options  # nothing here reads options (see above)
        if seed is not None or self._np_random is None:
            self._np_random, _ = seeding.np_random(seed)
        seeds = self._np_random.integers(0, SEED_BOUND, size=1 + self.world.n_robots)
        self.sim.reset(int(seeds[0]))
        self._reset_parts([np.random.default_rng(int(s)) for s in seeds[1:]])
        self.agents = self.possible_agents[:]
        self._cycles = 0
        if self._recorder is not None:
            self._recorder.start_episode(self.sim.seed)
            self._recorder.log_step(self.sim.record)
        if self.render_mode == "human":
            self.render()
        return self._observations(), self._infos()

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Carry out an action for every live agent for `hold_steps` control steps (fewer
        when the episode ends); rewards are summed over them."""
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self.agents]
        if missing or unknown:
            raise ValueError(f"step() needs one action for each live agent {self.agents}"
                             + (f"; missing {missing}" if missing else "")
                             + (f"; not live: {unknown}" if unknown else ""))
        chosen = [(self.agent_index[a], action) for a, action in actions.items()]
        summed = np.zeros(self.world.n_robots)
        for _ in range(self.hold_steps):
            commands = {i: self._command(i, action, self.sim.observation(i))
                        for i, action in chosen}
            commands.update(self.sim.decide(commands))  # robots no agent drives
            rec = self.sim.advance(commands)
            self.sim.learn(rec)
            summed += rec.rewards
            if self._recorder is not None:
                self._recorder.log_step(rec)
            if self.render_mode == "human":
                self.render()  # every control step: the window plays in real time
            if rec.done:
                break
        assert rec.game is not None
        self._cycles += 1
        truncated = bool(rec.game.truncated) or (self.max_cycles is not None
                                                 and self._cycles >= self.max_cycles)
        observations = self._observations()
        rewards = {a: float(summed[self.agent_index[a]]) for a in self.agents}
        terminations = dict.fromkeys(self.agents, bool(rec.game.terminated))
        truncations = dict.fromkeys(self.agents, truncated and not rec.game.terminated)
        infos = self._infos()
        if rec.done or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _observations(self) -> dict[str, np.ndarray]:
        out = {}
        for a in self.agents:
            i = self.agent_index[a]
            vector = self._encode(i, self.sim.observation(i))
            if self.shared_spaces:
                vector = np.concatenate([self._roles[i:i + 1], vector,
                                         np.zeros(self._padding[i], dtype=np.float32)])
            out[a] = vector
        return out

    def _infos(self) -> dict[str, dict[str, object]]:
        indices = [self.agent_index[a] for a in self.agents]
        return {a: {**info, **self._agent_info(i)} for a, i, info in
                zip(self.agents, indices, agents_info(self.sim, indices), strict=True)}

    def _own_action(self, index: int, action: Any) -> Any:
        """`action` in the agent's own action space: with `shared_spaces`, a padded
        Discrete action past its own carries out its action 0."""
        if self.shared_spaces and self._own_actions[index]:
            a = action_index(action, self._action_spaces[self.possible_agents[index]].n)
            if a is not None and a >= self._own_actions[index]:
                return 0
        return action

    def render(self) -> np.ndarray | None:
        """The arena and the true state: an (H, W, 3) uint8 frame (``rgb_array``; one a
        `step`, ``metadata["render_fps"]`` of them per simulated second), or drawn into a
        pygame window (``human``: `reset` and `step` do it by themselves, every control
        step, in real time; without a display it warns `NoDisplayWarning` and shows
        nothing); None otherwise."""
        if self.render_mode is None:
            return None
        assert self.sim.record is not None
        frame, self._window = draw_scene(self.world, self.sim.record, self.render_mode,
                                         self._window, fps=render_fps(self.world),
                                         title=f"robopursuit {self.world.name}")
        return frame

    def close(self) -> None:
        """Close the ``human`` window and finish the recording, if any (idempotent)."""
        if self._window is not None:
            self._window.close()
            self._window = None
        if self._recorder is not None:
            self._recorder.close()
            self._recorder = None


class MotionParallelEnv(RobotsParallelEnv):
    """Every robot an agent, under primitive control (``pursuit_motion_v0``).

    ## Description

    The robopursuit Pac-Man game with all robots driven by the caller, one move (or
    velocity) each per control step, in one `Simulation` (the CLI's). Each agent
    observes its own odometry and its estimator's beliefs of the others.

    ## Agents

    ``pursuer_0``, ..., ``evader_0``: the world's robots in world order (`robot_names`
    maps each to its robot's name in the world, e.g. ``evader``).

    ## Action Space

    Per agent, as `MotionEnv`: `Discrete(5)` (`Move`: STAY, NORTH, SOUTH, EAST, WEST),
    or with ``action_type="continuous"`` a `Box(-1, 1, (2,), float32)` velocity in
    units of the agent's current top speed. The same space for every agent.

    ## Observation Space

    Per agent, the `MotionEnv` vector of that robot (own state, beliefs of the others:
    means, velocities, σx, σy, ρ; scared times, elapsed time, pellets), float32, with
    the bounds in its `Box`; every agent's has the same size and bounds.
    With ``shared_spaces=True`` a ``role`` entry comes first (0 pursuer, 1 evader), so
    one policy shared by all agents knows which robot it drives.
    `observation_names[agent]` names every entry.

    ## Rewards

    The evader gets the game's score change; every pursuer its negative.

    ## Episode End

    For every agent at once: terminated on capture or a cleared board, truncated at the
    world's ``[game] time_limit_s`` or after `max_cycles` steps. All agents are then
    removed from `agents`.

    ## Arguments

    ``MotionParallelEnv(world="classic", action_type="discrete", estimator=None,
    sensor_noise=1.0, render_mode=None, max_cycles=None, shared_spaces=False,
    record=None, record_overwrite=False)``; `max_cycles`: steps after which the episode is
    truncated (None: the world's time limit); `shared_spaces`: the ``role`` entry (see
    `RobotsParallelEnv`); the rest mean what they mean for `MotionEnv` (`record`: a
    ``.rrd`` file that gets every control step of the episodes played, as ``robopursuit
    run --record`` writes; one that exists is refused unless ``record_overwrite=True``).

    ## Version History

    * v0: initial version; agents renamed ``<role>_<k>`` (``evader`` → ``evader_0``),
      `max_cycles`, `shared_spaces`, ``reset(options=...)`` accepted and ignored
      (PettingZoo's convention).
    """

    metadata: ClassVar[dict[str, Any]] = {**RobotsParallelEnv.metadata,
                                          "name": "pursuit_motion_v0"}

    def __init__(self, world: WorldArg = "classic",
                 action_type: ActionType = "discrete", estimator: str | None = None,
                 sensor_noise: float = 1.0, render_mode: str | None = None,
                 max_cycles: int | None = None, shared_spaces: bool = False,
                 record: str | Path | None = None, record_overwrite: bool = False) -> None:
        super().__init__(world, estimator, sensor_noise, render_mode, max_cycles,
                         shared_spaces, record, record_overwrite)
        self.action_type = action_type
        self._encoders = [MotionObservation(self.world, i) for i in range(self.world.n_robots)]
        action_space = motion_action_space(action_type)
        self._set_spaces([e.space for e in self._encoders], [e.names for e in self._encoders],
                         [action_space] * self.world.n_robots)

    def _encode(self, index: int, obs: Observation) -> np.ndarray:
        return self._encoders[index](obs)

    def _command(self, index: int, action: Any, obs: Observation) -> Command:
        return motion_command(action, self.action_type, obs.max_speed_mps,
                              self.possible_agents[index])


class BehaviorParallelEnv(RobotsParallelEnv):
    """Every robot an agent, choosing behaviors (the paper's multiagent setting;
    ``pursuit_v0``).

    ## Description

    The robopursuit Pac-Man game with every robot choosing a behavior every `hold_steps`
    control steps (`BehaviorEnv`'s action, for all robots at once), in one `Simulation`
    (the CLI's). Each agent observes its own feature vector φ(s), computed from its
    beliefs.

    ## Agents

    ``pursuer_0``, ..., ``evader_0``: the world's robots in world order (`robot_names`
    maps each to its robot's name in the world, e.g. ``evader``).

    ## Action Space

    Per agent, `Discrete(n_role)`: an index into `behavior_names[agent]`, the world's
    ``[behaviors]`` list of the agent's role (or `behaviors[role]`). With
    ``shared_spaces=True``, `Discrete(max n_role)` for every agent: an index past the
    agent's list carries out its first behavior, and is 0 in ``info["action_mask"]``.

    ## Observation Space

    Per agent, `Box(0, 1, (F_role,), float32)`: the features of its role, named in
    `observation_names[agent]` (see `features.py`; the last is ``bias``). With
    ``shared_spaces=True``, `Box(0, 1, (1 + max F_role,))` for every agent: a ``role``
    entry first (0 pursuer, 1 evader), then the features, zero-padded.

    ## Rewards

    The evader gets the game's score change; every pursuer its negative (a team reward),
    summed over the `hold_steps` control steps of a step.

    ## Episode End

    For every agent at once: terminated on capture or a cleared board, truncated at the
    world's ``[game] time_limit_s`` or after `max_cycles` steps. All agents are then
    removed from `agents`.

    ## Arguments

    ``BehaviorParallelEnv(world="classic", behaviors=None, hold_steps=1, estimator=None,
    sensor_noise=1.0, render_mode=None, max_cycles=None, shared_spaces=False,
    record=None, record_overwrite=False)``. `behaviors` maps a role ("pursuer", "evader")
    to the names its agents choose from. `hold_steps`: control steps each step's behaviors
    are carried out for (the project's learners use ``[learning] persistence_steps``, 5);
    ``metadata["render_fps"]`` is 1 / (control step × `hold_steps`), one ``rgb_array``
    frame a step in real time. `max_cycles`, `shared_spaces` and `record` as for
    `MotionParallelEnv`; the rest mean what they mean for `MotionEnv`.

    ## Info

    Per agent, as `MotionEnv`, plus ``behavior``: the behavior it carried out, and
    ``action_mask``: int8 over its action space, 1 for each behavior with something to
    act on now (see `BehaviorEnv`).

    ## Version History

    * v0: initial version; agents renamed ``<role>_<k>`` (``evader`` → ``evader_0``),
      `hold_steps`, `max_cycles`, `shared_spaces`, ``action_mask``,
      ``reset(options=...)`` accepted and ignored (PettingZoo's convention).
    """

    metadata: ClassVar[dict[str, Any]] = {**RobotsParallelEnv.metadata, "name": "pursuit_v0"}

    def __init__(self, world: WorldArg = "classic",
                 behaviors: Mapping[str, Sequence[str]] | None = None, hold_steps: int = 1,
                 estimator: str | None = None, sensor_noise: float = 1.0,
                 render_mode: str | None = None, max_cycles: int | None = None,
                 shared_spaces: bool = False, record: str | Path | None = None,
                 record_overwrite: bool = False) -> None:
        self.hold_steps = check_hold_steps(hold_steps)
        super().__init__(world, estimator, sensor_noise, render_mode, max_cycles,
                         shared_spaces, record, record_overwrite)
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
        #: Behavior of each action of each agent.
        self.behavior_names = {a: tuple(self._behaviors[i].names)
                               for a, i in self.agent_index.items()}
        self._set_spaces(
            [spaces.Box(0.0, 1.0, (len(f.names),), np.float32) for f in self._features],
            [tuple(f.names) for f in self._features],
            [spaces.Discrete(len(b.names)) for b in self._behaviors])
        self._chosen = [""] * self.world.n_robots

    def _reset_parts(self, rngs: list[np.random.Generator]) -> None:
        for behavior_set, rng in zip(self._behaviors, rngs, strict=True):
            behavior_set.reset(rng)
        self._chosen = [""] * self.world.n_robots

    def _encode(self, index: int, obs: Observation) -> np.ndarray:
        return self._features[index](obs).astype(np.float32)

    def _command(self, index: int, action: Any, obs: Observation) -> Command:
        names = self._behaviors[index].names
        b = action_index(self._own_action(index, action), len(names))
        if b is None:
            raise ValueError(f"{self.possible_agents[index]}: a behavior action is an index in "
                             f"0..{len(names) - 1} ({', '.join(names)}); got {action!r}")
        self._chosen[index] = names[b]
        self.sim.controllers[index].last_decision = Decision(names[b])
        return self._behaviors[index].command(b, obs)

    def _agent_info(self, index: int) -> dict[str, object]:
        agent = self.possible_agents[index]
        mask = np.zeros(self._action_spaces[agent].n, dtype=np.int8)
        mask[:self._own_actions[index]] = self._behaviors[index].acting(
            self.sim.observation(index))
        return {"behavior": self._chosen[index], "action_mask": mask}


def module_entries(cls: type[RobotsParallelEnv]
                   ) -> tuple[Callable[..., RobotsParallelEnv], Callable[..., AECEnv]]:
    """PettingZoo's module-style ``parallel_env`` and ``env`` of a parallel env class:
    its arguments, with ``shared_spaces=True`` unless told otherwise (what SuperSuit's
    vector envs and a policy shared by all agents need)."""

    def parallel_env(**kwargs: Any) -> RobotsParallelEnv:
        """The ParallelEnv (``shared_spaces=True`` by default)."""
        return cls(**{"shared_spaces": True, **kwargs})

    def env(**kwargs: Any) -> AECEnv:
        """The AEC form of ``parallel_env(**kwargs)`` (PettingZoo's `parallel_to_aec`)."""
        return parallel_to_aec(parallel_env(**kwargs))

    return parallel_env, env
