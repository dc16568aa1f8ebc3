"""Run directories of ``train`` and ``evaluate``: their files, the checks before a run
starts or resumes, the saved world, and loading a trained run.
"""

from __future__ import annotations

import contextlib
import csv
import os
import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from robopursuit.experiments.configs import ExperimentError, build_world, learning_roles
from robopursuit.files import read_json_object, write_text_atomic
from robopursuit.learning import LearnerTeam, WeightsError
from robopursuit.world import Role, World, WorldError, world_from_params

#: Keys of a run's config.json that evaluating or resuming it reads.
RUN_CONFIG_KEYS = ("world", "learners", "seed", "episodes", "estimator", "overrides",
                   "pursuers", "evader")


def read_run_json(path: Path, what: str, keys: Sequence[str] = ()) -> dict[str, Any]:
    """A JSON object of a run directory, with `keys` present.

    Raises:
        ExperimentError: naming the file, for an unreadable file, malformed JSON, not an
            object, or a missing key (a file edited by hand, or from another program).
    """
    try:
        data = read_json_object(path, what)
    except ValueError as exc:
        raise ExperimentError(str(exc)) from None
    missing = [k for k in keys if k not in data]
    if missing:
        raise ExperimentError(f"{path}: not a {what}: no {', '.join(map(repr, missing))}")
    return data


#: Files `train_run` and `evaluate_run` write in a run directory (``--force`` replaces them).
RUN_FILES = ("config.json", "metrics.csv", "checkpoint.json", "weights_pursuer.json",
             "weights_evader.json", "evaluation.json", "evaluation.csv")


def check_train_dir(config: Mapping[str, Any], out_dir: str | Path, resume: bool,
                    force: bool = False) -> None:
    """Whether `train_run` can start (or, with `resume`, continue) a run in `out_dir`.

    Changes nothing; the CLI calls it before it opens a recording, so a refused run
    leaves no empty recording behind.

    Args:
        config, out_dir, resume: as `train_run`'s.
        force: a fresh run may replace a run already in `out_dir`.

    Raises:
        ExperimentError: nothing to train, `out_dir` a file, a fresh run in a directory
            that holds one (without `force`), or a resume whose config does not match
            the saved one.
    """
    out = Path(out_dir)
    if not learning_roles(config):
        raise ExperimentError("nothing to train")
    if resume and force:
        raise ExperimentError("--resume continues the run in --out, --force replaces it: "
                              "choose one")
    if out.exists() and not out.is_dir():
        raise ExperimentError(f"--out {out}: is a file, not a run directory")
    if resume:
        if not (out / "config.json").exists():
            raise ExperimentError(f"{out}: nothing to resume (no config.json)")
        saved = read_run_json(out / "config.json", "run configuration", RUN_CONFIG_KEYS)
        for key in ("world", "learners", "seed", "estimator", "overrides", "pursuers",
                    "evader"):
            if saved.get(key) != config.get(key):
                raise ExperimentError(f"{out}: cannot resume: {key} was {saved.get(key)!r}, "
                                      f"now {config.get(key)!r}")
    elif not force and ((out / "checkpoint.json").exists() or (out / "metrics.csv").exists()):
        raise ExperimentError(f"{out} already holds a run; use --resume to continue it, "
                              "--force to replace it, or choose another --out")


def prepare_run_dir(out_dir: str | Path, clear: bool = False) -> bool:
    """Create a run directory (and its parents) and check it can be written, before work.

    Args:
        out_dir: the directory.
        clear: remove the `RUN_FILES` of an earlier run in it (``--force``).

    Returns:
        Whether the directory was created now (`remove_if_empty` undoes that after a
        failure, so a failed command leaves no empty folder).

    Raises:
        ExperimentError: the directory cannot be created or written, naming why.
    """
    out = Path(out_dir)
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test.{os.getpid()}"
        probe.touch()
        probe.unlink()
        if clear:
            for name in RUN_FILES:
                (out / name).unlink(missing_ok=True)
    except OSError as exc:
        if created:
            remove_if_empty(out)
        raise ExperimentError(f"{out}: cannot write the run directory "
                              f"({exc.strerror or exc})") from None
    return created


def remove_if_empty(directory: str | Path) -> None:
    """Remove `directory` if it holds nothing (a failed command's untouched output)."""
    with contextlib.suppress(OSError):
        Path(directory).rmdir()  # fails, as meant, on a directory with files in it


def saved_world(saved: Mapping[str, Any], path: Path) -> World:
    """The resolved world a run directory's config.json holds (``world_params``).

    Runs saved before the world was stored whole (no map in ``world_params``) are loaded
    from their world file, as they were then.

    Raises:
        ExperimentError: naming the file, when the world cannot be rebuilt.
    """
    params = saved.get("world_params")
    try:
        if isinstance(params, Mapping) and "map" in (params.get("arena") or {}):
            return world_from_params(params, f"{path} (world_params)")
        return build_world(saved)
    except WorldError as exc:
        older = "" if isinstance(params, Mapping) and "map" in (params.get("arena") or {}) \
            else (" (this run predates run directories that keep their world, so its world "
                  "file must be loadable from here)")
        raise ExperimentError(f"{path}: cannot rebuild the run's world{older}: {exc}") from None


def check_progress(done: int, episodes: int, metrics_path: Path, checkpoint_path: Path
                   ) -> None:
    """Refuse a resume whose metrics.csv and checkpoint.json disagree, or too short a one.

    Raises:
        ExperimentError: `episodes` below `done`, or fewer metrics rows than the
            checkpoint's episodes (or rows out of order): the resumed metrics would not be
            the uninterrupted run's.
    """
    if episodes < done:
        raise ExperimentError(f"--episodes {episodes} is below the {done} episodes this run "
                              f"has done; give --episodes {done} or more to continue it")
    rows: list[dict[str, str]] = []
    if metrics_path.exists():
        with metrics_path.open(encoding="utf-8", newline="") as f:
            rows = list(csv.DictReader(f))
    numbers = [r.get("episode") for r in rows[:done]]
    expected = [str(k) for k in range(done)]
    if numbers != expected:
        gap = next((k for k, (a, b) in enumerate(zip(numbers, expected, strict=False))
                    if a != b), len(numbers))
        raise ExperimentError(f"{metrics_path}: has {len(rows)} episode rows, episode {gap} "
                              f"missing or out of place, but {checkpoint_path.name} says "
                              f"{done} episodes are done; the run cannot resume as it was "
                              "(--force starts it afresh)")


def metric_scores(metrics_path: Path) -> list[float]:
    """The scores in a metrics.csv, in episode order."""
    if not metrics_path.exists():
        return []
    with metrics_path.open(encoding="utf-8", newline="") as f:
        return [float(r["score"]) for r in csv.DictReader(f)]


def truncate_csv(path: Path, rows: int) -> None:
    """Keep the header and the first `rows` data rows (drop rows of unfinished work)."""
    if not path.exists():
        return
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    keep = lines[:1 + rows] if rows else []
    write_text_atomic(path, "".join(keep))


@dataclass(frozen=True)
class TrainedRun:
    """A training run directory, loaded: its config, world and learner teams."""

    path: Path
    config: dict[str, Any]
    world: World
    teams: dict[Role, LearnerTeam]


def load_run(run_dir: str | Path) -> TrainedRun:
    """Load a run directory written by `train_run` (config.json and weights).

    Raises:
        ExperimentError: not a run directory, or weights that do not fit its world.
    """
    run = Path(run_dir)
    cfg_path = run / "config.json"
    if not cfg_path.exists():
        raise ExperimentError(f"{run}: not a training run directory (no config.json)")
    config = read_run_json(cfg_path, "run configuration", RUN_CONFIG_KEYS)
    world = saved_world(config, cfg_path)
    teams: dict[Role, LearnerTeam] = {}
    for role in learning_roles(config):
        path = run / f"weights_{role}.json"
        try:
            teams[role] = LearnerTeam.load(path, world, role)
        except WeightsError as exc:
            raise ExperimentError(str(exc)) from None
    return TrainedRun(run, config, world, teams)


def run_name(world: str, experiment: str, seed: int) -> str:
    """CleanRL-style run directory name ``{world}__{experiment}__{seed}__{unix time}``.

    A generated maze's name gives its parts joined by ``-`` (``generated-20x11-3``): a
    ``:`` has no place in a portable file name, and ``Path.stem`` would cut
    ``loops=0.3`` at its dot.
    """
    maze = world.startswith("generated:")
    stem = re.sub(r"[^\w.\-]+", "-", world) if maze else Path(world).stem
    return f"{stem}__{experiment}__{seed}__{int(time.time())}"
