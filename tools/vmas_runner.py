"""VMAS ``simple_tag`` world-steps per second with random actions: the batched peer that
`tools/bench_batch.py` compares robopursuit's batched core against.

This script runs inside VMAS's own virtual environment and imports neither robopursuit
nor anything of this repository (VMAS needs torch; the project does not). Set that
environment up once (torch 2.13.0 resolves the CPU build on these machines):

    python -m venv /tmp/vmasenv
    /tmp/vmasenv/bin/pip install torch==2.13.0 vmas

Usage:

    /tmp/vmasenv/bin/python tools/vmas_runner.py --envs 256 --steps 200 [--threads 1]
        [--warmup 10] [--seed 0] [--max-steps 0]
    python tools/bench_batch.py --vmas-python /tmp/vmasenv/bin/python   # calls this script

It prints one JSON line:

    {"envs": 256, "steps": 200, "seconds": 4.3, "world_steps_per_s": 11900.0,
     "peak_rss_mb": 412.0, "threads": 1, "scenario": "simple_tag", "vmas": "1.5.2",
     "torch": "2.13.0+cpu"}

The scenario is the one issue 22 names, with robopursuit's `classic` agent counts:
4 adversaries (pursuers), 1 good agent (the evader), 2 landmarks, continuous actions,
on the CPU. VMAS's ``simple_tag`` has no walls, no maze, no sensing noise and no
estimation. Each timed step draws a random action for every agent
(`Environment.get_random_action`) and calls `Environment.step` on all `--envs` worlds at
once; ``world_steps_per_s`` is envs × steps / seconds over the timed steps (the `--warmup`
steps before them are not timed). ``simple_tag`` episodes never end by themselves; with
``--max-steps K`` (> 0) VMAS truncates them at K steps and the worlds that are done are
reset one by one with `Environment.reset_at`, as a training loop would. ``peak_rss_mb`` is
the process's peak resident memory (``ru_maxrss``) at the end, torch included.
``--threads`` is `torch.set_num_threads` (1 by default: the fastest on these 2-core
machines at every batch size measured; see docs/drafts/clients.md).
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, required=True, help="worlds stepped at once")
    ap.add_argument("--steps", type=int, required=True, help="timed steps")
    ap.add_argument("--warmup", type=int, default=10, help="untimed steps first")
    ap.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    ap.add_argument("--seed", type=int, default=0, help="VMAS's and torch's seed")
    ap.add_argument("--max-steps", type=int, default=0,
                    help="truncate episodes at this many steps and reset them (0: never)")
    args = ap.parse_args(argv)
    for name in ("envs", "steps", "threads"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} must be >= 1; got {getattr(args, name)}")
    if args.warmup < 0 or args.max_steps < 0:
        ap.error("--warmup and --max-steps must be >= 0")
    return args


def main(argv: list[str] | None = None) -> int:
    """Run the measurement and print its JSON line; 2 when VMAS is not installed."""
    args = parse_args(argv)
    try:
        import torch
        import vmas
    except ImportError as exc:
        print(f"vmas_runner: {exc}; run this script with the Python of a virtual environment "
              f"that has torch and vmas (pip install torch==2.13.0 vmas)", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    env = vmas.make_env("simple_tag", num_envs=args.envs, device="cpu",
                        continuous_actions=True, seed=args.seed,
                        max_steps=args.max_steps or None, num_good_agents=1,
                        num_adversaries=4, num_landmarks=2)
    env.reset()

    def step() -> None:
        actions = [env.get_random_action(agent) for agent in env.agents]
        _, _, dones, _ = env.step(actions)
        if args.max_steps:
            for index in torch.nonzero(dones).flatten().tolist():
                env.reset_at(index)

    with torch.no_grad():
        for _ in range(args.warmup):
            step()
        start = time.perf_counter()
        for _ in range(args.steps):
            step()
        seconds = time.perf_counter() - start
    peak_rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux
    print(json.dumps({"envs": args.envs, "steps": args.steps, "seconds": round(seconds, 4),
                      "world_steps_per_s": round(args.envs * args.steps / seconds, 1),
                      "peak_rss_mb": round(peak_rss_mb, 1), "threads": args.threads,
                      "scenario": "simple_tag", "vmas": getattr(vmas, "__version__", ""),
                      "torch": torch.__version__}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
