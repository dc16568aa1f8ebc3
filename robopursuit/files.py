"""Files that are never half-written: a JSON object read with an error that names the file,
and JSON or text written atomically (a temporary file, then a rename). Run directories, job
results and weights are written through here. A write that fails (a full disk, a file-size
limit, a folder made read-only) raises `WriteError` naming the file, after removing the
temporary file: the old file, if any, is left as it was.
"""

from __future__ import annotations

import csv
import io
import json
import os
import secrets
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from robopursuit.stats import strict_json


def read_json_object(path: str | Path, what: str) -> dict[str, Any]:
    """The JSON object in `path`, a `what` (named in errors).

    Raises:
        ValueError: naming the file, for an unreadable file, malformed JSON or not an
            object (a file edited by hand, or from another program).
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: cannot read this {what} ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: not a {what} (expected a JSON object)")
    return data


class WriteError(OSError):
    """A file that could not be written to its end; ``str()`` is one line naming the file
    and the system's reason (errno, strerror and filename are the failed call's)."""

    def __str__(self) -> str:
        return f"{self.filename}: could not be written completely ({self.strerror})"


@contextmanager
def writing(path: str | Path) -> Iterator[None]:
    """Within the block, an `OSError` (which often names no file: ``f.write`` on a full
    disk) becomes a `WriteError` naming `path`."""
    try:
        yield
    except WriteError:
        raise
    except OSError as exc:
        raise WriteError(exc.errno, exc.strerror or str(exc), str(path)) from exc


def write_atomic(path: str | Path, write: Callable[[Path], None]) -> None:
    """``write(tmp)`` to a temporary file beside `path` (same suffix, so a writer that
    goes by it, such as matplotlib's ``savefig``, writes the right format), then rename
    it to `path`: readers see the old file or the new one, never half.

    Raises:
        WriteError: the file could not be written (the temporary file is removed).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
                         f"{path.suffix}")
    try:
        with writing(path):
            path.parent.mkdir(parents=True, exist_ok=True)
            write(tmp)
            os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write `text` (UTF-8) to `path` atomically (`write_atomic`).

    The file gets the mode any file of the run directory gets (0666 less the umask, so
    readable by the group like the CSVs), not `tempfile.mkstemp`'s private 0600.

    Raises:
        WriteError: the file could not be written (the temporary file is removed).
    """
    def write(tmp: Path) -> None:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)

    write_atomic(path, write)


def write_json_atomic(path: str | Path, data: Any) -> None:
    """Write JSON to `path` atomically (`write_text_atomic`). Non-finite floats are
    written as null: NaN and Infinity are not JSON.

    Raises:
        WriteError: the file could not be written.
    """
    write_text_atomic(path, json.dumps(strict_json(data), indent=1, allow_nan=False) + "\n")


def write_csv_atomic(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Write `rows` as a CSV file to `path` atomically (`write_text_atomic`): a header of
    the first row's keys, then one line per row (``\\n`` line ends).

    Args:
        path: the file.
        rows: at least one row; every row has the first row's keys.

    Raises:
        WriteError: the file could not be written.
    """
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(path, buf.getvalue())


__all__ = ["WriteError", "read_json_object", "write_atomic", "write_csv_atomic",
           "write_json_atomic", "write_text_atomic", "writing"]
