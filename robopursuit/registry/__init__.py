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
  params={...})``, which also gives its keys a table (``[controllers.ambush]``).

A user's controller may be a class or a factory taking the `ControllerContext`, or a
plain function ``Observation -> command``; it is wrapped by `robopursuit.usercode`, which
checks its commands. This package imports only the standard library: the implementations
are named by ``module:attr`` strings and imported on first use.
"""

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
]
