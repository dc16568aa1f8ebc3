"""The built-in estimators' factories (the targets of `registry.estimators`' entries) and
`make_estimator`, the one way to build an estimator by name or ``module:attr`` spec.
`robopursuit.estimation` hands these names on."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from robopursuit import registry
from robopursuit.estimation.base import (
    Estimator,
    RawEstimator,
)
from robopursuit.estimation.grid import GridEstimator
from robopursuit.estimation.params import EstimationParams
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
    return UKFEstimator(world, backend=EstimationParams.from_world(world).ukf_backend)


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


__all__ = ["ESTIMATOR_FACTORIES", "EstimatorFactory", "grid_estimator", "make_estimator",
           "particle_estimator", "polar_estimator", "raw_estimator", "ukf_estimator"]
