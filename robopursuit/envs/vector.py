"""gymnasium vector env at the motion level on the batched core (`robopursuit.batch`).

``gym.make_vec("robopursuit/PursuerMotion-v0", num_envs=256)`` (gymnasium picks the
registered ``vector_entry_point``; ``vectorization_mode="vector_entry_point"`` says so
explicitly) returns a `MotionVectorEnv`: B = `num_envs` copies of `MotionEnv` stepped as
one `BatchSimulation`, with the single env's observation layout, actions, rewards and
options. ``vectorization_mode="sync"`` / ``"async"`` still build gymnasium's own vector
envs of single `MotionEnv`s.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from robopursuit.batch import BatchSimulation
from robopursuit.batch.kernels import OUTCOMES
from robopursuit.compiling import njit
from robopursuit.envs.actions import ActionType, motion_action_space
from robopursuit.envs.arguments import (
    SEED_BOUND,
    WorldArg,
    agent_names,
    check_reset_options,
    check_role_and_render_mode,
    configure_world,
    robot_index,
)
from robopursuit.envs.observations import GlobalState, MotionObservation, motion_vector
from robopursuit.envs.opponents import Opponents
from robopursuit.envs.viewing import draw_scene, open_recording, render_fps
from robopursuit.navigation import Move


@njit(cache=True)
def _motion_vectors(active, own_pos, own_vel, mean, vel, cov, index, others, size_m,
                    speed_mps, scared_s, pursuers, scared_time_s, time_s, time_limit_s,
                    pellets_left, power_left, low, high, out):  # pragma: no cover
    """`MotionObservation` of robot `index` in every world in `active`, into (B, n)
    `out`: the single env's kernel on each world's slice (the same bits)."""
    for b in range(own_pos.shape[0]):
        if active[b]:
            out[b] = motion_vector(own_pos[b, index], own_vel[b, index], mean[b, index],
                                   vel[b, index], cov[b, index], index, others, size_m,
                                   speed_mps, scared_s[b], pursuers, scared_time_s,
                                   time_s[b], time_limit_s, pellets_left[b], power_left[b],
                                   low, high)



def seed_worlds(rngs: list[np.random.Generator | None], seed: Any) -> None:
    """Seed each world's generator for `reset`, as `SyncVectorEnv` seeds its envs.

    Args:
        rngs: (B,) the worlds' generators, replaced in place (None: not seeded yet).
        seed: None (unseeded worlds get fresh entropy, the others keep theirs), an int
            (world b gets seed + b) or one seed (or None) per world.

    Raises:
        ValueError: for a sequence of seeds whose length is not the world count.
    """
    b = len(rngs)
    if seed is None or isinstance(seed, (int, np.integer)):
        seeds = [None if seed is None else int(seed) + k for k in range(b)]
    else:
        seeds = list(seed)
        if len(seeds) != b:
            raise ValueError(f"reset(seed=...) takes one seed per world ({b}); got "
                             f"{len(seeds)}")
    for k, s in enumerate(seeds):
        if s is not None or rngs[k] is None:
            rngs[k], _ = seeding.np_random(s)

class MotionVectorEnv(VectorEnv):
    """B motion-level envs (`MotionEnv`: one pursuer or the evader, moved by the caller)
    on one `BatchSimulation`.

    Spaces: ``single_observation_space`` and ``single_action_space`` are `MotionEnv`'s
    (the same layout, `observation_names`); ``observation_space`` is (B, n) float32,
    ``action_space`` ``MultiDiscrete([5] * B)`` (discrete) or ``Box(-1, 1, (B, 2))``
    (continuous), as gymnasium's own vector envs batch them.

    Autoreset: ``NEXT_STEP`` (gymnasium's default, ``metadata["autoreset_mode"]``): the
    step that ends world b's episode returns its last observation with terminated or
    truncated; the next `step` resets world b alone (its action is ignored) and returns
    its first observation with reward 0 and neither flag. The other worlds go on.

    Seeds: ``reset(seed=s)`` seeds world b's generator with s + b (a list gives one seed
    per world), as `SyncVectorEnv` seeds its envs; each episode's simulation seed is
    drawn from it as `MotionEnv` draws it, so world b plays the episodes of
    ``MotionEnv.reset(seed=s + b)`` and its auto-resets.

    Arrays are NumPy; ``torch.from_numpy(obs)`` shares their memory without a copy (every
    step returns new arrays, so a tensor made from one stays valid).

    Args:
        num_envs: B.
        role, world, robot, action_type, estimator, sensor_noise, n_pursuers: as
            `MotionEnv`.
        opponents: as `MotionEnv`, but only controller *names* with a batched kernel
            (`batch.BATCH_CONTROLLERS`: ``random``, ``directional``, ``omniscient``,
            ``greedy``), one for all or a mapping from robot names / ``"pursuer"``.
        render_mode: None or ``"rgb_array"``: `render` returns world `render_world`'s
            frame.
        record: a ``.rrd`` path: world `render_world`'s steps are recorded, as the single
            env records its own.
        render_world: which world `render` draws and `record` writes (default 0).
        n_spaces, n_threads: pymunk spaces and threads of the core (default: at most 64
            worlds a space, 2 threads; `BatchSimulation`).
        record_overwrite: replace an existing `record` file (refused without it, as the
            single env refuses it).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10,
                                          "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, role: str = "pursuer", world: WorldArg = "classic",
                 robot: str | None = None, action_type: ActionType = "discrete",
                 estimator: str | None = None, sensor_noise: float = 1.0,
                 opponents: Opponents = None, render_mode: str | None = None,
                 record: str | Path | None = None, n_pursuers: int | None = None,
                 render_world: int = 0, n_spaces: int | None = None,
                 n_threads: int | None = None, record_overwrite: bool = False) -> None:
        check_role_and_render_mode(role, render_mode, self.metadata["render_modes"])
        self.world = configure_world(world, estimator=estimator, sensor_noise=sensor_noise,
                                     n_pursuers=n_pursuers)
        self.role = role
        self.index = robot_index(self.world, robot, role)
        self.robot = self.world.robots[self.index].name
        self.action_type = action_type
        self.single_action_space = motion_action_space(action_type)
        self._encoder = MotionObservation(self.world, self.index)
        self.single_observation_space = self._encoder.space
        #: Name of each observation entry (as `MotionEnv.observation_names`).
        self.observation_names = self._encoder.names
        controllers = _opponent_names(self.world, self.index, opponents)
        self.core = BatchSimulation(self.world, num_envs, driven=(self.index,),
                                    controllers=controllers, n_spaces=n_spaces,
                                    n_threads=n_threads)
        self.num_envs = self.core.n_worlds
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": render_fps(self.world)}
        if not 0 <= render_world < self.num_envs:
            raise ValueError(f"render_world must be a world index in 0..{self.num_envs - 1}; "
                             f"got {render_world!r}")
        self.render_world = int(render_world)
        self._recorder = open_recording(self.world, record, record_overwrite)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._obs = np.zeros((self.num_envs, len(self._encoder.names)), np.float32)
        enc = self._encoder
        self._enc_args = (self.index, enc.others, enc.size_m, enc.speed_mps,
                          enc.board.pursuers, enc.board.scared_time_s,
                          enc.board.time_limit_s, enc.low, enc.high)
        self._started = False
        self._everyone = np.ones(self.num_envs, dtype=bool)
        self._everyone.setflags(write=False)

    def __getstate__(self) -> dict[str, Any]:
        """Pickling and `copy.deepcopy`: a copy continues bit for bit (the core replays
        its history, `BatchSimulation.__getstate__`); it does not record."""
        return {**self.__dict__, "_recorder": None}

    # -- gymnasium API -----------------------------------------------------------------------

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode in every world.

        Args:
            seed: None, an int (world b gets seed + b) or one seed (or None) per world.
            options: none are taken (as `MotionEnv`).
        """
        check_reset_options(options)
        seed_worlds(self._rngs, seed)
        all_worlds = np.ones(self.num_envs, dtype=bool)
        self._reset_worlds(all_worlds)
        self._autoreset[:] = False
        self._started = True
        return self._observe(all_worlds), self._info()

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        """One control step of every world (worlds that ended at the last step reset).

        Raises:
            ValueError: an action of the wrong shape or dtype, or outside the action space
                (NaN, a component outside [-1, 1], a move outside 0..4), naming the world.
            RuntimeError: `step` before `reset`.
        """
        if not self._started:
            raise RuntimeError("call reset() before step()")
        restart = self._autoreset
        live = ~restart
        commands = self._commands(actions, live)
        if restart.any():
            self._reset_worlds(restart)
            rec = self.core.step(commands, active=live)
            terminated = rec.terminated & live
            truncated = rec.truncated & live
            rewards = np.where(restart, 0.0, rec.rewards[:, self.index])
        else:
            rec = self.core.step(commands)
            terminated, truncated = rec.terminated, rec.truncated
            rewards = rec.rewards[:, self.index].copy()
        self._autoreset = terminated | truncated
        if self._recorder is not None and not restart[self.render_world]:
            self._recorder.log_step(self.core.world_record(self.render_world))
        obs = self._observe(self._everyone)
        return obs, rewards, terminated, truncated, self._info()

    def render(self) -> np.ndarray | None:
        """World `render_world`'s frame (``rgb_array``): (H, W, 3) uint8."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass "
                            "render_mode='rgb_array' to gym.make_vec")
            return None
        frame, _ = draw_scene(self.world, self.core.world_record(self.render_world),
                              self.render_mode, None, fps=self.metadata["render_fps"],
                              title=f"robopursuit {self.world.name}", beliefs_of=self.index)
        return frame

    def close_extras(self, **kwargs: Any) -> None:
        """Finish the recording and stop the physics threads."""
        if self._recorder is not None:
            self._recorder.close()
            self._recorder = None
        self.core.close()

    # -- the translation ---------------------------------------------------------------------

    def _reset_worlds(self, worlds: np.ndarray) -> None:
        chosen = np.flatnonzero(worlds)
        seeds = []
        for k in chosen.tolist():
            rng = self._rngs[k]
            if rng is None:
                rng = self._rngs[k] = seeding.np_random(None)[0]
            sim_seed, _part_seed = rng.integers(0, SEED_BOUND, size=2)
            seeds.append(int(sim_seed))
        self.core.reset(seeds=seeds, worlds=chosen)
        if self._recorder is not None and worlds[self.render_world]:
            self._recorder.start_episode(int(self.core.seeds[self.render_world]))
            self._recorder.log_step(self.core.world_record(self.render_world))

    def _commands(self, actions: Any, live: np.ndarray) -> np.ndarray:
        """The core's commands of the driven robot, (B, 1) moves or (B, 1, 2) m/s."""
        c = motion_commands(actions, self.action_type, live,
                            self.core._speeds[:, self.index], self.robot)
        return c[:, None]

    def _observe(self, worlds: np.ndarray) -> np.ndarray:
        rec = self.core.record
        assert rec is not None
        out = np.empty_like(self._obs)
        (index, others, size_m, speed_mps, pursuers, scared_time_s, time_limit_s, low,
         high) = self._enc_args
        _motion_vectors(worlds, rec.own_position_m, rec.own_velocity_mps, rec.mean_m,
                        rec.belief_velocity_mps, rec.cov_m2, index, others, size_m, speed_mps,
                        rec.scared_s, pursuers, scared_time_s, rec.time_s, time_limit_s,
                        rec.pellets_left, rec.power_left, low, high, out)
        return out

    def _info(self) -> dict[str, Any]:
        """`MotionEnv`'s info of every world, batched as `SyncVectorEnv` batches it (each
        key with its ``_key`` mask)."""
        rec = self.core.record
        assert rec is not None
        # The record's arrays are new at every step and never written again: the info
        # hands them out as they are.
        err = rec.mean_m[:, self.index] - rec.positions_m
        codes = rec.outcome
        outcome = self._outcomes[codes]
        info: dict[str, Any] = {
            "score": rec.score,
            "outcome": outcome,
            "seed": rec.seed,
            "step": rec.step,
            "time_s": rec.time_s,
            "pellets_left": rec.pellets_left.sum(axis=1),
            "positions_m": rec.positions_m,
            "velocities_mps": rec.velocities_mps,
            "belief_error_m": np.hypot(err[..., 0], err[..., 1]),
        }
        for key in _INFO_KEYS:
            info[f"_{key}"] = self._everyone
        return info

    _outcomes = np.array(OUTCOMES, dtype=object)


#: The info keys of `MotionEnv` (`envs.info.step_info`), in its order.
_INFO_KEYS = ("score", "outcome", "seed", "step", "time_s", "pellets_left", "positions_m",
              "velocities_mps", "belief_error_m")


def motion_commands(actions: Any, action_type: str, live: np.ndarray,
                    max_speed_mps: np.ndarray, robot: str) -> np.ndarray:
    """One robot's motion actions in every world → its commands (`motion_command`
    batched): (B,) int64 moves, or (B, 2) velocities in m/s (a vector longer than 1
    shortened to length 1, then scaled to the robot's top speed now). Rows of worlds not
    `live` (about to reset) are ignored.

    Raises:
        ValueError: for the wrong shape or dtype, or an action outside the space in a live
            world, naming the world and the robot.
    """
    b = live.shape[0]
    a = actions if type(actions) is np.ndarray else np.asarray(actions)
    if action_type == "discrete":
        if a.shape != (b,) or a.dtype.kind not in "iu":
            raise ValueError(f"{robot}: actions must be a ({b},) integer array of moves (one "
                             f"per world); got shape {a.shape} and dtype {a.dtype}")
        if a.min() >= 0 and a.max() < len(Move):
            return a.astype(np.int64)  # every action a move: nothing to mask
        bad = live & ((a < 0) | (a >= len(Move)))
        if bad.any():
            w = int(np.flatnonzero(bad)[0])
            raise ValueError(f"world {w}: {robot}: a discrete motion action is a Move in "
                             f"0..{len(Move) - 1} ({', '.join(m.name for m in Move)}); "
                             f"got {a[w].item()!r}")
        return np.where(live, a, 0).astype(np.int64)
    if a.shape != (b, 2) or a.dtype.kind not in "fiu":
        raise ValueError(f"{robot}: actions must be a ({b}, 2) float array of velocities in "
                         f"units of the top speed (one row per world); got shape {a.shape} "
                         f"and dtype {a.dtype}")
    v = a.astype(np.float64)
    bad = live & ~(np.abs(v) <= 1.0).all(axis=1)  # NaN fails too
    if bad.any():
        w = int(np.flatnonzero(bad)[0])
        raise ValueError(f"world {w}: {robot}: a continuous motion action is a velocity "
                         f"(vx, vy) in units of the top speed, each a finite number in "
                         f"[-1, 1]; got {a[w].tolist()!r}")
    v = np.where(live[:, None], v, 0.0)
    norm = np.hypot(v[:, 0], v[:, 1])
    long = norm > 1.0
    if long.any():
        v[long] = v[long] / norm[long, None]
    return v * max_speed_mps[:, None]


def _opponent_names(world: Any, driven: int, opponents: Opponents) -> dict[int, str]:
    """`opponents` as {robot index: controller name} for the batch (names only)."""
    if opponents is None:
        return {}
    names = {r.name: i for i, r in enumerate(world.robots)}
    if isinstance(opponents, str):
        return {i: opponents for i in range(world.n_robots) if i != driven}
    if not isinstance(opponents, dict):
        raise ValueError("the batched vector env takes opponents by controller name (one "
                         "name, or a mapping from robot names / 'pursuer' to names); "
                         "Controller objects and policies need the single env "
                         "(vectorization_mode='sync')")
    chosen: dict[int, str] = {}
    for key, value in opponents.items():
        if not isinstance(value, str):
            raise ValueError(f"opponents[{key!r}]: the batched vector env takes controller "
                             f"names; got {type(value).__name__} (use "
                             "vectorization_mode='sync' for Controller objects)")
        if key == "pursuer":
            for i, r in enumerate(world.robots):
                if r.role == "pursuer" and i != driven:
                    chosen.setdefault(i, value)
        elif key in names:
            if names[key] == driven:
                raise ValueError(f"opponents: {key!r} is driven by the env's caller")
            chosen[names[key]] = value
        else:
            raise ValueError(f"opponents: world {world.name!r} has no robot {key!r}; robots "
                             f"are {', '.join(names)} (or 'pursuer' for every pursuer)")
    return chosen


class MotionParallelVectorEnv:
    """Every robot an agent (as `MotionParallelEnv`), in B worlds stepped together: dicts
    keyed by agent name of (B, ...) arrays, VMAS's shape of API.

    ``reset(seed=None) -> (observations, infos)``; ``step(actions) -> (observations,
    rewards, terminations, truncations, infos)``: `actions` maps every agent to its (B,)
    moves (or (B, 2) velocities in units of its top speed); every returned dict maps
    every agent to a (B, ...) array (observations (B, n_agent) float32, the agent's
    `MotionParallelEnv` observation; rewards, terminations, truncations (B,)). Infos map
    each agent to ``score``, ``outcome``, ``seed``, ``step``, ``time_s`` (B,) and
    ``positions_m`` (B, N, 2). `state()` is (B, len(state_names)) float32, the parallel
    env's `GlobalState` of every world, for centralized critics.

    Episodes end per world for all its agents at once and restart alone at the next
    `step` (NEXT_STEP autoreset, as `MotionVectorEnv`); `agents` always lists every
    agent. Seeds: ``reset(seed=s)`` seeds world b's generator with s + b, from which each
    episode's simulation seed is drawn as `MotionParallelEnv.reset` draws it, so world b
    plays ``MotionParallelEnv.reset(seed=s + b)``'s episode (bit for bit with one world
    per pymunk space).

    Args:
        num_envs: B.
        world, action_type, estimator, sensor_noise: as `MotionParallelEnv`.
        n_spaces, n_threads: as `MotionVectorEnv`.
    """

    metadata: ClassVar[dict[str, Any]] = {"name": "pursuit_motion_vector_v0",
                                          "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, world: WorldArg = "classic",
                 action_type: ActionType = "discrete", estimator: str | None = None,
                 sensor_noise: float = 1.0, n_spaces: int | None = None,
                 n_threads: int | None = None) -> None:
        self.world = configure_world(world, estimator=estimator, sensor_noise=sensor_noise)
        n = self.world.n_robots
        self.action_type = action_type
        self.possible_agents = agent_names(self.world)
        self.agents = self.possible_agents[:]
        self.agent_index = {a: i for i, a in enumerate(self.possible_agents)}
        self._encoders = [MotionObservation(self.world, i) for i in range(n)]
        action_space = motion_action_space(action_type)
        self._observation_spaces = {a: e.space for a, e in
                                    zip(self.possible_agents, self._encoders, strict=True)}
        self._action_spaces = dict.fromkeys(self.possible_agents, action_space)
        #: Name of each entry of each agent's observation.
        self.observation_names = {a: e.names for a, e in
                                  zip(self.possible_agents, self._encoders, strict=True)}
        self._state = GlobalState(self.world)
        #: Space of one world's `state()` row, and the names of its entries.
        self.state_space = self._state.space
        self.state_names = self._state.names
        self.core = BatchSimulation(self.world, num_envs, driven=tuple(range(n)),
                                    n_spaces=n_spaces, n_threads=n_threads)
        self.num_envs = self.core.n_worlds
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._everyone = np.ones(self.num_envs, dtype=bool)
        self._everyone.setflags(write=False)  # one kernel signature with MotionVectorEnv's
        self._started = False

    def observation_space(self, agent: str) -> gym.spaces.Space:
        """One world's observation space of `agent` (its arrays are (B, ...) of it)."""
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> gym.spaces.Space:
        """One world's action space of `agent`."""
        return self._action_spaces[agent]

    def reset(self, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, np.ndarray]]]:
        """Start an episode in every world (seeds as `MotionVectorEnv.reset`)."""
        check_reset_options(options)
        seed_worlds(self._rngs, seed)
        self._reset_worlds(self._everyone)
        self._autoreset[:] = False
        self._started = True
        return self._observations(), self._infos()

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """One control step of every world (worlds that ended at the last step reset).

        Raises:
            ValueError: a missing or unknown agent, or a bad action (naming the world and
                the agent).
        """
        if not self._started:
            raise RuntimeError("call reset() before step()")
        missing = [a for a in self.possible_agents if a not in actions]
        unknown = [a for a in actions if a not in self.agent_index]
        if missing or unknown:
            raise ValueError(f"step() needs one (B,) action array for each agent "
                             f"{self.possible_agents}" + (f"; missing {missing}" if missing
                                                          else "")
                             + (f"; unknown {unknown}" if unknown else ""))
        restart = self._autoreset
        live = ~restart
        speeds = self.core._speeds
        per_agent = [motion_commands(actions[a], self.action_type, live, speeds[:, i], a)
                     for i, a in enumerate(self.possible_agents)]
        commands = np.stack(per_agent, axis=1)
        if restart.any():
            self._reset_worlds(restart)
            rec = self.core.step(commands, active=live)
            terminated, truncated = rec.terminated & live, rec.truncated & live
            rewards = np.where(restart[:, None], 0.0, rec.rewards)
        else:
            rec = self.core.step(commands)
            terminated, truncated = rec.terminated, rec.truncated
            rewards = rec.rewards
        self._autoreset = terminated | truncated
        agents = self.possible_agents
        return (self._observations(), {a: rewards[:, i].copy() for i, a in enumerate(agents)},
                dict.fromkeys(agents, terminated), dict.fromkeys(agents, truncated),
                self._infos())

    def state(self) -> np.ndarray:
        """(B, len(state_names)) float32: every world's true state (`GlobalState`)."""
        rec = self.core.record
        assert rec is not None
        g = self._state
        robots = np.concatenate([rec.positions_m / g.size_m,
                                 rec.velocities_mps / g.speed_mps[None]], axis=2)
        board = g.board
        pursuers = board.pursuers
        scared = (rec.scared_s[:, pursuers] / board.scared_time_s if board.scared_time_s > 0
                  else np.zeros((self.num_envs, len(pursuers))))
        vector = np.concatenate([robots.reshape(self.num_envs, -1), scared,
                                 (rec.time_s / board.time_limit_s)[:, None],
                                 rec.pellets_left, rec.power_left], axis=1)
        return np.clip(vector, g.low, g.high).astype(np.float32)

    def close(self) -> None:
        """Stop the core's threads (idempotent)."""
        self.core.close()

    def _reset_worlds(self, worlds: np.ndarray) -> None:
        chosen = np.flatnonzero(worlds)
        seeds = []
        for k in chosen.tolist():
            rng = self._rngs[k]
            if rng is None:
                rng = self._rngs[k] = seeding.np_random(None)[0]
            seeds.append(int(rng.integers(0, SEED_BOUND, size=1 + self.world.n_robots)[0]))
        self.core.reset(seeds=seeds, worlds=chosen)

    def _observations(self) -> dict[str, np.ndarray]:
        rec = self.core.record
        assert rec is not None
        out = {}
        for a, enc in zip(self.possible_agents, self._encoders, strict=True):
            obs = np.empty((self.num_envs, len(enc.names)), np.float32)
            board = enc.board
            _motion_vectors(self._everyone, rec.own_position_m, rec.own_velocity_mps,
                            rec.mean_m, rec.belief_velocity_mps, rec.cov_m2, enc.index,
                            enc.others, enc.size_m, enc.speed_mps, rec.scared_s,
                            board.pursuers, board.scared_time_s, rec.time_s,
                            board.time_limit_s, rec.pellets_left, rec.power_left, enc.low,
                            enc.high, obs)
            out[a] = obs
        return out

    def _infos(self) -> dict[str, dict[str, np.ndarray]]:
        rec = self.core.record
        assert rec is not None
        shared = {"score": rec.score, "outcome": MotionVectorEnv._outcomes[rec.outcome],
                  "seed": rec.seed, "step": rec.step, "time_s": rec.time_s,
                  "positions_m": rec.positions_m}
        return {a: dict(shared) for a in self.possible_agents}


__all__ = ["MotionParallelVectorEnv", "MotionVectorEnv", "motion_commands"]
