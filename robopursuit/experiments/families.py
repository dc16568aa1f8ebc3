"""An experiment over a family of worlds (``experiment KIND --worlds generated:20x11:1-10
--held-out generated:20x11:101-105``): every controller pairing trained and evaluated on
each training world for every seed, the trained learners also evaluated on each held-out
world; reported with 95 % CIs over seeds and over worlds.

Jobs are the single-world experiment's (`experiment_configs` × seeds) for each training
world; a job of a pairing that learns also plays its frozen learners on every held-out
world (the same episode seeds, so the rows stay paired). Fixed pairings play a held-out
world the same whichever world the job is for, so only the first training world's jobs
play them there.

Summary per pairing, separately on the training worlds ("seen") and on the held-out ones:
each (world, seed) cell is the mean score of its evaluation episodes (a learner's cell on
a held-out world averages the jobs of every training world); ``over seeds`` is the mean
± 95 % CI of the per-seed means over worlds, ``over worlds`` that of the per-world means
over seeds.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from robopursuit.experiments.configs import ExperimentError, portable_config
from robopursuit.experiments.job import job_file_config, run_job, slug, write_job_files
from robopursuit.files import write_json_atomic
from robopursuit.jobs import Job, deferred_interrupts, results_folder, run_jobs
from robopursuit.stats import format_mean_ci, mean_ci, strict_json


def family_worlds(items: Sequence[str]) -> list[str]:
    """World names from ``--worlds`` items: a bundled name, a path, a generated maze, or a
    family of mazes ``generated:WxH:SEEDS[:key=value...]`` whose SEEDS is a range ``A-B``
    or a comma list (`robopursuit.mazes.parse_maze_family`); duplicates dropped.

    Raises:
        ExperimentError: a malformed family, naming it.
    """
    from robopursuit import mazes

    out: list[str] = []
    for item in items:
        if mazes.is_maze_name(item):
            try:
                out.extend(s.name for s in mazes.parse_maze_family(item))
            except mazes.MazeError as exc:
                raise ExperimentError(f"--worlds {item}: {exc}") from None
        else:
            out.append(item)
    return list(dict.fromkeys(out))


def run_family_experiment(kind: str, worlds: Sequence[str], held_out: Sequence[str],
                          seeds: int, episodes: int, out_dir: str | Path, workers: int = 2,
                          eval_episodes: int = 20, first_seed: int = 0,
                          overrides: Mapping[str, Mapping[str, Any]] | None = None,
                          estimator: str | None = None, progress: bool = True,
                          command: str = "", backend: str = "local",
                          address: str | None = None, resume: bool = False,
                          force: bool = False, pursuers: str | None = None,
                          evader: str | None = None) -> dict[str, Any]:
    """Run experiment `kind` over training `worlds`, evaluating learners on `held_out`.

    Writes in `out_dir`: ``experiment.json`` (the request), ``jobs/<world>__<config>__
    <seed>/`` as each job finishes, then ``summary.json`` and ``results.md``.

    Args:
        worlds, held_out: world names (see `family_worlds`); they must have the same
            robots (generated mazes of one family do).
        Other arguments: as `run_experiment`.

    Returns:
        The summary (also in ``summary.json``).

    Raises:
        ExperimentError: no training world, or a world both trained and held out.
    """
    from robopursuit.experiments.phases import experiment_configs, opponents_for

    if not worlds:
        raise ExperimentError("--worlds: no training world")
    both = sorted(set(worlds) & set(held_out))
    if both:
        raise ExperimentError(f"--held-out: {', '.join(both)} is also a training world; "
                              "held-out worlds are ones the learners never trained on")
    configs_by_world = {}
    for k, world in enumerate(worlds):
        cfgs = experiment_configs(kind, world, episodes, eval_episodes, overrides, estimator,
                                  **opponents_for(kind, pursuers, evader))
        for cfg in cfgs:
            learns = cfg["train_episodes"] > 0
            cfg["eval_worlds"] = list(held_out) if learns or k == 0 else []
        configs_by_world[world] = cfgs
    jobs = [Job(f"{slug(world)}__{slug(cfg['name'])}__{s}", portable_config(cfg), s)
            for world, cfgs in configs_by_world.items() for cfg in cfgs
            for s in range(first_seed, first_seed + seeds)]
    jobs.sort(key=lambda j: -j.config["train_episodes"])
    request = {"kind": kind, "worlds": list(worlds), "held_out": list(held_out),
               "seeds": seeds, "first_seed": first_seed, "episodes": episodes,
               "eval_episodes": eval_episodes, "workers": workers, "backend": backend,
               "address": address, "overrides": overrides or {}, "estimator": estimator,
               "pursuers": pursuers, "evader": evader, "command": command}
    out = Path(out_dir)
    with results_folder(out, request, request_file="experiment.json", resume=resume,
                        force=force, same=FAMILY_IDENTITY) as store:
        start = time.perf_counter()
        results = run_jobs(jobs, run_job, backend=backend, workers=workers, address=address,
                           store=store, progress=progress,
                           on_result=lambda job, r: write_job_files(
                               store.root / job.key, job_file_config(job.config), r),
                           desc=f"{kind} over {len(worlds)} worlds")
        trained_on = {job.key: job.config["world"] for job in jobs}
        summary = summarize_family(kind, list(worlds), list(held_out), results,
                                   [trained_on[j.key] for j in jobs],
                                   time.perf_counter() - start, command)
        with deferred_interrupts():  # Ctrl-C now waits for whole files
            write_json_atomic(out / "summary.json", summary)
            (out / "results.md").write_text(family_markdown(summary), encoding="utf-8")
    return summary


#: Keys of experiment.json a resumed family experiment must share with the interrupted one.
FAMILY_IDENTITY = ("kind", "worlds", "held_out", "seeds", "first_seed", "episodes",
                   "eval_episodes", "overrides", "estimator", "pursuers", "evader")


def _spread(cells: Mapping[tuple[str, int], list[float]]) -> dict[str, Any]:
    """Mean ± 95 % CI over seeds and over worlds of ``{(world, seed): [scores]}``."""
    means = {key: float(np.mean(v)) for key, v in cells.items()}
    worlds = sorted({w for w, _ in means})
    seeds = sorted({s for _, s in means})
    per_seed = [float(np.mean([m for (w, s), m in means.items() if s == seed]))
                for seed in seeds]
    per_world = [float(np.mean([m for (w, s), m in means.items() if w == world]))
                 for world in worlds]
    over_seeds, over_worlds = mean_ci(per_seed), mean_ci(per_world)
    return {"worlds": len(worlds), "seeds": len(seeds), "score_mean": over_seeds.mean,
            "score_ci95_seeds": over_seeds.half_width if len(seeds) > 1 else None,
            "score_ci95_worlds": over_worlds.half_width if len(worlds) > 1 else None,
            "world_means": dict(zip(worlds, per_world, strict=True)),
            "seed_means": dict(zip(map(str, seeds), per_seed, strict=True))}


def summarize_family(kind: str, worlds: list[str], held_out: list[str],
                     results: Sequence[Mapping[str, Any]], trained_on: Sequence[str],
                     wall_s: float, command: str = "") -> dict[str, Any]:
    """Per pairing, on the training worlds and on the held-out ones: the score's mean with
    its CIs over seeds and over worlds (`_spread`) and the capture rate over episodes.

    Args:
        results: the jobs' results, in the order of `trained_on` (each job's world).
    """
    cells: dict[str, dict[str, dict[tuple[str, int], list[float]]]] = {}
    captured: dict[str, dict[str, list[int]]] = {}
    for r, world in zip(results, trained_on, strict=True):
        for label, eps in r["eval"].items():
            name, at, other = label.partition(" @ ")
            where, on = ("held_out", other) if at else ("seen", world)
            key = (on, int(r["seed"]))
            cells.setdefault(name, {}).setdefault(where, {}).setdefault(key, []).extend(
                float(e["score"]) for e in eps)
            captured.setdefault(name, {}).setdefault(where, []).extend(
                int(e["captured"]) for e in eps)
    rows = {name: {where: {**_spread(c), "capture_rate": float(np.mean(captured[name][where]))}
                   for where, c in by_where.items()}
            for name, by_where in cells.items()}
    return strict_json({"kind": kind, "worlds": worlds, "held_out": held_out,
                        "command": command, "wall_s": wall_s, "rows": rows})


def family_markdown(summary: Mapping[str, Any]) -> str:
    """The family experiment's table: per pairing, seen and held-out worlds."""
    w, h = summary["worlds"], summary["held_out"]
    lines = [f"### {summary['kind']} over {len(w)} training worlds"
             + (f" and {len(h)} held-out ones" if h else ""), "",
             f"Training worlds: {', '.join(f'`{x}`' for x in w)}."]
    if h:
        lines.append(f"Held-out worlds: {', '.join(f'`{x}`' for x in h)}.")
    if summary.get("command"):
        lines += ["", f"`{summary['command']}`"]
    lines += ["", "| pairing | worlds | score (95 % CI over seeds) | 95 % CI over worlds | "
              "capture |", "|---|---|---|---|---|"]
    for name, by_where in summary["rows"].items():
        for where in ("seen", "held_out"):
            row = by_where.get(where)
            if row is None:
                continue
            ci_w = row["score_ci95_worlds"]
            lines.append(
                f"| {name} | {'training' if where == 'seen' else 'held-out'} "
                f"({row['worlds']} × {row['seeds']} seeds) | "
                f"{format_mean_ci(row['score_mean'], row['score_ci95_seeds'])} | "
                f"{'–' if ci_w is None else f'± {ci_w:.1f}'} | {row['capture_rate']:.2f} |")
    lines += ["", "Score: the evader's (lower is better for the pursuers). Each (world, seed) "
              "cell is the mean of its evaluation episodes; the CI over seeds is of the "
              "per-seed means over worlds, the CI over worlds of the per-world means over "
              "seeds."]
    return "\n".join(lines) + "\n"


__all__ = ["family_markdown", "family_worlds", "run_family_experiment", "summarize_family"]
