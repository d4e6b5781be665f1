"""The repository explains itself: every citation of the project's notes points at a section in docs/."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _tracked() -> list[Path]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return [ROOT / f for f in out.split() if f.endswith((".py", ".md", ".toml", ".yaml"))]


def test_citations_point_at_docs_sections():
    sections = {int(m) for m in re.findall(r"^## (\d+)\.", (ROOT / "docs" / "domain.md").read_text(), re.M)}
    assert sections >= set(range(1, 9))
    assert "data flows one way" in (ROOT / "docs" / "style.md").read_text().lower()
    bad = []
    for f in _tracked():
        text = f.read_text(errors="replace")
        rel = f.relative_to(ROOT)
        if rel.parts[0] != "docs" and re.search(r"(?<![\w/])(DOMAIN|STYLE)\.md", text):
            bad.append(f"{rel}: cites a file outside the repository")
        for n in re.findall(r"docs/domain\.md §(\d+)", text):
            if int(n) not in sections:
                bad.append(f"{rel}: docs/domain.md §{n} does not exist")
    assert not bad, "\n".join(bad)
