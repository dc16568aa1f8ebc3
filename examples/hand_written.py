"""A hand-written evader: the nearest pellet, unless a pursuer is believed near.

    robopursuit run examples/hand_written.py --episodes 5

A scenario script sets `world` and `controllers` (see docs/python.md, Scenario scripts). The
controller is a class: it is built once per robot with the robot's `ControllerContext`
(the world, its navigation grid of free cells and path distances, the robot's index) and
asked for a command every control step (0.1 s). A command is a `Move` (the paper's five:
STAY, NORTH, SOUTH, EAST, WEST, along the maze's lanes) or a velocity (vx, vy) in m/s.
It sees what its robot knows: its own odometry, its beliefs of the others, the pellets
left on the board.
"""

import numpy as np

from robopursuit.contract import ControllerContext, Observation
from robopursuit.navigation import Move

#: A pursuer believed within this path distance (metres) is a danger.
DANGER_M = 4.0


class Scaredy:
    """Eat the nearest pellet; flee the nearest believed pursuer when it is close."""

    def __init__(self, ctx: ControllerContext) -> None:
        self.nav = ctx.navigation
        self.pursuers = ctx.world.pursuer_indices
        self.pellet_cells = self.nav.cell_of(ctx.world.arena.pellets_m)

    def decide(self, obs: Observation) -> int:
        here = self.nav.cell_at(*obs.position_m)
        moves = [m for m in Move if m != Move.STAY and self.nav.neighbours_of(here)[m] >= 0]
        nexts = [self.nav.neighbours_of(here)[m] for m in moves]
        # Path distances from each next cell to every believed pursuer (scared ones are
        # harmless, as in Pac-Man).
        threats = [self.nav.cell_at(*obs.believed_position(p)) for p in self.pursuers
                   if obs.scared_s[p] <= 0]
        if threats and self.nav.distance_m[here, threats].min() < DANGER_M:
            safety = [self.nav.distance_m[c, threats].min() for c in nexts]
            return int(moves[int(np.argmax(safety))])
        pellets = self.pellet_cells[obs.pellets_left]
        if len(pellets) == 0:
            return int(Move.STAY)
        return int(moves[int(np.argmin([self.nav.distance_m[c, pellets].min()
                                        for c in nexts]))])


world = "small"
controllers = {"evader": Scaredy}  # the pursuers keep the world's (directional)
