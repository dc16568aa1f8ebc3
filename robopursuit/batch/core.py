"""`BatchSimulation`: B worlds of one world file, every stage one call for all of them."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from robopursuit import interrupts
from robopursuit.batch import kernels
from robopursuit.contract import Decision
from robopursuit.controllers import DirectionalParams, GreedyParams
from robopursuit.estimation import Beliefs, make_estimator
from robopursuit.estimation.base import VARIANCE_FLOOR, polar_to_cartesian
from robopursuit.estimation.params import EstimationParams
from robopursuit.estimation.ukf import DIM_X, UKFEstimator
from robopursuit.game import Game, GameEvents, GameStep
from robopursuit.navigation import navigation_grid
from robopursuit.physics_batch import BatchPhysics
from robopursuit.sensors import Board, Measurements, OwnState
from robopursuit.simulation import StepRecord
from robopursuit.world import World, WorldError, load_world

# The per-episode random streams, in `Simulation`'s order (see `simulation`).
_SENSOR_STREAM, _ESTIMATOR_STREAM, _CONTROLLER_STREAMS = 0, 1, 2

#: The controllers the batch runs as kernels, by registered name.
BATCH_CONTROLLERS: dict[str, int] = {"random": kernels.RANDOM,
                                     "directional": kernels.DIRECTIONAL,
                                     "omniscient": kernels.DIRECTIONAL,
                                     "greedy": kernels.GREEDY}
#: Estimators with a batched path (the others run one estimator object per world).
BATCH_ESTIMATORS = ("truth", "raw", "ukf")

#: World-steps since the build a batch keeps the history of, for copies to replay (B
#: bytes a step for move commands; 10⁷ world-steps is 10 MB of moves).
COPY_LOG_WORLD_STEPS = 10_000_000

#: Threads the pymunk spaces are stepped in: the machine this was measured on has 2 cores.
DEFAULT_THREADS = 2

#: Environment variable holding the batch's memory budget, in MiB.
BATCH_BUDGET_ENV = "ROBOPURSUIT_BATCH_BUDGET_MB"
#: The budget when the variable is unset.
DEFAULT_BATCH_BUDGET_MB = 2048.0
#: Bytes a world of the batch takes besides its estimator, per robot (pymunk bodies and
#: shapes, the step arrays and two records), measured on `classic` (tools/bench_batch.py
#: prints the peak per row) and rounded up.
_BYTES_PER_ROBOT = 24_000
#: Bytes per wall shape in pymunk, measured and rounded up.
_BYTES_PER_SHAPE = 1_200
#: Bytes of an estimator's state per (observer, target) pair, by name, besides the
#: Gaussian summaries every record carries; per-world estimators are measured at build.
_ESTIMATOR_PAIR_BYTES = {"truth": 0, "raw": 0, "ukf": DIM_X * 8 * (2 + 2 * DIM_X) + 64}


def batch_budget_bytes() -> float:
    """The batch's memory budget: `BATCH_BUDGET_ENV` in MiB, else 2 GiB.

    Raises:
        WorldError: a value of the variable that is not a number of MiB > 0.
    """
    text = os.environ.get(BATCH_BUDGET_ENV, "").strip()
    if not text:
        return DEFAULT_BATCH_BUDGET_MB * 2**20
    try:
        mb = float(text)
    except ValueError:
        mb = float("nan")
    if not (mb > 0):
        raise WorldError(BATCH_BUDGET_ENV, "", f"expected a number of MiB > 0, got {text!r}")
    return mb * 2**20


def batch_bytes(world: World, n_worlds: int, estimator: str,
                estimator_bytes: float | None = None) -> float:
    """Estimated peak bytes of `n_worlds` worlds of `world` with `estimator`.

    Args:
        estimator_bytes: bytes of one world's estimator when it runs per world (measured
            by the caller); None for the batched ones.
    """
    n = world.n_robots
    arena = world.arena
    shapes = (4 + len(arena.wall_boxes_m) + len(arena.wall_segments_m)
              + len(arena.obstacles_m))
    pairs = n * n
    per_world = n * _BYTES_PER_ROBOT + shapes * _BYTES_PER_SHAPE + pairs * 8 * 40
    if estimator_bytes is not None:
        per_world += estimator_bytes
    else:
        per_world += pairs * _ESTIMATOR_PAIR_BYTES.get(estimator, 0)
    return float(n_worlds) * per_world


def _size(n_bytes: float) -> str:
    return f"{n_bytes / 2**30:.2f} GiB" if n_bytes >= 2**30 else f"{n_bytes / 2**20:.0f} MiB"


@dataclass(frozen=True, eq=False)
class BatchRecord:
    """One control step of every world of a batch (world on axis 0 of every array).

    B worlds, N robots, P pellets, Q power pellets. Every array is new at each step (a
    record stays valid after later steps).

    Attributes:
        step: (B,) int64 control steps since the world's reset (0 right after it).
        time_s: (B,) simulated time of each world's episode.
        seed: (B,) int64 each world's episode seed (`Simulation`'s seed).
        positions_m, velocities_mps: (B, N, 2) true state after the step.
        own_position_m, own_velocity_mps: (B, N, 2) each robot's odometry (what it
            knows of itself: the truth plus the sensor's own-state noise).
        desired_velocity_mps: (B, N, 2) what the robots asked for.
        moves: (B, N) int64 the `Move` each robot made, -1 for a velocity command.
        range_m, bearing_rad, range_sigma_m: (B, N, N) measurements (NaN where missing).
        status: (B, N, N) int8 `sensors.Status` codes.
        mean_m, belief_velocity_mps: (B, N, N, 2) observer i's belief of target j.
        cov_m2: (B, N, N, 2, 2) its position covariance.
        point_m: (B, N, N, 2) `Beliefs.point_m` (what the baselines steer by).
        age_s: (B, N, N) seconds since observer i last measured target j.
        rewards: (B, N) this step's rewards (evader: the score change; pursuers: its
            negative).
        score: (B,) the score so far.
        pellets_left: (B, P) bool; power_left: (B, Q) bool.
        scared_s: (B, N) remaining scared time.
        respawned: (B, N) bool, the pursuers eaten and put back at their start.
        terminated, truncated: (B,) bool, how the step ended each world's episode.
        outcome: (B,) int8 codes of `kernels.OUTCOMES` ("", "captured", "cleared",
            "timeout").
        stepped: (B,) bool, the worlds this record advanced (the others reset or held).
    """

    step: np.ndarray
    time_s: np.ndarray
    seed: np.ndarray
    positions_m: np.ndarray
    velocities_mps: np.ndarray
    own_position_m: np.ndarray
    own_velocity_mps: np.ndarray
    desired_velocity_mps: np.ndarray
    moves: np.ndarray
    range_m: np.ndarray
    bearing_rad: np.ndarray
    range_sigma_m: np.ndarray
    status: np.ndarray
    mean_m: np.ndarray
    belief_velocity_mps: np.ndarray
    cov_m2: np.ndarray
    point_m: np.ndarray
    age_s: np.ndarray
    rewards: np.ndarray
    score: np.ndarray
    pellets_left: np.ndarray
    power_left: np.ndarray
    scared_s: np.ndarray
    respawned: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    outcome: np.ndarray
    stepped: np.ndarray

    @property
    def done(self) -> np.ndarray:
        """(B,) bool: the worlds whose episode ended at this step."""
        return self.terminated | self.truncated


#: `_StepBuffers` fields and the `BatchRecord` fields they become.
_RECORD_FIELD = {"moves": "moves", "desired": "desired_velocity_mps", "delta": "rewards",
                 "eaten": "respawned", "terminated": "terminated", "truncated": "truncated",
                 "outcome": "outcome"}


@dataclass(eq=False)
class _StepBuffers:
    """The arrays one step (or reset) fills, world rows by world rows (a thread per
    pymunk space fills its own worlds' rows)."""

    moves: np.ndarray
    desired: np.ndarray
    delta: np.ndarray
    eaten: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    outcome: np.ndarray
    own_pos: np.ndarray
    own_vel: np.ndarray
    noise: np.ndarray
    uniform: np.ndarray
    z_d: np.ndarray
    z_b: np.ndarray
    sigma: np.ndarray
    status: np.ndarray
    mean: np.ndarray
    bvel: np.ndarray
    cov: np.ndarray
    point: np.ndarray
    active: np.ndarray
    per_world_point: bool = False
    any_held: bool = True  # not known to be False: the masks are read

    @classmethod
    def empty(cls, b: int, n: int, p: int) -> _StepBuffers:
        del p
        nan = np.full((b, n, n), np.nan)
        return cls(moves=np.full((b, n), -1, np.int64), desired=np.zeros((b, n, 2)),
                   delta=np.zeros(b), eaten=np.zeros((b, n), np.bool_),
                   terminated=np.zeros(b, np.bool_), truncated=np.zeros(b, np.bool_),
                   outcome=np.zeros(b, np.int8), own_pos=np.zeros((b, n, 2)),
                   own_vel=np.zeros((b, n, 2)), noise=np.empty((b, 2, n, n)),
                   uniform=np.empty((b, n, n)), z_d=nan, z_b=nan.copy(), sigma=nan.copy(),
                   status=np.ones((b, n, n), np.int8), mean=np.zeros((b, n, n, 2)),
                   bvel=np.zeros((b, n, n, 2)), cov=np.zeros((b, n, n, 2, 2)),
                   point=np.zeros((b, n, n, 2)), active=np.ones(b, np.bool_))

    @classmethod
    def start(cls, sim: BatchSimulation, everyone: bool = False) -> _StepBuffers:
        """Buffers for one step of `sim`, starting from its current state (what held worlds
        keep); with `everyone` (every world steps) the arrays that the step overwrites
        whole are left unfilled."""
        rec = sim.record
        b, n = sim.n_worlds, sim.n_robots
        if rec is None:
            buf = cls.empty(b, n, 0)
        elif everyone and sim.estimator_name in ("truth", "ukf"):
            e = np.empty
            buf = cls(moves=np.full((b, n), -1, np.int64), desired=np.zeros((b, n, 2)),
                      delta=np.zeros(b), eaten=np.zeros((b, n), np.bool_),
                      terminated=np.zeros(b, np.bool_), truncated=np.zeros(b, np.bool_),
                      outcome=np.zeros(b, np.int8), own_pos=e((b, n, 2)),
                      own_vel=e((b, n, 2)), noise=e((b, 2, n, n)), uniform=e((b, n, n)),
                      z_d=e((b, n, n)), z_b=e((b, n, n)), sigma=e((b, n, n)),
                      status=e((b, n, n), np.int8), mean=e((b, n, n, 2)),
                      bvel=e((b, n, n, 2)), cov=e((b, n, n, 2, 2)), point=rec.point_m,
                      active=np.ones(b, np.bool_))
        else:
            buf = cls(moves=np.full((b, n), -1, np.int64), desired=np.zeros((b, n, 2)),
                      delta=np.zeros(b), eaten=np.zeros((b, n), np.bool_),
                      terminated=np.zeros(b, np.bool_), truncated=np.zeros(b, np.bool_),
                      outcome=np.zeros(b, np.int8), own_pos=rec.own_position_m.copy(),
                      own_vel=rec.own_velocity_mps.copy(), noise=np.empty((b, 2, n, n)),
                      uniform=np.empty((b, n, n)), z_d=rec.range_m.copy(),
                      z_b=rec.bearing_rad.copy(), sigma=rec.range_sigma_m.copy(),
                      status=rec.status.copy(), mean=rec.mean_m.copy(),
                      bvel=rec.belief_velocity_mps.copy(), cov=rec.cov_m2.copy(),
                      point=rec.point_m.copy() if sim.estimator_name not in BATCH_ESTIMATORS
                      else rec.point_m, active=np.ones(b, np.bool_))
        buf.per_world_point = sim.estimator_name not in BATCH_ESTIMATORS
        return buf

    def copy_state(self, sim: BatchSimulation) -> None:
        """Start from the batch's current state (what held worlds keep)."""
        rec = sim.record
        self.per_world_point = sim.estimator_name not in BATCH_ESTIMATORS
        if rec is None:
            return
        self.own_pos = rec.own_position_m.copy()
        self.own_vel = rec.own_velocity_mps.copy()
        self.z_d, self.z_b = rec.range_m.copy(), rec.bearing_rad.copy()
        self.sigma, self.status = rec.range_sigma_m.copy(), rec.status.copy()
        self.mean, self.bvel = rec.mean_m.copy(), rec.belief_velocity_mps.copy()
        self.cov, self.point = rec.cov_m2.copy(), rec.point_m.copy()


class BatchSimulation:
    """B worlds of one world file stepped together (see `robopursuit.batch`).

    Args:
        world: a bundled world's name, a TOML path or a `World`.
        n_worlds: B ≥ 1.
        seeds: (B,) the first episode's seed of each world (default: the world's seed
            + b); world b with seed s plays `Simulation(world, seed=s)`'s episode.
        estimator: estimator name overriding the world's ``[estimation] method``.
        driven: indices of the robots the caller commands (the same in every world).
        controllers: {robot index: controller name} overriding the world's controller
            of robots not in `driven`; every robot not driven runs a baseline
            (`BATCH_CONTROLLERS`).
        n_spaces: pymunk spaces the worlds are tiled into (default
            `physics_batch.default_space_count`: at most 64 worlds a space).
        n_threads: threads the spaces are stepped in (default: 2, or 1 with one space).

    Raises:
        ValueError: for B < 1, a driven index that is no robot, or a controller with no
            batched kernel (naming the robot).
        WorldError: for an unknown estimator, or a batch that would exceed the memory
            budget (`BATCH_BUDGET_ENV`), with the figure.
    """

    def __init__(self, world: str | World, n_worlds: int, seeds: Sequence[int] | None = None,
                 estimator: str | None = None, driven: Sequence[int] = (),
                 controllers: Mapping[int, str] | None = None,
                 n_spaces: int | None = None, n_threads: int | None = None) -> None:
        interrupts.shield()  # a Ctrl-C never lands inside pymunk (see `interrupts`)
        w = world if isinstance(world, World) else load_world(world)
        if isinstance(n_worlds, bool) or not isinstance(n_worlds, (int, np.integer)) \
                or n_worlds < 1:
            raise ValueError(f"n_worlds must be an integer >= 1; got {n_worlds!r}")
        self.world = w
        self.n_worlds = b = int(n_worlds)
        n = self.n_robots = w.n_robots
        self.driven = tuple(int(i) for i in driven)
        for i in self.driven:
            if not 0 <= i < n:
                raise ValueError(f"driven robot {i} is not a robot of world {w.name!r} "
                                 f"(0..{n - 1})")
        self.estimator_name = estimator or EstimationParams.from_world(w).method
        self._check_estimator()
        self._kinds, self._truth_fed, self._greed, self._danger = self._controllers(
            dict(controllers or {}))
        self.navigation = nav = navigation_grid(w.arena)
        self._nav = (nav.neighbours, nav.distance_m, np.ascontiguousarray(nav._nearest_free),
                     1.0 / nav.cell_m, nav.cell_m)
        self._pellet_cells = np.ascontiguousarray(nav.cell_of(w.arena.pellets_m), np.int64)
        self._power_cells = np.ascontiguousarray(nav.cell_of(w.arena.power_pellets_m), np.int64)
        self._hold_steps = 2 * int(np.ceil(w.move_time_s / w.physics.control_dt_s))
        game = Game(w)
        spec = w.game
        self._rules = np.array([spec.pellet_points, spec.clear_points, spec.capture_points,
                                spec.scared_pursuer_points, game.time_penalty_per_step,
                                spec.scared_time_s, spec.time_limit_s])
        self._contact_m = np.ascontiguousarray(game.contact_m, np.float64)
        self._eat_r2 = game.eat_radius_m * game.eat_radius_m
        self._pursuers = np.array(w.pursuer_indices, dtype=np.int64)
        self._evader = int(w.evader_index)
        self._base_speed = np.array([r.max_speed_mps for r in w.robots])
        self._scared_factor = spec.scared_speed_factor
        self._signs = np.array([1.0 if r.role == "evader" else -1.0 for r in w.robots])
        self._edges = (np.asarray(w.arena.sight_edges_m, dtype=float).reshape(-1, 4)
                       if w.sensor.occlusion else np.zeros((0, 4)))
        self._dt = w.physics.control_dt_s
        self._per_world_estimator_bytes = None
        if self.estimator_name not in BATCH_ESTIMATORS:
            self._per_world_estimator_bytes = _measure_estimator(w, self.estimator_name)
        need = batch_bytes(w, b, self.estimator_name, self._per_world_estimator_bytes)
        budget = batch_budget_bytes()
        if need > budget:
            raise WorldError(w.source, "estimation.method", f"{b} worlds with the "
                             f"{self.estimator_name!r} estimator would take about "
                             f"{_size(need)}, more than the batch budget of {_size(budget)}; "
                             f"use fewer worlds (about {int(budget // (need / b))} fit), a "
                             f"lighter estimator, or raise {BATCH_BUDGET_ENV} (MiB)")
        self._state_arrays()
        self.physics = BatchPhysics(w, b, n_spaces)
        spaces = self.physics.n_spaces
        self.n_threads = max(1, min(spaces, DEFAULT_THREADS if n_threads is None
                                    else int(n_threads)))
        # Thread t steps spaces t, t + T, ...: each space is only ever stepped by one.
        self._thread_spaces = [list(range(t, spaces, self.n_threads))
                               for t in range(self.n_threads)]
        self._pool = (ThreadPoolExecutor(self.n_threads, thread_name_prefix="robopursuit-batch")
                      if self.n_threads > 1 else None)
        if self.estimator_name == "ukf":
            self._ukf_setup()
        self._estimators: list = [None] * b
        self._sensor_rngs: list[np.random.Generator | None] = [None] * b
        self._controller_rngs: list[list[np.random.Generator]] = [[] for _ in range(b)]
        first = (np.arange(b) + w.seed) if seeds is None else np.asarray(seeds, np.int64)
        if first.shape != (b,):
            raise ValueError(f"seeds must give one seed per world ({b}); got shape "
                             f"{first.shape}")
        self.record: BatchRecord | None = None
        self.seeds = first.astype(np.int64).copy()
        self._args = (w, b, first.copy(), estimator, self.driven,
                      dict(controllers or {}), n_spaces, n_threads)
        self._log: list[tuple] | None = None
        self.reset(first)
        self._log = []  # what happened since the build, for a copy to replay
        self._logged_world_steps = 0

    # -- set-up ------------------------------------------------------------------------------

    def _check_estimator(self) -> None:
        name = self.estimator_name
        if name in BATCH_ESTIMATORS:
            return
        try:
            make_estimator(name, self.world, np.random.default_rng(0))
        except KeyError as exc:
            raise WorldError(self.world.source, "estimation.method", exc.args[0]) from None

    def _controllers(self, chosen: dict[int, str]
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        w = self.world
        n = w.n_robots
        kinds = np.zeros(n, dtype=np.int64)
        truth = np.zeros(n, dtype=np.bool_)
        greed = np.ones(n)
        danger = float(np.float32(GreedyParams.from_world(w).danger_radius_m)) \
            if "controllers.greedy" in w.params else 3.0
        for i, robot in enumerate(w.robots):
            if i in self.driven:
                if i in chosen:
                    raise ValueError(f"robot {i} ({robot.name}) is driven by the caller; "
                                     "it takes no controller")
                continue
            name = chosen.get(i, robot.controller)
            if name not in BATCH_CONTROLLERS:
                raise ValueError(
                    f"robot {i} ({robot.name}): controller {name!r} has no batched kernel; "
                    f"the batch runs {', '.join(BATCH_CONTROLLERS)} (or drive the robot "
                    "yourself: driven=...)")
            if (name == "greedy" and robot.role != "evader") or (
                    name in ("directional", "omniscient") and robot.role != "pursuer"):
                raise ValueError(f"robot {i} ({robot.name}): {name!r} is not a controller "
                                 f"of a {robot.role}")
            kinds[i] = BATCH_CONTROLLERS[name]
            if name == "directional":
                greed[i] = DirectionalParams.from_world(w).greed
            truth[i] = name == "omniscient"
        return kinds, truth, greed, danger

    def _state_arrays(self) -> None:
        b, n = self.n_worlds, self.n_robots
        arena = self.world.arena
        self._steps = np.zeros(b, np.int64)
        self._score = np.zeros(b)
        self._pellets = np.ones((b, len(arena.pellets_m)), np.bool_)
        self._power = np.ones((b, len(arena.power_pellets_m)), np.bool_)
        self._scared = np.zeros((b, n))
        self._speeds = np.tile(self._base_speed, (b, 1))
        self._base_speeds = self._speeds.copy()
        self._all = np.arange(b)
        self._age = np.zeros((b, n, n))
        self._mem_cell = np.full((b, n), -1, np.int64)
        self._mem_move = np.zeros((b, n), np.int64)
        self._mem_held = np.zeros((b, n), np.int64)
        self._uniforms = np.zeros((b, n, kernels.UNIFORM_BUFFER))
        self._cursor = np.zeros((b, n), np.int64)
        self._done = np.zeros(b, np.bool_)
        self._own_pos = np.zeros((b, n, 2))
        self._own_vel = np.zeros((b, n, 2))
        self._mean = np.zeros((b, n, n, 2))
        self._bvel = np.zeros((b, n, n, 2))
        self._cov = np.zeros((b, n, n, 2, 2))
        self._point = self._mean

    def _ukf_setup(self) -> None:
        one = UKFEstimator(self.world, backend="numba")
        b, t = self.n_worlds, self.n_robots ** 2
        bank = one.bank
        self._ukf = one
        self._x = np.zeros((b * t, DIM_X))
        self._p = np.tile(np.eye(DIM_X), (b * t, 1, 1))
        self._init = np.zeros(b * t, np.bool_)
        self._prior_x = np.tile(one._prior_x, (b, 1))
        self._prior_p = np.tile(one._prior_p, (b, 1, 1))
        self._speed_var = np.tile(one._speed_sigma ** 2, b)  # as `BatchedUKF._speed_var` squares it
        self._nis = np.full((b, self.n_robots, self.n_robots), np.nan)
        #: Tracks the fused update left for the fallback kernel (all False between steps).
        self._sqrt_failed = np.zeros(b * t, np.bool_)
        self._ukf_consts = (bank.wm, bank.wc, bank.scale, one.dominance, one.gate_nis,
                            one.params.decay(self._dt), bank._q(self._dt), one._forget_m2)

    # -- episodes ------------------------------------------------------------------------------

    def reset(self, seeds: Sequence[int] | np.ndarray | None = None,
              worlds: Sequence[int] | np.ndarray | None = None) -> BatchRecord:
        """Start new episodes in `worlds` (default: all); the others go on untouched.

        Args:
            seeds: one seed per reset world (default: each world's last seed + B, so the
                worlds' seeds never collide).
            worlds: batch indices (or a (B,) bool mask) of the worlds to reset.

        Returns:
            The batch's record (also `self.record`): the reset worlds at step 0, the others
            as they were (their `stepped` False).
        """
        b = self.n_worlds
        mask = np.zeros(b, np.bool_)
        if worlds is None:
            mask[:] = True
        else:
            idx = np.asarray(worlds)
            if idx.dtype == np.bool_:
                if idx.shape != (b,):
                    raise ValueError(f"a world mask has shape ({b},); got {idx.shape}")
                mask = idx.copy()
            else:
                if idx.size and (idx.min() < 0 or idx.max() >= b):
                    raise ValueError(f"no world {idx.tolist()} in a batch of {b}")
                mask[idx.astype(np.int64)] = True
        chosen = np.flatnonzero(mask)
        if seeds is None:
            new = self.seeds[chosen] + (b if self.record is not None else 0)
        else:
            new = np.asarray(seeds, dtype=np.int64).reshape(-1)
            if new.shape != chosen.shape:
                raise ValueError(f"reset() needs one seed per reset world ({chosen.size}); "
                                 f"got {new.size}")
        if self._log is not None:
            self._log.append(("reset", new.copy(), chosen.copy()))
        n = self.n_robots
        for k, world in enumerate(chosen.tolist()):
            seed = int(new[k])
            self.seeds[world] = seed
            streams = np.random.SeedSequence(seed).spawn(_CONTROLLER_STREAMS + n)
            self._sensor_rngs[world] = np.random.default_rng(streams[_SENSOR_STREAM])
            if self.estimator_name not in BATCH_ESTIMATORS:
                self._estimators[world] = make_estimator(
                    self.estimator_name, self.world,
                    np.random.default_rng(streams[_ESTIMATOR_STREAM]))
            rngs = [np.random.default_rng(streams[_CONTROLLER_STREAMS + i]) for i in range(n)]
            self._controller_rngs[world] = rngs
            for i in range(n):
                self._uniforms[world, i] = rngs[i].random(kernels.UNIFORM_BUFFER)
        self._cursor[mask] = 0
        self._mem_cell[mask] = -1
        self._mem_move[mask] = 0
        self._mem_held[mask] = 0
        self.physics.reset_worlds(chosen)
        self._steps[mask] = 0
        self._score[mask] = 0.0
        self._pellets[mask] = True
        self._power[mask] = True
        self._scared[mask] = 0.0
        self._speeds[mask] = self._base_speed
        self._done[mask] = False
        never = np.full((n, n), np.inf)
        np.fill_diagonal(never, 0.0)
        self._age[mask] = never
        buf = _StepBuffers.empty(b, n, self._pellets.shape[1])
        buf.copy_state(self)
        buf.active = mask
        prev = self.record
        if prev is not None:  # the worlds not reset keep their last step's record
            keep = ~mask
            for name in ("moves", "desired", "eaten", "terminated", "truncated",
                         "outcome"):
                getattr(buf, name)[keep] = getattr(prev, _RECORD_FIELD[name])[keep]
            buf.delta[keep] = prev.rewards[keep, self._evader]
        self._advance_worlds(buf, mask, None, None, predict=False)
        self._finish(buf, mask, predict=False, stepped=np.zeros(b, np.bool_))
        return self.record  # type: ignore[return-value]

    # -- the step ----------------------------------------------------------------------------

    def step(self, commands: np.ndarray | None = None,
             active: np.ndarray | None = None) -> BatchRecord:
        """Advance every active world one control step.

        With several pymunk spaces, the worlds of each space run the whole step —
        decisions, physics, game, sensing, estimation — in a thread of their own (the
        kernels and pymunk release the GIL); a world's result does not depend on it.

        Args:
            commands: the driven robots' commands, robots in `driven` order: a (B, D)
                integer array of `Move`s, or a (B, D, 2) float array of desired velocities
                in m/s (finite; a speed above the robot's top speed is limited by its
                motors). None when nothing is driven. Rows of held worlds are ignored.
            active: (B,) bool, the worlds to advance (default all); the others hold
                (neither move nor draw). Only a world at step 0 (just reset) can hold:
                what a vector env's autoreset needs.

        Returns:
            The step's `BatchRecord` (also `self.record`).

        Raises:
            ValueError: for commands of the wrong shape or dtype, or not finite, naming
                the world and robot; a held world that is not at step 0.
            RuntimeError: for an active world whose episode is over (reset it first).
        """
        interrupts.raise_if_lost()
        b = self.n_worlds
        act = np.ones(b, np.bool_) if active is None else np.asarray(active, np.bool_)
        if act.shape != (b,):
            raise ValueError(f"active is a ({b},) bool mask; got shape {act.shape}")
        over = np.flatnonzero(act & self._done)
        if over.size:
            raise RuntimeError(f"world {int(over[0])}'s episode is over (worlds "
                               f"{over.tolist()[:8]}); reset(worlds=...) first")
        rec = self.record
        assert rec is not None
        held = ~act
        if held.any() and (rec.step[held] != 0).any():
            w = int(np.flatnonzero(held & (rec.step != 0))[0])
            raise ValueError(f"world {w} is in an episode; only a world just reset can be "
                             "held (active=False)")
        any_held = not act.all()
        buf = _StepBuffers.start(self, everyone=not any_held)
        buf.active = act
        buf.any_held = any_held
        self._place_commands(commands, act, buf.moves, buf.desired)
        self._log_step(commands, act if any_held else None)
        if any_held:
            buf.moves[held] = -1
            buf.desired[held] = 0.0
        self._refill_uniforms(act)
        truth_pos = rec.positions_m
        if self._pool is None:
            self._advance_worlds(buf, act, None, truth_pos, predict=True)
        else:
            futures = [self._pool.submit(self._advance_worlds, buf,
                                         act & self._space_mask(spaces), spaces, truth_pos,
                                         True)
                       for spaces in self._thread_spaces]
            for fut in futures:
                fut.result()
        if any_held:
            buf.moves[held] = rec.moves[held]
            buf.desired[held] = rec.desired_velocity_mps[held]
        scared = self._scared > 0
        self._speeds = (np.where(scared, self._base_speed * self._scared_factor,
                                 self._base_speed) if scared.any()
                        else self._base_speeds.copy())
        self._done |= (buf.terminated | buf.truncated) & act
        self._finish(buf, act, predict=True, stepped=act)
        return self.record  # type: ignore[return-value]

    def _advance_worlds(self, buf: _StepBuffers, mask: np.ndarray, spaces: list[int] | None,
                        truth_pos: np.ndarray, predict: bool) -> None:
        """One step of the worlds in `mask` (those of pymunk `spaces`, or all):
        decide, physics, game, respawns, sensing and (batched or per-world) estimation,
        into `buf`. Touches only those worlds' rows (and those spaces)."""
        if predict:
            before = self.record  # the decisions read the state the step starts from
            assert before is not None
            neighbours, distance, nearest, inv_cell, cell_m = self._nav
            kernels.decide_worlds(
                mask, self._kinds, self._truth_fed, self._greed, self._danger,
                self._hold_steps, self._evader, self._pursuers, before.own_position_m,
                before.point_m, truth_pos, self._scared, self._pellets, self._power,
                self._pellet_cells, self._power_cells, neighbours, distance, nearest,
                inv_cell, cell_m, self._speeds, self._mem_cell, self._mem_move,
                self._mem_held, self._uniforms, self._cursor, buf.moves, buf.desired)
            physics = self.physics
            if spaces is None:
                physics.step(buf.desired, self._speeds)
            else:
                for space in spaces:
                    physics.step_space(space, buf.desired, self._speeds)
            kernels.play_worlds(mask, physics.positions_m, self._evader, self._pursuers,
                                self._contact_m, self.world.arena.pellets_m,
                                self.world.arena.power_pellets_m, self._eat_r2, self._pellets,
                                self._power, self._scared, self._steps, self._dt, self._rules,
                                self._score, buf.delta, buf.eaten, buf.terminated,
                                buf.truncated, buf.outcome)
            if buf.eaten.any():
                eaten = buf.eaten & mask[:, None]
                for world, p in zip(*np.nonzero(eaten), strict=True):
                    physics.place(int(world), int(p),
                                  np.asarray(self.world.robots[int(p)].start_m))
            held = (np.flatnonzero(~buf.active & self._space_mask(spaces))
                    if buf.any_held else ())
            if len(held):
                # A held world must not have moved: back to the state its reset left, in
                # new bodies (as `Physics.reset` leaves them).
                physics.reset_worlds(held)
        self._sense(mask, buf)
        name = self.estimator_name
        if name == "ukf":
            self._ukf_step(mask, predict, buf)
        elif name not in ("truth", "raw"):
            self._per_world(mask, predict, buf)

    def _space_mask(self, spaces: list[int] | None) -> np.ndarray:
        """(B,) bool: the worlds of pymunk `spaces` (all for None)."""
        b = self.n_worlds
        if spaces is None:
            return np.ones(b, np.bool_)
        return np.isin(np.arange(b) % self.physics.n_spaces, spaces)

    def _place_commands(self, commands: np.ndarray | None, act: np.ndarray,
                        moves: np.ndarray, desired: np.ndarray) -> None:
        d = len(self.driven)
        b = self.n_worlds
        if d == 0:
            if commands is not None and np.size(commands):
                raise ValueError("this batch drives no robot; step() takes no commands")
            return
        if commands is None:
            raise ValueError(f"step() needs the commands of the driven robots "
                             f"{list(self.driven)}: a ({b}, {d}) move array or a "
                             f"({b}, {d}, 2) velocity array")
        c = commands if type(commands) is np.ndarray else np.asarray(commands)
        driven = self.driven[0] if d == 1 else list(self.driven)
        if c.shape == (b, d) and c.dtype.kind in "iu":
            if c.min() < 0 or c.max() > 4:
                bad = act[:, None] & ((c < 0) | (c > 4))
            else:
                bad = np.zeros(1, np.bool_)
            if bad.any():
                w, k = (int(v[0]) for v in np.nonzero(bad))
                raise ValueError(f"world {w}, robot {self.driven[k]}: move {c[w, k].item()!r} "
                                 "is not one of the five moves 0..4")
            moves[:, driven] = c[:, 0] if d == 1 else c
        elif c.shape == (b, d, 2) and c.dtype.kind in "fiu":
            v = c.astype(np.float64)
            bad = act[:, None] & ~np.isfinite(v).all(axis=2)
            if bad.any():
                w, k = (int(x[0]) for x in np.nonzero(bad))
                raise ValueError(f"world {w}, robot {self.driven[k]}: velocity "
                                 f"{c[w, k].tolist()} is not two finite numbers (m/s)")
            desired[:, driven] = v[:, 0] if d == 1 else v
        else:
            raise ValueError(f"commands must be a ({b}, {d}) integer array of moves or a "
                             f"({b}, {d}, 2) float array of velocities in m/s; got shape "
                             f"{c.shape} and dtype {c.dtype}")

    def _refill_uniforms(self, act: np.ndarray) -> None:
        """Top up the uniform draws of robots that could run short this step (a decision
        takes at most 2); draws come from each robot's own stream, in order."""
        k = kernels.UNIFORM_BUFFER
        if self._cursor.max() <= k - 2:
            return
        low = (self._cursor > k - 2) & act[:, None]
        for world, i in zip(*np.nonzero(low), strict=True):
            c = int(self._cursor[world, i])
            buf = self._uniforms[world, i]
            buf[:k - c] = buf[c:].copy()
            buf[k - c:] = self._controller_rngs[world][i].random(c)
            self._cursor[world, i] = 0

    def _sense(self, mask: np.ndarray, buf: _StepBuffers) -> None:
        """Own states and measurements of the worlds in `mask`, from each world's sensor
        stream in `Sensor`'s order (own position, own velocity, then the measurement
        draws)."""
        spec = self.world.sensor
        pos, vel = self.physics.positions_m, self.physics.velocities_mps
        sp, sv = spec.own_position_sigma_m, spec.own_velocity_sigma_mps
        rngs = self._sensor_rngs
        chosen = np.flatnonzero(mask) if buf.any_held or not mask.all() else self._all
        if sp > 0 or sv > 0:
            for world in chosen.tolist():
                rng = rngs[world]
                p, v = pos[world], vel[world]
                if sp > 0:
                    p = p + rng.normal(0.0, sp, p.shape)
                if sv > 0:
                    v = v + rng.normal(0.0, sv, v.shape)
                buf.own_pos[world] = p
                buf.own_vel[world] = v
                rng.standard_normal(out=buf.noise[world])
                rng.random(out=buf.uniform[world])
        else:
            # Noiseless odometry (the bundled worlds): the truth, and two draws a world.
            if chosen.size == self.n_worlds:
                buf.own_pos[:] = pos
                buf.own_vel[:] = vel
            else:
                buf.own_pos[chosen] = pos[chosen]
                buf.own_vel[chosen] = vel[chosen]
            noise, uniform = buf.noise, buf.uniform
            for world in chosen.tolist():
                rng = rngs[world]
                rng.standard_normal(out=noise[world])
                rng.random(out=uniform[world])
        kernels.sense_worlds(mask, pos, self._edges, spec.max_range_m, spec.dropout_prob,
                             spec.range_sigma_m, spec.range_sigma_per_m,
                             spec.bearing_sigma_rad, buf.noise, buf.uniform, buf.z_d, buf.z_b,
                             buf.sigma, buf.status)

    def _finish(self, buf: _StepBuffers, act: np.ndarray, predict: bool,
                stepped: np.ndarray) -> None:
        """The ages, the array estimators (truth, raw) and the batch's record."""
        prev = self.record
        pos = self.physics.positions_m.copy()
        vel = self.physics.velocities_mps.copy()
        seen = buf.status == 0
        n = self.n_robots
        eye = np.eye(n, dtype=np.bool_)
        # Ages, as `simulation.advance_age` (a respawn on the board: no old measurement holds).
        everyone = bool(act.all())
        if predict:
            age = self._age + (self._dt if everyone
                               else np.where(act, self._dt, 0.0)[:, None, None])
            if buf.eaten.any():
                age = np.where((buf.eaten & act[:, None])[:, None, :], np.inf, age)
        else:
            age = self._age.copy()
        age[(seen | eye) if everyone else ((seen | eye) & act[:, None, None])] = 0.0
        name = self.estimator_name
        if name == "truth":
            buf.mean[act] = pos[act][:, None, :, :]
            buf.bvel[act] = vel[act][:, None, :, :]
            c = np.zeros((n, n, 2, 2))
            c[..., 0, 0] = c[..., 1, 1] = 1e-12
            buf.cov[act] = c
            age[act] = 0.0  # truth beliefs are never stale
        elif name == "raw":
            self._raw(act, predict, buf)
        self._age = age
        self._own_pos, self._own_vel = buf.own_pos, buf.own_vel
        self._mean, self._bvel, self._cov = buf.mean, buf.bvel, buf.cov
        point = buf.point if buf.per_world_point else buf.mean
        self._point = point
        rewards = buf.delta[:, None] * self._signs
        prev_steps = prev.step if prev is not None else np.zeros(self.n_worlds, np.int64)
        self.record = BatchRecord(
            step=np.where(act, self._steps, prev_steps),
            time_s=self._steps * self._dt, seed=self.seeds.copy(), positions_m=pos,
            velocities_mps=vel, own_position_m=buf.own_pos, own_velocity_mps=buf.own_vel,
            desired_velocity_mps=buf.desired, moves=buf.moves, range_m=buf.z_d,
            bearing_rad=buf.z_b, range_sigma_m=buf.sigma, status=buf.status, mean_m=buf.mean,
            belief_velocity_mps=buf.bvel, cov_m2=buf.cov, point_m=point, age_s=age.copy(),
            rewards=rewards, score=self._score.copy(), pellets_left=self._pellets.copy(),
            power_left=self._power.copy(), scared_s=self._scared.copy(), respawned=buf.eaten,
            terminated=buf.terminated, truncated=buf.truncated, outcome=buf.outcome,
            stepped=stepped)

    def _raw(self, act: np.ndarray, predict: bool, buf: _StepBuffers) -> None:
        """`RawEstimator` on the (B, N, N) arrays (the same element-wise operations)."""
        w, h = self.world.arena.width_m, self.world.arena.height_m
        mean, bvel, cov = buf.mean, buf.bvel, buf.cov
        if not predict:  # reset: `initial_beliefs`
            mean[act] = np.array([w / 2, h / 2])
            bvel[act] = 0.0
            cov[act] = np.diag([w * w / 12, h * h / 12])
            self._with_self(act, buf)
        seen = (buf.status == 0) & act[:, None, None]
        r = np.where(seen, buf.z_d, 0.0)
        th = np.where(seen, buf.z_b, 0.0)
        var_r = np.where(seen, buf.sigma, 0.0) ** 2 + VARIANCE_FLOOR
        var_b = self.world.sensor.bearing_sigma_rad ** 2 + VARIANCE_FLOOR
        fix, c = polar_to_cartesian(buf.own_pos[:, :, None, :], r, th, var_r, var_b)
        c += np.eye(2) * 1e-9
        mean[:] = np.where(seen[..., None], fix, mean)
        cov[:] = np.where(seen[..., None, None], c, cov)
        self._with_self(act, buf)

    def _with_self(self, act: np.ndarray, buf: _StepBuffers) -> None:
        """`Beliefs.with_self`: each robot's belief of itself is its own state."""
        idx = np.arange(self.n_robots)
        a = np.flatnonzero(act)
        buf.mean[a[:, None], idx, idx] = buf.own_pos[a]
        buf.bvel[a[:, None], idx, idx] = buf.own_vel[a]
        buf.cov[a[:, None], idx, idx] = np.eye(2) * 1e-12

    def _ukf_step(self, mask: np.ndarray, predict: bool, buf: _StepBuffers) -> None:
        t = self.n_robots ** 2
        if not predict:  # `UKFEstimator.reset`
            tracks = np.repeat(mask, t)
            self._x[tracks] = self._prior_x[tracks]
            self._p[tracks] = self._prior_p[tracks]
            self._init[tracks] = False
            self._nis[mask] = np.nan
        wm, wc, scale, dominance, gate, phi, q, forget = self._ukf_consts
        var_b = self.world.sensor.bearing_sigma_rad ** 2
        if kernels.ukf_worlds(mask, predict, self._x, self._p, self._init, buf.own_pos,
                              buf.own_vel, buf.z_d, buf.z_b, buf.sigma, buf.status, var_b,
                              wm, wc, scale, dominance, gate, self._speed_var, self._nis,
                              self._dt, phi, q, forget, self._prior_x, self._prior_p,
                              buf.mean, buf.bvel, buf.cov, self._sqrt_failed):
            kernels.ukf_fallback_worlds(  # rare: compiled only when a run needs it
                mask, self._x, self._p, self._init, buf.own_pos, buf.own_vel, buf.z_d,
                buf.z_b, buf.sigma, buf.status, var_b, wm, wc, scale, dominance, gate,
                self._speed_var, self._nis, buf.mean, buf.bvel, buf.cov, self._sqrt_failed)

    def _per_world(self, mask: np.ndarray, predict: bool, buf: _StepBuffers) -> None:
        """Estimators without a batched path: one estimator object per world."""
        spec = self.world.sensor
        for world in np.flatnonzero(mask).tolist():
            est = self._estimators[world]
            own = OwnState(buf.own_pos[world].copy(), buf.own_vel[world].copy())
            board = Board(self._pellets[world].copy(), self._power[world].copy(),
                          tuple(np.flatnonzero(buf.eaten[world]).tolist()))
            m = Measurements(buf.z_d[world].copy(), buf.z_b[world].copy(),
                             buf.sigma[world].copy(), spec.bearing_sigma_rad,
                             buf.status[world].copy(), board)
            if predict:
                est.predict(own, self._dt)
            else:
                est.reset(own)
            est.update(own, m)
            beliefs = est.beliefs()
            buf.mean[world] = beliefs.mean_m
            buf.bvel[world] = beliefs.velocity_mps
            buf.cov[world] = beliefs.cov_m2
            buf.point[world] = beliefs.point_m

    # -- copies ----------------------------------------------------------------------------

    def _log_step(self, commands: np.ndarray | None, active: np.ndarray | None) -> None:
        """Keep the step's commands for a copy to replay (moves as int8: B bytes a step),
        up to `COPY_LOG_WORLD_STEPS` world-steps since the build."""
        if self._log is None:
            return
        self._logged_world_steps += self.n_worlds
        if self._logged_world_steps > COPY_LOG_WORLD_STEPS:
            self._log = None  # too long a history to keep: copies are refused from now on
            return
        c = None
        if commands is not None:
            c = np.asarray(commands)
            c = c.astype(np.int8) if c.dtype.kind in "iu" else c.astype(np.float64)
        self._log.append(("step", c, None if active is None else active.copy()))

    def __getstate__(self) -> dict[str, object]:
        """Pickling and `copy.deepcopy`: how the batch was built and every reset and step
        since (pymunk spaces do not pickle, and Chipmunk keeps contact state it does not
        expose); the copy replays them and continues bit for bit.

        Raises:
            TypeError: after more than `COPY_LOG_WORLD_STEPS` world-steps since the build
                (the history is no longer kept; copy a batch earlier in its life).
        """
        if self._log is None:
            raise TypeError(f"this batch has run more than {COPY_LOG_WORLD_STEPS:,} "
                            "world-steps since it was built, and a copy replays them; "
                            "copy (or pickle) it earlier, e.g. right after building it")
        return {"args": self._args, "log": self._log}

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__init__(*state["args"])  # type: ignore[misc]
        for what, *rest in state["log"]:  # type: ignore[attr-defined]
            if what == "reset":
                self.reset(seeds=rest[0], worlds=rest[1])
            else:
                commands, active = rest
                if commands is not None and commands.dtype == np.int8:
                    commands = commands.astype(np.int64)
                self.step(commands, active)

    # -- one world as a single simulation sees it ----------------------------------------------

    def world_record(self, world: int) -> StepRecord:
        """World `world`'s last step as a `simulation.StepRecord` (for recording and
        rendering: `recording.Recorder.log_step`, `rendering.render_frame`).

        Decisions are None (the baselines report none); an estimator run per world gives
        its full `Beliefs` (particles, cells), the batched ones their Gaussians.
        """
        rec = self.record
        assert rec is not None
        b = int(world)
        if not 0 <= b < self.n_worlds:
            raise ValueError(f"no world {world!r} in a batch of {self.n_worlds}")
        spec = self.world.sensor
        respawned = tuple(np.flatnonzero(rec.respawned[b]).tolist())
        board = Board(rec.pellets_left[b].copy(), rec.power_left[b].copy(), respawned)
        m = Measurements(rec.range_m[b].copy(), rec.bearing_rad[b].copy(),
                         rec.range_sigma_m[b].copy(), spec.bearing_sigma_rad,
                         rec.status[b].copy(), board)
        est = self._estimators[b]
        if est is not None:
            beliefs = est.beliefs().with_age(rec.age_s[b].copy())
        else:
            beliefs = Beliefs(rec.mean_m[b].copy(), rec.belief_velocity_mps[b].copy(),
                              rec.cov_m2[b].copy(), None, self.world.arena.cell_m,
                              age_s=rec.age_s[b].copy())
        game = None
        if int(rec.step[b]) > 0:
            code = int(rec.outcome[b])
            events = GameEvents(pursuers_eaten=respawned)
            delta = float(rec.rewards[b, self._evader])
            game = GameStep(delta, float(rec.score[b]), events, bool(rec.terminated[b]),
                            bool(rec.truncated[b]),
                            kernels.OUTCOMES[code] or None)  # type: ignore[arg-type]
        decisions: tuple[Decision | None, ...] = (None,) * self.n_robots
        return StepRecord(int(rec.step[b]), float(rec.time_s[b]),
                          rec.positions_m[b].copy(), rec.velocities_mps[b].copy(),
                          rec.desired_velocity_mps[b].copy(), rec.moves[b].copy(), m, beliefs,
                          game, rec.rewards[b].copy(), rec.pellets_left[b].copy(),
                          rec.power_left[b].copy(), rec.scared_s[b].copy(), decisions)

    @property
    def done(self) -> np.ndarray:
        """(B,) bool: the worlds whose episode is over (reset them to go on)."""
        return self._done.copy()

    def close(self) -> None:
        """Stop the stepping threads (idempotent)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        self.physics.close()


def _measure_estimator(world: World, name: str) -> float:
    """Bytes of one world's estimator state (its arrays, after a reset), for the budget."""
    est = make_estimator(name, world, np.random.default_rng(0))
    n = world.n_robots
    est.reset(OwnState(np.zeros((n, 2)), np.zeros((n, 2))))
    total = 0
    for value in vars(est).values():
        if isinstance(value, np.ndarray):
            total += value.nbytes
    beliefs = est.beliefs()
    for value in vars(beliefs).values():
        if isinstance(value, np.ndarray):
            total += value.nbytes
    return float(total) * 3  # the estimator, its beliefs, and the record's copies


__all__ = ["BATCH_BUDGET_ENV", "BATCH_CONTROLLERS", "BATCH_ESTIMATORS", "BatchRecord",
           "BatchSimulation", "batch_budget_bytes", "batch_bytes"]
