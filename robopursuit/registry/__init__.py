"""Registries: every name a world file, a command or an env uses to pick code.

One `Registry` per extension kind, each holding its built-in entries and any a user
registers:

* `pursuer_controllers`, `evader_controllers`: chosen by ``[pursuers] controller`` /
  ``[evader] controller``, ``--pursuers`` / ``--evader``, an env's ``opponents=``; a
  target is ``(ControllerContext, **keys) -> Controller``;
* `pursuer_behaviors`, `evader_behaviors`: chosen by ``[behaviors] pursuer`` /
  ``evader`` (what a learning robot chooses from); a target is
  ``(BehaviorContext) -> Behavior``;
* `estimators`: chosen by ``[estimation] method``, ``--estimator``; a target is
  ``(World, Generator) -> Estimator``.

Every entry carries the world-file keys it reads (`Param`), and `world.SCHEMA` is
assembled from them: a stage owns its keys, and each name is listed once, here.

User code joins either way:

* by a ``module:attr`` spec wherever a name is accepted (``controller =
  "my_tactics:Ambusher"``): imported when used, with the current directory on the path;
* or by ``registry.pursuer_controllers.register("ambush", "my_tactics:Ambusher",
  params={...})``, which also gives its keys a table (``[controllers.ambush]``); inside
  ``with registry.scoped():`` a registration lasts only for the block.

A registration is process-wide until it is undone, but it changes nothing for a world that
does not use it: a world's tables hold the keys of the built-in entries and of the users'
entries it names (or whose keys it sets), so a world of built-ins parses to the same
`World.params` whatever was registered before, and `world.builtin_schema()` is the
package's own schema, always the same.

A user's controller may be a class or a factory taking the `ControllerContext`, or a
plain function ``Observation -> command``; it is wrapped by `robopursuit.usercode`, which
checks its commands. This package imports only the standard library: the implementations
are named by ``module:attr`` strings and imported on first use.
"""

import contextlib
from collections.abc import Iterator

from robopursuit.registry.base import (
    Entry,
    FactoryView,
    Param,
    Registry,
    SpecError,
    is_spec,
    load_attr,
)
from robopursuit.registry.behavior_entries import behaviors, evader_behaviors, pursuer_behaviors
from robopursuit.registry.controller_entries import (
    controllers,
    evader_controllers,
    pursuer_controllers,
)
from robopursuit.registry.estimator_entries import estimators

#: Every registry, for tools that walk them all.
REGISTRIES: tuple[Registry, ...] = (pursuer_controllers, evader_controllers,
                                    pursuer_behaviors, evader_behaviors, estimators)


@contextlib.contextmanager
def scoped() -> Iterator[None]:
    """Registrations made inside the block are undone when it ends (every registry is put
    back as it was, whatever was registered or unregistered in it): for a test, a
    notebook cell or an application that must not leave its names to later callers.

    Example::

        with registry.scoped():
            registry.pursuer_controllers.register("waiter", "my_tactics:Waiter")
            Simulation(world_naming_waiter).run_episode()
        # "waiter" is unknown again here
    """
    restores = [reg.snapshot() for reg in REGISTRIES]
    try:
        yield
    finally:
        for restore in restores:
            restore()

__all__ = [
    "REGISTRIES",
    "Entry",
    "FactoryView",
    "Param",
    "Registry",
    "SpecError",
    "behaviors",
    "controllers",
    "estimators",
    "evader_behaviors",
    "evader_controllers",
    "is_spec",
    "load_attr",
    "pursuer_behaviors",
    "pursuer_controllers",
    "scoped",
]
