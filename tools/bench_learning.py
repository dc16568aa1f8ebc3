"""Throughput of the control loop with learning robots, and the cost of each learning stage.

Usage: python tools/bench_learning.py [--world classic] [--runs 3] [--steps 3000]
       [--estimator truth]

Prints steps/s (median of several runs of whole episodes) for: the baselines; learning
pursuers (features → LinearQ → behaviors, TD updates on); frozen learning pursuers
(ε = 0); a learning evader. Then microseconds per call of `FeatureMap` (pursuer and
evader), `BehaviorSet.command` on a decision step, and `LinearQ.update`. Wall-clock
figures: the machine's load matters, so compare ratios from the same run.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from bench_sim import episodes_rate

from robopursuit import Simulation, load_world
from robopursuit.features import FeatureMap
from robopursuit.learning import LearnerTeam
from robopursuit.navigation import navigation_grid


def steps_per_second(world, estimator, roles, learning: bool, steps: int) -> float:
    """Whole episodes until at least `steps` control steps; steps/s."""
    nav = navigation_grid(world.arena)
    controllers = {}
    for role in roles:
        controllers.update(LearnerTeam(world, role).controllers(nav, learning=learning))
    sim = Simulation(world, seed=0, estimator=estimator, controllers=controllers)
    return episodes_rate(sim, steps)


def per_call_us(fn, n: int = 2000) -> float:
    """Mean microseconds per call."""
    fn()
    start = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - start) / n * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="classic")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--estimator", default=None,
                        help="estimator (default: the world's)")
    args = parser.parse_args()
    world = load_world(args.world)
    est = args.estimator or world.params["estimation"]["method"]
    print(f"world {args.world}, estimator {est}, persistence k = "
          f"{world.params['learning']['persistence_steps']}, median of {args.runs} runs")
    for label, roles, learning in [("baselines", (), True),
                                   ("learning pursuers", ("pursuer",), True),
                                   ("frozen learning pursuers", ("pursuer",), False),
                                   ("learning evader", ("evader",), True)]:
        rates = [steps_per_second(world, est, roles, learning, args.steps)
                 for _ in range(args.runs)]
        print(f"  {label:<28s} {statistics.median(rates):8.0f} steps/s "
              f"(min {min(rates):.0f}, max {max(rates):.0f})")

    nav = navigation_grid(world.arena)
    team = LearnerTeam(world, "pursuer")
    ctrls = team.controllers(nav)
    sim = Simulation(world, seed=0, estimator=est, controllers=ctrls)
    sim.reset(7)
    for _ in range(80):
        sim.step()
    p = world.pursuer_indices[0]
    obs = sim.observation(p)
    fm_p = FeatureMap(world, nav, p)
    fm_e = FeatureMap(world, nav, world.evader_index)
    obs_e = sim.observation(world.evader_index)
    bs = ctrls[p].behaviors
    phi = fm_p(obs)
    q = team.learners[0]

    def decide_all() -> None:
        for b in range(len(bs)):
            bs._cell = -1  # force a decision
            bs.command(b, obs)

    print("  per call (µs):")
    print(f"    FeatureMap, pursuer          {per_call_us(lambda: fm_p(obs)):8.1f}")
    print(f"    FeatureMap, evader           {per_call_us(lambda: fm_e(obs_e)):8.1f}")
    print(f"    BehaviorSet decision (mean)  {per_call_us(decide_all, 300) / len(bs):8.1f}")
    print(f"    LinearQ.update               "
          f"{per_call_us(lambda: q.update(phi, 0, 1.0)):8.1f}")
    rng = np.random.default_rng(0)
    print(f"    LinearQ.q + select           "
          f"{per_call_us(lambda: q.select(q.q(phi), rng, 0.1)):8.1f}")


if __name__ == "__main__":
    main()
