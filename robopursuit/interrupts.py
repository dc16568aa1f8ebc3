"""Ctrl-C that is never lost, and never lands inside pymunk.

Python raises `KeyboardInterrupt` wherever the main thread is when it handles SIGINT. Two
places are bad for it:

* **pymunk's own Python code** — the ffi.gc callback it frees a space with, the iterator
  callbacks Chipmunk calls back into, `Space.add`. An exception there can leave a
  Chipmunk space locked, and the next call that touches it (at the latest, freeing it at
  exit) aborts the process: "Aborting due to Chipmunk error: ... !space->locked", exit
  status −6 instead of 130. A storm of interrupts against spaces being built, stepped and
  freed reproduces it within seconds.
* **any finalizer** (a ``__del__``, a weakref or ffi.gc callback): the exception cannot
  propagate, Python prints "Exception ignored ..." and carries on, and a command runs to
  its end as if Ctrl-C had never been pressed.

`install` (the command line's) puts in a SIGINT handler that raises as Python's own does,
except while the main thread is inside pymunk's code, and in every case remembers the
interrupt until the command line has `handled` it. `shield` (what every `Simulation` asks
for, so that envs, scenario scripts and notebooks get it too) holds back only the
interrupts that land inside pymunk, and only where Ctrl-C still has Python's own handler:
library code keeps a handler its user set, and an interrupt the user's code caught and
dealt with is not raised again. A `sys.unraisablehook` remembers one that a finalizer
dropped. `raise_if_lost`, which the simulation calls at every step and the command line
once more when a command returns, raises a remembered interrupt where it can propagate:
one held back from pymunk, or one that something caught and dropped (before, `run` went on
to its last episode after a Ctrl-C in a few runs of a hundred).
(Re-delivering a dropped one from the hook with ``_thread.interrupt_main`` does not work:
Python handles the signal before the hook returns, inside the finalizer again.)

The command line handles SIGTERM (what `timeout`, batch schedulers and ``kill`` send first)
as it handles Ctrl-C: the same `KeyboardInterrupt`, so recordings are finalized, files
finished and summaries printed alike; `last_signal` tells the command line which signal
it was, for its exit status (128 + the signal's number: 130 for SIGINT, 143 for SIGTERM).

An application that embeds robopursuit and owns the process's signal handling opts out
with `leave_signals_alone` (before or after building simulations): no `Simulation`
installs the shield from then on, and what an earlier one installed is taken out again
(`allow_shield` undoes the choice). The command line keeps its own `install`.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from types import FrameType
from typing import Any

_lost = False
#: The signal of the last interrupt `on_interrupt` took (SIGINT unless SIGTERM came).
_signal = signal.SIGINT

#: The signals the command line turns into `KeyboardInterrupt` (`install`).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)

#: Whether `shield` may install anything (`leave_signals_alone` turns it off).
_shield_allowed = True


def _keep_lost_interrupt(unraisable: Any) -> None:
    """`sys.unraisablehook`: remember an ignored `KeyboardInterrupt`; pass on the rest."""
    global _lost
    if unraisable.exc_type is not None and issubclass(unraisable.exc_type, KeyboardInterrupt):
        _lost = True
        return
    _previous_hook(unraisable)


_previous_hook = sys.unraisablehook


def in_pymunk(frame: FrameType | None) -> bool:
    """Whether `frame` or a frame that called it runs pymunk's Python code."""
    module = sys.modules.get("pymunk")
    if module is None or module.__file__ is None:
        return False
    folder = os.path.dirname(module.__file__) + os.sep
    while frame is not None:
        if frame.f_code.co_filename.startswith(folder):
            return True
        frame = frame.f_back
    return False


def on_interrupt(signum: int, frame: FrameType | None) -> None:
    """The SIGINT and SIGTERM handler: `KeyboardInterrupt` now (and again at the next
    `raise_if_lost`, in case something swallows this one), or only there when it arrives
    inside pymunk."""
    global _lost, _signal
    _lost = True
    _signal = signal.Signals(signum)
    if not in_pymunk(frame):
        raise KeyboardInterrupt


def note_signal(signum: int) -> None:
    """Note the signal of an interrupt raised elsewhere (`jobs.deferred_interrupts` holds
    both and raises `KeyboardInterrupt` after its block), for `last_signal`."""
    global _signal
    _signal = signal.Signals(signum)


def last_signal() -> signal.Signals:
    """The signal of the last interrupt the command line took: SIGINT (Ctrl-C), or
    SIGTERM."""
    return _signal


def handled() -> None:
    """A `KeyboardInterrupt` has been dealt with (the command stops, or it was meant to
    end a wait): `raise_if_lost` no longer raises it, and `last_signal` is SIGINT again."""
    global _lost, _signal
    _lost = False
    _signal = signal.SIGINT


def catch_lost_interrupts() -> None:
    """From now on a `KeyboardInterrupt` ignored in a finalizer is raised by the next
    `raise_if_lost` instead of being printed and dropped."""
    global _previous_hook
    if sys.unraisablehook is not _keep_lost_interrupt:
        _previous_hook = sys.unraisablehook
        sys.unraisablehook = _keep_lost_interrupt


def install() -> None:
    """Ctrl-C and SIGTERM as the command line handles them (main thread only):
    `on_interrupt` for both, and `catch_lost_interrupts`."""
    for signum in STOP_SIGNALS:
        signal.signal(signum, on_interrupt)
    catch_lost_interrupts()


def on_interrupt_in_library(signum: int, frame: FrameType | None) -> None:
    """`shield`'s SIGINT handler: `KeyboardInterrupt` now, as Python's own handler, or at
    the next `raise_if_lost` when it arrives inside pymunk."""
    global _lost
    if in_pymunk(frame):
        _lost = True
        return
    raise KeyboardInterrupt


def shield() -> bool:
    """Ctrl-C kept out of pymunk for library use (a gymnasium env stepped by an RL
    library, a script, a notebook): `on_interrupt_in_library` for SIGINT and
    `catch_lost_interrupts`, when this is the main thread and SIGINT still has Python's
    default handler (one the user or the command line set is left as it is). Without it
    an RL loop stopped with Ctrl-C can die with "Aborting due to Chipmunk error: ...
    !space->locked" or a segmentation fault (`tests/interrupt_storm.py env-plain`: 5 of 5
    storms of 1,500 interrupted env resets and steps did).
    Returns whether it put the handler in (never after `leave_signals_alone`)."""
    if not _shield_allowed or threading.current_thread() is not threading.main_thread():
        return False
    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        return False
    signal.signal(signal.SIGINT, on_interrupt_in_library)
    catch_lost_interrupts()
    return True


def leave_signals_alone() -> None:
    """Opt out of `shield`, for an application that owns SIGINT and `sys.unraisablehook`:
    no `Simulation` built from now on installs them, and what `shield` installed is
    taken out (Python's own SIGINT handler and the hook that was there before are put
    back; a handler or hook someone set since is left as it is). Main thread only, as
    every change of a signal handler. A Ctrl-C can then land inside pymunk's code, as
    without robopursuit's shield (see the module docstring).
    """
    global _shield_allowed, _lost
    _shield_allowed = False
    if signal.getsignal(signal.SIGINT) is on_interrupt_in_library:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if sys.unraisablehook is _keep_lost_interrupt:
        previous = _previous_hook
        sys.unraisablehook = (sys.__unraisablehook__ if previous is _keep_lost_interrupt
                              else previous)
    _lost = False


def allow_shield() -> None:
    """Undo `leave_signals_alone`: the next `Simulation` built shields again."""
    global _shield_allowed
    _shield_allowed = True


def raise_if_lost() -> None:
    """Raise the `KeyboardInterrupt` held back from pymunk or dropped by a finalizer, if
    there is one (once)."""
    global _lost
    if _lost:
        _lost = False
        raise KeyboardInterrupt
