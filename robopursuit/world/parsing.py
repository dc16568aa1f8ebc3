"""Stage 0 — reading world files: a world's name or path → its TOML text → raw tables.

Where the bundled worlds are, how a name becomes a file (or, for ``generated:`` names, a
maze's text, `robopursuit.mazes`), TOML decoding with errors that give the line and
column, and the JSON form of validated tables that run directories store. Nothing here
checks a value against the schema (`robopursuit.world.validation` does).
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from robopursuit.world.errors import WorldError
from robopursuit.world.schema import SCHEMA


def worlds_dir() -> Path:
    """Folder of the bundled worlds: inside the installed wheel, or `worlds/` of a checkout."""
    packed = Path(str(resources.files("robopursuit"))) / "worlds"
    return packed if packed.is_dir() else Path(__file__).resolve().parents[2] / "worlds"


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


def parse_toml(text: str, source: str = "<string>", default_name: str = "world"
               ) -> dict[str, Any]:
    """TOML text → its raw tables, ``[world] name`` filled in with `default_name` when the
    file has none (the values are not checked yet).

    Raises:
        WorldError: a byte-order mark or text that is not TOML, with line and column.
    """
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
    return data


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



def line_of(text: str, table: str, key: str) -> int | None:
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


def unflatten(tables: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """Flat tables (``"controllers.directional"``) → nested ones, as TOML reads them."""
    out: dict[str, Any] = {}
    for name, values in tables.items():
        head, _, sub = name.partition(".")
        if sub:
            out.setdefault(head, {})[sub] = dict(values)
        else:
            out[name] = dict(values)
    return out

