"""Files that are never half-written: a JSON object read with an error that names the file,
and JSON written atomically (a temporary file, then a rename). Run directories, job
results and weights are written through here.
"""

from __future__ import annotations

import json
import os
import secrets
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


def write_json_atomic(path: str | Path, data: Any) -> None:
    """Write JSON to `path` so that readers see the old file or the new one, never half.

    The file gets the mode any file of the run directory gets (0666 less the umask, so
    readable by the group like the CSVs), not `tempfile.mkstemp`'s private 0600.
    Non-finite floats are written as null: NaN and Infinity are not JSON.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(strict_json(data), indent=1, allow_nan=False) + "\n"
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


__all__ = ["read_json_object", "write_json_atomic"]
