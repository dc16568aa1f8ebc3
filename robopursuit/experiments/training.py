"""The ``train`` command: learners trained episode by episode with per-episode metrics and
atomic checkpoints, so an interrupted run resumes to the same metrics; which episodes a
recorded run records.
"""

from __future__ import annotations

import csv
import math
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from robopursuit.experiments.configs import (
    LEARNERS,
    RECORDED_EPISODES,
    ExperimentError,
    build_world,
    learning_roles,
)
from robopursuit.experiments.episodes import (
    episode_row,
    hyperparameters,
    pairing_simulation,
    train_seed,
)
from robopursuit.experiments.run_directory import (
    RUN_CONFIG_KEYS,
    check_progress,
    check_train_dir,
    metric_scores,
    prepare_run_dir,
    read_run_json,
    saved_world,
    truncate_csv,
)
from robopursuit.files import write_json_atomic, writing
from robopursuit.learning import LearnerTeam, LearningDiverged, WeightsError
from robopursuit.simulation import EpisodeResult, Simulation
from robopursuit.world import Role, World, params_to_json

if TYPE_CHECKING:  # rerun is imported only by a caller that records
    from robopursuit.recording import Recorder


def default_record_every(episodes: int) -> int:
    """The default ``--record-every``: ⌈episodes / RECORDED_EPISODES⌉ (1 for short runs)."""
    return max(1, math.ceil(episodes / RECORDED_EPISODES))


def is_recorded(k: int, episodes: int, every: int) -> bool:
    """Whether episode `k` (of `episodes`) is recorded with ``--record-every every``.

    Episodes 0, every, 2·every, ... and the last one: the first and last show the
    learners before and after, whatever `every`. Numbers are the run's own (a resumed
    run records the episodes the uninterrupted one would have).
    """
    return k % every == 0 or k == episodes - 1


def play_episode(sim: Simulation, seed: int, recorder: Recorder | None, k: int, note: str
                 ) -> EpisodeResult:
    """Play episode `k` (its seed `seed`) of a run, through `recorder` when one is given
    (else exactly ``sim.run_episode(seed)``; a recording only reads the step records, so
    the result is the same either way).

    Args:
        sim: the run's simulation.
        seed: the episode's seed.
        recorder: where the episode is recorded, or None.
        k: the episode's number in the run (its ``episode`` timeline in the recording).
        note: what the recording says the episode was (``"evaluation, ε = 0"``).
    """
    if recorder is None:
        return sim.run_episode(seed)
    return recorder.record_episode(sim, seed, index=k, note=note)


def train_config(world: str, learners: str, episodes: int, seed: int,
                 overrides: Mapping[str, Mapping[str, Any]] | None = None,
                 estimator: str | None = None, pursuers: str = "directional",
                 evader: str = "greedy") -> dict[str, Any]:
    """The config snapshot of a ``train`` run."""
    from robopursuit.version import __version__

    if learners not in LEARNERS:
        raise ExperimentError(f"--learners must be one of {', '.join(LEARNERS)}")
    roles = LEARNERS[learners]
    return {"kind": "train", "world": world, "learners": learners, "episodes": int(episodes),
            "seed": int(seed), "estimator": estimator,
            "overrides": params_to_json(overrides or {}),
            "pursuers": "learning" if "pursuer" in roles else pursuers,
            "evader": "learning" if "evader" in roles else evader,
            "package_version": __version__}


def train_run(config: Mapping[str, Any], out_dir: str | Path, resume: bool = False,
              progress: bool = True, checkpoint_every: int = 1,
              on_episode: Callable[[int], None] | None = None,
              recorder: Recorder | None = None, record_every: int | None = None,
              force: bool = False) -> dict[str, Any]:
    """Train learners episode by episode, checkpointing so an interrupted run can resume.

    Files in `out_dir`: ``config.json`` (snapshot, with the resolved world parameters),
    ``metrics.csv`` (one row per episode), ``checkpoint.json`` (episodes done + every
    learner's θ and counters, written atomically), ``weights_<role>.json``.

    Every episode's randomness comes from its seed (the simulation spawns the
    controllers' generators from it), so the learners' θ and episode counters are the
    whole state a resumed run needs: it then plays and learns exactly as the
    uninterrupted run would have.

    Args:
        config: a `train_config` dict.
        out_dir: the run directory.
        resume: continue the run in `out_dir` (its config must match `config`'s).
        progress: show a tqdm bar on stderr.
        checkpoint_every: write the checkpoint every this many episodes (and at the end).
        on_episode: called with the episode index after its metrics row is written and
            before its checkpoint (tests use it to interrupt a run).
        recorder: record the episodes `is_recorded` picks (their ``episode`` timeline is
            the training episode). None: nothing recording-related runs, and the results
            are bit for bit those of a recorded run (the recorder only reads records).
        record_every: with a `recorder`, record every this many episodes and the last
            (default `default_record_every`).
        force: a fresh run replaces a run already in `out_dir` (its `RUN_FILES`).

    Returns:
        ``{"episodes": n, "out": path, "mean_score_last": ...}``, and with a recorder
        ``"recorded_episodes"``.
    """
    from tqdm import tqdm

    out = Path(out_dir)
    config = dict(config)
    check_train_dir(config, out, resume, force)
    world = train_world(config, out, resume)
    snapshot = _run_snapshot(config, world, out, resume)
    teams = {r: LearnerTeam(world, r) for r in learning_roles(config)}
    episodes = int(config["episodes"])
    done = _resume_point(out, teams, episodes) if resume else 0
    if not resume:
        prepare_run_dir(out, clear=force)
    write_json_atomic(out / "config.json", snapshot)

    specs: dict[Role, str] = {"pursuer": config["pursuers"], "evader": config["evader"]}
    sim = pairing_simulation(world, specs, teams, learning=True)
    every = record_every or default_record_every(episodes)
    metrics = _MetricsFile(out / "metrics.csv", done)
    checkpoint_path = out / "checkpoint.json"
    recorded = 0
    scores: list[float] = []
    bar = tqdm(total=episodes, initial=done, file=sys.stderr, disable=not progress,
               desc=f"train {world.name}", unit="ep", dynamic_ncols=True)
    try:
        for k in range(done, episodes):
            through = recorder if recorder is not None and is_recorded(k, episodes, every) \
                else None
            result, row = _train_episode(sim, teams, world, k, train_seed(config["seed"], k),
                                         through, checkpoint_path)
            recorded += through is not None
            metrics.append(row)
            scores.append(result.score)
            if on_episode is not None:
                on_episode(k)
            if (k + 1) % checkpoint_every == 0 or k + 1 == episodes:
                _write_checkpoint(out, teams, k + 1)
            bar.update(1)
            _show_progress(bar, scores, teams)
    finally:
        bar.close()
    if done >= episodes:
        _write_checkpoint(out, teams, done)
    if not scores:  # nothing left to play: the run's own last episodes
        scores = metric_scores(metrics.path)
    summary: dict[str, Any] = {"episodes": episodes, "out": str(out),
                               "mean_score_last": float(np.mean(scores[-20:])) if scores
                               else None}
    if recorder is not None:
        summary["recorded_episodes"] = recorded
    return summary


def _run_snapshot(config: Mapping[str, Any], world: World, out: Path, resume: bool
                  ) -> dict[str, Any]:
    """What a run's config.json holds: a fresh run's config with its resolved world; a
    resumed run's saved snapshot, whatever its world file says now (only the length may
    grow)."""
    if resume:
        return {**read_run_json(out / "config.json", "run configuration"),
                "episodes": int(config["episodes"])}
    return {**config, "world_name": world.name, "world_source": world.source,
            "world_params": params_to_json(world.params)}


def _resume_point(out: Path, teams: Mapping[Role, LearnerTeam], episodes: int) -> int:
    """Restore `teams` from a resumed run's checkpoint (when it has one), check its
    metrics.csv agrees, and cut the metrics to the checkpoint's rows.

    Returns:
        The episodes the run has done (0 without a checkpoint).

    Raises:
        ExperimentError: a checkpoint or metrics file that is not this run's, or
            `episodes` below the episodes done.
    """
    checkpoint_path = out / "checkpoint.json"
    metrics_path = out / "metrics.csv"
    done = _load_checkpoint(checkpoint_path, teams) if checkpoint_path.exists() else 0
    check_progress(done, episodes, metrics_path, checkpoint_path)
    truncate_csv(metrics_path, done)
    return done


def _load_checkpoint(path: Path, teams: Mapping[Role, LearnerTeam]) -> int:
    """Load every team's θ and counters from the checkpoint at `path`; its episodes done.

    Raises:
        ExperimentError: naming `path`, for a file that is not a checkpoint of this run
            (a malformed count, weights that do not fit, learners whose episode counters
            disagree with it).
    """
    ck = read_run_json(path, "checkpoint", ("episodes_done", "teams"))
    try:
        done = ck["episodes_done"]
        if isinstance(done, bool) or not isinstance(done, int) or done < 0:
            raise ExperimentError(f"{path}: not a checkpoint of this run: "
                                  f"episodes_done = {done!r} is not a number of "
                                  "episodes (a whole number >= 0)")
        for role, team in teams.items():
            team.load_dict(ck["teams"][role], str(path))
            learned = sorted({q.episodes for q in team.learners})
            if learned != [done]:  # before metrics.csv is cut to `done` rows
                raise ExperimentError(
                    f"{path}: not a checkpoint of this run: episodes_done "
                    f"= {done}, but its {role} learners have learned "
                    f"{', '.join(map(str, learned))} episodes (edited by hand?); "
                    "--force starts the run afresh")
    except WeightsError as exc:
        raise ExperimentError(str(exc)) from None
    except (TypeError, ValueError, KeyError) as exc:
        if isinstance(exc, ExperimentError):
            raise
        raise ExperimentError(f"{path}: not a checkpoint of this run "
                              f"({type(exc).__name__}: {exc})") from None
    return done


def _write_checkpoint(out: Path, teams: Mapping[Role, LearnerTeam], done: int) -> None:
    """Checkpoint a run after `done` episodes: checkpoint.json (atomically) and each
    team's weights_<role>.json."""
    write_json_atomic(out / "checkpoint.json",
                      {"episodes_done": done,
                       "teams": {r: t.to_dict() for r, t in teams.items()}})
    for role, team in teams.items():
        team.save(out / f"weights_{role}.json")


def _train_episode(sim: Simulation, teams: Mapping[Role, LearnerTeam], world: World, k: int,
                   seed: int, recorder: Recorder | None, checkpoint_path: Path
                   ) -> tuple[EpisodeResult, dict[str, Any]]:
    """Play and learn training episode `k` (through `recorder` when given): its result
    and metrics row.

    Raises:
        ExperimentError: the learning diverged (before a non-finite θ reaches a row).
    """
    hyper = hyperparameters(teams)
    note = "" if recorder is None else "training, " + ", ".join(
        f"{r} ε = {e:.3g}" for r, (e, _) in hyper.items())
    try:
        result = play_episode(sim, seed, recorder, k, note)
    except LearningDiverged:
        raise ExperimentError(_diverged(world, k, checkpoint_path)) from None
    _check_finite(teams, world, k, checkpoint_path)
    return result, episode_row(k, result, sim, teams, hyper)


class _MetricsFile:
    """A run's metrics.csv, appended to one row per episode: a fresh file gets its header
    from the first row; a resumed one keeps its own."""

    def __init__(self, path: Path, done: int) -> None:
        self.path = path
        self.fields: list[str] | None = None
        if path.exists() and done:
            with path.open(encoding="utf-8") as f:
                self.fields = next(csv.reader(f))

    def append(self, row: Mapping[str, Any]) -> None:
        """Append `row` (the header first, into a file that has none)."""
        # A row cut short by a full disk is an error naming the file (a resume drops
        # it: `truncate_csv` keeps only the checkpoint's rows).
        with writing(self.path), self.path.open("a", encoding="utf-8", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.fields or list(row),
                                    lineterminator="\n")
            if self.fields is None:
                self.fields = list(row)
                writer.writeheader()
            writer.writerow(row)


def _show_progress(bar: Any, scores: list[float], teams: Mapping[Role, LearnerTeam]
                   ) -> None:
    """The progress bar's postfix: the mean score of the last 20 episodes and ε."""
    recent = scores[-20:]
    bar.set_postfix(score=f"{sum(recent) / len(recent):.0f}",
                    eps=f"{next(iter(teams.values())).learners[0].epsilon:.3f}")


def train_world(config: Mapping[str, Any], out_dir: str | Path, resume: bool,
                source: str | None = None) -> World:
    """The world a ``train`` run plays: the config's for a fresh run (`source` labels its
    overrides, as in `build_world`); for a resumed one the world saved in its config.json
    (a since-edited or relative world file does not matter)."""
    if not resume:
        return build_world(config, source)
    path = Path(out_dir) / "config.json"
    return saved_world(read_run_json(path, "run configuration", RUN_CONFIG_KEYS), path)


def _check_finite(teams: Mapping[Role, LearnerTeam], world: World, episode: int,
                  checkpoint_path: Path) -> None:
    """Stop before a non-finite θ reaches a metrics row or the checkpoint."""
    for team in teams.values():
        if not all(np.isfinite(q.theta).all() for q in team.learners):
            raise ExperimentError(_diverged(world, episode, checkpoint_path))


def _diverged(world: World, episode: int, checkpoint_path: Path) -> str:
    """The message of a training run whose learning went non-finite."""
    p = world.params["learning"]
    kept = (f"{checkpoint_path} still holds the last good state" if checkpoint_path.exists()
            else "no checkpoint had been written yet")
    return (f"learning diverged in episode {episode}: the Q-values overflowed to non-finite "
            f"numbers with learning.alpha = {p['alpha']:g}, learning.reward_scale = "
            f"{p['reward_scale']:g}, learning.normalized_step = "
            f"{str(p['normalized_step']).lower()}; lower alpha or reward_scale, or set "
            f"normalized_step = true. {kept}")
