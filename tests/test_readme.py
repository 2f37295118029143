"""README.md and docs/: every generated block is what its generator makes of the committed files, and
every relative link and image points at a file that exists (and, for `page.md#anchor`, at a heading)."""

import re
from pathlib import Path

import pytest

from densepolicy import readme

REPO = Path(__file__).resolve().parents[1]
PAGES = readme.pages(REPO)

# Code is not prose: `[i](x)` in a code block or span is not a link, `# x` in a code block not a heading.
CODE_BLOCK = re.compile(r"```.*?```", re.S)
CODE_SPAN = re.compile(r"`[^`\n]*`")
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
HEADING = re.compile(r"^#{1,6}\s+(.+?)\s*$", re.M)
SCHEME = re.compile(r"[a-z][a-z0-9+.-]*:")


def anchors(page: Path) -> list[str]:
    """The `#fragment` of each heading of a page, as GitHub makes them (a repeated one gains -1, -2, ...)."""
    seen: dict[str, int] = {}
    fragments = []
    for heading in HEADING.findall(CODE_BLOCK.sub("", page.read_text())):
        slug = re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")
        seen[slug] = seen.get(slug, -1) + 1
        fragments.append(slug if seen[slug] == 0 else f"{slug}-{seen[slug]}")
    return fragments


def relative_links(page: Path) -> list[str]:
    """Every link and image target of a page that is not a URL."""
    prose = CODE_SPAN.sub("", CODE_BLOCK.sub("", page.read_text()))
    return [target for target in LINK.findall(prose) if not SCHEME.match(target)]


@pytest.mark.slow
@pytest.mark.parametrize("name", readme.BLOCKS)
def test_a_generated_block_is_current(name, monkeypatch):
    monkeypatch.chdir(REPO)
    holders = [page for page in PAGES if name in readme.names_in(page.read_text())]
    assert holders, f"no page of README.md or docs/ holds the {name} block"
    for page in holders:
        text = page.read_text()
        assert readme.regenerate(text, [name]) == text, (
            f"{page.relative_to(REPO)}: the {name} block is stale: run `python -m densepolicy.readme`"
        )


@pytest.mark.parametrize("page", PAGES, ids=lambda page: str(page.relative_to(REPO)))
def test_no_generated_block_shows_a_missing_number_as_nan(page):
    """A statistic that cannot be computed (a t interval with one seed a side) is said in words, not as nan."""
    for name in readme.names_in(page.read_text()):
        block = readme.pattern(name).search(page.read_text()).group(0)
        assert not re.search(r"\bnan\b", block, re.I), f"{page.relative_to(REPO)}: the {name} block shows nan"


@pytest.mark.parametrize("page", PAGES, ids=lambda page: str(page.relative_to(REPO)))
def test_every_block_in_a_page_has_a_generator(page):
    unknown = [name for name in readme.names_in(page.read_text()) if name not in readme.BLOCKS]
    assert not unknown, f"{page.relative_to(REPO)}: no generator for {unknown}; readme.BLOCKS has them all"


def test_a_missing_block_is_named():
    with pytest.raises(ValueError, match="no <!-- authors:begin -->"):
        readme.regenerate("no blocks here", ["authors"])


def test_an_unknown_block_is_named():
    with pytest.raises(ValueError, match="nonsense:begin -->: no such generated block"):
        readme.regenerate("<!-- nonsense:begin -->\nold\n<!-- nonsense:end -->")


@pytest.mark.parametrize("page", PAGES, ids=lambda page: str(page.relative_to(REPO)))
def test_every_relative_link_resolves(page):
    broken = []
    for target in relative_links(page):
        path, _, fragment = target.partition("#")
        linked = (page.parent / path).resolve() if path else page
        if not linked.exists():
            broken.append(f"{target}: no such file")
        elif fragment and linked.suffix == ".md" and fragment not in anchors(linked):
            broken.append(f"{target}: no heading #{fragment} in {linked.relative_to(REPO)}")
    assert not broken, f"{page.relative_to(REPO)}: " + "; ".join(broken)


def test_the_link_check_sees_links_and_images_but_not_code(tmp_path):
    page = tmp_path / "page.md"
    page.write_text(
        "# The `sweep:` section, a lab's\n\n[a](a.md#x) ![b](../fig/b.png) [web](https://example.org) [c](#y)\n"
        "`[not](code.md)`\n```\n# not a heading [nor](block.md)\n```\n## The `sweep:` section, a lab's\n"
    )
    assert relative_links(page) == ["a.md#x", "../fig/b.png", "#y"]
    assert anchors(page) == ["the-sweep-section-a-labs", "the-sweep-section-a-labs-1"]
