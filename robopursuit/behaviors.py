"""Stage 6 — action selection: behavior + beliefs + map → a move (paper §5.3).

API (stable; the gymnasium/PettingZoo adapters build on it):

* ``BehaviorSet(world, navigation, index, names=None)``: the behaviors robot `index` may
  choose from (default: the world's ``[behaviors]`` list for its role). ``.names`` (tuple
  of str), ``reset(rng)`` at the start of an episode, ``command(behavior_index, obs) ->
  Command`` every control step (a `Move` int; the simulation turns it into a
  lane-keeping velocity with `NavigationGrid.move_velocity`).
* ``BEHAVIORS[role][name]``: the registry, a factory ``(BehaviorContext) -> Behavior``;
  a view of `registry.pursuer_behaviors` / `registry.evader_behaviors`.

Behaviors are procedural: each reads the robot's beliefs (``obs.beliefs``, its own
`contract.BeliefRow`) and the map, and scores the cells the legal moves lead to (lower is
better). `BehaviorSet` moves like the grid baselines of `controllers`: it re-decides on
entering a new cell, when the behavior changes, or after two move-times without a new
cell, and otherwise keeps its move; ties are broken with the episode's generator.

Pursuers: ``chase`` (shortest path to the evader's believed cell), ``intercept`` (to where
the evader will be after the time I need to reach it, from its velocity estimate, along
its corridor), ``flank`` (to the side of the evader away from the teammate nearest to
it), ``cut-off`` (to the junction or pellet ahead of the evader that I reach first
relative to it), ``patrol`` (a loop over the maze's junctions), ``retreat`` (away from the
evader, for when scared). The first four head for the evader's believed cell only while
the belief is fresh (`Beliefs.age_s` at most ``search_after_s``); a staler one they
search: `assign_search_goals` over its cell masses, less what the robot has looked into
since (`SearchMemory`), spreading the team over the belief's modes.

Evader: ``collect`` (nearest pellet by path), ``collect-safe`` (pellet cost weighted by
the probability that a pursuer gets there first, avoiding cells next to believed
pursuers), ``flee`` (to the nearby cell, within ``flee_radius_m``, farthest from the
pursuers in expectation over the beliefs, re-chosen every step), ``hide`` (to the nearest
cell out of every pursuer's likely line of sight), ``power`` (nearest power pellet),
``hunt`` (chase the nearest scared pursuer it can reach in time). Without something to
act on (no power pellet left, nobody scared, no active pursuer within
``threat_radius_m``) a behavior falls back to ``collect-safe``; `BehaviorSet.acting` says
which behaviors have something to act on now (the envs' action mask).
"""

from __future__ import annotations

import functools
import math
import weakref
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Protocol

import numpy as np

from robopursuit import registry
from robopursuit.compiling import njit
from robopursuit.contract import Command, Observation
from robopursuit.features import (
    FeatureParams,
    MapTables,
    antithetic_samples,
    free_cell_at,
    heading_move,
    map_tables,
)
from robopursuit.navigation import Move, NavigationGrid
from robopursuit.world import Role, World

_MOVING = (int(Move.NORTH), int(Move.SOUTH), int(Move.EAST), int(Move.WEST))
_REVERSE = {int(Move.NORTH): int(Move.SOUTH), int(Move.SOUTH): int(Move.NORTH),
            int(Move.EAST): int(Move.WEST), int(Move.WEST): int(Move.EAST),
            int(Move.STAY): int(Move.STAY)}
#: Added to the cost of stepping next to a believed active pursuer (metres of path).
_CONTACT_PENALTY_M = 100.0
#: ... when the probability of a pursuer within one cell of it is at least this.
_CONTACT_PROB = 0.25
#: flee and hide act when some active pursuer is within `threat_radius_m` with at least
#: this probability: more likely than not (a broad, stale belief — a pursuer not seen for
#: long — puts a quarter of its mass within 5 m of most cells of `classic`).
_THREAT_PROB = 0.5
#: A kept target may cost this factor more than the best one before it is dropped.
_HYSTERESIS = 1.25
#: Belief mass spread evenly over the free cells when searching: once every cell the
#: belief holds has been looked into, what remains is a search of the unseen cells.
_SEARCH_FLOOR = 1e-3


@dataclass(frozen=True)
class BehaviorParams:
    """The built-in keys of the ``[behaviors]`` table as a typed value.

    A user's behavior that registers keys of its own reads them from
    `BehaviorContext.params` (the whole table), not from here.

    Attributes:
        pursuer, evader: the behavior names each role chooses from, in order.
        intercept_horizon_s: ``intercept``'s longest look-ahead along the evader's
            estimated motion (s).
        flank_radius_m: path radius of ``flank``'s ring around the evader (m).
        cutoff_range_m: farthest junction or pellet ahead of the evader that ``cut-off``
            considers (path m).
        search_after_s: time since the evader was last measured after which the chasing
            behaviors search instead (s).
        search_radius_m: path radius over which search pools belief mass into one goal (m).
        search_memory_s: how long a looked-into cell takes to regain its belief mass (s).
        danger_weight: ``collect-safe``'s weight of P(a pursuer gets there first) in a
            pellet's path cost.
        flee_radius_m: path distance within which ``flee`` picks the safest cell (m).
        threat_radius_m: path distance within which an active pursuer makes ``flee`` and
            ``hide`` act (m).
        table: the whole validated table, user keys included (for `BehaviorContext.params`).
    """

    pursuer: tuple[str, ...]
    evader: tuple[str, ...]
    intercept_horizon_s: float
    flank_radius_m: float
    cutoff_range_m: float
    search_after_s: float
    search_radius_m: float
    search_memory_s: float
    danger_weight: float
    flee_radius_m: float
    threat_radius_m: float
    table: Mapping[str, object] = field(repr=False, compare=False)

    @classmethod
    def from_world(cls, world: World) -> BehaviorParams:
        """The world's validated ``[behaviors]`` table (the one place that reads it)."""
        t = world.params["behaviors"]
        numbers = (float(t[f.name]) for f in fields(cls)[2:-1])
        return cls(tuple(t["pursuer"]), tuple(t["evader"]), *numbers, table=dict(t))

    def names(self, role: Role) -> tuple[str, ...]:
        """The behavior names a robot of `role` chooses from."""
        return self.pursuer if role == "pursuer" else self.evader


@dataclass(frozen=True)
class BehaviorContext:
    """What a behavior is built with.

    Attributes:
        world, navigation, index: the world, its grid, and the robot.
        tables: the shared `MapTables`.
        params: the world's validated ``[behaviors]`` table (user keys included; the
            built-in keys typed: `settings`).
        samples: (S, 2) standard-normal draws for belief → cell distributions.
        memory: where this robot has looked (shared by its behaviors; `BehaviorSet`
            updates it at every decision).
    """

    world: World
    navigation: NavigationGrid
    index: int
    tables: MapTables
    params: dict
    samples: np.ndarray
    memory: SearchMemory

    @functools.cached_property
    def settings(self) -> BehaviorParams:
        """The typed ``[behaviors]`` table (built once per context)."""
        return BehaviorParams.from_world(self.world)

    @property
    def evader(self) -> int:
        """Index of the evader."""
        return self.world.evader_index

    @property
    def pursuers(self) -> tuple[int, ...]:
        """Indices of the pursuers."""
        return self.world.pursuer_indices

    @property
    def mates(self) -> tuple[int, ...]:
        """The other pursuers (empty for the evader)."""
        return tuple(j for j in self.world.pursuer_indices if j != self.index)


class SearchMemory:
    """Where one robot has looked: the last time each free cell was in its line of sight
    (cell centre to cell centre, within the sensor's range).

    A belief that carries no negative information (a Gaussian one) keeps its mass where
    the robot has looked and seen nothing; a searcher that remembers where it looked does
    not go back there. Grid beliefs already drop that mass; the memory changes little for
    them.

    Args:
        sight: per free cell, the (K,) int64 free cells in sight of it (`sight_lines`).
    """

    def __init__(self, sight: list[np.ndarray]) -> None:
        self.sight = sight
        self.seen_at_s = np.full(len(sight), -np.inf)

    def reset(self) -> None:
        """Start of an episode: nothing looked at yet."""
        self.seen_at_s[:] = -np.inf

    def look(self, cell: int, time_s: float) -> None:
        """The robot is in `cell` at `time_s`: every cell in its sight is looked into."""
        self.seen_at_s[self.sight[cell]] = time_s

    def unseen_share(self, since_s: float, now_s: float, memory_s: float) -> np.ndarray:
        """(F,) in [0, 1]: how much of its belief mass each cell keeps, given that the
        robot looked into it after `since_s` (the target's last measurement) and saw
        nothing. 0 for a cell looked into just now, back to 1 after `memory_s` (the
        target may have come back); 1 for cells not looked into since `since_s`."""
        seen = self.seen_at_s
        share = np.minimum((now_s - seen) / memory_s, 1.0)
        return np.where(seen > since_s, share, 1.0)


_SIGHT: weakref.WeakKeyDictionary[MapTables, dict[float, list[np.ndarray]]] = (
    weakref.WeakKeyDictionary())


def sight_lines(tables: MapTables, max_range_m: float) -> list[np.ndarray]:
    """Per free cell, the free cells in its line of sight within `max_range_m` (straight
    line between centres); built once per map and range."""
    by_range = _SIGHT.setdefault(tables, {})
    lines = by_range.get(max_range_m)
    if lines is None:
        centres = tables.nav.free_centres_m
        near = np.hypot(*(centres[:, None, :] - centres[None, :, :]).transpose(2, 0, 1))
        sight = tables.visible & (near <= max_range_m)
        lines = [np.flatnonzero(row) for row in sight]
        by_range[max_range_m] = lines
    return lines


_POOL: weakref.WeakKeyDictionary[MapTables, dict[float, tuple[np.ndarray, ...]]] = (
    weakref.WeakKeyDictionary())


def pool_table(tables: MapTables, radius_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which cells pool their belief mass into each cell: those within `radius_m` of path.

    Returns:
        (F, F) float64 0/1 table (for matrix products), and its CSR rows (indptr (F + 1,),
        indices) for kernels; built once per map and radius.
    """
    by_radius = _POOL.setdefault(tables, {})
    pool = by_radius.get(radius_m)
    if pool is None:
        table = (tables.distance_m < radius_m).astype(np.float64)
        ptr = np.concatenate([[0], np.cumsum((table != 0).sum(axis=1))]).astype(np.int64)
        pool = (table, ptr, np.nonzero(table)[1].astype(np.int64))
        by_radius[radius_m] = pool
    return pool  # type: ignore[return-value]


def mass_per_distance(pooled: np.ndarray, distance_m: np.ndarray, cell_m: float
                      ) -> np.ndarray:
    """What heading for each cell is worth to a searcher: the belief mass pooled there
    per metre of path to it, counting one cell for looking (so a cell at zero distance
    is finite).

    Args:
        pooled: (F,) belief mass near each cell.
        distance_m: (..., F) path distance from the searcher(s) to each cell.
        cell_m: cell edge.

    Returns:
        (..., F) pooled / (distance + cell_m).
    """
    return pooled / (distance_m + cell_m)


def assign_search_goals(mass: np.ndarray, pool: np.ndarray, distance_m: np.ndarray,
                        cells: Sequence[int], cell_m: float, claim_m: float,
                        stop_at: int | None = None) -> list[int]:
    """Spread a team of searchers over a belief: greedy assignment by mass per distance.

    Repeatedly, the (searcher, cell) pair with the most pooled mass per metre of path
    (`mass_per_distance`) is assigned; the mass within `claim_m` of that cell is then
    the assigned searcher's, and the others share out what is left. Two searchers thus
    go for two modes rather than both for the larger one.

    Args:
        mass: (F,) belief mass of each free cell (need not sum to 1).
        pool: (F, F) weights pooling mass into a cell (row c: how much of each cell's
            mass counts for c; e.g. 1 within a path radius).
        distance_m: (F, F) path distances between free cells.
        cells: each searcher's cell.
        cell_m: cell edge.
        claim_m: path radius of the mass an assigned goal takes.
        stop_at: a searcher's position in `cells`: stop once it is assigned.

    Returns:
        The goal cell of each searcher in `cells` order (-1 for those not assigned,
        after `stop_at`'s).
    """
    left = mass.astype(np.float64, copy=True)
    goals = [-1] * len(cells)
    todo = list(range(len(cells)))
    rows = distance_m[np.asarray(cells, dtype=np.int64)]
    while todo:
        worth = mass_per_distance(pool @ left, rows[todo], cell_m)  # (T, F)
        flat = int(np.argmax(worth))
        k, goal = todo[flat // worth.shape[1]], flat % worth.shape[1]
        goals[k] = goal
        if k == stop_at:
            break
        todo.remove(k)
        left[distance_m[goal] <= claim_m] = 0.0
    return goals


class Behavior(Protocol):
    """A procedural behavior: scores the cells a robot can move to next.

    Attributes:
        name: registry name.
        every_step: re-decide every control step, not only on entering a cell (for
            behaviors that react to pursuers closing in).
        may_stay: STAY (the current cell) is among the options.
    """

    name: str
    every_step: bool
    may_stay: bool

    def reset(self) -> None:
        """Start of an episode: forget any internal state."""

    def costs(self, obs: Observation, here: int, options: list[int]) -> list[float]:
        """Cost of moving to each option cell from cell `here` (lower is better)."""

    def acts_on_something(self, obs: Observation, here: int) -> bool:
        """Whether the behavior has something to act on now from cell `here` (False: it
        would fall back to another behavior; what an env's action mask reports)."""


class _Base:
    """Helpers shared by the behaviors."""

    name = ""
    every_step = False
    may_stay = False

    def __init__(self, ctx: BehaviorContext) -> None:
        self.ctx = ctx
        self.t = ctx.tables
        self.nav = ctx.navigation
        self.cell_m = ctx.navigation.cell_m

    def reset(self) -> None:
        """Nothing to forget by default."""

    def acts_on_something(self, obs: Observation, here: int) -> bool:
        """A behavior without a fallback always has something to act on."""
        del obs, here
        return True

    def believed_cell(self, obs: Observation, target: int) -> int:
        """Cell where this robot believes `target` is (`Beliefs.point_m`)."""
        x, y = obs.beliefs.point_m[target].tolist()
        return self.nav.cell_at(x, y)

    def toward(self, options: list[int], target: int) -> list[float]:
        """Path distance from each option cell to `target`."""
        row = self.t.rows[target]  # path distances are symmetric
        return [row[c] for c in options]

    def walk(self, cell: int, move: int, steps: int) -> int:
        """Where `steps` cells of travel along `move` lead, following the corridor.

        Goes straight while it can; at a bend with one way on, takes it; stops at a
        dead end or where the way on is a choice.
        """
        nbs = self.t.neighbour_rows
        for _ in range(steps):
            nb = nbs[cell]
            if nb[move] >= 0:
                cell = nb[move]
                continue
            ways = [m for m in _MOVING if nb[m] >= 0 and m != _REVERSE[move]]
            if len(ways) != 1:
                break
            move = ways[0]
            cell = nb[move]
        return cell


# ----------------------------------------------------------------------------------------
# Pursuer behaviors
# ----------------------------------------------------------------------------------------


class _Searcher(_Base):
    """A pursuer behavior that heads for the evader's belief: while the belief is fresh,
    for its point (`Beliefs.point_m`); once it is stale (`search_after_s`), it searches
    (`search_target`)."""

    def __init__(self, ctx: BehaviorContext) -> None:
        super().__init__(ctx)
        self.search_after_s = ctx.settings.search_after_s
        self.search_radius_m = ctx.settings.search_radius_m
        self.memory_s = ctx.settings.search_memory_s
        # Cells within the search radius pool their mass (half a cell of slack: path
        # distances are whole cells); dense for the reference, CSR rows for the kernel.
        self.pool, self.pool_ptr, self.pool_cells = pool_table(
            self.t, self.search_radius_m + 0.5 * self.cell_m)
        self._evader = np.array([ctx.evader], dtype=np.int64)
        self._mates = np.array(ctx.mates, dtype=np.int64)

    def stale(self, obs: Observation) -> bool:
        """Whether the evader was last measured more than `search_after_s` ago (or never):
        its belief is then a distribution to search, not a point to head for."""
        return obs.beliefs.age_of(self.ctx.evader) > self.search_after_s

    def search_target(self, obs: Observation, here: int) -> int:
        """Where to search for the evader: the goal `assign_search_goals` gives me, with
        my teammates at their believed cells, over the evader's belief as cell masses
        (less what I have looked into since its last measurement, `unseen_share`, plus a
        little mass on every cell, so that a belief searched out leaves a search of what
        is unseen); then the most probable cell within `search_radius_m` of that goal.

        One compiled kernel; `search_target_reference` is the NumPy formulation that
        tests hold it to.
        """
        w, since, cells = self._search_inputs(obs, here)
        return int(_search_kernel(
            w, self.ctx.memory.seen_at_s, since, obs.time_s, self.memory_s,
            _SEARCH_FLOOR / w.size, self.pool_ptr, self.pool_cells, self.t.distance_m,
            cells, self.cell_m, 2 * self.search_radius_m, self.search_radius_m))

    def search_target_reference(self, obs: Observation, here: int) -> int:
        """`search_target` in NumPy, from the public pieces."""
        w, since, cells = self._search_inputs(obs, here)
        mass = (w + _SEARCH_FLOOR / w.size) * self.ctx.memory.unseen_share(
            since, obs.time_s, self.memory_s)
        goal = assign_search_goals(mass, self.pool, self.t.distance_m, cells.tolist(),
                                   self.cell_m, 2 * self.search_radius_m, stop_at=0)[0]
        near = np.flatnonzero(self.t.distance_m[goal] <= self.search_radius_m)
        return int(near[np.argmax(mass[near])])

    def _search_inputs(self, obs: Observation, here: int
                       ) -> tuple[np.ndarray, float, np.ndarray]:
        """The evader's belief as (F,) cell weights, the time of its last measurement, and
        the searchers' cells (mine first)."""
        e = self.ctx.evader
        w = self.t.cell_weights(obs.beliefs, self._evader, self.ctx.samples)[0]
        since = obs.time_s - obs.beliefs.age_of(e)
        t = self.t
        # The mates' believed cells (`believed_cell`) in one compiled call: a search runs on
        # about half the control steps of each learning pursuer, and three Python
        # `believed_cell` calls and the array built from them cost 3.8 µs against 0.8 µs.
        cells = _searcher_cells(obs.beliefs.point_m, here, self._mates, t.inv_cell,
                                t.nearest_flat, t.ny, t.nx)
        return w, since, cells


@njit(cache=True)
def _searcher_cells(point_m: np.ndarray, here: int, mates: np.ndarray, inv_cell: float,
                    nearest_flat: np.ndarray, ny: int, nx: int) -> np.ndarray:
    """(1 + M,) int64: `here`, then the cell of each mate's believed point (`point_m` (N, 2),
    one robot's `Beliefs.point_m` row)."""
    cells = np.empty(mates.shape[0] + 1, dtype=np.int64)
    cells[0] = here
    for k in range(mates.shape[0]):
        j = mates[k]
        cells[k + 1] = free_cell_at(point_m[j, 0], point_m[j, 1], inv_cell, nearest_flat, ny,
                                    nx)
    return cells


@njit(cache=True)
def _search_kernel(w: np.ndarray, seen_at_s: np.ndarray, since_s: float, now_s: float,
                   memory_s: float, floor: float, pool_ptr: np.ndarray,
                   pool_cells: np.ndarray, distance_m: np.ndarray, cells: np.ndarray,
                   cell_m: float, claim_m: float, radius_m: float) -> int:
    """`_Searcher.search_target_reference` compiled: the same steps, the pooled sums
    accumulated cell by cell (CSR rows of the pool) instead of by a matrix product."""
    n = w.shape[0]
    mass = np.empty(n)
    for c in range(n):
        share = 1.0
        if seen_at_s[c] > since_s:
            share = min((now_s - seen_at_s[c]) / memory_s, 1.0)
        mass[c] = (w[c] + floor) * share
    left = mass.copy()
    pooled = np.empty(n)
    todo = np.ones(cells.shape[0], dtype=np.bool_)
    goal = 0
    for _ in range(cells.shape[0]):
        for c in range(n):
            acc = 0.0
            for k in range(pool_ptr[c], pool_ptr[c + 1]):
                acc += left[pool_cells[k]]
            pooled[c] = acc
        best, best_k, goal = -1.0, -1, 0
        for k in range(cells.shape[0]):
            if not todo[k]:
                continue
            row = distance_m[cells[k]]
            for c in range(n):
                v = pooled[c] / (row[c] + cell_m)
                if v > best:
                    best, best_k, goal = v, k, c
        if best_k == 0:
            break
        todo[best_k] = False
        row = distance_m[goal]
        for c in range(n):
            if row[c] <= claim_m:
                left[c] = 0.0
    row = distance_m[goal]
    target, top = goal, -1.0
    for c in range(n):
        if row[c] <= radius_m and mass[c] > top:
            target, top = c, mass[c]
    return target


class Chase(_Searcher):
    """Shortest path to the evader's believed cell (`Beliefs.point_m`); stale: search."""

    name = "chase"

    def costs(self, obs: Observation, here: int, options: list[int]) -> list[float]:
        if self.stale(obs):
            return self.toward(options, self.search_target(obs, here))
        return self.toward(options, self.believed_cell(obs, self.ctx.evader))


class Intercept(_Searcher):
    """To the evader's predicted cell: its believed cell carried along its corridor by the
    estimated velocity for the time I need to reach it (at most `intercept_horizon_s`);
    stale: search."""

    name = "intercept"

    def __init__(self, ctx: BehaviorContext) -> None:
        super().__init__(ctx)
        self.horizon_s = ctx.settings.intercept_horizon_s

    def target(self, obs: Observation, here: int) -> int:
        """The predicted cell of the evader (where to search for it, when stale)."""
        if self.stale(obs):
            return self.search_target(obs, here)
        e_cell = self.believed_cell(obs, self.ctx.evader)
        vx, vy = obs.beliefs.velocity_mps[self.ctx.evader].tolist()
        speed = math.hypot(vx, vy)
        if speed < 0.25 * self.cell_m:
            return e_cell
        reach_s = min(self.horizon_s, self.t.rows[here][e_cell] / max(obs.max_speed_mps, 1e-6))
        steps = round(speed * reach_s / self.cell_m)
        target = self.walk(e_cell, heading_move(vx, vy), steps)
        return e_cell if target == here else target

    def costs(self, obs: Observation, here: int, options: list[int]) -> list[float]:
        return self.toward(options, self.target(obs, here))


class Flank(_Searcher):
    """To the ring of cells `flank_radius_m` around the evader on the side away from the
    teammate nearest to it (the cells where that teammate's path runs through the
    evader); there already, close to the evader, or alone, it chases; stale: search (the
    search spreads the team by itself)."""

    name = "flank"

    def __init__(self, ctx: BehaviorContext) -> None:
        super().__init__(ctx)
        self.radius_m = ctx.settings.flank_radius_m

    def costs(self, obs: Observation, here: int, options: list[int]) -> list[float]:
        if self.stale(obs):
            return self.toward(options, self.search_target(obs, here))
        e_cell = self.believed_cell(obs, self.ctx.evader)
        target = e_cell
        mates = self.ctx.mates
        d = self.t.distance_m
        if mates and self.t.rows[here][e_cell] > 1.5 * self.cell_m:
            mate_cells = [self.believed_cell(obs, j) for j in mates]
            mate = min(mate_cells, key=lambda c: self.t.rows[c][e_cell])
            de = d[e_cell]
            ring = np.flatnonzero((de <= self.radius_m) & (de >= self.cell_m))
            if ring.size:
                behind = d[mate, ring] - de[ring]
                best = ring[behind >= behind.max() - 1e-6]
                # On the far side already: close in.
                if here not in best:
                    target = int(best[np.argmin(d[here, best])])
        return self.toward(options, target)


class CutOff(_Searcher):
    """To the junction or remaining pellet ahead of the evader (its estimated heading
    shortens the path to it; between one cell and `cutoff_range_m` away) where I arrive
    with the largest lead over the evader; chases when the evader seems to stand still;
    stale: search."""

    name = "cut-off"

    def __init__(self, ctx: BehaviorContext) -> None:
        super().__init__(ctx)
        self.range_m = ctx.settings.cutoff_range_m
        self._pellet_mask = np.zeros(self.t.n_cells, dtype=bool)

    def target(self, obs: Observation, here: int) -> int:
        """The cell to cut the evader off at (where to search for it, when stale)."""
        if self.stale(obs):
            return self.search_target(obs, here)
        e_cell = self.believed_cell(obs, self.ctx.evader)
        vx, vy = obs.beliefs.velocity_mps[self.ctx.evader].tolist()
        if vx * vx + vy * vy < (0.25 * self.cell_m) ** 2:
            return e_cell
        nxt = self.walk(e_cell, heading_move(vx, vy), 1)
        if nxt == e_cell:
            return e_cell
        d = self.t.distance_m
        de, dn = d[e_cell], d[nxt]
        mask = self._pellet_mask
        mask[:] = False
        mask[self.t.pellet_cells[obs.pellets_left]] = True
        mask |= self.t.junction
        ahead = np.flatnonzero(mask & (de >= self.cell_m) & (de <= self.range_m) & (dn < de))
        if ahead.size == 0:
            return e_cell
        lead = de[ahead] - d[here, ahead]
        best = ahead[lead >= lead.max() - 1e-6]
        return int(best[np.argmin(de[best])])

    def costs(self, obs: Observation, here: int, options: list[int]) -> list[float]:
        return self.toward(options, self.target(obs, here))


class Patrol(_Base):
    """A loop over the maze's junctions (ordered by angle around the arena's centre);
    each pursuer starts at its own share of the loop and moves on when it arrives."""

    name = "patrol"

    def __init__(self, ctx: BehaviorContext) -> None:
        super().__init__(ctx)
        t = self.t
        points = np.flatnonzero(t.junction)
        if points.size < 2:
            points = np.arange(t.n_cells)
        centres = self.nav.free_centres_m[points]
        arena = ctx.world.arena
        angle = np.arctan2(centres[:, 1] - arena.height_m / 2, centres[:, 0] - arena.width_m / 2)
        self.waypoints: list[int] = points[np.argsort(angle, kind="stable")].tolist()
        ranks = ctx.pursuers if ctx.index in ctx.pursuers else (ctx.index,)
        rank = ranks.index(ctx.index)
        self._start = rank * len(self.waypoints) // len(ranks)
        self.reset()

    def reset(self) -> None:
        self._next = self._start

    def costs(self, obs: Observation, here: int, options: list[int]) -> list[float]:
        if here == self.waypoints[self._next]:
            self._next = (self._next + 1) % len(self.waypoints)
        return self.toward(options, self.waypoints[self._next])


class Retreat(_Base):
    """Away from the evader's believed cell (for when scared)."""

    name = "retreat"

    def costs(self, obs: Observation, here: int, options: list[int]) -> list[float]:
        return [-d for d in self.toward(options, self.believed_cell(obs, self.ctx.evader))]


# ----------------------------------------------------------------------------------------
# Evader behaviors
# ----------------------------------------------------------------------------------------


class _EvaderBase(_Base):
    """Evader helpers: where the pursuers are believed to be, as cell distributions."""

    def __init__(self, ctx: BehaviorContext) -> None:
        super().__init__(ctx)
        self.pursuers = np.array(ctx.pursuers, dtype=np.int64)

    def active_weights(self, obs: Observation) -> np.ndarray:
        """(J', F) cell distributions of the non-scared pursuers."""
        active = self.pursuers[obs.scared_s[self.pursuers] <= 0]
        if active.size == 0:
            return np.zeros((0, self.t.n_cells))
        return self.t.cell_weights(obs.beliefs, active, self.ctx.samples)

    def contact_penalty(self, w: np.ndarray, options: list[int]) -> list[float]:
        """Penalty for each option cell: P(an active pursuer within one cell of it)."""
        if w.shape[0] == 0:
            return [0.0] * len(options)
        close = self.t.distance_m[options] <= self.cell_m * 1.01  # (O, F)
        p = 1.0 - np.prod(1.0 - w @ close.T, axis=0)
        # Only a credible threat counts: a broad belief (a pursuer not seen for long) puts
        # a little mass next to every cell and would make every step look dangerous.
        return np.where(p >= _CONTACT_PROB, p * _CONTACT_PENALTY_M, 0.0).tolist()


class Collect(_EvaderBase):
    """Nearest remaining pellet by path distance."""

    name = "collect"

    def costs(self, obs: Observation, here: int, options: list[int]) -> list[float]:
        left = self.t.pellet_cells[obs.pellets_left]
        if left.size == 0:
            return [0.0] * len(options)
        return self.t.distance_m[np.ix_(options, left)].min(axis=1).tolist()


class CollectSafe(_EvaderBase):
    """The pellet with the lowest path cost × (1 + `danger_weight` · P(an active pursuer
    gets there no later than me)), stepping around cells next to believed pursuers."""

    name = "collect-safe"

    def __init__(self, ctx: BehaviorContext) -> None:
        super().__init__(ctx)
        self.weight = ctx.settings.danger_weight
        self.reset()

    def reset(self) -> None:
        self._target = -1

    def target(self, obs: Observation, here: int, w: np.ndarray) -> int:
        """The pellet cell to go for.

        The current target is kept while its cost stays within `_HYSTERESIS` of the best
        (plus a cell): costs shift with every step the robot and its beliefs take, and
        re-targeting on every small change makes it dither between two pellets.
        """
        left = self.t.pellet_cells[obs.pellets_left]
        if left.size == 0:
            return here
        mine = self.t.distance_m[here, left]
        cost = mine
        if w.shape[0]:
            first = self.t.distance_m[:, left] <= mine  # (F, P): a pursuer there wins
            danger = 1.0 - np.prod(1.0 - w @ first, axis=0)
            cost = mine * (1.0 + self.weight * danger)
        best = int(np.argmin(cost))
        current = np.flatnonzero(left == self._target)
        if current.size and cost[current[0]] <= _HYSTERESIS * cost[best] + self.cell_m:
            return self._target
        self._target = int(left[best])
        return self._target

    def costs(self, obs: Observation, here: int, options: list[int]) -> list[float]:
        w = self.active_weights(obs)
        target = self.target(obs, here, w)
        return [a + b for a, b in zip(self.toward(options, target),
                                      self.contact_penalty(w, options), strict=True)]


class _FallsBackToCollectSafe(_EvaderBase):
    """An evader behavior that collects safely when it has nothing to act on."""

    def __init__(self, ctx: BehaviorContext) -> None:
        super().__init__(ctx)
        self.fallback = CollectSafe(ctx)

    def reset(self) -> None:
        self.fallback.reset()


class Flee(_FallsBackToCollectSafe):
    """To the cell within `flee_radius_m` that is farthest (in expected path distance)
    from the nearest active pursuer among those I reach first, re-chosen every step. (A
    far target looks safe now but its path often runs past another pursuer; a near one,
    re-chosen every step, steers away from them all.) Nothing to flee from — no active
    pursuer believed within `threat_radius_m` with probability ≥ `_THREAT_PROB` —:
    collect-safe."""

    name = "flee"
    every_step = True

    def __init__(self, ctx: BehaviorContext) -> None:
        super().__init__(ctx)
        self.radius_m = ctx.settings.flee_radius_m
        self.threat_m = ctx.settings.threat_radius_m

    def threatened(self, w: np.ndarray, here: int) -> bool:
        """Whether an active pursuer is credibly within `threat_radius_m` of cell `here`."""
        if w.shape[0] == 0:
            return False
        p = w @ (self.t.distance_m[here] < self.threat_m)
        return bool(p.max() >= _THREAT_PROB)

    def safety(self, w: np.ndarray) -> np.ndarray:
        """(F,) expected path distance from each cell to the nearest active pursuer."""
        return (w @ self.t.distance_m).min(axis=0)

    def target(self, here: int, margin: np.ndarray) -> int:
        """Farthest-from-pursuers cell nearby among those I reach before them."""
        mine = self.t.distance_m[here]
        near = mine <= self.radius_m
        first = np.flatnonzero(near & (mine < margin))
        cand = first if first.size else np.flatnonzero(near)
        best = cand[margin[cand] >= margin[cand].max() - 1e-6]
        return int(best[np.argmin(mine[best])])

    def acts_on_something(self, obs: Observation, here: int) -> bool:
        """A pursuer to flee from (or hide from) is credibly near."""
        return self.threatened(self.active_weights(obs), here)

    def costs(self, obs: Observation, here: int, options: list[int]) -> list[float]:
        w = self.active_weights(obs)
        if not self.threatened(w, here):
            return self.fallback.costs(obs, here, options)
        margin = self.safety(w)
        target = self.target(here, margin)
        return [a + b for a, b in zip(self.toward(options, target),
                                      self.contact_penalty(w, options), strict=True)]


class Hide(Flee):
    """To the nearest cell I reach first that is out of every active pursuer's likely
    line of sight (P(seen) < 1/2, cell-centre sight lines through the walls), preferring
    cells far from them; stays there while it is hidden and safe. Nowhere to hide: flee;
    nothing to hide from (as for flee): collect-safe."""

    name = "hide"
    may_stay = True

    def __init__(self, ctx: BehaviorContext) -> None:
        super().__init__(ctx)
        self._visible = ctx.tables.visible.astype(np.float64)

    def costs(self, obs: Observation, here: int, options: list[int]) -> list[float]:
        w = self.active_weights(obs)
        if not self.threatened(w, here):
            return self.fallback.costs(obs, here, options)
        margin = self.safety(w)
        seen = 1.0 - np.prod(1.0 - w @ self._visible, axis=0)
        mine = self.t.distance_m[here]
        hidden = np.flatnonzero((seen < 0.5) & (mine < margin))
        if hidden.size == 0:
            target = self.target(here, margin)
        elif seen[here] < 0.5 and margin[here] > 2 * self.cell_m:
            target = here
        else:
            target = int(hidden[np.argmin(mine[hidden] - 0.5 * margin[hidden])])
        return [a + b for a, b in zip(self.toward(options, target),
                                      self.contact_penalty(w, options), strict=True)]


class Power(_FallsBackToCollectSafe):
    """Nearest remaining power pellet by path; none left: collect-safe."""

    name = "power"

    def acts_on_something(self, obs: Observation, here: int) -> bool:
        """A power pellet is left."""
        del here
        return bool(obs.power_left.any())

    def costs(self, obs: Observation, here: int, options: list[int]) -> list[float]:
        left = self.t.power_cells[obs.power_left]
        if left.size == 0:
            return self.fallback.costs(obs, here, options)
        target = int(left[np.argmin(self.t.distance_m[here, left])])
        return self.toward(options, target)


class Hunt(_FallsBackToCollectSafe):
    """Chase the nearest scared pursuer (believed cell) that stays scared long enough for
    me to get there at top speed; none: collect-safe."""

    name = "hunt"

    def prey_cell(self, obs: Observation, here: int) -> int:
        """Believed cell of the nearest scared pursuer reachable while it is scared; -1
        for none."""
        row = self.t.rows[here]
        speed = max(obs.max_speed_mps, 1e-6)
        best, best_d = -1, math.inf
        for j in self.ctx.pursuers:
            left_s = float(obs.scared_s[j])
            if left_s <= 0:
                continue
            c = self.believed_cell(obs, j)
            if row[c] / speed < left_s and row[c] < best_d:
                best, best_d = c, row[c]
        return best

    def acts_on_something(self, obs: Observation, here: int) -> bool:
        """A scared pursuer is within reach while it stays scared."""
        return self.prey_cell(obs, here) >= 0

    def costs(self, obs: Observation, here: int, options: list[int]) -> list[float]:
        best = self.prey_cell(obs, here)
        if best < 0:
            return self.fallback.costs(obs, here, options)
        return self.toward(options, best)


BehaviorFactory = Callable[[BehaviorContext], Behavior]

#: Behaviors by role and name: read-only views of `registry.pursuer_behaviors` /
#: `evader_behaviors`, where the names, their classes and their keys are registered (a
#: ``module:attr`` spec naming a `Behavior` factory is in them too).
BEHAVIORS: dict[str, Mapping[str, BehaviorFactory]] = {
    "pursuer": registry.pursuer_behaviors.factories(),
    "evader": registry.evader_behaviors.factories(),
}


class BehaviorSet:
    """The behaviors one robot chooses from, and the grid mover that carries them out.

    Args:
        world: the world.
        navigation: its navigation grid.
        index: the robot.
        names: behavior names (default: the world's ``[behaviors]`` list for the role).

    Raises:
        ValueError: for a name not registered for the robot's role (listing the known).
    """

    def __init__(self, world: World, navigation: NavigationGrid, index: int,
                 names: Sequence[str] | None = None) -> None:
        self.role: Role = world.robots[index].role
        registry = BEHAVIORS[self.role]
        settings = BehaviorParams.from_world(world)
        chosen = settings.names(self.role) if names is None else tuple(names)
        unknown = [n for n in chosen if n not in registry]
        if unknown or not chosen:
            raise ValueError(f"unknown {self.role} behavior {unknown[0]!r}; known: "
                             f"{', '.join(registry)}" if unknown else "no behaviors given")
        self.names: tuple[str, ...] = chosen
        self.index = index
        self.nav = navigation
        samples = antithetic_samples(FeatureParams.from_world(world).samples)
        tables = map_tables(world, navigation)
        self.memory = SearchMemory(sight_lines(tables, world.sensor.max_range_m))
        ctx = BehaviorContext(world, navigation, index, tables,
                              dict(settings.table), samples, self.memory)
        self.behaviors: tuple[Behavior, ...] = tuple(registry[n](ctx) for n in chosen)
        self.hold_steps = 2 * math.ceil(world.move_time_s / world.physics.control_dt_s)
        self.reset(np.random.default_rng(0))

    def __len__(self) -> int:
        return len(self.names)

    def reset(self, rng: np.random.Generator) -> None:
        """Start of an episode; `rng` breaks ties between equally good moves."""
        self.rng = rng
        self._cell = -1
        self._move = int(Move.STAY)
        self._held = 0
        self._last = -1
        self.memory.reset()
        for b in self.behaviors:
            b.reset()

    def command(self, behavior_index: int, obs: Observation) -> Command:
        """The move behavior `behavior_index` makes now (a `Move` int)."""
        x, y = obs.position_m.tolist()
        cell = self.nav.cell_at(x, y)
        behavior = self.behaviors[behavior_index]
        self._held += 1
        if (cell != self._cell or behavior_index != self._last or self._held >= self.hold_steps
                or self._move == Move.STAY or behavior.every_step):
            self._cell, self._held, self._last = cell, 0, behavior_index
            self.memory.look(cell, obs.time_s)
            self._move = self._choose(behavior, obs, cell)
        return self._move

    def acting(self, obs: Observation) -> np.ndarray:
        """(n,) bool: which behaviors have something to act on now (the others would fall
        back to collect-safe). All True when none has: every choice then moves the same
        way, and a mask with no valid action is no use to a learner."""
        x, y = obs.position_m.tolist()
        cell = self.nav.cell_at(x, y)
        mask = np.array([b.acts_on_something(obs, cell) for b in self.behaviors])
        return mask if mask.any() else np.ones(len(mask), dtype=bool)

    def _choose(self, behavior: Behavior, obs: Observation, cell: int) -> int:
        nb = self.nav.neighbours_of(cell)
        moves = [m for m in _MOVING if nb[m] >= 0]
        if behavior.may_stay or not moves:
            moves.append(int(Move.STAY))
        options = [nb[m] if m != Move.STAY else cell for m in moves]
        costs = behavior.costs(obs, cell, options)
        low = min(costs)
        best = [m for m, c in zip(moves, costs, strict=True) if c <= low + 1e-9]
        return best[int(self.rng.random() * len(best))] if len(best) > 1 else best[0]


__all__ = ["BEHAVIORS", "Behavior", "BehaviorContext", "BehaviorParams", "BehaviorSet",
           "SearchMemory",
           "assign_search_goals", "mass_per_distance", "pool_table", "sight_lines"]
