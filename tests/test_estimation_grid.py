"""The grid filter: exact discretization, mass conservation, walls, negative information."""

from __future__ import annotations

import numpy as np
import pytest

from robopursuit.estimation import GridEstimator
from robopursuit.estimation.grid import axis_step_probabilities, grid_model
from robopursuit.sensors import Measurements, OwnState, measurements_from
from robopursuit.world import parse_world

#: A corridor seen end to end by the pursuer at its west end, with a branch north at x = 8
#: and one south at x = 4, both out of its sight.
CORNER_MAP = """
%%%%%%%%%%%%%
%%%%%%%%.%%%%
%%%%%%%% %%%%
%G    P     %
%%%% %%%%%%%%
%%%% %%%%%%%%
%%%%%%%%%%%%%
"""


@pytest.fixture(scope="module")
def corner():
    return parse_world(f'[arena]\ncell_m = 1.0\nmap = """{CORNER_MAP}"""\n', "<corner>")


@pytest.mark.parametrize("s", [0.05, 0.3, 1.0, 2.5])
def test_axis_step_probabilities_are_the_uniform_in_cell_gaussian_step(s: float) -> None:
    p = axis_step_probabilities(s)
    half = len(p) // 2
    rng = np.random.default_rng(0)
    u = rng.random(2_000_000)
    k = np.floor(u + s * rng.standard_normal(u.size)).astype(int)
    counts = np.bincount(k + half, minlength=len(p))[:len(p)] / u.size
    assert p.sum() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(p, p[::-1], atol=1e-15)
    np.testing.assert_allclose(p, counts, atol=2e-3)


def test_transition_conserves_mass_and_never_crosses_walls(worlds) -> None:
    arena = worlds["classic"].arena
    model = grid_model(arena)
    for sigma in (0.05, 0.4, 2.0):
        m = model.transition(sigma).tocoo()
        col = np.asarray(m.tocsr().sum(axis=0)).ravel()
        np.testing.assert_allclose(col, 1.0, atol=1e-12)
        cells = model.nav.free_cells
        manhattan = np.abs(cells[m.row] - cells[m.col]).sum(axis=1) * arena.cell_m
        assert (model.nav.distance_m[m.col, m.row] <= manhattan + 1e-6).all()
        assert (m.data > 0).all()
    # The wide kernel reaches cells behind walls, and those moves are the ones removed.
    wide = model.transition(2.0)
    assert wide.nnz < model.n_free * len(axis_step_probabilities(2.0 / arena.cell_m)) ** 2


def test_mass_is_conserved_and_never_on_a_wall(worlds) -> None:
    world = worlds["small"]
    est = GridEstimator(world)
    rng = np.random.default_rng(1)
    blocked = world.arena.blocked
    pos = np.array([r.start_m for r in world.robots], dtype=float)
    own = OwnState(pos, np.zeros_like(pos))
    est.reset(own)
    nav = est.model.nav
    for _ in range(150):
        step = rng.normal(0, 0.3, pos.shape)
        cand = pos + step
        ok = ~blocked[np.clip((cand[:, 1]).astype(int), 0, blocked.shape[0] - 1),
                      np.clip((cand[:, 0]).astype(int), 0, blocked.shape[1] - 1)]
        pos = np.where(ok[:, None], cand, pos)
        own = OwnState(pos.copy(), np.zeros_like(pos))
        meas = measurements_from(pos, world.sensor, world.arena.sight_edges_m,
                                 rng.standard_normal((2, len(pos), len(pos))),
                                 rng.random((len(pos), len(pos))))
        est.predict(own, 0.1)
        est.update(own, meas)
        b = est.beliefs()
        np.testing.assert_allclose(est.mass.sum(axis=1), 1.0, atol=1e-12)
        np.testing.assert_allclose(b.cell_mass.sum(axis=(2, 3)), 1.0, atol=1e-12)
        assert (b.cell_mass[:, :, nav.blocked] == 0).all()
        assert (est.mass >= 0).all() and np.isfinite(b.cov_m2).all()


def test_not_seeing_a_visible_cell_multiplies_it_by_the_dropout_probability(worlds) -> None:
    world = worlds["open"]  # max range 8 m, a few obstacles
    est = GridEstimator(world)
    n = world.n_robots
    pos = np.array([r.start_m for r in world.robots], dtype=float)
    own = OwnState(pos, np.zeros_like(pos))
    est.reset(own)
    nan = np.full((n, n), np.nan)
    status = np.full((n, n), 4, np.int8)  # nobody sees anybody
    np.fill_diagonal(status, 1)
    est.update(own, Measurements(nan, nan, nan, 0.05, status))
    model = est.model
    pair = int(np.flatnonzero((est.obs == 0) & (est.tgt == 1))[0])
    obs_cell = model.nav.cell_of(pos[0])
    d = np.hypot(*(model.centres_m - pos[0]).T)
    visible = (model.visibility[obs_cell] == 1.0) & (d < world.sensor.max_range_m - 1)
    hidden = d > world.sensor.max_range_m + 1
    m = est.mass[pair]
    assert visible.sum() > 10 and hidden.sum() > 10
    ratio = m[visible].mean() / m[hidden].mean()
    assert ratio == pytest.approx(world.sensor.dropout_prob, rel=1e-9)
    np.testing.assert_allclose(m[visible], m[visible][0])


def test_after_turning_a_corner_the_belief_stays_in_the_right_corridor(corner) -> None:
    world = corner
    est = GridEstimator(world)
    rng = np.random.default_rng(3)
    observer = np.array([1.5, 3.5])
    path = ([np.array([3.5 + 0.2 * k, 3.5]) for k in range(26)]
            + [np.array([8.5, 3.5 + 0.2 * k]) for k in range(1, 11)] + [np.array([8.5, 5.5])] * 30)
    north = np.zeros(world.arena.shape, bool)
    north[4:6, 8] = True  # the branch it went into
    south = np.zeros(world.arena.shape, bool)
    south[1:3, 4] = True  # the branch it passed
    p_north = []
    for k, target in enumerate(path):
        pos = np.stack([observer, target])
        own = OwnState(pos, np.zeros_like(pos))
        meas = measurements_from(pos, world.sensor, world.arena.sight_edges_m,
                                 rng.standard_normal((2, 2, 2)), rng.random((2, 2)))
        if k == 0:
            est.reset(own)
        else:
            est.predict(own, 0.1)
        est.update(own, meas)
        b = est.beliefs()
        p_north.append(float(b.prob_in_cells(0, north)[1]))
        if k >= 30:  # out of sight, round the corner (last seen at about k = 27)
            assert not meas.seen[0, 1]
            assert p_north[-1] > 0.95
            assert b.prob_in_cells(0, south)[1] < 0.01
    assert p_north[10] < 0.01  # while it was still in the corridor, seen
