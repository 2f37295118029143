"""Dense against its baseline, cell by cell: the difference of top-5 success with a 95% bootstrap interval.

    python -m densepolicy.comparison --params params-cpu.yaml

The interval resamples the seeds of each head, and within each run the episodes of every test point,
both with replacement, and recomputes each run's top-5 mean (DP3's metric) from the resampled test
points; it is the 2.5 and 97.5 percentiles of the difference of the two heads' seed means. A cell
says that one head is ahead only where the interval excludes 0, and "within the spread" otherwise.
With one seed per head the interval holds the episodes' spread only, and the table says so.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from .metrics import TOP_K
from .runs import Layout, Run, grid
from .settings import Settings, load_settings

DRAWS = 10_000


def _run_draws(test_points: list[list[bool]], draws: int, rng: np.random.Generator) -> np.ndarray:
    """(draws,) top-5 means of one run, its episodes resampled within every test point."""
    successes = np.array(test_points, dtype=float)  # (test points, episodes)
    points, episodes = successes.shape
    picks = rng.integers(0, episodes, (draws, points, episodes))
    rates = np.take_along_axis(np.broadcast_to(successes, (draws, points, episodes)), picks, 2).mean(2)
    return np.sort(rates, 1)[:, ::-1][:, :TOP_K].mean(1)


def _head_draws(runs: list[list[list[bool]]], draws: int, rng: np.random.Generator) -> np.ndarray:
    """(draws,) seed means of one head: seeds resampled, and episodes within each run."""
    per_run = np.stack([_run_draws(run, draws, rng) for run in runs])  # (seeds, draws)
    seeds = rng.integers(0, len(runs), (draws, len(runs)))
    return per_run[seeds, np.arange(draws)[:, None]].mean(1)


def bootstrap_difference(ours: list, theirs: list, draws: int = DRAWS, seed: int = 0) -> tuple[float, float, float]:
    """(difference of top-5 seed means, 2.5 and 97.5 percentiles): each argument a list of runs, a run a list
    of test points, a test point its episodes' successes. Seeded: the same runs give the same interval."""
    rng = np.random.default_rng(seed)
    observed = _top5_mean(ours) - _top5_mean(theirs)
    difference = _head_draws(ours, draws, rng) - _head_draws(theirs, draws, rng)
    low, high = np.percentile(difference, [2.5, 97.5])
    return float(observed), float(low), float(high)


def _top5_mean(runs: list) -> float:
    return float(np.mean([np.sort(np.mean(run, 1))[::-1][:TOP_K].mean() for run in runs]))


def verdict(low: float, high: float, ours: str, theirs: str) -> str:
    if low > 0:
        return f"{ours} ahead"
    if high < 0:
        return f"{theirs} ahead"
    return "within the spread"


def pairs(settings: Settings) -> list[tuple[str, str]]:
    """(Dense variant, its diffusion baseline) of one modality, where the profile trains both."""
    trained = (*settings.train.variants, *settings.train.extra_variants)
    return [
        (name, baseline)
        for name in trained
        if settings.variant(name).method == "dense"
        for baseline in trained
        if settings.variant(baseline).method == "diffusion"
        and settings.variant(baseline).modality == settings.variant(name).modality
        and name == f"dense-{settings.variant(name).modality}"
    ]


def _successes(run: Run) -> list[list[bool]] | None:
    if not run.evaluation.is_file():
        return None
    return [point["successes"] for point in json.loads(run.evaluation.read_text())["test_points"]]


def markdown(settings: Settings, layout: Layout) -> str:
    """Per pair and task: each head's top-5 (mean over its finished seeds), the difference with its 95%
    interval, and what the interval allows one to say."""
    runs = grid(settings, layout)
    lines = [
        "| task | Dense variant | baseline | seeds | Dense top-5 | baseline top-5 | difference [95% interval] "
        "| reading |",
        "|---|---|---|---|---:|---:|---|---|",
    ]
    for ours, theirs in pairs(settings):
        tasks = dict.fromkeys(run.task for run in runs if run.variant in (ours, theirs))
        for task in tasks:
            a = [s for run in runs if (run.variant, run.task) == (ours, task) if (s := _successes(run))]
            b = [s for run in runs if (run.variant, run.task) == (theirs, task) if (s := _successes(run))]
            if not a or not b:
                lines.append(f"| {task} | `{ours}` | `{theirs}` | {len(a)} / {len(b)} | not yet | not yet | | |")
                continue
            difference, low, high = bootstrap_difference(a, b)
            spread = " (one seed each: episodes only)" if len(a) == len(b) == 1 else ""
            lines.append(
                f"| {task} | `{ours}` | `{theirs}` | {len(a)} / {len(b)} | {100 * _top5_mean(a):.0f} | "
                f"{100 * _top5_mean(b):.0f} | {100 * difference:+.0f} [{100 * low:+.0f}, {100 * high:+.0f}] | "
                f"{verdict(low, high, 'Dense', 'baseline')}{spread} |"
            )
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--params", default="params.yaml")
    args = parser.parse_args(argv)
    try:
        settings = load_settings(args.params)
    except (ValueError, FileNotFoundError) as error:
        raise SystemExit(f"error: {error}") from None
    print(markdown(settings, Layout.of(settings)))


if __name__ == "__main__":
    main()
