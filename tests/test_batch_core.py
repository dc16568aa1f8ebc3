"""The batched core against `Simulation`: bit for bit at B = 1, to 1e-9 m when tiled."""

from __future__ import annotations

import numpy as np
import pytest

from robopursuit import Simulation, load_world
from robopursuit.batch import BatchSimulation, batch_bytes
from robopursuit.batch.kernels import _hypot
from robopursuit.world import WorldError


def _same(rec, sim_rec, k: int) -> None:
    """World k of a batch record equals a single simulation's record, bit for bit."""
    for got, want in ((rec.positions_m[k], sim_rec.positions_m),
                      (rec.velocities_mps[k], sim_rec.velocities_mps),
                      (rec.desired_velocity_mps[k], sim_rec.desired_velocity_mps),
                      (rec.moves[k], sim_rec.moves),
                      (rec.range_m[k], sim_rec.measurements.range_m),
                      (rec.bearing_rad[k], sim_rec.measurements.bearing_rad),
                      (rec.status[k], sim_rec.measurements.status),
                      (rec.mean_m[k], sim_rec.beliefs.mean_m),
                      (rec.cov_m2[k], sim_rec.beliefs.cov_m2),
                      (rec.point_m[k], sim_rec.beliefs.point_m),
                      (rec.age_s[k], sim_rec.beliefs.age_s),
                      (rec.rewards[k], sim_rec.rewards),
                      (rec.pellets_left[k], sim_rec.pellets_left),
                      (rec.scared_s[k], sim_rec.scared_s)):
        np.testing.assert_array_equal(got, want)
    assert rec.step[k] == sim_rec.step and rec.time_s[k] == sim_rec.time_s


@pytest.mark.parametrize(("world", "estimator"), [("small", "truth"), ("small", "raw"),
                                                  ("classic", "ukf"), ("small", "particle")])
def test_one_world_is_simulation_bit_for_bit(world: str, estimator: str) -> None:
    """Every stage (physics, game, sensing, estimation, ages, baselines) of B = 1, step by
    step through a whole episode and into the next (a reset without a seed)."""
    w = load_world(world)
    batch = BatchSimulation(w, 1, seeds=[7], estimator=estimator)
    sim = Simulation(w, seed=7, estimator=estimator)
    _same(batch.record, sim.record, 0)
    for _episode in range(2):
        for _ in range(2000):
            rec, want = batch.step(), sim.step()
            _same(rec, want, 0)
            if want.done:
                assert rec.done[0] and rec.score[0] == want.game.score
                break
        else:
            pytest.fail("the episode did not end")
        batch.reset(seeds=[sim.seed + 1])
        sim.reset()
        _same(batch.record, sim.record, 0)


def test_tiled_worlds_agree_with_simulation_for_100_steps() -> None:
    w = load_world("classic")
    seeds = [3, 4, 5, 6, 7]
    batch = BatchSimulation(w, len(seeds), seeds=seeds, estimator="ukf", n_spaces=2)
    sims = [Simulation(w, seed=s, estimator="ukf") for s in seeds]
    for _ in range(100):
        rec = batch.step()
        for k, sim in enumerate(sims):
            if sim.record.done:
                continue
            want = sim.step()
            assert np.abs(rec.positions_m[k] - want.positions_m).max() <= 1e-9
        if rec.done.any():
            batch.reset(worlds=rec.done)


def test_same_seeds_same_steps_and_lone_resets() -> None:
    def run() -> list[bytes]:
        batch = BatchSimulation("small", 3, seeds=[1, 2, 3], estimator="ukf")
        out = []
        for t in range(60):
            rec = batch.step()
            if t == 10:
                rec = batch.reset(seeds=[9], worlds=[1])
                assert rec.step.tolist() == [11, 0, 11]
            elif rec.done.any():
                rec = batch.reset(worlds=rec.done)
            out.append(rec.positions_m.tobytes() + rec.mean_m.tobytes())
        return out

    assert run() == run()


def test_commands_are_checked_naming_the_world() -> None:
    batch = BatchSimulation("small", 2, driven=[0], estimator="truth")
    with pytest.raises(ValueError, match="world 1, robot 0: move 7"):
        batch.step(np.array([[1], [7]]))
    with pytest.raises(ValueError, match="world 0, robot 0: velocity"):
        batch.step(np.array([[[np.nan, 0.0]], [[0.0, 0.0]]]))
    with pytest.raises(ValueError, match=r"\(2, 1\) integer array"):
        batch.step(np.zeros((2, 3)))
    rec = batch.step(np.array([[3], [0]]))
    assert rec.moves[:, 0].tolist() == [3, 0]


def test_a_finished_world_must_be_reset() -> None:
    batch = BatchSimulation("small", 2, estimator="truth")
    while not batch.done.any():
        batch.step()
    with pytest.raises(RuntimeError, match="episode is over"):
        batch.step()
    batch.reset(worlds=batch.done)
    batch.step()


def test_controllers_without_a_kernel_are_refused() -> None:
    with pytest.raises(ValueError, match=r"pursuer_0.*'learning' has no batched kernel"):
        BatchSimulation("small", 2, controllers={0: "learning"})


def test_the_memory_budget_refuses_with_the_figure(monkeypatch: pytest.MonkeyPatch) -> None:
    w = load_world("classic")
    assert batch_bytes(w, 1024, "ukf") <= 2 * 2**30
    monkeypatch.setenv("ROBOPURSUIT_BATCH_BUDGET_MB", "1")
    with pytest.raises(WorldError, match=r"64 worlds .* would take about \d+ MiB"):
        BatchSimulation(w, 64, estimator="ukf")


def test_lane_keeping_hypot_is_pythons() -> None:
    import math

    rng = np.random.default_rng(0)
    for x, y in rng.uniform(-3, 3, (20000, 2)).tolist():
        assert _hypot(x, y) == math.hypot(x, y)


def test_threads_and_spaces_do_not_change_a_bit() -> None:
    """130 worlds in 3 pymunk spaces, stepped in 2 threads or in 1: the same steps."""
    def run(threads: int) -> list[bytes]:
        batch = BatchSimulation("small", 130, estimator="ukf", driven=[0], n_threads=threads)
        assert batch.physics.n_spaces == 3
        rng = np.random.default_rng(0)
        out = []
        for _ in range(25):
            rec = batch.step(rng.integers(0, 5, (130, 1)))
            out.append(rec.positions_m.tobytes() + rec.mean_m.tobytes() + rec.rewards.tobytes())
            if rec.done.any():
                batch.reset(worlds=rec.done)
        batch.close()
        return out

    assert run(2) == run(1)
