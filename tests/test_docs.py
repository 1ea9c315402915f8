"""The README and docs/: every relative link resolves (files and #anchors), and every table they show is the one the
committed results give (filled in by `repro figures` between markers, never copied by hand)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from repro.plots import documents
from repro.plots.drawing import RunIndex, categorical
from repro.plots.figures import figure_jobs
from repro.results import load_results

ROOT = Path(__file__).resolve().parents[1]
FENCE = re.compile(r"^(```|~~~).*?^\1", re.S | re.M)
INLINE_CODE = re.compile(r"`[^`\n]*`")
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
HTML_LINK = re.compile(r"""\b(?:href|src)\s*=\s*["']([^"']+)["']""")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$", re.M)
EXTERNAL = re.compile(r"^[a-z][a-z0-9+.-]*:", re.I)  # http:, https:, mailto:


def pages(root: Path = ROOT) -> list[Path]:
    """The project's pages: README.md, docs/*.md and the figures' gallery."""
    found = [root / "README.md", *sorted((root / "docs").glob("*.md")), root / "figures" / "README.md"]
    return [p for p in found if p.is_file()]


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped (but - and _), spaces to hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link in a heading anchors by its text
    return re.sub(r"[^\w\- ]", "", text.strip().lower()).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    """Every #anchor of a Markdown page (repeated headings get -1, -2, ... as on GitHub)."""
    seen: dict[str, int] = {}
    found = set()
    for match in HEADING.finditer(FENCE.sub("", page.read_text(encoding="utf-8"))):
        base = slug(match[2])
        count = seen.get(base, 0)
        seen[base] = count + 1
        found.add(base if count == 0 else f"{base}-{count}")
    return found


def links(page: Path) -> list[str]:
    """The link targets of a page, outside code: Markdown links and images, HTML href/src, table markers' sources."""
    text = page.read_text(encoding="utf-8")
    targets = [m["source"] for m in documents.MARKER.finditer(text)]
    prose = INLINE_CODE.sub("", FENCE.sub("", text))
    return targets + LINK.findall(prose) + HTML_LINK.findall(prose)


def broken_links(page: Path) -> list[str]:
    """Each relative link of `page` whose file or #anchor does not exist, as `page: target (why)`."""
    broken = []
    for target in links(page):
        if EXTERNAL.match(target):
            continue
        path, _, anchor = target.partition("#")
        resolved = (page.parent / path).resolve() if path else page
        if not resolved.exists():
            broken.append(f"{page}: {target} (no such file)")
        elif anchor and (resolved.suffix != ".md" or anchor not in anchors(resolved)):
            broken.append(f"{page}: {target} (no such anchor)")
    return broken


def test_every_relative_link_resolves():
    """Every relative link of README.md, docs/*.md and figures/README.md points at a file that exists, and every
    #anchor at a heading of that file."""
    broken = [line for page in pages() for line in broken_links(page)]
    assert not broken, "broken links:\n" + "\n".join(broken)


def test_the_link_checker_finds_broken_links_and_anchors(tmp_path):
    """A missing file and a missing anchor are reported; a good link, an anchor, code and an external URL are not."""
    (tmp_path / "other.md").write_text("# Other page\n\n## `full`, seed 1\n\n## Same\n\n## Same\n")
    page = tmp_path / "page.md"
    page.write_text(
        "# Page\n\n[ok](other.md) [anchor](other.md#full-seed-1) [again](other.md#same-1) [self](#page)\n"
        "[web](https://example.com/x) `[code](missing.md)`\n\n```\n[fenced](missing.md)\n```\n"
        '[gone](missing.md) [bad anchor](other.md#nowhere) <img src="nothing.png">\n'
        "<!-- table:absent.md -->\n| a |\n<!-- /table -->\n"
    )
    assert broken_links(page) == [
        f"{page}: absent.md (no such file)",
        f"{page}: missing.md (no such file)",
        f"{page}: other.md#nowhere (no such anchor)",
        f"{page}: nothing.png (no such file)",
    ]


def test_the_tables_shown_are_their_files():
    """Every table README.md and docs/*.md show between markers is the one in the file `repro figures` wrote."""
    shown = [p for p in documents.documents(ROOT) if documents.MARKER.search(p.read_text(encoding="utf-8"))]
    assert ROOT / "README.md" in shown
    stale = [line for page in shown for line in documents.stale_tables(page)]
    assert not stale, "tables that differ from their file (run `make figures`):\n" + "\n".join(stale)


@pytest.fixture(scope="module")
def committed_results():
    return categorical(load_results(ROOT / "results"))


def test_the_committed_tables_are_what_the_committed_results_give(committed_results):
    """Each table file the documents show (figures/X.md from the default pass, figures/<preset>/X.md from that
    preset's) is what the committed results give now: rendered by the same job `repro figures` runs."""
    figures = ROOT / "figures"
    wanted = sorted({s for page in documents.documents(ROOT) for s in documents.sources(page)})
    assert wanted
    index = RunIndex(committed_results)
    by_preset: dict[str, dict] = {}
    differ = []
    for source in wanted:
        folder = source.parent.relative_to(figures).as_posix()
        preset = "cpu" if folder == "." else folder  # the default pass draws cpu; a subfolder is its preset's pass
        jobs = by_preset.setdefault(preset, {j.name: j for j in figure_jobs(committed_results, preset)})
        job = jobs[source.name]
        if job.draw(index.subset(job.runs)) != source.read_text(encoding="utf-8"):
            differ.append(str(source.relative_to(ROOT)))
    assert not differ, "committed tables that the committed results no longer give (run `make figures`): " + ", ".join(
        differ
    )


def test_a_stale_table_is_found_and_filled(tmp_path):
    """A document whose table differs from its file is reported, and `fill` puts the file's table in its place."""
    (tmp_path / "figures").mkdir()
    source = tmp_path / "figures" / "claims.md"
    source.write_text("# Claims\n\nlead\n\n| a | b |\n|---|---|\n| 1 | 2 |\n\nfootnote\n")
    page = tmp_path / "README.md"
    block = "<!-- table:figures/claims.md -->\n| a | b |\n|---|---|\n| 1 | {} |\n<!-- /table -->\n"
    page.write_text("text\n" + block.format(3) + "more\n")
    assert documents.stale_tables(page) == [f"{page}: figures/claims.md"]
    assert documents.fill(page, [tmp_path / "figures" / "other.md"]) == 0  # not a file this pass wrote
    assert documents.fill(page, [source]) == 1
    assert page.read_text() == "text\n" + block.format(2) + "more\n"
    assert documents.stale_tables(page) == []
