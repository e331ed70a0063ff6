"""The user's documentation carries no development references ("issue 12", "issue #4", "other sessions"), and
the generators of its measured sections refuse them."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from uqdrill.provenance import DEV_REFERENCE, update_markdown_section

REPO = Path(__file__).resolve().parents[1]


def test_docs_and_readme_have_no_development_references():
    pages = sorted((REPO / "docs").glob("*.md")) + [REPO / "README.md"]
    assert len(pages) > 5
    found = [f"{p.relative_to(REPO)}:{i}: {m.group(0)!r} in {line.strip()[:120]!r}"
             for p in pages for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
             for m in DEV_REFERENCE.finditer(line)]
    assert not found, "\n".join(found)


@pytest.mark.parametrize("text", ["Study runner (issue 4)", "the acceptance of issue 12", "see issue #7",
                                  "Other sessions were running tests", "the issue's 20 s"])
def test_the_pattern_sees_the_references(text):
    assert DEV_REFERENCE.search(text)


@pytest.mark.parametrize("text", ["a long-lived Python session", "convergence_issue8.json", "issues of the store"])
def test_the_pattern_leaves_user_text_alone(text):
    assert not DEV_REFERENCE.search(text)


def test_generated_sections_refuse_references_and_replace_their_old_heading(tmp_path):
    sys.path.insert(0, str(REPO / "benchmarks"))
    from _perfdoc import update_section

    doc = tmp_path / "performance.md"
    doc.write_text("# Performance\n\n## Study runner (issue 4)\n\nold numbers\n\n## Report\n\nkept\n")
    with pytest.raises(ValueError, match="development reference"):
        update_section("Study runner (issue 4)", "new numbers", doc=doc)
    with pytest.raises(ValueError, match="development reference"):
        update_markdown_section(doc, "Study runner", "as measured before this work")
    update_section("Study runner", "new numbers", doc=doc)
    text = doc.read_text()
    assert text.count("## Study runner") == 1 and "new numbers" in text and "old numbers" not in text
    assert "issue" not in text and "## Report\n\nkept" in text
