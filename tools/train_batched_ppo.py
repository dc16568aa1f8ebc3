"""PPO (Stable-Baselines3) on the batched motion env: a pursuer learns to move, from its
beliefs, against the greedy evader; then the trained policy, the best fixed teams and the
learned behavior selection play the same held-out episodes.

Usage:

    python tools/train_batched_ppo.py [--world classic] [--steps 10000000] [--envs 256]
        [--seeds 5] [--eval-episodes 50] [--out runs]

Training: ``robopursuit/PursuerMotion-v0`` through ``gym.make_vec(...,
vectorization_mode="vector_entry_point")`` (`--vectorization-mode sync` for gymnasium's
vector of single envs), `--envs` worlds in one process, behind `robopursuit.envs.sb3`
(finished worlds reset in the same step). The policy moves ``pursuer_0`` (the paper's five
moves) from its observation vector (own odometry, its estimator's beliefs of the others,
scared timers, time, pellets); its teammates are the world's pursuers (``directional`` on
``classic``) and the evader is ``greedy``. Its reward is the pursuers' team reward (the
negative of the game's score change), normalized for PPO by SB3's `VecNormalize`
(rewards only; the observations are already in [-1, 1]). torch runs one thread.

Learning curve: every rollout (`--envs` × `--n-steps` steps), the episodes that ended in
it (the first rollouts see only episodes short enough to end in them): mean score,
capture rate, mean length, and the steps/s so far, in
``learning_curve.csv`` (written as it goes: an interrupted run keeps its rows) and
``learning_curve.png``.

Evaluation, paired: every row plays the episodes `robopursuit experiment phase2` and
`tools/fixed_teams.py` evaluate on (job seed s = 0 .. `--seeds` − 1, episode seeds
s·SEED_STRIDE + EVAL_SEED_OFFSET + k, k < `--eval-episodes`), in `Simulation`, against
the world's greedy evader:

* ``PPO pursuer_0``: the trained policy (deterministic) on ``pursuer_0``, the world's
  teammates on the others (the team it trained in);
* ``PPO on every pursuer``: the same policy on each pursuer, each from its own
  observation (decentralized execution of one shared policy; it never trained so);
* the world's pursuers (``directional``);
* the fixed teams of `--teams` (default: the two best of `tools/fixed_teams.py`'s README
  table, all-``flank`` and "scared: retreat, else flank");
* ``learned behaviors (LinearQ)``: phase 2's learners, trained for `--linearq-episodes`
  episodes per job seed (`run_job`, as ``robopursuit experiment phase2`` trains them).

Scores are the game's, from the evader's side: lower is better for the pursuers. Each
row: mean over seeds of the seed means, the SD of the seed means, capture rate, and the
paired difference to ``PPO pursuer_0`` over all episodes (mean ± 95 % CI). The run
directory ``OUT/{world}__batched_ppo__{seed}__{time}/`` gets the model, the curve,
``results.json``; `--json` prints that JSON object and nothing else. Stable-Baselines3
and torch are optional extras: ``pip install torch==2.13.0 stable-baselines3``.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

TOOLS = Path(__file__).resolve().parent
ENV_ID = "robopursuit/PursuerMotion-v0"
#: The two best fixed teams of `tools/fixed_teams.py` on classic (README: −362.5 and −372.0).
DEFAULT_TEAMS = ("all flank", "scared: retreat, else flank")
SB3_MISSING = ("Stable-Baselines3 is not installed (an optional extra). On CPU: "
               "pip install torch==2.13.0 && pip install stable-baselines3")
CURVE_FIELDS = ("timesteps", "wall_s", "steps_per_s", "episodes", "mean_score",
                "capture_rate", "mean_steps")


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--world", default="classic", help="bundled world or TOML path (classic)")
    p.add_argument("--estimator", default=None, help="every robot's estimator (the world's)")
    p.add_argument("--steps", type=int, default=10_000_000, help="training env steps (1e7)")
    p.add_argument("--envs", type=int, default=256, help="worlds stepped together (256)")
    p.add_argument("--vectorization-mode", choices=("vector_entry_point", "sync"),
                   default="vector_entry_point",
                   help="the batched core (default) or gymnasium's vector of single envs")
    p.add_argument("--n-steps", type=int, default=128, help="PPO rollout steps per world (128)")
    p.add_argument("--batch-size", type=int, default=8192, help="PPO minibatch (8192)")
    p.add_argument("--epochs", type=int, default=3, help="PPO epochs per rollout (3)")
    p.add_argument("--lr", type=float, default=3e-4, help="learning rate (3e-4)")
    p.add_argument("--ent-coef", type=float, default=0.01, help="entropy bonus (0.01)")
    p.add_argument("--gamma", type=float, default=None,
                   help="discount per control step (default: the world's [learning] gamma)")
    p.add_argument("--seed", type=int, default=0, help="training seed (0)")
    p.add_argument("--seeds", type=int, default=5, help="evaluation job seeds (5)")
    p.add_argument("--eval-episodes", type=int, default=50,
                   help="held-out episodes per job seed and row (50)")
    p.add_argument("--linearq-episodes", type=int, default=400,
                   help="training episodes of phase 2's learners per job seed (400)")
    p.add_argument("--teams", default=";".join(DEFAULT_TEAMS),
                   help="fixed teams of tools/fixed_teams.py, separated by ';' ('' for none)")
    p.add_argument("--out", type=Path, default=Path("runs"), help="runs directory (runs)")
    p.add_argument("--json", action="store_true", help="print one JSON object, nothing else")
    args = p.parse_args(argv)
    for name in ("steps", "envs", "n_steps", "batch_size", "epochs", "seeds", "eval_episodes"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.linearq_episodes < 0:
        p.error("--linearq-episodes must be >= 0 (0: no LinearQ row)")
    return args


# -- training ------------------------------------------------------------------------------


def learning_curve_callback(path: Path, quiet: bool) -> Any:
    """An SB3 callback that appends one row per rollout to the CSV at `path`."""
    from stable_baselines3.common.callbacks import BaseCallback

    class LearningCurve(BaseCallback):
        """The episodes that ended in each rollout, summarized."""

        def _on_training_start(self) -> None:
            self.start = time.perf_counter()
            self.ended: list[tuple[float, bool, int]] = []
            self.file = path.open("w", newline="")
            self.writer = csv.DictWriter(self.file, CURVE_FIELDS)
            self.writer.writeheader()

        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
                if done:
                    self.ended.append((float(info["score"]), info["outcome"] == "captured",
                                       int(info["step"])))
            return True

        def _on_rollout_end(self) -> None:
            wall = time.perf_counter() - self.start
            ended, self.ended = self.ended, []
            row = {"timesteps": self.num_timesteps, "wall_s": round(wall, 2),
                   "steps_per_s": round(self.num_timesteps / wall, 1),
                   "episodes": len(ended)}
            if ended:
                scores, captured, steps = zip(*ended, strict=True)
                row.update(mean_score=round(statistics.mean(scores), 3),
                           capture_rate=round(statistics.mean(captured), 4),
                           mean_steps=round(statistics.mean(steps), 2))
            self.writer.writerow(row)
            self.file.flush()
            if not quiet:
                print(f"  {row['timesteps']:>10,d} steps  {row['steps_per_s']:>8,.0f} steps/s  "
                      f"{row['episodes']:>5d} episodes  score {row.get('mean_score', '-')}  "
                      f"capture {row.get('capture_rate', '-')}", file=sys.stderr, flush=True)

        def _on_training_end(self) -> None:
            self.file.close()

    return LearningCurve()


def train(args: argparse.Namespace, world: Any, run: Path) -> tuple[Any, dict[str, Any]]:
    """Train PPO; returns the model and the training's figures."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.vec_env import VecNormalize

    from robopursuit.envs.sb3 import make_sb3_vec_env

    torch.set_num_threads(1)  # small MLPs on 2 cores: more threads made PPO 2-6x slower
    gamma = args.gamma if args.gamma is not None else float(world.params["learning"]["gamma"])
    venv = make_sb3_vec_env(ENV_ID, args.envs, vectorization_mode=args.vectorization_mode,
                            seed=args.seed, info_keys=("score", "outcome", "step"),
                            world=world, opponents={"evader": "greedy"})
    venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=gamma)
    model = PPO("MlpPolicy", venv, n_steps=args.n_steps, batch_size=args.batch_size,
                n_epochs=args.epochs, learning_rate=args.lr, ent_coef=args.ent_coef,
                gamma=gamma, seed=args.seed, verbose=0)
    # SB3's default logger makes a /tmp/SB3-<time> folder on every learn()
    model.set_logger(Logger(folder=None, output_formats=[]))
    start = time.perf_counter()
    interrupted = False
    try:
        model.learn(total_timesteps=args.steps,
                    callback=learning_curve_callback(run / "learning_curve.csv", args.json))
    except KeyboardInterrupt:
        interrupted = True
    seconds = time.perf_counter() - start
    venv.close()
    model.save(run / "model")
    return model, {"timesteps": int(model.num_timesteps), "train_s": round(seconds, 1),
                   "steps_per_s": round(model.num_timesteps / max(seconds, 1e-9), 1),
                   "gamma": gamma, "interrupted": interrupted}


def plot_curve(csv_path: Path, png_path: Path, title: str) -> bool:
    """The learning curve's PNG (mean score and capture rate per rollout); False when no
    rollout ended an episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with csv_path.open() as f:
        rows = [r for r in csv.DictReader(f) if r["mean_score"]]
    if not rows:
        return False
    steps = [int(r["timesteps"]) for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(steps, [float(r["mean_score"]) for r in rows], color="tab:blue")
    ax.set_xlabel("training steps (all worlds)")
    ax.set_ylabel("mean score (lower: better pursuers)", color="tab:blue")
    twin = ax.twinx()
    twin.plot(steps, [float(r["capture_rate"]) for r in rows], color="tab:red", alpha=0.7)
    twin.set_ylabel("capture rate", color="tab:red")
    twin.set_ylim(0, 1.05)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(png_path, dpi=100)
    plt.close(fig)
    return True


# -- evaluation ----------------------------------------------------------------------------


def greedy_actor(model: Any) -> Callable[[np.ndarray], int]:
    """The policy's deterministic action (the most likely move) for one observation, in
    NumPy: `model.predict` costs about a millisecond a call on these machines, which makes
    the evaluation's per-robot, per-step decisions slow. Falls back to `model.predict` for
    a network other than SB3's default MLP (Linear layers with Tanh or ReLU)."""
    import torch

    layers: list[tuple[str, Any]] = []
    for module in [*model.policy.mlp_extractor.policy_net, model.policy.action_net]:
        if isinstance(module, torch.nn.Linear):
            layers.append(("linear", (module.weight.detach().numpy().astype(np.float64).T,
                                      module.bias.detach().numpy().astype(np.float64))))
        elif isinstance(module, (torch.nn.Tanh, torch.nn.ReLU)):
            layers.append((type(module).__name__.lower(), None))
        else:
            return lambda obs: int(model.predict(obs, deterministic=True)[0])

    def act(obs: np.ndarray) -> int:
        x = obs.astype(np.float64)
        for kind, params in layers:
            if kind == "linear":
                x = x @ params[0] + params[1]
            elif kind == "tanh":
                x = np.tanh(x)
            else:
                x = np.maximum(x, 0.0)
        return int(np.argmax(x))

    return act


def policy_controller(model: Any, world: Any, index: int) -> Any:
    """A `Controller` that moves robot `index` by the trained policy (deterministic) from
    its own motion observation."""
    from robopursuit.contract import Controller, ControllerContext, Observation
    from robopursuit.envs.actions import motion_command
    from robopursuit.envs.observations import MotionObservation
    from robopursuit.navigation import navigation_grid

    encoder = MotionObservation(world, index)
    name = world.robots[index].name
    act = greedy_actor(model)

    class PolicyPursuer(Controller):
        """The PPO policy on one robot."""

        def decide(self, obs: Observation) -> int:
            return motion_command(act(encoder(obs)), "discrete", obs.max_speed_mps, name)

    return PolicyPursuer(ControllerContext(world, navigation_grid(world.arena), index))


def play(world: Any, controllers: Callable[[], dict[int, Any]], seeds: int,
         episodes: int) -> list[list[dict[str, Any]]]:
    """Each job seed's held-out episodes with the given pursuers (a fresh set per seed)."""
    from robopursuit import Simulation
    from robopursuit.experiments.configs import EVAL_SEED_OFFSET, SEED_STRIDE

    out = []
    for s in range(seeds):
        sim = Simulation(world, seed=world.seed, controllers=controllers())
        rows = []
        for k in range(episodes):
            r = sim.run_episode(s * SEED_STRIDE + EVAL_SEED_OFFSET + k)
            rows.append({"seed": r.seed, "score": r.score, "outcome": r.outcome,
                         "steps": r.steps})
        out.append(rows)
    return out


def linear_q_rows(args: argparse.Namespace) -> list[list[dict[str, Any]]]:
    """Phase 2's learned behavior selection, trained and evaluated per job seed."""
    from robopursuit.experiments.configs import job_config
    from robopursuit.experiments.job import run_job

    config = job_config("learned", args.world, pursuers="learning", evader="greedy",
                        train_episodes=args.linearq_episodes, eval_episodes=args.eval_episodes,
                        estimator=args.estimator)
    return [[{k: e[k] for k in ("seed", "score", "outcome", "steps")}
             for e in run_job(config, s)["eval"]["learned"]] for s in range(args.seeds)]


def team_names(args: argparse.Namespace) -> list[str]:
    """The fixed teams asked for."""
    return [t.strip() for t in args.teams.split(";") if t.strip()]


def fixed_team_makers(names: Sequence[str], world: Any) -> dict[str, Callable[[], dict]]:
    """`tools/fixed_teams.py`'s teams by name, each as a factory of its controllers."""
    sys.path.insert(0, str(TOOLS))
    try:
        import fixed_teams
    finally:
        sys.path.remove(str(TOOLS))
    from robopursuit.contract import ControllerContext
    from robopursuit.learning import BehaviorController
    from robopursuit.navigation import navigation_grid

    nav = navigation_grid(world.arena)
    makers: dict[str, Callable[[], dict]] = {}
    for name in names:
        if name in fixed_teams.FIXED:
            behaviors = fixed_teams.FIXED[name]
            makers[name] = lambda b=behaviors: {
                i: BehaviorController(ControllerContext(world, nav, i), b[k % len(b)])
                for k, i in enumerate(world.pursuer_indices)}
        elif name in fixed_teams.RULES:
            rule = fixed_teams.RULES[name]
            makers[name] = lambda r=rule: {
                i: fixed_teams.RuleController(ControllerContext(world, nav, i), r)
                for i in world.pursuer_indices}
        else:
            known = [*fixed_teams.FIXED, *fixed_teams.RULES]
            raise ValueError(f"--teams: no fixed team {name!r}; tools/fixed_teams.py has "
                             + "; ".join(known))
    return makers


def summarize(name: str, per_seed: list[list[dict[str, Any]]],
              reference: list[list[dict[str, Any]]] | None) -> dict[str, Any]:
    """One row: seed means, capture rate, paired difference to `reference`."""
    from robopursuit.stats import mean_ci

    means = [statistics.mean(e["score"] for e in rows) for rows in per_seed]
    flat = [e for rows in per_seed for e in rows]
    row: dict[str, Any] = {
        "team": name, "mean_score": statistics.mean(means),
        "seed_sd": statistics.stdev(means) if len(means) > 1 else 0.0,
        "seed_means": means,
        "capture_rate": statistics.mean(e["outcome"] == "captured" for e in flat),
        "mean_steps": statistics.mean(e["steps"] for e in flat), "episodes": len(flat)}
    if reference is not None:
        ref = [e for rows in reference for e in rows]
        assert [e["seed"] for e in ref] == [e["seed"] for e in flat]  # paired episodes
        diff = mean_ci([a["score"] - b["score"] for a, b in zip(flat, ref, strict=True)])
        row["vs_ppo"], row["vs_ppo_ci95"] = diff.mean, diff.half_width
        row["better_seeds_than_ppo"] = sum(
            m < r for m, r in zip(means, [statistics.mean(e["score"] for e in rows)
                                          for rows in reference], strict=True))
    return row


def evaluate(args: argparse.Namespace, world: Any, model: Any) -> list[dict[str, Any]]:
    """Every row of the paired comparison (see the module docstring)."""
    driven = world.pursuer_indices[0]
    plays: dict[str, Callable[[], list[list[dict[str, Any]]]]] = {
        "PPO pursuer_0": lambda: play(
            world, lambda: {driven: policy_controller(model, world, driven)},
            args.seeds, args.eval_episodes),
        "PPO on every pursuer": lambda: play(
            world, lambda: {i: policy_controller(model, world, i)
                            for i in world.pursuer_indices}, args.seeds, args.eval_episodes),
        f"{world.robots[driven].controller} (the world's pursuers)": lambda: play(
            world, dict, args.seeds, args.eval_episodes)}
    for name, make in fixed_team_makers(team_names(args), world).items():
        plays[name] = lambda make=make: play(world, make, args.seeds, args.eval_episodes)
    if args.linearq_episodes:
        plays[f"learned behaviors (LinearQ, {args.linearq_episodes} episodes)"] = (
            lambda: linear_q_rows(args))
    episodes: dict[str, list[list[dict[str, Any]]]] = {}
    rows = []
    for name, run_it in plays.items():
        start = time.perf_counter()
        episodes[name] = run_it()
        row = summarize(name, episodes[name], None if name == "PPO pursuer_0"
                        else episodes["PPO pursuer_0"])
        row["seconds"] = round(time.perf_counter() - start, 1)
        rows.append(row)
        if not args.json:
            print(f"  evaluated {name} ({row['seconds']:.0f} s)", file=sys.stderr, flush=True)
    return rows


# -- main ------------------------------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    from robopursuit.world import WorldError, load_world

    try:
        world = load_world(args.world)
        if args.estimator:
            world = world.with_overrides(estimation={"method": args.estimator})
    except WorldError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    except ImportError:
        print(SB3_MISSING, file=sys.stderr)
        return 2
    import robopursuit

    try:
        fixed_team_makers(team_names(args), world)  # a bad name fails now, not after training
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    run = args.out / f"{world.name}__batched_ppo__{args.seed}__{int(time.time())}"
    run.mkdir(parents=True, exist_ok=True)
    if not args.json:
        print(f"training PPO on {args.envs} worlds of {world.name} ({args.vectorization_mode}) "
              f"for {args.steps:,d} steps; run directory {run}", file=sys.stderr)
    model, training = train(args, world, run)
    plotted = plot_curve(run / "learning_curve.csv", run / "learning_curve.png",
                         f"PPO, pursuer_0 on {world.name} ({args.envs} worlds)")
    result: dict[str, Any] = {
        "world": world.name, "estimator": world.params["estimation"]["method"],
        "envs": args.envs, "vectorization_mode": args.vectorization_mode, "seed": args.seed,
        "training": training, "seeds": args.seeds, "eval_episodes": args.eval_episodes,
        "version": robopursuit.__version__, "run_dir": str(run),
        "learning_curve_png": str(run / "learning_curve.png") if plotted else None}
    if training["interrupted"]:
        print(f"interrupted after {training['timesteps']:,d} steps; the model and the "
              f"learning curve so far are in {run}", file=sys.stderr)
        (run / "results.json").write_text(json.dumps(result, indent=1) + "\n")
        return 130
    result["results"] = evaluate(args, world, model)
    (run / "results.json").write_text(json.dumps(result, indent=1) + "\n")
    if args.json:
        print(json.dumps(result))
        return 0
    t = training
    print(f"PPO on {args.envs} batched worlds of {world.name}: {t['timesteps']:,d} steps in "
          f"{t['train_s']:.0f} s ({t['steps_per_s']:,.0f} steps/s). Held-out episodes: "
          f"{args.seeds} seeds x {args.eval_episodes}, paired. Score is the evader's: lower "
          f"is better for the pursuers.")
    print(f"{'team':48} {'score':>8} {'seed SD':>8} {'vs PPO (paired)':>18} {'capture':>8} "
          f"{'steps':>6}")
    for r in result["results"]:
        vs = (f"{r['vs_ppo']:+8.1f} ± {r['vs_ppo_ci95']:<6.1f}" if "vs_ppo" in r else "")
        print(f"{r['team']:48} {r['mean_score']:8.1f} {r['seed_sd']:8.1f} {vs:>18} "
              f"{r['capture_rate']:8.0%} {r['mean_steps']:6.0f}")
    print(f"wrote {run}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
