"""Relative links in README.md, docs/*.md and benchmarks/README.md point to files in the repo."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted([ROOT / "README.md", ROOT / "benchmarks" / "README.md", *(ROOT / "docs").glob("*.md")])
#: [text](target) and ![alt](target); the target ends at whitespace or the closing bracket.
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
FENCE = re.compile(r"^```.*?^```", re.DOTALL | re.MULTILINE)
#: Pages the README links to ahead of the feature that brings them (`canopycorr batch`): allowed to
#: be missing until it does.
PENDING: set[str] = set()  # documents linked ahead of the feature that brings them


def relative_targets(text: str) -> list[str]:
    text = FENCE.sub("", text)  # links inside code blocks are not links
    targets = [m.group(1) for m in LINK.finditer(text)]
    return [t for t in targets if not re.match(r"^[a-z][a-z0-9+.-]*:", t) and not t.startswith("#")]


def test_the_link_pattern() -> None:
    text = "see [a](docs/a.md#x), ![p](p.png), [web](https://x.org), [here](#top)\n```\n[no](b.md)\n```"
    assert relative_targets(text) == ["docs/a.md#x", "p.png"]


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_resolve(doc: Path) -> None:
    missing = []
    for target in relative_targets(doc.read_text(encoding="utf-8")):
        path = (doc.parent / target.split("#", 1)[0]).resolve()
        inside = ROOT in path.parents
        if inside and path.relative_to(ROOT).as_posix() in PENDING:
            continue
        if not inside or not path.exists():
            missing.append(target)
    assert not missing, f"{doc.relative_to(ROOT)}: links to no file in the repo: {missing}"
