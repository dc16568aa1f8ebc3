"""The `robopursuit` command line.

Every subcommand is a pair: `_add_<name>(subparsers)` declares its arguments and
`_cmd_<name>(args)` runs it. Problems with the user's input (a bad world file, an unknown
controller) print one clear message and exit with status 2; nothing prints a traceback
for them.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence

from robopursuit import __version__
from robopursuit.simulation import EpisodeResult, Simulation
from robopursuit.stats import mean_ci
from robopursuit.world import (
    ESTIMATORS,
    EVADER_CONTROLLERS,
    PURSUER_CONTROLLERS,
    SCHEMA,
    World,
    WorldError,
    bundled_worlds,
    load_world,
)

DEFAULT_WORLD = "classic"


class UsageError(Exception):
    """Bad input from the user: reported in one line, exit status 2."""


def _world_with_options(args: argparse.Namespace) -> World:
    """Load WORLD and apply the controller options shared by several commands."""
    world = load_world(args.world)
    overrides: dict[str, dict[str, object]] = {}
    if getattr(args, "pursuers", None):
        overrides["pursuers"] = {"controller": args.pursuers}
    if getattr(args, "evader", None):
        overrides["evader"] = {"controller": args.evader}
    if getattr(args, "estimator", None):
        overrides["estimation"] = {"method": args.estimator}
    return world.with_overrides(**overrides) if overrides else world


def _add_world_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("world", nargs="?", default=DEFAULT_WORLD,
                   help=f"bundled world name or path to a TOML file (default: {DEFAULT_WORLD}); "
                        "`robopursuit worlds` lists the bundled ones")


# -- run ---------------------------------------------------------------------------------


def _add_run(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="play episodes with the world's robots and print scores",
                       description="Play episodes and print one line each, then a summary.")
    _add_world_argument(p)
    p.add_argument("--episodes", type=_positive_int, default=10, help="episodes (default 10)")
    p.add_argument("--seed", type=_natural_int, default=None,
                   help="seed of the first episode (default: the world's); episode k uses seed+k")
    p.add_argument("--pursuers", choices=PURSUER_CONTROLLERS, help="controller for every pursuer")
    p.add_argument("--evader", choices=EVADER_CONTROLLERS, help="controller for the evader")
    p.add_argument("--estimator", choices=ESTIMATORS, help="state estimator of every robot")
    p.add_argument("--json", action="store_true",
                   help="one JSON object per episode, then a summary object; nothing else")


def _episode_dict(r: EpisodeResult) -> dict[str, object]:
    return {"type": "episode", "seed": r.seed, "outcome": r.outcome, "score": r.score,
            "steps": r.steps, "time_s": round(r.time_s, 6), "pellets_eaten": r.pellets_eaten,
            "pellets_total": r.pellets_total}


def summarize(results: Sequence[EpisodeResult]) -> dict[str, object]:
    """Mean score with its 95 % CI, capture rate and mean time to capture."""
    score = mean_ci([r.score for r in results])
    captures = [r.time_s for r in results if r.captured]
    return {"type": "summary", "episodes": len(results), "score_mean": score.mean,
            "score_ci95": score.half_width, "capture_rate": len(captures) / len(results),
            "clear_rate": sum(r.outcome == "cleared" for r in results) / len(results),
            "time_to_capture_s": (sum(captures) / len(captures)) if captures else None}


def _cmd_run(args: argparse.Namespace) -> int:
    world = _world_with_options(args)
    base = world.seed if args.seed is None else args.seed
    sim = Simulation(world, seed=base)
    results = []
    for k in range(args.episodes):
        r = sim.run_episode(seed=base + k)
        results.append(r)
        if args.json:
            print(json.dumps(_episode_dict(r)), flush=True)
        else:
            print(f"episode {k + 1:3d}  seed {r.seed:<6d} {r.outcome:<9s} score {r.score:8.1f}  "
                  f"steps {r.steps:5d}  pellets {r.pellets_eaten}/{r.pellets_total}", flush=True)
    s = summarize(results)
    if args.json:
        print(json.dumps(s))
    else:
        ttc = s["time_to_capture_s"]
        print(f"{world.name}: {len(results)} episodes, score {s['score_mean']:.1f} ± "
              f"{s['score_ci95']:.1f} (95% CI), capture rate {s['capture_rate']:.2f}, "
              f"mean time to capture " + (f"{ttc:.1f} s" if ttc is not None else "n/a"))
    return 0


# -- worlds ------------------------------------------------------------------------------


def _add_worlds(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("worlds", help="list the bundled worlds",
                       description="List the bundled worlds, or document every world-file key.")
    p.add_argument("--schema", action="store_true",
                   help="print every world-file table and key with its default, as Markdown")


def _cmd_worlds(args: argparse.Namespace) -> int:
    if args.schema:
        print(schema_markdown())
        return 0
    for name, path in bundled_worlds().items():
        try:
            description = load_world(path).description
        except WorldError as exc:  # a broken bundled world should not hide the others
            description = f"(invalid: {exc})"
        print(f"{name:<12s} {description}")
    return 0


def schema_markdown() -> str:
    """The world-file reference: every table and key, its default and meaning."""
    lines = ["| table | key | default | allowed | meaning |", "|---|---|---|---|---|"]
    for table, params in SCHEMA.items():
        for key, p in params.items():
            default = json.dumps(p.default) if p.default is not None else "(from the map)"
            if isinstance(p.default, float) and p.default == float("inf"):
                default = "inf"
            lines.append(f"| `[{table}]` | `{key}` | `{default}` | {p.expectation()} | {p.doc} |")
    return "\n".join(lines)


# -- calibrate / estimate (logic in robopursuit.estimation.calibration / .evaluation) -----


def _add_calibrate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="fit the estimators' process noise from true tracks",
                       description="Play baseline episodes and fit each estimator's process "
                       "noise σ by maximum likelihood on the true tracks; print the fitted "
                       "values and the [estimation] lines to paste into the world file.")
    _add_world_argument(p)
    p.add_argument("--episodes", type=_positive_int, default=20, help="episodes (default 20)")
    p.add_argument("--seed", type=_natural_int, default=None,
                   help="seed of the first episode (default: the world's)")
    p.add_argument("--json", action="store_true", help="one JSON object, nothing else")


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from robopursuit.estimation.calibration import calibrate_report

    print(calibrate_report(load_world(args.world), args.episodes, args.seed, args.json))
    return 0


def _add_estimate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("estimate", help="score estimators against the truth (RMSE, NEES, NIS)",
                       description="Play baseline episodes once and replay every chosen "
                       "estimator on the same measurements; report position RMSE, mean "
                       "NEES and NIS with their 95 %% chi-square bounds.")
    _add_world_argument(p)
    p.add_argument("--estimator", action="append", choices=[*SCORED_ESTIMATORS, "all"],
                   help="estimator to score; repeat for several, or 'all' (default: all)")
    p.add_argument("--episodes", type=_positive_int, default=10, help="episodes (default 10)")
    p.add_argument("--seed", type=_natural_int, default=None,
                   help="seed of the first episode (default: the world's)")
    p.add_argument("--json", action="store_true", help="one JSON object per estimator")


def _cmd_estimate(args: argparse.Namespace) -> int:
    from robopursuit.estimation.evaluation import estimate_report

    chosen = args.estimator or ["all"]
    names = list(SCORED_ESTIMATORS) if "all" in chosen else list(dict.fromkeys(chosen))
    print(estimate_report(load_world(args.world), names, args.episodes, args.seed, args.json))
    return 0


#: Estimators `estimate` can score (``truth`` has no error to score).
SCORED_ESTIMATORS = tuple(e for e in ESTIMATORS if e != "truth")


# -- plumbing ----------------------------------------------------------------------------


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text}")
    return value


def _natural_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text}")
    return value


COMMANDS: dict[str, tuple[Callable[[argparse._SubParsersAction], None],
                          Callable[[argparse.Namespace], int]]] = {
    "run": (_add_run, _cmd_run),
    "worlds": (_add_worlds, _cmd_worlds),
    "calibrate": (_add_calibrate, _cmd_calibrate),
    "estimate": (_add_estimate, _cmd_estimate),
}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="robopursuit",
        description="Pursuit-evasion robots that estimate, and learn to choose behaviors.")
    parser.add_argument("--version", action="version", version=f"robopursuit {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add, _ in COMMANDS.values():
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `robopursuit` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        args = parser.parse_args(["run", *(argv or [])])
    try:
        return COMMANDS[args.command][1](args)
    except (WorldError, UsageError) as exc:
        print(f"robopursuit {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"robopursuit {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
