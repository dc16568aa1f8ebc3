"""Stage 0 — the validated world: checked tables, a compiled map and robots → a `World`.

`load_world`, `parse_world` and `world_from_params` are the ways in; each ends in `_build`,
which runs the rooms in order: validation (`robopursuit.world.validation`), the map
(`robopursuit.world.maps`), the robots, and last the step budget.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from robopursuit.world.errors import WorldError
from robopursuit.world.maps import MapLayout, compile_arena, read_map
from robopursuit.world.parsing import params_from_json, parse_toml, read_world_text, unflatten
from robopursuit.world.schema import SCHEMA, SUBSTEP_TRAVEL_RADII
from robopursuit.world.spec import Arena, GameSpec, PhysicsSpec, RobotSpec, SensorSpec
from robopursuit.world.validation import Checker, check_step_budget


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
            return _build(unflatten(merged), self.source, text="", labels=labels)
        except WorldError as exc:
            if not source or exc.path != self.source:
                raise  # about a value the source gave: it names the source already
            # A key the source did not set, made invalid by one it did (a finer cell_m
            # puts a start inside a wall): the source's doing, said with its values.
            given = ", ".join(f"{t}.{k}={v!r}" for t, vs in tables.items()
                              for k, v in vs.items())
            raise WorldError(source, exc.key, f"{exc.message} (with {given} on "
                             f"{self.source})") from None




def load_world(world: str | Path) -> World:
    """Read, validate and build a world from a bundled name, a TOML path or a generated
    maze's name (``generated:WxH:SEED[:key=value...]``, see `robopursuit.mazes`).

    Raises:
        WorldError: naming the file, table, key (and line) of the first problem found.
    """
    text, source, name = read_world_text(world)
    return parse_world(text, source, default_name=name)



def parse_world(text: str, source: str = "<string>", default_name: str = "world") -> World:
    """Validate and build a world from TOML text (see `load_world`)."""
    return _build(parse_toml(text, source, default_name), source, text)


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
    return _build(unflatten(params_from_json(params)), source, text="")



def _build(data: dict[str, Any], source: str, text: str,
           labels: Mapping[tuple[str, str], str] | None = None) -> World:
    """The world of raw tables `data` from `source` (its TOML `text`, "" when none; the
    `labels` of values given elsewhere, see `Checker`)."""
    check = Checker(data, source, text, labels)
    t = check.tables()
    layout = read_map(check, t["arena"])
    robots = _robots(check, t["pursuers"], t["evader"], layout)
    arena = compile_arena(check, t["arena"], layout, robots)
    world = World(
        name=t["world"]["name"] or "world", description=t["world"]["description"],
        source=source, seed=t["world"]["seed"], arena=arena, robots=tuple(robots),
        sensor=SensorSpec(**t["sensor"]), physics=PhysicsSpec(**t["physics"]),
        game=GameSpec(**t["game"]), params=t)
    check_step_budget(check, world)
    return world


def _robots(check: Checker, pt: Mapping[str, Any], ev: Mapping[str, Any], layout: MapLayout
            ) -> list[RobotSpec]:
    """The pursuers (``pursuer_0``, ...) then the evader, from the validated
    ``[pursuers]`` and ``[evader]`` tables and the map's starts."""
    starts = pt["starts"] or layout.pursuer_starts_m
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
    robots = [RobotSpec(f"pursuer_{k}", "pursuer", pt["radius_m"], pt["mass_kg"],
                        pt["max_speed_mps"], pt["max_force_n"],
                        (starts[k][0], starts[k][1]), pt["controller"]) for k in range(count)]
    map_evader = layout.evader_starts_m
    evader_start = ev["start"] or (map_evader[0] if len(map_evader) == 1 else None)
    if evader_start is None:
        raise check.fail("evader", "start", "no evader start: give [evader] start = [x, y] "
                         "or put exactly one `P` in the map"
                         + (f" (the map has {len(map_evader)})" if map_evader else ""))
    robots.append(RobotSpec("evader", "evader", ev["radius_m"], ev["mass_kg"],
                            ev["max_speed_mps"], ev["max_force_n"],
                            (evader_start[0], evader_start[1]), ev["controller"]))
    return robots
