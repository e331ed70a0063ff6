"""No room over 450 lines (issue 21): every module of uqdrill/ is at most 450 lines long.

The kernel's package uqdrill/physics/integrate/ is checked by tests/dynamics/test_kernel_layout.py
(with its other rules).
"""

from __future__ import annotations

from pathlib import Path

import uqdrill

ROOT = Path(uqdrill.__file__).resolve().parent
MAX_LINES = 450
EXCLUDED_DIRS = ("physics/integrate",)
EXCLUDED_FILES: tuple[str, ...] = ()


def _modules() -> list[tuple[str, Path]]:
    out = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if "__pycache__" in path.parts or rel in EXCLUDED_FILES:
            continue
        if any(rel.startswith(d + "/") for d in EXCLUDED_DIRS):
            continue
        out.append((rel, path))
    return out


def test_the_check_sees_the_modules():
    rels = {rel for rel, _ in _modules()}
    assert {"study/spec.py", "store/reader.py", "physics/params.py", "study/code.py"} <= rels
    assert not any(r.startswith("physics/integrate/") for r in rels)


def test_no_module_is_over_450_lines():
    long = {rel: n for rel, path in _modules() if (n := len(path.read_text().splitlines())) > MAX_LINES}
    assert not long, (f"modules over {MAX_LINES} lines (split them into modules of the same package): "
                      + ", ".join(f"uqdrill/{rel} ({n} lines)" for rel, n in sorted(long.items())))
