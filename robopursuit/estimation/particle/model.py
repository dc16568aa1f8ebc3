"""The particle filter's model: its constants, the lane motion model and the per-arena
tables the kernels look up (the filter itself: `robopursuit.estimation.particle`).

`LaneModel` is how a particle moves (fitted by ``robopursuit calibrate``), `ParticleMap`
the arena as flat arrays, `PelletBoard` the pellets as the board's likelihood reads them;
the module constants are the model's fixed choices, each with the measurement behind it.
The kernels receive every one of them at run time, in their parameter structures
(`kernels.FilterConstants`, `kernels.Motion`), never as globals: numba keys its on-disk
cache by the kernels' own source file, so a kernel that froze a constant of this module
into its machine code would not see it change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robopursuit.estimation.grid import grid_model
from robopursuit.estimation.params import EstimationParams
from robopursuit.navigation import Move, per_arena_content
from robopursuit.sensors import Board
from robopursuit.world import Arena, World

#: Resample when the effective sample size falls below this fraction of the particles.
RESAMPLE_ESS = 0.5
#: Smallest P(seen | particle) used with a measurement: the cell-level line of sight may
#: call a particle hidden that the exact one would not.
SEEN_FLOOR = 1e-3
#: Restart a pair from every free cell when the misses since its last sighting had, under
#: its belief, a probability below this (a respawned target keeps being missed where it
#: was: each miss there has the dropout probability, and normalizing alone would keep the
#: belief there). With 5 % dropout: five misses in full view, half a second. Measured on
#: `classic` (10 episodes, docs/results.md, Estimation): 1e-3 gives the best log-likelihood but
#: spreads beliefs that were nearly right (RMSE 1.85 m), 1e-6 and 1e-12 agree (1.79 m).
LOST_EVIDENCE = 1e-6
#: Share of a lost pursuer's particles restarted at its own start, where the game respawns an
#: eaten pursuer (the rest over every free cell), and of a pursuer's particles' jumps that
#: land there — when the filter does not read the board, which announces every respawn.
RESPAWN_SHARE = 0.5
#: The board's likelihood of an evader particle within its reach of a pellet still on the
#: board (the evader would have eaten it): not 0, because a particle follows the lanes only
#: as closely as the lane model does.
BOARD_FLOOR = 1e-3
#: A measured pair keeps ``particle_count_seen`` particles per this σ² (per axis) of its
#: weighted cloud: a cloud the lanes and the sensor hold within 0.1 m keeps the fewest, a
#: wider one (far off, in the open) more, up to all P. Measured (10 episodes, `estimate`):
#: on `open` 0.2 / 0.1 / 0.05 m read log-likelihood −0.41 / −0.26 / +0.09 (all P when seen:
#: +0.26); on `classic` 0.1 m costs 1 % more particles than none at all.
TIGHT_SPREAD_M = 0.1
#: The move that turns back, indexed by `Move` (STAY stays).
REVERSE = np.array([Move.STAY, Move.SOUTH, Move.NORTH, Move.WEST, Move.EAST], dtype=np.int64)


@dataclass(frozen=True)
class LaneModel:
    """The particles' motion model (see the module docstring).

    Attributes:
        speed_tau_s: time constant with which a particle's speed returns to top speed.
        speed_sigma_mps2: σ of the speed's noise per second.
        turn_weight: choice weight of a turn, relative to going straight on (1).
        reverse_weight: choice weight of turning back.
        jump_prob: chance per step that a particle moves to a uniformly drawn free cell.
    """

    speed_tau_s: float
    speed_sigma_mps2: float
    turn_weight: float
    reverse_weight: float
    jump_prob: float = 0.0

    def speed_decay(self, dt_s: float) -> float:
        """φ = exp(−dt/τ): the share of the speed deficit kept over one step."""
        return math.exp(-dt_s / self.speed_tau_s) if self.speed_tau_s > 0 else 0.0


class ParticleMap:
    """What the particle filter looks up per arena, as flat arrays for the kernels.

    Attributes:
        cell_m, nx, ny: the arena grid.
        free_flat: (ny·nx,) free-cell index of each grid cell, -1 where blocked.
        nearest_flat: (ny·nx,) the nearest free cell of each grid cell.
        neighbours: (F, 5) free cell reached by each `Move`, -1 where blocked.
        centres_m: (F, 2) free-cell centres.
        visibility: (F, F) cell-to-cell line of sight (`grid.GridModel.visibility`).
    """

    def __init__(self, arena: Arena) -> None:
        model = grid_model(arena)
        nav = model.nav
        self.cell_m = float(arena.cell_m)
        self.ny, self.nx = nav.shape
        self.free_flat = np.ascontiguousarray(nav.free_index.ravel(), dtype=np.int64)
        self.nearest_flat = np.ascontiguousarray(nav._nearest_free.ravel(), dtype=np.int64)
        self.neighbours = np.ascontiguousarray(nav.neighbours, dtype=np.int64)
        self.centres_m = np.ascontiguousarray(nav.free_centres_m, dtype=np.float64)
        self.visibility = np.ascontiguousarray(model.visibility, dtype=np.float64)

        self._log_seen: dict[float, np.ndarray] = {}

    @property
    def n_free(self) -> int:
        """Number of free cells F."""
        return self.centres_m.shape[0]

    def log_seen(self, dropout_prob: float) -> np.ndarray:
        """(F, F) log P(seen | target in cell j, observer in cell i) within range:
        log max((1 − p_dropout)·vis, `SEEN_FLOOR`) (cached per dropout probability)."""
        table = self._log_seen.get(dropout_prob)
        if table is None:
            table = np.log(np.maximum((1.0 - dropout_prob) * self.visibility, SEEN_FLOOR))
            self._log_seen[dropout_prob] = table
        return table

    def cell_of(self, position_m: np.ndarray) -> np.ndarray:
        """Free-cell index of (..., 2) positions (the nearest free one in a blocked cell)."""
        inv_cell = 1.0 / self.cell_m  # multiplied, as in the kernels
        ix = np.clip((position_m[..., 0] * inv_cell).astype(np.int64), 0, self.nx - 1)
        iy = np.clip((position_m[..., 1] * inv_cell).astype(np.int64), 0, self.ny - 1)
        return self.nearest_flat[iy * self.nx + ix]


class PelletBoard:
    """The pellets as the board's likelihood reads them (`board_log_reference`).

    Attributes:
        pellets_m: (M, 2) the pellets, then the power pellets (the order of `left`).
        eat_radius_m: the evader's reach (`game.Game`: a pellet strictly within it is eaten).
        cell_start, cell_list: per grid cell c (row-major), `cell_list[cell_start[c]:
            cell_start[c + 1]]` are the pellets whose reach overlaps the cell's square.
    """

    def __init__(self, pellets_m: np.ndarray, eat_radius_m: float, cell_m: float, nx: int,
                 ny: int) -> None:
        self.pellets_m = np.ascontiguousarray(pellets_m, dtype=np.float64).reshape(-1, 2)
        self.eat_radius_m = float(eat_radius_m)
        by_cell: list[list[int]] = [[] for _ in range(nx * ny)]
        r = self.eat_radius_m
        for e, (x, y) in enumerate(self.pellets_m.tolist()):
            rows = range(max(int((y - r) // cell_m), 0), min(int((y + r) // cell_m), ny - 1) + 1)
            columns = range(max(int((x - r) // cell_m), 0),
                            min(int((x + r) // cell_m), nx - 1) + 1)
            for iy in rows:
                for ix in columns:
                    by_cell[iy * nx + ix].append(e)
        self.cell_start = np.cumsum([0] + [len(c) for c in by_cell]).astype(np.int64)
        self.cell_list = np.array([e for c in by_cell for e in c], dtype=np.int64)

    @classmethod
    def of(cls, world: World) -> PelletBoard:
        """The (cached) board of a world: its pellets and power pellets, its evader's reach
        (built once per arena content and reach: every episode builds its estimator)."""
        arena = world.arena
        reach = float(world.robots[world.evader_index].radius_m)
        boards = _pellet_boards(arena)
        board = boards.get(reach)
        if board is None:
            pm = particle_map(arena)
            pellets = np.concatenate([np.reshape(arena.pellets_m, (-1, 2)),
                                      np.reshape(arena.power_pellets_m, (-1, 2))])
            board = boards[reach] = cls(pellets, reach, pm.cell_m, pm.nx, pm.ny)
        return board

    def left(self, board: Board) -> np.ndarray:
        """(M,) bool, which of the pellets are still on `board`."""
        return np.concatenate([board.pellets_left, board.power_left])


@per_arena_content(kept=8)
def _pellet_boards(arena: Arena) -> dict[float, PelletBoard]:
    """The `PelletBoard`s of an arena built so far, by the evader's reach."""
    del arena  # the key of the cache: `PelletBoard.of` fills the dict
    return {}


@per_arena_content(kept=8)
def particle_map(arena: Arena) -> ParticleMap:
    """The (cached) `ParticleMap` of an arena: built once per arena content, so the
    worlds an experiment derives from one map share it."""
    return ParticleMap(arena)


def lane_model(world: World) -> LaneModel:
    """The world's `[estimation]` motion model of the particle filter."""
    est = EstimationParams.from_world(world)
    return LaneModel(est.particle_speed_tau_s, est.particle_speed_sigma_mps2,
                     est.particle_turn_weight, est.particle_reverse_weight,
                     est.particle_jump_prob)


__all__ = [
    "BOARD_FLOOR",
    "LOST_EVIDENCE",
    "RESAMPLE_ESS",
    "RESPAWN_SHARE",
    "REVERSE",
    "SEEN_FLOOR",
    "TIGHT_SPREAD_M",
    "LaneModel",
    "ParticleMap",
    "PelletBoard",
    "lane_model",
    "particle_map",
]
