"""Stage `notebooks`: run one notebook with papermill and render it to HTML beside the PNGs it writes.

    python -m densepolicy.render table_sim

Its inputs are checked first: a notebook whose results files are missing stops in one line naming
the file and the stage that makes it, and the committed figures stay as they are (in JupyterLab the
same notebook explains what is missing instead). The output folder, results/<scale>/figures/<name>/, is
written as a temporary sibling and swapped in whole at the end.

The page is nbconvert's lab page with its stylesheet linked rather than inlined: every page links the one
committed notebooks/page.css, which `python -m densepolicy.render --stylesheet` writes from nbconvert's own
(tests/test_notebooks.py fails when it is stale).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
from dataclasses import dataclass
from pathlib import Path

from . import runtime
from .atomic import replacing
from .fields import fail
from .layout import Layout
from .params.settings import load_settings

TEMPLATES = Path(__file__).parent / "templates"  # templates/page: the lab page, its stylesheet linked
STYLESHEET = Path("notebooks/page.css")  # relative to the project root

TABLE_SIM = ("variant", "method", "modality", "name", "task", "seeds", "top5_mean", "top5_std", "final_mean",
             "final_std", "scale", "episodes", "epochs")  # fmt: skip
CURVES = ("variant", "method", "modality", "name", "task", "seed", "test_point", "epoch", "success", "running_top5")
COMPARISON = ("kind", "task", "tasks", "variant", "reference", "seeds", "reference_seeds", "top5", "reference_top5",
              "paper_top5", "paper_reference_top5", "difference", "low", "high", "reading", "t_low", "t_high",
              "t_reading")  # fmt: skip


@dataclass(frozen=True)
class Input:
    """A result a notebook reads: its path under results/<scale>/ (among the notebooks stage's deps in dvc.yaml),
    the stage that writes it, and for a table the columns the page reads (the ones `aggregate` writes)."""

    relative: str
    stage: str
    columns: tuple[str, ...] = ()


NOTEBOOK_INPUTS: dict[str, tuple[Input, ...]] = {
    "table_sim": (Input("table_sim.csv", "aggregate", TABLE_SIM), Input("comparison.csv", "aggregate", COMPARISON)),
    "fig_ablation": (
        Input("curves.csv", "aggregate", CURVES),
        Input("table_sim.csv", "aggregate", TABLE_SIM),
        Input("comparison.csv", "aggregate", COMPARISON),
    ),
    "fig_inference": (Input("latency", "latency"),),
    "fig_training_efficiency": (
        Input("curves.csv", "aggregate", CURVES),
        Input("table_sim.csv", "aggregate", TABLE_SIM),
    ),
    "table_real": (),
    "demos": (Input("demos", "demos"),),
}


def check_inputs(name: str, layout: Layout) -> None:
    """Before anything runs or is rendered: the notebook exists, and so does every result it reads, each table
    with its header's columns; one line naming the file, what is missing, and the stage that makes it."""
    if name not in NOTEBOOK_INPUTS:
        fail("notebook", f"unknown notebook {name!r}; expected one of {', '.join(NOTEBOOK_INPUTS)}")
    notebook = layout.root / "notebooks" / f"{name}.ipynb"
    if not notebook.is_file():
        fail(str(notebook), "missing; restore it with `git checkout -- notebooks/`")
    for wanted in NOTEBOOK_INPUTS[name]:
        path, redo = layout.results / wanted.relative, f"run `dvc repro {wanted.stage}`"
        if not path.exists() or (path.is_dir() and not any(path.glob("*.json"))):
            fail(str(path), f"missing, and notebook {name} reads it; {redo} first")
        if wanted.columns:
            try:
                with open(path, newline="") as file:
                    header = next(csv.reader(file), [])
            except (OSError, UnicodeDecodeError, csv.Error) as error:
                fail(str(path), f"not a readable table ({error}); {redo}")
            if missing := [column for column in wanted.columns if column not in header]:
                fail(str(path), f"lacks the column{'s' * (len(missing) > 1)} {', '.join(missing)}, which notebook "
                                f"{name} reads: written by an older aggregate? {redo}")  # fmt: skip


def render(name: str, layout: Layout) -> Path:
    """Execute notebooks/<name>.ipynb (kernel started in notebooks/, as JupyterLab does) on the profile's
    results into results/<scale>/figures/<name>/: its PNGs and <name>.html."""
    import nbformat
    import papermill

    check_inputs(name, layout)
    notebooks, target = layout.root / "notebooks", layout.figures / name
    with replacing(target) as staging:
        staging.mkdir()
        executed = staging / f"{name}.ipynb"
        # python3: ipykernel's own kernelspec, which starts this interpreter (the venv's, under make).
        # Paths relative to notebooks/, as the notebooks' own defaults, so the page is the same on any machine.
        folders = {"results_dir": layout.results, "figures_dir": staging, "runs_dir": layout.runs}
        declared = papermill.inspect_notebook(notebooks / f"{name}.ipynb")
        parameters = {key: os.path.relpath(path, notebooks) for key, path in folders.items() if key in declared}
        # The page shows only what the stage declares as inputs: not the DVC-cached videos a fresh clone lacks.
        parameters |= {"show_videos": False} if "show_videos" in declared else {}
        figures_dir = parameters["figures_dir"]
        papermill.execute_notebook(
            notebooks / f"{name}.ipynb", executed, kernel_name="python3", cwd=notebooks, progress_bar=False,
            parameters=parameters,
        )  # fmt: skip
        notebook = nbformat.read(executed, as_version=4)
        # The rendered page names the folder the figures end up in, not the temporary one, and its cells
        # have ids by position (papermill gives the cell it injects a random one): the same inputs make the
        # same page, byte for byte.
        for index, cell in enumerate(notebook.cells):
            cell.source = cell.source.replace(figures_dir, os.path.relpath(target, notebooks))
            cell.id = f"cell-{index}"
        stylesheet = os.path.relpath(layout.root / STYLESHEET, target)
        html, _ = page_exporter().from_notebook_node(notebook, resources={"stylesheet": stylesheet})
        (staging / f"{name}.html").write_text(html)
        executed.unlink()
    return target


def page_exporter():
    from nbconvert import HTMLExporter

    return HTMLExporter(template_name="page", extra_template_basedirs=[str(TEMPLATES)])


def stylesheet() -> str:
    """The styles that nbconvert's lab page inlines and ours links: those of its page that ours leaves out."""
    import re

    import nbformat
    from nbconvert import HTMLExporter

    def styles(html: str) -> list[str]:
        return re.findall(r"<style[^>]*>\n?(.*?)</style>", html, re.S)

    empty = nbformat.v4.new_notebook()
    kept = styles(page_exporter().from_notebook_node(empty, resources={"stylesheet": ""})[0])
    return "\n".join(style for style in styles(HTMLExporter().from_notebook_node(empty)[0]) if style not in kept)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("notebook", nargs="?", help=f"one of {', '.join(NOTEBOOK_INPUTS)}")
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--stylesheet", action="store_true", help=f"write {STYLESHEET} from nbconvert's lab page")
    args = parser.parse_args(argv)
    if args.stylesheet:
        STYLESHEET.write_text(stylesheet())
        print(json.dumps({"written": str(STYLESHEET)}))
        return
    if args.notebook is None:
        parser.error("a notebook is needed (or --stylesheet)")
    runtime.setup()
    with runtime.one_line_errors():
        layout = Layout.of(load_settings(args.params))
        check_inputs(args.notebook, layout)
    print(json.dumps({"notebook": args.notebook, "written": str(render(args.notebook, layout))}))


if __name__ == "__main__":
    main()
