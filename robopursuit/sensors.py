"""Stage 2 — sensing: true positions → a `Measurements` batch and each robot's `OwnState`.

Every robot measures range and world-frame bearing to every other robot (paper eq. 21–22):

    z_d = d + N(0, σ_d(d)²),   σ_d(d) = range_sigma_m + range_sigma_per_m · d
    z_θ = wrap(θ + N(0, σ_θ²)), θ = atan2(y_t − y_o, x_t − x_o)

A measurement can be missing: beyond `max_range_m`, behind a wall (line of sight), or
dropped at random. Missing entries are NaN with a status code that says why; they are
never zeros. All (observer, target) pairs are computed in one compiled call (numba:
the model branches per pair, which NumPy would pay for in many small array operations);
`measure_pair_reference` is the readable scalar version the tests hold it to.

The noise draws have a fixed shape each step whatever is visible, so the random stream —
and with it the whole episode — does not depend on which measurements happen to be missing.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from robopursuit.compiling import njit
from robopursuit.geometry import wrap_angle
from robopursuit.sight import crosses_any, segment_crosses_reference
from robopursuit.world import SensorSpec


class Status(IntEnum):
    """Why a measurement is or is not there."""

    SEEN = 0
    SELF = 1
    OUT_OF_RANGE = 2
    OCCLUDED = 3
    DROPOUT = 4


#: `Status.SEEN` as a plain int: NumPy compares an array with an `IntEnum` member about
#: six times slower than with an int (3 µs against 0.5 µs on a 5 × 5 array), and the loop
#: asks for `Measurements.seen` every step.
_SEEN = int(Status.SEEN)


@dataclass(frozen=True, eq=False)
class Board:
    """What every robot sees of the game after a step, as a player sees the arcade screen.

    Not a range/bearing measurement, but evidence about where the robots are: only the
    evader eats pellets, so a pellet gone this step says the evader is within its reach of
    it, and one still there says it is not; an eaten pursuer is put back at its start
    (`estimation.particle` reads both).

    Attributes:
        pellets_left: (P,) bool, the pellets still on the board (`Arena.pellets_m` order).
        power_left: (Q,) bool, the same for the power pellets.
        respawned: the robots put back at their start this step.
    """

    pellets_left: np.ndarray
    power_left: np.ndarray
    respawned: tuple[int, ...] = ()


@dataclass(frozen=True, eq=False)
class Measurements:
    """One step's measurements of every target by every observer (observer on axis 0).

    Attributes:
        range_m: (N, N) measured range, NaN where missing.
        bearing_rad: (N, N) measured world-frame bearing in (-π, π], NaN where missing.
        range_sigma_m: (N, N) the sensor's range σ at the *measured* range (what a robot
            would know of its own sensor), NaN where missing.
        bearing_sigma_rad: the bearing σ (the same for every pair).
        status: (N, N) int8 `Status` codes.
        board: the game's board after the step (None where no game is played, e.g. in
            synthetic tests).
    """

    range_m: np.ndarray
    bearing_rad: np.ndarray
    range_sigma_m: np.ndarray
    bearing_sigma_rad: float
    status: np.ndarray
    board: Board | None = None

    @property
    def seen(self) -> np.ndarray:
        """(N, N) bool: which pairs carry a measurement."""
        return self.status == _SEEN


@dataclass(frozen=True, eq=False)
class OwnState:
    """What each robot knows of itself (odometry), observer-indexed.

    Attributes:
        position_m: (N, 2).
        velocity_mps: (N, 2).
    """

    position_m: np.ndarray
    velocity_mps: np.ndarray


def range_sigma(spec: SensorSpec, range_m: np.ndarray | float) -> np.ndarray | float:
    """Range noise σ in metres at a given range."""
    return spec.range_sigma_m + spec.range_sigma_per_m * np.abs(range_m)


class Sensor:
    """The range/bearing sensors of all robots.

    Args:
        spec: sensor parameters from the world.
        sight_edges_m: (E, 4) edges that block line of sight.
        rng: the sensing stage's own generator.
    """

    def __init__(self, spec: SensorSpec, sight_edges_m: np.ndarray,
                 rng: np.random.Generator) -> None:
        self.spec = spec
        self.edges = np.asarray(sight_edges_m, dtype=float).reshape(-1, 4)
        self.rng = rng

    def measure(self, positions_m: np.ndarray, board: Board | None = None) -> Measurements:
        """Measure every pair, with the `board` everyone sees; see `measurements_from`."""
        n = positions_m.shape[0]
        noise = self.rng.standard_normal((2, n, n))
        uniform = self.rng.random((n, n))
        return measurements_from(positions_m, self.spec, self.edges, noise, uniform, board)

    def own_state(self, positions_m: np.ndarray, velocities_mps: np.ndarray) -> OwnState:
        """Each robot's knowledge of its own position and velocity (noisy odometry)."""
        spec = self.spec
        pos, vel = positions_m, velocities_mps
        if spec.own_position_sigma_m > 0:
            pos = pos + self.rng.normal(0.0, spec.own_position_sigma_m, pos.shape)
        if spec.own_velocity_sigma_mps > 0:
            vel = vel + self.rng.normal(0.0, spec.own_velocity_sigma_mps, vel.shape)
        return OwnState(np.array(pos, dtype=float), np.array(vel, dtype=float))


def measurements_from(positions_m: np.ndarray, spec: SensorSpec, sight_edges_m: np.ndarray,
                      noise: np.ndarray, uniform: np.ndarray, board: Board | None = None
                      ) -> Measurements:
    """The sensor model for all pairs at once, given the random draws.

    Args:
        positions_m: (N, 2) true positions.
        spec: sensor parameters.
        sight_edges_m: (E, 4) occluding edges.
        noise: (2, N, N) standard normal draws for range and bearing.
        uniform: (N, N) uniform draws in [0, 1) for dropout.
        board: the board, passed on as `Measurements.board`.

    Returns:
        The `Measurements` of this step.
    """
    n = positions_m.shape[0]
    z_d = np.empty((n, n))
    z_b = np.empty((n, n))
    sigma = np.empty((n, n))
    status = np.empty((n, n), dtype=np.int8)
    edges = sight_edges_m if spec.occlusion else _NO_EDGES
    _sense_kernel(np.ascontiguousarray(positions_m, dtype=np.float64), edges,
                  spec.max_range_m, spec.dropout_prob, spec.range_sigma_m,
                  spec.range_sigma_per_m, spec.bearing_sigma_rad, noise, uniform,
                  z_d, z_b, sigma, status)
    return Measurements(z_d, z_b, sigma, spec.bearing_sigma_rad, status, board)


_NO_EDGES = np.zeros((0, 4))


@njit(cache=True)
def _sense_kernel(pos, edges, max_range, dropout, sigma0, sigma_per_m, sigma_b, noise,
                  uniform, z_d, z_b, sigma, status):  # pragma: no cover - compiled
    """Compiled core of `measurements_from`; fills the four (N, N) output arrays."""
    n = pos.shape[0]
    nan = np.nan
    for i in range(n):
        z_d[i, i] = nan
        z_b[i, i] = nan
        sigma[i, i] = nan
        status[i, i] = 1  # SELF
        for j in range(i + 1, n):
            dx = pos[j, 0] - pos[i, 0]
            dy = pos[j, 1] - pos[i, 1]
            d = np.sqrt(dx * dx + dy * dy)
            # Out of range beats occluded beats dropout (the reference's order of checks).
            blocked = edges.shape[0] > 0 and crosses_any(pos[i, 0], pos[i, 1], pos[j, 0],
                                                         pos[j, 1], edges)
            for o, t, theta in ((i, j, np.arctan2(dy, dx)), (j, i, np.arctan2(-dy, -dx))):
                if d > max_range:
                    code = 2
                elif blocked:
                    code = 3
                elif uniform[o, t] < dropout:
                    code = 4
                else:
                    code = 0
                status[o, t] = code
                if code == 0:
                    r = d + (sigma0 + sigma_per_m * d) * noise[0, o, t]
                    b = theta + sigma_b * noise[1, o, t]
                    b = np.pi - np.mod(np.pi - b, 2.0 * np.pi)
                    z_d[o, t] = r
                    z_b[o, t] = b
                    sigma[o, t] = sigma0 + sigma_per_m * abs(r)
                else:
                    z_d[o, t] = nan
                    z_b[o, t] = nan
                    sigma[o, t] = nan


def measure_pair_reference(observer_m: tuple[float, float], target_m: tuple[float, float],
                           spec: SensorSpec, sight_edges_m: np.ndarray, range_noise: float,
                           bearing_noise: float, uniform: float
                           ) -> tuple[float, float, Status]:
    """One pair, one edge at a time: the readable reference for `measurements_from`.

    Returns:
        (range_m, bearing_rad, status) with NaNs when the measurement is missing.
    """
    dx, dy = target_m[0] - observer_m[0], target_m[1] - observer_m[1]
    d = float(np.hypot(dx, dy))
    if d > spec.max_range_m:
        return np.nan, np.nan, Status.OUT_OF_RANGE
    if spec.occlusion and any(segment_crosses_reference(observer_m, target_m, tuple(e))
                              for e in sight_edges_m):
        return np.nan, np.nan, Status.OCCLUDED
    if uniform < spec.dropout_prob:
        return np.nan, np.nan, Status.DROPOUT
    z_d = d + (spec.range_sigma_m + spec.range_sigma_per_m * d) * range_noise
    z_b = float(wrap_angle(np.arctan2(dy, dx) + spec.bearing_sigma_rad * bearing_noise))
    return z_d, z_b, Status.SEEN
