"""Multi-agent PPO with RLlib (Ray's RL library, new API stack) on robopursuit's PettingZoo
env: every robot an agent, the pursuers sharing one policy and the evader learning its own.

The env is `MotionParallelEnv` (moves as actions, beliefs as observations) behind RLlib's
`ParallelPettingZooEnv`; each env runner steps `--envs-per-runner` copies of it (RLlib's
vectorized multi-agent env runner), and `--env-runners` runners sample in parallel.

Locally (a Ray instance started by this script and stopped at its end)::

    python examples/rllib_multiagent_ppo.py --world small --iterations 20

On a Ray cluster: start the head (``ray start --head --port=6379``) and the workers
(``ray start --address=HEAD:6379``) on machines that have robopursuit's dependencies and
RLlib installed, then run the same script on the head or any machine that reaches it with
``--address HEAD:6379`` and as many runners as the cluster has CPUs to spare::

    python examples/rllib_multiagent_ppo.py --address 10.0.0.5:6379 --env-runners 16 \\
        --envs-per-runner 8 --iterations 200

The script first checks that something answers at the address within ``--connect-timeout``
seconds (``ray.init(address=...)`` to an address where nothing listens retries for
minutes), then ships this checkout's ``robopursuit`` package to the workers with the job
(``runtime_env={"py_modules": [...]}``), so the nodes need its dependencies, not
robopursuit itself.

RLlib needs torch and a few packages of its own (``pip install torch==2.13.0
"ray[rllib]"``); at ray 2.61 RLlib pins gymnasium 1.2.2, so install it in a virtual
environment of its own if gymnasium must stay at another version. Output: one line per
training iteration (timesteps sampled, episodes, mean return of the pursuers' and the
evader's policy), and with ``--json`` one JSON object at the end instead.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from typing import Any

#: The env's name in RLlib's registry.
ENV_NAME = "robopursuit_motion_parallel"


def make_env(config: dict[str, Any]) -> Any:
    """The RLlib multi-agent env: `MotionParallelEnv` of ``config`` behind
    `ParallelPettingZooEnv` (imported here: the env runners build it in their processes)."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from robopursuit.envs.parallel import MotionParallelEnv

    return ParallelPettingZooEnv(MotionParallelEnv(
        world=config.get("world", "small"), estimator=config.get("estimator"),
        max_cycles=config.get("max_cycles")))


def policy_of(agent_id: str, *args: Any, **kwargs: Any) -> str:
    """Agents ``pursuer_k`` share the ``pursuer`` policy; ``evader_0`` has ``evader``."""
    del args, kwargs
    return agent_id.split("_", 1)[0]


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", default="small", help="bundled world or TOML path (small)")
    ap.add_argument("--estimator", default=None, help="every robot's estimator (the world's)")
    ap.add_argument("--max-cycles", type=int, default=300,
                    help="steps after which an episode is truncated (300)")
    ap.add_argument("--iterations", type=int, default=10, help="training iterations (10)")
    ap.add_argument("--env-runners", type=int, default=1,
                    help="env runner processes (1; 0 samples in the driver)")
    ap.add_argument("--envs-per-runner", type=int, default=4,
                    help="envs each runner steps (4)")
    ap.add_argument("--train-batch", type=int, default=2000,
                    help="env steps per training iteration (2000)")
    ap.add_argument("--minibatch", type=int, default=500, help="PPO minibatch (500)")
    ap.add_argument("--epochs", type=int, default=4, help="PPO epochs per batch (4)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--address", default=None,
                    help="a running Ray cluster's HOST:PORT (default: a local Ray instance)")
    ap.add_argument("--connect-timeout", type=float, default=10.0,
                    help="seconds to wait for --address to answer (10)")
    ap.add_argument("--json", action="store_true", help="print one JSON object at the end")
    args = ap.parse_args(argv)
    for name in ("iterations", "envs_per_runner", "train_batch", "minibatch", "epochs",
                 "max_cycles"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.env_runners < 0:
        ap.error("--env-runners must be >= 0")
    return args


def build_config(args: argparse.Namespace) -> Any:
    """The `PPOConfig`: new API stack, two policies, vectorized env runners."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    env_config = {"world": args.world, "estimator": args.estimator,
                  "max_cycles": args.max_cycles}
    return (
        PPOConfig()
        .api_stack(enable_rl_module_and_learner=True,
                   enable_env_runner_and_connector_v2=True)
        .environment(ENV_NAME, env_config=env_config)
        .env_runners(num_env_runners=args.env_runners,
                     num_envs_per_env_runner=args.envs_per_runner,
                     num_cpus_per_env_runner=1)
        .multi_agent(policies={"pursuer", "evader"}, policy_mapping_fn=policy_of)
        .rl_module(rl_module_spec=MultiRLModuleSpec(
            rl_module_specs={"pursuer": RLModuleSpec(), "evader": RLModuleSpec()}))
        .training(train_batch_size_per_learner=args.train_batch,
                  minibatch_size=args.minibatch, num_epochs=args.epochs, lr=3e-4,
                  gamma=0.99)
        .debugging(seed=args.seed)
    )


def connect(args: argparse.Namespace) -> Any:
    """Start a local Ray instance, or join the cluster at ``--address`` (checked first,
    with a bounded timeout)."""
    import ray

    from robopursuit.jobs import BackendError, check_address, ray_runtime_env

    if args.address:
        try:
            check_address(args.address, timeout_s=args.connect_timeout)
        except BackendError as exc:
            print(f"error: {exc}", file=sys.stderr)
            raise SystemExit(2) from None
    ray.init(address=args.address, include_dashboard=False, log_to_driver=False,
             runtime_env=ray_runtime_env(args.address))
    return ray


def main(argv: Sequence[str] | None = None) -> int:
    """Train and print each iteration's returns."""
    args = parse_args(argv)
    try:
        import ray.rllib
        import torch
        from ray.tune.registry import register_env
    except ImportError as exc:
        print(f"error: this example needs RLlib and torch ({exc}); "
              f"pip install torch==2.13.0 'ray[rllib]'", file=sys.stderr)
        return 2
    torch.set_num_threads(1)  # small MLPs on a 2-core machine: threads cost more than they give
    ray = connect(args)
    rows: list[dict[str, Any]] = []
    try:
        register_env(ENV_NAME, make_env)
        algo = build_config(args).build_algo()
        start = time.perf_counter()
        for it in range(1, args.iterations + 1):
            result = algo.train()
            runners = result.get("env_runners", {})
            returns = runners.get("module_episode_returns_mean", {})
            row = {"iteration": it,
                   "env_steps": int(result.get("num_env_steps_sampled_lifetime",
                                               runners.get("num_env_steps_sampled_lifetime",
                                                           0))),
                   "episodes": int(runners.get("num_episodes_lifetime", 0)),
                   "pursuer_return": returns.get("pursuer"),
                   "evader_return": returns.get("evader"),
                   "wall_s": round(time.perf_counter() - start, 2)}
            rows.append(row)
            if not args.json:
                print(f"iter {it:3d}  steps {row['env_steps']:7d}  episodes "
                      f"{row['episodes']:5d}  return pursuer {row['pursuer_return']}  "
                      f"evader {row['evader_return']}  {row['wall_s']:.0f} s", flush=True)
        algo.stop()
    finally:
        ray.shutdown()
    if args.json:
        print(json.dumps({"world": args.world, "env_runners": args.env_runners,
                          "envs_per_runner": args.envs_per_runner, "iterations": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
