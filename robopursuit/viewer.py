"""The Rerun viewer, as a process: finding the bundled binary, opening a recording in the
native viewer, serving it in the web viewer (and stopping the server with everything it
started), and checking recordings and ports before that.

It imports neither rerun nor the recorder: ``robopursuit view`` starts without them.
`robopursuit.recording` re-exports these names.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from robopursuit.rendering import has_display


class RecordingError(Exception):
    """A recording that cannot be written or opened; the message says why."""


def rerun_command() -> list[str]:
    """How to run the Rerun binary bundled with rerun-sdk.

    Tried in order: the binary inside the ``rerun_cli`` package, ``rerun`` next to the
    Python executable, ``rerun`` on PATH, and ``python -m rerun``. The binary itself comes
    first because the ``rerun`` console script is a Python wrapper that runs it as a
    *child*: stopping the wrapper would leave the viewer running.
    """
    try:
        import rerun_cli  # the wheel's own binary, whatever PATH says

        binary = Path(rerun_cli.__file__).with_name("rerun")
        if binary.is_file() and os.access(binary, os.X_OK):
            return [str(binary)]
    except ImportError:
        pass
    beside = Path(sys.executable).with_name("rerun")
    if beside.is_file() and os.access(beside, os.X_OK):
        return [str(beside)]
    found = shutil.which("rerun")
    if found:
        return [found]
    return [sys.executable, "-m", "rerun"]


def check_recording(path: str | Path) -> Path:
    """The path of a readable Rerun recording, or a `RecordingError` saying what is wrong."""
    p = Path(path)
    if not p.exists():
        raise RecordingError(f"{p}: no such file")
    if not p.is_file():
        raise RecordingError(f"{p}: not a file")
    try:
        with p.open("rb") as f:
            magic = f.read(4)
    except OSError as exc:
        raise RecordingError(f"{p}: cannot read it ({exc.strerror})") from None
    if magic not in (b"RRF2", b"RRF1", b"RRF0"):
        raise RecordingError(f"{p}: not a Rerun recording (.rrd files start with 'RRF2'); "
                             "write one with `robopursuit run --record FILE.rrd`")
    return p


def open_native_viewer(path: str | Path) -> int:
    """Open the recording in the native viewer and wait for it to close; its exit code."""
    return subprocess.call([*rerun_command(), str(check_recording(path))])


def web_viewer_url(web_port: int, grpc_port: int, host: str = "127.0.0.1") -> str:
    """The address at which `serve_web_viewer` shows its recording."""
    proxy = f"rerun%2Bhttp%3A%2F%2F{host}%3A{grpc_port}%2Fproxy"
    return f"http://{host}:{web_port}/?url={proxy}"


@dataclass
class ServedViewer:
    """A web viewer being served: its address and the server process."""

    url: str
    process: subprocess.Popen[bytes]

    def wait(self) -> int:
        """Block until the server stops; its exit code."""
        return self.process.wait()


@contextmanager
def serve_web_viewer(path: str | Path, web_port: int = 9090, grpc_port: int = 9876,
                     bind: str = "127.0.0.1", timeout_s: float = 30.0
                     ) -> Iterator[ServedViewer]:
    """Serve a recording in the web viewer for as long as the context lasts.

    Runs ``rerun --web-viewer --web-viewer-port WEB --port GRPC --bind BIND FILE`` and
    waits until the page answers; the server stops when the context ends.

    Yields:
        The served viewer (`ServedViewer.url` is `web_viewer_url`).

    Raises:
        RecordingError: the file is not a recording, or the server did not come up (for
            instance because a port is taken).
    """
    p = check_recording(path)
    cmd = [*rerun_command(), "--web-viewer", "--web-viewer-port", str(web_port), "--port",
           str(grpc_port), "--bind", bind, str(p)]
    # The server's log goes to a file, not a pipe: a pipe nobody reads would fill and
    # stall the server during a long session.
    log = tempfile.TemporaryFile()  # noqa: SIM115 - lives as long as the child
    # Its own process group, so stopping it also stops anything it started (a wrapper
    # script's binary), and a Ctrl-C meant for us does not reach it first.
    child = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, start_new_session=True,
                             preexec_fn=_die_with_parent if sys.platform == "linux" else None)
    host = "127.0.0.1" if bind in ("0.0.0.0", "::") else bind
    try:
        deadline = time.monotonic() + timeout_s
        while True:
            if child.poll() is not None:
                log.seek(0)
                err = log.read().decode(errors="replace")
                last = [ln for ln in err.splitlines() if ln.strip()][-3:]
                raise RecordingError("the Rerun web viewer stopped (exit code "
                                     f"{child.returncode}): " + " | ".join(last))
            try:
                with urllib.request.urlopen(f"http://{host}:{web_port}/", timeout=1.0):
                    break
            except OSError:
                if time.monotonic() > deadline:
                    raise RecordingError(f"the Rerun web viewer did not answer on port "
                                         f"{web_port} within {timeout_s:g} s") from None
                time.sleep(0.1)
        yield ServedViewer(web_viewer_url(web_port, grpc_port, host), child)
    finally:
        _stop_group(child)
        log.close()


def _die_with_parent() -> None:
    """In the viewer's process, before exec: ask Linux to SIGTERM it when we die.

    The context manager stops the server on every orderly exit; this covers the others
    (robopursuit killed with SIGKILL), which would otherwise leave a web viewer serving,
    and using CPU, with nobody to stop it.
    """
    import ctypes

    pr_set_pdeathsig = 1
    # No prctl here: the orderly stop still applies.
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)


def _stop_group(child: subprocess.Popen[bytes]) -> None:
    """Stop a child started with ``start_new_session`` and everything in its group."""
    for sig, wait_s in ((signal.SIGTERM, 5.0), (signal.SIGKILL, None)):
        try:
            os.killpg(child.pid, sig)
        except ProcessLookupError:
            break
        try:
            child.wait(timeout=wait_s)
            break
        except subprocess.TimeoutExpired:
            continue
    if child.poll() is None:
        child.wait()


def check_ports_free(bind: str, ports: dict[str, int]) -> None:
    """Refuse ports another program listens on, before a server is started on them.

    Without this, a web viewer already serving another recording on the port would answer
    our readiness check, and the address printed would show that recording.

    Args:
        bind: the address the server will bind.
        ports: the ports by the option that sets each (e.g. ``{"--web-port": 9090}``).

    Raises:
        RecordingError: naming the first port that is taken and its option.
    """
    import socket

    for option, port in ports.items():
        with socket.socket(socket.AF_INET6 if ":" in bind else socket.AF_INET,
                           socket.SOCK_STREAM) as s:
            # SO_REUSEADDR: a port left in TIME_WAIT is free; one with a listener is not.
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((bind, port))
            except OSError as exc:
                raise RecordingError(f"port {port} ({option}) on {bind} is taken "
                                     f"({exc.strerror}): another viewer or server uses it; "
                                     f"choose another with {option}") from None


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now (the OS picks it), for a
    viewer's gRPC or web server."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


__all__ = [
    "RecordingError",
    "ServedViewer",
    "check_ports_free",
    "check_recording",
    "free_port",
    "has_display",
    "open_native_viewer",
    "rerun_command",
    "serve_web_viewer",
    "web_viewer_url",
]
