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
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from robopursuit import registry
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


# The built-in entries' targets (registered in `registry.estimators`).
def raw_estimator(world: World, rng: np.random.Generator) -> Estimator:
    """``raw``: believe the last measurement."""
    return RawEstimator(world)


def polar_estimator(world: World, rng: np.random.Generator) -> Estimator:
    """``polar``: the paper's Gaussians over distance and direction."""
    return PolarEstimator(world)


def ukf_estimator(world: World, rng: np.random.Generator) -> Estimator:
    """``ukf``: the unscented Kalman filter, in the world's ``ukf_backend``."""
    return UKFEstimator(world, backend=world.params["estimation"]["ukf_backend"])


def grid_estimator(world: World, rng: np.random.Generator) -> Estimator:
    """``grid``: the histogram filter."""
    return GridEstimator(world)


def particle_estimator(world: World, rng: np.random.Generator) -> Estimator:
    """``particle``: the particle filter (draws from `rng`)."""
    return ParticleEstimator(world, rng)


#: Estimators by name: a read-only view of `registry.estimators` (without ``truth``,
#: which the simulation handles); a ``module:attr`` spec is in it too.
ESTIMATOR_FACTORIES = registry.estimators.factories()


def make_estimator(name: str, world: World, rng: np.random.Generator) -> Estimator:
    """Build a registered estimator by name, or a ``module:attr`` spec naming a factory
    ``(world, rng) -> Estimator`` (``truth`` is handled by the simulation).

    Raises:
        registry.SpecError: (a `KeyError`) for an unknown name, listing the known ones, or
            a spec that cannot be used, naming it.
    """
    if name == "truth":
        raise registry.SpecError("the truth estimator is the simulation's own: it has no "
                                 "factory")
    return registry.estimators.factory(name)(world, rng)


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
