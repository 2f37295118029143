"""The repository's own dvc.yaml on a tiny profile: `dvc repro` runs every stage kind through its command line
(demos, profile, train, evaluate, the extra grid, aggregate, every notebook), and what it leaves is up to date."""

import json
import os
import shutil
import subprocess
import sys

import pytest
import yaml

from densepolicy import sweep
from densepolicy.render import NOTEBOOK_INPUTS

from conftest import REPO, TASK, tiny_params

pytestmark = pytest.mark.slow(seconds=220)  # the longest test: measured 223 s on 2 cores (`make test`)


def tiny_profile() -> dict:
    params = tiny_params(seeds=[0], epochs=2, variants=["dense-state"])
    params["train"] |= {
        "extra_variants": ["diffusion-state"],
        "extra_tasks": [TASK],
        "extra_epochs": 1,
        "extra_eval_every": None,
    }
    params["evaluate"] |= {"extra_episodes": 1}
    # The reach expert needs tens of steps to succeed; the evaluation stays 12 steps long.
    params["demos"] |= {"n_demos": 2, "episode_length": 100, "image_size": 16, "depth_size": 16, "n_points": 32}
    params["adroit"]["tasks"] = []
    params["profile"] |= {
        "heads": ["dense", "dp_small_20", "act", "next_token"], "repeats": 2, "warmup": 1, "sweep_repeats": 1, "horizons": [4, 8],
        "train_batch": 4, "train_steps": 1,
    }  # fmt: skip
    return params


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    root = tmp_path_factory.mktemp("project")
    for name in ("dvc.yaml", "notebooks", "src"):
        copy = shutil.copytree if (REPO / name).is_dir() else shutil.copy
        copy(REPO / name, root / name)
    (root / "params.yaml").write_text(yaml.safe_dump(tiny_profile()))
    env = {
        **os.environ, "PATH": sweep.CHILD_PATH, "HOME": str(root.parent), "GIT_CONFIG_NOSYSTEM": "1",
        "DVC_NO_ANALYTICS": "1", "OMP_NUM_THREADS": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
    }  # fmt: skip
    machine = subprocess.run(
        [sys.executable, "-m", "densepolicy.profile", "--which-device"], capture_output=True, text=True, env=env
    )
    (root / ".machine").write_text(machine.stdout)
    for command in (["git", "init", "-q"], [sys.executable, "-m", "dvc", "init", "-q"]):
        subprocess.run(command, cwd=root, check=True, env=env)
    return root, env


def dvc(project, *args) -> subprocess.CompletedProcess:
    root, env = project
    return subprocess.run([sys.executable, "-m", "dvc", *args], cwd=root, env=env, capture_output=True, text=True)


def test_dvc_repro_runs_every_stage_through_its_command_and_leaves_nothing_to_do(project):
    root, _ = project
    done = dvc(project, "repro")
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    ran = {line.split("'")[1] for line in done.stdout.splitlines() if line.startswith("Running stage '")}
    assert ran == {
        f"demos@quick-{TASK}", "profile@quick", f"train@quick-dense-state-{TASK}-0",
        f"evaluate@quick-dense-state-{TASK}-0", f"train_extra@quick-diffusion-state-{TASK}-0",
        f"evaluate_extra@quick-diffusion-state-{TASK}-0", "aggregate@quick",
        *(f"notebooks@quick-{name}" for name in NOTEBOOK_INPUTS),
    }  # fmt: skip
    results = root / "results" / "quick"
    main_run = json.loads((results / "runs" / "dense-state" / TASK / "seed0" / "eval.json").read_text())
    extra_run = json.loads((results / "runs" / "diffusion-state" / TASK / "seed0" / "eval.json").read_text())
    assert [point["epoch"] for point in main_run["test_points"]] == [1, 2] and main_run["episodes"] == 1
    assert [point["epoch"] for point in extra_run["test_points"]] == [1]
    table = (results / "table_sim.csv").read_text()
    assert "dense-state" in table and "diffusion-state" in table
    for notebook in NOTEBOOK_INPUTS:
        assert (results / "figures" / notebook / f"{notebook}.html").stat().st_size > 0
    status = dvc(project, "status")
    assert status.returncode == 0 and "up to date" in status.stdout, status.stdout
    again = dvc(project, "repro")
    assert again.returncode == 0 and "Running stage" not in again.stdout, again.stdout
