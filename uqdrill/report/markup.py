"""The report's shared HTML pieces: the stylesheet, escaping, number formats, tables and figures.

Every HTML section of the report (:mod:`~uqdrill.report.html`, :mod:`~uqdrill.report.optimisation`,
:mod:`~uqdrill.report.sensitivity`) is built from these, so a table or a figure looks the same
in each and a value is escaped one way.
"""

from __future__ import annotations

import base64
import html
import math
from typing import Any, Mapping

__all__ = ["CSS", "esc", "fmt", "pct", "img", "table", "figures"]

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em auto;max-width:1150px;
color:#222;line-height:1.4;padding:0 1em}
h1{font-size:1.6em;margin-bottom:0.2em}h2{border-bottom:1px solid #ccc;padding-bottom:0.2em;margin-top:1.8em}
table{border-collapse:collapse;margin:0.6em 0;font-size:0.9em}
td,th{border:1px solid #ddd;padding:3px 7px;text-align:right;vertical-align:top}
th{background:#f3f3f3}td.l,th.l{text-align:left}
.verdict{font-family:ui-monospace,Menlo,Consolas,monospace;font-size:0.92em;margin:0.2em 0}
.warn{color:#a40000}.meta{color:#666;font-size:0.9em}
figure{margin:0.8em 0}img{max-width:100%;border:1px solid #eee}
pre{background:#f7f7f7;padding:0.6em;overflow-x:auto;font-size:0.85em}
.note{background:#fff8e1;border-left:4px solid #f0b400;padding:0.5em 0.8em}
table.answer td.mean{font-weight:bold}.accounting{font-size:1.05em}
section{overflow-x:auto}
"""


def esc(x: Any) -> str:
    """``x`` as HTML text."""
    return html.escape(str(x))


def fmt(x: Any, nd: int = 4) -> str:
    """A value for a table cell: ``nd`` significant digits, thousands separated, – for None and NaN."""
    if x is None:
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return f"{x:,}"
    if isinstance(x, float):
        if math.isnan(x):
            return "–"
        if math.isinf(x):
            return "+∞" if x > 0 else "−∞"
        return f"{x:.{nd}g}"
    return esc(x)


def pct(x: Any) -> str:
    """A fraction as a percentage (3 significant digits), – when missing."""
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{100 * x:.3g} %"


def img(png: bytes | None, alt: str) -> str:
    """A PNG as an inline figure (a data URI); nothing without one."""
    if not png:
        return ""
    b64 = base64.b64encode(png).decode("ascii")
    return f'<figure><img alt="{esc(alt)}" src="data:image/png;base64,{b64}"></figure>'


def table(headers: list[str], rows: list[list[str]], left: int = 1) -> str:
    """A table: ``headers`` escaped, ``rows`` of HTML cells; the first ``left`` columns left-aligned."""
    h = "".join(f'<th class="{"l" if i < left else ""}">{esc(x)}</th>' for i, x in enumerate(headers))
    body = "".join(
        "<tr>" + "".join(f'<td class="{"l" if i < left else ""}">{x}</td>' for i, x in enumerate(r)) + "</tr>"
        for r in rows
    )
    return f"<table><tr>{h}</tr>{body}</table>"


def figures(figs: Mapping[str, bytes | None], kind: str) -> str:
    """One titled figure per quantity (``{name: PNG}``), alt text \"<kind> of <name>\"."""
    if not figs:
        return "<p>Nothing to show.</p>"
    return "".join(f"<h3>{esc(n)}</h3>" + img(p, f"{kind} of {n}") for n, p in figs.items() if p)
