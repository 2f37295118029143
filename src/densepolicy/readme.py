"""The generated blocks of README.md and docs/, rewritten in place: `python -m densepolicy.readme`.

    <!-- name:begin --> ... <!-- name:end -->

Each block is the output of one function over committed files, so no number in them is typed by
hand. A block may stand in any page (README.md or docs/**/*.md), and in more than one;
`tests/test_readme.py` fails when one is stale. The same rewrite draws Table 1 as a whole, the README's front
figure (`TABLE1_FIGURE`), from the cells of its block.

Prose quotes one cell of a table block inline, by the block, the start of the row's first cell and the
column's header, and the same rewrite keeps it current:

    On the Avg, <!-- quote:comparison-evidence|Avg|difference [95% interval] -->+5 [-2, +11]<!-- /quote -->

`python -m densepolicy.readme --typed` counts the numbers left in prose that neither a block nor a quote
makes (settings and measurements among them), page by page.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from functools import cache
from pathlib import Path


def _of_profile(table: str, params: str, **options) -> Callable[[], str]:
    """A block made by `aggregate.<table>(settings, layout, **options)` from one profile's committed files."""

    def block() -> str:
        from . import aggregate
        from .layout import Layout
        from .params.settings import load_settings

        settings = load_settings(params)
        return getattr(aggregate, table)(settings, Layout.of(settings), **options)

    return block


def _latency_markdown(path: str) -> Callable[[], str]:
    """A block of one committed latency report (`results/<scale>/latency/<device>.json`)."""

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


def _comparison(params: str, kind: str) -> Callable[[], str]:
    """A block of one profile's comparisons of one kind (`baseline`: Dense against each baseline; `ablation`:
    each ablation variant against Dense) with their 95% intervals."""

    def block() -> str:
        return _markdown(_table(params), kind)

    return block


@cache
def _table(params: str):
    """`comparison.table` of one profile, computed once for the several blocks that show it (a bootstrap each)."""
    from .comparison import table
    from .layout import Layout
    from .params.settings import load_settings

    settings = load_settings(params)
    return table(settings, Layout.of(settings))


# The evidence's side profiles against it (`comparison.against`), each with the partners of its variants that
# the evidence profile names otherwise. For evidence-ourobs this includes whether our observations favour one
# head: the difference of the two heads' gains (`comparison.interaction`), declared before evidence-ourobs ran.
AGAINST_EVIDENCE = (
    ("params-evidence-recipe.yaml", {"dense_real_robot-pointcloud": "dense-pointcloud"}),
    ("params-evidence-ourobs.yaml", {}),
)


# The DP3 capacity check (issue 43): DP3's own widths, and DP3-small under `fast`, each against the evidence
# profile's DP3-small (exact kernels).
DP3_WIDTHS = (
    ("params-evidence-dp3.yaml", {"simple_dp3-pointcloud": "diffusion-pointcloud",
                                  "dp3-pointcloud": "diffusion-pointcloud"}),
)  # fmt: skip


def _against_evidence(kind: str, profiles=AGAINST_EVIDENCE) -> Callable[[], str]:
    """A block of the rows of one kind (`across profiles`, `interaction`) of each of `profiles` against the
    evidence profile."""

    def block() -> str:
        import pandas as pd

        from .comparison import against
        from .params.settings import load_settings

        evidence = load_settings("params-evidence.yaml")
        frames = [against(load_settings(params), evidence, partners) for params, partners in profiles]
        return _markdown(pd.concat(frames, ignore_index=True), kind)

    return block


def _full_width_dp3():
    """(DP3 at full width of evidence-dp3 against the evidence profile's DP3-small, the evidence profile's 3D
    Dense against DP3 at full width): their `across profiles` rows on the tasks both profiles plan."""
    from .comparison import against
    from .params.settings import load_settings

    evidence, dp3 = load_settings("params-evidence.yaml"), load_settings("params-evidence-dp3.yaml")
    widths = against(dp3, evidence, {"dp3-pointcloud": "diffusion-pointcloud"})
    dense = against(evidence, dp3, {"dense-pointcloud": "dp3-pointcloud"})
    return (
        widths[widths.variant.str.endswith("/dp3-pointcloud")],
        dense[dense.variant.str.endswith("/dense-pointcloud")],
    )


def _dense_against_dp3() -> str:
    """3D Dense of the evidence profile against DP3 at full width (evidence-dp3)."""
    return _markdown(_full_width_dp3()[1], "across profiles")


def _headline_dp3() -> str:
    """The README's second answer: whether the evidence profile's DP3-small stands for DP3, from DP3 at full
    width (evidence-dp3) against DP3-small and against 3D Dense on the tasks both ran."""
    from . import paper
    from .comparison import NO_SEED_SPREAD, claim
    from .plots import difference_text

    width, dense = (rows[rows.reading != "not yet"] for rows in _full_width_dp3())
    if width.empty or dense.empty:
        return "**Is DP3-small a DP3?** Not yet measured: DP3 at full width (`evidence-dp3`) has no finished run."
    w, d = width.iloc[0], dense.iloc[0]
    column = paper.TASK_COLUMNS[w.task]

    def said(r, variant: str, reference: str) -> str:
        reading = _named_claim(r, {r.variant: variant, r.reference: reference})
        if r.t_reading == NO_SEED_SPREAD:
            reading += " by the bootstrap over one seed's episodes (no t interval until 2 seeds a side)"
        return reading

    # The answer's first words follow DP3's own reading against DP3-small: a "no" only where both intervals say so.
    answer = "Not at this budget, on the evidence so far" if claim(w) == f"{w.variant} ahead" else "Not settled"
    return (
        f"**Is DP3-small a DP3?** {answer}: DP3 at full width (UNet 512-1024-2048, "
        f"{w.seeds} seed{'s' if w.seeds > 1 else ''} on {column}) scored {w.top5:.0f}% against DP3-small's "
        f"{w.reference_top5:.0f}% ({w.reference_seeds} seeds), {difference_text(w.difference, w.low, w.high)}: "
        f"{said(w, 'DP3', 'DP3-small')}. 3D Dense's {d.top5:.0f}% ({d.seeds} seeds) against it is "
        f"{difference_text(d.difference, d.low, d.high)}: {said(d, '3D Dense', 'DP3')}. The paper has DP3 at "
        f"{paper.TABLE_SIM['DP3'][column][0]} on {column}."
    )


def _scorings(params: str) -> Callable[[], str]:
    """A block of one profile's Dense-against-baseline differences, its runs scored each way of
    `comparison.scorings` (the earlier test points up to the cpu profile's epochs): one row per task and pair
    with its seeds so far, each cell both sides' top-5, the difference with its 95% bootstrap and t intervals,
    and what `comparison.claim` allows one to say where that is not "within the spread"."""

    def cell(r) -> str:
        from .comparison import NO_SEED_SPREAD, claim
        from .plots import difference_text, interval_text

        if r.reading == "not yet":
            return "not yet"
        said = claim(r)
        reading = "" if said.startswith("within the spread") else f": {said}"
        t = "" if r.t_reading == NO_SEED_SPREAD else f", t {interval_text(r.t_low, r.t_high)}"
        return (
            f"{r.top5:.0f} against {r.reference_top5:.0f}, {difference_text(r.difference, r.low, r.high)}{t}{reading}"
        )

    def block() -> str:
        import pandas as pd

        from .comparison import rescored
        from .layout import Layout
        from .paper import TASK_COLUMNS
        from .params.settings import load_settings

        settings = load_settings(params)
        frame = rescored(settings, Layout.of(settings), load_settings("params-cpu.yaml").train.epochs)
        rows = {}
        for (task, variant, reference), pair in frame.groupby(["task", "variant", "reference"], sort=False):
            seeds = f"{pair.iloc[0]['seeds']} / {pair.iloc[0]['reference_seeds']} seeds"
            rows[f"{TASK_COLUMNS.get(task, task)}: {variant} against {reference} ({seeds})"] = {
                r.kind: cell(r) for r in pair.itertuples()
            }
        return _table_markdown(pd.DataFrame.from_dict(rows, orient="index"))

    return block


def _intervals_text(avg) -> str:
    """An Avg row's difference with its bootstrap interval, then its t interval, or in words why it has none."""
    import pandas as pd

    from .plots import difference_text, interval_text

    t = f"t {interval_text(avg.t_low, avg.t_high)}" if pd.notna(avg.t_low) else f"the t interval {avg.t_reading}"
    return f"{difference_text(avg.difference, avg.low, avg.high)}, {t}"


def _named_claim(r, names: dict[str, str]) -> str:
    """`comparison.claim` of a row with its two sides by their names in tables (`aggregate.names`), not their ids."""
    from .comparison import claim

    # One pass, the longer id first: one side's id may hold the other's ("evidence-ourobs/dense-pointcloud").
    sides = sorted({r.variant, r.reference}, key=len, reverse=True)
    return re.sub("|".join(map(re.escape, sides)), lambda side: names.get(side[0], side[0]), claim(r))


def _paper_margin(avg) -> str:
    """The paper's difference on an Avg row's tasks, with both sides' Avg."""
    return (
        f"{avg.paper_top5 - avg.paper_reference_top5:+.0f} on the same tasks ({avg.paper_top5:.0f} against "
        f"{avg.paper_reference_top5:.0f})"
    )


def _headline(params: str) -> Callable[[], str]:
    """The README's first answer: one profile's Dense-against-baseline Avg over the tasks both sides finished whole,
    its interval and reading by both intervals, the paper's Avg beside it, and how much of Table 1 it covers."""

    def block() -> str:
        from . import paper
        from .aggregate import names
        from .params.settings import load_settings

        settings = load_settings(params)
        frame = _table(params)
        baseline = frame[frame.kind == "baseline"]
        avg = baseline[baseline.task == paper.AVG].iloc[0]
        tasks = baseline[baseline.task != paper.AVG]
        done = tasks[tasks.reading != "not yet"]
        shown = names(settings)
        budget = settings.budget(extra=False)
        # The Avg is over the tasks both heads finished, every seed (comparison._frame).
        seeds = (
            f"{avg.seeds} seed{'s' * bool(avg.seeds != 1)} per task and head"
            if avg.seeds == avg.reference_seeds
            else f"{avg.seeds} seeds per task of {shown[avg.variant]}, {avg.reference_seeds} of {shown[avg.reference]}"
        )
        under_way = len(done) - avg.tasks
        more = f", {under_way} more under way" if under_way else ""
        return (
            f"**The answer so far** (profile `{settings.scale}`, {avg.tasks} of its {len(tasks)} MetaWorld columns "
            f"finished with {seeds}{more}, {budget.epochs} of the paper's 3000 epochs): "
            f"{shown[avg.variant]} {avg.top5:.0f}% against {shown[avg.reference]} {avg.reference_top5:.0f}% on "
            f"the Avg of those {avg.tasks} tasks, {_intervals_text(avg)}: {_named_claim(avg, shown)}. The paper has "
            f"{_paper_margin(avg)}."
        )

    return block


def _readings(params: str) -> Callable[[], str]:
    """What one profile's Dense-against-baseline rows allow one to say, scored each way of `comparison.scorings`:
    where a side is ahead (`comparison.claim`), where the last test point's difference has the other sign than
    DP3's top-5, and where the paper's margin lies against both intervals of DP3's scoring."""

    def columns(tasks) -> str:
        from .paper import TASK_COLUMNS

        said = [TASK_COLUMNS.get(task, task) for task in tasks]
        return "none" if not said else said[0] if len(said) == 1 else f"{', '.join(said[:-1])} and {said[-1]}"

    def block() -> str:
        import numpy as np

        from .aggregate import names
        from .comparison import rescored, scorings
        from .layout import Layout
        from .params.settings import load_settings

        settings = load_settings(params)
        shown = names(settings)
        budget = load_settings("params-cpu.yaml").train.epochs
        frame = rescored(settings, Layout.of(settings), budget)
        frame = frame[frame.reading != "not yet"]
        if frame.empty:
            return f"- No comparison of `{settings.scale}` has finished runs on both sides yet."
        kinds = list(scorings(budget))  # DP3's top-5, the last test point, the test points up to `budget`
        lines = []
        for kind in kinds:
            rows = frame[frame.kind == kind]
            said = [(r.task, _named_claim(r, shown)) for r in rows.itertuples()]  # a task may have several pairs
            leads = [f"{columns([task])} ({words})" for task, words in said if not words.startswith("within")]
            lines.append(f"- Scored as *{kind}*: {'; '.join(leads) if leads else 'no side is ahead'}.")
        top5, last = (frame[frame.kind == kind].set_index("task").difference for kind in kinds[:2])
        flipped = [task for task in top5.index if np.sign(top5[task]) * np.sign(last[task]) < 0]
        lines.append(
            f"- The last test point's difference has the sign of DP3's top-5 on every task"
            f"{f' but {columns(flipped)}' if flipped else ''}."
        )
        dp3 = frame[frame.kind == kinds[0]]
        paper = dp3.paper_top5 - dp3.paper_reference_top5
        inside = (dp3.low <= paper) & (paper <= dp3.high), (dp3.t_low <= paper) & (paper <= dp3.t_high)
        both = dp3.t_low.notna()  # one seed a side has no t interval
        bootstrap_only = ~both & dp3.low.notna()
        places = {
            "inside both our intervals": dp3.task[both & inside[0] & inside[1]],
            "outside both": dp3.task[both & ~inside[0] & ~inside[1]],
            "inside one of them": dp3.task[both & (inside[0] ^ inside[1])],
            "inside the bootstrap interval, with no t interval yet,": dp3.task[bootstrap_only & inside[0]],
            "outside the bootstrap interval, with no t interval yet,": dp3.task[bootstrap_only & ~inside[0]],
        }
        lines.append(
            "- The paper's margin lies "
            + "; ".join(f"{place} on {columns(tasks)}" for place, tasks in places.items() if len(tasks))
            + "."
        )
        return "\n".join(lines)

    return block


# Issue 43's items: each the profile whose runs it covers (None: no profile yet) and which of its runs.
TABLE1_ITEMS = (
    ("2. the DP3 baseline on Hammer: DP3-small under `fast` (seed 0), Simple DP3 (3 seeds), DP3 at full width "
     "(seeds 0 and 1)", "params-evidence-dp3.yaml",
     lambda run: run.variant == "simple_dp3-pointcloud" or run.seed == 0 or run.name == "dp3-pointcloud/hammer-v3/seed1"
     ),
    ("3. Bin Picking, Peg Insert Side, Reach, both 3-D heads", "params-evidence.yaml",
     lambda run: not run.extra and run.task in ("bin-picking-v3", "peg-insert-side-v3", "reach-v3")),
    ("4. Adroit Door and Pen, both 3-D heads, 3 seeds (seed 0 the pilot)", "params-evidence-adroit.yaml",
     lambda run: True),
    ("5. the 2-D rows on Hammer, 2-D Dense and DP: the pilot, seed 0", "params-evidence-2d.yaml", lambda run: True),
    ("6. the ablation on Bin Picking, next-token and next-chunk", "params-evidence.yaml",
     lambda run: run.extra and run.task == "bin-picking-v3"),
)  # fmt: skip


def _table1_items() -> str:
    """Per item of TABLE1_ITEMS: its runs finished of those planned, the CPU-hours that `budget` estimates for
    them from the cpu profile's timings, and what the finished ones took by their own timings."""
    from .cost.budget import spent
    from .params.settings import load_settings

    measured = load_settings("params-cpu.yaml")
    lines = [
        "| item | runs finished | estimate (CPU-h, from the `cpu` profile's timings) "
        "| spent (CPU-h, their own timings) |",
        "|---|---:|---:|---:|",
    ]
    for item, params, keep in TABLE1_ITEMS:
        if params is None:
            lines.append(f"| {item} | no profile yet | | |")
            continue
        cost = spent(load_settings(params), measured, keep)
        estimate = "no measured run of its variants" if cost["estimate"] is None else f"{cost['estimate']:.1f}"
        lines.append(f"| {item} | {cost['finished']} of {cost['runs']} | {estimate} | {cost['spent']:.1f} |")
    return "\n".join(lines)


# Table 1 at the evidence scale, every column: each profile fills the cells of its own grid (the MetaWorld 3-D
# columns, the Adroit columns, the 2-D pilot on Hammer); their grids are disjoint.
TABLE1_PROFILES = ("params-evidence.yaml", "params-evidence-adroit.yaml", "params-evidence-2d.yaml")


# Table 1 as a whole drawn as the notebooks draw a table, for the README's front: a generated page artefact like the
# blocks (each column's profile is its own DVC grid, so no one profile's notebook can draw every column).
TABLE1_FIGURE = Path("docs/figures/table1-evidence.png")


@cache
def _table1():
    """Table 1's finished cells from every profile in TABLE1_PROFILES: (table_sim's rows of them all, "not yet"
    where a grid's runs are to come; Dense's difference from each baseline on the Avg with its intervals
    (`comparison.average`, stratified by task), over the cells that have the table's most seeds, from whichever
    profile, so a pilot's first seed enters no Avg; each profile's "`scale` finished of planned runs")."""
    import pandas as pd

    from . import aggregate, comparison
    from .layout import Layout, grid
    from .params.settings import load_settings

    frames, sources, done, contrasts = [], [], {}, {}
    for params in TABLE1_PROFILES:
        settings = load_settings(params)
        planned = [run for run in grid(settings, Layout.of(settings)) if not run.extra]
        finished = aggregate.finished(planned)
        to_come = [run for run in planned if run not in finished]
        frames.append(aggregate.table(aggregate.load_evaluations(finished), settings, to_come))
        sources.append(f"`{settings.scale}` {len(finished)} of {len(planned)} runs")
        done |= comparison.finished_successes(finished)
        contrasts |= dict.fromkeys(c for c in comparison.contrasts(settings) if c[0] == "baseline")
    table = pd.concat(frames, ignore_index=True)
    seeds = int(table["seeds"].max())
    tasks = list(dict.fromkeys(table["task"]))
    averages = [
        comparison.average(kind, variant, reference, {
            task: (done[variant, task], done[reference, task]) for task in tasks
            if len(done.get((variant, task), [])) == len(done.get((reference, task), [])) == seeds
        })
        for kind, variant, reference in contrasts
    ]  # fmt: skip
    return table, pd.DataFrame(averages, columns=comparison.COLUMNS), sources


def _table1_cells():
    """Table 1 as `plots.sim_table` draws it from `_table1`: (its cells, a row per method that has a run or a
    number in the paper, a column per task; each profile's "`scale` finished of planned runs")."""
    from . import paper
    from .plots import sim_table

    table, averages, sources = _table1()
    cells = sim_table(table, averages)
    ran = set(table["variant"])
    shown = [label for label, (method, variant) in zip(cells.index, paper.SIM_ROWS.items())
             if method in paper.TABLE_SIM or variant in ran]  # sim_table's rows, in SIM_ROWS' order  # fmt: skip
    return cells.loc[shown], sources


def _headline_table1() -> str:
    """The README's answer for Table 1 as a whole: each Dense head against its baseline on the Avg of `_table1`
    (every reproducible column, of whichever profile, that both finished with the table's most seeds), by both
    intervals, the paper's margin on the same columns beside it."""
    from . import paper
    from .plots import NOT_REPRODUCIBLE

    table, averages, _ = _table1()
    names = dict(zip(table["variant"], table["name"]))
    reproducible = len(paper.SIM_TASKS) - len(paper.SIM_BENCHMARKS[NOT_REPRODUCIBLE])
    answers = []
    for avg in averages[averages["difference"].notna()].itertuples():
        said = _named_claim(avg, names)
        answers.append(
            f"{names[avg.variant]} {avg.top5:.0f}% against {names[avg.reference]} {avg.reference_top5:.0f}% on the "
            f"Avg of the {avg.tasks} of Table 1's {reproducible} reproducible columns that both finished with "
            f"{avg.seeds} seeds, {_intervals_text(avg)}: {said}; the paper has {_paper_margin(avg)}"
        )
    if not answers:
        return "**Table 1 as a whole so far:** no column has finished with every seed of both heads yet."
    return "**Table 1 as a whole so far:** " + "; ".join(answers) + "."


def _table1_whole() -> str:
    """`_table1_cells` in markdown: a row per task (4 columns, not 12), each cell's lines joined by <br>."""
    cells, sources = _table1_cells()
    cells = cells.T.map(lambda text: text.replace("\n", "<br>"))
    cells.columns = [label.replace("\n", "<br>") for label in cells.columns]
    note = (
        'Top-5 success (%), mean ± std over seeds (ddof 1), ours above the paper\'s. "not yet": a cell of a'
        ' grid whose runs are to come; "not run": in no grid at this scale. Table 1\'s runs finished so far: '
        + ", ".join(sources)
        + "."
    )
    return note + "\n\n" + _table_markdown(cells)


def table1_figure(path: Path = TABLE1_FIGURE) -> Path:
    """`_table1_cells` as a PNG (`plots.table_figure`, as the table_sim notebook draws each profile's)."""
    from .plots import table_figure

    cells, sources = _table1_cells()
    table_figure(cells, path, title="Table 1 at the evidence scale, top-5 success (%), mean ± std over seeds "
                 "(ddof 1): ours vs the paper's. Runs finished: " + ", ".join(sources).replace("`", ""))  # fmt: skip
    return path


def _markdown(comparisons, kind: str) -> str:
    """The comparisons of one kind as the notebooks show them (`plots.comparison_table`), in markdown."""
    from .plots import comparison_table

    return _table_markdown(comparison_table(comparisons, kind))


def _table_markdown(frame) -> str:
    """A frame of text cells as a markdown table, its index the first, unnamed column."""
    lines = ["| | " + " | ".join(frame.columns) + " |", "|---" * (len(frame.columns) + 1) + "|"]
    lines += [f"| {name} | " + " | ".join(cells) + " |" for name, cells in zip(frame.index, frame.values)]
    return "\n".join(lines)


def _budget(*params: str, tables: bool = True) -> Callable[[], str]:
    """A block of what profiles' grids will cost, from the cpu profile's committed timings, and what their
    finished runs took; without `tables`, only the totals."""

    def block() -> str:
        from .cost.budget import markdown
        from .params.settings import load_settings

        measured = load_settings("params-cpu.yaml")
        return "\n\n".join(markdown(load_settings(path), measured, tables=tables) for path in params)

    return block


def _recipes() -> str:
    """Which training recipe each trained variant of each profile gets: optimizer, warm-up, EMA, proprio mask."""
    from .config import PolicyConfig
    from .params.settings import load_settings

    lines = [
        "| profile | variant | lr | warm-up steps | EMA evaluated | proprio mask (training) |",
        "|---|---|---:|---:|---|---:|",
    ]
    for params in RECIPE_PROFILES:
        settings = load_settings(params)
        for name in dict.fromkeys((*settings.train.variants, *settings.train.extra_variants)):
            variant, policy = settings.variant(name), {**settings.policy, **settings.variant(name).policy}
            mask = PolicyConfig(method=variant.method, modality=variant.modality, **policy).proprio_mask_prob
            optim = variant.optim
            lines.append(
                f"| `{settings.scale}` | `{name}` | {optim.lr:g} | {optim.warmup_steps} | "
                f"{'yes' if optim.ema else 'no'} | {mask:g} |"
            )
    return "\n".join(lines)


RECIPE_PROFILES = (
    "params-evidence.yaml", "params-evidence-recipe.yaml", "params-evidence-ourobs.yaml", "params-cpu-pilot.yaml",
    "params-cpu.yaml", "params-paper.yaml",
)  # fmt: skip


# What each profile is for, in the README's order; its size and what of it is committed come from its settings
# and results (`_profiles`). Every params file must have a line here.
PROFILE_PURPOSES = {
    "params.yaml": "the default `make repro`: minutes on 2 cores, every stage kind runs",
    "params-evidence.yaml": "the headline comparison: both heads under one recipe, DP3's top-5 protocol, the "
    "pilot's budget, on Table 1's MetaWorld columns, and the paper's ablation on three of them",
    "params-evidence-recipe.yaml": "3D Dense on Hammer under the authors' real-robot recipe instead",
    "params-evidence-ourobs.yaml": "both heads on Hammer with our observations instead of DP3's",
    "params-evidence-dp3.yaml": "is DP3-small a fair DP3? On Hammer, DP3's own Simple DP3 and DP3 at full width, "
    "under `fast` kernels ([docs/dp3-comparison.md]("
    "docs/dp3-comparison.md#is-dp3-small-a-fair-stand-in-for-dp3-evidence-dp3-issue-43"
    "))",
    "params-evidence-adroit.yaml": "Table 1's Adroit columns: Door and Pen, both 3-D heads (seed 0 the pilot)",
    "params-evidence-2d.yaml": "the 2-D rows' pilot: 2D Dense and DP on Hammer",
    "params-cpu-pilot.yaml": "the budget pilot: both heads on Hammer, a long schedule tested often",
    "params-cpu.yaml": "the first CPU profile: two recipes (above)",
    "params-cpu-plateau.yaml": "the cpu profile trained longer on Hammer: where each head stops rising",
    "params-cpu-ourobs.yaml": "the cpu profile with our observations instead of DP3's",
    "params-paper.yaml": "the authors' settings and DP3's protocol, for GPUs",
}


def _profiles() -> str:
    """Each params file: its scale, what it is for, its epochs and seeds, and how many of its runs have a
    committed evaluation."""
    from .layout import Layout, grid
    from .params.settings import load_settings

    missing = sorted({path.name for path in Path(".").glob("params*.yaml")} - set(PROFILE_PURPOSES))
    if missing:
        raise ValueError(f"readme.PROFILE_PURPOSES: no line for {', '.join(missing)}; say what each profile is for")
    lines = ["| profile | file | what it is for | epochs | seeds | runs evaluated |", "|---|---|---|---:|---:|---:|"]
    for path, purpose in PROFILE_PURPOSES.items():
        settings = load_settings(path)
        runs = grid(settings, Layout.of(settings))
        evaluated = sum(run.evaluation.is_file() for run in runs)
        shown = f"`{path}` (as committed)" if path == "params.yaml" else f"`{path}`"
        lines.append(
            f"| `{settings.scale}` | {shown} | {purpose} | {settings.train.epochs} | {len(settings.train.seeds)} "
            f"| {evaluated} of {len(runs)} |"
        )
    return "\n".join(lines)


def _authors() -> str:
    from .authors import markdown

    return markdown()


def _paramcount() -> str:
    import torch

    from .cost.paramcount import markdown

    # A count needs the shapes, not the values: on the meta device the 255M-parameter DP3 allocates and draws
    # nothing (2.2 s for the block instead of 31 s here, the same text).
    with torch.device("meta"):
        return markdown()


BLOCKS: dict[str, Callable[[], str]] = {
    "curve-quick": _of_profile("curve_markdown", "params.yaml", main_grid_only=True),
    "results-cpu": _of_profile("markdown", "params-cpu.yaml"),
    "evaluation-cost-cpu": _of_profile("evaluation_cost", "params-cpu.yaml"),
    "curve-cpu-plateau": _of_profile("curve_markdown", "params-cpu-plateau.yaml"),
    "results-cpu-ourobs": _of_profile("markdown", "params-cpu-ourobs.yaml"),
    "curve-cpu-ourobs": _of_profile("curve_markdown", "params-cpu-ourobs.yaml"),
    "latency-quick": _latency_markdown("results/quick/latency/amd-epyc.json"),
    "comparison-cpu": _comparison("params-cpu.yaml", "baseline"),
    "comparison-cpu-ablation": _comparison("params-cpu.yaml", "ablation"),
    "comparison-cpu-plateau": _comparison("params-cpu-plateau.yaml", "baseline"),
    "curve-cpu-pilot": _of_profile("curve_markdown", "params-cpu-pilot.yaml"),
    "comparison-cpu-pilot": _comparison("params-cpu-pilot.yaml", "baseline"),
    "results-evidence": _of_profile("markdown", "params-evidence.yaml"),
    "curve-evidence": _of_profile("curve_markdown", "params-evidence.yaml"),
    "comparison-evidence": _comparison("params-evidence.yaml", "baseline"),
    "headline-evidence": _headline("params-evidence.yaml"),
    "headline-dp3": _headline_dp3,
    "headline-table1": _headline_table1,
    "comparison-evidence-ablation": _comparison("params-evidence.yaml", "ablation"),
    "comparison-evidence-across": _against_evidence("across profiles"),
    "comparison-evidence-interaction": _against_evidence("interaction"),
    "comparison-evidence-dp3": _against_evidence("across profiles", DP3_WIDTHS),
    "comparison-dense-dp3": _dense_against_dp3,
    "results-evidence-dp3": _of_profile("markdown", "params-evidence-dp3.yaml"),
    "curve-evidence-ourobs": _of_profile("curve_markdown", "params-evidence-ourobs.yaml"),
    "curve-evidence-adroit": _of_profile("curve_markdown", "params-evidence-adroit.yaml"),
    "comparison-evidence-adroit": _comparison("params-evidence-adroit.yaml", "baseline"),
    "curve-evidence-2d": _of_profile("curve_markdown", "params-evidence-2d.yaml"),
    "comparison-evidence-ourobs": _comparison("params-evidence-ourobs.yaml", "baseline"),
    "comparison-evidence-scorings": _scorings("params-evidence.yaml"),
    "readings-evidence": _readings("params-evidence.yaml"),
    "table1-items": _table1_items,
    "table1-evidence": _table1_whole,
    "budget-evidence": _budget("params-evidence.yaml"),
    "budget-evidence-totals": _budget("params-evidence.yaml", tables=False),
    "budget-evidence-ablations": _budget("params-evidence-recipe.yaml", "params-evidence-ourobs.yaml"),
    "recipes": _recipes,
    "profiles": _profiles,
    "authors": _authors,
    "paramcount": _paramcount,
}


BEGIN = re.compile(r"<!-- ([\w-]+):begin -->")


def pages(root: Path = Path(".")) -> list[Path]:
    """Where generated blocks may stand: README.md and every markdown page under docs/."""
    return [root / "README.md", *sorted((root / "docs").rglob("*.md"))]


def names_in(text: str) -> list[str]:
    """The blocks a page holds, in order of first appearance."""
    return list(dict.fromkeys(BEGIN.findall(text)))


def pattern(name: str) -> re.Pattern:
    return re.compile(rf"<!-- {name}:begin -->\n(.*?)<!-- {name}:end -->", re.S)


@cache
def made(name: str) -> str:
    """Block `name` as its function makes it; made once per process, since a block may stand in several pages."""
    if name not in BLOCKS:
        raise ValueError(f"<!-- {name}:begin -->: no such generated block; expected one of {', '.join(BLOCKS)}")
    return BLOCKS[name]().strip()


def regenerate(text: str, names: Iterable[str] | None = None) -> str:
    """`text` with each of `names` (by default every block it holds) made afresh."""
    for name in names_in(text) if names is None else names:
        if not pattern(name).search(text):
            raise ValueError(f"no <!-- {name}:begin --> ... <!-- {name}:end --> block")
        block = f"<!-- {name}:begin -->\n{made(name)}\n<!-- {name}:end -->"
        text = pattern(name).sub(lambda _, block=block: block, text)
    return text


QUOTE = re.compile(r"<!-- quote:([\w-]+)\|([^|>]+)\|([^|>]+?) -->(.*?)<!-- /quote -->", re.S)


def table_cells(block: str) -> dict[str, dict[str, str]]:
    """A markdown table block as {first cell: {header: cell}}; text around the table is left out."""
    rows = [
        [cell.strip() for cell in line.strip().strip("|").split("|")]
        for line in block.splitlines()
        if line.startswith("|") and not set(line) <= set("|-: ")
    ]
    if not rows:
        return {}
    header, *body = rows
    return {cells[0]: dict(zip(header[1:], cells[1:])) for cells in body}


def quoted(name: str, row: str, column: str) -> str:
    """The cell of block `name` in the one row whose first cell is or starts with `row`, under header `column`."""
    where = f"<!-- quote:{name}|{row}|{column} -->"
    cells = table_cells(made(name))
    if not cells:
        raise ValueError(f"{where}: the {name} block holds no table")
    matches = [cells[row]] if row in cells else [cells[label] for label in cells if label.startswith(row)]
    if len(matches) != 1:
        found = "no row of the {} block starts" if not matches else f"{len(matches)} rows of the {{}} block start"
        raise ValueError(f"{where}: {found.format(name)} with {row!r}; expected one of {', '.join(cells)}")
    if column not in matches[0]:
        raise ValueError(f"{where}: the {name} block has no column {column!r}; expected one of {', '.join(matches[0])}")
    return matches[0][column]


def requote(text: str) -> str:
    """`text` with every quote of a block's cell made afresh."""
    return QUOTE.sub(lambda m: f"<!-- quote:{m[1]}|{m[2]}|{m[3]} -->{quoted(m[1], m[2], m[3])}<!-- /quote -->", text)


CODE = re.compile(r"```.*?```|`[^`\n]*`", re.S)
NUMBER = re.compile(r"(?<![\w.#/-])[+-]?\d+(?:[.,]\d+)*%?(?![\w/])")


# What the results tables write: a difference's interval, both bounds signed ("[-2, +11]"), and a success
# rate's mean ± std over seeds, whole percents ("5 ± 7"; measurements elsewhere carry decimals or units).
RESULT = re.compile(r"\[[+-]\d+(?:\.\d+)?, [+-]\d+(?:\.\d+)?\]|(?<![\d.])\d+ ± \d+(?![\d.])")


def prose(text: str) -> str:
    """A page's prose: what no block or quote makes, outside code, comments and link targets."""
    for name in names_in(text):
        text = pattern(name).sub("", text)
    text = QUOTE.sub("", text)
    text = re.sub(r"<!--.*?-->", "", CODE.sub("", text), flags=re.S)
    return re.sub(r"\]\([^)]*\)", "]", text)


def typed_numbers(text: str) -> list[str]:
    """The numbers of a page's prose that no block or quote makes."""
    return NUMBER.findall(prose(text))


def typed_results(text: str) -> list[str]:
    """The differences' intervals and success rates (mean ± std) typed in a page's prose: each should be a
    quote of the block it is from."""
    return RESULT.findall(prose(text))


def main(argv=None) -> None:
    import argparse

    from . import runtime

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--typed", action="store_true", help="count the numbers in prose that nothing generates")
    typed = parser.parse_args(argv).typed
    runtime.setup(plots=True)
    if typed:
        texts = {page: page.read_text() for page in pages()}
        counts = {page: len(typed_numbers(text)) for page, text in texts.items()}
        for page, count in counts.items():
            print(f"{page}: {count}")
        print(
            f"in all: {sum(counts.values())} numbers typed by hand in README.md and docs/, of which "
            f"{sum(len(typed_results(text)) for text in texts.values())} results (intervals, mean ± std)"
        )
        return
    held = set()
    for page in pages():
        text = page.read_text()
        names = names_in(text)
        if names or QUOTE.search(text):
            try:
                current = requote(regenerate(text, names))
            except ValueError as error:
                raise SystemExit(f"error: {page}: {error}") from None
            if current != text:
                page.write_text(current)
            print(f"{page}: {', '.join(names) or 'quotes only'}")
            held.update(names)
    if missing := set(BLOCKS) - held:
        raise SystemExit(f"error: no page holds the block(s) {', '.join(sorted(missing))}")
    print(f"{table1_figure()}: Table 1 as a whole")


if __name__ == "__main__":
    main()
