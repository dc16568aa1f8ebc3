"""robopursuit: pursuit–evasion robots that estimate, and learn to choose behaviors.

Disk robots in a walled 2D arena (pymunk) measure range and bearing to each other through
noisy sensors, track each other with Bayesian estimators, and choose behaviors with
linear Q-learning. See README.md and docs/ for the commands and docs/design.md for the stages.

Importing the package is light (no numba, pymunk, scipy, gymnasium or rerun): the public
names below load their module on first use (PEP 562), as do the submodules (``import
robopursuit.envs`` registers the gymnasium ids).
"""

from __future__ import annotations

import sys

# First: a Ctrl-C while the command line is still importing exits 130 without a traceback.
import robopursuit._startup
from robopursuit.lazy import lazy_names
from robopursuit.version import __version__

#: The public names, by the module each comes from (imported when first used).
_PUBLIC = {
    "CommandError": "robopursuit.contract",
    "Controller": "robopursuit.contract",
    "ControllerContext": "robopursuit.contract",
    "Decision": "robopursuit.contract",
    "EpisodeResult": "robopursuit.simulation",
    "Observation": "robopursuit.contract",
    "Simulation": "robopursuit.simulation",
    "StepRecord": "robopursuit.simulation",
    "World": "robopursuit.world",
    "WorldError": "robopursuit.world",
    "load_world": "robopursuit.world",
}


__getattr__, __dir__ = lazy_names(__name__, _PUBLIC, submodules=True)


# gymnasium ids: `robopursuit.envs` registers them (``import robopursuit.envs``, or
# ``gym.make("robopursuit.envs:robopursuit/Pursuer-v0")`` with no import). Registering them
# here would cost every import gymnasium's (~0.2 s); when gymnasium is loaded already, as in
# ``gym.make("robopursuit:robopursuit/...")``, the older spelling, they cost nothing.
if "gymnasium" in sys.modules:
    import robopursuit.envs  # noqa: F401

__all__ = ["CommandError", "Controller", "ControllerContext", "Decision", "EpisodeResult",
           "Observation", "Simulation", "StepRecord", "World", "WorldError", "__version__",
           "load_world"]
