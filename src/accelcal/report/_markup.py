"""The HTML pieces every section of the report is made of: a section, a table, an
embedded figure (escaped text, inline PNG)."""

from __future__ import annotations

import base64
import io
from collections.abc import Mapping, Sequence
from html import escape
from typing import Any

import numpy as np

_DPI = 110


def section(sid: str, title: str, body: str) -> str:
    """A ``<section>`` with its id, an escaped title and `body` (HTML)."""
    return f'<section id="{sid}">\n<h2>{escape(title)}</h2>\n{body}\n</section>'


def img(uri: str, alt: str) -> str:
    """An embedded figure (`uri` from `figure_to_data_uri`) with its escaped alt text."""
    return f'<img class="fig" alt="{escape(alt)}" src="{uri}">'


def table(rows: Sequence[Sequence[str]], head: Sequence[str] | None = None,
          cls: str = "") -> str:
    """A table of escaped cells, with a header row when `head` is given."""
    out = [f'<table class="{cls}">' if cls else "<table>"]
    if head:
        out.append("<thead><tr>" + "".join(f"<th>{escape(h)}</th>" for h in head)
                   + "</tr></thead>")
    out.append("<tbody>")
    for r in rows:
        out.append("<tr>" + "".join(f"<td>{escape(str(c))}</td>" for c in r) + "</tr>")
    out.append("</tbody></table>")
    return "".join(out)


_PNG_LEVEL = 1  # zlib's fastest: a third less time to encode than its default, a fifth more bytes


def figure_to_data_uri(fig: Any) -> str:
    """A matplotlib figure as a ``data:image/png;base64,...`` URI."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI, facecolor="white",
                pil_kwargs={"compress_level": _PNG_LEVEL})
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def fmt(x: float | None) -> str:
    """Three significant digits, or "n/a" for a missing or non-finite value."""
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.3g}"


def params_table(rows: Sequence[tuple[str, Sequence[str], str]],
                 columns: Sequence[str] = ("x", "y", "z"),
                 subheads: Mapping[str, Sequence[str]] | None = None) -> str:
    """The parameters with their 1-sigma: one row per (name, cells, meaning), under the
    `columns`; a row whose name starts with a key of `subheads` gets those column names in
    a row of its own above it (the axis pairs of the misalignment)."""
    head = "".join(f"<th>{escape(c)}</th>" for c in columns)
    body = [f'<table class="params"><thead><tr><th>quantity (± 1 σ)</th>{head}'
            "<th>meaning</th></tr></thead><tbody>"]
    for name, cells, meaning in rows:
        for prefix, sub in (subheads or {}).items():
            if name.startswith(prefix):
                body.append('<tr class="sub"><th></th>'
                            + "".join(f"<th>{escape(c)}</th>" for c in sub) + "<th></th></tr>")
        body.append(f"<tr><th>{escape(name)}</th>"
                    + "".join(f'<td class="num">{escape(c)}</td>' for c in cells)
                    + f'<td class="muted">{escape(meaning)}</td></tr>')
    body.append("</tbody></table>")
    return "".join(body)
