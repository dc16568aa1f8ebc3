"""Motion actions: the action space and a caller's action → a checked `Command`.

gymnasium's convention holds: an action outside the space is an error naming the robot
and the value, never a silent clip.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from gymnasium import spaces

from robopursuit.contract import Command
from robopursuit.navigation import Move

ActionType = Literal["discrete", "continuous"]
ACTION_TYPES: tuple[str, ...] = ("discrete", "continuous")


def motion_action_space(action_type: str) -> spaces.Space:
    """`Discrete(5)` moves (`Move`) or a (2,) velocity in units of the top speed."""
    if action_type == "discrete":
        return spaces.Discrete(len(Move))
    if action_type == "continuous":
        return spaces.Box(-1.0, 1.0, (2,), np.float32)
    raise ValueError(f"action_type must be one of {', '.join(ACTION_TYPES)}; "
                     f"got {action_type!r}")


def action_index(action: object, n: int) -> int | None:
    """A discrete action as an index in 0..n-1, or None when it is not one.

    Accepts what `spaces.Discrete(n).contains` accepts: a Python or NumPy integer, or a
    0-d integer array; a float such as 1.0 or NaN is not an action of a discrete space.
    """
    if isinstance(action, np.ndarray) and action.shape == () and action.dtype.kind in "iu":
        action = int(action)
    if isinstance(action, (int, np.integer)) and not isinstance(action, bool) and 0 <= action < n:
        return int(action)
    return None


def motion_command(action: object, action_type: str, max_speed_mps: float,
                   robot: str = "the robot") -> Command:
    """A motion action → the simulation's command.

    Args:
        action: a `Move` index (discrete) or a (2,) velocity in units of the top speed,
            each component a finite number in [-1, 1]; a vector longer than 1 is shortened
            to length 1.
        action_type: "discrete" or "continuous".
        max_speed_mps: the robot's top speed now (scared pursuers are slower).
        robot: the robot's name, for the error message.

    Raises:
        ValueError: an action outside the action space (gymnasium's convention: an error,
            not a silent clip), naming the robot and the value.
    """
    if action_type == "discrete":
        move = action_index(action, len(Move))
        if move is None:
            raise ValueError(f"{robot}: a discrete motion action is a Move in "
                             f"0..{len(Move) - 1} ({', '.join(m.name for m in Move)}); "
                             f"got {action!r}")
        return move
    v = np.asarray(action, dtype=float) if _numeric(action) else np.empty(0)
    # The shape exactly (2,), as `Box.contains` asks: a (1, 2) batch of one is refused.
    if v.shape != (2,) or not (np.all(np.abs(v) <= 1.0)):  # False for NaN too
        raise ValueError(f"{robot}: a continuous motion action is a velocity (vx, vy) in "
                         f"units of the top speed, each a finite number in [-1, 1]; got "
                         f"{action!r}")
    norm = float(np.hypot(v[0], v[1]))
    if norm > 1.0:
        v = v / norm
    return v * max_speed_mps


def _numeric(action: object) -> bool:
    """Whether `action` converts to a float array (not a string, None or a ragged list)."""
    try:
        return np.asarray(action).dtype.kind in "fiu"
    except ValueError:
        return False


__all__ = ["ACTION_TYPES", "ActionType", "action_index", "motion_action_space",
           "motion_command"]
