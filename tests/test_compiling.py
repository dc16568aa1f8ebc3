"""The first-run notice: numba's compile events of robopursuit's kernels, counted and timed."""

from __future__ import annotations

from numba import njit
from numba.core import event

from robopursuit.compiling import NOTICE, CompileNotice


def _kernel_of(module: str):
    def add_one(x: float) -> float:
        return x + 1.0

    add_one.__module__ = module
    return njit(add_one)  # no cache: it compiles on every first call


def test_a_compile_of_a_robopursuit_kernel_is_announced_then_reported(capsys) -> None:
    notice = CompileNotice()
    # The package's own listener steps aside, or it would report this test's kernel at exit.
    event.unregister("numba:compile", NOTICE)
    event.register("numba:compile", notice)
    try:
        assert _kernel_of("robopursuit.some_stage")(1.0) == 2.0
        assert _kernel_of("someone_else")(1.0) == 2.0  # not ours: not counted
    finally:
        event.unregister("numba:compile", notice)
        event.register("numba:compile", NOTICE)
    assert notice.kernels == 1 and notice.seconds > 0
    assert "compiling numba kernels" in capsys.readouterr().err
    notice.report()
    assert "compiled 1 numba kernels in" in capsys.readouterr().err


def test_nothing_compiled_nothing_said(capsys) -> None:
    CompileNotice().report()
    assert capsys.readouterr().err == ""


def test_robopursuits_kernels_load_from_the_cache_without_numbas_compiler_set_up() -> None:
    import numba
    from numba.core.caching import Cache

    from robopursuit.compiling import _KNOWN_LOAD, CHECKED_NUMBA, QuickLoadCache, _numba_release
    from robopursuit.navigation import _hop_counts

    release = _numba_release(numba.__version__)
    assert release in CHECKED_NUMBA, (
        f"numba {numba.__version__} is not a release QuickLoadCache was checked against "
        f"({CHECKED_NUMBA}): read numba's Cache.load_overload (numba/core/caching.py); if "
        "it is still target_context.refresh() and then QuickLoadCache's body, add "
        f"{release} to robopursuit.compiling.CHECKED_NUMBA, else change QuickLoadCache")
    names = Cache.load_overload.__code__.co_names
    assert names == ("refresh", "_guard_against_spurious_io_errors", "_load_overload"), (
        f"numba {numba.__version__}'s Cache.load_overload changed (it uses {names}): check "
        "QuickLoadCache against it")
    assert _KNOWN_LOAD
    assert type(_hop_counts._cache) is QuickLoadCache


def test_a_numba_release_is_read_as_major_and_minor() -> None:
    from robopursuit.compiling import _numba_release

    assert _numba_release("0.68.1") == (0, 68)
    assert _numba_release("0.70.0rc1") == (0, 70)
    assert _numba_release("0.71rc1") == (0, 71)
    assert _numba_release("1.0") == (1, 0)


KERNEL_MODULE = '''
import math

import numpy as np
from robopursuit.compiling import njit

@njit(cache=True)
def arrays(n):
    a = np.empty(n)  # an array made in the kernel: numba's runtime (NRT)
    for i in range(n):
        a[i] = math.sqrt(0.5 * i)
    total = 0.0
    for i in range(n):
        total += a[i]
    return total

@njit(cache=True)
def typed_dict(n):
    d = {}  # hashing, with its hash-secret linker symbols
    for i in range(n):
        d[i] = 2.0 * i
    return len(d) + d[n - 1]
'''

# Whether numba's registries were refreshed is read after the array kernel, which is made
# like robopursuit's kernels (loops over arrays). Loading some kernels imports part of
# numba's implementation modules anyway, whatever the cache class: the cached types name
# them (a typed dict, NumPy's ufuncs or methods such as ``a.sum()``).
PROBE = ("import sys; import quick_kernel as m; print(repr(m.arrays(10))); "
         "print('numba.np.arraymath' in sys.modules); print(repr(m.typed_dict(10)))")


def test_a_warm_cache_loads_without_the_set_up_and_gives_the_same_results(tmp_path) -> None:
    import os
    import subprocess
    import sys

    (tmp_path / "quick_kernel.py").write_text(KERNEL_MODULE, encoding="utf-8")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"),
           "PYTHONPATH": os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")])}

    def probe() -> list[str]:
        done = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True,
                              text=True, timeout=300, check=True)
        return done.stdout.split()

    cold, warm = probe(), probe()
    assert cold[1] == "True"  # compiled: numba's compiler refreshed its registries first
    assert warm[1] == "False"  # loaded from the cache: no refresh
    assert warm[0] == cold[0] and warm[2] == cold[2] == "28.0"  # the same values, every bit
