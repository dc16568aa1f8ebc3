"""The estimator registry and the built-in estimators' keys.

An estimator is chosen by ``[estimation] method`` (or ``--estimator``). An entry's target
is a factory ``(world, rng) -> Estimator`` (`robopursuit.estimation.base.Estimator`: one
object advancing the tracks of every (observer, target) pair); its keys live in the
``[estimation]`` table, prefixed with its name by convention. The built-ins are described
in `robopursuit.estimation`.
"""

from __future__ import annotations

import math

from robopursuit.registry.base import Param, Registry

estimators = Registry(
    "estimator", table="estimation", key="method",
    selector=Param("ukf", "state estimator used by every robot", "choice"),
    params_table="estimation", adapter="robopursuit.usercode:estimator_factory",
    class_needs=("reset(own)", "predict(own, dt_s)", "update(own, measurements)",
                 "beliefs()"))

_E = "robopursuit.estimation.factories:"

estimators.builtin("truth", None, doc="the true state (the omniscient bound; the "
                   "simulation's own)")
estimators.builtin("raw", _E + "raw_estimator", doc="the last measurement as a position")
estimators.builtin("polar", _E + "polar_estimator",
                   doc="the paper's Gaussians over distance and direction")
estimators.builtin("ukf", _E + "ukf_estimator", doc="unscented Kalman filter on (x, y, vx, vy)",
                   params={
    "ukf_accel_sigma_mps2": Param(5.43, "ukf: white-acceleration σ per axis of the "
                                  "constant-velocity model (fit: `robopursuit calibrate`)",
                                  "float", 0.0, 1e4, True),
    "ukf_velocity_tau_s": Param(0.868, "ukf: time constant of the velocity's decay, "
                                "φ = exp(−dt/τ) per step (inf: constant velocity; fit: "
                                "`robopursuit calibrate`)", "float", 0.0, math.inf, True),
    "ukf_gate_nis": Param(18.42, "ukf: restart a track from its measurement when the "
                          "innovation's NIS exceeds this (18.42 = χ²₂ at 1 − 10⁻⁴; "
                          "inf: never)", "float", 0.0, math.inf, True),
    "ukf_alpha": Param(1.0, "ukf: sigma-point spread α (1 with κ = 0: no negative weight)",
                       "float", 0.0, 10.0, True),
    "ukf_beta": Param(2.0, "ukf: prior-knowledge β (2 is optimal for Gaussians)", "float",
                      0.0, 100.0),
    "ukf_kappa": Param(0.0, "ukf: secondary scaling κ", "float", -3.0, 100.0),
    "ukf_backend": Param("auto", "ukf: batched implementation (auto, numba: "
                         "compiled; numpy: the same algebra in numpy; filterpy: the slow "
                         "per-track reference)",
                         "choice", choices=("auto", "numpy", "numba", "filterpy")),
})
# polar's key after ukf's: the order the world-file reference has always listed them in.
estimators.declare({
    "polar_sigma_mps": Param(1.17, "polar: process σ of the target's displacement per "
                             "axis per second (fit: `robopursuit calibrate`)",
                             "float", 0.0, 1e4, True),
}, owner="polar")
estimators.builtin("grid", _E + "grid_estimator",
                   doc="histogram filter over the free cells, negative information", params={
    "grid_sigma_mps": Param(1.17, "grid: diffusion σ of the target per axis per second "
                            "(fit: `robopursuit calibrate`)", "float", 0.0, 1e4, True),
    "grid_uniform_mix": Param(1e-6, "grid: probability mixed in uniformly each step "
                              "(respawns; recovery of a lost target)", "float", 0.0, 0.5),
})
estimators.builtin("particle", _E + "particle_estimator",
                   doc="particle filter on the maze's lanes", params={
    "particle_count": Param(128, "particle: particles per (observer, target) pair", "int",
                            8, 65536),
    "particle_count_seen": Param(32, "particle: particles per pair while its target is "
                                 "measured (a measurement keeps the cloud tight; on losing "
                                 "sight the pair resamples back to particle_count; at most "
                                 "particle_count)", "int", 1, 65536),
    "particle_prior": Param("starts", "particle: belief before the first sighting — "
                            "'starts': on the start positions of the target's role; "
                            "'free': spread over every free cell", "choice",
                            choices=("starts", "free")),
    "particle_speed_tau_s": Param(0.213, "particle: time constant with which a "
                                  "particle's speed returns to the target's top speed "
                                  "(fit: `robopursuit calibrate`)", "float", 0.0, 1e4),
    "particle_speed_sigma_mps2": Param(5.29, "particle: σ of the speed's noise per "
                                       "second (fit: `robopursuit calibrate`)", "float",
                                       0.0, 1e4),
    "particle_turn_weight": Param(0.744, "particle: choice weight of turning on entering "
                                  "a cell, relative to going straight on (fit: "
                                  "`robopursuit calibrate`)", "float", 0.0, 1e6),
    "particle_reverse_weight": Param(0.764, "particle: choice weight of turning back on "
                                     "entering a cell, relative to going straight on "
                                     "(fit: `robopursuit calibrate`)", "float", 0.0, 1e6),
    "particle_jump_prob": Param(0.002, "particle: chance per step that a particle "
                                "moves to a uniformly drawn free cell (a target the "
                                "model cannot follow: respawns, pushes; keeps mass "
                                "where nobody has looked)", "float", 0.0, 0.5),
    "particle_board": Param(True, "particle: read the board everyone sees — a pellet the "
                            "evader ate places it within its reach of the pellet, a pellet "
                            "still there says it is not within reach of it, and a pursuer "
                            "the evader ate is at its own start", "bool"),
    "particle_gate_nis": Param(18.42, "particle: restart from the measurement when no "
                               "particle is within this NIS of it (18.42 = χ²₂ at "
                               "1 − 10⁻⁴; inf: never)", "float", 0.0, math.inf, True),
})
