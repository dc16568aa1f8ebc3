"""Experiments: training runs, their evaluation, and the paper's three phases (§6).

API (stable; issue 7 runs `run_job` on Ray):

* ``run_job(config: dict, seed: int) -> dict``: the unit of work, a plain picklable
  top-level function. Trains the learners the config names (if any) on training seeds,
  then evaluates with ε = 0 on held-out seeds; returns per-episode training metrics and
  evaluation episodes. `job_config(...)` documents and builds the config.
* ``train_run(config, out_dir, resume=False)``: the ``train`` command: progress bar,
  per-episode metrics CSV, atomic weights checkpoints, config snapshot; ``resume=True``
  continues an interrupted run and produces the same metrics as an uninterrupted one.
* ``evaluate_run(run_dir, episodes)``: the ``evaluate`` command.
* Both take an optional `Recorder` (``--record``): the episodes `is_recorded` picks are
  played through it, the others as usual; what is learned and measured is the same.
* ``run_experiment(kind, world, seeds, episodes, out_dir, workers, backend=...)``:
  ``phase1``, ``phase2``, ``phase3`` and the estimator ``ablation``: jobs through
  `robopursuit.jobs` (a local process pool or Ray, each job's result saved as it
  finishes, ``resume=True`` to continue), then ``summary.json``, ``results.md``,
  learning-curve PNGs and Welch tests.

Seeds. Job seed s trains on episode seeds ``s·SEED_STRIDE + k`` and evaluates on
``s·SEED_STRIDE + EVAL_SEED_OFFSET + k``: evaluation seeds are never trained on, and every
controller of an experiment is evaluated on the same episodes (the same seed gives the
same start, sensor noise and dropouts; what differs is what the controllers do). A
``train`` run with ``--seed S`` trains on S + k and ``evaluate`` uses S + EVAL_SEED_OFFSET
+ k.

Controller specs in a config (per role): a registered controller name (``directional``,
``greedy``, ``omniscient``, ...), ``learning`` (a `LearnerTeam` trained in the job),
``behavior:<name>`` (always that behavior) or ``behavior:uniform`` (a uniformly random
behavior every k steps).
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from robopursuit.controllers import Controller, ControllerContext
from robopursuit.jobs import Job, deferred_interrupts, results_folder, run_jobs
from robopursuit.learning import (
    BehaviorController,
    LearnerTeam,
    LearningController,
    LearningDiverged,
    WeightsError,
    read_json_object,
    write_json_atomic,
)
from robopursuit.navigation import NavigationGrid
from robopursuit.simulation import EpisodeResult, Simulation
from robopursuit.stats import format_mean_ci, mean_ci, strict_json, welch_test
from robopursuit.world import (
    Role,
    World,
    WorldError,
    load_world,
    params_from_json,
    params_to_json,
    parse_world,
    resolve_world_path,
    world_from_params,
)

if TYPE_CHECKING:  # rerun is imported only by a caller that records
    from robopursuit.recording import Recorder

EVAL_SEED_OFFSET = 1_000_000
SEED_STRIDE = 2_000_000
ROLES: tuple[Role, ...] = ("pursuer", "evader")
LEARNERS = {"pursuers": ("pursuer",), "evader": ("evader",), "both": ("pursuer", "evader")}
EXPERIMENTS = ("phase1", "phase2", "phase3", "ablation")
#: Sensor noise multipliers of the ablation.
ABLATION_NOISE = (1.0, 4.0)
ABLATION_ESTIMATORS = ("truth", "raw", "polar", "ukf", "grid", "particle")
#: Episodes a recorded ``train``/``evaluate`` records by default, spread over the run: a
#: classic episode takes up to ~6 MB, so recording all 400 training episodes would fill
#: gigabytes, while ~20 (start to end of learning) show how behavior changed.
RECORDED_EPISODES = 20


class ExperimentError(ValueError):
    """A run directory or request that cannot be used (CLI exit status 2)."""


# ----------------------------------------------------------------------------------------
# Configs and worlds
# ----------------------------------------------------------------------------------------


def job_config(name: str, world: str, *, pursuers: str = "directional", evader: str = "greedy",
               train_episodes: int = 0, eval_episodes: int = 20,
               overrides: Mapping[str, Mapping[str, Any]] | None = None,
               estimator: str | None = None, truth_fed: Sequence[Role] = (),
               evaluations: Sequence[Mapping[str, str]] | None = None,
               probe_every: int = 0, probe_episodes: int = 0,
               out: str | None = None) -> dict[str, Any]:
    """A `run_job` config (a plain dict: JSON- and pickle-friendly).

    Args:
        name: label of the controller pairing in results.
        world: bundled world name or TOML path.
        pursuers, evader: controller specs (see the module docstring).
        train_episodes: training episodes (for configs with ``learning`` specs).
        eval_episodes: evaluation episodes per evaluation.
        overrides: world overrides ``{table: {key: value}}``.
        estimator: estimator of every robot (default: the world's).
        truth_fed: roles whose learners see the true state instead of beliefs.
        evaluations: pairings to evaluate after training, each ``{"name", "pursuers",
            "evader"}`` (``learning`` there means the team trained in this job); default
            one, the training pairing itself, named `name`.
        probe_every, probe_episodes: every `probe_every` training episodes, evaluate the
            current learners (ε = 0) against the fixed opponents of phases 1–2 for
            `probe_episodes` episodes (learning curves of co-learning).
        out: directory for this job's files (metrics.csv, weights, evaluation.csv).
    """
    return {"name": name, "world": world, "pursuers": pursuers, "evader": evader,
            "train_episodes": int(train_episodes), "eval_episodes": int(eval_episodes),
            "overrides": {t: dict(v) for t, v in (overrides or {}).items()},
            "estimator": estimator, "truth_fed": list(truth_fed),
            "evaluations": [dict(e) for e in evaluations] if evaluations else None,
            "probe_every": int(probe_every), "probe_episodes": int(probe_episodes),
            "out": out}


def build_world(config: Mapping[str, Any], source: str | None = None) -> World:
    """The config's world with its overrides (and estimator) applied.

    The world is read from ``config["world_text"]`` when the config carries it (see
    `portable_config`), else from ``config["world"]`` (a bundled name or a path).

    Args:
        config: a config with ``world``, ``overrides`` (non-finite floats may be stored
            as ``"inf"``-like strings, `params_to_json`) and ``estimator``.
        source: where the overrides came from (e.g. ``"--set"``), named by their errors.
    """
    if config.get("world_text") is not None:
        world = parse_world(config["world_text"], config["world_source"],
                            default_name=config["world_name"])
    else:
        world = load_world(config["world"])
    overrides = params_from_json(config.get("overrides") or {})
    if config.get("estimator"):
        overrides.setdefault("estimation", {})["method"] = config["estimator"]
    return world.with_overrides(source=source, **overrides) if overrides else world


def portable_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """`config` with its world file's content in it (``world_text``, with the file's name
    as ``world_source`` and ``world_name``): a job that runs on another machine (a Ray
    node) needs no file of this one, and builds the very same world.

    Raises:
        WorldError: the world file cannot be read.
    """
    path = resolve_world_path(config["world"])
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise WorldError(str(path), "", f"cannot read the file ({exc})") from None
    return {**config, "world_text": text, "world_source": str(path), "world_name": path.stem}


def learning_roles(config: Mapping[str, Any]) -> tuple[Role, ...]:
    """Roles the config trains."""
    return tuple(r for r in ROLES if config[_spec_key(r)] == "learning")


def _spec_key(role: Role) -> str:
    return "pursuers" if role == "pursuer" else "evader"


def _indices(world: World, role: Role) -> tuple[int, ...]:
    return world.pursuer_indices if role == "pursuer" else (world.evader_index,)


def _controllers(world: World, nav: NavigationGrid, specs: Mapping[Role, str],
                 teams: Mapping[Role, LearnerTeam], learning: bool,
                 truth_fed: Sequence[Role] = ()) -> dict[int, Controller]:
    """Controllers for robots whose spec is not a plain registered name."""
    out: dict[int, Controller] = {}
    for role, spec in specs.items():
        if spec == "learning":
            team = teams[role]
            ctrls = team.controllers(nav, learning=learning)
            if role in truth_fed:
                for c in ctrls.values():
                    c.uses_truth = True  # this learner's observations carry the true state
            out.update(ctrls)
        elif spec.startswith("behavior:"):
            choice = spec.split(":", 1)[1]
            for i in _indices(world, role):
                out[i] = BehaviorController(ControllerContext(world, nav, i),
                                            None if choice == "uniform" else choice)
    return out


def _world_for(world: World, specs: Mapping[Role, str]) -> World:
    """The world with plain registered controller names applied."""
    tables = {("pursuers" if r == "pursuer" else "evader"): {"controller": s}
              for r, s in specs.items() if s != "learning" and not s.startswith("behavior:")}
    return world.with_overrides(**tables) if tables else world


def _simulation(world: World, specs: Mapping[Role, str], teams: Mapping[Role, LearnerTeam],
                learning: bool, truth_fed: Sequence[Role] = ()) -> Simulation:
    w = _world_for(world, specs)
    nav = NavigationGrid(w.arena)
    return Simulation(w, seed=w.seed, controllers=_controllers(w, nav, specs, teams, learning,
                                                               truth_fed))


# ----------------------------------------------------------------------------------------
# Episodes and metrics
# ----------------------------------------------------------------------------------------


def _hyper(teams: Mapping[Role, LearnerTeam]) -> dict[Role, tuple[float, float]]:
    """(ε, α) each team uses in the episode about to start."""
    return {r: (t.learners[0].epsilon, t.learners[0].alpha) for r, t in teams.items()}


def episode_row(episode: int, result: EpisodeResult, sim: Simulation,
                teams: Mapping[Role, LearnerTeam],
                hyper: Mapping[Role, tuple[float, float]]) -> dict[str, Any]:
    """One metrics row: the episode's outcome and, per learning role, the ε and α it was
    played with (`hyper`, from `_hyper` before the episode), mean |δ| and the share of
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


def _eval_episode(result: EpisodeResult) -> dict[str, Any]:
    return {"seed": result.seed, "outcome": result.outcome, "score": result.score,
            "steps": result.steps, "time_s": round(result.time_s, 6),
            "pellets_eaten": result.pellets_eaten, "captured": int(result.captured)}


def _train_seed(base: int, k: int) -> int:
    return base + k


def _eval_seed(base: int, k: int) -> int:
    return base + EVAL_SEED_OFFSET + k


def evaluate_pairing(world: World, specs: Mapping[Role, str],
                     teams: Mapping[Role, LearnerTeam], episodes: int, base_seed: int,
                     truth_fed: Sequence[Role] = ()) -> list[dict[str, Any]]:
    """Play `episodes` held-out episodes with frozen learners (ε = 0)."""
    frozen = {}
    for role in specs:
        if specs[role] == "learning":
            copy = LearnerTeam(teams[role].world, role)
            copy.load_dict(teams[role].to_dict(), check_world=False)
            frozen[role] = copy
    sim = _simulation(world, specs, frozen, learning=False, truth_fed=truth_fed)
    return [_eval_episode(sim.run_episode(_eval_seed(base_seed, k))) for k in range(episodes)]


# ----------------------------------------------------------------------------------------
# The unit of work
# ----------------------------------------------------------------------------------------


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
        sim = _simulation(world, specs, teams, learning=True, truth_fed=truth_fed)
        every = config.get("probe_every") or 0
        for k in range(config["train_episodes"]):
            hyper = _hyper(teams)
            result = sim.run_episode(_train_seed(base, k))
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


def write_job_files(path: Path, config: Mapping[str, Any], result: Mapping[str, Any]) -> None:
    """A job's files in `path`: config.json, metrics.csv, weights_<role>.json and
    evaluation.csv (those it has)."""
    path.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path / "config.json", dict(config))
    if result["train"]:
        _write_csv(path / "metrics.csv", result["train"])
    for role, weights in result["weights"].items():
        write_json_atomic(path / f"weights_{role}.json", weights)
    rows = [{"evaluation": name, **e} for name, eps in result["eval"].items() for e in eps]
    if rows:
        _write_csv(path / "evaluation.csv", rows)


def _write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(buf.getvalue(), encoding="utf-8")
    os.replace(tmp, path)


# ----------------------------------------------------------------------------------------
# train / evaluate commands
# ----------------------------------------------------------------------------------------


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


def _play(sim: Simulation, seed: int, recorder: Recorder | None, k: int, note: str
          ) -> EpisodeResult:
    """Episode `k`, through `recorder` when one is given (else exactly `run_episode`)."""
    if recorder is None:
        return sim.run_episode(seed)
    return recorder.record_episode(sim, seed, index=k, note=note)


def train_config(world: str, learners: str, episodes: int, seed: int,
                 overrides: Mapping[str, Mapping[str, Any]] | None = None,
                 estimator: str | None = None, pursuers: str = "directional",
                 evader: str = "greedy") -> dict[str, Any]:
    """The config snapshot of a ``train`` run."""
    from robopursuit import __version__

    if learners not in LEARNERS:
        raise ExperimentError(f"--learners must be one of {', '.join(LEARNERS)}")
    roles = LEARNERS[learners]
    return {"kind": "train", "world": world, "learners": learners, "episodes": int(episodes),
            "seed": int(seed), "estimator": estimator,
            "overrides": params_to_json(overrides or {}),
            "pursuers": "learning" if "pursuer" in roles else pursuers,
            "evader": "learning" if "evader" in roles else evader,
            "package_version": __version__}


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
    if resume:  # the saved world, whatever its file says now; only the length may grow
        snapshot = {**read_run_json(out / "config.json", "run configuration"),
                    "episodes": int(config["episodes"])}
    else:
        snapshot = {**config, "world_name": world.name, "world_source": world.source,
                    "world_params": params_to_json(world.params)}
    checkpoint_path = out / "checkpoint.json"
    metrics_path = out / "metrics.csv"
    roles = learning_roles(config)
    teams = {r: LearnerTeam(world, r) for r in roles}
    done = 0
    if resume:
        if checkpoint_path.exists():
            ck = read_run_json(checkpoint_path, "checkpoint", ("episodes_done", "teams"))
            try:
                done = ck["episodes_done"]
                if isinstance(done, bool) or not isinstance(done, int) or done < 0:
                    raise ExperimentError(f"{checkpoint_path}: not a checkpoint of this run: "
                                          f"episodes_done = {done!r} is not a number of "
                                          "episodes (a whole number >= 0)")
                for role, team in teams.items():
                    team.load_dict(ck["teams"][role], str(checkpoint_path))
            except WeightsError as exc:
                raise ExperimentError(str(exc)) from None
            except (TypeError, ValueError, KeyError) as exc:
                if isinstance(exc, ExperimentError):
                    raise
                raise ExperimentError(f"{checkpoint_path}: not a checkpoint of this run "
                                      f"({type(exc).__name__}: {exc})") from None
        _check_progress(done, int(config["episodes"]), metrics_path, checkpoint_path)
        _truncate_csv(metrics_path, done)
    else:
        prepare_run_dir(out, clear=force)
    write_json_atomic(out / "config.json", snapshot)

    specs: dict[Role, str] = {"pursuer": config["pursuers"], "evader": config["evader"]}
    sim = _simulation(world, specs, teams, learning=True)
    episodes = int(config["episodes"])
    every = record_every or default_record_every(episodes)
    recorded = 0
    fields: list[str] | None = None
    if metrics_path.exists() and done:
        with metrics_path.open(encoding="utf-8") as f:
            fields = next(csv.reader(f))
    scores: list[float] = []

    def checkpoint(n: int) -> None:
        write_json_atomic(checkpoint_path, {"episodes_done": n,
                                            "teams": {r: t.to_dict() for r, t in teams.items()}})
        for role, team in teams.items():
            team.save(out / f"weights_{role}.json")

    bar = tqdm(total=episodes, initial=done, file=sys.stderr, disable=not progress,
               desc=f"train {world.name}", unit="ep", dynamic_ncols=True)
    try:
        for k in range(done, episodes):
            hyper = _hyper(teams)
            seed = _train_seed(config["seed"], k)
            try:
                if recorder is not None and is_recorded(k, episodes, every):
                    note = "training, " + ", ".join(f"{r} ε = {e:.3g}" for r, (e, _) in
                                                     hyper.items())
                    result = _play(sim, seed, recorder, k, note)
                    recorded += 1
                else:
                    result = sim.run_episode(seed)
            except LearningDiverged:
                raise ExperimentError(_diverged(world, k, checkpoint_path)) from None
            _check_finite(teams, world, k, checkpoint_path)
            row = episode_row(k, result, sim, teams, hyper)
            with metrics_path.open("a", encoding="utf-8", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=fields or list(row), lineterminator="\n")
                if fields is None:
                    fields = list(row)
                    writer.writeheader()
                writer.writerow(row)
            scores.append(result.score)
            if on_episode is not None:
                on_episode(k)
            if (k + 1) % checkpoint_every == 0 or k + 1 == episodes:
                checkpoint(k + 1)
            bar.update(1)
            recent = scores[-20:]
            bar.set_postfix(score=f"{sum(recent) / len(recent):.0f}",
                            eps=f"{next(iter(teams.values())).learners[0].epsilon:.3f}")
    finally:
        bar.close()
    if done >= episodes:
        checkpoint(done)
    if not scores:  # nothing left to play: the run's own last episodes
        scores = _metric_scores(metrics_path)
    summary: dict[str, Any] = {"episodes": episodes, "out": str(out),
                               "mean_score_last": float(np.mean(scores[-20:])) if scores
                               else None}
    if recorder is not None:
        summary["recorded_episodes"] = recorded
    return summary


def train_world(config: Mapping[str, Any], out_dir: str | Path, resume: bool,
                source: str | None = None) -> World:
    """The world a ``train`` run plays: the config's for a fresh run (`source` labels its
    overrides, as in `build_world`); for a resumed one the world saved in its config.json
    (a since-edited or relative world file does not matter)."""
    if not resume:
        return build_world(config, source)
    path = Path(out_dir) / "config.json"
    return saved_world(read_run_json(path, "run configuration", RUN_CONFIG_KEYS), path)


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


def _check_progress(done: int, episodes: int, metrics_path: Path, checkpoint_path: Path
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


def _metric_scores(metrics_path: Path) -> list[float]:
    """The scores in a metrics.csv, in episode order."""
    if not metrics_path.exists():
        return []
    with metrics_path.open(encoding="utf-8", newline="") as f:
        return [float(r["score"]) for r in csv.DictReader(f)]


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


def _truncate_csv(path: Path, rows: int) -> None:
    """Keep the header and the first `rows` data rows (drop rows of unfinished work)."""
    if not path.exists():
        return
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    keep = lines[:1 + rows] if rows else []
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text("".join(keep), encoding="utf-8")
    os.replace(tmp, path)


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


def evaluate_run(run_dir: str | Path, episodes: int, progress: bool = True,
                 recorder: Recorder | None = None, record_every: int | None = None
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

    Raises:
        ExperimentError: not a run directory, or weights that do not fit its world.
    """
    from tqdm import tqdm

    loaded = load_run(run_dir)
    run, config, world, teams = loaded.path, loaded.config, loaded.world, loaded.teams
    specs: dict[Role, str] = {"pursuer": config["pursuers"], "evader": config["evader"]}
    sim = _simulation(world, specs, teams, learning=False)
    every = record_every or default_record_every(episodes)
    rows = []
    recorded = 0
    for k in tqdm(range(episodes), file=sys.stderr, disable=not progress,
                  desc=f"evaluate {world.name}", unit="ep", dynamic_ncols=True):
        seed = _eval_seed(config["seed"], k)
        if recorder is not None and is_recorded(k, episodes, every):
            result = _play(sim, seed, recorder, k, "evaluation, ε = 0")
            recorded += 1
        else:
            result = sim.run_episode(seed)
        rows.append(_eval_episode(result))
    summary = {"run": str(run), "episodes": episodes,
               **summarize_episodes(rows),
               "trained_episodes": {r: t.episodes for r, t in teams.items()}}
    _write_csv(run / "evaluation.csv", rows)
    write_json_atomic(run / "evaluation.json", summary)
    if recorder is not None:
        summary = {**summary, "recorded_episodes": recorded}
    return summary


def summarize_episodes(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Mean score with its 95 % CI over episodes, capture rate, mean time to capture."""
    score = mean_ci([r["score"] for r in rows])
    captured = [r["time_s"] for r in rows if r["captured"]]
    return {"score_mean": score.mean, "score_ci95": score.half_width,
            "capture_rate": len(captured) / len(rows) if rows else float("nan"),
            "time_to_capture_s": float(np.mean(captured)) if captured else None}


# ----------------------------------------------------------------------------------------
# The experiments
# ----------------------------------------------------------------------------------------


def experiment_configs(kind: str, world: str, episodes: int, eval_episodes: int,
                       overrides: Mapping[str, Mapping[str, Any]] | None = None,
                       estimator: str | None = None) -> list[dict[str, Any]]:
    """The controller pairings of an experiment (each becomes one job per seed).

    phase1: the evader learns against directional pursuers; compared with the greedy
    and random evaders, each single evader behavior and a uniformly random choice.
    phase2: the pursuers learn against the greedy evader; compared with random,
    directional and omniscient pursuers, each single behavior for all pursuers, and a
    uniformly random behavior choice. phase3: both learn; evaluated together and each
    against the other side's phase-1/2 baseline, with probes during training.
    ablation: learned pursuers (phase 2) and directional ones with every estimator
    (``truth``: the true state as every robot's belief), at the default sensor noise and
    at ABLATION_NOISE times its σ.
    """
    w = build_world({"world": world, "overrides": overrides or {}, "estimator": estimator})
    common = {"overrides": overrides, "estimator": estimator}
    if kind == "phase2":
        cfgs = [job_config("learned", world, pursuers="learning", evader="greedy",
                           train_episodes=episodes, eval_episodes=eval_episodes, **common)]
        for p in ("random", "directional", "omniscient"):
            cfgs.append(job_config(p, world, pursuers=p, evader="greedy",
                                   eval_episodes=eval_episodes, **common))
        for b in [*w.params["behaviors"]["pursuer"], "uniform"]:
            cfgs.append(job_config(f"behavior:{b}", world, pursuers=f"behavior:{b}",
                                   evader="greedy", eval_episodes=eval_episodes, **common))
        return cfgs
    if kind == "phase1":
        cfgs = [job_config("learned", world, pursuers="directional", evader="learning",
                           train_episodes=episodes, eval_episodes=eval_episodes, **common)]
        for e in ("greedy", "random"):
            cfgs.append(job_config(e, world, pursuers="directional", evader=e,
                                   eval_episodes=eval_episodes, **common))
        for b in [*w.params["behaviors"]["evader"], "uniform"]:
            cfgs.append(job_config(f"behavior:{b}", world, pursuers="directional",
                                   evader=f"behavior:{b}", eval_episodes=eval_episodes,
                                   **common))
        return cfgs
    if kind == "phase3":
        probes = max(1, episodes // 10)
        evaluations = [
            {"name": "learned vs learned", "pursuers": "learning", "evader": "learning"},
            {"name": "learned pursuers vs greedy", "pursuers": "learning", "evader": "greedy"},
            {"name": "directional vs learned evader", "pursuers": "directional",
             "evader": "learning"}]
        return [job_config("co-learning", world, pursuers="learning", evader="learning",
                           train_episodes=episodes, eval_episodes=eval_episodes,
                           evaluations=evaluations, probe_every=probes,
                           probe_episodes=max(2, eval_episodes // 4), **common),
                job_config("directional vs greedy", world, pursuers="directional",
                           evader="greedy", eval_episodes=eval_episodes, **common)]
    if kind == "ablation":
        cfgs = []
        sensor = w.params["sensor"]
        for noise in ABLATION_NOISE:
            ov = {t: dict(v) for t, v in (overrides or {}).items()}
            if noise != 1.0:
                ov.setdefault("sensor", {}).update({
                    k: sensor[k] * noise for k in ("range_sigma_m", "range_sigma_per_m",
                                                   "bearing_sigma_rad")})
            # Every robot uses the estimator of the row (the evader too): the learners'
            # beliefs change, and so do the greedy evader's; the directional rows show how
            # much of a difference is the evader's.
            for est in ABLATION_ESTIMATORS:
                if est == "truth" and noise != 1.0:
                    continue  # sensor noise does not reach true beliefs: the ×1 row serves
                cfgs.append(job_config(f"{est} ×{noise:g}", world, pursuers="learning",
                                       evader="greedy", train_episodes=episodes,
                                       eval_episodes=eval_episodes, overrides=ov,
                                       estimator=est))
                cfgs.append(job_config(f"directional {est} ×{noise:g}", world,
                                       pursuers="directional", evader="greedy",
                                       eval_episodes=eval_episodes, overrides=ov,
                                       estimator=est))
        return cfgs
    raise ExperimentError(f"unknown experiment {kind!r}; known: {', '.join(EXPERIMENTS)}")


def run_name(world: str, experiment: str, seed: int) -> str:
    """CleanRL-style run directory name ``{world}__{experiment}__{seed}__{unix time}``."""
    return f"{Path(world).stem}__{experiment}__{seed}__{int(time.time())}"


def run_experiment(kind: str, world: str, seeds: int, episodes: int, out_dir: str | Path,
                   workers: int = 2, eval_episodes: int = 20, first_seed: int = 0,
                   overrides: Mapping[str, Mapping[str, Any]] | None = None,
                   estimator: str | None = None, progress: bool = True,
                   command: str = "", backend: str = "local", address: str | None = None,
                   resume: bool = False, force: bool = False) -> dict[str, Any]:
    """Run an experiment's jobs (configs × seeds) and write the results.

    Writes in `out_dir`: ``experiment.json`` (the request, first), ``jobs/<config>__<seed>/``
    (each job's files and ``result.json``, as the job finishes), then ``summary.json``,
    ``results.md``, ``learning_curve*.png``. The results are the same on every backend.

    Args:
        backend, workers, address: where the jobs run (see `jobs.run_jobs`).
        resume: continue the interrupted experiment in `out_dir` (finished jobs are not
            run again); force: overwrite the results of an earlier one.

    Returns:
        The summary (also in ``summary.json``).

    Raises:
        OutputError: `out_dir` cannot be used; BackendError; JobError: a job failed.
    """
    configs = experiment_configs(kind, world, episodes, eval_episodes, overrides, estimator)
    jobs = [Job(f"{slug(cfg['name'])}__{s}", portable_config(cfg), s)
            for cfg in configs for s in range(first_seed, first_seed + seeds)]
    # Long (training) jobs first, so the pool does not end waiting on one of them.
    jobs.sort(key=lambda j: -j.config["train_episodes"])
    request = {"kind": kind, "world": world, "seeds": seeds, "first_seed": first_seed,
               "episodes": episodes, "eval_episodes": eval_episodes, "workers": workers,
               "backend": backend, "address": address, "overrides": overrides or {},
               "estimator": estimator, "command": command, "configs": configs}
    out = Path(out_dir)
    with results_folder(out, request, request_file="experiment.json", resume=resume,
                        force=force, same=EXPERIMENT_IDENTITY) as store:
        start = time.perf_counter()
        results = run_jobs(jobs, run_job, backend=backend, workers=workers, address=address,
                           store=store, progress=progress,
                           on_result=lambda job, r: write_job_files(
                               store.root / job.key, job_file_config(job.config), r),
                           desc=f"{kind} {Path(world).stem}")
        wall = time.perf_counter() - start
        summary = summarize_experiment(kind, world, results, configs, wall,
                                       workers if backend == "local" else None, command)
        with deferred_interrupts():  # Ctrl-C now waits for whole files
            write_json_atomic(out / "summary.json", summary)
            (out / "results.md").write_text(results_markdown(summary), encoding="utf-8")
            plot_learning_curves(summary, results, out)
    return summary


#: Keys of experiment.json that a resumed experiment must share with the interrupted one.
EXPERIMENT_IDENTITY = ("kind", "world", "seeds", "first_seed", "episodes", "eval_episodes",
                       "overrides", "estimator", "configs")


def job_file_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """A job's config as its ``config.json`` shows it (without the world file's text)."""
    return {k: v for k, v in config.items()
            if k not in ("world_text", "world_source", "world_name", "out")}


def slug(name: str) -> str:
    """`name` as a file name: letters, digits and ``-_.`` kept, anything else ``-``."""
    return "".join(c if c.isalnum() or c in "-_." else "-" for c in name).strip("-")


def summarize_experiment(kind: str, world: str, results: Sequence[Mapping[str, Any]],
                         configs: Sequence[Mapping[str, Any]], wall_s: float,
                         workers: int | None, command: str = "") -> dict[str, Any]:
    """Per evaluated pairing: score mean ± 95 % CI over seeds (each seed's mean over its
    evaluation episodes is one sample) and over all episodes, capture rate, time to
    capture; Welch's t of the learned pairing against each other one."""
    by_label: dict[str, dict[int, list[dict[str, Any]]]] = {}
    train_wall: dict[str, list[float]] = {}
    for r in results:
        for label, eps in r["eval"].items():
            by_label.setdefault(label, {})[r["seed"]] = eps
        if r["train"]:
            train_wall.setdefault(r["name"], []).append(r["wall_s"])
    rows = {}
    for label, per_seed in by_label.items():
        seed_means = [float(np.mean([e["score"] for e in eps])) for eps in per_seed.values()]
        all_eps = [e for eps in per_seed.values() for e in eps]
        over_seeds = mean_ci(seed_means)
        over_eps = summarize_episodes(all_eps)
        captured = [e["time_s"] for e in all_eps if e["captured"]]
        rows[label] = {
            "seeds": len(per_seed), "episodes": len(all_eps),
            "score_mean": over_seeds.mean, "score_ci95_seeds": over_seeds.half_width,
            "score_ci95_episodes": over_eps["score_ci95"],
            "capture_rate": over_eps["capture_rate"],
            "time_to_capture_s": float(np.mean(captured)) if captured else None,
            "seed_means": seed_means, "scores": [e["score"] for e in all_eps]}
    learned = [lab for lab in rows if lab in ("learned", "learned vs learned")
               or lab.split(" ×")[0] in ABLATION_ESTIMATORS]
    tests = {}
    for lab in learned:
        others = [o for o in rows if o != lab]
        if kind == "ablation":  # against the truth-fed learners and its own directional row
            est, noise = lab.split(" ×")
            others = [o for o in (_truth_label(rows, noise), f"directional {est} ×{noise}")
                      if o in rows and o != lab]
        for other in others:
            row = rows[other]
            a, b = rows[lab], row
            tests.setdefault(lab, {})[other] = {
                "p_episodes": _welch(a["scores"], b["scores"]),
                "p_seeds": _welch(a["seed_means"], b["seed_means"]),
                "ci_apart": _ci_apart(a, b)}
    # strict JSON: a CI of one seed is null, not NaN
    return strict_json({"kind": kind, "world": world, "command": command, "wall_s": wall_s,
                        "workers": workers, "training_wall_s": dict(train_wall),
                        "rows": rows, "welch": tests,
                        "configs": [{k: v for k, v in c.items() if k != "out"}
                                    for c in configs]})


def _welch(a: Sequence[float], b: Sequence[float]) -> float | None:
    if len(a) < 2 or len(b) < 2:
        return None
    if np.std(a) == 0 and np.std(b) == 0:
        return 0.0 if np.mean(a) != np.mean(b) else 1.0
    return welch_test(a, b)


def _ci_apart(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    ha, hb = a["score_ci95_seeds"], b["score_ci95_seeds"]
    if ha is None or hb is None or math.isnan(ha) or math.isnan(hb):
        return False
    return (a["score_mean"] + ha < b["score_mean"] - hb
            or b["score_mean"] + hb < a["score_mean"] - ha)


def _truth_label(rows: Mapping[str, Any], noise: str) -> str:
    """The truth-fed learners' row for a noise level (true beliefs ignore the noise)."""
    label = f"truth ×{noise}"
    return label if label in rows else "truth ×1"


def _ablation_markdown(summary: Mapping[str, Any]) -> list[str]:
    """Estimator × noise table: learned and directional scores, learned vs truth."""
    rows = summary["rows"]
    lines = ["", "| estimator | " + " | ".join(
        f"learned ×{n:g} | directional ×{n:g} | learned vs truth ×{n:g}"
        for n in ABLATION_NOISE) + " |", "|---" * (1 + 3 * len(ABLATION_NOISE)) + "|"]
    for est in ABLATION_ESTIMATORS:
        cells = [f"`{est}`"]
        for n in ABLATION_NOISE:
            learned = rows.get(f"{est} ×{n:g}")
            base = rows.get(f"directional {est} ×{n:g}")
            truth_label = _truth_label(rows, f"{n:g}")
            truth = rows.get(truth_label)
            if est == "truth":
                learned, base = rows.get("truth ×1"), rows.get("directional truth ×1")
            cells.append("–" if learned is None else
                         format_mean_ci(learned["score_mean"], learned["score_ci95_seeds"]))
            cells.append("–" if base is None else
                         format_mean_ci(base["score_mean"], base["score_ci95_seeds"]))
            if learned is None or truth is None or truth["score_mean"] == 0:
                cells.append("–")
            else:
                rel = (learned["score_mean"] - truth["score_mean"]) / abs(truth["score_mean"])
                p = summary["welch"].get(f"{est} ×{n:g}", {}).get(truth_label, {})
                cells.append(f"{100 * rel:+.0f} %" + (f" (p = {_fmtp(p['p_episodes'])})"
                                                       if p else ""))
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "“learned vs truth”: (score − truth-fed learners' score) / |truth-fed "
              "score| at the same noise; positive = worse for the pursuers; p: Welch over "
              "episodes."]
    return lines


def results_markdown(summary: Mapping[str, Any]) -> str:
    """The results table (and the Welch tests) as Markdown."""
    rows = summary["rows"]
    lines = [f"### {summary['kind']} on `{Path(summary['world']).stem}`", ""]
    if summary.get("command"):
        lines += ["```", summary["command"], "```", ""]
    any_row = next(iter(rows.values()))
    lines += [f"Score: mean ± 95 % CI over {any_row['seeds']} seeds (each seed's mean over "
              f"its evaluation episodes is one sample); in brackets the 95 % CI over all "
              f"{any_row['episodes']} episodes. Evaluation with ε = 0 on held-out seeds. "
              "Scores are the evader's: lower is better for the pursuers.", "",
              "| controller | score | (CI over episodes) | capture rate | time to capture (s) |",
              "|---|---|---|---|---|"]
    for label, r in sorted(rows.items(), key=lambda kv: kv[1]["score_mean"]):
        ttc = "–" if r["time_to_capture_s"] is None else f"{r['time_to_capture_s']:.1f}"
        ci_eps = _fmt(r["score_ci95_episodes"])
        lines.append(f"| {label} | {format_mean_ci(r['score_mean'], r['score_ci95_seeds'])} | "
                     f"{'–' if ci_eps is None else '± ' + ci_eps} | {r['capture_rate']:.2f} | "
                     f"{ttc} |")
    if summary["kind"] == "ablation":
        lines += _ablation_markdown(summary)
    for lab, tests in summary["welch"].items():
        lines += ["", f"Welch's t-test, **{lab}** against each (p over episodes / over seed "
                  "means; CIs apart = the 95 % CIs over seeds do not overlap):", "",
                  "| against | p (episodes) | p (seeds) | CIs apart |", "|---|---|---|---|"]
        for other, t in tests.items():
            lines.append(f"| {other} | {_fmtp(t['p_episodes'])} | {_fmtp(t['p_seeds'])} | "
                         f"{'yes' if t['ci_apart'] else 'no'} |")
    if summary.get("training_wall_s"):
        lines += ["", "Training wall time per job (s): " + ", ".join(
            f"{k}: {np.mean(v):.0f} (max {max(v):.0f})"
            for k, v in summary["training_wall_s"].items())]
    where = ("on Ray" if summary["workers"] is None else
             f"with {summary['workers']} worker(s)")
    lines += ["", f"Whole experiment: {summary['wall_s']:.0f} s {where}."]
    return "\n".join(lines) + "\n"


def _fmt(x: float | None) -> str | None:
    """`x` to one decimal; None when there is no value (a CI of one sample)."""
    return None if x is None or not math.isfinite(x) else f"{x:.1f}"




def _fmtp(p: float | None) -> str:
    return "–" if p is None else (f"{p:.2g}" if p >= 1e-4 else "<1e-4")


def _curve(values: Sequence[Sequence[float]], block: int) -> tuple[np.ndarray, np.ndarray,
                                                                    np.ndarray]:
    """Block means per seed, then the mean and 95 % CI half-width over seeds."""
    n = min(len(v) for v in values)
    blocks = n // block
    per_seed = np.array([np.asarray(v[:blocks * block], float).reshape(blocks, block).mean(1)
                         for v in values])
    x = (np.arange(blocks) + 1) * block
    mean = per_seed.mean(0)
    half = np.array([mean_ci(per_seed[:, j]).half_width for j in range(blocks)])
    return x, mean, np.nan_to_num(half)


def plot_learning_curves(summary: Mapping[str, Any], results: Sequence[Mapping[str, Any]],
                         out: Path) -> list[Path]:
    """Learning curves (training-episode score, block means; mean and 95 % CI band over
    seeds), with the evaluation means of the baselines as horizontal lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written: list[Path] = []
    trained = {}
    for r in results:
        if r["train"]:
            trained.setdefault(r["name"], []).append(r)
    rows = summary["rows"]
    for name, runs in trained.items():
        scores = [[row["score"] for row in r["train"]] for r in runs]
        n = min(len(s) for s in scores)
        block = max(1, n // 40)
        x, mean, half = _curve(scores, block)
        fig, ax = plt.subplots(figsize=(7, 4))
        ax.plot(x, mean, label=f"{name} (training, ε-greedy)", color="C0")
        ax.fill_between(x, mean - half, mean + half, alpha=0.25, color="C0",
                        label="95 % CI over seeds")
        if summary["kind"] in ("phase1", "phase2"):
            baselines = sorted(((lab, r) for lab, r in rows.items() if lab != "learned"),
                               key=lambda kv: kv[1]["score_mean"])
            picks = [kv for kv in baselines if kv[0] in ("directional", "greedy")]
            best_fixed = [kv for kv in baselines if kv[0].startswith("behavior:")
                          and kv[0] != "behavior:uniform"]
            if best_fixed:
                best = (min if summary["kind"] == "phase2" else max)(
                    best_fixed, key=lambda kv: kv[1]["score_mean"])
                picks.append(best)
            for k, (lab, r) in enumerate(picks):
                ax.axhline(r["score_mean"], ls="--", color=f"C{k + 1}",
                           label=f"{lab} (evaluation)")
            if "learned" in rows:
                ax.axhline(rows["learned"]["score_mean"], ls=":", color="C0",
                           label="learned (evaluation, ε = 0)")
        ax.set_xlabel("training episode")
        ax.set_ylabel("score (evader's)")
        ax.set_title(f"{summary['kind']} on {Path(summary['world']).stem}: {name}, "
                     f"{len(runs)} seeds, block mean of {block}")
        ax.legend(fontsize=7, loc="best")
        fig.tight_layout()
        path = out / f"learning_curve_{slug(name)}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)
        probe_runs = [r for r in runs if r["probes"]]
        if probe_runs:
            fig, ax = plt.subplots(figsize=(7, 4))
            for k, role in enumerate(("pursuer", "evader")):
                series = [[p["score"] for p in r["probes"] if p["role"] == role]
                          for r in probe_runs]
                if not series or not series[0]:
                    continue
                xs = [p["episode"] for p in probe_runs[0]["probes"] if p["role"] == role]
                _, m, h = _curve(series, 1)
                opp = "vs greedy evader" if role == "pursuer" else "vs directional pursuers"
                ax.plot(xs[:len(m)], m, marker="o", color=f"C{k}",
                        label=f"co-learning {role}s {opp}")
                ax.fill_between(xs[:len(m)], m - h, m + h, alpha=0.2, color=f"C{k}")
            ax.set_xlabel("training episode")
            ax.set_ylabel("evaluation score (evader's), ε = 0")
            ax.set_title(f"phase3 probes: each side against a fixed opponent, "
                         f"{len(probe_runs)} seeds")
            ax.legend(fontsize=7)
            fig.tight_layout()
            path = out / f"probes_{slug(name)}.png"
            fig.savefig(path, dpi=120)
            plt.close(fig)
            written.append(path)
    if summary["kind"] == "ablation" and trained:
        written.append(_plot_ablation(summary, trained, out, plt))
    return written


def _plot_ablation(summary: Mapping[str, Any], trained: Mapping[str, Sequence[Mapping]],
                   out: Path, plt: Any) -> Path:
    """All the ablation's learners in one figure: a panel per noise level, a line per
    estimator (mean over seeds of block means; the per-row PNGs carry the CI bands)."""
    noises = sorted({name.rsplit("×", 1)[1] for name in trained}, key=float)
    fig, axes = plt.subplots(1, len(noises), figsize=(6 * len(noises), 4), sharey=True,
                             squeeze=False)
    for ax, noise in zip(axes[0], noises, strict=True):
        for k, estimator in enumerate(ABLATION_ESTIMATORS):
            runs = trained.get(f"{estimator} ×{noise}") or trained.get(f"{estimator} ×1")
            if not runs:
                continue
            scores = [[row["score"] for row in r["train"]] for r in runs]
            block = max(1, min(len(v) for v in scores) // 20)
            x, mean, _ = _curve(scores, block)
            ax.plot(x, mean, color=f"C{k}", label=estimator if estimator != "truth" or
                    noise == "1" else "truth (×1)")
        ax.set_title(f"sensor noise ×{noise}")
        ax.set_xlabel("training episode")
        ax.legend(fontsize=8)
    axes[0][0].set_ylabel("training score (evader's), mean over seeds")
    fig.suptitle(f"ablation on {Path(summary['world']).stem}: learned pursuers by estimator")
    fig.tight_layout()
    path = out / "learning_curves_ablation.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


__all__ = [
    "EVAL_SEED_OFFSET",
    "EXPERIMENTS",
    "RECORDED_EPISODES",
    "SEED_STRIDE",
    "ExperimentError",
    "TrainedRun",
    "build_world",
    "check_train_dir",
    "default_record_every",
    "evaluate_run",
    "experiment_configs",
    "is_recorded",
    "job_config",
    "job_file_config",
    "load_run",
    "portable_config",
    "run_experiment",
    "run_job",
    "run_name",
    "slug",
    "summarize_experiment",
    "train_config",
    "train_run",
    "write_job_files",
]
