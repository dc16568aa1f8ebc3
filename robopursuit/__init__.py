"""robopursuit: pursuit–evasion robots that estimate, and learn to choose behaviors.

Disk robots in a walled 2D arena (pymunk) measure range and bearing to each other through
noisy sensors, track each other with Bayesian estimators, and choose behaviors with
linear Q-learning. See README.md for the commands and DESIGN.md for the stages.
"""

# First: a Ctrl-C while the command line is still importing exits 130 without a traceback.
import robopursuit._startup

# Before anything compiles: say so on stderr when numba compiles the kernels (first run).
import robopursuit.compiling

# `robopursuit.envs` registers the gymnasium ids robopursuit/...-v0 on import (gymnasium
# 1.x loads no plugin entry points).
import robopursuit.envs  # noqa: F401
from robopursuit.simulation import CommandError, EpisodeResult, Simulation, StepRecord
from robopursuit.world import World, WorldError, load_world

__version__ = "0.1.0"

__all__ = ["CommandError", "EpisodeResult", "Simulation", "StepRecord", "World", "WorldError",
           "__version__", "load_world"]
