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


@pytest.mark.slow
def test_table_1_as_a_whole_is_drawn_from_the_blocks_cells_and_its_committed_figure_is_current(tmp_path, monkeypatch):
    monkeypatch.chdir(REPO)
    drawn = readme.table1_figure(tmp_path / "table1.png")
    assert drawn.read_bytes() == readme.TABLE1_FIGURE.read_bytes(), (
        f"{readme.TABLE1_FIGURE} is stale: run `python -m densepolicy.readme`"
    )
    cells, _ = readme._table1_cells()
    block = readme.table_cells(readme.made("table1-evidence"))
    assert list(block) == list(cells.columns)  # a row of the block per task, a column of the figure
    assert all(block[task][method.replace("\n", "<br>")] == cells.loc[method, task].replace("\n", "<br>")
               for task in cells.columns for method in cells.index)  # fmt: skip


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


@pytest.mark.slow
@pytest.mark.parametrize("page", [page for page in PAGES if readme.QUOTE.search(page.read_text())], ids=str)
def test_every_quote_in_prose_is_the_cell_it_names(page, monkeypatch):
    monkeypatch.chdir(REPO)
    text = page.read_text()
    assert readme.requote(text) == text, (
        f"{page.relative_to(REPO)}: a quote is stale: run `python -m densepolicy.readme`"
    )


def test_a_quote_names_a_cell_by_row_start_and_header(monkeypatch):
    table = "| | seeds | difference |\n|---|---|---|\n| Hammer: a against b | 3 / 3 | +4 [-2, +9] |\n| Avg of 2 | 3 / 3 | +1 [-1, +3] |"
    monkeypatch.setitem(readme.BLOCKS, "fixture", lambda: table)
    readme.made.cache_clear()
    assert readme.requote("gains <!-- quote:fixture|Avg|difference -->old<!-- /quote -->.") == (
        "gains <!-- quote:fixture|Avg|difference -->+1 [-1, +3]<!-- /quote -->."
    )
    with pytest.raises(ValueError, match="no row of the fixture block starts with 'Reach'; expected one of Hammer"):
        readme.requote("<!-- quote:fixture|Reach|difference --><!-- /quote -->")
    with pytest.raises(ValueError, match="no column 'gain'; expected one of seeds, difference"):
        readme.requote("<!-- quote:fixture|Hammer|gain --><!-- /quote -->")
    readme.made.cache_clear()


def test_a_claim_in_prose_names_each_side_as_tables_do_even_where_one_id_holds_the_other():
    from types import SimpleNamespace

    row = SimpleNamespace(variant="evidence-ourobs/dense-pointcloud", reference="dense-pointcloud",
                          reading="within the spread", t_reading="evidence-ourobs/dense-pointcloud ahead")  # fmt: skip
    names = {"evidence-ourobs/dense-pointcloud": "3D Dense, our observations", "dense-pointcloud": "3D Dense"}
    assert readme._named_claim(row, names) == "3D Dense, our observations ahead by the t interval only"
    row.reading = row.t_reading = "dense-pointcloud ahead"
    assert readme._named_claim(row, names) == "3D Dense ahead"
    assert readme._named_claim(row, {}) == "dense-pointcloud ahead"  # a side without a name keeps its id


def test_typed_numbers_are_those_of_prose_alone():
    page = (
        "Dense reaches 41% at epoch 400, +5 [-2, +11].\n<!-- a:begin -->\n| 7 |\n<!-- a:end -->\n"
        "`make test 3` and\n```\n12\n```\n<!-- quote:b|c|d -->9<!-- /quote --> [x](page-2.md#v3) v3 1.5"
    )
    assert readme.typed_numbers(page) == ["41%", "400", "+5", "-2", "+11", "1.5"]


@pytest.mark.parametrize("page", PAGES, ids=lambda page: str(page.relative_to(REPO)))
def test_no_result_is_typed_in_prose(page):
    """A difference with its interval, or a success rate with its std, is a result: prose quotes it from its
    block, so it cannot go stale (as a ddof change or the shared-start bootstrap would leave it)."""
    typed = readme.typed_results(page.read_text())
    assert not typed, f"{page.relative_to(REPO)}: typed by hand, quote them from their block: {typed}"


def test_a_typed_result_is_found_in_prose_but_not_in_quotes_counts_or_measurements():
    page = (
        "gains +5 [-2, +11] (t [-3, +12]), 31 ± 9; <!-- quote:b|c|d -->+1 [-1, +3]<!-- /quote -->; "
        "4398 [3592, 4412] points; 0.382 ± 0.035 m"
    )
    assert readme.typed_results(page) == ["[-2, +11]", "[-3, +12]", "31 ± 9"]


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


def test_the_package_layout_of_docs_code_names_every_module_and_nothing_else():
    """docs/code.md's map of src/densepolicy/: each top-level module and package an entry, each package's
    modules named in its entry."""
    layout = re.search(r"```\nsrc/densepolicy/\n(.*?)\n\S", (REPO / "docs/code.md").read_text(), re.S).group(1)
    entries: dict[str, str] = {}
    for line in layout.splitlines():
        if re.match(r"  \S", line):
            names = re.match(r"\s+((?:[\w.]+/?\s)+)", line + " ").group(1).split()
            description = line[len(re.match(r"\s+(?:[\w.]+/?\s+)+", line + " ").group(0)) :]
            entries |= dict.fromkeys(names, "")
            last = names[-1]
        entries[last] += " " + (description if re.match(r"  \S", line) else line)
    package = REPO / "src/densepolicy"
    tree = {p.name for p in package.glob("*.py") if p.name != "__init__.py"}
    tree |= {f"{p.name}/" for p in package.iterdir() if p.is_dir() and p.name != "__pycache__"}
    assert set(entries) == tree, (
        f"docs/code.md lacks {sorted(tree - set(entries))}, names {sorted(set(entries) - tree)}"
    )
    for folder in (name for name in tree if name.endswith("/")):
        modules = {p.name for p in (package / folder).glob("*.py") if p.name != "__init__.py"}
        unnamed = sorted(module for module in modules if module not in entries[folder])
        assert not unnamed, f"docs/code.md's {folder} entry does not name {unnamed}"


def test_every_pointer_to_a_docs_page_from_code_resolves():
    """A docs page or section that code, tests, scripts or the Makefile point a reader at exists."""
    import subprocess

    tracked = subprocess.run(
        ["git", "ls-files", "src", "tests", "scripts", "notebooks", "Makefile", "dvc.yaml", ".ci"],
        cwd=REPO, capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    broken, pointers = [], 0
    for name in tracked:
        if name == "tests/test_readme.py" or not (REPO / name).is_file():
            continue
        for page, fragment in re.findall(
            r"\b(docs/[\w/-]+\.md)(?:#([\w-]+))?", (REPO / name).read_text(errors="ignore")
        ):
            pointers += 1
            if not (REPO / page).is_file():
                broken.append(f"{name}: {page}: no such page")
            elif fragment and fragment not in anchors(REPO / page):
                broken.append(f"{name}: {page}#{fragment}: no such heading")
    assert pointers and not broken, "; ".join(broken)
