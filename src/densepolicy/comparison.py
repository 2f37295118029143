"""Two variants, task by task: the difference of their top-5 success with a 95% bootstrap interval and a t interval.

    python -m densepolicy.comparison --params params-cpu.yaml

Within a profile (`table`, which the aggregate stage writes as results/<scale>/comparison.csv), Dense
against each baseline and each ablation variant against Dense; across two profiles (`across`), one
variant's runs against another's, such as one recipe or one observation pipeline against another.

The interval resamples the seeds of each side, and within each run the episodes of every test point,
both with replacement, and recomputes each run's top-5 mean (DP3's metric) from the resampled test
points; it is the 2.5 and 97.5 percentiles of the difference of the two sides' seed means. A row
says that one side is ahead only where the interval excludes 0, and "within the spread" otherwise.
With one seed per side the interval holds the episodes' spread only, and the row says so.

With a handful of seeds that interval is narrow: resampling 3 seeds gives their mean 2/3 of the variance
that the seeds' spread estimates, and its percentiles sit near the normal's 2.0 standard errors, where
Student's t with 2 to 4 degrees of freedom (3 seeds a side) has 2.8 to 4.3. So each row also has the Welch t
interval of the same difference (`seed_interval`), each seed's top-5 one observation, with a reading of its
own. Neither interval is always the wider: the t interval reads the episodes' noise only through the seeds'
spread, so where 3 seeds happen to agree it is the narrower one. `claim` states a lead only where both
intervals exclude 0.

`rescored` scores the same runs three ways (`scorings`), so that what the protocol and the budget do to a
difference can be read apart from what the method does.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable

import numpy as np
import pandas as pd
from scipy import stats

from .metrics import TOP_K
from .runs import Layout, Run, grid
from .settings import Settings, load_settings

DRAWS = 10_000
NAN = float("nan")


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


def _top5s(runs: list) -> np.ndarray:
    """Each run's top-5 mean (a fraction), a run a list of test points, a test point its episodes' successes."""
    return np.array([np.sort(np.mean(run, 1))[::-1][:TOP_K].mean() for run in runs])


def _top5_mean(runs: list) -> float:
    return float(_top5s(runs).mean())


def seed_interval(ours: list, theirs: list) -> tuple[float, float]:
    """The 95% Welch t interval of the difference of the two sides' mean top-5 over seeds, each run one
    observation; NaN with fewer than 2 seeds on a side (no spread to estimate), and the difference itself
    where neither side's seeds spread."""
    a, b = _top5s(ours), _top5s(theirs)
    if len(a) < 2 or len(b) < 2:
        return NAN, NAN
    difference = a.mean() - b.mean()
    var_a, var_b = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    if var_a + var_b == 0:
        return float(difference), float(difference)
    dof = (var_a + var_b) ** 2 / (var_a**2 / (len(a) - 1) + var_b**2 / (len(b) - 1))  # Welch-Satterthwaite
    half = stats.t.ppf(0.975, dof) * np.sqrt(var_a + var_b)
    return float(difference - half), float(difference + half)


def verdict(low: float, high: float, ours: str, theirs: str) -> str:
    if low > 0:
        return f"{ours} ahead"
    if high < 0:
        return f"{theirs} ahead"
    return "within the spread"


NO_SEED_SPREAD = "needs 2 seeds a side"  # the t reading of a row with one seed on a side


def claim(r) -> str:
    """What a comparison row allows one to say in words: a lead only where both of its intervals exclude 0 on
    the same side, and a lead that one interval finds and the other does not, named with the one that finds it."""
    if r.t_reading in (r.reading, NO_SEED_SPREAD):
        return r.reading
    if r.reading.startswith("within the spread"):
        return f"{r.t_reading} by the t interval only"
    return f"{r.reading} by the bootstrap only"


BASELINE_METHODS = ("diffusion", "act")  # the paper's baselines (Table 1); every other method is the Dense family


def contrasts(settings: Settings) -> list[tuple[str, str, str]]:
    """(kind, variant, reference) of each pair of one modality that the profile trains, the difference read
    as variant minus reference: `baseline`, `dense-<modality>` against each baseline (DP3, Diffusion Policy,
    ACT), and `ablation`, each other variant of the Dense family (the paper's ablation: next-token,
    next-chunk; ours: expansion, condition, recipe) against `dense-<modality>`."""
    trained = list(dict.fromkeys((*settings.train.variants, *settings.train.extra_variants)))
    out = []
    for name in trained:
        dense = f"dense-{settings.variant(name).modality}"
        if name == dense or dense not in trained:
            continue
        baseline = settings.variant(name).method in BASELINE_METHODS
        out.append(("baseline", dense, name) if baseline else ("ablation", name, dense))
    return out


Keep = Callable[[int, int], bool]  # whether a test point counts, from its epoch and the run's last test point's


def every_test_point(epoch: int, last: int) -> bool:
    return True


def successes(run: Run, keep: Keep = every_test_point) -> list[list[bool]]:
    """Each kept test point's per-episode successes of a finished run (its eval.json)."""
    points = json.loads(run.evaluation.read_text())["test_points"]
    kept = [point["successes"] for point in points if keep(point["epoch"], points[-1]["epoch"])]
    if not kept:
        raise ValueError(f"{run.evaluation}: none of its test points (epochs {[p['epoch'] for p in points]}) is kept")
    return kept


def finished_successes(runs: list[Run], keep: Keep = every_test_point) -> dict[tuple[str, str], list]:
    """The `successes` of the finished runs among `runs` by (variant, task), in the runs' order."""
    out = {}
    for run in runs:
        if run.evaluation.is_file():
            out.setdefault((run.variant, run.task), []).append(successes(run, keep))
    return out


COLUMNS = ["kind", "task", "variant", "reference", "seeds", "reference_seeds", "top5", "reference_top5", "difference",
           "low", "high", "reading", "t_low", "t_high", "t_reading"]  # fmt: skip


def row(kind: str, task: str, variant: str, reference: str, ours: list, theirs: list) -> dict:
    """One comparison (`kind`: baseline, ablation, across profiles): each side's top-5 mean over its
    finished runs (percent, unrounded: a table rounds once; NaN while a side has none), the difference with
    its 95% bootstrap interval and Welch t interval, each with its reading, once both sides have a run ("not
    yet" before)."""
    out = dict(kind=kind, task=task, variant=variant, reference=reference, seeds=len(ours), reference_seeds=len(theirs))
    out |= {
        "top5": 100 * _top5_mean(ours) if ours else NAN,
        "reference_top5": 100 * _top5_mean(theirs) if theirs else NAN,
    }
    if not ours or not theirs:
        return out | dict(
            difference=NAN, low=NAN, high=NAN, reading="not yet", t_low=NAN, t_high=NAN, t_reading="not yet"
        )
    difference, low, high = bootstrap_difference(ours, theirs)
    reading = verdict(low, high, variant, reference)
    if len(ours) == len(theirs) == 1:
        reading += " (one seed each: episodes only)"
    t_low, t_high = seed_interval(ours, theirs)
    t_reading = NO_SEED_SPREAD if np.isnan(t_low) else verdict(t_low, t_high, variant, reference)
    return out | {
        "difference": 100 * difference, "low": 100 * low, "high": 100 * high, "reading": reading,
        "t_low": 100 * t_low, "t_high": 100 * t_high, "t_reading": t_reading,
    }  # fmt: skip


def _frame(settings: Settings, runs: list[Run], keep: Keep = every_test_point, kinds=("baseline", "ablation")):
    """A `row` of each contrast of `kinds` on every task where both sides are planned, from the finished runs
    among `runs`, each scored over the test points it `keep`s."""
    planned = {(run.variant, run.task) for run in runs}
    done = finished_successes(runs, keep)
    rows = [
        row(kind, task, variant, reference, done.get((variant, task), []), done.get((reference, task), []))
        for kind, variant, reference in contrasts(settings)
        if kind in kinds
        for task in dict.fromkeys(run.task for run in runs)
        if {(variant, task), (reference, task)} <= planned
    ]
    return pd.DataFrame(rows, columns=COLUMNS)


def table(settings: Settings, layout: Layout) -> pd.DataFrame:
    """Every contrast of the profile on every task where both sides are planned, from the finished runs."""
    return _frame(settings, grid(settings, layout))


def scorings(budget: int) -> dict[str, Keep]:
    """Three ways to score a run, each the test points its top-5 is taken over: DP3's protocol; the last test
    point alone, the final checkpoint that a protocol without test points would score (against DP3's, it
    shows what taking the best of several checkpoints does); and the test points up to epoch `budget`, where
    a run of `budget` epochs would have stopped (it shows what the longer budget does, though at those epochs
    the longer run's learning rate has not yet decayed as the shorter run's would have)."""
    return {
        "DP3's: top-5 of every test point": every_test_point,
        "the last test point": lambda epoch, last: epoch == last,
        f"top-5 of the test points up to epoch {budget}": lambda epoch, last: epoch <= budget,
    }


def rescored(settings: Settings, layout: Layout, budget: int) -> pd.DataFrame:
    """Dense against each baseline on every task, the same finished runs scored each way of `scorings(budget)`:
    `row`s whose kind is the scoring's name."""
    runs = grid(settings, layout)
    frames = [_frame(settings, runs, keep, ["baseline"]).assign(kind=name) for name, keep in scorings(budget).items()]
    return pd.concat(frames, ignore_index=True)


def across(task: str, ours: tuple[Settings, str], theirs: tuple[Settings, str]) -> dict:
    """`row` of variant `ours[1]` in profile `ours[0]` against `theirs[1]` in `theirs[0]` on `task`, each
    named `<scale>/<variant>`."""

    def side(settings: Settings, variant: str) -> list:
        return finished_successes(grid(settings, Layout.of(settings))).get((variant, task), [])

    names = f"{ours[0].scale}/{ours[1]}", f"{theirs[0].scale}/{theirs[1]}"
    return row("across profiles", task, *names, side(*ours), side(*theirs))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--params", default="params.yaml")
    args = parser.parse_args(argv)
    try:
        settings = load_settings(args.params)
    except (ValueError, FileNotFoundError) as error:
        raise SystemExit(f"error: {error}") from None
    from .plots import comparison_table  # the notebooks' table, as the README shows it

    frame = table(settings, Layout.of(settings))
    for kind in dict.fromkeys(frame["kind"]):
        print(comparison_table(frame, kind).to_string(), end="\n\n")


if __name__ == "__main__":
    main()
