"""gymnasium env at the motion level: the caller moves one robot, move by move."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from robopursuit.contract import Command, Observation
from robopursuit.envs.actions import ActionType, motion_action_space, motion_command
from robopursuit.envs.arguments import WorldArg
from robopursuit.envs.base import SingleRobotEnv
from robopursuit.envs.observations import MotionObservation
from robopursuit.envs.opponents import Opponents


class MotionEnv(SingleRobotEnv):
    """One pursuer (``robopursuit/PursuerMotion-v0``) or the evader
    (``robopursuit/EvaderMotion-v0``) under primitive control.

    ## Description

    The Pac-Man game of robopursuit in continuous space: disk robots in a walled arena
    (pymunk physics), each measuring range and bearing to the others through noisy
    sensors and tracking them with a Bayesian estimator. The caller drives one robot
    with the paper's five moves (or a velocity); every other robot is driven by its
    controller (the world's baselines, or `opponents`). The env runs the same
    `Simulation` as the `robopursuit` CLI; one `step` is one control step
    (``[physics] control_dt_s``, 0.1 s by default).

    The observation is what the robot *believes*: its own odometry and its estimator's
    beliefs of the others, never their true positions (those are in `info`, for
    evaluation).

    ## Action Space

    With ``action_type="discrete"`` (default), `Discrete(5)`, the `navigation.Move`:

    | Num | Action |
    |-----|--------|
    | 0   | STAY (brake to rest) |
    | 1   | NORTH (+y) |
    | 2   | SOUTH (-y) |
    | 3   | EAST (+x) |
    | 4   | WEST (-x) |

    A move is a desired velocity at the robot's top speed along the grid's lanes
    (`NavigationGrid.move_velocity`), tracked by the motors; into a wall it stops there.

    With ``action_type="continuous"``, `Box(-1, 1, (2,), float32)`: the desired velocity
    (vx, vy) in units of the robot's current top speed (a vector longer than 1 is
    shortened to length 1). An action outside the space (NaN, a component outside
    [-1, 1], a float for the discrete space) raises ValueError naming the robot.

    ## Observation Space

    `Box(low, high, (n,), float32)` with n = 4 + 7·(N − 1) + n_pursuers + 1 + P + Q for N
    robots, P pellets and Q power pellets (`observation_names` names every entry).
    W, H: arena width and height; v_max: a robot's base top speed.

    | Entries            | Observation                                        | Min | Max |
    |--------------------|----------------------------------------------------|-----|-----|
    | 0–1                | own position x / W, y / H (odometry)               | 0   | 1   |
    | 2–3                | own velocity vx / v_max, vy / v_max                | -1  | 1   |
    | per other robot j: |                                                    |     |     |
    | +0, +1             | believed position of j: mean x / W, y / H          | 0   | 1   |
    | +2, +3             | believed velocity of j / v_max,j                   | -1  | 1   |
    | +4, +5             | belief standard deviations σx / W, σy / H          | 0   | 1   |
    | +6                 | belief correlation ρ of x and y                    | -1  | 1   |
    | then               | each pursuer's scared time left / scared_time_s    | 0   | 1   |
    | then               | elapsed time / time_limit_s                        | 0   | 1   |
    | last P + Q         | 1 for each pellet, then power pellet, still there  | 0   | 1   |

    Other robots come in world order (pursuer_0, ..., evader), skipping the driven one.
    Entries are clipped to their bounds: a belief mean outside the arena is projected
    onto it, and a σ larger than the arena is capped at 1 ("anywhere").

    ## Rewards

    The game's score change from the robot's side (docs/design.md, The game). The evader gets it
    as is: +10 a pellet, +500 for the last one, −500 on capture, +200 for touching a
    scared pursuer, and −1 per move-time (−0.2 a control step on the bundled worlds).
    A pursuer gets its negative (the pursuers' shared team reward).

    ## Starting State

    Every robot at its start in the world file (`G` and `P` in the map), all pellets on
    the board, beliefs at the estimator's broad prior updated by the first measurement.
    Sensor noise and the other robots' random choices come from the episode's seed.

    ## Episode End

    Terminated on capture (a pursuer's centre within the sum of the radii of the
    evader's) or when the evader has eaten every pellet. Truncated at the world's
    ``[game] time_limit_s`` (60 s, 600 steps on ``small``; 150 s on ``classic``); the
    env needs no `TimeLimit` wrapper.

    ## Arguments

    ```python
    import gymnasium as gym
    import robopursuit
    env = gym.make("robopursuit/PursuerMotion-v0", world="classic", robot=None,
                   action_type="discrete", estimator=None, sensor_noise=1.0,
                   opponents=None, render_mode=None, record=None, n_pursuers=None,
                   record_overwrite=False)
    ```

    * `world`: a bundled world's name (``classic``, ``small``, ``corridors``, ``open``)
      or a path to a TOML world file, or a `World`. Errors raise `WorldError`.
    * `robot`: name of the driven robot (default: the first pursuer, or the evader).
    * `action_type`: ``"discrete"`` or ``"continuous"``.
    * `estimator`: estimator of every robot (``raw``, ``ukf``, ``polar``, ``grid``,
      ``truth``); default: the world's ``[estimation] method``.
    * `sensor_noise`: factor on every noise σ of the world's sensor (1: as in the file).
    * `opponents`: who drives the other robots: a baseline name (``"random"``), a
      `Controller`, a callable `Observation -> command`, or a mapping from robot names
      (or ``"pursuer"`` for all pursuers) to these; default: the world's controllers.
    * `render_mode`: None, ``"rgb_array"``: `render()` returns an (H, W, 3) uint8
      frame of the arena, the robots' true positions and the driven robot's beliefs
      (2σ ellipses), or ``"human"``: `reset` and `step` show that frame in a pygame
      window, one per control step at ``metadata["render_fps"]`` (real time; without a
      display it warns `NoDisplayWarning` and shows nothing). `close()` closes it.
    * `n_pursuers`: how many of the world's pursuers play (the first ones; default
      all). ``robopursuit/LonePursuer-v0`` is `BehaviorEnv` with ``n_pursuers=1``: one
      pursuer against the evader, where the driven robot decides the game.
    * `record`: a ``.rrd`` path: every control step of the episodes played is written
      to a Rerun recording, the one ``robopursuit run --record`` writes (for a behavior
      env with the caller's chosen behaviors); `close()` finishes the file. A copy of
      the env (pickle, deepcopy) does not record. A file that exists is refused
      (`RecordingError`) unless ``record_overwrite=True``, as the command line refuses
      one without ``--force``.

    ## Info

    ``score`` (the game score so far), ``outcome`` ("captured", "cleared", "timeout";
    "" while running), ``seed`` (the episode's simulation seed), ``step``, ``time_s``,
    true ``positions_m`` and ``velocities_mps`` (N, 2), ``pellets_left`` and
    ``belief_error_m`` (N,, the driven robot's belief errors): for evaluation only.

    ## Version History

    * v0: initial version.
    """

    def __init__(self, role: str = "pursuer", world: WorldArg = "classic",
                 robot: str | None = None, action_type: ActionType = "discrete",
                 estimator: str | None = None, sensor_noise: float = 1.0,
                 opponents: Opponents = None, render_mode: str | None = None,
                 record: str | Path | None = None, n_pursuers: int | None = None,
                 record_overwrite: bool = False) -> None:
        self.action_type = action_type
        self.action_space = motion_action_space(action_type)
        super().__init__(role, world, robot, estimator, sensor_noise, opponents, render_mode,
                         record, n_pursuers, record_overwrite)
        self._encoder = MotionObservation(self.world, self.index)
        self.observation_space = self._encoder.space
        #: Name of each observation entry.
        self.observation_names = self._encoder.names

    def _encode(self, obs: Observation) -> np.ndarray:
        return self._encoder(obs)

    def _command(self, action: Any, obs: Observation) -> Command:
        return motion_command(action, self.action_type, obs.max_speed_mps, self.robot)
