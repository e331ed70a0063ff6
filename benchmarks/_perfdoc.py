"""Write one section of docs/performance.md, leaving the others untouched.

The page is for users: a section's title and text carry no development references (an issue number,
a work session); :func:`update_section` refuses them, and a heading written earlier with one
("## Study runner (issue 4)") is the section it replaces.
"""

from __future__ import annotations

import re
from pathlib import Path

from uqdrill.provenance import DEV_REFERENCE, machine, stamp, update_markdown_section

__all__ = ["DOC", "DEV_REFERENCE", "machine", "stamp", "update_section"]

DOC = Path(__file__).resolve().parents[1] / "docs" / "performance.md"
HEADER = "# Performance\n\nMeasured by the scripts in `benchmarks/`; each section is rewritten by its script.\n"


def update_section(title: str, body: str, doc: Path = DOC) -> Path:
    """Replace (or append) the section '## {title}' of docs/performance.md (ValueError on a development
    reference in the title or the text: :data:`uqdrill.provenance.DEV_REFERENCE`)."""
    if doc.exists():  # the same section under its earlier heading, "## <title> (issue N)"
        old = re.compile(rf"^## {re.escape(title)} \(issues? #?\d+\)$", re.M)
        text = doc.read_text()
        if old.search(text):
            doc.write_text(old.sub(lambda _: f"## {title}", text))
    return update_markdown_section(doc, title, body, HEADER)
