"""How much a pursuer team that picks behaviors per robot and per state could gain over the
best homogeneous one: fixed teams of behaviors played on phase 2's held-out episodes.

Usage: python tools/fixed_teams.py [--world classic] [--seeds 5] [--episodes 50] [--x4]
       [--only SUBSTRING]

Each team is played on the episodes `robopursuit experiment phase2` evaluates on (job
seed s: episode seeds s·SEED_STRIDE + EVAL_SEED_OFFSET + k), against the world's evader,
so a row is comparable seed by seed with the experiment's `behavior:*` rows (`all flank`
gives its `behavior:flank` row to the last digit). Teams: one behavior per robot (by
index), or a rule re-applied every `persistence_steps` control steps like a learner's
choice: by my rank among the pursuers by path distance to the evader's believed cell
(mates at their believed cells), by being scared, by the belief's freshness. `--x4`
multiplies the sensor σ's by 4 (phase 2 ×4). Prints the mean over seeds, the SD of the
seed means and each seed's mean.
"""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Callable

from robopursuit import Simulation, load_world
from robopursuit.contract import Controller, ControllerContext, Observation
from robopursuit.experiments.configs import EVAL_SEED_OFFSET, SEED_STRIDE
from robopursuit.features import map_tables
from robopursuit.learning import BehaviorController, behavior_controller
from robopursuit.navigation import navigation_grid
from robopursuit.world import World

Rule = Callable[["RuleController", Observation], str]


class RuleController(BehaviorController):
    """A pursuer whose behavior a fixed rule of its state picks every `persistence_steps`
    steps."""

    def __init__(self, ctx: ControllerContext, rule: Rule) -> None:
        self.rule = rule
        self.tables = map_tables(ctx.world, ctx.navigation)
        super().__init__(ctx, None)

    def choose(self, obs: Observation) -> int:
        """The rule's behavior."""
        return self.behaviors.names.index(self.rule(self, obs))

    def rank(self, obs: Observation) -> int:
        """How many teammates are path-nearer the evader's believed cell than I am."""
        world, nav, b = self.ctx.world, self.ctx.navigation, obs.beliefs
        e = nav.cell_at(*b.point_m[world.evader_index].tolist())
        d = self.tables.distance_m
        mine = d[nav.cell_at(*obs.position_m.tolist()), e]
        return sum(d[nav.cell_at(*b.point_m[j].tolist()), e] < mine
                   for j in world.pursuer_indices if j != self.ctx.index)

    def scared(self, obs: Observation) -> bool:
        """Whether I am scared."""
        return bool(obs.scared_s[self.ctx.index] > 0)

    def fresh(self, obs: Observation) -> bool:
        """Whether the evader's belief is fresh (the searchers head for its cell)."""
        return (obs.beliefs.age_of(self.ctx.world.evader_index)
                <= self.ctx.world.params["behaviors"]["search_after_s"])


#: Teams with one behavior per pursuer, in index order.
FIXED: dict[str, tuple[str, ...]] = {
    "all flank": ("flank",) * 4,
    "2 flank + 2 cut-off": ("flank", "flank", "cut-off", "cut-off"),
    "2 flank + 2 chase": ("flank", "flank", "chase", "chase"),
    "3 flank + 1 cut-off": ("flank", "flank", "flank", "cut-off"),
    "3 flank + 1 patrol": ("flank", "flank", "flank", "patrol"),
    "chase + intercept + flank + cut-off": ("chase", "intercept", "flank", "cut-off"),
}

#: Teams whose members choose by a rule of their state.
RULES: dict[str, Rule] = {
    "nearest chases, others flank": lambda c, o: "chase" if c.rank(o) == 0 else "flank",
    "nearest chases, others cut-off": lambda c, o: "chase" if c.rank(o) == 0 else "cut-off",
    "nearest flanks, others cut-off": lambda c, o: "flank" if c.rank(o) == 0 else "cut-off",
    "nearest intercepts, others flank": lambda c, o: ("intercept" if c.rank(o) == 0
                                                      else "flank"),
    "farthest patrols, others flank": lambda c, o: "patrol" if c.rank(o) == 3 else "flank",
    "fresh: chase, stale: flank": lambda c, o: "chase" if c.fresh(o) else "flank",
    "random of chase/intercept/flank": lambda c, o: ("chase", "intercept",
                                                     "flank")[int(c.rng.integers(3))],
    "scared: retreat, else flank": lambda c, o: "retreat" if c.scared(o) else "flank",
    "scared: retreat, else chase": lambda c, o: "retreat" if c.scared(o) else "chase",
    "scared: retreat, 4th patrols, else flank": lambda c, o: (
        "retreat" if c.scared(o) else
        "patrol" if c.ctx.index == c.ctx.world.pursuer_indices[-1] else "flank"),
}


def play(world: World, make: Callable[[ControllerContext, int], Controller], seeds: int,
         episodes: int) -> list[float]:
    """Each job seed's mean score over its held-out episodes."""
    nav = navigation_grid(world.arena)
    controllers = {i: make(ControllerContext(world, nav, i), k)
                   for k, i in enumerate(world.pursuer_indices)}
    sim = Simulation(world, seed=world.seed, controllers=controllers)
    return [statistics.mean(sim.run_episode(s * SEED_STRIDE + EVAL_SEED_OFFSET + k).score
                            for k in range(episodes)) for s in range(seeds)]


def main() -> None:
    """Print every team's scores."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", default="classic")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--x4", action="store_true", help="4 × the sensor σ's")
    ap.add_argument("--only", default="", help="teams whose name contains this")
    args = ap.parse_args()
    world = load_world(args.world)
    if args.x4:
        s = world.params["sensor"]
        world = world.with_overrides(sensor={k: 4 * s[k] for k in (
            "range_sigma_m", "range_sigma_per_m", "bearing_sigma_rad")})
    teams: dict[str, Callable[[ControllerContext, int], Controller]] = {}
    for name, names in FIXED.items():
        # What `--pursuers behavior:NAME` builds (the registry's `behavior:` family).
        teams[name] = lambda ctx, k, names=names: behavior_controller(ctx, names[k % len(names)])
    for name, rule in RULES.items():
        teams[name] = lambda ctx, k, rule=rule: RuleController(ctx, rule)
    for name, make in teams.items():
        if args.only not in name:
            continue
        means = play(world, make, args.seeds, args.episodes)
        sd = statistics.stdev(means) if len(means) > 1 else 0.0
        print(f"{name:42s} {statistics.mean(means):8.1f}  sd {sd:5.1f}   "
              + " ".join(f"{m:7.1f}" for m in means), flush=True)


if __name__ == "__main__":
    main()
