"""Process noise learned from data (``robopursuit calibrate``; the paper's σ "learned from
experimental data δ", eq. 19–20).

Baseline games are played (`estimator_quality.record_episodes`) and the *true* tracks of every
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
* ``particle`` (`cell_entry_choices`, `fit_choice_weights`, `fit_speed_model`) — the
  targets' choices on entering a cell and their speed. Each time a true track enters a new
  free cell from a neighbour, the next cell it enters says which move it chose there:
  straight on, a turn or back. Luce's choice model P(move) = w(class) / Σ over the legal
  moves of w (w = 1 for straight on) is fitted by maximum likelihood with the MM
  iteration of Hunter (2004), which increases the likelihood at every step:
  w_c ← (times c was chosen) / Σ_events n_c / Σ_a n_a w_a, with n_c the legal moves of
  class c at that event. The speed deficit δ = top speed − ‖v‖ follows an AR(1),
  δ_{k+1} = φ δ_k + e_k with e_k ~ N(0, σ² dt²), fitted in closed form like the UKF's
  velocity: φ̂ = Σ δ_k δ_{k+1} / Σ δ_k², σ̂² = mean (δ_{k+1} − φ̂ δ_k)² / dt²,
  τ = −dt / ln φ̂.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from robopursuit.estimator_quality import EpisodeTrace, record_episodes
from robopursuit.navigation import MOVE_OFFSETS, NavigationGrid, navigation_grid
from robopursuit.stats import strict_json
from robopursuit.world import World

#: Iterations of the MM fit of the choice weights (it has converged to < 1e-9 by then on
#: every bundled world).
_MM_ITERATIONS = 500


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
        particle_turn_weight, particle_reverse_weight: the fitted choice weights (straight
            on = 1); cell_entries: the cell entries they were fitted on.
        particle_speed_tau_s, particle_speed_sigma_mps2: the fitted speed model.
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
    particle_turn_weight: float
    particle_reverse_weight: float
    cell_entries: int
    particle_speed_tau_s: float
    particle_speed_sigma_mps2: float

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
            f"particle_speed_tau_s = {self.particle_speed_tau_s:.3g}",
            f"particle_speed_sigma_mps2 = {self.particle_speed_sigma_mps2:.3g}",
            f"particle_turn_weight = {self.particle_turn_weight:.3g}",
            f"particle_reverse_weight = {self.particle_reverse_weight:.3g}",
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


#: Relation of a chosen move to the move that entered the cell (the choice classes).
STRAIGHT, TURN, REVERSE = 0, 1, 2


def cell_entry_choices(world: World, traces: Sequence[EpisodeTrace]
                       ) -> tuple[np.ndarray, np.ndarray]:
    """The choices the true tracks made on entering cells.

    Returns:
        (available (E, 3) int: legal moves of each class at each entry, chosen (E,) int:
        the class chosen). An entry is a step into a 4-neighbour free cell; its choice is
        the move into the next different cell, when that is a 4-neighbour again (and no
        respawn came between).
    """
    nav = navigation_grid(world.arena)
    offsets = {(int(dy), int(dx)): m for m, (dy, dx) in enumerate(MOVE_OFFSETS) if m}
    reverse = {1: 2, 2: 1, 3: 4, 4: 3}
    available, chosen = [], []
    for tr in traces:
        cells = nav.cell_of(tr.positions_m)  # (K+1, N)
        respawns = np.cumsum(tr.respawned, axis=0)
        for j in range(cells.shape[1]):
            path = cells[:, j]
            changes = np.flatnonzero(path[1:] != path[:-1]) + 1  # steps entering a cell
            for a, b in itertools.pairwise(changes.tolist()):
                if respawns[a, j] != respawns[b, j] or respawns[a - 1, j] != respawns[a, j]:
                    continue
                came = _move_between(nav, path[a - 1], path[a], offsets)
                went = _move_between(nav, path[a], path[b], offsets)
                if came is None or went is None:
                    continue
                legal = [m for m in (1, 2, 3, 4) if nav.neighbours[path[a], m] >= 0]
                counts = [0, 0, 0]
                for m in legal:
                    counts[_choice_class(m, came, reverse)] += 1
                available.append(counts)
                chosen.append(_choice_class(went, came, reverse))
    return np.array(available, dtype=np.int64).reshape(-1, 3), np.array(chosen, np.int64)


def _move_between(nav: NavigationGrid, a: int, b: int, offsets: dict[tuple[int, int], int]
                  ) -> int | None:
    """The move from free cell a to its 4-neighbour b (None when they are not)."""
    dy, dx = (nav.free_cells[b] - nav.free_cells[a]).tolist()
    return offsets.get((dy, dx))


def _choice_class(move: int, came: int, reverse: dict[int, int]) -> int:
    if move == came:
        return STRAIGHT
    return REVERSE if move == reverse[came] else TURN


def fit_choice_weights(available: np.ndarray, chosen: np.ndarray) -> tuple[float, float]:
    """Maximum-likelihood Luce weights (turn, reverse) relative to straight on (= 1).

    Args:
        available: (E, 3) legal moves of each class (straight, turn, reverse) per event.
        chosen: (E,) the class chosen.

    Returns:
        (w_turn, w_reverse); a class never chosen gets 0, a class never available 1.
    """
    if len(chosen) == 0:
        raise ValueError("no cell entries recorded to fit the choice weights on")
    wins = np.bincount(chosen, minlength=3).astype(float)
    w = np.ones(3)
    for _ in range(_MM_ITERATIONS):
        denom = available @ w  # (E,)
        exposure = (available / denom[:, None]).sum(axis=0)
        w = np.where(exposure > 0, wins / np.where(exposure > 0, exposure, 1.0), 1.0)
        if w[STRAIGHT] <= 0:
            raise ValueError("no target ever went straight on: the weights are not defined "
                             "relative to it")
        w = w / w[STRAIGHT]
    return float(w[TURN]), float(w[REVERSE])


def fit_speed_model(world: World, traces: Sequence[EpisodeTrace]) -> tuple[float, float]:
    """Closed-form AR(1) fit of the speed deficit below each robot's top speed.

    Returns:
        (τ in s (inf when φ̂ ≥ 1, 0 when φ̂ ≤ 0), σ in m/s² per second).
    """
    top = np.array([r.max_speed_mps for r in world.robots])
    sxx = sxy = 0.0
    pairs: list[tuple[np.ndarray, np.ndarray]] = []
    dt = traces[0].dt_s
    for tr in traces:
        deficit = np.clip(top - np.hypot(tr.velocities_mps[..., 0], tr.velocities_mps[..., 1]),
                          0.0, None)
        ok = ~tr.respawned[1:]
        a, b = deficit[:-1][ok], deficit[1:][ok]
        sxx += float((a * a).sum())
        sxy += float((a * b).sum())
        pairs.append((a, b))
    if not pairs or sum(len(a) for a, _ in pairs) == 0:
        raise ValueError("no motion recorded to calibrate from")
    phi = sxy / sxx if sxx > 0 else 0.0
    a = np.concatenate([p[0] for p in pairs])
    b = np.concatenate([p[1] for p in pairs])
    sigma = math.sqrt(float(((b - phi * a) ** 2).mean())) / dt
    if phi >= 1.0:
        return math.inf, sigma
    return (-dt / math.log(phi) if phi > 0 else 0.0), sigma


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
    available, chosen = cell_entry_choices(world, traces)
    turn, back = fit_choice_weights(available, chosen)
    speed_tau, speed_sigma = fit_speed_model(world, traces)
    return Calibration(world.name, len(traces), k, sigma_a, tau, phi, sigma_cv, gain,
                       sigma_rw, sigma_rw, m, turn, back, len(chosen), speed_tau, speed_sigma)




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
        f"  particle  choice weights on entering a cell (straight on = 1): turn "
        f"{cal.particle_turn_weight:.3f}, back {cal.particle_reverse_weight:.3f} "
        f"({cal.cell_entries} entries); speed deficit τ = {cal.particle_speed_tau_s:.3f} s, "
        f"σ = {cal.particle_speed_sigma_mps2:.3f} m/s²",
        "",
        "Paste into the world file:",
        "",
        cal.toml(),
    ])


__all__ = ["REVERSE", "STRAIGHT", "TURN", "Calibration", "calibrate", "calibrate_report",
           "calibrate_traces", "cell_entry_choices", "fit_choice_weights", "fit_random_walk",
           "fit_speed_model", "fit_velocity_model"]
