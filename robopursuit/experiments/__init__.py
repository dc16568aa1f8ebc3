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

Rooms: `configs` (seeds, controller specs, a config's world), `episodes` (the simulation of
a pairing, metrics rows, held-out evaluation), `job` (`run_job` and its files),
`run_directory` (a ``train`` run's directory: checks, resume, loading), `training`
(``train``), `evaluation` (``evaluate``), `phases` (the experiments and `run_experiment`),
`report` (summary, Welch tests, results.md), `plots` (learning curves). Everything public
is importable from ``robopursuit.experiments``, loading only the room it lives in (so
the CLI reads `EXPERIMENTS` without the simulation).
"""

from __future__ import annotations

from robopursuit.lazy import lazy_names

#: Each public name, by the room (module of this package) that holds it.
_ROOMS = {
    "ABLATION_ESTIMATORS": "configs",
    "ABLATION_NOISE": "configs",
    "EVAL_SEED_OFFSET": "configs",
    "EXPERIMENTS": "configs",
    "ExperimentError": "configs",
    "LEARNERS": "configs",
    "RECORDED_EPISODES": "configs",
    "ROLES": "configs",
    "SEED_STRIDE": "configs",
    "build_world": "configs",
    "job_config": "configs",
    "learning_roles": "configs",
    "portable_config": "configs",
    "episode_row": "episodes",
    "eval_row": "episodes",
    "eval_seed": "episodes",
    "evaluate_pairing": "episodes",
    "hyperparameters": "episodes",
    "pairing_simulation": "episodes",
    "summarize_episodes": "episodes",
    "train_seed": "episodes",
    "evaluate_run": "evaluation",
    "matchup": "evaluation",
    "check_saved_result": "job",
    "job_file_config": "job",
    "run_job": "job",
    "slug": "job",
    "write_job_files": "job",
    "EXPERIMENT_IDENTITY": "phases",
    "experiment_configs": "phases",
    "run_experiment": "phases",
    "plot_learning_curves": "plots",
    "results_markdown": "report",
    "summarize_experiment": "report",
    "RUN_CONFIG_KEYS": "run_directory",
    "RUN_FILES": "run_directory",
    "TrainedRun": "run_directory",
    "check_progress": "run_directory",
    "check_train_dir": "run_directory",
    "load_run": "run_directory",
    "metric_scores": "run_directory",
    "prepare_run_dir": "run_directory",
    "read_run_json": "run_directory",
    "remove_if_empty": "run_directory",
    "run_name": "run_directory",
    "saved_world": "run_directory",
    "truncate_csv": "run_directory",
    "default_record_every": "training",
    "is_recorded": "training",
    "play_episode": "training",
    "train_config": "training",
    "train_run": "training",
    "train_world": "training",
}


__getattr__, __dir__ = lazy_names(
    __name__, {name: f".{room}" for name, room in _ROOMS.items()})


__all__ = [
    "ABLATION_ESTIMATORS",
    "ABLATION_NOISE",
    "EVAL_SEED_OFFSET",
    "EXPERIMENTS",
    "EXPERIMENT_IDENTITY",
    "LEARNERS",
    "RECORDED_EPISODES",
    "ROLES",
    "RUN_CONFIG_KEYS",
    "RUN_FILES",
    "SEED_STRIDE",
    "ExperimentError",
    "TrainedRun",
    "build_world",
    "check_progress",
    "check_saved_result",
    "check_train_dir",
    "default_record_every",
    "episode_row",
    "eval_row",
    "eval_seed",
    "evaluate_pairing",
    "evaluate_run",
    "experiment_configs",
    "hyperparameters",
    "is_recorded",
    "job_config",
    "job_file_config",
    "learning_roles",
    "load_run",
    "matchup",
    "metric_scores",
    "pairing_simulation",
    "play_episode",
    "plot_learning_curves",
    "portable_config",
    "prepare_run_dir",
    "read_run_json",
    "remove_if_empty",
    "results_markdown",
    "run_experiment",
    "run_job",
    "run_name",
    "saved_world",
    "slug",
    "summarize_episodes",
    "summarize_experiment",
    "train_config",
    "train_run",
    "train_seed",
    "train_world",
    "truncate_csv",
    "write_job_files",
]
