"""What a step returns beside the observation: the info side channel and the end flags.

The info is for evaluation (the true state, the score, belief errors): never an
observation.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from robopursuit.simulation import Simulation, StepRecord


def step_info(sim: Simulation, index: int | None) -> dict[str, object]:
    """The evaluation side channel: the true state and the score (never an observation).

    Keys: ``score`` (the game score so far, the evader's side), ``outcome``
    ("captured", "cleared", "timeout", or "" while the episode goes on), ``seed`` (the
    episode's simulation seed: ``Simulation.run_episode(seed)`` replays the world's own
    controllers on the same noise), ``step`` (control steps),
    ``time_s``, ``positions_m`` and ``velocities_mps`` (N, 2) true state,
    ``pellets_left`` (count), and for a robot `index`, ``belief_error_m`` (N,) the distance
    between its believed and the true position of every robot.
    """
    return agents_info(sim, [index])[0]


def agents_info(sim: Simulation, indices: Sequence[int | None]) -> list[dict[str, object]]:
    """`step_info` of each robot in `indices`, the shared entries computed once (every
    dict gets arrays of its own)."""
    rec = sim.record
    assert rec is not None
    game = rec.game
    shared: dict[str, object] = {
        "score": float(game.score) if game is not None else 0.0,
        "outcome": (game.outcome or "") if game is not None else "",
        "seed": int(sim.seed),
        "step": rec.step,
        "time_s": float(rec.time_s),
        "pellets_left": int(rec.pellets_left.sum()),
    }
    err = rec.beliefs.mean_m - rec.positions_m  # (N observers, N targets, 2)
    errors = np.hypot(err[..., 0], err[..., 1])
    infos = []
    for index in indices:
        info = {**shared, "positions_m": rec.positions_m.copy(),
                "velocities_mps": rec.velocities_mps.copy()}
        if index is not None:
            info["belief_error_m"] = errors[index]
        infos.append(info)
    return infos


def episode_flags(rec: StepRecord) -> tuple[bool, bool]:
    """(terminated, truncated) of a step record."""
    assert rec.game is not None
    return bool(rec.game.terminated), bool(rec.game.truncated)


__all__ = ["agents_info", "episode_flags", "step_info"]
