"""Record a profile's finished runs in dvc.lock, as the sweep does after each stage, for runs made outside
this checkout's DVC (a grid in another clone, pinned at its code's commit, or `sweep --params`); then
regenerate the README's blocks.

    .venv/bin/python scripts/commit-finished.py params-cpu.yaml

A run is finished when its eval.json exists (evaluation writes it last). The finished runs whose
checkpoints are on this machine, and whose log and eval.json the lock does not yet hold, have their
demos, train and evaluate stages committed: a run committed on another machine has none here and keeps
its lock entry, and a finished run that is neither here nor in the lock is named, to be rerun (its
checkpoints' hash cannot be recorded without them). They are committed with the profile, materialised, in
place of params.yaml (restored afterwards, whatever happens), so the lock records the values the runs
used; meanwhile it holds the checkout's sweep lock, so it stops while a `make repro` runs, and a `make
repro` stops while it runs. Then the README's blocks are regenerated, and the profile's table, curves
and the notebooks that read only them are rendered from the finished runs (`aggregate --finished`):
`git add dvc.lock README.md results/<scale>/` with the finished runs' folders, and commit.
"""

from __future__ import annotations

import argparse
import hashlib
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml
from dvc.repo import Repo

from densepolicy.aggregate import finished
from densepolicy.envs import suite_of
from densepolicy.layout import Layout, Run, grid
from densepolicy.params.files import materialise
from densepolicy.params.settings import Settings, load_settings
from densepolicy.writer_lock import Held, exclusive, sweep_lock

# The notebooks that read only committed results (not demo stores or videos, absent on another machine).
PARTIAL_NOTEBOOKS = ("table_sim", "fig_ablation", "fig_training_efficiency")


def locked_stages() -> dict:
    return yaml.safe_load(Path("dvc.lock").read_text()).get("stages", {}) if Path("dvc.lock").exists() else {}


def in_lock(run: Run, locked: dict) -> bool:
    """Whether the lock already records `run` as it is here: its train and evaluate entries hold the md5 of
    its training log and eval.json. Committing it again would only rehash its checkpoints (a minute per
    run on a busy machine), or, after a code change, stamp its old outputs with the new code's hashes."""

    def recorded(stage: str, path: Path) -> bool:
        outs = {out["path"]: out.get("md5") for out in locked.get(stage, {}).get("outs", [])}
        return outs.get(path.as_posix()) == hashlib.md5(path.read_bytes()).hexdigest()

    return recorded(run.train_stage, run.train_log) and recorded(run.evaluate_stage, run.evaluation)


def finished_here(settings: Settings) -> tuple[list[Run], list[Run]]:
    """The finished runs whose checkpoints are here and that the lock does not yet record, and those that
    are neither here nor in the lock."""
    runs = finished(grid(settings, Layout.of(settings)))
    locked = locked_stages()
    lost = [run for run in runs if not run.checkpoint_dir.is_dir() and run.train_stage not in locked]
    return [run for run in runs if run.checkpoint_dir.is_dir() and not in_lock(run, locked)], lost


def stages_of(settings: Settings, runs: list[Run]) -> list[str]:
    """The runs' demos, train and evaluate stages."""
    tasks = dict.fromkeys(run.task for run in runs)
    demos = [f"{suite_of(task).demos_stage}@{settings.scale}-{task}" for task in tasks]
    return demos + [stage for run in runs for stage in (run.train_stage, run.evaluate_stage)]


def commit(stages: list[str], params: Path) -> None:
    """`dvc commit` each of `stages` with `params` materialised in place of params.yaml, restored afterwards."""
    with tempfile.TemporaryDirectory() as keep:
        saved = Path(keep) / "params.yaml"
        shutil.copy("params.yaml", saved)
        try:
            Path("params.yaml").write_text(materialise(params)[0])  # what `make repro PROFILE=...` writes
            with Repo() as repo:
                for stage in stages:
                    repo.commit(stage, force=True)
                    print(f"committed {stage}", flush=True)
        finally:
            shutil.copy(saved, "params.yaml")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("params", type=Path)
    args = parser.parse_args()
    settings = load_settings(args.params)
    runs, lost = finished_here(settings)
    for run in lost:
        print(f"{run.name}: eval.json but no checkpoints here and no lock entry: rerun it", file=sys.stderr)
    if not runs:
        sys.exit(f"{args.params}: no finished run with its checkpoints here that the lock does not record")
    # The checkout's lock while params.yaml holds the profile: a sweep running now reads params.yaml too.
    try:
        with exclusive(sweep_lock(Path(".")), "scripts/commit-finished.py"):
            commit(stages_of(settings, runs), args.params)
    except Held as error:
        sys.exit(f"error: {error}")
    if late := {run.name for run in finished_here(settings)[0]}:
        # A run that finished while the others were committed: the README would show it, the lock not.
        sys.exit(f"finished while committing: {' '.join(sorted(late))}; run this again")
    subprocess.run([sys.executable, "-m", "densepolicy.readme"], check=True)
    # The notebooks of the runs so far; the stages themselves run once the grid is complete.
    subprocess.run([sys.executable, "-m", "densepolicy.aggregate", "--params", args.params, "--finished"], check=True)
    for notebook in PARTIAL_NOTEBOOKS:
        subprocess.run([sys.executable, "-m", "densepolicy.render", notebook, "--params", args.params], check=True)


if __name__ == "__main__":
    main()
