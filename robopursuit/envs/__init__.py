"""Adapters: gymnasium `Env`s and PettingZoo `ParallelEnv`s around the one `Simulation`.

gymnasium and pettingzoo are imported here and nowhere else in the package. Importing
this module (``import robopursuit.envs``; ``import robopursuit`` does not load gymnasium)
registers the gymnasium ids:

* ``robopursuit/Pursuer-v0``, ``robopursuit/Evader-v0``: choose one robot's behavior,
  observe its features (`BehaviorEnv`); ``robopursuit/LonePursuer-v0``: the same for the
  only pursuer (``n_pursuers=1``), against the evader;
* ``robopursuit/PursuerMotion-v0``, ``robopursuit/EvaderMotion-v0``: move one robot,
  observe its beliefs (`MotionEnv`); ``gym.make_vec`` of these builds `MotionVectorEnv`,
  B worlds on the batched core (`robopursuit.batch`).

gymnasium 1.x loads no plugin entry points; ``gym.make("robopursuit.envs:robopursuit/...")``
imports this module first (the older ``"robopursuit:robopursuit/..."`` works too). The
PettingZoo envs, `BehaviorParallelEnv` and `MotionParallelEnv` (every robot an agent),
import pettingzoo only when first used; so do
their PettingZoo-style modules ``robopursuit.envs.pursuit_v0`` and
``robopursuit.envs.pursuit_motion_v0`` (``env()``, ``parallel_env()``, ``raw_env``).
"""

from __future__ import annotations

import gymnasium as gym

from robopursuit.lazy import lazy_names

#: The registered gymnasium ids: entry point and the arguments each one fixes (the role
#: it drives; LonePursuer-v0: one pursuer only, so the driven one decides the game).
ENV_IDS: dict[str, tuple[str, dict[str, object]]] = {
    "robopursuit/Pursuer-v0": ("robopursuit.envs.behavior:BehaviorEnv", {"role": "pursuer"}),
    "robopursuit/Evader-v0": ("robopursuit.envs.behavior:BehaviorEnv", {"role": "evader"}),
    "robopursuit/LonePursuer-v0": ("robopursuit.envs.behavior:BehaviorEnv",
                                   {"role": "pursuer", "n_pursuers": 1}),
    "robopursuit/PursuerMotion-v0": ("robopursuit.envs.motion:MotionEnv", {"role": "pursuer"}),
    "robopursuit/EvaderMotion-v0": ("robopursuit.envs.motion:MotionEnv", {"role": "evader"}),
}


#: The ids whose `gym.make_vec` builds one batched vector env (`MotionVectorEnv` on
#: `robopursuit.batch`) rather than a vector of single envs; gymnasium uses it by default
#: and for ``vectorization_mode="vector_entry_point"`` (``"sync"`` and ``"async"`` still
#: vectorize single envs).
VECTOR_ENTRY_POINTS: dict[str, str] = {
    "robopursuit/PursuerMotion-v0": "robopursuit.envs.vector:MotionVectorEnv",
    "robopursuit/EvaderMotion-v0": "robopursuit.envs.vector:MotionVectorEnv",
}


def register_envs() -> None:
    """Register the gymnasium ids (idempotent: ids already registered are kept)."""
    for env_id, (entry_point, kwargs) in ENV_IDS.items():
        if env_id not in gym.registry:
            # No max_episode_steps: the game truncates at its own time limit.
            gym.register(id=env_id, entry_point=entry_point, kwargs=dict(kwargs),
                         vector_entry_point=VECTOR_ENTRY_POINTS.get(env_id))


register_envs()

_LAZY = {
    "MotionEnv": "robopursuit.envs.motion",
    "BehaviorEnv": "robopursuit.envs.behavior",
    "MotionParallelEnv": "robopursuit.envs.parallel",
    "BehaviorParallelEnv": "robopursuit.envs.parallel",
    "MotionVectorEnv": "robopursuit.envs.vector",
    "MotionParallelVectorEnv": "robopursuit.envs.vector",
}


# Lazy, so `import robopursuit.envs` costs gymnasium's import only (not pettingzoo's).
__getattr__, __dir__ = lazy_names(__name__, _LAZY)


__all__ = ["ENV_IDS", "VECTOR_ENTRY_POINTS", "BehaviorEnv", "BehaviorParallelEnv", "MotionEnv",
           "MotionParallelEnv", "MotionParallelVectorEnv", "MotionVectorEnv", "register_envs"]
