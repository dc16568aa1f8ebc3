"""Stage 0 — the world schema: every table and key a world file may hold.

`SCHEMA` is the single source of truth for each field's type, allowed range, default and
meaning; the documentation's reference table is generated from it (`robopursuit worlds
--schema`). It is assembled from this module's own tables and the registries'
(`robopursuit.registry`): a key that picks code lists the registered names and also takes
a ``module:attr`` spec, and each registered entry brings the keys it reads.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterator, Mapping
from typing import Any, Literal

from robopursuit import registry
from robopursuit.registry import Param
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


def unused_user_keys(tables: dict[str, dict[str, Any]], raw: Mapping[str, Mapping[str, Any]]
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

