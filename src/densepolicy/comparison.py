"""Two variants, task by task: the difference of their top-5 success with a 95% bootstrap interval and a t interval.

    python -m densepolicy.comparison --params params-evidence.yaml --budget 100
    python -m densepolicy.comparison --params params-evidence-ourobs.yaml --against params-evidence.yaml

Within a profile (`table`, which the aggregate stage writes as results/<scale>/comparison.csv), Dense
against each baseline and each ablation variant against Dense; across two profiles (`across`), one
variant's runs against another's, such as one recipe or one observation pipeline against another;
`interaction`, whether a change of profile (DP3's observations to ours) moves one head more than another;
and `against`, both for every variant that two profiles train.

Every run is evaluated on the same starts: episode k of every test point is start k of the task's `eval`
split (k = 0 .. 19), for every seed and head, and eval.json lists a test point's successes in that order. So
the starts are the units a comparison shares: an easy start succeeds at every test point and for both heads,
and outcomes on one start correlate across test points and between heads. The bootstrap resamples them as
such: in each draw one resample of the start indices, applied to every test point, seed and head of the
contrast, rescores each run's test points and so its top-5 mean (DP3's metric); each side's seeds are
resampled within it, both with replacement; the interval is the 2.5 and 97.5 percentiles of the difference of
the two sides' seed means. (Resampling each test point's episodes on their own would treat a run's top-5 as
resting on 100 independent episodes: too narrow where its test points share their starts' luck.) Runs whose
episode counts differ share no starts and are refused. A row says that one side is ahead only where the
interval excludes 0, and "within the spread" otherwise. With one seed per side the interval holds the starts'
spread only, and the row says so.

A contrast planned on more than one task also has a row of task "Avg" (`average`): over the tasks both sides
finished (every planned seed of each), the mean of each side's top-5 seed means beside the paper's Avg over
the same tasks, and the mean of the task differences, its bootstrap interval stratified by task (each task's
starts, a different environment's, and seeds resampled within it, then the task differences averaged in each
draw) and its Welch t interval.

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
from collections import Counter
from collections.abc import Callable

import numpy as np
import pandas as pd
from scipy import stats

from . import paper, runtime
from .evaluations import read_evaluation
from .layout import Layout, Run, grid
from .metrics import TOP_K
from .params.settings import Settings, load_settings

DRAWS = 10_000
NAN = float("nan")


Terms = list[tuple[list, float]]  # (runs, weight): a weighted sum of heads' top-5 seed means, the weights ±1 in a
# difference or a difference of differences, ±1/T in an average over T tasks


def _episodes(strata: list[Terms], names: list[list[str]] | None) -> list[int]:
    """Each stratum's episodes per test point, which every run of it must share: its starts (`split="eval"`,
    k = 0 .. episodes - 1, at every test point of every run) are the units the bootstrap resamples. A ValueError
    naming each term's episode counts where a stratum's runs differ."""
    out = []
    for i, terms in enumerate(strata):
        counts = [sorted({len(point) for run in runs for point in run}) for runs, _ in terms]
        if len({n for term in counts for n in term}) != 1:
            named = names[i] if names else [f"term {j}" for j in range(len(terms))]
            said = ", ".join(f"{name}: {'/'.join(map(str, n))}" for name, n in zip(named, counts))
            raise ValueError(f"episodes per test point differ ({said}): a contrast resamples the starts its runs share")
        out.append(counts[0][0])
    return out


def _term_draws(runs: list, counts: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(draws,) seed means of one head's top-5: each run's test points rescored on the resampled starts
    (`counts`, (draws, episodes): how often each start is drawn), then its seeds resampled."""
    per_run = []
    for run in runs:
        rates = counts @ np.asarray(run, dtype=float).T / counts.shape[1]  # (draws, test points)
        per_run.append(np.sort(rates, 1)[:, ::-1][:, :TOP_K].mean(1))
    per_run = np.stack(per_run)  # (seeds, draws)
    draws = counts.shape[0]
    seeds = rng.integers(0, len(runs), (draws, len(runs)))
    return per_run[seeds, np.arange(draws)[:, None]].mean(1)


def bootstrap_strata(
    strata: list[Terms], draws: int = DRAWS, seed: int = 0, names: list[list[str]] | None = None
) -> tuple[float, float, float]:
    """(the sum over `strata` of each one's weighted sum of its terms' top-5 seed means, its 2.5 and 97.5
    percentiles). In each draw every stratum (a task) resamples its starts once, shared by all its terms, and
    each term its seeds; the strata are independent of one another. `names` (per stratum, per term) name the
    sides in the error where their episodes differ. Seeded: the same runs give the same interval."""
    rng = np.random.default_rng(seed)
    observed, contrast = 0.0, np.zeros(draws)
    for terms, episodes in zip(strata, _episodes(strata, names)):
        counts = rng.multinomial(episodes, np.full(episodes, 1 / episodes), size=draws).astype(float)
        for runs, weight in terms:
            observed += weight * _top5_mean(runs)
            contrast += weight * _term_draws(runs, counts, rng)
    low, high = np.percentile(contrast, [2.5, 97.5])
    return float(observed), float(low), float(high)


def bootstrap_contrast(terms: Terms, draws: int = DRAWS, seed: int = 0) -> tuple[float, float, float]:
    """(the weighted sum of the terms' top-5 seed means, its 2.5 and 97.5 percentiles) on one task, its starts
    shared by every term: a difference of two heads, or a difference of two such differences."""
    return bootstrap_strata([terms], draws, seed)


def bootstrap_difference(ours: list, theirs: list, draws: int = DRAWS, seed: int = 0) -> tuple[float, float, float]:
    """(difference of top-5 seed means, 2.5 and 97.5 percentiles): each argument a list of runs, a run a list
    of test points, a test point its episodes' successes in the order of their starts."""
    return bootstrap_contrast([(ours, 1), (theirs, -1)], draws, seed)


def _top5s(runs: list) -> np.ndarray:
    """Each run's top-5 mean (a fraction), a run a list of test points, a test point its episodes' successes."""
    return np.array([np.sort(np.mean(run, 1))[::-1][:TOP_K].mean() for run in runs])


def _top5_mean(runs: list) -> float:
    return float(_top5s(runs).mean())


def welch_interval(terms: Terms) -> tuple[float, float]:
    """The 95% Welch t interval of the weighted sum of the terms' mean top-5 over seeds, each run one observation
    and each term's seeds independent of the others' (Welch-Satterthwaite's degrees of freedom for a weighted
    sum of independent means: each term's variance weight**2 s**2 / n); NaN with fewer than 2 seeds in a term
    (no spread to estimate), and the sum itself where no term's seeds spread. Like the per-task one, it holds
    the starts fixed: it reads their noise only through the seeds' spread."""
    top5s = [(_top5s(runs), weight) for runs, weight in terms]
    if any(len(a) < 2 for a, _ in top5s):
        return NAN, NAN
    contrast = sum(weight * a.mean() for a, weight in top5s)
    variances = [weight**2 * a.var(ddof=1) / len(a) for a, weight in top5s]
    if sum(variances) == 0:
        return float(contrast), float(contrast)
    dof = sum(variances) ** 2 / sum(v**2 / (len(a) - 1) for v, (a, _) in zip(variances, top5s))
    half = stats.t.ppf(0.975, dof) * np.sqrt(sum(variances))
    return float(contrast - half), float(contrast + half)


def seed_interval(ours: list, theirs: list) -> tuple[float, float]:
    """The 95% Welch t interval of the difference of the two sides' mean top-5 over seeds."""
    return welch_interval([(ours, 1), (theirs, -1)])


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


def _trained(settings: Settings) -> list[str]:
    """The variants a profile trains, main grid first, each once."""
    return list(dict.fromkeys((*settings.train.variants, *settings.train.extra_variants)))


BASELINE_METHODS = ("diffusion", "act")  # the paper's baselines (Table 1); every other method is the Dense family


def contrasts(settings: Settings) -> list[tuple[str, str, str]]:
    """(kind, variant, reference) of each pair of one modality that the profile trains, the difference read
    as variant minus reference: `baseline`, `dense-<modality>` against each baseline (DP3, Diffusion Policy,
    ACT), and `ablation`, each other variant of the Dense family (the paper's ablation: next-token,
    next-chunk; ours: expansion, condition, recipe) against `dense-<modality>`."""
    trained = _trained(settings)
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
    points = read_evaluation(run)["test_points"]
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


COLUMNS = ["kind", "task", "tasks", "variant", "reference", "seeds", "reference_seeds", "top5", "reference_top5",
           "paper_top5", "paper_reference_top5", "difference", "low", "high", "reading", "t_low", "t_high",
           "t_reading"]  # fmt: skip


NOT_YET = dict(difference=NAN, low=NAN, high=NAN, reading="not yet", t_low=NAN, t_high=NAN, t_reading="not yet")


def _intervals(strata: list[Terms], names: list[list[str]], variant: str, reference: str) -> dict:
    """A contrast's columns: its value with the 95% bootstrap (`bootstrap_strata`) and Welch t intervals
    (percent), each with its reading, `variant` ahead where an interval is above 0 and `reference` where it is
    below; `names` name each stratum's terms in the error where their episodes differ."""
    difference, low, high = bootstrap_strata(strata, names=names)
    terms = [term for stratum in strata for term in stratum]
    reading = verdict(low, high, variant, reference)
    if all(len(runs) == 1 for runs, _ in terms):
        reading += " (one seed each: starts only)"
    t_low, t_high = welch_interval(terms)
    t_reading = NO_SEED_SPREAD if np.isnan(t_low) else verdict(t_low, t_high, variant, reference)
    return {
        "difference": 100 * difference, "low": 100 * low, "high": 100 * high, "reading": reading,
        "t_low": 100 * t_low, "t_high": 100 * t_high, "t_reading": t_reading,
    }  # fmt: skip


def _reported(variant: str, reference: str, tasks: list[str]) -> dict:
    """The paper's Table 1 value of each side over `tasks` (its Avg over them where there are several,
    `paper.reported_average`), for a variant that is one of Table 1's rows; NaN otherwise."""
    rows = {ours: method for method, ours in paper.SIM_ROWS.items()}
    columns = [paper.TASK_COLUMNS.get(task, task) for task in tasks]
    reported = [paper.reported_average(rows.get(side, ""), columns) for side in (variant, reference)]
    return dict(zip(("paper_top5", "paper_reference_top5"), (NAN if r is None else r[0] for r in reported)))


def row(kind: str, task: str, variant: str, reference: str, ours: list, theirs: list) -> dict:
    """One comparison (`kind`: baseline, ablation, across profiles): each side's top-5 mean over its
    finished runs (percent, unrounded: a table rounds once; NaN while a side has none) with the paper's
    beside it where Table 1 has both, the difference with its 95% bootstrap interval and Welch t interval,
    each with its reading, once both sides have a run ("not yet" before)."""
    out = dict(kind=kind, task=task, tasks=1, variant=variant, reference=reference, seeds=len(ours),
               reference_seeds=len(theirs))  # fmt: skip
    out |= {
        "top5": 100 * _top5_mean(ours) if ours else NAN,
        "reference_top5": 100 * _top5_mean(theirs) if theirs else NAN,
    } | _reported(variant, reference, [task])
    if not ours or not theirs:
        return out | NOT_YET
    names = [[f"{variant} on {task}", f"{reference} on {task}"]]
    return out | _intervals([[(ours, 1), (theirs, -1)]], names, variant, reference)


def average(kind: str, variant: str, reference: str, sides: dict[str, tuple[list, list]]) -> dict:
    """The `row` of task "Avg": over the tasks of `sides` (task -> (ours, theirs)) that both sides ran, the
    mean of each side's top-5 seed means (`top5`, `reference_top5`), the paper's Avg over those same tasks
    beside them, and the mean of the task differences with its bootstrap interval stratified by task (each
    task's starts and seeds resampled within it, `bootstrap_strata`) and its Welch t interval (the mean as a
    weighted sum of the tasks' independent seed means, `welch_interval`). `tasks` counts the tasks averaged;
    `seeds`, `reference_seeds` are each side's fewest seeds on one of them. "not yet" until one task has both."""
    ran = {task: pair for task, pair in sides.items() if all(pair)}
    out = dict(kind=kind, task=paper.AVG, tasks=len(ran), variant=variant, reference=reference)
    if not ran:
        sides_nan = dict(top5=NAN, reference_top5=NAN, paper_top5=NAN, paper_reference_top5=NAN)
        return out | dict(seeds=0, reference_seeds=0) | sides_nan | NOT_YET
    weight = 1 / len(ran)
    out |= {
        "seeds": min(len(ours) for ours, _ in ran.values()),
        "reference_seeds": min(len(theirs) for _, theirs in ran.values()),
        "top5": 100 * np.mean([_top5_mean(ours) for ours, _ in ran.values()]),
        "reference_top5": 100 * np.mean([_top5_mean(theirs) for _, theirs in ran.values()]),
    } | _reported(variant, reference, list(ran))
    strata = [[(ours, weight), (theirs, -weight)] for ours, theirs in ran.values()]
    names = [[f"{variant} on {task}", f"{reference} on {task}"] for task in ran]
    return out | _intervals(strata, names, variant, reference)


def _frame(settings: Settings, runs: list[Run], keep: Keep = every_test_point, kinds=("baseline", "ablation")):
    """A `row` of each contrast of `kinds` on every task where both sides are planned, from the finished runs
    among `runs`, each scored over the test points it `keep`s; then, for a contrast planned on more than one
    task, its `average` over the tasks that both sides have finished whole."""
    planned = Counter((run.variant, run.task) for run in runs)
    done = finished_successes(runs, keep)
    rows = []
    for kind, variant, reference in (contrast for contrast in contrasts(settings) if contrast[0] in kinds):
        tasks = [task for task in dict.fromkeys(run.task for run in runs)
                 if {(variant, task), (reference, task)} <= planned.keys()]  # fmt: skip
        sides = {task: (done.get((variant, task), []), done.get((reference, task), [])) for task in tasks}
        rows += [row(kind, task, variant, reference, *pair) for task, pair in sides.items()]
        if len(tasks) > 1:
            # Over the tasks whose every planned seed has finished on both sides: a task under way, its seeds
            # still coming in, would pull the Avg towards its first seed and leave the Avg one seed to count.
            whole = {task: (ours, theirs) for task, (ours, theirs) in sides.items()
                     if len(ours) == planned[variant, task] and len(theirs) == planned[reference, task]}  # fmt: skip
            rows.append(average(kind, variant, reference, whole))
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


def _finished(settings: Settings, variant: str, task: str) -> list:
    """The `successes` of one variant's finished runs on one task in one profile."""
    return finished_successes(grid(settings, Layout.of(settings))).get((variant, task), [])


Partners = dict[str, str]  # a variant of one profile -> the variant of another that it is set against


def across(task: str, ours: tuple[Settings, str], theirs: tuple[Settings, str]) -> dict:
    """`row` of variant `ours[1]` in profile `ours[0]` against `theirs[1]` in `theirs[0]` on `task`, each
    named `<scale>/<variant>`."""
    names = f"{ours[0].scale}/{ours[1]}", f"{theirs[0].scale}/{theirs[1]}"
    return row("across profiles", task, *names, _finished(*ours, task), _finished(*theirs, task))


def interaction(
    task: str, variant: str, reference: str, changed: Settings, base: Settings, partners: Partners | None = None
) -> dict:
    """Whether the change from profile `base` to `changed` (DP3's observations to ours, say) moves `variant`
    more than `reference` on `task`: each head's gain, its top-5 seed mean in `changed` minus that of its
    partner in `base` (the same name unless `partners` names another; `top5` and `reference_top5`, percent),
    and the difference of the two gains with its 95% bootstrap and Welch t intervals over the four sides'
    seeds. Reading one head's gain interval beside the other's cannot say this: one can exclude 0 and the
    other not while the gains are within each other's spread. `seeds` counts each head's runs in `changed`;
    "not yet" until all four sides have a run."""
    partner = (partners or {}).get
    a, b = (_finished(changed, v, task) for v in (variant, reference))
    a_base, b_base = (_finished(base, partner(v, v), task) for v in (variant, reference))
    out = dict(kind="interaction", task=task, tasks=1, variant=variant, reference=reference, seeds=len(a),
               reference_seeds=len(b))  # fmt: skip
    out |= {
        "top5": 100 * (_top5_mean(a) - _top5_mean(a_base)) if a and a_base else NAN,
        "reference_top5": 100 * (_top5_mean(b) - _top5_mean(b_base)) if b and b_base else NAN,
        "paper_top5": NAN, "paper_reference_top5": NAN,
    }  # fmt: skip
    if not (a and a_base and b and b_base):
        return out | NOT_YET
    sides = [(changed, variant), (base, partner(variant, variant)), (changed, reference),
             (base, partner(reference, reference))]  # fmt: skip
    names = [f"{profile.scale}/{name} on {task}" for profile, name in sides]
    return out | _intervals([[(a, 1), (a_base, -1), (b, -1), (b_base, 1)]], [names], variant, reference)


def against(ours: Settings, theirs: Settings, partners: Partners | None = None) -> pd.DataFrame:
    """What the change from profile `theirs` to `ours` does: an `across` row of each variant that `ours` trains
    against its partner in `theirs` (the same name unless `partners` names another), on each task where both
    profiles plan the pair; then an `interaction` row of each of `ours`' contrasts whose two variants both
    have a partner there, on each task where all four sides are planned."""
    ours_runs, theirs_runs = (grid(s, Layout.of(s)) for s in (ours, theirs))
    ours_planned, theirs_planned = ({(run.variant, run.task) for run in runs} for runs in (ours_runs, theirs_runs))
    tasks = list(dict.fromkeys(run.task for run in ours_runs))
    named = {variant: (partners or {}).get(variant, variant) for variant in _trained(ours)}
    named = {variant: other for variant, other in named.items() if other in _trained(theirs)}

    def both(variant: str, task: str) -> bool:
        return (variant, task) in ours_planned and (named[variant], task) in theirs_planned

    rows = [across(task, (ours, v), (theirs, other)) for v, other in named.items() for task in tasks if both(v, task)]
    rows += [
        interaction(task, variant, reference, ours, theirs, named)
        for _, variant, reference in contrasts(ours)
        if {variant, reference} <= named.keys()
        for task in tasks
        if both(variant, task) and both(reference, task)
    ]
    return pd.DataFrame(rows, columns=COLUMNS)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--against", metavar="PARAMS", help="also set each variant against another profile's")
    parser.add_argument("--pair", action="append", default=[], metavar="VARIANT=OTHER",
                        help="with --against: VARIANT against its OTHER (default: the same name)")  # fmt: skip
    parser.add_argument("--budget", type=int, metavar="EPOCHS",
                        help="also score each run three ways, the third over the test points up to EPOCHS")  # fmt: skip
    args = parser.parse_args(argv)
    if args.pair and not args.against:
        raise SystemExit("error: --pair needs --against PARAMS: the profile whose variant it names")
    if args.budget is not None and args.budget < 1:
        raise SystemExit(f"error: --budget {args.budget}: expected a whole number of epochs, at least 1")
    with runtime.one_line_errors():
        settings = load_settings(args.params)
        other = load_settings(args.against) if args.against else None
    partners = {}
    for pair in args.pair:
        variant, _, other_variant = pair.partition("=")
        for params, profile, name in ((args.params, settings, variant), (args.against, other, other_variant)):
            if name not in _trained(profile):
                raise SystemExit(
                    f"error: --pair {pair!r}: {params} trains no variant {name!r} (expected VARIANT=OTHER)"
                )
        partners[variant] = other_variant
    from .plots import comparison_table  # the notebooks' table, as the README shows it

    frames = [table(settings, Layout.of(settings))]
    if args.budget is not None:
        frames.append(rescored(settings, Layout.of(settings), args.budget))
    if other is not None:
        frames.append(against(settings, other, partners))
    frame = pd.concat(frames, ignore_index=True)
    if frame.empty:
        print("nothing to compare: no two variants of one modality, and no variant the other profile trains")
    for kind in dict.fromkeys(frame["kind"]):
        print(f"{kind}:", comparison_table(frame, kind).to_string(), sep="\n", end="\n\n")


if __name__ == "__main__":
    main()
