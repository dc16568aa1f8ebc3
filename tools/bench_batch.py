"""World-steps per second of the batched core and its gymnasium vector env, against VMAS.

    python tools/bench_batch.py                                   # every row, ~10 minutes
    python tools/bench_batch.py --sizes 1 256 --estimators ukf    # a few rows
    python tools/bench_batch.py --vmas-python /tmp/vmasenv/bin/python   # with VMAS rows

Each row runs in a fresh interpreter (so its peak memory is its own: the peak resident set
size, `resource.getrusage`), builds the batch, steps it for `--seconds` after a warm-up,
and prints world-steps/s: B × steps / wall time, on `classic` with baseline opponents
(directional pursuers, greedy evader) and the caller driving pursuer_0 with random moves.

Paths: ``core`` is `robopursuit.batch.BatchSimulation.step` (finished worlds reset);
``make_vec`` is ``gym.make_vec("robopursuit/PursuerMotion-v0", num_envs=B,
vectorization_mode="vector_entry_point")`` with random actions (observations encoded,
infos made, NEXT_STEP autoreset); ``single`` is today's one-world env
(``gym.make("robopursuit/PursuerMotion-v0")``), for B = 1. ``vmas`` is VMAS ``simple_tag``
(4 adversaries, 1 good agent, 2 landmarks, continuous random actions from
``env.get_random_action``, CPU) in the interpreter given by `--vmas-python`; without it
the VMAS rows are skipped. The machine's load (``os.getloadavg``) is printed with the
table: on a shared machine, compare rows of one run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIZES = (1, 16, 64, 256, 1024, 4096)
ESTIMATORS = ("truth", "ukf", "particle")

_VMAS_ROW = textwrap.dedent("""
    import json, resource, sys, time
    import torch, vmas
    b, seconds = int(sys.argv[1]), float(sys.argv[2])
    env = vmas.make_env("simple_tag", num_envs=b, device="cpu", continuous_actions=True,
                        num_good_agents=1, num_adversaries=4, num_landmarks=2)
    env.reset()
    def step():
        env.step([env.get_random_action(a) for a in env.agents])
    for _ in range(3):
        step()
    n, t0 = 0, time.perf_counter()
    while n < 3 or time.perf_counter() - t0 < seconds:
        step()
        n += 1
    dt = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"steps_per_s": b * n / dt, "peak_mib": peak,
                      "note": f"vmas {vmas.__version__}, torch {torch.__version__}, "
                              f"{torch.get_num_threads()} threads"}))
""")


def run_row(path: str, estimator: str, b: int, seconds: float) -> dict[str, float]:
    """One row, in this interpreter: world-steps/s and peak MiB."""
    import resource
    import time

    import numpy as np

    rng = np.random.default_rng(0)
    if path == "core":
        from robopursuit.batch import BatchSimulation

        sim = BatchSimulation("classic", b, estimator=estimator, driven=(0,))

        def step() -> None:
            rec = sim.step(rng.integers(0, 5, (b, 1)))
            if rec.done.any():
                sim.reset(worlds=rec.done)
    elif path == "make_vec":
        import gymnasium as gym

        import robopursuit.envs

        env = gym.make_vec("robopursuit/PursuerMotion-v0", num_envs=b,
                           vectorization_mode="vector_entry_point", estimator=estimator)
        env.reset(seed=0)

        def step() -> None:
            env.step(rng.integers(0, 5, b))
    elif path == "single":
        import gymnasium as gym

        import robopursuit.envs  # noqa: F401

        single = gym.make("robopursuit/PursuerMotion-v0", estimator=estimator)
        single.reset(seed=0)

        def step() -> None:
            _, _, terminated, truncated, _ = single.step(int(rng.integers(0, 5)))
            if terminated or truncated:
                single.reset()
    else:
        raise ValueError(path)
    for _ in range(3):
        step()
    n, t0 = 0, time.perf_counter()
    while n < 3 or time.perf_counter() - t0 < seconds:
        step()
        n += 1
    dt = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"steps_per_s": b * n / dt, "peak_mib": peak}


def _subprocess_row(cmd: list[str], env: dict[str, str] | None = None) -> dict | str:
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    if done.returncode != 0:
        tail = (done.stderr.strip().splitlines() or ["failed"])[-1]
        return f"failed: {tail[:120]}"
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    parser.add_argument("--estimators", nargs="+", default=list(ESTIMATORS),
                        choices=("truth", "raw", "ukf", "particle", "polar", "grid"))
    parser.add_argument("--paths", nargs="+", default=["single", "core", "make_vec"],
                        choices=("single", "core", "make_vec"))
    parser.add_argument("--seconds", type=float, default=3.0,
                        help="timed stepping per row (after a warm-up)")
    parser.add_argument("--max-world-steps", type=float, default=2e6,
                        help="skip rows whose estimator is run per world (particle) above "
                             "this B × seconds × 1,000 (they run ~1,000 world-steps/s)")
    parser.add_argument("--vmas-python", type=Path, default=None,
                        help="a Python with torch and vmas installed (its own venv)")
    parser.add_argument("--row", nargs=3, metavar=("PATH", "ESTIMATOR", "B"),
                        help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.row:
        path, estimator, b = args.row
        print(json.dumps(run_row(path, estimator, int(b), args.seconds)))
        return 0
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    rows: list[tuple[str, str, int, dict | str]] = []
    for estimator in args.estimators:
        for path in args.paths:
            for b in ([1] if path == "single" else args.sizes):
                if estimator == "particle" and b * args.seconds * 1000 > args.max_world_steps:
                    rows.append((path, estimator, b, "skipped (--max-world-steps)"))
                    continue
                cmd = [sys.executable, str(Path(__file__).resolve()), "--seconds",
                       str(args.seconds), "--row", path, estimator, str(b)]
                rows.append((path, estimator, b, _subprocess_row(cmd, env)))
                _print_row(rows[-1])
    if args.vmas_python is not None:
        if not args.vmas_python.exists():
            print(f"--vmas-python {args.vmas_python}: no such interpreter; VMAS rows skipped")
        else:
            for b in args.sizes:
                cmd = [str(args.vmas_python), "-c", _VMAS_ROW, str(b), str(args.seconds)]
                rows.append(("vmas simple_tag", "-", b, _subprocess_row(cmd)))
                _print_row(rows[-1])
    else:
        print("(no --vmas-python: VMAS rows skipped)")
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"\nclassic, baseline opponents, random actions; load average {load}; "
          f"{os.cpu_count()} CPUs\n")
    print("| path | estimator | B | world-steps/s | peak MiB |")
    print("|------|-----------|--:|--------------:|---------:|")
    for path, estimator, b, result in rows:
        if isinstance(result, str):
            print(f"| {path} | {estimator} | {b:,} | {result} | |")
        else:
            print(f"| {path} | {estimator} | {b:,} | {result['steps_per_s']:,.0f} | "
                  f"{result['peak_mib']:,.0f} |")
    return 0


def _print_row(row: tuple[str, str, int, dict | str]) -> None:
    path, estimator, b, result = row
    text = result if isinstance(result, str) else (
        f"{result['steps_per_s']:,.0f} world-steps/s, peak {result['peak_mib']:,.0f} MiB"
        + (f" ({result['note']})" if "note" in result else ""))
    print(f"{path:>16} {estimator:>9} B={b:<5} {text}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
