"""The documentation is what a person reads: every page of a readable size, and no run of
one paragraph repeated over and over (what a botched scripted edit leaves)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PAGES = sorted([REPO / "README.md", REPO / "CHANGELOG.md", *(REPO / "docs").rglob("*.md")])


def test_every_page_is_of_a_readable_size() -> None:
    sizes = {page.relative_to(REPO).as_posix(): page.stat().st_size for page in PAGES}
    assert sizes and all(size < 1_000_000 for size in sizes.values()), max(
        sizes.items(), key=lambda item: item[1]
    )


def test_no_paragraph_is_repeated_many_times() -> None:
    for page in PAGES:
        paragraphs = [p.strip() for p in page.read_text().split("\n\n") if len(p.strip()) > 80]
        repeated = [(p[:60], n) for p, n in Counter(paragraphs).items() if n > 3]
        assert not repeated, (page.name, repeated[:3])
