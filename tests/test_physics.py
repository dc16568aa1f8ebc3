"""Physics invariants: robots never leave the arena nor pass through a wall."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from robopursuit.navigation import MOVE_DIRECTIONS
from robopursuit.physics import Physics
from robopursuit.sight import segments_cross
from robopursuit.world import bundled_worlds, clearance_m

STEPS = 10_000


@pytest.mark.parametrize("name", sorted(bundled_worlds()))
@settings(max_examples=2, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), continuous=st.booleans())
def test_random_actions_never_leave_the_arena_or_cross_walls(worlds, name: str, seed: int,
                                                             continuous: bool) -> None:
    world = worlds[name]
    physics = Physics(world)
    rng = np.random.default_rng(seed)
    n = world.n_robots
    speeds = np.array([r.max_speed_mps for r in world.robots])
    radii = np.array([r.radius_m for r in world.robots])
    trail = np.empty((STEPS + 1, n, 2))
    trail[0] = physics.positions_m
    desired = np.zeros((n, 2))
    for t in range(STEPS):
        if t % 5 == 0:  # hold each random action for a few steps, so robots build up speed
            if continuous:
                desired = rng.uniform(-2, 2, (n, 2)) * speeds[:, None]  # often above top speed
            else:
                desired = MOVE_DIRECTIONS[rng.integers(0, 5, n)] * speeds[:, None]
        physics.step(desired, speeds)
        trail[t + 1] = physics.positions_m
    assert np.isfinite(trail).all()
    clearance = clearance_m(world.arena, trail.reshape(-1, 2)).reshape(STEPS + 1, n)
    # Chipmunk resolves a contact once shapes overlap: a robot may sink into a wall by at
    # most one substep's travel at top speed (plus the solver's slop), never further.
    sink = speeds.max() * world.physics.control_dt_s / world.substeps + 0.005
    assert (clearance >= radii - sink).all(), f"min clearance {clearance.min():.3f}"
    crossed = segments_cross(trail[:-1].reshape(-1, 2), trail[1:].reshape(-1, 2),
                             world.arena.sight_edges_m)
    assert not crossed.any()
    assert (np.linalg.norm(np.diff(trail, axis=0), axis=-1)
            <= speeds * world.physics.control_dt_s + 1e-6).all()


def test_motors_reach_the_desired_velocity_and_the_clamp_holds(worlds) -> None:
    world = worlds["open"]
    physics = Physics(world)
    n = world.n_robots
    speeds = np.full(n, 1.0)
    desired = np.tile([[0.0, 0.0]], (n, 1))
    desired[-1] = [1.0, 0.0]  # the evader, in open space, drives East
    for _ in range(20):
        physics.step(desired, speeds)
    assert physics.velocities_mps[-1] == pytest.approx([1.0, 0.0], abs=1e-3)
    physics.step(desired * 10, speeds)
    assert np.linalg.norm(physics.velocities_mps, axis=1).max() <= 1.0 + 1e-9


def test_place_teleports_and_stops(worlds) -> None:
    physics = Physics(worlds["small"])
    physics.step(np.ones((physics.world.n_robots, 2)), np.full(physics.world.n_robots, 2.0))
    physics.place(0, np.array([1.5, 1.5]))
    assert physics.positions_m[0] == pytest.approx([1.5, 1.5])
    assert physics.velocities_mps[0] == pytest.approx([0.0, 0.0])


def test_compiled_motor_forces_equal_the_array_formulation() -> None:
    """`_motor_forces` is the NumPy expression of the motor law, bit for bit."""
    from robopursuit.physics import _motor_forces, _over_limit
    rng = np.random.default_rng(11)
    for _ in range(200):
        n = int(rng.integers(1, 12))
        desired = rng.normal(scale=rng.choice([1e-14, 0.5, 5.0]), size=(n, 2))
        velocity = rng.normal(size=(n, 2))
        limit = rng.uniform(0.1, 3.0, size=n)
        gain = rng.uniform(0.5, 20.0, size=n)
        max_force = rng.uniform(0.1, 50.0, size=n)
        capped = desired * np.minimum(1.0, limit / np.maximum(
            np.hypot(desired[:, 0], desired[:, 1]), 1e-12))[:, None]
        force = (capped - velocity) * gain[:, None]
        force *= np.minimum(1.0, max_force / np.maximum(
            np.hypot(force[:, 0], force[:, 1]), 1e-12))[:, None]
        rows = rng.permutation(n + 1)[:n]
        out = np.zeros((n + 1, 2))
        _motor_forces(desired, velocity, limit, gain, max_force, rows, out)
        assert np.array_equal(out[rows], force)
        assert not out[np.setdiff1d(np.arange(n + 1), rows)].any()
        over = np.flatnonzero(np.hypot(velocity[:, 0], velocity[:, 1]) > limit)
        assert np.array_equal(_over_limit(velocity, limit), over)


def _pushing_into_walls(world, seed: int, steps: int) -> list[np.ndarray]:
    """Desired velocities well over the top speed, random: robots keep hitting walls."""
    rng = np.random.default_rng(seed)
    return [rng.uniform(-3.0, 3.0, (world.n_robots, 2)) for _ in range(steps)]


@pytest.mark.parametrize("name", ["open", "corridors"])
@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copy_continues_bit_for_bit_also_against_a_wall(worlds, name: str, how: str) -> None:
    """pymunk's own copy of a space loses each body's bias velocity (the last contact
    correction, applied on its next step): copies made in contact used to drift on their
    first step. Copied every few steps, with robots pressed into walls, and a respawn."""
    import copy
    import pickle

    world = worlds[name]
    limit = np.array([r.max_speed_mps for r in world.robots])
    for seed in range(3):
        desired = _pushing_into_walls(world, seed, 120)
        physics = Physics(world)
        copies: list[Physics] = []
        for k, d in enumerate(desired):
            if k % 9 == 0:
                copies.append(copy.deepcopy(physics) if how == "deepcopy"
                              else pickle.loads(pickle.dumps(physics)))
            if k == 50:
                physics.place(0, np.asarray(world.robots[0].start_m))
                for c in copies:
                    c.place(0, np.asarray(world.robots[0].start_m))
            physics.step(d, limit)
            for c in copies:
                c.step(d, limit)
                np.testing.assert_array_equal(c.positions_m, physics.positions_m)
                np.testing.assert_array_equal(c.velocities_mps, physics.velocities_mps)


def test_an_episode_does_not_depend_on_how_the_last_one_ended(worlds) -> None:
    """Each reset starts a new space: an episode ending against a wall leaves no cached
    contact or bias velocity behind for the next (this one ends with a robot pressed
    into a wall; the next episode used to start 1.8 mm off)."""
    world = worlds["open"]
    limit = np.array([r.max_speed_mps for r in world.robots])
    desired = _pushing_into_walls(world, 1, 60)
    used, fresh = Physics(world), Physics(world)
    for d in _pushing_into_walls(world, 0, 56):
        used.step(d, limit)
    used.reset()
    for d in desired:
        used.step(d, limit)
        fresh.step(d, limit)
        np.testing.assert_array_equal(used.positions_m, fresh.positions_m)


def test_robot_rows_are_read_alike_by_slice_and_by_index(worlds) -> None:
    """`_read` takes the robots' rows of pymunk's buffer as a slice when they are its first
    rows in order; the indexed read it replaces gives the same state."""
    world = worlds["classic"]
    physics = Physics(world)
    assert isinstance(physics._read_rows, slice)  # the bundled worlds' layout
    rng = np.random.default_rng(3)
    for _ in range(20):
        physics.step(rng.uniform(-2, 2, (world.n_robots, 2)), np.full(world.n_robots, 2.0))
    by_slice = physics.positions_m, physics.velocities_mps
    physics._read_rows = physics._rows
    physics._read()
    np.testing.assert_array_equal(physics.positions_m, by_slice[0])
    np.testing.assert_array_equal(physics.velocities_mps, by_slice[1])
