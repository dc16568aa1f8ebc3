"""Many worlds in one step: B copies of one world stepped together, arrays with a world axis.

`BatchSimulation` runs B worlds of one world file (the same arena, robots and rules; each
its own episode and seed) through the stages of `Simulation` — physics, the game, sensing,
estimation, the ages and the baselines' decisions — one call per stage for all worlds, so
that what a world costs is the arithmetic, not Python's per-call overhead. Every array has
the worlds on axis 0: positions (B, N, 2), measurements (B, N, N), beliefs (B, N, N, 2),
rewards (B, N). `robopursuit.envs.vector` puts gymnasium's `VectorEnv` on it.

Why the name: "batch" is what this code base already calls all pairs in one array
operation (STYLE rule 4 "Batch the hot path", `BatchedUKF`, a `Beliefs` batch), and it is
the word of the batched simulators users compare with (VMAS's ``batch_dim``); "vector" is
kept for gymnasium's adapters over it, as gymnasium names its own.

The stages, and how a world of a batch relates to a `Simulation` of the same seed:

* physics: the worlds tiled apart in a few pymunk spaces (`physics_batch`); one world per
  space gives `Physics`'s floats bit for bit, a world at a tile offset rounds its
  coordinates differently (≤ 1e-9 m over the first 100 steps, tested);
* sensing: `sensors`' kernel per world slice, one compiled call (B, N, N);
* estimation: ``truth`` and ``raw`` as array operations over (B, N, N), ``ukf`` with the
  B·N² tracks in one bank (`estimation.ukf`'s fused kernels per world slice); any other
  estimator (``particle``, ``polar``, ``grid``, a ``module:attr`` spec) runs one estimator
  object per world, the same code as a single world;
* the game, the ages, the baselines (``random``, ``directional``, ``omniscient``,
  ``greedy``): array kernels in `batch.kernels`, in the single world's order of operations.

Randomness: world b's episode with seed s draws from ``SeedSequence(s)``'s streams exactly
as `Simulation(world, seed=s)` does; the same world file, seeds and B give the same steps
bit for bit, and at B = 1 the batch is `Simulation` bit for bit.
"""

from robopursuit.batch.core import (
    BATCH_BUDGET_ENV,
    BATCH_CONTROLLERS,
    BATCH_ESTIMATORS,
    BatchRecord,
    BatchSimulation,
    batch_budget_bytes,
    batch_bytes,
)
from robopursuit.batch.kernels import OUTCOMES

__all__ = ["BATCH_BUDGET_ENV", "BATCH_CONTROLLERS", "BATCH_ESTIMATORS", "OUTCOMES",
           "BatchRecord", "BatchSimulation", "batch_budget_bytes", "batch_bytes"]
