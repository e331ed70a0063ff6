"""The glossary of a report: each quantity and kept series with its display unit and one line of meaning.

Derived, never typed again: the names are the report's, the units its display units
(:mod:`uqdrill.report.units`), the meanings the model's declarations (:func:`uqdrill.units.meanings` for the drillstring; a custom
model's ``descriptions`` attribute, stored as each variable's ``description``).
"""

from __future__ import annotations

import html
from typing import Any, Mapping

__all__ = ["glossary", "glossary_html"]

_NONE = "no description declared by the model"


def glossary(summary: Mapping[str, Any]) -> list[dict[str, str]]:
    """[{"name", "kind", "units", "stored", "meaning"}] for the report's quantities, then its series."""
    from uqdrill.units import meanings, pretty_unit

    # the model's declarations: the drillstring's physics, or a custom model's ``descriptions`` (stored)
    text = {**(summary.get("descriptions") or {}), **meanings(summary.get("study"))}
    table = summary.get("display_units") or {}
    rows = []
    for kind, names in (("quantity", summary.get("quantities") or {}), ("series", summary.get("series") or {})):
        for name, d in names.items():
            t = table.get(name) or {}
            stored = str(t.get("stored", d.get("units", "")) or "")
            rows.append({"name": name, "kind": kind, "units": pretty_unit(str(t.get("units", stored) or "")),
                         "stored": stored, "meaning": text.get(name, "")})
    return rows


def glossary_html(summary: Mapping[str, Any]) -> str:
    rows = glossary(summary)
    if not rows:
        return ""
    e = html.escape
    body = "".join(
        f"<tr><td class='l'><code>{e(r['name'])}</code></td><td class='l'>{e(r['kind'])}</td>"
        f"<td class='l'>{e(r['units']) or '1'}</td>"
        f"<td class='l'>{e(r['meaning']) or f'<span class=meta>{_NONE}</span>'}</td></tr>" for r in rows)
    return ("<table class='glossary'><tr><th class='l'>name</th><th class='l'>kind</th><th class='l'>unit shown</th>"
            f"<th class='l'>meaning</th></tr>{body}</table>"
            "<p class='meta'>Units as shown in this report; the store keeps the stored units (summary.json: "
            "display_units).</p>")
