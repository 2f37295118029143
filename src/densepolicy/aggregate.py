"""Stage `aggregate`: the per-run evaluations of params.yaml's `train` grid -> the tables the notebooks plot.

    results/<scale>/table_sim.csv   per variant x task: mean and std over seeds of the top-5 success (the
                            paper's Table 1 metric) and of the final success, in percent
    results/<scale>/curves.csv      per run and test point: success and the running top-5 mean so far
                            (the paper's ablation figure)
    results/<scale>/comparison.csv  per task, Dense against each baseline and each ablation variant against
                            Dense: the difference of top-5 success with its 95% bootstrap interval
                            (densepolicy/comparison.py)
    results/<scale>/timings/curves.csv   the same test points against the training hours spent to reach
                            them (from the runs' timings; a timing file, not a DVC output)

Standard deviations are over seeds with ddof 1 (the sample std; one seed has none).

    python -m densepolicy.aggregate --params params-cpu.yaml --markdown

prints the README's table instead: the profile's finished runs so far (each cell says over how many
seeds) beside the paper's Table 1, without writing anything.

    python -m densepolicy.aggregate --params params-cpu.yaml --finished

writes the four files from the finished runs only, for a grid that grows across sessions: the
notebooks then render what is in (`python -m densepolicy.render <notebook> --params ...`), cells with
fewer seeds than the rest say so, and the stage, run by DVC once the grid is complete, takes every run.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

from . import comparison, paper, runtime
from .atomic import replacing
from .config import METHOD_SPECS
from .evaluations import read_evaluation
from .fields import build
from .layout import Layout, Run, grid
from .metrics import top_k_mean
from .params.settings import Budget, Settings, load_settings


def finished(runs: list[Run]) -> list[Run]:
    """The runs whose evaluation exists (evaluate writes eval.json last, after the checkpoints and log)."""
    return [run for run in runs if run.evaluation.is_file()]


def load_evaluations(runs: list[Run]) -> list[dict]:
    """Each run's eval.json, checked against the run (`read_evaluation`)."""
    missing = [run for run in runs if not run.evaluation.is_file()]
    if missing:
        run = missing[0]
        raise FileNotFoundError(
            f"{run.evaluation}: missing; run `dvc repro {run.evaluate_stage}`"
            f" ({len(missing)} of {len(runs)} evaluations missing)"
        )
    return [read_evaluation(run) for run in runs]


def curves(evaluations: list[dict], settings: Settings) -> pd.DataFrame:
    rows, named = [], names(settings)
    for ev in evaluations:
        variant = settings.variant(ev["variant"])
        rates = [point["success_rate"] for point in ev["test_points"]]
        for i, point in enumerate(ev["test_points"]):
            rows.append(
                {
                    "variant": ev["variant"],
                    "method": variant.method,
                    "modality": variant.modality,
                    "name": named[ev["variant"]],
                    "task": ev["task"],
                    "seed": ev["seed"],
                    "test_point": i + 1,
                    "epoch": point["epoch"],
                    "success": 100 * point["success_rate"],
                    "running_top5": 100 * top_k_mean(rates[: i + 1]),
                }
            )
    return pd.DataFrame(rows)


def wallclock_curves(runs: list[Run], curve: pd.DataFrame) -> pd.DataFrame:
    """`curves` rows of the runs with training timings, with the training hours up to each test point."""
    hours = {}
    for run in runs:
        if run.train_timing.is_file():
            seconds = np.cumsum([json.loads(line)["seconds"] for line in run.train_timing.read_text().splitlines()])
            hours[run.variant, run.task, run.seed] = seconds / 3600
    rows = [row for row in curve.to_dict("records") if (row["variant"], row["task"], row["seed"]) in hours]
    for row in rows:
        row["train_hours"] = float(hours[row["variant"], row["task"], row["seed"]][row["epoch"] - 1])
    return pd.DataFrame(rows, columns=[*curve.columns, "train_hours"])


def names(settings: Settings) -> dict[str, str]:
    """Each variant's name in tables and figures (`paper.variant_name`: DP3 by its UNet's width)."""
    out = {}
    for name, variant in settings.variants.items():
        head = build(METHOD_SPECS[variant.method].config, variant.head, f"variants.{name}.head")
        out[name] = paper.variant_name(name, variant.method, variant.modality, getattr(head, "down_dims", None))
    return out


def table(evaluations: list[dict], settings: Settings, to_come: list[Run] = ()) -> pd.DataFrame:
    """Per variant x task, over the seeds evaluated; a cell of `to_come` (the unfinished runs of a grid in
    progress) with none evaluated yet is a row of 0 seeds, at its planned budget, so that the notebooks' tables
    say "not yet" there rather than "not run". Stds are over seeds with ddof 1 (NaN for one seed); `name` is
    the variant's in tables and figures (`names`). Table 1's Avg is drawn from these rows (`plots.sim_table`),
    and its interval is comparison.csv's row of task "Avg"."""
    runs = pd.DataFrame(
        [
            {
                "variant": ev["variant"],
                "task": ev["task"],
                "seed": ev["seed"],
                "top5": 100 * ev["top5_success"],
                "final": 100 * ev["final_success"],
                "episodes": ev["episodes"],
                "epochs": ev["test_points"][-1]["epoch"],
            }
            for ev in evaluations
        ],
        columns=["variant", "task", "seed", "top5", "final", "episodes", "epochs"],  # a grid with none finished
    )
    out = (
        runs.groupby(["variant", "task"], sort=False)
        .agg(
            seeds=("seed", "count"),
            top5_mean=("top5", "mean"),
            top5_std=("top5", lambda x: np.std(x, ddof=1) if len(x) > 1 else np.nan),
            final_mean=("final", "mean"),
            final_std=("final", lambda x: np.std(x, ddof=1) if len(x) > 1 else np.nan),
            episodes=("episodes", "max"),
            epochs=("epochs", "max"),
        )
        .reset_index()
    )
    done = set(zip(out["variant"], out["task"]))
    cells = {(run.variant, run.task): settings.budget(run.extra) for run in to_come}
    waiting = [
        {"variant": variant, "task": task, "seeds": 0, "episodes": budget.episodes, "epochs": budget.epochs}
        for (variant, task), budget in cells.items() if (variant, task) not in done
    ]  # fmt: skip
    out = pd.concat([out, pd.DataFrame(waiting, columns=out.columns)], ignore_index=True) if waiting else out
    named = names(settings)
    out.insert(1, "method", [settings.variant(v).method for v in out["variant"]])
    out.insert(2, "modality", [settings.variant(v).modality for v in out["variant"]])
    out.insert(3, "name", [named[v] for v in out["variant"]])
    out.insert(len(out.columns) - 2, "scale", settings.scale)
    return out.round(2)


def markdown(settings: Settings, layout: Layout) -> str:
    """Top-5 success of the profile's finished runs, mean ± std (ddof 1) over the seeds done, beside Table 1: a
    row per variant (its name where that is not its Table 1 row's, `names`) and a column per task of the grid,
    "not yet" where its runs are still to come, "not in the grid" where it has none (an extra variant's other
    tasks); with more than one task, the Avg over the tasks whose every seed has finished (Table 1's rule,
    `paper.average`) beside the paper's Avg over the same tasks."""
    runs = grid(settings, layout)
    done = finished(runs)
    if not done:
        return f"No run of profile `{settings.scale}` has finished yet."
    frame = table(load_evaluations(done), settings, [run for run in runs if run not in done])
    tasks = list(dict.fromkeys(run.task for run in runs))
    named = names(settings)
    # Each variant's Table 1 row: its own, or the method it is by name (DP3 at DP3's width, dp3-pointcloud).
    rows = {variant: method for method, variant in paper.SIM_ROWS.items()}
    rows |= {variant: name for variant, name in named.items() if variant not in rows and name in paper.TABLE_SIM}
    header = ["variant"] + [
        f"{paper.TASK_COLUMNS.get(task, task)} {side}" for task in tasks for side in ("(ours)", "(paper)")
    ]
    header += ["Avg (ours)", "Avg (paper, same tasks)"] if len(tasks) > 1 else []
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for variant in dict.fromkeys(run.variant for run in runs):
        cells, ran = [], []
        for task in tasks:
            row = frame[(frame["variant"] == variant) & (frame["task"] == task)]
            seeds = 0 if row.empty else int(row.seeds.iloc[0])
            if seeds:
                mean, std = row.top5_mean.iloc[0], row.top5_std.iloc[0]
                ours = f"{mean:.0f}{'' if np.isnan(std) else f' ± {std:.0f}'} ({seeds} seed{'s' * (seeds != 1)})"
                if seeds == len(settings.train.seeds):  # the Avg is over whole cells (comparison's rule)
                    ran.append((task, (mean, std)))
            reported = paper.TABLE_SIM.get(rows.get(variant, ""), {}).get(paper.TASK_COLUMNS.get(task, ""))
            if not seeds:  # a cell of the grid has a row, of 0 seeds while its runs are to come
                ours = "not in the grid" if row.empty else "not yet"
            cells += [ours, "-" if reported is None else f"{reported[0]} ± {reported[1]}"]
        if len(tasks) > 1:
            mean, std = paper.average([cell for _, cell in ran])
            columns = [paper.TASK_COLUMNS.get(task, task) for task, _ in ran]
            same = paper.reported_average(rows.get(variant, ""), columns)
            spread = "" if np.isnan(std) else f" ± {std:.0f}"
            avg = f"{mean:.0f}{spread} ({len(ran)} task{'s' * (len(ran) != 1)})" if ran else "not yet"
            cells += [avg, "-" if same is None else f"{same[0]:.0f} ± {same[1]:.0f}"]
        label = f"`{variant}`" + ("" if named[variant] in (variant, rows.get(variant)) else f" ({named[variant]})")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    note = f"Profile `{settings.scale}`: {budget_note(settings.budget(extra=False))}"
    if settings.train.extra_variants and settings.budget(extra=True) != settings.budget(extra=False):
        note += f"; its extra grid ({', '.join(settings.train.extra_variants)}): {budget_note(settings.budget(True))}"
    note += f"; {len(done)} of {len(runs)} runs finished; ± is the std over seeds (ddof 1)."
    return "\n".join([note, "", *lines])


def budget_note(budget: Budget) -> str:
    return (
        f"{budget.epochs} of the paper's 3000 epochs ({100 * budget.epochs / 3000:.1f}%), {budget.episodes} "
        f"evaluation episodes per test point, test points every {budget.eval_every} epochs ({len(budget.test_points)}; "
        "the top-5 mean is over min(5, that many))"
    )


def write_csv(frame: pd.DataFrame, path: Path) -> None:
    with replacing(path) as tmp:
        frame.to_csv(tmp, index=False)


def curve_markdown(settings: Settings, layout: Layout, main_grid_only: bool = False) -> str:
    """Success (%) at every test point of each finished run (of the main grid only with `main_grid_only`):
    where it plateaus."""
    done = [run for run in finished(grid(settings, layout)) if not (main_grid_only and run.extra)]
    if not done:
        return f"No run of profile `{settings.scale}` has finished yet."
    evaluations = load_evaluations(done)
    epochs = sorted({point["epoch"] for ev in evaluations for point in ev["test_points"]})
    lines = ["| run | " + " | ".join(f"epoch {e}" for e in epochs) + " |", "|" + "---|" * (len(epochs) + 1)]
    for run, ev in zip(done, evaluations):
        rates = {point["epoch"]: f"{100 * point['success_rate']:.0f}" for point in ev["test_points"]}
        lines.append(f"| `{run.name}` | " + " | ".join(rates.get(e, "") for e in epochs) + " |")
    return "\n".join(lines)


PAPER_PROTOCOL_STEPS = 15 * 20 * 200  # DP3's protocol: 15 test points x 20 episodes x at most 200 steps


def evaluation_cost(settings: Settings, layout: Layout) -> str:
    """Measured evaluation cost of the profile's finished runs (their timings), per variant: seconds per
    environment step, and what the paper protocol's at most 60000 steps per run would take at that rate."""
    rows = {}
    for run in finished(grid(settings, layout)):
        if run.eval_timing.is_file():
            steps = sum(point["env_steps"] for point in read_evaluation(run)["test_points"])
            timing = json.loads(run.eval_timing.read_text())
            rows.setdefault(run.variant, []).append((timing["seconds"], steps, timing["workers"]))
    if not rows:
        return f"No run of profile `{settings.scale}` has been evaluated yet."
    lines = [
        "| variant | runs | env steps per run | seconds per env step | paper protocol (60000 steps), hours per run |",
        "|---|---|---|---|---|",
    ]
    for variant, measured in rows.items():
        seconds, steps = sum(m[0] for m in measured), sum(m[1] for m in measured)
        rate = seconds / steps
        lines.append(
            f"| `{variant}` | {len(measured)} | {steps / len(measured):.0f} | {rate:.4f} | "
            f"{rate * PAPER_PROTOCOL_STEPS / 3600:.2f} |"
        )
    workers = sorted({m[2] for measured in rows.values() for m in measured})
    return "\n".join(
        [f"Evaluation workers: {', '.join(map(str, workers))}; rendering, inference and simulation.", "", *lines]
    )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--markdown", action="store_true", help="print the README's table of the finished runs")
    parser.add_argument("--finished", action="store_true", help="aggregate the finished runs only (a grid in progress)")
    args = parser.parse_args(argv)
    runtime.setup()
    with runtime.one_line_errors():
        settings = load_settings(args.params)
        layout = Layout.of(settings)
        if args.markdown:
            print(markdown(settings, layout))
            return
        runs, to_come = grid(settings, layout), []
        if args.finished:
            planned, runs = runs, finished(runs)
            if not runs:
                raise ValueError(f"{layout.results / 'runs'}: no run of profile `{settings.scale}` has finished yet")
            print(f"aggregating the {len(runs)} finished runs of {len(planned)}")
            to_come = [run for run in planned if run not in runs]
        evaluations = load_evaluations(runs)
    write_csv(table(evaluations, settings, to_come), layout.table_sim)
    curve = curves(evaluations, settings)
    write_csv(curve, layout.curves)
    write_csv(wallclock_curves(runs, curve), layout.timings / "curves.csv")
    write_csv(comparison.table(settings, layout), layout.results / "comparison.csv")
    print(pd.read_csv(layout.table_sim).to_string(index=False))


if __name__ == "__main__":
    main()
