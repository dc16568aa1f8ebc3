"""The particle filter's compiled kernels and the structures they take.

A step of `estimator.ParticleEstimator` is two calls into this module: `predict` (every
pair's particles moved one step) and `update` (respawns, weighing, restarts, resampling
and the beliefs' summaries in one pass, so the loop pays one call, not five). `weigh`,
`restart`, `resample` and `summarize` run the same per-pair stages on their own (resets,
and the tests that hold each stage to its plain version in `reference`).

*The structures.* A kernel takes a handful of `typing.NamedTuple` structures instead of
dozens of positional arguments: `Particles` (the state, changed in place), `Pairs` (who
observes whom, and each target's starts), `MapTables` (the arena), `Motion` and
`FilterConstants` (the model's parameters), `PelletTables`, `Sensing` (this step's
input), `Evidence` (what the weighing keeps per pair) and `BeliefArrays` (the output).
Inside the kernels they are named tuples, so a stage reads ``c.gate_nis``, not
``consts[_GATE_NIS]``. They cross from Python *as plain tuples* (``tuple(structure)``),
and the kernels name them again on entry (``Particles(*particles)``): numba types a plain
tuple of arrays in its C dispatcher, but a named tuple in Python, which cost ≈ 3 µs more
a call for 26 fields (a plain tuple: ≈ 0.3 µs more than positional arguments; measured on
a kernel of this shape). A new parameter of the model is one field of `Motion` or
`FilterConstants` and its value in that structure's `of`, where the fields are listed.

*Constants read as globals* (`TINY_TOTAL`, `SQRT6`, the restart modes `FROM_*`, the
stream's increment) live in this module on purpose: numba freezes a global into the
machine code it caches and keys that cache by this file alone, so a global from another
module could change without the cached kernels seeing it. The model's constants
(`model.RESAMPLE_ESS`, …) reach the kernels through the structures.

In the per-particle loops an index that cannot be negative (a cell, a move, a source
particle) is cast to `np.uint64`: numba then skips the wraparound of negative indices it
adds to every signed index (measured on `classic`: predict 36 -> 33 µs, update 57 -> 53
µs per step). The values read are the same.

The prediction compiles with numba's "numpy" error model: its divisions are by the cell
size, by 1 − ``respawn_share`` and by |(±1, lane correction)| ≥ 1, never by zero, so the
"python" model's zero checks (and their exception paths) only cost time (33 -> 31 µs).
The update's stages compile so too: they divide by the cell size, by particle counts
inside loops over those particles (so ≥ 1), by variances ≥ 1e-12, by the weight total
only when it is > 0 (`TINY_TOTAL`), by a mode cell's mass only when it is > 0, by Σw² of
normalized weights (≥ 1/P²) and by constants (update 31.9 -> 30.7 µs per step).

The per-pair stages that run for every pair at every step (`_predict_pair`,
`_weigh_pair`, `_resample_pair`, `_summarize_pair`) are inlined into their callers
(numba's inline="always"): a call with a dozen or more array arguments costs much of the
work of a pair's few dozen particles (predict 16.2 -> 15.0, update 29.6 -> 27.7 µs per
step), for about 1 s more to compile `update` once (it is cached).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from robopursuit.compiling import njit
from robopursuit.estimation.belief import PARTICLE_KERNEL_FLOOR_M
from robopursuit.estimation.particle.model import (
    BOARD_FLOOR,
    LOST_EVIDENCE,
    RESAMPLE_ESS,
    RESPAWN_SHARE,
    REVERSE,
    SEEN_FLOOR,
    TIGHT_SPREAD_M,
    LaneModel,
    ParticleMap,
    PelletBoard,
)
from robopursuit.navigation import LANE_GAIN, MOVE_DIRECTIONS
from robopursuit.world import World

#: Normalizing multiplies by 1/Σw when Σw is at least this, else divides by Σw. A measured
#: pair's weights are scaled by their best likelihood, so Σw can be as small as the prior
#: weight of the particle that explains the measurement best: one of weight 1e-311 did (a
#: retreating pursuer at the edge of its cloud, in sight), 1/Σw overflowed to inf, and the
#: weights became NaN.
TINY_TOTAL = 1e-300
#: √6: scales the centred sum of two uniforms (variance 1/6) to unit variance.
SQRT6 = math.sqrt(6.0)
#: How a pair restarts (`_restart_pair`): around a measurement, over the free cells, on the
#: role's starts (the ``starts`` prior), at the target's own start (a respawn the board
#: announced), around a pellet the evader ate.
FROM_MEASUREMENT, FROM_FREE_CELLS, FROM_STARTS, FROM_RESPAWN, FROM_PELLET = 0, 1, 2, 3, 4
#: SplitMix64's increment (the golden ratio in 64 bits).
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


# -- the structures -------------------------------------------------------------------------


class Particles(NamedTuple):
    """Every pair's particles (T pairs, P slots each), changed in place by the kernels.

    Attributes:
        x, y: (T, P) positions, m.
        move: (T, P) int64, the `Move` each particle makes.
        cell: (T, P) int64, the free cell in which it chose that move (−1: it re-decides
            at the next prediction).
        speed: (T, P) speeds, m/s.
        w: (T, P) weights; 0 from slot `active[t]` on.
        active: (T,) int64, how many of row t's slots are particles.
        stream: (T,) uint64, the state of each pair's SplitMix64 stream.
    """

    x: np.ndarray
    y: np.ndarray
    move: np.ndarray
    cell: np.ndarray
    speed: np.ndarray
    w: np.ndarray
    active: np.ndarray
    stream: np.ndarray


class Pairs(NamedTuple):
    """The (observer, target) pairs and what a restart reads of each target.

    Attributes:
        obs, tgt: (T,) int64 robot indices of pair t.
        top_speed_mps: (T,) the target's top speed.
        starts_m: (T, S, 2) the start positions of the target's role (padded).
        n_starts: (T,) int64, how many of `starts_m[t]` are starts.
        respawn_m: (T, 2) where the target respawns when eaten (a pursuer's own start),
            NaN for the evader (or for a restart that is the ``free`` prior).
    """

    obs: np.ndarray
    tgt: np.ndarray
    top_speed_mps: np.ndarray
    starts_m: np.ndarray
    n_starts: np.ndarray
    respawn_m: np.ndarray


class MapTables(NamedTuple):
    """The arena as the kernels look it up (`model.ParticleMap`'s arrays).

    Attributes:
        free_flat: (ny·nx,) free-cell index of each grid cell, −1 where blocked.
        nearest_flat: (ny·nx,) the nearest free cell of each grid cell.
        neighbours: (F, 5) free cell reached by each `Move`, −1 where blocked.
        centres_m: (F, 2) free-cell centres.
        visibility: (F, F) cell-to-cell line of sight.
        log_seen: (F, F) log P(seen | target cell, observer cell) within range
            (`model.ParticleMap.log_seen`).
        directions: (5, 2) unit direction of each `Move` (`navigation.MOVE_DIRECTIONS`).
        reverse: (5,) the move that turns each back (`model.REVERSE`).
        cell_m, nx, ny: the grid.
    """

    free_flat: np.ndarray
    nearest_flat: np.ndarray
    neighbours: np.ndarray
    centres_m: np.ndarray
    visibility: np.ndarray
    log_seen: np.ndarray
    directions: np.ndarray
    reverse: np.ndarray
    cell_m: float
    nx: int
    ny: int

    @classmethod
    def of(cls, pmap: ParticleMap, dropout_prob: float) -> MapTables:
        """The tables of an arena's `ParticleMap` for a sensor's dropout probability."""
        return cls(pmap.free_flat, pmap.nearest_flat, pmap.neighbours, pmap.centres_m,
                   pmap.visibility, pmap.log_seen(dropout_prob), MOVE_DIRECTIONS, REVERSE,
                   pmap.cell_m, pmap.nx, pmap.ny)


class Motion(NamedTuple):
    """The prediction's parameters for one step length (`model.LaneModel`).

    A new motion parameter is a field here and its value in `of` (and, read from the
    world, a field of `model.LaneModel`); `_predict_pair` reads it as ``motion.name``.

    Attributes:
        dt_s: the step, s.
        decay: φ = exp(−dt/τ), the share of the speed deficit kept over the step.
        speed_step: σ·dt, the speed noise's scale over the step, m/s.
        turn_weight, reverse_weight: the choice weights of a turn and of turning back.
        jump_prob: chance per step that a particle jumps to a free cell.
        lane_gain: the robots' lane-keeping gain (`navigation.LANE_GAIN`).
        respawn_share: share of a pursuer's jumps that land at its own start
            (`model.RESPAWN_SHARE`).
    """

    dt_s: float
    decay: float
    speed_step: float
    turn_weight: float
    reverse_weight: float
    jump_prob: float
    lane_gain: float
    respawn_share: float

    @classmethod
    def of(cls, model: LaneModel, dt_s: float) -> Motion:
        """The parameters of `model` over a step of `dt_s`."""
        # float(): a field given as an integer would otherwise compile another signature
        return cls(float(dt_s), float(model.speed_decay(dt_s)),
                   float(model.speed_sigma_mps2 * dt_s), float(model.turn_weight),
                   float(model.reverse_weight), float(model.jump_prob), float(LANE_GAIN),
                   float(RESPAWN_SHARE))


class FilterConstants(NamedTuple):
    """The update's parameters: the sensor model, the filter's settings and the model's
    constants, in the units the kernels use them.

    A new parameter is a field here and its value in `of`; the kernels read it as
    ``c.name`` (`_weigh_pair`, `_restart_pair`, `update`).

    Attributes:
        own_var: σ² of the observer's own position, m².
        sigma0, sigma_per_m: the range noise σ_d(d) = sigma0 + sigma_per_m·d, m and m/m.
        sigma_b: the bearing noise, rad.
        dropout: the sensor's dropout probability.
        max_range: the sensor's range, m (inf: none).
        log_seen_floor: log `model.SEEN_FLOOR`, the seen term out of range.
        gate_nis: restart from a measurement when no particle is within this NIS
            (``particle_gate_nis``).
        log_lost: log `model.LOST_EVIDENCE`.
        resample_ess: `model.RESAMPLE_ESS`.
        kernel_floor: the beliefs' smallest kernel variance
            (`belief.PARTICLE_KERNEL_FLOOR_M`²), m².
        respawn_share: `model.RESPAWN_SHARE`.
        tight_m2: `model.TIGHT_SPREAD_M`², m².
        eat_r2: the evader's reach squared, m².
        eat_inv_var: 1 / (r²/4): the inverse variance per axis of a uniform disc of the
            reach, with which an eaten pellet places the evader, 1/m².
        log_board_floor: log `model.BOARD_FLOOR`.
        n_seen: the particle count of a measured pair (``particle_count_seen``).
    """

    own_var: float
    sigma0: float
    sigma_per_m: float
    sigma_b: float
    dropout: float
    max_range: float
    log_seen_floor: float
    gate_nis: float
    log_lost: float
    resample_ess: float
    kernel_floor: float
    respawn_share: float
    tight_m2: float
    eat_r2: float
    eat_inv_var: float
    log_board_floor: float
    n_seen: int

    @classmethod
    def of(cls, world: World, gate_nis: float, reach_m: float, n_seen: int
           ) -> FilterConstants:
        """The constants of `world`'s sensor, a gate, the evader's reach and a count."""
        spec = world.sensor
        values = dict(
            own_var=spec.own_position_sigma_m ** 2, sigma0=spec.range_sigma_m,
            sigma_per_m=spec.range_sigma_per_m, sigma_b=spec.bearing_sigma_rad,
            dropout=spec.dropout_prob, max_range=spec.max_range_m,
            log_seen_floor=math.log(SEEN_FLOOR), gate_nis=gate_nis,
            log_lost=math.log(LOST_EVIDENCE), resample_ess=RESAMPLE_ESS,
            kernel_floor=PARTICLE_KERNEL_FLOOR_M ** 2, respawn_share=RESPAWN_SHARE,
            tight_m2=TIGHT_SPREAD_M ** 2, eat_r2=reach_m * reach_m,
            eat_inv_var=4.0 / max(reach_m * reach_m, 1e-12),
            log_board_floor=math.log(BOARD_FLOOR))
        # float(): a value given as an integer would otherwise compile another signature
        return cls(**{k: float(v) for k, v in values.items()}, n_seen=int(n_seen))


class PelletTables(NamedTuple):
    """The pellets as the board's likelihood looks them up (`model.PelletBoard`).

    Attributes:
        pellets_m: (M, 2) the pellets, then the power pellets.
        cell_start, cell_list: per grid cell c, ``cell_list[cell_start[c]:cell_start[c +
            1]]`` are the pellets whose reach overlaps the cell.
    """

    pellets_m: np.ndarray
    cell_start: np.ndarray
    cell_list: np.ndarray

    @classmethod
    def of(cls, board: PelletBoard) -> PelletTables:
        """The tables of a `PelletBoard`."""
        return cls(board.pellets_m, board.cell_start, board.cell_list)


class Sensing(NamedTuple):
    """What an update reads of this step (N robots, T pairs).

    Attributes:
        own_xy, own_v: (N, 2) each robot's own position (m) and velocity (m/s).
        status, range_m, bearing_rad: (N, N) the measurements (`sensors.Measurements`;
            status 0: measured).
        eats: (T,) bool, the pairs whose target is the evader and which read the board.
        left: (M,) bool, the pellets on the board.
        eaten: (E,) int64, the pellets eaten since the last update.
        respawned: (N,) bool, the robots the board says respawned.
    """

    own_xy: np.ndarray
    own_v: np.ndarray
    status: np.ndarray
    range_m: np.ndarray
    bearing_rad: np.ndarray
    eats: np.ndarray
    left: np.ndarray
    eaten: np.ndarray
    respawned: np.ndarray


class Evidence(NamedTuple):
    """What the weighing keeps per pair, (T,) each.

    Attributes:
        miss_log: log probability the belief gave the misses since the last sighting.
        min_nis: the smallest NIS over the particles with weight (NaN: not measured).
        total: the weight left before normalizing.
        restart: int64, how the pair restarted in the weighing (`FROM_*`, or −1).
    """

    miss_log: np.ndarray
    min_nis: np.ndarray
    total: np.ndarray
    restart: np.ndarray


class BeliefArrays(NamedTuple):
    """The (N, N, ...) arrays of a `belief.Beliefs` (P particles), filled by the kernels.

    Attributes:
        mean, vel, point: (N, N, 2) mean (m), velocity (m/s) and the point behaviors steer
            by (m).
        cov: (N, N, 2, 2) covariance, m².
        parts: (N, N, P, 2) the particles, m; weights: (N, N, P) their weights.
    """

    mean: np.ndarray
    vel: np.ndarray
    cov: np.ndarray
    point: np.ndarray
    parts: np.ndarray
    weights: np.ndarray

    @classmethod
    def empty(cls, n: int, p: int) -> BeliefArrays:
        """Unfilled arrays for `n` robots and `p` particles."""
        return cls(np.empty((n, n, 2)), np.empty((n, n, 2)), np.empty((n, n, 2, 2)),
                   np.empty((n, n, 2)), np.empty((n, n, p, 2)), np.empty((n, n, p)))


# -- the grid, the moves, the streams ---------------------------------------------------------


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


@njit(cache=True)
def _wrap(angle: float) -> float:
    """An angle in (−2π, 2π) wrapped to (−π, π]."""
    if angle > math.pi:
        return angle - 2.0 * math.pi
    if angle <= -math.pi:
        return angle + 2.0 * math.pi
    return angle


# -- predict ----------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", inline="always")
def _predict_pair(t, p, pairs, m, motion):  # pragma: no cover - compiled
    """Move pair `t`'s active particles one step (see `predict_pair_reference`): one word
    each. `p`: `Particles`, `pairs`: `Pairs`, `m`: `MapTables`, `motion`: `Motion`."""
    px, py, move, cell, speed, stream = p.x, p.y, p.move, p.cell, p.speed, p.stream
    free_flat, nearest_flat, neighbours, centres = m.free_flat, m.nearest_flat, \
        m.neighbours, m.centres_m
    cell_m, nx, ny = m.cell_m, m.nx, m.ny
    dt, decay, speed_step = motion.dt_s, motion.decay, motion.speed_step
    turn_w, reverse_w, jump_prob = motion.turn_weight, motion.reverse_weight, motion.jump_prob
    respawn_share = motion.respawn_share
    top = pairs.top_speed_mps[t]
    respawn_x = pairs.respawn_m[t, 0]
    respawn_y = pairs.respawn_m[t, 1]
    inv_cell = 1.0 / cell_m
    n_free = centres.shape[0]
    state = stream[t]  # kept in a register: the words of `_next_word`, in order
    for k in range(p.active[t]):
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
        mv = move[t, k]
        # Re-decided on entering a new cell or standing (a third of the particles, at
        # random): a select and stores of the same values where nothing changes, not a
        # branch around them (measured: 2 µs of 40 per step on `classic`).
        redecide = (c != cell[t, k]) | (mv == 0)
        uc = np.uint64(c)
        mv = _choose_move(neighbours[uc, 1] >= 0, neighbours[uc, 2] >= 0,
                          neighbours[uc, 3] >= 0, neighbours[uc, 4] >= 0, mv,
                          m.reverse[np.uint64(mv)], u, turn_w, reverse_w) if redecide else mv
        move[t, k] = mv
        cell[t, k] = c
        v = min(max(top - decay * (top - speed[t, k]) + speed_step * z, 0.0), top)
        speed[t, k] = v
        vx, vy = _lane_velocity(mv, x, y, v, cell_m, inv_cell, motion.lane_gain, m.directions)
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
def predict(particles, pairs, tables, motion):  # pragma: no cover - compiled
    """`_predict_pair` for every pair: `particles` (`Particles`, moved in place), `pairs`
    (`Pairs`), `tables` (`MapTables`) and `motion` (`Motion`), as plain tuples."""
    p = Particles(*particles)
    pr = Pairs(*pairs)
    m = MapTables(*tables)
    mo = Motion(*motion)
    for t in range(p.x.shape[0]):
        _predict_pair(t, p, pr, m, mo)


# -- weigh ------------------------------------------------------------------------------------


@njit(cache=True)
def _board_pass(t, p_n, px, py, w, board, left, eaten, c, inv_cell, nx, ny,
                out):  # pragma: no cover - compiled
    """The board's log-likelihood of the evader at each of pair `t`'s `p_n` particles into
    `out` (see `board_log_reference`); returns the smallest position NIS Σ d²/σ² against
    the pellets `eaten` this step over the particles with weight (inf when none was).
    `board`: `PelletTables`, `c`: `FilterConstants`. One pass per pair: a helper called
    per particle with these arrays would pay numba's reference counting on each of them at
    every call."""
    pellets, cell_start, cell_list = board.pellets_m, board.cell_start, board.cell_list
    r2 = c.eat_r2
    inv_var = c.eat_inv_var
    floor = c.log_board_floor
    lowest = np.inf
    for k in range(p_n):
        x = px[t, k]
        y = py[t, k]
        g = _grid_index(x, y, inv_cell, nx, ny)
        near = 0.0
        for q in range(cell_start[np.uint64(g)], cell_start[np.uint64(g + 1)]):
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
def _weigh_pair(t, p, ox, oy, seen, zd, zb, eats, m, c, pellets, left, eaten, ev,  # noqa: C901
                ll, board):  # pragma: no cover - compiled
    """Bayes' rule on pair `t`'s active particles (see `weigh_pair_reference`): the
    measurement and, when the pair's target `eats` (the evader, with the board read), the
    board; weights normalized where any is left; the smallest NIS, the weight before
    normalizing and the log probability of the misses since the last sighting
    (`ev.miss_log`, updated) are kept in `ev` (`Evidence`). `p`: `Particles`, `m`:
    `MapTables`, `c`: `FilterConstants`, `pellets`: `PelletTables`; `ll` and `board` are
    (P,) scratch. Returns how the pair must restart (`FROM_MEASUREMENT`, `FROM_PELLET`,
    `FROM_FREE_CELLS`, or -1: it need not)."""
    # Complexity 26 (ruff C901) is Bayes' rule's own cases: measured or missed, with or
    # without the board, the normalizing guard, three restart decisions. Split into three
    # inlined functions (measurement, miss, restart mode) it ran as fast, but `update`
    # compiled 1.2 s slower (10.2 against 9.0 s CPU) and `weigh` 0.4 s. When C901 enters
    # the ruff config, its noqa goes on the line of the name (until then RUF100 rejects it).
    p_n = p.active[t]
    px, py, w = p.x, p.y, p.w
    nearest_flat, cell_m, nx, ny = m.nearest_flat, m.cell_m, m.nx, m.ny
    min_nis, total, miss_log = ev.min_nis, ev.total, ev.miss_log
    inv_cell = 1.0 / cell_m
    own_var = c.own_var
    max_range = c.max_range
    oc = _cell_at(ox, oy, nearest_flat, inv_cell, nx, ny)
    s = 0.0
    located = eats and eaten.shape[0] > 0  # a pellet eaten this step places the evader
    lowest_eat = np.inf
    if eats:
        lowest_eat = _board_pass(t, p_n, px, py, w, pellets, left, eaten, c, inv_cell, nx,
                                 ny, board)
    if seen:
        sigma0 = c.sigma0
        sigma_per_m = c.sigma_per_m
        var_b0 = c.sigma_b * c.sigma_b
        log_seen = m.log_seen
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
                g = _cell_at(px[t, k], py[t, k], nearest_flat, inv_cell, nx, ny)
                seen_term = log_seen[np.uint64(oc), np.uint64(g)]
            else:
                seen_term = c.log_seen_floor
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
        keep = 1.0 - c.dropout
        visibility = m.visibility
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
                g = _cell_at(px[t, k], py[t, k], nearest_flat, inv_cell, nx, ny)
                w[t, k] *= 1.0 - keep * visibility[np.uint64(oc), np.uint64(g)]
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
        if min_nis[t] > c.gate_nis or not s > 0.0:
            return FROM_MEASUREMENT
        return -1
    if located:  # as a measurement: no particle near the pellet restarts the pair there
        miss_log[t] = 0.0
        if lowest_eat > c.gate_nis or not s > 0.0:
            return FROM_PELLET
        return -1
    miss_log[t] += math.log(s) if s > 0.0 else -np.inf
    if miss_log[t] < c.log_lost:
        miss_log[t] = 0.0
        return FROM_FREE_CELLS
    return -1


@njit(cache=True)
def weigh(which, particles, evidence, pairs, tables, constants, pellets,
          sensing):  # pragma: no cover - compiled
    """`_weigh_pair` on the pairs `which` lists ((Q,) int64); `evidence.restart[t]` gets
    each one's restart mode. The structures (`Particles`, `Evidence`, `Pairs`,
    `MapTables`, `FilterConstants`, `PelletTables`, `Sensing`) come as plain tuples."""
    p = Particles(*particles)
    ev = Evidence(*evidence)
    pr = Pairs(*pairs)
    m = MapTables(*tables)
    c = FilterConstants(*constants)
    pt = PelletTables(*pellets)
    s = Sensing(*sensing)
    ll = np.empty(p.x.shape[1])
    board = np.empty(p.x.shape[1])
    for q in range(which.shape[0]):
        t = which[q]
        i = pr.obs[t]
        j = pr.tgt[t]
        ev.restart[t] = _weigh_pair(t, p, s.own_xy[i, 0], s.own_xy[i, 1], s.status[i, j] == 0,
                                    s.range_m[i, j], s.bearing_rad[i, j], s.eats[t], m, c, pt,
                                    s.left, s.eaten, ev, ll, board)


# -- resample ---------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", inline="always")
def _resample_pair(t, n_out, p, threshold, scratch):  # pragma: no cover - compiled
    """Systematic resampling of pair `t`'s active particles to `n_out` (see
    `resample_pair_reference`): always when the count changes, else when the effective
    sample size is below `threshold`·n; draws one word only when it resamples. The slots
    from `n_out` on get weight 0. `p`: `Particles`; `scratch`: `_resample_buffers`."""
    px, py, move, cell, speed, w, active = p.x, p.y, p.move, p.cell, p.speed, p.w, p.active
    bx, by, bm, bc, bs = scratch
    p_n = active[t]
    sq = 0.0
    for k in range(p_n):
        sq += w[t, k] * w[t, k]
    if n_out == p_n and sq * threshold * p_n <= 1.0:
        return
    u = _unit48(_next_word(p.stream, t))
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
def resample(particles, n_out, threshold):  # pragma: no cover - compiled
    """`_resample_pair` for every pair of `particles` (`Particles`, as a plain tuple), pair
    `t` to `n_out[t]` particles, by the effective-sample-size `threshold`."""
    p = Particles(*particles)
    scratch = _resample_buffers(p.x.shape[1], p.move, p.cell)
    for t in range(p.x.shape[0]):
        _resample_pair(t, n_out[t], p, threshold, scratch)


# -- restart ----------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _restart_pair(t, mode, p_n, ox, oy, zd, zb, p, pairs, m, c):  # pragma: no cover - compiled
    """Draw `p_n` particles of pair `t` afresh, three words each (see
    `restart_pair_reference`; (`ox`, `oy`) is the observer, or for `FROM_PELLET` the
    pellet); the slots from `p_n` on get weight 0. `p`: `Particles`, `pairs`: `Pairs`,
    `m`: `MapTables`, `c`: `FilterConstants`."""
    px, py, move, cell, speed, w, stream = p.x, p.y, p.move, p.cell, p.speed, p.w, p.stream
    centres, nearest_flat, neighbours = m.centres_m, m.nearest_flat, m.neighbours
    cell_m, nx, ny = m.cell_m, m.nx, m.ny
    respawn = pairs.respawn_m
    starts, n_starts = pairs.starts_m, pairs.n_starts
    top = pairs.top_speed_mps[t]
    inv_cell = 1.0 / cell_m
    half = 0.5 * cell_m - 1e-6
    n_free = centres.shape[0]
    sigma0 = c.sigma0
    sigma_per_m = c.sigma_per_m
    sigma_b = c.sigma_b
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
        elif mode == FROM_FREE_CELLS and u_respawn < c.respawn_share and not math.isnan(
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
            sigma = 1.0 / math.sqrt(c.eat_inv_var)
            x = ox + sigma * z0
            y = oy + sigma * z1
        else:
            s = min(int(u_pick * n_starts[t]), n_starts[t] - 1)
            x = starts[t, s, 0]
            y = starts[t, s, 1]
            v = 0.0  # robots start at rest
        g = _cell_at(x, y, nearest_flat, inv_cell, nx, ny)
        x = min(max(x, centres[g, 0] - half), centres[g, 0] + half)
        y = min(max(y, centres[g, 1] - half), centres[g, 1] + half)
        count = 0
        for mv in range(1, 5):
            if neighbours[g, mv] >= 0:
                count += 1
        pick = min(int(u_move * count), count - 1)
        chosen = 0
        for mv in range(1, 5):
            if neighbours[g, mv] >= 0:
                if pick == 0:
                    chosen = mv
                    break
                pick -= 1
        px[t, k] = x
        py[t, k] = y
        move[t, k] = chosen
        cell[t, k] = g
        speed[t, k] = v
        w[t, k] = 1.0 / p_n
    for k in range(p_n, px.shape[1]):
        w[t, k] = 0.0
    p.active[t] = p_n


@njit(cache=True)
def restart(which, modes, counts, obs_xy, z_d, z_b, particles, pairs, tables,
            constants):  # pragma: no cover - compiled
    """`_restart_pair` on the pairs `which` lists, `modes[q]` and `counts[q]` particles
    each ((Q,) int64); `obs_xy`, `z_d`, `z_b`: (T, ...) per pair. The structures
    (`Particles`, `Pairs`, `MapTables`, `FilterConstants`) come as plain tuples."""
    p = Particles(*particles)
    pr = Pairs(*pairs)
    m = MapTables(*tables)
    c = FilterConstants(*constants)
    for q in range(which.shape[0]):
        t = which[q]
        _restart_pair(t, modes[q], counts[q], obs_xy[t, 0], obs_xy[t, 1], z_d[t], z_b[t], p,
                      pr, m, c)


# -- summarize --------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", inline="always")
def _summarize_pair(t, i, j, p, directions, kernel_floor, inv_cell, nx, out, mass, sx, sy,
                    keys):  # pragma: no cover - compiled
    """Pair `t`'s belief at [i, j] of `out` (`BeliefArrays`) from its active particles
    (`p`: `Particles`): the particles, their weighted mean, covariance plus the kernel
    (`belief.particle_kernel_variance`), velocity (each particle's speed along its move)
    and point (`belief.particle_modes`, the same sums in the same order). The belief's
    slots from the active count on repeat the active particles with weight 0 (a belief's
    arrays keep the full count). `mass`, `sx`, `sy` (per grid cell, zero) and `keys` (P,)
    are scratch."""
    p_n = p.active[t]
    px, py, w, move, speed = p.x, p.y, p.w, p.move, p.speed
    mean, vel, cov, point, parts, weights = out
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
def _summarize(p, pairs, m, kernel_floor, own_xy, own_v, out):  # pragma: no cover - compiled
    """Fill the (N, N, ...) belief arrays of `out` (`BeliefArrays`; `_summarize_pair`); a
    robot's belief of itself is its own state (`Beliefs.with_self`). `p`: `Particles`,
    `pairs`: `Pairs`, `m`: `MapTables`."""
    mean, vel, cov, point, parts, weights = out
    nx, ny = m.nx, m.ny
    p_n = p.x.shape[1]
    mass = np.zeros(nx * ny)
    sx = np.zeros(nx * ny)
    sy = np.zeros(nx * ny)
    keys = np.empty(p_n, dtype=np.uint64)
    inv_cell = 1.0 / m.cell_m
    for t in range(p.x.shape[0]):
        _summarize_pair(t, pairs.obs[t], pairs.tgt[t], p, m.directions, kernel_floor,
                        inv_cell, nx, out, mass, sx, sy, keys)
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
def summarize(particles, pairs, tables, constants, own_xy, own_v,
              out):  # pragma: no cover - compiled
    """`_summarize` from plain tuples (`Particles`, `Pairs`, `MapTables`,
    `FilterConstants`, and `BeliefArrays` for `out`); `own_xy`, `own_v`: (N, 2)."""
    _summarize(Particles(*particles), Pairs(*pairs), MapTables(*tables),
               FilterConstants(*constants).kernel_floor, own_xy, own_v, BeliefArrays(*out))


# -- update -----------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def seen_count(t, n, px, py, w, n_seen, tight_m2):  # pragma: no cover - compiled
    """The count a measured pair keeps: `n_seen` per `tight_m2` of its weighted cloud's
    variance (per axis), between `n_seen` and P (see `seen_count_reference`); `px`, `py`,
    `w`: (T, P), of which pair `t`'s first `n` are its particles."""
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
def update(particles, evidence, pairs, tables, constants, pellets, sensing,
           out):  # pragma: no cover - compiled
    """One update of every pair: a target the board says `respawned` restarts at its own
    start (`FROM_RESPAWN`, ``n_seen`` particles); weigh (`_weigh_pair`); restart where
    that says so (`_restart_pair`, with ``n_seen`` particles from a measurement or an
    eaten pellet, all P from the free cells; a pair restarted from every free cell or from
    a pellet is weighed again, by this step's miss and the board, and gets equal weights
    if even that leaves none); resample (`_resample_pair`) to `seen_count` particles when
    measured or placed by a pellet, to all P when not (`ParticleEstimator.target_counts`);
    then the beliefs into `out` (`_summarize`). `evidence.restart[t]` gets each pair's
    restart mode from the weighing. The structures (`Particles`, `Evidence`, `Pairs`,
    `MapTables`, `FilterConstants`, `PelletTables`, `Sensing`, `BeliefArrays`) come as
    plain tuples."""
    p = Particles(*particles)
    ev = Evidence(*evidence)
    pr = Pairs(*pairs)
    m = MapTables(*tables)
    c = FilterConstants(*constants)
    pt = PelletTables(*pellets)
    s = Sensing(*sensing)
    # The arrays the loop reads, taken out of their structures once, not at every pair.
    px, py, w, active = p.x, p.y, p.w, p.active
    own_xy, eats, eaten, left = s.own_xy, s.eats, s.eaten, s.left
    status, range_m, bearing_rad, respawned = s.status, s.range_m, s.bearing_rad, s.respawned
    obs, tgt = pr.obs, pr.tgt
    miss_log, restart, total = ev.miss_log, ev.restart, ev.total
    n_seen = c.n_seen
    p_n = px.shape[1]
    ll = np.empty(p_n)
    board = np.empty(p_n)
    scratch = _resample_buffers(p_n, p.move, p.cell)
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
            _restart_pair(t, FROM_RESPAWN, n_seen, ox, oy, 0.0, 0.0, p, pr, m, c)
            miss_log[t] = 0.0
        mode = _weigh_pair(t, p, ox, oy, seen, zd, zb, eats[t], m, c, pt, left, eaten, ev, ll,
                           board)
        restart[t] = mode
        if mode >= 0:
            if mode == FROM_PELLET:
                cx = pt.pellets_m[eaten[0], 0]
                cy = pt.pellets_m[eaten[0], 1]
            else:
                cx = ox
                cy = oy
            _restart_pair(t, mode, n_seen if located else p_n, cx, cy, zd if seen else 0.0,
                          zb if seen else 0.0, p, pr, m, c)
            if mode != FROM_MEASUREMENT:  # weigh the fresh particles by this step's evidence
                _weigh_pair(t, p, ox, oy, seen, zd, zb, eats[t], m, c, pt, left, eaten, ev,
                            ll, board)
                if not total[t] > 0.0:
                    for k in range(active[t]):
                        w[t, k] = 1.0 / active[t]
        n_out = (seen_count(t, active[t], px, py, w, n_seen, c.tight_m2) if located
                 else p_n)
        _resample_pair(t, n_out, p, c.resample_ess, scratch)
    _summarize(p, pr, m, c.kernel_floor, own_xy, s.own_v, BeliefArrays(*out))


__all__ = [
    "FROM_FREE_CELLS",
    "FROM_MEASUREMENT",
    "FROM_PELLET",
    "FROM_RESPAWN",
    "FROM_STARTS",
    "SQRT6",
    "TINY_TOTAL",
    "BeliefArrays",
    "Evidence",
    "FilterConstants",
    "MapTables",
    "Motion",
    "Pairs",
    "Particles",
    "PelletTables",
    "Sensing",
    "predict",
    "resample",
    "restart",
    "seen_count",
    "summarize",
    "update",
    "weigh",
]
