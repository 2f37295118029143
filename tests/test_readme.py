"""Every generated block of the README is what its generator makes of the committed files."""

from pathlib import Path

import pytest

from densepolicy import readme

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", readme.BLOCKS)
def test_a_generated_block_is_current(name, monkeypatch):
    monkeypatch.chdir(REPO)
    text = (REPO / "README.md").read_text()
    assert readme.pattern(name).search(text), f"README.md lacks the {name} block"
    assert readme.regenerate(text, [name]) == text, (
        f"README's {name} block is stale: run `python -m densepolicy.readme`"
    )


def test_a_missing_block_is_named(tmp_path):
    with pytest.raises(ValueError, match="no <!-- authors:begin -->"):
        readme.regenerate("no blocks here", ["authors"])
