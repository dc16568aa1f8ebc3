"""Controllers: an `Observation` (a robot's own state and beliefs) → a command.

The contract every controller follows (`Controller`, `Observation`, `Decision`,
`ControllerContext`) lives in `robopursuit.contract`; its names are importable from
here too. This module holds the baselines and their registry.

The baselines are the Berkeley Pac-Man simulator's agents in continuous space:

* ``random``: a uniformly random legal move.
* ``directional`` (pursuers): Berkeley's DirectionalGhost. With probability `greed` the move
  that most shortens the path distance to where it *believes* the evader is (when scared:
  that most lengthens it), spread evenly over tied best moves; the remaining probability
  spread over all legal moves.
* ``omniscient`` (pursuers): always the best move, towards the evader's *true* position
  (the simulation feeds it the truth); the bound on what estimation can give.
* ``greedy`` (evader): towards the nearest pellet by path distance; when it believes a
  non-scared pursuer is within `danger_radius_m` of path distance, the move that keeps the
  nearest such pursuer farthest away.

Grid agents move one cell per decision. A continuous robot re-decides when it enters a new
cell (or after two move-times without one, in case it is held up), and in between keeps
its move; `NavigationGrid.move_velocity` turns the move into a lane-keeping velocity.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from robopursuit import registry
from robopursuit.assembly import build_controller
from robopursuit.compiling import njit

# The contract's names, re-exported: code written against this module keeps working.
from robopursuit.contract import Command as Command
from robopursuit.contract import Controller as Controller
from robopursuit.contract import ControllerContext as ControllerContext
from robopursuit.contract import ControllerProtocol as ControllerProtocol
from robopursuit.contract import Decision as Decision
from robopursuit.contract import Observation as Observation
from robopursuit.navigation import Move

if TYPE_CHECKING:
    from robopursuit.world import World

_MOVING_LIST = [int(Move.NORTH), int(Move.SOUTH), int(Move.EAST), int(Move.WEST)]


class GridMover(Controller):
    """Shared machinery of grid agents: re-decide on entering a new cell, else keep going.

    Decisions run once per cell, on plain Python ints and floats: they are in the control
    loop of every step, where NumPy's per-call overhead would dominate.
    """

    learns = False

    def __init__(self, ctx: ControllerContext) -> None:
        self.ctx = ctx
        self.nav = ctx.navigation
        self.world = ctx.world
        self.evader = ctx.world.evader_index
        self.hold_steps = 2 * math.ceil(ctx.world.move_time_s / ctx.world.physics.control_dt_s)
        self.reset(np.random.default_rng(0))

    def reset(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self._cell = -1
        self._move = int(Move.STAY)
        self._held = 0

    def feedback(self, reward: float, obs: Observation, done: bool) -> None:
        del reward, obs, done  # baselines do not learn

    def decide(self, obs: Observation) -> Command:
        cell = self.nav.cell_at(float(obs.position_m[0]), float(obs.position_m[1]))
        self._held += 1
        if cell != self._cell or self._held >= self.hold_steps or self._move == Move.STAY:
            self._cell, self._held = cell, 0
            self._move = self.choose(obs, cell)
        return self._move

    def choose(self, obs: Observation, cell: int) -> int:
        """The move to make from the cell just entered."""
        raise NotImplementedError

    def legal(self, cell: int) -> list[tuple[int, int]]:
        """(move, next cell) for every moving move that leads to a free cell."""
        nb = self.nav.neighbours_of(cell)
        moves = [(m, nb[m]) for m in _MOVING_LIST if nb[m] >= 0]
        return moves or [(int(Move.STAY), cell)]

    def pick(self, options: list[int]) -> int:
        """A uniformly random element."""
        return options[int(self.rng.random() * len(options))]

    def cell_of_belief(self, obs: Observation, target: int) -> int:
        """Cell where this robot believes `target` is."""
        p = obs.beliefs.point_m[target]
        return self.nav.cell_at(float(p[0]), float(p[1]))


class RandomMover(GridMover):
    """A uniformly random legal move."""

    def choose(self, obs: Observation, cell: int) -> int:
        return self.pick([m for m, _ in self.legal(cell)])


@dataclass(frozen=True)
class DirectionalParams:
    """The ``[controllers.directional]`` table as a typed value.

    Attributes:
        greed: chance of the best move (Berkeley's DirectionalGhost: 0.8).
    """

    greed: float

    @classmethod
    def from_world(cls, world: World) -> DirectionalParams:
        """The world's validated table (the one place that reads it; the registry hands
        the same keys to `DirectionalPursuer` as keywords)."""
        return cls(float(world.params["controllers.directional"]["greed"]))


@dataclass(frozen=True)
class GreedyParams:
    """The ``[controllers.greedy]`` table as a typed value.

    Attributes:
        danger_radius_m: path distance within which a believed pursuer makes the greedy
            evader flee (m).
    """

    danger_radius_m: float

    @classmethod
    def from_world(cls, world: World) -> GreedyParams:
        """The world's validated table (the one place that reads it; the registry hands
        the same keys to `GreedyEvader` as keywords)."""
        return cls(float(world.params["controllers.greedy"]["danger_radius_m"]))


class DirectionalPursuer(GridMover):
    """Berkeley's DirectionalGhost on beliefs (see the module docstring)."""

    def __init__(self, ctx: ControllerContext, greed: float) -> None:
        super().__init__(ctx)
        self.greed = greed

    def choose(self, obs: Observation, cell: int) -> int:
        legal = self.legal(cell)
        moves = [m for m, _ in legal]
        column = self.nav.distance_m[:, self.cell_of_belief(obs, self.evader)]
        values = [float(column[c]) for _, c in legal]
        finite = [v for v in values if v != math.inf]
        if not finite:
            return self.pick(moves)
        target = max(finite) if obs.scared_s[obs.index] > 0 else min(finite)
        best = [m for m, v in zip(moves, values, strict=True) if v == target]
        # Berkeley's distribution (greed spread over the best moves, 1 - greed over all
        # legal ones) is this mixture of two uniform choices.
        if self.rng.random() < self.greed:
            return self.pick(best)
        return self.pick(moves)


class OmniscientPursuer(DirectionalPursuer):
    """Always the best move, towards the evader's true position."""

    uses_truth = True

    def __init__(self, ctx: ControllerContext) -> None:
        super().__init__(ctx, greed=1.0)


class GreedyEvader(GridMover):
    """Nearest pellet by path distance; flee when a pursuer is believed near."""

    def __init__(self, ctx: ControllerContext, danger_radius_m: float) -> None:
        super().__init__(ctx)
        self.danger_radius_m = danger_radius_m
        arena = ctx.world.arena
        self.pellet_cells = np.ascontiguousarray(self.nav.cell_of(arena.pellets_m), np.int64)
        self.power_cells = np.ascontiguousarray(self.nav.cell_of(arena.power_pellets_m),
                                                np.int64)
        self.pursuers = list(ctx.world.pursuer_indices)
        self._threats: tuple[Observation | None, list[int]] = (None, [])

    def decide(self, obs: Observation) -> Command:
        threats = self._threat_cells(obs)
        self._threats = (obs, threats)  # `choose` may follow, on the same observation
        if threats and self._move != Move.STAY:
            # Danger is judged every step, not only on entering a cell.
            self._cell = -1
        return super().decide(obs)

    def _threat_cells(self, obs: Observation) -> list[int]:
        """Cells of the non-scared pursuers believed within the danger radius."""
        x, y = obs.position_m.tolist()
        row = self.nav.distance_m[self.nav.cell_at(x, y)]
        scared = obs.scared_s.tolist()
        means = obs.beliefs.point_m.tolist()
        threats = []
        for p in self.pursuers:
            if scared[p] > 0:
                continue
            c = self.nav.cell_at(*means[p])  # `cell_of_belief`, on plain floats
            if row[c] < self.danger_radius_m:
                threats.append(c)
        return threats

    def choose(self, obs: Observation, cell: int) -> int:
        legal = self.legal(cell)
        moves = [m for m, _ in legal]
        nexts = np.array([c for _, c in legal], dtype=np.int64)
        seen, threats = self._threats
        if seen is not obs:
            threats = self._threat_cells(obs)
        if threats:
            clearance = _nearest(self.nav.distance_m, nexts, np.array(threats, np.int64),
                                 np.ones(len(threats), np.bool_)).tolist()
            widest = max(clearance)
            return self.pick([m for m, c in zip(moves, clearance, strict=True) if c == widest])
        to_target = _nearest(self.nav.distance_m, nexts, self.pellet_cells, obs.pellets_left)
        to_target = np.minimum(to_target, _nearest(self.nav.distance_m, nexts,
                                                   self.power_cells, obs.power_left)).tolist()
        shortest = min(to_target)
        if shortest == math.inf:  # nothing left to eat
            return self.pick(moves)
        return self.pick([m for m, d in zip(moves, to_target, strict=True) if d == shortest])


@njit(cache=True)
def _nearest(distance_m: np.ndarray, sources: np.ndarray, cells: np.ndarray,
             take: np.ndarray) -> np.ndarray:
    """(K,) float64: for each source cell, the path distance to the nearest of the
    `cells` where `take` (inf when none is taken)."""
    out = np.full(sources.shape[0], np.inf)
    for k in range(sources.shape[0]):
        row = distance_m[sources[k]]
        for c in range(cells.shape[0]):
            if take[c] and row[cells[c]] < out[k]:
                out[k] = row[cells[c]]
    return out


ControllerFactory = Callable[[ControllerContext], Controller]

#: Controllers by name, per role: read-only views of `registry.pursuer_controllers` /
#: `evader_controllers`, where the names, their code and their keys are registered (a
#: ``module:attr`` spec is in them too).
PURSUER_FACTORIES = registry.pursuer_controllers.factories()
EVADER_FACTORIES = registry.evader_controllers.factories()


def make_controller(name: str, ctx: ControllerContext) -> Controller:
    """Build the controller `name` for robot `ctx.index`: a name registered for the
    robot's role, or a ``module:attr`` spec (a controller class or a factory taking the
    context, or a function ``Observation -> command``; see `robopursuit.usercode`).
    `assembly.build_controller` (which this is, for names) takes every other kind too.

    Raises:
        registry.SpecError: (a `KeyError`) for a name not registered for the robot's role,
            listing the known ones, or a spec that cannot be used, naming it.
    """
    return build_controller(name, ctx)  # type: ignore[return-value]
