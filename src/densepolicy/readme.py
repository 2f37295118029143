"""The README's generated blocks, rewritten in place: `python -m densepolicy.readme`.

    <!-- name:begin --> ... <!-- name:end -->

Each block is the output of one function over committed files, so no number in them is typed by
hand; `tests/test_readme.py` fails when one is stale.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

README = Path("README.md")


def _of_profile(table: str, params: str) -> Callable[[], str]:
    """A block made by `aggregate.<table>(settings, layout)` from one profile's committed files."""

    def block() -> str:
        from . import aggregate
        from .runs import Layout
        from .settings import load_settings

        settings = load_settings(params)
        return getattr(aggregate, table)(settings, Layout.of(settings))

    return block


def _authors() -> str:
    from .authors import markdown

    return markdown()


def _paramcount() -> str:
    from .paramcount import markdown

    return markdown()


BLOCKS: dict[str, Callable[[], str]] = {
    "results-cpu": _of_profile("markdown", "params-cpu.yaml"),
    "evaluation-cost-cpu": _of_profile("evaluation_cost", "params-cpu.yaml"),
    "curve-cpu-plateau": _of_profile("curve_markdown", "params-cpu-plateau.yaml"),
    "authors": _authors,
    "paramcount": _paramcount,
}


def pattern(name: str) -> re.Pattern:
    return re.compile(rf"<!-- {name}:begin -->\n(.*?)<!-- {name}:end -->", re.S)


def regenerate(text: str, names=BLOCKS) -> str:
    for name in names:
        if not pattern(name).search(text):
            raise ValueError(f"{README}: no <!-- {name}:begin --> ... <!-- {name}:end --> block")
        block = f"<!-- {name}:begin -->\n{BLOCKS[name]().strip()}\n<!-- {name}:end -->"
        text = pattern(name).sub(lambda _, block=block: block, text)
    return text


if __name__ == "__main__":
    README.write_text(regenerate(README.read_text()))
    print(f"regenerated {', '.join(BLOCKS)} in {README}")
