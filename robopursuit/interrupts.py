"""Ctrl-C that is never lost, even when it lands in a finalizer.

Python raises `KeyboardInterrupt` wherever the main thread is when it handles SIGINT. If
that is inside a finalizer (the ffi.gc callback pymunk frees a space with, a ``__del__``, a
weakref callback) the exception cannot propagate: Python prints "Exception ignored ..."
and carries on, and a command would run to its end as if Ctrl-C had never been pressed.

`catch_lost_interrupts` (installed by the command line) routes such an ignored
`KeyboardInterrupt` through `sys.unraisablehook` to a flag, and `raise_if_lost`, which the
simulation calls at every step, raises it again where it can propagate. Re-delivering it
from the hook itself (``_thread.interrupt_main``) does not work: the signal is handled
before the hook returns, inside the finalizer again.
"""

from __future__ import annotations

import sys
from typing import Any

_lost = False


def _keep_lost_interrupt(unraisable: Any) -> None:
    """`sys.unraisablehook`: remember an ignored `KeyboardInterrupt`; pass on the rest."""
    global _lost
    if unraisable.exc_type is not None and issubclass(unraisable.exc_type, KeyboardInterrupt):
        _lost = True
        return
    _previous_hook(unraisable)


_previous_hook = sys.unraisablehook


def catch_lost_interrupts() -> None:
    """From now on a `KeyboardInterrupt` ignored in a finalizer is raised by the next
    `raise_if_lost` instead of being printed and dropped."""
    global _previous_hook
    if sys.unraisablehook is not _keep_lost_interrupt:
        _previous_hook = sys.unraisablehook
        sys.unraisablehook = _keep_lost_interrupt


def raise_if_lost() -> None:
    """Raise the `KeyboardInterrupt` a finalizer swallowed, if one did (once)."""
    global _lost
    if _lost:
        _lost = False
        raise KeyboardInterrupt
