"""The controller contract (`robopursuit.contract`): a user's controller, what the loop
refuses, what an observation holds, what decisions report, and what is built once."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import robopursuit
from robopursuit.contract import (
    BeliefRow,
    Controller,
    ControllerContext,
    ControllerProtocol,
    Decision,
    Observation,
    Shared,
    check_controller,
)
from robopursuit.estimation import Beliefs, truth_beliefs
from robopursuit.estimation.grid import grid_model
from robopursuit.learning import LearningController
from robopursuit.navigation import Move, navigation_grid
from robopursuit.simulation import Simulation
from robopursuit.world import World

PACKAGE = Path(robopursuit.__file__).parent


class Towards(Controller):
    """Only `decide`: heads for where it believes the evader is (the example of docs/python.md)."""

    def decide(self, obs: Observation) -> np.ndarray:
        evader = self.ctx.world.evader_index
        return 2.0 * (obs.beliefs.point_m[evader] - obs.position_m)


def test_a_controller_with_only_decide_plays_with_the_defaults(small: World) -> None:
    sim = Simulation(small, controllers={0: Towards})  # a class: built with the context
    c = sim.controllers[0]
    assert isinstance(c, Towards) and isinstance(c, ControllerProtocol)
    assert c.ctx.index == 0 and c.ctx.navigation is sim.navigation
    assert c.learns is False and c.uses_truth is False and c.last_decision is None
    assert isinstance(c.rng, np.random.Generator)  # the default reset kept the generator
    result = sim.run_episode(seed=3)
    assert result.steps > 0
    assert all(rec_decision is None for rec_decision in sim.record.decisions[:1])
    # The same controller as an instance built by hand, and the same episode.
    ctx = ControllerContext(small, navigation_grid(small.arena), 0)
    again = Simulation(small, controllers={0: Towards(ctx)}).run_episode(seed=3)
    assert again == result


def test_learns_follows_feedback_unless_declared() -> None:
    class Learner(Towards):
        def feedback(self, reward: float, obs: Observation, done: bool) -> None:
            self.seen = getattr(self, "seen", 0) + 1

    class Frozen(Learner):
        learns = False

    assert Towards.learns is False and Learner.learns is True and Frozen.learns is False

    class Later(Frozen):  # a declared value is inherited
        pass

    assert Later.learns is False


def test_feedback_reaches_learners_only(small: World) -> None:
    class Counter(Towards):
        def feedback(self, reward: float, obs: Observation, done: bool) -> None:
            self.calls = getattr(self, "calls", 0) + 1

    sim = Simulation(small, controllers={0: Counter})
    sim.step()
    sim.step()
    assert sim.controllers[0].calls == 2


def test_a_controller_without_decide_cannot_be_built(small: World) -> None:
    class NoDecide(Controller):
        pass

    with pytest.raises(TypeError, match="decide"):
        NoDecide()
    with pytest.raises(TypeError, match="decide"):
        Simulation(small, controllers={0: NoDecide})


def test_an_object_missing_part_of_the_contract_is_refused_naming_it(small: World) -> None:
    class Loose:  # the old duck type: no learns, no last_decision
        uses_truth = False

        def reset(self, rng: np.random.Generator) -> None:
            pass

        def decide(self, obs: Observation) -> int:
            return int(Move.STAY)

        def feedback(self, reward: float, obs: Observation, done: bool) -> None:
            pass

    with pytest.raises(TypeError, match=r"robot 1 \(pursuer_1\).*Loose lacks.*learns.*"
                                        r"last_decision.*Subclass robopursuit.Controller"):
        Simulation(small, controllers={1: Loose()})
    with pytest.raises(TypeError, match="decide"):
        check_controller(object(), "robot 0")
    # With every member it is accepted, subclass or not.
    Loose.learns, Loose.last_decision = False, None
    assert check_controller(Loose(), "robot 0") is not None
    Simulation(small, controllers={1: Loose()}).step()


@pytest.mark.parametrize("estimator", ["ukf", "grid", "particle"])
def test_an_observation_holds_its_robots_row_only(small: World, estimator: str) -> None:
    sim = Simulation(small, estimator=estimator, seed=2)
    for _ in range(3):
        sim.step()
    batch = sim.record.beliefs
    n = small.n_robots
    for i in range(n):
        obs = sim.observation(i)
        row = obs.beliefs
        assert isinstance(row, BeliefRow) and row.observer == i and row.n == n
        np.testing.assert_array_equal(row.mean_m, batch.mean_m[i])
        np.testing.assert_array_equal(row.cov_m2, batch.cov_m2[i])
        np.testing.assert_array_equal(row.point_m, batch.point_m[i])
        np.testing.assert_array_equal(row.age_s, batch.age_s[i])
        # Nothing in the observation is another robot's belief: no batch, and every
        # belief array is this robot's row (targets first, no observer axis).
        for value in (*vars(obs).values(), *row):
            assert not isinstance(value, Beliefs)
        for name, whole in [("mean_m", batch.mean_m), ("velocity_mps", batch.velocity_mps),
                            ("cov_m2", batch.cov_m2), ("age_s", batch.age_s),
                            ("cell_mass", batch.cell_mass), ("particles_m", batch.particles_m),
                            ("particle_weights", batch.particle_weights)]:
            mine = getattr(row, name)
            assert (mine is None) == (whole is None)
            if whole is not None:
                assert mine.shape == whole.shape[1:]
                np.testing.assert_array_equal(mine, whole[i])
        # The row answers the batch's questions for its observer, to the bit.
        point = obs.position_m
        np.testing.assert_array_equal(row.prob_within(point, 2.0),
                                      batch.prob_within(i, point, 2.0))
        np.testing.assert_array_equal(row.prob_nearer(point, point + 1.0),
                                      batch.prob_nearer(i, point, point + 1.0))
        cells = np.zeros(small.arena.shape, dtype=bool)
        cells[: cells.shape[0] // 2] = True
        np.testing.assert_array_equal(row.prob_in_cells(cells), batch.prob_in_cells(i, cells))
        np.testing.assert_array_equal(row.samples(16), batch.samples(i, 16))
        assert row.age_of(0) == batch.age_of(i, 0)


def test_a_hand_built_observation_keeps_only_its_row(small: World) -> None:
    n = small.n_robots
    pos = np.arange(2 * n, dtype=float).reshape(n, 2) + 1.0
    beliefs = truth_beliefs(pos, np.zeros((n, 2)))
    obs = Observation(1, "pursuer", pos[1], np.zeros(2), beliefs, np.ones(1, bool),
                      np.ones(0, bool), np.zeros(n), 1.0, 0.0)
    assert isinstance(obs.beliefs, BeliefRow) and obs.beliefs.mean_m.shape == (n, 2)
    np.testing.assert_array_equal(obs.believed_position(2), pos[2])


def test_truth_is_fed_as_declared(small: World) -> None:
    class Seer(Towards):
        uses_truth = True

    world = small.with_overrides(sensor={"dropout_prob": 1.0})  # beliefs never see
    sim = Simulation(world, controllers={0: Seer}, seed=0)
    sim.step()
    assert sim.fed_truth == (True,) + (False,) * (world.n_robots - 1)
    e = world.evader_index
    np.testing.assert_array_equal(sim.observation(0).beliefs.mean_m[e], sim.record.positions_m[e])
    assert not np.array_equal(sim.observation(1).beliefs.mean_m[e], sim.record.positions_m[e])


def test_decisions_are_reported_as_dataclasses(small: World) -> None:
    world = small.with_overrides(pursuers={"controller": "learning"})
    sim = Simulation(world, seed=1)
    rec = sim.step()
    for i, d in enumerate(rec.decisions):
        if world.robots[i].role == "pursuer":
            assert isinstance(d, Decision) and d.behavior in world.params["behaviors"]["pursuer"]
            assert set(d.q) == set(world.params["behaviors"]["pursuer"])
            assert d.td_error is None and d.epsilon is not None
        else:
            assert d is None  # a baseline reports no decision
    with pytest.raises(AttributeError):
        rec.decisions[0].behavior = "x"  # frozen


def test_pursuers_of_one_simulation_share_a_learner_and_no_other(small: World) -> None:
    world = small.with_overrides(pursuers={"controller": "learning"},
                                 learning={"share_pursuers": True})
    a, b = Simulation(world), Simulation(world)
    pa = [a.controllers[i] for i in world.pursuer_indices]
    pb = [b.controllers[i] for i in world.pursuer_indices]
    assert all(isinstance(c, LearningController) for c in pa + pb)
    assert pa[0].learner is pa[1].learner
    assert pa[0].learner is not pb[0].learner  # shared through each simulation's Shared
    shared = Shared()
    assert shared.get("k", list) is shared.get("k", dict)


def test_one_navigation_grid_per_arena_content(worlds: dict[str, World]) -> None:
    small = worlds["small"]
    other = small.with_overrides(pursuers={"controller": "random"})  # a new Arena object
    assert other.arena is not small.arena
    assert navigation_grid(other.arena) is navigation_grid(small.arena)
    assert navigation_grid(worlds["classic"].arena) is not navigation_grid(small.arena)
    assert Simulation(small).navigation is Simulation(other).navigation
    assert grid_model(other.arena) is grid_model(small.arena)
    assert grid_model(small.arena).nav is navigation_grid(small.arena)


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = set()
    for node in ast.walk(tree):  # lazy imports inside functions count too
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return names


@pytest.mark.parametrize("module", ["contract", "features", "behaviors", "learning"])
def test_the_stages_below_controllers_do_not_import_it(module: str) -> None:
    imports = _imports(PACKAGE / f"{module}.py")
    assert "robopursuit.controllers" not in imports
    assert "robopursuit.simulation" not in imports
