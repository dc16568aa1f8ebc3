"""What every adapter in `envs/` shares: world options, the simulation, encodings, info.

The adapters hold no simulation of their own. They build one `Simulation` (the class the
CLI and the project's learners use), mark the robots their caller drives, and translate
actions into `Command`s and `Observation`s into arrays. Nothing here moves a robot,
estimates or learns; the encodings only rescale what the estimator already believes.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from gymnasium import spaces

from robopursuit.assembly import is_controller
from robopursuit.compiling import njit
from robopursuit.contract import (
    Command,
    Controller,
    Decision,
    Observation,
)
from robopursuit.navigation import Move
from robopursuit.simulation import Simulation, StepRecord
from robopursuit.world import (
    World,
    WorldError,
    load_world,
    params_to_json,
    world_from_params,
)

if TYPE_CHECKING:
    from robopursuit.recording import Recorder
    from robopursuit.rendering import HumanRenderer

#: Edge in pixels of the longer side of a rendered frame.
FRAME_SIZE_PX = 480

#: A policy for a robot the caller does not drive: its observation → a command.
Policy = Callable[[Observation], Command]
#: How a robot that the caller does not drive is controlled: a registered controller's
#: name or a ``module:attr`` spec (`assembly.build_controller`; see `robopursuit.registry`
#: and `robopursuit.usercode`), a `Controller`, or a `Policy`.
Opponent = str | Controller | Policy
#: `opponents` option of every env: one `Opponent` for all the other robots, or a mapping
#: from a robot's name (``"pursuer_1"``, ``"evader"``) or the role ``"pursuer"`` (every
#: pursuer not named otherwise) to an `Opponent`. Robots not mentioned keep the world's.
Opponents = Opponent | Mapping[str, Opponent] | None

ActionType = Literal["discrete", "continuous"]
ACTION_TYPES: tuple[str, ...] = ("discrete", "continuous")

#: Upper bound of the seeds drawn from an env's `np_random` for the simulation.
SEED_BOUND = 2**63 - 1

#: The sensor fields `sensor_noise` scales (every noise σ; not range limits or dropout).
NOISE_FIELDS = ("range_sigma_m", "range_sigma_per_m", "bearing_sigma_rad",
                "own_position_sigma_m", "own_velocity_sigma_mps")


#: What the envs' `world` argument takes: a bundled world's name, a TOML path, a `World`,
#: or a world's tables (`World.params` as `world.params_to_json` writes them: what a
#: gymnasium spec stores).
WorldArg = str | Path | World | Mapping[str, object]


def configure_world(world: WorldArg, estimator: str | None = None,
                    sensor_noise: float = 1.0, n_pursuers: int | None = None) -> World:
    """The world an env runs: loaded, with the env's estimator and sensor-noise options.

    Args:
        world: a bundled world's name, a TOML path, a `World` or its tables.
        estimator: estimator name overriding the world's ``[estimation] method``.
        sensor_noise: factor on every noise σ of the world's ``[sensor]`` table
            (`NOISE_FIELDS`); 1 keeps the world's sensor, 0 makes it noiseless.
        n_pursuers: how many pursuers play (the first of the world's starts; None: all),
            the world's ``[pursuers] count``.

    Raises:
        WorldError: for a missing or invalid world file, an unknown estimator, a
            sensor-noise factor that is negative or makes a σ leave its range, or more
            pursuers than the world has starts.
    """
    if isinstance(world, World):
        w = world
    elif isinstance(world, Mapping):
        w = world_from_params(world, "keyword world")
    else:
        w = load_world(world)
    if (isinstance(sensor_noise, bool) or not isinstance(sensor_noise, (int, float))
            or not math.isfinite(sensor_noise) or sensor_noise < 0):
        raise WorldError("keyword sensor_noise", "", f"expected a finite number >= 0 (a "
                         f"factor on the world's sensor noise σ), got {sensor_noise!r}")
    if estimator is not None:  # each keyword applied on its own, named in its errors
        w = w.with_overrides(source="keyword estimator", estimation={"method": estimator})
    if n_pursuers is not None:
        w = w.with_overrides(source="keyword n_pursuers", pursuers={"count": n_pursuers})
    if sensor_noise != 1.0:
        sensor = w.params["sensor"]
        scaled = {k: float(sensor[k]) * float(sensor_noise) for k in NOISE_FIELDS}
        try:
            w = w.with_overrides(source="keyword sensor_noise", sensor=scaled)
        except WorldError as exc:
            raise WorldError(exc.path, exc.key, f"sensor_noise={sensor_noise:g} scales it "
                             f"out of range ({exc.message})") from None
    return w


def json_world(world: WorldArg) -> WorldArg:
    """`world` as a gymnasium spec can store it (``spec.to_json()``): a `World` object
    becomes its tables (`World.params` in strict JSON, `world.params_to_json`), anything
    else stays as given."""
    return params_to_json(world.params) if isinstance(world, World) else world


def agent_names(world: World) -> list[str]:
    """PettingZoo agent names of the world's robots, in world order: ``<role>_<k>``,
    k counting within the role (``pursuer_0``, ..., ``evader_0``), the form SuperSuit's
    ``agent_indicator_v0(type_only=True)`` reads a role from."""
    counts: dict[str, int] = {}
    names = []
    for r in world.robots:
        names.append(f"{r.role}_{counts.get(r.role, 0)}")
        counts[r.role] = counts.get(r.role, 0) + 1
    return names


def check_hold_steps(hold_steps: object) -> int:
    """`hold_steps` validated: an integer >= 1."""
    if isinstance(hold_steps, bool) or not isinstance(hold_steps, int) or hold_steps < 1:
        raise ValueError(f"hold_steps must be an integer >= 1; got {hold_steps!r}")
    return hold_steps


def check_reset_options(options: Mapping[str, object] | None) -> None:
    """Reject `reset` options in the gymnasium envs: they take none (every setting is an
    argument of the constructor or lives in the world file), and an option silently
    ignored would be worse than an error.

    Raises:
        ValueError: for a non-empty `options`.
    """
    if options:
        raise ValueError(f"reset() takes no options (got {sorted(options)}); set the episode "
                         "with reset(seed=...) and everything else when making the env "
                         "(world, estimator, sensor_noise, opponents, ...)")


def robot_index(world: World, robot: str | None, role: str) -> int:
    """Index of the robot an env drives: by name, or the first robot of `role`.

    Raises:
        ValueError: for a name that is not a robot of `role` in the world.
    """
    if robot is None:
        return next(i for i, r in enumerate(world.robots) if r.role == role)
    for i, r in enumerate(world.robots):
        if r.name == robot:
            if r.role != role:
                raise ValueError(f"robot {robot!r} is the {r.role}, but this env drives a "
                                 f"{role}; choose one of {_names(world, role)}")
            return i
    raise ValueError(f"world {world.name!r} has no robot {robot!r}; its {role}s are "
                     f"{_names(world, role)}")


def _names(world: World, role: str) -> str:
    return ", ".join(repr(r.name) for r in world.robots if r.role == role)


class DrivenByCaller(Controller):
    """The controller slot of a robot an env's caller drives.

    The simulation never asks it for a decision (the env passes the robot's command to
    `Simulation.step`); it marks the robot as observing through its estimator, whatever
    controller the world names for it (an ``omniscient`` one would otherwise see truth).
    """

    learns = False

    def __init__(self, name: str) -> None:
        self.name = name
        #: What the caller chose, copied by the simulation into `StepRecord.decisions`
        #: (e.g. ``Decision("chase")``), so recordings show it.
        self.last_decision: Decision | None = None

    def reset(self, rng: np.random.Generator) -> None:
        del rng  # nothing to randomize: the caller decides
        self.last_decision = None

    def decide(self, obs: Observation) -> Command:
        raise RuntimeError(f"{self.name} is driven by the env's caller; pass its command to "
                           "Simulation.step(commands=...)")

    def feedback(self, reward: float, obs: Observation, done: bool) -> None:
        del reward, obs, done  # the caller's learner gets the reward from the env


def _is_controller(x: object) -> bool:
    """Whether an opponent is a controller object (rather than a name or a policy)."""
    return is_controller(x)


def build_simulation(world: World, driven: Iterable[int], opponents: Opponents = None
                     ) -> Simulation:
    """The simulation of an env: its caller drives `driven`, `opponents` the others.

    Raises:
        WorldError: for an unknown baseline name (named as the ``opponents`` keyword's).
        UserCodeError: (a `registry.SpecError`) an opponent's user code that raised or has
            the wrong signature when built, naming the spec.
        ValueError: for an `opponents` key that names no robot, or names a driven robot.
    """
    driven = set(driven)
    controllers: dict[int, object] = {i: DrivenByCaller(world.robots[i].name) for i in driven}
    chosen = _assign_opponents(world, driven, opponents)
    for i, opponent in chosen.items():
        if not (isinstance(opponent, str) or callable(opponent) or _is_controller(opponent)):
            raise ValueError(f"opponent for {world.robots[i].name} must be a baseline name, "
                             f"a Controller or a callable Observation -> command; got "
                             f"{type(opponent).__name__}")
        controllers[i] = opponent
    # The simulation assembles every robot's controller (`assembly.build_controllers`),
    # so the opponents and the world's own share one `Shared` (one learner of pursuers).
    try:
        return Simulation(world, controllers=controllers)
    except WorldError as exc:  # the keyword's value is at fault, not the world file
        for i in chosen:
            name = world.robots[i].name
            if exc.key == f"controllers.{name}":
                raise WorldError("keyword opponents", f"opponents.{name}",
                                 exc.message) from None
        raise


def _assign_opponents(world: World, driven: set[int], opponents: Opponents
                      ) -> dict[int, Opponent]:
    """Which opponent drives each robot that the caller does not drive."""
    others = [i for i in range(world.n_robots) if i not in driven]
    if opponents is None:
        return {}
    if not isinstance(opponents, Mapping):
        if _is_controller(opponents) and len(others) > 1:
            raise ValueError("one Controller instance cannot drive several robots; pass a "
                             "mapping {robot name: controller}")
        return dict.fromkeys(others, opponents)
    names = {r.name: i for i, r in enumerate(world.robots)}
    chosen: dict[int, Opponent] = {}
    for key in opponents:
        if key != "pursuer" and key not in names:
            raise ValueError(f"opponents: world {world.name!r} has no robot {key!r}; robots "
                             f"are {', '.join(names)} (or 'pursuer' for every pursuer)")
        if key in names and names[key] in driven:
            raise ValueError(f"opponents: {key!r} is driven by the env's caller")
    if "pursuer" in opponents:
        pursuers = [i for i in others if world.robots[i].role == "pursuer"]
        if _is_controller(opponents["pursuer"]) and len(pursuers) > 1:
            raise ValueError("one Controller instance cannot drive several pursuers; name "
                             "each pursuer in `opponents`")
        chosen.update(dict.fromkeys(pursuers, opponents["pursuer"]))
    for key, opponent in opponents.items():
        if key in names:
            chosen[names[key]] = opponent
    return chosen


# ------------------------------------------------------------------------------------------
# Motion level: actions and observations
# ------------------------------------------------------------------------------------------


def motion_action_space(action_type: str) -> spaces.Space:
    """`Discrete(5)` moves (`Move`) or a (2,) velocity in units of the top speed."""
    if action_type == "discrete":
        return spaces.Discrete(len(Move))
    if action_type == "continuous":
        return spaces.Box(-1.0, 1.0, (2,), np.float32)
    raise ValueError(f"action_type must be one of {', '.join(ACTION_TYPES)}; "
                     f"got {action_type!r}")


def action_index(action: object, n: int) -> int | None:
    """A discrete action as an index in 0..n-1, or None when it is not one.

    Accepts what `spaces.Discrete(n).contains` accepts: a Python or NumPy integer, or a
    0-d integer array; a float such as 1.0 or NaN is not an action of a discrete space.
    """
    if isinstance(action, np.ndarray) and action.shape == () and action.dtype.kind in "iu":
        action = int(action)
    if isinstance(action, (int, np.integer)) and not isinstance(action, bool) and 0 <= action < n:
        return int(action)
    return None


def motion_command(action: object, action_type: str, max_speed_mps: float,
                   robot: str = "the robot") -> Command:
    """A motion action → the simulation's command.

    Args:
        action: a `Move` index (discrete) or a (2,) velocity in units of the top speed,
            each component a finite number in [-1, 1]; a vector longer than 1 is shortened
            to length 1.
        action_type: "discrete" or "continuous".
        max_speed_mps: the robot's top speed now (scared pursuers are slower).
        robot: the robot's name, for the error message.

    Raises:
        ValueError: an action outside the action space (gymnasium's convention: an error,
            not a silent clip), naming the robot and the value.
    """
    if action_type == "discrete":
        move = action_index(action, len(Move))
        if move is None:
            raise ValueError(f"{robot}: a discrete motion action is a Move in "
                             f"0..{len(Move) - 1} ({', '.join(m.name for m in Move)}); "
                             f"got {action!r}")
        return move
    v = np.asarray(action, dtype=float) if _numeric(action) else np.empty(0)
    # The shape exactly (2,), as `Box.contains` asks: a (1, 2) batch of one is refused.
    if v.shape != (2,) or not (np.all(np.abs(v) <= 1.0)):  # False for NaN too
        raise ValueError(f"{robot}: a continuous motion action is a velocity (vx, vy) in "
                         f"units of the top speed, each a finite number in [-1, 1]; got "
                         f"{action!r}")
    norm = float(np.hypot(v[0], v[1]))
    if norm > 1.0:
        v = v / norm
    return v * max_speed_mps


def _numeric(action: object) -> bool:
    """Whether `action` converts to a float array (not a string, None or a ragged list)."""
    try:
        return np.asarray(action).dtype.kind in "fiu"
    except ValueError:
        return False


class _Board:
    """The entries both observation vectors end with, as everyone sees them: every
    pursuer's remaining scared time / `scared_time_s`, elapsed time / `time_limit_s`, and
    1 for each pellet and each power pellet still on the board."""

    def __init__(self, world: World) -> None:
        arena = world.arena
        self.pursuers = np.array(world.pursuer_indices, dtype=int)
        self.scared_time_s = world.game.scared_time_s
        self.time_limit_s = world.game.time_limit_s
        #: Names of the entries (all in [0, 1]).
        self.names: list[str] = [f"{world.robots[p].name}.scared" for p in self.pursuers]
        self.names += ["time"]
        self.names += [f"pellet_{k}" for k in range(len(arena.pellets_m))]
        self.names += [f"power_pellet_{k}" for k in range(len(arena.power_pellets_m))]

    def __call__(self, scared_s: np.ndarray, time_s: float, pellets_left: np.ndarray,
                 power_left: np.ndarray) -> np.ndarray:
        scared = (scared_s[self.pursuers] / self.scared_time_s if self.scared_time_s > 0
                  else np.zeros(len(self.pursuers)))
        return np.concatenate([scared, [time_s / self.time_limit_s], pellets_left,
                               power_left])


class MotionObservation:
    """Encodes a robot's `Observation` as the motion envs' float32 vector.

    Layout (all dimensionless; `names` gives each entry's name):

    * own state: x / W, y / H, vx / v_max, vy / v_max;
    * for every other robot j, in world order: its believed mean x / W and y / H, believed
      velocity / v_max,j (x, y), the belief's standard deviations σx / W and σy / H and
      their correlation ρ;
    * every pursuer's remaining scared time / `scared_time_s`;
    * elapsed time / `time_limit_s`;
    * 1 for each pellet and each power pellet still on the board, else 0.

    W, H are the arena's width and height, v_max a robot's base top speed. Each entry is
    clipped to its bound in `space`: a robot is inside the arena and no faster than its
    top speed, so a belief mean outside (a noisy fix beyond a wall) is projected back; a
    σ beyond the arena's size says no more than "anywhere", so it is capped at 1.
    """

    def __init__(self, world: World, index: int) -> None:
        self.index = index
        arena = world.arena
        self.size_m = np.array([arena.width_m, arena.height_m])
        self.speed_mps = np.array([r.max_speed_mps for r in world.robots])
        self.others = np.array([j for j in range(world.n_robots) if j != index], dtype=int)
        self._board = _Board(world)
        robots = world.robots
        names = ["own.x", "own.y", "own.vx", "own.vy"]
        low = [0.0, 0.0, -1.0, -1.0]
        high = [1.0, 1.0, 1.0, 1.0]
        for j in self.others:
            n = robots[j].name
            names += [f"{n}.x", f"{n}.y", f"{n}.vx", f"{n}.vy", f"{n}.sigma_x",
                      f"{n}.sigma_y", f"{n}.rho"]
            low += [0.0, 0.0, -1.0, -1.0, 0.0, 0.0, -1.0]
            high += [1.0] * 7
        names += self._board.names
        low += [0.0] * (len(names) - len(low))
        high += [1.0] * (len(names) - len(high))
        #: Name of each entry of the vector.
        self.names: tuple[str, ...] = tuple(names)
        self.low = np.array(low, dtype=np.float32)
        self.high = np.array(high, dtype=np.float32)
        #: The observation space (one object, reused).
        self.space = spaces.Box(self.low, self.high, dtype=np.float32)

    def __call__(self, obs: Observation) -> np.ndarray:
        """The (len(names),) float32 vector of one observation (a new array each call).

        One compiled call (`_motion_vector`): the same operations as `reference`, in the
        same order, so the same bits, at a fraction of the cost of the NumPy calls.
        """
        b, board = obs.beliefs, self._board
        return _motion_vector(
            obs.position_m, obs.velocity_mps, b.mean_m, b.velocity_mps, b.cov_m2, self.index,
            self.others, self.size_m, self.speed_mps,
            obs.scared_s, board.pursuers, board.scared_time_s, float(obs.time_s),
            board.time_limit_s, obs.pellets_left, obs.power_left, self.low, self.high)

    def reference(self, obs: Observation) -> np.ndarray:
        """`__call__` in NumPy array operations (the reference the tests compare with)."""
        b = obs.beliefs
        i, others = self.index, self.others
        own = np.concatenate([obs.position_m / self.size_m, obs.velocity_mps / self.speed_mps[i]])
        mean = b.mean_m[others] / self.size_m                       # (K, 2)
        vel = b.velocity_mps[others] / self.speed_mps[others, None]  # (K, 2)
        cov = b.cov_m2[others]                                      # (K, 2, 2)
        var = np.maximum(np.stack([cov[:, 0, 0], cov[:, 1, 1]], axis=1), 0.0)
        std = np.sqrt(var)
        denom = std[:, 0] * std[:, 1]
        rho = np.divide(cov[:, 0, 1], denom, out=np.zeros_like(denom), where=denom > 0)
        tracks = np.concatenate([mean, vel, std / self.size_m, rho[:, None]], axis=1)
        board = self._board(obs.scared_s, obs.time_s, obs.pellets_left, obs.power_left)
        vector = np.concatenate([own, tracks.ravel(), board])
        return np.clip(vector, self.low, self.high).astype(np.float32)


@njit(cache=True)
def _motion_vector(position_m: np.ndarray, velocity_mps: np.ndarray, mean_m: np.ndarray,
                   belief_velocity_mps: np.ndarray, cov_m2: np.ndarray, index: int,
                   others: np.ndarray, size_m: np.ndarray, speed_mps: np.ndarray,
                   scared_s: np.ndarray, pursuers: np.ndarray, scared_time_s: float,
                   time_s: float, time_limit_s: float, pellets_left: np.ndarray,
                   power_left: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """`MotionObservation.reference` as one loop: robot `index`'s own state, its beliefs
    (rows of `mean_m`, `belief_velocity_mps` (N, 2), `cov_m2` (N, 2, 2)) of `others`, the
    board; clipped to [low, high] and rounded to float32."""
    n = low.shape[0]
    out = np.empty(n)
    out[0] = position_m[0] / size_m[0]
    out[1] = position_m[1] / size_m[1]
    out[2] = velocity_mps[0] / speed_mps[index]
    out[3] = velocity_mps[1] / speed_mps[index]
    k = 4
    for j in others:
        out[k] = mean_m[j, 0] / size_m[0]
        out[k + 1] = mean_m[j, 1] / size_m[1]
        out[k + 2] = belief_velocity_mps[j, 0] / speed_mps[j]
        out[k + 3] = belief_velocity_mps[j, 1] / speed_mps[j]
        sx = np.sqrt(max(cov_m2[j, 0, 0], 0.0))
        sy = np.sqrt(max(cov_m2[j, 1, 1], 0.0))
        out[k + 4] = sx / size_m[0]
        out[k + 5] = sy / size_m[1]
        denom = sx * sy
        out[k + 6] = cov_m2[j, 0, 1] / denom if denom > 0 else 0.0
        k += 7
    for p in pursuers:
        out[k] = scared_s[p] / scared_time_s if scared_time_s > 0 else 0.0
        k += 1
    out[k] = time_s / time_limit_s
    k += 1
    for left in pellets_left:
        out[k] = 1.0 if left else 0.0
        k += 1
    for left in power_left:
        out[k] = 1.0 if left else 0.0
        k += 1
    vector = np.empty(n, dtype=np.float32)
    for t in range(n):
        v = out[t]
        lo, hi = np.float64(low[t]), np.float64(high[t])
        vector[t] = lo if v < lo else (hi if v > hi else v)
    return vector


class GlobalState:
    """Encodes the true state of a simulation as one float32 vector, for centralized
    training (a critic or mixer that sees everything, as in QMIX or MAPPO; PettingZoo's
    ``state()``).

    Layout (dimensionless, the motion observations' scales; `names` gives each entry):
    every robot in world order: x / W, y / H, vx / v_max, vy / v_max (true state); every
    pursuer's remaining scared time / `scared_time_s`; elapsed time / `time_limit_s`;
    1 for each pellet and each power pellet still on the board.
    """

    def __init__(self, world: World) -> None:
        arena = world.arena
        self.size_m = np.array([arena.width_m, arena.height_m])
        self.speed_mps = np.array([[r.max_speed_mps] for r in world.robots])
        self._board = _Board(world)
        names: list[str] = []
        for r in world.robots:
            names += [f"{r.name}.x", f"{r.name}.y", f"{r.name}.vx", f"{r.name}.vy"]
        low = [0.0, 0.0, -1.0, -1.0] * world.n_robots
        names += self._board.names
        low += [0.0] * (len(names) - len(low))
        #: Name of each entry of the vector.
        self.names: tuple[str, ...] = tuple(names)
        self.low = np.array(low, dtype=np.float32)
        self.high = np.ones(len(names), dtype=np.float32)
        #: The state space (one object, reused).
        self.space = spaces.Box(self.low, self.high, dtype=np.float32)

    def __call__(self, record: StepRecord) -> np.ndarray:
        """The (len(names),) float32 vector of a step's true state (a new array)."""
        robots = np.concatenate([record.positions_m / self.size_m,
                                 record.velocities_mps / self.speed_mps], axis=1)
        board = self._board(record.scared_s, record.time_s, record.pellets_left,
                            record.power_left)
        vector = np.concatenate([robots.ravel(), board])
        return np.clip(vector, self.low, self.high).astype(np.float32)


# ------------------------------------------------------------------------------------------
# Info and rendering
# ------------------------------------------------------------------------------------------


def step_info(sim: Simulation, index: int | None) -> dict[str, object]:
    """The evaluation side channel: the true state and the score (never an observation).

    Keys: ``score`` (the game score so far, the evader's side), ``outcome``
    ("captured", "cleared", "timeout", or "" while the episode goes on), ``seed`` (the
    episode's simulation seed: ``Simulation.run_episode(seed)`` replays the world's own
    controllers on the same noise), ``step`` (control steps),
    ``time_s``, ``positions_m`` and ``velocities_mps`` (N, 2) true state,
    ``pellets_left`` (count), and for a robot `index`, ``belief_error_m`` (N,) the distance
    between its believed and the true position of every robot.
    """
    return agents_info(sim, [index])[0]


def agents_info(sim: Simulation, indices: Sequence[int | None]) -> list[dict[str, object]]:
    """`step_info` of each robot in `indices`, the shared entries computed once (every
    dict gets arrays of its own)."""
    rec = sim.record
    assert rec is not None
    game = rec.game
    shared: dict[str, object] = {
        "score": float(game.score) if game is not None else 0.0,
        "outcome": (game.outcome or "") if game is not None else "",
        "seed": int(sim.seed),
        "step": rec.step,
        "time_s": float(rec.time_s),
        "pellets_left": int(rec.pellets_left.sum()),
    }
    err = rec.beliefs.mean_m - rec.positions_m  # (N observers, N targets, 2)
    errors = np.hypot(err[..., 0], err[..., 1])
    infos = []
    for index in indices:
        info = {**shared, "positions_m": rec.positions_m.copy(),
                "velocities_mps": rec.velocities_mps.copy()}
        if index is not None:
            info["belief_error_m"] = errors[index]
        infos.append(info)
    return infos


def open_recording(world: World, path: str | Path | None, overwrite: bool = False
                   ) -> Recorder | None:
    """The `record` option of every env: a `recording.Recorder` writing to `path` (rerun
    is imported only then), or None.

    The env starts an episode in it at each reset and logs the record of every control
    step, as ``robopursuit run --record`` does; the behavior a caller chooses is in the
    records' decisions, so the recording shows it. ``close()`` finishes the file. A file
    that exists is refused unless `overwrite` (the env's ``record_overwrite=True``), as
    ``robopursuit run --record`` refuses one without ``--force``.

    Raises:
        RecordingError: for a path that exists (without `overwrite`), or that is not a
            writable ``.rrd`` file.
    """
    if path is None:
        return None
    from robopursuit.recording import Recorder, RecordingError

    if not overwrite and Path(path).exists():
        raise RecordingError(f"record: {path} exists; pass record_overwrite=True to replace "
                             "it, or choose another file name")

    return Recorder.open(world, path)


def episode_flags(rec: StepRecord) -> tuple[bool, bool]:
    """(terminated, truncated) of a step record."""
    assert rec.game is not None
    return bool(rec.game.terminated), bool(rec.game.truncated)


def render_fps(world: World, hold_steps: int = 1) -> float:
    """Frames per simulated second when one frame is drawn per `step` of `hold_steps`
    control steps (what ``metadata["render_fps"]`` says, so that a video of the frames,
    e.g. gymnasium's `RecordVideo`, plays in real time)."""
    return 1.0 / (world.physics.control_dt_s * hold_steps)


def draw_scene(world: World, record: StepRecord, mode: str, window: HumanRenderer | None, *,
               fps: float, title: str, beliefs_of: int | None = None
               ) -> tuple[np.ndarray | None, HumanRenderer | None]:
    """What the adapters' ``render()`` draws, for both render modes.

    ``rgb_array``: returns the (H, W, 3) uint8 frame. ``human``: draws it into `window`,
    opening one on first use. pygame is imported only here, when something is drawn.

    Returns:
        (frame or None, the window to keep for the next call).
    """
    if mode == "human":
        if window is None:
            from robopursuit.rendering import HumanRenderer

            window = HumanRenderer(world, size=FRAME_SIZE_PX, fps=fps, title=title)
        window.render(record, beliefs_of=beliefs_of)
        return None, window
    from robopursuit.rendering import render_frame

    return render_frame(world, record, size=FRAME_SIZE_PX, beliefs_of=beliefs_of), window
