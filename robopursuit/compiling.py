"""Says on stderr when numba compiles robopursuit's kernels (the first run after install).

The compiled kernels (`@njit(cache=True)` in physics, sensors, estimation, features, ...)
compile on their first call and are cached on disk (next to their module in
``__pycache__``, or numba's user cache when that is not writable); later runs load them in
milliseconds. The first run after an install or an upgrade compiles them, which takes
10–70 s with nothing else to show for it. Rather than guessing whether the cache is cold,
this listens to numba's own ``numba:compile`` events, which numba sends only when it
really compiles (a kernel loaded from the cache sends none): at the first one it prints
one line, and at exit how many kernels it compiled and how long that took. A run with a
warm cache prints nothing.

Every module with kernels takes `njit` from here (``from robopursuit.compiling import
njit``: numba's own), so the listener is installed before any kernel can compile, while
``import robopursuit`` alone loads no numba.
"""

from __future__ import annotations

import atexit
import contextlib
import sys
import time

from numba import njit
from numba.core import event

_PACKAGE = "robopursuit"


class CompileNotice(event.Listener):
    """Counts and times the compiles of robopursuit's kernels; announces the first."""

    def __init__(self) -> None:
        self.kernels = 0
        self.seconds = 0.0
        self._depth = 0  # a kernel calling another compiles it inside its own compile
        self._since = 0.0

    @staticmethod
    def _ours(ev: event.Event) -> bool:
        dispatcher = (ev.data or {}).get("dispatcher")
        module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
        return module.split(".")[0] == _PACKAGE

    def on_start(self, ev: event.Event) -> None:
        if not self._ours(ev):
            return
        if self.kernels == 0:
            print("robopursuit: compiling numba kernels (once: they are cached for later "
                  "runs; this can take a minute)", file=sys.stderr, flush=True)
        self.kernels += 1
        if self._depth == 0:
            self._since = time.perf_counter()
        self._depth += 1

    def on_end(self, ev: event.Event) -> None:
        if not self._ours(ev) or self._depth == 0:
            return
        self._depth -= 1
        if self._depth == 0:
            self.seconds += time.perf_counter() - self._since

    def report(self) -> None:
        """The closing line (at exit), when anything was compiled."""
        if self.kernels:
            with contextlib.suppress(OSError, ValueError):  # stderr closed: nothing to tell
                print(f"robopursuit: compiled {self.kernels} numba kernels in "
                      f"{self.seconds:.1f} s; later runs load them from the cache",
                      file=sys.stderr, flush=True)


#: The listener, installed when the first module with kernels is imported.
NOTICE = CompileNotice()
event.register("numba:compile", NOTICE)
atexit.register(NOTICE.report)

__all__ = ["NOTICE", "CompileNotice", "njit"]
