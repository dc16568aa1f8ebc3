"""The ``particle`` estimator: a particle filter on the maze's lanes, for every pair at once.

Each (observer, target) pair holds up to P weighted particles (``particle_count``); a
particle is a target as the grid movers are (`controllers.GridMover`): a position, the move
it is making, the cell in which it chose that move, and its speed. A pair whose target is
measured keeps only ``particle_count_seen`` of them (in a maze the lanes and a measurement
hold the cloud within a decimetre or so, where a few particles describe it as well as
many); on losing sight it resamples back to all P, whose copies re-decide their moves where they
are (*Particle counts*, below).

*Prior* (``particle_prior``): ``"starts"`` puts the particles on the start positions of
the target's role (every pursuer start for a pursuer, the evader's start for the evader),
``"free"`` spreads them over the centres of all free cells. Either way "never seen" is a
belief, and features and behaviors read it like any other.

*Motion* (`predict`): the targets of this game re-decide their move when they enter a new
cell and keep it until the next (or re-decide every step while standing). A particle does
the same: on entering a cell it picks a legal move with probability proportional to a
weight for its relation to the current move — 1 for going straight on, ``w_turn`` for a
turn, ``w_reverse`` for turning back (a choice model in Luce's sense, renormalized over the
legal moves, so a corridor is followed, a corner is turned and a junction branches; a dead
end, where every legal move has weight 0, is left by any). It then moves along that move by
the robots' own lane-keeping law (`navigation.NavigationGrid.move_velocity_xy`) at its own
speed v ≤ the target's top speed v_max, whose deficit follows an AR(1):
v_max − v' = φ (v_max − v) + σ·dt·ε, φ = exp(−dt/τ), clipped to [0, v_max] (robots drive
at top speed, slowed by turns, the motor's lag and each other). A step that would enter a
blocked cell keeps the blocked axis. The choice weights and τ, σ
(``particle_turn_weight``, ``particle_reverse_weight``, ``particle_speed_tau_s``,
``particle_speed_sigma_mps2``) are fitted by ``robopursuit calibrate``
(`calibration.cell_entry_choices`, `fit_choice_weights`, `fit_speed_model`). ε is the
centred sum of two uniforms scaled to unit variance (`draws_reference`): one 64-bit word
of the pair's stream per particle and step gives the choice, the jump (below) and ε.

*Update with a measurement*: the sensor model of `sensors` at each particle — range
N(z_d; d, σ_d(d)²) with σ_d(d) = range_sigma_m + range_sigma_per_m·d, wrapped bearing
N(z_θ − θ; 0, σ_θ²) — times P(seen | particle) = (1 − p_dropout)·vis·[d ≤ max_range],
floored at `SEEN_FLOOR` because `vis` is the cell-to-cell line of sight of the grid
filter (`grid.GridModel.visibility`, from the observer's cell centre), not the exact one.
When no particle lies within ``particle_gate_nis`` of the measurement (a respawned or
lost target) the pair restarts from the measurement: particles drawn from its
range/bearing Gaussian, each on its nearest free cell, with a random legal move.

*Update without one* (negative information): each particle's weight is multiplied by
P(not seen | particle) = 1 − (1 − p_dropout)·vis·[d ≤ max_range], as in the grid filter.
Normalizing alone cannot tell that the target is gone: a respawned pursuer missed where
it was eaten loses the dropout share of every particle alike. So each pair keeps the
probability its belief gave to the misses since its last sighting (the products of the
weight left before normalizing); when it falls below `LOST_EVIDENCE` — or no weight is
left at all — the pair restarts from a uniform spread over all free cells (for a pursuer,
`RESPAWN_SHARE` of the particles at its own start instead, where the game respawns an
eaten pursuer) and weighs it by this step's miss again; if even that leaves no weight
every particle gets the same weight. Weights are never NaN. A small share of particles
also jumps each step (``particle_jump_prob``) to any free cell, so mass stays where nobody
has looked — for a pursuer, `RESPAWN_SHARE` of the jumps to its own start instead: after
it is eaten out of sight, the jumps there are what gains weight while the misses where it
was are counted (four random streams on `classic`: RMSE 1.77 → 1.75 m, log-likelihood
without the samples below −50 −0.28 → −0.23).

*The board* (``particle_board``, `sensors.Board`): every robot sees the game's board, as a
player sees the arcade screen, and it tells where robots are. The game eats each pellet
strictly within the evader's reach r (its radius) after every step, so a particle about
the evader within r of a pellet still on the board is weighed by `BOARD_FLOOR` (the
evader would have eaten it), and a pellet eaten this step places the evader within r of
it: a Gaussian with the variance r²/4 per axis of a uniform disc (`board_log_reference`).
Such a pair counts as located: its miss evidence starts afresh, it keeps the count of a
measured pair, and when no particle is within ``particle_gate_nis`` of the pellet it
restarts there (`FROM_PELLET`). A pursuer the evader ate is put back at its start: every
pair about it restarts there, at rest (`FROM_RESPAWN`). The jumps and lost restarts keep
their share at a pursuer's start all the same: directional pursuers return there while
their belief is stale (measured on `classic`, `estimate`, 10 episodes: RMSE 1.44 m with
the share, 1.51 m without).

*Resampling*: systematic, with one uniform per pair, when the effective sample size
1/Σw² falls below `RESAMPLE_ESS` of the pair's active count n.

*Particle counts*: the particles of pair t are the first n_t = `active`[t] of its row (the
rest have weight 0, and a belief repeats the active ones in those slots with weight 0, so
every belief keeps P particles). An update weighs the n_t it has, then resamples — whenever
the count differs from n_t, else by the ESS rule — to P when the target was not measured,
and when it was to ``particle_count_seen`` · max(1, σ²/`TIGHT_SPREAD_M`²), at most P, σ²
the per-axis variance of the weighed cloud (`seen_count_reference`: a wide cloud, far off
or in the open, keeps more). Growing, each copy of a particle after its first forgets the
cell of its last choice, so that it re-decides its move where it is at the next prediction:
32 copies of 4 particles would otherwise move as 32 until the next cell (measured over four
random streams on `classic`: log-likelihood without the samples below −50 −0.39 → −0.28,
90 % coverage 90.7 → 91.8 %). A restart draws ``particle_count_seen`` particles from a
measurement, P from the free cells or the starts. Prediction and weighing cost per active
particle, so the pairs in sight (about half the pair-steps on `classic`) cost a quarter.

Randomness comes only from the estimator's generator: each `reset` draws one word per
pair from it to seed that pair's SplitMix64 stream (`stream_words_reference`), from which
the pair then draws, in order, one word per active particle to predict, three per particle
drawn when it restarts and one when it resamples. Per-pair streams keep a pair's draws
independent of the other pairs' restarts and resamplings, and cost the kernels no call out
to NumPy.
`ParticleEstimator` runs a step as two compiled calls over all pairs (predict; then
respawns, weigh, restart, resample and the beliefs' summaries, `point_m` included);
`predict_pair_reference`, `weigh_pair_reference`, `resample_pair_reference` and
`restart_pair_reference` are the plain per-pair versions that tests hold the compiled
stages to with the same draws.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robopursuit.compiling import njit
from robopursuit.estimation.belief import PARTICLE_KERNEL_FLOOR_M, Beliefs
from robopursuit.estimation.grid import grid_model
from robopursuit.navigation import LANE_GAIN, MOVE_DIRECTIONS, Move, per_arena_content
from robopursuit.sensors import Board, Measurements, OwnState
from robopursuit.world import Arena, World

#: Resample when the effective sample size falls below this fraction of the particles.
RESAMPLE_ESS = 0.5
#: Smallest P(seen | particle) used with a measurement: the cell-level line of sight may
#: call a particle hidden that the exact one would not.
SEEN_FLOOR = 1e-3
#: Restart a pair from every free cell when the misses since its last sighting had, under
#: its belief, a probability below this (a respawned target keeps being missed where it
#: was: each miss there has the dropout probability, and normalizing alone would keep the
#: belief there). With 5 % dropout: five misses in full view, half a second. Measured on
#: `classic` (10 episodes, docs/results.md, Estimation): 1e-3 gives the best log-likelihood but
#: spreads beliefs that were nearly right (RMSE 1.85 m), 1e-6 and 1e-12 agree (1.79 m).
LOST_EVIDENCE = 1e-6
#: Share of a lost pursuer's particles restarted at its own start, where the game respawns an
#: eaten pursuer (the rest over every free cell), and of a pursuer's particles' jumps that
#: land there — when the filter does not read the board, which announces every respawn.
RESPAWN_SHARE = 0.5
#: The board's likelihood of an evader particle within its reach of a pellet still on the
#: board (the evader would have eaten it): not 0, because a particle follows the lanes only
#: as closely as the lane model does.
BOARD_FLOOR = 1e-3
#: A measured pair keeps ``particle_count_seen`` particles per this σ² (per axis) of its
#: weighted cloud: a cloud the lanes and the sensor hold within 0.1 m keeps the fewest, a
#: wider one (far off, in the open) more, up to all P. Measured (10 episodes, `estimate`):
#: on `open` 0.2 / 0.1 / 0.05 m read log-likelihood −0.41 / −0.26 / +0.09 (all P when seen:
#: +0.26); on `classic` 0.1 m costs 1 % more particles than none at all.
TIGHT_SPREAD_M = 0.1
#: Normalizing multiplies by 1/Σw when Σw is at least this, else divides by Σw. A measured
#: pair's weights are scaled by their best likelihood, so Σw can be as small as the prior
#: weight of the particle that explains the measurement best: one of weight 1e-311 did (a
#: retreating pursuer at the edge of its cloud, in sight), 1/Σw overflowed to inf, and the
#: weights became NaN.
TINY_TOTAL = 1e-300
#: √6: scales the centred sum of two uniforms (variance 1/6) to unit variance.
SQRT6 = math.sqrt(6.0)
#: The move that turns back, indexed by `Move` (STAY stays).
REVERSE = np.array([Move.STAY, Move.SOUTH, Move.NORTH, Move.WEST, Move.EAST], dtype=np.int64)


@dataclass(frozen=True)
class LaneModel:
    """The particles' motion model (see the module docstring).

    Attributes:
        speed_tau_s: time constant with which a particle's speed returns to top speed.
        speed_sigma_mps2: σ of the speed's noise per second.
        turn_weight: choice weight of a turn, relative to going straight on (1).
        reverse_weight: choice weight of turning back.
        jump_prob: chance per step that a particle moves to a uniformly drawn free cell.
    """

    speed_tau_s: float
    speed_sigma_mps2: float
    turn_weight: float
    reverse_weight: float
    jump_prob: float = 0.0

    def speed_decay(self, dt_s: float) -> float:
        """φ = exp(−dt/τ): the share of the speed deficit kept over one step."""
        return math.exp(-dt_s / self.speed_tau_s) if self.speed_tau_s > 0 else 0.0


class ParticleMap:
    """What the particle filter looks up per arena, as flat arrays for the kernels.

    Attributes:
        cell_m, nx, ny: the arena grid.
        free_flat: (ny·nx,) free-cell index of each grid cell, -1 where blocked.
        nearest_flat: (ny·nx,) the nearest free cell of each grid cell.
        neighbours: (F, 5) free cell reached by each `Move`, -1 where blocked.
        centres_m: (F, 2) free-cell centres.
        visibility: (F, F) cell-to-cell line of sight (`grid.GridModel.visibility`).
    """

    def __init__(self, arena: Arena) -> None:
        model = grid_model(arena)
        nav = model.nav
        self.cell_m = float(arena.cell_m)
        self.ny, self.nx = nav.shape
        self.free_flat = np.ascontiguousarray(nav.free_index.ravel(), dtype=np.int64)
        self.nearest_flat = np.ascontiguousarray(nav._nearest_free.ravel(), dtype=np.int64)
        self.neighbours = np.ascontiguousarray(nav.neighbours, dtype=np.int64)
        self.centres_m = np.ascontiguousarray(nav.free_centres_m, dtype=np.float64)
        self.visibility = np.ascontiguousarray(model.visibility, dtype=np.float64)

        self._log_seen: dict[float, np.ndarray] = {}

    @property
    def n_free(self) -> int:
        """Number of free cells F."""
        return self.centres_m.shape[0]

    def log_seen(self, dropout_prob: float) -> np.ndarray:
        """(F, F) log P(seen | target in cell j, observer in cell i) within range:
        log max((1 − p_dropout)·vis, `SEEN_FLOOR`) (cached per dropout probability)."""
        table = self._log_seen.get(dropout_prob)
        if table is None:
            table = np.log(np.maximum((1.0 - dropout_prob) * self.visibility, SEEN_FLOOR))
            self._log_seen[dropout_prob] = table
        return table

    def cell_of(self, position_m: np.ndarray) -> np.ndarray:
        """Free-cell index of (..., 2) positions (the nearest free one in a blocked cell)."""
        inv_cell = 1.0 / self.cell_m  # multiplied, as in the kernels
        ix = np.clip((position_m[..., 0] * inv_cell).astype(np.int64), 0, self.nx - 1)
        iy = np.clip((position_m[..., 1] * inv_cell).astype(np.int64), 0, self.ny - 1)
        return self.nearest_flat[iy * self.nx + ix]


class PelletBoard:
    """The pellets as the board's likelihood reads them (`board_log_reference`).

    Attributes:
        pellets_m: (M, 2) the pellets, then the power pellets (the order of `left`).
        eat_radius_m: the evader's reach (`game.Game`: a pellet strictly within it is eaten).
        cell_start, cell_list: per grid cell c (row-major), `cell_list[cell_start[c]:
            cell_start[c + 1]]` are the pellets whose reach overlaps the cell's square.
    """

    def __init__(self, pellets_m: np.ndarray, eat_radius_m: float, cell_m: float, nx: int,
                 ny: int) -> None:
        self.pellets_m = np.ascontiguousarray(pellets_m, dtype=np.float64).reshape(-1, 2)
        self.eat_radius_m = float(eat_radius_m)
        by_cell: list[list[int]] = [[] for _ in range(nx * ny)]
        r = self.eat_radius_m
        for e, (x, y) in enumerate(self.pellets_m.tolist()):
            rows = range(max(int((y - r) // cell_m), 0), min(int((y + r) // cell_m), ny - 1) + 1)
            columns = range(max(int((x - r) // cell_m), 0),
                            min(int((x + r) // cell_m), nx - 1) + 1)
            for iy in rows:
                for ix in columns:
                    by_cell[iy * nx + ix].append(e)
        self.cell_start = np.cumsum([0] + [len(c) for c in by_cell]).astype(np.int64)
        self.cell_list = np.array([e for c in by_cell for e in c], dtype=np.int64)

    @classmethod
    def of(cls, world: World) -> PelletBoard:
        """The (cached) board of a world: its pellets and power pellets, its evader's reach
        (built once per arena content and reach: every episode builds its estimator)."""
        arena = world.arena
        reach = float(world.robots[world.evader_index].radius_m)
        boards = _pellet_boards(arena)
        board = boards.get(reach)
        if board is None:
            pm = particle_map(arena)
            pellets = np.concatenate([np.reshape(arena.pellets_m, (-1, 2)),
                                      np.reshape(arena.power_pellets_m, (-1, 2))])
            board = boards[reach] = cls(pellets, reach, pm.cell_m, pm.nx, pm.ny)
        return board

    def left(self, board: Board) -> np.ndarray:
        """(M,) bool, which of the pellets are still on `board`."""
        return np.concatenate([board.pellets_left, board.power_left])


@per_arena_content(kept=8)
def _pellet_boards(arena: Arena) -> dict[float, PelletBoard]:
    """The `PelletBoard`s of an arena built so far, by the evader's reach."""
    del arena  # the key of the cache: `PelletBoard.of` fills the dict
    return {}


@per_arena_content(kept=8)
def particle_map(arena: Arena) -> ParticleMap:
    """The (cached) `ParticleMap` of an arena: built once per arena content, so the
    worlds an experiment derives from one map share it."""
    return ParticleMap(arena)


# -- the compiled kernels -----------------------------------------------------------------
#
# Each stage has one compiled function per pair (`_predict_pair`, `_weigh_pair`,
# `_restart_pair`, `_resample_pair`, `_summarize_pair`); a step calls two kernels that run
# them over every pair: `_predict_kernel` and `_update_kernel` (weigh, restart, resample and
# the belief's summaries in one pass, so the loop pays one call, not five). The thin
# all-pairs loops `_weigh_kernel`, `_resample_kernel` and `_restart_kernel` run the same
# per-pair functions on their own (resets, and the tests that hold each stage to its
# reference).
#
# In the per-particle loops an index that cannot be negative (a cell, a move, a source
# particle) is cast to `np.uint64`: numba then skips the wraparound of negative indices it
# adds to every signed index (measured on `classic`: predict 36 -> 33 µs, update 57 -> 53
# µs per step). The values read are the same.
#
# The prediction compiles with numba's "numpy" error model: its divisions are by the cell
# size, by 1 − `RESPAWN_SHARE` and by |(±1, lane correction)| ≥ 1, never by zero, so the
# "python" model's zero checks (and their exception paths) only cost time (33 -> 31 µs).
# The update's stages compile so too: they divide by the cell size, by particle counts
# inside loops over those particles (so ≥ 1), by variances ≥ 1e-12, by the weight total
# only when it is > 0 (`TINY_TOTAL`), by a mode cell's mass only when it is > 0, by Σw²
# of normalized weights (≥ 1/P²) and by constants (update 31.9 -> 30.7 µs per step).
#
# The per-pair stages that run for every pair at every step (`_predict_pair`,
# `_weigh_pair`, `_resample_pair`, `_summarize_pair`) are inlined into their callers
# (numba's inline="always"): a call with a dozen or more array arguments costs much of the
# work of a pair's few dozen particles (predict 16.2 -> 15.0, update 29.6 -> 27.7 µs per
# step), for about 1 s more to compile `_update_kernel` once (it is cached).


@njit(cache=True)
def _grid_index(x: float, y: float, inv_cell: float, nx: int, ny: int) -> int:
    """Row-major index of the grid cell of (x, y), clipped to the grid."""
    ix = min(max(int(x * inv_cell), 0), nx - 1)
    iy = min(max(int(y * inv_cell), 0), ny - 1)
    return iy * nx + ix


@njit(cache=True)
def _cell_at(x: float, y: float, table: np.ndarray, inv_cell: float, nx: int,
             ny: int) -> int:
    """`table` (a flat per-cell lookup) at the grid cell of (x, y), clipped to the grid."""
    return table[np.uint64(_grid_index(x, y, inv_cell, nx, ny))]


@njit(cache=True)
def _is_free(x: float, y: float, free_flat: np.ndarray, inv_cell: float, nx: int,
             ny: int) -> bool:
    """True when (x, y) is inside the grid and in a free cell."""
    if x < 0.0 or y < 0.0:
        return False
    ix = int(x * inv_cell)
    iy = int(y * inv_cell)
    if ix >= nx or iy >= ny:
        return False
    return free_flat[np.uint64(iy * nx + ix)] >= 0


@njit(cache=True)
def _choose_move(open1: bool, open2: bool, open3: bool, open4: bool, current: int, back: int,
                 u: float, turn_w: float, reverse_w: float) -> int:
    """A legal move (`open1`..`open4`: which of `Move` 1-4 leave the cell), drawn with the
    choice weights by `u` (uniformly when every legal move has weight 0: a dead end still
    has a way out; 0 when none is legal); `back` turns `current` back."""
    # Written for selects, not branches (no loops, no short-circuit `or`, no arrays, so it
    # is inlined): the cell's shape differs from particle to particle, and mispredicted
    # branches cost more than the sums (with `_predict_pair`'s select: 40 → 36 µs per step
    # on `classic`). An illegal move adds +0.0 to the running sums, which leaves them as
    # they were (they start at +0.0 and grow by weights >= 0), so the sums and the move
    # drawn are those of a loop over the legal moves alone.
    straight = current == 0
    w1 = _choice_weight(open1, straight | (current == 1), back == 1, turn_w, reverse_w)
    w2 = _choice_weight(open2, straight | (current == 2), back == 2, turn_w, reverse_w)
    w3 = _choice_weight(open3, straight | (current == 3), back == 3, turn_w, reverse_w)
    w4 = _choice_weight(open4, straight | (current == 4), back == 4, turn_w, reverse_w)
    total = 0.0 + w1 + w2 + w3 + w4
    dead_end = total <= 0.0  # every legal move alike
    w1 = _choice_weight(open1, True, False, 0.0, 0.0) if dead_end else w1
    w2 = _choice_weight(open2, True, False, 0.0, 0.0) if dead_end else w2
    w3 = _choice_weight(open3, True, False, 0.0, 0.0) if dead_end else w3
    w4 = _choice_weight(open4, True, False, 0.0, 0.0) if dead_end else w4
    total = (0.0 + w1 + w2 + w3 + w4) if dead_end else total
    target = u * total
    acc1 = 0.0 + w1
    acc2 = acc1 + w2
    acc3 = acc2 + w3
    acc4 = acc3 + w4
    # The first legal move whose cumulative weight passes the target, else the last legal.
    chosen = 4 if open4 else (3 if open3 else (2 if open2 else (1 if open1 else 0)))
    chosen = 4 if open4 & (target < acc4) else chosen
    chosen = 3 if open3 & (target < acc3) else chosen
    chosen = 2 if open2 & (target < acc2) else chosen
    chosen = 1 if open1 & (target < acc1) else chosen
    return 0 if total <= 0.0 else chosen


@njit(cache=True)
def _choice_weight(legal: bool, straight: bool, back: bool, turn_w: float,
                   reverse_w: float) -> float:
    """A move's choice weight: 1 straight on (or from standing), `reverse_w` back,
    `turn_w` a turn; 0 for an illegal move."""
    w = 1.0 if straight else (reverse_w if back else turn_w)
    return w if legal else 0.0


@njit(cache=True, error_model="numpy")
def _lane_velocity(move: int, x: float, y: float, speed: float, cell_m: float,
                   inv_cell: float, lane_gain: float, directions: np.ndarray
                   ) -> tuple[float, float]:
    """`NavigationGrid.move_velocity_xy` compiled (the robots' own lane keeping)."""
    if move == 0:
        return 0.0, 0.0
    dx = directions[np.uint64(move), 0]
    dy = directions[np.uint64(move), 1]
    lateral = x if dx == 0.0 else y
    centre = (math.floor(lateral * inv_cell) + 0.5) * cell_m
    correction = min(max(lane_gain * (centre - lateral) * inv_cell, -1.5), 1.5)
    if dx == 0.0:
        vx, vy = correction, dy
    else:
        vx, vy = dx, correction
    scale = speed / math.sqrt(vx * vx + vy * vy)
    return vx * scale, vy * scale


#: SplitMix64's increment (the golden ratio in 64 bits).
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


@njit(cache=True)
def _mix(s: np.uint64) -> np.uint64:
    """SplitMix64's output function: the word of stream state `s`."""
    z = (s ^ (s >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(cache=True)
def _next_word(stream: np.ndarray, t: int) -> np.uint64:
    """The next 64-bit word of pair `t`'s stream (SplitMix64; `stream_words_reference`)."""
    s = stream[t] + _GOLDEN
    stream[t] = s
    return _mix(s)


@njit(cache=True)
def _unit(bits: np.uint64) -> float:
    """A 16-bit field as a uniform in (0, 1), centred in its bin."""
    return (float(bits) + 0.5) * (1.0 / 65536.0)


@njit(cache=True)
def _draws(word: np.uint64) -> tuple[float, float, float]:
    """(uniform for the choice, uniform for the jump, unit-variance noise for the speed)
    from one word (the fields `draws_reference` reads)."""
    mask = np.uint64(0xFFFF)
    a = _unit((word >> np.uint64(32)) & mask)
    b = _unit((word >> np.uint64(48)) & mask)
    return _unit(word & mask), _unit((word >> np.uint64(16)) & mask), SQRT6 * (a + b - 1.0)


@njit(cache=True)
def _unit48(word: np.uint64) -> float:
    """Bits 16–63 of a word as a uniform in (0, 1)."""
    return (float(word >> np.uint64(16)) + 0.5) * (1.0 / 281474976710656.0)


@njit(cache=True, error_model="numpy", inline="always")
def _predict_pair(t, n_active, px, py, move, cell, speed, top, stream, dt, decay, speed_step,
                  turn_w, reverse_w, jump_prob, free_flat, nearest_flat, neighbours, centres,
                  cell_m, nx, ny, lane_gain, directions, reverse, respawn_x, respawn_y,
                  respawn_share):  # pragma: no cover
    """Move pair `t`'s `n_active` particles one step (see `predict_pair_reference`): one
    word each."""
    inv_cell = 1.0 / cell_m
    n_free = centres.shape[0]
    state = stream[t]  # kept in a register: the words of `_next_word`, in order
    for k in range(n_active):
        state += _GOLDEN
        u, u_jump, z = _draws(_mix(state))
        if u_jump < jump_prob:  # somewhere the model cannot follow: any free cell, or for a
            # pursuer its respawn point (`predict_pair_reference`)
            if respawn_x == respawn_x and u < respawn_share:
                px[t, k] = respawn_x
                py[t, k] = respawn_y
                cell[t, k] = _cell_at(respawn_x, respawn_y, nearest_flat, inv_cell, nx, ny)
                move[t, k] = 0
                speed[t, k] = 0.0
                continue
            if respawn_x == respawn_x:
                u = (u - respawn_share) / (1.0 - respawn_share)
            f = min(int(u * n_free), n_free - 1)
            px[t, k] = centres[f, 0]
            py[t, k] = centres[f, 1]
            cell[t, k] = f
            move[t, k] = 0
            speed[t, k] = top
            continue
        x = px[t, k]
        y = py[t, k]
        c = _cell_at(x, y, nearest_flat, inv_cell, nx, ny)
        m = move[t, k]
        # Re-decided on entering a new cell or standing (a third of the particles, at
        # random): a select and stores of the same values where nothing changes, not a
        # branch around them (measured: 2 µs of 40 per step on `classic`).
        redecide = (c != cell[t, k]) | (m == 0)
        uc = np.uint64(c)
        m = _choose_move(neighbours[uc, 1] >= 0, neighbours[uc, 2] >= 0,
                         neighbours[uc, 3] >= 0, neighbours[uc, 4] >= 0, m,
                         reverse[np.uint64(m)], u, turn_w, reverse_w) if redecide else m
        move[t, k] = m
        cell[t, k] = c
        v = min(max(top - decay * (top - speed[t, k]) + speed_step * z, 0.0), top)
        speed[t, k] = v
        vx, vy = _lane_velocity(m, x, y, v, cell_m, inv_cell, lane_gain, directions)
        x1 = x + vx * dt
        y1 = y + vy * dt
        if not _is_free(x1, y1, free_flat, inv_cell, nx, ny):
            if _is_free(x1, y, free_flat, inv_cell, nx, ny):
                y1 = y
            elif _is_free(x, y1, free_flat, inv_cell, nx, ny):
                x1 = x
            else:
                x1 = x
                y1 = y
        px[t, k] = x1
        py[t, k] = y1
    stream[t] = state


@njit(cache=True, error_model="numpy")
def _predict_kernel(active, px, py, move, cell, speed, top_speed, stream, motion, free_flat,
                    nearest_flat, neighbours, centres, cell_m, nx, ny, directions, reverse,
                    respawn):  # pragma: no cover - compiled
    """`_predict_pair` for every pair (its `active[t]` particles); `motion` = (dt, φ, σ·dt,
    w_turn, w_reverse, p_jump, lane gain)."""
    for t in range(px.shape[0]):
        _predict_pair(t, active[t], px, py, move, cell, speed, top_speed[t], stream, motion[0],
                      motion[1], motion[2], motion[3], motion[4], motion[5], free_flat,
                      nearest_flat, neighbours, centres, cell_m, nx, ny, motion[6],
                      directions, reverse, respawn[t, 0], respawn[t, 1], RESPAWN_SHARE)


@njit(cache=True)
def _wrap(angle: float) -> float:
    """An angle in (−2π, 2π) wrapped to (−π, π]."""
    if angle > math.pi:
        return angle - 2.0 * math.pi
    if angle <= -math.pi:
        return angle + 2.0 * math.pi
    return angle


#: Indices into the estimator's constants (`ParticleEstimator._consts`).
_OWN_VAR, _SIGMA0, _SIGMA_PER_M, _SIGMA_B, _DROPOUT, _MAX_RANGE, _LOG_FLOOR, _GATE_NIS, \
    _LOG_LOST, _RESAMPLE, _KERNEL_FLOOR, _RESPAWN_SHARE, _TIGHT, _EAT_R2, _EAT_INV_VAR, \
    _LOG_BOARD_FLOOR = range(16)


@njit(cache=True)
def _board_pass(t, p_n, px, py, w, pellets, left, cell_start, cell_list, eaten, consts,
                inv_cell, nx, ny, out):  # pragma: no cover - compiled
    """The board's log-likelihood of the evader at each of pair `t`'s `p_n` particles into
    `out` (see `board_log_reference`); returns the smallest position NIS Σ d²/σ² against
    the pellets `eaten` this step over the particles with weight (inf when none was).
    One pass per pair: a helper called per particle with these arrays would pay numba's
    reference counting on each of them at every call."""
    r2 = consts[_EAT_R2]
    inv_var = consts[_EAT_INV_VAR]
    floor = consts[_LOG_BOARD_FLOOR]
    lowest = np.inf
    for k in range(p_n):
        x = px[t, k]
        y = py[t, k]
        c = _grid_index(x, y, inv_cell, nx, ny)
        near = 0.0
        for q in range(cell_start[np.uint64(c)], cell_start[np.uint64(c + 1)]):
            e = np.uint64(cell_list[np.uint64(q)])
            if left[e]:
                dx = x - pellets[e, 0]
                dy = y - pellets[e, 1]
                if dx * dx + dy * dy < r2:
                    near = floor
                    break
        nis = 0.0
        for q in range(eaten.shape[0]):
            dx = x - pellets[eaten[q], 0]
            dy = y - pellets[eaten[q], 1]
            nis += (dx * dx + dy * dy) * inv_var
        out[k] = near - 0.5 * nis
        if w[t, k] > 0.0 and nis < lowest:
            lowest = nis
    return lowest


@njit(cache=True, error_model="numpy", inline="always")
def _weigh_pair(t, p_n, px, py, w, ox, oy, seen, zd, zb, consts, visibility, log_seen,
                nearest_flat, cell_m, nx, ny, min_nis, total, miss_log, ll, eats, pellets,
                left, cell_start, cell_list, eaten, board):  # pragma: no cover - compiled
    """Bayes' rule on pair `t`'s `p_n` active particles (see `weigh_pair_reference`): the
    measurement and, when the pair's target `eats` (the evader, with the board read), the
    board; weights normalized where any is left; the smallest NIS, the weight before
    normalizing and the log probability of the misses since the last sighting
    (`miss_log`, updated) are kept. Returns how the pair must restart (`FROM_MEASUREMENT`,
    `FROM_PELLET`, `FROM_FREE_CELLS`, or -1: it need not)."""
    inv_cell = 1.0 / cell_m
    own_var = consts[_OWN_VAR]
    max_range = consts[_MAX_RANGE]
    oc = _cell_at(ox, oy, nearest_flat, inv_cell, nx, ny)
    s = 0.0
    located = eats and eaten.shape[0] > 0  # a pellet eaten this step places the evader
    lowest_eat = np.inf
    if eats:
        lowest_eat = _board_pass(t, p_n, px, py, w, pellets, left, cell_start, cell_list,
                                 eaten, consts, inv_cell, nx, ny, board)
    if seen:
        sigma0 = consts[_SIGMA0]
        sigma_per_m = consts[_SIGMA_PER_M]
        var_b0 = consts[_SIGMA_B] * consts[_SIGMA_B]
        best = -np.inf
        lowest = np.inf
        for k in range(p_n):
            if w[t, k] <= 0.0:
                continue
            dx = px[t, k] - ox
            dy = py[t, k] - oy
            d = math.sqrt(dx * dx + dy * dy)
            sd = sigma0 + sigma_per_m * d
            var_d = sd * sd + own_var + 1e-12
            var_b = var_b0 + (own_var + 1e-12) / max(d * d, 1e-12)
            e_d = zd - d
            e_b = _wrap(zb - math.atan2(dy, dx))
            nis = e_d * e_d / var_d + e_b * e_b / var_b
            lowest = min(lowest, nis)
            if d <= max_range:
                c = _cell_at(px[t, k], py[t, k], nearest_flat, inv_cell, nx, ny)
                seen_term = log_seen[np.uint64(oc), np.uint64(c)]
            else:
                seen_term = consts[_LOG_FLOOR]
            ll[k] = -0.5 * nis - 0.5 * math.log(var_d * var_b) + seen_term
            if eats:
                ll[k] += board[k]
            if ll[k] > best:
                best = ll[k]
        min_nis[t] = lowest
        for k in range(p_n):
            if w[t, k] > 0.0:
                w[t, k] *= math.exp(ll[k] - best)
                s += w[t, k]
    else:
        min_nis[t] = np.nan
        keep = 1.0 - consts[_DROPOUT]
        r2 = max_range * max_range
        best = 0.0
        if located:  # the eaten pellet's factor, scaled by its largest (`best`): no underflow
            best = -np.inf
            for k in range(p_n):
                if w[t, k] > 0.0:
                    best = max(best, board[k])
        for k in range(p_n):
            dx = px[t, k] - ox
            dy = py[t, k] - oy
            if dx * dx + dy * dy <= r2:
                c = _cell_at(px[t, k], py[t, k], nearest_flat, inv_cell, nx, ny)
                w[t, k] *= 1.0 - keep * visibility[np.uint64(oc), np.uint64(c)]
            if located:
                w[t, k] *= math.exp(board[k] - best)
            elif eats and board[k] < 0.0:
                w[t, k] *= math.exp(board[k])
            s += w[t, k]
    total[t] = s
    if s >= TINY_TOTAL:
        inv = 1.0 / s
        for k in range(p_n):
            w[t, k] *= inv
    elif s > 0.0:  # 1/s could overflow (`TINY_TOTAL`): divide, each weight being ≤ s
        for k in range(p_n):
            w[t, k] /= s
    # A measurement no particle explains restarts the pair from it; a belief whose misses
    # since the last sighting it found too unlikely (together below `LOST_EVIDENCE`: the
    # target is not where it was believed) restarts from every free cell.
    if seen:
        miss_log[t] = 0.0
        if min_nis[t] > consts[_GATE_NIS] or not s > 0.0:
            return FROM_MEASUREMENT
        return -1
    if located:  # as a measurement: no particle near the pellet restarts the pair there
        miss_log[t] = 0.0
        if lowest_eat > consts[_GATE_NIS] or not s > 0.0:
            return FROM_PELLET
        return -1
    miss_log[t] += math.log(s) if s > 0.0 else -np.inf
    if miss_log[t] < consts[_LOG_LOST]:
        miss_log[t] = 0.0
        return FROM_FREE_CELLS
    return -1


@njit(cache=True)
def _weigh_kernel(pairs, active, px, py, w, own_xy, obs, tgt, status, range_m, bearing_rad, consts,
                  visibility, log_seen, nearest_flat, cell_m, nx, ny, min_nis, total,
                  miss_log, restart, eats, pellets, left, cell_start, cell_list,
                  eaten):  # pragma: no cover - compiled
    """`_weigh_pair` on the listed pairs; `restart[t]` gets each one's restart mode."""
    ll = np.empty(px.shape[1])
    board = np.empty(px.shape[1])
    for q in range(pairs.shape[0]):
        t = pairs[q]
        i = obs[t]
        j = tgt[t]
        restart[t] = _weigh_pair(t, active[t], px, py, w, own_xy[i, 0], own_xy[i, 1],
                                 status[i, j] == 0, range_m[i, j], bearing_rad[i, j], consts,
                                 visibility, log_seen, nearest_flat, cell_m, nx, ny, min_nis,
                                 total, miss_log, ll, eats[t], pellets, left, cell_start,
                                 cell_list, eaten, board)


@njit(cache=True, error_model="numpy", inline="always")
def _resample_pair(t, active, n_out, px, py, move, cell, speed, w, stream, threshold, bx, by,
                   bm, bc, bs):  # pragma: no cover - compiled
    """Systematic resampling of pair `t`'s `active[t]` particles to `n_out` (see
    `resample_pair_reference`): always when the count changes, else when the effective
    sample size is below `threshold`·n; draws one word only when it resamples. The slots
    from `n_out` on get weight 0."""
    p_n = active[t]
    sq = 0.0
    for k in range(p_n):
        sq += w[t, k] * w[t, k]
    if n_out == p_n and sq * threshold * p_n <= 1.0:
        return
    u = _unit48(_next_word(stream, t))
    acc = w[t, 0]
    j = 0
    grow = n_out > p_n
    last = -1
    for k in range(n_out):  # each source is copied as the comb reaches it
        pos = (u + k) / n_out
        while pos >= acc and j < p_n - 1:
            j += 1
            acc += w[t, np.uint64(j)]
        uj = np.uint64(j)
        bx[k] = px[t, uj]
        by[k] = py[t, uj]
        bm[k] = move[t, uj]
        # a copy made to grow re-decides its move (`resample_pair_reference`)
        bc[k] = -1 if grow and j == last else cell[t, uj]
        bs[k] = speed[t, uj]
        last = j
    for k in range(n_out):
        px[t, k] = bx[k]
        py[t, k] = by[k]
        move[t, k] = bm[k]
        cell[t, k] = bc[k]
        speed[t, k] = bs[k]
        w[t, k] = 1.0 / n_out
    for k in range(n_out, px.shape[1]):
        w[t, k] = 0.0
    active[t] = n_out


@njit(cache=True)
def _resample_buffers(p_n, move, cell):  # pragma: no cover - compiled
    """Scratch rows for `_resample_pair`: a copy of one pair's x, y, move, cell and speed."""
    return (np.empty(p_n), np.empty(p_n), np.empty(p_n, dtype=move.dtype),
            np.empty(p_n, dtype=cell.dtype), np.empty(p_n))


@njit(cache=True)
def _resample_kernel(active, n_out, px, py, move, cell, speed, w, stream,
                     threshold):  # pragma: no cover - compiled
    """`_resample_pair` for every pair, pair `t` to `n_out[t]` particles."""
    p_n = px.shape[1]
    bx, by, bm, bc, bs = _resample_buffers(p_n, move, cell)
    for t in range(px.shape[0]):
        _resample_pair(t, active, n_out[t], px, py, move, cell, speed, w, stream, threshold,
                       bx, by, bm, bc, bs)


#: How a pair restarts (`_restart_pair`): around a measurement, over the free cells, on the
#: role's starts (the ``starts`` prior), at the target's own start (a respawn the board
#: announced), around a pellet the evader ate.
FROM_MEASUREMENT, FROM_FREE_CELLS, FROM_STARTS, FROM_RESPAWN, FROM_PELLET = 0, 1, 2, 3, 4


@njit(cache=True, error_model="numpy")
def _restart_pair(t, mode, p_n, stream, ox, oy, zd, zb, consts, starts, n_starts, respawn,
                  centres, nearest_flat, neighbours, cell_m, nx, ny, top, active, px, py,
                  move, cell, speed, w):  # pragma: no cover - compiled
    """Draw `p_n` particles of pair `t` afresh, three words each (see
    `restart_pair_reference`; (`ox`, `oy`) is the observer, or for `FROM_PELLET` the
    pellet); the slots from `p_n` on get weight 0."""
    inv_cell = 1.0 / cell_m
    half = 0.5 * cell_m - 1e-6
    n_free = centres.shape[0]
    sigma0 = consts[_SIGMA0]
    sigma_per_m = consts[_SIGMA_PER_M]
    sigma_b = consts[_SIGMA_B]
    for k in range(p_n):
        u_move, u_respawn, z0 = _draws(_next_word(stream, t))
        u_speed, _, z1 = _draws(_next_word(stream, t))
        u_pick = _unit48(_next_word(stream, t))
        v = u_speed * top
        if mode == FROM_MEASUREMENT:
            r = max(zd + (sigma0 + sigma_per_m * abs(zd)) * z0, 0.0)
            th = zb + sigma_b * z1
            x = ox + r * math.cos(th)
            y = oy + r * math.sin(th)
        elif mode == FROM_FREE_CELLS and u_respawn < consts[_RESPAWN_SHARE] and not math.isnan(
                respawn[t, 0]):  # where a lost pursuer respawns when it was eaten
            x = respawn[t, 0]
            y = respawn[t, 1]
            v = 0.0
        elif mode == FROM_FREE_CELLS:
            f = min(int(u_pick * n_free), n_free - 1)
            x = centres[f, 0]
            y = centres[f, 1]
        elif mode == FROM_RESPAWN:
            x = respawn[t, 0]
            y = respawn[t, 1]
            v = 0.0
        elif mode == FROM_PELLET:
            sigma = 1.0 / math.sqrt(consts[_EAT_INV_VAR])
            x = ox + sigma * z0
            y = oy + sigma * z1
        else:
            s = min(int(u_pick * n_starts[t]), n_starts[t] - 1)
            x = starts[t, s, 0]
            y = starts[t, s, 1]
            v = 0.0  # robots start at rest
        c = _cell_at(x, y, nearest_flat, inv_cell, nx, ny)
        x = min(max(x, centres[c, 0] - half), centres[c, 0] + half)
        y = min(max(y, centres[c, 1] - half), centres[c, 1] + half)
        count = 0
        for m in range(1, 5):
            if neighbours[c, m] >= 0:
                count += 1
        pick = min(int(u_move * count), count - 1)
        chosen = 0
        for m in range(1, 5):
            if neighbours[c, m] >= 0:
                if pick == 0:
                    chosen = m
                    break
                pick -= 1
        px[t, k] = x
        py[t, k] = y
        move[t, k] = chosen
        cell[t, k] = c
        speed[t, k] = v
        w[t, k] = 1.0 / p_n
    for k in range(p_n, px.shape[1]):
        w[t, k] = 0.0
    active[t] = p_n


@njit(cache=True)
def _restart_kernel(pairs, modes, counts, stream, obs_xy, z_d, z_b, consts, starts, n_starts,
                    respawn, centres, nearest_flat, neighbours, cell_m, nx, ny, top_speed,
                    active, px, py, move, cell, speed, w):  # pragma: no cover - compiled
    """`_restart_pair` on the listed pairs, `counts[q]` particles each (`obs_xy`, `z_d`,
    `z_b`: (T, ...) per pair)."""
    for q in range(pairs.shape[0]):
        t = pairs[q]
        _restart_pair(t, modes[q], counts[q], stream, obs_xy[t, 0], obs_xy[t, 1], z_d[t],
                      z_b[t], consts, starts, n_starts, respawn, centres, nearest_flat,
                      neighbours, cell_m, nx, ny, top_speed[t], active, px, py, move, cell,
                      speed, w)


@njit(cache=True, error_model="numpy", inline="always")
def _summarize_pair(t, p_n, i, j, px, py, w, move, speed, directions, kernel_floor, inv_cell,
                    nx, mean, vel, cov, point, parts, weights, mass, sx, sy,
                    keys):  # pragma: no cover - compiled
    """Pair `t`'s belief at [i, j] from its `p_n` active particles: the particles, their
    weighted mean, covariance plus the kernel (`belief.particle_kernel_variance`), velocity
    (each particle's speed along its move) and point (`belief.particle_modes`, the same
    sums in the same order). The belief's slots from `p_n` on repeat the active particles
    with weight 0 (a belief's arrays keep the full count)."""
    mx = 0.0
    my = 0.0
    vx = 0.0
    vy = 0.0
    for k in range(p_n):
        wk = w[t, k]
        x = px[t, k]
        y = py[t, k]
        mx += wk * x
        my += wk * y
        m = np.uint64(move[t, k])
        vx += wk * speed[t, k] * directions[m, 0]
        vy += wk * speed[t, k] * directions[m, 1]
        parts[i, j, k, 0] = x
        parts[i, j, k, 1] = y
        weights[i, j, k] = wk
        c = np.uint64(max(int(y * inv_cell), 0) * nx + max(int(x * inv_cell), 0))
        keys[k] = c
        mass[c] += wk
        sx[c] += wk * x
        sy[c] += wk * y
    src = 0  # k % p_n, counted: an integer division per slot cost more than the copy
    for k in range(p_n, parts.shape[2]):
        parts[i, j, k, 0] = px[t, np.uint64(src)]
        parts[i, j, k, 1] = py[t, np.uint64(src)]
        weights[i, j, k] = 0.0
        src += 1
        if src == p_n:
            src = 0
    sxx = 0.0
    sxy = 0.0
    syy = 0.0
    sw2 = 0.0
    best = -1.0
    best_x = 0.0
    best_y = 0.0
    for k in range(p_n):
        wk = w[t, k]
        ex = px[t, k] - mx
        ey = py[t, k] - my
        sxx += wk * ex * ex
        sxy += wk * ex * ey
        syy += wk * ey * ey
        sw2 += wk * wk
        # The first cell of the largest mass, by selects (which wins is data), in this
        # pass rather than two more (update 31.4 -> 29.5 µs per step): a cell is zeroed
        # once read, so a later particle in it reads 0, which never wins (a mass is ≥ 0
        # and `best` ≥ 0 from the first particle on), and the cells are clean for the next
        # pair.
        c = keys[k]
        here = mass[c]
        better = here > best
        best = here if better else best
        best_x = sx[c] if better else best_x
        best_y = sy[c] if better else best_y
        mass[c] = 0.0
        sx[c] = 0.0
        sy[c] = 0.0
    h2 = max((1.0 / sw2) ** (-1.0 / 3.0) * (sxx + syy) / 2.0, kernel_floor)
    mean[i, j, 0] = mx
    mean[i, j, 1] = my
    cov[i, j, 0, 0] = sxx + h2
    cov[i, j, 0, 1] = sxy
    cov[i, j, 1, 0] = sxy
    cov[i, j, 1, 1] = syy + h2
    vel[i, j, 0] = vx
    vel[i, j, 1] = vy
    if best > 0.0:
        point[i, j, 0] = best_x / best
        point[i, j, 1] = best_y / best
    else:  # no weight at all: the plain mean
        point[i, j, 0] = 0.0
        point[i, j, 1] = 0.0
        for k in range(p_n):
            point[i, j, 0] += px[t, k] / p_n
            point[i, j, 1] += py[t, k] / p_n


@njit(cache=True, error_model="numpy")
def _summarize_kernel(obs, tgt, active, px, py, w, move, speed, directions, kernel_floor,
                      cell_m, nx, ny, own_xy, own_v, mean, vel, cov, point, parts,
                      weights):  # pragma: no cover - compiled
    """Fill the (N, N, ...) belief arrays (`_summarize_pair`); a robot's belief of itself is
    its own state (`Beliefs.with_self`)."""
    p_n = px.shape[1]
    mass = np.zeros(nx * ny)
    sx = np.zeros(nx * ny)
    sy = np.zeros(nx * ny)
    keys = np.empty(p_n, dtype=np.uint64)
    inv_cell = 1.0 / cell_m
    for t in range(px.shape[0]):
        _summarize_pair(t, active[t], obs[t], tgt[t], px, py, w, move, speed, directions,
                        kernel_floor, inv_cell, nx, mean, vel, cov, point, parts, weights, mass, sx,
                        sy, keys)
    for i in range(own_xy.shape[0]):
        mean[i, i, 0] = own_xy[i, 0]
        mean[i, i, 1] = own_xy[i, 1]
        point[i, i, 0] = own_xy[i, 0]
        point[i, i, 1] = own_xy[i, 1]
        vel[i, i, 0] = own_v[i, 0]
        vel[i, i, 1] = own_v[i, 1]
        cov[i, i, 0, 0] = 1e-12
        cov[i, i, 0, 1] = 0.0
        cov[i, i, 1, 0] = 0.0
        cov[i, i, 1, 1] = 1e-12
        for k in range(p_n):
            parts[i, i, k, 0] = own_xy[i, 0]
            parts[i, i, k, 1] = own_xy[i, 1]
            weights[i, i, k] = 1.0 / p_n


@njit(cache=True, error_model="numpy")
def _seen_count(t, n, px, py, w, n_seen, tight_m2):  # pragma: no cover - compiled
    """The count a measured pair keeps: `n_seen` per `tight_m2` of its weighted cloud's
    variance (per axis), between `n_seen` and P (see `seen_count_reference`)."""
    mx = 0.0
    my = 0.0
    for k in range(n):
        mx += w[t, k] * px[t, k]
        my += w[t, k] * py[t, k]
    var = 0.0
    for k in range(n):
        ex = px[t, k] - mx
        ey = py[t, k] - my
        var += w[t, k] * (ex * ex + ey * ey)
    scale = 0.5 * var / tight_m2
    if scale <= 1.0:
        return n_seen
    return min(math.ceil(n_seen * scale), px.shape[1])


@njit(cache=True, error_model="numpy")
def _update_kernel(active, n_seen, px, py, move, cell, speed, w, stream, miss_log, min_nis,
                   total, restart, obs, tgt, top_speed, starts, n_starts, respawn, own_xy,
                   own_v, status, range_m, bearing_rad, consts, visibility, log_seen,
                   nearest_flat, neighbours, centres, directions, cell_m, nx, ny, eats, pellets,
                   left, cell_start, cell_list, eaten, respawned, mean, vel, cov, point, parts,
                   weights):  # pragma: no cover - compiled
    """One update of every pair: a target the board says `respawned` restarts at its own
    start (`FROM_RESPAWN`, `n_seen` particles); weigh (`_weigh_pair`); restart where that
    says so (`_restart_pair`, with `n_seen` particles from a measurement or an eaten
    pellet, all P from the free cells; a pair restarted from every free cell or from a
    pellet is weighed again, by this step's miss and the board, and gets equal weights if
    even that leaves none); resample (`_resample_pair`) to `_seen_count` particles when
    measured or placed by a pellet, to all P when not (`target_counts`); then the beliefs
    (`_summarize_kernel`). `restart[t]` gets each pair's restart mode from the weighing."""
    p_n = px.shape[1]
    ll = np.empty(p_n)
    board = np.empty(p_n)
    bx, by, bm, bc, bs = _resample_buffers(p_n, move, cell)
    for t in range(px.shape[0]):
        i = obs[t]
        j = tgt[t]
        ox = own_xy[i, 0]
        oy = own_xy[i, 1]
        seen = status[i, j] == 0
        zd = range_m[i, j]
        zb = bearing_rad[i, j]
        located = seen or (eats[t] and eaten.shape[0] > 0)
        if respawned[j]:
            _restart_pair(t, FROM_RESPAWN, n_seen, stream, ox, oy, 0.0, 0.0, consts, starts,
                          n_starts, respawn, centres, nearest_flat, neighbours, cell_m,
                          nx, ny, top_speed[t], active, px, py, move, cell, speed, w)
            miss_log[t] = 0.0
        mode = _weigh_pair(t, active[t], px, py, w, ox, oy, seen, zd, zb, consts, visibility,
                           log_seen, nearest_flat, cell_m, nx, ny, min_nis, total, miss_log,
                           ll, eats[t], pellets, left, cell_start, cell_list, eaten, board)
        restart[t] = mode
        if mode >= 0:
            if mode == FROM_PELLET:
                cx = pellets[eaten[0], 0]
                cy = pellets[eaten[0], 1]
            else:
                cx = ox
                cy = oy
            _restart_pair(t, mode, n_seen if located else p_n, stream, cx, cy,
                          zd if seen else 0.0, zb if seen else 0.0, consts, starts, n_starts,
                          respawn, centres, nearest_flat, neighbours, cell_m, nx, ny,
                          top_speed[t], active, px, py, move, cell, speed, w)
            if mode != FROM_MEASUREMENT:  # weigh the fresh particles by this step's evidence
                _weigh_pair(t, active[t], px, py, w, ox, oy, seen, zd, zb, consts,
                            visibility, log_seen, nearest_flat, cell_m, nx, ny, min_nis, total,
                            miss_log, ll, eats[t], pellets, left, cell_start, cell_list,
                            eaten, board)
                if not total[t] > 0.0:
                    for k in range(active[t]):
                        w[t, k] = 1.0 / active[t]
        n_out = (_seen_count(t, active[t], px, py, w, n_seen, consts[_TIGHT]) if located
                 else p_n)
        _resample_pair(t, active, n_out, px, py, move, cell, speed, w, stream,
                       consts[_RESAMPLE], bx, by, bm, bc, bs)
    _summarize_kernel(obs, tgt, active, px, py, w, move, speed, directions,
                      consts[_KERNEL_FLOOR], cell_m, nx, ny, own_xy, own_v, mean, vel, cov,
                      point, parts, weights)


# -- the per-pair references ------------------------------------------------------------


def predict_pair_reference(pmap: ParticleMap, model: LaneModel, x: np.ndarray, y: np.ndarray,
                           move: np.ndarray, cell: np.ndarray, speed: np.ndarray,
                           top_speed_mps: float, dt_s: float, raw: np.ndarray,
                           respawn_m: np.ndarray | None = None) -> None:
    """One pair's particles, one at a time, moved in place (the reference for `predict`).

    Args:
        pmap, model: the arena's tables and the motion model.
        x, y: (P,) positions; move: (P,) `Move`; cell: (P,) cell of the last choice;
            speed: (P,) speeds (m/s).
        top_speed_mps: the target's top speed; dt_s: the step.
        raw: (P,) uint64 words of the pair's stream, one per particle (`draws_reference`).
        respawn_m: (2,) where the target respawns when eaten (a pursuer's own start), or
            None: a jump lands there, at rest, when its choice uniform u < `RESPAWN_SHARE`,
            else on the free cell that (u − share)/(1 − share) picks.
    """
    decay = model.speed_decay(dt_s)
    turn, back = model.turn_weight, model.reverse_weight
    inv_cell = 1.0 / pmap.cell_m  # multiplied, as the robots' own law does

    def free(px: float, py: float) -> bool:
        ix, iy = int(px * inv_cell), int(py * inv_cell)
        return (px >= 0 and py >= 0 and ix < pmap.nx and iy < pmap.ny
                and pmap.free_flat[iy * pmap.nx + ix] >= 0)

    for k in range(len(x)):
        u, u_jump, z = draws_reference(int(raw[k]))
        if u_jump < model.jump_prob:
            if respawn_m is not None and u < RESPAWN_SHARE:
                x[k], y[k] = respawn_m
                cell[k], move[k], speed[k] = int(pmap.cell_of(respawn_m)), Move.STAY, 0.0
                continue
            if respawn_m is not None:
                u = (u - RESPAWN_SHARE) / (1.0 - RESPAWN_SHARE)
            f = min(int(u * pmap.n_free), pmap.n_free - 1)
            x[k], y[k] = pmap.centres_m[f]
            cell[k], move[k], speed[k] = f, Move.STAY, top_speed_mps
            continue
        here = int(pmap.cell_of(np.array([x[k], y[k]])))
        m = int(move[k])
        if here != cell[k] or m == Move.STAY:
            legal = [mv for mv in (1, 2, 3, 4) if pmap.neighbours[here, mv] >= 0]
            weights = [_reference_weight(mv, m, turn, back) for mv in legal]
            if sum(weights) <= 0:  # a dead end for these weights: any legal move
                weights = [1.0] * len(legal)
            total = sum(weights)
            if total <= 0:
                m = int(Move.STAY)
            else:
                acc, m = 0.0, legal[-1]
                for mv, wt in zip(legal, weights, strict=True):
                    acc += wt
                    if u * total < acc:
                        m = mv
                        break
            move[k], cell[k] = m, here
        top = top_speed_mps
        v = min(max(top - decay * (top - speed[k]) + model.speed_sigma_mps2 * dt_s * z, 0.0),
                top)
        speed[k] = v
        if m == Move.STAY:
            vx = vy = 0.0
        else:
            dx, dy = MOVE_DIRECTIONS[m]
            lateral = x[k] if dx == 0 else y[k]
            centre = (math.floor(lateral * inv_cell) + 0.5) * pmap.cell_m
            corr = min(max(LANE_GAIN * (centre - lateral) * inv_cell, -1.5), 1.5)
            vx, vy = (corr, dy) if dx == 0 else (dx, corr)
            scale = v / math.sqrt(vx * vx + vy * vy)
            vx, vy = vx * scale, vy * scale
        x1, y1 = x[k] + vx * dt_s, y[k] + vy * dt_s
        if not free(x1, y1):
            if free(x1, y[k]):
                y1 = y[k]
            elif free(x[k], y1):
                x1 = x[k]
            else:
                x1, y1 = x[k], y[k]
        x[k], y[k] = x1, y1


def seen_count_reference(x: np.ndarray, y: np.ndarray, w: np.ndarray, n_seen: int,
                         n_max: int) -> int:
    """How many particles a measured pair keeps (the reference for `_seen_count`):
    ``n_seen`` · max(1, σ² / `TIGHT_SPREAD_M`²), rounded up and at most `n_max`, with σ² the
    per-axis variance of its weighted cloud (x, y, w: (n,) its active particles)."""
    mx = my = var = 0.0
    for xk, yk, wk in zip(x, y, w, strict=True):  # in particle order, as the kernel sums
        mx += float(wk * xk)
        my += float(wk * yk)
    for xk, yk, wk in zip(x, y, w, strict=True):
        ex, ey = float(xk) - mx, float(yk) - my
        var += float(wk) * (ex * ex + ey * ey)
    scale = 0.5 * var / TIGHT_SPREAD_M ** 2
    return n_seen if scale <= 1.0 else min(math.ceil(n_seen * scale), n_max)


def draws_reference(word: int) -> tuple[float, float, float]:
    """What a particle draws from one 64-bit word of its pair's stream: uniforms in (0, 1)
    for its choice (bits 0–15) and for a jump (bits 16–31), and a unit-variance noise for
    its speed, the centred sum of two 16-bit uniforms (bits 32–63: triangular, bounded by
    ±√6 — a near-Gaussian that costs no transcendental function)."""
    def unit(bits: int) -> float:
        return (float(bits) + 0.5) * (1.0 / 65536.0)

    a, b = unit((word >> 32) & 0xFFFF), unit((word >> 48) & 0xFFFF)
    return unit(word & 0xFFFF), unit((word >> 16) & 0xFFFF), SQRT6 * (a + b - 1.0)


def stream_words_reference(state: int, count: int) -> tuple[np.ndarray, int]:
    """`count` words of a pair's SplitMix64 stream from `state` (the reference for
    `_next_word`).

    Returns:
        ((count,) uint64 words, the stream's state after them).
    """
    mask = (1 << 64) - 1
    out = np.empty(count, dtype=np.uint64)
    for k in range(count):
        state = (state + 0x9E3779B97F4A7C15) & mask
        z = ((state ^ (state >> 30)) * 0xBF58476D1CE4E5B9) & mask
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
        out[k] = z ^ (z >> 31)
    return out, state


def _reference_weight(m: int, current: int, turn: float, back: float) -> float:
    if current == Move.STAY or m == current:
        return 1.0
    return back if m == REVERSE[current] else turn


def board_log_reference(board: PelletBoard, x: np.ndarray, y: np.ndarray, left: np.ndarray,
                        eaten: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The board's log-likelihood of the evader at each (x, y) (the reference for the
    kernels' board term), up to a constant.

    The game eats every pellet strictly within the evader's reach r after each step, so
    the evader is never within r of a pellet still on the board: a particle there gets
    log `BOARD_FLOOR`. A pellet eaten this step places it within r of the pellet, uniform
    over that disc: a Gaussian with the disc's variance r²/4 per axis stands in for it,
    log-likelihood −½ d²/(r²/4) for a particle at distance d (its NIS, d²/(r²/4)).

    Args:
        x, y: (P,) particles; left: (M,) bool, pellets on the board; eaten: (E,) indices of
            the pellets eaten this step.

    Returns:
        ((P,) log-likelihoods, (P,) NIS against the eaten pellets, 0 when none).
    """
    r2 = board.eat_radius_m ** 2
    xy = np.stack([x, y], axis=-1)
    d2_left = ((xy[:, None, :] - board.pellets_m[None, left]) ** 2).sum(-1)
    near = (d2_left < r2).any(axis=1)
    nis = ((xy[:, None, :] - board.pellets_m[None, eaten]) ** 2).sum(-1).sum(1) * (4.0 / r2)
    return np.where(near, math.log(BOARD_FLOOR), 0.0) - 0.5 * nis, nis


def weigh_pair_reference(pmap: ParticleMap, world: World, x: np.ndarray, y: np.ndarray,
                         w: np.ndarray, observer_m: np.ndarray, seen: bool, z_d: float,
                         z_b: float, board: PelletBoard | None = None,
                         left: np.ndarray | None = None, eaten: np.ndarray | None = None
                         ) -> tuple[float, float]:
    """Bayes' rule for one pair in NumPy (the reference for the update's weighing).

    Args:
        x, y, w: (P,) particles and weights; `w` is updated (normalized when any is left).
        observer_m: (2,) the observer's own position.
        seen, z_d, z_b: the measurement (range and bearing are ignored when not seen).
        board, left, eaten: for a pair about the evader that reads the board, the board's
            pellets, which are left and which were eaten this step (`board_log_reference`);
            None for the others.

    Returns:
        (smallest NIS over the particles with weight (NaN when not seen), weight left
        before normalizing).
    """
    spec = world.sensor
    own_var = spec.own_position_sigma_m ** 2
    dx, dy = x - observer_m[0], y - observer_m[1]
    d2 = dx * dx + dy * dy
    cells = pmap.cell_of(np.stack([x, y], axis=-1))
    observer_cell = int(pmap.cell_of(observer_m))
    alive = w > 0
    board_ll = np.zeros(len(x))
    located = False
    if board is not None:
        assert left is not None and eaten is not None
        board_ll, _ = board_log_reference(board, x, y, left, eaten)
        located = len(eaten) > 0
    if seen:
        d = np.sqrt(d2)
        sd = spec.range_sigma_m + spec.range_sigma_per_m * d
        var_d = sd * sd + own_var + 1e-12
        var_b = spec.bearing_sigma_rad ** 2 + (own_var + 1e-12) / np.maximum(d * d, 1e-12)
        e_d = z_d - d
        e_b = z_b - np.arctan2(dy, dx)
        e_b = np.where(e_b > np.pi, e_b - 2 * np.pi, np.where(e_b <= -np.pi, e_b + 2 * np.pi,
                                                              e_b))
        nis = e_d * e_d / var_d + e_b * e_b / var_b
        log_seen = np.where(d <= spec.max_range_m,
                            pmap.log_seen(spec.dropout_prob)[observer_cell, cells],
                            math.log(SEEN_FLOOR))
        ll = -0.5 * nis - 0.5 * np.log(var_d * var_b) + log_seen + board_ll
        best = ll[alive].max() if alive.any() else 0.0
        w[alive] *= np.exp(ll[alive] - best)
        low = float(nis[alive].min()) if alive.any() else math.inf
    else:
        in_range = d2 <= spec.max_range_m * spec.max_range_m
        vis = pmap.visibility[observer_cell, cells]
        w *= np.where(in_range, 1.0 - (1.0 - spec.dropout_prob) * vis, 1.0)
        # Scaled by the largest over the particles with weight when a pellet placed the
        # evader (no underflow; that pair's lost-evidence count restarts anyway).
        best = board_ll[alive].max() if located and alive.any() else 0.0
        w *= np.exp(board_ll - best)
        low = math.nan
    total = 0.0
    for v in w:  # in particle order, as the kernel sums
        total += float(v)
    if total >= TINY_TOTAL:
        w *= 1.0 / total
    elif total > 0:
        w /= total
    return low, total


def resample_pair_reference(x: np.ndarray, y: np.ndarray, move: np.ndarray, cell: np.ndarray,
                            speed: np.ndarray, w: np.ndarray, u: float, n_out: int | None = None
                            ) -> tuple[np.ndarray, ...] | None:
    """Systematic resampling of one pair's n active particles to `n_out` (default n): always
    when the count changes, else only when the effective sample size is below
    `RESAMPLE_ESS`·n (the reference for the kernel). When it grows, each copy of a particle
    after its first gets cell −1, so that it re-decides its move in its cell at the next
    prediction (`predict_pair_reference`): copies of a few particles part at once instead of
    at the next cell, the choice the target may have made out of sight.

    Args:
        x, y, move, cell, speed, w: (n,) the active particles and their weights.
        u: the uniform in (0, 1) of the systematic comb.

    Returns:
        (x, y, move, cell, speed, w), each (n_out,), or None when the pair keeps its
        particles.
    """
    p = len(w)
    n_out = p if n_out is None else n_out
    if n_out == p and (w * w).sum() * RESAMPLE_ESS * p <= 1.0:
        return None
    cdf = np.cumsum(w)
    positions = (u + np.arange(n_out)) / n_out
    idx = np.minimum(np.searchsorted(cdf, positions, side="right"), p - 1)
    out = [a[idx] for a in (x, y, move, cell, speed)]
    if n_out > p:  # growing: every copy after the first of a particle re-decides its move
        out[3][1:][idx[1:] == idx[:-1]] = -1
    return (*out, np.full(n_out, 1.0 / n_out))


def restart_pair_reference(pmap: ParticleMap, world: World, mode: int, raw: np.ndarray,
                           observer_m: np.ndarray, z_d: float, z_b: float,
                           starts_m: np.ndarray, top_speed_mps: float,
                           respawn_m: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """One pair's particles drawn afresh, one at a time (the reference for the restarts).

    Args:
        mode: `FROM_MEASUREMENT` (around the measurement z_d, z_b seen from `observer_m`),
            `FROM_FREE_CELLS` (a free-cell centre; with probability `RESPAWN_SHARE` instead
            `respawn_m`, at rest, when given: where a pursuer respawns), `FROM_STARTS` (one
            of `starts_m`, at rest), `FROM_RESPAWN` (at `respawn_m`, the target's own start,
            at rest) or `FROM_PELLET` (around the pellet at `observer_m` with the σ = r/2 of
            `board_log_reference`).
        raw: (P, 3) uint64 words (the pair's stream, in order): move and first noise, speed
            and second noise, pick.

    Returns:
        (x, y, move, cell, speed, w), each (P,). Each particle is moved inside the square
        of its nearest free cell and makes a uniformly drawn legal move.
    """
    spec = world.sensor
    p = raw.shape[0]
    out = [np.empty(p), np.empty(p), np.zeros(p, np.int64), np.zeros(p, np.int64),
           np.empty(p), np.full(p, 1.0 / p)]
    half = 0.5 * pmap.cell_m - 1e-6
    for k in range(p):
        u_move, u_respawn, z0 = draws_reference(int(raw[k, 0]))
        u_speed, _, z1 = draws_reference(int(raw[k, 1]))
        u_pick = (float((int(raw[k, 2]) >> 16) & 0xFFFFFFFFFFFF) + 0.5) * (1.0 / 2.0 ** 48)
        v = u_speed * top_speed_mps
        if mode == FROM_MEASUREMENT:
            r = max(z_d + (spec.range_sigma_m + spec.range_sigma_per_m * abs(z_d)) * z0, 0.0)
            th = z_b + spec.bearing_sigma_rad * z1
            x, y = observer_m[0] + r * math.cos(th), observer_m[1] + r * math.sin(th)
        elif mode == FROM_FREE_CELLS and respawn_m is not None and u_respawn < RESPAWN_SHARE:
            x, y = respawn_m
            v = 0.0
        elif mode == FROM_FREE_CELLS:
            x, y = pmap.centres_m[min(int(u_pick * pmap.n_free), pmap.n_free - 1)]
        elif mode == FROM_RESPAWN:
            assert respawn_m is not None
            x, y = respawn_m
            v = 0.0
        elif mode == FROM_PELLET:
            sigma = 0.5 * world.robots[world.evader_index].radius_m
            x, y = observer_m[0] + sigma * z0, observer_m[1] + sigma * z1
        else:
            x, y = starts_m[min(int(u_pick * len(starts_m)), len(starts_m) - 1)]
            v = 0.0
        c = int(pmap.cell_of(np.array([x, y])))
        cx, cy = pmap.centres_m[c]
        x, y = min(max(x, cx - half), cx + half), min(max(y, cy - half), cy + half)
        legal = [m for m in (1, 2, 3, 4) if pmap.neighbours[c, m] >= 0]
        move = legal[min(int(u_move * len(legal)), len(legal) - 1)] if legal else 0
        for a, value in zip(out[:5], (x, y, move, c, v), strict=True):
            a[k] = value
    return tuple(out)


# -- the estimator ----------------------------------------------------------------------


def lane_model(world: World) -> LaneModel:
    """The world's `[estimation]` motion model of the particle filter."""
    est = world.params["estimation"]
    return LaneModel(est["particle_speed_tau_s"], est["particle_speed_sigma_mps2"],
                     est["particle_turn_weight"], est["particle_reverse_weight"],
                     est["particle_jump_prob"])


class ParticleEstimator:
    """Particle filter on the lanes for every (observer, target) pair (module docstring).

    Args:
        world: the world (arena, sensor model, `[estimation]` particle settings).
        rng: the estimator's generator (the only source of its randomness: each `reset`
            seeds the pairs' streams from it).
        n_particles: particles per pair, default the world's ``particle_count``.
        model: the motion model, default the world's (`lane_model`).

    Attributes:
        x, y, move, cell, speed, w: (T, P) particle states and weights of the T pairs
            (observer `obs[t]`, target `tgt[t]`); only the first `active[t]` of row t are
            particles (the others have weight 0).
        active: (T,) each pair's active particle count (``particle_count_seen`` or P).
        n_seen: the count of a measured pair (``particle_count_seen``, at most P).
        stream: (T,) uint64 state of each pair's SplitMix64 stream (`stream_words_reference`).
        restarts: (T,) how each pair restarted in the last update (`FROM_MEASUREMENT`,
            `FROM_FREE_CELLS`, or -1).
    """

    name = "particle"

    def __init__(self, world: World, rng: np.random.Generator, n_particles: int | None = None,
                 model: LaneModel | None = None) -> None:
        self.world = world
        self.rng = rng
        est = world.params["estimation"]
        self.n_particles = est["particle_count"] if n_particles is None else n_particles
        self.n_seen = min(est["particle_count_seen"], self.n_particles)
        self.model = lane_model(world) if model is None else model
        self.prior = est["particle_prior"]
        self.gate_nis = est["particle_gate_nis"]
        self.reads_board = bool(est["particle_board"])
        self.map = particle_map(world.arena)
        n = world.n_robots
        self.n = n
        self.obs, self.tgt = (a.ravel() for a in np.nonzero(~np.eye(n, dtype=bool)))
        self.top_speed_mps = np.array([world.robots[j].max_speed_mps for j in self.tgt])
        shape = (len(self.obs), self.n_particles)
        self.x = np.zeros(shape)
        self.y = np.zeros(shape)
        self.move = np.zeros(shape, dtype=np.int64)
        self.cell = np.full(shape, -1, dtype=np.int64)
        self.speed = np.zeros(shape)
        self.w = np.full(shape, 1.0 / self.n_particles)
        self.active = np.full(len(self.obs), self.n_particles, dtype=np.int64)
        self.stream = np.zeros(len(self.obs), dtype=np.uint64)
        self.restarts = np.full(len(self.obs), -1, dtype=np.int64)
        self._own: OwnState | None = None
        self._beliefs: Beliefs | None = None
        self._starts, self._n_starts = self._start_positions()
        # Where each pair's target respawns when eaten (its own start; NaN: an evader, which
        # the game does not respawn).
        self._respawn = np.array([r.start_m if r.role == "pursuer" else (np.nan, np.nan)
                                  for r in (world.robots[j] for j in self.tgt)], dtype=float)
        self._pellets = PelletBoard.of(world)
        self._eats = ((self.tgt == world.evader_index) & self.reads_board
                      & (len(self._pellets.pellets_m) > 0))
        self._left = np.ones(len(self._pellets.pellets_m), dtype=bool)
        self._no_pairs = np.zeros(len(self.obs), dtype=bool)
        self._no_robots = np.zeros(n, dtype=bool)
        self._none_eaten = np.empty(0, dtype=np.int64)
        self._min_nis = np.full(len(self.obs), np.nan)
        self._total = np.zeros(len(self.obs))
        self._miss_log = np.zeros(len(self.obs))
        self._motion: tuple[float, np.ndarray] | None = None
        spec = world.sensor
        consts = np.empty(16)
        consts[[_OWN_VAR, _SIGMA0, _SIGMA_PER_M, _SIGMA_B, _DROPOUT, _MAX_RANGE]] = (
            spec.own_position_sigma_m ** 2, spec.range_sigma_m, spec.range_sigma_per_m,
            spec.bearing_sigma_rad, spec.dropout_prob, spec.max_range_m)
        consts[[_LOG_FLOOR, _GATE_NIS, _LOG_LOST, _RESAMPLE, _KERNEL_FLOOR]] = (
            math.log(SEEN_FLOOR), self.gate_nis, math.log(LOST_EVIDENCE), RESAMPLE_ESS,
            PARTICLE_KERNEL_FLOOR_M ** 2)
        consts[_RESPAWN_SHARE] = RESPAWN_SHARE
        consts[_TIGHT] = TIGHT_SPREAD_M ** 2
        # An eaten pellet places the evader within its reach r: uniform over that disc,
        # whose variance per axis r²/4 the Gaussian of `board_log_reference` takes.
        reach = self._pellets.eat_radius_m
        consts[[_EAT_R2, _EAT_INV_VAR, _LOG_BOARD_FLOOR]] = (
            reach * reach, 4.0 / max(reach * reach, 1e-12), math.log(BOARD_FLOOR))
        self._consts = consts
        self._log_seen = self.map.log_seen(spec.dropout_prob)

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

    def _motion_params(self, dt_s: float) -> np.ndarray:
        """(dt, φ, σ·dt, w_turn, w_reverse, p_jump, lane gain) for `_predict_kernel`."""
        if self._motion is None or self._motion[0] != dt_s:
            m = self.model
            self._motion = (dt_s, np.array([dt_s, m.speed_decay(dt_s), m.speed_sigma_mps2 * dt_s,
                                            m.turn_weight, m.reverse_weight, m.jump_prob,
                                            LANE_GAIN]))
        return self._motion[1]

    def predict(self, own: OwnState, dt_s: float) -> None:
        self._own = own
        self._beliefs = None
        pm = self.map
        _predict_kernel(self.active, self.x, self.y, self.move, self.cell, self.speed,
                        self.top_speed_mps, self.stream, self._motion_params(dt_s), pm.free_flat,
                        pm.nearest_flat, pm.neighbours, pm.centres_m, pm.cell_m, pm.nx, pm.ny,
                        MOVE_DIRECTIONS, REVERSE, self._respawn)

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

    def update(self, own: OwnState, measurements: Measurements) -> None:
        self._own = own
        pm = self.map
        n, p = self.n, self.n_particles
        eats, left, eaten, respawned = self._board_now(measurements)
        pb = self._pellets
        mean, vel, cov = np.empty((n, n, 2)), np.empty((n, n, 2)), np.empty((n, n, 2, 2))
        point, parts, weights = np.empty((n, n, 2)), np.empty((n, n, p, 2)), np.empty((n, n, p))
        _update_kernel(self.active, self.n_seen, self.x, self.y, self.move, self.cell,
                       self.speed, self.w, self.stream, self._miss_log, self._min_nis,
                       self._total, self.restarts, self.obs,
                       self.tgt, self.top_speed_mps, self._starts, self._n_starts,
                       self._respawn, own.position_m, own.velocity_mps,
                       measurements.status, measurements.range_m, measurements.bearing_rad,
                       self._consts, pm.visibility, self._log_seen, pm.nearest_flat,
                       pm.neighbours, pm.centres_m, MOVE_DIRECTIONS, pm.cell_m, pm.nx, pm.ny,
                       eats, pb.pellets_m, left, pb.cell_start, pb.cell_list, eaten, respawned,
                       mean, vel, cov, point, parts, weights)
        self._left = left
        self._beliefs = Beliefs(mean, vel, cov, cell_m=pm.cell_m, particles_m=parts,
                                particle_weights=weights, points_m=point)

    def beliefs(self) -> Beliefs:
        """The beliefs as of the last `update` (computed now after a `reset` or `predict`,
        or after the particle arrays were changed by hand without one)."""
        if self._beliefs is not None:
            return self._beliefs
        own = self._own
        assert own is not None, "reset() first"
        pm = self.map
        n, p = self.n, self.n_particles
        mean, vel, cov = np.empty((n, n, 2)), np.empty((n, n, 2)), np.empty((n, n, 2, 2))
        point, parts, weights = np.empty((n, n, 2)), np.empty((n, n, p, 2)), np.empty((n, n, p))
        _summarize_kernel(self.obs, self.tgt, self.active, self.x, self.y, self.w, self.move,
                          self.speed, MOVE_DIRECTIONS, PARTICLE_KERNEL_FLOOR_M ** 2, pm.cell_m,
                          pm.nx, pm.ny, np.ascontiguousarray(own.position_m, dtype=np.float64),
                          np.ascontiguousarray(own.velocity_mps, dtype=np.float64), mean, vel, cov,
                          point, parts, weights)
        return Beliefs(mean, vel, cov, cell_m=pm.cell_m, particles_m=parts,
                       particle_weights=weights, points_m=point)

    # -- the stages on their own (resets; tests hold each to its reference) ------------

    def _weigh(self, pairs: np.ndarray, own: OwnState, measurements: Measurements
               ) -> np.ndarray:
        """Bayes' rule on `pairs` (with the board, as `update` reads it). Leaves the
        smallest NIS and the weight left before normalizing in `_min_nis` and `_total`;
        returns the (T,) restart modes (-1: none)."""
        pm = self.map
        pb = self._pellets
        eats, left, eaten, _ = self._board_now(measurements)
        restart = np.full(len(self.obs), -1, dtype=np.int64)
        _weigh_kernel(pairs.astype(np.int64), self.active, self.x, self.y, self.w,
                      np.ascontiguousarray(own.position_m, dtype=np.float64), self.obs,
                      self.tgt, measurements.status, measurements.range_m,
                      measurements.bearing_rad, self._consts, pm.visibility, self._log_seen,
                      pm.nearest_flat, pm.cell_m, pm.nx, pm.ny, self._min_nis, self._total,
                      self._miss_log, restart, eats, pb.pellets_m, left, pb.cell_start,
                      pb.cell_list, eaten)
        return restart

    def _restart(self, pairs: np.ndarray, modes: np.ndarray, own: OwnState,
                 measurements: Measurements | None, lost: bool = True) -> None:
        """Draw the particles of `pairs` afresh (three words per particle): `n_seen` from a
        measurement, a respawn or an eaten pellet (the first the measurements' board says
        was eaten), all P otherwise (`target_counts`). `lost`: a `FROM_FREE_CELLS` restart
        is of a lost target (a pursuer's share at its respawn point, as in `update`), not the
        ``free`` prior."""
        pm = self.map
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
        _restart_kernel(pairs.astype(np.int64), modes.astype(np.int64),
                        counts.astype(np.int64), self.stream, obs_xy, z_d, z_b, self._consts,
                        self._starts, self._n_starts, respawn, pm.centres_m,
                        pm.nearest_flat, pm.neighbours, pm.cell_m, pm.nx, pm.ny,
                        self.top_speed_mps, self.active, self.x, self.y, self.move, self.cell,
                        self.speed, self.w)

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


__all__ = [
    "BOARD_FLOOR",
    "FROM_FREE_CELLS",
    "FROM_MEASUREMENT",
    "FROM_PELLET",
    "FROM_RESPAWN",
    "FROM_STARTS",
    "LOST_EVIDENCE",
    "RESAMPLE_ESS",
    "RESPAWN_SHARE",
    "REVERSE",
    "SEEN_FLOOR",
    "TIGHT_SPREAD_M",
    "TINY_TOTAL",
    "LaneModel",
    "ParticleEstimator",
    "ParticleMap",
    "PelletBoard",
    "board_log_reference",
    "draws_reference",
    "lane_model",
    "particle_map",
    "predict_pair_reference",
    "resample_pair_reference",
    "restart_pair_reference",
    "seen_count_reference",
    "stream_words_reference",
    "weigh_pair_reference",
]
