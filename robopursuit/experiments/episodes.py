"""Episodes of a controller pairing: the simulation a config's specs build (learners,
fixed behaviors, registered controllers), the per-episode metrics rows, evaluation on
held-out seeds, and the summary of evaluated episodes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from robopursuit.assembly import ControllerSpec
from robopursuit.experiments.configs import EVAL_SEED_OFFSET
from robopursuit.learning import LearnerTeam, LearningController
from robopursuit.simulation import EpisodeResult, Simulation
from robopursuit.stats import mean_ci
from robopursuit.world import Role, World


def _controllers(specs: Mapping[Role, str], teams: Mapping[Role, LearnerTeam],
                 learning: bool, truth_fed: Sequence[Role] = ()) -> dict[int, ControllerSpec]:
    """What the simulation's assembly builds for the robots of a ``learning`` spec (the
    job's own teams); every other spec is a controller name the world carries
    (`_world_for`)."""
    out: dict[int, ControllerSpec] = {}
    for role, spec in specs.items():
        if spec == "learning":
            # Truth-fed learners observe the true state (a constructor choice).
            out.update(teams[role].factories(learning=learning, uses_truth=role in truth_fed))
    return out


def _world_for(world: World, specs: Mapping[Role, str]) -> World:
    """The world with the configs' controller names applied: registered names, specs and
    ``behavior:NAME`` (built by the controller registry, as ``--pursuers behavior:NAME``
    is)."""
    tables = {("pursuers" if r == "pursuer" else "evader"): {"controller": s}
              for r, s in specs.items() if s != "learning"}
    return world.with_overrides(**tables) if tables else world


def pairing_simulation(world: World, specs: Mapping[Role, str],
                       teams: Mapping[Role, LearnerTeam], learning: bool,
                       truth_fed: Sequence[Role] = ()) -> Simulation:
    """The simulation of one controller pairing, which training, evaluation and jobs play.

    Args:
        world: the world played.
        specs: per role, ``"learning"`` (the role's team in `teams` drives it) or a
            controller name or ``module:attr`` spec the world's registry builds.
        teams: the learner teams of the ``learning`` roles.
        learning: whether the learners update θ and their counters as they play (False:
            frozen, as in evaluation).
        truth_fed: learning roles whose learners observe the true state.
    """
    w = _world_for(world, specs)
    return Simulation(w, seed=w.seed, controllers=_controllers(specs, teams, learning,
                                                               truth_fed))


def hyperparameters(teams: Mapping[Role, LearnerTeam]) -> dict[Role, tuple[float, float]]:
    """(ε, α) each team uses in the episode about to start (read before it starts: the
    values `episode_row` reports it was played with)."""
    return {r: (t.learners[0].epsilon, t.learners[0].alpha) for r, t in teams.items()}


def episode_row(episode: int, result: EpisodeResult, sim: Simulation,
                teams: Mapping[Role, LearnerTeam],
                hyper: Mapping[Role, tuple[float, float]]) -> dict[str, Any]:
    """One metrics row: the episode's outcome and, per learning role, the ε and α it was
    played with (`hyper`, from `hyperparameters` before the episode), mean |δ| and the share of
    decisions that went to each behavior."""
    row: dict[str, Any] = {
        "episode": episode, "seed": result.seed, "outcome": result.outcome,
        "score": result.score, "steps": result.steps, "time_s": round(result.time_s, 6),
        "pellets_eaten": result.pellets_eaten, "captured": int(result.captured)}
    for role, team in teams.items():
        ctrls = [sim.controllers[i] for i in team.indices]
        row[f"{role}_epsilon"], row[f"{role}_alpha"] = hyper[role]
        counts = np.zeros(len(team.behavior_names))
        td_sum, td_n = 0.0, 0
        for c in ctrls:
            assert isinstance(c, LearningController)
            counts += c.decisions
            td_sum += c.td_abs_sum
            td_n += c.td_count
        row[f"{role}_td_abs"] = td_sum / td_n if td_n else 0.0
        total = counts.sum() or 1.0
        for name, n in zip(team.behavior_names, counts, strict=True):
            row[f"{role}_share_{name}"] = float(n / total)
    return row


def eval_row(result: EpisodeResult) -> dict[str, Any]:
    """One evaluation row: an episode's seed, outcome, score, length (steps and seconds),
    pellets eaten and whether the evader was caught (0/1)."""
    return {"seed": result.seed, "outcome": result.outcome, "score": result.score,
            "steps": result.steps, "time_s": round(result.time_s, 6),
            "pellets_eaten": result.pellets_eaten, "captured": int(result.captured)}


def train_seed(base: int, k: int) -> int:
    """The seed of training episode `k` of a run or job whose base seed is `base`."""
    return base + k


def eval_seed(base: int, k: int) -> int:
    """The seed of held-out evaluation episode `k` (`EVAL_SEED_OFFSET` past the training
    seeds of base seed `base`: no evaluation episode is one the learners trained on, in
    runs of fewer episodes than that)."""
    return base + EVAL_SEED_OFFSET + k


def evaluate_pairing(world: World, specs: Mapping[Role, str],
                     teams: Mapping[Role, LearnerTeam], episodes: int, base_seed: int,
                     truth_fed: Sequence[Role] = ()) -> list[dict[str, Any]]:
    """Play `episodes` held-out episodes with frozen learners (ε = 0), on `world` (the
    world they trained on, or another with the same robots: a held-out maze)."""
    frozen = {}
    for role in specs:
        if specs[role] == "learning":
            copy = LearnerTeam(world, role)
            copy.load_dict(teams[role].to_dict(), check_world=False)
            frozen[role] = copy
    sim = pairing_simulation(world, specs, frozen, learning=False, truth_fed=truth_fed)
    return [eval_row(sim.run_episode(eval_seed(base_seed, k))) for k in range(episodes)]


def summarize_episodes(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Mean score with its 95 % CI over episodes, capture rate, mean time to capture."""
    score = mean_ci([r["score"] for r in rows])
    captured = [r["time_s"] for r in rows if r["captured"]]
    return {"score_mean": score.mean, "score_ci95": score.half_width,
            "capture_rate": len(captured) / len(rows) if rows else float("nan"),
            "time_to_capture_s": float(np.mean(captured)) if captured else None}
