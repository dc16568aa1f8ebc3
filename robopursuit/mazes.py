"""Generated mazes: Berkeley-style Pac-Man maps from a seed and a size (world data, stage 0).

Input: a `MazeSpec` (width and height in map cells, a seed, and the maze's options), or
its name ``generated:WxH:SEED[:key=value...]``. Output: the map rows (`maze_rows`) and a
complete world file's TOML text (`maze_toml`), which `robopursuit.world.load_world`
validates like any other world file. Nothing here imports the control loop.

The maze is laid out on a *lattice*: corridor columns (and rows) `corridor` cells wide
alternate with wall columns one cell wide, inside a wall border; lattice nodes are where
a corridor column meets a corridor row. A random spanning tree of the nodes (the growing
tree algorithm, half newest and half random cell) makes a perfect maze; mirrored about
the vertical axis when `symmetric` (as the Berkeley layouts are). Then, as in the
Berkeley layouts:

* a pursuer house in the middle: a walled room with the `G` starts, a door in its top
  wall and an open ring corridor around it (so the house never cuts the maze apart);
* braiding: each dead end is opened into a neighbour with probability `braid` (1: no
  dead end left), and each remaining inner wall between two nodes with probability
  `loops`;
* pellets on every free cell outside the house, `power` power pellets at the corners,
  the evader start `P` in the bottom corridor nearest the middle.

Cells the lattice leaves over (a width it does not divide) widen the middle column (a
wider centre corridor or a thicker centre wall; symmetric and not) and thicken the
bottom border.

Determinism: the only randomness is one `numpy.random.Generator(PCG64(SeedSequence(...)))`
whose entropy is the size and the seed (never Python's `hash()`), drawn in a fixed order,
so a name gives the same map and the same TOML text, bit for bit, in every process.

Every setting other than the map comes from the bundled ``classic`` world's file, with
`GENERATED_DEFAULTS` applied on top (the defaults chosen on generated mazes; see
docs/drafts/mazes.md).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, fields, replace

import numpy as np

#: Prefix of a generated world's name: ``generated:WxH:SEED[:key=value...]``.
PREFIX = "generated:"

#: Stream tag mixed into the seed entropy, so a maze's draws never coincide with another
#: stage's stream seeded with the same numbers.
_STREAM = 0x6D617A65  # "maze"

#: The world file whose non-map settings every generated world takes.
BASE_WORLD = "classic"

#: World-file values a generated world sets over `BASE_WORLD`'s: ``{(table, key): value}``.
#: Chosen by measuring every estimator on 20 generated mazes, 12x7 to 32x32, 20 episodes
#: each (tools/maze_defaults.py; docs/drafts/mazes.md): with `particle` beliefs the default
#: robots score as with true beliefs on average (-170 against -165; held out -161 against
#: -173) and capture in >= 95 % of the episodes on every maze but 12x7's single loop, where
#: true beliefs do not either (0 %); `ukf`'s beliefs lose the evader on the large mazes
#: (capture 65-85 % on 28x27 and 32x32, mean score +370).
GENERATED_DEFAULTS: dict[tuple[str, str], object] = {("estimation", "method"): "particle"}

#: Smallest and largest map size accepted (cells); the smallest holds a house of four.
MIN_WIDTH, MIN_HEIGHT = 12, 7
MAX_SIDE = 200


class MazeError(ValueError):
    """A maze name or option that cannot be used; the message names it."""


@dataclass(frozen=True)
class MazeSpec:
    """What a generated maze is made from.

    Attributes:
        width, height: map size in cells (one cell is the base world's ``cell_m``, 1 m),
            border walls included.
        seed: the maze's seed (>= 0).
        symmetric: mirror the maze about its vertical axis, as the Berkeley layouts are.
        corridor: corridor width in cells (walls are one cell thick).
        braid: chance that a dead end is opened into a neighbour (1: no dead ends).
        loops: chance that an inner wall left between two corridor nodes is opened.
        power: power pellets (0-4), at the corners.
        pursuers: pursuers in the house (1-8).
    """

    width: int
    height: int
    seed: int
    symmetric: bool = True
    corridor: int = 1
    braid: float = 1.0
    loops: float = 0.1
    power: int = 2
    pursuers: int = 4

    def __post_init__(self) -> None:
        for name, low, high in (("width", MIN_WIDTH, MAX_SIDE), ("height", MIN_HEIGHT, MAX_SIDE),
                                ("seed", 0, 2**63 - 1), ("corridor", 1, 8), ("power", 0, 4),
                                ("pursuers", 1, 8)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
                raise MazeError(f"maze {name}: expected a whole number in {low}..{high}, "
                                f"got {v!r}")
        for name in ("braid", "loops"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not 0.0 <= v <= 1.0:
                raise MazeError(f"maze {name}: expected a number in [0, 1], got {v!r}")
        if not isinstance(self.symmetric, bool):
            raise MazeError(f"maze symmetric: expected true or false, got "
                            f"{self.symmetric!r}")

    @property
    def name(self) -> str:
        """The canonical name: ``generated:WxH:SEED``, then each option that differs from
        its default as ``:key=value`` (in the order of the fields)."""
        default = MazeSpec(self.width, self.height, self.seed)
        keys = [f"{f.name}={_text(getattr(self, f.name))}" for f in fields(self)[3:]
                if getattr(self, f.name) != getattr(default, f.name)]
        return ":".join([f"{PREFIX}{self.width}x{self.height}", str(self.seed), *keys])


#: The options a name may give after the seed, with how their text is read.
OPTIONS = {f.name: f.type for f in fields(MazeSpec)[3:]}


def _text(v: object) -> str:
    return ("true" if v else "false") if isinstance(v, bool) else f"{v:g}" if isinstance(
        v, float) else str(v)


def is_maze_name(world: object) -> bool:
    """Whether `world` names a generated maze (starts with ``generated:``)."""
    return isinstance(world, str) and world.startswith(PREFIX)


def parse_size(text: str) -> tuple[int, int]:
    """``"WxH"`` → (width, height) in cells.

    Raises:
        MazeError: not two whole numbers joined by ``x``.
    """
    m = re.fullmatch(r"(\d+)[xX](\d+)", text.strip())
    if not m:
        raise MazeError(f"size {text!r}: expected WIDTHxHEIGHT in cells, e.g. 20x11")
    return int(m.group(1)), int(m.group(2))


def parse_option(key: str, text: str) -> bool | int | float:
    """The value of option `key` (one of `OPTIONS`) written as `text`.

    Raises:
        MazeError: an unknown key or a value of the wrong kind.
    """
    if key not in OPTIONS:
        raise MazeError(f"unknown maze option {key!r}; options are {', '.join(OPTIONS)}")
    kind = OPTIONS[key]
    t = text.strip().lower()
    if kind == "bool":
        if t not in ("true", "false"):
            raise MazeError(f"{key}: expected true or false, got {text!r}")
        return t == "true"
    try:
        return int(t) if kind == "int" else float(t)
    except ValueError:
        raise MazeError(f"{key}: expected {'a whole number' if kind == 'int' else 'a number'}"
                        f", got {text!r}") from None


def parse_maze_name(name: str) -> MazeSpec:
    """``generated:WxH:SEED[:key=value...]`` → its `MazeSpec`.

    Raises:
        MazeError: naming the part that is wrong.
    """
    if not is_maze_name(name):
        raise MazeError(f"{name!r}: a generated maze's name starts with {PREFIX!r}")
    parts = name[len(PREFIX):].split(":")
    if len(parts) < 2:
        raise MazeError(f"{name!r}: expected {PREFIX}WIDTHxHEIGHT:SEED[:key=value...], "
                        f"e.g. {PREFIX}20x11:3")
    width, height = parse_size(parts[0])
    if not parts[1].strip().isdigit():
        raise MazeError(f"seed {parts[1]!r}: expected a whole number >= 0")
    options: dict[str, bool | int | float] = {}
    for part in parts[2:]:
        key, sep, value = part.partition("=")
        if not sep:
            raise MazeError(f"{part!r}: expected key=value; options are {', '.join(OPTIONS)}")
        options[key.strip()] = parse_option(key.strip(), value)
    return MazeSpec(width, height, int(parts[1]), **options)  # type: ignore[arg-type]


def parse_maze_family(text: str) -> list[MazeSpec]:
    """A family of mazes: ``generated:WxH:SEEDS[:key=value...]`` where SEEDS is a seed,
    a range ``A-B`` (both included) or a comma list of either (``1-5,9``).

    Raises:
        MazeError: naming the part that is wrong.
    """
    if not is_maze_name(text):
        raise MazeError(f"{text!r}: a generated maze's name starts with {PREFIX!r}")
    head, _, rest = text[len(PREFIX):].partition(":")
    seeds_text, _, options = rest.partition(":")
    seeds: list[int] = []
    for item in seeds_text.split(","):
        a, dash, b = item.strip().partition("-")
        if not a.isdigit() or (dash and not b.isdigit()):
            raise MazeError(f"seeds {seeds_text!r}: expected a seed, a range A-B or a comma "
                            "list of them, e.g. 1-10")
        lo, hi = int(a), int(b) if dash else int(a)
        if hi < lo:
            raise MazeError(f"seeds {item!r}: the range ends before it starts")
        seeds.extend(range(lo, hi + 1))
    tail = f":{options}" if options else ""
    return [parse_maze_name(f"{PREFIX}{head}:{s}{tail}") for s in dict.fromkeys(seeds)]


# --------------------------------------------------------------------------------------
# The map
# --------------------------------------------------------------------------------------


def _widths(cells: int, corridor: int, widen_middle: bool) -> list[int]:
    """Widths (cells) of the lattice's lines across one side of the map: border, then
    corridor and wall lines alternating (corridor first and last), then border. Cells
    left over widen the middle line (`widen_middle`) or the far border."""
    inner = cells - 2
    n = (inner + 1) // (corridor + 1)  # corridor lines: n·corridor + (n - 1) walls ≤ inner
    if n < 3:
        raise MazeError(f"{cells} cells leave room for {n} corridors of width {corridor}; "
                        "the maze needs 3 across each way")
    widths = [1] + [corridor if i % 2 == 0 else 1 for i in range(2 * n - 1)] + [1]
    left = inner - (n * corridor + n - 1)
    widths[n if widen_middle else -1] += left
    return widths


def _house(open_: np.ndarray, wx: list[int], wy: list[int], pursuers: int
           ) -> tuple[int, int, int]:
    """Where the pursuer house goes on the lattice: (x_l, x_r, y_c), the ring corridor's
    columns and the room's row (the ring rows are y_c ± 2), or `MazeError` if no house
    of `pursuers` fits."""
    ny, nx = open_.shape
    mid = (nx - 1) // 2
    rows = [y for y in range(3, ny - 3, 2)]
    if not rows:
        raise MazeError("the map is too low for the pursuer house (it needs 5 lattice rows "
                        "inside the border)")
    y_c = min(rows, key=lambda y: (abs(2 * y - (ny - 1)), y))
    for x_l in range(mid - 2 if (mid - 2) % 2 else mid - 3, 0, -2):
        x_r = nx - 1 - x_l
        if sum(wx[x_l + 2:x_r - 1]) * wy[y_c] >= pursuers:
            return x_l, x_r, y_c
    raise MazeError(f"the map is too narrow for a house of {pursuers} pursuers")


def maze_rows(spec: MazeSpec) -> list[str]:
    """The maze's map, top row first, in the world files' alphabet (``%`` wall, ``.``
    pellet, ``o`` power pellet, ``P`` evader start, ``G`` pursuer start, space: free).

    Raises:
        MazeError: a size too small for the lattice or the house.
    """
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(
        [_STREAM, spec.width, spec.height, spec.seed])))
    wx = _widths(spec.width, spec.corridor, widen_middle=True)
    wy = _widths(spec.height, spec.corridor, widen_middle=False)
    nx, ny = len(wx), len(wy)
    mid = (nx - 1) // 2
    open_ = np.zeros((ny, nx), dtype=bool)
    last_x = mid if spec.symmetric else nx - 2  # nodes drawn; the rest mirrored

    def mirror() -> None:
        # Both ways: braiding a node of the middle column may open a wall right of it.
        if spec.symmetric:
            open_[:] |= open_[:, ::-1]

    # A perfect maze of the nodes (odd, odd) up to `last_x`: the growing tree algorithm.
    nodes = [(y, x) for y in range(1, ny - 1, 2) for x in range(1, last_x + 1, 2)]
    start = nodes[int(rng.integers(len(nodes)))]
    open_[start] = True
    active = [start]
    while active:
        k = len(active) - 1 if rng.random() < 0.5 else int(rng.integers(len(active)))
        y, x = active[k]
        steps = [(dy, dx) for dy, dx in ((-2, 0), (2, 0), (0, -2), (0, 2))
                 if 0 < y + dy < ny - 1 and 0 < x + dx <= last_x and not open_[y + dy, x + dx]]
        if not steps:
            active.pop(k)
            continue
        dy, dx = steps[int(rng.integers(len(steps)))]
        open_[y + dy // 2, x + dx // 2] = open_[y + dy, x + dx] = True
        active.append((y + dy, x + dx))
    if spec.symmetric and mid % 2 == 0:
        # The middle line is a wall line: open passages across it, at least one.
        rows = np.arange(1, ny - 1, 2)
        across = rows[rng.random(rows.size) < 1 / 3]
        open_[across if across.size else rows[int(rng.integers(rows.size))], mid] = True
    mirror()

    # The house: the ring (open), its walls, the room and the door.
    x_l, x_r, y_c = _house(open_, wx, wy, spec.pursuers)
    house = np.zeros_like(open_)
    house[y_c - 2:y_c + 3, x_l:x_r + 1] = True
    open_[y_c - 2:y_c + 3, x_l:x_r + 1] = True
    open_[y_c - 1:y_c + 2, x_l + 1:x_r] = False
    open_[y_c, x_l + 2:x_r - 1] = True
    open_[y_c - 1, mid] = True
    room = np.zeros_like(open_)
    room[y_c, x_l + 2:x_r - 1] = room[y_c - 1, mid] = True

    # Braiding, then loops: walls between two nodes, outside the house, drawn on the
    # drawn half (the mirror copies them).
    def walls_of(y: int, x: int) -> list[tuple[int, int]]:
        return [(y + dy, x + dx) for dy, dx in ((-1, 0), (1, 0), (0, -1), (0, 1))
                if 0 < y + 2 * dy < ny - 1 and 0 < x + 2 * dx < nx - 1
                and not open_[y + dy, x + dx] and not house[y + dy, x + dx]]

    def degree(y: int, x: int) -> int:
        return int(open_[y - 1, x]) + open_[y + 1, x] + open_[y, x - 1] + open_[y, x + 1]

    drawn = [(y, x) for y, x in nodes if not house[y, x]]
    for k in rng.permutation(len(drawn)):
        y, x = drawn[int(k)]
        if degree(y, x) != 1 or rng.random() >= spec.braid:
            continue
        options = walls_of(y, x)
        if not options:
            continue
        ends = [w for w in options if degree(2 * w[0] - y, 2 * w[1] - x) == 1]
        pick = ends or options
        open_[pick[int(rng.integers(len(pick)))]] = True
        mirror()
    inner = sorted({w for y, x in drawn for w in walls_of(y, x) if w[1] <= last_x})
    for w, u in zip(inner, rng.random(len(inner)), strict=True):
        if u < spec.loops:
            open_[w] = True
    mirror()

    # Rasterize the lattice, then place the robots and the power pellets.
    xs, ys = np.repeat(np.arange(nx), wx), np.repeat(np.arange(ny), wy)
    chars = np.where(open_[np.ix_(ys, xs)], ".", "%").astype("<U1")
    chars[room[np.ix_(ys, xs)]] = " "
    H, W = chars.shape
    cy, cx = (H - 1) / 2, (W - 1) / 2
    room_cells = [(y, x) for y, x in zip(*np.nonzero(room[np.ix_(ys, xs)]), strict=True)
                  if ys[y] == y_c]
    room_cells.sort(key=lambda c: ((c[0] - cy) ** 2 + (c[1] - cx) ** 2, c[1], c[0]))
    for y, x in room_cells[:spec.pursuers]:
        chars[y, x] = "G"
    bottom = [(y, x) for y, x in zip(*np.nonzero(chars == "."), strict=True)
              if ys[y] == ny - 2]
    py, px = min(bottom, key=lambda c: (abs(c[1] - cx), c[1], -c[0]))
    chars[py, px] = "P"
    corners = ((0, 0), (0, W - 1), (H - 1, 0), (H - 1, W - 1))
    pellets = np.argwhere(chars == ".")
    for y0, x0 in corners[:spec.power]:
        k = int(np.argmin(np.abs(pellets[:, 0] - y0) + np.abs(pellets[:, 1] - x0)))
        chars[tuple(pellets[k])] = "o"
        pellets = np.delete(pellets, k, axis=0)
    return ["".join(row) for row in chars]


# --------------------------------------------------------------------------------------
# The world file
# --------------------------------------------------------------------------------------


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return json.dumps(v)


def _set(text: str, table: str, key: str, value: str) -> str:
    """`text` with ``key = ...`` of ``[table]`` set to the TOML literal `value` (a
    comment after it kept). A key the base file lacks is a programming error."""
    head = re.search(rf"^\[{re.escape(table)}\][^\n]*\n", text, re.M)
    if head is None:
        raise AssertionError(f"{BASE_WORLD}.toml has no [{table}]")
    end = re.compile(r"^\[", re.M).search(text, head.end())
    stop = end.start() if end else len(text)
    line = re.compile(rf"^({re.escape(key)}\s*=\s*)(\"[^\"\n]*\"|[^#\n]*?)(\s*(#[^\n]*)?)$",
                      re.M)
    m = line.search(text, head.end(), stop)
    if m is None:
        raise AssertionError(f"{BASE_WORLD}.toml has no {key} in [{table}]")
    if not m.group(4):
        return text[:m.start(2)] + value + text[m.end(2):]
    # Keep the comment in its column (at least one space after the value).
    column = m.start(4) - m.start(2)
    return (text[:m.start(2)] + value + " " * max(1, column - len(value))
            + text[m.start(4):])


def maze_toml(spec: MazeSpec, base_text: str) -> str:
    """The world file of a generated maze: `base_text` (the ``classic`` world's file)
    with its map, name and description replaced and `GENERATED_DEFAULTS` applied.

    Args:
        spec: the maze.
        base_text: the base world's TOML text (`BASE_WORLD`).

    Raises:
        MazeError: a size too small for the lattice or the house.
    """
    rows = maze_rows(spec)
    n_power = sum(r.count("o") for r in rows)
    how = ("mirror-symmetric" if spec.symmetric else "asymmetric") + (
        f", corridors {spec.corridor} cells wide" if spec.corridor > 1 else "")
    description = (f"generated Berkeley-style maze {spec.width}x{spec.height}, seed "
                   f"{spec.seed} ({how}), {spec.pursuers} pursuers, 1 evader, {n_power} "
                   "power pellets")
    changed = ", ".join(f"[{t}] {k} = {_toml_value(v)}" for (t, k), v in
                        GENERATED_DEFAULTS.items())
    header = (f"# {spec.name} — written by `robopursuit maze` (robopursuit.mazes) over "
              f"{BASE_WORLD}'s settings.\n" + (f"# Changed from {BASE_WORLD}'s, as measured "
                                               f"on generated mazes: {changed}.\n"
                                               if changed else ""))
    text = re.sub(r"\A(#[^\n]*\n)", lambda _: header, base_text)
    text = _set(text, "world", "name", json.dumps(spec.name))
    text = _set(text, "world", "description", json.dumps(description))
    for (table, key), value in GENERATED_DEFAULTS.items():
        text = _set(text, table, key, _toml_value(value))
    m = re.search(r'^map = """\n.*?\n"""$', text, re.M | re.S)
    if m is None:
        raise AssertionError(f"{BASE_WORLD}.toml has no map")
    return text[:m.start()] + 'map = """\n' + "\n".join(rows) + '\n"""' + text[m.end():]


def with_options(spec: MazeSpec, **options: object) -> MazeSpec:
    """`spec` with some options replaced (validated)."""
    return replace(spec, **options)  # type: ignore[arg-type]


__all__ = ["BASE_WORLD", "GENERATED_DEFAULTS", "OPTIONS", "PREFIX", "MazeError", "MazeSpec",
           "is_maze_name", "maze_rows", "maze_toml", "parse_maze_family", "parse_maze_name",
           "parse_option", "parse_size", "with_options"]
