"""One controller assembly: every path that names ``learning`` for any subset of pursuers
of a world that shares their parameters builds exactly one learner."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from robopursuit.assembly import build_controller, build_controllers
from robopursuit.contract import ControllerContext, Shared
from robopursuit.envs.opponents import build_simulation
from robopursuit.experiments.episodes import pairing_simulation
from robopursuit.learning import LearnerTeam, LearningController
from robopursuit.navigation import Move, navigation_grid
from robopursuit.scenario import load_scenario
from robopursuit.simulation import Simulation
from robopursuit.usercode import CheckedController, FunctionController
from robopursuit.world import World, WorldError, load_world


def learners_of_pursuers(sim: Simulation) -> set[int]:
    """The distinct learners the simulation's learning pursuers use (by identity)."""
    return {id(c.learner) for i, c in enumerate(sim.controllers)
            if i in sim.world.pursuer_indices and isinstance(c, LearningController)}


def world_with(pursuers: str) -> World:
    w = load_world("small").with_overrides(pursuers={"controller": pursuers})
    assert w.params["learning"]["share_pursuers"] and len(w.pursuer_indices) == 2
    return w


@pytest.mark.parametrize("world_controller", ["learning", "directional"])
@pytest.mark.parametrize("named", [(0,), (1,), (0, 1)])
def test_simulation_names_learning_for_any_subset(world_controller: str,
                                                  named: tuple[int, ...]) -> None:
    sim = Simulation(world_with(world_controller), controllers=dict.fromkeys(named, "learning"))
    learning = [i for i in (0, 1) if i in named or world_controller == "learning"]
    assert all(isinstance(sim.controllers[i], LearningController) for i in learning)
    assert len(learners_of_pursuers(sim)) == 1


@pytest.mark.parametrize("named", ["pursuer_0", "pursuer_1", "pursuer"])
def test_an_envs_opponents_share_the_worlds_learner(named: str) -> None:
    world = world_with("learning")
    sim = build_simulation(world, [world.evader_index], {named: "learning"})
    assert len(learners_of_pursuers(sim)) == 1
    assert all(isinstance(sim.controllers[i], LearningController) for i in (0, 1))


def test_an_env_driving_one_pursuer_leaves_one_learner_to_the_other() -> None:
    world = world_with("learning")
    sim = build_simulation(world, [0], {"pursuer_1": "learning"})
    assert len(learners_of_pursuers(sim)) == 1


@pytest.mark.parametrize("named", ["pursuer_0", "pursuer_1", "pursuer", 1])
def test_a_scenario_shares_the_worlds_learner(tmp_path: Path, named: object) -> None:
    path = tmp_path / "s.py"
    path.write_text(textwrap.dedent(f"""
        from robopursuit.world import load_world

        world = load_world("small").with_overrides(pursuers={{"controller": "learning"}})
        controllers = {{{named!r}: "learning"}}
        """), encoding="utf-8")
    sim = load_scenario(path).simulation(seed=0)
    assert len(learners_of_pursuers(sim)) == 1  # was two: the scenario's and the world's
    assert sim.run_episode(seed=0).steps > 0


def test_an_experiments_team_is_the_one_learner_of_its_role() -> None:
    world = world_with("directional")
    team = LearnerTeam(world, "pursuer")
    sim = pairing_simulation(world, {"pursuer": "learning"}, {"pursuer": team}, learning=True)
    assert learners_of_pursuers(sim) == {id(team.learners[0])}


def test_a_team_and_a_name_in_one_simulation_share_the_teams_learner() -> None:
    world = world_with("learning")  # pursuer_1 by the world's name, pursuer_0 by the team
    team = LearnerTeam(world, "pursuer")
    sim = Simulation(world, controllers={0: team.factories()[0]})
    assert learners_of_pursuers(sim) == {id(team.learners[0])}
    both = team.controllers(navigation_grid(world.arena))
    assert {id(c.learner) for c in both.values()} == {id(team.learners[0])}


def test_without_sharing_each_pursuer_learns_alone() -> None:
    world = world_with("learning").with_overrides(learning={"share_pursuers": False})
    assert len(learners_of_pursuers(Simulation(world, controllers={1: "learning"}))) == 2


def test_every_kind_of_spec_is_built_by_the_one_assembly(small: World) -> None:
    nav = navigation_grid(small.arena)

    def stay(obs):
        return int(Move.STAY)

    def factory(ctx: ControllerContext) -> FunctionController:
        return FunctionController(stay, "mine", ctx)

    class Plain:  # user code that does not subclass Controller: wrapped and checked
        def __init__(self, ctx):
            pass

        def decide(self, obs):
            return int(Move.NORTH)

    shared = Shared()
    built = build_controllers(small, nav, shared, {0: stay, 1: Plain, 2: factory})
    assert isinstance(built[0], FunctionController)
    assert isinstance(built[1], CheckedController)
    assert isinstance(built[2], FunctionController) and built[2].label == "mine"
    same = build_controller(built[0], ControllerContext(small, nav, 0, shared))
    assert same is built[0]  # an instance is used as it is
    with pytest.raises(WorldError, match=r"\[controllers\] pursuer_0: unknown pursuer "
                                         r"controller 'sprinter'"):
        build_controllers(small, nav, shared, {0: "sprinter"})
    with pytest.raises(TypeError, match=r"robot 0 \(pursuer_0\).*lacks"):
        build_controllers(small, nav, shared, {0: np.zeros(2)})
