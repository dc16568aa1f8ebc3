"""Stage 4 — features: own state + beliefs + map → φ(s) ∈ [0, 1]ⁿ (paper eq. 8).

API (stable; the gymnasium/PettingZoo adapters build on it):

* ``FeatureMap(world, navigation, index)``: ``.names`` (tuple of str, the last is
  ``"bias"``), ``.role``, ``__call__(obs) -> np.ndarray`` of shape (F,), float64, every
  entry in [0, 1]. ``FEATURE_NAMES[role]`` gives the names without building anything.
* ``MapTables`` / ``map_tables(world, navigation)``: the per-world tables that features and
  behaviors share (finite path distances, cell-to-cell line of sight, junctions, pellet
  cells), built once per `NavigationGrid` and cached.
* ``MapTables.cell_weights(beliefs, observer, targets, samples)``: each target's belief
  as a probability distribution over the free cells, (T, F_cells).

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

Cost: one call computes one robot's vector with a few dozen NumPy operations on
(targets, cells) arrays; nothing loops over samples in Python.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from robopursuit.controllers import Observation
from robopursuit.estimation import Beliefs
from robopursuit.estimation.belief import STANDARD_SAMPLES
from robopursuit.geometry import segments_cross
from robopursuit.navigation import Move, NavigationGrid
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
        self._inv_cell = 1.0 / nav.cell_m
        probe = np.stack(np.meshgrid((np.arange(nx) + 0.5) * nav.cell_m,
                                     (np.arange(ny) + 0.5) * nav.cell_m), axis=-1)
        self._nearest_flat = nav.cell_of(probe).reshape(-1)
        self._predicates: dict[tuple[float, ...], np.ndarray] = {}

    def cells_of(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """Free-cell index of positions given as separate x and y arrays (any shape)."""
        ny, nx = self._shape
        ix = (x_m * self._inv_cell).astype(np.intp)
        iy = (y_m * self._inv_cell).astype(np.intp)
        # maximum/minimum with out=: several times cheaper than np.clip on small arrays.
        np.minimum(np.maximum(ix, 0, out=ix), nx - 1, out=ix)
        np.minimum(np.maximum(iy, 0, out=iy), ny - 1, out=iy)
        iy *= nx
        iy += ix
        return self._nearest_flat[iy]

    def predicates(self, radii_m: tuple[float, ...]) -> np.ndarray:
        """(K, F, F) float64 cell predicates for observer cell a and target cell b.

        Rows: ``distance(a, b) < r`` for each radius, then ``distance(a, b) / longest``,
        then ``line of sight(a, b)``. ``predicates(radii)[:, a] @ w`` answers all of
        them for a target distribution ``w`` at once (cached per radii).
        """
        table = self._predicates.get(radii_m)
        if table is None:
            table = np.stack([*(self.distance_m < r for r in radii_m), self.distance_norm,
                              self.visible]).astype(np.float64)
            self._predicates[radii_m] = table
        return table

    def cell_weights(self, beliefs: Beliefs, observer: int, targets: np.ndarray,
                     samples: np.ndarray) -> np.ndarray:
        """Each target's belief as a distribution over the free cells.

        Args:
            beliefs: the beliefs batch.
            observer: whose beliefs.
            targets: (T,) robot indices.
            samples: (S, 2) standard-normal draws used for Gaussian beliefs.

        Returns:
            (T, F) float64, rows summing to 1.
        """
        mass = beliefs.cell_mass
        if mass is not None and mass.shape[-2:] == self._shape:
            w = mass[observer, targets][:, self.free_iy, self.free_ix].astype(np.float64)
            total = w.sum(axis=1, keepdims=True)
            ok = total[:, 0] > 0
            if ok.all():
                return w / total
            # A grid belief with no mass on free cells: fall back to its Gaussian moments.
            w[ok] /= total[ok]
            w[~ok] = self._gaussian(beliefs, observer, targets[~ok], samples)
            return w
        return self._gaussian(beliefs, observer, targets, samples)

    def _gaussian(self, beliefs: Beliefs, observer: int, targets: np.ndarray,
                  samples: np.ndarray) -> np.ndarray:
        mean = beliefs.mean_m[observer, targets]  # (T, 2)
        cov = beliefs.cov_m2[observer, targets].reshape(-1, 4)  # (T, [xx, xy, yx, yy])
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
    """The `MapTables` of a navigation grid, built on first use and cached with it."""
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
class _Radii:
    near_m: float
    far_m: float
    path_margin_m: float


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
        p = world.params["features"]
        self.radii = _Radii(p["near_m"], p["far_m"], p["path_margin_m"])
        self.samples = antithetic_samples(p["samples"])
        self._predicates = self.tables.predicates((p["near_m"], p["far_m"]))
        self.evader = world.evader_index
        self.pursuers = np.array(world.pursuer_indices, dtype=np.int64)
        self.mates = np.array([j for j in world.pursuer_indices if j != index], dtype=np.int64)
        # Targets whose cell distributions a pursuer needs: the evader first, then mates.
        self._pursuer_targets = np.concatenate([[self.evader], self.mates]).astype(np.int64)
        self.scared_time_s = max(world.game.scared_time_s, 1e-9)
        self.cell_m = navigation.cell_m

    def __call__(self, obs: Observation) -> np.ndarray:
        """(F,) float64 feature vector in [0, 1] for this robot's observation."""
        x = self._pursuer(obs) if self.role == "pursuer" else self._evader(obs)
        return np.clip(x, 0.0, 1.0, out=x)

    # -- pursuers ----------------------------------------------------------------------

    def _pursuer(self, obs: Observation) -> np.ndarray:
        t = self.tables
        i = self.index
        here = self.nav.cell_at(float(obs.position_m[0]), float(obs.position_m[1]))
        w = t.cell_weights(obs.beliefs, i, self._pursuer_targets, self.samples)  # (1+M, F)
        we = w[0]
        # near, reach, normalized distance, line of sight; for the evader and every mate.
        vals = self._predicates[:, here] @ w.T  # (4, 1+M)
        means = obs.beliefs.mean_m[i].tolist()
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
        vx, vy = obs.beliefs.velocity_mps[self.index, self.evader].tolist()
        # Below a quarter of a cell per second the estimated heading is mostly noise.
        if vx * vx + vy * vy < (0.25 * self.cell_m) ** 2:
            return 0.0
        nxt = self.tables.neighbour_rows[e_cell][heading_move(vx, vy)]
        if nxt < 0:
            return 0.0
        row = self.tables.rows[here]
        return 1.0 if row[nxt] < row[e_cell] else 0.0

    # -- the evader --------------------------------------------------------------------

    def _evader(self, obs: Observation) -> np.ndarray:
        t = self.tables
        i = self.index
        here = self.nav.cell_at(float(obs.position_m[0]), float(obs.position_m[1]))
        w = t.cell_weights(obs.beliefs, i, self.pursuers, self.samples)  # (J, F)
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
    "MapTables",
    "antithetic_samples",
    "heading_move",
    "map_tables",
]
