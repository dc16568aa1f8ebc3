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
