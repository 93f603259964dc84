"""Plain-text tables for the terminal: a title line, an optional units line, a rule, rows.

Used by the ``reproduce``/``run`` summary table and the sweep tables. Columns are
separated by one space; a cell wider than its column is printed whole (the line gets
longer instead of losing digits); trailing spaces are dropped.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

__all__ = ["Column", "text_table"]


class Column(NamedTuple):
    """One column of a :func:`text_table`.

    Attributes:
        title: the heading.
        width: the column's width in characters.
        cell: the row's text in this column (``str(value)`` is applied).
        unit: the units line's entry, e.g. ``"[mm]"`` (none of a table's columns has one:
            no units line).
        align: ``">"`` (right, numbers) or ``"<"`` (left, names).
    """

    title: str
    width: int
    cell: Callable[[Any], object]
    unit: str = ""
    align: str = ">"


def text_table(columns: Sequence[Column], rows: Sequence[Any]) -> str:
    """The table of ``rows``, one line each, under a heading and a rule as wide as it."""

    def line(texts: Sequence[object]) -> str:
        return " ".join(
            f"{t!s:{c.align}{c.width}s}" for c, t in zip(columns, texts, strict=True)
        ).rstrip()

    head = line([c.title for c in columns])
    lines = [head]
    if any(c.unit for c in columns):
        lines.append(line([c.unit for c in columns]))
    lines.append("-" * len(head))
    lines.extend(line([c.cell(r) for c in columns]) for r in rows)
    return "\n".join(lines)
