"""Stage 0 — the world's errors: a file that cannot be used, and one that may not mean
what its author meant. Every room of `robopursuit.world` raises these."""

from __future__ import annotations


class WorldError(ValueError):
    """A world file that cannot be used, with where and why.

    Attributes:
        path: the file (or "<string>") the problem is in.
        key: dotted location such as ``sensor.range_sigma_m`` (empty for whole-file problems).
        line: 1-based line of the problem, when known.
    """

    def __init__(self, path: str, key: str, message: str, line: int | None = None,
                 column: int | None = None) -> None:
        self.path, self.key, self.line, self.column = path, key, line, column
        self.message = message
        where = path
        if line is not None:
            where += f":{line}" + (f":{column}" if column is not None else "")
        table, _, name = key.rpartition(".")
        location = f" [{table}] {name}" if table else (f" [{key}]" if key else "")
        super().__init__(f"{where}:{location}: {message}" if location else f"{where}: {message}")

    def __reduce__(self) -> tuple[type[WorldError], tuple[object, ...]]:
        # Rebuilt from its parts, so it crosses process boundaries (pool and Ray workers).
        return (type(self), (self.path, self.key, self.message, self.line, self.column))


class WorldWarning(UserWarning):
    """A world that can be played, but maybe not as its author meant (e.g. a pursuer
    walled off from the evader); the CLI prints it as one line on stderr."""
