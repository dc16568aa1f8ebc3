"""Stage 3 — estimation: own motion + measurements → a `Beliefs` batch (paper eq. 24).

Every robot tracks every other robot. An `Estimator` holds the tracks of all
(observer, target) pairs of a simulation and advances them together:
``predict(own, dt_s)`` then ``update(own, measurements)``; a missing measurement skips
that pair's update (the grid filter uses it as negative information). ``beliefs()``
returns the filtered beliefs as arrays.

Estimators by name (`make_estimator`, chosen by ``[estimation] method`` or ``--estimator``;
registered in `registry.estimators`, with their keys):

* ``raw``: believe the last measurement (the no-filter ablation), `base`;
* ``polar``: the paper's Gaussian program over distance and direction, `polar`;
* ``ukf`` (default): unscented Kalman filter, constant velocity, `ukf`;
* ``grid``: histogram filter over the free cells with negative information, `grid`;
* ``particle``: particle filter on the maze's lanes (persistent moves, negative
  information, a prior before the first sighting), `particle`;
* ``truth``: the true state (the omniscient bound), handled by the simulation.

Estimator quality (RMSE, NEES, NIS against the truth: `robopursuit.estimator_quality`) and
calibration (maximum-likelihood process noise: `robopursuit.calibration`) run whole
simulations, so they live above the simulation, not in this stage.

The names below load their modules when first used (`robopursuit.lazy`), so that the
belief types (``robopursuit.estimation.belief``, which the controller contract imports)
come without numba, scipy or the estimators.
"""

from __future__ import annotations

from robopursuit.lazy import lazy_names

#: The public names, by the submodule each comes from.
_PUBLIC = {
    "ESTIMATOR_FACTORIES": ".factories",
    "Belief": ".belief",
    "Beliefs": ".belief",
    "Estimator": ".base",
    "EstimationParams": ".params",
    "GridEstimator": ".grid",
    "ParticleEstimator": ".particle",
    "PolarEstimator": ".polar",
    "RawEstimator": ".base",
    "ReportsInnovations": ".base",
    "UKFEstimator": ".ukf",
    "initial_beliefs": ".base",
    "make_estimator": ".factories",
    "truth_beliefs": ".base",
    "EstimatorFactory": ".factories",
    "raw_estimator": ".factories",
    "polar_estimator": ".factories",
    "ukf_estimator": ".factories",
    "grid_estimator": ".factories",
    "particle_estimator": ".factories",
    "BeliefRow": ".belief",
}

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC, submodules=True)

__all__ = [
    "ESTIMATOR_FACTORIES",
    "Belief",
    "Beliefs",
    "EstimationParams",
    "Estimator",
    "GridEstimator",
    "ParticleEstimator",
    "PolarEstimator",
    "RawEstimator",
    "ReportsInnovations",
    "UKFEstimator",
    "initial_beliefs",
    "make_estimator",
    "truth_beliefs",
]
