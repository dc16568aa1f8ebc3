"""The ``particle`` estimator: a particle filter on the maze's lanes, for every pair at once.

Each (observer, target) pair holds up to P weighted particles (``particle_count``); a
particle is a target as the grid movers are (`controllers.GridMover`): a position, the move
it is making, the cell in which it chose that move, and its speed. A pair whose target is
measured keeps only ``particle_count_seen`` of them (in a maze the lanes and a measurement
hold the cloud within a decimetre or so, where a few particles describe it as well as
many); on losing sight it resamples back to all P, whose copies re-decide their moves where they
are (*Particle counts*, below).

*Prior* (``particle_prior``): ``"starts"`` puts the particles on the start positions of
the target's role (every pursuer start for a pursuer, the evader's start for the evader),
``"free"`` spreads them over the centres of all free cells. Either way "never seen" is a
belief, and features and behaviors read it like any other.

*Motion* (`predict`): the targets of this game re-decide their move when they enter a new
cell and keep it until the next (or re-decide every step while standing). A particle does
the same: on entering a cell it picks a legal move with probability proportional to a
weight for its relation to the current move — 1 for going straight on, ``w_turn`` for a
turn, ``w_reverse`` for turning back (a choice model in Luce's sense, renormalized over the
legal moves, so a corridor is followed, a corner is turned and a junction branches; a dead
end, where every legal move has weight 0, is left by any). It then moves along that move by
the robots' own lane-keeping law (`navigation.NavigationGrid.move_velocity_xy`) at its own
speed v ≤ the target's top speed v_max, whose deficit follows an AR(1):
v_max − v' = φ (v_max − v) + σ·dt·ε, φ = exp(−dt/τ), clipped to [0, v_max] (robots drive
at top speed, slowed by turns, the motor's lag and each other). A step that would enter a
blocked cell keeps the blocked axis. The choice weights and τ, σ
(``particle_turn_weight``, ``particle_reverse_weight``, ``particle_speed_tau_s``,
``particle_speed_sigma_mps2``) are fitted by ``robopursuit calibrate``
(`calibration.cell_entry_choices`, `fit_choice_weights`, `fit_speed_model`). ε is the
centred sum of two uniforms scaled to unit variance (`draws_reference`): one 64-bit word
of the pair's stream per particle and step gives the choice, the jump (below) and ε.

*Update with a measurement*: the sensor model of `sensors` at each particle — range
N(z_d; d, σ_d(d)²) with σ_d(d) = range_sigma_m + range_sigma_per_m·d, wrapped bearing
N(z_θ − θ; 0, σ_θ²) — times P(seen | particle) = (1 − p_dropout)·vis·[d ≤ max_range],
floored at `SEEN_FLOOR` because `vis` is the cell-to-cell line of sight of the grid
filter (`grid.GridModel.visibility`, from the observer's cell centre), not the exact one.
When no particle lies within ``particle_gate_nis`` of the measurement (a respawned or
lost target) the pair restarts from the measurement: particles drawn from its
range/bearing Gaussian, each on its nearest free cell, with a random legal move.

*Update without one* (negative information): each particle's weight is multiplied by
P(not seen | particle) = 1 − (1 − p_dropout)·vis·[d ≤ max_range], as in the grid filter.
Normalizing alone cannot tell that the target is gone: a respawned pursuer missed where
it was eaten loses the dropout share of every particle alike. So each pair keeps the
probability its belief gave to the misses since its last sighting (the products of the
weight left before normalizing); when it falls below `LOST_EVIDENCE` — or no weight is
left at all — the pair restarts from a uniform spread over all free cells (for a pursuer,
`RESPAWN_SHARE` of the particles at its own start instead, where the game respawns an
eaten pursuer) and weighs it by this step's miss again; if even that leaves no weight
every particle gets the same weight. Weights are never NaN. A small share of particles
also jumps each step (``particle_jump_prob``) to any free cell, so mass stays where nobody
has looked — for a pursuer, `RESPAWN_SHARE` of the jumps to its own start instead: after
it is eaten out of sight, the jumps there are what gains weight while the misses where it
was are counted (four random streams on `classic`: RMSE 1.77 → 1.75 m, log-likelihood
without the samples below −50 −0.28 → −0.23).

*The board* (``particle_board``, `sensors.Board`): every robot sees the game's board, as a
player sees the arcade screen, and it tells where robots are. The game eats each pellet
strictly within the evader's reach r (its radius) after every step, so a particle about
the evader within r of a pellet still on the board is weighed by `BOARD_FLOOR` (the
evader would have eaten it), and a pellet eaten this step places the evader within r of
it: a Gaussian with the variance r²/4 per axis of a uniform disc (`board_log_reference`).
Such a pair counts as located: its miss evidence starts afresh, it keeps the count of a
measured pair, and when no particle is within ``particle_gate_nis`` of the pellet it
restarts there (`FROM_PELLET`). A pursuer the evader ate is put back at its start: every
pair about it restarts there, at rest (`FROM_RESPAWN`). The jumps and lost restarts keep
their share at a pursuer's start all the same: directional pursuers return there while
their belief is stale (measured on `classic`, `estimate`, 10 episodes: RMSE 1.44 m with
the share, 1.51 m without).

*Resampling*: systematic, with one uniform per pair, when the effective sample size
1/Σw² falls below `RESAMPLE_ESS` of the pair's active count n.

*Particle counts*: the particles of pair t are the first n_t = `active`[t] of its row (the
rest have weight 0, and a belief repeats the active ones in those slots with weight 0, so
every belief keeps P particles). An update weighs the n_t it has, then resamples — whenever
the count differs from n_t, else by the ESS rule — to P when the target was not measured,
and when it was to ``particle_count_seen`` · max(1, σ²/`TIGHT_SPREAD_M`²), at most P, σ²
the per-axis variance of the weighed cloud (`seen_count_reference`: a wide cloud, far off
or in the open, keeps more). Growing, each copy of a particle after its first forgets the
cell of its last choice, so that it re-decides its move where it is at the next prediction:
32 copies of 4 particles would otherwise move as 32 until the next cell (measured over four
random streams on `classic`: log-likelihood without the samples below −50 −0.39 → −0.28,
90 % coverage 90.7 → 91.8 %). A restart draws ``particle_count_seen`` particles from a
measurement, P from the free cells or the starts. Prediction and weighing cost per active
particle, so the pairs in sight (about half the pair-steps on `classic`) cost a quarter.

Randomness comes only from the estimator's generator: each `reset` draws one word per
pair from it to seed that pair's SplitMix64 stream (`stream_words_reference`), from which
the pair then draws, in order, one word per active particle to predict, three per particle
drawn when it restarts and one when it resamples. Per-pair streams keep a pair's draws
independent of the other pairs' restarts and resamplings, and cost the kernels no call out
to NumPy.

*The rooms.* `model` holds the model (its constants, `LaneModel`, the per-arena tables
`ParticleMap` and `PelletBoard`); `kernels` the compiled stages and the structures they take
(`kernels.Particles`, `kernels.FilterConstants`, …); `reference` the plain per-pair
versions (`predict_pair_reference`, `weigh_pair_reference`, `resample_pair_reference`,
`restart_pair_reference`, …) that tests hold the compiled stages to with the same draws;
`estimator` the `ParticleEstimator`, which runs a step as two compiled calls over all
pairs (predict; then respawns, weigh, restart, resample and the beliefs' summaries,
`point_m` included). Every public name of the four is importable from here.
"""

from robopursuit.estimation.particle.estimator import ParticleEstimator
from robopursuit.estimation.particle.kernels import (
    FROM_FREE_CELLS,
    FROM_MEASUREMENT,
    FROM_PELLET,
    FROM_RESPAWN,
    FROM_STARTS,
    TINY_TOTAL,
)
from robopursuit.estimation.particle.model import (
    BOARD_FLOOR,
    LOST_EVIDENCE,
    RESAMPLE_ESS,
    RESPAWN_SHARE,
    REVERSE,
    SEEN_FLOOR,
    TIGHT_SPREAD_M,
    LaneModel,
    ParticleMap,
    PelletBoard,
    lane_model,
    particle_map,
)
from robopursuit.estimation.particle.reference import (
    board_log_reference,
    draws_reference,
    predict_pair_reference,
    resample_pair_reference,
    restart_pair_reference,
    seen_count_reference,
    stream_words_reference,
    weigh_pair_reference,
)

__all__ = [
    "BOARD_FLOOR",
    "FROM_FREE_CELLS",
    "FROM_MEASUREMENT",
    "FROM_PELLET",
    "FROM_RESPAWN",
    "FROM_STARTS",
    "LOST_EVIDENCE",
    "RESAMPLE_ESS",
    "RESPAWN_SHARE",
    "REVERSE",
    "SEEN_FLOOR",
    "TIGHT_SPREAD_M",
    "TINY_TOTAL",
    "LaneModel",
    "ParticleEstimator",
    "ParticleMap",
    "PelletBoard",
    "board_log_reference",
    "draws_reference",
    "lane_model",
    "particle_map",
    "predict_pair_reference",
    "resample_pair_reference",
    "restart_pair_reference",
    "seen_count_reference",
    "stream_words_reference",
    "weigh_pair_reference",
]
