"""The particle filter's stages in plain Python and NumPy, one pair at a time: the
references the tests hold the compiled `kernels` to, with the same draws.

`predict_pair_reference`, `weigh_pair_reference`, `resample_pair_reference` and
`restart_pair_reference` are the stages of a step; `draws_reference` and
`stream_words_reference` say what a pair draws from its stream, `board_log_reference` the
board's likelihood and `seen_count_reference` how many particles a measured pair keeps.
Each is written to be read: per particle where the kernel is, vectorized where the order
of the sums does not matter.
"""

from __future__ import annotations

import math

import numpy as np

from robopursuit.estimation.particle.kernels import (
    FROM_FREE_CELLS,
    FROM_MEASUREMENT,
    FROM_PELLET,
    FROM_RESPAWN,
    SQRT6,
    TINY_TOTAL,
)
from robopursuit.estimation.particle.model import (
    BOARD_FLOOR,
    RESAMPLE_ESS,
    RESPAWN_SHARE,
    REVERSE,
    SEEN_FLOOR,
    TIGHT_SPREAD_M,
    LaneModel,
    ParticleMap,
    PelletBoard,
)
from robopursuit.navigation import LANE_GAIN, MOVE_DIRECTIONS, Move
from robopursuit.world import World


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


__all__ = [
    "board_log_reference",
    "draws_reference",
    "predict_pair_reference",
    "resample_pair_reference",
    "restart_pair_reference",
    "seen_count_reference",
    "stream_words_reference",
    "weigh_pair_reference",
]
