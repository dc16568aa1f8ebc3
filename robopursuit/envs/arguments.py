"""The env keywords → the world an env runs and the robot it drives, checked.

What every adapter in `envs/` takes before it builds anything: the `world` argument (a
bundled world's name, a TOML path, a `World` or its tables) with the ``estimator``,
``sensor_noise`` and ``n_pursuers`` keywords applied (`configure_world`), the robot an
env drives (`robot_index`), the agents' names, ``hold_steps`` and ``reset`` options.
Each bad keyword is one error that names it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

from robopursuit.world import (
    World,
    WorldError,
    load_world,
    params_to_json,
    world_from_params,
)

#: Upper bound of the seeds drawn from an env's `np_random` for the simulation.
SEED_BOUND = 2**63 - 1

#: The sensor fields `sensor_noise` scales (every noise σ; not range limits or dropout).
NOISE_FIELDS = ("range_sigma_m", "range_sigma_per_m", "bearing_sigma_rad",
                "own_position_sigma_m", "own_velocity_sigma_mps")


#: What the envs' `world` argument takes: a bundled world's name, a TOML path, a `World`,
#: or a world's tables (`World.params` as `world.params_to_json` writes them: what a
#: gymnasium spec stores).
WorldArg = str | Path | World | Mapping[str, object]


def check_role_and_render_mode(role: object, render_mode: object,
                               render_modes: list[str]) -> None:
    """The motion envs' `role` and `render_mode` keywords, checked before anything is built.

    Raises:
        ValueError: naming the keyword, what it takes and what it got.
    """
    if role not in ("pursuer", "evader"):
        raise ValueError(f"role must be 'pursuer' or 'evader'; got {role!r}")
    if render_mode is not None and render_mode not in render_modes:
        raise ValueError(f"render_mode must be None or one of {render_modes}; got "
                         f"{render_mode!r}")


def configure_world(world: WorldArg, estimator: str | None = None,
                    sensor_noise: float = 1.0, n_pursuers: int | None = None) -> World:
    """The world an env runs: loaded, with the env's estimator and sensor-noise options.

    Args:
        world: a bundled world's name, a TOML path, a `World` or its tables.
        estimator: estimator name overriding the world's ``[estimation] method``.
        sensor_noise: factor on every noise σ of the world's ``[sensor]`` table
            (`NOISE_FIELDS`); 1 keeps the world's sensor, 0 makes it noiseless.
        n_pursuers: how many pursuers play (the first of the world's starts; None: all),
            the world's ``[pursuers] count``.

    Raises:
        WorldError: for a missing or invalid world file, an unknown estimator, a
            sensor-noise factor that is negative or makes a σ leave its range, or more
            pursuers than the world has starts.
    """
    if isinstance(world, World):
        w = world
    elif isinstance(world, Mapping):
        w = world_from_params(world, "keyword world")
    else:
        w = load_world(world)
    if (isinstance(sensor_noise, bool) or not isinstance(sensor_noise, (int, float))
            or not math.isfinite(sensor_noise) or sensor_noise < 0):
        raise WorldError("keyword sensor_noise", "", f"expected a finite number >= 0 (a "
                         f"factor on the world's sensor noise σ), got {sensor_noise!r}")
    if estimator is not None:  # each keyword applied on its own, named in its errors
        w = w.with_overrides(source="keyword estimator", estimation={"method": estimator})
    if n_pursuers is not None:
        w = w.with_overrides(source="keyword n_pursuers", pursuers={"count": n_pursuers})
    if sensor_noise != 1.0:
        sensor = w.params["sensor"]
        scaled = {k: float(sensor[k]) * float(sensor_noise) for k in NOISE_FIELDS}
        try:
            w = w.with_overrides(source="keyword sensor_noise", sensor=scaled)
        except WorldError as exc:
            raise WorldError(exc.path, exc.key, f"sensor_noise={sensor_noise:g} scales it "
                             f"out of range ({exc.message})") from None
    return w


def json_world(world: WorldArg) -> WorldArg:
    """`world` as a gymnasium spec can store it (``spec.to_json()``): a `World` object
    becomes its tables (`World.params` in strict JSON, `world.params_to_json`), anything
    else stays as given."""
    return params_to_json(world.params) if isinstance(world, World) else world


def agent_names(world: World) -> list[str]:
    """PettingZoo agent names of the world's robots, in world order: ``<role>_<k>``,
    k counting within the role (``pursuer_0``, ..., ``evader_0``), the form SuperSuit's
    ``agent_indicator_v0(type_only=True)`` reads a role from."""
    counts: dict[str, int] = {}
    names = []
    for r in world.robots:
        names.append(f"{r.role}_{counts.get(r.role, 0)}")
        counts[r.role] = counts.get(r.role, 0) + 1
    return names


def check_hold_steps(hold_steps: object) -> int:
    """`hold_steps` validated: an integer >= 1."""
    if isinstance(hold_steps, bool) or not isinstance(hold_steps, int) or hold_steps < 1:
        raise ValueError(f"hold_steps must be an integer >= 1; got {hold_steps!r}")
    return hold_steps


def check_reset_options(options: Mapping[str, object] | None) -> None:
    """Reject `reset` options in the gymnasium envs: they take none (every setting is an
    argument of the constructor or lives in the world file), and an option silently
    ignored would be worse than an error.

    Raises:
        ValueError: for a non-empty `options`.
    """
    if options:
        raise ValueError(f"reset() takes no options (got {sorted(options)}); set the episode "
                         "with reset(seed=...) and everything else when making the env "
                         "(world, estimator, sensor_noise, opponents, ...)")


def robot_index(world: World, robot: str | None, role: str) -> int:
    """Index of the robot an env drives: by name, or the first robot of `role`.

    Raises:
        ValueError: for a name that is not a robot of `role` in the world.
    """
    if robot is None:
        return next(i for i, r in enumerate(world.robots) if r.role == role)
    for i, r in enumerate(world.robots):
        if r.name == robot:
            if r.role != role:
                raise ValueError(f"robot {robot!r} is the {r.role}, but this env drives a "
                                 f"{role}; choose one of {_names(world, role)}")
            return i
    raise ValueError(f"world {world.name!r} has no robot {robot!r}; its {role}s are "
                     f"{_names(world, role)}")


def _names(world: World, role: str) -> str:
    return ", ".join(repr(r.name) for r in world.robots if r.role == role)


__all__ = [
    "NOISE_FIELDS",
    "SEED_BOUND",
    "WorldArg",
    "agent_names",
    "check_hold_steps",
    "check_reset_options",
    "check_role_and_render_mode",
    "configure_world",
    "json_world",
    "robot_index",
]
