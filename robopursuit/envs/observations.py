"""Observation layouts: a robot's `Observation`, or the true state, → a float32 vector.

The encodings only rescale what the estimator already believes (or, for the centralized
`GlobalState`, what is true): no estimate is made here. `MotionObservation` is the motion
envs' vector, `Board` the entries every vector ends with, `motion_vector` the compiled
encoding that `MotionObservation` and the batched `envs.vector` share.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from gymnasium import spaces

from robopursuit.compiling import njit
from robopursuit.contract import Observation

if TYPE_CHECKING:
    from robopursuit.simulation import StepRecord
    from robopursuit.world import World


class Board:
    """The entries both observation vectors end with, as everyone sees them: every
    pursuer's remaining scared time / `scared_time_s`, elapsed time / `time_limit_s`, and
    1 for each pellet and each power pellet still on the board."""

    def __init__(self, world: World) -> None:
        arena = world.arena
        self.pursuers = np.array(world.pursuer_indices, dtype=int)
        self.scared_time_s = world.game.scared_time_s
        self.time_limit_s = world.game.time_limit_s
        #: Names of the entries (all in [0, 1]).
        self.names: list[str] = [f"{world.robots[p].name}.scared" for p in self.pursuers]
        self.names += ["time"]
        self.names += [f"pellet_{k}" for k in range(len(arena.pellets_m))]
        self.names += [f"power_pellet_{k}" for k in range(len(arena.power_pellets_m))]

    def __call__(self, scared_s: np.ndarray, time_s: float, pellets_left: np.ndarray,
                 power_left: np.ndarray) -> np.ndarray:
        """The (len(names),) float64 entries, unclipped: `scared_s` (N,) s, `time_s` s,
        `pellets_left` (P,) and `power_left` (Q,) as 0/1."""
        scared = (scared_s[self.pursuers] / self.scared_time_s if self.scared_time_s > 0
                  else np.zeros(len(self.pursuers)))
        return np.concatenate([scared, [time_s / self.time_limit_s], pellets_left,
                               power_left])


class MotionObservation:
    """Encodes a robot's `Observation` as the motion envs' float32 vector.

    Layout (all dimensionless; `names` gives each entry's name):

    * own state: x / W, y / H, vx / v_max, vy / v_max;
    * for every other robot j, in world order: its believed mean x / W and y / H, believed
      velocity / v_max,j (x, y), the belief's standard deviations σx / W and σy / H and
      their correlation ρ;
    * every pursuer's remaining scared time / `scared_time_s`;
    * elapsed time / `time_limit_s`;
    * 1 for each pellet and each power pellet still on the board, else 0.

    W, H are the arena's width and height, v_max a robot's base top speed. Each entry is
    clipped to its bound in `space`: a robot is inside the arena and no faster than its
    top speed, so a belief mean outside (a noisy fix beyond a wall) is projected back; a
    σ beyond the arena's size says no more than "anywhere", so it is capped at 1.
    """

    def __init__(self, world: World, index: int) -> None:
        self.index = index
        arena = world.arena
        self.size_m = np.array([arena.width_m, arena.height_m])
        self.speed_mps = np.array([r.max_speed_mps for r in world.robots])
        self.others = np.array([j for j in range(world.n_robots) if j != index], dtype=int)
        #: The board entries the vector ends with (`Board`).
        self.board = Board(world)
        robots = world.robots
        names = ["own.x", "own.y", "own.vx", "own.vy"]
        low = [0.0, 0.0, -1.0, -1.0]
        high = [1.0, 1.0, 1.0, 1.0]
        for j in self.others:
            n = robots[j].name
            names += [f"{n}.x", f"{n}.y", f"{n}.vx", f"{n}.vy", f"{n}.sigma_x",
                      f"{n}.sigma_y", f"{n}.rho"]
            low += [0.0, 0.0, -1.0, -1.0, 0.0, 0.0, -1.0]
            high += [1.0] * 7
        names += self.board.names
        low += [0.0] * (len(names) - len(low))
        high += [1.0] * (len(names) - len(high))
        #: Name of each entry of the vector.
        self.names: tuple[str, ...] = tuple(names)
        self.low = np.array(low, dtype=np.float32)
        self.high = np.array(high, dtype=np.float32)
        #: The observation space (one object, reused).
        self.space = spaces.Box(self.low, self.high, dtype=np.float32)

    def __call__(self, obs: Observation) -> np.ndarray:
        """The (len(names),) float32 vector of one observation (a new array each call).

        One compiled call (`motion_vector`): the same operations as `reference`, in the
        same order, so the same bits, at a fraction of the cost of the NumPy calls.
        """
        b, board = obs.beliefs, self.board
        return motion_vector(
            obs.position_m, obs.velocity_mps, b.mean_m, b.velocity_mps, b.cov_m2, self.index,
            self.others, self.size_m, self.speed_mps,
            obs.scared_s, board.pursuers, board.scared_time_s, float(obs.time_s),
            board.time_limit_s, obs.pellets_left, obs.power_left, self.low, self.high)

    def reference(self, obs: Observation) -> np.ndarray:
        """`__call__` in NumPy array operations (the reference the tests compare with)."""
        b = obs.beliefs
        i, others = self.index, self.others
        own = np.concatenate([obs.position_m / self.size_m, obs.velocity_mps / self.speed_mps[i]])
        mean = b.mean_m[others] / self.size_m                       # (K, 2)
        vel = b.velocity_mps[others] / self.speed_mps[others, None]  # (K, 2)
        cov = b.cov_m2[others]                                      # (K, 2, 2)
        var = np.maximum(np.stack([cov[:, 0, 0], cov[:, 1, 1]], axis=1), 0.0)
        std = np.sqrt(var)
        denom = std[:, 0] * std[:, 1]
        rho = np.divide(cov[:, 0, 1], denom, out=np.zeros_like(denom), where=denom > 0)
        tracks = np.concatenate([mean, vel, std / self.size_m, rho[:, None]], axis=1)
        board = self.board(obs.scared_s, obs.time_s, obs.pellets_left, obs.power_left)
        vector = np.concatenate([own, tracks.ravel(), board])
        return np.clip(vector, self.low, self.high).astype(np.float32)


@njit(cache=True)
def motion_vector(position_m: np.ndarray, velocity_mps: np.ndarray, mean_m: np.ndarray,
                   belief_velocity_mps: np.ndarray, cov_m2: np.ndarray, index: int,
                   others: np.ndarray, size_m: np.ndarray, speed_mps: np.ndarray,
                   scared_s: np.ndarray, pursuers: np.ndarray, scared_time_s: float,
                   time_s: float, time_limit_s: float, pellets_left: np.ndarray,
                   power_left: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """`MotionObservation.reference` as one loop: robot `index`'s own state, its beliefs
    (rows of `mean_m`, `belief_velocity_mps` (N, 2), `cov_m2` (N, 2, 2)) of `others`, the
    board; clipped to [low, high] and rounded to float32."""
    n = low.shape[0]
    out = np.empty(n)
    out[0] = position_m[0] / size_m[0]
    out[1] = position_m[1] / size_m[1]
    out[2] = velocity_mps[0] / speed_mps[index]
    out[3] = velocity_mps[1] / speed_mps[index]
    k = 4
    for j in others:
        out[k] = mean_m[j, 0] / size_m[0]
        out[k + 1] = mean_m[j, 1] / size_m[1]
        out[k + 2] = belief_velocity_mps[j, 0] / speed_mps[j]
        out[k + 3] = belief_velocity_mps[j, 1] / speed_mps[j]
        sx = np.sqrt(max(cov_m2[j, 0, 0], 0.0))
        sy = np.sqrt(max(cov_m2[j, 1, 1], 0.0))
        out[k + 4] = sx / size_m[0]
        out[k + 5] = sy / size_m[1]
        denom = sx * sy
        out[k + 6] = cov_m2[j, 0, 1] / denom if denom > 0 else 0.0
        k += 7
    for p in pursuers:
        out[k] = scared_s[p] / scared_time_s if scared_time_s > 0 else 0.0
        k += 1
    out[k] = time_s / time_limit_s
    k += 1
    for left in pellets_left:
        out[k] = 1.0 if left else 0.0
        k += 1
    for left in power_left:
        out[k] = 1.0 if left else 0.0
        k += 1
    vector = np.empty(n, dtype=np.float32)
    for t in range(n):
        v = out[t]
        lo, hi = np.float64(low[t]), np.float64(high[t])
        vector[t] = lo if v < lo else (hi if v > hi else v)
    return vector


class GlobalState:
    """Encodes the true state of a simulation as one float32 vector, for centralized
    training (a critic or mixer that sees everything, as in QMIX or MAPPO; PettingZoo's
    ``state()``).

    Layout (dimensionless, the motion observations' scales; `names` gives each entry):
    every robot in world order: x / W, y / H, vx / v_max, vy / v_max (true state); every
    pursuer's remaining scared time / `scared_time_s`; elapsed time / `time_limit_s`;
    1 for each pellet and each power pellet still on the board.
    """

    def __init__(self, world: World) -> None:
        arena = world.arena
        self.size_m = np.array([arena.width_m, arena.height_m])
        self.speed_mps = np.array([[r.max_speed_mps] for r in world.robots])
        #: The board entries the vector ends with (`Board`).
        self.board = Board(world)
        names: list[str] = []
        for r in world.robots:
            names += [f"{r.name}.x", f"{r.name}.y", f"{r.name}.vx", f"{r.name}.vy"]
        low = [0.0, 0.0, -1.0, -1.0] * world.n_robots
        names += self.board.names
        low += [0.0] * (len(names) - len(low))
        #: Name of each entry of the vector.
        self.names: tuple[str, ...] = tuple(names)
        self.low = np.array(low, dtype=np.float32)
        self.high = np.ones(len(names), dtype=np.float32)
        #: The state space (one object, reused).
        self.space = spaces.Box(self.low, self.high, dtype=np.float32)

    def __call__(self, record: StepRecord) -> np.ndarray:
        """The (len(names),) float32 vector of a step's true state (a new array)."""
        robots = np.concatenate([record.positions_m / self.size_m,
                                 record.velocities_mps / self.speed_mps], axis=1)
        board = self.board(record.scared_s, record.time_s, record.pellets_left,
                            record.power_left)
        vector = np.concatenate([robots.ravel(), board])
        return np.clip(vector, self.low, self.high).astype(np.float32)


__all__ = ["Board", "GlobalState", "MotionObservation", "motion_vector"]
