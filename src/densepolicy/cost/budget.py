"""What a profile's grid will cost on this CPU, estimated from a measured profile's committed timings.

    python -m densepolicy.cost.budget params-evidence.yaml --measured params-cpu.yaml

Per run: its epochs times the seconds per epoch that the measured profile's runs of the same variant
and task took (an epoch costs about the same at any batch size or recipe, so a variant that is another's
network under another recipe takes that one's figures), plus its test points times
its episodes times the env steps per episode and CPU seconds per env step (wall time x workers) of
those runs. Where the measured profile has no run of the variant on the task, the variant's cost on
another task is scaled by the 3D Dense cost ratio of the two tasks, and on a task that no measured run
has, the variant's mean over its measured tasks of the same suite (else over all of them) is taken. The
measured runs learned little, so their episodes ran long: the evaluation part is an upper bound for heads
that succeed and stop early.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from statistics import mean

from .. import runtime
from ..envs import suite_of
from ..evaluations import read_evaluation
from ..layout import Layout, Run, grid
from ..params.settings import Settings, load_settings

REFERENCE = "dense-pointcloud"  # the variant whose task-to-task ratio scales a missing cell


def _measured(settings: Settings, layout: Layout) -> dict[tuple[str, str], dict[str, float]]:
    """(variant, task) -> seconds per epoch, env steps per episode, CPU seconds per env step."""
    cells: dict[tuple[str, str], list[tuple[float, float, float]]] = {}
    for run in _timed_runs(grid(settings, layout)):
        epochs = _epoch_seconds(run)
        points = read_evaluation(run)["test_points"]
        timing = json.loads(run.eval_timing.read_text())
        steps = sum(point["env_steps"] for point in points)
        episodes = sum(len(point["successes"]) for point in points)
        cells.setdefault((run.variant, run.task), []).append(
            (mean(epochs), steps / episodes, timing["seconds"] * timing["workers"] / steps)
        )
    keys = ("epoch_s", "steps_per_episode", "cpu_s_per_step")
    return {cell: {key: mean(row[i] for row in rows) for i, key in enumerate(keys)} for cell, rows in cells.items()}


def _cost_of(run: Run, settings: Settings, measured: dict, measured_variants: dict) -> tuple[float, float, str]:
    """(training CPU-hours, evaluation CPU-hours, where the figures come from) of one planned run."""
    variant = settings.variant(run.variant)
    network = (variant.method, variant.modality, variant.head, variant.encoder)
    same_network = [
        name
        for name, other in measured_variants.items()
        if (other.method, other.modality, other.head, other.encoder) == network
    ]
    cell, source = measured.get((run.variant, run.task)), "measured"
    if cell is None and same_network and (same_network[0], run.task) in measured:  # another recipe, one network
        cell, source = measured[same_network[0], run.task], f"measured, as `{same_network[0]}`"
    if cell is None:
        other = next((task for variant, task in measured if variant == run.variant), None)
        if other is None:
            raise ValueError(f"{run.name}: no measured run of {run.variant} to estimate it from")
        if (REFERENCE, run.task) in measured and (REFERENCE, other) in measured:
            ratio = measured[REFERENCE, run.task]["epoch_s"] / measured[REFERENCE, other]["epoch_s"]
            base = measured[run.variant, other]
            cell = {**base, "epoch_s": base["epoch_s"] * ratio}
            source = f"{other} x {REFERENCE}'s {run.task}/{other} ratio {ratio:.2f}"
        else:  # a task no measured run has: the variant's mean over its measured tasks of the task's suite, if any
            tasks = [task for variant, task in measured if variant == run.variant]
            suite = [task for task in tasks if suite_of(task) is suite_of(run.task)]
            cells = [measured[run.variant, task] for task in suite or tasks]
            cell = {key: mean(value[key] for value in cells) for key in cells[0]}
            source = f"the mean of its {len(cells)} measured {suite_of(run.task).name + ' ' if suite else ''}tasks"
    budget = settings.budget(run.extra)
    train = budget.epochs * cell["epoch_s"] / 3600
    steps = len(budget.test_points) * budget.episodes * cell["steps_per_episode"]
    return train, steps * cell["cpu_s_per_step"] / 3600, source


def markdown(
    settings: Settings,
    measured_settings: Settings,
    measured_layout: Layout | None = None,
    layout: Layout | None = None,
    tables: bool = True,
) -> str:
    """Per planned cell: CPU-hours per run and where the figures come from; then the grid's total, and what its
    runs finished so far (in `layout`, the profile's own by default) took against their estimate. Without
    `tables`: only those last two, each its own paragraph."""
    measured = _measured(measured_settings, measured_layout or Layout.of(measured_settings))
    totals: dict[str, list[float]] = {}
    lines = [
        "| variant | task | runs | training CPU-h per run | evaluation CPU-h per run | from |",
        "|---|---|---:|---:|---:|---|",
    ]
    runs = grid(settings, layout or Layout.of(settings))
    for variant, task in dict.fromkeys((run.variant, run.task) for run in runs):
        cell = [run for run in runs if (run.variant, run.task) == (variant, task)]
        train, evaluation, source = _cost_of(cell[0], settings, measured, measured_settings.variants)
        totals.setdefault("training", []).append(train * len(cell))
        totals.setdefault("evaluation", []).append(evaluation * len(cell))
        lines.append(f"| `{variant}` | {task} | {len(cell)} | {train:.2f} | {evaluation:.2f} | {source} |")
    train, evaluation = sum(totals["training"]), sum(totals["evaluation"])
    summary = [
        f"`{settings.scale}`: {len(runs)} runs, {train:.1f} CPU-hours of training and at most {evaluation:.1f} of "
        f"evaluation (one-at-a-time episodes, as measured in `{measured_settings.scale}`): {train + evaluation:.1f} "
        f"CPU-hours, {(train + evaluation) / 2:.1f} hours on 2 cores.",
    ]
    if done := _timed_runs(runs):
        estimate = _estimate(done, settings, measured, measured_settings)
        train, evaluation = (sum(seconds) / 3600 for seconds in zip(*map(_timed, done)))
        summary.append(
            f"Spent so far: {len(done)} of {len(runs)} runs, {train:.1f} hours of training and {evaluation:.1f} of "
            f"evaluation by their own timings (wall time, evaluation's times its workers: a run slowed by other "
            f"jobs counts its waits), against {estimate:.1f} CPU-hours estimated for those runs."
        )
    return "\n".join([*lines, "", *summary]) if tables else "\n\n".join(summary)


def spent(
    settings: Settings, measured_settings: Settings, keep: Callable[[Run], bool] = lambda run: True
) -> dict[str, float | int | None]:
    """Of a profile's planned runs that `keep` selects: how many, how many finished, their estimate in
    CPU-hours (None where no measured run can stand for one), and the CPU-hours the finished ones took by their
    own timings."""
    runs = [run for run in grid(settings, Layout.of(settings)) if keep(run)]
    done = _timed_runs(runs)
    measured = _measured(measured_settings, Layout.of(measured_settings))
    try:
        estimate = _estimate(runs, settings, measured, measured_settings)
    except ValueError:  # a variant that the measured profile never ran
        estimate = None
    return {
        "runs": len(runs), "finished": len(done), "estimate": estimate,
        "spent": sum(sum(_timed(run)) for run in done) / 3600,
    }  # fmt: skip


def _estimate(runs: list[Run], settings: Settings, measured: dict, measured_settings: Settings) -> float:
    """Training plus evaluation CPU-hours estimated for `runs`."""
    return sum(sum(_cost_of(run, settings, measured, measured_settings.variants)[:2]) for run in runs)


def _timed_runs(runs: list[Run]) -> list[Run]:
    """The finished runs among `runs` with both their timings."""
    return [run for run in runs if all(path.is_file() for path in (run.train_timing, run.eval_timing, run.evaluation))]


def _epoch_seconds(run: Run) -> list[float]:
    return [json.loads(line)["seconds"] for line in run.train_timing.read_text().splitlines()]


def _timed(run: Run) -> tuple[float, float]:
    """(training seconds, evaluation seconds times its workers) that a finished run's timings record."""
    evaluation = json.loads(run.eval_timing.read_text())
    return sum(_epoch_seconds(run)), evaluation["seconds"] * evaluation["workers"]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("params", help="the profile to estimate, e.g. params-evidence.yaml")
    parser.add_argument("--measured", default="params-cpu.yaml", help="the profile whose committed timings to use")
    args = parser.parse_args(argv)
    with runtime.one_line_errors():
        print(markdown(load_settings(args.params), load_settings(args.measured)))


if __name__ == "__main__":
    main()
