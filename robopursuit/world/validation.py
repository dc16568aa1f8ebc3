"""Stage 0 — validation: raw TOML tables → checked tables, defaults filled in.

Every value is checked against its `Param` in `SCHEMA` (type, range, the names a key that
picks code takes, a ``module:attr`` spec importing to something callable), and the budgets
that keep a world from exhausting the machine are enforced before anything is built: the
map tables' memory (`TABLE_BUDGET_ENV`) and the physics steps of an episode
(`STEP_BUDGET_ENV`). Every problem is one `WorldError` naming the file (or the override's
source), the table and key, and the line where it can be found.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from robopursuit import registry
from robopursuit.registry import Param, SpecError
from robopursuit.world.errors import WorldError
from robopursuit.world.parsing import line_of
from robopursuit.world.schema import (
    DEFAULT_STEP_BUDGET,
    DEFAULT_TABLE_BUDGET_MB,
    SCHEMA,
    STEP_BUDGET_ENV,
    TABLE_BUDGET_ENV,
    TABLE_BYTES_PER_CELL_PAIR,
    builtin_schema,
    unused_user_keys,
)

if TYPE_CHECKING:
    from robopursuit.world.build import World


class _Invalid(Exception):
    """A value that does not fit its `Param` (turned into a `WorldError` by the caller)."""


class Checker:
    """Validates raw TOML data against SCHEMA, collecting the filled-in tables.

    Args:
        data: the raw tables, as TOML reads them (``controllers`` nested).
        source: the file (or ``"<string>"``) errors name.
        text: the file's TOML text, for the line of an error ("" when there is none).
        labels: ``{(table, key): source}`` of values given elsewhere (an override's
            source), which errors about them name instead of the file.
    """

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
        return WorldError(self.source, where, message, line_of(self.text, table, key))

    def tables(self) -> dict[str, dict[str, Any]]:
        """Every table of the schema, validated, defaults filled in, keyed like
        `World.params` (``"controllers.directional"`` flat)."""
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
        for table, key in unused_user_keys(tables, flat):
            del tables[table][key]
        return {name: values for name, values in tables.items()
                if values or name in flat or name in builtin_schema()}

    def table(self, name: str, raw: dict[str, Any]) -> dict[str, Any]:
        """One table validated, its defaults filled in."""
        schema = SCHEMA[name]
        for key in raw:
            if key not in schema:
                raise self.fail(name, key, "unknown key; known keys are " + ", ".join(schema))
        return {key: self.value(name, key, param, raw.get(key, param.default))
                for key, param in schema.items()}

    def value(self, table: str, key: str, p: Param, v: Any) -> Any:
        """One value validated (``None`` stays ``None``: a key with no default)."""
        if v is None:
            return None
        try:
            return _KINDS[p.kind](p, v)
        except _Invalid as invalid:
            message = str(invalid) or f"expected {p.expectation()}, got {v!r}"
            raise self.fail(table, key, message) from None


# Each kind's check returns the validated value or raises `_Invalid`: without a message
# when the caller's "expected ..., got ..." says it, with one when more is known.


def _number(p: Param, v: Any) -> float | int:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _Invalid
    if p.kind == "int" and not isinstance(v, int):
        raise _Invalid
    if isinstance(v, float) and math.isnan(v):
        raise _Invalid
    if p.low is not None and (v < p.low or (p.low_open and v == p.low)):
        raise _Invalid
    if p.high is not None and v > p.high:
        raise _Invalid
    return float(v) if p.kind == "float" else int(v)


def _of_type(kind: type) -> Callable[[Param, Any], Any]:
    def check(p: Param, v: Any) -> Any:
        if not isinstance(v, kind):
            raise _Invalid
        return v
    return check


def _choice(p: Param, v: Any) -> Any:
    if v not in p.choices:
        if p.registry is None or not isinstance(v, str):
            raise _Invalid
        _check_code(p, v, f"expected {p.expectation()}, or a 'module:attr' spec naming your "
                    f"own, got {v!r}")
    return v


def _names(p: Param, v: Any) -> list[str]:
    if not isinstance(v, list) or not v or not all(isinstance(n, str) for n in v):
        raise _Invalid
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


def _point(v: Any) -> list[float]:
    if not (isinstance(v, list) and len(v) == 2 and all(_finite(c) for c in v)):
        raise _Invalid
    return [float(v[0]), float(v[1])]


def _points(p: Param, v: Any) -> list[list[float]]:
    if not isinstance(v, list):
        raise _Invalid
    return [_point(q) for q in v]


def _segments(p: Param, v: Any) -> list[list[float]]:
    if not isinstance(v, list) or not all(
            isinstance(s, list) and len(s) == 4 and all(_finite(c) for c in s) for s in v):
        raise _Invalid
    return [[float(c) for c in s] for s in v]


def _polygons(p: Param, v: Any) -> list[list[list[float]]]:
    if not isinstance(v, list) or not all(isinstance(poly, list) and len(poly) >= 3
                                          for poly in v):
        raise _Invalid
    return [[_point(q) for q in poly] for poly in v]


#: The check of each `Param.kind`.
_KINDS: dict[str, Callable[[Param, Any], Any]] = {
    "float": _number, "int": _number, "bool": _of_type(bool), "str": _of_type(str),
    "choice": _choice, "names": _names, "point": lambda p, v: _point(v), "points": _points,
    "segments": _segments, "polygons": _polygons,
}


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


def check_table_budget(check: Checker, cells: int, cell_m: float, has_map: bool) -> None:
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


def check_step_budget(check: Checker, world: World) -> None:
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

