"""Does the driven robot matter? Scores of simple policies on a behavior-level gymnasium id.

On the same held-out episodes (paired: each episode's simulation seed, from ``info["seed"]``,
is replayed by every row), the script plays a random policy, every constant behavior, and
the world's own baseline controller for the driven robot (``Simulation.run_episode`` on
the env's world and seed). When all rows score alike, the driven robot rarely changes the
outcome and a learner has no signal to learn from.

    python tools/env_signal.py --id robopursuit/LonePursuer-v0 --world classic --episodes 30

Scores are the game's, from the evader's side (lower is better for the pursuers).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

import gymnasium as gym
import numpy as np

import robopursuit.envs  # registers the robopursuit/... gymnasium ids
from robopursuit.simulation import Simulation
from robopursuit.stats import mean_ci

#: Seeds of the episodes (``reset(seed=EVAL_SEED0 + k)``).
EVAL_SEED0 = 1_000_000


def play(env: gym.Env, episodes: int, choose: Callable[[np.random.Generator], int]
         ) -> tuple[list[float], list[int], int]:
    """Scores, simulation seeds and captures of `episodes` episodes, actions from `choose`."""
    rng = np.random.default_rng(0)
    scores, seeds, captured = [], [], 0
    for k in range(episodes):
        _, info = env.reset(seed=EVAL_SEED0 + k)
        seeds.append(int(info["seed"]))
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(choose(rng))
            done = terminated or truncated
        scores.append(float(info["score"]))
        captured += info["outcome"] == "captured"
    return scores, seeds, captured


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--id", default="robopursuit/LonePursuer-v0",
                   choices=[i for i in robopursuit.envs.ENV_IDS if "Motion" not in i])
    p.add_argument("--world", default="classic")
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--hold-steps", type=int, default=5)
    args = p.parse_args(argv)
    env = gym.make(args.id, world=args.world, hold_steps=args.hold_steps)
    names = env.unwrapped.behavior_names
    rows: dict[str, tuple[list[float], int]] = {}
    scores, seeds, captured = play(env, args.episodes,
                                   lambda rng: int(rng.integers(len(names))))
    rows["random behaviors"] = (scores, captured)
    for b, name in enumerate(names):
        scores, _, captured = play(env, args.episodes, lambda rng, b=b: b)
        rows[f"always {name}"] = (scores, captured)
    sim = Simulation(env.unwrapped.world)
    results = [sim.run_episode(seed) for seed in seeds]
    controller = env.unwrapped.world.robots[env.unwrapped.index].controller
    rows[f"the world's baseline ({controller})"] = ([r.score for r in results],
                                                    sum(r.captured for r in results))
    print(f"{args.id} on {args.world} (hold_steps={args.hold_steps}), driving "
          f"{env.unwrapped.robot}; {args.episodes} episodes, paired seeds. "
          "Score is the evader's: lower is better for the pursuers.")
    print(f"{'policy':34s} {'mean score ± 95% CI':>21s} {'capture':>8s}")
    for name, (scores, captured) in rows.items():
        ci = mean_ci(scores)
        print(f"{name:34s} {ci.mean:>12.1f} ± {ci.half_width:<6.1f} "
              f"{100 * captured / args.episodes:>7.0f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
