"""The unit of work: `run_job(config, seed)` trains and evaluates one controller pairing
for one seed (a plain, picklable top-level function, run in a process pool or on Ray), and
the files a job leaves.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from robopursuit.experiments.configs import SEED_STRIDE, build_world, learning_roles
from robopursuit.experiments.episodes import (
    episode_row,
    evaluate_pairing,
    hyperparameters,
    pairing_simulation,
    train_seed,
)
from robopursuit.files import write_csv_atomic, write_json_atomic
from robopursuit.learning import LearnerTeam
from robopursuit.world import Role, World


def run_job(config: dict, seed: int) -> dict:
    """Train (if the config has learners) and evaluate one controller pairing for one seed.

    Args:
        config: a `job_config` dict.
        seed: the job seed s (training episodes use s·SEED_STRIDE + k, evaluation episodes
            s·SEED_STRIDE + EVAL_SEED_OFFSET + k).

    Returns:
        ``{"name", "seed", "train": [metrics rows], "probes": [...], "eval": {name:
        [episodes]}, "weights": {role: weights dict}, "wall_s"}``.
    """
    start = time.perf_counter()
    world = build_world(config)
    specs: dict[Role, str] = {"pursuer": config["pursuers"], "evader": config["evader"]}
    roles = learning_roles(config)
    truth_fed = tuple(config.get("truth_fed") or ())
    teams = {r: LearnerTeam(world, r) for r in roles}
    base = seed * SEED_STRIDE
    train_rows: list[dict[str, Any]] = []
    probes: list[dict[str, Any]] = []
    if roles and config["train_episodes"] > 0:
        sim = pairing_simulation(world, specs, teams, learning=True, truth_fed=truth_fed)
        every = config.get("probe_every") or 0
        for k in range(config["train_episodes"]):
            hyper = hyperparameters(teams)
            result = sim.run_episode(train_seed(base, k))
            train_rows.append(episode_row(k, result, sim, teams, hyper))
            if every and (k + 1) % every == 0:
                probes.extend(_probe(world, teams, k + 1, config["probe_episodes"], base))
    evaluations = config.get("evaluations") or [
        {"name": config["name"], "pursuers": specs["pursuer"], "evader": specs["evader"]}]
    results: dict[str, list[dict[str, Any]]] = {}
    for ev in evaluations:
        ev_specs: dict[Role, str] = {"pursuer": ev["pursuers"], "evader": ev["evader"]}
        results[ev["name"]] = evaluate_pairing(world, ev_specs, teams, config["eval_episodes"],
                                               base, truth_fed)
        for other in config.get("eval_worlds") or ():
            # A held-out world (a maze of the family the job did not train on): the same
            # episode seeds, the same overrides and estimator.
            held = build_world({**config, "world": other, "world_text": None})
            results[f"{ev['name']} @ {other}"] = evaluate_pairing(
                held, ev_specs, teams, config["eval_episodes"], base, truth_fed)
    out = {"name": config["name"], "seed": seed, "train": train_rows, "probes": probes,
           "eval": results, "weights": {r: t.to_dict() for r, t in teams.items()},
           "wall_s": time.perf_counter() - start}
    if config.get("out"):
        write_job_files(Path(config["out"]), config, out)
    return out


def _probe(world: World, teams: Mapping[Role, LearnerTeam], episode: int, episodes: int,
           base: int) -> list[dict[str, Any]]:
    """Evaluate each learning role against its fixed phase-1/2 opponent."""
    rows = []
    opponents = {"pursuer": {"pursuer": "learning", "evader": "greedy"},
                 "evader": {"pursuer": "directional", "evader": "learning"}}
    for role in teams:
        eps = evaluate_pairing(world, opponents[role], teams, episodes, base)
        scores = [e["score"] for e in eps]
        rows.append({"episode": episode, "role": role, "score": float(np.mean(scores)),
                     "capture_rate": float(np.mean([e["captured"] for e in eps]))})
    return rows


def result_problem(config: Mapping[str, Any], seed: int, result: Any) -> str | None:
    """What makes `result` (read back from a job's result.json, on ``--resume``) not the
    result `run_job(config, seed)` returns, or None when it is one: not an object, another
    job's, evaluations or training rows missing or not as many episodes as the config
    asks, or a score that is not a finite number (a file edited or cut by hand: a real one
    holds finite scores, since NaN is not JSON)."""
    if not isinstance(result, dict):
        return "not a JSON object"
    if result.get("name") != config["name"] or result.get("seed") != seed:
        return (f"it is the result of {result.get('name')!r} seed {result.get('seed')!r}, "
                f"not of {config['name']!r} seed {seed}")
    names = [e["name"] for e in config.get("evaluations") or [{"name": config["name"]}]]
    evaluations = result.get("eval")
    if not isinstance(evaluations, dict) or sorted(evaluations) != sorted(names):
        got = sorted(evaluations) if isinstance(evaluations, dict) else evaluations
        return f"its evaluations are {got!r}, the job's are {sorted(names)!r}"
    train = result.get("train")
    parts = {f"evaluation {n!r}": (evaluations[n], config["eval_episodes"]) for n in names}
    parts["training"] = (train, config["train_episodes"] if learning_roles(config) else 0)
    for what, (rows, expected) in parts.items():
        if not isinstance(rows, list) or len(rows) != expected:
            got = len(rows) if isinstance(rows, list) else repr(rows)
            return f"its {what} has {got} episodes, the job's config {expected}"
        for k, row in enumerate(rows):
            score = row.get("score") if isinstance(row, dict) else None
            if (isinstance(score, bool) or not isinstance(score, int | float)
                    or not math.isfinite(score)):
                return f"its {what} episode {k} has score {score!r}, not a finite number"
    weights = result.get("weights")
    if not isinstance(weights, dict) or sorted(weights) != sorted(learning_roles(config)):
        return "its learned weights are not those of the job's learners"
    return None


def check_saved_result(job: Any, saved: Any) -> str | None:
    """`jobs.run_jobs`'s ``check`` for `run_job` jobs: `result_problem` of a saved result."""
    return result_problem(job.config, job.seed, saved)


def write_job_files(path: Path, config: Mapping[str, Any], result: Mapping[str, Any]) -> None:
    """A job's files in `path`: config.json, metrics.csv, weights_<role>.json and
    evaluation.csv (those it has)."""
    path.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path / "config.json", dict(config))
    if result["train"]:
        write_csv_atomic(path / "metrics.csv", result["train"])
    for role, weights in result["weights"].items():
        write_json_atomic(path / f"weights_{role}.json", weights)
    rows = [{"evaluation": name, **e} for name, eps in result["eval"].items() for e in eps]
    if rows:
        write_csv_atomic(path / "evaluation.csv", rows)


def job_file_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """A job's config as its ``config.json`` shows it (without the world file's text)."""
    return {k: v for k, v in config.items()
            if k not in ("world_text", "world_source", "world_name", "out")}


def slug(name: str) -> str:
    """`name` as a file name: letters, digits and ``-_.`` kept, anything else ``-``."""
    return "".join(c if c.isalnum() or c in "-_." else "-" for c in name).strip("-")
