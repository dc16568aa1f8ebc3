"""gymnasium env at the behavior level: the caller chooses one robot's behavior each step."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from robopursuit.behaviors import BehaviorSet
from robopursuit.contract import Command, Decision, Observation
from robopursuit.envs.actions import action_index
from robopursuit.envs.arguments import WorldArg, check_hold_steps
from robopursuit.envs.base import SingleRobotEnv
from robopursuit.envs.opponents import Opponents
from robopursuit.features import FeatureMap


class BehaviorEnv(SingleRobotEnv):
    """One pursuer (``robopursuit/Pursuer-v0``) or the evader (``robopursuit/Evader-v0``)
    choosing behaviors, as the paper's learners do; ``robopursuit/LonePursuer-v0``: the
    only pursuer (``n_pursuers=1``) against the evader.

    ## Description

    The robopursuit Pac-Man game (see `MotionEnv`), one level up: every `hold_steps`
    control steps (1 by default) the caller picks a *behavior* for its robot (for a
    pursuer: chase, intercept, ...; for the evader: collect, flee, ...) and the behavior
    turns the robot's beliefs and the map into a move (`behaviors.BehaviorSet`). The
    observation is the robot's feature vector φ(s) (`features.FeatureMap`):
    probabilities computed from its estimator's beliefs, the input of the project's own
    `LinearQ` learner. Every other robot is driven by its controller (the world's, or
    `opponents`). The env runs the same `Simulation` as the CLI.

    ## Action Space

    `Discrete(n)`: the index of a behavior in `behavior_names`, the world's
    ``[behaviors] pursuer`` (or ``evader``) list unless `behaviors` is given. With the
    defaults a behavior is held by the robot's own move logic until it enters a new
    grid cell, so choosing the same behavior again continues it.

    ## Observation Space

    `Box(0, 1, (F,), float32)`: the features of the robot's role, named in
    `observation_names` (the last is the constant ``bias``). For a pursuer, e.g.:

    | Feature            | Observation                                                |
    |--------------------|------------------------------------------------------------|
    | evader_near        | P(the evader within `near_m` path distance)                |
    | evader_reach       | P(the evader within `far_m`)                               |
    | evader_distance    | expected path distance to the evader / the longest path    |
    | teammate_nearer    | P(a teammate is nearer the evader than I am)               |
    | evader_in_sight    | P(the evader is in my line of sight)                       |
    | scared             | my remaining scared time / scared_time_s                   |
    | pellets_left       | fraction of pellets still on the board                     |
    | bias               | 1                                                          |

    `features.py` documents every feature of both roles; all are computed from beliefs,
    never from the true state.

    ## Rewards

    As `MotionEnv`: the evader gets the game's score change (+10 a pellet, +500 for the
    last one, −500 on capture, +200 for a scared pursuer, −1 per move-time); a pursuer
    gets its negative.

    ## Starting State

    Every robot at its start in the world file, all pellets on the board, beliefs at
    the estimator's prior updated by the first measurement.

    ## Episode End

    Terminated on capture or when every pellet is eaten; truncated at the world's
    ``[game] time_limit_s``.

    ## Arguments

    ```python
    import gymnasium as gym
    import robopursuit
    env = gym.make("robopursuit/Pursuer-v0", world="classic", robot=None, behaviors=None,
                   hold_steps=1, estimator=None, sensor_noise=1.0, opponents=None,
                   render_mode=None, record=None, n_pursuers=None, record_overwrite=False)
    ```

    * `world`: a bundled world's name or a TOML path or a `World`; errors raise
      `WorldError`.
    * `robot`: name of the driven robot (default: the first pursuer, or the evader).
    * `behaviors`: names of the behaviors to choose from (default: the world's list).
    * `hold_steps`: control steps each chosen behavior drives the robot for; one `step`
      then returns the sum of their rewards (an SMDP step). 1 by default; the project's
      `LinearQ` learners hold a behavior for ``[learning] persistence_steps`` (5).
      ``metadata["render_fps"]`` is 1 / (control step × `hold_steps`): one `rgb_array`
      frame a `step`, played back in real time.
    * `estimator`, `sensor_noise`, `opponents`, `render_mode`, `record`, `n_pursuers`: as
      for `MotionEnv`.

    ## Info

    As `MotionEnv`, plus ``behavior``: the name of the behavior carried out, and
    ``action_mask``: (n,) int8, 1 for each behavior that has something to act on now
    (`BehaviorSet.acting`). An evader's ``flee`` and ``hide`` need a pursuer credibly
    within ``threat_radius_m``, ``power`` a power pellet left, ``hunt`` a scared pursuer
    in reach; without it they fall back to ``collect-safe``, so masked actions move like
    that one. Pursuer behaviors always act (all 1). When none would act, all are 1. Use
    it as gymnasium does: ``env.action_space.sample(mask=info["action_mask"])``.

    ## Version History

    * v0: initial version; ``action_mask`` in `info`; ``render_fps`` counts `hold_steps`.
    """

    def __init__(self, role: str = "pursuer", world: WorldArg = "classic",
                 robot: str | None = None, behaviors: Sequence[str] | None = None,
                 hold_steps: int = 1, estimator: str | None = None,
                 sensor_noise: float = 1.0, opponents: Opponents = None,
                 render_mode: str | None = None, record: str | Path | None = None,
                 n_pursuers: int | None = None, record_overwrite: bool = False) -> None:
        self.hold_steps = check_hold_steps(hold_steps)
        super().__init__(role, world, robot, estimator, sensor_noise, opponents, render_mode,
                         record, n_pursuers, record_overwrite)
        self.behaviors = BehaviorSet(self.world, self.sim.navigation, self.index,
                                     None if behaviors is None else tuple(behaviors))
        self.features = FeatureMap(self.world, self.sim.navigation, self.index)
        #: Behavior of each action.
        self.behavior_names: tuple[str, ...] = tuple(self.behaviors.names)
        #: Name of each observation entry.
        self.observation_names: tuple[str, ...] = tuple(self.features.names)
        self.action_space = spaces.Discrete(len(self.behavior_names))
        self.observation_space = spaces.Box(0.0, 1.0, (len(self.observation_names),),
                                            np.float32)
        self._behavior = ""

    def _reset_parts(self, rng: np.random.Generator) -> None:
        self.behaviors.reset(rng)
        self._behavior = ""

    def _encode(self, obs: Observation) -> np.ndarray:
        return self.features(obs).astype(np.float32)

    def _command(self, action: Any, obs: Observation) -> Command:
        b = action_index(action, len(self.behavior_names))
        if b is None:
            raise ValueError(f"{self.robot}: a behavior action is an index in "
                             f"0..{len(self.behavior_names) - 1} "
                             f"({', '.join(self.behavior_names)}); got {action!r}")
        self._behavior = self.behavior_names[b]
        self.sim.controllers[self.index].last_decision = Decision(self._behavior)
        return self.behaviors.command(b, obs)

    def _extra_info(self) -> dict[str, object]:
        mask = self.behaviors.acting(self.sim.observation(self.index))
        return {"behavior": self._behavior, "action_mask": mask.astype(np.int8)}
