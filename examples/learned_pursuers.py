"""Pursuers that learned in a training run, against the evader of `hand_written.py`.

    robopursuit train small --episodes 100 --out runs/small-pursuers
    ROBOPURSUIT_RUN=runs/small-pursuers robopursuit run examples/learned_pursuers.py

The run directory comes from the environment variable ROBOPURSUIT_RUN (default
``runs/small-pursuers``). Its pursuers play greedily with the θ they learned (ε = 0, no
learning: what `robopursuit evaluate` plays), in the world they learned in, against a
user's evader imported from the script beside this one (a scenario's folder is on
``sys.path``).
"""

import os

from hand_written import Scaredy

from robopursuit.contract import ControllerContext
from robopursuit.experiments import load_run
from robopursuit.learning import LearningController

RUN = os.environ.get("ROBOPURSUIT_RUN", "runs/small-pursuers")
if not os.path.isdir(RUN):
    raise FileNotFoundError(f"no training run at {RUN!r}: make one with `robopursuit train "
                            f"small --out {RUN}`, or set ROBOPURSUIT_RUN to one")
run = load_run(RUN)
if "pursuer" not in run.teams:
    raise ValueError(f"{RUN}: its pursuers did not learn (train with --learners pursuers)")
team = run.teams["pursuer"]


def learned(ctx: ControllerContext) -> LearningController:
    """A frozen learner for each pursuer (a factory: it takes the robot's context)."""
    return LearningController(ctx, team.learner_of(ctx.index), learning=False)


world = run.world  # the world the pursuers learned in, as the run saved it
controllers = {"pursuer": learned, "evader": Scaredy}
