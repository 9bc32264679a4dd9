"""Every relative link and anchor in README.md and docs/ resolves, and the README keeps its first screen:
what it is for, the dashboard image, the two commands, the URL and the requirements in its first 40 lines."""

from __future__ import annotations

import re
from pathlib import Path

from core.paths import REPO

PAGES = [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
FENCE = re.compile(r"^(```|~~~)")


def _prose(text: str) -> str:
    """The page without fenced code blocks and inline code (links there are examples, not links)."""
    out, fenced = [], False
    for line in text.splitlines():
        if FENCE.match(line.strip()):
            fenced = not fenced
            continue
        if not fenced:
            out.append(re.sub(r"`[^`]*`", "", line))
    return "\n".join(out)


def anchors(path: Path) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation dropped, spaces to hyphens, repeats numbered."""
    seen: dict[str, int] = {}
    out = set()
    fenced = False
    for line in path.read_text().splitlines():
        if FENCE.match(line.strip()):
            fenced = not fenced
        if fenced or not line.startswith("#"):
            continue
        title = line.lstrip("#").strip().lower()
        slug = re.sub(r"[^\w\- ]", "", title.replace("`", "")).replace(" ", "-")
        k = seen.get(slug, 0)
        seen[slug] = k + 1
        out.add(slug if k == 0 else f"{slug}-{k}")
    return out


def links(path: Path) -> list[str]:
    return [m.group(1) for m in LINK.finditer(_prose(path.read_text()))]


def test_every_relative_link_and_anchor_resolves():
    bad = []
    for page in PAGES:
        for link in links(page):
            if re.match(r"[a-z]+:", link) or link.startswith("//"):
                continue  # http(s), mailto: not checked offline
            target, _, frag = link.partition("#")
            dest = (page.parent / target).resolve() if target else page
            if not dest.exists():
                bad.append(f"{page.relative_to(REPO)}: {link} (no such file)")
            elif frag and dest.suffix == ".md" and frag not in anchors(dest):
                bad.append(f"{page.relative_to(REPO)}: {link} (no heading #{frag} in {dest.relative_to(REPO)})")
    assert not bad, "broken links:\n" + "\n".join(bad)


def test_anchor_rule_matches_github():
    p = REPO / "docs" / "cli.md"
    assert {"vlalens-sae-train", "vlalens-multiplier-sweep"} <= anchors(p)


def test_readme_first_screen():
    lines = (REPO / "README.md").read_text().splitlines()
    assert len(lines) <= 200, f"README.md has {len(lines)} lines (at most 200)"
    head = "\n".join(lines[:40])
    for must in ("make run", "make test", "http://127.0.0.1:8080", "Python 3.11", "Debian", "libosmesa6", "chromium",
                 "![", "GB"):
        assert must in head, f"README's first 40 lines lack {must!r}"
    assert re.search(r"!\[[^\]]*\]\([^)]*dashboard[^)]*\.(png|jpg)\)", head), "no dashboard image in the first 40 lines"


def test_committed_images_are_small_and_used():
    used = "\n".join(p.read_text() for p in PAGES)
    for img in sorted((REPO / "docs" / "img").glob("*")):
        assert img.stat().st_size <= 200 * 1024, f"{img.relative_to(REPO)}: {img.stat().st_size} bytes (> 200 kB)"
        assert img.name in used, f"{img.relative_to(REPO)} is not shown on any page"
