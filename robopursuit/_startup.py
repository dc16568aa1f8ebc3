"""Start-up of the `robopursuit` command: imported first by the package.

Importing the command line takes a fraction of a second (numpy, the world schema); the
heavy modules (numba, scipy, pymunk, ...) load inside the commands, after `cli.main` has
installed Python's usual handler, so a Ctrl-C there is the command's usual interrupt. When
this import is the command line starting, a Ctrl-C before `main` runs exits with status
130 and one line, like a Ctrl-C later on; as a library, nothing changes.
"""

from __future__ import annotations

import os
import signal
import sys
import threading


def launched_as_cli() -> bool:
    """Whether this import is the start of the `robopursuit` command: the console script,
    or ``python -m robopursuit[.cli]`` (whose argv[0] is "-m" while the package imports)."""
    argv = getattr(sys, "argv", None) or [""]
    return argv[0] == "-m" or os.path.basename(argv[0]) == "robopursuit"


def interrupted_while_starting(signum: int, frame: object) -> None:
    """Ctrl-C before `cli.main` runs (while the CLI imports): exit 130 quietly,
    as `main` does; nothing has been written yet."""
    print("robopursuit: interrupted", file=sys.stderr, flush=True)
    os._exit(130)


if launched_as_cli() and threading.current_thread() is threading.main_thread():
    signal.signal(signal.SIGINT, interrupted_while_starting)  # `cli.main` restores it
