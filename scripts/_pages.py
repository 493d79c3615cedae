"""Blocks of a page written by a script: the text between a begin and an
end marker is replaced, so that a summary table in README.md or docs/ is
always the script's, never typed by hand."""

from __future__ import annotations

from pathlib import Path


def write_between(path: Path, begin: str, end: str, block: str) -> bool:
    """Replace what lies between ``begin`` and ``end`` in ``path`` with
    ``block`` (on lines of its own); a missing file or markers leave it
    as it is. Returns whether it was written."""
    if not path.exists():
        return False
    text = path.read_text()
    a, b = text.find(begin), text.find(end)
    if a < 0 or b < a:
        return False
    path.write_text(text[:a + len(begin)] + "\n" + block + "\n" + text[b:])
    return True
