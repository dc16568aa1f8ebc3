"""The batched core's compiled kernels: every world of a batch in one call per stage.

Where a single world's stage already has a compiled kernel (sensing, the UKF), the batch
kernel loops over the worlds and calls it on each world's slice, so a world of a batch
runs the very operations of a `Simulation`, bit for bit. The stages a single world runs
in Python (the game, the baselines' decisions, lane keeping) are written here once more
as array kernels, in the same order of operations; tests/test_batch_core.py holds them to
`Simulation` step by step.
"""

from __future__ import annotations

import math

import numpy as np

from robopursuit.compiling import njit
from robopursuit.estimation.ukf import (
    _beliefs_kernel,
    _estimator_predict_kernel,
    _estimator_update_fallback_kernel,
    _estimator_update_kernel,
)
from robopursuit.navigation import LANE_GAIN
from robopursuit.sensors import _sense_kernel

#: Controller kinds of the decide kernel (0: the caller drives the robot).
DRIVEN, RANDOM, DIRECTIONAL, GREEDY = 0, 1, 2, 3
#: Outcome codes (`BatchRecord.outcome`): index into `OUTCOMES`.
OUTCOMES = ("", "captured", "cleared", "timeout")
#: Uniform draws buffered per robot for the baselines' choices.
UNIFORM_BUFFER = 32


@njit(cache=True)
def _hypot(a: float, b: float) -> float:  # pragma: no cover - compiled
    """CPython's `math.hypot` of two floats, bit for bit (its `vector_norm`: lossless
    scaling and squaring, compensated sums, one differential correction). The C
    library's hypot differs from it in the last bit for about 0.5 % of the lane-keeping
    inputs, and the single-world loop steers with `math.hypot`."""
    a = abs(a)
    b = abs(b)
    mx = a if a > b else b
    if mx == 0.0:
        return 0.0
    _, e = math.frexp(mx)
    scale = math.ldexp(1.0, -e)
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    for x in (a, b):
        x = x * scale
        t = x * 134217729.0  # Veltkamp split (2**27 + 1): x*x exactly as hi + lo
        hi = t - (t - x)
        lo = x - hi
        p = hi * hi
        q = hi * lo + lo * hi
        z = p + q
        zz = p - z + q + lo * lo
        s = csum + z
        sl = (csum - s) + z
        csum = s
        frac1 += zz
        frac2 += sl
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    x = -h
    t = x * 134217729.0
    hi = t - (t - x)
    lo = x - hi
    t2 = h * 134217729.0
    hi2 = t2 - (t2 - h)
    lo2 = h - hi2
    p = hi * hi2
    q = hi * lo2 + lo * hi2
    z = p + q
    zz = p - z + q + lo * lo2
    s = csum + z
    sl = (csum - s) + z
    csum = s
    frac1 += zz
    frac2 += sl
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)
    return h / scale


@njit(cache=True, nogil=True)
def sense_worlds(active, pos, edges, max_range, dropout, sigma0, sigma_per_m, sigma_b, noise,
                 uniform, z_d, z_b, sigma, status):  # pragma: no cover - compiled
    """`sensors.measurements_from` of every active world: (B, N, 2) positions, (B, 2, N,
    N) normal and (B, N, N) uniform draws → the four (B, N, N) outputs."""
    for b in range(pos.shape[0]):
        if active[b]:
            _sense_kernel(pos[b], edges, max_range, dropout, sigma0, sigma_per_m, sigma_b,
                          noise[b], uniform[b], z_d[b], z_b[b], sigma[b], status[b])


@njit(cache=True, nogil=True)
def ukf_worlds(active, predict, x, p, init, own, own_vel, z_r, z_b, sigma_r, status, var_b,
               wm, wc, scale, dominance, gate, speed_var, nis, dt, phi, q, forget_m2,
               prior_x, prior_p, mean, vel, cov, failed):  # pragma: no cover - compiled
    """`UKFEstimator.predict` (when `predict`), `update` and `beliefs` of every active
    world, its N² tracks the world's slice of the (B·N², ...) bank.

    A world with a pair whose covariance has no Cholesky factor is left after its fused
    update, those pairs marked in `failed` (B·N²,) and its beliefs not yet made, for
    `ukf_fallback_worlds` (as `BatchedUKF.update_tracks` leaves them to its fallback
    kernel); returns how many worlds there are (rare: the fallback compiles only then).
    """
    n = own.shape[1]
    t = n * n
    left = 0
    for b in range(own.shape[0]):
        if not active[b]:
            continue
        lo, hi = b * t, (b + 1) * t
        if predict:
            _estimator_predict_kernel(x[lo:hi], p[lo:hi], init[lo:hi], dt, phi, q,
                                      forget_m2, prior_x[lo:hi], prior_p[lo:hi])
        if _estimator_update_kernel(x[lo:hi], p[lo:hi], init[lo:hi], own[b], z_r[b], z_b[b],
                                    sigma_r[b], status[b], var_b, wm, wc, scale, dominance,
                                    gate, speed_var[lo:hi], nis[b], failed[lo:hi]):
            left += 1
            continue
        _beliefs_kernel(x[lo:hi], p[lo:hi], own[b], own_vel[b], mean[b], vel[b], cov[b])
    return left


@njit(cache=True, nogil=True)
def ukf_fallback_worlds(active, x, p, init, own, own_vel, z_r, z_b, sigma_r, status,
                        var_b, wm, wc, scale, dominance, gate, speed_var, nis, mean, vel,
                        cov, failed):  # pragma: no cover - compiled
    """The rest of `ukf_worlds` for the worlds it left: their pairs in `failed` updated
    with the eigen-decomposition square root (`failed` cleared), then their beliefs. The
    pairs are independent, so the numbers are those of a `Simulation`'s step."""
    n = own.shape[1]
    t = n * n
    for b in range(own.shape[0]):
        if not active[b]:
            continue
        lo, hi = b * t, (b + 1) * t
        left = False
        for k in range(lo, hi):
            left = left or failed[k]
        if not left:
            continue
        _estimator_update_fallback_kernel(x[lo:hi], p[lo:hi], init[lo:hi], own[b], z_r[b],
                                          z_b[b], sigma_r[b], status[b], var_b, wm, wc,
                                          scale, dominance, gate, speed_var[lo:hi], nis[b],
                                          failed[lo:hi])
        _beliefs_kernel(x[lo:hi], p[lo:hi], own[b], own_vel[b], mean[b], vel[b], cov[b])


@njit(cache=True, nogil=True)
def play_worlds(active, pos, evader, pursuers, contact_m, pellets_xy, power_xy,  # noqa: C901
                eat_r2, pellets_left, power_left, scared_s, steps, dt, rules, score, delta_out,
                eaten_out, terminated, truncated, outcome):  # pragma: no cover - compiled
    # Complexity 23: `Game.step`'s own cases (pellets, power pellets, clear, contacts with
    # scared and unscared pursuers, the time limit) in its order of operations, so that a
    # world at B = 1 scores bit for bit as `Simulation`; one compiled pass per world.
    """`game.Game.step` of every active world, in its order (pellets, power pellets,
    the clear check, contacts), on the (B, ...) board arrays in place.

    Args:
        rules: (7,) pellet, clear, capture, scared-pursuer points, time penalty per
            step, scared time, time limit (`GameSpec` and `Game.time_penalty_per_step`).
        delta_out: (B,) the step's score change; eaten_out (B, N) the pursuers eaten;
        terminated, truncated (B,) bool; outcome (B,) int8 `OUTCOMES` codes.
    """
    n = pos.shape[1]
    for b in range(pos.shape[0]):
        if not active[b]:
            continue
        for k in range(n):
            eaten_out[b, k] = False
        steps[b] += 1
        time_s = steps[b] * dt
        any_scared = False
        for k in range(n):
            if scared_s[b, k] != 0.0:
                any_scared = True
        if any_scared:
            for k in range(n):
                scared_s[b, k] = max(scared_s[b, k] - dt, 0.0)
        delta = -rules[4]
        ex = pos[b, evader, 0]
        ey = pos[b, evader, 1]
        eaten = 0
        remaining = 0
        for k in range(pellets_xy.shape[0]):
            if pellets_left[b, k]:
                dx = pellets_xy[k, 0] - ex
                dy = pellets_xy[k, 1] - ey
                if dx * dx + dy * dy < eat_r2:
                    pellets_left[b, k] = False
                    eaten += 1
                else:
                    remaining += 1
        delta += rules[0] * eaten
        power = False
        for k in range(power_xy.shape[0]):
            if power_left[b, k]:
                dx = power_xy[k, 0] - ex
                dy = power_xy[k, 1] - ey
                if dx * dx + dy * dy < eat_r2:
                    power_left[b, k] = False
                    power = True
        if power:
            for p in pursuers:
                scared_s[b, p] = rules[5]
        code = 0
        done = False
        if remaining == 0:
            delta += rules[1]
            done = True
            code = 2
        else:
            captured = False
            for k in range(pursuers.shape[0]):
                p = pursuers[k]
                dx = pos[b, p, 0] - ex
                dy = pos[b, p, 1] - ey
                if dx * dx + dy * dy >= contact_m[k] * contact_m[k]:
                    continue
                if scared_s[b, p] > 0:
                    delta += rules[3]
                    scared_s[b, p] = 0.0
                    eaten_out[b, p] = True
                elif not captured:
                    captured = True
            if captured:
                delta += rules[2]
                done = True
                code = 1
        late = (not done) and time_s >= rules[6] - 1e-9
        if late:
            code = 3
        score[b] += delta
        delta_out[b] = delta
        terminated[b] = done
        truncated[b] = late
        outcome[b] = code


@njit(cache=True)
def _cell_at(x, y, inv_cell, nearest_free):  # pragma: no cover - compiled
    """`NavigationGrid.cell_at`: the free cell of a position (int truncation, clipped)."""
    ny, nx = nearest_free.shape
    ix = int(x * inv_cell)
    iy = int(y * inv_cell)
    ix = 0 if ix < 0 else (nx - 1 if ix >= nx else ix)
    iy = 0 if iy < 0 else (ny - 1 if iy >= ny else iy)
    return nearest_free[iy, ix]


@njit(cache=True)
def _pick(options, count, uniforms, cursor, b, i):  # pragma: no cover - compiled
    """`GridMover.pick`: a uniformly random one of the first `count` options."""
    u = uniforms[b, i, cursor[b, i]]
    cursor[b, i] += 1
    return options[int(u * count)]


@njit(cache=True, nogil=True)
def decide_worlds(active, kind, truth_fed, greed, danger_m, hold_steps,  # noqa: C901
                  evader, pursuers,
                  own_pos, point_m, true_pos, scared_s, pellets_left, power_left,
                  pellet_cells, power_cells, neighbours, distance_m, nearest_free,
                  inv_cell, cell_m, speeds, mem_cell, mem_move, mem_held, uniforms, cursor,
                  moves, desired):  # pragma: no cover - compiled
    # Complexity 45: the four baselines (random, directional / omniscient, greedy) and the
    # move-to-velocity step, each in its single-world order so that B = 1 is `Simulation`
    # bit for bit. Splitting it into inlined per-controller stages, as the particle
    # kernels were, is left open (the batch kernels' structures: issue 23, item 5).
    """The baselines' moves and every robot's desired velocity, every active world.

    `controllers.RandomMover`, `DirectionalPursuer` (and `OmniscientPursuer`, which is
    it fed the truth with greed 1) and `GreedyEvader`, with their per-robot memory
    (`mem_cell`, `mem_move`, `mem_held`, (B, N)) and their draws from `uniforms`
    (B, N, K) at `cursor` (B, N). A robot of kind `DRIVEN` keeps the caller's command:
    `moves[b, i]` ≥ 0 a move (made a velocity here), -1 a velocity already in
    `desired[b, i]`. Moves become velocities as `NavigationGrid.move_velocity_xy` makes
    them (lane keeping, `_hypot`).
    """
    n = own_pos.shape[1]
    opts = np.empty(5, np.int64)
    nexts = np.empty(5, np.int64)
    best = np.empty(5, np.int64)
    vals = np.empty(5)
    threats = np.empty(pursuers.shape[0], np.int64)
    for b in range(own_pos.shape[0]):
        if not active[b]:
            continue
        for i in range(n):
            k = kind[i]
            if k != DRIVEN:
                x = own_pos[b, i, 0]
                y = own_pos[b, i, 1]
                cell = _cell_at(x, y, inv_cell, nearest_free)
                n_threats = 0
                if k == GREEDY:
                    for p in pursuers:
                        if scared_s[b, p] > 0:
                            continue
                        if truth_fed[i]:
                            c = _cell_at(true_pos[b, p, 0], true_pos[b, p, 1], inv_cell,
                                         nearest_free)
                        else:
                            c = _cell_at(point_m[b, i, p, 0], point_m[b, i, p, 1], inv_cell,
                                         nearest_free)
                        if np.float64(distance_m[cell, c]) < danger_m:
                            threats[n_threats] = c
                            n_threats += 1
                    if n_threats > 0 and mem_move[b, i] != 0:
                        mem_cell[b, i] = -1
                mem_held[b, i] += 1
                if (cell != mem_cell[b, i] or mem_held[b, i] >= hold_steps
                        or mem_move[b, i] == 0):
                    mem_cell[b, i] = cell
                    mem_held[b, i] = 0
                    count = 0
                    for m in range(1, 5):
                        if neighbours[cell, m] >= 0:
                            opts[count] = m
                            nexts[count] = neighbours[cell, m]
                            count += 1
                    if count == 0:
                        opts[0] = 0
                        nexts[0] = cell
                        count = 1
                    if k == RANDOM:
                        move = _pick(opts, count, uniforms, cursor, b, i)
                    elif k == DIRECTIONAL:
                        if truth_fed[i]:
                            goal = _cell_at(true_pos[b, evader, 0], true_pos[b, evader, 1],
                                            inv_cell, nearest_free)
                        else:
                            goal = _cell_at(point_m[b, i, evader, 0],
                                            point_m[b, i, evader, 1], inv_cell, nearest_free)
                        any_finite = False
                        target = 0.0
                        flee = scared_s[b, i] > 0
                        for o in range(count):
                            v = np.float64(distance_m[nexts[o], goal])
                            vals[o] = v
                            if v != np.inf:
                                if not any_finite:
                                    target = v
                                    any_finite = True
                                elif (flee and v > target) or (not flee and v < target):
                                    target = v
                        if not any_finite:
                            move = _pick(opts, count, uniforms, cursor, b, i)
                        else:
                            n_best = 0
                            for o in range(count):
                                if vals[o] == target:
                                    best[n_best] = opts[o]
                                    n_best += 1
                            u = uniforms[b, i, cursor[b, i]]
                            cursor[b, i] += 1
                            if u < greed[i]:
                                move = _pick(best, n_best, uniforms, cursor, b, i)
                            else:
                                move = _pick(opts, count, uniforms, cursor, b, i)
                    else:  # GREEDY
                        for o in range(count):
                            out = np.inf
                            row = distance_m[nexts[o]]
                            if n_threats > 0:
                                for c in range(n_threats):
                                    if row[threats[c]] < out:
                                        out = row[threats[c]]
                            else:
                                for c in range(pellet_cells.shape[0]):
                                    if pellets_left[b, c] and row[pellet_cells[c]] < out:
                                        out = row[pellet_cells[c]]
                                other = np.inf
                                for c in range(power_cells.shape[0]):
                                    if power_left[b, c] and row[power_cells[c]] < other:
                                        other = row[power_cells[c]]
                                out = min(out, other)
                            vals[o] = out
                        target = vals[0]
                        for o in range(1, count):
                            if (n_threats > 0 and vals[o] > target) or (
                                    n_threats == 0 and vals[o] < target):
                                target = vals[o]
                        if n_threats == 0 and target == np.inf:
                            move = _pick(opts, count, uniforms, cursor, b, i)
                        else:
                            n_best = 0
                            for o in range(count):
                                if vals[o] == target:
                                    best[n_best] = opts[o]
                                    n_best += 1
                            move = _pick(best, n_best, uniforms, cursor, b, i)
                    mem_move[b, i] = move
                moves[b, i] = mem_move[b, i]
            move = moves[b, i]
            if move < 0:
                continue  # a velocity command, already in `desired`
            if move == 0:
                desired[b, i, 0] = 0.0
                desired[b, i, 1] = 0.0
                continue
            x = own_pos[b, i, 0]
            y = own_pos[b, i, 1]
            dx = 0.0
            dy = 0.0
            if move == 1:
                dy = 1.0
            elif move == 2:
                dy = -1.0
            elif move == 3:
                dx = 1.0
            else:
                dx = -1.0
            lateral = x if dx == 0 else y
            centre = (math.floor(lateral * inv_cell) + 0.5) * cell_m
            correction = LANE_GAIN * (centre - lateral) * inv_cell
            correction = -1.5 if correction < -1.5 else (1.5 if correction > 1.5
                                                          else correction)
            if dx == 0:
                vx = correction
                vy = dy
            else:
                vx = dx
                vy = correction
            s = speeds[b, i] / _hypot(vx, vy)
            desired[b, i, 0] = vx * s
            desired[b, i, 1] = vy * s
