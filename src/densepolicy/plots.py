"""Figure helpers shared by the pipeline and the notebooks.

The plotting backend is the caller's: Jupyter's inline one in the notebooks, Agg where an entry
point asks for it (`runtime.setup(plots=True)`).
"""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.ticker import MaxNLocator

from . import paper


def rgb_and_point_cloud(image: np.ndarray, points: np.ndarray, path: str | Path, title: str = "") -> Path:
    """An RGB frame (H, W, 3) next to the world-frame point cloud (N, 3) of the same step, coloured by height."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(9, 4.2))
    ax = fig.add_subplot(1, 2, 1)
    ax.imshow(image)
    ax.set_title(f"RGB {image.shape[1]}x{image.shape[0]}")
    ax.axis("off")
    ax = fig.add_subplot(1, 2, 2, projection="3d")
    dots = ax.scatter(*points.T, c=points[:, 2], cmap="viridis", s=4)
    # Equal axis scales, so that the geometry is not stretched; the view roughly matches the camera's.
    ax.set_box_aspect(np.ptp(points, axis=0))
    ax.view_init(elev=35, azim=-35)
    ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", title=f"point cloud, {len(points)} points")
    fig.colorbar(dots, ax=ax, shrink=0.6, pad=0.12, label="height z (m)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120, metadata=PNG_METADATA)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------------
# The notebooks' loaders and figures. Every figure helper saves a PNG and returns it as an
# IPython Image, so the notebook shows exactly the file it wrote; where its input is missing it
# returns the explanation instead, so a notebook never stops on a traceback.

NOT_RUN = "not run"
NOT_YET = "not yet"  # a cell of a grid still running: its runs are to come
OURS, PAPER = "tab:blue", "0.35"  # ours in colour, the paper's values in grey, dashed or hatched
PAPER_STYLE = dict(color=PAPER, linestyle="--", marker="x")

SIM_ROWS = paper.SIM_ROWS
# Table 1's benchmark that no run here can fill: its object assets and PPO experts are only
# distributed outside the package registries (and it needs SAPIEN).
NOT_REPRODUCIBLE = "DexArt"
DENSE = "dense-pointcloud"
PARADIGMS = {"next_token-pointcloud": "next-token", "next_chunk-pointcloud": "next-chunk", DENSE: "Dense"}
PARADIGM_COLOURS = {"next-token": "C0", "next-chunk": "C1", "Dense": "C2"}  # the same on every panel
DENSE_ABLATIONS = {
    DENSE: "Dense: the profile's default (paper's expansion, concat conditioning, its policy.condition)",
    "dense_linear-pointcloud": "Dense: linear upsampling (authors' code)",
    "dense_cross-pointcloud": "Dense: true cross-attention",
    # The condition form: the cpu and paper profiles default to the authors' flattened token and ablate
    # per-step tokens; the quick profile the other way round.
    "dense_flattened-pointcloud": "Dense: one condition token, flattened over To (the authors')",
    "dense_per_step-pointcloud": "Dense: one condition token per step and key",
    # The recipe: the authors' real-robot training in place of DP3's workspace (the evidence-recipe profile).
    "dense_real_robot-pointcloud": "Dense: the authors' real-robot recipe (lr 3e-4, no EMA, proprio mask 0.3)",
}
# The learning-efficiency figure's rows: the paper's figure is 2D (ACT, DP, Dense); the 3D pair, the one the
# evidence profile trains, is ours beside it, with 3D Dense under the recipe that evidence-recipe trains. A method
# family keeps its colour across rows, panels and figures.
EFFICIENCY_VARIANTS = {
    "2D": {"act-image": "ACT", "diffusion-image": "DP", "dense-image": "Dense"},
    "3D": {
        "diffusion-pointcloud": "DP3", DENSE: "3D Dense", "dense_real_robot-pointcloud": "3D Dense, real-robot recipe",
    },
}  # fmt: skip
EFFICIENCY_COLOURS = {
    "ACT": "C0", "DP": "C1", "Dense": "C2", "DP3": "C1", "3D Dense": "C2", "3D Dense, real-robot recipe": "C4",
}  # fmt: skip
# Profile heads -> labels; dp_small is the UNet whose size matches the paper's DP count.
PROFILE_HEADS = {
    "act": "ACT", "dense": "Dense", "dp_small_10": "DP, 10 steps", "dp_small_20": "DP, 20 steps",
    "dp3_10": "DP3-size UNet, 10 steps", "next_token": "next-token", "next_chunk": "next-chunk",
}  # fmt: skip


def _markdown(text: str):
    from IPython.display import Markdown

    return Markdown(text)


def missing(path: Path, command: str):
    """The message a notebook shows in place of what it cannot make without `path`."""
    return _markdown(f"**Not run: `{path}` not found.** Make it with `{command}`, then rerun this notebook.")


def load_csv(path: str | Path, command: str) -> pd.DataFrame | None:
    """The results table at `path`, or None after showing how to make it."""
    from IPython.display import display

    path = Path(path)
    if not path.is_file():
        display(missing(path, command))
        return None
    return pd.read_csv(path)


def scale_note(frame: pd.DataFrame | None) -> str:
    """What profile made the results (params `scale`), its fraction of the paper's 3000 epochs and its
    episodes per test point, per budget where the variants differ, said plainly: a smoke-scale number is
    not the paper's."""
    if frame is None or frame.empty:
        return "No results yet."
    scales = sorted(frame["scale"].astype(str).unique())
    if scales == ["paper"]:
        episodes = ", ".join(str(e) for e in sorted(frame["episodes"].unique()))
        return f"Scale `paper`: the paper's protocol ({episodes} evaluation episodes per test point)."
    budgets = frame.groupby(["epochs", "episodes"], sort=True)["variant"].unique().sort_index(ascending=False)
    parts = []
    for (epochs, episodes), variants in budgets.items():
        part = (
            f"{epochs} of the paper's 3000 epochs ({100 * epochs / 3000:.1f}%), "
            f"{episodes} evaluation episodes per test point (the paper: 20)"
        )
        if len(budgets) > 1:
            part += f" for {', '.join(f'`{v}`' for v in variants)}"
        if epochs < 30:
            part += " (smoke scale: this shows that the pipeline works, not the paper's success rates)"
        parts.append(part)
    return f"Scale `{'/'.join(scales)}`: " + "; ".join(parts) + "."


# PNGs carry no matplotlib version, so the same figure is the same bytes under any matplotlib.
PNG_METADATA = {"Software": None}


def _save(fig, path: str | Path):
    from IPython.display import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight", metadata=PNG_METADATA)
    plt.close(fig)
    return Image(filename=str(path))


def _mean_std(mean: float, std: float) -> str:
    """ "mean ± std"; the mean alone where there is no std (one seed: ddof 1 leaves it undefined)."""
    return f"{mean:.0f}" if np.isnan(std) else f"{mean:.0f} ± {std:.0f}"


def _ours(result, seeds: int) -> str:
    """Our top-5 cell, with its seed count where it has fewer than the table's most (a grid still growing);
    "not yet" for a cell of the grid with no run finished (aggregate --finished writes it with 0 seeds)."""
    if result is None:
        return NOT_RUN
    if not result.seeds:
        return NOT_YET
    fewer = f"\n({result.seeds} of {seeds} seeds)" if result.seeds < seeds else ""
    return _mean_std(result.top5_mean, result.top5_std) + fewer


def _most_seeds(table: pd.DataFrame | None) -> int:
    return 0 if table is None or table.empty else int(table["seeds"].max())


def sim_table(table: pd.DataFrame | None, comparisons: pd.DataFrame | None = None) -> pd.DataFrame:
    """Table 1 as text: one cell per method x task, ours above the paper's; "not yet" where the grid's runs are
    still to come, "not run" where it has none. A row whose variant the table names otherwise than the paper's
    method (`paper.variant_name`: a narrower UNet than DP3's is DP3-small) says so in its label. A Dense row's
    Avg adds its difference from each baseline over the tasks both finished, with the interval stratified by task
    (`comparisons`' rows of task "Avg")."""
    ours = {} if table is None else {(r.variant, r.task): r for r in table.itertuples()}
    names = {r.variant: r.name for r in ours.values() if "name" in table}
    seeds = _most_seeds(table)
    columns = {**{task: None for task in paper.SIM_TASKS}, **{name: env for env, name in paper.TASK_COLUMNS.items()}}
    rows = {}
    for method, variant in SIM_ROWS.items():
        reported = paper.TABLE_SIM.get(method, {})
        cells, run = {}, []
        for task, env in columns.items():
            result = ours.get((variant, env))
            if result is not None and result.seeds == seeds:  # the Avg is over whole cells (comparison's rule)
                run.append((task, result))
            mine = _ours(result, seeds)
            if task in paper.SIM_BENCHMARKS[NOT_REPRODUCIBLE]:
                mine = "not reproducible"
            theirs = _mean_std(*reported[task]) if task in reported else "not in the paper"
            cells[task] = f"ours: {mine}\npaper: {theirs}"
        cells[paper.AVG] = _average(run, method) + _average_differences(comparisons, variant, names)
        named = names.get(variant, method)
        rows[method if named == method else f"{method}\n(ours: {named})"] = cells
    return pd.DataFrame.from_dict(rows, orient="index")


def _average(run: list, method: str) -> str:
    """The Avg cell: ours over the tasks whose every seed has finished (`paper.average`, Table 1's rule), above
    the paper's Avg over its 11 tasks and over the same tasks as ours (`paper.reported_average`)."""
    if not run:
        mine = NOT_RUN
    else:
        mean, std = paper.average([(r.top5_mean, r.top5_std) for _, r in run])
        mine = f"{_mean_std(mean, std)} ({len(run)}/{len(paper.SIM_TASKS)} tasks)"
    reported = paper.TABLE_SIM.get(method)
    if not reported:
        return f"ours: {mine}\npaper: not in the paper"
    same = paper.reported_average(method, [task for task, _ in run])
    subset = f"; same {len(run)}: {same[0]:.0f}" if same and len(run) < len(paper.SIM_TASKS) else ""
    return f"ours: {mine}\npaper: {_mean_std(*reported[paper.AVG])}{subset}"


def _average_differences(comparisons: pd.DataFrame | None, variant: str, names: dict[str, str]) -> str:
    """Lines "vs <baseline> over <n tasks>:", then "difference [interval]", from the baseline comparisons' Avg
    rows of `variant` (over the tasks both sides finished, which may be fewer than the row's own Avg)."""
    if comparisons is None:
        return ""
    rows = comparisons[(comparisons["kind"] == "baseline") & (comparisons["task"] == paper.AVG)
                       & (comparisons["variant"] == variant)]  # fmt: skip
    return "".join(
        f"\nvs {names.get(r.reference, r.reference).split(' (')[0]} over {r.tasks}:\n"
        f"{difference_text(r.difference, r.low, r.high)}"
        for r in rows.itertuples() if not np.isnan(r.difference)
    )  # fmt: skip


def table_figure(cells: pd.DataFrame, path: str | Path, title: str, row_height: float = 0.55):
    """A text table as a PNG, for the figures folder and the README: each column, the row labels' too, as wide
    as its longest line, so that no text runs over a cell's edge."""
    n_rows, n_cols = cells.shape
    lines = max(2, *(str(cell).count("\n") + 1 for cell in cells.to_numpy().flat))  # the tallest cell's
    row_height *= lines / 2
    characters = sum(
        max(len(line) for cell in column for line in str(cell).split("\n"))
        for column in [cells.index, *([name, *cells[name]] for name in cells.columns)]
    )  # fmt: skip
    fig, ax = plt.subplots(figsize=(1 + 0.065 * characters, 0.9 + row_height * (n_rows + 1)))  # 7.5 pt, padded
    ax.axis("off")
    drawn = ax.table(
        cellText=cells.to_numpy(),
        rowLabels=list(cells.index),
        colLabels=list(cells.columns),
        loc="center",
        cellLoc="center",
    )
    drawn.auto_set_column_width([-1, *range(n_cols)])
    drawn.auto_set_font_size(False)
    drawn.set_fontsize(7.5)
    drawn.scale(1, (11 * lines + 10) / 10)  # 3.2 for two lines, as every table had
    for (row, _), cell in drawn.get_celld().items():
        if row == 0:
            cell.set_text_props(weight="bold")
    ax.set_title(textwrap.fill(title, 160), fontsize=10)
    return _save(fig, path)


def ablation_figure(curves: pd.DataFrame | None, table: pd.DataFrame | None, path: str | Path, title: str):
    """The paper's ablation figure: running top-5 success per test point, one line per paradigm, ± std over seeds,
    a panel per task where the grid (`table`, its cells to come included) has next-token or next-chunk. A
    legend names the paradigms with runs on its task, and its title those still to come."""
    if curves is None or table is None:
        return missing(Path("results/curves.csv"), "dvc repro aggregate")
    import seaborn as sns

    planned = table[table["variant"].isin(PARADIGMS)]
    tasks = sorted(planned.loc[planned["variant"] != DENSE, "task"].unique())
    if not tasks:
        return _markdown(
            f"**Not run:** no {', '.join(v for v in PARADIGMS if v != DENSE)} in the grid; add them to params.yaml"
            " `train.variants` or `train.extra_variants`."
        )
    runs = curves[curves["variant"].isin(PARADIGMS)].assign(paradigm=lambda f: f["variant"].map(PARADIGMS))
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.6), squeeze=False, sharey=True)
    for ax, task in zip(axes[0], tasks):
        here = runs[runs["task"] == task]
        planned_here = set(planned.loc[planned["task"] == task, "variant"])
        ran = set(here["variant"])
        drawn = [label for variant, label in PARADIGMS.items() if variant in ran]
        to_come = [label for variant, label in PARADIGMS.items() if variant in planned_here and label not in drawn]
        if drawn:
            sns.lineplot(here, x="test_point", y="running_top5", hue="paradigm", hue_order=drawn,
                         palette=PARADIGM_COLOURS, errorbar="sd", marker="o", ax=ax)  # fmt: skip
        name = paper.TASK_COLUMNS.get(task, task)
        if name in paper.TABLE_SIM["3D Dense"]:
            ax.axhline(
                paper.TABLE_SIM["3D Dense"][name][0],
                label="paper: 3D Dense, Table 1",
                **{**PAPER_STYLE, "marker": None},
            )
        title_lines = [name] + ([f"({NOT_YET}: {', '.join(to_come)})"] if to_come else [])
        ax.set(title="\n".join(title_lines), xlabel="test point (checkpoint index)",
               ylabel="running top-5 success (%)", ylim=(-3, 103))  # fmt: skip
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        if ax.get_legend_handles_labels()[0]:  # a task outside Table 1 with no run yet has nothing to name
            ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def dense_ablation_table(table: pd.DataFrame | None) -> pd.DataFrame:
    """Expansion rule, conditioning and condition form: top-5 success per task for the Dense variants, beside the
    paper's 3D Dense."""
    ours = {} if table is None else {(r.variant, r.task): r for r in table.itertuples()}
    tasks = sorted({task for _, task in ours}) or sorted(paper.TASK_COLUMNS)
    seeds = _most_seeds(table)
    rows = {}
    for variant, label in DENSE_ABLATIONS.items():
        rows[label] = {}
        for task in tasks:
            name = paper.TASK_COLUMNS[task]
            result = ours.get((variant, task))
            mine = _ours(result, seeds)
            theirs = _mean_std(*paper.TABLE_SIM["3D Dense"][name]) if variant == DENSE else "not in the paper"
            rows[label][name] = f"ours: {mine}\npaper: {theirs}"
    return pd.DataFrame.from_dict(rows, orient="index")


def interval_text(low: float, high: float) -> str:
    """A 95% interval in points, whole numbers, but an end that excludes 0 by less than half a point keeps a
    decimal: "[+0, +27]" beside "ahead" would read as an interval that holds 0."""

    def end(value: float) -> str:
        return f"{value:+.1f}" if 0 < abs(value) < 0.5 else f"{value:+.0f}"

    return f"[{end(low)}, {end(high)}]"


def difference_text(difference: float, low: float, high: float) -> str:
    return f"{difference:+.0f} {interval_text(low, high)}"


def comparison_table(comparisons: pd.DataFrame | None, kind: str) -> pd.DataFrame:
    """The comparisons of one kind (`baseline`: Dense against each baseline; `ablation`: each variant against
    Dense; `across profiles`; `interaction`: each head's gain from one profile to another, and the difference of
    the gains), one row per task and pair, then their Avg over the tasks both sides ran, from aggregate's
    comparison.csv: each side's top-5 success (%) over its seeds so far (for `interaction`, its gain in points),
    the paper's difference on the same tasks where Table 1 has both sides, the difference with its 95%
    bootstrap interval and its Welch t interval over the seeds, and what each interval allows one to say."""
    side, side_text = ("gain", "{:+.0f}") if kind == "interaction" else ("top-5", "{:.0f}")
    columns = ["seeds", side, f"against: {side}", "paper: difference", "difference [95% interval]", "reading",
               "t interval over seeds", "reading by t"]  # fmt: skip
    if comparisons is None:
        return pd.DataFrame(columns=columns)
    rows = {}
    for r in comparisons[comparisons["kind"] == kind].itertuples():
        task = f"{paper.AVG} of {r.tasks} tasks" if r.task == paper.AVG else paper.TASK_COLUMNS.get(r.task, r.task)
        reported = getattr(r, "paper_top5", np.nan) - getattr(r, "paper_reference_top5", np.nan)
        rows[f"{task}: {r.variant} against {r.reference}"] = {
            "seeds": f"{r.seeds} / {r.reference_seeds}",
            side: NOT_YET if np.isnan(r.top5) else side_text.format(r.top5),
            f"against: {side}": NOT_YET if np.isnan(r.reference_top5) else side_text.format(r.reference_top5),
            "paper: difference": "" if np.isnan(reported) else f"{reported:+.0f}",
            "difference [95% interval]": "" if np.isnan(r.difference) else difference_text(r.difference, r.low, r.high),
            "reading": r.reading,
            "t interval over seeds": "" if np.isnan(r.t_low) else interval_text(r.t_low, r.t_high),
            "reading by t": r.t_reading,
        }
    return pd.DataFrame.from_dict(rows, orient="index", columns=columns)


def load_latency(latency_dir: str | Path) -> dict | None:
    """The newest full report in `latency_dir` (a smoke one only if there is nothing else), or None after saying how
    to make one."""
    from IPython.display import display

    paths = sorted(Path(latency_dir).glob("*.json"))
    if not paths:
        display(missing(Path(latency_dir) / "<device>.json", "dvc repro latency"))
        return None
    reports = [json.loads(p.read_text()) for p in paths]
    return max(reports, key=lambda p: (not p["smoke"], p["measured_at"]))


def latency_note(report: dict) -> str:
    load = ", ".join(f"{x:.1f}" for x in report["load_average_before"])
    smoke = " **Smoke run: tiny heads, not the paper's sizes.**" if report["smoke"] else ""
    device = f"{report['device_name']} ({report['device']}, {report['torch_threads']} torch threads"
    return (
        f"Measured on {device}, load average {load}) at {report['measured_at']}; the paper's hardware is not "
        f"stated (its robot workstation has an RTX 2080 Ti).{smoke}"
    )


def _bars_and_line(ax, labels: list[str], millions: list[float], ms: list[float], paper_style: bool) -> None:
    x = np.arange(len(labels))
    bar_style = dict(color="white", edgecolor=PAPER, hatch="//") if paper_style else dict(color=OURS, alpha=0.75)
    ax.bar(x, millions, **bar_style)
    ax.set_xticks(x, labels, rotation=25, ha="right")
    ax.set_ylabel("head parameters (M)")
    right = ax.twinx()
    right.plot(x, ms, **(PAPER_STYLE if paper_style else dict(color="tab:red", marker="o")))
    right.set_ylabel("inference latency (ms)")
    right.set_ylim(0, 1.15 * max(ms))
    for xi, value in zip(x, ms):
        right.annotate(
            f"{value:.1f} ms", (xi, value), textcoords="offset points", xytext=(0, 5), ha="center", fontsize=8
        )


def inference_figure(report: dict | None, path: str | Path):
    """The paper's figure "infcomp" (bars: head parameters, line: latency at T = 16), the paper's panel beside ours."""
    if report is None:
        return missing(Path("results/latency/<device>.json"), "dvc repro latency")
    heads = {label: report["heads"][name] for name, label in PROFILE_HEADS.items() if name in report["heads"]}
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [3, 7]})
    _bars_and_line(
        left,
        list(paper.INFERENCE),
        [v["parameters_millions"] for v in paper.INFERENCE.values()],
        [v["latency_ms"] for v in paper.INFERENCE.values()],
        paper_style=True,
    )
    left.set_title("paper (reported, hardware not stated)")
    _bars_and_line(
        right,
        list(heads),
        [h["parameters"]["total"] / 1e6 for h in heads.values()],
        [h["latency"]["median_ms"] for h in heads.values()],
        paper_style=False,
    )
    right.set_title(
        f"ours: median of {report['settings']['repeats']} calls, {report['device_name']}"
        + (" (SMOKE: tiny heads)" if report["smoke"] else "")
    )
    fig.suptitle("Action head alone, batch 1, T = 16: parameters (bars) and inference latency (line)")
    fig.tight_layout()
    return _save(fig, path)


def complexity_figure(report: dict | None, path: str | Path):
    """The paper's Figure 2b, measured: latency and counted sequential evaluations against the horizon T, per head."""
    if report is None:
        return missing(Path("results/latency/<device>.json"), "dvc repro latency")
    fig, (latency, passes) = plt.subplots(1, 2, figsize=(12, 4.2))
    for i, (name, label) in enumerate(PROFILE_HEADS.items()):
        if name not in report["heads"]:
            continue
        sweep = pd.DataFrame(report["heads"][name]["sweep"])
        color = f"C{i}"
        latency.plot(sweep["horizon"], sweep["median_ms"], marker="o", color=color, label=label)
        passes.plot(sweep["horizon"], sweep["passes_counted"], marker="o", color=color, label=f"{label}, counted")
        passes.plot(sweep["horizon"], sweep["passes_formula"], linestyle="--", color=PAPER, linewidth=0.8)
    passes.plot([], [], linestyle="--", color=PAPER, label="paper's complexity (formula)")
    for ax in (latency, passes):
        ax.set_xscale("log", base=2)
        ax.set_xlabel("horizon T (actions)")
        ax.grid(alpha=0.3)
    latency.set(yscale="log", ylabel="median latency (ms)", title=f"latency, {report['device_name']}")
    passes.set(
        yscale="log", ylabel="sequential network evaluations", title="counted with forward hooks vs the paper's formula"
    )
    passes.legend(fontsize=7)
    latency.legend(fontsize=7)
    fig.suptitle(
        "Inference cost against the horizon (paper Figure 2b: Dense O(log T), next-token O(T), DP O(steps), ACT O(1))"
    )
    fig.tight_layout()
    return _save(fig, path)


def efficiency_figure(curves: pd.DataFrame | None, path: str | Path, title: str):
    """Success against training epoch, mean ± std over seeds, per simulated task: one row for the 2D methods
    (ACT, DP, Dense) and one for 3D Dense and DP3, each where the profile ran them; the paper's real-robot
    curve in its own panel."""
    import seaborn as sns

    rows, palette = {}, {}
    for modality, default in EFFICIENCY_VARIANTS.items():
        runs = pd.DataFrame() if curves is None else curves[curves["variant"].isin(default)]
        if not runs.empty:
            labels, colours = _labels(runs, default)
            rows[modality], palette = runs.assign(method=runs["variant"].map(labels)), palette | colours
    tasks = {modality: sorted(runs["task"].unique()) for modality, runs in rows.items()}
    # The paper's panel closes the first row, beside the 2D runs it compares with where the profile has them.
    beside = len(next(iter(tasks.values()), []))
    columns = max([beside + 1, *map(len, tasks.values())])
    fig, axes = plt.subplots(
        max(1, len(rows)), columns, figsize=(4.2 * columns, 3.6 * max(1, len(rows))), squeeze=False
    )
    for ax in axes.flat:
        ax.set_visible(False)
    for row, (modality, runs) in zip(axes, rows.items()):
        for ax, task in zip(row, tasks[modality]):
            frame = runs[runs["task"] == task]
            sns.lineplot(frame, x="epoch", y="success", hue="method", palette=palette, errorbar="sd",
                         marker="o", ax=ax)  # fmt: skip
            ax.set(title=f"ours ({modality}, simulation): {paper.TASK_COLUMNS.get(task, task)}", visible=True,
                   xlabel="training epoch", ylabel="success (%)", ylim=(-3, 103))  # fmt: skip
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax = axes[0][beside]
    for method, values in paper.LEARNING_EFFICIENCY.items():
        ax.plot(paper.LEARNING_EFFICIENCY_EPOCHS, values, linestyle="--", marker="x", color=EFFICIENCY_COLOURS[method],
                label=method)  # fmt: skip
    ax.set(title="paper (real robot): Pour Balls, 2D", xlabel="training epoch", ylabel="balls poured (% of max)",
           ylim=(-3, 103), visible=True)  # fmt: skip
    ax.legend()
    if not rows:
        expected = ", ".join(label for labels in EFFICIENCY_VARIANTS.values() for label in labels.values())
        reason = "results/curves.csv missing" if curves is None else f"this profile trained none of {expected}"
        ax.set_title(ax.get_title() + f"\nours: {NOT_RUN} ({reason})")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


WALLCLOCK_VARIANTS = EFFICIENCY_VARIANTS["3D"]


def _labels(curves: pd.DataFrame, default: dict[str, str]) -> tuple[dict[str, str], dict[str, str]]:
    """Each variant's label in a figure, and each label's colour: the figure's own (`default`), but the name the
    results give a variant (curves.csv `name`, `paper.variant_name`) where it is not its Table 1 row's, so that
    DP3-small is never drawn as DP3."""
    rows = {variant: row for row, variant in SIM_ROWS.items()}
    named = dict(zip(curves["variant"], curves["name"])) if "name" in curves else {}
    labels = {}
    for variant, label in default.items():
        name = named.get(variant)
        labels[variant] = name if name is not None and name != rows.get(variant, name) else label
    return labels, {labels[variant]: EFFICIENCY_COLOURS[label] for variant, label in default.items()}


def wallclock_figure(curves: pd.DataFrame | None, path: str | Path, title: str):
    """Success against the training hours spent to reach each test point, 3D Dense and DP3, per task: the
    simulation analogue of the paper's training-efficiency figure, by the clock instead of the epoch."""
    import seaborn as sns

    runs = pd.DataFrame() if curves is None else curves[curves["variant"].isin(WALLCLOCK_VARIANTS)]
    tasks = sorted(runs["task"].unique()) if not runs.empty else []
    fig, axes = plt.subplots(1, max(1, len(tasks)), figsize=(4.2 * max(1, len(tasks)), 3.6), squeeze=False)
    labels, palette = _labels(runs, WALLCLOCK_VARIANTS)
    for ax, task in zip(axes[0], tasks):
        frame = runs[runs["task"] == task].assign(method=lambda f: f["variant"].map(labels))
        # Each seed's own curve: their test points fall at different hours.
        sns.lineplot(frame, x="train_hours", y="success", hue="method", palette=palette, units="seed",
                     estimator=None, marker="o", ax=ax)  # fmt: skip
        ax.set(
            title=paper.TASK_COLUMNS.get(task, task),
            xlabel="training hours as each run logged them (load varied)",
            ylabel="success (%)",
        )
        ax.set(ylim=(-3, 103))
    if not tasks:
        axes[0][0].set_title(f"ours: {NOT_RUN} (results/<scale>/timings/curves.csv missing)")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def real_table() -> pd.DataFrame:
    """Table 2 as the paper prints it: counts with its decimals, "-" where it did not evaluate."""
    columns = [f"{task}\n{metric}" for task, metric in paper.TABLE_REAL_COLUMNS]
    decimals = [{"Balls (of 10)": 2, "Flowers (of 3)": 1}.get(metric, 0) for _, metric in paper.TABLE_REAL_COLUMNS]
    rows = {
        method: ["-" if v is None else f"{v:.{d}f}" for v, d in zip(values, decimals)]
        for method, values in paper.TABLE_REAL.items()
    }
    return pd.DataFrame.from_dict(rows, orient="index", columns=columns)


def load_demos(demos_dir: str | Path) -> pd.DataFrame | None:
    """Per task, the demos stage's summary: the expert's success, attempts and mean demo length. Read from the
    committed JSONs only, not the DVC-cached stores, so that the rendered page is the same on every machine."""
    from IPython.display import display

    paths = sorted(Path(demos_dir).glob("*.json"))
    if not paths:
        display(missing(Path(demos_dir) / "<task>.json", "dvc repro demos"))
        return None
    return pd.DataFrame([json.loads(path.read_text()) for path in paths]).set_index("task")


def demos_figure(demos: pd.DataFrame | None, path: str | Path):
    if demos is None:
        return missing(Path("results/demos/<task>.json"), "dvc repro demos")
    fig, (success, length) = plt.subplots(1, 2, figsize=(11, 3.6))
    success.bar(demos.index, 100 * demos["expert_success_rate"], color=OURS)
    success.axhline(98.7, label="paper: MetaWorld experts, 98.7% mean", **{**PAPER_STYLE, "marker": None})
    success.set(
        ylabel="expert success (%)", ylim=(0, 105), title="expert success (MetaWorld: scripted; Adroit: our planner)"
    )
    success.legend(fontsize=8, loc="lower left")
    length.bar(demos.index, demos["mean_length"], color=OURS)
    length.set(ylabel="steps", title=f"mean demo length ({int(demos['n_demos'].iloc[0])} demos per task)")
    for ax in (success, length):
        ax.tick_params(axis="x", rotation=30)
    fig.tight_layout()
    return _save(fig, path)


def start_bias_table(demos: pd.DataFrame | None) -> pd.DataFrame | None:
    """Adroit: how hard the kept demos' starts are against the failed attempts' and the evaluation split's.

    Keeping only the planner's successes biases the demos towards easier starts; this shows by how much.
    """
    if demos is None or "start_stats" not in demos:
        return None
    rows = {}

    def cell(values):
        return f"{values['mean']:.3g} ± {values['std']:.2g} (n={values['n']})" if values["n"] else "none"

    for task, stats in demos["start_stats"].dropna().items():
        rows[task] = {
            "measure": stats["measure"],
            "kept demos": cell(stats["kept"]),
            "failed attempts": cell(stats["failed"]),
            "evaluation starts": cell(stats["eval"]),
            "attempts": int(demos.loc[task, "attempts"]),
        }
    return pd.DataFrame.from_dict(rows, orient="index")


def point_cloud_figure(figures_dir: str | Path, task: str):
    """The demos stage's RGB + point-cloud figure of `task`, or how to make it."""
    from IPython.display import Image

    path = Path(figures_dir) / f"{task}_rgb_pointcloud.png"
    return (
        Image(filename=str(path))
        if path.is_file()
        else missing(path, f"python -m densepolicy.demos --task {task} --figure")
    )


def rollout_video(results_dir: str | Path, runs_dir: str | Path, variant: str, task: str, seed: int, embed: bool):
    """The final test point's first evaluation episode with its outcome (from the committed eval.json), and,
    with `embed`, the video itself, or how to get it. Videos are DVC-cached, absent from a fresh clone: the
    notebooks stage renders without them, so that its page depends only on the stage's declared inputs."""
    from IPython.display import HTML, Video

    run = Path(variant) / task / f"seed{seed}"
    evaluation = Path(results_dir) / "runs" / run / "eval.json"
    outcome = json.loads(evaluation.read_text())["video_success"] if evaluation.is_file() else None
    caption = {True: "succeeded", False: "failed", None: "outcome unknown (no eval.json)"}[outcome]
    heading = f"<p>{variant} on {task}, seed {seed}, final test point, evaluation episode 0: {caption}</p>"
    video = Path(runs_dir) / run / "rollout.mp4"
    if not embed:
        return HTML(f"{heading}<p>Its video, <code>{video}</code>, plays when this notebook runs in JupyterLab "
                    "(<code>make lab</code>) on a machine that has it.</p>")  # fmt: skip
    if not video.is_file():
        return missing(video, f"dvc pull {video} (or `dvc repro` its evaluate stage)")
    return HTML(heading + Video(str(video), embed=True, width=320)._repr_html_())
