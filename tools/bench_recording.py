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

With ``--train pursuers|evader|both`` it times a *training run* instead
(`experiments.train_run`, learners choosing behaviors and learning every step, metrics
and checkpoints written every episode), unrecorded and recording every episode
(``train --record FILE --record-every 1``), interleaved the same way.

Usage::

    python tools/bench_recording.py [--world classic] [--episodes 3] [--repeats 5]
    python tools/bench_recording.py --train pursuers [--world classic] [--episodes 3]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from robopursuit.cli import play_episode
from robopursuit.experiments import build_world, train_config, train_run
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
    parser.add_argument("--train", choices=("pursuers", "evader", "both"), default=None,
                        help="time a training run with these learners instead")
    args = parser.parse_args()
    if args.train:
        bench_train(args)
        return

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

            # What a recording costs before its first step and after its last: file sink,
            # blueprint, the static arena, and closing (paid once per file).
            t0 = time.perf_counter()
            with Recorder.open(world, Path(tmp) / "empty.rrd"):
                pass
            times.setdefault("open+close", []).append(time.perf_counter() - t0)

    plain = statistics.median(times["plain"])
    plain_cpu = statistics.median(cpu["plain"])
    print(f"world {world.name} ({world.n_robots} robots, estimator {sim.estimator_name}), "
          f"{args.episodes} episodes = {steps} records, {args.repeats} repeats (median)")
    print_rows({k: v for k, v in times.items() if k in cpu}, cpu, steps, plain, plain_cpu)
    rec = statistics.median(times["recorded"])
    rec_cpu = statistics.median(cpu["recorded"])
    fixed = statistics.median(times["open+close"])
    print(f"  recording overhead: wall {(rec - plain) / steps * 1e3:.3f} ms/step, cpu "
          f"{(rec_cpu - plain_cpu) / steps * 1e3:.3f} ms/step; file {size / 1e6:.2f} MB "
          f"({size / steps / 1e3:.2f} kB/step)")
    print(f"  of which once per file (open + close an empty recording): {fixed * 1e3:.1f} ms; "
          f"without it the recorded steps take {(rec - fixed) / plain:.2f}x the plain ones "
          "(the ratio a long run tends to)")


def print_rows(times: dict[str, list[float]], cpu: dict[str, list[float]], steps: int,
               plain: float, plain_cpu: float) -> None:
    """One line per variant: median wall and CPU time per step, and their ratios to the
    unrecorded variant's (`plain`, `plain_cpu`)."""
    for name, values in times.items():
        med, med_cpu = statistics.median(values), statistics.median(cpu[name])
        print(f"  {name:<15s} wall {med:7.3f} s = {med / steps * 1e3:6.3f} ms/step, ratio "
              f"{med / plain:5.2f} (min {min(values):.3f}, max {max(values):.3f}) | cpu "
              f"{med_cpu / steps * 1e3:6.3f} ms/step, ratio {med_cpu / plain_cpu:5.2f}")


def bench_train(args: argparse.Namespace) -> None:
    """Training episodes unrecorded and recorded (every episode), interleaved."""
    config = train_config(args.world, args.train, args.episodes, args.seed,
                          estimator=args.estimator)
    world = build_world(config)
    times: dict[str, list[float]] = {"train": [], "train-recorded": []}
    cpu: dict[str, list[float]] = {k: [] for k in times}
    size = steps = 0
    with tempfile.TemporaryDirectory() as tmp:
        train_run({**config, "episodes": 1}, Path(tmp) / "warm", progress=False)  # warm-up
        for k in range(args.repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            train_run(config, Path(tmp) / f"plain{k}", progress=False)
            times["train"].append(time.perf_counter() - t0)
            cpu["train"].append(time.process_time() - c0)

            path = Path(tmp) / f"rec{k}.rrd"
            t0, c0 = time.perf_counter(), time.process_time()
            with Recorder.open(world, path) as recorder:
                train_run(config, Path(tmp) / f"rec{k}", progress=False, recorder=recorder,
                          record_every=1)
                steps = recorder.steps_logged
            times["train-recorded"].append(time.perf_counter() - t0)
            cpu["train-recorded"].append(time.process_time() - c0)
            size = path.stat().st_size
    plain, plain_cpu = statistics.median(times["train"]), statistics.median(cpu["train"])
    print(f"world {world.name}, training {args.train}, {args.episodes} episodes = {steps} "
          f"records, {args.repeats} repeats (median)")
    print_rows(times, cpu, steps, plain, plain_cpu)
    print(f"  file {size / 1e6:.2f} MB ({size / steps / 1e3:.2f} kB/step, "
          f"{size / args.episodes / 1e6:.2f} MB/episode)")


if __name__ == "__main__":
    main()
