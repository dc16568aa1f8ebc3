"""Estimator quality against the truth: position RMSE, NEES and NIS (``robopursuit estimate``).

Method. Baseline games are played once (`record_episodes`: the world's own controllers,
driven by the world's estimator) and every robot's own state, every measurement and the
true state are recorded at each control step. Each estimator is then *replayed* on exactly
the same measurement stream (`replay`), so all estimators are judged on the same data.
This module sits above the simulation (it runs whole games; stage 3, the filters, never
imports it), and imports the simulation inside its functions so that reading its scores
needs no physics.

What is averaged. A *sample* is one (step, observer, target) triple with observer ≠ target
at which the observer has measured the target at least once so far in the episode (before
that, every Gaussian estimator reports the broad prior and says so). Over all samples of all
episodes:

* ``rmse_m``: √mean ‖mean − true position‖²; ``rmse_seen_m``: the same over the samples
  with a measurement at that step;
* ``nees_mean``: mean of eᵀP⁻¹e with e the position error and P the 2×2 position
  covariance of the belief (2 degrees of freedom);
* ``nees_in_bound``: the fraction of samples whose NEES lies inside the two-sided 95 %
  chi-square interval of 2 dof, [χ²₂(0.025), χ²₂(0.975)] = [0.051, 7.38] (a consistent
  filter has 95 % inside);
* ``step_nees_in_bound``: the classical Monte-Carlo test across tracks — at each step the
  mean NEES of the M tracks alive is compared with [χ²₂ₘ(0.025)/M, χ²₂ₘ(0.975)/M]; the
  fraction of steps inside (stricter: tracks of one episode share the target's manoeuvres);
* ``nis_mean``, ``nis_in_bound``: the same for the normalized innovation squared yᵀS⁻¹y of
  each measurement fused (2 dof), for estimators that predict a measurement (``raw`` and
  ``particle`` do not: NaN).

Scores fair to any belief (`scores`: a grid or particle belief is the mixture of its cells
or particles with the within-cell variance cell²/12):

* ``point_rmse_m``: √mean ‖point_m − true position‖², the RMSE of the point behaviors
  steer by (`Beliefs.point_m`: the mean of a Gaussian, the most probable cell otherwise);
* ``mean_log_likelihood``: mean over samples of log f(x), the belief's density (1/m²) at
  the true position (a proper scoring rule; larger is better);
  ``mean_log_likelihood_ci95``: the half-width of its 95 % interval with the episodes as
  the independent units (`stats.pooled_mean_ci`: the steps of an episode are not
  independent, and a few samples far out in a belief's tail can carry much of the sum);
* ``median_log_likelihood``: the median of log f(x), a location that those few samples do
  not move (not a proper score: it does not reward a belief for its tails);
* ``hpd50_coverage``, ``hpd90_coverage``: the fraction of samples whose true position lies
  in the belief's 50 % and 90 % highest-density regions (calibrated: 0.5 and 0.9).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

from robopursuit.estimation import make_estimator
from robopursuit.estimation.base import ReportsInnovations
from robopursuit.estimation.params import EstimationParams
from robopursuit.estimation.scores import belief_scores
from robopursuit.sensors import Measurements, OwnState
from robopursuit.stats import pooled_mean_ci, strict_json
from robopursuit.world import World

#: Probability content of the consistency intervals.
CONFIDENCE = 0.95
#: Degrees of freedom of position NEES and of range/bearing NIS.
DOF = 2
#: Probability contents of the highest-density regions whose coverage is reported.
HPD_LEVELS = (0.5, 0.9)


@dataclass(frozen=True, eq=False)
class EpisodeTrace:
    """One recorded baseline episode, step 0 (after reset) to the last step.

    Attributes:
        seed: the episode's seed.
        dt_s: control step.
        own: per step, every robot's `OwnState`.
        measurements: per step, the `Measurements`.
        positions_m: (K+1, N, 2) true positions; velocities_mps: (K+1, N, 2).
        respawned: (K+1, N) bool, robots teleported back to their start at that step.
    """

    seed: int
    dt_s: float
    own: tuple[OwnState, ...]
    measurements: tuple[Measurements, ...]
    positions_m: np.ndarray
    velocities_mps: np.ndarray
    respawned: np.ndarray

    @property
    def steps(self) -> int:
        """Number of control steps K."""
        return len(self.own) - 1

    @property
    def seen(self) -> np.ndarray:
        """(K+1, N, N) bool, which pairs carried a measurement at each step."""
        return np.stack([m.seen for m in self.measurements])


@dataclass(frozen=True)
class EstimatorReport:
    """Quality of one estimator over a set of episodes (see the module docstring)."""

    estimator: str
    world: str
    episodes: int
    samples: int
    rmse_m: float
    rmse_seen_m: float
    nees_mean: float
    nees_bound: tuple[float, float]
    nees_in_bound: float
    step_nees_in_bound: float
    nis_samples: int
    nis_mean: float
    nis_bound: tuple[float, float]
    nis_in_bound: float
    point_rmse_m: float
    mean_log_likelihood: float
    mean_log_likelihood_ci95: float
    median_log_likelihood: float
    hpd50_coverage: float
    hpd90_coverage: float

    def as_dict(self) -> dict[str, object]:
        """JSON-ready mapping (NaN becomes None)."""
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, float) and not np.isfinite(v):
                d[k] = None
        return d


def record_episodes(world: World, episodes: int, seed: int | None = None,
                    progress: Callable[[int], None] | None = None) -> list[EpisodeTrace]:
    """Play baseline episodes and record what the estimators need.

    Args:
        world: the world (its controllers and its `[estimation] method` drive the games).
        episodes: how many; episode k uses seed + k.
        seed: first seed (default: the world's).
        progress: called with the number of steps of each finished episode.
    """
    from robopursuit.simulation import Simulation  # the full loop: imported on demand

    base = world.seed if seed is None else seed
    sim = Simulation(world, seed=base)
    traces = []
    for k in range(episodes):
        rec = sim.reset(base + k)
        own, meas, pos, vel, resp = [sim.own], [rec.measurements], [rec.positions_m], [
            rec.velocities_mps], [np.zeros(world.n_robots, bool)]
        while not rec.done:
            rec = sim.step()
            own.append(sim.own)
            meas.append(rec.measurements)
            pos.append(rec.positions_m)
            vel.append(rec.velocities_mps)
            r = np.zeros(world.n_robots, bool)
            assert rec.game is not None
            r[list(rec.game.events.pursuers_eaten)] = True
            resp.append(r)
        traces.append(EpisodeTrace(base + k, world.physics.control_dt_s, tuple(own),
                                   tuple(meas), np.stack(pos), np.stack(vel), np.stack(resp)))
        if progress is not None:
            progress(len(own) - 1)
    return traces


@dataclass(frozen=True, eq=False)
class Replay:
    """One estimator's beliefs over a recorded episode (`replay`), K+1 steps.

    Attributes:
        mean_m: (K+1, N, N, 2); cov_m2: (K+1, N, N, 2, 2); point_m: (K+1, N, N, 2).
        nis: (K+1, N, N), NaN where no measurement was fused or the estimator has no
            innovation.
        log_density, hpd_level: (K+1, N, N) the truth's `scores` under each belief, NaN
            where not asked for.
    """

    mean_m: np.ndarray
    cov_m2: np.ndarray
    nis: np.ndarray
    point_m: np.ndarray
    log_density: np.ndarray
    hpd_level: np.ndarray


def replay(world: World, estimator: str, trace: EpisodeTrace,
           scored: np.ndarray | None = None) -> Replay:
    """Run one estimator over a recorded episode, exactly as the simulation would.

    Args:
        world, estimator, trace: what to replay.
        scored: (K+1, N, N) bool, the samples whose log-density and HPD level to compute
            (default none: they cost a mixture evaluation each).
    """
    est = make_estimator(estimator, world, np.random.default_rng(trace.seed))
    k1, n = len(trace.own), world.n_robots
    mean = np.empty((k1, n, n, 2))
    cov = np.empty((k1, n, n, 2, 2))
    point = np.empty((k1, n, n, 2))
    nis = np.full((k1, n, n), np.nan)
    log_f = np.full((k1, n, n), np.nan)
    level = np.full((k1, n, n), np.nan)
    reports = isinstance(est, ReportsInnovations)
    for k in range(k1):
        if k == 0:
            est.reset(trace.own[0])
        else:
            est.predict(trace.own[k], trace.dt_s)
        est.update(trace.own[k], trace.measurements[k])
        b = est.beliefs()
        mean[k], cov[k], point[k] = b.mean_m, b.cov_m2, b.point_m
        if reports:
            nis[k] = est.innovation_nis()
        if scored is not None and scored[k].any():
            pairs = np.argwhere(scored[k])
            lf, q = belief_scores(b, trace.positions_m[k], pairs)
            log_f[k][scored[k]], level[k][scored[k]] = lf, q
    return Replay(mean, cov, nis, point, log_f, level)


def chi2_interval(dof: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Two-sided chi-square interval holding `confidence` of the mass."""
    a = (1 - confidence) / 2
    return float(stats.chi2.ppf(a, dof)), float(stats.chi2.ppf(1 - a, dof))


def nees(error_m: np.ndarray, cov_m2: np.ndarray) -> np.ndarray:
    """eᵀ P⁻¹ e for (..., 2) errors and (..., 2, 2) covariances (closed-form inverse)."""
    a, b, c, d = cov_m2[..., 0, 0], cov_m2[..., 0, 1], cov_m2[..., 1, 0], cov_m2[..., 1, 1]
    det = a * d - b * c
    x, y = error_m[..., 0], error_m[..., 1]
    return (x * x * d - x * y * (b + c) + y * y * a) / det


def evaluate(world: World, estimators: Sequence[str], traces: Sequence[EpisodeTrace]
             ) -> list[EstimatorReport]:
    """Score every estimator on the same recorded episodes (see the module docstring)."""
    lo, hi = chi2_interval(DOF)
    off = ~np.eye(world.n_robots, dtype=bool)
    reports = []
    for name in estimators:
        err2, err2_seen, nees_all, nis_all, step_ok = [], [], [], [], []
        point2, log_fs, levels = [], [], []
        for tr in traces:
            seen = tr.seen
            ever = np.logical_or.accumulate(seen, axis=0) & off
            rep = replay(world, name, tr, ever)
            mean, cov, nis = rep.mean_m, rep.cov_m2, rep.nis
            ep = rep.point_m - tr.positions_m[:, None, :, :]
            point2.append((ep * ep).sum(-1)[ever])
            log_fs.append(rep.log_density[ever])
            levels.append(rep.hpd_level[ever])
            e = mean - tr.positions_m[:, None, :, :]
            sq = (e * e).sum(-1)
            q = nees(e, cov)
            err2.append(sq[ever])
            err2_seen.append(sq[seen & off])
            nees_all.append(q[ever])
            nis_all.append(nis[seen & off & np.isfinite(nis)])
            m = ever.sum(axis=(1, 2))
            alive = m > 0
            step_mean = np.where(ever, q, 0.0).sum(axis=(1, 2))[alive] / m[alive]
            mm = m[alive]
            step_ok.append((step_mean >= stats.chi2.ppf(0.025, DOF * mm) / mm)
                           & (step_mean <= stats.chi2.ppf(0.975, DOF * mm) / mm))
        sq, sq_seen = np.concatenate(err2), np.concatenate(err2_seen)
        q, s = np.concatenate(nees_all), np.concatenate(nis_all)
        ok = np.concatenate(step_ok)
        lf, level = np.concatenate(log_fs), np.concatenate(levels)

        def frac_in(v: np.ndarray) -> float:
            return float(np.mean((v >= lo) & (v <= hi))) if v.size else float("nan")

        def mean(v: np.ndarray) -> float:  # NaN (n/a, null in JSON) for no samples, quietly
            return float(v.mean()) if v.size else float("nan")

        reports.append(EstimatorReport(
            estimator=name, world=world.name, episodes=len(traces), samples=int(sq.size),
            rmse_m=float(np.sqrt(mean(sq))), rmse_seen_m=float(np.sqrt(mean(sq_seen))),
            nees_mean=mean(q), nees_bound=(lo, hi), nees_in_bound=frac_in(q),
            step_nees_in_bound=float(ok.mean()) if ok.size else float("nan"),
            nis_samples=int(s.size), nis_mean=mean(s),
            nis_bound=(lo, hi), nis_in_bound=frac_in(s),
            point_rmse_m=float(np.sqrt(mean(np.concatenate(point2)))),
            mean_log_likelihood=mean(lf),
            mean_log_likelihood_ci95=pooled_mean_ci([v.sum() for v in log_fs],
                                                    [v.size for v in log_fs]).half_width,
            median_log_likelihood=float(np.median(lf)) if lf.size else float("nan"),
            hpd50_coverage=mean((level < HPD_LEVELS[0]).astype(float)),
            hpd90_coverage=mean((level < HPD_LEVELS[1]).astype(float))))
    return reports


def format_table(reports: Sequence[EstimatorReport]) -> str:
    """A Markdown table of reports."""
    lo, hi = reports[0].nees_bound if reports else chi2_interval(DOF)

    def f(v: float, spec: str = ".3f") -> str:
        return format(v, spec) if np.isfinite(v) else "n/a"

    def pct(v: float) -> str:
        return f"{100 * v:.1f} %" if np.isfinite(v) else "n/a"

    def ci(v: float, half: float) -> str:
        return f(v, ".2f") + (f" ± {half:.2f}" if np.isfinite(v) and np.isfinite(half) else "")

    lines = [f"| world | estimator | samples | RMSE m | RMSE seen m | RMSE point m | mean "
             f"log-lik (95 % CI) | median log-lik | in 50 % HPD | in 90 % HPD | mean NEES | "
             f"NEES in [{lo:.3f}, {hi:.2f}] | step-mean NEES in bound | mean NIS | NIS in "
             "bound |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in reports:
        lines.append(f"| {r.world} | {r.estimator} | {r.samples} | {f(r.rmse_m)} | "
                     f"{f(r.rmse_seen_m)} | {f(r.point_rmse_m)} | "
                     f"{ci(r.mean_log_likelihood, r.mean_log_likelihood_ci95)} | "
                     f"{f(r.median_log_likelihood, '.2f')} | {pct(r.hpd50_coverage)} | "
                     f"{pct(r.hpd90_coverage)} | {f(r.nees_mean, '.2f')} | "
                     f"{pct(r.nees_in_bound)} | {pct(r.step_nees_in_bound)} | "
                     f"{f(r.nis_mean, '.2f')} | {pct(r.nis_in_bound)} |")
    return "\n".join(lines)


__all__ = [
    "CONFIDENCE",
    "DOF",
    "HPD_LEVELS",
    "EpisodeTrace",
    "EstimatorReport",
    "Replay",
    "chi2_interval",
    "estimate_report",
    "evaluate",
    "format_table",
    "nees",
    "record_episodes",
    "replay",
]


def estimate_report(world: World, estimators: Sequence[str], episodes: int,
                    seed: int | None = None, as_json: bool = False) -> str:
    """What ``robopursuit estimate`` prints: the table (or JSON lines) for the estimators.

    Shows a progress bar on stderr when it is a terminal.
    """
    from tqdm import tqdm

    with tqdm(total=episodes, desc="baseline episodes", unit="ep", disable=None,
              leave=False) as bar:
        traces = record_episodes(world, episodes, seed, lambda _steps: bar.update())
    reports = []
    for name in tqdm(estimators, desc="estimators", disable=None, leave=False):
        reports.extend(evaluate(world, [name], traces))
    if as_json:
        import json

        return "\n".join(json.dumps(strict_json({"type": "estimator", **r.as_dict()}),
                                    allow_nan=False) for r in reports)
    steps = sum(t.steps for t in traces)
    return (f"{world.name}: {episodes} baseline episodes ({steps} steps), driven by "
            f"{EstimationParams.from_world(world).method!r} beliefs; samples = (step, observer, "
            f"target) after the target's first sighting\n" + format_table(reports))
