"""PettingZoo → SuperSuit → Stable-Baselines3 PPO on robopursuit's behavior-level game.

PettingZoo's own SB3 tutorial, unchanged: ``pursuit_v0.parallel_env()`` (every robot an
agent; one observation and action space for all, with a ``role`` entry first) goes through
SuperSuit's ``pettingzoo_env_to_vec_env_v1`` and ``concat_vec_envs_v1`` into PPO, which
trains ONE policy for every agent, pursuers and evader alike (self-play). The script then
evaluates, on the same held-out episodes for every row (paired simulation seeds):

* the pursuers: PPO, every pursuer ``chase``, and random behaviors, each against the
  evader choosing ``collect-safe``;
* the evader: PPO, ``collect-safe``, and random, each against pursuers that ``chase``.

Scores are the game's, from the evader's side (higher is better for the evader).

    python tools/train_pettingzoo_sb3.py --world classic --timesteps 100000

Stable-Baselines3 and SuperSuit are optional (``pip install torch==2.13.0 &&
pip install stable-baselines3 supersuit``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence

import numpy as np

from robopursuit.envs import pursuit_v0
from robopursuit.stats import mean_ci

#: Seeds of the evaluation episodes start here (training uses the --seed stream).
EVAL_SEED0 = 1_000_000
#: A policy of the evaluation: (agent, its observation, generator) → its action.
Policy = Callable[[str, np.ndarray, np.random.Generator], int]


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--world", default="classic", help="bundled world or TOML path (classic)")
    p.add_argument("--timesteps", type=int, default=100_000,
                   help="PPO budget in agent decisions, all agents and copies (100000)")
    p.add_argument("--hold-steps", type=int, default=5,
                   help="control steps per decision (5, the project's learners' default)")
    p.add_argument("--copies", type=int, default=4, help="env copies in the vector env (4)")
    p.add_argument("--eval-episodes", type=int, default=30, help="held-out episodes (30)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print one JSON object, nothing else")
    args = p.parse_args(argv)
    for name in ("timesteps", "hold_steps", "copies", "eval_episodes"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    return args


def train(args: argparse.Namespace):  # -> stable_baselines3.PPO
    """The tutorial's path: parallel env → SuperSuit vector env → PPO."""
    import supersuit as ss
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)  # default threads made PPO 2-6x slower on 2 shared cores
    torch.manual_seed(args.seed)
    env = pursuit_v0.parallel_env(world=args.world, hold_steps=args.hold_steps)
    env.reset(seed=args.seed)
    env = ss.pettingzoo_env_to_vec_env_v1(env)
    env = ss.concat_vec_envs_v1(env, args.copies, num_cpus=1, base_class="stable_baselines3")
    model = PPO("MlpPolicy", env, n_steps=256, batch_size=256, learning_rate=3e-4,
                verbose=0)
    model.learn(total_timesteps=args.timesteps)
    return model


def evaluate(args: argparse.Namespace, pursuers: Policy, evader: Policy) -> dict:
    """Mean score ± 95 % CI, capture rate and the behaviors chosen, over the held-out
    episodes, `pursuers` choosing for every pursuer and `evader` for the evader."""
    env = pursuit_v0.parallel_env(world=args.world, hold_steps=args.hold_steps)
    rng = np.random.default_rng(args.seed)
    scores, captured, chosen = [], 0, Counter()
    for k in range(args.eval_episodes):
        observations, infos = env.reset(seed=EVAL_SEED0 + k)
        while env.agents:
            actions = {a: (evader if a.startswith("evader") else pursuers)(a, observations[a],
                                                                            rng)
                       for a in env.agents}
            observations, _, _, _, infos = env.step(actions)
            chosen.update(f"{a.split('_')[0]}:{infos[a]['behavior']}" for a in infos)
        last = infos["evader_0"]
        scores.append(float(last["score"]))
        captured += last["outcome"] == "captured"
    ci = mean_ci(scores)
    return {"mean_score": ci.mean, "ci95": ci.half_width,
            "capture_rate": captured / args.eval_episodes, "scores": scores,
            "behaviors": dict(chosen.most_common())}


def fixed(env, behavior: str) -> Policy:
    """Always the behavior named `behavior` (the agent's own list)."""
    def policy(agent: str, obs: np.ndarray, rng: np.random.Generator) -> int:
        del obs, rng
        return env.behavior_names[agent].index(behavior)
    return policy


def random_behaviors(env) -> Policy:
    """A uniformly random behavior of the agent's own list, each decision."""
    def policy(agent: str, obs: np.ndarray, rng: np.random.Generator) -> int:
        del obs
        return int(rng.integers(len(env.behavior_names[agent])))
    return policy


def ppo_policy(model) -> Policy:
    """The trained shared policy, deterministic."""
    def policy(agent: str, obs: np.ndarray, rng: np.random.Generator) -> int:
        del agent, rng
        action, _ = model.predict(obs, deterministic=True)
        return int(action)
    return policy


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        import stable_baselines3  # noqa: F401
        import supersuit  # noqa: F401
    except ImportError:
        print("needs Stable-Baselines3 and SuperSuit: pip install torch==2.13.0 && "
              "pip install stable-baselines3 supersuit", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    model = train(args)
    train_s = time.perf_counter() - t0
    env = pursuit_v0.parallel_env(world=args.world, hold_steps=args.hold_steps)
    ppo = ppo_policy(model)
    rows = {
        "pursuers: PPO vs evader collect-safe": (ppo, fixed(env, "collect-safe")),
        "pursuers: chase vs evader collect-safe": (fixed(env, "chase"),
                                                   fixed(env, "collect-safe")),
        "pursuers: random vs evader collect-safe": (random_behaviors(env),
                                                    fixed(env, "collect-safe")),
        "evader: PPO vs pursuers chase": (fixed(env, "chase"), ppo),
        "evader: collect-safe vs pursuers chase": (fixed(env, "chase"),
                                                   fixed(env, "collect-safe")),
        "evader: random vs pursuers chase": (fixed(env, "chase"), random_behaviors(env)),
    }
    results = {name: evaluate(args, *policies) for name, policies in rows.items()}
    out = {"world": args.world, "timesteps": args.timesteps, "hold_steps": args.hold_steps,
           "copies": args.copies, "seed": args.seed, "train_s": train_s,
           "eval_episodes": args.eval_episodes, "results": results}
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"pursuit_v0 on {args.world}: one PPO policy for every agent, "
          f"{args.timesteps} decisions ({train_s:.0f} s), hold_steps={args.hold_steps}; "
          f"{args.eval_episodes} held-out episodes, paired seeds. Score is the evader's.")
    print(f"{'row':42s} {'mean score ± 95% CI':>21s} {'capture':>8s}  top behaviors")
    for name, r in results.items():
        side = "evader" if name.startswith("evader") else "pursuer"
        top = [(b.split(":")[1], n) for b, n in r["behaviors"].items()
               if b.startswith(side)][:2]
        total = sum(n for b, n in r["behaviors"].items() if b.startswith(side))
        tops = ", ".join(f"{b} {100 * n / total:.0f}%" for b, n in top)
        print(f"{name:42s} {r['mean_score']:>12.1f} ± {r['ci95']:<6.1f} "
              f"{100 * r['capture_rate']:>7.0f}%  {tops}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
