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


def _of_profile(table: str, params: str, **options) -> Callable[[], str]:
    """A block made by `aggregate.<table>(settings, layout, **options)` from one profile's committed files."""

    def block() -> str:
        from . import aggregate
        from .runs import Layout
        from .settings import load_settings

        settings = load_settings(params)
        return getattr(aggregate, table)(settings, Layout.of(settings), **options)

    return block


def _profile_markdown(path: str) -> Callable[[], str]:
    """A block of one committed profile measurement (`results/<scale>/profile/<device>.json`)."""

    def block() -> str:
        import json

        result = json.loads(Path(path).read_text())
        per_pass = result["explanation"]["ms_per_million_parameters_per_pass"]
        load = ", ".join(f"{x:.1f}" for x in result["load_average_before"][:1] + result["load_average_after"][:1])
        lines = [
            f"`{path}`: {result['device_name']}, {result['torch_threads']} torch thread(s), load average "
            f"{load} (before, after) on {result['cpu_count']} cores, measured {result['measured_at'][:10]}.",
            "",
            "| head (T = 16, batch 1) | parameters | passes (counted) | median ms | p90 ms "
            "| ms per M params per pass | train step, batch " + str(result["settings"]["train_batch"]) + " |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for name, head in result["heads"].items():
            latency, train = head["latency"], head.get("training")
            step = f"{train['train_step_s']:.2f} s" if train else "(same network)"
            lines.append(
                f"| `{name}` | {head['parameters']['total'] / 1e6:.2f}M | {latency['passes_counted']} "
                f"| {latency['median_ms']:.1f} | {latency['p90_ms']:.1f} | {per_pass[name]:.2f} | {step} |"
            )
        lines.append("")
        for name, ratio in result["ratios"].items():
            reported = f" (paper: {ratio['reported']:.2f})" if "reported" in ratio else ""
            lines.append(f"- {name}: {ratio['measured']:.2f}{reported}")
        return "\n".join(lines)

    return block


def _authors() -> str:
    from .authors import markdown

    return markdown()


def _paramcount() -> str:
    from .paramcount import markdown

    return markdown()


BLOCKS: dict[str, Callable[[], str]] = {
    "curve-quick": _of_profile("curve_markdown", "params.yaml", main_grid_only=True),
    "results-cpu": _of_profile("markdown", "params-cpu.yaml"),
    "evaluation-cost-cpu": _of_profile("evaluation_cost", "params-cpu.yaml"),
    "curve-cpu-plateau": _of_profile("curve_markdown", "params-cpu-plateau.yaml"),
    "results-cpu-ourobs": _of_profile("markdown", "params-cpu-ourobs.yaml"),
    "curve-cpu-ourobs": _of_profile("curve_markdown", "params-cpu-ourobs.yaml"),
    "profile-quick": _profile_markdown("results/quick/profile/amd-epyc.json"),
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
