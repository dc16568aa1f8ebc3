"""Stage 4 — features: own state + beliefs + map → φ(s) ∈ [0, 1]ⁿ (paper eq. 8).

API (stable; the gymnasium/PettingZoo adapters build on it):

* ``FeatureMap(world, navigation, index)``: ``.names`` (tuple of str, the last is
  ``"bias"``), ``.role``, ``__call__(obs) -> np.ndarray`` of shape (F,), float64, every
  entry in [0, 1]. ``FEATURE_NAMES[role]`` gives the names without building anything.
* ``MapTables`` / ``map_tables(world, navigation)``: the per-world tables that features and
  behaviors share (finite path distances, cell-to-cell line of sight, junctions, pellet
  cells), built once per `NavigationGrid` and cached.
* ``MapTables.cell_weights(beliefs, targets, samples)``: each target's belief (in one
  robot's `contract.BeliefRow`) as a probability distribution over the free cells,
  (T, F_cells).

Every feature is a probability computed from the observer's beliefs, or a normalized
quantity. Probabilities about *where a target is* are answered on the navigation grid: a
belief becomes a distribution over free cells (a grid belief's cell masses exactly; a
Gaussian belief through a fixed, antithetic set of standard-normal samples, so features
are deterministic and consume no episode randomness), and a predicate over cells
(``path distance from me < 2 m``, ``a teammate is nearer``, ``in my line of sight``)
becomes a dot product with it. Distances are path distances through the maze, not
straight lines through walls.

Pursuer features (observer i, evader e):

=====================  ==========================================================
``evader_near``        P(path distance to the evader < ``near_m``)
``evader_reach``       P(path distance to the evader < ``far_m``)
``evader_distance``    E[path distance to the evader] / the arena's longest path
``teammate_nearer``    P(some teammate is path-nearer the evader than I am)
``teammates_nearer``   expected fraction of teammates nearer the evader than I am
``teammate_near_me``   P(some teammate within ``near_m`` of me)
``evader_in_sight``    P(the evader is in my line of sight)
``evader_lost``        P(the evader is more than a cell from where I believe it is)
``evader_approaching`` 1 when the evader's estimated motion shortens its path to me
``evader_near_power``  P(the evader within ``near_m`` of a remaining power pellet)
``scared``             my remaining scared time / ``scared_time_s``
``pellets_left``       fraction of pellets still on the board
``bias``               1
=====================  ==========================================================

Evader features (observer e; "active" pursuers are the non-scared ones):

=====================  ==========================================================
``danger_near``        P(an active pursuer within ``near_m`` path distance)
``danger_reach``       P(an active pursuer within ``far_m``)
``danger_on_path``     P(an active pursuer within ``path_margin_m`` of my shortest
                       path to the nearest pellet)
``danger_in_sight``    P(an active pursuer has me in its line of sight)
``prey_near``          P(a scared pursuer within ``near_m``)
``prey_reachable``     P(a scared pursuer within the path I can run at top speed
                       before its scare ends)
``scared``             the longest remaining scared time / ``scared_time_s``
``pellet_distance``    path distance to the nearest pellet / the longest path
``power_distance``     path distance to the nearest power pellet / the longest path
                       (1 when none is left)
``power_near``         1 when a power pellet is left within ``far_m`` of me
``power_left``         fraction of power pellets left
``junction``           (free neighbours of my cell − 1) / 3: how many ways out
``pellets_left``       fraction of pellets still on the board
``bias``               1
=====================  ==========================================================

Cost: for Gaussian beliefs one call is two compiled (numba) kernels around one NumPy
product, about 6 µs on `classic`. Every cell weight is then a multiple of 1/S and every
predicate 0 or 1, so all the probabilities are exact sums and the compiled path gives,
bit for bit, what the NumPy formulation (`FeatureMap.reference`, kept for tests) gives;
the one inexact entry, an expected distance, comes from the same NumPy product in both.
Grid beliefs, whose cell masses are arbitrary floats, take the NumPy path; particle
beliefs take the compiled one (their cell weights are weighted particle counts, and the
two paths agree to rounding).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from robopursuit.compiling import njit
from robopursuit.contract import BeliefRow, Observation
from robopursuit.estimation.belief import STANDARD_SAMPLES
from robopursuit.navigation import Move, NavigationGrid
from robopursuit.sight import segments_cross
from robopursuit.world import Role, World

PURSUER_FEATURES = (
    "evader_near", "evader_reach", "evader_distance", "teammate_nearer", "teammates_nearer",
    "teammate_near_me", "evader_in_sight", "evader_lost", "evader_approaching",
    "evader_near_power", "scared", "pellets_left", "bias",
)
EVADER_FEATURES = (
    "danger_near", "danger_reach", "danger_on_path", "danger_in_sight", "prey_near",
    "prey_reachable", "scared", "pellet_distance", "power_distance", "power_near",
    "power_left", "junction", "pellets_left", "bias",
)
#: Feature names by role; the last is always "bias".
FEATURE_NAMES: dict[str, tuple[str, ...]] = {"pursuer": PURSUER_FEATURES,
                                             "evader": EVADER_FEATURES}

_MOVING = (int(Move.NORTH), int(Move.SOUTH), int(Move.EAST), int(Move.WEST))
#: Rows of the visibility matrix computed per batch (bounds the (rows·F, E) temporaries).
_VISIBILITY_CHUNK = 32


class MapTables:
    """Per-world tables shared by features and behaviors (build with `map_tables`).

    Attributes:
        nav: the navigation grid.
        n_cells: number of free cells F.
        distance_m: (F, F) float64 path distances, unreachable pairs set to
            `longest_m` + one cell (finite, so sums and comparisons need no inf care).
        rows: `distance_m` as nested Python lists, for scalar lookups in the control loop.
        longest_m: the longest finite path distance (> 0).
        distance_norm: (F, F) `distance_m / longest_m` clipped to [0, 1].
        visible: (F, F) bool, line of sight between cell centres (walls block it).
        degree: (F,) number of free neighbours of each cell.
        junction: (F,) bool, cells with three or more ways out.
        neighbour_rows: `NavigationGrid.neighbours` as nested lists.
        pellet_cells: (P,) cell of each pellet; power_cells: (Q,) of each power pellet.
        free_iy, free_ix: (F,) grid indices of the free cells (for grid beliefs).
        neighbours: (F, 5) int64 `NavigationGrid.neighbours` (for kernels).
        ny, nx, inv_cell, nearest_flat: the grid's shape, 1 / cell edge, and the
            nearest free cell of every grid cell, flattened row-major (position → cell in
            one gather, or inside kernels).
    """

    def __init__(self, world: World, navigation: NavigationGrid) -> None:
        nav = navigation
        self.nav = nav
        self.n_cells = nav.n_free
        d = np.asarray(nav.distance_m, dtype=np.float64)
        finite = np.isfinite(d)
        self.longest_m = float(max(d[finite].max(), nav.cell_m))
        self.distance_m = np.where(finite, d, self.longest_m + nav.cell_m)
        self.distance_m.setflags(write=False)
        self.rows: list[list[float]] = self.distance_m.tolist()
        self.distance_norm = np.clip(self.distance_m / self.longest_m, 0.0, 1.0)
        self.degree = (nav.neighbours[:, 1:] >= 0).sum(axis=1)
        self.junction = self.degree >= 3
        self.neighbour_rows: list[list[int]] = nav.neighbours.tolist()
        arena = world.arena
        self.pellet_cells = nav.cell_of(arena.pellets_m).reshape(-1)
        self.power_cells = nav.cell_of(arena.power_pellets_m).reshape(-1)
        self.free_iy, self.free_ix = nav.free_cells[:, 0], nav.free_cells[:, 1]
        self.visible = _visibility(nav.free_centres_m, arena.sight_edges_m)
        # Flat copy of the nearest-free-cell lookup: one gather instead of 2-D indexing.
        ny, nx = nav.shape
        self._shape = (ny, nx)
        self.ny, self.nx = ny, nx
        self.inv_cell = 1.0 / nav.cell_m
        probe = np.stack(np.meshgrid((np.arange(nx) + 0.5) * nav.cell_m,
                                     (np.arange(ny) + 0.5) * nav.cell_m), axis=-1)
        self.nearest_flat = nav.cell_of(probe).reshape(-1)
        self.neighbours = np.ascontiguousarray(nav.neighbours, dtype=np.int64)
        self.degree = np.ascontiguousarray(self.degree, dtype=np.int64)
        self.pellet_cells = np.ascontiguousarray(self.pellet_cells, dtype=np.int64)
        self.power_cells = np.ascontiguousarray(self.power_cells, dtype=np.int64)
        self._predicates: dict[tuple[float, ...], np.ndarray] = {}

    def cells_of(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """Free-cell index of positions given as separate x and y arrays (any shape)."""
        ny, nx = self._shape
        ix = (x_m * self.inv_cell).astype(np.intp)
        iy = (y_m * self.inv_cell).astype(np.intp)
        # maximum/minimum with out=: several times cheaper than np.clip on small arrays.
        np.minimum(np.maximum(ix, 0, out=ix), nx - 1, out=ix)
        np.minimum(np.maximum(iy, 0, out=iy), ny - 1, out=iy)
        iy *= nx
        iy += ix
        return self.nearest_flat[iy]

    def predicates(self, radii_m: tuple[float, ...]) -> np.ndarray:
        """(K, F, F) float64 cell predicates for observer cell a and target cell b.

        Rows: ``distance(a, b) < r`` for each radius, then ``distance(a, b) / longest``,
        then ``line of sight(a, b)``. ``predicates(radii)[:, a] @ w`` answers all of
        them for a target distribution ``w`` at once (cached per radii).
        """
        table = self._predicates.get(radii_m)
        if table is None:
            # copy=False: the stack is float64 already; a second copy would double the peak.
            table = np.stack([*(self.distance_m < r for r in radii_m), self.distance_norm,
                              self.visible]).astype(np.float64, copy=False)
            self._predicates[radii_m] = table
        return table

    def cell_weights(self, beliefs: BeliefRow, targets: np.ndarray,
                     samples: np.ndarray) -> np.ndarray:
        """Each target's belief as a distribution over the free cells.

        Args:
            beliefs: one robot's beliefs (an observation's).
            targets: (T,) int64 robot indices.
            samples: (S, 2) standard-normal draws used for Gaussian beliefs.

        Returns:
            (T, F) float64, rows summing to 1.
        """
        if beliefs.particles_m is not None and beliefs.particle_weights is not None:
            return _particle_weights(beliefs.particles_m, beliefs.particle_weights,
                                     np.asarray(targets, dtype=np.int64), self.inv_cell,
                                     self.nearest_flat, self.ny, self.nx, self.n_cells)
        if not self.uses_cell_mass(beliefs):
            return self._gaussian(beliefs, targets, samples)
        w = beliefs.cell_mass[targets][:, self.free_iy, self.free_ix].astype(  # type: ignore[index]
            np.float64)
        total = w.sum(axis=1, keepdims=True)
        ok = total[:, 0] > 0
        if ok.all():
            return w / total
        # A grid belief with no mass on free cells: fall back to its Gaussian moments.
        w[ok] /= total[ok]
        w[~ok] = self._gaussian(beliefs, targets[~ok], samples)
        return w

    def uses_cell_mass(self, beliefs: BeliefRow) -> bool:
        """True when `beliefs` carry grid cell masses on this map (they are used as is)."""
        mass = beliefs.cell_mass
        return mass is not None and mass.shape[-2:] == self._shape

    def _gaussian(self, beliefs: BeliefRow, targets: np.ndarray,
                  samples: np.ndarray) -> np.ndarray:
        return _gaussian_weights(beliefs.mean_m, beliefs.cov_m2,
                                 np.asarray(targets, dtype=np.int64), samples, self.inv_cell,
                                 self.nearest_flat, self.ny, self.nx,
                                 self.n_cells)

    def gaussian_reference(self, beliefs: BeliefRow, targets: np.ndarray,
                           samples: np.ndarray) -> np.ndarray:
        """The NumPy formulation of the Gaussian `cell_weights` (tests hold the kernel to
        it bit for bit)."""
        mean = beliefs.mean_m[targets]  # (T, 2)
        cov = beliefs.cov_m2[targets].reshape(-1, 4)  # (T, [xx, xy, yx, yy])
        # Closed-form Cholesky of 2×2 covariances (jittered: truth beliefs are ~0).
        l11 = np.sqrt(np.maximum(cov[:, 0], 1e-12))
        l21 = cov[:, 2] / l11
        l22 = np.sqrt(np.maximum(cov[:, 3] - l21 * l21, 1e-12))
        z0, z1 = samples[:, 0], samples[:, 1]
        x = mean[:, 0:1] + l11[:, None] * z0
        y = mean[:, 1:2] + l21[:, None] * z0 + l22[:, None] * z1
        cells = self.cells_of(x, y)  # (T, S)
        t, s = cells.shape
        if t > 1:
            cells += self.n_cells * np.arange(t)[:, None]
        counts = np.bincount(cells.ravel(), minlength=t * self.n_cells)
        return counts.reshape(t, self.n_cells) * (1.0 / s)


@njit(cache=True)
def free_cell_at(x_m: float, y_m: float, inv_cell: float, nearest_flat: np.ndarray, ny: int,
                 nx: int) -> int:
    """`MapTables.cells_of` for one position, inside kernels (behaviors' too)."""
    ix = min(max(int(x_m * inv_cell), 0), nx - 1)
    iy = min(max(int(y_m * inv_cell), 0), ny - 1)
    return nearest_flat[iy * nx + ix]


@njit(cache=True)
def _gaussian_weights(mean_m: np.ndarray, cov_m2: np.ndarray, targets: np.ndarray,
                      z: np.ndarray, inv_cell: float, nearest_flat: np.ndarray, ny: int,
                      nx: int, n_cells: int) -> np.ndarray:
    """(T, F) share of the S samples of each target's Gaussian belief in each free cell.

    mean_m (N, 2), cov_m2 (N, 2, 2): one observer's beliefs; z (S, 2) standard normals.
    The arithmetic is `MapTables.gaussian_reference`'s, operation for operation.
    """
    n_t, n_s = targets.shape[0], z.shape[0]
    w = np.zeros((n_t, n_cells))
    for a in range(n_t):
        j = targets[a]
        l11 = np.sqrt(max(cov_m2[j, 0, 0], 1e-12))
        l21 = cov_m2[j, 1, 0] / l11
        l22 = np.sqrt(max(cov_m2[j, 1, 1] - l21 * l21, 1e-12))
        mx, my = mean_m[j, 0], mean_m[j, 1]
        for k in range(n_s):
            x = mx + l11 * z[k, 0]
            y = (my + l21 * z[k, 0]) + l22 * z[k, 1]
            w[a, free_cell_at(x, y, inv_cell, nearest_flat, ny, nx)] += 1.0
    w *= 1.0 / n_s
    return w


@njit(cache=True)
def _particle_weights(particles_m: np.ndarray, weights: np.ndarray, targets: np.ndarray,
                      inv_cell: float, nearest_flat: np.ndarray, ny: int, nx: int,
                      n_cells: int) -> np.ndarray:
    """(T, F) particle weight of each target's belief in each free cell.

    particles_m (N, P, 2), weights (N, P): one observer's particle beliefs. A particle
    in a blocked grid cell counts for the nearest free one, as positions do everywhere.
    """
    n_t, n_p = targets.shape[0], weights.shape[1]
    w = np.zeros((n_t, n_cells))
    for a in range(n_t):
        j = targets[a]
        for k in range(n_p):
            c = free_cell_at(particles_m[j, k, 0], particles_m[j, k, 1], inv_cell,
                             nearest_flat, ny, nx)
            w[a, c] += weights[j, k]
    return w


def _visibility(centres_m: np.ndarray, edges_m: np.ndarray) -> np.ndarray:
    """(F, F) bool line of sight between every pair of cell centres."""
    n = centres_m.shape[0]
    visible = np.ones((n, n), dtype=bool)
    if edges_m.shape[0] == 0:
        return visible
    for start in range(0, n, _VISIBILITY_CHUNK):
        rows = centres_m[start:start + _VISIBILITY_CHUNK]
        a = np.repeat(rows, n, axis=0)
        b = np.tile(centres_m, (rows.shape[0], 1))
        visible[start:start + rows.shape[0]] = ~segments_cross(a, b, edges_m).reshape(-1, n)
    np.fill_diagonal(visible, True)
    visible &= visible.T  # grazing a corner is not symmetric in floating point; be strict
    return visible


_TABLES: weakref.WeakKeyDictionary[NavigationGrid, MapTables] = weakref.WeakKeyDictionary()


def map_tables(world: World, navigation: NavigationGrid) -> MapTables:
    """The `MapTables` of a navigation grid, built on first use and cached with it (so
    once per arena content for the shared grids of `navigation.navigation_grid`)."""
    tables = _TABLES.get(navigation)
    if tables is None:
        tables = MapTables(world, navigation)
        _TABLES[navigation] = tables
    return tables


def antithetic_samples(n: int) -> np.ndarray:
    """(n, 2) fixed standard-normal draws: n/2 of the belief module's and their negatives."""
    half = STANDARD_SAMPLES.shape[0] // 2
    k = max(1, min(n // 2, half))
    return np.concatenate([STANDARD_SAMPLES[:k], STANDARD_SAMPLES[half:half + k]])


@dataclass(frozen=True)
class FeatureParams:
    """The ``[features]`` table as a typed value.

    Attributes:
        near_m: path distance that counts as 'near' (m).
        far_m: 'within reach', a second, wider path radius (m).
        path_margin_m: evader: distance from its path to the nearest pellet within which
            a pursuer counts as on it (m).
        samples: samples per Gaussian belief for feature probabilities.
    """

    near_m: float
    far_m: float
    path_margin_m: float
    samples: int

    @classmethod
    def from_world(cls, world: World) -> FeatureParams:
        """The world's validated ``[features]`` table (the one place that reads it)."""
        p = world.params["features"]
        return cls(p["near_m"], p["far_m"], p["path_margin_m"], p["samples"])


class FeatureMap:
    """φ(s) of one robot (see the module docstring for the features of each role).

    Args:
        world: the world (its `[features]` table sets the radii and sample count).
        navigation: the world's navigation grid.
        index: the robot whose features these are.
    """

    def __init__(self, world: World, navigation: NavigationGrid, index: int) -> None:
        self.world = world
        self.index = index
        self.role: Role = world.robots[index].role
        self.names: tuple[str, ...] = FEATURE_NAMES[self.role]
        self.tables = map_tables(world, navigation)
        self.nav = navigation
        self.radii = p = FeatureParams.from_world(world)
        self.samples = antithetic_samples(p.samples)
        self._predicates = self.tables.predicates((p.near_m, p.far_m))
        self.evader = world.evader_index
        self.pursuers = np.array(world.pursuer_indices, dtype=np.int64)
        self.mates = np.array([j for j in world.pursuer_indices if j != index], dtype=np.int64)
        # Targets whose cell distributions a pursuer needs: the evader first, then mates.
        self._pursuer_targets = np.concatenate([[self.evader], self.mates]).astype(np.int64)
        self.scared_time_s = max(world.game.scared_time_s, 1e-9)
        self.cell_m = navigation.cell_m
        # Below a quarter of a cell per second the estimated heading is mostly noise.
        self._min_speed2 = (0.25 * self.cell_m) ** 2

    def __call__(self, obs: Observation) -> np.ndarray:
        """(F,) float64 feature vector in [0, 1] for this robot's observation."""
        if self.tables.uses_cell_mass(obs.beliefs):
            return self.reference(obs)
        return self._pursuer_fast(obs) if self.role == "pursuer" else self._evader_fast(obs)

    def reference(self, obs: Observation) -> np.ndarray:
        """The NumPy formulation of `__call__` (grid beliefs take it; tests hold the
        compiled path to it bit for bit)."""
        x = self._pursuer(obs) if self.role == "pursuer" else self._evader(obs)
        return np.clip(x, 0.0, 1.0, out=x)

    def _pursuer_fast(self, obs: Observation) -> np.ndarray:
        t, i, b = self.tables, self.index, obs.beliefs
        x, y = obs.position_m.tolist()
        here = self.nav.cell_at(x, y)
        w = t.cell_weights(b, self._pursuer_targets, self.samples)
        vals = self._predicates[:, here] @ w.T  # the one NumPy product, as in `reference`
        out = np.empty(len(self.names))
        _pursuer_features(out, w, vals, here, b.point_m, b.velocity_mps[self.evader],
                          self.mates, self.evader, t.distance_m, t.neighbours,
                          t.power_cells, obs.power_left, obs.pellets_left, self.radii.near_m,
                          self._min_speed2, float(obs.scared_s[i]) / self.scared_time_s,
                          t.inv_cell, t.nearest_flat, t.ny, t.nx)
        return out

    def _evader_fast(self, obs: Observation) -> np.ndarray:
        t = self.tables
        x, y = obs.position_m.tolist()
        here = self.nav.cell_at(x, y)
        w = t.cell_weights(obs.beliefs, self.pursuers, self.samples)
        vals = self._predicates[:, here] @ w.T
        out = np.empty(len(self.names))
        _evader_features(out, w, vals, here, self.pursuers, obs.scared_s,
                         float(obs.max_speed_mps), t.distance_m, t.distance_norm, t.degree,
                         t.pellet_cells, obs.pellets_left, t.power_cells, obs.power_left,
                         t.longest_m, self.radii.far_m, self.radii.path_margin_m,
                         self.scared_time_s)
        return out

    # -- pursuers ----------------------------------------------------------------------

    def _pursuer(self, obs: Observation) -> np.ndarray:
        t = self.tables
        i = self.index
        here = self.nav.cell_at(float(obs.position_m[0]), float(obs.position_m[1]))
        w = t.cell_weights(obs.beliefs, self._pursuer_targets, self.samples)  # (1+M, F)
        we = w[0]
        # near, reach, normalized distance, line of sight; for the evader and every mate.
        vals = self._predicates[:, here] @ w.T  # (4, 1+M)
        means = obs.beliefs.point_m.tolist()
        if len(self.mates):
            mate_cells = [self.nav.cell_at(*means[j]) for j in self.mates]
            nearer = t.distance_m[mate_cells] < t.distance_m[here]  # (M, F)
            p_mate_nearer = float(we @ nearer.any(axis=0))
            frac_nearer = float((nearer @ we).mean())
            p_mate_near_me = _any(vals[0, 1:])
        else:
            p_mate_nearer = frac_nearer = p_mate_near_me = 0.0
        e_cell = self.nav.cell_at(*means[self.evader])
        around = [c for c in t.neighbour_rows[e_cell] if c >= 0]  # includes e_cell (STAY)
        lost = 1.0 - float(we[around].sum())
        approaching = self._approaching(obs, here, e_cell)
        power = obs.power_left
        if power.any():
            near_power = (t.distance_m[t.power_cells[power]] < self.radii.near_m).any(axis=0)
            p_power = float(we @ near_power)
        else:
            p_power = 0.0
        scared = float(obs.scared_s[i]) / self.scared_time_s
        return np.array([vals[0, 0], vals[1, 0], vals[2, 0], p_mate_nearer, frac_nearer,
                         p_mate_near_me, vals[3, 0], lost, approaching, p_power, scared,
                         _fraction(obs.pellets_left), 1.0])

    def _approaching(self, obs: Observation, here: int, e_cell: int) -> float:
        vx, vy = obs.beliefs.velocity_mps[self.evader].tolist()
        if vx * vx + vy * vy < self._min_speed2:
            return 0.0
        nxt = self.tables.neighbour_rows[e_cell][heading_move(vx, vy)]
        if nxt < 0:
            return 0.0
        row = self.tables.rows[here]
        return 1.0 if row[nxt] < row[e_cell] else 0.0

    # -- the evader --------------------------------------------------------------------

    def _evader(self, obs: Observation) -> np.ndarray:
        t = self.tables
        here = self.nav.cell_at(float(obs.position_m[0]), float(obs.position_m[1]))
        w = t.cell_weights(obs.beliefs, self.pursuers, self.samples)  # (J, F)
        active = obs.scared_s[self.pursuers] <= 0
        vals = self._predicates[:, here] @ w.T  # (4, J): near, reach, distance, sight
        p_reach = vals[1]
        danger_near = _any(vals[0][active])
        danger_reach = _any(p_reach[active])
        danger_seen = _any(vals[3][active])
        row = t.distance_m[here]
        prey_near = _any(vals[0][~active])
        if active.all():
            prey = 0.0
        else:
            # How far I can run before each scared pursuer recovers.
            run_m = obs.max_speed_mps * obs.scared_s[self.pursuers[~active]]
            reach = row[None, :] < run_m[:, None]  # (J', F)
            prey = _any((w[~active] * reach).sum(axis=1))
        left = t.pellet_cells[obs.pellets_left]
        if left.size:
            goal = int(left[np.argmin(row[left])])
            pellet_distance = float(t.distance_norm[here, goal])
            if active.any():
                on_path = row + t.distance_m[goal] <= row[goal] + 1e-6
                near_path = (t.distance_m[on_path] <= self.radii.path_margin_m).any(axis=0)
                danger_path = _any(w[active] @ near_path)
            else:
                danger_path = 0.0
        else:
            pellet_distance, danger_path = 0.0, 0.0
        power = t.power_cells[obs.power_left]
        if power.size:
            nearest_power_m = float(row[power].min())
            power_distance = min(nearest_power_m / t.longest_m, 1.0)
            power_near = 1.0 if nearest_power_m < self.radii.far_m else 0.0
        else:
            power_distance, power_near = 1.0, 0.0
        scared = float(obs.scared_s[self.pursuers].max()) / self.scared_time_s
        junction = (int(t.degree[here]) - 1) / 3.0
        return np.array([danger_near, danger_reach, danger_path, danger_seen, prey_near,
                         prey, scared, pellet_distance, power_distance, power_near,
                         _fraction(obs.power_left), junction, _fraction(obs.pellets_left),
                         1.0])


_STAY, _NORTH, _SOUTH, _EAST, _WEST = (int(m) for m in Move)


@njit(cache=True)
def _heading(vx_mps: float, vy_mps: float) -> int:
    """`heading_move` inside kernels (for a non-zero velocity)."""
    if abs(vx_mps) >= abs(vy_mps):
        return _EAST if vx_mps > 0 else _WEST
    return _NORTH if vy_mps > 0 else _SOUTH


@njit(cache=True)
def _any_of(p: np.ndarray, take: np.ndarray) -> float:
    """P(at least one of independent events p[k] for k where take[k]) (`_any`'s order)."""
    prod, n = 1.0, 0
    for k in range(p.shape[0]):
        if take[k]:
            prod *= 1.0 - p[k]
            n += 1
    return 1.0 - prod if n else 0.0


@njit(cache=True)
def _mate_terms(w, vals, here, point_m, mates, distance_m, inv_cell, nearest_flat, ny, nx):
    """(P(a mate is nearer the evader), mean share of mates nearer, P(a mate near me))."""
    n_cells, n_m = w.shape[1], mates.shape[0]
    if not n_m:
        return 0.0, 0.0, 0.0
    cells = np.empty(n_m, dtype=np.int64)
    for m in range(n_m):
        cells[m] = free_cell_at(point_m[mates[m], 0], point_m[mates[m], 1], inv_cell,
                                nearest_flat, ny, nx)
    p_mate_nearer = 0.0
    per_mate = np.zeros(n_m)
    for c in range(n_cells):
        wc = w[0, c]
        if wc == 0.0:
            continue
        mine = distance_m[here, c]
        hit = False
        for m in range(n_m):
            if distance_m[cells[m], c] < mine:
                per_mate[m] += wc
                hit = True
        if hit:
            p_mate_nearer += wc
    total = 0.0
    for m in range(n_m):
        total += per_mate[m]
    return p_mate_nearer, total / n_m, _any_of(vals[0, 1:], np.ones(n_m, dtype=np.bool_))


@njit(cache=True)
def _evader_motion(w, here, e_cell, evader_velocity_mps, neighbours, distance_m, min_speed2):
    """(P(the evader left its estimated cell's neighbourhood), 1 if it heads towards me)."""
    around = 0.0
    for k in range(5):
        c = neighbours[e_cell, k]
        if c >= 0:
            around += w[0, c]
    approaching = 0.0
    vx, vy = evader_velocity_mps[0], evader_velocity_mps[1]
    if vx * vx + vy * vy >= min_speed2:
        nxt = neighbours[e_cell, _heading(vx, vy)]
        if nxt >= 0 and distance_m[here, nxt] < distance_m[here, e_cell]:
            approaching = 1.0
    return 1.0 - around, approaching


@njit(cache=True)
def _mass_near_power(w, power_cells, power_left, distance_m, near_m):
    """P(the evader is within `near_m` of a power pellet still on the board)."""
    p_power = 0.0
    for c in range(w.shape[1]):
        wc = w[0, c]
        if wc == 0.0:
            continue
        for q in range(power_cells.shape[0]):
            if power_left[q] and distance_m[power_cells[q], c] < near_m:
                p_power += wc
                break
    return p_power


@njit(cache=True)
def _share_left(left_mask):
    """(count, share) of the pellets still on the board (share 0 for a board without any)."""
    left = 0
    for k in range(left_mask.shape[0]):
        left += left_mask[k]
    return left, (left / left_mask.shape[0] if left_mask.shape[0] else 0.0)


@njit(cache=True)
def _pursuer_features(out, w, vals, here, point_m, evader_velocity_mps, mates, evader,
                      distance_m, neighbours, power_cells, power_left, pellets_left, near_m,
                      min_speed2, scared, inv_cell, nearest_flat, ny, nx):
    """`FeatureMap._pursuer` + clip, compiled; w (1+M, F) evader then mates, vals (4, 1+M)."""
    e_cell = free_cell_at(point_m[evader, 0], point_m[evader, 1], inv_cell, nearest_flat, ny,
                          nx)
    p_mate_nearer, frac_nearer, p_mate_near_me = _mate_terms(
        w, vals, here, point_m, mates, distance_m, inv_cell, nearest_flat, ny, nx)
    lost, approaching = _evader_motion(w, here, e_cell, evader_velocity_mps, neighbours,
                                       distance_m, min_speed2)
    p_power = _mass_near_power(w, power_cells, power_left, distance_m, near_m)
    pellets = _share_left(pellets_left)[1]
    values = (vals[0, 0], vals[1, 0], vals[2, 0], p_mate_nearer, frac_nearer, p_mate_near_me,
              vals[3, 0], lost, approaching, p_power, scared, pellets, 1.0)
    for k in range(13):
        out[k] = min(max(values[k], 0.0), 1.0)


@njit(cache=True)
def _unscared(pursuers, scared_s):
    """(J,) bool: which pursuers are dangerous (not scared), whether any, whether all."""
    n_p = pursuers.shape[0]
    active = np.empty(n_p, dtype=np.bool_)
    any_active, all_active = False, True
    for a in range(n_p):
        active[a] = scared_s[pursuers[a]] <= 0
        any_active |= active[a]
        all_active &= active[a]
    return active, any_active, all_active


@njit(cache=True)
def _prey_reach(w, here, active, pursuers, scared_s, max_speed_mps, distance_m):
    """P(a scared pursuer is within what the evader runs before it recovers)."""
    n_p, n_cells = pursuers.shape[0], w.shape[1]
    reach = np.zeros(n_p)
    for a in range(n_p):
        if active[a]:
            continue
        run_m = max_speed_mps * scared_s[pursuers[a]]
        for c in range(n_cells):
            if distance_m[here, c] < run_m:
                reach[a] += w[a, c]
    return _any_of(reach, ~active)


@njit(cache=True)
def _nearest_pellet(here, pellet_cells, pellets_left, distance_m):
    """The cell of the nearest pellet left by path (-1 if none is left)."""
    goal, best = -1, np.inf
    for k in range(pellet_cells.shape[0]):
        if pellets_left[k] and distance_m[here, pellet_cells[k]] < best:
            goal, best = pellet_cells[k], distance_m[here, pellet_cells[k]]
    return goal


@njit(cache=True)
def _danger_on_path(w, here, goal, active, distance_m, path_margin_m):
    """P(a dangerous pursuer is within `path_margin_m` of a shortest path to `goal`)."""
    n_p, n_cells = active.shape[0], w.shape[1]
    near_path = np.zeros(n_cells, dtype=np.bool_)
    bound = distance_m[here, goal] + 1e-6
    for c in range(n_cells):
        if distance_m[here, c] + distance_m[goal, c] <= bound:
            for c2 in range(n_cells):
                if distance_m[c, c2] <= path_margin_m:
                    near_path[c2] = True
    on_path = np.zeros(n_p)
    for a in range(n_p):
        if active[a]:
            for c in range(n_cells):
                if near_path[c]:
                    on_path[a] += w[a, c]
    return _any_of(on_path, active)


@njit(cache=True)
def _power_terms(here, power_cells, power_left, distance_m, longest_m, far_m):
    """(normalized path to the nearest power pellet left, 1 if within `far_m`, how many left)."""
    nearest_power_m, n_power = np.inf, 0
    for q in range(power_cells.shape[0]):
        if power_left[q]:
            n_power += 1
            nearest_power_m = min(nearest_power_m, distance_m[here, power_cells[q]])
    if not n_power:
        return 1.0, 0.0, n_power
    return (min(nearest_power_m / longest_m, 1.0), 1.0 if nearest_power_m < far_m else 0.0,
            n_power)


@njit(cache=True)
def _evader_features(out, w, vals, here, pursuers, scared_s, max_speed_mps, distance_m,
                     distance_norm, degree, pellet_cells, pellets_left, power_cells,
                     power_left, longest_m, far_m, path_margin_m,
                     scared_time_s):
    """`FeatureMap._evader` + clip, compiled; w (J, F) per pursuer, vals (4, J)."""
    active, any_active, all_active = _unscared(pursuers, scared_s)
    scared_mask = ~active
    danger_near = _any_of(vals[0], active)
    danger_reach = _any_of(vals[1], active)
    danger_seen = _any_of(vals[3], active)
    prey_near = _any_of(vals[0], scared_mask)
    prey = 0.0
    if not all_active:
        prey = _prey_reach(w, here, active, pursuers, scared_s, max_speed_mps, distance_m)
    goal = _nearest_pellet(here, pellet_cells, pellets_left, distance_m)
    pellet_distance = danger_path = 0.0
    if goal >= 0:
        pellet_distance = distance_norm[here, goal]
        if any_active:
            danger_path = _danger_on_path(w, here, goal, active, distance_m, path_margin_m)
    power_distance, power_near, n_power = _power_terms(here, power_cells, power_left,
                                                       distance_m, longest_m, far_m)
    longest_scare = -np.inf
    for a in range(pursuers.shape[0]):
        longest_scare = max(longest_scare, scared_s[pursuers[a]])
    power_frac = n_power / power_left.shape[0] if power_left.shape[0] else 0.0
    pellets = _share_left(pellets_left)[1]
    values = (danger_near, danger_reach, danger_path, danger_seen, prey_near, prey,
              longest_scare / scared_time_s, pellet_distance, power_distance, power_near,
              power_frac, (degree[here] - 1) / 3.0, pellets, 1.0)
    for k in range(14):
        out[k] = min(max(values[k], 0.0), 1.0)


def heading_move(vx_mps: float, vy_mps: float) -> int:
    """The `Move` closest to a velocity's direction (STAY for a zero velocity)."""
    if vx_mps == 0.0 and vy_mps == 0.0:
        return int(Move.STAY)
    if abs(vx_mps) >= abs(vy_mps):
        return int(Move.EAST) if vx_mps > 0 else int(Move.WEST)
    return int(Move.NORTH) if vy_mps > 0 else int(Move.SOUTH)


def _any(p: np.ndarray) -> float:
    """P(at least one of independent events with probabilities p)."""
    return 1.0 - float(np.prod(1.0 - p)) if p.size else 0.0


def _fraction(mask: np.ndarray) -> float:
    return float(mask.sum()) / mask.size if mask.size else 0.0


__all__ = [
    "EVADER_FEATURES",
    "FEATURE_NAMES",
    "PURSUER_FEATURES",
    "FeatureMap",
    "FeatureParams",
    "MapTables",
    "antithetic_samples",
    "free_cell_at",
    "heading_move",
    "map_tables",
]
