"""Benchmark: what recording costs. Prints figures; asserts nothing.

Plays the same episodes (same world, same seeds) three ways, interleaved and repeated so
that machine noise hits all three alike, and reports the median wall-clock time of each
and the median CPU time of the process
(all its threads: Rerun encodes and writes in background threads, so on a busy machine
the CPU time is the steadier measure of the work recording adds):

- ``plain``: ``Simulation.run_episode`` — the loop as it is;
- ``cli-unrecorded``: the `robopursuit run` code path without ``--record`` (should match
  ``plain``: without a recorder nothing recording-related runs);
- ``recorded``: the same episodes through a `Recorder` writing an ``.rrd`` file, including
  creating the recorder and closing the file (everything a ``--record`` run pays).

Usage::

    python tools/bench_recording.py [--world classic] [--episodes 3] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from robopursuit.cli import play_episode
from robopursuit.recording import Recorder
from robopursuit.simulation import Simulation
from robopursuit.world import load_world


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--world", default="classic")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--estimator", default=None)
    args = parser.parse_args()

    world = load_world(args.world)
    sim = Simulation(world, seed=args.seed, estimator=args.estimator)
    seeds = range(args.seed, args.seed + args.episodes)
    times: dict[str, list[float]] = {"plain": [], "cli-unrecorded": [], "recorded": []}
    cpu: dict[str, list[float]] = {k: [] for k in times}
    steps = 0
    size = 0
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.rrd"
        sim.run_episode(args.seed)  # warm-up: compiled kernels, caches
        for _ in range(args.repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            steps = sum(sim.run_episode(s).steps + 1 for s in seeds)
            times["plain"].append(time.perf_counter() - t0)
            cpu["plain"].append(time.process_time() - c0)

            t0, c0 = time.perf_counter(), time.process_time()
            for s in seeds:
                play_episode(sim, s, None)
            times["cli-unrecorded"].append(time.perf_counter() - t0)
            cpu["cli-unrecorded"].append(time.process_time() - c0)

            t0, c0 = time.perf_counter(), time.process_time()
            with Recorder.open(world, path) as recorder:
                for s in seeds:
                    play_episode(sim, s, recorder)
            times["recorded"].append(time.perf_counter() - t0)
            cpu["recorded"].append(time.process_time() - c0)
            size = path.stat().st_size

    plain = statistics.median(times["plain"])
    plain_cpu = statistics.median(cpu["plain"])
    print(f"world {world.name} ({world.n_robots} robots, estimator {sim.estimator_name}), "
          f"{args.episodes} episodes = {steps} records, {args.repeats} repeats (median)")
    for name, values in times.items():
        med, med_cpu = statistics.median(values), statistics.median(cpu[name])
        print(f"  {name:<15s} wall {med:7.3f} s = {med / steps * 1e3:6.3f} ms/step, ratio "
              f"{med / plain:5.2f} (min {min(values):.3f}, max {max(values):.3f}) | cpu "
              f"{med_cpu / steps * 1e3:6.3f} ms/step, ratio {med_cpu / plain_cpu:5.2f}")
    rec = statistics.median(times["recorded"])
    rec_cpu = statistics.median(cpu["recorded"])
    print(f"  recording overhead: wall {(rec - plain) / steps * 1e3:.3f} ms/step, cpu "
          f"{(rec_cpu - plain_cpu) / steps * 1e3:.3f} ms/step; file {size / 1e6:.2f} MB "
          f"({size / steps / 1e3:.2f} kB/step)")


if __name__ == "__main__":
    main()
