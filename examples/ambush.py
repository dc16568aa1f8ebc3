"""Pursuers that lie in wait where the evader's belief mass flows.

    robopursuit run examples/ambush.py --episodes 3 --record ambush.rrd

Every second each pursuer asks its beliefs how likely the evader is near each junction of
the maze (`BeliefRow.prob_in_cells`: the probability mass in the cells within
`CATCHMENT_M` of path of the junction) and goes to wait at the most likely one that no
teammate has taken: the best junction to the first pursuer, the next best to the second,
... When it believes the evader is close (`BeliefRow.prob_within`), it leaves its post and
chases the point its belief steers by (`obs.believed_position`: `BeliefRow.point_m`). With
the `particle` or `grid` estimator (``--estimator particle``) the mass flows along the
corridors while the evader is out of sight.
"""

import numpy as np

from robopursuit.contract import ControllerContext, Observation
from robopursuit.navigation import Move

#: Path radius (m) of the cells a junction watches.
CATCHMENT_M = 3.0
#: Chase once P(evader within this many metres) reaches `CHASE_PROB`.
CHASE_RADIUS_M = 3.0
CHASE_PROB = 0.5
#: Seconds between choices of a post.
REPLAN_S = 1.0


class Ambusher:
    """Wait at the junction where the evader most likely is; chase when it is close."""

    def __init__(self, ctx: ControllerContext) -> None:
        self.nav = nav = ctx.navigation
        self.evader = ctx.world.evader_index
        self.rank = ctx.world.pursuer_indices.index(ctx.index)  # 0: first pick
        degree = (nav.neighbours[:, 1:] >= 0).sum(axis=1)
        self.junctions = np.flatnonzero(degree >= 3)
        # One (ny, nx) mask per junction: the free cells within CATCHMENT_M of it.
        self.masks = np.zeros((len(self.junctions), *nav.shape), dtype=bool)
        for k, j in enumerate(self.junctions):
            near = nav.free_cells[nav.distance_m[j] <= CATCHMENT_M]
            self.masks[k, near[:, 0], near[:, 1]] = True
        self.post = int(self.junctions[0]) if len(self.junctions) else 0
        self.planned_s = -np.inf

    def reset(self, rng: np.random.Generator) -> None:
        self.planned_s = -np.inf  # choose a post at the first step of an episode

    def decide(self, obs: Observation) -> int:
        beliefs, me = obs.beliefs, obs.index
        here = self.nav.cell_at(*obs.position_m)
        close = beliefs.prob_within(obs.position_m, CHASE_RADIUS_M)[self.evader]
        if close >= CHASE_PROB or obs.scared_s[me] > 0 or not len(self.junctions):
            goal = self.nav.cell_at(*obs.believed_position(self.evader))
            if obs.scared_s[me] > 0:  # scared: keep away instead
                return self.step(here, goal, away=True)
            return self.step(here, goal)
        if obs.time_s - self.planned_s >= REPLAN_S:
            mass = np.array([beliefs.prob_in_cells(m)[self.evader] for m in self.masks])
            ranked = self.junctions[np.argsort(-mass, kind="stable")]
            self.post = int(ranked[min(self.rank, len(ranked) - 1)])
            self.planned_s = obs.time_s
        return self.step(here, self.post)

    def step(self, here: int, goal: int, away: bool = False) -> int:
        """The move whose next cell is nearest to `goal` by path (farthest if `away`)."""
        if here == goal and not away:
            return int(Move.STAY)
        options = [(self.nav.distance_m[c, goal], m) for m, c in
                   enumerate(self.nav.neighbours_of(here)) if c >= 0 and m != Move.STAY]
        best = max(options) if away else min(options)
        return int(best[1])


world = "classic"
controllers = {"pursuer": Ambusher}  # every pursuer; the evader keeps the world's (greedy)
