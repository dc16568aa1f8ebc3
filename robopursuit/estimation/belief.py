"""Beliefs: what estimators produce and everything downstream reads.

`Beliefs` is the batch (observer on axis 0, target on axis 1), and declares the fields;
`BeliefRow` is one observer's row of it and `Belief` one pair's: views with the same
fields, without the leading axes (`Beliefs.row`, `Beliefs.of`). All answer the
probability questions that features are built from:

* ``prob_within``: P(‖target − point‖ < r);
* ``prob_nearer``: P(target nearer to point a than to point b);
* ``prob_in_cells``: P(target in a set of grid cells);
* ``samples``: position samples;
* ``age_s``: how stale each belief is (seconds since the observer last measured the target).

The batched forms on `Beliefs` answer for every target of one observer in one call, which
is how features use them each step. Gaussian beliefs (``raw``, ``polar``, ``ukf``) answer
with deterministic numerical integration (`probability`: smooth in the inputs, absolute
error below 1e-9 for P(d < r)); grid beliefs (``grid``) answer by summing cell masses, each
cell split into 3×3 sub-cells for the disk and half-plane predicates; particle beliefs
(``particle``) answer by weighted sums over their particles, exactly for the particle set.
Nothing here draws episode randomness unless a generator is passed to ``samples``.
"""

from __future__ import annotations

import functools
from collections import namedtuple
from dataclasses import MISSING, dataclass, fields, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from robopursuit.estimation.probability import (
    gaussian_cell_masses,
    gaussian_prob_nearer,
    gaussian_prob_within,
)

if TYPE_CHECKING:
    from robopursuit.sensors import OwnState

#: Fixed standard-normal draws for samples of Gaussian beliefs. A fixed, antithetic set
#: (128 draws, then their negatives) makes sample-based statistics deterministic and
#: unbiased for symmetric predicates.
_N_SAMPLES = 256
_HALF = np.random.default_rng(20240613).standard_normal((_N_SAMPLES // 2, 2))
STANDARD_SAMPLES = np.concatenate([_HALF, -_HALF])
#: Fixed offsets (in cells, in [-0.5, 0.5)) that spread grid samples over their cell.
_CELL_JITTER = np.random.default_rng(20240614).random((_N_SAMPLES, 2)) - 0.5
#: Smallest kernel σ (m) of a particle belief's density (`particle_kernel_variance`).
#: Resampling collapses a cloud the sensor keeps in sight onto few distinct particles on
#: the lane's centre line, while the robots stray from it (the lane model leaves their
#: lateral error out). Measured on `classic` (3 episodes, docs/results.md, Estimation): with
#: 0.05 m the truth falls in the belief's 90 % region in 76 % of the samples, with
#: 0.15 m in 95 %, with 0.1 m in 91 %.
PARTICLE_KERNEL_FLOOR_M = 0.1
#: Sub-cell points, in cells from the centre, for the grid's disk and half-plane sums.
_SUB = (np.arange(3) + 0.5) / 3 - 0.5
_SUB_DX, _SUB_DY = (a.ravel() for a in np.meshgrid(_SUB, _SUB, indexing="xy"))


@dataclass(frozen=True, eq=False)
class Beliefs:
    """Every observer's belief about every target.

    Attributes:
        mean_m: (N, N, 2) believed position of target j by observer i.
        velocity_mps: (N, N, 2) believed velocity (zeros for estimators without one).
        cov_m2: (N, N, 2, 2) position covariance (symmetric positive-definite); for grid
            beliefs the covariance of the cell mass (plus the spread within a cell), for
            particle beliefs that of the particles plus their kernel
            (`particle_kernel_variance`).
        cell_mass: (N, N, ny, nx) grid belief (sums to 1 over [i, j]), or None for Gaussian
            estimators.
        cell_m: cell edge of `cell_mass` and of the arena grid (origin at (0, 0)).
        particles_m: (N, N, P, 2) particle positions of a particle belief, or None; a
            robot's particles of itself all sit at its own position.
        particle_weights: (N, N, P) their weights (each [i, j] row sums to 1), or None.
        age_s: (N, N) seconds since observer i last measured target j; ``inf`` when it has
            not measured it since the episode started or since the target respawned (a
            respawn puts a robot somewhere no earlier measurement describes); 0 on the
            diagonal. The simulation fills it the same way whatever the estimator (see
            `Simulation`); truth beliefs are never stale (zeros). None when built without
            one (a `Beliefs` made outside a simulation): then every belief counts as fresh,
            so behaviors act on it as on a belief measured just now.
        points_m: (N, N, 2) `point_m` as the estimator already computed it (the particle
            filter does, in the same pass as its other summaries), or None: derived on
            first use.
    """

    mean_m: np.ndarray
    velocity_mps: np.ndarray
    cov_m2: np.ndarray
    cell_mass: np.ndarray | None = None
    cell_m: float = 1.0
    particles_m: np.ndarray | None = None
    particle_weights: np.ndarray | None = None
    age_s: np.ndarray | None = None
    points_m: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of robots."""
        return self.mean_m.shape[0]

    @functools.cached_property
    def point_m(self) -> np.ndarray:
        """(N, N, 2) the single point where each target is believed to be: what
        behaviors and baselines steer by.

        The mean of a Gaussian belief (its mode too). For a grid belief the centre of
        its most probable cell: a grid belief can have several modes, and the mean of
        two modes lies where the target is not (on `classic`, learned pursuers steering
        by the grid mean scored −175 over 3 seeds, by its mode −310, as well as with the
        true state). For a particle belief, likewise, the most probable arena cell (the
        largest particle weight) and in it the weighted mean of its particles. A robot's
        belief of itself is its own position either way.
        """
        if self.points_m is not None:
            return self.points_m
        point = _believed_points(self.mean_m, self.cell_mass, self.cell_m, self.particles_m,
                                 self.particle_weights)
        if point is not self.mean_m:
            own = np.arange(min(point.shape[:2]))
            point[own, own] = self.mean_m[own, own]
        return point

    def with_self(self, own: OwnState) -> Beliefs:
        """A copy in which each robot's belief of itself is its own state."""
        idx = np.arange(self.n)
        mean, vel, cov = self.mean_m.copy(), self.velocity_mps.copy(), self.cov_m2.copy()
        mean[idx, idx] = own.position_m
        vel[idx, idx] = own.velocity_mps
        cov[idx, idx] = np.eye(2) * 1e-12
        parts, weights = self.particles_m, self.particle_weights
        if parts is not None and weights is not None:
            parts, weights = parts.copy(), weights.copy()
            parts[idx, idx] = own.position_m[:, None, :]
            weights[idx, idx] = 1.0 / weights.shape[-1]
        points = self.points_m
        if points is not None:
            points = points.copy()
            points[idx, idx] = own.position_m
        return replace(self, mean_m=mean, velocity_mps=vel, cov_m2=cov, particles_m=parts,
                       particle_weights=weights, points_m=points)

    def age_of(self, observer: int, target: int) -> float:
        """Seconds since `observer` last measured `target` (0 when `age_s` is not kept)."""
        return 0.0 if self.age_s is None else float(self.age_s[observer, target])

    def with_age(self, age_s: np.ndarray) -> Beliefs:
        """A copy carrying `age_s` ((N, N) seconds since each pair's last measurement).

        The simulation makes one every step, so the fields are copied as they stand
        (`dataclasses.replace` re-runs the frozen per-field __init__: 3.7 against 0.7 µs);
        a `point_m` already computed comes along, as it does not depend on the ages.
        """
        aged = object.__new__(type(self))
        aged.__dict__.update(self.__dict__)
        aged.__dict__["age_s"] = age_s
        return aged

    def row(self, observer: int) -> BeliefRow:
        """What `observer` believes of every robot (the row view, `BeliefRow`)."""
        return BeliefRow.from_beliefs(self, observer)

    def of(self, observer: int, target: int) -> Belief:
        """One observer's belief about one target (the pair view, `Belief`)."""
        i, j = observer, target
        return tuple.__new__(Belief, tuple(
            v[i, j] if isinstance(v, np.ndarray) else v
            for v in (getattr(self, n) for n in VIEW_FIELDS)))

    def _particles_of(self, observer: int) -> tuple[np.ndarray, np.ndarray] | None:
        """(N, P, 2) particles and (N, P) weights of one observer, or None."""
        if self.particles_m is None or self.particle_weights is None:
            return None
        return self.particles_m[observer], self.particle_weights[observer]

    # -- batched queries: one observer, every target -----------------------------------

    def prob_within(self, observer: int, point_m: np.ndarray,
                    radius_m: float | np.ndarray) -> np.ndarray:
        """P(‖target − point‖ < radius) for every target of one observer.

        Args:
            observer: the observer's index.
            point_m: (2,) one point for all targets, or (N, 2) one per target.
            radius_m: a radius, or (N,) one per target.

        Returns:
            (N,) probabilities (the observer's own entry is about itself).
        """
        if (pw := self._particles_of(observer)) is not None:
            k = pw[0].shape[0]
            d = pw[0] - np.broadcast_to(np.asarray(point_m, float), (k, 2))[:, None, :]
            r = np.broadcast_to(np.asarray(radius_m, float), (k,))[:, None]
            return (pw[1] * ((d * d).sum(-1) < r * r)).sum(axis=-1)
        if self.cell_mass is not None:
            return _grid_prob_within(self.cell_mass[observer], self.cell_m,
                                     np.asarray(point_m, float), radius_m)
        return gaussian_prob_within(self.mean_m[observer], self.cov_m2[observer],
                                    point_m, radius_m)

    def prob_nearer(self, observer: int, a_m: np.ndarray, b_m: np.ndarray) -> np.ndarray:
        """P(target nearer to a than to b) (Euclidean) for every target of one observer.

        Args:
            observer: the observer's index.
            a_m, b_m: (2,) or (N, 2) points.

        Returns:
            (N,) probabilities.
        """
        if (pw := self._particles_of(observer)) is not None:
            k = pw[0].shape[0]
            a = np.broadcast_to(np.asarray(a_m, float), (k, 2))[:, None, :]
            b = np.broadcast_to(np.asarray(b_m, float), (k, 2))[:, None, :]
            da, db = pw[0] - a, pw[0] - b
            return (pw[1] * ((da * da).sum(-1) < (db * db).sum(-1))).sum(axis=-1)
        if self.cell_mass is not None:
            return _grid_prob_nearer(self.cell_mass[observer], self.cell_m,
                                     np.asarray(a_m, float), np.asarray(b_m, float))
        return gaussian_prob_nearer(self.mean_m[observer], self.cov_m2[observer], a_m, b_m)

    def prob_in_cells(self, observer: int, cells: np.ndarray) -> np.ndarray:
        """P(target in a set of grid cells) for every target of one observer.

        Args:
            observer: the observer's index.
            cells: (ny, nx) bool mask over the arena grid (cells of edge `cell_m`, origin
                at (0, 0)); Gaussian beliefs are integrated over each cell's square.

        Returns:
            (N,) probabilities.
        """
        mask = np.asarray(cells, dtype=bool)
        if (pw := self._particles_of(observer)) is not None:
            ny, nx = mask.shape
            inv = 1.0 / self.cell_m
            ix = np.clip((pw[0][..., 0] * inv).astype(np.int64), 0, nx - 1)
            iy = np.clip((pw[0][..., 1] * inv).astype(np.int64), 0, ny - 1)
            return (pw[1] * mask[iy, ix]).sum(axis=-1)
        if self.cell_mass is not None:
            return (self.cell_mass[observer] * mask).sum(axis=(-2, -1))
        return _gaussian_prob_in_cells(self.mean_m[observer], self.cov_m2[observer], mask,
                                       self.cell_m)

    def samples(self, observer: int, n_samples: int = _N_SAMPLES,
                rng: np.random.Generator | None = None) -> np.ndarray:
        """(N, S, 2) position samples of every target, for one observer.

        Deterministic (fixed draws) unless `rng` is given. Gaussian beliefs use the fixed
        antithetic standard-normal set; grid beliefs stratified inverse-CDF draws over the
        cells, spread uniformly within each cell; particle beliefs are resampled
        systematically (offset ½, or one uniform per target from `rng`).
        """
        if (pw := self._particles_of(observer)) is not None:
            k = pw[0].shape[0]
            offset = np.full(k, 0.5) if rng is None else rng.random(k)
            cdf = np.cumsum(pw[1], axis=-1)
            out = np.empty((k, n_samples, 2))
            for j in range(k):
                u = (offset[j] + np.arange(n_samples)) / n_samples * cdf[j, -1]
                idx = np.minimum(np.searchsorted(cdf[j], u, side="right"), cdf.shape[1] - 1)
                out[j] = pw[0][j, idx]
            return out
        if self.cell_mass is not None:
            return np.stack([_grid_samples(m, self.cell_m, n_samples, rng)
                             for m in self.cell_mass[observer]])
        z = _standard_normal(n_samples) if rng is None else rng.standard_normal((n_samples, 2))
        chol = _safe_cholesky(self.cov_m2[observer])  # (N, 2, 2)
        return self.mean_m[observer][:, None, :] + z @ np.swapaxes(chol, -1, -2)


def _believed_points(mean_m: np.ndarray, cell_mass: np.ndarray | None, cell_m: float,
                     particles_m: np.ndarray | None, particle_weights: np.ndarray | None
                     ) -> np.ndarray:
    """(N, M, 2) `Beliefs.point_m` before each robot's belief of itself is set: `mean_m`
    itself for Gaussian beliefs, else a new array (see `Beliefs.point_m`)."""
    if particles_m is not None and particle_weights is not None:
        from robopursuit.estimation.belief_kernels import particle_modes  # numba

        n, m, p, _ = particles_m.shape
        modes = particle_modes(particles_m.reshape(n * m, p, 2),
                               particle_weights.reshape(n * m, p), cell_m)
        return modes.reshape(n, m, 2)
    if cell_mass is None:
        return mean_m
    n, m, _, nx = cell_mass.shape
    iy, ix = np.divmod(cell_mass.reshape(n, m, -1).argmax(axis=-1), nx)
    return np.stack([(ix + 0.5) * cell_m, (iy + 0.5) * cell_m], axis=-1)


# ----------------------------------------------------------------------------------------
# The row and pair views: `Beliefs`' fields, without its leading axes
# ----------------------------------------------------------------------------------------

#: The fields of a view, in order: `Beliefs`' own (declared there, once), with
#: ``points_m`` (what an estimator may hand in) as ``point_m`` (in a view always filled).
VIEW_FIELDS: tuple[str, ...] = tuple("point_m" if f.name == "points_m" else f.name
                                     for f in fields(Beliefs))
#: The defaults of the fields that have one (`Beliefs`' own; None for ``point_m``).
_VIEW_DEFAULTS = tuple(f.default for f in fields(Beliefs) if f.default is not MISSING)


def _lift(value: Any, axes: tuple[None, ...]) -> Any:
    """An array field with leading axes added back (None and numbers unchanged)."""
    return value[axes] if isinstance(value, np.ndarray) else value


class _View:
    """What a row and a pair view share: back to a one-observer batch, and its queries."""

    __slots__ = ()
    _AXES: tuple[None, ...] = ()

    def _batch(self) -> Beliefs:
        """This view as a batch with one observer (and, for a pair, one target)."""
        values = self._asdict()  # type: ignore[attr-defined]
        return Beliefs(*(_lift(values[n], self._AXES) for n in VIEW_FIELDS))


class BeliefRow(_View, namedtuple("BeliefRow", ("observer", *VIEW_FIELDS),
                                  defaults=_VIEW_DEFAULTS)):
    """What one robot believes of every robot: row `observer` of a `Beliefs` batch
    (`Beliefs.row`).

    The fields are `Beliefs`' (see there), each without the observer axis: every array
    has the targets on axis 0 (entry `observer` is the robot's own state); `point_m` is
    `Beliefs.point_m`'s row. The same questions as `Beliefs`, for this observer. Nothing
    in a row (or in the `Observation` that carries it) is another robot's belief.

    Immutable and cheap to build (a named tuple: the loop makes one per robot and
    step). The arrays are read-only by contract: they are NumPy views of the
    step's estimate, not copies (copying them for every robot at every step made the
    whole loop about 7 % slower; Python cannot hide memory from code that goes looking
    through a view's ``.base``).

    The fields after ``observer`` (``mean_m``, ``velocity_mps``, ``cov_m2``,
    ``cell_mass``, ``cell_m``, ``particles_m``, ``particle_weights``, ``age_s``,
    ``point_m``) are `Beliefs`' fields, row ``observer`` of each (``point_m`` derived
    when built without one).

    Attributes:
        observer: whose beliefs these are (the robot's index).
    """

    __slots__ = ()
    _AXES = (None,)

    def __new__(cls, *args: Any, **kwargs: Any) -> BeliefRow:
        row = super().__new__(cls, *args, **kwargs)
        if row.point_m is None:  # built by hand: the point its beliefs give
            lifted = row._batch()
            point = _believed_points(lifted.mean_m, lifted.cell_mass, row.cell_m,
                                     lifted.particles_m, lifted.particle_weights)[0]
            if point is not row.mean_m:
                point[row.observer] = row.mean_m[row.observer]  # its belief of itself
            row = row._replace(point_m=point)
        return row

    @classmethod
    def from_beliefs(cls, beliefs: Beliefs, observer: int) -> BeliefRow:
        """Row `observer` of a batch (views of its arrays, see the class docstring)."""
        i = observer
        mass, parts, weights = beliefs.cell_mass, beliefs.particles_m, beliefs.particle_weights
        age = beliefs.age_s
        # tuple.__new__ directly: the loop builds one row per robot and step, and the
        # named tuple's own __new__ (a Python function) would double the cost.
        return tuple.__new__(cls, (
            i, beliefs.mean_m[i], beliefs.velocity_mps[i], beliefs.cov_m2[i],
            None if mass is None else mass[i], beliefs.cell_m,
            None if parts is None else parts[i], None if weights is None else weights[i],
            None if age is None else age[i], beliefs.point_m[i]))

    @property
    def n(self) -> int:
        """Number of robots (targets)."""
        return self.mean_m.shape[0]

    @property
    def batch(self) -> Beliefs:
        """This row as a one-observer `Beliefs` batch (observer 0), for code written
        against the batched API; it holds nothing but this row (built on each use)."""
        return self._batch()

    def age_of(self, target: int) -> float:
        """Seconds since this robot last measured `target` (0 when ages are not kept)."""
        return 0.0 if self.age_s is None else float(self.age_s[target])

    def of(self, target: int) -> Belief:
        """The belief about one target (the pair view)."""
        return self._batch().of(0, target)

    def prob_within(self, point_m: np.ndarray, radius_m: float | np.ndarray) -> np.ndarray:
        """(N,) P(‖target − point‖ < radius) for every target (`Beliefs.prob_within`)."""
        return self._batch().prob_within(0, point_m, radius_m)

    def prob_nearer(self, a_m: np.ndarray, b_m: np.ndarray) -> np.ndarray:
        """(N,) P(target nearer to a than to b) for every target."""
        return self._batch().prob_nearer(0, a_m, b_m)

    def prob_in_cells(self, cells: np.ndarray) -> np.ndarray:
        """(N,) P(target in the cells of a (ny, nx) bool mask) for every target."""
        return self._batch().prob_in_cells(0, cells)

    def samples(self, n_samples: int = 256, rng: np.random.Generator | None = None
                ) -> np.ndarray:
        """(N, S, 2) position samples of every target (deterministic unless `rng`)."""
        return self._batch().samples(0, n_samples, rng)


class Belief(_View, namedtuple("Belief", VIEW_FIELDS,
                               defaults=_VIEW_DEFAULTS)):
    """One target as one observer believes it to be: entry [observer, target] of a
    `Beliefs` batch (`Beliefs.of`).

    The fields are `Beliefs`' (see there), each without the observer and target axes
    (``age_s`` a number, or None; ``point_m`` derived when built without one); the
    queries are `Beliefs`', for this one pair, each answering a number.
    """

    __slots__ = ()
    _AXES = (None, None)

    def __new__(cls, *args: Any, **kwargs: Any) -> Belief:
        pair = super().__new__(cls, *args, **kwargs)
        if pair.point_m is None:  # built by hand: the point its belief gives
            lifted = pair._batch()
            pair = pair._replace(point_m=_believed_points(
                lifted.mean_m, lifted.cell_mass, pair.cell_m, lifted.particles_m,
                lifted.particle_weights)[0, 0])
        return pair

    def samples(self, n_samples: int = _N_SAMPLES,
                rng: np.random.Generator | None = None) -> np.ndarray:
        """(S, 2) position samples (deterministic unless `rng` is given)."""
        return self._batch().samples(0, n_samples, rng)[0]

    def prob_within(self, point_m: np.ndarray, radius_m: float) -> float:
        """P(‖target − point‖ < radius)."""
        return float(self._batch().prob_within(0, point_m, radius_m)[0])

    def prob_nearer(self, a_m: np.ndarray, b_m: np.ndarray) -> float:
        """P(target is nearer to point a than to point b)."""
        return float(self._batch().prob_nearer(0, a_m, b_m)[0])

    def prob_in_cells(self, cells: np.ndarray) -> float:
        """P(target in the cells of a (ny, nx) bool mask)."""
        return float(self._batch().prob_in_cells(0, cells)[0])


def __getattr__(name: str) -> Any:
    """`particle_modes`, importable from here as before (it lives in `belief_kernels`,
    with numba)."""
    if name == "particle_modes":
        from robopursuit.estimation.belief_kernels import particle_modes

        return particle_modes
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _standard_normal(n_samples: int) -> np.ndarray:
    """`n_samples` fixed antithetic standard-normal draws (a prefix of the fixed set's
    halves, or a larger fixed set)."""
    half = _HALF if n_samples <= _N_SAMPLES else np.random.default_rng(
        20240613 + n_samples).standard_normal(((n_samples + 1) // 2, 2))
    k = n_samples // 2
    out = np.concatenate([half[:k], -half[:k]])
    return out if n_samples % 2 == 0 else np.concatenate([out, half[k:k + 1]])


def _safe_cholesky(cov: np.ndarray) -> np.ndarray:
    """Lower Cholesky factors of (K, 2, 2) covariances, jittered when near singular."""
    sym = 0.5 * (cov + np.swapaxes(cov, -1, -2)) + np.eye(2) * 1e-12
    a = np.maximum(sym[..., 0, 0], 1e-12)
    l11 = np.sqrt(a)
    l21 = sym[..., 1, 0] / l11
    l22 = np.sqrt(np.maximum(sym[..., 1, 1] - l21 * l21, 1e-12))
    out = np.zeros_like(sym)
    out[..., 0, 0], out[..., 1, 0], out[..., 1, 1] = l11, l21, l22
    return out


def _gaussian_prob_in_cells(mean: np.ndarray, cov: np.ndarray, mask: np.ndarray,
                            cell_m: float) -> np.ndarray:
    if not mask.any():
        return np.zeros(mean.shape[0])
    rows, cols = np.nonzero(mask)
    y0, y1, x0, x1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    # Integrate only over the mask's bounding box.
    xe = np.arange(x0, x1 + 1) * cell_m
    ye = np.arange(y0, y1 + 1) * cell_m
    masses = gaussian_cell_masses(mean, cov, xe, ye)  # (N, h, w)
    return (masses * mask[y0:y1, x0:x1]).sum(axis=(-2, -1))


def _sub_points(shape: tuple[int, int], cell_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(ny, nx, 9) x and y of the 3×3 sub-cell points of every cell."""
    ny, nx = shape
    cx = (np.arange(nx) + 0.5) * cell_m
    cy = (np.arange(ny) + 0.5) * cell_m
    px = cx[None, :, None] + _SUB_DX * cell_m
    py = cy[:, None, None] + _SUB_DY * cell_m
    return np.broadcast_to(px, (ny, nx, 9)), np.broadcast_to(py, (ny, nx, 9))


def _grid_prob_within(mass: np.ndarray, cell_m: float, point_m: np.ndarray,
                      radius_m: float | np.ndarray) -> np.ndarray:
    k = mass.shape[0]
    px, py = _sub_points(mass.shape[-2:], cell_m)
    point = np.broadcast_to(point_m, (k, 2))
    radius = np.broadcast_to(np.asarray(radius_m, float), (k,))
    inside = ((px - point[:, 0, None, None, None]) ** 2 + (py - point[:, 1, None, None, None]) ** 2
              < (radius ** 2)[:, None, None, None])
    return (mass * inside.mean(axis=-1)).sum(axis=(-2, -1))


def _grid_prob_nearer(mass: np.ndarray, cell_m: float, a_m: np.ndarray,
                      b_m: np.ndarray) -> np.ndarray:
    k = mass.shape[0]
    px, py = _sub_points(mass.shape[-2:], cell_m)
    a = np.broadcast_to(a_m, (k, 2))
    b = np.broadcast_to(b_m, (k, 2))
    n = b - a
    c = 0.5 * ((b * b).sum(-1) - (a * a).sum(-1))
    side = (px * n[:, 0, None, None, None] + py * n[:, 1, None, None, None]
            < c[:, None, None, None])
    return (mass * side.mean(axis=-1)).sum(axis=(-2, -1))


def _grid_samples(mass: np.ndarray, cell_m: float, n_samples: int,
                  rng: np.random.Generator | None) -> np.ndarray:
    ny, nx = mass.shape
    cdf = np.cumsum(mass.ravel())
    if rng is None:
        u = (np.arange(n_samples) + 0.5) / n_samples * cdf[-1]
        jitter = _CELL_JITTER[np.arange(n_samples) % _N_SAMPLES]
    else:
        u = rng.random(n_samples) * cdf[-1]
        jitter = rng.random((n_samples, 2)) - 0.5
    idx = np.minimum(np.searchsorted(cdf, u, side="right"), ny * nx - 1)
    iy, ix = np.divmod(idx, nx)
    return np.stack([(ix + 0.5 + jitter[:, 0]) * cell_m, (iy + 0.5 + jitter[:, 1]) * cell_m], 1)


def particle_kernel_variance(particles_m: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The kernel variance h² (m², per axis) of particle beliefs' densities.

    A particle belief is the density Σ_k w_k N(x_k, h² I); its covariance is the particles'
    weighted covariance plus h² I. h² is Silverman's (equivalently Scott's) rule in two
    dimensions, n_eff^(−1/3)·tr(Σ̂)/2 with n_eff = 1/Σw², floored at
    `PARTICLE_KERNEL_FLOOR_M`².

    Args:
        particles_m: (..., P, 2); weights: (..., P), each row summing to 1.

    Returns:
        (...) h².
    """
    mean = (weights[..., None] * particles_m).sum(axis=-2, keepdims=True)
    dev = particles_m - mean
    spread = (weights * (dev * dev).sum(axis=-1)).sum(axis=-1) / 2
    n_eff = 1.0 / (weights * weights).sum(axis=-1)
    return np.maximum(n_eff ** (-1.0 / 3.0) * spread, PARTICLE_KERNEL_FLOOR_M ** 2)


__all__ = ["PARTICLE_KERNEL_FLOOR_M", "STANDARD_SAMPLES", "VIEW_FIELDS", "Belief",
           "BeliefRow", "Beliefs", "particle_kernel_variance"]
