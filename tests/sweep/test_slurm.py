"""The sweep against a real one-node Slurm (scripts/slurm-local.sh): job arrays through sbatch, every
finished stage committed, a failure reported with its log and reason while the other runs finish.

The cluster is started here if it is not up (CI starts it in .ci/run); a cluster that cannot start
fails these tests with the script's reason, it does not skip them. Only a user other than root, who can
neither install nor start it, finds them skipped with the command that does (unless the cluster is up).
Under pytest-xdist they share one worker (their xdist_group), and so one cluster fixture.
"""

import json
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from densepolicy import sweep
from densepolicy.layout import Layout, Run
from densepolicy.params.settings import parse_settings
from densepolicy.store import write_store
from densepolicy.train import train

from conftest import TASK, missing_system, synthetic_episode, tiny_params
from test_sweep import ALL_RUNS, calls, pending_status, pipeline  # noqa: F401 (the fixture)

pytestmark = [pytest.mark.slurm, pytest.mark.xdist_group("slurm")]

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "slurm-local.sh"
SLURM_CONF = Path(os.environ.get("SLURM_LOCAL_DIR", "/tmp/densepolicy-slurm")) / "slurm.conf"
ARGS = ["--backend", "slurm", "--partition", "debug", "--cpus-per-task", "1", "--timeout-min", "5"]


def node_idle() -> bool:
    env = {**os.environ, "SLURM_CONF": str(SLURM_CONF)}
    try:
        state = subprocess.run(["sinfo", "-h", "-o", "%T"], env=env, capture_output=True, text=True).stdout
    except FileNotFoundError:  # no Slurm installed
        return False
    return state.split()[:1] == ["idle"]


@pytest.fixture(scope="module")
def cluster():
    if os.geteuid() != 0:
        # Only root installs and starts it (its daemons and jobs run as root); another user can use one that is up.
        if not node_idle():
            missing_system("no local Slurm up, and only root can install and start one", f"{SCRIPT} up")
        yield {"SLURM_CONF": str(SLURM_CONF)}
        return
    # A cluster that was up before (.ci/run starts one for the whole suite) stays up; one started here is stopped
    # when the module's tests end, with its daemons (slurmctld, slurmd, slurmdbd, munged, mariadbd).
    started_here = not node_idle()
    up = subprocess.run(["bash", str(SCRIPT), "up"], capture_output=True, text=True, timeout=600)
    if up.returncode:
        pytest.fail(f"the local Slurm did not start ({SCRIPT} up):\n{up.stderr[-3000:]}")
    yield {"SLURM_CONF": str(SLURM_CONF)}
    if started_here:
        subprocess.run(["bash", str(SCRIPT), "down"], capture_output=True, text=True, timeout=300)


@pytest.fixture
def slurm_pipeline(cluster, pipeline, monkeypatch):  # noqa: F811 (the fixture imported above)
    for key, value in cluster.items():
        monkeypatch.setenv(key, value)
    return pipeline


def accounted_jobs(printed: str, tasks_per_array: int = 2) -> tuple[list[str], list[tuple[str, str, str, str]]]:
    """The arrays the sweep said it submitted (in `printed`, its output), in order, and (job id, state,
    start, end) of their jobs as Slurm's accounting records them. slurmctld sends those records to slurmdbd
    through a queue, so a job that has ended may be missing from sacct for a few seconds on a loaded
    machine (CI saw none of the 4 right after the sweep): wait until every task has ended."""
    arrays = re.findall(r"submitted \d+ jobs: (\d+)_0", printed)
    command = ["sacct", "-n", "-X", "-P", "-j", ",".join(arrays), "-o", "JobID,State,Start,End"]
    for _ in range(60):
        out = subprocess.run(command, capture_output=True, text=True, check=True).stdout
        jobs = [tuple(line.split("|")) for line in out.splitlines() if line]
        if len(jobs) == tasks_per_array * len(arrays) and all(end != "Unknown" for *_, end in jobs):
            break
        time.sleep(1)
    return arrays, jobs


def test_the_runs_go_out_as_job_arrays_and_are_committed(slurm_pipeline, capsys):
    assert sweep.main(ARGS) == 0
    assert pending_status(slurm_pipeline) == set() and sorted(calls(slurm_pipeline)) == sorted(ALL_RUNS)
    out = capsys.readouterr().out
    assert "submitit (slurm) job arrays: partition debug" in out and "sweep summary" in out
    arrays, jobs = accounted_jobs(out)
    # Two waves, each one array of two tasks (<array id>_<index>), all completed.
    assert len(arrays) == 2 and sorted(job for job, *_ in jobs) == sorted(f"{a}_{i}" for a in arrays for i in (0, 1))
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


def test_the_sweep_section_s_resources_are_those_of_the_submitted_jobs(slurm_pipeline, capsys):
    # GPUs cannot be granted on this node; that a request for one reaches Slurm is shown by its refusal below.
    params = json.loads((slurm_pipeline / "params.yaml").read_text())
    resources = {"partition": "debug", "timeout_min": 7, "cpus_per_task": 2, "mem_gb": 0.5, "array_parallelism": 1}
    (slurm_pipeline / "params.yaml").write_text(json.dumps(params | {"sweep": resources}))
    assert sweep.main(["--backend", "slurm"]) == 0 and pending_status(slurm_pipeline) == set()
    arrays, _ = accounted_jobs(capsys.readouterr().out)
    for array in arrays:
        shown = subprocess.run(["scontrol", "show", "job", f"{array}_0"], capture_output=True, text=True, check=True)
        fields = dict(field.split("=", 1) for field in shown.stdout.split() if "=" in field)
        assert {key: fields[key] for key in ("Partition", "TimeLimit", "CPUs/Task", "MinMemoryNode")} == {
            "Partition": "debug", "TimeLimit": "00:07:00", "CPUs/Task": "2", "MinMemoryNode": "512M",
        }  # fmt: skip
        assert fields["ArrayTaskThrottle"] == "1"


def test_a_partition_that_slurm_lacks_stops_the_sweep_in_one_line_before_anything_runs(slurm_pipeline):
    with pytest.raises(SystemExit, match=r"^error: --partition: Slurm has no partition 'gpu'; sinfo lists debug$"):
        sweep.main([*ARGS, "--partition", "gpu"])
    params = json.loads((slurm_pipeline / "params.yaml").read_text())
    (slurm_pipeline / "params.yaml").write_text(json.dumps(params | {"sweep": {"partition": "gpu"}}))
    with pytest.raises(SystemExit, match=r"^error: sweep.partition: Slurm has no partition 'gpu'"):
        sweep.main([arg for arg in ARGS if arg not in ("--partition", "debug")])
    assert not (slurm_pipeline / sweep.LOG_DIR).exists() and pending_status(slurm_pipeline) == ALL_RUNS | {"aggregate"}


def test_a_job_request_that_slurm_refuses_stops_the_sweep_in_one_line_naming_the_request(slurm_pipeline):
    # The one-node cluster has this machine's cores and memory, and no GPUs.
    cores = len(os.sched_getaffinity(0))
    for flag, value, problem in [
        ("--cpus-per-task", str(cores + 1), "Requested node configuration is not available"),
        ("--mem-gb", "100000", "Requested node configuration is not available"),
        ("--gpus-per-node", "1", "Invalid generic resource"),
    ]:
        args = [*ARGS, flag, value]
        with pytest.raises(SystemExit) as stopped:
            sweep.main(args)
        message = str(stopped.value)
        assert message.startswith("error: --backend slurm: Slurm refuses the job request (") and problem in message
        assert f"{flag}={float(value) if flag == '--mem-gb' else value}" in message and "\n" not in message
    assert not (slurm_pipeline / sweep.LOG_DIR).exists() and pending_status(slurm_pipeline) == ALL_RUNS | {"aggregate"}


def test_a_controller_that_does_not_answer_stops_the_sweep_in_one_line(slurm_pipeline, monkeypatch):
    # A cluster whose controller nobody runs: sinfo gives up after about 10 s.
    conf = slurm_pipeline / "elsewhere.conf"
    conf.write_text("ClusterName=elsewhere\nSlurmctldHost=localhost\nSlurmctldPort=6999\n")
    monkeypatch.setenv("SLURM_CONF", str(conf))
    with pytest.raises(
        SystemExit, match=r"^error: --backend slurm: sinfo failed \(.*Unable to contact slurm controller"
    ):
        sweep.main(ARGS)
    assert not (slurm_pipeline / sweep.LOG_DIR).exists()


def test_sbatch_runs_on_the_debug_partition(cluster):
    env = {**os.environ, **cluster}
    done = subprocess.run(
        ["srun", "-p", "debug", "-n", "1", sys.executable, "-c", "import os; print(os.environ['SLURM_JOB_PARTITION'])"],
        capture_output=True, text=True, env=env, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0 and done.stdout.strip() == "debug", done.stderr


def test_a_run_s_evaluation_starts_after_its_own_training_not_after_the_whole_wave(slurm_pipeline, capsys):
    (slurm_pipeline / "slow-b").touch()  # train@b takes 15 s more than train@a
    assert sweep.main(ARGS) == 0 and pending_status(slurm_pipeline) == set()
    (train, evaluate), accounted = accounted_jobs(capsys.readouterr().out)  # the waves' arrays, in order
    jobs = {job: (start, end) for job, state, start, end in accounted}
    # Index i of each array is run i (a, b): evaluate@a began while train@b was still running.
    assert jobs[f"{evaluate}_0"][0] >= jobs[f"{train}_0"][1] and jobs[f"{evaluate}_0"][0] < jobs[f"{train}_1"][1]
    assert jobs[f"{evaluate}_1"][0] >= jobs[f"{train}_1"][1]


TRAIN_PIPELINE = """\
stages:
  train:
    matrix:
      scale: [quick]
      variant: [dense-state]
      task: [reach-v3]
      seed: [0]
    cmd: python -m densepolicy.train --variant ${item.variant} --task ${item.task} --seed ${item.seed}
    deps:
      - data/${item.scale}/demos/${item.task}.zarr
    outs:
      - runs/${item.scale}/${item.variant}/${item.task}/seed${item.seed}/checkpoints
"""


def test_a_preempted_training_job_is_requeued_and_resumes_to_the_uninterrupted_bytes(cluster, tmp_path, monkeypatch):
    # A real training run (tiny settings, a state saved every epoch) on a real demo store.
    params = tiny_params(epochs=300, eval_every=150, save_every_min=0, seeds=[0])
    root = tmp_path / "project"
    root.mkdir()
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("DVC_NO_ANALYTICS", "1")
    for key, value in cluster.items():
        monkeypatch.setenv(key, value)
    for command in (["git", "init", "-q"], [sys.executable, "-m", "dvc", "init", "-q"]):
        subprocess.run(command, cwd=root, check=True)
    (root / "dvc.yaml").write_text(TRAIN_PIPELINE)
    (root / "params.yaml").write_text(json.dumps(params))
    layout = Layout(root, "quick")
    rng = np.random.default_rng(0)
    write_store(layout.demo_store(TASK), [synthetic_episode(rng, 20), synthetic_episode(rng, 15)], {"task": TASK})
    monkeypatch.chdir(root)
    run = Run("dense-state", TASK, 0, layout)
    state = run.scratch_dir / "state.pt"

    result = {}
    sweeping = threading.Thread(target=lambda: result.update(code=sweep.main(ARGS)))
    sweeping.start()
    deadline = time.monotonic() + 240
    while not state.is_file() and time.monotonic() < deadline:
        time.sleep(0.5)
    assert state.is_file(), "the training job never saved its state"
    job = subprocess.run(["squeue", "-h", "-o", "%i"], capture_output=True, text=True, check=True).stdout.split()
    assert len(job) == 1
    # Slurm's preemption notice (submitit's signal): the job checkpoints and requeues itself.
    subprocess.run(["scancel", "--signal=USR2", job[0]], check=True)
    # Slurm holds a requeued job back two minutes (reason BeginTime, the credentials' lifetime); start it
    # in 5 s. Not at once: the node may refuse it ("Killing non-startable batch JobId: Job credential
    # revoked") and the job FAILS; so did 5 of 10 sbatch jobs requeued and started at once, none of 10
    # started 5 s later.
    while sweeping.is_alive() and time.monotonic() < deadline + 120:
        reason = subprocess.run(["squeue", "-h", "-j", job[0], "-o", "%r"], capture_output=True, text=True).stdout
        if reason.strip() == "BeginTime":
            subprocess.run(["scontrol", "update", f"JobId={job[0]}", "StartTime=now+5"], check=True)
            break
        time.sleep(0.5)
    sweeping.join(timeout=600)
    assert result.get("code") == 0
    # Every state the job went through (-D), once slurmdbd has recorded its end (see accounted_jobs).
    for _ in range(60):
        states = subprocess.run(
            ["sacct", "-n", "-X", "-D", "-P", "-j", job[0], "-o", "State"], capture_output=True, text=True, check=True
        ).stdout.split()
        if states and states[-1] not in ("PENDING", "RUNNING", "REQUEUED"):
            break
        time.sleep(1)
    assert "REQUEUED" in states and states[-1] == "COMPLETED", states
    log = (root / ".scratch" / "sweep" / "logs" / f"{run.train_stage}.log").read_text()
    assert "resuming after epoch" in log

    # The same run uninterrupted, in-process, elsewhere: the same checkpoint bytes.
    reference = Run("dense-state", TASK, 0, Layout(tmp_path / "reference", "quick"))
    shutil.copytree(layout.demo_store(TASK), reference.demo_store)
    train(reference, parse_settings(params), progress=False)
    names = sorted(path.name for path in run.checkpoint_dir.iterdir())
    assert names == sorted(path.name for path in reference.checkpoint_dir.iterdir()) == [
        "epoch_00150.safetensors", "epoch_00300.safetensors"
    ]  # fmt: skip
    for name in names:
        assert (run.checkpoint_dir / name).read_bytes() == (reference.checkpoint_dir / name).read_bytes()
