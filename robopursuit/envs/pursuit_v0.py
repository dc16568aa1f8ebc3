"""PettingZoo's module-style entry of the behavior-level game (`BehaviorParallelEnv`).

```python
from robopursuit.envs import pursuit_v0
env = pursuit_v0.parallel_env(max_cycles=200)    # a ParallelEnv; every robot an agent
aec = pursuit_v0.env()                           # the same game as an AECEnv
```

`parallel_env(**kwargs)` and `env(**kwargs)` take `BehaviorParallelEnv`'s arguments, with
``shared_spaces=True`` unless told otherwise: every agent gets the same observation and
action space (a ``role`` entry first), as SuperSuit's vector envs and a policy shared by
all agents need. `raw_env` is the class itself, with its own defaults.
"""

from robopursuit.envs.parallel import BehaviorParallelEnv, module_entries

raw_env = BehaviorParallelEnv
parallel_env, env = module_entries(BehaviorParallelEnv)

__all__ = ["env", "parallel_env", "raw_env"]
