"""Stage 7 — the game: true positions → pellets eaten, captures, score, rewards, episode end.

Scoring follows the Berkeley Pac-Man simulator from the evader's side (docs/design.md, The game):
+10 a pellet, −1 a *move* (continuous time is charged at `time_penalty_per_move` per
`World.move_time_s`, the time the evader needs to cross one cell at top speed), +500 for
the last pellet, −500 on capture, and +200 for touching a scared pursuer, which then
respawns at its start. A power pellet scares every pursuer for `scared_time_s`; scared
pursuers are slower. Power pellets are not needed to clear the board (as in Berkeley).

Order inside a step, as in Berkeley where Pac-Man moves first: pellets, then power
pellets, then the clear check, then contacts with pursuers.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from robopursuit.world import World

Outcome = Literal["captured", "cleared", "timeout"]


@dataclass(frozen=True)
class GameEvents:
    """What happened in one step (indices into the world's pellets and robots)."""

    pellets_eaten: tuple[int, ...] = ()
    power_pellets_eaten: tuple[int, ...] = ()
    pursuers_eaten: tuple[int, ...] = ()
    captured_by: int | None = None


#: The events of a step where nothing happened.
_NOTHING = GameEvents()


@dataclass(frozen=True)
class GameStep:
    """The game's verdict on one step.

    Attributes:
        score_delta: change of the score this step (the evader's reward).
        score: score so far.
        events: what happened.
        terminated: capture or board cleared.
        truncated: time limit reached without termination.
        outcome: how the episode ended, or None while it goes on.
    """

    score_delta: float
    score: float
    events: GameEvents
    terminated: bool
    truncated: bool
    outcome: Outcome | None

    def rewards(self, roles: Sequence[str]) -> np.ndarray:
        """(N,) rewards: the evader gets the score change, every pursuer its negative."""
        return self.score_delta * _reward_signs(tuple(roles))  # × ±1 is exact


@functools.lru_cache(maxsize=16)
def _reward_signs(roles: tuple[str, ...]) -> np.ndarray:
    """(N,) +1 for the evader, −1 for every pursuer (read-only; one per cast, asked every
    step: a cached array times the delta costs a third of building the list each time)."""
    signs = np.array([1.0 if r == "evader" else -1.0 for r in roles])
    signs.setflags(write=False)
    return signs


class Game:
    """Score keeping for one world.

    Args:
        world: the validated world.
    """

    def __init__(self, world: World) -> None:
        self.world = world
        self.spec = world.game
        self.dt_s = world.physics.control_dt_s
        self.evader = world.evader_index
        self.pursuers = np.array(world.pursuer_indices)
        radii = np.array([r.radius_m for r in world.robots])
        self.contact_m = radii[self.pursuers] + radii[self.evader]
        self.eat_radius_m = radii[self.evader]
        self.base_speed_mps = np.array([r.max_speed_mps for r in world.robots])
        self.time_penalty_per_step = (
            self.spec.time_penalty_per_move * self.dt_s / world.move_time_s)
        self._pellets = _PelletBuckets(world.arena.pellets_m, world.arena.cell_m,
                                       self.eat_radius_m)
        self._power = _PelletBuckets(world.arena.power_pellets_m, world.arena.cell_m,
                                     self.eat_radius_m)
        self._pursuer_list = self.pursuers.tolist()
        self._contact_list = self.contact_m.tolist()
        self.reset()

    def reset(self) -> None:
        """A fresh board."""
        self.pellets_left = np.ones(len(self.world.arena.pellets_m), dtype=bool)
        self.power_left = np.ones(len(self.world.arena.power_pellets_m), dtype=bool)
        self.scared_s = np.zeros(self.world.n_robots)
        self.score = 0.0
        self.steps = 0
        self.time_s = 0.0
        self.outcome: Outcome | None = None

    @property
    def over(self) -> bool:
        """True once the episode has ended."""
        return self.outcome is not None

    def max_speeds_mps(self) -> np.ndarray:
        """(N,) every robot's top speed now (scared pursuers are slower)."""
        if not np.count_nonzero(self.scared_s):  # the common case, without the arithmetic
            return self.base_speed_mps.copy()
        factor = np.where(self.scared_s > 0, self.spec.scared_speed_factor, 1.0)
        return self.base_speed_mps * factor

    def step(self, positions_m: np.ndarray) -> GameStep:
        """Score the positions reached at the end of a control step.

        Args:
            positions_m: (N, 2) true positions after physics.
        """
        if self.over:
            raise RuntimeError("the episode is over; reset() the game first")
        spec = self.spec
        self.steps += 1
        self.time_s = self.steps * self.dt_s
        # `np.count_nonzero`, not `.any()`: a C call against NumPy's Python-level reduction
        # wrapper (0.2 µs against 0.7 µs, three asks a step).
        if np.count_nonzero(self.scared_s):
            self.scared_s = np.maximum(self.scared_s - self.dt_s, 0.0)
        delta = -self.time_penalty_per_step
        xy = positions_m.tolist()
        ex, ey = xy[self.evader]

        eaten = self._pellets.reached(ex, ey, self.pellets_left)
        if eaten:
            self.pellets_left[eaten] = False
        delta += spec.pellet_points * len(eaten)
        power = self._power.reached(ex, ey, self.power_left)
        if power:
            self.power_left[power] = False
            self.scared_s[self.pursuers] = spec.scared_time_s

        terminated, outcome = False, None
        eaten_pursuers: list[int] = []
        captured_by = None
        if not np.count_nonzero(self.pellets_left):
            delta += spec.clear_points
            terminated, outcome = True, "cleared"
        else:
            for p, contact in zip(self._pursuer_list, self._contact_list, strict=True):
                px, py = xy[p]
                if (px - ex) ** 2 + (py - ey) ** 2 >= contact * contact:
                    continue
                if self.scared_s[p] > 0:
                    delta += spec.scared_pursuer_points
                    self.scared_s[p] = 0.0
                    eaten_pursuers.append(p)
                elif captured_by is None:
                    captured_by = p
            if captured_by is not None:
                delta += spec.capture_points
                terminated, outcome = True, "captured"

        truncated = not terminated and self.time_s >= spec.time_limit_s - 1e-9
        if truncated:
            outcome = "timeout"
        self.score += delta
        self.outcome = outcome
        if eaten or power or eaten_pursuers or captured_by is not None:
            events = GameEvents(tuple(eaten), tuple(power), tuple(eaten_pursuers), captured_by)
        else:
            events = _NOTHING  # most steps: one shared (immutable) record
        return GameStep(delta, self.score, events, terminated, truncated, outcome)


class _PelletBuckets:
    """Pellets bucketed by grid cell, so a step only looks at those near the evader.

    Each cell within `reach` cells of a pellet's cell holds the (ascending) list of the
    pellets it can reach: a step makes one lookup for the evader's cell instead of one
    per cell of the (2·reach + 1)² block around it (it runs every step, twice).
    """

    def __init__(self, pellets_m: np.ndarray, cell_m: float, radius_m: float) -> None:
        self.xy: list[tuple[float, float]] = [tuple(p) for p in pellets_m.tolist()]
        self.inv_cell = 1.0 / cell_m
        self.reach = math.ceil(radius_m / cell_m)
        self.r2 = radius_m * radius_m
        buckets: dict[tuple[int, int], list[int]] = {}
        for k, (x, y) in enumerate(self.xy):
            buckets.setdefault((int(x * self.inv_cell), int(y * self.inv_cell)), []).append(k)
        r = self.reach
        self.candidates: dict[tuple[int, int], list[int]] = {}
        for (bx, by), members in buckets.items():
            for ix in range(bx - r, bx + r + 1):
                for iy in range(by - r, by + r + 1):
                    self.candidates.setdefault((ix, iy), []).extend(members)
        for members in self.candidates.values():
            members.sort()

    def reached(self, x: float, y: float, left: np.ndarray) -> list[int]:
        """Indices (ascending) of remaining pellets strictly within the radius of (x, y)."""
        found = []
        for p in self.candidates.get((int(x * self.inv_cell), int(y * self.inv_cell)), ()):
            px, py = self.xy[p]
            if left[p] and (px - x) ** 2 + (py - y) ** 2 < self.r2:
                found.append(p)
        return found
