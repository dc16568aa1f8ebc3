"""The ``ukf`` estimator: an unscented Kalman filter per (observer, target) pair.

Model (docs/design.md, Mathematics):

* state x = (x, y, vx, vy) of the target in the world frame (m, m/s);
* process: constant velocity with piecewise-constant white acceleration of σ_a per axis,
  F = [[I, dt·I], [0, φ·I]], Q = σ_a² [[dt⁴/4·I, dt³/2·I], [dt³/2·I, dt²·I]]
  (``ukf_accel_sigma_mps2``). φ = exp(−dt/τ) lets the velocity decay with time constant
  τ (``ukf_velocity_tau_s``; τ = ∞ is the pure constant-velocity model). Both come from
  ``robopursuit calibrate``, a closed-form maximum-likelihood fit on true tracks: the
  robots' velocities decorrelate within about half a second (they re-decide their move at
  every cell), φ̂ is 0.80 on `open` and 0.89 on `classic`, and with φ = 1 the filter
  extrapolates stale velocities through every occlusion (position RMSE on `open`: 0.46 m
  with the fitted τ, 0.65 m with τ = ∞, raw measurements 0.51 m; docs/results.md, Estimation);
* measurement z = (range, bearing) from the observer's own position o:
  h(x) = (‖p − o‖, atan2(p_y − o_y, p_x − o_x)), R = diag(σ_r², σ_θ²) taken from the
  measurement itself (`Measurements.range_sigma_m`, `bearing_sigma_rad`);
* Van der Merwe's scaled sigma points (α, β, κ; defaults 1, 2, 0: λ = 0, so every weight
  is ≥ 0 and P − K S Kᵀ is a Schur complement of a positive semi-definite joint
  covariance — it cannot lose definiteness except by rounding); the bearing mean is the
  circular mean atan2(Σ Wm sin θ, Σ Wm cos θ) and every bearing residual is wrapped;
* a robust covariance square root: Cholesky of ½(P + Pᵀ), falling back to the
  eigen-decomposition with eigenvalues clipped at 1e-9 when Cholesky fails.

Track management (`UKFEstimator`, the same decisions whatever the backend):

* a track starts as the broad prior (`initial_beliefs`) and is *initialized from its first
  measurement*: the measured fix with the measurement covariance pushed through the
  polar-to-Cartesian Jacobian, velocity zero with a per-axis σ of v_max/√2 (top speed in an
  unknown direction). A UKF update from a prior as wide as the arena would linearize range
  and bearing over metres; the first measurement is what a uniform prior times the
  likelihood gives anyway. Until then it is not predicted (the uniform prior over the
  arena is stationary);
* *start again from the measurement* when (a) the prediction's smallest position variance
  exceeds `DOMINANCE` = 25 times the measurement's largest (the prediction adds nothing
  but sigma points spread wider than the range), or (b) the innovation's NIS exceeds
  ``ukf_gate_nis`` (χ²₂ at 1 − 10⁻⁴ = 18.42: the model broke — a respawned target, or two
  robots passing through each other, where range/bearing is singular);
* *forget*: a track whose position variance exceeds that of the uniform prior over the
  arena knows less than the prior does and goes back to it.

Implementations, agreeing to ≤ 1e-9 on x and P (tests/test_estimation_ukf.py):

* `FilterpyUKFBank`: one `filterpy.kalman.UnscentedKalmanFilter` per track, with
  `MerweScaledSigmaPoints(sqrt_method=robust_sqrt, subtract=...)`, ``residual_x``,
  ``residual_z``, ``z_mean_fn`` and ``state_add`` (docs/library-notes.md). The readable reference.
* `BatchedUKF(backend="numpy")`: all tracks in a few NumPy array operations per step
  (closed-form linear prediction, batched Cholesky, `unscented_update` with closed-form
  2×2 innovation algebra).
* `BatchedUKF(backend="numba")`: the same algebra compiled, one loop over tracks; with
  `UKFEstimator` the whole step (prediction, track management, update, beliefs) is three
  compiled calls. The fast path of the control loop, the default
  (``ukf_backend = "auto"``); about 10 µs per control step for 20 pairs
  (tools/bench_estimation.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from robopursuit.compiling import njit
from robopursuit.estimation.base import VARIANCE_FLOOR, polar_to_cartesian
from robopursuit.estimation.belief import Beliefs
from robopursuit.estimation.params import EstimationParams
from robopursuit.geometry import wrap_angle
from robopursuit.sensors import Measurements, OwnState
from robopursuit.world import World

#: Dimension of the state (x, y, vx, vy) and of the measurement (range, bearing).
DIM_X, DIM_Z = 4, 2
#: Eigenvalue floor of the robust square root (filterpy notes: clip at 1e-9).
_EIG_FLOOR = 1e-9

BACKENDS = ("auto", "numpy", "numba", "filterpy")


@dataclass(frozen=True)
class UKFParams:
    """Tuning of the UKF.

    Attributes:
        accel_sigma_mps2: σ_a of the white acceleration per axis (m/s²).
        alpha, beta, kappa: Van der Merwe's sigma-point parameters.
    """

    accel_sigma_mps2: float
    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 0.0
    velocity_tau_s: float = math.inf

    def decay(self, dt_s: float) -> float:
        """Velocity kept over one step, φ = exp(−dt/τ) (1: constant velocity)."""
        return 1.0 if math.isinf(self.velocity_tau_s) else math.exp(-dt_s / self.velocity_tau_s)

    @classmethod
    def from_world(cls, world: World) -> UKFParams:
        """The `[estimation]` table's UKF settings."""
        e = EstimationParams.from_world(world)
        return cls(e.ukf_accel_sigma_mps2, e.ukf_alpha, e.ukf_beta, e.ukf_kappa,
                   e.ukf_velocity_tau_s)


def merwe_weights(params: UKFParams, n: int = DIM_X) -> tuple[np.ndarray, np.ndarray, float]:
    """Mean and covariance weights (2n+1,) and the scale n + λ of the sigma points."""
    lam = params.alpha ** 2 * (n + params.kappa) - n
    c = n + lam
    wm = np.full(2 * n + 1, 0.5 / c)
    wc = wm.copy()
    wm[0] = lam / c
    wc[0] = lam / c + (1.0 - params.alpha ** 2 + params.beta)
    return wm, wc, c


def cv_transition(dt_s: float, decay: float = 1.0) -> np.ndarray:
    """(4, 4) transition F = [[I, dt·I], [0, φ·I]] (φ = 1: constant velocity)."""
    f = np.eye(DIM_X)
    f[0, 2] = f[1, 3] = dt_s
    f[2, 2] = f[3, 3] = decay
    return f


def cv_process_noise(dt_s: float, accel_sigma_mps2: float) -> np.ndarray:
    """(4, 4) process noise of piecewise-constant white acceleration (σ_a per axis)."""
    q = np.zeros((DIM_X, DIM_X))
    var = accel_sigma_mps2 ** 2
    for p, v in ((0, 2), (1, 3)):
        q[p, p] = var * dt_s ** 4 / 4
        q[p, v] = q[v, p] = var * dt_s ** 3 / 2
        q[v, v] = var * dt_s ** 2
    return q


def range_bearing(x: np.ndarray, own_m: np.ndarray) -> np.ndarray:
    """h(x): (..., 2) range and bearing of states (..., 4) seen from (..., 2) positions."""
    dx = x[..., 0] - own_m[..., 0]
    dy = x[..., 1] - own_m[..., 1]
    return np.stack([np.hypot(dx, dy), np.arctan2(dy, dx)], axis=-1)


def robust_sqrt(m: np.ndarray) -> np.ndarray:
    """U with Uᵀ U = M (rows are the sigma offsets), for filterpy's `sqrt_method`.

    Cholesky of the symmetrized matrix; when that fails (M not numerically positive
    definite), the eigen-decomposition with eigenvalues clipped at 1e-9.
    """
    m = 0.5 * (m + m.T)
    try:
        return np.linalg.cholesky(m).T
    except np.linalg.LinAlgError:
        w, v = np.linalg.eigh(m)
        return (v * np.sqrt(np.clip(w, _EIG_FLOOR, None))).T


def robust_cholesky(m: np.ndarray) -> np.ndarray:
    """Batched lower factors L (T, 4, 4) with L Lᵀ = ½(M + Mᵀ) (see `robust_sqrt`)."""
    m = 0.5 * (m + np.swapaxes(m, -1, -2))
    try:
        return np.linalg.cholesky(m)
    except np.linalg.LinAlgError:
        # Rare: redo track by track so only the failing ones take the eigen route.
        return np.stack([robust_sqrt(mi).T for mi in m])


def measurement_init(own_m: np.ndarray, range_m: np.ndarray, bearing_rad: np.ndarray,
                     range_var_m2: np.ndarray, bearing_var_rad2: float,
                     speed_sigma_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tracks started from their first measurement.

    Args:
        own_m: (K, 2) observer positions; range_m, bearing_rad, range_var_m2: (K,).
        bearing_var_rad2: bearing variance.
        speed_sigma_mps: (K,) per-axis σ of the unknown velocity.

    Returns:
        x (K, 4) and P (K, 4, 4).
    """
    k = np.shape(range_m)[0]
    pos, cov = polar_to_cartesian(own_m, range_m, bearing_rad, range_var_m2, bearing_var_rad2)
    x = np.zeros((k, DIM_X))
    x[:, :2] = pos
    p = np.zeros((k, DIM_X, DIM_X))
    p[:, :2, :2] = cov + np.eye(2) * VARIANCE_FLOOR
    p[:, 2, 2] = p[:, 3, 3] = speed_sigma_mps ** 2
    return x, p


# --------------------------------------------------------------------------------------
# The per-track reference on filterpy
# --------------------------------------------------------------------------------------


def _residual_x(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.subtract(a, b)  # the state holds no angle


def _residual_z(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    y = np.subtract(a, b)
    y[1] = wrap_angle(y[1])
    return y


def _state_add(x: np.ndarray, dx: np.ndarray) -> np.ndarray:
    return x + dx


def _z_mean(sigmas: np.ndarray, wm: np.ndarray) -> np.ndarray:
    z = wm @ sigmas
    z[1] = np.arctan2(wm @ np.sin(sigmas[:, 1]), wm @ np.cos(sigmas[:, 1]))
    return z


def _fx(x: np.ndarray, dt: float, decay: float = 1.0) -> np.ndarray:
    out = x.copy()
    out[0] += dt * x[2]
    out[1] += dt * x[3]
    out[2] *= decay
    out[3] *= decay
    return out


def _hx(x: np.ndarray, own_m: np.ndarray) -> np.ndarray:
    return range_bearing(x, own_m)


class TrackBank:
    """What `UKFEstimator` asks of a bank of UKF tracks, beyond the filter's own
    ``predict``/``update``/``set_state``: a step's track management (see the module
    docstring) over all N² (observer, target) tracks, laid out observer-major (track
    i·N + j is target j seen from robot i). Here in array code over the bank's own
    operations; `BatchedUKF`'s numba backend runs the same decisions compiled.

    A subclass provides ``x`` (T, 4), ``P`` (T, 4, 4), ``predict(dt_s, mask)``,
    ``update(own_m, range_m, bearing_rad, range_var_m2, bearing_var_rad2, mask)`` and
    ``set_state(mask, x, p)``.
    """

    x: np.ndarray
    P: np.ndarray

    def predict(self, dt_s: float, mask: np.ndarray | None = None) -> None:
        raise NotImplementedError

    def update(self, own_m: np.ndarray, range_m: np.ndarray, bearing_rad: np.ndarray,
               range_var_m2: np.ndarray, bearing_var_rad2: float,
               mask: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def set_state(self, mask: np.ndarray, x: np.ndarray, p: np.ndarray) -> None:
        raise NotImplementedError

    def predict_tracks(self, dt_s: float, initialized: np.ndarray, forget_m2: float,
                       prior_x: np.ndarray, prior_p: np.ndarray) -> None:
        """Predict the started tracks by `dt_s`; one whose position variance exceeds
        `forget_m2` goes back to the prior (`prior_x` (T, 4), `prior_p` (T, 4, 4)) and
        is marked not started in `initialized` ((T,) bool, changed in place)."""
        init = initialized
        self.predict(dt_s, None if init.all() else init)
        p = self.P
        lost = init & (p[:, 0, 0] + p[:, 1, 1] > forget_m2)
        if lost.any():
            # Less informative than knowing the target is in the arena: back to that prior.
            self.set_state(lost, prior_x[lost], prior_p[lost])
            init &= ~lost

    def update_tracks(self, own_m: np.ndarray, measurements: Measurements,
                      initialized: np.ndarray, dominance: float, gate_nis: float,
                      speed_sigma_mps: np.ndarray, nis: np.ndarray) -> None:
        """Fuse the step's measurements, restarting tracks from their measurement where
        the module docstring says so, and starting the tracks measured for the first
        time.

        Args:
            own_m: (N, 2) the observers' positions.
            measurements: the step's (N, N) measurements.
            initialized: (T,) bool, which tracks have started (changed in place).
            dominance: `DOMINANCE` (0: never restart on it).
            gate_nis: restart a track whose innovation's NIS exceeds this.
            speed_sigma_mps: (T,) per-axis velocity σ of a track started afresh.
            nis: (N, N) filled with each pair's NIS (NaN where it was not updated).
        """
        n = own_m.shape[0]
        seen = measurements.seen.reshape(-1)
        z_r = measurements.range_m.reshape(-1)
        z_b = measurements.bearing_rad.reshape(-1)
        var_r = measurements.range_sigma_m.reshape(-1) ** 2
        var_b = measurements.bearing_sigma_rad ** 2
        own_t = np.repeat(own_m, n, axis=0)  # track i*n+j is seen from robot i
        init = initialized
        upd = seen & init
        if dominance > 0 and upd.any():
            # A prediction far broader than the measurement adds nothing to it but a
            # sigma-point spread wider than the range: start again from the measurement.
            p = self.P
            _, meas_cov = polar_to_cartesian(own_t, np.where(seen, z_r, 0.0), z_b,
                                             var_r, var_b)
            small = _eig_min(p[:, :2, :2])
            big = _eig_max(meas_cov)
            swamped = upd & (small > dominance * big)
            if swamped.any():
                init &= ~swamped
                upd &= ~swamped
        track_nis = self.update(own_t, z_r, z_b, var_r, var_b, upd)
        if gate_nis < math.inf:
            # An innovation this implausible means the model broke (a respawned target,
            # robots passing through each other): restart the track from the measurement.
            broken = upd & (track_nis > gate_nis)
            if broken.any():
                init &= ~broken
        first = seen & ~init
        if first.any():
            x0, p0 = measurement_init(own_t[first], z_r[first], z_b[first], var_r[first],
                                      var_b + VARIANCE_FLOOR, speed_sigma_mps[first])
            self.set_state(first, x0, p0)
            init |= first
        nis[...] = track_nis.reshape(n, n)

    def track_beliefs(self, own: OwnState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, N, 2) means, (N, N, 2) velocities and (N, N, 2, 2) position covariances
        of every track, each robot's own entry its own state (new arrays)."""
        n = own.position_m.shape[0]
        d = np.arange(n)
        x = self.x.reshape(n, n, DIM_X)
        p = self.P.reshape(n, n, DIM_X, DIM_X)
        mean = np.ascontiguousarray(x[..., :2])
        vel = np.ascontiguousarray(x[..., 2:])
        cov = np.ascontiguousarray(p[..., :2, :2])
        mean[d, d] = own.position_m
        vel[d, d] = own.velocity_mps
        cov[d, d] = np.eye(2) * 1e-12
        return mean, vel, cov


class FilterpyUKFBank(TrackBank):
    """One filterpy `UnscentedKalmanFilter` per track: the readable reference.

    Same interface as `BatchedUKF` (`TrackBank`'s).

    Args:
        n_tracks: number of tracks T.
        params: the UKF tuning.
    """

    def __init__(self, n_tracks: int, params: UKFParams) -> None:
        from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

        self.params = params
        self.filters = []
        for _ in range(n_tracks):
            points = MerweScaledSigmaPoints(DIM_X, params.alpha, params.beta, params.kappa,
                                            sqrt_method=robust_sqrt, subtract=_residual_x)
            f = UnscentedKalmanFilter(DIM_X, DIM_Z, 0.1, _hx, _fx, points,
                                      residual_x=_residual_x, residual_z=_residual_z,
                                      z_mean_fn=_z_mean, state_add=_state_add)
            self.filters.append(f)
        self._dt: float | None = None

    @property
    def x(self) -> np.ndarray:
        """(T, 4) states (a copy)."""
        return np.stack([f.x for f in self.filters])

    @property
    def P(self) -> np.ndarray:  # the textbook name, like filterpy's
        """(T, 4, 4) covariances (a copy)."""
        return np.stack([f.P for f in self.filters])

    def set_state(self, mask: np.ndarray, x: np.ndarray, p: np.ndarray) -> None:
        """Overwrite the tracks in `mask` with x (K, 4), P (K, 4, 4) (K = mask.sum())."""
        for k, t in enumerate(np.flatnonzero(mask)):
            self.filters[t].x = x[k].copy()
            self.filters[t].P = p[k].copy()

    def predict(self, dt_s: float, mask: np.ndarray | None = None) -> None:
        """Predict the tracks in `mask` (all by default) by `dt_s`."""
        q = cv_process_noise(dt_s, self.params.accel_sigma_mps2)
        for t, f in enumerate(self.filters):
            if mask is None or mask[t]:
                f.Q = q
                f.predict(dt=dt_s, decay=self.params.decay(dt_s))
                f.P = 0.5 * (f.P + f.P.T)

    def update(self, own_m: np.ndarray, range_m: np.ndarray, bearing_rad: np.ndarray,
               range_var_m2: np.ndarray, bearing_var_rad2: float,
               mask: np.ndarray) -> np.ndarray:
        """Fuse one measurement into each track in `mask`; returns (T,) NIS (NaN elsewhere)."""
        nis = np.full(len(self.filters), np.nan)
        for t, f in enumerate(self.filters):
            if not mask[t]:
                f.update(None)
                continue
            r = np.diag([range_var_m2[t] + VARIANCE_FLOOR, bearing_var_rad2 + VARIANCE_FLOOR])
            f.update(np.array([range_m[t], bearing_rad[t]]), R=r, own_m=own_m[t])
            f.P = 0.5 * (f.P + f.P.T)
            nis[t] = float(f.y @ f.SI @ f.y)
        return nis


# --------------------------------------------------------------------------------------
# The batched implementation
# --------------------------------------------------------------------------------------


def unscented_update(x: np.ndarray, p: np.ndarray, z: np.ndarray, r_diag: np.ndarray,
                     h: Callable[[np.ndarray], np.ndarray], wm: np.ndarray, wc: np.ndarray,
                     scale: float, angular: tuple[bool, bool] = (False, False)
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One batched unscented update with a 2-D measurement (the NumPy core of `BatchedUKF`).

    Args:
        x: (K, n) means; p: (K, n, n) covariances.
        z: (K, 2) measurements; r_diag: (K, 2) their (independent) variances.
        h: measurement function, (K, 2n+1, n) sigma points → (K, 2n+1, 2).
        wm, wc: (2n+1,) Van der Merwe weights; scale: n + λ.
        angular: which measurement components are angles (circular mean, wrapped
            residuals).

    Returns:
        Posterior x (K, n), P (K, n, n) and the NIS yᵀS⁻¹y (K,).
    """
    k, n = x.shape
    chol = robust_cholesky(scale * p)  # (K, n, n); its columns are the sigma offsets
    offsets = np.swapaxes(chol, 1, 2)  # (K, offset, state)
    sigmas = np.concatenate([x[:, None, :], x[:, None, :] + offsets, x[:, None, :] - offsets],
                            axis=1)  # (K, 2n+1, n), filterpy's order
    zs = h(sigmas)  # (K, 2n+1, 2)
    z_hat = np.empty((k, 2))
    dz = np.empty_like(zs)
    y = np.empty((k, 2))
    for c in range(2):
        if angular[c]:
            z_hat[:, c] = np.arctan2(np.sin(zs[..., c]) @ wm, np.cos(zs[..., c]) @ wm)
            dz[..., c] = wrap_angle(zs[..., c] - z_hat[:, c, None])
            y[:, c] = wrap_angle(z[:, c] - z_hat[:, c])
        else:
            z_hat[:, c] = zs[..., c] @ wm
            dz[..., c] = zs[..., c] - z_hat[:, c, None]
            y[:, c] = z[:, c] - z_hat[:, c]
    wdz = dz * wc[None, :, None]
    s = np.swapaxes(dz, 1, 2) @ wdz  # (K, 2, 2)
    s[:, 0, 0] += r_diag[:, 0]
    s[:, 1, 1] += r_diag[:, 1]
    # Cross covariance: the centre point has no state offset, the others ±offsets.
    pxz = np.swapaxes(offsets, 1, 2) @ (wdz[:, 1:n + 1] - wdz[:, n + 1:])  # (K, n, 2)
    det = s[:, 0, 0] * s[:, 1, 1] - s[:, 0, 1] * s[:, 1, 0]
    s_inv = np.empty_like(s)
    s_inv[:, 0, 0] = s[:, 1, 1] / det
    s_inv[:, 1, 1] = s[:, 0, 0] / det
    s_inv[:, 0, 1] = -s[:, 0, 1] / det
    s_inv[:, 1, 0] = -s[:, 1, 0] / det
    gain = pxz @ s_inv  # (K, n, 2)
    x = x + (gain @ y[:, :, None])[:, :, 0]
    p = p - gain @ s @ np.swapaxes(gain, 1, 2)
    p = 0.5 * (p + np.swapaxes(p, 1, 2))
    nis = (y[:, :, None] * (s_inv @ y[:, :, None])).sum(axis=(1, 2))
    return x, p, nis


class BatchedUKF(TrackBank):
    """T independent UKF tracks advanced together.

    Args:
        n_tracks: number of tracks T.
        params: the UKF tuning.
        backend: "numba" (the fast path; "auto" means it too) or "numpy" (the same algebra
            as array operations, the reference the compiled one is tested against). With
            "numba", `TrackBank`'s track management runs compiled too: a step is one call
            for the prediction, one for the update and one for the beliefs.

    Attributes:
        x: (T, 4) states, updated in place.
        P: (T, 4, 4) covariances, updated in place.
    """

    def __init__(self, n_tracks: int, params: UKFParams, backend: str = "auto") -> None:
        if backend == "auto":
            backend = "numba"
        if backend not in ("numpy", "numba"):
            raise ValueError(f"unknown batched UKF backend {backend!r}")
        self.backend = backend
        self.params = params
        self.n_tracks = n_tracks
        self.x = np.zeros((n_tracks, DIM_X))
        self.P = np.tile(np.eye(DIM_X), (n_tracks, 1, 1))
        self.wm, self.wc, self.scale = merwe_weights(params)
        self._nis = np.full(n_tracks, np.nan)
        self._q_cache: tuple[float, np.ndarray] | None = None
        self._speed_var_cache: tuple[np.ndarray, np.ndarray] | None = None
        #: Tracks the fused update left for its eigen-decomposition fallback (all False
        #: between updates).
        self._sqrt_failed = np.zeros(n_tracks, bool)

    def _q(self, dt_s: float) -> np.ndarray:
        if self._q_cache is None or self._q_cache[0] != dt_s:
            self._q_cache = (dt_s, cv_process_noise(dt_s, self.params.accel_sigma_mps2))
        return self._q_cache[1]

    def set_state(self, mask: np.ndarray, x: np.ndarray, p: np.ndarray) -> None:
        """Overwrite the tracks in `mask` with x (K, 4), P (K, 4, 4) (K = mask.sum())."""
        self.x[mask] = x
        self.P[mask] = p

    def predict(self, dt_s: float, mask: np.ndarray | None = None) -> None:
        """Constant-velocity prediction of the tracks in `mask` (all by default).

        The process model is linear, so the unscented transform of the prediction is
        exactly x ← F x, P ← F P Fᵀ + Q; it is done in closed form (the reference runs the
        sigma points through F and agrees to rounding).
        """
        q = self._q(dt_s)
        if self.backend == "numba":
            _predict_kernel(self.x, self.P, dt_s, self.params.decay(dt_s), q,
                            np.ones(self.n_tracks, np.bool_) if mask is None else mask)
            return
        x, p = self.x, self.P
        if mask is not None:
            x, p = x[mask], p[mask]
        phi = self.params.decay(dt_s)
        x[:, :2] += dt_s * x[:, 2:]
        p[:, :2, :] += dt_s * p[:, 2:, :]  # F P ...
        if phi != 1.0:
            x[:, 2:] *= phi
            p[:, 2:, :] *= phi
        p[:, :, :2] += dt_s * p[:, :, 2:]  # ... Fᵀ
        if phi != 1.0:
            p[:, :, 2:] *= phi
        p += q
        if mask is not None:
            self.x[mask], self.P[mask] = x, p

    def update(self, own_m: np.ndarray, range_m: np.ndarray, bearing_rad: np.ndarray,
               range_var_m2: np.ndarray, bearing_var_rad2: float,
               mask: np.ndarray) -> np.ndarray:
        """Fuse one range/bearing measurement into each track in `mask`.

        Args:
            own_m: (T, 2) observer position of each track.
            range_m, bearing_rad, range_var_m2: (T,) measurement and its range variance
                (entries outside `mask` are ignored and may be NaN).
            bearing_var_rad2: bearing variance.
            mask: (T,) bool, which tracks have a measurement.

        Returns:
            (T,) NIS yᵀS⁻¹y of the updated tracks, NaN elsewhere (a view, overwritten by
            the next call).
        """
        if self.backend == "numba":
            _update_kernel(self.x, self.P, np.ascontiguousarray(own_m, dtype=np.float64),
                           range_m, bearing_rad, range_var_m2, bearing_var_rad2 + VARIANCE_FLOOR,
                           mask, self.wm, self.wc, self.scale, self._nis)
            return self._nis
        return self._update_numpy(own_m, range_m, bearing_rad, range_var_m2,
                                  bearing_var_rad2, mask)

    def predict_tracks(self, dt_s: float, initialized: np.ndarray, forget_m2: float,
                       prior_x: np.ndarray, prior_p: np.ndarray) -> None:
        if self.backend != "numba":
            super().predict_tracks(dt_s, initialized, forget_m2, prior_x, prior_p)
            return
        _estimator_predict_kernel(self.x, self.P, initialized, dt_s, self.params.decay(dt_s),
                                  self._q(dt_s), forget_m2, prior_x, prior_p)

    def update_tracks(self, own_m: np.ndarray, measurements: Measurements,
                      initialized: np.ndarray, dominance: float, gate_nis: float,
                      speed_sigma_mps: np.ndarray, nis: np.ndarray) -> None:
        if self.backend != "numba":
            super().update_tracks(own_m, measurements, initialized, dominance, gate_nis,
                                  speed_sigma_mps, nis)
            return
        args = (self.x, self.P, initialized, own_m, measurements.range_m,
                measurements.bearing_rad, measurements.range_sigma_m, measurements.status,
                measurements.bearing_sigma_rad ** 2, self.wm, self.wc, self.scale,
                dominance, gate_nis, self._speed_var(speed_sigma_mps), nis,
                self._sqrt_failed)
        if _estimator_update_kernel(*args):  # rare: compiled only when it happens
            _estimator_update_fallback_kernel(*args)

    def _speed_var(self, speed_sigma_mps: np.ndarray) -> np.ndarray:
        """speed_sigma_mps², kept while the same array is passed (every step)."""
        cached = self._speed_var_cache
        if cached is None or cached[0] is not speed_sigma_mps:
            cached = self._speed_var_cache = (speed_sigma_mps, speed_sigma_mps ** 2)
        return cached[1]

    def track_beliefs(self, own: OwnState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.backend != "numba":
            return super().track_beliefs(own)
        n = own.position_m.shape[0]
        mean, vel = np.empty((n, n, 2)), np.empty((n, n, 2))
        cov = np.empty((n, n, 2, 2))
        _beliefs_kernel(self.x, self.P, own.position_m, own.velocity_mps, mean, vel, cov)
        return mean, vel, cov

    def _update_numpy(self, own_m: np.ndarray, range_m: np.ndarray, bearing_rad: np.ndarray,
                      range_var_m2: np.ndarray, bearing_var_rad2: float,
                      mask: np.ndarray) -> np.ndarray:
        nis = self._nis
        nis.fill(np.nan)
        if not mask.any():
            return nis
        idx = None if mask.all() else np.flatnonzero(mask)
        x, p = (self.x, self.P) if idx is None else (self.x[idx], self.P[idx])
        if idx is not None:
            own_m, range_m, bearing_rad = own_m[idx], range_m[idx], bearing_rad[idx]
            range_var_m2 = range_var_m2[idx]
        z = np.stack([range_m, bearing_rad], axis=1)
        r_diag = np.stack([range_var_m2 + VARIANCE_FLOOR,
                           np.full(len(range_m), bearing_var_rad2 + VARIANCE_FLOOR)], axis=1)
        own = own_m[:, None, :]
        x, p, k_nis = unscented_update(x, p, z, r_diag, lambda sig: range_bearing(sig, own),
                                       self.wm, self.wc, self.scale, angular=(False, True))
        if idx is None:
            self.x[...] = x
            self.P[...] = p
            nis[:] = k_nis
        else:
            self.x[idx] = x
            self.P[idx] = p
            nis[idx] = k_nis
        return nis


@njit(cache=True)
def _predict_kernel(x, p, dt, phi, q, mask):  # pragma: no cover - compiled
    for t in range(x.shape[0]):
        if not mask[t]:
            continue
        x[t, 0] += dt * x[t, 2]
        x[t, 1] += dt * x[t, 3]
        x[t, 2] *= phi
        x[t, 3] *= phi
        for j in range(4):
            p[t, 0, j] += dt * p[t, 2, j]
            p[t, 1, j] += dt * p[t, 3, j]
            p[t, 2, j] *= phi
            p[t, 3, j] *= phi
        for i in range(4):
            p[t, i, 0] += dt * p[t, i, 2]
            p[t, i, 1] += dt * p[t, i, 3]
            p[t, i, 2] *= phi
            p[t, i, 3] *= phi
        for i in range(4):
            for j in range(4):
                p[t, i, j] += q[i, j]

@njit(cache=True)
def _chol4(m, out):  # pragma: no cover - compiled
    """Lower Cholesky of a 4×4 matrix into `out`; False when not positive definite."""
    for j in range(4):
        acc = m[j, j]
        for k in range(j):
            acc -= out[j, k] * out[j, k]
        if not acc > 0.0:
            return False
        d = np.sqrt(acc)
        out[j, j] = d
        for i in range(j + 1, 4):
            acc = m[i, j]
            for k in range(j):
                acc -= out[i, k] * out[j, k]
            out[i, j] = acc / d
        for i in range(j):
            out[i, j] = 0.0
    return True

@njit(cache=True)
def _update_scratch():  # pragma: no cover - compiled
    """The scratch arrays `_update_one` works in, allocated once per kernel call."""
    return (np.empty((4, 4)), np.zeros((4, 4)), np.empty((9, 4)), np.empty((9, 2)),
            np.empty(9), np.empty(9), np.empty((4, 2)))

@njit(cache=True)
def _track_sqrt(p, t, scale, m, chol):  # pragma: no cover - compiled
    """The sigma points' square root of track t's scaled covariance into `chol` (its
    Cholesky factor; `m` scratch); False when it is not positive definite."""
    for i in range(4):
        for j in range(4):
            m[i, j] = scale * 0.5 * (p[t, i, j] + p[t, j, i])
    return _chol4(m, chol)

@njit(cache=True)
def _eigen_sqrt(m, chol):  # pragma: no cover - compiled
    """The square root of `m` from its eigen-decomposition (eigenvalues floored at 1e-9)
    into `chol`: the fallback where the Cholesky factor does not exist. A kernel of its
    own, compiled only when a run needs it: ``np.linalg.eigh`` is ~1.5 s of compile, and
    a run rarely needs it (none of 20 episodes of `classic` or `small` did)."""
    w, v = np.linalg.eigh(m)
    for i in range(4):
        for k in range(4):
            chol[i, k] = v[i, k] * np.sqrt(max(w[k], 1e-9))

@njit(cache=True)
def _update_one(x, p, t, ox, oy, z_r, z_b, var_r, var_b, wm, wc, scale, m, chol, dx, dz,
                r, th, gain):  # pragma: no cover - compiled
    """UKF update of track t in place (scratch arrays passed in); returns its NIS."""
    if not _track_sqrt(p, t, scale, m, chol):
        _eigen_sqrt(m, chol)
    return _update_from_sqrt(x, p, t, ox, oy, z_r, z_b, var_r, var_b, wm, wc, chol, dx, dz,
                             r, th, gain)

@njit(cache=True)
def _update_from_sqrt(x, p, t, ox, oy, z_r, z_b, var_r, var_b, wm, wc, chol, dx, dz, r,
                      th, gain):  # pragma: no cover - compiled
    """`_update_one` once the square root is in `chol`."""
    pi = np.pi
    two_pi = 2.0 * np.pi
    for i in range(4):
        dx[0, i] = 0.0
        for k in range(4):
            dx[1 + k, i] = chol[i, k]
            dx[5 + k, i] = -chol[i, k]
    rx = x[t, 0] - ox
    ry = x[t, 1] - oy
    r_hat = 0.0
    sb = 0.0
    cb = 0.0
    for k in range(9):
        px = rx + dx[k, 0]
        py = ry + dx[k, 1]
        r[k] = np.sqrt(px * px + py * py)
        th[k] = np.arctan2(py, px)
        r_hat += wm[k] * r[k]
        sb += wm[k] * np.sin(th[k])
        cb += wm[k] * np.cos(th[k])
    th_hat = np.arctan2(sb, cb)
    s00 = var_r
    s01 = 0.0
    s11 = var_b
    for k in range(9):
        dz[k, 0] = r[k] - r_hat
        dz[k, 1] = pi - np.mod(pi - (th[k] - th_hat), two_pi)
        s00 += wc[k] * dz[k, 0] * dz[k, 0]
        s01 += wc[k] * dz[k, 0] * dz[k, 1]
        s11 += wc[k] * dz[k, 1] * dz[k, 1]
    det = s00 * s11 - s01 * s01
    i00 = s11 / det
    i01 = -s01 / det
    i11 = s00 / det
    y0 = z_r - r_hat
    y1 = pi - np.mod(pi - (z_b - th_hat), two_pi)
    for i in range(4):
        c0 = 0.0
        c1 = 0.0
        for k in range(1, 9):
            c0 += wc[k] * dx[k, i] * dz[k, 0]
            c1 += wc[k] * dx[k, i] * dz[k, 1]
        gain[i, 0] = c0 * i00 + c1 * i01
        gain[i, 1] = c0 * i01 + c1 * i11
    for i in range(4):
        x[t, i] += gain[i, 0] * y0 + gain[i, 1] * y1
    for i in range(4):
        ks0 = gain[i, 0] * s00 + gain[i, 1] * s01  # (K S)_i
        ks1 = gain[i, 0] * s01 + gain[i, 1] * s11
        for j in range(i, 4):
            d = ks0 * gain[j, 0] + ks1 * gain[j, 1]
            sym = 0.5 * ((p[t, i, j] - d) + (p[t, j, i] - d))
            p[t, i, j] = sym
            p[t, j, i] = sym
    return y0 * (i00 * y0 + i01 * y1) + y1 * (i01 * y0 + i11 * y1)

@njit(cache=True)
def _update_kernel(x, p, own, z_r, z_b, var_r, var_b, mask, wm, wc, scale,
                   nis):  # pragma: no cover - compiled
    m, chol, dx, dz, r, th, gain = _update_scratch()
    for t in range(x.shape[0]):
        if not mask[t]:
            nis[t] = np.nan
            continue
        nis[t] = _update_one(x, p, t, own[t, 0], own[t, 1], z_r[t], z_b[t],
                             var_r[t] + 1e-12, var_b, wm, wc, scale, m, chol, dx, dz, r,
                             th, gain)

@njit(cache=True)
def _estimator_predict_kernel(x, p, init, dt, phi, q, forget_m2, prior_x,
                              prior_p):  # pragma: no cover - compiled
    """`UKFEstimator.predict` fused: predict started tracks, forget the hopeless."""
    _predict_kernel(x, p, dt, phi, q, init)
    for t in range(x.shape[0]):
        if init[t] and p[t, 0, 0] + p[t, 1, 1] > forget_m2:
            init[t] = False
            # Element by element: a row assignment (``x[t] = prior_x[t]``) makes numba
            # compile its shape-mismatch message, string formatting that was 3-5 s of
            # the first run's compile (measured), for a copy whose shapes always match.
            for a in range(x.shape[1]):
                x[t, a] = prior_x[t, a]
                for b in range(p.shape[2]):
                    p[t, a, b] = prior_p[t, a, b]

@njit(cache=True)
def _pair_begin(p, init, z_r, z_b, sigma_r, status, var_b, dominance, nis, i, j,
                n):  # pragma: no cover - compiled
    """The start of `UKFEstimator.update` for pair (i, j): 0 when i did not see j, else
    whether its track is updated (1) or restarted from the measurement (2); a track whose
    prediction is far broader than the measurement is restarted (`dominance`)."""
    t = i * n + j
    if status[i, j] != 0:
        nis[i, j] = np.nan
        return 0
    zr = z_r[i, j]
    zb = z_b[i, j]
    vr = sigma_r[i, j] * sigma_r[i, j]
    c = np.cos(zb)
    s = np.sin(zb)
    lat = var_b * zr * zr
    nis[i, j] = np.nan
    if init[t] and dominance > 0:
        # Largest eigenvalue of the measurement's Cartesian covariance vs the
        # smallest of the prediction's position covariance.
        a00 = vr * c * c + lat * s * s
        a11 = vr * s * s + lat * c * c
        a01 = (vr - lat) * c * s
        tr = a00 + a11
        big = 0.5 * tr + np.sqrt(max(0.25 * tr * tr - (a00 * a11 - a01 * a01), 0.0))
        tr = p[t, 0, 0] + p[t, 1, 1]
        det = p[t, 0, 0] * p[t, 1, 1] - p[t, 0, 1] * p[t, 1, 0]
        small = 0.5 * tr - np.sqrt(max(0.25 * tr * tr - det, 0.0))
        if small > dominance * big:
            init[t] = False
    return 1 if init[t] else 2

@njit(cache=True)
def _pair_end(x, p, init, own, z_r, z_b, sigma_r, var_b, speed_var, i, j,
              n):  # pragma: no cover - compiled
    """The end of `UKFEstimator.update` for pair (i, j): a track not started (or just
    given up) starts from the measurement."""
    t = i * n + j
    if init[t]:
        return
    zr = z_r[i, j]
    zb = z_b[i, j]
    vr = sigma_r[i, j] * sigma_r[i, j]
    c = np.cos(zb)
    s = np.sin(zb)
    vb = var_b + 1e-12
    lat = vb * zr * zr
    x[t, 0] = own[i, 0] + zr * c
    x[t, 1] = own[i, 1] + zr * s
    x[t, 2] = 0.0
    x[t, 3] = 0.0
    for a in range(4):
        for b in range(4):
            p[t, a, b] = 0.0
    p[t, 0, 0] = vr * c * c + lat * s * s + 1e-12
    p[t, 1, 1] = vr * s * s + lat * c * c + 1e-12
    p[t, 0, 1] = (vr - lat) * c * s
    p[t, 1, 0] = p[t, 0, 1]
    p[t, 2, 2] = speed_var[t]
    p[t, 3, 3] = speed_var[t]
    init[t] = True

@njit(cache=True)
def _estimator_update_kernel(x, p, init, own, z_r, z_b, sigma_r, status, var_b, wm, wc,
                             scale, dominance, gate, speed_var, nis, failed
                             ):  # pragma: no cover - compiled
    """`UKFEstimator.update` fused: the same decisions as its NumPy path, per pair.

    A pair whose covariance has no Cholesky factor is left as it was, marked in `failed`
    (T,), for `_estimator_update_fallback_kernel`; returns how many there are. The pairs
    are independent of each other (pair (i, j) reads and writes only track i·n + j), so
    doing those afterwards gives the same numbers as doing them in turn.
    """
    n = own.shape[0]
    m, chol, dx, dz, r, th, gain = _update_scratch()
    count = 0
    for i in range(n):
        for j in range(n):
            what = _pair_begin(p, init, z_r, z_b, sigma_r, status, var_b, dominance, nis,
                               i, j, n)
            if what == 0:
                continue
            t = i * n + j
            if what == 1:
                if not _track_sqrt(p, t, scale, m, chol):
                    failed[t] = True
                    count += 1
                    continue
                vr = sigma_r[i, j] * sigma_r[i, j]
                v = _update_from_sqrt(x, p, t, own[i, 0], own[i, 1], z_r[i, j], z_b[i, j],
                                      vr + 1e-12, var_b + 1e-12, wm, wc, chol, dx, dz, r,
                                      th, gain)
                nis[i, j] = v
                if v > gate:
                    init[t] = False
            _pair_end(x, p, init, own, z_r, z_b, sigma_r, var_b, speed_var, i, j, n)
    return count

@njit(cache=True)
def _estimator_update_fallback_kernel(x, p, init, own, z_r, z_b, sigma_r, status, var_b,
                                      wm, wc, scale, dominance, gate, speed_var, nis,
                                      failed):  # pragma: no cover - compiled
    """`_estimator_update_kernel` for the pairs it left in `failed` (cleared here), with
    the eigen-decomposition square root where the Cholesky factor does not exist."""
    n = own.shape[0]
    m, chol, dx, dz, r, th, gain = _update_scratch()
    for i in range(n):
        for j in range(n):
            t = i * n + j
            if not failed[t]:
                continue
            failed[t] = False
            what = _pair_begin(p, init, z_r, z_b, sigma_r, status, var_b, dominance, nis,
                               i, j, n)
            if what == 1:
                vr = sigma_r[i, j] * sigma_r[i, j]
                v = _update_one(x, p, t, own[i, 0], own[i, 1], z_r[i, j], z_b[i, j],
                                vr + 1e-12, var_b + 1e-12, wm, wc, scale, m, chol, dx, dz,
                                r, th, gain)
                nis[i, j] = v
                if v > gate:
                    init[t] = False
            _pair_end(x, p, init, own, z_r, z_b, sigma_r, var_b, speed_var, i, j, n)

@njit(cache=True)
def _beliefs_kernel(x, p, own_pos, own_vel, mean, vel, cov):  # pragma: no cover
    n = own_pos.shape[0]
    for i in range(n):
        for j in range(n):
            t = i * n + j
            if i == j:
                mean[i, j, 0] = own_pos[i, 0]
                mean[i, j, 1] = own_pos[i, 1]
                vel[i, j, 0] = own_vel[i, 0]
                vel[i, j, 1] = own_vel[i, 1]
                cov[i, j, 0, 0] = 1e-12
                cov[i, j, 1, 1] = 1e-12
                cov[i, j, 0, 1] = 0.0
                cov[i, j, 1, 0] = 0.0
                continue
            mean[i, j, 0] = x[t, 0]
            mean[i, j, 1] = x[t, 1]
            vel[i, j, 0] = x[t, 2]
            vel[i, j, 1] = x[t, 3]
            cov[i, j, 0, 0] = p[t, 0, 0]
            cov[i, j, 0, 1] = p[t, 0, 1]
            cov[i, j, 1, 0] = p[t, 1, 0]
            cov[i, j, 1, 1] = p[t, 1, 1]


# --------------------------------------------------------------------------------------
# The estimator
# --------------------------------------------------------------------------------------

#: A prediction whose smallest position variance exceeds this many times the largest of
#: the measurement's (Cartesian) is replaced by a fresh start from the measurement.
DOMINANCE = 25.0


def _eig_min(c: np.ndarray) -> np.ndarray:
    tr, det = c[..., 0, 0] + c[..., 1, 1], c[..., 0, 0] * c[..., 1, 1] - c[..., 0, 1] * c[..., 1, 0]
    return 0.5 * tr - np.sqrt(np.maximum(0.25 * tr * tr - det, 0.0))


def _eig_max(c: np.ndarray) -> np.ndarray:
    tr, det = c[..., 0, 0] + c[..., 1, 1], c[..., 0, 0] * c[..., 1, 1] - c[..., 0, 1] * c[..., 1, 0]
    return 0.5 * tr + np.sqrt(np.maximum(0.25 * tr * tr - det, 0.0))



class UKFEstimator:
    """Every (observer, target) pair tracked by its own UKF (see the module docstring).

    Tracks are laid out observer-major over all N² pairs (the diagonal is kept but never
    measured), so measurement arrays feed the filter as flat views without gathering.

    Args:
        world: the world (arena for the prior, robots' top speeds for the initial velocity
            spread, `[estimation]` for the tuning).
        params: UKF tuning (default: the world's).
        backend: "auto", "numpy", "numba" or "filterpy" (the per-track reference).
    """

    name = "ukf"

    def __init__(self, world: World, params: UKFParams | None = None,
                 backend: str = "auto") -> None:
        self.world = world
        self.params = params or UKFParams.from_world(world)
        n = world.n_robots
        self.n = n
        t = n * n
        #: The tracks, behind `TrackBank`'s interface whatever the backend.
        self.bank: TrackBank = (
            FilterpyUKFBank(t, self.params) if backend == "filterpy"
            else BatchedUKF(t, self.params, backend))
        w, h = world.arena.width_m, world.arena.height_m
        speed = np.array([r.max_speed_mps for r in world.robots])
        self._speed_sigma = np.tile(speed / np.sqrt(2.0), n)  # track i*n+j → target j
        self._prior_x = np.zeros((t, DIM_X))
        self._prior_x[:, 0], self._prior_x[:, 1] = w / 2, h / 2
        self._prior_p = np.zeros((t, DIM_X, DIM_X))
        self._prior_p[:, 0, 0], self._prior_p[:, 1, 1] = w * w / 12, h * h / 12
        self._prior_p[:, 2, 2] = self._prior_p[:, 3, 3] = self._speed_sigma ** 2
        self._initialized = np.zeros(t, dtype=bool)
        self._nis = np.full((n, n), np.nan)
        self._own: OwnState | None = None
        self._forget_m2 = (w * w + h * h) / 12
        self.dominance = DOMINANCE
        self.gate_nis = EstimationParams.from_world(world).ukf_gate_nis

    @property
    def initialized(self) -> np.ndarray:
        """(N, N) bool: which tracks have been started from a measurement."""
        return self._initialized.reshape(self.n, self.n).copy()

    def reset(self, own: OwnState) -> None:
        self.bank.set_state(np.ones(self.n * self.n, bool), self._prior_x, self._prior_p)
        self._initialized[:] = False
        self._nis[:] = np.nan
        self._own = own

    def predict(self, own: OwnState, dt_s: float) -> None:
        self._own = own
        self.bank.predict_tracks(dt_s, self._initialized, self._forget_m2, self._prior_x,
                                 self._prior_p)

    def update(self, own: OwnState, measurements: Measurements) -> None:
        self._own = own
        self.bank.update_tracks(own.position_m, measurements, self._initialized,
                                self.dominance, self.gate_nis, self._speed_sigma, self._nis)

    def beliefs(self) -> Beliefs:
        own = self._own
        assert own is not None, "reset() first"
        mean, vel, cov = self.bank.track_beliefs(own)
        return Beliefs(mean, vel, cov, None, self.world.arena.cell_m)

    def innovation_nis(self) -> np.ndarray:
        return self._nis

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, N, 4) states and (N, N, 4, 4) covariances of every track (copies)."""
        n = self.n
        return (self.bank.x.reshape(n, n, DIM_X).copy(),
                self.bank.P.reshape(n, n, DIM_X, DIM_X).copy())


__all__ = [
    "BACKENDS",
    "BatchedUKF",
    "FilterpyUKFBank",
    "TrackBank",
    "UKFEstimator",
    "UKFParams",
    "cv_process_noise",
    "cv_transition",
    "measurement_init",
    "merwe_weights",
    "range_bearing",
    "robust_cholesky",
    "robust_sqrt",
    "unscented_update",
]
