"""Experiment configs: the seeds' layout, the controller specs of a config, and the world
a config builds (with its overrides and estimator).

Controller specs in a config (per role): a registered controller name (``directional``,
``greedy``, ``omniscient``, ...), ``learning`` (a `LearnerTeam` trained in the job),
``behavior:<name>`` (always that behavior) or ``behavior:uniform`` (a uniformly random
behavior every k steps).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from robopursuit.world import (
    Role,
    World,
    load_world,
    params_from_json,
    parse_world,
    read_world_text,
)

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
    `portable_config`), else from ``config["world"]`` (a bundled name, a path or a
    generated maze's name).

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
    text, source, name = read_world_text(config["world"])
    return {**config, "world_text": text, "world_source": source, "world_name": name}


def learning_roles(config: Mapping[str, Any]) -> tuple[Role, ...]:
    """Roles the config trains."""
    return tuple(r for r in ROLES if config[_spec_key(r)] == "learning")


def _spec_key(role: Role) -> str:
    return "pursuers" if role == "pursuer" else "evader"


def _indices(world: World, role: Role) -> tuple[int, ...]:
    return world.pursuer_indices if role == "pursuer" else (world.evader_index,)
