"""The controller registries (one per role) and the built-in controllers' keys.

A controller is chosen by ``[pursuers] controller`` / ``[evader] controller`` (or
``--pursuers`` / ``--evader``, an env's ``opponents=``). An entry's target is called as
``target(ctx, **world.params["controllers.<name>"])`` with the `ControllerContext`; its
keys are the world file's ``[controllers.<name>]`` table. The built-ins are described in
`robopursuit.controllers`.
"""

from __future__ import annotations

from collections.abc import Callable

from robopursuit.registry.base import Param, Registry, is_spec
from robopursuit.registry.behavior_entries import behaviors

#: Wraps user code: classes, context factories and plain ``Observation -> command``
#: functions become controllers whose commands are checked.
ADAPTER = "robopursuit.usercode:controller_factory"

pursuer_controllers = Registry(
    "pursuer controller", table="pursuers", key="controller",
    selector=Param("directional", "who drives it", "choice"),
    params_table="controllers.{name}", adapter=ADAPTER, keyword_params=True,
    class_needs=("decide(obs)",))
evader_controllers = Registry(
    "evader controller", table="evader", key="controller",
    selector=Param("greedy", "who drives it", "choice"),
    params_table="controllers.{name}", adapter=ADAPTER, keyword_params=True,
    class_needs=("decide(obs)",))

pursuer_controllers.builtin("random", "robopursuit.controllers:RandomMover",
                            doc="a uniformly random legal move")
pursuer_controllers.builtin(
    "directional", "robopursuit.controllers:DirectionalPursuer",
    doc="Berkeley's DirectionalGhost on beliefs",
    params={"greed": Param(0.8, "chance of the best move (the Berkeley DirectionalGhost's "
                           "0.8)", "float", 0.0, 1.0)})
pursuer_controllers.builtin("omniscient", "robopursuit.controllers:OmniscientPursuer",
                            doc="the best move towards the evader's true position")
pursuer_controllers.builtin("learning", "robopursuit.learning:make_learning_controller",
                            doc="linear Q-learning over the behaviors, online from θ = 0")

evader_controllers.builtin("random", "robopursuit.controllers:RandomMover",
                           doc="a uniformly random legal move")
evader_controllers.builtin(
    "greedy", "robopursuit.controllers:GreedyEvader",
    doc="nearest pellet by path; flee when a pursuer is believed near",
    params={"danger_radius_m": Param(3.0, "flee when a pursuer is believed this close",
                                     "float", 0.0, 1e4)})
evader_controllers.builtin("learning", "robopursuit.learning:make_learning_controller",
                           doc="linear Q-learning over the behaviors, online from θ = 0")


def _behavior_check(role: str) -> Callable[[str], str | None]:
    """Whether ARG of ``behavior:ARG`` names a behavior of `role` (None) or why not."""

    def check(arg: str) -> str | None:
        reg = behaviors(role)
        if arg == "uniform" or arg in reg or is_spec(arg):
            return None
        return (f"unknown {role} behavior {arg!r}; behavior:NAME takes {', '.join(reg.names())}"
                ", uniform (a random one every persistence_steps steps) or a 'module:attr' "
                "spec naming your own")
    return check


# ``behavior:NAME``: a robot that always plays one behavior (the experiments' fixed rows);
# ``behavior:uniform``: a uniformly random behavior every `persistence_steps` steps.
for _role, _reg in (("pursuer", pursuer_controllers), ("evader", evader_controllers)):
    _reg.builtin_family("behavior", "robopursuit.learning:behavior_controller",
                        _behavior_check(_role),
                        doc=f"always the {_role} behavior ARG (uniform: a random one every "
                            "persistence_steps steps)")


def controllers(role: str) -> Registry:
    """The controller registry of `role` ("pursuer" or "evader")."""
    return pursuer_controllers if role == "pursuer" else evader_controllers
