"""The robots an env's caller does not drive: their opponents, and the env's simulation.

An env builds one `Simulation` (the class the CLI and the project's learners use): the
robots its caller drives get a `DrivenByCaller` slot, the others the world's controllers
or the ``opponents`` keyword's (a name, a ``module:attr`` spec, a `Controller` or a
`Policy`), all assembled by the simulation (`assembly.build_controllers`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping

import numpy as np

from robopursuit.assembly import is_controller
from robopursuit.contract import (
    Command,
    Controller,
    Decision,
    Observation,
)
from robopursuit.simulation import Simulation
from robopursuit.world import World, WorldError

#: A policy for a robot the caller does not drive: its observation → a command.
Policy = Callable[[Observation], Command]
#: How a robot that the caller does not drive is controlled: a registered controller's
#: name or a ``module:attr`` spec (`assembly.build_controller`; see `robopursuit.registry`
#: and `robopursuit.usercode`), a `Controller`, or a `Policy`.
Opponent = str | Controller | Policy
#: `opponents` option of every env: one `Opponent` for all the other robots, or a mapping
#: from a robot's name (``"pursuer_1"``, ``"evader"``) or the role ``"pursuer"`` (every
#: pursuer not named otherwise) to an `Opponent`. Robots not mentioned keep the world's.
Opponents = Opponent | Mapping[str, Opponent] | None


class DrivenByCaller(Controller):
    """The controller slot of a robot an env's caller drives.

    The simulation never asks it for a decision (the env passes the robot's command to
    `Simulation.step`); it marks the robot as observing through its estimator, whatever
    controller the world names for it (an ``omniscient`` one would otherwise see truth).
    """

    learns = False

    def __init__(self, name: str) -> None:
        self.name = name
        #: What the caller chose, copied by the simulation into `StepRecord.decisions`
        #: (e.g. ``Decision("chase")``), so recordings show it.
        self.last_decision: Decision | None = None

    def reset(self, rng: np.random.Generator) -> None:
        del rng  # nothing to randomize: the caller decides
        self.last_decision = None

    def decide(self, obs: Observation) -> Command:
        raise RuntimeError(f"{self.name} is driven by the env's caller; pass its command to "
                           "Simulation.step(commands=...)")

    def feedback(self, reward: float, obs: Observation, done: bool) -> None:
        del reward, obs, done  # the caller's learner gets the reward from the env


def _is_controller(x: object) -> bool:
    """Whether an opponent is a controller object (rather than a name or a policy)."""
    return is_controller(x)


def build_simulation(world: World, driven: Iterable[int], opponents: Opponents = None
                     ) -> Simulation:
    """The simulation of an env: its caller drives `driven`, `opponents` the others.

    Raises:
        WorldError: for an unknown baseline name (named as the ``opponents`` keyword's).
        UserCodeError: (a `registry.SpecError`) an opponent's user code that raised or has
            the wrong signature when built, naming the spec.
        ValueError: for an `opponents` key that names no robot, or names a driven robot.
    """
    driven = set(driven)
    controllers: dict[int, object] = {i: DrivenByCaller(world.robots[i].name) for i in driven}
    chosen = _assign_opponents(world, driven, opponents)
    for i, opponent in chosen.items():
        if not (isinstance(opponent, str) or callable(opponent) or _is_controller(opponent)):
            raise ValueError(f"opponent for {world.robots[i].name} must be a baseline name, "
                             f"a Controller or a callable Observation -> command; got "
                             f"{type(opponent).__name__}")
        controllers[i] = opponent
    # The simulation assembles every robot's controller (`assembly.build_controllers`),
    # so the opponents and the world's own share one `Shared` (one learner of pursuers).
    try:
        return Simulation(world, controllers=controllers)
    except WorldError as exc:  # the keyword's value is at fault, not the world file
        for i in chosen:
            name = world.robots[i].name
            if exc.key == f"controllers.{name}":
                raise WorldError("keyword opponents", f"opponents.{name}",
                                 exc.message) from None
        raise


def _assign_opponents(world: World, driven: set[int], opponents: Opponents
                      ) -> dict[int, Opponent]:
    """Which opponent drives each robot that the caller does not drive."""
    others = [i for i in range(world.n_robots) if i not in driven]
    if opponents is None:
        return {}
    if not isinstance(opponents, Mapping):
        if _is_controller(opponents) and len(others) > 1:
            raise ValueError("one Controller instance cannot drive several robots; pass a "
                             "mapping {robot name: controller}")
        return dict.fromkeys(others, opponents)
    names = {r.name: i for i, r in enumerate(world.robots)}
    chosen: dict[int, Opponent] = {}
    for key in opponents:
        if key != "pursuer" and key not in names:
            raise ValueError(f"opponents: world {world.name!r} has no robot {key!r}; robots "
                             f"are {', '.join(names)} (or 'pursuer' for every pursuer)")
        if key in names and names[key] in driven:
            raise ValueError(f"opponents: {key!r} is driven by the env's caller")
    if "pursuer" in opponents:
        pursuers = [i for i in others if world.robots[i].role == "pursuer"]
        if _is_controller(opponents["pursuer"]) and len(pursuers) > 1:
            raise ValueError("one Controller instance cannot drive several pursuers; name "
                             "each pursuer in `opponents`")
        chosen.update(dict.fromkeys(pursuers, opponents["pursuer"]))
    for key, opponent in opponents.items():
        if key in names:
            chosen[names[key]] = opponent
    return chosen


__all__ = ["DrivenByCaller", "Opponent", "Opponents", "Policy", "build_simulation"]
