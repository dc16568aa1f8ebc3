"""How often the pursuer behaviors chase, intercept, flank and cut-off choose the same move,
and in which situations they differ.

Usage: python tools/behavior_overlap.py [--worlds classic generated:20x11:1 ...]
       [--episodes 10]

Two measurements per world:

* decisions: the pursuers play `behavior:uniform` (a random behavior every
  `persistence_steps` steps, as an exploring learner does, so every behavior's states are
  visited); each time a pursuer enters a new cell, every compared behavior scores the
  moves from there on the same observation (`Behavior.costs`), and two behaviors agree
  when their sets of best moves are the same. Decisions are split by situation: the
  evader's belief stale (older than `search_after_s`: every behavior searches), the
  evader believed within 1.5 cells by path, a corridor (at most two moves), or a junction
  with a fresh, farther evader (the only place the behaviors can differ by design).
* episodes: the whole team plays `behavior:chase`, `behavior:intercept`,
  `behavior:flank` on the same seeds; the share of seeds where two give the same
  episode (score and steps).

Scoring the other behaviors may update their search state (a `SearchMemory` is shared by
a robot's behaviors), so the played episodes are not exactly `behavior:uniform`'s; the
agreement is measured on the states they reach.
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

from robopursuit import Simulation, load_world
from robopursuit.behaviors import _MOVING, Move
from robopursuit.contract import Command, ControllerContext, Observation
from robopursuit.learning import BehaviorController
from robopursuit.navigation import navigation_grid
from robopursuit.world import World

COMPARED = ("chase", "intercept", "flank", "cut-off")


class Probe(BehaviorController):
    """A `behavior:uniform` pursuer that also asks every compared behavior for its best
    moves each time it enters a cell, and keeps ``(situation, {behavior: best moves})``."""

    def __init__(self, ctx: ControllerContext, log: list) -> None:
        super().__init__(ctx, None)
        self.log = log
        self.stale_s = float(ctx.world.params["behaviors"]["search_after_s"])
        self._seen_cell = -1

    def reset(self, rng: np.random.Generator) -> None:
        """Start of an episode."""
        super().reset(rng)
        self._seen_cell = -1

    def decide(self, obs: Observation) -> Command:
        nav = self.ctx.navigation
        cell = nav.cell_at(*obs.position_m.tolist())
        if cell != self._seen_cell:
            self._seen_cell = cell
            self.log.append(self._best_moves(obs, cell))
        return super().decide(obs)

    def _best_moves(self, obs: Observation, cell: int) -> tuple[str, dict[str, frozenset]]:
        nav, world = self.ctx.navigation, self.ctx.world
        nb = nav.neighbours_of(cell)
        moves = [m for m in _MOVING if nb[m] >= 0] or [int(Move.STAY)]
        options = [nb[m] if m != Move.STAY else cell for m in moves]
        best = {}
        for name in COMPARED:
            b = self.behaviors.behaviors[self.behaviors.names.index(name)]
            costs = b.costs(obs, cell, options)
            low = min(costs)
            best[name] = frozenset(m for m, c in zip(moves, costs, strict=True)
                                   if c <= low + 1e-9)
        e = world.evader_index
        e_cell = nav.cell_at(*obs.beliefs.point_m[e].tolist())
        if obs.beliefs.age_of(e) > self.stale_s:
            situation = "stale"
        elif nav.distance_m[cell, e_cell] <= 1.5 * world.arena.cell_m:
            situation = "near"
        elif len(moves) <= 2:
            situation = "corridor"
        else:
            situation = "junction"
        return situation, best


def decisions(world: World, episodes: int) -> list[tuple[str, dict[str, frozenset]]]:
    """Every probed decision of `episodes` episodes (seeds world seed + k)."""
    log: list = []
    nav = navigation_grid(world.arena)  # the simulation's own (one per arena content)
    sim = Simulation(world, seed=world.seed,
                     controllers={i: Probe(ControllerContext(world, nav, i), log)
                                  for i in world.pursuer_indices})
    for k in range(episodes):
        sim.run_episode(seed=world.seed + k)
    return log


def same_episodes(world: World, episodes: int) -> dict[tuple[str, str], float]:
    """Share of seeds where two all-team behaviors play the same episode."""
    played = {}
    for b in ("chase", "intercept", "flank"):
        sim = Simulation(world.with_overrides(pursuers={"controller": f"behavior:{b}"}))
        played[b] = [(r.score, r.steps) for r in
                     (sim.run_episode(seed=world.seed + k) for k in range(episodes))]
    return {(a, b): sum(x == y for x, y in zip(played[a], played[b], strict=True)) / episodes
            for a, b in itertools.combinations(played, 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", nargs="+", default=["classic", "generated:20x11:1",
                                                    "generated:28x27:1"])
    ap.add_argument("--episodes", type=int, default=10)
    args = ap.parse_args()
    pairs = list(itertools.combinations(COMPARED, 2))
    print("| world | situation | decisions | " + " | ".join(f"{a}={b}" for a, b in pairs)
          + " |")
    print("|---" * (3 + len(pairs)) + "|")
    for name in args.worlds:
        world = load_world(name)
        log = decisions(world, args.episodes)
        for situation in ("all", "stale", "near", "corridor", "junction"):
            rows = [best for s, best in log if situation in ("all", s)]
            if not rows:
                continue
            cells = [f"{sum(r[a] == r[b] for r in rows) / len(rows):.2f}" for a, b in pairs]
            share = len(rows) / len(log)
            print(f"| `{name}` | {situation} ({share:.0%}) | {len(rows)} | "
                  + " | ".join(cells) + " |", flush=True)
        same = same_episodes(world, args.episodes)
        print(f"| `{name}` | same episodes (all-team) | {args.episodes} | "
              + ", ".join(f"{a}={b}: {v:.2f}" for (a, b), v in same.items()) + " |",
              flush=True)


if __name__ == "__main__":
    main()
