"""Every page of docs/ is listed in the README's documentation list and in docs/README.md, and
every page they list exists."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PAGES = sorted(p.name for p in (ROOT / "docs").glob("*.md") if p.name != "README.md")


def _readme_section() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return text.split("## Documentation", 1)[1]


def test_the_readme_lists_every_page():
    listed = set(re.findall(r"`docs/([\w-]+\.md)`", _readme_section()))
    assert listed - {"README.md"} == set(PAGES)
    assert "`docs/README.md`" in _readme_section()


def test_the_docs_index_lists_every_page():
    index = (ROOT / "docs" / "README.md").read_text(encoding="utf-8")
    listed = re.findall(r"\]\(([\w-]+\.md)\)", index)
    assert sorted(listed) == PAGES
    assert len(listed) == len(set(listed))
