"""User code enters the loop here: a user's controller or estimator becomes one the
simulation runs, with what it returns checked.

A controller a world file, a command, an env's ``opponents=`` or a scenario script names
(by a ``module:attr`` spec, or a name registered with `registry.*.register`) may be:

* a **class** with ``decide(obs) -> command`` (and, if it needs them, ``reset(rng)`` at
  the start of an episode, ``feedback(reward, obs, done)`` after each step, and the
  attributes ``uses_truth``, ``learns`` and ``last_decision`` of
  `robopursuit.contract.Controller`, which it may subclass); it is built
  once per robot as ``Class(ctx)`` with the robot's `ControllerContext`;
* a **factory** function ``ctx -> controller``: a function whose first parameter is
  annotated `ControllerContext` or named ``ctx`` or ``context``;
* any other **function**, ``Observation -> command``: a policy without state, called
  every control step.

A command is a `Move` (an int 0..4) or a velocity (vx, vy) in m/s. Every command of user
code is checked (`contract.check_command`): a bad one stops the run with one
`SpecError` naming the spec and the robot. So does an exception raised inside user code
(`user_code_failed`: one line with the spec, the call, the exception and the file and line
it came from; the original is its ``__cause__``), and a policy function that cannot be
called with one argument is refused when the controller is built. The built-in
controllers are not wrapped, so their hot path pays nothing.

A behavior spec names a factory ``(BehaviorContext) -> behavior`` (a class taking the
context is one); what it builds must have ``costs(obs, here, options)``, one cost per
option cell (a number, lower is better; ``inf`` rules a cell out), and may have ``reset()``,
``acts_on_something(obs, here)``, ``every_step`` and ``may_stay`` (`behaviors.Behavior`).
What its ``costs`` returns is checked every time: a wrong count or a NaN is one `SpecError`
naming the spec.

An estimator spec names a factory ``(world, rng) -> Estimator`` (a class taking those
two arguments is one); what it builds must have ``reset``, ``predict``, ``update`` and
``beliefs``.
"""

from __future__ import annotations

import inspect
import math
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from robopursuit.contract import (
    Command,
    CommandError,
    Controller,
    ControllerContext,
    Decision,
    Observation,
    check_command,
)
from robopursuit.registry import SpecError
from robopursuit.registry.base import UserCodeError
from robopursuit.world import World

#: What an estimator a user's factory builds must have (a user's class is checked for
#: its methods by its registry, `Registry.check_target`, before it gets here).
_ESTIMATOR_NEEDS = ("reset", "predict", "update", "beliefs")


def user_code_failed(what: str, exc: Exception) -> UserCodeError:
    """The `SpecError` for an exception `exc` raised inside user code: `what` (e.g.
    ``pursuer controller 'mine:Policy': decide(obs)``), the exception, and the innermost
    file and line it was raised at (a one-line error where a traceback would be)."""
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" (at {frames[-1].filename}:{frames[-1].lineno}, in {frames[-1].name})" \
        if frames else ""
    return UserCodeError(f"{what} raised {type(exc).__name__}: {exc}{where}")


class CheckedController(Controller):
    """A user's controller as the loop runs it: its commands checked, the optional parts
    of the contract (`robopursuit.contract.Controller`) taken from it once, here, or
    defaulted (no ``reset``: nothing to reset; no ``feedback``: it does not learn; no
    ``last_decision``: it reports none).

    Args:
        inner: the user's controller (has ``decide``).
        label: the spec or registered name it came from (named by errors).
        ctx: the robot's context.
    """

    def __init__(self, inner: Any, label: str, ctx: ControllerContext) -> None:
        super().__init__(ctx)
        self.inner, self.label = inner, label
        self.world: World = ctx.world
        self.index = ctx.index
        self.uses_truth = bool(getattr(inner, "uses_truth", False))
        self._feedback = getattr(inner, "feedback", None)
        self.learns = self._feedback is not None and bool(getattr(inner, "learns", True))
        self._reset = getattr(inner, "reset", None)
        self._reports = hasattr(inner, "last_decision")

    @property  # type: ignore[override]
    def last_decision(self) -> Decision | None:
        """The user's controller's latest `Decision` (for recordings), or None."""
        decision = self.inner.last_decision if self._reports else None
        return decision if isinstance(decision, Decision) else None

    def _what(self, call: str) -> str:
        return f"{self.world.robots[self.index].role} controller {self.label!r}: {call}"

    def reset(self, rng: np.random.Generator) -> None:
        self.rng = rng
        if self._reset is not None:
            try:
                self._reset(rng)
            except Exception as exc:
                raise user_code_failed(self._what("reset(rng)"), exc) from exc

    def decide(self, obs: Observation) -> Command:
        try:
            command = self.inner.decide(obs)
        except Exception as exc:
            raise user_code_failed(self._what("decide(obs)"), exc) from exc
        return checked_command(self.world, self.index, command, self.label)

    def feedback(self, reward: float, obs: Observation, done: bool) -> None:
        if self._feedback is not None:
            try:
                self._feedback(reward, obs, done)
            except Exception as exc:
                raise user_code_failed(self._what("feedback(reward, obs, done)"), exc
                                       ) from exc


class FunctionController(Controller):
    """A plain function ``Observation -> command`` as a controller (no state, no learning;
    its commands checked). Also what an env's ``opponents=`` makes of a callable.

    Args:
        policy: the function.
        label: the spec or registered name it came from, or the function's name.
        ctx: the robot's context.
    """

    learns = False

    def __init__(self, policy: Callable[[Observation], Any], label: str,
                 ctx: ControllerContext) -> None:
        super().__init__(ctx)
        self.policy, self.label = policy, label
        self.world: World = ctx.world
        self.index = ctx.index

    def decide(self, obs: Observation) -> Command:
        try:
            command = self.policy(obs)
        except Exception as exc:
            role = self.world.robots[self.index].role
            raise user_code_failed(f"{role} controller {self.label!r}: the policy "
                                   "function", exc) from exc
        return checked_command(self.world, self.index, command, self.label)


def check_policy_signature(policy: Callable[..., Any], label: str) -> None:
    """Refuse a policy function that cannot be called as ``policy(obs)``.

    Raises:
        SpecError: naming the spec and the signature it has.
    """
    try:
        signature = inspect.signature(policy)
    except (TypeError, ValueError):  # a builtin without a signature: it will tell
        return
    try:
        signature.bind(None)
    except TypeError:
        raise UserCodeError(f"controller {label!r}: a policy function is called with one "
                        f"argument, the Observation, but its signature is {signature}; "
                        "a factory takes one argument named ctx (or annotated "
                        "ControllerContext)") from None


def checked_command(world: World, index: int, command: object, label: str) -> Command:
    """`command` of user code `label` for robot `index`, checked; `SpecError` if bad."""
    try:
        return check_command(world, index, command)
    except CommandError as exc:
        role = world.robots[index].role
        raise SpecError(f"{role} controller {label!r} returned a bad command: {exc}") from None


def takes_context(fn: Callable[..., Any]) -> bool:
    """Whether function `fn` is a factory ``ctx -> controller`` rather than a policy
    ``Observation -> command``: its first parameter is annotated `ControllerContext`, or
    (unannotated) named ``ctx`` or ``context``."""
    try:
        parameters = list(inspect.signature(fn).parameters.values())
    except (TypeError, ValueError):  # a builtin without a signature: call it as a policy
        return False
    positional = [p for p in parameters
                  if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    if not positional:
        return False
    first = positional[0]
    annotation = first.annotation
    if isinstance(annotation, str):  # ``from __future__ import annotations``
        annotation = annotation.rsplit(".", 1)[-1]
        if annotation in ("ControllerContext", "Observation"):
            return annotation == "ControllerContext"
    elif annotation is ControllerContext or annotation is Observation:
        return annotation is ControllerContext
    return first.name in ("ctx", "context")


def controller_factory(target: Any, label: str, params_table: str | None = None
                       ) -> Callable[[ControllerContext], Controller]:
    """The registries' adapter for user controllers: `target` (a class, a factory or a
    policy function; see the module docstring) → a factory ``ctx -> Controller`` whose
    commands are checked.

    Args:
        target: the user's code.
        label: its spec or registered name, named by errors.
        params_table: the world table of its keys, passed as keyword arguments (an entry
            registered with ``params``), or None.

    A class has passed its registry's `Registry.check_target` (it has ``decide``).

    Raises:
        SpecError: `target` is not callable.
    """
    def keywords(ctx: ControllerContext) -> dict[str, Any]:
        return dict(ctx.world.params.get(params_table, {})) if params_table else {}

    def built(make: Callable[..., Any], ctx: ControllerContext) -> Any:
        try:
            return make(ctx, **keywords(ctx))
        except SpecError:
            raise
        except Exception as exc:
            raise user_code_failed(f"controller {label!r}: building it for "
                                   f"{ctx.world.robots[ctx.index].name}", exc) from exc

    if isinstance(target, type):
        return lambda ctx: CheckedController(built(target, ctx), label, ctx)
    if not callable(target):  # a scenario's value (a spec was refused by its registry)
        raise SpecError(f"controller {label!r}: {type(target).__name__} is not callable; "
                        "expected a controller class, a factory taking the "
                        "ControllerContext, or a function Observation -> command")
    if takes_context(target):
        def build(ctx: ControllerContext) -> Controller:
            made = built(target, ctx)
            if not callable(getattr(made, "decide", None)):
                raise SpecError(f"controller {label!r}: the factory returned "
                                f"{type(made).__name__}, which has no decide(obs) method")
            return CheckedController(made, label, ctx)  # type: ignore[return-value]
        return build
    check_policy_signature(target, label)
    return lambda ctx: FunctionController(target, label, ctx)  # type: ignore[return-value]


class CheckedBehavior:
    """A user's behavior as a learning robot runs it: what its ``costs`` returns checked,
    its optional parts (`behaviors.Behavior`) taken from it once, here, or defaulted (no
    ``reset``: nothing to forget; no ``acts_on_something``: it always has something to
    act on; ``every_step`` and ``may_stay`` False).

    Args:
        inner: the user's behavior (has ``costs``).
        label: the spec or registered name it came from (named by errors).
    """

    def __init__(self, inner: Any, label: str) -> None:
        self.inner, self.label = inner, label
        self.name = label
        self.every_step = bool(getattr(inner, "every_step", False))
        self.may_stay = bool(getattr(inner, "may_stay", False))
        self._reset = getattr(inner, "reset", None)
        self._acts = getattr(inner, "acts_on_something", None)

    def reset(self) -> None:
        if self._reset is not None:
            self._reset()

    def costs(self, obs: Observation, here: int, options: list[int]) -> list[float]:
        try:
            costs = self.inner.costs(obs, here, options)
        except Exception as exc:
            raise user_code_failed(f"behavior {self.label!r}: costs(obs, here, options)",
                                   exc) from exc
        return checked_costs(costs, len(options), self.label)

    def acts_on_something(self, obs: Observation, here: int) -> bool:
        return True if self._acts is None else bool(self._acts(obs, here))


def checked_costs(costs: object, count: int, label: str) -> list[float]:
    """`costs` of user behavior `label` for `count` option cells, as floats; `SpecError`
    unless it is `count` numbers, none NaN."""
    if not isinstance(costs, Sequence | np.ndarray) or isinstance(costs, str | bytes):
        raise SpecError(f"behavior {label!r}: costs() returned {type(costs).__name__}; "
                        f"expected a list of {count} numbers, one per option cell")
    try:
        values = [float(c) for c in costs]  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise SpecError(f"behavior {label!r}: costs() returned a non-number among "
                        f"{list(costs)!r}; expected one number per option cell") from None
    if len(values) != count:
        raise SpecError(f"behavior {label!r}: costs() returned {len(values)} costs for "
                        f"{count} option cells; expected one per option cell")
    if any(math.isnan(v) for v in values):
        raise SpecError(f"behavior {label!r}: costs() returned NaN among {values!r}; "
                        "use inf to rule a cell out")
    return values


def behavior_factory(target: Any, label: str, params_table: str | None = None
                     ) -> Callable[[Any], CheckedBehavior]:
    """The registries' adapter for user behaviors: ``(BehaviorContext) -> behavior``,
    with what it builds checked for ``costs`` and what that returns checked each call.

    `target` has passed its registry's `Registry.check_target` (callable; a class has
    ``costs``).

    Raises:
        SpecError: a factory builds something without ``costs`` (when built).
    """
    del params_table  # a behavior reads its keys from ctx.params ([behaviors])

    def build(ctx: Any) -> CheckedBehavior:
        made = target(ctx)
        if not callable(getattr(made, "costs", None)):
            raise SpecError(f"behavior {label!r} built a {type(made).__name__} without "
                            "costs(obs, here, options)")
        return CheckedBehavior(made, label)
    return build


def estimator_factory(target: Any, label: str, params_table: str | None = None
                      ) -> Callable[[World, np.random.Generator], Any]:
    """The registries' adapter for user estimators: ``(world, rng) -> Estimator``, with
    what it builds checked for the estimator's four methods (`target` has passed its
    registry's `Registry.check_target`)."""
    del params_table  # an estimator reads its keys from world.params["estimation"]

    def build(world: World, rng: np.random.Generator) -> Any:
        made = target(world, rng)
        missing = [m for m in _ESTIMATOR_NEEDS if not callable(getattr(made, m, None))]
        if missing:
            raise SpecError(f"estimator {label!r} built a {type(made).__name__} without "
                            f"{', '.join(missing)}; an estimator has reset(own), "
                            "predict(own, dt_s), update(own, measurements) and beliefs()")
        return made
    return build
