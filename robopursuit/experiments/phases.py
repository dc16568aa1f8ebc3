"""The experiments: the paper's phases 1–3 and the estimator ablation, as controller
pairings × seeds run through `robopursuit.jobs`, then their summary, table and plots.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from robopursuit.experiments.configs import (
    ABLATION_ESTIMATORS,
    ABLATION_NOISE,
    EXPERIMENTS,
    ExperimentError,
    build_world,
    job_config,
    portable_config,
)
from robopursuit.experiments.job import (
    check_saved_result,
    job_file_config,
    run_job,
    slug,
    write_job_files,
)
from robopursuit.experiments.plots import plot_learning_curves
from robopursuit.experiments.report import results_markdown, summarize_experiment
from robopursuit.files import write_json_atomic, write_text_atomic
from robopursuit.jobs import Job, deferred_interrupts, results_folder, run_jobs

if TYPE_CHECKING:
    from robopursuit.world import World


def experiment_configs(kind: str, world: str, episodes: int, eval_episodes: int,
                       overrides: Mapping[str, Mapping[str, Any]] | None = None,
                       estimator: str | None = None, pursuers: str = "directional",
                       evader: str = "greedy") -> list[dict[str, Any]]:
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

    `pursuers` are the fixed pursuers of phase 1 (what the evader learns against), `evader`
    the fixed evader of phase 2 and the ablation (a registered name or a ``module:attr``
    spec; see `opponents_for`).
    """
    # The world is built (and so checked) before the kind is, as for any job.
    w = build_world({"world": world, "overrides": overrides or {}, "estimator": estimator})
    pairings = _PAIRINGS.get(kind)
    if pairings is None:
        raise ExperimentError(f"unknown experiment {kind!r}; known: {', '.join(EXPERIMENTS)}")
    return pairings(w, world, episodes, eval_episodes, overrides, estimator, pursuers, evader)


def _phase1_configs(w: World, world: str, episodes: int, eval_episodes: int,
                    overrides: Mapping[str, Mapping[str, Any]] | None, estimator: str | None,
                    pursuers: str, evader: str) -> list[dict[str, Any]]:
    """Phase 1's pairings (`experiment_configs`): the evader learns against `pursuers`."""
    common = {"overrides": overrides, "estimator": estimator}
    cfgs = [job_config("learned", world, pursuers=pursuers, evader="learning",
                       train_episodes=episodes, eval_episodes=eval_episodes, **common)]
    for e in ("greedy", "random"):
        cfgs.append(job_config(e, world, pursuers=pursuers, evader=e,
                               eval_episodes=eval_episodes, **common))
    from robopursuit.behaviors import BehaviorParams

    for b in [*BehaviorParams.from_world(w).names("evader"), "uniform"]:
        cfgs.append(job_config(f"behavior:{b}", world, pursuers=pursuers,
                               evader=f"behavior:{b}", eval_episodes=eval_episodes,
                               **common))
    return cfgs


def _phase2_configs(w: World, world: str, episodes: int, eval_episodes: int,
                    overrides: Mapping[str, Mapping[str, Any]] | None, estimator: str | None,
                    pursuers: str, evader: str) -> list[dict[str, Any]]:
    """Phase 2's pairings (`experiment_configs`): the pursuers learn against `evader`."""
    common = {"overrides": overrides, "estimator": estimator}
    cfgs = [job_config("learned", world, pursuers="learning", evader=evader,
                       train_episodes=episodes, eval_episodes=eval_episodes, **common)]
    for p in ("random", "directional", "omniscient"):
        cfgs.append(job_config(p, world, pursuers=p, evader=evader,
                               eval_episodes=eval_episodes, **common))
    from robopursuit.behaviors import BehaviorParams

    for b in [*BehaviorParams.from_world(w).names("pursuer"), "uniform"]:
        cfgs.append(job_config(f"behavior:{b}", world, pursuers=f"behavior:{b}",
                               evader=evader, eval_episodes=eval_episodes, **common))
    return cfgs


def _phase3_configs(w: World, world: str, episodes: int, eval_episodes: int,
                    overrides: Mapping[str, Mapping[str, Any]] | None, estimator: str | None,
                    pursuers: str, evader: str) -> list[dict[str, Any]]:
    """Phase 3's pairings (`experiment_configs`): both sides learn, probed as they do."""
    common = {"overrides": overrides, "estimator": estimator}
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


def _ablation_configs(w: World, world: str, episodes: int, eval_episodes: int,
                      overrides: Mapping[str, Mapping[str, Any]] | None,
                      estimator: str | None, pursuers: str, evader: str
                      ) -> list[dict[str, Any]]:
    """The ablation's pairings (`experiment_configs`): learned and directional pursuers
    with every estimator, at each `ABLATION_NOISE` factor of the sensor's σ."""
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
                                   evader=evader, train_episodes=episodes,
                                   eval_episodes=eval_episodes, overrides=ov,
                                   estimator=est))
            cfgs.append(job_config(f"directional {est} ×{noise:g}", world,
                                   pursuers="directional", evader=evader,
                                   eval_episodes=eval_episodes, overrides=ov,
                                   estimator=est))
    return cfgs


#: `experiment_configs`' builder of each experiment kind's pairings.
_PAIRINGS = {"phase1": _phase1_configs, "phase2": _phase2_configs,
             "phase3": _phase3_configs, "ablation": _ablation_configs}


#: The fixed opponent each experiment lets the command line choose: the side that does
#: not learn (phase 3's sides both learn, and its baselines are the defaults).
OPPONENTS = {"phase1": ("pursuers",), "phase2": ("evader",), "ablation": ("evader",),
             "phase3": ()}


def opponents_for(kind: str, pursuers: str | None = None, evader: str | None = None
                  ) -> dict[str, str]:
    """The `experiment_configs` opponents of an experiment from ``--pursuers`` /
    ``--evader`` (None: the default baseline).

    Raises:
        ExperimentError: an option the experiment has no use for, saying which it takes.
    """
    given = {k: v for k, v in (("pursuers", pursuers), ("evader", evader)) if v is not None}
    allowed = OPPONENTS.get(kind, ())
    for option in given:
        if option not in allowed:
            takes = (f"it takes --{allowed[0]} (the fixed side)" if allowed else
                     "both sides learn there, against the default baselines")
            raise ExperimentError(f"--{option} does not apply to {kind}: {takes}; phase1 "
                                  "takes --pursuers, phase2 and ablation --evader")
    return given


def run_experiment(kind: str, world: str, seeds: int, episodes: int, out_dir: str | Path,
                   workers: int = 2, eval_episodes: int = 20, first_seed: int = 0,
                   overrides: Mapping[str, Mapping[str, Any]] | None = None,
                   estimator: str | None = None, progress: bool = True,
                   command: str = "", backend: str = "local", address: str | None = None,
                   resume: bool = False, force: bool = False, pursuers: str | None = None,
                   evader: str | None = None) -> dict[str, Any]:
    """Run an experiment's jobs (configs × seeds) and write the results.

    Writes in `out_dir`: ``experiment.json`` (the request, first), ``jobs/<config>__<seed>/``
    (each job's files and ``result.json``, as the job finishes), then ``summary.json``,
    ``results.md``, ``learning_curve*.png``. The results are the same on every backend.

    Args:
        backend, workers, address: where the jobs run (see `jobs.run_jobs`).
        resume: continue the interrupted experiment in `out_dir` (finished jobs are not
            run again); force: overwrite the results of an earlier one.
        pursuers, evader: the fixed opponent (see `opponents_for`; None: the baseline).

    Returns:
        The summary (also in ``summary.json``).

    Raises:
        OutputError: `out_dir` cannot be used; BackendError; JobError: a job failed.
    """
    configs = experiment_configs(kind, world, episodes, eval_episodes, overrides, estimator,
                                 **opponents_for(kind, pursuers, evader))
    jobs = [Job(f"{slug(cfg['name'])}__{s}", portable_config(cfg), s)
            for cfg in configs for s in range(first_seed, first_seed + seeds)]
    # Long (training) jobs first, so the pool does not end waiting on one of them.
    jobs.sort(key=lambda j: -j.config["train_episodes"])
    request = {"kind": kind, "world": world, "seeds": seeds, "first_seed": first_seed,
               "episodes": episodes, "eval_episodes": eval_episodes, "workers": workers,
               "backend": backend, "address": address, "overrides": overrides or {},
               "estimator": estimator, "pursuers": pursuers, "evader": evader,
               "command": command, "configs": configs}
    out = Path(out_dir)
    with results_folder(out, request, request_file="experiment.json", resume=resume,
                        force=force, same=EXPERIMENT_IDENTITY) as store:
        start = time.perf_counter()
        results = run_jobs(jobs, run_job, backend=backend, workers=workers, address=address,
                           store=store, progress=progress, check=check_saved_result,
                           on_result=lambda job, r: write_job_files(
                               store.root / job.key, job_file_config(job.config), r),
                           desc=f"{kind} {Path(world).stem}")
        wall = time.perf_counter() - start
        summary = summarize_experiment(kind, world, results, configs, wall,
                                       workers if backend == "local" else None, command)
        with deferred_interrupts():  # Ctrl-C now waits for whole files
            write_json_atomic(out / "summary.json", summary)
            write_text_atomic(out / "results.md", results_markdown(summary))
            plot_learning_curves(summary, results, out)
    return summary


#: Keys of experiment.json that a resumed experiment must share with the interrupted one.
EXPERIMENT_IDENTITY = ("kind", "world", "seeds", "first_seed", "episodes", "eval_episodes",
                       "overrides", "estimator", "configs")
