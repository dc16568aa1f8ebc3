"""Features φ(s): every entry in [0, 1] over random states and beliefs (hypothesis), the
batched belief → cell distribution against a per-sample reference, and closed cases."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from robopursuit.contract import BeliefRow, Observation
from robopursuit.estimation import Beliefs, truth_beliefs
from robopursuit.features import FEATURE_NAMES, FeatureMap, antithetic_samples, map_tables
from robopursuit.navigation import NavigationGrid


@pytest.fixture(scope="module")
def nav_by_world(worlds):
    return {name: NavigationGrid(w.arena) for name, w in worlds.items()}


def _random_state(world, nav, rng, grid: bool):
    """Random true positions on free cells, and random (possibly wild) beliefs."""
    n = world.n_robots
    cells = rng.integers(nav.n_free, size=n)
    pos = nav.free_centres_m[cells] + rng.uniform(-0.3, 0.3, size=(n, 2)) * nav.cell_m
    scale = max(world.arena.width_m, world.arena.height_m)
    mean = rng.uniform(-0.5 * scale, 1.5 * scale, size=(n, n, 2))
    a = rng.normal(size=(n, n, 2, 2)) * rng.choice([1e-6, 0.3, 3.0, 30.0], size=(n, n, 1, 1))
    cov = a @ np.swapaxes(a, -1, -2)
    vel = rng.normal(scale=2.0, size=(n, n, 2))
    mass = None
    if grid:
        ny, nx = world.arena.shape
        mass = rng.exponential(size=(n, n, ny, nx)) * (rng.random((n, n, 1, 1)) < 0.8)
        mass /= np.maximum(mass.sum(axis=(-2, -1), keepdims=True), 1e-300)
    beliefs = Beliefs(mean, vel, cov, mass, world.arena.cell_m)
    pellets = rng.random(len(world.arena.pellets_m)) < rng.random()
    power = rng.random(len(world.arena.power_pellets_m)) < 0.5
    scared = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(0, 1.5 * world.game.scared_time_s,
                                                            size=n))
    return pos, beliefs, pellets, power, scared


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), name=st.sampled_from(["small", "classic", "open",
                                                             "corridors"]),
       grid=st.booleans())
def test_every_feature_is_in_unit_interval(worlds, nav_by_world, seed, name, grid) -> None:
    world, nav = worlds[name], nav_by_world[name]
    rng = np.random.default_rng(seed)
    pos, beliefs, pellets, power, scared = _random_state(world, nav, rng, grid)
    for i, robot in enumerate(world.robots):
        fm = FeatureMap(world, nav, i)
        obs = Observation(i, robot.role, pos[i], rng.normal(size=2), beliefs, pellets, power,
                          scared, robot.max_speed_mps, float(rng.uniform(0, 100)))
        phi = fm(obs)
        assert phi.shape == (len(fm.names),) and phi.dtype == np.float64
        assert np.all(np.isfinite(phi))
        assert np.all((phi >= 0.0) & (phi <= 1.0)), dict(zip(fm.names, phi, strict=True))
        assert fm.names[-1] == "bias" and phi[-1] == 1.0


def test_names_per_role(small, nav_by_world) -> None:
    nav = nav_by_world["small"]
    assert FeatureMap(small, nav, small.pursuer_indices[0]).names == FEATURE_NAMES["pursuer"]
    assert FeatureMap(small, nav, small.evader_index).names == FEATURE_NAMES["evader"]
    for names in FEATURE_NAMES.values():
        assert len(set(names)) == len(names) and names[-1] == "bias"


def _reference_cell_weights(nav, beliefs, observer, targets, samples):
    """Per-sample reference: each sample's cell looked up one at a time."""
    out = np.zeros((len(targets), nav.n_free))
    for k, j in enumerate(targets):
        chol = np.linalg.cholesky(beliefs.cov_m2[observer, j] + np.eye(2) * 1e-12)
        for z in samples:
            p = beliefs.mean_m[observer, j] + chol @ z
            out[k, int(nav.cell_of(p))] += 1.0 / len(samples)
    return out


def test_cell_weights_match_the_per_sample_reference(worlds, nav_by_world) -> None:
    world, nav = worlds["classic"], nav_by_world["classic"]
    rng = np.random.default_rng(7)
    _, beliefs, *_ = _random_state(world, nav, rng, grid=False)
    samples = antithetic_samples(64)
    tables = map_tables(world, nav)
    targets = np.array([0, 2, 4])
    fast = tables.cell_weights(BeliefRow.from_beliefs(beliefs, 1), targets, samples)
    ref = _reference_cell_weights(nav, beliefs, 1, targets, samples)
    # A sample exactly on a cell border may land either side between the two Choleskys.
    assert np.abs(fast - ref).sum(axis=1).max() <= 2.0 / len(samples) + 1e-12
    np.testing.assert_allclose(fast.sum(axis=1), 1.0)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), name=st.sampled_from(["small", "classic", "open",
                                                             "corridors"]))
def test_compiled_features_equal_the_numpy_formulation_bit_for_bit(worlds, nav_by_world, seed,
                                                                   name) -> None:
    """Gaussian beliefs: the kernels give exactly what `FeatureMap.reference` gives."""
    world, nav = worlds[name], nav_by_world[name]
    rng = np.random.default_rng(seed)
    pos, beliefs, pellets, power, scared = _random_state(world, nav, rng, grid=False)
    tables = map_tables(world, nav)
    everyone = np.arange(world.n_robots)
    for i, robot in enumerate(world.robots):
        fm = FeatureMap(world, nav, i)
        obs = Observation(i, robot.role, pos[i], rng.normal(size=2), beliefs, pellets, power,
                          scared, robot.max_speed_mps, 1.0)
        assert np.array_equal(fm(obs), fm.reference(obs)), robot.role
        row = BeliefRow.from_beliefs(beliefs, i)
        assert np.array_equal(tables.cell_weights(row, everyone, fm.samples),
                              tables.gaussian_reference(row, everyone, fm.samples))


def test_compiled_features_equal_the_numpy_formulation_along_an_episode(worlds) -> None:
    """The same along a real episode (UKF beliefs, pellets eaten, scared pursuers), on a
    crowded world too (19 teammates, so products of many probabilities)."""
    from robopursuit import Simulation
    classic = worlds["classic"]
    nav = NavigationGrid(classic.arena)
    evader_cell = nav.cell_of(np.asarray(classic.robots[classic.evader_index].start_m))
    far = nav.free_centres_m[nav.distance_m[evader_cell] >= 4 * nav.cell_m]
    starts = far[np.linspace(0, len(far) - 1, 19).round().astype(int)]
    crowded = classic.with_overrides(pursuers={"count": 19, "starts": starts.tolist()})
    for world in (classic, crowded):
        sim = Simulation(world, seed=4, estimator="ukf")
        rec = sim.record
        maps = [FeatureMap(world, sim.navigation, i) for i in range(world.n_robots)]
        while not rec.done and rec.step < 150:
            for i, fm in enumerate(maps):
                obs = sim.observation(i)
                assert np.array_equal(fm(obs), fm.reference(obs)), (world.name, rec.step, i)
            rec = sim.step()


def test_grid_beliefs_are_summed_exactly(worlds, nav_by_world) -> None:
    world, nav = worlds["small"], nav_by_world["small"]
    rng = np.random.default_rng(3)
    _, beliefs, *_ = _random_state(world, nav, rng, grid=True)
    tables = map_tables(world, nav)
    w = tables.cell_weights(BeliefRow.from_beliefs(beliefs, 0), np.array([1]),
                            antithetic_samples(64))[0]
    mass = beliefs.cell_mass[0, 1]
    free = mass[nav.free_cells[:, 0], nav.free_cells[:, 1]]
    if free.sum() > 0:
        np.testing.assert_allclose(w, free / free.sum())


def test_known_situation_with_exact_beliefs(small, nav_by_world) -> None:
    """Truth beliefs: the probabilities become indicators we can work out by hand."""
    nav = nav_by_world["small"]
    p0, p1 = small.pursuer_indices[:2]
    e = small.evader_index
    pos = np.array([r.start_m for r in small.robots], dtype=float)
    # Put the evader one cell from pursuer 0, and pursuer 1 far away.
    c0 = nav.cell_of(pos[p0])
    step = next(c for c in nav.neighbours[c0][1:] if c >= 0)
    pos[e] = nav.free_centres_m[step]
    pos[p0] = nav.free_centres_m[c0]
    far = int(np.argmax(nav.distance_m[c0]))
    pos[p1] = nav.free_centres_m[far]
    n = small.n_robots
    beliefs = truth_beliefs(pos, np.zeros((n, 2)))
    obs = Observation(p0, "pursuer", pos[p0], np.zeros(2), beliefs,
                      np.ones(len(small.arena.pellets_m), bool),
                      np.zeros(len(small.arena.power_pellets_m), bool), np.zeros(n), 2.0, 0.0)
    phi = dict(zip(FEATURE_NAMES["pursuer"], FeatureMap(small, nav, p0)(obs), strict=True))
    assert phi["evader_near"] == 1.0 and phi["evader_reach"] == 1.0
    assert phi["teammate_nearer"] == 0.0 and phi["teammate_near_me"] == 0.0
    assert phi["evader_in_sight"] == 1.0 and phi["evader_lost"] == 0.0
    assert phi["evader_near_power"] == 0.0 and phi["scared"] == 0.0
    assert phi["pellets_left"] == 1.0
    # Seen from pursuer 1, the teammate (pursuer 0) is nearer the evader.
    obs1 = Observation(p1, "pursuer", pos[p1], np.zeros(2), beliefs, obs.pellets_left,
                       obs.power_left, obs.scared_s, 2.0, 0.0)
    phi1 = dict(zip(FEATURE_NAMES["pursuer"], FeatureMap(small, nav, p1)(obs1), strict=True))
    assert phi1["teammate_nearer"] == 1.0 and phi1["evader_near"] == 0.0
    # The evader: pursuer 0 is one cell away, and not scared.
    obse = Observation(e, "evader", pos[e], np.zeros(2), beliefs, obs.pellets_left,
                       obs.power_left, obs.scared_s, 2.0, 0.0)
    phie = dict(zip(FEATURE_NAMES["evader"], FeatureMap(small, nav, e)(obse), strict=True))
    assert phie["danger_near"] == 1.0 and phie["prey_reachable"] == 0.0
    scared = np.zeros(n)
    scared[list(small.pursuer_indices)] = small.game.scared_time_s
    obse = Observation(e, "evader", pos[e], np.zeros(2), beliefs, obs.pellets_left,
                       obs.power_left, scared, 2.0, 0.0)
    phie = dict(zip(FEATURE_NAMES["evader"], FeatureMap(small, nav, e)(obse), strict=True))
    assert phie["danger_near"] == 0.0 and phie["prey_near"] == 1.0 and phie["scared"] == 1.0
    assert phie["prey_reachable"] == 1.0


def test_features_are_deterministic_and_consume_no_randomness(small, nav_by_world) -> None:
    nav = nav_by_world["small"]
    rng = np.random.default_rng(11)
    pos, beliefs, pellets, power, scared = _random_state(small, nav, rng, grid=False)
    fm = FeatureMap(small, nav, 0)
    obs = Observation(0, "pursuer", pos[0], np.zeros(2), beliefs, pellets, power, scared, 2.0,
                      0.0)
    np.testing.assert_array_equal(fm(obs), fm(obs))
