"""Stable-Baselines3 adapter: a gymnasium `VectorEnv` seen as an SB3 `VecEnv`.

SB3's algorithms step a `stable_baselines3.common.vec_env.VecEnv`; robopursuit's vector
envs (the batched one, ``vectorization_mode="vector_entry_point"``, and gymnasium's
``"sync"``/``"async"`` wrappers of the single env) are gymnasium `VectorEnv`s. `SB3VecEnv`
translates one into the other, so one process trains on many worlds::

    import gymnasium as gym
    import robopursuit.envs
    from robopursuit.envs.sb3 import SB3VecEnv, make_sb3_vec_env
    from stable_baselines3 import PPO

    venv = make_sb3_vec_env("robopursuit/PursuerMotion-v0", num_envs=256, seed=0)
    PPO("MlpPolicy", venv).learn(100_000)

The conventions differ, and this is what the adapter does about each:

* **Autoreset.** SB3 expects a finished world to be reset in the same `step` that
  finished it: the returned observation is the new episode's first, the finished episode's
  last one is ``infos[i]["terminal_observation"]``, and the new episode's reset info is in
  `reset_infos`. gymnasium's default (``AutoresetMode.NEXT_STEP``) resets on the *next*
  step instead and ignores that step's action, which SB3 would learn from as a transition
  of reward 0. So the adapter takes a vector env in ``SAME_STEP`` mode (it reads
  ``final_obs``/``final_info`` from the info) or ``DISABLED`` mode (it resets the finished
  worlds itself with ``reset(options={"reset_mask": done})``), and refuses ``NEXT_STEP``
  with the argument that fixes it. `make_sb3_vec_env` builds the env in a mode that works.
* **Truncation.** ``dones = terminated | truncated``, and ``infos[i]["TimeLimit.truncated"]``
  is ``truncated and not terminated`` (SB3's on-policy algorithms then bootstrap from the
  terminal observation; its off-policy buffers use it the same way).
* **Infos.** gymnasium batches infos as ``{key: array, "_key": mask}``; SB3 wants one dict
  per world. `info_keys` keeps only the keys named (the per-world dicts cost Python time at
  256 worlds; SB3 itself reads only the two keys above and ``episode`` from `VecMonitor`).
* **Seeding.** `seed(s)` (SB3: worlds get s, s + 1, ...) is used at the next `reset`, as
  gymnasium's ``reset(seed=s)`` does for a vector env, so the same seed gives the same
  episodes through either API. Options from `set_options` go to that reset too (the same
  dict for every world: gymnasium vector envs take one).
* **Attributes.** Over a `SyncVectorEnv`, `get_attr`, `set_attr`, `env_method` and
  `env_is_wrapped` act on each world's env, as SB3's `DummyVecEnv`. Over an
  `AsyncVectorEnv` they go through its ``get_attr``/``set_attr``/``call`` (every worker;
  `env_is_wrapped` cannot look into the workers and answers False). Over a batched vector
  env, one object holds every world: `get_attr` reads its attribute (the same value for
  each index), `set_attr` and `env_method` act on it once and need all indices, and no
  world is a `gymnasium.Wrapper` (False).
* **Observations.** ``Box`` spaces give (num_envs, ...) arrays and ``Dict`` spaces dicts of
  them, copied out of the vector env's buffers (SB3 keeps references to past ones).

This module imports Stable-Baselines3 (and so torch); nothing else in robopursuit imports
it, and importing it without SB3 installed raises an ImportError that says what to install.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv, VectorEnv

try:
    from stable_baselines3.common.env_util import is_wrapped
    from stable_baselines3.common.vec_env import VecEnv, VecMonitor
    from stable_baselines3.common.vec_env.base_vec_env import (
        VecEnvIndices,
        VecEnvObs,
        VecEnvStepReturn,
    )
except ImportError as exc:  # pragma: no cover - exercised only without SB3
    raise ImportError(
        "robopursuit.envs.sb3 needs Stable-Baselines3, which is not installed: "
        "pip install torch==2.13.0 stable-baselines3 (or pip install 'robopursuit[sb3]'); "
        f"the import failed with: {exc}") from exc

__all__ = ["SB3VecEnv", "make_sb3_vec_env", "same_step_motion_vector_env"]

#: The batched motion vector env, which `make_sb3_vec_env` builds in ``SAME_STEP`` mode.
MOTION_VECTOR_ENTRY_POINT = "robopursuit.envs.vector:MotionVectorEnv"

#: The info keys SB3 itself adds per world.
TERMINAL_OBSERVATION = "terminal_observation"
TIME_LIMIT_TRUNCATED = "TimeLimit.truncated"


def autoreset_mode(venv: VectorEnv) -> AutoresetMode:
    """The vector env's autoreset mode, from ``metadata["autoreset_mode"]`` (an
    `AutoresetMode` or its value, ``"NextStep"``, ``"SameStep"``, ``"Disabled"``; a vector env
    that does not say is taken to be in gymnasium's default, ``NEXT_STEP``)."""
    mode = venv.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
    try:
        return AutoresetMode(mode)
    except ValueError:
        raise ValueError(f"the vector env's metadata['autoreset_mode'] is {mode!r}, not one of "
                         f"{[m.value for m in AutoresetMode]}") from None


def unbatch_infos(infos: dict[str, Any], num_envs: int,
                  keys: frozenset[str] | None = None) -> list[dict[str, Any]]:
    """gymnasium's batched info dict as one dict per world.

    Args:
        infos: ``{key: values, "_key": mask}``, values indexed by world (an array of
            shape (num_envs, ...) or an object array); a nested dict is unbatched the same
            way (gymnasium's ``final_info``).
        num_envs: number of worlds.
        keys: keep only these top-level keys (None: all).

    Returns:
        `num_envs` dicts; world i's has the keys whose mask is True at i, each value an
        element of its array (a row copied out, so later steps do not change it).
    """
    out: list[dict[str, Any]] = [{} for _ in range(num_envs)]
    for key, values in infos.items():
        if key.startswith("_") or (keys is not None and key not in keys):
            continue
        mask = infos.get(f"_{key}")
        where = range(num_envs) if mask is None else np.flatnonzero(mask).tolist()
        if isinstance(values, dict):
            nested = unbatch_infos(values, num_envs)
            for i in where:
                out[i][key] = nested[i]
            continue
        if isinstance(values, np.ndarray) and values.dtype != object:
            values = values.copy()
        for i in where:
            out[i][key] = values[i]
    return out


class SB3VecEnv(VecEnv):
    """A gymnasium `VectorEnv` as a Stable-Baselines3 `VecEnv` (see the module docstring for
    how each convention is translated).

    Args:
        venv: the vector env, in autoreset mode ``SAME_STEP`` or ``DISABLED``; its
            ``single_observation_space`` and ``single_action_space`` become this env's
            `observation_space` and `action_space`.
        info_keys: the info keys passed on to SB3 per world, in `step`'s infos and in
            the `reset_infos` of the worlds reset during a step (None: all);
            ``terminal_observation`` and ``TimeLimit.truncated`` are always there.

    Raises:
        ValueError: for a vector env in ``NEXT_STEP`` mode (the message says how to build
            it in ``SAME_STEP`` mode).
    """

    def __init__(self, venv: VectorEnv, info_keys: Iterable[str] | None = None) -> None:
        if not isinstance(venv, VectorEnv):
            raise TypeError(f"SB3VecEnv wraps a gymnasium VectorEnv (gym.make_vec); got "
                            f"{type(venv).__name__}")
        self.mode = autoreset_mode(venv)
        if self.mode == AutoresetMode.NEXT_STEP:
            raise ValueError(
                "SB3VecEnv needs a vector env that resets a finished world in the same step "
                "(SB3's convention); this one is in gymnasium's default NEXT_STEP mode. Build "
                "it with gym.make_vec(..., vector_kwargs={'autoreset_mode': "
                "gymnasium.vector.AutoresetMode.SAME_STEP}) for 'sync'/'async', or use "
                "robopursuit.envs.sb3.make_sb3_vec_env")
        #: The gymnasium vector env stepped.
        self.venv = venv
        self.info_keys = None if info_keys is None else frozenset(info_keys)
        inner = venv.unwrapped
        self._sync = inner if isinstance(inner, SyncVectorEnv) else None
        self._async = inner if isinstance(inner, AsyncVectorEnv) else None
        self._actions: np.ndarray | None = None
        super().__init__(venv.num_envs, venv.single_observation_space,
                         venv.single_action_space)
        # SB3's base sets metadata from render_mode; keep the env's fps and mode too.
        self.metadata = {**venv.metadata, **self.metadata}

    # -- stepping ----------------------------------------------------------------------------

    def reset(self) -> VecEnvObs:
        """Reset every world with the seeds of `seed` and the options of `set_options`
        (used once, as SB3's envs do); fills `reset_infos`."""
        seed, options = self._reset_seed(), self._reset_options_arg()
        self._reset_seeds()  # used once, even by a reset that raises
        self._reset_options()
        obs, infos = self.venv.reset(seed=seed, options=options)
        self.reset_infos = unbatch_infos(infos, self.num_envs)
        return self._copy_obs(obs)

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions (one per world) for `step_wait`."""
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Step every world; a finished one is reset in the same step (its last observation
        in ``infos[i]["terminal_observation"]``, its new episode's reset info in
        `reset_infos`)."""
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async(actions)")
        actions, self._actions = self._actions, None
        obs, rewards, terminated, truncated, infos = self.venv.step(actions)
        terminated = np.asarray(terminated, dtype=bool)
        truncated = np.asarray(truncated, dtype=bool)
        dones = terminated | truncated
        obs = self._copy_obs(obs)
        finished = np.flatnonzero(dones).tolist()
        if self.mode == AutoresetMode.SAME_STEP:
            step_infos = unbatch_infos(infos, self.num_envs, self.info_keys)
            if finished:
                final_obs = infos["final_obs"]
                final_infos = unbatch_infos(infos.get("final_info", {}), self.num_envs,
                                            self.info_keys)
                for i in finished:
                    # In SAME_STEP mode the top-level info of a finished world is its reset
                    # info; its last step's info is final_info.
                    self.reset_infos[i] = {k: v for k, v in step_infos[i].items()
                                           if k not in ("final_obs", "final_info")}
                    step_infos[i] = final_infos[i]
                    step_infos[i][TERMINAL_OBSERVATION] = final_obs[i]
            for info in step_infos:
                info.pop("final_obs", None)
                info.pop("final_info", None)
        else:  # DISABLED: reset the finished worlds here
            step_infos = unbatch_infos(infos, self.num_envs, self.info_keys)
            if finished:
                for i in finished:
                    step_infos[i][TERMINAL_OBSERVATION] = self._obs_at(obs, i)
                new_obs, reset_infos = self.venv.reset(options={"reset_mask": dones.copy()})
                obs = self._merge_obs(obs, self._copy_obs(new_obs), dones)
                per_world = unbatch_infos(reset_infos, self.num_envs)
                for i in finished:
                    self.reset_infos[i] = per_world[i]
        for i, info in enumerate(step_infos):
            info[TIME_LIMIT_TRUNCATED] = bool(truncated[i] and not terminated[i])
        return obs, np.asarray(rewards, dtype=np.float32), dones, step_infos

    def close(self) -> None:
        """Close the vector env."""
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One ``rgb_array`` frame per world when the vector env renders one per world
        (gymnasium's sync and async envs); otherwise its frames as it returns them."""
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        frames = self.venv.render()
        if frames is None:
            return [None] * self.num_envs
        return list(frames) if isinstance(frames, (tuple, list)) else [frames]

    # -- seeding and options ---------------------------------------------------------------

    def _reset_seed(self) -> int | list[int | None] | None:
        """The `seed` argument for the vector env's reset: None, an int s when the worlds'
        seeds are s, s + 1, ... (what SB3's `seed` makes and gymnasium's int seed means), or
        the list."""
        seeds = list(self._seeds)
        if all(s is None for s in seeds):
            return None
        if all(s is not None for s in seeds) and seeds == list(range(seeds[0], seeds[0]
                                                                        + len(seeds))):
            return int(seeds[0])
        return seeds

    def _reset_options_arg(self) -> dict[str, Any] | None:
        options = self._options
        if all(not o for o in options):
            return None
        if any(o != options[0] for o in options):
            raise ValueError("SB3VecEnv: a gymnasium vector env takes one options dict for "
                             "every world; set_options() was given different ones")
        return copy.deepcopy(options[0])

    # -- observations ------------------------------------------------------------------------

    def _copy_obs(self, obs: Any) -> VecEnvObs:
        if isinstance(self.observation_space, spaces.Dict):
            return {k: np.array(v, copy=True) for k, v in obs.items()}
        if isinstance(self.observation_space, spaces.Tuple):
            return tuple(np.array(v, copy=True) for v in obs)
        return np.array(obs, copy=True)

    def _obs_at(self, obs: VecEnvObs, i: int) -> Any:
        if isinstance(obs, dict):
            return {k: v[i].copy() for k, v in obs.items()}
        if isinstance(obs, tuple):
            return tuple(v[i].copy() for v in obs)
        return obs[i].copy()

    @staticmethod
    def _merge_obs(old: VecEnvObs, new: VecEnvObs, mask: np.ndarray) -> VecEnvObs:
        def merge(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            a[mask] = b[mask]
            return a
        if isinstance(old, dict):
            return {k: merge(old[k], new[k]) for k in old}
        if isinstance(old, tuple):
            return tuple(merge(a, b) for a, b in zip(old, new, strict=True))
        return merge(old, new)

    # -- attributes --------------------------------------------------------------------------

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        return list(self._get_indices(indices))

    def _needs_all(self, indices: VecEnvIndices, what: str) -> None:
        if sorted(self._indices(indices)) != list(range(self.num_envs)):
            raise ValueError(f"SB3VecEnv: {what} on a {type(self.venv.unwrapped).__name__} acts "
                             f"on every world at once; pass indices=None")

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of each world's env (see the module docstring for batched and
        async vector envs)."""
        idx = self._indices(indices)
        if self._sync is not None:
            return [self._sync.envs[i].get_wrapper_attr(attr_name) for i in idx]
        if self._async is not None:
            values = self._async.get_attr(attr_name)
            return [values[i] for i in idx]
        value = getattr(self.venv, attr_name)
        return [value] * len(idx)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set the attribute of each world's env (batched and async vector envs: of every
        world at once)."""
        if self._sync is not None:
            for i in self._indices(indices):
                setattr(self._sync.envs[i], attr_name, value)
            return
        self._needs_all(indices, "set_attr")
        if self._async is not None:
            self._async.set_attr(attr_name, value)
        else:
            setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call a method of each world's env (a batched vector env: of the vector env, once,
        its result repeated for every world; async: of every worker)."""
        idx = self._indices(indices)
        if self._sync is not None:
            return [self._sync.envs[i].get_wrapper_attr(method_name)(*method_args,
                                                                     **method_kwargs)
                    for i in idx]
        self._needs_all(indices, "env_method")
        if self._async is not None:
            return list(self._async.call(method_name, *method_args, **method_kwargs))
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result] * len(idx)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper],
                       indices: VecEnvIndices = None) -> list[bool]:
        """Whether each world's env is wrapped in `wrapper_class` (False where the worlds
        are not gymnasium envs in this process: batched and async vector envs)."""
        idx = self._indices(indices)
        if self._sync is not None:
            return [is_wrapped(self._sync.envs[i], wrapper_class) for i in idx]
        return [False] * len(idx)


def same_step_motion_vector_env(num_envs: int, **kwargs: Any) -> VectorEnv:
    """robopursuit's batched motion vector env (`MotionVectorEnv`) in ``SAME_STEP``
    autoreset mode: a world that ends is reset in the step that ended it, its last
    observation and info in ``info["final_obs"]`` / ``info["final_info"]`` (gymnasium's
    ``SAME_STEP`` layout, as `SyncVectorEnv` makes it). `MotionVectorEnv` itself resets in
    gymnasium's default ``NEXT_STEP`` mode, which SB3 cannot learn from.

    Args:
        num_envs: worlds.
        **kwargs: `MotionVectorEnv`'s arguments (``role``, ``world``, ...).
    """
    from robopursuit.envs.vector import MotionVectorEnv

    class SameStepMotionVectorEnv(MotionVectorEnv):
        """`MotionVectorEnv` that resets finished worlds in the same step."""

        metadata: ClassVar[dict[str, Any]] = {**MotionVectorEnv.metadata,
                                              "autoreset_mode": AutoresetMode.SAME_STEP}

        def __init__(self, *args: Any, **kw: Any) -> None:
            super().__init__(*args, **kw)
            self.metadata = {**self.metadata, "autoreset_mode": AutoresetMode.SAME_STEP}

        def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                              np.ndarray, dict[str, Any]]:
            obs, rewards, terminated, truncated, info = super().step(actions)
            done = terminated | truncated
            if done.any():
                final_obs = np.full(self.num_envs, None, dtype=object)
                for i in np.flatnonzero(done).tolist():
                    final_obs[i] = obs[i].copy()
                self._reset_worlds(done)
                # reset here, not at the next step (a new array: the flags may share one)
                self._autoreset = np.zeros(self.num_envs, dtype=bool)
                obs = self._observe(np.ones(self.num_envs, dtype=bool))
                info = {**self._info(), "final_obs": final_obs, "_final_obs": done.copy(),
                        "final_info": info, "_final_info": done.copy()}
            return obs, rewards, terminated, truncated, info

    return SameStepMotionVectorEnv(num_envs, **kwargs)


def make_sb3_vec_env(env_id: str, num_envs: int, *,
                     vectorization_mode: str = "vector_entry_point", seed: int | None = None,
                     info_keys: Iterable[str] | None = None, monitor: bool = True,
                     **env_kwargs: Any) -> VecEnv:
    """``gym.make_vec(env_id, num_envs, ...)`` as an SB3 `VecEnv`, built so that finished
    worlds reset in the same step.

    Args:
        env_id: a registered gymnasium id (``robopursuit/PursuerMotion-v0``, ...).
        num_envs: worlds.
        vectorization_mode: ``"vector_entry_point"`` (the batched core, for the motion
            ids: `same_step_motion_vector_env`), ``"sync"`` or ``"async"`` (gymnasium's
            wrappers of the single env, in ``SAME_STEP`` mode).
        seed: seed of the first `reset` (worlds seed, seed + 1, ...); None: fresh entropy.
        info_keys: info keys passed on per world (see `SB3VecEnv`).
        monitor: wrap in SB3's `VecMonitor`, which logs episode returns and lengths
            (``rollout/ep_rew_mean``).
        **env_kwargs: the env's own arguments (``world``, ``estimator``, ...).
    """
    spec = gym.spec(env_id)
    if vectorization_mode in ("sync", "async"):
        venv = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode=vectorization_mode,
                            vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP},
                            **env_kwargs)
    elif spec.vector_entry_point == MOTION_VECTOR_ENTRY_POINT:
        venv = same_step_motion_vector_env(num_envs, **{**spec.kwargs, **env_kwargs})
    else:
        venv = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode=vectorization_mode,
                            **env_kwargs)
    sb3_env: VecEnv = SB3VecEnv(venv, info_keys=info_keys)
    if seed is not None:
        sb3_env.seed(seed)
    return VecMonitor(sb3_env) if monitor else sb3_env
