"""The ``grid`` estimator: a histogram Bayes filter over the free cells of the arena.

The discrete Bayesian program (paper eq. 5 with sums instead of integrals): the belief of
each (observer, target) pair is a probability mass over the F free cells of the arena grid
(`Arena.blocked`, cells of `cell_m`), all pairs in one (T, F) array.

*Prediction*: the target takes a Gaussian step of σ·dt per axis
(``[estimation] grid_sigma_mps``, fitted by ``robopursuit calibrate``) confined to free
space. The step is discretized exactly for a target spread uniformly over its cell: the
chance of landing k cells away along an axis is s·[G((k+1)/s) − 2G(k/s) + G((k−1)/s)]
with s = σ·dt/cell and G(t) = tΦ(t) + φ(t) (the uniform convolved with the Gaussian),
and the two axes multiply. A move is allowed when it ends on a free cell reachable by a
shortest 4-connected path as short as its Manhattan length (walls block it); the mass
that would have entered a wall is shared among the allowed moves (convolve, mask,
renormalize), so mass is conserved exactly. The moves form a sparse column-stochastic
(F, F) matrix, built once per world and step length (scipy.sparse). A small uniform share
``grid_uniform_mix`` is mixed in each step: the target may respawn anywhere (a scared
pursuer that is eaten) and a filter that has lost its target recovers.

*Update with a measurement*: the range/bearing likelihood at each cell centre,
N(z_d; d_c, σ_d² + v) · N(wrap(z_θ − θ_c); 0, σ_θ² + v/d_c²), where v = cell²/12 is the
variance of a uniform position within the cell (a cell is an area, not a point).

*Update without one* (negative information): the target was not seen. Seen needs line of
sight, range ≤ max_range and no dropout, so P(not seen | target in c) =
1 − (1 − p_dropout)·vis(c)·[d_c ≤ max_range] — the exact likelihood of "not seen" when
vis(c) ∈ {0, 1}. vis(c) is the fraction of 5 points of cell c (centre and the centres of
its quarters) in line of sight from the observer's cell centre, precomputed once per
arena for every pair of free cells with `sight.segments_cross`. The observer does not
know *why* a target was missed (range, wall or dropout), so every missing measurement is
treated alike.

`Beliefs.cell_mass` holds the masses on the full (ny, nx) grid; `mean_m`/`cov_m2` are
their first two moments (plus the within-cell variance v). The model has no velocity:
`velocity_mps` is zero.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from robopursuit.estimation.belief import Beliefs
from robopursuit.estimation.params import EstimationParams
from robopursuit.geometry import wrap_angle
from robopursuit.navigation import navigation_grid, per_arena_content
from robopursuit.sensors import Measurements, OwnState
from robopursuit.sight import segments_cross
from robopursuit.world import Arena, World

if TYPE_CHECKING:
    from scipy import sparse

#: Probability of a step smaller than this is dropped from the transition matrix.
_STEP_CUTOFF = 1e-12
#: Sight lines tested per chunk when precomputing cell-to-cell visibility.
_CHUNK = 50_000


def axis_step_probabilities(s_cells: float) -> np.ndarray:
    """P(a uniform position in a cell moves k cells) for a N(0, s²) step, k = −K..K.

    Args:
        s_cells: step σ in cells (≥ 0).

    Returns:
        (2K + 1,) probabilities summing to 1, index K being k = 0.
    """
    # Imported here, not at the top (scipy.sparse likewise, in `GridModel.transition`):
    # ≈ 0.15 s to import, which `run` with another estimator need not pay.
    from scipy.special import ndtr

    if s_cells <= 0:
        return np.ones(1)
    k_max = max(1, math.ceil(8 * s_cells) + 1)
    k = np.arange(-k_max, 1, dtype=float)  # k ≤ 0; p is symmetric

    def g(t: np.ndarray) -> np.ndarray:
        return t * ndtr(t) + np.exp(-0.5 * t * t) / math.sqrt(2 * math.pi)

    # For k ≤ 0 the arguments are ≤ 1/s, where G is small and the second difference
    # does not cancel (for k > 0 it would: G(t) ≈ t); the other half is the mirror image.
    half = s_cells * (g((k + 1) / s_cells) - 2 * g(k / s_cells) + g((k - 1) / s_cells))
    half = np.clip(half, 0.0, None)
    p = np.concatenate([half, half[-2::-1]])
    return p / p.sum()


class GridModel:
    """What the grid filter precomputes per arena: free cells, visibility, transitions.

    Attributes:
        nav: the arena's `NavigationGrid`.
        centres_m: (F, 2) free-cell centres.
        visibility: (F, F) float, fraction of cell j's 5 points in sight from cell i.
    """

    def __init__(self, arena: Arena) -> None:
        self.arena = arena
        self.nav = navigation_grid(arena)
        self.centres_m = self.nav.free_centres_m
        self.shape = arena.shape
        self.flat_index = np.ravel_multi_index(
            (self.nav.free_cells[:, 0], self.nav.free_cells[:, 1]), self.shape)
        self.visibility = self._visibility()
        self._transitions: dict[float, sparse.csr_matrix] = {}

    @property
    def n_free(self) -> int:
        """Number of free cells F."""
        return self.centres_m.shape[0]

    def _visibility(self) -> np.ndarray:
        f = self.n_free
        edges = self.arena.sight_edges_m
        q = self.arena.cell_m / 4
        pts = np.concatenate([self.centres_m[:, None, :],
                              self.centres_m[:, None, :] + np.array(
                                  [[-q, -q], [q, -q], [-q, q], [q, q]])[None]], axis=1)
        pts = pts.reshape(-1, 2)  # (F*5, 2), cell-major
        vis = np.ones((f, f))
        if edges.shape[0]:
            # Rows of observer cells at a time: the (F·5F, 2) segment arrays of all pairs at
            # once would take 160 bytes per pair of cells (gigabytes on a fine grid).
            rows = max(1, _CHUNK // (5 * f))
            for a in range(0, f, rows):
                k = min(rows, f - a)
                starts = np.repeat(self.centres_m[a:a + k], 5 * f, axis=0)
                ends = np.tile(pts, (k, 1))
                blocked = segments_cross(starts, ends, edges)
                vis[a:a + k] = (~blocked).reshape(k, f, 5).mean(axis=2)
        np.fill_diagonal(vis, 1.0)
        return vis

    def transition(self, step_sigma_m: float) -> sparse.csr_matrix:
        """(F, F) column-stochastic transition for a Gaussian step of σ per axis.

        Column c holds where mass at free cell c goes; moves through walls are removed and
        the column renormalized.
        """
        from scipy import sparse

        key = round(step_sigma_m, 12)
        if key in self._transitions:
            return self._transitions[key]
        p = axis_step_probabilities(step_sigma_m / self.arena.cell_m)
        half = len(p) // 2
        ny, nx = self.shape
        cells = self.nav.free_cells  # (F, 2) [iy, ix]
        rows, cols, vals = [], [], []
        dist = self.nav.distance_m
        for ky in range(-half, half + 1):
            for kx in range(-half, half + 1):
                w = p[ky + half] * p[kx + half]
                if w <= _STEP_CUTOFF:
                    continue
                jy, jx = cells[:, 0] + ky, cells[:, 1] + kx
                inside = (jy >= 0) & (jy < ny) & (jx >= 0) & (jx < nx)
                src = np.flatnonzero(inside)
                dst = self.nav.free_index[jy[inside], jx[inside]]
                ok = dst >= 0
                src, dst = src[ok], dst[ok]
                manhattan = (abs(ky) + abs(kx)) * self.arena.cell_m
                direct = dist[src, dst] <= manhattan + 1e-6
                rows.append(dst[direct])
                cols.append(src[direct])
                vals.append(np.full(int(direct.sum()), w))
        r, c, v = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
        m = sparse.coo_matrix((v, (r, c)), shape=(self.n_free, self.n_free)).tocsc()
        col_sum = np.asarray(m.sum(axis=0)).ravel()
        m = (m @ sparse.diags(1.0 / col_sum)).tocsr()
        self._transitions[key] = m
        return m


@per_arena_content(kept=8)
def grid_model(arena: Arena) -> GridModel:
    """The (cached) `GridModel` of an arena: built once per arena content, shared by
    episodes, simulations and the worlds an experiment derives from one file."""
    return GridModel(arena)


class GridEstimator:
    """Histogram filter for every (observer, target) pair (see the module docstring).

    Args:
        world: the world (arena, sensor model, `[estimation]` grid settings).
        sigma_mps: diffusion σ (m/s), default the world's ``grid_sigma_mps``.
    """

    name = "grid"

    def __init__(self, world: World, sigma_mps: float | None = None) -> None:
        self.world = world
        est = EstimationParams.from_world(world)
        self.sigma_mps = est.grid_sigma_mps if sigma_mps is None else sigma_mps
        self.uniform_mix = est.grid_uniform_mix
        self.model = grid_model(world.arena)
        n = world.n_robots
        self.n = n
        self.obs, self.tgt = (a.ravel() for a in np.nonzero(~np.eye(n, dtype=bool)))
        f = self.model.n_free
        self.mass = np.full((len(self.obs), f), 1.0 / f)
        self.cell_var_m2 = world.arena.cell_m ** 2 / 12
        self._nis = np.full((n, n), np.nan)
        self._own: OwnState | None = None

    def reset(self, own: OwnState) -> None:
        self.mass[:] = 1.0 / self.model.n_free
        self._nis[:] = np.nan
        self._own = own

    def predict(self, own: OwnState, dt_s: float) -> None:
        self._own = own
        m = self.model.transition(self.sigma_mps * dt_s)
        moved = (m @ self.mass.T).T
        eps = self.uniform_mix
        self.mass = (1.0 - eps) * moved + eps / self.model.n_free

    def update(self, own: OwnState, measurements: Measurements) -> None:
        self._own = own
        model, spec = self.model, self.world.sensor
        seen = measurements.seen[self.obs, self.tgt]  # (T,)
        rel = model.centres_m[None, :, :] - own.position_m[:, None, :]  # (N, F, 2)
        d_obs = np.hypot(rel[..., 0], rel[..., 1])  # (N, F)
        th_obs = np.arctan2(rel[..., 1], rel[..., 0])
        d, th = d_obs[self.obs], th_obs[self.obs]  # (T, F)
        prior = self.mass
        factor = np.empty_like(prior)
        nis = np.full(len(self.obs), np.nan)
        if seen.any():
            k = np.flatnonzero(seen)
            z_d = measurements.range_m[self.obs[k], self.tgt[k]][:, None]
            z_th = measurements.bearing_rad[self.obs[k], self.tgt[k]][:, None]
            sd2 = measurements.range_sigma_m[self.obs[k], self.tgt[k]][:, None] ** 2
            sd2 = sd2 + self.cell_var_m2
            dk = np.maximum(d[k], 1e-6)
            sth2 = measurements.bearing_sigma_rad ** 2 + self.cell_var_m2 / (dk * dk)
            e_d = z_d - dk
            e_th = wrap_angle(z_th - th[k])
            log_l = -0.5 * (e_d * e_d / sd2 + e_th * e_th / sth2) - 0.5 * np.log(sth2)
            log_l -= log_l.max(axis=1, keepdims=True)
            factor[k] = np.exp(log_l)
            nis[k] = self._nis_of(prior[k], dk, th[k], z_d[:, 0], z_th[:, 0], sd2[:, 0],
                                  measurements.bearing_sigma_rad ** 2)
        if not seen.all():
            u = np.flatnonzero(~seen)
            own_cell = model.nav.cell_of(own.position_m)  # (N,) observer cells
            vis = model.visibility[own_cell[self.obs[u]]]  # (U, F)
            in_range = d[u] <= spec.max_range_m
            factor[u] = 1.0 - (1.0 - spec.dropout_prob) * vis * in_range
        post = prior * factor
        total = post.sum(axis=1, keepdims=True)
        lost = total[:, 0] <= 1e-300
        if lost.any():
            # The measurement contradicts the whole belief: start again from the
            # likelihood alone (a uniform prior times the likelihood).
            post[lost] = factor[lost]
            total[lost] = factor[lost].sum(axis=1, keepdims=True)
        self.mass = post / total
        full = np.full((self.n, self.n), np.nan)
        full[self.obs, self.tgt] = nis
        self._nis = full

    def _nis_of(self, prior: np.ndarray, d: np.ndarray, th: np.ndarray, z_d: np.ndarray,
                z_th: np.ndarray, sd2: np.ndarray, sth2: float) -> np.ndarray:
        """NIS of measurements under the Gaussian moment match of the predicted z."""
        r_hat = (prior * d).sum(axis=1)
        th_hat = np.arctan2((prior * np.sin(th)).sum(axis=1), (prior * np.cos(th)).sum(axis=1))
        dr = d - r_hat[:, None]
        dth = wrap_angle(th - th_hat[:, None])
        s00 = (prior * dr * dr).sum(axis=1) + sd2
        s01 = (prior * dr * dth).sum(axis=1)
        s11 = (prior * dth * dth).sum(axis=1) + sth2 + self.cell_var_m2 / np.maximum(
            r_hat, 1e-6) ** 2
        y0, y1 = z_d - r_hat, wrap_angle(z_th - th_hat)
        det = s00 * s11 - s01 * s01
        return (y0 * y0 * s11 - 2 * y0 * y1 * s01 + y1 * y1 * s00) / det

    def beliefs(self) -> Beliefs:
        own = self._own
        assert own is not None, "reset() first"
        model, n = self.model, self.n
        ny, nx = model.shape
        c = model.centres_m
        mean = np.zeros((n, n, 2))
        cov = np.zeros((n, n, 2, 2))
        mu = self.mass @ c  # (T, 2)
        dev = c[None, :, :] - mu[:, None, :]
        second = np.einsum("tf,tfi,tfj->tij", self.mass, dev, dev)
        mean[self.obs, self.tgt] = mu
        cov[self.obs, self.tgt] = second + np.eye(2) * self.cell_var_m2
        cells = np.zeros((n, n, ny * nx))
        cells[self.obs[:, None], self.tgt[:, None], model.flat_index[None, :]] = self.mass
        own_flat = model.flat_index[model.nav.cell_of(own.position_m)]
        cells[np.arange(n), np.arange(n), own_flat] = 1.0
        b = Beliefs(mean, np.zeros((n, n, 2)), cov, cells.reshape(n, n, ny, nx),
                    self.world.arena.cell_m)
        return b.with_self(own)

    def innovation_nis(self) -> np.ndarray:
        return self._nis


__all__ = ["GridEstimator", "GridModel", "axis_step_probabilities", "grid_model"]
