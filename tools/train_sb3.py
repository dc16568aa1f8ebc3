"""Train an off-the-shelf learner (Stable-Baselines3 DQN or PPO) on robopursuit/Pursuer-v0.

One pursuer (``pursuer_0``) chooses behaviors through the gymnasium env; its teammates and
the evader are the world's baselines. After training, the script evaluates, on the same
held-out episodes (identical simulation seeds, so the comparison is paired):

* the SB3 policy (deterministic) through the env;
* the directional baseline: the world's own controllers, ``pursuer_0`` included;
* the project's own `LinearQ` (learning.py), trained for ``--linearq-episodes`` episodes in
  the project's loop (`LearningController` in a `Simulation`) on the same robot, frozen.

Scores are the game's, from the evader's side: lower is better for the pursuers.

    python tools/train_sb3.py --world classic --algo dqn --timesteps 30000

Stable-Baselines3 is an optional extra, not a dependency of robopursuit. On a CPU-only
machine install torch first, or pip pulls a multi-GB CUDA build:

    pip install torch==2.13.0 && pip install stable-baselines3
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path

import gymnasium as gym
import numpy as np

import robopursuit.envs  # registers the robopursuit/... gymnasium ids
from robopursuit.controllers import ControllerContext
from robopursuit.features import FEATURE_NAMES
from robopursuit.learning import LearningController, LearningParams, LinearQ
from robopursuit.navigation import navigation_grid
from robopursuit.simulation import Simulation
from robopursuit.stats import mean_ci
from robopursuit.world import World, WorldError, load_world

ENV_ID = "robopursuit/Pursuer-v0"
#: Seeds of the evaluation episodes start here (training uses the --seed stream).
EVAL_SEED0 = 1_000_000
SB3_MISSING = ("Stable-Baselines3 is not installed (an optional extra). On CPU: "
               "pip install torch==2.13.0 && pip install stable-baselines3")


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--world", default="classic", help="bundled world or TOML path (classic)")
    p.add_argument("--algo", choices=("dqn", "ppo"), default="dqn")
    p.add_argument("--timesteps", type=int, default=30_000,
                   help="SB3 training budget in env steps (decisions) (30000)")
    p.add_argument("--hold-steps", type=int, default=None,
                   help="control steps per decision (default: the world's "
                        "[learning] persistence_steps, as LinearQ uses)")
    p.add_argument("--linearq-episodes", type=int, default=300,
                   help="training episodes of the project's LinearQ (300)")
    p.add_argument("--eval-episodes", type=int, default=50, help="held-out episodes (50)")
    p.add_argument("--estimator", default=None, help="estimator (default: the world's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None,
                   help="write results.json and the SB3 model under "
                        "OUT/{world}__sb3_{algo}__{seed}__{time}/")
    p.add_argument("--json", action="store_true", help="print one JSON object, nothing else")
    args = p.parse_args(argv)
    for name in ("timesteps", "linearq_episodes", "eval_episodes"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    return args


def summarize(name: str, episodes: list[dict], seconds: float) -> dict:
    """Mean score ± 95 % CI, capture rate and mean length of one controller's episodes."""
    scores = [e["score"] for e in episodes]
    ci = mean_ci(scores)
    return {"controller": name, "mean_score": ci.mean, "ci95": ci.half_width,
            "capture_rate": float(np.mean([e["outcome"] == "captured" for e in episodes])),
            "mean_steps": float(np.mean([e["steps"] for e in episodes])),
            "episodes": len(episodes), "seconds": seconds, "scores": scores}


def evaluate_env(env: gym.Env, policy: Callable[[np.ndarray], int], n: int
                 ) -> tuple[list[dict], list[int]]:
    """Episodes of `policy` through the env on the held-out seeds, and their sim seeds."""
    episodes, sim_seeds = [], []
    for k in range(n):
        obs, info = env.reset(seed=EVAL_SEED0 + k)
        sim_seeds.append(int(info["seed"]))
        done = False
        chosen: Counter[str] = Counter()
        while not done:
            obs, _, terminated, truncated, info = env.step(policy(obs))
            chosen[str(info["behavior"])] += 1
            done = terminated or truncated
        episodes.append({"score": info["score"], "outcome": info["outcome"],
                         "steps": info["step"], "seed": sim_seeds[-1],
                         "behaviors": dict(chosen)})
    return episodes, sim_seeds


def evaluate_sim(sim: Simulation, sim_seeds: list[int]) -> list[dict]:
    """Episodes of a simulation's own controllers on the given seeds."""
    out = []
    for seed in sim_seeds:
        r = sim.run_episode(seed)
        out.append({"score": r.score, "outcome": r.outcome, "steps": r.steps, "seed": seed})
    return out


def train_linear_q(world: World, index: int, episodes: int, seed: int) -> LinearQ:
    """The project's LinearQ for robot `index`, trained in the project's own loop."""
    nav = navigation_grid(world.arena)
    params = LearningParams.from_world(world)
    learner = LinearQ(FEATURE_NAMES["pursuer"], tuple(world.params["behaviors"]["pursuer"]),
                      params, initial_q=params.initial_q("pursuer"))
    controller = LearningController(ControllerContext(world, nav, index), learner)
    sim = Simulation(world, controllers={index: controller})
    for e in range(episodes):
        sim.run_episode(seed * 100_003 + e)
    return learner


def make_model(algo: str, env: gym.Env, args: argparse.Namespace, gamma: float):
    """An SB3 model with modest, documented settings for this small problem."""
    from stable_baselines3 import DQN, PPO

    if algo == "dqn":
        return DQN("MlpPolicy", env, seed=args.seed, gamma=gamma, verbose=0,
                   learning_starts=min(1000, args.timesteps // 10), buffer_size=50_000,
                   exploration_fraction=0.3, exploration_final_eps=0.02,
                   target_update_interval=500, train_freq=4, batch_size=64)
    n_steps = 512 if args.timesteps >= 5_000 else 64
    return PPO("MlpPolicy", env, seed=args.seed, gamma=gamma, verbose=0, n_steps=n_steps,
               batch_size=64, n_epochs=10, ent_coef=0.01)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        world = load_world(args.world)
        if args.estimator:
            world = world.with_overrides(estimation={"method": args.estimator})
    except WorldError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        import stable_baselines3  # noqa: F401
        import torch
    except ImportError:
        print(SB3_MISSING, file=sys.stderr)
        return 2
    torch.set_num_threads(1)  # small MLPs: threads cost more than they give on 2 cores
    hold = args.hold_steps or int(world.params["learning"]["persistence_steps"])
    # The same discount per control step as LinearQ's γ, over one k-step decision.
    gamma = float(world.params["learning"]["gamma"]) ** hold
    env = gym.make(ENV_ID, world=world, hold_steps=hold)
    index = env.unwrapped.index
    robot = env.unwrapped.robot

    t0 = time.perf_counter()
    model = make_model(args.algo, env, args, gamma)
    # SB3's default logger makes a /tmp/SB3-<time> folder on every learn(), even when it
    # writes nothing: a logger without outputs keeps the disk clean.
    from stable_baselines3.common.logger import Logger
    model.set_logger(Logger(folder=None, output_formats=[]))
    model.learn(total_timesteps=args.timesteps)
    train_s = time.perf_counter() - t0

    def sb3_policy(obs: np.ndarray) -> int:
        action, _ = model.predict(obs, deterministic=True)
        return int(action)

    eval_env = gym.make(ENV_ID, world=world, hold_steps=hold)
    t0 = time.perf_counter()
    sb3_eps, sim_seeds = evaluate_env(eval_env, sb3_policy, args.eval_episodes)
    rows = [summarize(f"SB3 {args.algo.upper()} ({args.timesteps} steps)", sb3_eps,
                      train_s + time.perf_counter() - t0)]
    usage = sum((Counter(e["behaviors"]) for e in sb3_eps), Counter())
    rows[0]["behavior_share"] = {b: n / max(sum(usage.values()), 1)
                                 for b, n in usage.most_common()}

    t0 = time.perf_counter()
    directional = evaluate_sim(Simulation(world), sim_seeds)
    rows.insert(0, summarize(f"{world.robots[index].controller} (the world's baseline)",
                             directional, time.perf_counter() - t0))

    t0 = time.perf_counter()
    learner = train_linear_q(world, index, args.linearq_episodes, args.seed)
    frozen = LearningController(ControllerContext(world, navigation_grid(world.arena), index),
                                learner, learning=False)
    linear = evaluate_sim(Simulation(world, controllers={index: frozen}), sim_seeds)
    rows.insert(1, summarize(f"LinearQ ({args.linearq_episodes} episodes)", linear,
                             time.perf_counter() - t0))

    base = np.array(rows[0]["scores"])
    for r in rows:
        # Paired: the same simulation seeds, so the difference cancels most episode noise.
        diff = mean_ci(list(np.array(r["scores"]) - base))
        r["vs_baseline"], r["vs_baseline_ci95"] = diff.mean, diff.half_width
    result = {"world": world.name, "robot": robot, "algo": args.algo,
              "timesteps": args.timesteps, "hold_steps": hold, "seed": args.seed,
              "eval_episodes": args.eval_episodes,
              "estimator": world.params["estimation"]["method"],
              "version": robopursuit.__version__, "results": rows}
    if args.out is not None:
        run = args.out / f"{world.name}__sb3_{args.algo}__{args.seed}__{int(time.time())}"
        run.mkdir(parents=True, exist_ok=True)
        model.save(run / "model")
        (run / "results.json").write_text(json.dumps(result, indent=1) + "\n")
        result["run_dir"] = str(run)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"{ENV_ID} on {world.name}: {robot} learns (one decision per {hold} control steps), "
          f"the other robots are the world's; {args.eval_episodes} held-out episodes, "
          f"paired seeds. Score is the evader's: lower is better for the pursuers.")
    print(f"{'controller':36} {'mean score ± 95% CI':>20} {'vs baseline (paired)':>21} "
          f"{'capture':>8} {'steps':>6} {'time s':>7}")
    for r in rows:
        print(f"{r['controller']:36} {r['mean_score']:>10.1f} ± {r['ci95']:<7.1f} "
              f"{r['vs_baseline']:>+11.1f} ± {r['vs_baseline_ci95']:<7.1f} "
              f"{r['capture_rate']:>8.0%} {r['mean_steps']:>6.0f} {r['seconds']:>7.0f}")
    share = rows[-1]["behavior_share"]
    print("SB3 policy's behaviors: " + ", ".join(f"{b} {p:.0%}" for b, p in share.items()))
    if args.out is not None:
        print(f"wrote {result['run_dir']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
