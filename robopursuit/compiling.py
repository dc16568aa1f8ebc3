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
njit``), so the listener is installed before any kernel can compile, while ``import
robopursuit`` alone loads no numba.

This `njit` is numba's, with one change to how a cached kernel loads. Before loading
anything from its cache, numba refreshes its compiler's registries: it imports every
implementation module it has (``numba.np.arraymath`` among them, whose check for a BLAS
imports all of scipy.linalg) and installs their typing and lowering tables, ≈ 0.3–0.4 s of
CPU, once per process, at the first call of any kernel. A kernel loaded from the cache is
machine code that is neither typed nor lowered again, so it needs none of that: only
numba's runtime (NRT, which arrays made inside a kernel are allocated with) and the
hash-secret symbols that ``numba.cpython.hashing`` gives the linker. `QuickLoadCache` loads
with just those; when the cache misses, numba compiles as always, and its compiler does the
full refresh first. The machine code, and so every result, is the same either way. The
change applies only to robopursuit's kernels, and only while numba's
``Cache.load_overload`` is the method it replaces: a numba release it was checked against
(`CHECKED_NUMBA`) whose method uses the same names; with any other numba the kernels
load as numba loads them (and the test suite fails, asking for the check).

`QuickLoadCache` also compiles each kernel once across processes: on a cache miss it
takes a lock file beside the kernel's cache index (``fcntl.flock``), looks in the cache
again (another process may have just compiled it), and keeps the lock until the kernel
is saved. So the two pool workers of a first ``experiment``, or a test suite's xdist
workers, compile each kernel once between them instead of once each; the second waits
and loads it. A compile that fails releases the lock (`CompileLockRelease`).
"""

from __future__ import annotations

import atexit
import contextlib
import os
import re
import sys
import time
from collections.abc import Callable
from types import FunctionType
from typing import Any

import numba
from numba.core import event
from numba.core.caching import Cache, FunctionCache
from numba.core.dispatcher import Dispatcher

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


#: Compile locks this process holds, by lock-file path → open file (see `QuickLoadCache`).
_HELD_LOCKS: dict[str, Any] = {}


class QuickLoadCache(FunctionCache):
    """numba's on-disk cache of one kernel, loading without the compiler's set-up, and
    compiled by one process at a time (see the module docstring).

    numba's `Cache.load_overload` is ``target_context.refresh()`` followed by this method's
    body; the refresh is what a compile needs, and a compile (a cache miss) still does it.
    """

    def load_overload(self, sig: Any, target_context: Any) -> Any:
        """Load the cached kernel of signature `sig`; on a miss, wait for this kernel's
        compile lock and look again (None: compile it now, holding the lock)."""
        from numba.core.runtime import rtsys

        rtsys.initialize(target_context)  # once per process; what the machine code calls
        import numba.cpython.hashing  # noqa: F401  (adds its hash-secret linker symbols)

        with self._guard_against_spurious_io_errors():
            loaded = self._load_overload(sig, target_context)
        if loaded is not None or not self._enabled or not self._take_lock():
            return loaded
        with self._guard_against_spurious_io_errors():
            loaded = self._load_overload(sig, target_context)  # compiled while we waited?
        if loaded is not None:
            self.release_lock()
        return loaded

    def save_overload(self, sig: Any, data: Any) -> None:
        """Save the compiled kernel, then let other processes load it."""
        try:
            super().save_overload(sig, data)
        finally:
            self.release_lock()

    def _lock_path(self) -> str:
        return os.path.join(self._cache_path, f"{self._cache_file._index_name}.lock")

    def _take_lock(self) -> bool:
        """Wait for and take this kernel's compile lock; False when there is none to take
        (held by this process already, no fcntl, a cache folder that cannot be written)."""
        path = self._lock_path()
        if path in _HELD_LOCKS:  # a compile of this kernel in this process: no deadlock
            return False
        try:
            import fcntl

            os.makedirs(self._cache_path, exist_ok=True)
            f = open(path, "a")  # noqa: SIM115 - held open until the kernel is saved
        except (ImportError, OSError):
            return False
        try:
            fcntl.flock(f, fcntl.LOCK_EX)
        except OSError:
            f.close()
            return False
        _HELD_LOCKS[path] = f
        return True

    def release_lock(self) -> None:
        """Release this kernel's compile lock, if this process holds it."""
        f = _HELD_LOCKS.pop(self._lock_path(), None)
        if f is not None:
            f.close()  # closing the file releases its flock


class CompileLockRelease(event.Listener):
    """Releases a kernel's compile lock when its compile fails (no save follows)."""

    def on_start(self, ev: event.Event) -> None:
        pass

    def on_end(self, ev: event.Event) -> None:
        # The exception of a failed compile (None when it succeeded; numba 0.68's
        # `Event.is_failed` reads it the wrong way round, so it is read directly).
        if getattr(ev, "_exc_details", None) is not None:
            cache = getattr((ev.data or {}).get("dispatcher"), "_cache", None)
            if isinstance(cache, QuickLoadCache):
                cache.release_lock()


event.register("numba:compile", CompileLockRelease())


#: The numba releases (major, minor) whose `Cache.load_overload` `QuickLoadCache` has been
#: read against. Measured on 0.68.1 (a process importing the loop and playing 20 steps of
#: `classic` from a warm cache, four runs each): 0.60-0.62 s CPU with it, 0.92-0.99 s
#: without, where numba's refresh imports scipy.linalg. Another release loads the kernels
#: as numba does until its method has been read and its version added here
#: (tests/test_compiling.py fails on such a numba, saying so).
CHECKED_NUMBA: tuple[tuple[int, int], ...] = ((0, 68),)


def _numba_release(version: str) -> tuple[int, int]:
    """(major, minor) of a numba version string (``"0.68.1"`` -> (0, 68))."""
    found = re.match(r"(\d+)\.(\d+)", version)
    return (int(found.group(1)), int(found.group(2))) if found else (0, 0)


#: numba's method that `QuickLoadCache` replaces, recognised by its release and by the
#: names it uses (both: a release can change the body while keeping the names' order).
_KNOWN_LOAD = (_numba_release(numba.__version__) in CHECKED_NUMBA
               and Cache.load_overload.__code__.co_names
               == ("refresh", "_guard_against_spurious_io_errors", "_load_overload"))


def _load_quickly(dispatcher: Dispatcher) -> Dispatcher:
    """Give a cached kernel the `QuickLoadCache` (its cache object keeps its state)."""
    if _KNOWN_LOAD and type(getattr(dispatcher, "_cache", None)) is FunctionCache:
        dispatcher._cache.__class__ = QuickLoadCache
    return dispatcher


def njit(*args: Any, **kwargs: Any) -> Any:
    """numba's `numba.njit` (same arguments), whose cached kernels load quickly."""
    made = numba.njit(*args, **kwargs)
    if args and isinstance(args[0], FunctionType):  # @njit without arguments, or njit(f)
        return _load_quickly(made)

    def decorate(func: Callable[..., Any]) -> Dispatcher:
        return _load_quickly(made(func))

    return decorate


__all__ = ["CHECKED_NUMBA", "NOTICE", "CompileNotice", "QuickLoadCache", "njit"]
