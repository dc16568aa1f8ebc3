"""Griffe extension for the API pages: the docstrings' reST simple tables as Markdown.

Several module docstrings (the controller contract, the features, the recording's
entities) lay out a table the reStructuredText way, between two ``=====  =====`` borders.
Markdown has no such tables, so the API pages would show them as one run-on paragraph.
This rewrites each into a Markdown table when the docstrings are loaded; the docstrings
themselves stay as they are.

A row starts on a line whose first column holds text; a line whose first column is blank
continues the row above (so does one that continues an unclosed ````code```` span of
the first column). Cells are split at the first run of two or more spaces; a first cell
wider than its border simply pushes the second one along.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

BORDER = re.compile(r"^(?P<indent>\s*)=+(?:\s+=+)+\s*$")


def _cells(line: str, second_column: int) -> tuple[str, str]:
    """The first and second cell of a table line (the second takes the rest)."""
    stripped = line.strip()
    if not stripped:
        return "", ""
    if len(line) - len(line.lstrip()) >= second_column:
        return "", stripped
    parts = re.split(r"\s{2,}", stripped, maxsplit=1)
    return parts[0], parts[1] if len(parts) > 1 else ""


def _markdown(rows: list[list[str]]) -> list[str]:
    def cell(text: str) -> str:
        return text.replace("|", "\\|")

    out = ["| | |", "|---|---|"]
    out += [f"| {cell(a)} | {cell(b)} |" for a, b in rows]
    return out


def convert(text: str) -> str:
    """`text` with every two-column reST simple table turned into a Markdown table."""
    lines = text.split("\n")
    out: list[str] = []
    k = 0
    while k < len(lines):
        top = BORDER.match(lines[k])
        end = next((j for j in range(k + 1, len(lines)) if BORDER.match(lines[j])), None)
        spans = lines[k].split() if top else []
        if not top or end is None or len(spans) != 2:
            out.append(lines[k])
            k += 1
            continue
        second_column = lines[k].index("=", len(top.group("indent")) + len(spans[0]))
        rows: list[list[str]] = []
        for line in lines[k + 1:end]:
            first, second = _cells(line, second_column)
            if not first and not second:
                continue
            unclosed = bool(rows) and rows[-1][0].count("``") % 2 == 1
            if rows and (not first or unclosed):
                rows[-1][0] = f"{rows[-1][0]} {first}".strip()
                rows[-1][1] = f"{rows[-1][1]} {second}".strip()
            else:
                rows.append([first, second])
        out += ["", *_markdown(rows), ""]
        k = end + 1
    return "\n".join(out)


class RstSimpleTables(griffe.Extension):
    """Rewrites reST simple tables in every docstring as it is loaded."""

    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        """Convert the tables of `obj`'s docstring, if it has one."""
        if obj.docstring is not None and "==" in obj.docstring.value:
            obj.docstring.value = convert(obj.docstring.value)
