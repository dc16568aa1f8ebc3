"""The loop's seam: `Simulation.step` is `decide`, `advance`, `learn`, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from robopursuit import Simulation, load_world
from robopursuit.simulation import CommandError


def _digest(rec) -> tuple[bytes, ...]:
    return (rec.positions_m.tobytes(), rec.velocities_mps.tobytes(), rec.rewards.tobytes(),
            rec.beliefs.mean_m.tobytes(), rec.measurements.range_m.tobytes())


@pytest.mark.parametrize("controller", ["directional", "learning"])
def test_decide_advance_learn_is_step(controller: str) -> None:
    world = load_world("small").with_overrides(pursuers={"controller": controller})
    a, b = Simulation(world, seed=3), Simulation(world, seed=3)
    for _ in range(60):
        ra = a.step({0: 1})
        commands = b.decide((0,))
        assert 0 not in commands and sorted(commands) == list(range(1, world.n_robots))
        commands[0] = 1
        rb = b.advance(commands)
        b.learn(rb)
        assert _digest(ra) == _digest(rb)
        if ra.done:
            break
    for ca, cb in zip(a.controllers, b.controllers, strict=True):
        learner = getattr(ca, "learner", None)
        if learner is not None:
            assert np.array_equal(learner.theta, cb.learner.theta)


def test_advance_needs_every_robot_and_checks_commands() -> None:
    sim = Simulation(load_world("small"), seed=0)
    with pytest.raises(CommandError, match="needs a command for every robot"):
        sim.advance({0: 1})
    commands = sim.decide()
    commands[1] = (np.nan, 0.0)
    with pytest.raises(CommandError, match="robot 1"):
        sim.advance(commands)
    assert sim.record is not None and sim.record.step == 0  # nothing moved


def test_learn_takes_the_current_record() -> None:
    sim = Simulation(load_world("small"), seed=0)
    first = sim.record
    rec = sim.advance(sim.decide())
    sim.learn(rec)
    with pytest.raises(ValueError, match="advance"):
        sim.learn(first)
