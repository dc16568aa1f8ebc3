"""PettingZoo's module-style entry of the motion-level game (`MotionParallelEnv`): moves or
velocities, beliefs as observations. The same entries and defaults as `pursuit_v0`:
``parallel_env(**kwargs)``, ``env(**kwargs)`` (AEC) with ``shared_spaces=True`` unless told
otherwise, and ``raw_env``, the class.
"""

from robopursuit.envs.parallel import MotionParallelEnv, module_entries

raw_env = MotionParallelEnv
parallel_env, env = module_entries(MotionParallelEnv)

__all__ = ["env", "parallel_env", "raw_env"]
