"""The six notebooks: committed without outputs, and executed by papermill against small fixture results."""

import json
import shutil
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import nbformat
import numpy as np
import pandas as pd
import papermill
import pytest
import torch
import yaml

from densepolicy import comparison, paper, plots, render
from densepolicy.aggregate import curves, table, wallclock_curves, write_csv
from densepolicy.cost.latency import report, write_json
from densepolicy.evaluate import write_video
from densepolicy.fields import build
from densepolicy.layout import Layout, Run
from densepolicy.params.latency_heads import HEADS
from densepolicy.params.settings import LatencySettings, load_settings

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: minutes of CPU or many processes


REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = REPO / "notebooks"
# Each notebook -> the figures it must write when its results are there.
FIGURES = {
    "table_sim": ["table_sim.png"],
    "fig_ablation": ["fig_ablation.png", "table_dense_ablation.png"],
    "fig_inference": ["fig_inference.png", "fig_complexity.png"],
    "fig_training_efficiency": ["fig_training_efficiency.png", "fig_wallclock.png"],
    "table_real": ["table_real.png"],
    "demos": ["demos.png"],
}
# One notebook per kind of input: a results table, the profile folder, the demo summaries.
MISSING = ("table_sim", "fig_inference", "demos")
TASKS, SEEDS = ("reach-v3", "hammer-v3"), (0, 1)
VIDEO_RUN = ("dense-pointcloud", "reach-v3", 0)
LATENCY_SETTINGS = dict(
    heads=[spec.name for spec in HEADS],
    repeats=1,
    warmup=0,
    sweep_repeats=1,
    sweep_warmup=0,
    horizons=[4, 16, 128],
    train_batch=2,
    train_steps=1,
    threads=1,
)


def fake_evaluation(variant: str, task: str, seed: int, rng) -> dict:
    rates = rng.choice([0.0, 1 / 3, 2 / 3, 1.0], size=3).tolist()
    points = [{"epoch": epoch, "success_rate": rate} for epoch, rate in enumerate(rates, 1)]
    return {
        "variant": variant, "task": task, "seed": seed, "top5_success": float(np.mean(rates)),
        "final_success": rates[-1], "episodes": 2, "test_points": points,
    }  # fmt: skip


@pytest.fixture(scope="module")
def fixture_results(tmp_path_factory) -> Path:
    """A repository root with every results file the notebooks read, made by the pipeline's own writers."""
    root = tmp_path_factory.mktemp("repo")
    results, rng = root / "results", np.random.default_rng(0)
    params = load_settings(REPO / "params.yaml")
    variants = [v for v in (*params.train.variants, *params.train.extra_variants) if v != "dense-state"]
    grid = [(v, t, s) for v in variants for t in TASKS for s in SEEDS] + [("dense-state", "reach-v3", 0)]
    evaluations = [fake_evaluation(*run, rng) for run in grid]
    write_csv(table(evaluations, params), results / "table_sim.csv")
    curve = curves(evaluations, params)
    write_csv(curve, results / "curves.csv")
    runs = [Run(*run, Layout(root)) for run in grid]
    for run in runs:
        run.train_timing.parent.mkdir(parents=True)
        run.train_timing.write_text("".join(f'{{"epoch": {e}, "seconds": 60}}\n' for e in range(1, 4)))
    write_csv(wallclock_curves(runs, curve), results / "timings" / "curves.csv")
    strong, weak = [[[True, True]] * 3] * 2, [[[False, False]] * 3] * 2  # 2 seeds, 3 test points, 2 episodes
    rows = [
        comparison.row("baseline", "hammer-v3", "dense-pointcloud", "diffusion-pointcloud", strong, weak),
        comparison.row("ablation", "hammer-v3", "next_token-pointcloud", "dense-pointcloud", weak, strong),
        comparison.row("ablation", "reach-v3", "next_chunk-pointcloud", "dense-pointcloud", [], strong),
    ]
    write_csv(pd.DataFrame(rows, columns=comparison.COLUMNS), results / "comparison.csv")
    torch.manual_seed(0)
    write_json(
        results / "latency" / "fixture-smoke.json",
        report(build(LatencySettings, LATENCY_SETTINGS), torch.device("cpu"), smoke=True),
    )
    for task in TASKS:
        summary = {
            "task": task,
            "n_demos": 2,
            "attempts": 2,
            "expert_success_rate": 1.0,
            "mean_length": 17.5,
        }
        (results / "demos").mkdir(parents=True, exist_ok=True)
        (results / "demos" / f"{task}.json").write_text(json.dumps(summary))
    # One task with its figure and video, the other without: both branches of the demos notebook.
    (results / "figures").mkdir()
    plots.rgb_and_point_cloud(
        rng.integers(0, 255, (8, 8, 3), dtype=np.uint8),
        rng.normal(size=(16, 3)),
        results / "figures" / f"{TASKS[0]}_rgb_pointcloud.png",
    )
    variant, task, seed = VIDEO_RUN
    write_video(
        [rng.integers(0, 255, (16, 16, 3), dtype=np.uint8) for _ in range(4)],
        root / "runs" / variant / task / f"seed{seed}" / "rollout.mp4",
    )
    (results / "runs" / variant / task / f"seed{seed}").mkdir(parents=True)
    (results / "runs" / variant / task / f"seed{seed}" / "eval.json").write_text(json.dumps({"video_success": True}))
    return root


def execute(name: str, root: Path, out: Path) -> nbformat.NotebookNode:
    out.mkdir(parents=True, exist_ok=True)
    parameters = {"results_dir": str(root / "results"), "figures_dir": str(out / "figures")}
    if name == "demos":
        parameters |= {"runs_dir": str(root / "runs")}
    # python3: ipykernel's own kernelspec, which starts the interpreter running this test (the DVC stage's choice too).
    return papermill.execute_notebook(NOTEBOOKS / f"{name}.ipynb", out / f"{name}.ipynb", parameters=parameters,
                                      kernel_name="python3", cwd=NOTEBOOKS, progress_bar=False)  # fmt: skip


def outputs(notebook: nbformat.NotebookNode) -> list[dict]:
    return [output for cell in notebook.cells if cell.cell_type == "code" for output in cell.outputs]


def text_of(notebook: nbformat.NotebookNode) -> str:
    return json.dumps(outputs(notebook), ensure_ascii=False)


def test_every_notebook_is_listed():
    assert sorted(p.stem for p in NOTEBOOKS.glob("*.ipynb")) == sorted(FIGURES)


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_committed_without_outputs_and_with_parameters(name):
    notebook = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    nbformat.validate(notebook)
    code = [cell for cell in notebook.cells if cell.cell_type == "code"]
    assert all(not cell.outputs and cell.execution_count is None for cell in code), (
        f"{name}: clear outputs before committing"
    )
    assert sum("parameters" in cell.metadata.get("tags", []) for cell in code) == 1


@pytest.fixture(scope="module")
def executed(fixture_results, tmp_path_factory) -> dict:
    """(notebook, "fixture" or "missing") -> (output folder, executed notebook); the kernels run side by side,
    as most of each run is the kernel starting and importing torch."""
    out = tmp_path_factory.mktemp("executed")
    jobs = {(name, "fixture"): (fixture_results, out / "fixture") for name in FIGURES}
    jobs |= {(name, "missing"): (out / "empty", out / "missing") for name in MISSING}
    with ThreadPoolExecutor(max_workers=3) as pool:
        futures = {key: pool.submit(execute, key[0], root, folder) for key, (root, folder) in jobs.items()}
    return {key: (jobs[key][1], future.result()) for key, future in futures.items()}


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_renders_its_figures(name, executed):
    out, notebook = executed[name, "fixture"]
    for figure in FIGURES[name]:
        path = out / "figures" / figure
        assert path.is_file() and path.stat().st_size > 1000, f"{name}: {figure} missing or empty"
    assert not [o for o in outputs(notebook) if o["output_type"] == "error"]
    assert "Not run" not in text_of(notebook) or name == "demos", "every results file was given"


def test_table_sim_shows_ours_beside_the_paper_and_not_run(executed):
    text = text_of(executed["table_sim", "fixture"][1])
    assert "paper: 47 ± 10" in text  # 3D Dense, Bin Picking: not run by the fixture
    assert "ours: not run" in text and "(2/11 tasks)" in text
    assert "Scale `quick`: 3 of the paper's 3000 epochs (0.1%), 2 evaluation episodes" in text and "smoke scale" in text


def test_the_comparisons_stand_beside_table_1_and_the_ablation_figure(executed):
    table_sim = text_of(executed["table_sim", "fixture"][1])
    assert "Hammer: dense-pointcloud against diffusion-pointcloud" in table_sim
    assert "+100 [+100, +100]" in table_sim and "dense-pointcloud ahead" in table_sim
    assert "next_token-pointcloud against" not in table_sim, "Table 1 shows Dense against the baselines only"
    ablation = text_of(executed["fig_ablation", "fixture"][1])
    assert "Hammer: next_token-pointcloud against dense-pointcloud" in ablation and "-100 [-100, -100]" in ablation
    assert "Reach: next_chunk-pointcloud against dense-pointcloud" in ablation and "not yet" in ablation


def test_demos_embeds_the_video_and_says_how_to_make_the_rest(executed):
    text = text_of(executed["demos", "fixture"][1])
    assert "<video" in text and "succeeded" in text
    assert "python -m densepolicy.demos --task hammer-v3 --figure" in text and "dvc pull" in text


@pytest.mark.parametrize("name", MISSING)
def test_missing_results_give_a_message_not_a_traceback(name, executed):
    notebook = executed[name, "missing"][1]
    assert not [o for o in outputs(notebook) if o["output_type"] == "error"]
    assert "not found.** Make it with `dvc repro" in text_of(notebook)


def test_every_figure_helper_explains_missing_results_instead_of_failing(tmp_path):
    for figure in (
        plots.ablation_figure(None, None, tmp_path / "a.png", ""),
        plots.inference_figure(None, tmp_path / "i.png"),
        plots.complexity_figure(None, tmp_path / "c.png"),
        plots.demos_figure(None, tmp_path / "d.png"),
    ):
        assert "not found" in figure.data
    assert not list(tmp_path.iterdir()), "no figure is drawn from nothing"
    # The learning-efficiency figure still shows the paper's panel; Table 1 and the ablation table stay "not run".
    assert plots.efficiency_figure(None, tmp_path / "e.png", "").filename == str(tmp_path / "e.png")
    # DexArt's columns say it cannot be reproduced here rather than that it was not run.
    sim = plots.sim_table(None)
    dexart = list(paper.SIM_BENCHMARKS["DexArt"])
    assert sim[dexart].map(lambda cell: cell.startswith("ours: not reproducible\n")).all().all()
    for cells in (sim.drop(columns=dexart), plots.dense_ablation_table(None)):
        assert cells.map(lambda cell: cell.startswith(f"ours: {plots.NOT_RUN}\n")).all().all()
    assert {"Door", "Pen"} <= set(plots.dense_ablation_table(None).columns)


def test_the_efficiency_figure_has_a_row_per_modality_the_profile_trained(tmp_path, monkeypatch):
    """A point-cloud-only profile (evidence) gets its 3D row; a profile with none of the figure's methods is
    told so, not that its curves file is missing."""
    titles = []
    monkeypatch.setattr(
        plots, "_save", lambda fig, path: titles.append([a.get_title() for a in fig.axes if a.get_visible()])
    )
    epochs = [(variant, task, seed, epoch, 10.0 * seed) for variant in ("dense-pointcloud", "diffusion-pointcloud")
              for task in ("hammer-v3", "shelf-place-v3") for seed in (0, 1) for epoch in (40, 80)]  # fmt: skip
    curves = pd.DataFrame(epochs, columns=["variant", "task", "seed", "epoch", "success"])
    plots.efficiency_figure(curves, tmp_path / "3d.png", "")
    assert titles.pop() == ["ours (3D, simulation): Hammer", "ours (3D, simulation): Shelf Place",
                            "paper (real robot): Pour Balls, 2D"]  # fmt: skip
    two_d = curves[curves["task"] == "hammer-v3"].assign(
        variant=lambda f: f["variant"].str.replace("pointcloud", "image")
    )
    plots.efficiency_figure(pd.concat([curves, two_d]), tmp_path / "both.png", "")
    assert titles.pop() == ["ours (2D, simulation): Hammer", "paper (real robot): Pour Balls, 2D",
                            "ours (3D, simulation): Hammer", "ours (3D, simulation): Shelf Place"]  # fmt: skip
    # The recipe profile (evidence-recipe) trains 3D Dense alone, under the authors' real-robot recipe.
    recipe = curves[curves["variant"] == "dense-pointcloud"].assign(variant="dense_real_robot-pointcloud")
    plots.efficiency_figure(recipe, tmp_path / "recipe.png", "")
    assert titles.pop() == ["ours (3D, simulation): Hammer", "ours (3D, simulation): Shelf Place",
                            "paper (real robot): Pour Balls, 2D"]  # fmt: skip
    plots.efficiency_figure(curves.assign(variant="next_token-pointcloud"), tmp_path / "none.png", "")
    assert titles.pop()[-1].endswith(
        "ours: not run (this profile trained none of ACT, DP, Dense, DP3, 3D Dense, 3D Dense, real-robot recipe)"
    )
    plots.efficiency_figure(None, tmp_path / "missing.png", "")
    assert titles.pop()[-1].endswith("(results/curves.csv missing)")


def test_the_ablation_figure_has_a_panel_per_ablated_task_naming_only_what_ran(tmp_path, monkeypatch):
    """The evidence grid: Dense on Hammer and Box Close, next-token and next-chunk on Box Close only, one of
    them finished. Hammer has no ablation, so no panel; Box Close's legend has Dense and next-token, and its
    title says that next-chunk is still to come."""
    panels = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: panels.append(
        [(a.get_title(), [t.get_text() for t in a.get_legend().get_texts()] if a.get_legend() else [])
         for a in fig.axes]))  # fmt: skip
    cells = [("dense-pointcloud", "hammer-v3", 3), ("dense-pointcloud", "box-close-v3", 3),
             ("next_token-pointcloud", "box-close-v3", 1), ("next_chunk-pointcloud", "box-close-v3", 0)]  # fmt: skip
    table = pd.DataFrame(cells, columns=["variant", "task", "seeds"])
    curves = pd.DataFrame(
        [(variant, task, seed, point, 10.0 * point) for variant, task, seeds in cells for seed in range(seeds)
         for point in (1, 2)], columns=["variant", "task", "seed", "test_point", "running_top5"])  # fmt: skip
    plots.ablation_figure(curves, table, tmp_path / "a.png", "")
    assert panels.pop() == [("Box Close\n(not yet: next-chunk)", ["next-token", "Dense", "paper: 3D Dense, Table 1"])]
    plots.ablation_figure(curves, table.assign(task="a-new-task"), tmp_path / "a.png", "")  # not in Table 1
    assert panels.pop() == [("a-new-task\n(not yet: next-token, next-chunk, Dense)", [])]
    no_ablation = plots.ablation_figure(curves, table[table["variant"] == "dense-pointcloud"], tmp_path / "a.png", "")
    assert "no next_token-pointcloud, next_chunk-pointcloud in the grid" in no_ablation.data and not panels


def test_a_cell_still_to_come_reads_not_yet_and_stays_out_of_the_average():
    rows = [("dense-pointcloud", "hammer-v3", 3, 40.0, 10.0), ("dense-pointcloud", "box-close-v3", 0, np.nan, np.nan)]
    sim = plots.sim_table(pd.DataFrame(rows, columns=["variant", "task", "seeds", "top5_mean", "top5_std"]))
    assert sim.loc["3D Dense", "Box Close"].startswith("ours: not yet\npaper: ")
    assert sim.loc["3D Dense", "Peg Insert Side"].startswith("ours: not run\n")
    assert sim.loc["3D Dense", "Avg"].startswith("ours: 40 ± 10 (1/11 tasks)\n")


def test_a_cell_with_fewer_seeds_than_the_rest_says_how_many(tmp_path):
    """A grid still growing (`aggregate --finished`): 3D Dense on Hammer has 2 seeds in, DP3 on it 1."""
    rows = [("dense-pointcloud", "hammer-v3", 2, 40.0, 10.0), ("diffusion-pointcloud", "hammer-v3", 1, 20.0, 0.0)]
    table = pd.DataFrame(rows, columns=["variant", "task", "seeds", "top5_mean", "top5_std"])
    sim = plots.sim_table(table)
    assert sim.loc["3D Dense", "Hammer"].startswith("ours: 40 ± 10\npaper: ")
    assert sim.loc["DP3", "Hammer"].startswith("ours: 20 ± 0\n(1 of 2 seeds)\npaper: ")
    ablation = plots.dense_ablation_table(table)
    assert ablation.loc[plots.DENSE_ABLATIONS["dense-pointcloud"], "Hammer"].startswith("ours: 40 ± 10\n")


def test_no_text_of_a_table_figure_runs_over_its_cell(tmp_path, monkeypatch):
    """Table 1's Avg cell is its longest: every cell's text fits inside its cell, however long its lines."""
    drawn = {}

    def keep(fig, path):
        fig.canvas.draw()
        drawn["fig"] = fig

    monkeypatch.setattr(plots, "_save", keep)
    cells = pd.DataFrame({"Hammer": ["ours: 41 ± 14\npaper: 100 ± 0", "ours: not yet\npaper: 76 ± 4"],
                          "Avg": ["ours: 32 ± 8 (7/11 tasks)\npaper: 72 ± 4; same 7: 72\nvs DP3-small over 6:\n+6 [-1, +12]",
                                  "a line far longer than the others of its column, some seventy-five characters in all"]},
                         index=["3D Dense", "DP3\n(ours: DP3-small (64-128-256))"])  # fmt: skip
    plots.table_figure(cells, tmp_path / "table.png", title="Table 1")
    fig = drawn["fig"]
    renderer = fig.canvas.get_renderer()
    table = fig.axes[0].tables[0]
    for cell in table.get_celld().values():
        text, box = cell.get_text().get_window_extent(renderer), cell.get_window_extent(renderer)
        assert box.x0 <= text.x0 and text.x1 <= box.x1, cell.get_text().get_text()


def test_the_ablation_table_has_both_condition_forms():
    """Each profile ablates the condition form its default is not: both rows, ours in the form's own row."""
    rows = [("dense-pointcloud", "hammer-v3", 3, 5.0, 6.0), ("dense_per_step-pointcloud", "hammer-v3", 3, 9.0, 8.0)]
    table = pd.DataFrame(rows, columns=["variant", "task", "seeds", "top5_mean", "top5_std"])
    ablation = plots.dense_ablation_table(table)
    per_step, flattened = (plots.DENSE_ABLATIONS[f"dense_{form}-pointcloud"] for form in ("per_step", "flattened"))
    assert ablation.loc[per_step, "Hammer"] == "ours: 9 ± 8\npaper: not in the paper"
    assert ablation.loc[flattened, "Hammer"].startswith(f"ours: {plots.NOT_RUN}\n")


def test_the_recipe_profile_shows_its_runs_in_the_ablation_table():
    """evidence-recipe trains only dense_real_robot-pointcloud: its cell is in the recipe's own row, not Dense's."""
    rows = [("dense_real_robot-pointcloud", "hammer-v3", 3, 49.3, 9.0)]
    ablation = plots.dense_ablation_table(
        pd.DataFrame(rows, columns=["variant", "task", "seeds", "top5_mean", "top5_std"])
    )
    recipe, default = plots.DENSE_ABLATIONS["dense_real_robot-pointcloud"], plots.DENSE_ABLATIONS[plots.DENSE]
    assert ablation.loc[recipe, "Hammer"] == "ours: 49 ± 9\npaper: not in the paper"
    assert ablation.loc[default, "Hammer"].startswith(f"ours: {plots.NOT_RUN}\npaper: 100 ± 0")


def test_the_profile_shown_is_the_newest_full_one_and_a_smoke_one_only_when_alone(tmp_path, monkeypatch):
    import IPython.display

    shown = []
    monkeypatch.setattr(IPython.display, "display", shown.append)

    def measured(name: str, smoke: bool, at: str) -> None:
        (tmp_path / f"{name}.json").write_text(json.dumps({"name": name, "smoke": smoke, "measured_at": at}))

    assert plots.load_latency(tmp_path) is None and "not found" in shown[0].data
    measured("smoke-new", True, "2026-12-18T10:00:00")
    assert plots.load_latency(tmp_path)["name"] == "smoke-new"
    measured("full-old", False, "2026-12-01T10:00:00")
    measured("full-new", False, "2026-12-02T10:00:00")
    measured("smoke-newest", True, "2026-12-19T10:00:00")
    assert plots.load_latency(tmp_path)["name"] == "full-new"


def test_start_bias_table_compares_kept_failed_and_evaluation_starts():
    group = {"n": 3, "mean": 40.0, "std": 5.0, "min": 30.0, "max": 50.0}
    stats = {"measure": "rotation (degrees)", "kept": group, "failed": {"n": 0}, "eval": {**group, "mean": 60.0}}
    demos = pd.DataFrame(
        [
            {"task": "adroit-pen", "attempts": 3, "start_stats": stats},
            {"task": "reach-v3", "attempts": 10, "start_stats": None},
        ]
    ).set_index("task")
    table = plots.start_bias_table(demos)
    assert list(table.index) == ["adroit-pen"]
    assert (
        table.loc["adroit-pen", "kept demos"] == "40 ± 5 (n=3)" and table.loc["adroit-pen", "failed attempts"] == "none"
    )
    assert table.loc["adroit-pen", "evaluation starts"].startswith("60 ±") and table.loc["adroit-pen", "attempts"] == 3
    assert plots.start_bias_table(demos.drop(columns="start_stats")) is None


def test_the_demos_page_is_the_same_with_and_without_the_cached_video(fixture_results, tmp_path):
    """The stage renders from its declared inputs only: a machine with the DVC-cached video and a fresh clone
    without it make the same page, with the rollout's outcome from the committed eval.json."""
    root = tmp_path / "project"
    shutil.copytree(fixture_results, root)
    shutil.copytree(NOTEBOOKS, root / "notebooks")
    layout = Layout(root)
    page = (render.render("demos", layout) / "demos.html").read_text()
    assert "<video" not in page and "seed 0, final test point, evaluation episode 0: succeeded" in page
    assert "make lab" in page
    shutil.rmtree(layout.runs)
    assert (render.render("demos", layout) / "demos.html").read_text() == page


def test_the_render_stage_swaps_in_a_whole_folder_reproducibly_and_refuses_missing_inputs(fixture_results, tmp_path):
    root = tmp_path / "project"
    shutil.copytree(fixture_results, root)
    shutil.copytree(NOTEBOOKS, root / "notebooks")
    layout = Layout(root)
    written = render.render("table_sim", layout)
    assert sorted(p.name for p in written.iterdir()) == ["table_sim.html", "table_sim.png"]
    page = (written / "table_sim.html").read_text()
    assert ".tmp" not in page, "the page names the final folder"
    assert '<link href="../../../notebooks/page.css" rel="stylesheet"/>' in page and "<style" in page
    assert "--jp-layout-color0:" not in page, "nbconvert's stylesheet (its theme's variables) is linked, not inlined"
    assert [p.name for p in layout.figures.iterdir() if p.name.startswith(".")] == []
    before = {p.name: p.read_bytes() for p in written.iterdir()}
    render.render("table_sim", layout)
    assert {p.name: p.read_bytes() for p in written.iterdir()} == before, "the same inputs, the same bytes"
    (root / "results/table_sim.csv").unlink()
    with pytest.raises(
        ValueError,
        match=r"results/table_sim\.csv: missing, and notebook table_sim reads it; run `dvc repro aggregate` first$",
    ):
        render.render("table_sim", layout)
    assert {p.name: p.read_bytes() for p in written.iterdir()} == before, "the committed figures stay"


def test_the_committed_stylesheet_is_what_nbconvert_inlines_and_every_committed_page_links_it():
    assert (REPO / render.STYLESHEET).read_text() == render.stylesheet(), (
        f"{render.STYLESHEET} is stale: run `python -m densepolicy.render --stylesheet`"
    )
    pages = sorted(REPO.glob("results/*/figures/*/*.html"))
    assert pages
    for page in pages:
        [link] = [line for line in page.read_text().splitlines() if line.startswith("<link href=")]
        target = (page.parent / link.split('"')[1]).resolve()
        assert target == (REPO / render.STYLESHEET).resolve(), f"{page.relative_to(REPO)}: links {link}"


def test_a_table_without_a_column_its_notebook_reads_or_a_missing_notebook_is_one_line_before_any_render(
    fixture_results, tmp_path
):
    root = tmp_path / "project"
    shutil.copytree(fixture_results, root)
    shutil.copytree(NOTEBOOKS, root / "notebooks")
    layout = Layout(root)
    before = sorted(layout.figures.rglob("*")) if layout.figures.exists() else []
    table = pd.read_csv(layout.table_sim)
    table.drop(columns=["top5_std"]).to_csv(layout.table_sim, index=False)
    with pytest.raises(ValueError, match=r"table_sim\.csv: lacks the column top5_std, which notebook table_sim reads: "
                                         r"written by an older aggregate\? run `dvc repro aggregate`$"):  # fmt: skip
        render.render("table_sim", layout)
    (root / "notebooks/fig_ablation.ipynb").unlink()
    with pytest.raises(ValueError, match=r"notebooks/fig_ablation\.ipynb: missing; restore it with `git checkout"):
        render.render("fig_ablation", layout)
    assert (sorted(layout.figures.rglob("*")) if layout.figures.exists() else []) == before, "nothing rendered"


def test_every_notebook_input_is_a_dep_of_the_notebooks_stage_and_its_columns_are_what_aggregate_writes():
    stage = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]["notebooks"]
    assert stage["matrix"]["notebook"] == list(render.NOTEBOOK_INPUTS)
    deps = set(stage["deps"])
    for inputs in render.NOTEBOOK_INPUTS.values():
        for wanted in inputs:
            assert f"results/${{item.scale}}/{wanted.relative}" in deps
            if wanted.columns:
                header = (REPO / "results/quick" / wanted.relative).read_text().splitlines()[0].split(",")
                assert tuple(header) == wanted.columns, wanted.relative


def test_table_1_names_a_narrower_unet_than_dp3s_and_its_avg_carries_the_stratified_difference():
    rows = [("dense-pointcloud", "3D Dense", "hammer-v3", 3, 41.0, 14.0), ("dense-pointcloud", "3D Dense", "box-close-v3", 3, 61.0, 12.0),
            ("diffusion-pointcloud", "DP3-small (64-128-256)", "hammer-v3", 3, 30.0, 14.0),
            ("diffusion-pointcloud", "DP3-small (64-128-256)", "box-close-v3", 1, 45.0, np.nan)]  # fmt: skip
    table = pd.DataFrame(rows, columns=["variant", "name", "task", "seeds", "top5_mean", "top5_std"])
    comparisons = pd.DataFrame(
        [("baseline", "Avg", 2, "dense-pointcloud", "diffusion-pointcloud", 13.5, -1.0, 27.0)],
        columns=["kind", "task", "tasks", "variant", "reference", "difference", "low", "high"],
    )
    sim = plots.sim_table(table, comparisons)
    assert "DP3" not in sim.index and "DP3\n(ours: DP3-small (64-128-256))" in sim.index
    # One seed has no std (ddof 1): its mean alone, and the Avg's std is undefined too.
    assert sim.loc["DP3\n(ours: DP3-small (64-128-256))", "Box Close"].startswith("ours: 45\n(1 of 3 seeds)\n")
    dense_avg = sim.loc["3D Dense", "Avg"]
    assert dense_avg == "ours: 51 ± 13 (2/11 tasks)\npaper: 72 ± 4; same 2: 84\nvs DP3-small over 2:\n+14 [-1, +27]"
    curves = table.assign(epoch=40, seed=0, success=table["top5_mean"])
    labels, colours = plots._labels(curves, plots.WALLCLOCK_VARIANTS)
    assert labels["diffusion-pointcloud"] == "DP3-small (64-128-256)" and labels["dense-pointcloud"] == "3D Dense"
    assert colours["DP3-small (64-128-256)"] == plots.EFFICIENCY_COLOURS["DP3"]
