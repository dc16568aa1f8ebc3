"""Control steps per second of the simulation loop with baseline robots.

Usage: python tools/bench_sim.py [--world classic] [--runs 5] [--steps 3000]

Prints the median of several runs (each a fresh sequence of whole episodes), with no
state estimation (robots fed the truth: physics + sensing + baselines + game) and with
the world's own estimator. Wall-clock figures: the machine's load matters, so compare
ratios from the same run.
"""

from __future__ import annotations

import argparse
import statistics
import time

from robopursuit import Simulation, load_world


def episodes_rate(sim: Simulation, steps: int, first_seed: int = 1) -> float:
    """Steps/s of whole episodes of `sim` until at least `steps` control steps, after one
    untimed warm-up episode (caches, compiled kernels)."""
    sim.run_episode(seed=0)
    done, seed = 0, first_seed
    start = time.perf_counter()
    while done < steps:
        done += sim.run_episode(seed=seed).steps
        seed += 1
    return done / (time.perf_counter() - start)


def steps_per_second(world_name: str, estimator: str | None, steps: int) -> float:
    """Run whole episodes until at least `steps` control steps; return steps/s."""
    return episodes_rate(Simulation(load_world(world_name), seed=0, estimator=estimator), steps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="classic")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--steps", type=int, default=3000)
    args = parser.parse_args()
    world = load_world(args.world)
    configs = [("no estimation (truth)", "truth"),
               (f"world estimator ({world.params['estimation']['method']})", None)]
    print(f"world {args.world}: {world.n_robots} robots, baselines "
          f"{sorted({r.controller for r in world.robots})}, median of {args.runs} runs")
    for label, estimator in configs:
        rates = [steps_per_second(args.world, estimator, args.steps) for _ in range(args.runs)]
        print(f"  {label:<32s} {statistics.median(rates):8.0f} steps/s "
              f"(min {min(rates):.0f}, max {max(rates):.0f})")


if __name__ == "__main__":
    main()
