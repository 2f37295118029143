"""The sweep against a real one-node Slurm (scripts/slurm-local.sh): job arrays through sbatch, every
finished stage committed, a failure reported with its log and reason while the other runs finish.

The cluster is started here if it is not up (CI starts it in .ci/run); a cluster that cannot start
fails these tests with the script's reason, it does not skip them.
"""

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from densepolicy import sweep

from test_sweep import ALL_RUNS, calls, pending_status, pipeline  # noqa: F401 (the fixture)

pytestmark = pytest.mark.slurm

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "slurm-local.sh"
SLURM_CONF = Path(os.environ.get("SLURM_LOCAL_DIR", "/tmp/densepolicy-slurm")) / "slurm.conf"
ARGS = ["--backend", "slurm", "--partition", "debug", "--cpus-per-task", "1", "--timeout-min", "5"]


@pytest.fixture(scope="module")
def cluster():
    up = subprocess.run(["bash", str(SCRIPT), "up"], capture_output=True, text=True, timeout=600)
    if up.returncode:
        pytest.fail(f"the local Slurm did not start ({SCRIPT} up):\n{up.stderr[-3000:]}")
    return {"SLURM_CONF": str(SLURM_CONF)}


@pytest.fixture
def slurm_pipeline(cluster, pipeline, monkeypatch):  # noqa: F811 (the fixture imported above)
    for key, value in cluster.items():
        monkeypatch.setenv(key, value)
    return pipeline


def accounted_jobs(since: str) -> list[tuple[str, str, str, str]]:
    """(job id, state, start, end) of the jobs since `since`, as Slurm's accounting records them."""
    out = subprocess.run(
        ["sacct", "-n", "-X", "-P", "-S", since, "-o", "JobID,State,Start,End"],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    return [tuple(line.split("|")) for line in out.splitlines() if line]


def test_the_runs_go_out_as_job_arrays_and_are_committed(slurm_pipeline, capsys):
    since = time.strftime("%Y-%m-%dT%H:%M:%S")
    assert sweep.main(ARGS) == 0
    assert pending_status(slurm_pipeline) == set() and sorted(calls(slurm_pipeline)) == sorted(ALL_RUNS)
    out = capsys.readouterr().out
    assert "submitit (slurm) job arrays: partition debug" in out and "sweep summary" in out
    jobs = accounted_jobs(since)
    # Two waves, each one array of two tasks (<array id>_<index>), all completed.
    arrays = {job.split("_")[0] for job, *_ in jobs}
    assert len(jobs) == 4 and all("_" in job for job, *_ in jobs) and len(arrays) == 2
    assert {state for _, state, *_ in jobs} == {"COMPLETED"}
    # A following sweep finds nothing to do.
    assert sweep.main(ARGS) == 0 and "4 run stages were up to date" in capsys.readouterr().out


def test_a_failed_job_is_reported_with_its_log_and_reason_and_the_others_are_committed(slurm_pipeline, capsys):
    (slurm_pipeline / "fail-b").touch()
    assert sweep.main(ARGS) == 1
    captured = capsys.readouterr()
    assert "FAILED train@b: " in captured.out and "train@b.log)" in captured.out
    assert "run b was told to fail" in captured.err and "evaluate@b: not run: needs train@b" in captured.err
    assert pending_status(slurm_pipeline) == {"train@b", "evaluate@b", "aggregate"}
    (slurm_pipeline / "fail-b").unlink()
    assert sweep.main(ARGS) == 0 and pending_status(slurm_pipeline) == set()


def test_sbatch_runs_on_the_debug_partition(cluster):
    env = {**os.environ, **cluster}
    done = subprocess.run(
        ["srun", "-p", "debug", "-n", "1", sys.executable, "-c", "import os; print(os.environ['SLURM_JOB_PARTITION'])"],
        capture_output=True, text=True, env=env, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0 and done.stdout.strip() == "debug", done.stderr


def test_a_run_s_evaluation_starts_after_its_own_training_not_after_the_whole_wave(slurm_pipeline):
    (slurm_pipeline / "slow-b").touch()  # train@b takes 15 s more than train@a
    since = time.strftime("%Y-%m-%dT%H:%M:%S")
    assert sweep.main(ARGS) == 0 and pending_status(slurm_pipeline) == set()
    jobs = {job: (start, end) for job, state, start, end in accounted_jobs(since)}
    train, evaluate = sorted({job.split("_")[0] for job in jobs}, key=int)  # the waves' arrays, in order
    # Index i of each array is run i (a, b): evaluate@a began while train@b was still running.
    assert jobs[f"{evaluate}_0"][0] >= jobs[f"{train}_0"][1] and jobs[f"{evaluate}_0"][0] < jobs[f"{train}_1"][1]
    assert jobs[f"{evaluate}_1"][0] >= jobs[f"{train}_1"][1]
