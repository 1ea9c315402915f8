"""The tables README.md and docs/ show, filled in from the files `repro figures` writes: never copied by hand.

A document marks each table it shows with the file it comes from, as a path relative to the document:

    <!-- table:../figures/claims.md -->
    | ... the table, written by `repro figures` ... |
    <!-- /table -->

`fill` replaces what is between the markers with the first table of that file (its lines that start with `|`);
`stale_tables` names the blocks that differ from their file (a test runs it on the committed documents).
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from pathlib import Path

MARKER = re.compile(r"(?P<open><!-- table:(?P<source>\S+) -->\n)(?P<body>.*?)(?P<close><!-- /table -->)", re.S)
DOCUMENTS = ("README.md", "docs/*.md")  # the documents `repro figures` fills, relative to where it runs


def table_of(text: str) -> str:
    """The first Markdown table of `text` (its consecutive lines starting with `|`), with a final newline."""
    lines = text.splitlines()
    start = next((i for i, line in enumerate(lines) if line.startswith("|")), None)
    if start is None:
        return ""
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
    return "\n".join(lines[start:end]) + "\n"


def sources(document: Path) -> list[Path]:
    """The files `document`'s tables come from, resolved."""
    text = document.read_text(encoding="utf-8")
    return [(document.parent / m["source"]).resolve() for m in MARKER.finditer(text)]


def fill(document: Path, written: Iterable[Path]) -> int:
    """Fill `document`'s tables whose source is among `written` from those files; returns how many changed."""
    fresh = {Path(p).resolve() for p in written}
    text = document.read_text(encoding="utf-8")
    changed = 0

    def replace(match: re.Match) -> str:
        nonlocal changed
        source = (document.parent / match["source"]).resolve()
        if source not in fresh:
            return match[0]
        body = table_of(source.read_text(encoding="utf-8"))
        changed += body != match["body"]
        return match["open"] + body + match["close"]

    filled = MARKER.sub(replace, text)
    if filled != text:
        document.write_text(filled, encoding="utf-8")
    return changed


def stale_tables(document: Path) -> list[str]:
    """Each of `document`'s tables that differs from (or has no) source file, as `document: source`."""
    text = document.read_text(encoding="utf-8")
    stale = []
    for match in MARKER.finditer(text):
        source = document.parent / match["source"]
        if not source.is_file() or table_of(source.read_text(encoding="utf-8")) != match["body"]:
            stale.append(f"{document}: {match['source']}")
    return stale


def documents(root: Path = Path(".")) -> list[Path]:
    """The documents under `root` that `repro figures` fills (`DOCUMENTS`) and that exist."""
    return [p for pattern in DOCUMENTS for p in sorted(root.glob(pattern)) if p.is_file()]


__all__ = ["DOCUMENTS", "MARKER", "documents", "fill", "sources", "stale_tables", "table_of"]
