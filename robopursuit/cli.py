"""The `robopursuit` command line.

Every subcommand is a pair: `_add_<name>(subparsers)` declares its arguments and
`_cmd_<name>(args)` runs it. Problems with the user's input (a bad world file, an unknown
controller) print one clear message and exit with status 2; nothing prints a traceback
for them.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING

from robopursuit import interrupts
from robopursuit.jobs import JobError, deferred_interrupts
from robopursuit.registry import (  # the standard library only: cheap to import
    Registry,
    SpecError,
    estimators,
    evader_controllers,
    pursuer_controllers,
)
from robopursuit.stats import mean_ci, strict_json
from robopursuit.version import __version__
from robopursuit.world import (
    NON_FINITE,
    SCHEMA,
    World,
    WorldError,
    WorldWarning,
    bundled_worlds,
    load_world,
)

if TYPE_CHECKING:  # the commands import what they use (`robopursuit worlds` stays quick)
    from robopursuit.recording import Recorder
    from robopursuit.simulation import EpisodeResult, Simulation

DEFAULT_WORLD = "classic"


class UsageError(Exception):
    """Bad input from the user: reported in one line, exit status 2."""


class IncompleteOutput(Exception):
    """An output that could not be written to its end (a full disk): reported in one
    line naming it, exit status 1; never a success."""


#: What the command line asks of Rerun's own log: its file sink's error lines left out,
#: since a recording that could not be written is reported in one line of ours
#: (`IncompleteOutput`); other warnings stay. A RUST_LOG of the user's wins.
RERUN_LOG = "warn,re_log_encoding=off,re_sdk::recording_stream=off"


def _world_with_options(args: argparse.Namespace, controllers: bool = True) -> World:
    """Load WORLD and apply ``--set`` and (with `controllers`) the controller and
    estimator options shared by several commands, each labelled with its flag in errors."""
    from robopursuit.scenario import is_scenario_path

    if is_scenario_path(args.world):
        raise UsageError(f"{args.world} is a scenario script: scenario scripts run with "
                         "`robopursuit run SCRIPT.py`; this command takes a world")
    return _apply_options(load_world(args.world), args, controllers)


def _apply_options(world: World, args: argparse.Namespace, controllers: bool = True
                   ) -> World:
    """`world` with ``--set`` and (with `controllers`) the code-naming options applied."""
    overrides = _parse_overrides(getattr(args, "overrides", None) or [])
    if overrides:
        world = world.with_overrides(source=SET_SOURCE, **overrides)
    if controllers:
        for flag, value, reg in _code_options(args):
            world = world.with_overrides(source=flag, **{reg.table: {reg.key: value}})
    return world


#: How errors name a value given with ``--set``.
SET_SOURCE = "--set"

#: The options that name code, by the argparse attribute: (flag, registry).
CODE_OPTIONS: dict[str, tuple[str, Registry]] = {
    "pursuers": ("--pursuers", pursuer_controllers),
    "evader": ("--evader", evader_controllers),
    "estimator": ("--estimator", estimators),
}


def _code_options(args: argparse.Namespace) -> list[tuple[str, str, Registry]]:
    """(flag, value, registry) of every code-naming option given."""
    return [(flag, value, reg) for dest, (flag, reg) in CODE_OPTIONS.items()
            if isinstance(value := getattr(args, dest, None), str)]


def check_code_options(args: argparse.Namespace) -> None:
    """Refuse, before any work, a ``--pursuers`` / ``--evader`` / ``--estimator`` that is
    neither a registered name nor a ``module:attr`` spec that imports.

    Raises:
        UsageError: naming the flag and the spec.
    """
    for flag, value, reg in _code_options(args):
        try:
            reg.check(value)
        except SpecError as exc:
            raise UsageError(f"{flag}: {exc}") from None


def _code_help(what: str, reg: Registry) -> str:
    families = "".join(f", {f.prefix}:NAME" for f in reg.families())
    return (f"{what}: {', '.join(reg.names())}{families}, or a module:attr spec naming your "
            "own (see docs/python.md, Your own code)")


def _add_world_argument(p: argparse.ArgumentParser, scripts: bool = False) -> None:
    script = (", or a scenario script SCRIPT.py (a Python file setting `world` and "
              "`controllers`; see docs/python.md, Scenario scripts)") if scripts else ""
    p.add_argument("world", nargs="?", default=DEFAULT_WORLD,
                   help=f"bundled world name, path to a TOML file or generated maze "
                        f"generated:WxH:SEED[:key=value...] (default: {DEFAULT_WORLD}; "
                        f"`robopursuit worlds` lists the bundled ones){script}")


# -- run ---------------------------------------------------------------------------------


def _add_run(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="play episodes with the world's robots and print scores",
                       description="Play episodes and print one line each, then a summary.")
    _add_world_argument(p, scripts=True)
    p.add_argument("--episodes", type=_positive_int, default=10, help="episodes (default 10)")
    p.add_argument("--seed", type=_natural_int, default=None,
                   help="seed of the first episode (default: the world's); episode k uses seed+k")
    _add_controller_options(p, "controller of every pursuer", "controller of the evader")
    _add_estimator_option(p)
    _add_set(p)
    p.add_argument("--json", action="store_true",
                   help="one JSON object per episode, then a summary object; nothing else")
    add_recording_arguments(p)
    _add_force(p, "an existing --record file")


def _episode_dict(r: EpisodeResult) -> dict[str, object]:
    return {"type": "episode", "seed": r.seed, "outcome": r.outcome, "score": r.score,
            "steps": r.steps, "time_s": round(r.time_s, 6), "pellets_eaten": r.pellets_eaten,
            "pellets_total": r.pellets_total}


def summarize(results: Sequence[EpisodeResult]) -> dict[str, object]:
    """Mean score with its 95 % CI, capture rate and mean time to capture."""
    score = mean_ci([r.score for r in results])
    captures = [r.time_s for r in results if r.captured]
    return {"type": "summary", "episodes": len(results), "score_mean": score.mean,
            # null, not NaN, when there is no interval: NaN is not JSON.
            "score_ci95": score.half_width if score.n > 1 else None,
            "capture_rate": len(captures) / len(results),
            "clear_rate": sum(r.outcome == "cleared" for r in results) / len(results),
            "time_to_capture_s": (sum(captures) / len(captures)) if captures else None}


def _cmd_run(args: argparse.Namespace) -> int:
    from robopursuit.scenario import is_scenario_path
    from robopursuit.simulation import Simulation

    check_code_options(args)
    if is_scenario_path(args.world):
        world, sim = _scenario_simulation(args)
    else:
        world = _world_with_options(args)
        sim = Simulation(world, seed=world.seed if args.seed is None else args.seed)
    base = world.seed if args.seed is None else args.seed
    results: list[EpisodeResult] = []
    interrupted = False
    try:
        with recorder_from_args(args, world) as recorder:
            for k in range(args.episodes):
                r = play_episode(sim, base + k, recorder)
                results.append(r)
                if args.json:
                    print(json.dumps(_episode_dict(r)), flush=True)
                else:
                    print(f"episode {k + 1:3d}  seed {r.seed:<6d} {r.outcome:<9s} score "
                          f"{r.score:8.1f}  steps {r.steps:5d}  pellets "
                          f"{r.pellets_eaten}/{r.pellets_total}", flush=True)
    except KeyboardInterrupt:
        if not results:
            raise
        interrupted = True  # the summary of the episodes played, then exit 130
    s = summarize(results)
    if args.json:
        print(json.dumps(s))
    else:
        ttc = s["time_to_capture_s"]
        ci = (f" ± {s['score_ci95']:.1f} (95% CI)" if s["score_ci95"] is not None
              else " (one episode: no CI)")
        print(f"{world.name}: {len(results)} episodes, score {s['score_mean']:.1f}{ci}, "
              f"capture rate {s['capture_rate']:.2f}, "
              f"mean time to capture " + (f"{ttc:.1f} s" if ttc is not None else "n/a"))
    if interrupted:
        raise KeyboardInterrupt
    return 0


def _scenario_simulation(args: argparse.Namespace) -> tuple[World, Simulation]:
    """The world and simulation of a scenario script (`robopursuit.scenario`), with the
    command line's options: ``--set`` and ``--estimator`` change its world, ``--pursuers``
    and ``--evader`` replace its controllers of that role."""
    from robopursuit.scenario import ScenarioError, load_scenario

    replaced = tuple(role for role, dest in (("pursuer", "pursuers"), ("evader", "evader"))
                     if getattr(args, dest, None))
    try:
        scenario = load_scenario(args.world, without=replaced)
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    world = _apply_options(scenario.world, args)
    return world, scenario.with_world(world).simulation(
        seed=world.seed if args.seed is None else args.seed)


# -- recording (shared by run, train, evaluate) and view ---------------------------------


def _add_force(p: argparse.ArgumentParser, what: str) -> None:
    """``--force``: overwrite outputs that exist (without it they are refused, exit 2)."""
    p.add_argument("--force", action="store_true",
                   help=f"overwrite {what} (default: refuse, so nothing is lost)")


def add_recording_arguments(p: argparse.ArgumentParser) -> None:
    """Declare ``--record FILE.rrd`` and ``--spawn`` (use with `recorder_from_args`)."""
    p.add_argument("--record", metavar="FILE.rrd", default=None,
                   help="write a Rerun recording of every step (view it with "
                        "`robopursuit view FILE.rrd`)")
    p.add_argument("--spawn", action="store_true",
                   help="also stream to a Rerun viewer opened now (needs a display)")


@contextmanager
def recorder_from_args(args: argparse.Namespace, world: World) -> Iterator[Recorder | None]:
    """The recorder that ``--record``/``--spawn`` ask for, closed when the block ends.

    Yields None when nothing is to be recorded (rerun is then not even imported). The
    recording is closed in a ``finally``, so a run stopped with Ctrl-C or SIGTERM leaves
    a valid file of the steps done; a file that could not be written to its end is renamed
    ``NAME.incomplete.rrd`` and the command fails (`IncompleteOutput`). ``--spawn``
    without a display says so on stderr and goes on.

    Raises:
        UsageError: a ``--record`` path that cannot be written.
    """
    path, spawn = getattr(args, "record", None), bool(getattr(args, "spawn", False))
    if path is None and not spawn:
        yield None
        return
    if path is not None and os.path.exists(path) and not getattr(args, "force", False):
        raise UsageError(f"--record: {path} exists; add --force to overwrite it, or choose "
                         "another file name")
    os.environ.setdefault("RUST_LOG", RERUN_LOG)  # read when Rerun starts, just below
    from robopursuit import recording  # rerun is imported only when recording

    if spawn and not recording.has_display():
        what = (f"recording to {path} only; open it later with `robopursuit view {path}`"
                if path else "nothing is recorded (add --record FILE.rrd to keep a file)")
        print(f"robopursuit {args.command}: --spawn: no display (DISPLAY and WAYLAND_DISPLAY "
              f"are unset), so no viewer opens; {what}", file=sys.stderr)
        spawn = False
        if path is None:
            yield None
            return
    try:
        recorder = recording.Recorder.open(world, path, spawn=spawn)
    except recording.RecordingError as exc:
        raise UsageError(f"--record: {exc}") from None
    try:
        yield recorder
    finally:
        with deferred_interrupts():  # a second Ctrl-C does not cut the file short
            try:
                recorder.close()
            except recording.RecordingError as exc:  # a full disk: the file is renamed
                raise IncompleteOutput(f"--record: {exc}") from None
        if path is not None:
            print(f"robopursuit {args.command}: recorded {recorder.steps_logged} steps of "
                  f"{recorder.episodes} episode(s) to {path}", file=sys.stderr)


def play_episode(sim: Simulation, seed: int, recorder: Recorder | None) -> EpisodeResult:
    """One episode, recorded when a recorder is given (otherwise exactly `run_episode`)."""
    if recorder is None:
        return sim.run_episode(seed=seed)
    return recorder.record_episode(sim, seed)


def _add_view(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="open a Rerun recording in the viewer",
                       description="Open a recording in the native Rerun viewer; with no "
                                   "display (or --web), serve the web viewer and print its "
                                   "address. Ctrl-C stops the server.")
    p.add_argument("file", metavar="FILE.rrd", help="a recording written with --record")
    p.add_argument("--web", action="store_true",
                   help="serve the web viewer even when there is a display")
    p.add_argument("--web-port", type=_port, default=9090,
                   help="HTTP port of the web viewer (default 9090)")
    p.add_argument("--grpc-port", type=_port, default=9876,
                   help="port of the Rerun data server the page reads from (default 9876)")
    p.add_argument("--bind", default="127.0.0.1",
                   help="address to serve on (default 127.0.0.1; 0.0.0.0 for every interface)")


def _cmd_view(args: argparse.Namespace) -> int:
    from robopursuit import viewer as recording  # the viewer as a process: rerun not imported

    try:
        path = recording.check_recording(args.file)
    except recording.RecordingError as exc:
        raise UsageError(str(exc)) from None
    if recording.has_display() and not args.web:
        code = recording.open_native_viewer(path)
        if code != 0:
            print(f"robopursuit view: the native viewer stopped with status {code}; "
                  f"`robopursuit view --web {args.file}` serves the web viewer instead",
                  file=sys.stderr)
        return code
    try:
        recording.check_ports_free(args.bind, {"--web-port": args.web_port,
                                               "--grpc-port": args.grpc_port})
    except recording.RecordingError as exc:
        raise UsageError(str(exc)) from None
    if not args.web:
        print("robopursuit view: no display (DISPLAY and WAYLAND_DISPLAY are unset): serving "
              "the web viewer instead", file=sys.stderr)
    try:
        with recording.serve_web_viewer(path, args.web_port, args.grpc_port,
                                        args.bind) as viewer:
            print(f"Rerun web viewer for {path}: {viewer.url}", flush=True)
            print("robopursuit view: open that address in a browser; Ctrl-C stops the server",
                  file=sys.stderr, flush=True)
            try:
                code = viewer.wait()
            except KeyboardInterrupt:
                interrupts.handled()  # Ctrl-C is how the server is meant to stop
                return 0
    except recording.RecordingError as exc:
        print(f"robopursuit view: error: {exc}", file=sys.stderr)
        return 1
    return 0 if code == 0 else 1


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


# -- maze --------------------------------------------------------------------------------


def _add_maze(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("maze", help="write a generated Berkeley-style maze as a world file",
                       description="Write the world file of a maze generated from a size and "
                       "a seed (the world every command also takes as generated:WxH:SEED, "
                       "with each option given as :key=value). The same size, seed and "
                       "options give the same file, bit for bit.")
    p.add_argument("size", metavar="WxH", help="map width and height in cells, e.g. 20x11 "
                   "(at least 12x7; borders included)")
    p.add_argument("--seed", type=_natural_int, default=0, help="the maze's seed (default 0)")
    p.add_argument("--out", metavar="FILE.toml", default=None,
                   help="write the world file there (default: print it)")
    p.add_argument("--symmetric", action=argparse.BooleanOptionalAction, default=None,
                   help="mirror the maze about its vertical axis, as Berkeley's are "
                        "(default: yes)")
    for key, what in (("corridor", "corridor width in cells (default 1)"),
                      ("braid", "chance a dead end is opened (default 1: no dead ends)"),
                      ("loops", "chance an inner wall between corridors is opened "
                                "(default 0.1)"),
                      ("power", "power pellets, 0-4, at the corners (default 2)"),
                      ("pursuers", "pursuers in the house, 1-8 (default 4)")):
        p.add_argument(f"--{key}", metavar="N" if key in ("corridor", "power", "pursuers")
                       else "P", default=None, help=what)
    _add_force(p, "an existing --out file")


def _cmd_maze(args: argparse.Namespace) -> int:
    from robopursuit import mazes
    from robopursuit.world import parse_world

    name = f"{mazes.PREFIX}{args.size}:{args.seed}"
    try:
        options = {k: mazes.parse_option(k, str(v)) for k in mazes.OPTIONS
                   if (v := getattr(args, k)) is not None}
        spec = mazes.parse_maze_name(name)
        spec = mazes.with_options(spec, **options)
    except mazes.MazeError as exc:
        raise UsageError(f"{exc}") from None
    from robopursuit.world import read_world_text

    text, source, _ = read_world_text(spec.name)
    parse_world(text, source)  # valid, or a WorldError (exit 2)
    if args.out is None:
        sys.stdout.write(text)
        return 0
    if os.path.exists(args.out) and not args.force:
        raise UsageError(f"--out: {args.out} exists; add --force to overwrite it")
    try:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(text)
    except OSError as exc:
        raise UsageError(f"--out: cannot write {args.out} ({exc.strerror})") from None
    print(f"robopursuit maze: wrote {spec.name} to {args.out}", file=sys.stderr)
    return 0


# -- train / evaluate / experiment (logic in robopursuit.experiments) ---------------------


def _add_set(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="TABLE.KEY=VALUE",
                   help="override a world parameter, e.g. --set learning.gamma=0.995 "
                        "(VALUE is read as JSON, inf, -inf and nan as numbers, else as a "
                        "string); repeatable")


def _add_overrides(p: argparse.ArgumentParser) -> None:
    _add_set(p)
    _add_estimator_option(p)


def _add_controller_options(p: argparse.ArgumentParser, pursuers: str, evader: str) -> None:
    p.add_argument("--pursuers", metavar="NAME|MODULE:ATTR",
                   help=_code_help(pursuers, pursuer_controllers))
    p.add_argument("--evader", metavar="NAME|MODULE:ATTR",
                   help=_code_help(evader, evader_controllers))


def _add_estimator_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--estimator", metavar="NAME|MODULE:ATTR",
                   help=_code_help("state estimator of every robot", estimators))


def _parse_overrides(items: Sequence[str]) -> dict[str, dict[str, object]]:
    out: dict[str, dict[str, object]] = {}
    for item in items:
        key, sep, text = item.partition("=")
        table, dot, name = key.rpartition(".")
        if not sep or not dot or not table or not name:
            raise UsageError(f"--set {item!r}: expected TABLE.KEY=VALUE, e.g. "
                             "learning.gamma=0.995")
        value: object
        if text.strip().lower() in NON_FINITE:  # the schema writes `inf`; JSON cannot
            value = NON_FINITE[text.strip().lower()]
        else:
            try:
                value = json.loads(text)
            except ValueError:
                value = text
        out.setdefault(table, {})[name] = value
    return out


def _experiment_call(fn: Callable[[], object]) -> object:
    """`fn()`, with the experiments' and the job runner's input errors as `UsageError`."""
    from robopursuit.experiments import ExperimentError
    from robopursuit.jobs import BackendError, OutputError
    from robopursuit.learning import WeightsError

    try:
        return fn()
    except (ExperimentError, WeightsError, OutputError, BackendError) as exc:
        raise UsageError(str(exc)) from None


def _add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train learning robots; metrics CSV, weights, resumable",
                       description="Train learning pursuers and/or the evader, episode by "
                       "episode (episode k uses seed SEED + k). Writes config.json, "
                       "metrics.csv, checkpoint.json and weights_<role>.json in --out.")
    _add_world_argument(p)
    p.add_argument("--learners", choices=("pursuers", "evader", "both"), default="pursuers",
                   help="who learns (default pursuers); the others use the world's controllers")
    p.add_argument("--episodes", type=_positive_int, default=400, help="episodes (default 400)")
    p.add_argument("--seed", type=_natural_int, default=0, help="seed of episode 0 (default 0)")
    p.add_argument("--out", help="run directory (default runs/{world}__train-{learners}__"
                   "{seed}__{time})")
    p.add_argument("--resume", action="store_true",
                   help="continue the interrupted run in --out (same metrics as uninterrupted)")
    _add_controller_options(p, "controller of non-learning pursuers",
                            "controller of a non-learning evader")
    p.add_argument("--checkpoint-every", type=_positive_int, default=1,
                   help="episodes between checkpoints (default 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_overrides(p)
    add_recording_arguments(p)
    _add_record_every(p, "training")
    _add_force(p, "an existing --record file, and replace a run already in --out with a "
                  "fresh one")


def _add_record_every(p: argparse.ArgumentParser, what: str) -> None:
    """``--record-every N`` of train and evaluate (see `experiments.is_recorded`)."""
    p.add_argument("--record-every", type=_positive_int, default=None, metavar="N",
                   help=f"with --record/--spawn: record {what} episodes 0, N, 2N, ... and "
                        "the last (default: N = ceil(episodes / 20), about 20 episodes; "
                        "1 records every episode)")


def _check_record_every(args: argparse.Namespace) -> None:
    if args.record_every is not None and not (args.record or args.spawn):
        raise UsageError("--record-every needs --record FILE.rrd (or --spawn)")


def _say_recorded(args: argparse.Namespace, what: str, every: int, episodes: int) -> None:
    """Tell on stderr which episodes a recorded train/evaluate records."""
    from robopursuit.experiments import is_recorded

    picked = [k for k in range(episodes) if is_recorded(k, episodes, every)]
    shown = (", ".join(map(str, picked)) if len(picked) <= 6 else
             ", ".join(map(str, picked[:3])) + f", ..., {picked[-2]}, {picked[-1]}")
    which = (f"every {what} episode" if every == 1 else
             f"{len(picked)} {what} episode(s): {shown} (--record-every {every}; 1 records "
             "every episode)")
    print(f"robopursuit {args.command}: recording {which} to {args.record or 'the viewer'}",
          file=sys.stderr)


def _cmd_train(args: argparse.Namespace) -> int:
    from pathlib import Path

    from robopursuit.experiments import (
        LEARNERS,
        check_train_dir,
        default_record_every,
        prepare_run_dir,
        remove_if_empty,
        run_name,
        train_config,
        train_run,
        train_world,
    )

    if args.resume and not args.out:
        raise UsageError("--resume needs the --out directory of the run to continue")
    _check_record_every(args)
    check_code_options(args)
    for role, flag, value in (("pursuer", "--pursuers", args.pursuers),
                              ("evader", "--evader", args.evader)):
        if value and role in LEARNERS[args.learners]:  # as `evaluate` refuses it
            raise UsageError(f"{flag}: the {role}s learn in this run (--learners "
                             f"{args.learners}); {flag} names the controller of a side that "
                             "does not learn")
    kw = {k: v for k, v in (("pursuers", args.pursuers), ("evader", args.evader)) if v}
    config = train_config(args.world, args.learners, args.episodes, args.seed,
                          _parse_overrides(args.overrides), args.estimator, **kw)
    out = args.out or f"runs/{run_name(args.world, 'train-' + args.learners, args.seed)}"
    # Refused runs are refused before a recording is opened (no empty file left behind).
    _experiment_call(lambda: check_train_dir(config, out, args.resume, args.force))
    if args.resume and args.record and Path(args.record).exists() and not args.force:
        raise UsageError(f"--record: {args.record} exists (the interrupted part's recording?); "
                         "give the resumed part a new file name, or add --force")
    world = _experiment_call(lambda: train_world(config, out, args.resume, SET_SOURCE))
    every = args.record_every or default_record_every(args.episodes)
    # The run directory exists and is writable before any work; a failure before anything
    # is written into it removes it again.
    created = _experiment_call(lambda: prepare_run_dir(out, clear=args.force))
    try:
        with recorder_from_args(args, world) as recorder:
            if recorder is not None:
                _say_recorded(args, "training", every, args.episodes)
            result = _experiment_call(lambda: train_run(
                config, out, resume=args.resume, progress=not args.no_progress,
                checkpoint_every=args.checkpoint_every, recorder=recorder,
                record_every=every, force=args.force))
    finally:
        if created:
            remove_if_empty(out)
    print(json.dumps(strict_json(result), allow_nan=False))
    return 0


def _add_evaluate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="evaluate a training run's weights (ε = 0, held-out "
                       "seeds)", description="Play a training run's learners greedily "
                       "(ε = 0, no learning) on held-out seeds (SEED + 1000000 + k); writes "
                       "evaluation.json and evaluation.csv in the run directory.")
    p.add_argument("run", help="a run directory written by `robopursuit train`")
    p.add_argument("--episodes", type=_positive_int, default=50, help="episodes (default 50)")
    _add_controller_options(p, "the pursuers a run's learned evader plays (default: the "
                            "run's)", "the evader a run's learned pursuers play (default: "
                            "the run's)")
    _add_estimator_option(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_recording_arguments(p)
    _add_record_every(p, "evaluation")
    _add_force(p, "the run's evaluation.json and evaluation.csv, and an existing --record "
                  "file")


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from robopursuit.experiments import (
        default_record_every,
        evaluate_run,
        load_run,
        matchup,
        prepare_run_dir,
    )

    _check_record_every(args)
    check_code_options(args)
    opponents = {role: spec for role, spec in (("pursuer", args.pursuers),
                                               ("evader", args.evader)) if spec is not None}
    loaded = _experiment_call(lambda: load_run(args.run))  # bad runs: refused before recording
    _experiment_call(lambda: matchup(loaded, opponents))  # type: ignore[arg-type]
    done = [n for n in ("evaluation.json", "evaluation.csv")
            if os.path.exists(os.path.join(args.run, n))]
    if done and not args.force:
        raise UsageError(f"{args.run} already holds an evaluation ({', '.join(done)}); add "
                         "--force to replace it")
    _experiment_call(lambda: prepare_run_dir(args.run))  # writable before any episode
    every = args.record_every or default_record_every(args.episodes)
    with recorder_from_args(args, loaded.world) as recorder:  # type: ignore[attr-defined]
        if recorder is not None:
            _say_recorded(args, "evaluation", every, args.episodes)
        summary = _experiment_call(lambda: evaluate_run(
            args.run, args.episodes, progress=not args.no_progress, recorder=recorder,
            record_every=every, opponents=opponents, estimator=args.estimator))
    print(json.dumps(strict_json(summary), allow_nan=False))
    return 0


def _add_experiment(sub: argparse._SubParsersAction) -> None:
    from robopursuit.experiments import EXPERIMENTS

    p = sub.add_parser("experiment", help="the paper's experiments (phase1|phase2|phase3) and "
                       "the estimator ablation", description="Train and evaluate every "
                       "controller pairing of an experiment for K seeds, in a local process "
                       "pool or on Ray; writes summary.json, results.md and learning-curve "
                       "PNGs in --out, and each job's files under --out/jobs as it finishes.")
    p.add_argument("kind", choices=EXPERIMENTS)
    _add_world_argument(p)
    p.add_argument("--seeds", type=_positive_int, default=5, help="seeds (default 5)")
    p.add_argument("--episodes", type=_positive_int, default=400,
                   help="training episodes per seed (default 400)")
    p.add_argument("--eval-episodes", type=_positive_int, default=20,
                   help="evaluation episodes per seed and controller (default 20)")
    p.add_argument("--first-seed", type=_natural_int, default=0, help="first job seed")
    p.add_argument("--out", help="output directory (default runs/{world}__{kind}__{seed}__"
                   "{time})")
    _add_controller_options(p, "phase1: the pursuers the evader learns against (default "
                            "directional)", "phase2 and ablation: the evader the pursuers "
                            "learn against (default greedy)")
    p.add_argument("--worlds", nargs="+", metavar="WORLD", default=None,
                   help="run over a family of worlds instead of WORLD: names, paths or "
                        "generated mazes, a seed range or list standing for several "
                        "(generated:20x11:1-10); reported with CIs over seeds and over "
                        "worlds")
    p.add_argument("--held-out", nargs="+", metavar="WORLD", default=[],
                   help="with --worlds: worlds the learners never train on, where every "
                        "trained learner (and every fixed pairing) is also evaluated")
    _add_runner_options(p)
    _add_overrides(p)


def _add_runner_options(p: argparse.ArgumentParser) -> None:
    """Where and how the jobs of `experiment` and `sweep` run (see robopursuit.jobs)."""
    from robopursuit.jobs import RAY_CONNECT_TIMEOUT_S

    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local: a process pool on this machine (default); ray: Ray tasks")
    p.add_argument("--address", default=None, metavar="HOST:PORT",
                   help="Ray cluster to run on (default: start a local Ray instance); an "
                        f"address that does not answer in {RAY_CONNECT_TIMEOUT_S:g} s is "
                        "an error")
    p.add_argument("--workers", type=_positive_int, default=2,
                   help="processes of the local backend (default 2)")
    p.add_argument("--resume", action="store_true",
                   help="continue the interrupted run in --out (finished jobs are not redone)")
    p.add_argument("--force", action="store_true",
                   help="overwrite the results of an earlier run in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _check_runner_options(args: argparse.Namespace) -> None:
    if args.address and args.backend != "ray":
        raise UsageError("--address goes with --backend ray")
    if args.resume and args.force:
        raise UsageError("--resume continues the run in --out, --force replaces it: choose one")
    if args.resume and not args.out:
        raise UsageError("--resume needs the --out directory of the run to continue")


#: Options that say where or how a run goes, not what it computes: left out of the
#: command a results.md shows, so every backend (and a resumed run) shows the same one.
RUNNER_FLAGS = ("--resume", "--force")
RUNNER_OPTIONS = ("--backend", "--address")


def recorded_command(argv: Sequence[str]) -> str:
    """``robopursuit ARGS`` of this run without the runner's options (`RUNNER_FLAGS`,
    `RUNNER_OPTIONS`): the command that reproduces its results."""
    kept: list[str] = []
    skip = False
    for arg in argv:
        if skip:
            skip = False
        elif arg in RUNNER_FLAGS or (arg.split("=", 1)[0] in RUNNER_OPTIONS and "=" in arg):
            pass
        elif arg in RUNNER_OPTIONS:
            skip = True
        else:
            kept.append(arg)
    return "robopursuit " + " ".join(kept) if kept else ""


def _cmd_experiment(args: argparse.Namespace) -> int:
    from robopursuit.experiments import run_experiment, run_name

    _check_runner_options(args)
    check_code_options(args)
    if args.held_out and not args.worlds:
        raise UsageError("--held-out goes with --worlds (the family the learners train on)")
    if args.worlds:
        return _family_experiment(args)
    out = args.out or f"runs/{run_name(args.world, args.kind, args.first_seed)}"
    summary = _experiment_call(lambda: run_experiment(
        args.kind, args.world, args.seeds, args.episodes, out, workers=args.workers,
        eval_episodes=args.eval_episodes, first_seed=args.first_seed,
        overrides=_parse_overrides(args.overrides), estimator=args.estimator,
        progress=not args.no_progress, command=recorded_command(sys.argv[1:]),
        backend=args.backend, address=args.address, resume=args.resume, force=args.force,
        pursuers=args.pursuers, evader=args.evader))
    print(f"{out}/results.md")
    rows = {k: {"score_mean": v["score_mean"], "ci95_seeds": v["score_ci95_seeds"],
                "capture_rate": v["capture_rate"]}
            for k, v in summary["rows"].items()}  # type: ignore[index]
    print(json.dumps(rows, ensure_ascii=False))  # "ukf ×1", not "ukf \u00d71"
    return 0


def _family_experiment(args: argparse.Namespace) -> int:
    """``experiment KIND --worlds ... [--held-out ...]`` (`experiments.families`)."""
    from robopursuit.experiments import run_name
    from robopursuit.experiments.families import family_worlds, run_family_experiment

    worlds = _experiment_call(lambda: family_worlds(args.worlds))
    held_out = _experiment_call(lambda: family_worlds(args.held_out))
    for world in [*worlds, *held_out]:  # every world loads before any job starts
        load_world(world)
    out = args.out or f"runs/{run_name(worlds[0], args.kind + '-family', args.first_seed)}"
    summary = _experiment_call(lambda: run_family_experiment(
        args.kind, worlds, held_out, args.seeds, args.episodes, out, workers=args.workers,
        eval_episodes=args.eval_episodes, first_seed=args.first_seed,
        overrides=_parse_overrides(args.overrides), estimator=args.estimator,
        progress=not args.no_progress, command=recorded_command(sys.argv[1:]),
        backend=args.backend, address=args.address, resume=args.resume, force=args.force,
        pursuers=args.pursuers, evader=args.evader))
    print(f"{out}/results.md")
    rows = {name: {where: {"score_mean": r["score_mean"], "ci95_seeds": r["score_ci95_seeds"],
                           "ci95_worlds": r["score_ci95_worlds"],
                           "capture_rate": r["capture_rate"]}
                   for where, r in by_where.items()}
            for name, by_where in summary["rows"].items()}  # type: ignore[index]
    print(json.dumps(rows, ensure_ascii=False))
    return 0


# -- sweep -------------------------------------------------------------------------------


def _add_sweep(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="run a grid of world parameters x seeds (local or Ray)",
                       description="Run every grid point of a sweep file for every seed, "
                       "then write one results table and plot across the grid.")
    p.add_argument("spec", help="sweep file (TOML with [sweep] and [grid]; see sweeps/)")
    p.add_argument("--out", default=None,
                   help="output directory (default runs/sweep__<name>__<time>)")
    _add_runner_options(p)


def _cmd_sweep(args: argparse.Namespace) -> int:
    import time

    from robopursuit.sweep import SweepError, load_sweep, run_sweep, sweep_markdown

    _check_runner_options(args)
    try:
        sweep = load_sweep(args.spec)
    except SweepError as exc:
        raise UsageError(str(exc)) from None
    out = args.out or f"runs/sweep__{sweep.name}__{time.strftime('%Y%m%d-%H%M%S')}"
    summary = _experiment_call(lambda: run_sweep(
        sweep, args.backend, args.address, args.workers, out, progress=not args.no_progress,
        resume=args.resume, force=args.force))
    print(sweep_markdown(summary), end="")  # type: ignore[arg-type]
    print(f"{summary['jobs']} jobs on {summary['backend']} in "  # type: ignore[index]
          f"{summary['wall_s']:.1f} s; results in {out}/ "  # type: ignore[index]
          "(summary.json, results.md, sweep.png)")
    return 0


# -- calibrate / estimate (logic in robopursuit.calibration / robopursuit.estimator_quality)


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
    _add_set(p)


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from robopursuit.calibration import calibrate_report

    print(calibrate_report(_world_with_options(args), args.episodes, args.seed, args.json))
    return 0


def _add_estimate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("estimate", help="score estimators against the truth (RMSE, NEES, NIS)",
                       description="Play baseline episodes once and replay every chosen "
                       "estimator on the same measurements; report position RMSE, mean "
                       "NEES and NIS with their 95 % chi-square bounds.")
    _add_world_argument(p)
    p.add_argument("--estimator", action="append", metavar="NAME|MODULE:ATTR",
                   help=f"estimator to score: {', '.join(SCORED_ESTIMATORS)}, 'all' (the "
                        "default) or a module:attr spec naming your own; repeat for several")
    p.add_argument("--episodes", type=_positive_int, default=10, help="episodes (default 10)")
    p.add_argument("--seed", type=_natural_int, default=None,
                   help="seed of the first episode (default: the world's)")
    p.add_argument("--json", action="store_true", help="one JSON object per estimator")
    _add_set(p)


def _cmd_estimate(args: argparse.Namespace) -> int:
    from robopursuit.estimator_quality import estimate_report

    chosen = args.estimator or ["all"]
    names = list(SCORED_ESTIMATORS) if "all" in chosen else list(dict.fromkeys(chosen))
    for name in names:
        if name == "truth":
            raise UsageError("--estimator: truth has no error to score; choose from "
                             f"{', '.join(SCORED_ESTIMATORS)}, all, or a module:attr spec")
        try:
            estimators.check(name)
        except SpecError as exc:
            raise UsageError(f"--estimator: {exc}") from None
    world = _world_with_options(args, controllers=False)  # --estimator picks what to score
    print(estimate_report(world, names, args.episodes, args.seed, args.json))
    return 0


#: Estimators `estimate` can score (``truth`` has no error to score).
SCORED_ESTIMATORS = tuple(e for e in estimators.builtin_names() if e != "truth")


# -- plumbing ----------------------------------------------------------------------------


def _whole_number(text: str, low: int, what: str) -> int:
    """`text` as a whole number >= `low`, else an argparse error in prose."""
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < low:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return value


def _positive_int(text: str) -> int:
    return _whole_number(text, 1, "a whole number >= 1")


def _natural_int(text: str) -> int:
    return _whole_number(text, 0, "a whole number >= 0")


def _port(text: str) -> int:
    value = _whole_number(text, 1, "a port number in 1..65535")
    if value > 65535:
        raise argparse.ArgumentTypeError(f"expected a port number in 1..65535, got {text!r}")
    return value


COMMANDS: dict[str, tuple[Callable[[argparse._SubParsersAction], None],
                          Callable[[argparse.Namespace], int]]] = {
    "run": (_add_run, _cmd_run),
    "worlds": (_add_worlds, _cmd_worlds),
    "maze": (_add_maze, _cmd_maze),
    "calibrate": (_add_calibrate, _cmd_calibrate),
    "estimate": (_add_estimate, _cmd_estimate),
    "view": (_add_view, _cmd_view),
    "train": (_add_train, _cmd_train),
    "evaluate": (_add_evaluate, _cmd_evaluate),
    "experiment": (_add_experiment, _cmd_experiment),
    "sweep": (_add_sweep, _cmd_sweep),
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


@contextmanager
def world_warnings_as_lines(prefix: str) -> Iterator[None]:
    """Within the block, print each `WorldWarning` as one line ``PREFIX: warning: ...``
    on stderr (other warnings keep Python's format)."""
    with warnings.catch_warnings():  # restores the previous hook when the block ends
        shown = warnings.showwarning

        def show(message: Warning | str, category: type[Warning], filename: str,
                 lineno: int, file: object = None, line: str | None = None) -> None:
            if issubclass(category, WorldWarning):
                print(f"{prefix}: warning: {message}", file=sys.stderr)
            else:
                shown(message, category, filename, lineno, file, line)  # type: ignore[arg-type]

        warnings.showwarning = show
        yield


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `robopursuit` console script."""
    command = "robopursuit"
    try:
        if threading.current_thread() is threading.main_thread():
            # From here on Ctrl-C is a KeyboardInterrupt (see robopursuit/__init__.py), held
            # back while pymunk's code runs and kept if a finalizer drops it (`interrupts`).
            interrupts.install()
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.command is None:
            args = parser.parse_args(["run", *(argv or [])])
        command = f"robopursuit {args.command}"
        with world_warnings_as_lines(command):
            code = COMMANDS[args.command][1](args)
        interrupts.raise_if_lost()  # a Ctrl-C held back after the last step: still one
        return code
    except (WorldError, UsageError, SpecError) as exc:
        # SpecError: user code named by a spec that failed while running (a bad command).
        print(f"{command}: error: {exc}", file=sys.stderr)
        return 2
    except (JobError, IncompleteOutput) as exc:
        print(f"{command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        stopped_by = interrupts.last_signal()
        interrupts.handled()
        if threading.current_thread() is threading.main_thread():
            # Everything is stopped and saved: a second Ctrl-C has nothing left to cut short.
            for signum in interrupts.STOP_SIGNALS:
                signal.signal(signum, signal.SIG_IGN)
        print(f"{command}: " + ("interrupted" if stopped_by == signal.SIGINT else
                                f"terminated ({stopped_by.name})"), file=sys.stderr)
        return 128 + stopped_by
    except BrokenPipeError:
        # The reader went away (`robopursuit worlds | head`): stop quietly, as Unix tools
        # do, and keep Python from complaining again when it flushes stdout at exit.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE
    except OSError as exc:
        # A file that could not be written (a full disk: `files.WriteError` names it), or
        # read: one line, not a traceback; never a success.
        print(f"{command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
