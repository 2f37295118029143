"""The paper's reported numbers in densepolicy.paper, against the paper's .tex and its own text."""

import os
import re
from pathlib import Path

import numpy as np
import pytest

from densepolicy import paper

REPO = Path(__file__).resolve().parents[1]
# The paper's full LaTeX source, where it is at hand (not in a clone), and the excerpts of it in this
# repository (Tables 1 and 2 and two paragraphs, verbatim), which the checks read.
FULL_TEX = Path(os.environ.get("DENSEPOLICY_PAPER_TEX", REPO.parent / "shared/paper/dense_policy_iccv2025.tex"))
EXCERPTS = Path(__file__).parent / "data" / "paper-excerpts.tex"
SEPARATOR = "\n\n%% ----\n\n"


@pytest.fixture(scope="module")
def tex() -> str:
    return EXCERPTS.read_text()


def test_the_excerpts_are_verbatim_parts_of_the_paper_s_source(tex):
    if not FULL_TEX.is_file():
        pytest.skip(f"{FULL_TEX}: the full source is not here (set DENSEPOLICY_PAPER_TEX); the excerpts are checked")
    full = FULL_TEX.read_text()
    excerpts = tex.split("\n\n", 1)[1].strip("\n").split(SEPARATOR)
    assert len(excerpts) == 4 and all(excerpt in full for excerpt in excerpts)


def table_rows(tex: str, label: str) -> dict[str, list[str]]:
    """The body rows of the tabular labelled `label`: method -> its cells, LaTeX markup stripped."""
    tabular = tex[: tex.index(f"\\label{{{label}}}")].rsplit("\\begin{tabular}", 1)[1]
    body = tabular.split("\\hline", 2)[2]  # after the header, which sits between the first two rules
    rows = {}
    for line in body.split("\\\\"):
        line = re.sub(r"\\cellcolor\[HTML\]\{\w+\}|\\mathbf|\\cite\{\w+\}|[${}~]|\\hline", "", line).replace(
            "\\pm", "±"
        )
        cells = [cell.strip() for cell in line.split("&")]
        if len(cells) > 2:
            rows[cells[0].replace("\\model", "Dense").strip()] = cells[1:]
    return rows


def test_table_sim_matches_the_tex_cell_by_cell(tex):
    rows = table_rows(tex, "simtask")
    assert list(rows) == list(paper.TABLE_SIM)
    for method, cells in rows.items():
        assert [f"{mean}±{std}" for mean, std in paper.TABLE_SIM[method].values()] == [
            c.replace(" ", "") for c in cells
        ], method


def test_table_real_spot_values_match_the_tex(tex):
    rows = table_rows(tex, "realtask")
    assert rows["3D Dense"][:4] == ["85", "45", "85", "7.30/10"] and rows["RISE"][6] == "0.6/3.0"
    assert rows["ACT"][0] == "35" and rows["2D Dense"][5] == "-"
    assert paper.TABLE_REAL["3D Dense"][:4] == (85, 45, 85, 7.30) and paper.TABLE_REAL["RISE"][6] == 0.6
    assert paper.TABLE_REAL["ACT"][0] == 35 and paper.TABLE_REAL["2D Dense"][5] is None


def test_the_texts_own_claims_follow_from_the_numbers(tex):
    # Section 4.2: "19% higher success rate compared to DP3, and 27% higher ... compared to DP".
    assert "\\textbf{19\\% higher}" in tex and "\\textbf{27\\% higher}" in tex
    assert paper.TABLE_SIM["3D Dense"]["Avg"][0] - paper.TABLE_SIM["DP3"]["Avg"][0] == 19
    assert paper.TABLE_SIM["2D Dense"]["Avg"][0] - paper.TABLE_SIM["DP"]["Avg"][0] == 27
    # Section 5.4: "9.19M more parameters than DP", "nearly ten times faster".
    assert "9.19M more parameters than DP" in tex
    dense, dp = paper.INFERENCE["Dense"], paper.INFERENCE["DP"]
    assert round(dense["parameters_millions"] - dp["parameters_millions"], 2) == 9.19
    assert 9.5 < dp["latency_ms"] / dense["latency_ms"] < 10.5


def test_the_average_column_is_the_mean_over_the_eleven_tasks():
    for method, row in paper.TABLE_SIM.items():
        means, stds = zip(*(row[task] for task in paper.SIM_TASKS))
        assert abs(np.mean(means) - row["Avg"][0]) <= 0.5 and abs(np.mean(stds) - row["Avg"][1]) <= 0.5, method


def test_every_metaworld_task_is_a_column_of_table_1():
    assert set(paper.METAWORLD_TASKS.values()) == set(paper.SIM_BENCHMARKS["MetaWorld"])
    assert all(len(values) == len(paper.LEARNING_EFFICIENCY_EPOCHS) for values in paper.LEARNING_EFFICIENCY.values())


@pytest.mark.parametrize(("down_dims", "name"), [((512, 1024, 2048), "DP3"), ((128, 256, 384), "Simple DP3"),
                                                 ((64, 128, 256), "DP3-small (64-128-256)"),
                                                 ((1024, 2048, 4096), "DP3-wide (1024-2048-4096)")])  # fmt: skip
def test_a_3d_diffusion_head_is_named_by_its_unets_width_never_dp3_unless_it_is_dp3s(down_dims, name):
    assert paper.variant_name("diffusion-pointcloud", "diffusion", "pointcloud", down_dims) == name
    assert paper.variant_name("dense-pointcloud", "dense", "pointcloud", None) == "3D Dense"
    assert paper.variant_name("my-variant", "dense", "state", None) == "my-variant"


def test_the_papers_average_over_a_subset_of_tasks_is_table_1s_rule_on_those_columns():
    assert paper.reported_average("3D Dense", ["Hammer", "Box Close"]) == (84.5, 4.0)
    assert paper.reported_average("3D Dense", []) is None and paper.reported_average("ACT", ["Hammer"]) is None
