"""Stage 3 — estimation: own motion + measurements → a `Beliefs` batch (paper eq. 24).

Every robot tracks every other robot. An `Estimator` holds the tracks of all
(observer, target) pairs of a simulation and advances them together:
``predict(own, dt_s)`` then ``update(own, measurements)``; a missing measurement skips
that pair's update (the grid filter uses it as negative information). ``beliefs()``
returns the filtered beliefs as arrays.

Estimators by name (`make_estimator`, chosen by ``[estimation] method`` or ``--estimator``):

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
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from robopursuit.estimation.base import (
    Estimator,
    RawEstimator,
    ReportsInnovations,
    initial_beliefs,
    truth_beliefs,
)
from robopursuit.estimation.belief import Belief, Beliefs
from robopursuit.estimation.grid import GridEstimator
from robopursuit.estimation.particle import ParticleEstimator
from robopursuit.estimation.polar import PolarEstimator
from robopursuit.estimation.ukf import UKFEstimator
from robopursuit.world import World

EstimatorFactory = Callable[[World, np.random.Generator], Estimator]
ESTIMATOR_FACTORIES: dict[str, EstimatorFactory] = {
    "raw": lambda world, rng: RawEstimator(world),
    "polar": lambda world, rng: PolarEstimator(world),
    "ukf": lambda world, rng: UKFEstimator(
        world, backend=world.params["estimation"]["ukf_backend"]),
    "grid": lambda world, rng: GridEstimator(world),
    "particle": lambda world, rng: ParticleEstimator(world, rng),
}


def make_estimator(name: str, world: World, rng: np.random.Generator) -> Estimator:
    """Build a registered estimator by name (``truth`` is handled by the simulation).

    Raises:
        KeyError: for an unknown name, listing the known ones.
    """
    if name not in ESTIMATOR_FACTORIES:
        raise KeyError(f"unknown estimator {name!r}; known: "
                       f"{', '.join(sorted([*ESTIMATOR_FACTORIES, 'truth']))}")
    return ESTIMATOR_FACTORIES[name](world, rng)


__all__ = [
    "ESTIMATOR_FACTORIES",
    "Belief",
    "Beliefs",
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
