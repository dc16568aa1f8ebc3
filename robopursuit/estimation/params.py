"""The ``[estimation]`` table as a typed value (stage 3's settings).

`EstimationParams.from_world` is the one place that reads ``world.params["estimation"]``;
every built-in estimator takes its settings from the object it returns, built once when the
estimator is constructed. A user's estimator that registers keys of its own keeps reading
them from ``world.params["estimation"]`` (they are not fields here).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from robopursuit.world import World


@dataclass(frozen=True)
class EstimationParams:
    """The built-in keys of ``[estimation]`` (their documentation: ``robopursuit schema``).

    Attributes:
        method: the estimator's name (``truth``, ``raw``, ``polar``, ``ukf``, ``grid``,
            ``particle``).
        ukf_accel_sigma_mps2: σ_a of the UKF's white acceleration per axis (m/s²).
        ukf_velocity_tau_s: the UKF's velocity time constant τ (s; ∞: constant velocity).
        ukf_gate_nis: NIS above which a UKF track restarts from the measurement.
        ukf_alpha, ukf_beta, ukf_kappa: Van der Merwe's sigma-point parameters.
        ukf_backend: ``auto``, ``numba``, ``numpy`` or ``filterpy``.
        polar_sigma_mps: polar: process σ of the displacement per axis per second (m/s).
        grid_sigma_mps: grid: diffusion σ per axis per second (m/s).
        grid_uniform_mix: grid: probability mixed in uniformly each step.
        particle_count: particles per (observer, target) pair.
        particle_count_seen: particles per pair while its target is measured.
        particle_prior: belief before the first sighting (``starts`` or ``free``).
        particle_speed_tau_s: time constant of a particle's return to top speed (s).
        particle_speed_sigma_mps2: σ of the speed's noise per second (m/s²).
        particle_turn_weight, particle_reverse_weight: choice weights of turning and of
            turning back on entering a cell, relative to going straight on.
        particle_jump_prob: chance per step that a particle moves to a uniformly drawn
            free cell.
        particle_board: whether the particles read the board everyone sees.
        particle_gate_nis: NIS beyond every particle at which a pair restarts from the
            measurement.
    """

    method: str
    ukf_accel_sigma_mps2: float
    ukf_velocity_tau_s: float
    ukf_gate_nis: float
    ukf_alpha: float
    ukf_beta: float
    ukf_kappa: float
    ukf_backend: str
    polar_sigma_mps: float
    grid_sigma_mps: float
    grid_uniform_mix: float
    particle_count: int
    particle_count_seen: int
    particle_prior: str
    particle_speed_tau_s: float
    particle_speed_sigma_mps2: float
    particle_turn_weight: float
    particle_reverse_weight: float
    particle_jump_prob: float
    particle_board: bool
    particle_gate_nis: float

    @classmethod
    def from_world(cls, world: World) -> EstimationParams:
        """The world's validated ``[estimation]`` table (defaults filled in)."""
        table = world.params["estimation"]
        return cls(**{f.name: table[f.name] for f in fields(cls)})


__all__ = ["EstimationParams"]
