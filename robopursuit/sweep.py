"""Sweeps: a grid over world parameters × seeds, run locally or as Ray tasks.

A sweep file (TOML) names a base world, the controllers, the budgets, and a grid of
world keys with the values to try::

    [sweep]
    name = "noise-vs-estimator"
    world = "classic"
    seeds = 3                 # job seeds 0, 1, 2 for every grid point
    pursuers = "directional"  # a controller spec per role, as in `experiment`
    evader = "greedy"         # ("learning" trains that role first; "module:attr": yours)
    train_episodes = 0
    eval_episodes = 10

    [grid]
    "sensor.range_sigma_m" = [0.15, 0.6]
    "estimation.method" = ["raw", "ukf"]

Every grid point × seed is one `experiments.run_job(config, seed)`: a plain, picklable
function of its arguments, run by `robopursuit.jobs` like `experiment`'s jobs, so the
local process pool and Ray run the very same jobs and give identical results for the
same seeds; each job's result is saved under ``--out/jobs/`` as it finishes (``--resume``
continues an interrupted sweep). Ray is an optional extra
(``pip install "robopursuit[ray]"``): ``--backend ray`` connects to the cluster at
``--address`` or starts a local Ray instance.
"""

from __future__ import annotations

import itertools
import time
import tomllib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robopursuit import registry
from robopursuit.experiments import (
    build_world,
    check_saved_result,
    job_config,
    job_file_config,
    portable_config,
    run_job,
    slug,
    write_job_files,
)
from robopursuit.files import write_atomic, write_text_atomic
from robopursuit.jobs import Job, deferred_interrupts, results_folder, run_jobs
from robopursuit.learning import write_json_atomic
from robopursuit.stats import format_mean_ci, mean_ci, strict_json
from robopursuit.world import SCHEMA, World, WorldError, load_world

#: The `[sweep]` table: key → (default, kind, meaning). `None` default: required.
SWEEP_KEYS: dict[str, tuple[Any, type, str]] = {
    "name": ("", str, "label of the sweep (default: the file name)"),
    "world": ("classic", str, "bundled world name or TOML path (relative to the sweep file)"),
    "seeds": (3, int, "job seeds 0 .. seeds-1 at every grid point"),
    "first_seed": (0, int, "first job seed"),
    "pursuers": ("directional", str, "pursuer controller spec (learning: trained first)"),
    "evader": ("greedy", str, "evader controller spec"),
    "train_episodes": (0, int, "training episodes per job (when a role is `learning`)"),
    "eval_episodes": (10, int, "evaluation episodes per job (>= 1)"),
}


class SweepError(ValueError):
    """A sweep file that cannot be used (CLI exit status 2)."""


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: the base job and the grid."""

    source: str
    name: str
    world: str
    seeds: tuple[int, ...]
    pursuers: str
    evader: str
    train_episodes: int
    eval_episodes: int
    grid: dict[str, tuple[Any, ...]] = field(default_factory=dict)

    def points(self) -> list[dict[str, Any]]:
        """Every combination of grid values, as ``{"table.key": value}`` (file order)."""
        keys = list(self.grid)
        return [dict(zip(keys, combo, strict=True))
                for combo in itertools.product(*(self.grid[k] for k in keys))]

    def config(self, point: Mapping[str, Any]) -> dict[str, Any]:
        """The `run_job` config of one grid point."""
        overrides: dict[str, dict[str, Any]] = {}
        for dotted, value in point.items():
            table, _, key = dotted.rpartition(".")
            overrides.setdefault(table, {})[key] = value
        return job_config(point_label(point), self.world, pursuers=self.pursuers,
                          evader=self.evader, train_episodes=self.train_episodes,
                          eval_episodes=self.eval_episodes, overrides=overrides)

    def jobs(self) -> list[tuple[dict[str, Any], int]]:
        """(config, seed) for every grid point and seed."""
        return [(self.config(p), s) for p in self.points() for s in self.seeds]


def point_label(point: Mapping[str, Any]) -> str:
    """A readable name for a grid point, e.g. ``sensor.range_sigma_m=0.6 estimation.method=ukf``."""
    return " ".join(f"{k}={v}" for k, v in point.items()) or "base"


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file; every grid point's world is built once to check it.

    Raises:
        SweepError: naming the file and the key that is wrong.
    """
    path = Path(path)
    data = _read_sweep_file(path)
    values = _sweep_values(path, data.get("sweep", {}))
    world = values["world"]
    if world.endswith(".toml") and not Path(world).is_absolute():
        world = str((path.parent / world).resolve())
    try:
        base = load_world(world)
    except WorldError as exc:
        raise SweepError(f"{path}: [sweep] world: {exc}") from None
    for key, role in (("pursuers", "pursuer"), ("evader", "evader")):
        _check_controller(path, key, values[key], role, base)
    grid = {dotted: _grid_values(path, dotted, options)
            for dotted, options in data.get("grid", {}).items()}
    sweep = Sweep(str(path), values["name"] or path.stem, world,
                  tuple(range(values["first_seed"], values["first_seed"] + values["seeds"])),
                  values["pursuers"], values["evader"], values["train_episodes"],
                  values["eval_episodes"], grid)
    _check_points(path, sweep)
    return sweep


def _read_sweep_file(path: Path) -> dict[str, Any]:
    """The TOML of a sweep file, with only the tables ``[sweep]`` and ``[grid]``.

    Raises:
        SweepError: a missing, unreadable, invalid or empty file, or another table.
    """
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SweepError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepError(f"{path}: cannot read the file ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{path}: not valid TOML: {exc}") from None
    if not data:  # nothing at all (a file emptied, the wrong file): no default sweep
        raise SweepError(f"{path}: the file is empty; a sweep file has a [sweep] table (see "
                         "sweeps/noise.toml) and a [grid] of world keys to vary")
    unknown = set(data) - {"sweep", "grid"}
    if unknown:
        raise SweepError(f"{path}: unknown table [{sorted(unknown)[0]}]; a sweep file has "
                         "[sweep] and [grid]")
    return data


def _sweep_values(path: Path, table: Mapping[str, Any]) -> dict[str, Any]:
    """Every `SWEEP_KEYS` value of the ``[sweep]`` table `table`, defaults filled in.

    Raises:
        SweepError: an unknown key, a value of the wrong kind, a name that is not a plain
            file name, or no seed or evaluation episode.
    """
    for key in table:
        if key not in SWEEP_KEYS:
            raise SweepError(f"{path}: [sweep] {key}: unknown key; known keys are "
                             + ", ".join(SWEEP_KEYS))
    values: dict[str, Any] = {}
    for key, (default, kind, _) in SWEEP_KEYS.items():
        v = table.get(key, default)
        if not isinstance(v, kind) or isinstance(v, bool) or (kind is int and v < 0):
            raise SweepError(f"{path}: [sweep] {key}: expected "
                             f"{'a whole number >= 0' if kind is int else 'a string'}, got {v!r}")
        values[key] = v
    if any(c in values["name"] for c in "/\\\0") or values["name"] in (".", ".."):
        # The name goes into the results folder's name (runs/sweep__<name>__<time>).
        raise SweepError(f"{path}: [sweep] name: {values['name']!r} is not a plain name (no "
                         "'/' or '\\'): it names the results folder under runs/")
    for key in ("seeds", "eval_episodes"):  # no seed or no episode: nothing to summarize
        if values[key] < 1:
            raise SweepError(f"{path}: [sweep] {key}: expected a whole number >= 1, got "
                             f"{values[key]}")
    return values


def _check_controller(path: Path, key: str, spec: str, role: str, base: World) -> None:
    """Whether `spec` (``[sweep] key``) names a controller of `role`: a registered name, a
    ``behavior:NAME`` of `base`'s behaviors, or a ``module:attr`` spec that loads.

    Raises:
        SweepError: naming the key and, for an unknown name, the known ones.
    """
    from robopursuit.behaviors import BehaviorParams

    reg = registry.controllers(role)
    known = [*reg.names(), *(f"behavior:{b}" for b in
                             [*BehaviorParams.from_world(base).names(role), "uniform"])]
    if spec in known:
        return
    if not registry.is_spec(spec) or spec.startswith("behavior:"):
        raise SweepError(f"{path}: [sweep] {key}: unknown controller {spec!r}; "
                         f"known: {', '.join(known)}, or a 'module:attr' spec naming "
                         "your own")
    try:
        reg.check(spec)
    except registry.SpecError as exc:
        raise SweepError(f"{path}: [sweep] {key}: {exc}") from None


def _grid_values(path: Path, dotted: str, options: Any) -> tuple[Any, ...]:
    """The values ``[grid] dotted`` tries: a world key's non-empty list, each value once.

    Raises:
        SweepError: not a world key, not a non-empty list, or a value given twice.
    """
    table_name, _, key = dotted.rpartition(".")
    if table_name not in SCHEMA or key not in SCHEMA[table_name]:
        raise SweepError(f"{path}: [grid] {dotted!r}: not a world key; grid keys are "
                         "'table.key' of a world file (see `robopursuit worlds --schema`)")
    if not isinstance(options, list) or not options:
        raise SweepError(f"{path}: [grid] {dotted!r}: expected a non-empty list of values")
    seen: set[str] = set()
    for value in options:  # each value is a job (and a folder) of its own
        if str(value) in seen:
            raise SweepError(f"{path}: [grid] {dotted!r}: the value {value!r} is given "
                             "twice; list each value once ([sweep] seeds repeats every point)")
        seen.add(str(value))
    return tuple(options)


def _check_points(path: Path, sweep: Sweep) -> None:
    """Build every grid point's world once, and check the points' folder names differ.

    Raises:
        SweepError: naming the grid point whose world is wrong, or two points whose
            folder names would be the same.
    """
    names: dict[str, str] = {}
    for point in sweep.points():
        label = point_label(point)
        try:
            build_world(sweep.config(point))
        except WorldError as exc:
            raise SweepError(f"{path}: [grid] {label}: {exc}") from None
        other = names.setdefault(slug(label), label)
        if other != label:  # the jobs' folders are named after their grid points
            raise SweepError(f"{path}: [grid] {label!r} and {other!r} differ only in "
                             "characters a folder name cannot hold; give distinct values")


def sweep_jobs(sweep: Sweep) -> list[Job]:
    """The sweep's jobs for the runner: key ``<grid point>__<seed>``, world content in."""
    return [Job(f"{slug(config['name'])}__{seed}", portable_config(config), seed)
            for config, seed in sweep.jobs()]


#: Keys of sweep.json that a resumed sweep must share with the interrupted one.
SWEEP_IDENTITY = ("world", "seeds", "pursuers", "evader", "train_episodes", "eval_episodes",
                  "grid")


def run_sweep(sweep: Sweep, backend: str = "local", address: str | None = None,
              workers: int = 2, out_dir: str | Path | None = None, progress: bool = True,
              resume: bool = False, force: bool = False) -> dict[str, Any]:
    """Run every job of the sweep and summarize the grid.

    With `out_dir`, the folder is prepared before any work (`jobs.results_folder`: a
    fresh run needs a new or empty folder, or `force`; `resume` continues an interrupted
    sweep), each job's result is saved in ``jobs/`` as it finishes, and the summary goes
    to ``summary.json``, ``results.md`` and the plot ``sweep.png``.

    Returns:
        The summary.

    Raises:
        OutputError, BackendError, JobError: see `jobs.run_jobs`.
    """
    jobs = sweep_jobs(sweep)
    desc = f"sweep {sweep.name}"
    if out_dir is None:
        start = time.perf_counter()
        results = run_jobs(jobs, run_job, backend=backend, workers=workers, address=address,
                           progress=progress, desc=desc)
        return _summary(sweep, results, backend, time.perf_counter() - start)
    out = Path(out_dir)
    request = {**sweep_request(sweep), "backend": backend, "address": address,
               "workers": workers}
    with results_folder(out, request, request_file="sweep.json", resume=resume, force=force,
                        same=SWEEP_IDENTITY) as store:
        start = time.perf_counter()
        results = run_jobs(jobs, run_job, backend=backend, workers=workers, address=address,
                           store=store, progress=progress, desc=desc,
                           check=check_saved_result, on_result=lambda job, r: write_job_files(
                               store.root / job.key, job_file_config(job.config), r))
        summary = _summary(sweep, results, backend, time.perf_counter() - start)
        with deferred_interrupts():  # Ctrl-C now waits for whole files
            write_json_atomic(out / "summary.json", summary)
            write_text_atomic(out / "results.md", sweep_markdown(summary))
            plot_sweep(summary, out / "sweep.png")
    return summary


def _summary(sweep: Sweep, results: Sequence[Mapping[str, Any]], backend: str, wall_s: float
             ) -> dict[str, Any]:
    summary = summarize_sweep(sweep, results)
    summary.update(backend=backend, wall_s=wall_s, jobs=len(results))
    return strict_json(summary)  # a CI of one episode is null, not NaN


def _episodes(result: Mapping[str, Any]) -> Iterator[Mapping[str, Any]]:
    for episodes in result["eval"].values():
        yield from episodes


def summarize_sweep(sweep: Sweep, results: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """One row per grid point: score mean ± 95 % CI over all its evaluation episodes (all
    seeds pooled), capture rate and mean time to capture; plus per-seed means."""
    rows = []
    for point in sweep.points():
        label = point_label(point)
        mine = sorted((r for r in results if r["name"] == label), key=lambda r: r["seed"])
        episodes = [e for r in mine for e in _episodes(r)]
        scores = [e["score"] for e in episodes]
        captured = [e["time_s"] for e in episodes if e["outcome"] == "captured"]
        ci = mean_ci(scores)
        rows.append({"point": point, "label": label, "episodes": len(episodes),
                     "score_mean": ci.mean, "score_ci95": ci.half_width,
                     "capture_rate": len(captured) / len(episodes) if episodes else None,
                     "time_to_capture_s": sum(captured) / len(captured) if captured else None,
                     "seed_means": [mean_ci([e["score"] for e in _episodes(r)]).mean
                                    for r in mine]})
    return {**sweep_request(sweep), "rows": rows}


def sweep_request(sweep: Sweep) -> dict[str, Any]:
    """What the sweep runs: its file, world, seeds, controllers, budgets and grid."""
    return {"name": sweep.name, "source": sweep.source, "world": sweep.world,
            "seeds": list(sweep.seeds), "pursuers": sweep.pursuers, "evader": sweep.evader,
            "train_episodes": sweep.train_episodes, "eval_episodes": sweep.eval_episodes,
            "grid": {k: list(v) for k, v in sweep.grid.items()}}


def sweep_markdown(summary: Mapping[str, Any]) -> str:
    """The sweep's results table."""
    keys = list(summary["grid"])
    head = [*keys, "score (mean ± 95 % CI)", "capture rate", "time to capture (s)"]
    lines = [f"Sweep `{summary['name']}` on `{summary['world']}`: pursuers "
             f"`{summary['pursuers']}`, evader `{summary['evader']}`, seeds "
             f"{summary['seeds']}, {summary['eval_episodes']} evaluation episodes per seed "
             "(CI over all episodes of a grid point).", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in summary["rows"]:
        ttc = row["time_to_capture_s"]
        cells = [str(row["point"][k]) for k in keys] + [
            format_mean_ci(row["score_mean"], row["score_ci95"]),
            f"{row['capture_rate']:.2f}", f"{ttc:.1f}" if ttc is not None else "–"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_sweep(summary: Mapping[str, Any], path: Path) -> None:
    """Score against the first grid key, one line per combination of the others."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = list(summary["grid"])
    fig, ax = plt.subplots(figsize=(6, 4))
    if not keys:
        row = summary["rows"][0]
        ax.bar(["base"], [row["score_mean"]], yerr=[row["score_ci95"] or 0.0])
    else:
        x_key, others = keys[0], keys[1:]
        groups: dict[str, list[Mapping[str, Any]]] = {}
        for row in summary["rows"]:
            groups.setdefault(" ".join(f"{k}={row['point'][k]}" for k in others), []).append(row)
        xs_all = [str(v) for v in summary["grid"][x_key]]
        for label, rows in groups.items():
            ys = [r["score_mean"] for r in rows]
            err = [r["score_ci95"] or 0.0 for r in rows]  # None: one episode, no CI
            ax.errorbar(range(len(rows)), ys, yerr=err, marker="o", capsize=3,
                        label=label or None)
        ax.set_xticks(range(len(xs_all)), xs_all)
        ax.set_xlabel(x_key)
        if others:
            ax.legend(fontsize=8)
    ax.set_ylabel("evaluation score (mean ± 95 % CI)")
    ax.set_title(f"sweep {summary['name']} on {Path(str(summary['world'])).stem}")
    fig.tight_layout()
    write_atomic(path, lambda tmp: fig.savefig(tmp, dpi=110))
    plt.close(fig)
