"""The behavior registries (one per role) and the built-in behaviors' keys.

A learning robot chooses among the behaviors its world lists in ``[behaviors] pursuer`` /
``evader`` (default: every built-in one of its role). An entry's target is a factory
``(BehaviorContext) -> Behavior`` (a `Behavior` class); its keys live in the
``[behaviors]`` table and reach it as ``ctx.params``. The built-ins are described in
`robopursuit.behaviors`.
"""

from __future__ import annotations

from robopursuit.registry.base import Param, Registry

#: User behaviors are built through this adapter, which checks what their costs return.
ADAPTER = "robopursuit.usercode:behavior_factory"

pursuer_behaviors = Registry(
    "pursuer behavior", table="behaviors", key="pursuer",
    selector=Param(None, "behaviors a learning pursuer chooses from", "names"),
    params_table="behaviors", adapter=ADAPTER,
    class_needs=("costs(obs, here, options)",))
evader_behaviors = Registry(
    "evader behavior", table="behaviors", key="evader",
    selector=Param(None, "behaviors a learning evader chooses from", "names"),
    params_table="behaviors", adapter=ADAPTER,
    class_needs=("costs(obs, here, options)",))

_B = "robopursuit.behaviors:"

pursuer_behaviors.builtin("chase", _B + "Chase",
                          doc="shortest path to the evader's believed cell")
pursuer_behaviors.builtin(
    "intercept", _B + "Intercept", doc="to where the evader will be when I get there",
    params={"intercept_horizon_s": Param(3.0, "intercept: longest look-ahead along the "
                                         "evader's estimated motion", "float", 0.0, 1e4)})
pursuer_behaviors.builtin(
    "flank", _B + "Flank", doc="to the evader's side away from my nearest teammate",
    params={"flank_radius_m": Param(3.0, "flank: path radius of the ring around the evader "
                                    "it aims for, on the side away from its nearest "
                                    "teammate", "float", 0.0, 1e4, True)})
pursuer_behaviors.builtin(
    "cut-off", _B + "CutOff", doc="to the junction or pellet ahead of the evader",
    params={"cutoff_range_m": Param(8.0, "cut-off: farthest junction or pellet ahead of the "
                                    "evader it considers (path metres from the evader)",
                                    "float", 0.0, 1e4, True)})
pursuer_behaviors.builtin("patrol", _B + "Patrol", doc="a loop over the maze's junctions")
pursuer_behaviors.builtin("retreat", _B + "Retreat", doc="away from the evader (scared)")
# The search that chase, intercept, flank and cut-off fall back to on a stale belief.
pursuer_behaviors.declare({
    "search_after_s": Param(1.5, "chase, intercept, flank and cut-off search instead when "
                            "the evader was last measured longer ago than this", "float",
                            0.0, 1e4),
    "search_radius_m": Param(2.0, "search: path radius over which belief mass is pooled "
                             "into one goal (and twice it: what a teammate heading there "
                             "claims)", "float", 0.0, 1e4, True),
    "search_memory_s": Param(10.0, "search: a cell the robot has looked into counts as "
                             "empty, regaining its belief mass over this long", "float",
                             0.0, 1e4, True),
})

evader_behaviors.builtin("collect", _B + "Collect", doc="nearest pellet by path")
evader_behaviors.builtin(
    "collect-safe", _B + "CollectSafe", doc="pellets weighted by P(a pursuer gets there first)",
    params={"danger_weight": Param(10.0, "collect-safe: a pellet's path cost is multiplied "
                                   "by 1 + danger_weight · P(a pursuer gets there first)",
                                   "float", 0.0, 1e6)})
evader_behaviors.builtin(
    "flee", _B + "Flee", doc="to the nearby cell farthest from the pursuers",
    params={"flee_radius_m": Param(3.0, "flee: it runs to the safest cell within this path "
                                   "distance, re-chosen every step", "float", 0.0, 1e4, True),
            # hide reads it too
            "threat_radius_m": Param(5.0, "flee and hide act only while an active pursuer "
                                     "is believed within this path distance (else "
                                     "collect-safe)", "float", 0.0, 1e4, True)})
evader_behaviors.builtin("hide", _B + "Hide", doc="out of every pursuer's likely sight")
evader_behaviors.builtin("power", _B + "Power", doc="nearest power pellet")
evader_behaviors.builtin("hunt", _B + "Hunt", doc="chase the nearest scared pursuer")


def behaviors(role: str) -> Registry:
    """The behavior registry of `role` ("pursuer" or "evader")."""
    return pursuer_behaviors if role == "pursuer" else evader_behaviors
