"""Helpers for tests of user code: a user's module, written into a scratch folder."""

from __future__ import annotations

import itertools
import textwrap
from pathlib import Path

import pytest

_numbers = itertools.count()


def write_module(folder: Path, monkeypatch: pytest.MonkeyPatch, source: str,
                 stem: str = "user_tactics") -> str:
    """Write `source` as a fresh module in `folder`, put the folder on ``sys.path`` and
    return the module's name (new for every call, so no test sees another's module)."""
    name = f"{stem}_{next(_numbers)}_{folder.name.replace('-', '_')}"
    (folder / f"{name}.py").write_text(textwrap.dedent(source), encoding="utf-8")
    monkeypatch.syspath_prepend(str(folder))
    return name
