"""`ParticleEstimator`: the particle filter behind the `Estimator` interface, for every
(observer, target) pair at once (the filter: `robopursuit.estimation.particle`).

It holds the particles and the per-pair bookkeeping in the `kernels` structures, reads
the board and the measurements into a `kernels.Sensing` each step, and runs a step as two
compiled calls (`kernels.predict`; `kernels.update`, which also makes the beliefs).
"""

from __future__ import annotations

import numpy as np

from robopursuit.estimation.belief import Beliefs
from robopursuit.estimation.params import EstimationParams
from robopursuit.estimation.particle import kernels
from robopursuit.estimation.particle.kernels import (
    FROM_FREE_CELLS,
    FROM_MEASUREMENT,
    FROM_PELLET,
    FROM_RESPAWN,
    FROM_STARTS,
    Evidence,
    FilterConstants,
    MapTables,
    Motion,
    Pairs,
    Particles,
    PelletTables,
    Sensing,
)
from robopursuit.estimation.particle.model import (
    LaneModel,
    PelletBoard,
    lane_model,
    particle_map,
)
from robopursuit.estimation.particle.reference import seen_count_reference
from robopursuit.sensors import Measurements, OwnState
from robopursuit.world import World

#: Where `kernels.Sensing` holds the pellets left (`update` keeps them for the next).
_LEFT = Sensing._fields.index("left")


class _ParticleArray:
    """One array of `ParticleEstimator.particles` as an attribute of the estimator (``est.x``
    is ``est.particles.x``). Assigning writes into the array, in place, so that the
    structure the kernels take keeps it (``est.x += dx`` and ``est.w[t] = 0.5`` both work)."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, est: ParticleEstimator | None, owner: type | None = None) -> np.ndarray:
        if est is None:
            return self  # type: ignore[return-value]  (the class attribute: the descriptor)
        return getattr(est.particles, self.name)

    def __set__(self, est: ParticleEstimator, value: np.ndarray) -> None:
        np.copyto(getattr(est.particles, self.name), value)


class ParticleEstimator:
    """Particle filter on the lanes for every (observer, target) pair
    (`robopursuit.estimation.particle`).

    Args:
        world: the world (arena, sensor model, `[estimation]` particle settings).
        rng: the estimator's generator (the only source of its randomness: each `reset`
            seeds the pairs' streams from it).
        n_particles: particles per pair, default the world's ``particle_count``.
        model: the motion model, default the world's (`lane_model`).

    Attributes:
        x, y, move, cell, speed, w: (T, P) particle states and weights of the T pairs
            (observer `obs[t]`, target `tgt[t]`); only the first `active[t]` of row t are
            particles (the others have weight 0). They are the arrays of `particles`.
        active: (T,) each pair's active particle count (``particle_count_seen`` or P).
        n_seen: the count of a measured pair (``particle_count_seen``, at most P).
        stream: (T,) uint64 state of each pair's SplitMix64 stream (`stream_words_reference`).
        restarts: (T,) how each pair restarted in the last update (`FROM_MEASUREMENT`,
            `FROM_FREE_CELLS`, or -1).
        particles, pairs, tables, constants: the `kernels` structures the kernels take
            (`kernels.Particles`, `kernels.Pairs`, `kernels.MapTables`,
            `kernels.FilterConstants`).
    """

    name = "particle"

    def __init__(self, world: World, rng: np.random.Generator, n_particles: int | None = None,
                 model: LaneModel | None = None) -> None:
        self.world = world
        self.rng = rng
        est = EstimationParams.from_world(world)
        self.n_particles = est.particle_count if n_particles is None else n_particles
        self.n_seen = min(est.particle_count_seen, self.n_particles)
        self.model = lane_model(world) if model is None else model
        self.prior = est.particle_prior
        self.gate_nis = est.particle_gate_nis
        self.reads_board = bool(est.particle_board)
        self.map = particle_map(world.arena)
        n = world.n_robots
        self.n = n
        self.obs, self.tgt = (a.ravel() for a in np.nonzero(~np.eye(n, dtype=bool)))
        self.top_speed_mps = np.array([world.robots[j].max_speed_mps for j in self.tgt])
        n_pairs = len(self.obs)
        shape = (n_pairs, self.n_particles)
        self.particles = Particles(
            x=np.zeros(shape), y=np.zeros(shape), move=np.zeros(shape, dtype=np.int64),
            cell=np.full(shape, -1, dtype=np.int64), speed=np.zeros(shape),
            w=np.full(shape, 1.0 / self.n_particles),
            active=np.full(n_pairs, self.n_particles, dtype=np.int64),
            stream=np.zeros(n_pairs, dtype=np.uint64))
        self.restarts = np.full(n_pairs, -1, dtype=np.int64)
        self._own: OwnState | None = None
        self._beliefs: Beliefs | None = None
        self._starts, self._n_starts = self._start_positions()
        # Where each pair's target respawns when eaten (its own start; NaN: an evader, which
        # the game does not respawn).
        self._respawn = np.array([r.start_m if r.role == "pursuer" else (np.nan, np.nan)
                                  for r in (world.robots[j] for j in self.tgt)], dtype=float)
        self.pairs = Pairs(self.obs, self.tgt, self.top_speed_mps, self._starts,
                           self._n_starts, self._respawn)
        self._pellets = PelletBoard.of(world)
        self._pellet_tables = PelletTables.of(self._pellets)
        self._eats = ((self.tgt == world.evader_index) & self.reads_board
                      & (len(self._pellets.pellets_m) > 0))
        self._left = np.ones(len(self._pellets.pellets_m), dtype=bool)
        self._no_pairs = np.zeros(n_pairs, dtype=bool)
        self._no_robots = np.zeros(n, dtype=bool)
        self._none_eaten = np.empty(0, dtype=np.int64)
        self._min_nis = np.full(n_pairs, np.nan)
        self._total = np.zeros(n_pairs)
        self._miss_log = np.zeros(n_pairs)
        self._evidence = Evidence(self._miss_log, self._min_nis, self._total, self.restarts)
        self._motion: tuple[float, tuple] | None = None
        self.tables = MapTables.of(self.map, world.sensor.dropout_prob)
        # The structures as the kernels take them, plain tuples (`kernels`), made once: a
        # tuple() costs ≈ 0.1 µs, and a step would make a dozen.
        self._particles_t = tuple(self.particles)
        self._evidence_t = tuple(self._evidence)
        self._pairs_t = tuple(self.pairs)
        self._tables_t = tuple(self.tables)
        self._pellets_t = tuple(self._pellet_tables)
        self.constants = FilterConstants.of(world, self.gate_nis, self._pellets.eat_radius_m,
                                            self.n_seen)

    @property
    def constants(self) -> FilterConstants:
        """The update's `kernels.FilterConstants` (assign a new one to change them)."""
        return self._constants

    @constants.setter
    def constants(self, value: FilterConstants) -> None:
        self._constants = value
        self._constants_t = tuple(value)

    x = _ParticleArray()
    y = _ParticleArray()
    move = _ParticleArray()
    cell = _ParticleArray()
    speed = _ParticleArray()
    w = _ParticleArray()
    active = _ParticleArray()
    stream = _ParticleArray()

    def _start_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """(T, S, 2) start positions of each pair's target's role (padded) and (T,) counts:
        what the ``starts`` prior spreads the particles over."""
        robots = self.world.robots
        by_robot = [np.array([r.start_m for r in robots if r.role == robots[j].role],
                             dtype=float) for j in range(self.n)]
        most = max(len(b) for b in by_robot)
        starts = np.zeros((len(self.tgt), most, 2))
        counts = np.zeros(len(self.tgt), dtype=np.int64)
        for t, j in enumerate(self.tgt):
            starts[t, :len(by_robot[j])] = by_robot[j]
            counts[t] = len(by_robot[j])
        return starts, counts

    # -- the Estimator protocol --------------------------------------------------------

    def reset(self, own: OwnState) -> None:
        self._own = own
        self._beliefs = None
        self._left[:] = True
        self.stream[:] = self.rng.bit_generator.random_raw(len(self.obs))
        mode = FROM_STARTS if self.prior == "starts" else FROM_FREE_CELLS
        pairs = np.arange(len(self.obs))
        self._miss_log[:] = 0.0
        self._restart(pairs, np.full(len(pairs), mode), own, None, lost=False)

    def _motion_of(self, dt_s: float) -> tuple:
        """`kernels.Motion` of the model over `dt_s`, as a plain tuple (kept while the step
        stays the same)."""
        if self._motion is None or self._motion[0] != dt_s:
            self._motion = (dt_s, tuple(Motion.of(self.model, dt_s)))
        return self._motion[1]

    def predict(self, own: OwnState, dt_s: float) -> None:
        self._own = own
        self._beliefs = None
        kernels.predict(self._particles_t, self._pairs_t, self._tables_t, self._motion_of(dt_s))

    def _board_now(self, measurements: Measurements
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(T,) which pairs read the board, (M,) the pellets left, (E,) those eaten since
        the last update and (N,) the robots respawned, from the measurements' board (none
        read when it is not read or there is none). `update` keeps `left` for the next."""
        board = measurements.board
        if board is None or not self.reads_board:
            return self._no_pairs, self._left, self._none_eaten, self._no_robots
        if board.respawned:
            respawned = np.zeros(self.n, dtype=bool)
            respawned[list(board.respawned)] = True
        else:
            respawned = self._no_robots
        # Most steps eat nothing and respawn nobody: then the kept pellets and the shared
        # empties answer (the kernels only read them). Comparing the bytes costs a fifth of
        # joining the board's two arrays and counting them (≈ 0.2 µs of ≈ 1.2).
        if board.pellets_left.tobytes() + board.power_left.tobytes() == self._left.tobytes():
            return self._eats, self._left, self._none_eaten, respawned
        left = self._pellets.left(board)  # changed: pellets only go, so some were eaten
        return self._eats, left, np.flatnonzero(self._left & ~left), respawned

    def _sensing(self, own_xy: np.ndarray, own_v: np.ndarray, measurements: Measurements
                 ) -> tuple:
        """This step's `kernels.Sensing` (own state, measurements and the board) as a plain
        tuple, its fields in order (building the named tuple first costs ≈ 0.4 µs)."""
        eats, left, eaten, respawned = self._board_now(measurements)
        return (own_xy, own_v, measurements.status, measurements.range_m,
                measurements.bearing_rad, eats, left, eaten, respawned)

    def _belief_arrays(self) -> tuple:
        """Unfilled `kernels.BeliefArrays` as a plain tuple, its fields in order
        (`BeliefArrays.empty` made as a named tuple costs ≈ 0.6 µs more)."""
        n, p = self.n, self.n_particles
        return (np.empty((n, n, 2)), np.empty((n, n, 2)), np.empty((n, n, 2, 2)),
                np.empty((n, n, 2)), np.empty((n, n, p, 2)), np.empty((n, n, p)))

    def update(self, own: OwnState, measurements: Measurements) -> None:
        self._own = own
        sensing = self._sensing(own.position_m, own.velocity_mps, measurements)
        out = self._belief_arrays()
        kernels.update(self._particles_t, self._evidence_t, self._pairs_t, self._tables_t,
                       self._constants_t, self._pellets_t, sensing, out)
        self._left = sensing[_LEFT]
        self._beliefs = self._beliefs_of(out)

    def _beliefs_of(self, out: tuple) -> Beliefs:
        """The `Beliefs` of filled belief arrays (`kernels.BeliefArrays`, a plain tuple)."""
        mean, vel, cov, point, parts, weights = out
        return Beliefs(mean, vel, cov, cell_m=self.map.cell_m, particles_m=parts,
                       particle_weights=weights, points_m=point)

    def beliefs(self) -> Beliefs:
        """The beliefs as of the last `update` (computed now after a `reset` or `predict`,
        or after the particle arrays were changed by hand without one)."""
        if self._beliefs is not None:
            return self._beliefs
        own = self._own
        assert own is not None, "reset() first"
        out = self._belief_arrays()
        kernels.summarize(self._particles_t, self._pairs_t, self._tables_t, self._constants_t,
                          np.ascontiguousarray(own.position_m, dtype=np.float64),
                          np.ascontiguousarray(own.velocity_mps, dtype=np.float64), out)
        return self._beliefs_of(out)

    # -- the stages on their own (resets; tests hold each to its reference) ------------

    def _weigh(self, pairs: np.ndarray, own: OwnState, measurements: Measurements
               ) -> np.ndarray:
        """Bayes' rule on `pairs` (with the board, as `update` reads it). Leaves the
        smallest NIS and the weight left before normalizing in `_min_nis` and `_total`;
        returns the (T,) restart modes (-1: none)."""
        restart = np.full(len(self.obs), -1, dtype=np.int64)
        sensing = self._sensing(np.ascontiguousarray(own.position_m, dtype=np.float64),
                                own.velocity_mps, measurements)
        kernels.weigh(pairs.astype(np.int64), self._particles_t,
                      tuple(self._evidence._replace(restart=restart)), self._pairs_t,
                      self._tables_t, self._constants_t, self._pellets_t, sensing)
        return restart

    def _restart(self, pairs: np.ndarray, modes: np.ndarray, own: OwnState,
                 measurements: Measurements | None, lost: bool = True) -> None:
        """Draw the particles of `pairs` afresh (three words per particle): `n_seen` from a
        measurement, a respawn or an eaten pellet (the first the measurements' board says
        was eaten), all P otherwise (`target_counts`). `lost`: a `FROM_FREE_CELLS` restart
        is of a lost target (a pursuer's share at its respawn point, as in `update`), not the
        ``free`` prior."""
        respawn = self._respawn if lost else np.full_like(self._respawn, np.nan)
        obs_xy = np.array(own.position_m[self.obs], dtype=np.float64)
        if measurements is None:
            z_d = z_b = np.zeros(len(self.obs))
        else:
            z_d = np.nan_to_num(measurements.range_m[self.obs, self.tgt])
            z_b = np.nan_to_num(measurements.bearing_rad[self.obs, self.tgt])
            eaten = self._board_now(measurements)[2]
            if eaten.size:
                obs_xy[pairs[modes == FROM_PELLET]] = self._pellets.pellets_m[eaten[0]]
        counts = np.where(np.isin(modes, (FROM_MEASUREMENT, FROM_RESPAWN, FROM_PELLET)),
                          self.n_seen, self.n_particles)
        kernels.restart(pairs.astype(np.int64), modes.astype(np.int64),
                        counts.astype(np.int64), obs_xy, z_d, z_b, self._particles_t,
                        tuple(self.pairs._replace(respawn_m=respawn)), self._tables_t,
                        self._constants_t)

    def target_counts(self, measurements: Measurements) -> np.ndarray:
        """(T,) the particle count each pair resamples to in an update, from its particles
        now: `seen_count_reference` for a pair measured or placed by an eaten pellet, all P
        for the others."""
        eats, _, eaten, _ = self._board_now(measurements)
        located = (measurements.status[self.obs, self.tgt] == 0) | (eats & (eaten.size > 0))
        return np.array([seen_count_reference(self.x[t, :n], self.y[t, :n], self.w[t, :n],
                                              self.n_seen, self.n_particles) if located[t]
                         else self.n_particles for t, n in enumerate(self.active)],
                        dtype=np.int64)


__all__ = ["ParticleEstimator"]
