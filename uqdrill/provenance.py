"""Where a number comes from: the machine, the date, and the section of a docs page it is written to.

Scripts in studies/ and benchmarks/ write their measured numbers into docs/ with these helpers,
so every page says on which machine and on which day its numbers were measured.
"""

from __future__ import annotations

import datetime
import os
import platform
import re
from pathlib import Path

__all__ = ["machine", "stamp", "update_markdown_section", "load_average", "DEV_REFERENCE"]


def machine() -> str:
    """CPU model, core count, Python and OS of this machine, in one line."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()} {platform.release()}"


def load_average() -> float | None:
    """The 1-minute load average (None where the OS does not tell)."""
    try:
        return float(os.getloadavg()[0])
    except (OSError, AttributeError):
        return None


def stamp() -> str:
    """'Machine: ... Date: YYYY-MM-DD.' for the head of a measured section."""
    return f"Machine: {machine()}. Date: {datetime.date.today().isoformat()}."


#: development references that a user's page does not carry ("issue 4", "issue #4", "other sessions");
#: generated sections are checked against it, and tests/test_docs.py checks docs/*.md and README.md
DEV_REFERENCE = re.compile(r"\bissues?\s*#\s*\d+|\bissues?\s+\d+|\b(?:other|this|previous|earlier|later|next) "
                           r"sessions?\b|\bthe issue's\b|\bbefore this (?:work|change)\b", re.IGNORECASE)


def update_markdown_section(path: str | Path, title: str, body: str, header: str = "") -> Path:
    """Replace (or append) the section '## {title}' of the markdown file `path`, leaving the others untouched.

    `header` is the text of a new file (the file is created when missing). ValueError when the title or the
    text carries a development reference (:data:`DEV_REFERENCE`): the docs are written for users.
    """
    for what, text in (("title", title), ("text", body)):
        m = DEV_REFERENCE.search(text)
        if m:
            raise ValueError(f"the {what} of the section {title!r} of {Path(path).name} carries a development "
                             f"reference ({m.group(0)!r}): write it for a user")
    path = Path(path)
    text = path.read_text() if path.exists() else header
    section = f"## {title}\n\n{body.strip()}\n\n"
    pattern = re.compile(rf"^## {re.escape(title)}\n.*?(?=^## |\Z)", re.S | re.M)
    if pattern.search(text):
        text = pattern.sub(lambda m: section, text)
    else:
        text = text.rstrip() + "\n\n" + section
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path
