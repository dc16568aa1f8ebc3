"""Shared fixtures: the bundled worlds, a place for scratch world files, and the command
line run in this process (`robopursuit`)."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from robopursuit.world import World, bundled_worlds, load_world

#: The tree under test. Subprocesses (the CLI tests' ``python -m robopursuit``, pool
#: workers) import it too, not an installed copy: the code tested is the code in this
#: tree, and its numba kernels compile once for the whole suite (an installed copy keeps
#: a cache of its own, next to its own files, and would compile them all again).
REPO = Path(__file__).resolve().parent.parent
os.environ["PYTHONPATH"] = os.pathsep.join(
    [str(REPO), *[p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]])


@pytest.fixture(scope="session")
def worlds() -> dict[str, World]:
    """Every bundled world, loaded once."""
    return {name: load_world(path) for name, path in bundled_worlds().items()}


@pytest.fixture(scope="session")
def small(worlds: dict[str, World]) -> World:
    """The quick test maze."""
    return worlds["small"]


@pytest.fixture(autouse=True)
def no_windows(monkeypatch: pytest.MonkeyPatch) -> None:
    """Tests never open a window, display or not: pygame draws with SDL's dummy driver
    (tests of the headless path unset it themselves)."""
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")


@dataclass
class Ran:
    """How a command ended, as a shell would see it."""

    returncode: int
    stdout: str
    stderr: str


Robopursuit = Callable[..., Ran]


@pytest.fixture
def robopursuit(capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch) -> Robopursuit:
    """``robopursuit ARGS`` (optionally in `cwd`): its exit status, stdout and stderr."""

    def run(*args: str, cwd: Path | None = None) -> Ran:
        if cwd is not None:
            monkeypatch.chdir(cwd)
        capsys.readouterr()  # only this command's output
        try:
            from robopursuit.cli import main

            code = main(list(args))
        except SystemExit as exc:  # argparse: bad arguments (2), --help (0)
            code = exc.code if isinstance(exc.code, int) else 1
        out = capsys.readouterr()
        return Ran(code, out.out, out.err)

    return run
