"""The sweep on a tiny generated DVC pipeline: two train@ runs, an evaluate@ per run, an aggregate."""

import contextlib
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
from dvc.exceptions import DvcException
from dvc.repo import Repo

from densepolicy import sweep

from conftest import tiny_params

pytestmark = pytest.mark.slow  # real DVC projects, one per test: minutes of CPU together

# Each run appends its name to calls.txt (not an output), so a test can tell which stages ran.
STEP = """\
import os, pathlib, sys, time
group, run = sys.argv[1:]
with open("calls.txt", "a") as calls:
    calls.write(f"{group}@{run}\\n")
with open("interpreters.txt", "a") as interpreters:
    interpreters.write(sys.executable + "\\n")
if pathlib.Path(f"fail-{run}").exists():
    sys.exit(f"run {run} was told to fail")
if group == "train" and pathlib.Path(f"slow-{run}").exists():
    time.sleep(15)
source = pathlib.Path(f"inputs/{run}.txt" if group == "train" else f"out/train-{run}.txt").read_text()
pathlib.Path(f"out/{group}-{run}.txt").write_text(source + f"{group} threads={os.environ.get('OMP_NUM_THREADS')}\\n")
"""
PIPELINE = """\
stages:
  train:
    matrix:
      run: [a, b]
    cmd: python step.py train ${item.run}
    deps:
      - step.py
      - inputs/${item.run}.txt
    outs:
      - out/train-${item.run}.txt
  evaluate:
    matrix:
      run: [a, b]
    cmd: python step.py evaluate ${item.run}
    deps:
      - step.py
      - out/train-${item.run}.txt
    outs:
      - out/evaluate-${item.run}.txt
  aggregate:
    cmd: cat out/evaluate-a.txt out/evaluate-b.txt > total.txt
    deps: [out/evaluate-a.txt, out/evaluate-b.txt]
    outs: [total.txt]
"""
ALL_RUNS = {"train@a", "train@b", "evaluate@a", "evaluate@b"}
# submitit's local executor stands in for SLURM; its job settings come from params.yaml, then the flags.
PARAMS = json.dumps(tiny_params() | {"sweep": {"timeout_min": 5, "cpus_per_task": 3}})  # JSON is YAML
BACKENDS = {
    "local-pool": ["--backend", "local", "-j", "2"],
    "submitit-local": ["--backend", "slurm", "--cluster", "local", "--cpus-per-task", "1"],
}
# The tests' machine has 8 cores (whatever this one has); torch threads per run: the local pool splits the
# cores between its 2 workers, and submitit's flag overrides params.yaml's 3.
CORES = 8
THREADS = {"local-pool": 4, "submitit-local": 1}


def write_pipeline(root: Path) -> None:
    """The tiny pipeline in a new git and DVC repository at root (also scripts/sweep-backends.py's)."""
    for command in (["git", "init", "-q"], [sys.executable, "-m", "dvc", "init", "-q"]):
        subprocess.run(command, cwd=root, check=True)
    (root / "step.py").write_text(STEP)
    (root / "dvc.yaml").write_text(PIPELINE)
    (root / "params.yaml").write_text(PARAMS)
    (root / "inputs").mkdir()
    (root / "out").mkdir()
    for run in "ab":
        (root / "inputs" / f"{run}.txt").write_text(f"input {run}\n")


_TEMPLATE: list[Path] = []


def pipeline_template(tmp_path_factory) -> Path:
    """write_pipeline's repository, made once per test process: `git init` and `dvc init` (a second
    of starting DVC) each test took, where copying the result takes milliseconds."""
    if not _TEMPLATE:
        root = tmp_path_factory.mktemp("pipeline-template")
        write_pipeline(root)
        _TEMPLATE.append(root)
    return _TEMPLATE[0]


def not_dvc_tmp(folder: str, names: list[str]) -> list[str]:
    """Copied without .dvc/tmp: its btime (the repository's birth, a key of DVC's site cache) is made anew by
    the first DVC command in the copy, as in a repository just made."""
    return ["tmp"] if Path(folder).name == ".dvc" else []


@pytest.fixture
def pipeline(tmp_path, tmp_path_factory, monkeypatch):
    # Nothing from the user running the tests: their home, git configuration, DVC analytics.
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("GIT_CONFIG_NOSYSTEM", "1")
    monkeypatch.setenv("DVC_NO_ANALYTICS", "1")
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(CORES)))
    shutil.copytree(pipeline_template(tmp_path_factory), tmp_path, ignore=not_dvc_tmp, dirs_exist_ok=True)
    monkeypatch.chdir(tmp_path)
    # The children's `python` must be this interpreter, whatever PATH the tests run with: here, one without
    # this interpreter's folder (git and the rest stay where the user has them).
    venv_bin = Path(sys.executable).parent
    kept = [folder for folder in os.environ["PATH"].split(os.pathsep) if folder and Path(folder) != venv_bin]
    monkeypatch.setenv("PATH", os.pathsep.join(kept))
    return tmp_path


def pending_status(root) -> set[str]:
    with Repo(root) as repo:
        return set(repo.status())


def calls(root) -> list[str]:
    return (root / "calls.txt").read_text().split()


def test_discovery_orders_the_runs_and_includes_what_waits_on_a_changed_run(pipeline):
    with Repo(pipeline) as repo:
        plan = sweep.find_pending(repo)
    assert plan.upstream == [] and plan.after == ["aggregate"]
    assert [[stage.name for stage in wave] for wave in plan.waves] == [
        ["train@a", "train@b"],
        ["evaluate@a", "evaluate@b"],
    ]
    evaluate_a = plan.waves[1][0]
    assert evaluate_a.cmd == "python step.py evaluate a" and evaluate_a.wdir == pipeline
    assert evaluate_a.needs == {"train@a"}

    subprocess.run(
        [sys.executable, "-m", "dvc", "repro", "-q"], env={**os.environ, "PATH": sweep.CHILD_PATH}, check=True
    )
    (pipeline / "inputs" / "a.txt").write_text("new input a\n")
    # `dvc status` names only train@a; evaluate@a reads its output, so it is pending as well.
    assert pending_status(pipeline) == {"train@a"}
    with Repo(pipeline) as repo:
        plan = sweep.find_pending(repo)
    assert [[stage.name for stage in wave] for wave in plan.waves] == [["train@a"], ["evaluate@a"]]


def test_a_pending_stage_the_runs_read_is_reproduced_before_them(pipeline):
    (pipeline / "inputs").rename(pipeline / "seeds")
    with (pipeline / "dvc.yaml").open("a") as dvc_yaml:
        dvc_yaml.write("  prepare:\n    cmd: cp -r seeds inputs\n    deps: [seeds]\n    outs: [inputs]\n")
    with Repo(pipeline) as repo:
        assert sweep.find_pending(repo).upstream == ["prepare"]
    assert sweep.main(BACKENDS["local-pool"]) == 0
    assert pending_status(pipeline) == set()
    assert sorted(calls(pipeline)) == sorted(ALL_RUNS)


def test_force_reruns_every_stage_once_each_in_order_and_commits_them(pipeline):
    (pipeline / "inputs").rename(pipeline / "seeds")
    with (pipeline / "dvc.yaml").open("a") as dvc_yaml:
        dvc_yaml.write("  prepare:\n    cmd: cp -r seeds inputs && echo prepare >> calls.txt\n    deps: [seeds]\n")
        dvc_yaml.write("    outs: [inputs]\n  report:\n    cmd: cp total.txt report.txt && echo report >> calls.txt\n")
        dvc_yaml.write("    deps: [total.txt]\n    outs: [report.txt]\n")
    assert sweep.main(BACKENDS["local-pool"]) == 0 and pending_status(pipeline) == set()
    (pipeline / "calls.txt").unlink()
    with Repo(pipeline) as repo:
        assert sweep.find_pending(repo).waves == []
        plan = sweep.find_pending(repo, force=True)
    assert plan.upstream == ["prepare"] and plan.after == ["aggregate", "report"]  # report reads aggregate's output
    assert sweep.main([*BACKENDS["local-pool"], "--force"]) == 0 and pending_status(pipeline) == set()
    # Each stage once: prepare before the runs, report after them (aggregate records no call).
    ran = calls(pipeline)
    assert sorted(ran) == sorted(ALL_RUNS | {"prepare", "report"}) and ran[0] == "prepare" and ran[-1] == "report"


def test_runs_are_committed_and_the_downstream_stage_reproduced(pipeline, capsys):
    assert sweep.main(BACKENDS["local-pool"]) == 0
    out = capsys.readouterr().out
    # The summary at the end: the waves, and where to look.
    # One wave on the local pool: each evaluation starts when its own training ends.
    assert "sweep summary (" in out and "\n  4 stages in " in out
    assert "open first: results/quick/figures/table_sim/table_sim.html" in out and "make lab" in out
    assert sweep.main(BACKENDS["local-pool"]) == 0
    assert "4 run stages were up to date (committed in dvc.lock) and did not run" in capsys.readouterr().out
    assert pending_status(pipeline) == set()
    assert sorted(calls(pipeline)) == sorted(ALL_RUNS)
    # Each stage's `python` was this interpreter, though its folder is not on the tests' PATH.
    assert set((pipeline / "interpreters.txt").read_text().split()) == {sys.executable}
    threads = THREADS["local-pool"]
    assert (pipeline / "total.txt").read_text().splitlines() == [
        "input a",
        f"train threads={threads}",
        f"evaluate threads={threads}",
        "input b",
        f"train threads={threads}",
        f"evaluate threads={threads}",
    ]


def test_on_the_local_pool_a_runs_evaluation_starts_when_its_own_training_ends(pipeline):
    (pipeline / "slow-b").touch()  # train@b sleeps 15 s
    assert sweep.main(BACKENDS["local-pool"]) == 0
    out = pipeline / "out"
    assert (out / "evaluate-a.txt").stat().st_mtime < (out / "train-b.txt").stat().st_mtime - 5


def sweep_process(root: Path, *flags: str) -> subprocess.Popen:
    """The sweep as `make repro` starts it, a process of its own, its output in sweep.log."""
    with (root / "sweep.log").open("w") as log:
        command = [sys.executable, "-m", "densepolicy.sweep", "--backend", "local", *flags]
        return subprocess.Popen(command, cwd=root, stdout=log, stderr=subprocess.STDOUT)


def wait_for(condition, seconds: float = 90) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.1)


def started(root: Path) -> list[str]:
    path = root / "calls.txt"
    return path.read_text().split() if path.exists() else []


def locked(root: Path) -> set[str]:
    path = root / "dvc.lock"
    return set(yaml.safe_load(path.read_text()).get("stages", {})) if path.exists() else set()


def running_steps(root: Path) -> list[str]:
    """The command lines of this test's stages that run now."""
    lines = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        with contextlib.suppress(OSError):
            line = cmdline.read_bytes().replace(b"\0", b" ").decode(errors="replace")
            if "step.py" in line and (cmdline.parent / "cwd").resolve() == root.resolve():
                lines.append(line)
    return lines


def test_a_sweep_killed_with_kill_9_resumes_with_no_finished_stage_redone(pipeline):
    """Each stage is recorded in dvc.lock as it finishes, so a killed sweep loses only the stage in flight,
    and that stage's command dies with the sweep instead of running on uncommitted, holding its run."""
    (pipeline / "slow-b").touch()
    first = sweep_process(pipeline, "-j", "1")
    wait_for(lambda: "train@b" in started(pipeline))
    first.send_signal(signal.SIGKILL)
    first.wait()
    wait_for(lambda: not running_steps(pipeline), seconds=10)
    assert locked(pipeline) == {"train@a", "evaluate@a"} and started(pipeline) == ["train@a", "evaluate@a", "train@b"]
    (pipeline / "slow-b").unlink()
    assert sweep.main(["--backend", "local", "-j", "1"]) == 0
    assert started(pipeline) == ["train@a", "evaluate@a", "train@b", "train@b", "evaluate@b"]
    assert pending_status(pipeline) == set() and (pipeline / "total.txt").is_file()


def test_two_sweeps_of_one_checkout_share_the_pending_stages(pipeline, capsys):
    (pipeline / "slow-a").touch()  # train@a sleeps 15 s in the first sweep
    first = sweep_process(pipeline, "-j", "1")
    wait_for(lambda: "train@a" in started(pipeline))
    assert sweep.main(["--backend", "local", "-j", "1"]) == 0
    out = capsys.readouterr().out
    assert "  left   train@a: another sweep runs it (pid " in out
    assert "  left   evaluate@a: reads train@a, left to another sweep" in out
    assert "sweep: 2 run stages are still pending (another sweep runs 1 of them)" in out
    assert first.wait(timeout=120) == 0, (pipeline / "sweep.log").read_text()
    log = (pipeline / "sweep.log").read_text()
    assert "  left   train@b: recorded by another sweep since this one planned" in log
    # Every stage ran once, and the sweep that finished last reproduced what follows the runs.
    assert sorted(started(pipeline)) == sorted(ALL_RUNS)
    assert pending_status(pipeline) == set() and (pipeline / "total.txt").is_file()


# With submitit, the rerun is also the run of two stages through its executor, checked by `dvc status`.
@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_a_failed_run_is_reported_the_others_finish_and_a_rerun_retries_only_it(pipeline, backend, capsys):
    (pipeline / "fail-b").touch()
    assert sweep.main(BACKENDS[backend]) == 1
    captured = capsys.readouterr()
    report = captured.err
    # While it runs: where the logs go, and a failure's name, last line and log path as it happens.
    assert "each stage's output goes to .scratch/sweep/logs/<stage>.log" in captured.out
    assert "FAILED train@b: " in captured.out and "train@b.log)" in captured.out
    if backend == "local-pool":  # submitit wraps the stage's error in its own
        assert "FAILED train@b: run b was told to fail (log: " in captured.out
    assert "train@b: " in report and "`python step.py train b` exited with 1" in report
    assert "run b was told to fail" in report
    assert "evaluate@b: not run: needs train@b" in report
    assert sorted(calls(pipeline)) == ["evaluate@a", "train@a", "train@b"]
    assert pending_status(pipeline) == {"train@b", "evaluate@b", "aggregate"}

    (pipeline / "fail-b").unlink()
    (pipeline / "calls.txt").unlink()
    assert sweep.main(BACKENDS[backend]) == 0
    assert sorted(calls(pipeline)) == ["evaluate@b", "train@b"]
    assert pending_status(pipeline) == set()
    assert f"evaluate threads={THREADS[backend]}" in (pipeline / "out" / "evaluate-b.txt").read_text()


def fresh_clone(root) -> None:
    """What a clone on another machine has: the git files, none of the DVC-cached outputs."""
    for path in (root / "out").glob("train-*"):
        path.unlink()
    subprocess.run(["rm", "-rf", str(root / "inputs"), str(root / ".dvc" / "cache")], check=True)


def test_with_allow_missing_committed_runs_are_not_redone_and_missing_inputs_only_where_a_run_needs_them(pipeline):
    # As in the project: inputs/ made by a stage (the demos), cached training outputs (the checkpoints),
    # evaluations in git (cache: false), and train@<run> reading its own params (its variant's).
    (pipeline / "inputs").rename(pipeline / "seeds")
    text = PIPELINE.replace(
        "      - inputs/${item.run}.txt\n",
        "      - inputs/${item.run}.txt\n    params:\n      - knobs.yaml:\n          - ${item.run}\n",
    ).replace(
        "      - out/evaluate-${item.run}.txt\n", "      - out/evaluate-${item.run}.txt:\n          cache: false\n"
    )
    (pipeline / "dvc.yaml").write_text(
        text + "  prepare:\n    cmd: cp -r seeds inputs\n    deps: [seeds]\n    outs: [inputs]\n"
    )
    (pipeline / "knobs.yaml").write_text(json.dumps({"a": 1, "b": 1}))
    assert sweep.main(BACKENDS["local-pool"]) == 0 and pending_status(pipeline) == set()
    fresh_clone(pipeline)
    with Repo(pipeline) as repo:
        assert {stage.name for wave in sweep.find_pending(repo).waves for stage in wave} == ALL_RUNS
        plan = sweep.find_pending(repo, allow_missing=True)
        assert plan.waves == [] and plan.upstream == [] and plan.after == []
    # One run's settings change: only it and what reads it run, and the inputs it needs are remade first.
    (pipeline / "knobs.yaml").write_text(json.dumps({"a": 1, "b": 2}))
    with Repo(pipeline) as repo:
        plan = sweep.find_pending(repo, allow_missing=True)
    assert [[stage.name for stage in wave] for wave in plan.waves] == [["train@b"], ["evaluate@b"]]
    assert plan.upstream == ["prepare"] and plan.after == ["aggregate"]
    assert plan.stale == {"train@b", "evaluate@b", "aggregate"}  # prepare is pending for a missing output only
    (pipeline / "calls.txt").unlink()
    assert sweep.main([*BACKENDS["local-pool"], "--allow-missing"]) == 0
    assert sorted(calls(pipeline)) == ["evaluate@b", "train@b"]
    # `dvc repro --allow-missing` afterwards reran aggregate; train@a stays committed and absent.
    assert "train threads" in (pipeline / "total.txt").read_text() and not (pipeline / "out" / "train-a.txt").exists()
    with Repo(pipeline) as repo, repo.lock:
        assert not [stage for stage in repo.index.stages if stage.changed(allow_missing=True)]


def test_a_dry_run_lists_the_waves_and_runs_nothing(pipeline, capsys):
    assert sweep.main([*BACKENDS["local-pool"], "--dry-run"]) == 0
    assert capsys.readouterr().out.splitlines() == [
        f"4 pending stages (0 up to date) on local pool of 2 ({THREADS['local-pool']} cores each, OMP_NUM_THREADS)",
        "wave 1 (2 stages): train@a train@b",
        "wave 2 (2 stages): evaluate@a evaluate@b",
        "then dvc repro: aggregate",
    ]
    assert sweep.main([*BACKENDS["submitit-local"], "--dry-run", "--partition", "debug"]) == 0
    assert capsys.readouterr().out.splitlines()[::2] == [
        "4 pending stages (0 up to date) on submitit (local) job arrays: partition debug, timeout_min 5,"
        " cpus_per_task 1",
        "wave 2 (one array of 2): evaluate@a evaluate@b",
    ]
    assert not (pipeline / "calls.txt").exists() and "train@a" in pending_status(pipeline)


def test_the_sweep_reads_the_repository_s_params_yaml_from_a_subfolder_and_names_it_when_missing(
    pipeline, monkeypatch, capsys
):
    monkeypatch.chdir(pipeline / "inputs")
    assert sweep.main([*BACKENDS["local-pool"], "--dry-run"]) == 0
    assert capsys.readouterr().out.startswith("4 pending stages")
    (pipeline / "params.yaml").unlink()
    with pytest.raises(SystemExit, match=rf"^error: {pipeline / 'params.yaml'}: no params file; dvc.yaml's stages"):
        sweep.main(["--dry-run"])
    monkeypatch.chdir(pipeline.parent)
    with pytest.raises(SystemExit, match="^error: you are not inside of a DVC repository"):
        sweep.main(["--dry-run"])


@pytest.mark.parametrize(
    "flags, message",
    [
        (["-j", "0"], "argument -j/--jobs: expected an integer >= 1, got '0'"),
        (["-j", "-2"], "argument -j/--jobs: expected an integer >= 1, got '-2'"),
        (["--timeout-min", "0"], "--timeout-min: expected an integer >= 1 or null, got 0"),
        (["--mem-gb", "-1"], "--mem-gb: expected a number > 0 or null, got -1.0"),
    ],
)
def test_a_bad_flag_stops_the_sweep_in_one_line_naming_the_flag(pipeline, capsys, flags, message):
    with pytest.raises(SystemExit) as stopped:
        sweep.main([*flags, "--dry-run"])
    # Ours exit with the line; argparse's print usage, then the line, and exit 2.
    code, err = stopped.value.code, capsys.readouterr().err
    assert (code if isinstance(code, str) else err.splitlines()[-1]).endswith(message)
    assert not (pipeline / "calls.txt").exists()


def test_a_dry_run_piped_into_a_reader_that_stops_early_ends_without_a_traceback(pipeline):
    # `sweep --dry-run | head -1` on a long plan: here the reader has gone before the sweep prints its first line.
    sweeping = subprocess.Popen(
        [sys.executable, "-m", "densepolicy.sweep", "--dry-run"], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    sweeping.stdout.close()
    _, err = sweeping.communicate(timeout=120)
    assert sweeping.returncode == 1 and err == b""


def test_the_slurm_backend_without_slurm_s_commands_stops_in_one_line(pipeline, monkeypatch, tmp_path_factory):
    monkeypatch.setenv("PATH", str(tmp_path_factory.mktemp("no-slurm")))
    with pytest.raises(SystemExit, match=r"^error: --backend slurm: no sbatch or srun on PATH; run the sweep where"):
        sweep.main(["--backend", "slurm", "--dry-run"])
    assert not (pipeline / "calls.txt").exists()


def test_a_tracked_param_deleted_from_params_yaml_stops_the_sweep_in_one_line_before_any_stage(pipeline):
    # train.precision has a default in the settings, but DVC would take its absence for a change.
    tracked = PIPELINE.replace(
        "      - inputs/${item.run}.txt\n", "      - inputs/${item.run}.txt\n    params: [train.precision]\n"
    )
    (pipeline / "dvc.yaml").write_text(tracked)
    assert sweep.main(BACKENDS["local-pool"]) == 0
    params = json.loads(PARAMS)
    del params["train"]["precision"]
    (pipeline / "params.yaml").write_text(json.dumps(params))
    (pipeline / "calls.txt").unlink()
    with pytest.raises(SystemExit) as stopped:
        sweep.main([*BACKENDS["local-pool"], "--dry-run"])
    assert str(stopped.value) == (
        "error: params.yaml: train.precision is missing; dvc.yaml tracks it (train@a and 1 more), so DVC would"
        f" rerun those stages: put it back (dvc.lock has train.precision: {json.loads(PARAMS)['train']['precision']!r})"
    )
    assert not (pipeline / "calls.txt").exists()


def test_a_stage_whose_commit_fails_is_reported_and_stops_what_reads_it(pipeline, monkeypatch, capsys):
    commit = Repo.commit

    def failing_commit(self, target, *args, **kwargs):
        if target == "train@a":
            raise DvcException("the lock file is read-only")
        return commit(self, target, *args, **kwargs)

    monkeypatch.setattr(Repo, "commit", failing_commit)
    assert sweep.main(BACKENDS["local-pool"]) == 1
    captured = capsys.readouterr()
    assert "FAILED train@a: the lock file is read-only" in captured.out
    assert "evaluate@a: not run: needs train@a" in captured.err
    assert sorted(calls(pipeline)) == ["evaluate@b", "train@a", "train@b"]


def test_each_worker_slot_gets_its_own_gpu(tmp_path, monkeypatch):
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "3,5")
    (tmp_path / "env.py").write_text(
        "import os, pathlib, sys, time\n"
        "time.sleep(0.5)\n"
        "pathlib.Path(sys.argv[1]).write_text(os.environ['CUDA_VISIBLE_DEVICES'])\n"
    )
    pool = sweep.LocalPool(tmp_path, jobs=2)
    stages = [sweep.PendingStage(f"s{i}", f"{sys.executable} env.py gpu-{i}", tmp_path, frozenset()) for i in range(4)]
    assert [error for _, error in pool.run_all(stages)] == [None] * 4
    seen = [(tmp_path / f"gpu-{i}").read_text() for i in range(4)]
    # Two slots, two GPUs: every stage ran on one of them, and both were used.
    assert set(seen) == {"3", "5"} and "GPUs 3,5 shared round-robin" in pool.describe()


def test_a_stage_in_a_job_outlives_the_requeue_signal_and_one_on_the_local_pool_does_not(tmp_path):
    """Slurm sends the requeue signal (SIGUSR2) to every process of a job step: a stage inside a submitit job
    ignores it, so the job is requeued by submitit's handler instead of recording the stage as failed."""
    command = f"{sys.executable} -c \"import os, signal; os.kill(os.getpid(), signal.SIGUSR2); print('still here')\""
    log = tmp_path / "stage.log"
    sweep.run_stage(command, tmp_path, log, {}, job=sweep.StageJob())
    assert log.read_text() == "still here\n"
    # The shell reports the signal as 128 + its number, or the command as the signal's negative.
    with pytest.raises(sweep.StageFailed, match=f"exited with (-{signal.SIGUSR2:d}|{128 + signal.SIGUSR2:d});"):
        sweep.run_stage(command, tmp_path, log, {})


def test_requeueing_a_job_stops_its_stage_and_every_process_the_stage_started(tmp_path):
    """submitit's handler calls checkpoint() before the requeue, here from a thread while the stage runs: the
    stage's shell and the command under it are gone when it returns, and the job pickles without them."""
    (tmp_path / "child.py").write_text("import os, time\nopen('pid', 'w').write(str(os.getpid()))\ntime.sleep(600)\n")
    command = f"{sys.executable} child.py; echo the shell ran on"  # the shell waits for python, not exec's it
    job = sweep.StageJob()

    def run_the_stage() -> None:
        # In a job the handler's exit ends the job here; in this thread the stage ends killed (or reaped by
        # checkpoint, which Popen reads as a clean exit).
        with contextlib.suppress(sweep.StageFailed):
            sweep.run_stage(command, tmp_path, tmp_path / "log", {}, job)

    stage = threading.Thread(target=run_the_stage)
    stage.start()
    while not (tmp_path / "pid").exists() or not (tmp_path / "pid").read_text():
        time.sleep(0.05)
    child = int((tmp_path / "pid").read_text())
    shell = job.process.pid
    resubmission = job.checkpoint(command, tmp_path, tmp_path / "log", {})
    assert job.process is None and resubmission.function is job and child != shell
    for pid in (child, shell):
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    stage.join(timeout=10)
    assert "the shell ran on" not in (tmp_path / "log").read_text()
    pickle.dumps(resubmission)
