"""Stage 0 — world spec: a TOML file becomes a validated, immutable `World`.

Every parameter of a run lives in the world file. `SCHEMA` is the single source of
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

The package's rooms, each with one job, in the order a file goes through them:

| module | job |
|---|---|
| `schema` | `SCHEMA`: every table and key, its type, range, default and meaning |
| `parsing` | a name or path → TOML text → raw tables; the JSON form of tables |
| `validation` | raw tables → checked tables; the map-table and step budgets |
| `maps` | an ASCII map and the arena's tables → an `Arena`; playability |
| `spec`, `build` | the parts of a `World`, and the `World` built from the rooms above |
| `errors` | `WorldError`, `WorldWarning` |

Every public name is importable from ``robopursuit.world`` itself, as before the split.
"""

from __future__ import annotations

from robopursuit.registry import Param
from robopursuit.world.build import World, load_world, parse_world, world_from_params
from robopursuit.world.errors import WorldError, WorldWarning
from robopursuit.world.maps import clearance_m
from robopursuit.world.parsing import (
    NON_FINITE,
    bundled_worlds,
    params_from_json,
    params_to_json,
    read_world_text,
    resolve_world_path,
    worlds_dir,
)
from robopursuit.world.schema import (
    DEFAULT_STEP_BUDGET,
    DEFAULT_TABLE_BUDGET_MB,
    ESTIMATORS,
    EVADER_BEHAVIORS,
    EVADER_CONTROLLERS,
    MAP_ALPHABET,
    PURSUER_BEHAVIORS,
    PURSUER_CONTROLLERS,
    SCHEMA,
    STEP_BUDGET_ENV,
    SUBSTEP_TRAVEL_RADII,
    TABLE_BUDGET_ENV,
    TABLE_BYTES_PER_CELL_PAIR,
    Role,
    builtin_schema,
)
from robopursuit.world.spec import Arena, GameSpec, PhysicsSpec, RobotSpec, SensorSpec
from robopursuit.world.validation import (
    episode_physics_steps,
    step_budget,
    table_budget_bytes,
    table_bytes,
)

__all__ = [
    "DEFAULT_STEP_BUDGET",
    "DEFAULT_TABLE_BUDGET_MB",
    "ESTIMATORS",
    "EVADER_BEHAVIORS",
    "EVADER_CONTROLLERS",
    "MAP_ALPHABET",
    "NON_FINITE",
    "PURSUER_BEHAVIORS",
    "PURSUER_CONTROLLERS",
    "SCHEMA",
    "STEP_BUDGET_ENV",
    "SUBSTEP_TRAVEL_RADII",
    "TABLE_BUDGET_ENV",
    "TABLE_BYTES_PER_CELL_PAIR",
    "Arena",
    "GameSpec",
    "Param",
    "PhysicsSpec",
    "RobotSpec",
    "Role",
    "SensorSpec",
    "World",
    "WorldError",
    "WorldWarning",
    "builtin_schema",
    "bundled_worlds",
    "clearance_m",
    "episode_physics_steps",
    "load_world",
    "params_from_json",
    "params_to_json",
    "parse_world",
    "read_world_text",
    "resolve_world_path",
    "step_budget",
    "table_budget_bytes",
    "table_bytes",
    "world_from_params",
    "worlds_dir",
]
