"""Names a package hands on without importing their modules until first used (PEP 562):
what keeps ``import robopursuit`` and the CLI's start quick."""

from __future__ import annotations

import importlib
import importlib.util
import sys
from collections.abc import Callable, Mapping
from typing import Any


def lazy_names(package: str, where: Mapping[str, str], submodules: bool = False
               ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """A package's module-level ``__getattr__`` and ``__dir__``.

    Args:
        package: the package's ``__name__``.
        where: each public name → the module that defines it (a name starting with
            ``.`` is relative to the package); imported on first use, then kept in the
            package's namespace so later lookups do not come here.
        submodules: also give the package's submodules not imported yet
            (``robopursuit.envs`` after ``import robopursuit``).
    """
    def __getattr__(name: str) -> Any:
        if name in where:
            value = getattr(importlib.import_module(where[name], package), name)
            setattr(sys.modules[package], name, value)
            return value
        if (submodules and not name.startswith("_")
                and importlib.util.find_spec(f"{package}.{name}")):
            return importlib.import_module(f"{package}.{name}")
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return sorted({*vars(sys.modules[package]), *where})

    return __getattr__, __dir__
