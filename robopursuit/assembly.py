"""A world's controllers, built in one place: whatever names them, the same rules.

Every way of choosing who drives a robot ends here: the world file's ``[pursuers]
controller`` / ``[evader] controller``, ``Simulation(controllers=...)``, an env's
``opponents=``, a scenario script's ``controllers``, an experiment's specs and a
`learning.LearnerTeam`. `build_controllers` takes, per robot, one `ControllerSpec`:

* a **name** registered for the robot's role, or a ``module:attr`` **spec** (its
  registry builds it: a built-in as it is, user code through `robopursuit.usercode`,
  which checks its commands);
* a `Controller` **subclass**, built as ``Class(ctx)``; any other **class** is user code
  with ``decide(obs)``, built and checked as a spec's would be;
* a **factory**, a function taking the `ControllerContext` (`usercode.takes_context`),
  called with the robot's context; what it returns must follow the contract;
* any other **function**, a policy ``Observation -> command`` (its commands checked);
* a controller **instance** (a `Controller`, or any object with all of
  `ControllerProtocol`), used as it is.

All the robots of one simulation get contexts with the same `Shared`, which this function
requires: it is what makes every pursuer that any of these paths names ``learning`` (when
the world shares pursuers' parameters) use one learner, wherever the name came from.

The rules live here rather than in `controllers` (the baselines and their registry) or in
`simulation` (the loop): the assembly needs the registries, the user-code adapter and the
contract, none of the loop, and the loop, the envs, scenarios and experiments all call it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from robopursuit import registry
from robopursuit.contract import (
    Controller,
    ControllerContext,
    ControllerProtocol,
    Shared,
    check_controller,
)
from robopursuit.registry.base import UserCodeError
from robopursuit.usercode import FunctionController, controller_factory, takes_context
from robopursuit.world import World, WorldError

if TYPE_CHECKING:
    from robopursuit.navigation import NavigationGrid

#: What may name a robot's controller (see the module docstring).
ControllerSpec = str | Controller | ControllerProtocol | type | Callable[..., Any]


def is_controller(value: object) -> bool:
    """Whether `value` is a controller object (not a name, a class or a function)."""
    return not isinstance(value, type) and isinstance(value, (Controller, ControllerProtocol))


def build_controller(spec: ControllerSpec, ctx: ControllerContext, label: str | None = None
                     ) -> ControllerProtocol:
    """The controller `spec` names, for robot `ctx.index`.

    Args:
        spec: a `ControllerSpec`.
        ctx: the robot's context (its `Shared` the one of the robot's simulation).
        label: how errors name the spec (default: the spec, or the code's name).

    Raises:
        registry.SpecError: (a `KeyError`) a name not registered for the robot's role, or
            a spec or user code that cannot be used, naming it.
        TypeError: a controller that does not follow the contract (or a value that is
            none of the above), naming the robot and what it lacks.
    """
    robot = ctx.world.robots[ctx.index]
    where = f"robot {ctx.index} ({robot.name})"
    if isinstance(spec, str):
        return registry.controllers(robot.role).factory(spec)(ctx)
    name = label or getattr(spec, "__qualname__", type(spec).__name__)
    if isinstance(spec, type):
        if issubclass(spec, Controller):
            return spec(ctx)
        registry.controllers(robot.role).check_target(name, spec)  # it has decide()
        return controller_factory(spec, name)(ctx)
    if callable(spec) and not hasattr(spec, "decide"):
        if takes_context(spec):
            return check_controller(spec(ctx), where)
        return FunctionController(spec, name, ctx)
    return check_controller(spec, where)  # an instance (TypeError naming what it lacks)


def build_controllers(world: World, navigation: NavigationGrid, shared: Shared,
                      given: Mapping[int, ControllerSpec] | None = None,
                      keys: Mapping[int, str] | None = None) -> list[ControllerProtocol]:
    """Every robot's controller, in robot order: `given`'s, else the world's.

    Args:
        world: the world.
        navigation: its arena's navigation grid.
        shared: what the controllers of this simulation share (required: one per
            simulation, handed to every robot's context).
        given: robots (by index) whose controller the caller names instead of the world.
        keys: for the given ones, where the caller's spec came from, as a world-file key
            for errors (default ``controllers.<robot name>``; the world's own are
            ``pursuers.controller`` / ``evader.controller``).

    Raises:
        WorldError: a name or spec that cannot be used, naming the file and key.
        UserCodeError: user code that was found but raised or has the wrong
            signature when built: its one line names the spec (the world file is not at
            fault, so it is passed on as it is).
        TypeError: a given controller that does not follow the contract.
    """
    given = given or {}
    out: list[ControllerProtocol] = []
    for i, robot in enumerate(world.robots):
        ctx = ControllerContext(world, navigation, i, shared)
        if i in given:
            spec, key = given[i], (keys or {}).get(i, f"controllers.{robot.name}")
        else:
            spec = robot.controller
            key = f"{'evader' if robot.role == 'evader' else 'pursuers'}.controller"
        try:
            out.append(build_controller(spec, ctx))
        except UserCodeError:
            raise  # found, but failed: its message names the spec, not the world file's key
        except registry.SpecError as exc:
            raise WorldError(world.source, key, exc.args[0]) from None
    return out


__all__ = ["ControllerSpec", "build_controller", "build_controllers", "is_controller"]
