"""The ``evaluate`` command: a trained run's learners with ε = 0 on held-out seeds."""

from __future__ import annotations

import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from robopursuit.estimation.params import EstimationParams
from robopursuit.experiments.configs import ExperimentError
from robopursuit.experiments.episodes import (
    eval_row,
    eval_seed,
    pairing_simulation,
    summarize_episodes,
)
from robopursuit.experiments.run_directory import TrainedRun, load_run
from robopursuit.experiments.training import default_record_every, is_recorded, play_episode
from robopursuit.files import write_csv_atomic, write_json_atomic
from robopursuit.world import Role

if TYPE_CHECKING:  # rerun is imported only by a caller that records
    from robopursuit.recording import Recorder


def matchup(loaded: TrainedRun, opponents: Mapping[Role, str] | None = None
            ) -> dict[Role, str]:
    """The controller each side plays in an evaluation of `loaded`: the run's own, but for
    `opponents` (per role that did not learn: a name or ``module:attr`` spec).

    Raises:
        ExperimentError: an opponent for a role that learned (named by its CLI flag).
    """
    specs: dict[Role, str] = {"pursuer": loaded.config["pursuers"],
                              "evader": loaded.config["evader"]}
    for role, spec in (opponents or {}).items():
        if role in loaded.teams:
            flag = "--pursuers" if role == "pursuer" else "--evader"
            raise ExperimentError(f"{flag}: the run's {role}s learned; {flag} names the "
                                  "opponent of the side that learned")
        specs[role] = spec
    return specs


def evaluate_run(run_dir: str | Path, episodes: int, progress: bool = True,
                 recorder: Recorder | None = None, record_every: int | None = None,
                 opponents: Mapping[Role, str] | None = None, estimator: str | None = None
                 ) -> dict[str, Any]:
    """Evaluate a training run's weights with ε = 0 on held-out seeds.

    Writes ``evaluation.json`` (summary) and ``evaluation.csv`` (episodes) in the run
    directory.

    Args:
        run_dir: a directory written by `train_run`.
        episodes: evaluation episodes (episode k uses seed SEED + EVAL_SEED_OFFSET + k).
        progress: show a tqdm bar on stderr.
        recorder, record_every: record the episodes `is_recorded` picks, as in
            `train_run` (None: nothing recording-related runs; the results are the same).
        opponents: per role that did not learn, a controller (name or ``module:attr``
            spec) to play the run's learners against instead of the one it trained with;
            the summary names what each side played.
        estimator: the state estimator every robot uses instead of the run's (a name or
            a ``module:attr`` spec; the summary names the one used).

    Raises:
        ExperimentError: not a run directory, weights that do not fit its world, or an
            opponent for a role that learned.
    """
    from tqdm import tqdm

    loaded = load_run(run_dir)
    run, config, world, teams = loaded.path, loaded.config, loaded.world, loaded.teams
    if estimator is not None:
        world = world.with_overrides(source="--estimator", estimation={"method": estimator})
    specs = matchup(loaded, opponents)
    sim = pairing_simulation(world, specs, teams, learning=False)
    every = record_every or default_record_every(episodes)
    rows = []
    recorded = 0
    for k in tqdm(range(episodes), file=sys.stderr, disable=not progress,
                  desc=f"evaluate {world.name}", unit="ep", dynamic_ncols=True):
        seed = eval_seed(config["seed"], k)
        if recorder is not None and is_recorded(k, episodes, every):
            result = play_episode(sim, seed, recorder, k, "evaluation, ε = 0")
            recorded += 1
        else:
            result = sim.run_episode(seed)
        rows.append(eval_row(result))
    summary = {"run": str(run), "episodes": episodes,
               "pursuers": specs["pursuer"], "evader": specs["evader"],
               "estimator": EstimationParams.from_world(world).method,
               **summarize_episodes(rows),
               "trained_episodes": {r: t.episodes for r, t in teams.items()}}
    write_csv_atomic(run / "evaluation.csv", rows)
    write_json_atomic(run / "evaluation.json", summary)
    if recorder is not None:
        summary = {**summary, "recorded_episodes": recorded}
    return summary
