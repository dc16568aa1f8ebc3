"""Stage 0 — world spec: a TOML file becomes a validated, immutable `World`.

Every parameter of a run lives in the world file. `SCHEMA` below is the single source of
truth for each field's type, allowed range, default and meaning; the documentation's
reference table is generated from it (`robopursuit worlds --schema`). It is assembled from this
module's own tables and the registries' (`robopursuit.registry`): a key that picks code
(``[pursuers] controller``, ``[estimation] method``, ``[behaviors] pursuer``) lists the
registered names and also takes a ``module:attr`` spec, imported when the file is checked,
and each registered entry brings the keys it reads. Validation happens once, here,
and every problem is reported as a `WorldError` naming the file, the table and key (and
the line, where it can be found) and what would have been right.

Coordinates: metres, x to the East, y to the North, origin at the arena's south-west
corner. ASCII maps are read like the Berkeley Pac-Man layouts: the first text row is the
northern edge. Grid arrays are indexed ``[iy, ix]`` with ``iy = 0`` the southern row.
"""

from __future__ import annotations

import functools
import math
import os
import re
import tomllib
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np

from robopursuit import registry
from robopursuit.geometry import distance_to_segments, point_in_polygon
from robopursuit.registry import Param, SpecError
from robopursuit.registry.base import generation

Role = Literal["pursuer", "evader"]

#: The built-in names (each registry lists its own; these are derived, for older callers).
PURSUER_CONTROLLERS = registry.pursuer_controllers.builtin_names()
EVADER_CONTROLLERS = registry.evader_controllers.builtin_names()
PURSUER_BEHAVIORS = registry.pursuer_behaviors.builtin_names()
EVADER_BEHAVIORS = registry.evader_behaviors.builtin_names()
ESTIMATORS = registry.estimators.builtin_names()

#: Automatic substeps keep each substep's travel at top speed within this many radii.
SUBSTEP_TRAVEL_RADII = 0.25

#: Bytes the map tables take at their peak per ordered pair of free cells: the navigation
#: grid's all-pairs path distances, the features' distance, sight and predicate tables and
#: the grid filter's visibility all grow with the square of the free cells. Measured (peak
#: RSS) on open arenas of 1,444 and 3,364 free cells with learning pursuers and the grid
#: filter: 133 and 110 bytes.
TABLE_BYTES_PER_CELL_PAIR = 140
#: Environment variable holding the budget of the map tables, in MiB.
TABLE_BUDGET_ENV = "ROBOPURSUIT_TABLE_BUDGET_MB"
#: The budget when the variable is unset: tables of about 2,700 free cells, room for a
#: small machine (the bundled worlds need at most 44 MiB).
DEFAULT_TABLE_BUDGET_MB = 1024.0

#: Environment variable holding the budget of physics steps per episode.
STEP_BUDGET_ENV = "ROBOPURSUIT_STEP_BUDGET"
#: The budget when the variable is unset: the physics steps of an episode that runs to its
#: time limit, (time_limit_s / control_dt_s) × substeps. The bundled worlds need at most
#: 4,500; ten million is a few hours of one core at the loop's few thousand control steps
#: a second, so a setting such as ``control_dt_s = 1e-9`` (1.5e11 steps: the run would
#: never end) is refused up front instead of hanging.
DEFAULT_STEP_BUDGET = 10_000_000

MAP_ALPHABET = {"%": "wall", ".": "pellet", "o": "power pellet", "P": "evader start",
                "G": "pursuer start", " ": "free"}


class WorldError(ValueError):
    """A world file that cannot be used, with where and why.

    Attributes:
        path: the file (or "<string>") the problem is in.
        key: dotted location such as ``sensor.range_sigma_m`` (empty for whole-file problems).
        line: 1-based line of the problem, when known.
    """

    def __init__(self, path: str, key: str, message: str, line: int | None = None,
                 column: int | None = None) -> None:
        self.path, self.key, self.line, self.column = path, key, line, column
        self.message = message
        where = path
        if line is not None:
            where += f":{line}" + (f":{column}" if column is not None else "")
        table, _, name = key.rpartition(".")
        location = f" [{table}] {name}" if table else (f" [{key}]" if key else "")
        super().__init__(f"{where}:{location}: {message}" if location else f"{where}: {message}")

    def __reduce__(self) -> tuple[type[WorldError], tuple[object, ...]]:
        # Rebuilt from its parts, so it crosses process boundaries (pool and Ray workers).
        return (type(self), (self.path, self.key, self.message, self.line, self.column))


class WorldWarning(UserWarning):
    """A world that can be played, but maybe not as its author meant (e.g. a pursuer
    walled off from the evader); the CLI prints it as one line on stderr."""


# --------------------------------------------------------------------------------------
# Schema
# --------------------------------------------------------------------------------------


def _robot_table(role: Role, builtin_only: bool = False) -> dict[str, Param]:
    many = role == "pursuer"
    return {
        "count": Param(-1 if many else 1,
                       "how many (-1: one per start in `starts` or in the map)" if many
                       else "always 1: the game has exactly one evader",
                       "int", -1 if many else 1, 64 if many else 1),
        "starts" if many else "start": Param(
            [] if many else None,
            "start positions in metres (default: the map's `G` cells; error: more than 64 "
            "without `count`; warning: one walled off from the evader)"
            if many else "start position in metres (default: the map's `P` cell)",
            "points" if many else "point"),
        "radius_m": Param(0.35, "disk radius (error: as wide as a maze's one-cell passages)",
                          "float", 0.0, 10.0, True),
        "mass_kg": Param(1.0, "mass", "float", 0.0, 1000.0, True),
        "max_speed_mps": Param(2.0, "top speed", "float", 0.0, 100.0, True),
        "max_force_n": Param(20.0, "largest force the motors can apply", "float", 0.0, 1e5, True),
        "controller": registry.controllers(role).selector(builtin_only),
    }


#: The tables this module owns. The keys that pick code (``[pursuers] controller``,
#: ``[estimation] method``, ``[behaviors] pursuer``) and the keys that code reads come from
#: the registries (`_assemble`).
_OWN_TABLES: dict[str, dict[str, Param]] = {
    "world": {
        "name": Param("", "short name (default: the file name without .toml)", "str"),
        "description": Param("", "one line shown by `robopursuit worlds`", "str"),
        "seed": Param(0, "seed of the first episode; episode k uses seed + k", "int", 0, 2**63 - 1),
    },
    "arena": {
        "cell_m": Param(1.0, "edge of one grid cell: map cells, navigation grid, grid filter "
                        f"(error: a grid whose map tables, {TABLE_BYTES_PER_CELL_PAIR} bytes "
                        f"per pair of free cells, exceed the budget in {TABLE_BUDGET_ENV}, "
                        f"default {DEFAULT_TABLE_BUDGET_MB:g} MiB)", "float", 0.0, 100.0, True),
        "map": Param("", "ASCII map in the Berkeley Pac-Man alphabet (% wall, . pellet, "
                     "o power pellet, P evader start, G pursuer start, space free); "
                     "when given, width and height follow from it", "str"),
        "width_m": Param(0.0, "arena width when there is no map", "float", 0.0, 1000.0),
        "height_m": Param(0.0, "arena height when there is no map", "float", 0.0, 1000.0),
        "walls": Param([], "extra wall segments", "segments"),
        "wall_thickness_m": Param(0.1, "thickness of wall segments", "float", 0.0, 10.0, True),
        "obstacles": Param([], "solid convex polygons", "polygons"),
        "pellets": Param([], "pellet positions (added to the map's `.` cells; error: one the "
                         "evader cannot reach)", "points"),
        "power_pellets": Param([], "power pellet positions (added to the map's `o` cells; "
                               "warning: one the evader cannot reach)", "points"),
    },
    "sensor": {
        "range_sigma_m": Param(0.15, "range noise σ at zero distance", "float", 0.0, 100.0),
        "range_sigma_per_m": Param(0.02, "range noise σ added per metre of distance",
                                   "float", 0.0, 10.0),
        "bearing_sigma_rad": Param(0.05, "bearing noise σ", "float", 0.0, math.pi),
        "max_range_m": Param(math.inf, "targets farther than this are not measured (inf: none)",
                             "float", 0.0, math.inf, True),
        "occlusion": Param(True, "walls block the line of sight", "bool"),
        "dropout_prob": Param(0.05, "chance that a visible target is missed anyway",
                              "float", 0.0, 1.0),
        "own_position_sigma_m": Param(0.0, "odometry noise on a robot's own position", "float",
                                      0.0, 100.0),
        "own_velocity_sigma_mps": Param(0.0, "odometry noise on a robot's own velocity",
                                        "float", 0.0, 100.0),
    },
    "physics": {
        "control_dt_s": Param(0.1, "control step: sense, estimate, decide once per step",
                              "float", 0.0, 10.0, True),
        "substeps": Param(0, "physics substeps per control step (0: the fewest that keep "
                          "every robot's per-substep travel at top speed within a quarter "
                          "of its radius, which bounds how deep it can sink into a wall)",
                          "int", 0, 1000),
        "motor_time_constant_s": Param(0.15, "how fast the motors track the desired velocity",
                                       "float", 0.0, 100.0, True),
        "damping": Param(1.0, "fraction of velocity kept per second when no force acts",
                         "float", 0.0, 1.0),
        "wall_elasticity": Param(0.0, "bounciness of walls", "float", 0.0, 1.0),
        "wall_friction": Param(0.0, "friction between robots and walls", "float", 0.0, 10.0),
    },
    "game": {
        "pellet_points": Param(10.0, "score for each pellet eaten", "float", 0.0, 1e6),
        "clear_points": Param(500.0, "score when the last pellet is eaten", "float", 0.0, 1e6),
        "capture_points": Param(-500.0, "score when the evader is captured", "float", -1e6, 0.0),
        "scared_pursuer_points": Param(200.0, "score for touching a scared pursuer", "float",
                                       0.0, 1e6),
        "time_penalty_per_move": Param(1.0, "score lost per *move*: the time the evader needs "
                                       "to cross one cell at top speed (Berkeley: -1 a move)",
                                       "float", 0.0, 1e6),
        "scared_time_s": Param(8.0, "how long pursuers stay scared after a power pellet",
                               "float", 0.0, 1e6),
        "scared_speed_factor": Param(0.5, "top-speed factor of a scared pursuer", "float",
                                     0.0, 1.0, True),
        "time_limit_s": Param(150.0, "episode length limit (truncation)", "float", 0.0, 1e7, True),
    },
    "features": {
        "near_m": Param(2.0, "'near' in features: P(target within this path distance)",
                        "float", 0.0, 1e4, True),
        "far_m": Param(5.0, "'within reach' in features: a second, wider path radius",
                       "float", 0.0, 1e4, True),
        "path_margin_m": Param(1.0, "evader: P(a pursuer within this of my path to the "
                               "nearest pellet)", "float", 0.0, 1e4),
        "samples": Param(64, "samples per Gaussian belief for feature probabilities "
                         "(grid beliefs are summed exactly)", "int", 2, 256),
    },
    "learning": {
        "alpha": Param(0.05, "learning rate α at the first episode", "float", 0.0, 10.0,
                       True),
        "alpha_end": Param(0.002, "learning rate after the decay", "float", 0.0, 10.0),
        "alpha_schedule": Param("linear", "how α goes from `alpha` to `alpha_end` over "
                                "`alpha_decay_episodes`", "choice",
                                choices=("constant", "linear", "exponential")),
        "alpha_decay_episodes": Param(400, "episodes of the α decay", "int", 1, 10**9),
        "normalized_step": Param(True, "divide each step by φ·φ (normalized LMS), so α is "
                                 "the fraction of the TD error corrected, whatever the "
                                 "number of features", "bool"),
        "gamma": Param(0.995, "discount γ per control step (0.995: a horizon of about "
                       "20 s at 0.1 s steps)", "float", 0.0, 1.0),
        "epsilon": Param(0.1, "exploration ε at the first episode", "float", 0.0, 1.0),
        "epsilon_end": Param(0.02, "exploration ε after the decay", "float", 0.0, 1.0),
        "epsilon_schedule": Param("linear", "how ε goes from `epsilon` to `epsilon_end` over "
                                  "`epsilon_decay_episodes`", "choice",
                                  choices=("constant", "linear", "exponential")),
        "epsilon_decay_episodes": Param(400, "episodes of the ε decay", "int", 1, 10**9),
        "persistence_steps": Param(5, "k: a chosen behavior is held k control steps; rewards "
                                   "in between are discounted into one SMDP update with γᵏ "
                                   "(1: choose every step, as in the paper)", "int", 1, 10**6),
        "share_pursuers": Param(True, "learning pursuers share one θ (parameter sharing); "
                                "false: each learns its own", "bool"),
        "reward_scale": Param(0.01, "rewards (score points) are multiplied by this before "
                              "learning; Q-values are reported in score points", "float",
                              0.0, 1e6, True),
        "pursuer_initial_q": Param(500.0, "every pursuer behavior's Q-value before learning, "
                                   "in score points (the bias weights start at it × "
                                   "reward_scale); above the returns (500: a capture's "
                                   "points) it is optimistic, and the greedy choice tries "
                                   "every behavior until its value falls to what it earns; "
                                   "0: the paper's θ = 0", "float", -1e6, 1e6),
        "evader_initial_q": Param(0.0, "the same for the evader's behaviors (0: θ = 0; an "
                                  "optimistic start lets the 20-s horizon's favourite, "
                                  "`hide`, win on some seeds)", "float", -1e6, 1e6),
    },
}


def _assemble(builtin_only: bool = False) -> dict[str, dict[str, Param]]:
    """Every table in file order: this module's, and the registries' keys in between
    (with `builtin_only`, the package's own entries only)."""
    own, b = _OWN_TABLES, builtin_only
    est, pb, eb = registry.estimators, registry.pursuer_behaviors, registry.evader_behaviors
    tables: dict[str, dict[str, Param]] = {
        "world": own["world"], "arena": own["arena"],
        "pursuers": _robot_table("pursuer", b), "evader": _robot_table("evader", b),
        "sensor": own["sensor"], "physics": own["physics"], "game": own["game"],
        est.table: {est.key: est.selector(b)},
    }
    for reg in (est, registry.pursuer_controllers, registry.evader_controllers):
        _merge(tables, reg, b)
    tables[pb.table] = {pb.key: pb.selector(b), eb.key: eb.selector(b)}
    for reg in (pb, eb):
        _merge(tables, reg, b)
    tables["features"], tables["learning"] = own["features"], own["learning"]
    return tables


def _merge(tables: dict[str, dict[str, Param]], reg: registry.Registry,
           builtin_only: bool = False) -> None:
    for table, params in reg.tables(builtin_only).items():
        into = tables.setdefault(table, {})
        for key, param in params.items():
            if into.get(key, param) is not param:
                raise ValueError(f"[{table}] {key} is declared twice (the {reg.kind} "
                                 "registry's is the second); give the key another name")
            into[key] = param


class _Schema(Mapping[str, Mapping[str, Param]]):
    """`SCHEMA`, a read-only mapping: assembled again whenever a registry changes."""

    def __init__(self) -> None:
        self._generation = -1
        self._tables: dict[str, dict[str, Param]] = {}

    def _current(self) -> dict[str, dict[str, Param]]:
        if self._generation != generation():
            self._tables, self._generation = _assemble(), generation()
        return self._tables

    def __getitem__(self, table: str) -> Mapping[str, Param]:
        return self._current()[table]

    def __iter__(self) -> Iterator[str]:
        return iter(self._current())

    def __len__(self) -> int:
        return len(self._current())


#: Every table and key a world file may hold, ``{table: {key: Param}}`` in file order:
#: the built-in entries' and those of every entry registered so far.
SCHEMA: Mapping[str, Mapping[str, Param]] = _Schema()


@functools.cache
def builtin_schema() -> Mapping[str, Mapping[str, Param]]:
    """The package's own schema: `SCHEMA` without anything a user registered, the same
    whatever ran before (what the reference table of the documentation is made from)."""
    return _assemble(builtin_only=True)


def _unused_user_keys(tables: dict[str, dict[str, Any]], raw: Mapping[str, Mapping[str, Any]]
                      ) -> set[tuple[str, str]]:
    """The (table, key) of users' entries that a world neither names nor sets: left out
    of its tables, so that a registration changes nothing for the worlds not using it."""
    unused: set[tuple[str, str]] = set()
    for reg in registry.REGISTRIES:
        chosen = tables.get(reg.table, {}).get(reg.key)
        names = set(chosen) if isinstance(chosen, list) else {chosen}
        for owner, keys in reg.user_keys().items():
            if owner not in names:
                unused |= {(t, k) for t, k in keys if k not in raw.get(t, {})}
    return unused


# --------------------------------------------------------------------------------------
# The validated world
# --------------------------------------------------------------------------------------


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class RobotSpec:
    """One robot as the world file describes it."""

    name: str
    role: Role
    radius_m: float
    mass_kg: float
    max_speed_mps: float
    max_force_n: float
    start_m: tuple[float, float]
    controller: str


@dataclass(frozen=True, eq=False)
class Arena:
    """Walls, obstacles, pellets and the occupancy grid.

    Attributes:
        width_m, height_m: extent of the walled arena.
        cell_m: grid cell edge.
        blocked: (ny, nx) bool occupancy grid; a cell is blocked when no robot centre can be
            at its centre (a wall cell, or within the largest robot radius of a wall).
        wall_boxes_m: (B, 4) solid axis-aligned rectangles (x0, y0, x1, y1) from map walls.
        wall_segments_m: (S, 4) thin walls of thickness `wall_thickness_m`.
        obstacles_m: solid convex polygons, each (K, 2).
        sight_edges_m: (E, 4) every edge that blocks a line of sight.
        pellets_m: (P, 2); power_pellets_m: (Q, 2).
    """

    width_m: float
    height_m: float
    cell_m: float
    blocked: np.ndarray
    wall_boxes_m: np.ndarray
    wall_segments_m: np.ndarray
    wall_thickness_m: float
    obstacles_m: tuple[np.ndarray, ...]
    sight_edges_m: np.ndarray
    pellets_m: np.ndarray
    power_pellets_m: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape (ny, nx)."""
        return self.blocked.shape  # type: ignore[return-value]


@dataclass(frozen=True)
class SensorSpec:
    """Range/bearing sensor model (paper eq. 21–22) and odometry noise."""

    range_sigma_m: float
    range_sigma_per_m: float
    bearing_sigma_rad: float
    max_range_m: float
    occlusion: bool
    dropout_prob: float
    own_position_sigma_m: float
    own_velocity_sigma_mps: float


@dataclass(frozen=True)
class PhysicsSpec:
    """Fixed-step physics parameters."""

    control_dt_s: float
    substeps: int
    motor_time_constant_s: float
    damping: float
    wall_elasticity: float
    wall_friction: float


@dataclass(frozen=True)
class GameSpec:
    """Pac-Man scoring from the evader's side (docs/design.md, The game)."""

    pellet_points: float
    clear_points: float
    capture_points: float
    scared_pursuer_points: float
    time_penalty_per_move: float
    scared_time_s: float
    scared_speed_factor: float
    time_limit_s: float


@dataclass(frozen=True)
class World:
    """A validated, immutable world. Build it with `load_world`.

    `params` keeps every table as validated, defaults filled in, keyed like the file
    (``params["sensor"]["dropout_prob"]``), for stages whose settings have no dataclass
    of their own (estimation, controllers, learning).
    """

    name: str
    description: str
    source: str
    seed: int
    arena: Arena
    robots: tuple[RobotSpec, ...]
    sensor: SensorSpec
    physics: PhysicsSpec
    game: GameSpec
    params: Mapping[str, Mapping[str, Any]] = field(repr=False)

    @property
    def n_robots(self) -> int:
        """Number of robots."""
        return len(self.robots)

    # Cached (the robots never change): the control loop asks for these every step.
    @functools.cached_property
    def evader_index(self) -> int:
        """Index of the (single) evader in `robots`."""
        return next(i for i, r in enumerate(self.robots) if r.role == "evader")

    @functools.cached_property
    def pursuer_indices(self) -> tuple[int, ...]:
        """Indices of the pursuers in `robots`."""
        return tuple(i for i, r in enumerate(self.robots) if r.role == "pursuer")

    @property
    def move_time_s(self) -> float:
        """Time one Berkeley move takes: one cell at the evader's top speed.

        The time penalty is charged per move so continuous scores read like the
        Berkeley simulator's: -1 for each cell-length the evader could have travelled.
        """
        return self.arena.cell_m / self.robots[self.evader_index].max_speed_mps

    @property
    def substeps(self) -> int:
        """Physics substeps per control step (the file's value, or the automatic choice)."""
        if self.physics.substeps > 0:
            return self.physics.substeps
        # pymunk has no continuous collision detection: a substep's travel within one radius
        # never tunnels (docs/library-notes.md), and a contact is only resolved once shapes overlap,
        # so the travel per substep also bounds how deep a robot sinks into a wall. A
        # quarter radius keeps that sinking small.
        travel = max(r.max_speed_mps for r in self.robots) * self.physics.control_dt_s
        return max(1, math.ceil(travel / (SUBSTEP_TRAVEL_RADII
                                          * min(r.radius_m for r in self.robots)) - 1e-9))

    def with_overrides(self, *, source: str | None = None, **tables: Mapping[str, Any]
                       ) -> World:
        """A copy with some fields replaced, validated like the file itself.

        Example: ``world.with_overrides(sensor={"dropout_prob": 0.2},
        pursuers={"controller": "random"})``.

        Args:
            source: where the new values come from (``"--set"``, an env keyword, a sweep
                file and key): errors about them name it instead of the world file.
            **tables: ``{key: value}`` per table to replace.
        """
        merged = {t: dict(v) for t, v in self.params.items()}
        for table, values in tables.items():
            if table not in SCHEMA:
                raise WorldError(source or self.source, table, f"no such table; tables are "
                                 f"{', '.join(SCHEMA)}")
            merged.setdefault(table, {}).update(values)
        labels = {(t, k): source for t, v in tables.items() for k in v} if source else {}
        try:
            return _build(_unflatten(merged), self.source, text="", labels=labels)
        except WorldError as exc:
            if not source or exc.path != self.source:
                raise  # about a value the source gave: it names the source already
            # A key the source did not set, made invalid by one it did (a finer cell_m
            # puts a start inside a wall): the source's doing, said with its values.
            given = ", ".join(f"{t}.{k}={v!r}" for t, vs in tables.items()
                              for k, v in vs.items())
            raise WorldError(source, exc.key, f"{exc.message} (with {given} on "
                             f"{self.source})") from None


# --------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------


def worlds_dir() -> Path:
    """Folder of the bundled worlds: inside the installed wheel, or `worlds/` of a checkout."""
    packed = Path(str(resources.files("robopursuit"))) / "worlds"
    return packed if packed.is_dir() else Path(__file__).resolve().parent.parent / "worlds"


def bundled_worlds() -> dict[str, Path]:
    """The worlds shipped with the package, by name."""
    return {p.stem: p for p in sorted(worlds_dir().glob("*.toml"))}


def resolve_world_path(world: str | Path) -> Path:
    """A bundled world's name or a path to a TOML file → the file's path.

    A bundled world's bare name (``classic``) is the bundled world even when a file or
    folder of that name is in the working directory (a run folder named ``classic`` must
    not hide it); a path to such a file says so with a folder (``./classic``).
    """
    path = Path(world)
    worlds = bundled_worlds()
    if str(world) in worlds and path.name == str(world):  # no folder in it: the bundled one
        return worlds[str(world)]
    if path.suffix == ".toml" or path.exists():
        return path
    raise WorldError(str(world), "", "no such file and no bundled world of that name; "
                     f"bundled worlds are {', '.join(sorted(worlds))}")


def load_world(world: str | Path) -> World:
    """Read, validate and build a world from a bundled name, a TOML path or a generated
    maze's name (``generated:WxH:SEED[:key=value...]``, see `robopursuit.mazes`).

    Raises:
        WorldError: naming the file, table, key (and line) of the first problem found.
    """
    text, source, name = read_world_text(world)
    return parse_world(text, source, default_name=name)


def read_world_text(world: str | Path) -> tuple[str, str, str]:
    """The TOML text of a world named as `load_world` takes it, with the source its
    errors name and its default name: ``(text, source, name)``.

    A generated maze's text is written from its name (the same text in every process);
    its source is the name itself.

    Raises:
        WorldError: an unreadable file, an unknown name or a bad maze name.
    """
    if not isinstance(world, Path) and str(world).startswith("generated:"):
        from robopursuit import mazes  # world data too; imported only when named

        try:
            spec = mazes.parse_maze_name(str(world))
            base = resolve_world_path(mazes.BASE_WORLD)
            return (mazes.maze_toml(spec, base.read_text(encoding="utf-8")), str(world),
                    spec.name)
        except mazes.MazeError as exc:
            raise WorldError(str(world), "", str(exc)) from None
    path = resolve_world_path(world)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise WorldError(str(path), "", "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise WorldError(str(path), "", f"cannot read the file ({exc})") from None
    return text, str(path), path.stem


def parse_world(text: str, source: str = "<string>", default_name: str = "world") -> World:
    """Validate and build a world from TOML text (see `load_world`)."""
    if text.startswith("\ufeff"):
        raise WorldError(source, "", "the file starts with a UTF-8 byte-order mark (BOM), "
                         "which TOML does not allow; save it as UTF-8 without a BOM", 1, 1)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        line, col = (int(m.group(1)), int(m.group(2))) if m else (None, None)
        msg = re.sub(r"\s*\(at line \d+, column \d+\)", "", msg)
        raise WorldError(source, "", f"not valid TOML: {msg}", line, col) from None
    data.setdefault("world", {})
    if isinstance(data["world"], dict):
        data["world"].setdefault("name", default_name)
    return _build(data, source, text)


def world_from_params(params: Mapping[str, Mapping[str, Any]], source: str) -> World:
    """Rebuild a world from its `World.params` as stored in JSON (a run's config.json).

    The tables are validated like a world file's; floats that JSON cannot hold, stored as
    the strings ``"inf"``, ``"-inf"`` or ``"nan"``, are read back as floats.

    Args:
        params: ``{table: {key: value}}``, keyed like `World.params` (``"arena"``,
            ``"controllers.directional"``, ...), the map included.
        source: where the tables come from, named by every error.

    Raises:
        WorldError: naming `source`, the table and key.
    """
    for table, values in params.items():
        if not isinstance(values, Mapping):
            raise WorldError(source, table, "expected a table of keys and values")
    return _build(_unflatten(params_from_json(params)), source, text="")


#: The floats JSON has no literal for, by the spellings read for them: run directories
#: store ``"inf"``, ``"-inf"`` and ``"nan"`` (`params_to_json`); ``--set`` also reads the
#: others (case-insensitively).
NON_FINITE = {"inf": math.inf, "+inf": math.inf, "infinity": math.inf, "-inf": -math.inf,
              "-infinity": -math.inf, "nan": math.nan}


def params_to_json(tables: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """World tables (or overrides) with non-finite floats as ``"inf"``, ``"-inf"``,
    ``"nan"`` strings, so they survive strict JSON; `params_from_json` reads them back."""
    def fix(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return str(v)
        if isinstance(v, list):
            return [fix(x) for x in v]
        return v
    return {t: {k: fix(v) for k, v in table.items()} for t, table in tables.items()}


def params_from_json(tables: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Undo `params_to_json`: ``"inf"``-like strings of float keys become floats again."""
    def back(table: str, key: str, v: Any) -> Any:
        param = SCHEMA.get(table, {}).get(key)
        if param is not None and param.kind == "float" and isinstance(v, str):
            return NON_FINITE.get(v, v)
        return v
    return {t: {k: back(t, k, v) for k, v in table.items()} if isinstance(table, Mapping)
            else table for t, table in tables.items()}


def _line_of(text: str, table: str, key: str) -> int | None:
    """Best-effort line number of `key` inside `[table]` of the TOML text."""
    if not text:
        return None
    current = ""
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        header = re.match(r"^\[\s*([A-Za-z0-9_.\- ]+?)\s*\]", stripped)
        if header:
            current = header.group(1)
            if not key and current == table:
                return number
            continue
        if key and current == table and re.match(rf"^{re.escape(key)}\s*=", stripped):
            return number
    return None


def _unflatten(tables: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, values in tables.items():
        head, _, sub = name.partition(".")
        if sub:
            out.setdefault(head, {})[sub] = dict(values)
        else:
            out[name] = dict(values)
    return out


class _Invalid(Exception):
    """A value that does not fit its `Param` (turned into a `WorldError` by the caller)."""


class _Checker:
    """Validates raw TOML data against SCHEMA, collecting the filled-in tables."""

    def __init__(self, data: dict[str, Any], source: str, text: str,
                 labels: Mapping[tuple[str, str], str] | None = None) -> None:
        self.data, self.source, self.text = data, source, text
        self.labels = labels or {}

    def fail(self, table: str, key: str, message: str) -> WorldError:
        """The error about ``[table] key``, naming where its value came from: the key's
        label (an override's source) when it has one, else the file and line."""
        where = f"{table}.{key}" if key else table
        label = self.labels.get((table, key))
        if label is not None:
            return WorldError(label, where, message)
        return WorldError(self.source, where, message, _line_of(self.text, table, key))

    def tables(self) -> dict[str, dict[str, Any]]:
        flat: dict[str, Any] = {}
        for name, value in self.data.items():
            if name == "controllers" and isinstance(value, dict):
                for sub, sub_value in value.items():
                    flat[f"controllers.{sub}"] = sub_value
            else:
                flat[name] = value
        for name, value in flat.items():
            if name not in SCHEMA:
                known = ", ".join(f"[{t}]" for t in SCHEMA)
                raise self.fail(name, "", f"unknown table; known tables are {known}")
            if not isinstance(value, dict):
                raise self.fail(name, "", "expected a table, e.g. [" + name + "]")
        tables = {name: self.table(name, flat.get(name, {})) for name in SCHEMA}
        for table, key in _unused_user_keys(tables, flat):
            del tables[table][key]
        return {name: values for name, values in tables.items()
                if values or name in flat or name in builtin_schema()}

    def table(self, name: str, raw: dict[str, Any]) -> dict[str, Any]:
        schema = SCHEMA[name]
        for key in raw:
            if key not in schema:
                raise self.fail(name, key, "unknown key; known keys are " + ", ".join(schema))
        return {key: self.value(name, key, param, raw.get(key, param.default))
                for key, param in schema.items()}

    def value(self, table: str, key: str, p: Param, v: Any) -> Any:
        try:
            return self._value(p, v)
        except _Invalid as invalid:
            message = str(invalid) or f"expected {p.expectation()}, got {v!r}"
            raise self.fail(table, key, message) from None

    def _value(self, p: Param, v: Any) -> Any:
        """The validated value; raises `_Invalid` (the caller words the error)."""
        bad = _Invalid()
        if v is None:
            return None
        if p.kind in ("float", "int"):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise bad
            if p.kind == "int" and not isinstance(v, int):
                raise bad
            if isinstance(v, float) and math.isnan(v):
                raise bad
            if p.low is not None and (v < p.low or (p.low_open and v == p.low)):
                raise bad
            if p.high is not None and v > p.high:
                raise bad
            return float(v) if p.kind == "float" else int(v)
        if p.kind == "bool":
            if not isinstance(v, bool):
                raise bad
            return v
        if p.kind == "str":
            if not isinstance(v, str):
                raise bad
            return v
        if p.kind == "choice":
            if v not in p.choices:
                if p.registry is None or not isinstance(v, str):
                    raise bad
                _check_code(p, v, f"expected {p.expectation()}, or a 'module:attr' spec "
                            f"naming your own, got {v!r}")
            return v
        if p.kind == "names":
            if not isinstance(v, list) or not v or not all(isinstance(n, str) for n in v):
                raise bad
            unknown = [n for n in v if n not in p.choices]
            if unknown and p.registry is not None:
                for n in unknown:
                    _check_code(p, n, f"unknown name {n!r}; known names are "
                                + ", ".join(repr(c) for c in p.choices)
                                + " (or a 'module:attr' spec naming your own)")
            elif unknown:
                raise _Invalid(f"unknown name {unknown[0]!r}; known names are "
                               + ", ".join(repr(c) for c in p.choices))
            if len(set(v)) != len(v):
                twice = next(n for n in v if v.count(n) > 1)
                raise _Invalid(f"{twice!r} is listed twice; list each once")
            return list(v)
        if p.kind == "point":
            return self.point(v, bad)
        if p.kind == "points":
            if not isinstance(v, list):
                raise bad
            return [self.point(q, bad) for q in v]
        if p.kind == "segments":
            if not isinstance(v, list) or not all(
                    isinstance(s, list) and len(s) == 4 and all(_finite(c) for c in s)
                    for s in v):
                raise bad
            return [[float(c) for c in s] for s in v]
        if p.kind == "polygons":
            if not isinstance(v, list) or not all(isinstance(poly, list) and len(poly) >= 3
                                                  for poly in v):
                raise bad
            return [[self.point(q, bad) for q in poly] for poly in v]
        raise AssertionError(p.kind)

    @staticmethod
    def point(v: Any, bad: Exception) -> list[float]:
        if not (isinstance(v, list) and len(v) == 2 and all(_finite(c) for c in v)):
            raise bad
        return [float(v[0]), float(v[1])]


def _check_code(p: Param, value: str, unknown: str) -> None:
    """A value of a key that names code and is not a registered name: a ``module:attr``
    spec that imports to something callable (the code is not run), else `_Invalid`."""
    assert p.registry is not None
    if not registry.is_spec(value) and p.registry.family_of(value) is None:
        raise _Invalid(unknown)
    try:
        p.registry.check(value)
    except SpecError as exc:
        raise _Invalid(str(exc)) from None


def _finite(c: Any) -> bool:
    return isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)


def table_budget_bytes() -> float:
    """The map tables' budget: `TABLE_BUDGET_ENV` in MiB, else `DEFAULT_TABLE_BUDGET_MB`.

    Raises:
        WorldError: a value of the variable that is not a number of MiB > 0.
    """
    text = os.environ.get(TABLE_BUDGET_ENV, "").strip()
    if not text:
        return DEFAULT_TABLE_BUDGET_MB * 2**20
    try:
        mb = float(text)
    except ValueError:
        mb = math.nan
    if not (mb > 0):  # also refuses NaN
        raise WorldError(TABLE_BUDGET_ENV, "", f"expected a number of MiB > 0, got {text!r}")
    return mb * 2**20


def table_bytes(free_cells: int) -> float:
    """Peak bytes of the map tables of a world with `free_cells` free cells."""
    return float(free_cells) ** 2 * TABLE_BYTES_PER_CELL_PAIR


def _check_table_budget(check: _Checker, cells: int, cell_m: float, has_map: bool) -> None:
    """Refuse, before anything is built, a grid whose tables would exceed the budget.

    Args:
        check: the world's checker (for the error's file and line).
        cells: grid cells that are not map walls (at least the free cells).
        cell_m: the cell edge.
        has_map: the arena comes from a map (its size is the map's, not width/height).
    """
    budget, need = table_budget_bytes(), table_bytes(cells)
    if need <= budget:
        return
    # Free cells go with 1 / cell², the tables with their square.
    fits = cell_m * (need / budget) ** 0.25
    size = "a smaller map" if has_map else "a smaller arena (width_m, height_m)"
    coarser = ("" if has_map else
               f"a coarser cell_m (>= {math.ceil(fits * 100) / 100:g} m fits here), or ")
    raise check.fail("arena", "cell_m", f"the map tables of this grid ({cells} cells of "
                     f"{cell_m:g} m) would take up to {_size(need)}, more than the budget of "
                     f"{_size(budget)}; choose {coarser}{size}, or raise the budget with the "
                     f"environment variable {TABLE_BUDGET_ENV} (MiB)")


def _size(n_bytes: float) -> str:
    return f"{n_bytes / 2**30:.1f} GiB" if n_bytes >= 2**30 else f"{n_bytes / 2**20:.0f} MiB"


def _check_closed_border(check: _Checker, rows: list[str], width: int) -> None:
    """Refuse a map that is open at its border.

    Berkeley layouts (and the arcade game) may leave a row open at both ends for a
    wrap-around tunnel; here the arena's wall would silently close it, so that the map
    would not mean what it shows. Wrap-around is not implemented (physics, sensing,
    navigation, estimation and rendering would all have to agree on it), so such a map
    is an error naming the row.
    """
    def fail(row: int, where: str, found: str) -> WorldError:
        return check.fail("arena", "map", f"row {row} is open at the {where} border ({found} "
                          "where a wall '%' must be): wrap-around tunnels are not supported; "
                          "close the map's border with '%'")

    for i, r in enumerate(rows):
        if i in (0, len(rows) - 1) and set(r.ljust(width)) != {"%"}:
            col = next(k for k, ch in enumerate(r.ljust(width)) if ch != "%")
            side = "northern" if i == 0 else "southern"
            raise fail(i + 1, side, f"{r.ljust(width)[col]!r} in column {col + 1}")
        if not r.startswith("%"):
            raise fail(i + 1, "western", f"{r[:1]!r} in column 1")
        if len(r) < width:
            raise fail(i + 1, "eastern", f"the row ends at column {len(r)} of {width}")
        if not r.endswith("%"):
            raise fail(i + 1, "eastern", f"{r[-1]!r} in column {width}")


def _build(data: dict[str, Any], source: str, text: str,
           labels: Mapping[tuple[str, str], str] | None = None) -> World:
    check = _Checker(data, source, text, labels)
    t = check.tables()
    a = t["arena"]
    cell = a["cell_m"]

    map_pellets: list[list[float]] = []
    map_power: list[list[float]] = []
    map_evader: list[list[float]] = []
    map_pursuers: list[list[float]] = []
    if a["map"].strip():
        rows = [r for r in a["map"].strip("\n").split("\n")]
        rows = [r.rstrip("\r") for r in rows]
        width = max(len(r) for r in rows)
        for i, r in enumerate(rows):
            bad = set(r) - set(MAP_ALPHABET)
            if bad:
                raise check.fail("arena", "map", f"row {i + 1} has {sorted(bad)!r}; the map "
                                 "alphabet is " + ", ".join(f"{k!r} {v}" for k, v in
                                                            MAP_ALPHABET.items()))
        _check_closed_border(check, rows, width)
        rows = [r.ljust(width) for r in rows]
        ny, nx = len(rows), width
        wall_cells = np.zeros((ny, nx), dtype=bool)
        for r, row in enumerate(rows):
            iy = ny - 1 - r
            for ix, ch in enumerate(row):
                centre = [(ix + 0.5) * cell, (iy + 0.5) * cell]
                if ch == "%":
                    wall_cells[iy, ix] = True
                elif ch == ".":
                    map_pellets.append(centre)
                elif ch == "o":
                    map_power.append(centre)
                elif ch == "P":
                    map_evader.append(centre)
                elif ch == "G":
                    map_pursuers.append(centre)
        width_m, height_m = nx * cell, ny * cell
        _check_table_budget(check, int(wall_cells.size - wall_cells.sum()), cell, True)
        if a["width_m"] or a["height_m"]:
            raise check.fail("arena", "width_m", "leave width_m and height_m out when a map "
                             "is given: the map sets the arena's size")
    else:
        width_m, height_m = a["width_m"], a["height_m"]
        if width_m <= 0 or height_m <= 0:
            raise check.fail("arena", "width_m" if width_m <= 0 else "height_m",
                             "expected a number > 0 (or give a `map`)")
        nx, ny = max(1, math.ceil(width_m / cell - 1e-9)), max(1, math.ceil(height_m / cell - 1e-9))
        _check_table_budget(check, nx * ny, cell, False)  # before the grid is allocated
        wall_cells = np.zeros((ny, nx), dtype=bool)

    # Robots --------------------------------------------------------------------------
    robots: list[RobotSpec] = []
    pt, ev = t["pursuers"], t["evader"]
    starts = pt["starts"] or map_pursuers
    count = pt["count"] if pt["count"] >= 0 else len(starts)
    cap = int(SCHEMA["pursuers"]["count"].high or 0)
    if count > cap:
        raise check.fail("pursuers", "starts" if pt["starts"] else "map",
                         f"{count} pursuer starts, but the game takes at most {cap} pursuers "
                         f"(set [pursuers] count <= {cap} to use the first ones)")
    if count > len(starts):
        raise check.fail("pursuers", "count", f"{count} pursuers but only {len(starts)} starts "
                         "(give `starts` or put more `G` in the map)")
    if count == 0:
        raise check.fail("pursuers", "count" if pt["count"] == 0 else "starts",
                         "the game needs at least one pursuer: give `starts` or put a `G` "
                         "in the map")
    for k in range(count):
        robots.append(RobotSpec(f"pursuer_{k}", "pursuer", pt["radius_m"], pt["mass_kg"],
                                pt["max_speed_mps"], pt["max_force_n"],
                                (starts[k][0], starts[k][1]), pt["controller"]))
    evader_start = ev["start"] or (map_evader[0] if len(map_evader) == 1 else None)
    if evader_start is None:
        raise check.fail("evader", "start", "no evader start: give [evader] start = [x, y] "
                         "or put exactly one `P` in the map"
                         + (f" (the map has {len(map_evader)})" if map_evader else ""))
    robots.append(RobotSpec("evader", "evader", ev["radius_m"], ev["mass_kg"],
                            ev["max_speed_mps"], ev["max_force_n"],
                            (evader_start[0], evader_start[1]), ev["controller"]))

    # Geometry -------------------------------------------------------------------------
    segments = np.array(a["walls"], dtype=float).reshape(-1, 4)
    obstacles = tuple(np.array(poly, dtype=float) for poly in a["obstacles"])
    for i, poly in enumerate(obstacles):
        if not _is_convex(poly):
            raise check.fail("arena", "obstacles", f"obstacle {i + 1} is not a convex polygon "
                             "with non-zero area (split it into convex parts)")
    boxes = _merge_cells(wall_cells, cell)
    r_max = max(r.radius_m for r in robots)
    blocked = _occupancy(wall_cells, cell, width_m, height_m, segments, a["wall_thickness_m"],
                         obstacles, r_max)
    if blocked.all():
        raise check.fail("arena", "", "no free cell: every grid cell is a wall or too close to one")
    sight = np.concatenate([_cell_edges(wall_cells, cell), segments,
                            *[np.concatenate([poly, np.roll(poly, -1, axis=0)], axis=1)
                              for poly in obstacles]]).reshape(-1, 4)

    starts_m = np.array([r.start_m for r in robots])
    clearance = _clearance(starts_m, width_m, height_m, segments, a['wall_thickness_m'],
                           boxes, obstacles)
    for r, c in zip(robots, clearance, strict=True):
        if c < r.radius_m - 1e-9:
            table, key = ("evader", "start") if r.role == "evader" else ("pursuers", "starts")
            raise check.fail(table, key, f"{r.name} starts at ({r.start_m[0]:g}, "
                             f"{r.start_m[1]:g}), inside or touching a wall (clearance "
                             f"{c:.3g} m < radius {r.radius_m:g} m)")
    for i in range(len(robots)):
        for j in range(i + 1, len(robots)):
            d = float(np.hypot(*(starts_m[i] - starts_m[j])))
            if d < robots[i].radius_m + robots[j].radius_m:
                table = "evader" if "evader" in (robots[i].role, robots[j].role) else "pursuers"
                raise check.fail(table, "start" if table == "evader" else "starts",
                                 f"{robots[i].name} and {robots[j].name} start overlapping "
                                 f"({d:.3g} m apart, radii sum "
                                 f"{robots[i].radius_m + robots[j].radius_m:g} m)")

    pellets = np.array(map_pellets + a["pellets"], dtype=float).reshape(-1, 2)
    power = np.array(map_power + a["power_pellets"], dtype=float).reshape(-1, 2)
    for key, pts in (("pellets", pellets), ("power_pellets", power)):
        inside = _clearance(pts, width_m, height_m, segments, a["wall_thickness_m"], boxes,
                            obstacles) < 0
        if inside.any():
            k = int(np.argmax(inside))
            raise check.fail("arena", key, f"pellet at ({pts[k, 0]:g}, {pts[k, 1]:g}) lies "
                             "inside a wall or outside the arena")
    if len(pellets) == 0:
        raise check.fail("arena", "pellets", "no pellets: the evader needs something to "
                         "collect (`.` in the map or `pellets = [[x, y], ...]`; power "
                         "pellets alone do not make a board to clear)")

    _check_playable(check, robots, blocked, cell, pellets, power, pure_maze=bool(
        wall_cells.any() and not segments.size and not obstacles))

    arena = Arena(width_m, height_m, cell, _frozen(blocked), _frozen(boxes), _frozen(segments),
                  a["wall_thickness_m"], tuple(_frozen(p) for p in obstacles), _frozen(sight),
                  _frozen(pellets), _frozen(power))
    world = World(
        name=t["world"]["name"] or "world", description=t["world"]["description"],
        source=source, seed=t["world"]["seed"], arena=arena, robots=tuple(robots),
        sensor=SensorSpec(**t["sensor"]), physics=PhysicsSpec(**t["physics"]),
        game=GameSpec(**t["game"]), params=t)
    _check_step_budget(check, world)
    return world


def step_budget() -> int:
    """The physics steps an episode may take: `STEP_BUDGET_ENV`, else
    `DEFAULT_STEP_BUDGET`.

    Raises:
        WorldError: a value of the variable that is not a whole number > 0.
    """
    text = os.environ.get(STEP_BUDGET_ENV, "").strip()
    if not text:
        return DEFAULT_STEP_BUDGET
    try:
        steps = int(float(text)) if math.isfinite(float(text)) else 0
    except ValueError:
        steps = 0
    if steps < 1:
        raise WorldError(STEP_BUDGET_ENV, "", f"expected a whole number of steps > 0, got "
                         f"{text!r}")
    return steps


def episode_physics_steps(world: World) -> int:
    """Physics steps of an episode that runs to the time limit: control steps
    (time_limit_s / control_dt_s, rounded up) × substeps."""
    return math.ceil(world.game.time_limit_s / world.physics.control_dt_s - 1e-9) \
        * world.substeps


def _check_step_budget(check: _Checker, world: World) -> None:
    """Refuse, before anything runs, a world whose episode could take more physics steps
    than `step_budget` (a tiny control step, a huge time limit or substeps), naming the
    key that was changed (an override's, else the control step) and the figure."""
    budget, need = step_budget(), episode_physics_steps(world)
    if need <= budget:
        return
    keys = [("physics", "control_dt_s"), ("game", "time_limit_s"), ("physics", "substeps")]
    table, key = next((k for k in keys if k in check.labels), keys[0])
    raise check.fail(table, key, f"an episode could take {need:,} physics steps "
                     f"(time_limit_s {world.game.time_limit_s:g} s / control_dt_s "
                     f"{world.physics.control_dt_s:g} s × {world.substeps} substeps), more "
                     f"than the budget of {budget:,}; choose a longer control step, a "
                     f"shorter time limit or fewer substeps, or raise the budget with the "
                     f"environment variable {STEP_BUDGET_ENV}")


def _check_playable(check: _Checker, robots: list[RobotSpec], blocked: np.ndarray, cell: float,
                    pellets: np.ndarray, power: np.ndarray, pure_maze: bool) -> None:
    """Refuse a world that can never be played as meant; warn where its author may mean it.

    On the navigation grid (4-connected free cells, which is where robots go):

    * a robot wider than the maze's one-cell passages: error (it would stick in them);
    * a pellet the evader cannot reach: error (the board can never be cleared);
    * a power pellet the evader cannot reach, or pursuers that cannot reach the evader
      (even all of them: then nobody can ever capture it): `WorldWarning`, since a
      world built to test one rule alone may mean it.
    """
    if pure_maze:
        # The grid of a pure maze is its map, whatever the robots' size: a cell with walls
        # on two opposite sides is a passage one cell wide.
        walls = np.pad(blocked, 1, constant_values=True)
        free = ~walls[1:-1, 1:-1]
        narrow = free & ((walls[:-2, 1:-1] & walls[2:, 1:-1])
                         | (walls[1:-1, :-2] & walls[1:-1, 2:]))
        widest = max(robots, key=lambda r: r.radius_m)
        if narrow.any() and 2 * widest.radius_m >= cell:
            table = "evader" if widest.role == "evader" else "pursuers"
            raise check.fail(table, "radius_m", f"{widest.name} is {2 * widest.radius_m:g} m "
                             f"wide and the map has passages one cell ({cell:g} m) wide: it "
                             f"would stick in them; choose radius_m < {cell / 2:g} (or a "
                             "larger cell_m)")
    ny, nx = blocked.shape

    def cells(points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The free cell (iy, ix) of each point: its own, or for a point in a blocked cell
        (near a wall in an open arena) the nearest free one, as `NavigationGrid.cell_of`
        has it."""
        pts = np.asarray(points_m, dtype=float).reshape(-1, 2)
        ix = np.clip((pts[:, 0] / cell).astype(np.int64), 0, nx - 1)
        iy = np.clip((pts[:, 1] / cell).astype(np.int64), 0, ny - 1)
        if blocked[iy, ix].any():
            # Rare (no bundled world has such a point), and scipy takes ~0.3 s to import:
            # loading a world imports it only then.
            from scipy import ndimage

            _, (near_y, near_x) = ndimage.distance_transform_edt(blocked, return_indices=True)
            iy, ix = near_y[iy, ix], near_x[iy, ix]
        return iy, ix

    evader = next(r for r in robots if r.role == "evader")
    (home_y,), (home_x,) = cells(np.array([evader.start_m]))
    reach = _reachable(~blocked, int(home_y), int(home_x))

    def connected(points_m: np.ndarray) -> np.ndarray:
        """Whether each point's free cell is connected to the evader's start."""
        return reach[cells(points_m)]

    why = (f"walled off from the evader's start on the {cell:g} m navigation grid (a passage "
           "narrower than the robots counts as a wall)")
    away = np.flatnonzero(~connected(pellets))
    if away.size:
        k = int(away[0])
        raise check.fail("arena", "pellets", f"pellet at ({pellets[k, 0]:g}, {pellets[k, 1]:g})"
                         f" cannot be reached: {why}, so the board can never be cleared"
                         + (f"; so are {away.size - 1} more" if away.size > 1 else ""))
    cut_off = [f"power pellet at ({x:g}, {y:g})" for (x, y), g in
               zip(power.tolist(), connected(power), strict=True) if not g]
    pursuers = [r for r in robots if r.role == "pursuer"]
    starts = connected(np.array([r.start_m for r in pursuers]))
    cut_off += [r.name for r, g in zip(pursuers, starts, strict=True) if not g]
    if cut_off:
        table, key = (("arena", "power_pellets") if cut_off[0].startswith("power")
                      else ("pursuers", "starts"))
        warnings.warn(str(check.fail(table, key, f"{', '.join(cut_off)} can never reach or "
                                     f"be reached by the evader: {why}")), WorldWarning,
                      stacklevel=2)


def _reachable(free: np.ndarray, iy: int, ix: int) -> np.ndarray:
    """The free cells 4-connected to cell (iy, ix) through free cells (a flood fill; the
    connectivity of `scipy.ndimage.label`'s default, which the navigation grid moves by).

    Args:
        free: (ny, nx) bool, True for a free cell.
        iy, ix: the start cell (a free one).

    Returns:
        (ny, nx) bool.
    """
    ny, nx = free.shape
    reached = np.zeros_like(free, dtype=bool)
    reached[iy, ix] = True
    todo = [(iy, ix)]
    while todo:
        y, x = todo.pop()
        for v, u in ((y - 1, x), (y + 1, x), (y, x - 1), (y, x + 1)):
            if 0 <= v < ny and 0 <= u < nx and free[v, u] and not reached[v, u]:
                reached[v, u] = True
                todo.append((v, u))
    return reached


def clearance_m(arena: Arena, points_m: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest solid (border, wall, obstacle); negative
    inside one. A robot of radius r at p is clear of every wall iff clearance >= r.

    Args:
        arena: the arena.
        points_m: (M, 2) points.

    Returns:
        (M,) signed clearances in metres.
    """
    return _clearance(np.asarray(points_m, dtype=float).reshape(-1, 2), arena.width_m,
                      arena.height_m, arena.wall_segments_m, arena.wall_thickness_m,
                      arena.wall_boxes_m, arena.obstacles_m)


def _clearance(points: np.ndarray, width_m: float, height_m: float, segments: np.ndarray,
               thickness: float, boxes: np.ndarray, obstacles: tuple[np.ndarray, ...]
               ) -> np.ndarray:
    return np.minimum.reduce([
        points[:, 0], width_m - points[:, 0], points[:, 1], height_m - points[:, 1],
        distance_to_segments(points, segments) - thickness / 2,
        _box_distance(points, boxes),
        *[np.where(point_in_polygon(points, poly), -1.0,
                   distance_to_segments(points, np.concatenate(
                       [poly, np.roll(poly, -1, axis=0)], axis=1))) for poly in obstacles],
    ])


def _is_convex(poly: np.ndarray) -> bool:
    d1 = np.roll(poly, -1, axis=0) - poly
    d2 = np.roll(d1, -1, axis=0)
    cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    return bool((cross > 1e-12).all() or (cross < -1e-12).all())


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs of True in a 1-D bool array, as half-open (start, stop) pairs."""
    padded = np.concatenate([[False], flags, [False]]).astype(np.int8)
    changes = np.flatnonzero(np.diff(padded))
    return list(zip(changes[::2].tolist(), changes[1::2].tolist(), strict=True))


def _merge_cells(cells: np.ndarray, cell: float) -> np.ndarray:
    """Cover wall cells with few rectangles: row runs, merged upwards when identical."""
    ny = cells.shape[0]
    boxes: list[list[float]] = []
    open_runs: dict[tuple[int, int], int] = {}  # (ix0, ix1) -> iy0 of the open box
    for iy in range(ny + 1):
        runs = set(_runs(cells[iy])) if iy < ny else set()
        for run in list(open_runs):
            if run not in runs:
                iy0 = open_runs.pop(run)
                boxes.append([run[0] * cell, iy0 * cell, run[1] * cell, iy * cell])
        for run in runs:
            open_runs.setdefault(run, iy)
    return np.array(boxes, dtype=float).reshape(-1, 4)


def _cell_edges(cells: np.ndarray, cell: float) -> np.ndarray:
    """The boundary between wall and free cells, merged into maximal straight edges."""
    padded = np.pad(cells, 1, constant_values=True)  # outside the map counts as wall
    horiz = padded[1:, 1:-1] != padded[:-1, 1:-1]  # (ny+1, nx): y = iy between rows
    vert = padded[1:-1, 1:] != padded[1:-1, :-1]  # (ny, nx+1): x = ix between columns
    edges = [[a * cell, iy * cell, b * cell, iy * cell]
             for iy in range(horiz.shape[0]) for a, b in _runs(horiz[iy])]
    edges += [[ix * cell, a * cell, ix * cell, b * cell]
              for ix in range(vert.shape[1]) for a, b in _runs(vert[:, ix])]
    return np.array(edges, dtype=float).reshape(-1, 4)


def _box_distance(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Distance from points to the nearest box (negative inside)."""
    if boxes.shape[0] == 0:
        return np.full(points.shape[0], np.inf)
    cx = (boxes[None, :, 0] + boxes[None, :, 2]) / 2
    cy = (boxes[None, :, 1] + boxes[None, :, 3]) / 2
    hx = (boxes[None, :, 2] - boxes[None, :, 0]) / 2
    hy = (boxes[None, :, 3] - boxes[None, :, 1]) / 2
    qx = np.abs(points[:, None, 0] - cx) - hx
    qy = np.abs(points[:, None, 1] - cy) - hy
    outside = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0))
    inside = np.minimum(np.maximum(qx, qy), 0)
    return (outside + inside).min(axis=1)


def _occupancy(wall_cells: np.ndarray, cell: float, width_m: float, height_m: float,
               segments: np.ndarray, thickness: float, obstacles: tuple[np.ndarray, ...],
               r_max: float) -> np.ndarray:
    """Blocked cells: map walls, or cells whose centre no robot centre can reach."""
    ny, nx = wall_cells.shape
    if wall_cells.any() and not segments.size and not obstacles:
        return wall_cells.copy()  # a pure maze: the map is the grid
    iy, ix = np.mgrid[0:ny, 0:nx]
    centres = np.stack([(ix.ravel() + 0.5) * cell, (iy.ravel() + 0.5) * cell], axis=1)
    clearance = np.minimum.reduce([
        centres[:, 0], width_m - centres[:, 0], centres[:, 1], height_m - centres[:, 1],
        distance_to_segments(centres, segments) - thickness / 2,
        *[np.where(point_in_polygon(centres, poly), -1.0, distance_to_segments(
            centres, np.concatenate([poly, np.roll(poly, -1, axis=0)], axis=1)))
          for poly in obstacles],
    ])
    return wall_cells | (clearance < r_max).reshape(ny, nx)


__all__ = [
    "NON_FINITE",
    "SCHEMA",
    "Arena",
    "GameSpec",
    "Param",
    "PhysicsSpec",
    "RobotSpec",
    "SensorSpec",
    "World",
    "WorldError",
    "WorldWarning",
    "builtin_schema",
    "bundled_worlds",
    "load_world",
    "params_from_json",
    "params_to_json",
    "parse_world",
    "read_world_text",
    "resolve_world_path",
    "world_from_params",
    "worlds_dir",
]
