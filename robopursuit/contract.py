"""The controller contract: what a controller is given, what it returns, what it reports.

This is the module to read before writing a controller. It sits below every stage that
decides (features, behaviors, learning, the baselines in `controllers`, the envs), which
all import these names from here; it imports only the beliefs' types, and loads neither
numba, scipy nor pymunk. A command given from outside (an env's, a user controller's) is
checked here too (`check_command`, `CommandError`).

A controller turns what its robot knows (an `Observation`) into a `Command` once per
control step. Write one by subclassing `Controller` and defining `decide`::

    import numpy as np
    from robopursuit import Simulation
    from robopursuit.contract import Controller, Observation

    class TowardsEvader(Controller):  # heads for where it believes the evader is

        def decide(self, obs: Observation) -> np.ndarray:
            evader = self.ctx.world.evader_index
            return 2.0 * (obs.beliefs.point_m[evader] - obs.position_m)  # m/s

    sim = Simulation.from_world("small", controllers={0: TowardsEvader})
    print(sim.run_episode(seed=1).score)

Given a `Controller` class, the simulation builds it with the robot's `ControllerContext`
(kept as ``self.ctx`` by the base ``__init__``); an instance is used as it is.

What the loop uses, and the defaults `Controller` gives (so a subclass defines only what
it changes):

=====================  ===========================================================
``decide(obs)``        required: the command for this step (a `Move` int 0..4 or a
                       velocity (vx, vy) in m/s)
``reset(rng)``         start of an episode; default: keep `rng` as ``self.rng`` (the
                       robot's own generator, seeded from the episode's seed)
``feedback(r, obs,     after the step: its reward, the observation it led to, whether
done)``                the episode ended; default: nothing
``learns``             whether `feedback` does anything; False lets the loop skip it.
                       Default: True exactly when the class overrides `feedback`
``uses_truth``         the robot is fed the true state of every robot instead of its
                       beliefs (the omniscient bound); default False. Fixed when the
                       controller is built: the simulation reads it once
``last_decision``      a `Decision` (what was chosen, Q-values, TD error, ε) that the
                       recorder logs and `StepRecord.decisions` keeps, or None
                       (default) when there is nothing to report
=====================  ===========================================================

A controller need not subclass `Controller`: any object with all of the above (the
`ControllerProtocol`) is accepted, and one without them is refused when the simulation
is built (`check_controller`), naming what is missing.

An observation carries the robot's own row of beliefs (`BeliefRow`): what *it* believes
of every robot. Other robots' beliefs are not in it; what is shared (the arena's
navigation grid, with its path distances) comes from the `ControllerContext` the
controller is built with, one per arena.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import IntEnum
from numbers import Integral, Real
from typing import TYPE_CHECKING, Any, Protocol, TypeVar, runtime_checkable

import numpy as np

# The beliefs' types: `Belief` and `BeliefRow` are importable from here, as before.
from robopursuit.estimation.belief import Belief as Belief
from robopursuit.estimation.belief import BeliefRow as BeliefRow
from robopursuit.estimation.belief import Beliefs

if TYPE_CHECKING:
    from robopursuit.navigation import NavigationGrid
    from robopursuit.world import Role, World


class Move(IntEnum):
    """The paper's five actions (also `robopursuit.navigation.Move`)."""

    STAY = 0
    NORTH = 1
    SOUTH = 2
    EAST = 3
    WEST = 4


#: A command is a `Move` (an int 0..4: stay, north, south, east, west) or a desired
#: velocity (2,) in m/s.
Command = int | np.ndarray

T = TypeVar("T")


class CommandError(ValueError):
    """A command given to `Simulation.step` that no robot can carry out: an unknown robot,
    a move outside the five, or a velocity that is not two finite numbers."""


def check_command(world: World, index: object, command: object) -> int | np.ndarray:
    """A caller's command for robot `index`, checked where it enters the simulation.

    Args:
        world: the simulation's world.
        index: the robot's index in `World.robots`.
        command: a `Move` (an integer 0..4) or a desired velocity (vx, vy) in m/s as a
            tuple, list or (2,) array of finite numbers (a speed above the robot's top
            speed is limited to it by the motors, as a controller's would be).

    Returns:
        The move as an int, or the velocity as a (2,) float array (the caller's own when
        it is one already).

    Raises:
        CommandError: naming the robot and the value.
    """
    n = world.n_robots
    # Fast paths first (an env's command every step): a plain index with a float array or
    # a plain int move; everything else goes through the general checks below.
    if type(index) is int and 0 <= index < n:
        if (type(command) is np.ndarray and command.shape == (2,)
                and command.dtype.kind == "f"):
            x, y = command.tolist()
            if math.isfinite(x) and math.isfinite(y):
                return command
        elif type(command) is int and 0 <= command < len(Move):
            return command
    if isinstance(index, bool) or not isinstance(index, Integral) or not 0 <= index < n:
        names = ", ".join(f"{i} ({r.name})" for i, r in enumerate(world.robots))
        raise CommandError(f"no robot {index!r}: commands are keyed by robot index, one of "
                           f"{names}")
    robot = f"robot {index} ({world.robots[int(index)].name})"
    if isinstance(command, np.ndarray) and command.shape == () and command.dtype.kind in "iu":
        command = int(command)
    if isinstance(command, Integral) and not isinstance(command, bool):
        if not 0 <= command < len(Move):
            raise CommandError(f"{robot}: move {command!r} is not one of the five moves "
                               f"0..{len(Move) - 1} ({', '.join(m.name for m in Move)})")
        return int(command)
    if isinstance(command, np.ndarray) and command.shape == (2,) and command.dtype.kind in "fiu":
        command = command.tolist()
    if (isinstance(command, (tuple, list)) and len(command) == 2
            and all(isinstance(v, Real) and not isinstance(v, bool) and math.isfinite(v)
                    for v in command)):
        return np.array([float(command[0]), float(command[1])])
    raise CommandError(f"{robot}: command {command!r} is neither a move (an integer "
                       f"0..{len(Move) - 1}) nor a velocity (vx, vy) of two finite numbers "
                       "in m/s")


@dataclass(frozen=True, eq=False)
class Observation:
    """What one robot knows when it decides.

    Attributes:
        index: the robot's index in `World.robots`.
        role: "pursuer" or "evader".
        position_m: (2,) own position (odometry).
        velocity_mps: (2,) own velocity (odometry).
        beliefs: the robot's own beliefs of every robot (`BeliefRow`); a `Beliefs` batch
            given here is cut to its row `index`, so an observation never holds what
            other robots believe.
        pellets_left: (P,) bool, which pellets are still there (visible on the board).
        power_left: (Q,) bool, which power pellets are still there.
        scared_s: (N,) seconds each pursuer stays scared (visible, as in Pac-Man).
        max_speed_mps: own top speed now.
        time_s: time since the episode started.
        terminated: the episode ended here by a capture or a cleared board (the game's
            verdict, which every player sees; a time-limit end is not a termination);
            None for an observation the simulation did not build.
    """

    index: int
    role: Role
    position_m: np.ndarray
    velocity_mps: np.ndarray
    beliefs: BeliefRow
    pellets_left: np.ndarray
    power_left: np.ndarray
    scared_s: np.ndarray
    max_speed_mps: float
    time_s: float
    terminated: bool | None = None

    def __post_init__(self) -> None:
        if isinstance(self.beliefs, Beliefs):
            object.__setattr__(self, "beliefs", BeliefRow.from_beliefs(self.beliefs, self.index))

    def believed_position(self, target: int) -> np.ndarray:
        """(2,) where this robot believes `target` is."""
        return self.beliefs.point_m[target]

    @classmethod
    def of_row(cls, index: int, role: Role, position_m: np.ndarray,
               velocity_mps: np.ndarray, beliefs: BeliefRow, pellets_left: np.ndarray,
               power_left: np.ndarray, scared_s: np.ndarray, max_speed_mps: float,
               time_s: float, terminated: bool | None = None) -> Observation:
        """The observation, from a `BeliefRow` (the simulation's fast path: one per robot
        and step, filled without the frozen dataclass's per-field __init__)."""
        obs = object.__new__(cls)
        obs.__dict__.update(index=index, role=role, position_m=position_m,
                            velocity_mps=velocity_mps, beliefs=beliefs,
                            pellets_left=pellets_left, power_left=power_left,
                            scared_s=scared_s, max_speed_mps=max_speed_mps, time_s=time_s,
                            terminated=terminated)
        return obs


@dataclass(frozen=True)
class Decision:
    """What a controller reports of a decision (`Controller.last_decision`).

    The recorder logs it (behavior ring and label, ``metrics/q``, ``metrics/td_error``,
    ``metrics/epsilon``) and `StepRecord.decisions` keeps it. A controller holding one
    decision for several steps keeps reporting the same object: the recorder logs its
    numbers once, at the step where a new object first appears.

    Attributes:
        behavior: name of the behavior chosen, or None.
        q: Q-value of each behavior (score points), or None.
        td_error: the TD error of the update made at this decision (score points), or
            None when none was made.
        epsilon: the exploration rate the choice was made with, or None.
    """

    behavior: str | None = None
    q: Mapping[str, float] | None = None
    td_error: float | None = None
    epsilon: float | None = None


class Shared:
    """Objects the controllers of one simulation share, by key: e.g. the one `LinearQ`
    of pursuers that share parameters. The simulation makes one and hands it to every
    controller's context; sharing is explicit, never through a module's global state."""

    def __init__(self) -> None:
        self._items: dict[object, Any] = {}

    def get(self, key: object, build: Callable[[], T]) -> T:
        """The object kept under `key`, built by `build()` on first request."""
        if key not in self._items:
            self._items[key] = build()
        return self._items[key]


@dataclass(frozen=True)
class ControllerContext:
    """What a controller is built with.

    Attributes:
        world: the world.
        navigation: the arena's navigation grid (free cells, path distances, moves);
            one per arena content (`navigation.navigation_grid`), shared by everyone.
        index: the robot's index in `World.robots`.
        shared: what the controllers of one simulation share (`Shared`); contexts built
            for one simulation must be given the same one, as the simulation's assembly
            (`assembly.build_controllers`) does. A context built by hand without one gets
            a `Shared` of its own: its controller shares nothing (not even a learner).
    """

    world: World
    navigation: NavigationGrid
    index: int
    shared: Shared = field(default_factory=Shared, compare=False)


class Controller(abc.ABC):
    """Base class of controllers: subclass it and define `decide` (see the module
    docstring for the whole contract and its defaults). A subclass without `decide`
    cannot be instantiated (`TypeError` naming it).

    Args:
        ctx: the robot's context, kept as ``self.ctx`` (a subclass with an ``__init__``
            of its own need not call this one).

    Attributes:
        uses_truth: fed the true state instead of beliefs (a class attribute, or set in
            ``__init__``: the simulation reads it once, when it is built).
        learns: `feedback` does something (default: whether the class overrides it).
        last_decision: the latest `Decision`, or None.
        rng: the episode's generator, set by the default `reset`.
    """

    uses_truth: bool = False
    learns: bool = False
    last_decision: Decision | None = None
    rng: np.random.Generator

    def __init__(self, ctx: ControllerContext | None = None) -> None:
        self.ctx = ctx

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        # `learns` declared in a class body (this one's or a base's) stands; else it is
        # derived: whether the class overrides `feedback`.
        declared = any("learns" in vars(c) and not vars(c).get("_learns_derived", False)
                       for c in cls.__mro__ if c not in (Controller, object))
        if not declared:
            cls.learns = cls.feedback is not Controller.feedback
            cls._learns_derived = True

    def reset(self, rng: np.random.Generator) -> None:
        """Start of an episode: keep `rng` (this robot's generator) as ``self.rng``."""
        self.rng = rng

    @abc.abstractmethod
    def decide(self, obs: Observation) -> Command:
        """The command for this control step: a `Move` (int 0..4) or a velocity (2,) in
        m/s (limited to the robot's top speed by its motors)."""

    def feedback(self, reward: float, obs: Observation, done: bool) -> None:
        """The reward for the last command and the observation it led to (learners
        learn; by default nothing happens)."""
        del reward, obs, done


@runtime_checkable
class ControllerProtocol(Protocol):
    """What the simulation uses of a controller (`Controller` provides the defaults)."""

    uses_truth: bool
    learns: bool
    last_decision: Decision | None

    def reset(self, rng: np.random.Generator) -> None:
        """Start of an episode."""

    def decide(self, obs: Observation) -> Command:
        """The command for this control step."""

    def feedback(self, reward: float, obs: Observation, done: bool) -> None:
        """The step's reward and the observation it led to."""


#: The members of the contract, and what each is.
CONTRACT_MEMBERS: dict[str, str] = {
    "decide": "a method decide(obs) -> command",
    "reset": "a method reset(rng)",
    "feedback": "a method feedback(reward, obs, done)",
    "uses_truth": "an attribute uses_truth (bool)",
    "learns": "an attribute learns (bool)",
    "last_decision": "an attribute last_decision (a Decision or None)",
}


def check_controller(controller: object, where: str) -> ControllerProtocol:
    """`controller` if it follows the contract, else a `TypeError` naming what is missing.

    Args:
        controller: a `Controller`, or any object with all of `ControllerProtocol`.
        where: what it is for, for the message (e.g. ``"robot 1 (pursuer_1)"``).
    """
    if isinstance(controller, Controller):
        return controller
    missing = [what for name, what in CONTRACT_MEMBERS.items()
               if not hasattr(controller, name)
               or (name in ("decide", "reset", "feedback")
                   and not callable(getattr(controller, name)))]
    if missing:
        raise TypeError(f"{where}: the controller {type(controller).__qualname__} lacks "
                        f"{'; '.join(missing)}. Subclass robopursuit.Controller (it gives "
                        "defaults for everything but decide) or add them.")
    return controller  # type: ignore[return-value]


__all__ = [
    "CONTRACT_MEMBERS",
    "Belief",
    "BeliefRow",
    "Command",
    "CommandError",
    "Controller",
    "ControllerContext",
    "ControllerProtocol",
    "Decision",
    "Move",
    "Observation",
    "Shared",
    "check_command",
    "check_controller",
]
