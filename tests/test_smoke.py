"""Every bundled world loads and plays an episode to its end."""

from __future__ import annotations

import pytest

from robopursuit import Simulation
from robopursuit.world import bundled_worlds


@pytest.mark.parametrize("name", sorted(bundled_worlds()))
def test_every_bundled_world_plays_an_episode(name: str, worlds) -> None:
    world = worlds[name]
    sim = Simulation(world, seed=3)
    result = sim.run_episode(seed=3)
    assert result.outcome in ("captured", "cleared", "timeout")
    assert 0 < result.steps <= round(world.game.time_limit_s / world.physics.control_dt_s)
    assert 0 <= result.pellets_eaten <= result.pellets_total == len(world.arena.pellets_m)
