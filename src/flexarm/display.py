"""How flexarm objects show themselves in a notebook: an HTML table for ``_repr_html_`` (standard library only)."""

from __future__ import annotations

from html import escape
from typing import Any, Sequence

__all__ = ["html_table", "number"]


def number(v: Any, digits: int = 6) -> str:
    """A number to ``digits`` significant digits (other values as text)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return str(v)
    return f"{v:.{digits}g}"


def html_table(title: str, rows: Sequence[Sequence[Any]], header: Sequence[str] | None = None,
               note: str = "") -> str:
    """A small HTML table: a bold title, optional header, rows of cells (numbers to 6 digits), an optional note."""
    out = [f"<div><b>{escape(title)}</b>", "<table>"]
    if header:
        out.append("<tr>" + "".join(f"<th style='text-align:left'>{escape(h)}</th>" for h in header) + "</tr>")
    for row in rows:
        out.append("<tr>" + "".join(f"<td style='text-align:left'>{escape(number(c))}</td>" for c in row) + "</tr>")
    out.append("</table>")
    if note:
        out.append(f"<small>{escape(note)}</small>")
    out.append("</div>")
    return "".join(out)
