"""The ``particle`` estimator: compiled kernels against the per-pair references, the model's
behaviour (lanes, corridors, negative information, prior, restarts), recovery over long
random runs (hypothesis), particle beliefs' queries, and the lane model's calibration."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robopursuit.calibration import (
    REVERSE,
    STRAIGHT,
    TURN,
    fit_choice_weights,
    fit_speed_model,
)
from robopursuit.estimation.belief import Beliefs, particle_kernel_variance
from robopursuit.estimation.particle import (
    FROM_FREE_CELLS,
    FROM_MEASUREMENT,
    FROM_PELLET,
    FROM_RESPAWN,
    FROM_STARTS,
    LOST_EVIDENCE,
    LaneModel,
    ParticleEstimator,
    particle_map,
    predict_pair_reference,
    resample_pair_reference,
    restart_pair_reference,
    seen_count_reference,
    stream_words_reference,
    weigh_pair_reference,
)
from robopursuit.features import FeatureMap
from robopursuit.navigation import Move, NavigationGrid
from robopursuit.sensors import Board, Measurements, OwnState, measurements_from
from robopursuit.simulation import Simulation
from robopursuit.world import World
from tests.test_estimation_properties import SENSOR, wander
from tests.test_estimation_tools import _trace

DT = 0.1


def _own(world: World) -> OwnState:
    start = np.array([r.start_m for r in world.robots], dtype=float)
    return OwnState(start, np.zeros_like(start))


def _scrambled(world: World, seed: int, n_particles: int = 16) -> ParticleEstimator:
    """An estimator whose particles are spread over the free cells with random moves,
    speeds and weights (a state a long run could reach)."""
    est = ParticleEstimator(world, np.random.default_rng(seed), n_particles=n_particles)
    est.prior = "free"
    est.reset(_own(world))
    rng = np.random.default_rng(seed + 1)
    est.x += rng.uniform(-0.3, 0.3, est.x.shape) * world.arena.cell_m
    est.y += rng.uniform(-0.3, 0.3, est.y.shape) * world.arena.cell_m
    est.speed[:] = rng.uniform(0, 2, est.speed.shape)
    w = rng.random(est.w.shape) ** 4
    est.w[:] = w / w.sum(axis=1, keepdims=True)
    return est


def _partly_active(est: ParticleEstimator, seed: int) -> ParticleEstimator:
    """`est` with some pairs down to fewer active particles (weights renormalized over
    them, 0 beyond), as after measurements."""
    rng = np.random.default_rng(seed)
    p = est.n_particles
    est.active[:] = rng.choice([p, p // 2, max(p // 4, 1)], len(est.obs))
    for t, n in enumerate(est.active):
        est.w[t, n:] = 0.0
        est.w[t, :n] /= est.w[t, :n].sum()
    return est


def _random_measurements(world: World, seed: int) -> tuple[OwnState, Measurements]:
    rng = np.random.default_rng(seed)
    nav = NavigationGrid(world.arena)
    pos = nav.free_centres_m[rng.choice(nav.n_free, world.n_robots, replace=False)]
    pos = pos + rng.uniform(-0.2, 0.2, pos.shape)
    n = len(pos)
    meas = measurements_from(pos, world.sensor, world.arena.sight_edges_m,
                             rng.standard_normal((2, n, n)), rng.random((n, n)))
    return OwnState(pos, np.zeros_like(pos)), meas


@pytest.mark.parametrize(("which", "choice"), [
    ("small", None), ("classic", None), ("open", None),
    # Zero weights: dead ends (and with both zero every turn too) take the uniform choice,
    # the compiled choice's one branch.
    ("classic", (0.0, 0.0)), ("classic", (0.4, 0.0))])
def test_predict_kernel_matches_the_per_pair_reference(worlds, which, choice) -> None:
    world = worlds[which]
    est = _partly_active(_scrambled(world, 3), 4)
    est.model = dataclasses.replace(est.model, jump_prob=0.05)  # jumps, to respawns too
    if choice is not None:
        est.model = dataclasses.replace(est.model, turn_weight=choice[0],
                                        reverse_weight=choice[1])
    ref = [a.copy() for a in (est.x, est.y, est.move, est.cell, est.speed)]
    states = [int(s) for s in est.stream]
    for _ in range(5):
        est.predict(_own(world), DT)
        for t, n in enumerate(est.active):  # the active particles move, the others stay
            raw, states[t] = stream_words_reference(states[t], int(n))
            respawn = None if np.isnan(est._respawn[t, 0]) else est._respawn[t]
            predict_pair_reference(est.map, est.model, *(a[t, :n] for a in ref),
                                   est.top_speed_mps[t], DT, raw, respawn)
    assert [int(s) for s in est.stream] == states
    np.testing.assert_array_equal(est.move, ref[2])
    np.testing.assert_array_equal(est.cell, ref[3])
    np.testing.assert_allclose(est.x, ref[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(est.y, ref[1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(est.speed, ref[4], rtol=0, atol=1e-12)


@pytest.mark.parametrize("which", ["small", "open"])
def test_weighing_matches_the_per_pair_reference(worlds, which) -> None:
    world = worlds[which].with_overrides(sensor={"dropout_prob": 0.2,
                                                 "own_position_sigma_m": 0.05})
    est = _partly_active(_scrambled(world, 5), 6)
    own, meas = _random_measurements(world, 6)
    seen = meas.seen[est.obs, est.tgt]
    assert seen.any() and not seen.all()
    w_ref = est.w.copy()
    z_d = np.where(seen, meas.range_m[est.obs, est.tgt], 0.0)
    z_b = np.where(seen, meas.bearing_rad[est.obs, est.tgt], 0.0)
    obs_xy = np.ascontiguousarray(own.position_m[est.obs])
    restart = est._weigh(np.arange(len(est.obs)), own, meas)
    low, total = est._min_nis, est._total
    np.testing.assert_array_equal(restart >= 0, (seen & ((low > est.gate_nis) | ~(total > 0)))
                                  | (~seen & (total < 1e-3)))
    for t, n in enumerate(est.active):
        lo, tot = weigh_pair_reference(est.map, world, est.x[t, :n], est.y[t, :n],
                                       w_ref[t, :n], obs_xy[t], bool(seen[t]), z_d[t], z_b[t])
        np.testing.assert_allclose([low[t], total[t]], [lo, tot], rtol=1e-12)
    np.testing.assert_allclose(est.w, w_ref, rtol=1e-12, atol=1e-300)


def test_resampling_and_restarts_match_the_per_pair_references(worlds) -> None:
    world = worlds["classic"]
    est = _partly_active(_scrambled(world, 7, n_particles=64), 8)
    for t in range(0, len(est.obs), 4):  # even weights: the ESS rule keeps these
        est.w[t, :est.active[t]] = 1.0 / est.active[t]
    before = [a.copy() for a in (est.x, est.y, est.move, est.cell, est.speed, est.w)]
    n_before = est.active.copy()
    from robopursuit.estimation.particle import RESAMPLE_ESS, kernels

    # Every other pair keeps its count (resampled by the ESS rule), the others shrink or
    # grow (always resampled).
    p = est.n_particles
    n_out = np.where(np.arange(len(est.obs)) % 2 == 0, n_before,
                     np.where(n_before == p, p // 4, p))
    states = [int(s) for s in est.stream]
    kernels.resample(tuple(est.particles), n_out, RESAMPLE_ESS)
    resampled = kept = 0
    for t, n in enumerate(n_before):
        # A pair draws its one uniform (bits 16–63 of a word) only when it resamples.
        word, after = stream_words_reference(states[t], 1)
        got = resample_pair_reference(*(a[t, :n] for a in before),
                                      (float(int(word[0]) >> 16) + 0.5) / 2.0 ** 48,
                                      int(n_out[t]))
        if got is None:
            kept += 1
            assert int(est.stream[t]) == states[t] and est.active[t] == n
            for a, b in zip((est.x, est.y, est.move, est.cell, est.speed, est.w), before,
                            strict=True):
                np.testing.assert_array_equal(a[t], b[t])
            continue
        resampled += n_out[t] == n
        assert int(est.stream[t]) == after and est.active[t] == n_out[t]
        for a, b in zip((est.x, est.y, est.move, est.cell, est.speed, est.w), got,
                        strict=True):
            np.testing.assert_array_equal(a[t, :n_out[t]], b)
        assert (est.w[t, n_out[t]:] == 0).all()
    assert kept > 0 and resampled > 0  # the ESS test is exercised both ways

    pairs = np.array([0, 5, 9, 3])  # pair 5 is about a pursuer, pair 3 about the evader
    modes = np.array([FROM_MEASUREMENT, FROM_FREE_CELLS, FROM_STARTS, FROM_FREE_CELLS])
    own = _own(world)
    obs_xy = np.ascontiguousarray(own.position_m[est.obs])
    n = world.n_robots
    z_d, z_b = np.full(len(est.obs), 2.5), np.full(len(est.obs), 0.7)
    meas = Measurements(np.full((n, n), 2.5), np.full((n, n), 0.7), np.full((n, n), 0.2),
                        0.05, np.zeros((n, n), np.int8))
    states = [int(s) for s in est.stream]
    est._restart(pairs, modes, own, meas)
    for t, mode in zip(pairs, modes, strict=True):
        # From a measurement a pair draws `n_seen` particles (32 of 64), else all of them.
        n = est.n_seen if mode == FROM_MEASUREMENT else est.n_particles
        assert est.active[t] == n
        raw, after = stream_words_reference(states[t], n * 3)
        assert int(est.stream[t]) == after
        starts = est._starts[t, :est._n_starts[t]]
        respawn = None if np.isnan(est._respawn[t, 0]) else est._respawn[t]
        got = restart_pair_reference(est.map, world, int(mode), raw.reshape(-1, 3), obs_xy[t],
                                     z_d[t], z_b[t], starts, est.top_speed_mps[t], respawn)
        for a, b in zip((est.x, est.y, est.move, est.cell, est.speed, est.w), got,
                        strict=True):
            np.testing.assert_allclose(a[t, :n], b, rtol=0, atol=1e-12)
        assert (est.w[t, n:] == 0).all()


@pytest.mark.parametrize("which", ["small", "classic"])
def test_one_update_call_is_the_stages_in_turn(worlds, which) -> None:
    """`update` runs weigh, restart, weigh again (a pair restarted from every free cell),
    resample and the summaries in one compiled pass: the same as the stages one by one,
    and its `point_m` is `particle_modes` of its particles."""
    import copy

    from robopursuit.estimation.belief import particle_modes
    from robopursuit.estimation.particle import RESAMPLE_ESS, kernels

    world = worlds[which].with_overrides(sensor={"dropout_prob": 0.2})
    est = _partly_active(_scrambled(world, 12, n_particles=64), 14)
    # some measured pairs restart from the measurement
    est.constants = est.constants._replace(gate_nis=3.0)
    own, meas = _random_measurements(world, 13)
    stages = copy.deepcopy(est)
    stages._miss_log[:] = est._miss_log[:] = np.log(LOST_EVIDENCE) + 1e-9  # about lost
    est.update(own, meas)
    restart = stages._weigh(np.arange(len(est.obs)), own, meas)
    assert (restart == FROM_MEASUREMENT).any() and (restart == FROM_FREE_CELLS).any()
    todo = np.flatnonzero(restart >= 0)
    stages._restart(todo, restart[todo], own, meas)
    lost = todo[restart[todo] == FROM_FREE_CELLS]
    stages._weigh(lost, own, meas)
    kernels.resample(tuple(stages.particles), stages.target_counts(meas), RESAMPLE_ESS)
    stages._own = own  # the state the update saw (a robot's belief of itself)
    np.testing.assert_array_equal(est.restarts, restart)
    for name in ("x", "y", "move", "cell", "speed", "w", "stream", "_miss_log", "active"):
        np.testing.assert_array_equal(getattr(est, name), getattr(stages, name), err_msg=name)
    b, ref = est.beliefs(), stages.beliefs()
    for name in ("mean_m", "velocity_mps", "cov_m2", "particles_m", "particle_weights",
                 "point_m"):
        np.testing.assert_array_equal(getattr(b, name), getattr(ref, name), err_msg=name)
    n, p = world.n_robots, est.n_particles
    modes = particle_modes(b.particles_m.reshape(n * n, p, 2),
                           b.particle_weights.reshape(n * n, p), world.arena.cell_m)
    off = ~np.eye(n, dtype=bool)
    np.testing.assert_array_equal(b.point_m[off], modes.reshape(n, n, 2)[off])
    np.testing.assert_array_equal(b.point_m[~off], own.position_m)


def test_particles_stay_on_free_cells_and_keep_going_along_a_corridor(worlds) -> None:
    world = worlds["classic"]
    pm = particle_map(world.arena)
    est = _scrambled(world, 9, n_particles=64)
    for _ in range(300):
        est.predict(_own(world), DT)
        cells = (est.y * (1 / pm.cell_m)).astype(int) * pm.nx + (est.x / pm.cell_m).astype(int)
        assert (pm.free_flat[cells] >= 0).all()
    # Never back: the top corridor of classic is followed from its west end eastwards at
    # top speed, and at its end (a wall east, a corridor south) the particles turn south.
    ahead = ParticleEstimator(world, np.random.default_rng(0), n_particles=8,
                              model=LaneModel(0.2, 0.0, 1.0, 0.0))
    ahead.reset(_own(world))
    ahead.x[:], ahead.y[:] = 1.5, 9.5
    ahead.move[:], ahead.speed[:] = Move.EAST, 2.0
    ahead.cell[:] = pm.cell_of(np.array([1.5, 9.5]))
    for _ in range(10):  # 1 s at 2 m/s: two cells east, along the corridor's centre line
        ahead.predict(_own(world), DT)
    np.testing.assert_allclose(ahead.x, 3.5, atol=1e-9)
    np.testing.assert_allclose(ahead.y, 9.5, atol=1e-9)
    for _ in range(8):
        ahead.predict(_own(world), DT)
    assert (ahead.move == Move.SOUTH).all() and (ahead.y < 9.3).all()
    assert ((ahead.x > 4.0) & (ahead.x < 5.0)).all()


def test_not_seeing_a_visible_particle_leaves_the_dropout_share(worlds) -> None:
    world = worlds["classic"].with_overrides(sensor={"dropout_prob": 0.1})
    est = ParticleEstimator(world, np.random.default_rng(0), n_particles=2)
    own = _own(world)
    est.reset(own)
    t = int(np.flatnonzero((est.obs == 4) & (est.tgt == 0))[0])  # the evader about a pursuer
    o = own.position_m[4]
    est.x[t], est.y[t] = [o[0] + 2.0, 4.5], [o[1], 9.5]  # in sight / behind walls
    est.w[t] = 0.5
    status = np.full((5, 5), 3, dtype=np.int8)
    np.fill_diagonal(status, 1)
    nan = np.full((5, 5), np.nan)
    est.update(own, Measurements(nan, nan, nan, 0.05, status))
    np.testing.assert_allclose(est.w[t], np.array([0.1, 1.0]) / 1.1)


def test_the_prior_is_the_role_starts_or_every_free_cell(worlds) -> None:
    world = worlds["classic"]
    est = ParticleEstimator(world, np.random.default_rng(0))
    est.reset(_own(world))
    ghost_starts = {tuple(r.start_m) for r in world.robots if r.role == "pursuer"}
    for t in np.flatnonzero(est.tgt != world.evader_index):
        assert set(zip(est.x[t], est.y[t], strict=True)) <= ghost_starts
    assert (est.speed == 0).all()
    free = world.with_overrides(estimation={"particle_prior": "free"})
    est = ParticleEstimator(free, np.random.default_rng(0), n_particles=128)
    est.reset(_own(free))
    assert len(set(particle_map(free.arena).cell_of(np.stack([est.x[0], est.y[0]], -1)))) > 50


def test_a_measurement_no_particle_explains_restarts_the_pair_from_it(worlds) -> None:
    world = worlds["open"]
    est = ParticleEstimator(world, np.random.default_rng(0))
    own = _own(world)
    est.reset(own)
    n = world.n_robots
    rng_m = np.full((n, n), np.nan)
    bearing = np.full((n, n), np.nan)
    sigma = np.full((n, n), np.nan)
    status = np.full((n, n), 2, dtype=np.int8)
    np.fill_diagonal(status, 1)
    fix = own.position_m[3] + np.array([3.0, 0.0])  # far from pursuer 0's start
    rng_m[3, 0], bearing[3, 0], sigma[3, 0], status[3, 0] = 3.0, 0.0, 0.21, 0
    est.update(own, Measurements(rng_m, bearing, sigma, world.sensor.bearing_sigma_rad, status))
    b = est.beliefs()
    assert np.linalg.norm(b.mean_m[3, 0] - fix) < 0.2
    assert np.linalg.norm(b.point_m[3, 0] - fix) < 0.3


def test_a_measurement_explained_only_by_a_nearly_weightless_particle_stays_finite(
        worlds) -> None:
    """The weights are scaled by the best likelihood, so their sum can be as small as the
    prior weight of the particle that explains the measurement: one of weight 1e-311 made
    1/Σw overflow and the weights NaN (a retreating pursuer at the edge of its cloud, met
    in `experiment phase2 --estimator particle`). Now that particle takes the weight."""
    world = worlds["open"]
    est = ParticleEstimator(world, np.random.default_rng(0), n_particles=8)
    own = _own(world)
    est.reset(own)
    t = int(np.flatnonzero((est.obs == 3) & (est.tgt == 0))[0])
    fix = own.position_m[3] + np.array([3.0, 0.0])
    est.active[t] = 8
    behind = own.position_m[3] - np.array([3.0, 0.0])  # seven particles behind the observer
    est.x[t], est.y[t] = behind
    est.x[t, 0], est.y[t, 0] = fix  # and one on the fix, nearly weightless
    est.w[t] = (1.0 - 1e-311) / 7
    est.w[t, 0] = 1e-311
    n = world.n_robots
    rng_m, bearing, sigma = (np.full((n, n), np.nan) for _ in range(3))
    status = np.full((n, n), 2, dtype=np.int8)
    np.fill_diagonal(status, 1)
    rng_m[3, 0], bearing[3, 0], sigma[3, 0], status[3, 0] = 3.0, 0.0, 0.21, 0
    meas = Measurements(rng_m, bearing, sigma, world.sensor.bearing_sigma_rad, status)
    w_ref = est.w[t].copy()
    restart = est._weigh(np.array([t]), own, meas)
    assert restart[t] == -1 and 0 < est._total[t] < 1e-300  # explained: no restart
    assert np.isfinite(est.w[t]).all() and est.w[t, 0] == pytest.approx(1.0)
    np.testing.assert_allclose(est.w[t].sum(), 1.0)
    weigh_pair_reference(est.map, world, est.x[t], est.y[t], w_ref, own.position_m[3], True,
                         3.0, 0.0)
    np.testing.assert_allclose(est.w[t], w_ref, rtol=1e-12, atol=1e-300)


def test_a_measured_pairs_count_follows_its_spread_as_the_reference_says(worlds) -> None:
    from robopursuit.estimation.particle import TIGHT_SPREAD_M, kernels

    world = worlds["classic"].with_overrides(estimation={"particle_count_seen": 32})
    est = _partly_active(_scrambled(world, 15, n_particles=64), 16)
    rng = np.random.default_rng(17)
    scale = rng.uniform(0.0, 3.0, len(est.obs)) * TIGHT_SPREAD_M  # tight to wide clouds
    est.x[:] = 5.5 + scale[:, None] * rng.standard_normal(est.x.shape)
    est.y[:] = 5.5 + scale[:, None] * rng.standard_normal(est.y.shape)
    counts = [int(kernels.seen_count(t, n, est.x, est.y, est.w, est.n_seen, TIGHT_SPREAD_M ** 2))
              for t, n in enumerate(est.active)]
    ref = [seen_count_reference(est.x[t, :n], est.y[t, :n], est.w[t, :n], est.n_seen, 64)
           for t, n in enumerate(est.active)]
    assert counts == ref
    assert min(counts) == 32 and max(counts) == 64 and len(set(counts)) > 2


def test_a_measured_pair_keeps_fewer_particles_and_grows_back_out_of_sight(worlds) -> None:
    world = worlds["open"].with_overrides(estimation={"particle_count_seen": 32})
    est = ParticleEstimator(world, np.random.default_rng(0))
    assert (est.n_particles, est.n_seen) == (128, 32)
    own = _own(world)
    est.reset(own)
    n = world.n_robots
    nan = np.full((n, n), np.nan)
    status = np.full((n, n), 2, dtype=np.int8)
    np.fill_diagonal(status, 1)
    seen = status.copy()
    seen[3, 0] = 0
    fix = own.position_m[0] - own.position_m[3]
    rng_m, bearing = nan.copy(), nan.copy()
    rng_m[3, 0], bearing[3, 0] = np.hypot(*fix), np.arctan2(fix[1], fix[0])
    t = int(np.flatnonzero((est.obs == 3) & (est.tgt == 0))[0])
    est.update(own, Measurements(rng_m, bearing, np.full((n, n), 0.2), 0.05, seen))
    assert est.active[t] == 32 and (np.delete(est.active, t) == 128).all()
    b = est.beliefs()
    assert (b.particle_weights[3, 0, 32:] == 0).all()
    np.testing.assert_allclose(b.particle_weights[3, 0].sum(), 1.0)
    np.testing.assert_array_equal(b.particles_m[3, 0, 32:64], b.particles_m[3, 0, :32])
    est.predict(own, DT)
    est.update(own, Measurements(nan, nan, nan, 0.05, status))
    assert est.active[t] == 128  # out of sight: all particles again, from those 32
    assert np.linalg.norm(est.beliefs().mean_m[3, 0] - own.position_m[0]) < 0.3


@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 2**31), sensor=SENSOR,
       which=st.sampled_from(["small", "open", "classic"]), board=st.booleans())
def test_weights_stay_a_distribution_and_beliefs_finite_over_long_runs(worlds, seed, sensor,
                                                                       which, board) -> None:
    """Robots wander with persistent random velocities and the odd respawn; dropouts up to
    60 %; with `board`, the board of a game nobody plays: pellets vanish at random
    (wherever the evader is) and pursuers are announced respawned at random. Every restart
    keeps the weights a distribution, never NaN."""
    world = worlds[which].with_overrides(sensor=sensor)
    est = ParticleEstimator(world, np.random.default_rng(seed), n_particles=32)
    pm = particle_map(world.arena)
    rng = np.random.default_rng(seed + 1)
    p = len(world.arena.pellets_m)
    left = np.ones(p + len(world.arena.power_pellets_m), dtype=bool)
    for k, (own, meas) in enumerate(wander(world, 1500, np.random.default_rng(seed))):
        if board:
            if rng.random() < 0.2 and left.any():
                left[rng.choice(np.flatnonzero(left))] = False
            respawned = (int(rng.integers(world.n_robots - 1)),) if rng.random() < 0.02 else ()
            meas = dataclasses.replace(meas, board=Board(left[:p].copy(), left[p:].copy(),
                                                         respawned))
        if k == 0:
            est.reset(own)
        else:
            est.predict(own, DT)
        est.update(own, meas)
        assert np.isfinite(est.w).all() and (est.w >= 0).all()
        np.testing.assert_allclose(est.w.sum(axis=1), 1.0, atol=1e-9)
        cells = (est.y / pm.cell_m).astype(int) * pm.nx + (est.x / pm.cell_m).astype(int)
        assert (pm.free_flat[cells] >= 0).all()
        if k % 50 == 0:
            b = est.beliefs()
            c = b.cov_m2
            det = c[..., 0, 0] * c[..., 1, 1] - c[..., 0, 1] * c[..., 1, 0]
            assert np.isfinite(b.mean_m).all() and np.isfinite(b.point_m).all()
            assert (c[..., 0, 0] > 0).all() and (det > 0).all()


def test_a_belief_emptied_by_negative_information_restarts_from_the_free_cells(worlds) -> None:
    world = worlds["open"].with_overrides(sensor={"dropout_prob": 0.0, "max_range_m": 1e9})
    est = ParticleEstimator(world, np.random.default_rng(1), n_particles=16)
    own = _own(world)
    est.reset(own)
    n = world.n_robots
    status = np.full((n, n), 3, dtype=np.int8)  # nobody seen, although everything in sight
    np.fill_diagonal(status, 1)
    nan = np.full((n, n), np.nan)
    est.update(own, Measurements(nan, nan, nan, 0.05, status))
    assert np.isfinite(est.w).all()
    np.testing.assert_allclose(est.w.sum(axis=1), 1.0)
    assert len(np.unique(est.x)) > 10  # spread out again, not the start positions
    # A lost pursuer's restart puts about half of its particles where the game respawns it
    # (the update above weighed them away again: in plain view, unseen), an evader's none.
    est._restart(np.arange(len(est.obs)), np.full(len(est.obs), FROM_FREE_CELLS), own, None)
    start = np.array([world.robots[j].start_m for j in est.tgt])
    at_start = (np.hypot(est.x - start[:, :1], est.y - start[:, 1:]) < 1e-5).mean(axis=1)
    pursuer = est.tgt != world.evader_index
    assert ((at_start[pursuer] > 0.2) & (at_start[pursuer] < 0.8)).all()  # 16 particles
    assert (at_start[~pursuer] < 0.1).all()


# -- particle beliefs ---------------------------------------------------------------------


def _particle_beliefs(seed: int = 0) -> Beliefs:
    rng = np.random.default_rng(seed)
    n, p = 3, 40
    parts = rng.uniform(0.2, 6.0, (n, n, p, 2))
    w = rng.random((n, n, p))
    w /= w.sum(-1, keepdims=True)
    mean = (w[..., None] * parts).sum(-2)
    return Beliefs(mean, np.zeros((n, n, 2)), np.broadcast_to(np.eye(2), (n, n, 2, 2)).copy(),
                   cell_m=1.0, particles_m=parts, particle_weights=w)


def test_particle_queries_are_weighted_sums_over_the_particles() -> None:
    b = _particle_beliefs()
    parts, w = b.particles_m[1], b.particle_weights[1]
    point, r = np.array([3.0, 2.5]), 1.7
    expect = (w * (np.linalg.norm(parts - point, axis=-1) < r)).sum(-1)
    np.testing.assert_allclose(b.prob_within(1, point, r), expect)
    a, c = np.array([1.0, 1.0]), np.array([4.0, 5.0])
    near = np.linalg.norm(parts - a, axis=-1) < np.linalg.norm(parts - c, axis=-1)
    np.testing.assert_allclose(b.prob_nearer(1, a, c), (w * near).sum(-1))
    mask = np.zeros((7, 7), bool)
    mask[2:4, 1:5] = True
    inside = mask[parts[..., 1].astype(int), parts[..., 0].astype(int)]
    np.testing.assert_allclose(b.prob_in_cells(1, mask), (w * inside).sum(-1))
    one = b.of(1, 2)
    assert one.prob_within(point, r) == pytest.approx(expect[2])
    s = b.samples(1, 4000)
    np.testing.assert_allclose(s.mean(axis=1), (w[..., None] * parts).sum(-2), atol=0.02)


def test_point_is_the_weighted_mean_in_the_heaviest_cell() -> None:
    one = np.array([[0.2, 0.2], [0.6, 0.4], [3.5, 3.5], [3.1, 3.9], [3.9, 3.2]])
    parts = np.broadcast_to(one, (2, 2, 5, 2)).copy()
    w = np.broadcast_to([0.3, 0.3, 0.1, 0.15, 0.15], (2, 2, 5)).copy()
    b = Beliefs(np.zeros((2, 2, 2)), np.zeros((2, 2, 2)), np.broadcast_to(np.eye(2),
                (2, 2, 2, 2)).copy(), cell_m=1.0, particles_m=parts, particle_weights=w)
    # Two modes: the cell [0, 1)² holds 0.6 and the cell [3, 4)² 0.4; the mean (1.5, 1.4)
    # lies between them where no particle is.
    np.testing.assert_allclose(b.point_m[0, 1], [0.4, 0.3])
    np.testing.assert_array_equal(b.point_m[1, 1], b.mean_m[1, 1])  # itself


def test_with_self_puts_a_robots_particles_on_itself() -> None:
    b = _particle_beliefs()
    own = OwnState(np.array([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]]), np.zeros((3, 2)))
    s = b.with_self(own)
    np.testing.assert_array_equal(s.particles_m[1, 1], np.full((40, 2), 2.0))
    np.testing.assert_array_equal(s.point_m[2, 2], [3.0, 3.0])
    np.testing.assert_array_equal(s.particles_m[0, 1], b.particles_m[0, 1])


def test_beliefs_covariance_is_the_particles_plus_the_kernel(worlds) -> None:
    world = worlds["small"]
    est = _scrambled(world, 11, n_particles=32)
    b = est.beliefs()
    o, t = est.obs[3], est.tgt[3]
    parts, w = b.particles_m[o, t], b.particle_weights[o, t]
    dev = parts - (w[:, None] * parts).sum(0)
    cov = np.einsum("k,ki,kj->ij", w, dev, dev) + np.eye(2) * particle_kernel_variance(parts, w)
    np.testing.assert_allclose(b.cov_m2[o, t], cov, rtol=1e-10)


def test_features_read_particle_beliefs_on_the_compiled_path(worlds) -> None:
    world = worlds["classic"]
    sim = Simulation(world.with_overrides(game={"time_limit_s": 3.0}), seed=4,
                     estimator="particle")
    rec = sim.reset(4)
    while not rec.done:
        rec = sim.step()
        for i in (0, world.evader_index):
            fm = FeatureMap(world, sim.navigation, i)
            obs = sim.observation(i)
            np.testing.assert_allclose(fm(obs), fm.reference(obs), rtol=1e-12, atol=1e-12)


# -- calibration of the lane model ------------------------------------------------------


def test_choice_weights_fit_recovers_the_luce_weights() -> None:
    rng = np.random.default_rng(0)
    w_true = np.array([1.0, 0.6, 0.15])
    layouts = np.array([[1, 2, 1], [1, 0, 1], [0, 2, 1], [1, 1, 1], [0, 1, 1]])
    avail = layouts[rng.integers(len(layouts), size=20000)]
    p = avail * w_true
    p /= p.sum(1, keepdims=True)
    chosen = (rng.random(len(p))[:, None] > p.cumsum(1)).sum(1)
    turn, back = fit_choice_weights(avail, chosen)
    assert turn == pytest.approx(w_true[TURN], rel=0.05)
    assert back == pytest.approx(w_true[REVERSE], rel=0.08)
    assert STRAIGHT == 0


def test_speed_model_fit_is_the_closed_form_ar1_of_the_deficit(worlds) -> None:
    world = worlds["small"]
    rng = np.random.default_rng(1)
    k, n = 500, world.n_robots
    top = np.array([r.max_speed_mps for r in world.robots])
    vel = np.zeros((k, n, 2))
    vel[..., 1] = rng.uniform(0, 1, (k, n)) * top
    resp = np.zeros((k, n), bool)
    resp[100, 0] = True  # the step into a respawn is no motion
    tau, sigma = fit_speed_model(world, [_trace(np.zeros_like(vel), vel,
                                                np.ones((k, n, n), bool), resp)])
    deficit = top - vel[..., 1]
    ok = ~resp[1:]
    a, b = deficit[:-1][ok], deficit[1:][ok]
    phi = (a * b).sum() / (a * a).sum()
    assert tau == pytest.approx(-DT / np.log(phi))
    assert sigma == pytest.approx(np.sqrt(((b - phi * a) ** 2).mean()) / DT)


def test_a_target_missed_where_it_was_believed_is_looked_for_everywhere(worlds) -> None:
    """A respawn: the evader keeps missing an eaten pursuer where it ate it. Each miss
    costs every particle the same dropout share, so only the evidence of the misses (0.05
    per step here, below `LOST_EVIDENCE` = 1e-6 after five) shows the target is gone."""
    world = worlds["classic"]
    est = ParticleEstimator(world, np.random.default_rng(2), n_particles=32)
    own = _own(world)
    est.reset(own)
    e = world.evader_index
    t = int(np.flatnonzero((est.obs == e) & (est.tgt == 0))[0])
    spot = own.position_m[e] + np.array([2.0, 0.0])  # in the evader's corridor
    est.x[t], est.y[t] = spot
    n = world.n_robots
    status = np.full((n, n), 4, dtype=np.int8)
    np.fill_diagonal(status, 1)
    nan = np.full((n, n), np.nan)
    for _ in range(4):
        est.update(own, Measurements(nan, nan, nan, 0.05, status))
        assert (est.x[t] == spot[0]).all()  # four misses: dropouts are still plausible
    est.update(own, Measurements(nan, nan, nan, 0.05, status))
    near = np.hypot(est.x[t] - spot[0], est.y[t] - spot[1]) < 1.0
    assert est.w[t][near].sum() < 0.05 and len(np.unique(est.x[t])) > 5


@pytest.mark.parametrize("line", ["particle_jump_prob = 0.9", "particle_board = 3"])
def test_a_bad_particle_key_stops_the_cli_with_status_2(tmp_path, capsys, line) -> None:
    from robopursuit.cli import main
    from tests.test_world import GOOD_MAP

    path = tmp_path / "bad.toml"
    path.write_text(GOOD_MAP + f"[estimation]\n{line}\n")
    assert main(["estimate", str(path), "--episodes", "1", "--estimator", "particle"]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and f"[estimation] {line.split()[0]}" in err
    assert "Traceback" not in err


# -- the board ----------------------------------------------------------------------------


def _board_world(worlds) -> World:
    return worlds["classic"].with_overrides(sensor={"dropout_prob": 0.2})


def _eaten_board(world: World, est: ParticleEstimator, rng: np.random.Generator,
                 respawned: tuple[int, ...] = ()) -> tuple[Board, int]:
    """A board a step after `est` last read one: a third of the pellets gone before, and
    one more eaten now (returned: its index in `PelletBoard` order)."""
    m = len(est._pellets.pellets_m)
    before = rng.random(m) > 1 / 3
    now = before.copy()
    eaten = int(rng.choice(np.flatnonzero(before)))
    now[eaten] = False
    est._left[:] = before
    p = len(world.arena.pellets_m)
    return Board(now[:p], now[p:], respawned), eaten


def test_the_boards_likelihood_is_the_floor_near_a_pellet_left_and_a_disc_about_one_eaten(
        ) -> None:
    from robopursuit.estimation.particle import BOARD_FLOOR, PelletBoard, board_log_reference

    board = PelletBoard(np.array([[1.5, 1.5], [3.5, 1.5], [3.6, 1.6]]), 0.35, 1.0, 6, 4)
    # A pellet's reach overlaps only the cells its bounding square touches.
    assert list(board.cell_list[board.cell_start[1 * 6 + 1]:board.cell_start[1 * 6 + 2]]) == [0]
    assert set(board.cell_list[board.cell_start[1 * 6 + 3]:board.cell_start[1 * 6 + 4]]) == {1, 2}
    x, y = np.array([1.5, 1.8, 1.9, 3.5]), np.array([1.5, 1.5, 1.5, 1.7])
    left = np.array([True, False, True])
    ll, nis = board_log_reference(board, x, y, left, np.empty(0, np.int64))
    # Strictly within 0.35 m of pellet 0 (left): the floor; 0.4 m away or by an eaten one: 1.
    np.testing.assert_allclose(ll, np.log([BOARD_FLOOR, BOARD_FLOOR, 1.0, BOARD_FLOOR]))
    np.testing.assert_array_equal(nis, 0.0)
    ll, nis = board_log_reference(board, x, y, left, np.array([1]))
    d2 = (x - 3.5) ** 2 + (y - 1.5) ** 2
    np.testing.assert_allclose(nis, d2 / (0.35 ** 2 / 4))  # the disc's variance r²/4 per axis
    np.testing.assert_allclose(ll, np.log([BOARD_FLOOR, BOARD_FLOOR, 1.0, BOARD_FLOOR])
                               - 0.5 * nis)


def test_weighing_with_the_board_matches_the_per_pair_reference(worlds) -> None:
    world = _board_world(worlds)
    est = _partly_active(_scrambled(world, 21), 22)
    own, meas = _random_measurements(world, 25)  # the evader in sight of one pursuer
    board, _ = _eaten_board(world, est, np.random.default_rng(24))
    meas = dataclasses.replace(meas, board=board)
    seen = meas.seen[est.obs, est.tgt]
    eats = est.tgt == world.evader_index
    assert (seen & eats).any() and (~seen & eats).any()
    left = est._pellets.left(board)
    eaten = np.flatnonzero(est._left & ~left)
    w_ref = est.w.copy()
    z_d = np.where(seen, meas.range_m[est.obs, est.tgt], 0.0)
    z_b = np.where(seen, meas.bearing_rad[est.obs, est.tgt], 0.0)
    obs_xy = np.ascontiguousarray(own.position_m[est.obs])
    restart = est._weigh(np.arange(len(est.obs)), own, meas)
    for t, n in enumerate(est.active):
        args = (est._pellets, left, eaten) if eats[t] else ()
        lo, tot = weigh_pair_reference(est.map, world, est.x[t, :n], est.y[t, :n],
                                       w_ref[t, :n], obs_xy[t], bool(seen[t]), z_d[t], z_b[t],
                                       *args)
        np.testing.assert_allclose([est._min_nis[t], est._total[t]], [lo, tot], rtol=1e-12)
        if eats[t] and not seen[t]:  # placed by the pellet: never lost, restarted only there
            assert restart[t] in (-1, FROM_PELLET)
    np.testing.assert_allclose(est.w, w_ref, rtol=1e-12, atol=1e-300)
    assert (restart[eats & ~seen] == FROM_PELLET).any()  # scrambled particles: far off


def test_restarts_at_a_respawn_and_at_an_eaten_pellet_match_the_reference(worlds) -> None:
    world = _board_world(worlds)
    est = _scrambled(world, 25, n_particles=64)
    own = _own(world)
    board, eaten = _eaten_board(world, est, np.random.default_rng(26))
    meas = dataclasses.replace(_random_measurements(world, 27)[1], board=board)
    pursuer = int(np.flatnonzero(est.tgt == 0)[0])
    evader = int(np.flatnonzero(est.tgt == world.evader_index)[0])
    pairs, modes = np.array([pursuer, evader]), np.array([FROM_RESPAWN, FROM_PELLET])
    states = [int(s) for s in est.stream]
    est._restart(pairs, modes, own, meas)
    pellet = est._pellets.pellets_m[eaten]
    for t, mode, centre in ((pursuer, FROM_RESPAWN, own.position_m[0]),
                            (evader, FROM_PELLET, pellet)):
        n = est.n_seen
        assert est.active[t] == n and (est.w[t, n:] == 0).all()
        raw, after = stream_words_reference(states[t], n * 3)
        assert int(est.stream[t]) == after
        got = restart_pair_reference(est.map, world, mode, raw.reshape(-1, 3), pellet, 0.0,
                                     0.0, est._starts[t], est.top_speed_mps[t], est._respawn[t])
        for a, b in zip((est.x, est.y, est.move, est.cell, est.speed, est.w), got,
                        strict=True):
            np.testing.assert_allclose(a[t, :n], b, rtol=0, atol=1e-12)
        spread = np.hypot(est.x[t, :n] - centre[0], est.y[t, :n] - centre[1])
        # At the start; about the pellet, σ = r/2 per axis of noise bounded by √6 σ.
        assert spread.max() <= (1e-12 if mode == FROM_RESPAWN else np.sqrt(12) * 0.35 / 2)


def test_one_update_call_is_the_stages_in_turn_with_the_board(worlds) -> None:
    """With an eaten pellet and a respawn on the board: respawned targets restart at their
    start first, then weigh, restart (at the pellet for an evader no particle explains),
    weigh again what did not restart from a measurement, resample — as one compiled pass."""
    import copy

    from robopursuit.estimation.particle import RESAMPLE_ESS, kernels

    world = _board_world(worlds)
    est = _partly_active(_scrambled(world, 28, n_particles=64), 29)
    est.constants = est.constants._replace(gate_nis=3.0)
    own, meas = _random_measurements(world, 30)
    board, _ = _eaten_board(world, est, np.random.default_rng(31), respawned=(1,))
    meas = dataclasses.replace(meas, board=board)
    stages = copy.deepcopy(est)
    est.update(own, meas)
    back = np.flatnonzero(stages.tgt == 1)
    stages._restart(back, np.full(len(back), FROM_RESPAWN), own, meas)
    stages._miss_log[back] = 0.0
    restart = stages._weigh(np.arange(len(est.obs)), own, meas)
    assert (restart == FROM_PELLET).any()
    todo = np.flatnonzero(restart >= 0)
    stages._restart(todo, restart[todo], own, meas)
    again = todo[restart[todo] != FROM_MEASUREMENT]
    stages._weigh(again, own, meas)
    kernels.resample(tuple(stages.particles), stages.target_counts(meas), RESAMPLE_ESS)
    np.testing.assert_array_equal(est.restarts, restart)
    for name in ("x", "y", "move", "cell", "speed", "w", "stream", "_miss_log", "active"):
        np.testing.assert_array_equal(getattr(est, name), getattr(stages, name), err_msg=name)
    np.testing.assert_array_equal(est._left, est._pellets.left(board))  # kept for the next


def test_a_pellet_left_on_the_board_says_where_the_evader_is_not(worlds) -> None:
    world = worlds["classic"]
    est = ParticleEstimator(world, np.random.default_rng(0), n_particles=2)
    own = _own(world)
    est.reset(own)
    t = int(np.flatnonzero((est.obs == 0) & (est.tgt == world.evader_index))[0])
    pellets = est._pellets.pellets_m
    far = np.hypot(*(pellets - own.position_m[0]).T) > 4  # both out of pursuer 0's sight
    a, b = np.flatnonzero(far)[:2]
    est.x[t], est.y[t] = pellets[[a, b], 0], pellets[[a, b], 1]
    est.w[t] = 0.5
    left = np.ones(len(pellets), dtype=bool)
    left[b] = False
    est._left[:] = left  # pellet b went earlier: nothing is eaten at this step
    p = len(world.arena.pellets_m)
    n = world.n_robots
    status = np.full((n, n), 3, dtype=np.int8)
    np.fill_diagonal(status, 1)
    nan = np.full((n, n), np.nan)
    est.update(own, Measurements(nan, nan, nan, 0.05, status, Board(left[:p], left[p:])))
    from robopursuit.estimation.particle import BOARD_FLOOR

    np.testing.assert_allclose(est.w[t], np.array([BOARD_FLOOR, 1.0]) / (1 + BOARD_FLOOR))


def test_the_board_places_the_evader_at_its_pellet_and_a_respawn_at_its_start(worlds) -> None:
    world = worlds["classic"]
    est = ParticleEstimator(world, np.random.default_rng(3))
    own = _own(world)
    est.reset(own)
    rng = np.random.default_rng(4)
    board, eaten = _eaten_board(world, est, rng, respawned=(2,))
    n = world.n_robots
    status = np.full((n, n), 3, dtype=np.int8)
    np.fill_diagonal(status, 1)
    nan = np.full((n, n), np.nan)
    est.update(own, Measurements(nan, nan, nan, 0.05, status, board))
    b = est.beliefs()
    pellet = est._pellets.pellets_m[eaten]
    e = world.evader_index
    others = [i for i in range(n) if i != e]
    # Every pursuer, wherever it is, now believes the evader at the pellet it ate ...
    assert (np.linalg.norm(b.mean_m[others, e] - pellet, axis=-1) < 0.25).all()
    assert (est.restarts[est.tgt == e] == FROM_PELLET).all()  # the start prior is far off
    # ... and everyone believes pursuer 2 at its start.
    start = np.asarray(world.robots[2].start_m)
    assert (np.linalg.norm(b.mean_m[[i for i in range(n) if i != 2], 2] - start, axis=-1)
            < 1e-9).all()


def test_a_filter_not_reading_the_board_is_the_filter_without_one(worlds) -> None:
    """``particle_board = false`` ignores the board: its beliefs are those of the same
    filter fed measurements without a board, step for step."""
    world = worlds["classic"].with_overrides(estimation={"particle_board": False})
    sim = Simulation(world, seed=5)
    a = ParticleEstimator(world, np.random.default_rng(6))
    b = ParticleEstimator(world, np.random.default_rng(6))
    rec = sim.reset(5)
    for k in range(200):
        if k:
            rec = sim.step()
            if rec.done:
                break
            a.predict(sim.own, DT)
            b.predict(sim.own, DT)
        else:
            a.reset(sim.own)
            b.reset(sim.own)
        assert rec.measurements.board is not None
        a.update(sim.own, rec.measurements)
        b.update(sim.own, dataclasses.replace(rec.measurements, board=None))
        np.testing.assert_array_equal(a.beliefs().particles_m, b.beliefs().particles_m)
        np.testing.assert_array_equal(a.beliefs().particle_weights,
                                      b.beliefs().particle_weights)
