"""MkDocs hook: the world-file reference on docs/worlds.md, generated at build time.

The page holds the marker ``<!-- world-schema -->``; this hook replaces it with what
``robopursuit worlds --schema`` prints (`robopursuit.cli.schema_markdown`), so the page
can never drift from the schema the code validates with.
"""

from __future__ import annotations

from typing import Any

MARKER = "<!-- world-schema -->"


def on_page_markdown(markdown: str, page: Any, **kwargs: Any) -> str:
    """Put the generated schema where the marker is (only pages that have one)."""
    if MARKER not in markdown:
        return markdown
    from robopursuit.cli import schema_markdown

    return markdown.replace(MARKER, schema_markdown())
