"""The repository's own dvc.yaml on a tiny profile: `dvc repro` runs every stage kind through its command line
(demos, latency, train, evaluate, the extra grid, aggregate, every notebook), and what it leaves is up to date."""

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

pytestmark = pytest.mark.slow(seconds=300)  # the longest module: 408 s on 2 cores beside two training runs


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
    params["latency"] |= {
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
        [sys.executable, "-m", "densepolicy.cost.latency", "--which-device"], capture_output=True, text=True, env=env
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
        f"demos@quick-{TASK}", "latency@quick", f"train@quick-dense-state-{TASK}-0",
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


def test_dvc_experiments_rerun_the_stages_a_changed_key_touches_and_show_them(project):
    """DVC's own experiment path (docs/experiments.md): `dvc exp run -S` on the profile in params.yaml reruns
    the stages the key feeds, and `dvc exp show` gives the key and each run's metrics beside the baseline's."""
    root, env = project
    identity = ["-c", "user.name=test", "-c", "user.email=test@example.org"]
    for command in (["git", "add", "-A"], ["git", *identity, "commit", "-qm", "baseline"]):
        subprocess.run(command, cwd=root, check=True, env=env)
    baseline_run = root / "results/quick/runs/dense-state" / TASK / "seed0/eval.json"
    before = json.loads(baseline_run.read_text())
    done = dvc(project, "exp", "run", "-S", "train.epochs=3")
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    ran = {line.split("'")[1] for line in done.stdout.splitlines() if line.startswith("Running stage '")}
    assert f"train@quick-dense-state-{TASK}-0" in ran and f"demos@quick-{TASK}" not in ran
    after = json.loads(baseline_run.read_text())
    assert [point["epoch"] for point in after["test_points"]] == [1, 2, 3]

    shown = json.loads(dvc(project, "exp", "show", "--json").stdout)
    baseline = next(rev for rev in shown if rev["name"] == "master")
    [experiment] = [rev for group in baseline["experiments"] for rev in group["revs"]]
    metric = f"results/quick/runs/dense-state/{TASK}/seed0/eval.json"
    for rev, run, epochs in ((baseline, before, 2), (experiment, after, 3)):
        assert rev["data"]["params"]["params.yaml"]["data"]["train"]["epochs"] == epochs
        assert rev["data"]["metrics"][metric]["data"]["top5_success"] == run["top5_success"]
    table = dvc(project, "exp", "show", "--only-changed", "--md", "--no-pager").stdout
    assert "train.epochs" in table.splitlines()[0] and experiment["name"] in table, table


def test_an_experiment_runs_beside_the_profile_and_changes_nothing_committed(project):
    """`make experiment`: its own params file and results, run by the sweep outside DVC, compared with the
    profile it came from; params.yaml, dvc.lock and the profile's results stay as they were."""
    root, env = project
    kept = {path: path.read_bytes() for path in (root / "params.yaml", root / "dvc.lock")}
    kept |= {path: path.read_bytes() for path in (root / "results" / "quick").rglob("*.json")}
    done = subprocess.run([sys.executable, "-m", "densepolicy.experiment", "try", "--set", "train.epochs=1"],
                          cwd=root, env=env, capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert {path: path.read_bytes() for path in kept} == kept
    evaluation = json.loads((root / "results/try/runs/dense-state" / TASK / "seed0/eval.json").read_text())
    assert [point["epoch"] for point in evaluation["test_points"]] == [1]
    assert (root / "results/try/runs/diffusion-state" / TASK / "seed0/eval.json").is_file()
    assert f"done   train@try-dense-state-{TASK}-0" in done.stdout and "against" in done.stdout
