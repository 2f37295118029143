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


def _results_cpu() -> str:
    from .aggregate import markdown
    from .runs import Layout
    from .settings import load_settings

    settings = load_settings("params-cpu.yaml")
    return markdown(settings, Layout.of(settings))


def _curve_cpu_plateau() -> str:
    from .aggregate import curve_markdown
    from .runs import Layout
    from .settings import load_settings

    settings = load_settings("params-cpu-plateau.yaml")
    return curve_markdown(settings, Layout.of(settings))


def _evaluation_cost_cpu() -> str:
    from .aggregate import evaluation_cost
    from .runs import Layout
    from .settings import load_settings

    settings = load_settings("params-cpu.yaml")
    return evaluation_cost(settings, Layout.of(settings))


def _authors() -> str:
    from .authors import markdown

    return markdown()


def _paramcount() -> str:
    from .paramcount import markdown

    return markdown()


BLOCKS: dict[str, Callable[[], str]] = {
    "results-cpu": _results_cpu,
    "evaluation-cost-cpu": _evaluation_cost_cpu,
    "curve-cpu-plateau": _curve_cpu_plateau,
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
