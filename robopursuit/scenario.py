"""Scenario scripts: a Python file that sets up a world and who drives its robots.

``robopursuit run path/to/scenario.py`` runs one (``--episodes``, ``--seed``, ``--json``,
``--record`` and ``--set`` work as for a world). The file is plain Python; at module
level it sets

* ``world`` (required): a bundled world's name (``"small"``), a TOML path (relative to
  the script's folder) or a `World` built in code (``load_world("small").with_overrides(
  sensor={"dropout_prob": 0.2})``);
* ``controllers`` (optional): ``{key: controller}``, the key a robot's name
  (``"pursuer_1"``, ``"evader"``), its index (as in ``Simulation(controllers=...)``) or
  the role ``"pursuer"`` (every pursuer not named otherwise); the controller a registered
  name or ``module:attr`` spec, a controller class, a factory taking the
  `ControllerContext`, or a function ``Observation -> command`` (see
  `robopursuit.usercode`). Robots not mentioned keep the world's controllers.

The script runs once, as a module named ``robopursuit_scenario_<stem>``, with its folder
searched first while it runs (as ``python scenario.py`` has it; ``sys.path`` itself is
left alone), so it can import modules next to it; an ``if __name__ == "__main__":`` block
does not run.
"""

from __future__ import annotations

import importlib.util
import sys
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from robopursuit import registry
from robopursuit.contract import Controller, ControllerContext
from robopursuit.registry import SpecError
from robopursuit.registry.base import importable_from
from robopursuit.simulation import Simulation
from robopursuit.usercode import controller_factory
from robopursuit.world import World, WorldError, load_world

ControllerFactory = Callable[[ControllerContext], Controller]


class ScenarioError(ValueError):
    """A scenario script that cannot be run, naming the file (CLI exit status 2)."""


@dataclass(frozen=True)
class Scenario:
    """A loaded scenario: its world and the factories of the robots it drives.

    Attributes:
        path: the script.
        world: its world.
        factories: robot index → factory ``ctx -> Controller``.
    """

    path: Path
    world: World
    factories: Mapping[int, ControllerFactory]

    def with_world(self, world: World) -> Scenario:
        """The same controllers in another version of the world (``--set`` applied)."""
        return Scenario(self.path, world, self.factories)

    def simulation(self, seed: int | None = None) -> Simulation:
        """A simulation of the world with the scenario's controllers (built by the
        simulation's assembly, with its one `Shared`: a pursuer the scenario names
        ``learning`` shares its learner with the world's learning pursuers)."""
        return Simulation(self.world, seed=seed, controllers=self.factories)


def is_scenario_path(world: object) -> bool:
    """Whether a WORLD argument names a scenario script (a path ending in ``.py``)."""
    return isinstance(world, (str, Path)) and str(world).endswith(".py")


def load_scenario(path: str | Path, without: tuple[str, ...] = ()) -> Scenario:
    """Run a scenario script and read its ``world`` and ``controllers``.

    Args:
        path: the script.
        without: roles whose entries of ``controllers`` are ignored (the command line
            chose those robots' controllers).

    Raises:
        ScenarioError: naming the file (and the line, for an exception the script
            raised): not found, raised while running, no ``world``, or a value of the
            wrong type.
    """
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: no such scenario script")
    module = _run(path)
    if not hasattr(module, "world"):
        raise ScenarioError(f"{path}: defines no `world`; a scenario sets `world = ...` to a "
                            "bundled world's name, a TOML path or a World (and optionally "
                            "`controllers = {robot or role: controller}`)")
    world = _world(path, module.world)
    chosen = getattr(module, "controllers", {})
    if not isinstance(chosen, Mapping):
        raise ScenarioError(f"{path}: `controllers` is of type {type(chosen).__name__}; expected a "
                            "dict {robot name, index or role: controller}")
    factories: dict[int, ControllerFactory] = {}
    with importable_from(path.resolve().parent, first=True):  # its specs may name them
        for i in _robots(path, world, chosen, without):
            key = _key_of(world, i, chosen)
            factories[i] = _factory(path, world, key, chosen[key], i)
    return Scenario(path, world, factories)


def _run(path: Path) -> Any:
    name = "robopursuit_scenario_" + "".join(c if c.isalnum() else "_" for c in path.stem)
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ScenarioError(f"{path}: cannot be loaded as a Python file")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses and pickling look classes up by module
    try:
        # Its folder is searched first while it runs (as ``python scenario.py`` has it),
        # without touching sys.path.
        with importable_from(path.resolve().parent, first=True):
            spec.loader.exec_module(module)
    except Exception as exc:  # the user's script failed: where, and what it raised
        del sys.modules[name]
        lines = [f.lineno for f in traceback.extract_tb(exc.__traceback__)
                 if Path(f.filename).resolve() == path.resolve()]
        if isinstance(exc, SyntaxError) and exc.lineno is not None:
            lines = [exc.lineno]
        where = f"{path}:{lines[-1]}" if lines else str(path)
        raise ScenarioError(f"{where}: the scenario raised {type(exc).__name__}: {exc}"
                            ) from None
    return module


def _world(path: Path, value: object) -> World:
    if isinstance(value, World):
        return value
    if isinstance(value, Path | str):
        target: str | Path = value
        if str(value).endswith(".toml") and not Path(value).is_absolute():
            target = path.parent / value
        try:
            return load_world(target)
        except WorldError as exc:
            raise ScenarioError(f"{path}: `world`: {exc}") from None
    raise ScenarioError(f"{path}: `world` is of type {type(value).__name__}; expected a bundled "
                        "world's name, a TOML path or a World")


def _robots(path: Path, world: World, chosen: Mapping[object, object],
            without: tuple[str, ...]) -> list[int]:
    """The robots the scenario drives (checking every key names robots)."""
    names = {r.name: i for i, r in enumerate(world.robots)}
    for key in chosen:
        if not (key == "pursuer" or key in names or (
                isinstance(key, int) and not isinstance(key, bool)
                and 0 <= key < world.n_robots)):
            raise ScenarioError(
                f"{path}: controllers[{key!r}]: world {world.name!r} has no such robot; keys "
                f"are robot names ({', '.join(names)}), indices 0..{world.n_robots - 1} or "
                "'pursuer' (every pursuer)")
    return [i for i, r in enumerate(world.robots)
            if r.role not in without and _key_of(world, i, chosen) is not None]


def _key_of(world: World, index: int, chosen: Mapping[object, object]) -> Any:
    """The key of `chosen` that drives robot `index` (its index, its name, its role)."""
    robot = world.robots[index]
    for key in (index, robot.name, "pursuer" if robot.role == "pursuer" else None):
        if key is not None and key in chosen:
            return key
    return None


def _factory(path: Path, world: World, key: object, value: object, index: int
             ) -> ControllerFactory:
    role = world.robots[index].role
    try:
        if isinstance(value, str):
            registry.controllers(role).check(value)
            reg = registry.controllers(role)
            return lambda ctx: reg.factory(value)(ctx)
        if hasattr(value, "decide") and not isinstance(value, type):
            raise SpecError(f"{type(value).__name__} is a controller instance; give its "
                            "class (built once per robot with its ControllerContext) or a "
                            "factory")
        label = f"{path}:{getattr(value, '__qualname__', type(value).__name__)}"
        factory = controller_factory(value, label)
        registry.controllers(role).check_target(label, value)  # a class has decide()
        return factory
    except SpecError as exc:
        raise ScenarioError(f"{path}: controllers[{key!r}]: {exc}") from None
