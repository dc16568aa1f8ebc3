"""Process noise learned from data (``robopursuit calibrate``; the paper's σ "learned from
experimental data δ", eq. 19–20).

Baseline games are played (`evaluation.record_episodes`) and the *true* tracks of every
robot are kept. Each process model's σ is then its closed-form maximum-likelihood estimate
on those tracks (steps at which a robot was respawned are left out: a teleport is no motion):

* ``ukf`` — velocity v_{k+1} = φ·v_k + a_k·dt with white acceleration a_k ~ N(0, σ_a²) per
  axis (position p_{k+1} = p_k + v_k·dt + a_k·dt²/2). Given the true velocities this is a
  Gaussian AR(1) regression, so the MLE is closed-form:
  φ̂ = Σ v_k·v_{k+1} / Σ ‖v_k‖², σ̂_a² = Σ ‖v_{k+1} − φ̂ v_k‖² / (2 K dt²), and the
  velocity time constant τ = −dt / ln φ̂ (``ukf_velocity_tau_s``; φ̂ ≥ 1 gives τ = ∞, the
  constant-velocity model). The constant-velocity fit (φ = 1:
  σ̂_a² = Σ ‖Δv‖² / (2 K dt²)) and the log-likelihood gain of fitting φ are reported too.
* ``polar`` and ``grid`` — the target takes Gaussian steps of σ·dt per axis (it is "assumed
  still" between measurements). What these filters predict over is the time between two
  sightings of a target by an observer, so the data are the true displacements Δp over
  every such interval of h steps, Δp ~ N(0, h σ² dt² I); the MLE is
  σ̂² = mean over intervals of ‖Δp‖² / (2 h dt²).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from robopursuit.estimation.evaluation import EpisodeTrace, record_episodes
from robopursuit.stats import strict_json
from robopursuit.world import World


@dataclass(frozen=True)
class Calibration:
    """Fitted process noise of every estimator (see the module docstring).

    Attributes:
        world: world name; episodes: episodes played; steps: velocity transitions used.
        ukf_accel_sigma_mps2, ukf_velocity_tau_s: the UKF's fitted σ_a and τ.
        velocity_decay: φ̂ per control step.
        cv_accel_sigma_mps2: σ_a of the pure constant-velocity fit (φ = 1).
        loglik_gain: log-likelihood gained by fitting φ instead of fixing φ = 1.
        polar_sigma_mps, grid_sigma_mps: random-walk σ of the target between sightings.
        intervals: sighting intervals used for the random-walk fit.
    """

    world: str
    episodes: int
    steps: int
    ukf_accel_sigma_mps2: float
    ukf_velocity_tau_s: float
    velocity_decay: float
    cv_accel_sigma_mps2: float
    loglik_gain: float
    polar_sigma_mps: float
    grid_sigma_mps: float
    intervals: int

    def toml(self) -> str:
        """The `[estimation]` lines to paste into the world file."""
        tau = "inf" if math.isinf(self.ukf_velocity_tau_s) else f"{self.ukf_velocity_tau_s:.3g}"
        return "\n".join([
            f"[estimation]                  # robopursuit calibrate {self.world} "
            f"--episodes {self.episodes}",
            f"ukf_accel_sigma_mps2 = {self.ukf_accel_sigma_mps2:.3g}",
            f"ukf_velocity_tau_s = {tau}",
            f"polar_sigma_mps = {self.polar_sigma_mps:.3g}",
            f"grid_sigma_mps = {self.grid_sigma_mps:.3g}",
        ])

    def as_dict(self) -> dict[str, object]:
        """JSON-ready mapping (an infinite τ becomes None)."""
        d = asdict(self)
        if math.isinf(self.ukf_velocity_tau_s):
            d["ukf_velocity_tau_s"] = None
        return d


def fit_velocity_model(traces: Sequence[EpisodeTrace]) -> tuple[float, float, float, float, int]:
    """Closed-form MLE of the AR(1)-velocity model and of its φ = 1 special case.

    Returns:
        (φ̂, σ̂_a, σ̂_a of the constant-velocity fit, log-likelihood gain of φ̂, K).
    """
    sxx = sxy = syy = 0.0
    k = 0
    dt = traces[0].dt_s
    for tr in traces:
        v = tr.velocities_mps
        ok = ~tr.respawned[1:]  # (K, N): robot j moved by physics from step k to k+1
        a, b = v[:-1][ok], v[1:][ok]
        sxx += float((a * a).sum())
        sxy += float((a * b).sum())
        syy += float((b * b).sum())
        k += int(ok.sum())
    if k == 0:
        raise ValueError("no motion recorded to calibrate from")
    phi = min(sxy / sxx, 1.0) if sxx > 0 else 1.0
    rss_phi = syy - 2 * phi * sxy + phi * phi * sxx
    rss_cv = syy - 2 * sxy + sxx
    n = 2 * k  # two axes per transition
    var_phi, var_cv = rss_phi / n, rss_cv / n
    gain = 0.5 * n * math.log(var_cv / var_phi) if var_phi > 0 else math.inf
    return phi, math.sqrt(var_phi) / dt, math.sqrt(var_cv) / dt, gain, k


def fit_random_walk(traces: Sequence[EpisodeTrace]) -> tuple[float, int]:
    """MLE of the random-walk σ (m/s) over the intervals between sightings.

    Returns:
        (σ̂, number of intervals).
    """
    terms: list[np.ndarray] = []
    dt = traces[0].dt_s
    for tr in traces:
        seen = tr.seen  # (K+1, N, N)
        n = seen.shape[1]
        respawn_count = np.cumsum(tr.respawned, axis=0)  # (K+1, N)
        for i in range(n):
            for j in range(n):
                if i == j:
                    continue
                ks = np.flatnonzero(seen[:, i, j])
                if len(ks) < 2:
                    continue
                k0, k1 = ks[:-1], ks[1:]
                same = respawn_count[k1, j] == respawn_count[k0, j]  # no teleport between
                dp = tr.positions_m[k1[same], j] - tr.positions_m[k0[same], j]
                h = (k1 - k0)[same]
                terms.append((dp * dp).sum(axis=1) / (2 * h * dt * dt))
    if not terms or not sum(len(t) for t in terms):
        raise ValueError("no target was seen twice: nothing to calibrate the random walk on")
    allterms = np.concatenate(terms)
    return float(math.sqrt(allterms.mean())), int(allterms.size)


def calibrate(world: World, episodes: int, seed: int | None = None,
              progress: Callable[[int], None] | None = None) -> Calibration:
    """Play `episodes` baseline games and fit every process noise (module docstring)."""
    traces = record_episodes(world, episodes, seed, progress)
    return calibrate_traces(world, traces)


def calibrate_traces(world: World, traces: Sequence[EpisodeTrace]) -> Calibration:
    """Fit every process noise on recorded episodes."""
    phi, sigma_a, sigma_cv, gain, k = fit_velocity_model(traces)
    dt = traces[0].dt_s
    tau = math.inf if phi >= 1.0 else -dt / math.log(max(phi, 1e-9))
    sigma_rw, m = fit_random_walk(traces)
    return Calibration(world.name, len(traces), k, sigma_a, tau, phi, sigma_cv, gain,
                       sigma_rw, sigma_rw, m)




def calibrate_report(world: World, episodes: int, seed: int | None = None,
                     as_json: bool = False) -> str:
    """What ``robopursuit calibrate`` prints: the fitted values and the TOML to paste.

    Shows a progress bar on stderr when it is a terminal.
    """
    from tqdm import tqdm

    with tqdm(total=episodes, desc="baseline episodes", unit="ep", disable=None,
              leave=False) as bar:
        cal = calibrate(world, episodes, seed, lambda _steps: bar.update())
    if as_json:
        import json

        return json.dumps(strict_json({"type": "calibration", **cal.as_dict()}), allow_nan=False)
    tau = ("inf" if math.isinf(cal.ukf_velocity_tau_s)
           else f"{cal.ukf_velocity_tau_s:.3f} s")
    return "\n".join([
        f"{cal.world}: {cal.episodes} baseline episodes, {cal.steps} velocity transitions, "
        f"{cal.intervals} sighting intervals (maximum likelihood on the true tracks)",
        f"  ukf   white acceleration σ_a = {cal.ukf_accel_sigma_mps2:.3f} m/s², velocity "
        f"decay φ = {cal.velocity_decay:.4f} per step (τ = {tau}); log-likelihood "
        f"+{cal.loglik_gain:.1f} over constant velocity (σ_a = "
        f"{cal.cv_accel_sigma_mps2:.3f} m/s² with φ = 1)",
        f"  polar random-walk σ = {cal.polar_sigma_mps:.3f} m/s (eq. 19–20)",
        f"  grid  diffusion σ = {cal.grid_sigma_mps:.3f} m/s",
        "",
        "Paste into the world file:",
        "",
        cal.toml(),
    ])


__all__ = ["Calibration", "calibrate", "calibrate_report", "calibrate_traces",
           "fit_random_walk", "fit_velocity_model"]
