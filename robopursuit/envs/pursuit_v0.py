"""PettingZoo's module-style entry of the behavior-level game (`BehaviorParallelEnv`).

```python
from robopursuit.envs import pursuit_v0
env = pursuit_v0.parallel_env(max_cycles=200)    # a ParallelEnv; every robot an agent
aec = pursuit_v0.env()                           # the same game as an AECEnv
```

`parallel_env(**kwargs)` and `env(**kwargs)` take `BehaviorParallelEnv`'s arguments,
with ``shared_spaces=True`` unless told otherwise: every agent gets the same observation
and action space (a ``role`` entry first), as SuperSuit's vector envs and a policy
shared by all agents need. `raw_env` is the class itself, with its own defaults.
"""

from __future__ import annotations

from typing import Any

from pettingzoo import AECEnv
from pettingzoo.utils.conversions import parallel_to_aec

from robopursuit.envs.parallel import BehaviorParallelEnv

raw_env = BehaviorParallelEnv


def parallel_env(**kwargs: Any) -> BehaviorParallelEnv:
    """The ParallelEnv (``shared_spaces=True`` by default; see the module docstring)."""
    return BehaviorParallelEnv(**{"shared_spaces": True, **kwargs})


def env(**kwargs: Any) -> AECEnv:
    """The AEC form of `parallel_env(**kwargs)` (PettingZoo's `parallel_to_aec`)."""
    return parallel_to_aec(parallel_env(**kwargs))


__all__ = ["env", "parallel_env", "raw_env"]
