"""One writer per output: a second process on a run, a demo store or the checkout's sweep stops in one line
naming the holder's pid and command, and touches nothing; the lock dies with its holder, `kill -9` too."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from densepolicy import demos, evaluate, sweep, train
from densepolicy.layout import Layout, Run
from densepolicy.store import write_store
from densepolicy.train import train as train_run
from densepolicy.writer_lock import Held, demos_lock, exclusive, run_lock, sweep_lock

from conftest import TASK, synthetic_episode, tiny_params, tiny_settings
from test_sweep import pipeline  # noqa: F401 (a fixture)

HOLD = """\
import sys, time
from pathlib import Path
from densepolicy import writer_lock as lock
with getattr(lock, sys.argv[2])(Path(sys.argv[1]), "a test's holder"):
    print("held", flush=True)
    time.sleep(600)
"""
RUN = ["--variant", "dense-state", "--task", TASK, "--seed", "0"]


def holder(lock: Path, cwd: Path, how: str = "exclusive") -> subprocess.Popen:
    """A process that holds `lock` (`how`: exclusive or shared) until it is killed, started and holding when
    this returns."""
    command = [sys.executable, "-c", HOLD, str(lock), how]
    process = subprocess.Popen(command, cwd=cwd, stdout=subprocess.PIPE, text=True)
    assert process.stdout.readline() == "held\n"
    return process


def kill_9(process: subprocess.Popen) -> None:
    process.send_signal(signal.SIGKILL)
    process.wait()


def test_a_second_holder_is_told_the_first_ones_pid_and_command_and_a_killed_one_holds_nothing(tmp_path):
    lock = tmp_path / "x.lock"
    first = holder(lock, tmp_path)
    try:
        with pytest.raises(Held) as error, exclusive(lock, "thing x"):
            pass
        message = str(error.value)
        assert message.startswith(f"thing x: pid {first.pid} ({sys.executable} -c ")
        assert message.endswith(f" holds {lock}; one writer at a time: wait for it to end or stop it")
        assert "\n" not in message and "import sys, time\\nfrom pathlib import Path" in message  # the script's lines
    finally:
        kill_9(first)
    # Its name is still in the file, but the kernel dropped its lock with the process.
    assert lock.read_text().startswith(f"{first.pid}\n")
    with exclusive(lock, "thing x"):
        assert lock.read_text().startswith(f"{os.getpid()}\n")
    assert lock.read_text() == ""  # a holder that lets go leaves no name behind


@pytest.fixture
def project(tmp_path, monkeypatch) -> Path:
    """A project root (the working directory) with a store and a trained, published dense-state run, in
    the folders of the profile its params.yaml names, as the entry points find them."""
    monkeypatch.chdir(tmp_path)
    settings = tiny_settings(epochs=2)
    layout = Layout.of(settings, tmp_path)
    rng = np.random.default_rng(0)
    write_store(layout.demo_store(TASK), [synthetic_episode(rng, 20), synthetic_episode(rng, 15)], {"task": TASK})
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(tiny_params(epochs=2)))
    train_run(Run("dense-state", TASK, 0, layout), settings, progress=False)
    return tmp_path


def outputs(root: Path, timings: bool = True) -> dict[str, str]:
    """md5 of every output (not the resumable state under .scratch/; wall-clock timings only if asked)."""
    files = [path for path in sorted(root.rglob("*")) if path.is_file() and not path.is_relative_to(root / ".scratch")]
    return {
        str(path.relative_to(root)): hashlib.md5(path.read_bytes()).hexdigest()
        for path in files
        if timings or "timings" not in path.parts
    }


@pytest.mark.slow
def test_a_second_train_or_evaluate_of_a_run_stops_and_after_kill_9_a_new_one_runs(project):
    """The holder is a real training (a long one, never let finish); the other writers of its run stop
    in one line before any compute, and the run's outputs keep their bytes."""
    long = yaml.safe_load((project / "params.yaml").read_text())
    long["train"] |= {"epochs": 100000, "eval_every": 100000}
    (project / "long.yaml").write_text(yaml.safe_dump(long))
    before = outputs(project)
    lock = run_lock(Run("dense-state", TASK, 0, Layout(Path("."), "quick")))
    command = [sys.executable, "-m", "densepolicy.train", *RUN]
    first = subprocess.Popen([*command, "--params", "long.yaml"], cwd=project, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not (project / lock).is_file() or not (project / lock).read_text().startswith(f"{first.pid}\n"):
            assert first.poll() is None and time.monotonic() < deadline, "the training never took its run's lock"
            time.sleep(0.1)
        for entry_point in (train.main, evaluate.main):
            with pytest.raises(SystemExit) as stopped:
                entry_point([*RUN, "--params", "params.yaml"])
            message = str(stopped.value)
            assert message.startswith(f"error: run dense-state/{TASK}/seed0: pid {first.pid} ({' '.join(command)} ")
            assert message.endswith("; one writer at a time: wait for it to end or stop it"), message
        assert outputs(project) == before
    finally:
        kill_9(first)
    done = subprocess.run([*command, "--params", "params.yaml"], cwd=project, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    # The published run's settings: the new training rewrote its outputs byte for byte, its timings aside.
    assert outputs(project, timings=False) == {
        path: md5 for path, md5 in before.items() if "timings" not in Path(path).parts
    }


def test_a_lone_evaluate_after_its_training_takes_the_lock(project):
    """As the sweep runs them: train, then evaluate of the same run, each a process."""
    evaluate.main([*RUN, "--params", "params.yaml"])
    assert Run("dense-state", TASK, 0, Layout(project, "quick")).evaluation.is_file()


def test_a_second_demos_run_of_a_store_stops(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(tiny_params()))
    first = holder(demos_lock(Layout(Path("."), "quick"), TASK), tmp_path)
    try:
        for flags in ([], ["--figure"]):
            with pytest.raises(SystemExit, match=rf"^error: the {TASK} demo store: pid {first.pid} \("):
                demos.main(["--task", TASK, "--params", "params.yaml", *flags])
    finally:
        kill_9(first)
    assert not (tmp_path / "data").exists() and not (tmp_path / "results").exists()


def test_a_second_sweep_of_a_checkout_stops_and_a_dry_run_does_not(pipeline, capsys):  # noqa: F811
    first = holder(sweep_lock(pipeline), pipeline)
    try:
        with pytest.raises(SystemExit, match=rf"^error: this checkout's sweep: pid {first.pid} \("):
            sweep.main(["--backend", "local", "-j", "2"])
        assert not (pipeline / "out" / "train-a.txt").exists()
        assert sweep.main(["--dry-run"]) == 0 and "4 pending stages" in capsys.readouterr().out
    finally:
        kill_9(first)


def test_a_sweep_that_would_rewrite_params_yaml_stops_while_another_sweep_runs_and_one_of_the_same_joins_it(
    pipeline,  # noqa: F811
):
    committed = (pipeline / "params.yaml").read_text()
    (pipeline / "params-longer.yaml").write_text("extends: params.yaml\nscale: longer\ntrain: {epochs: 7}\n")
    (pipeline / "params-same.yaml").write_text(committed)
    running = holder(sweep_lock(pipeline), pipeline, "shared")  # a sweep of the committed params.yaml
    try:
        with pytest.raises(SystemExit, match=r"^error: this checkout's sweep: processes sharing it \(sweeps of the"):
            sweep.main(["--profile", "params-longer.yaml"])
        assert (pipeline / "params.yaml").read_text() == committed
        # As the first sweep of `--profile params-same.yaml` wrote it.
        (pipeline / "params.yaml").write_text(sweep.cli.profile_text(pipeline / "params-same.yaml"))
        assert sweep.main(["--backend", "local", "-j", "2", "--profile", "params-same.yaml"]) == 0
        assert (pipeline / "total.txt").is_file()
    finally:
        kill_9(running)


def test_a_sweep_writes_its_profile_over_params_yaml_only_under_the_checkouts_lock(pipeline, capsys):  # noqa: F811
    """`make repro PROFILE=...` wrote params.yaml before the sweep took its lock, so a second one rewrote
    the params.yaml that the first one's stages were reading; now the sweep writes it, holding the lock."""
    committed = (pipeline / "params.yaml").read_text()
    (pipeline / "params-longer.yaml").write_text("extends: params.yaml\nscale: longer\ntrain: {epochs: 7}\n")
    first = holder(sweep_lock(pipeline), pipeline)
    try:
        for flags in ([], ["--dry-run"]):
            with pytest.raises(SystemExit, match=rf"^error: this checkout's sweep: pid {first.pid} \("):
                sweep.main(["--profile", "params-longer.yaml", *flags])
            assert (pipeline / "params.yaml").read_text() == committed
    finally:
        kill_9(first)
    assert sweep.main(["--profile", "params-longer.yaml", "--dry-run"]) == 0
    assert (pipeline / "params.yaml").read_text() == committed, "a dry run leaves params.yaml as it was"
    out = capsys.readouterr().out
    assert "pending stages" in out and "params.yaml is as it was: a dry run of params-longer.yaml" in out
    with pytest.raises(
        SystemExit, match=r"^error: --profile .*params-nope\.yaml: no such file; expected one of params-longer\.yaml$"
    ):
        sweep.main(["--profile", "params-nope.yaml", "--dry-run"])


# A stage that checks the lock interplay: the sweep holds the checkout's lock (shared) while its stages run,
# and a stage takes its own run's lock beside it.
LOCKING_STEP = textwrap.dedent("""\
    from pathlib import Path
    from densepolicy.writer_lock import Held, exclusive, sweep_lock
    try:
        with exclusive(sweep_lock(Path(".")), "the checkout"):
            sys.exit("the sweep's lock was free while its stage ran")
    except Held as held:
        Path(f"held-{run}.txt").write_text(str(held))
    with exclusive(Path(f".scratch/locks/runs/{run}.lock"), f"run {run}"):
        pass
""")


def test_the_sweeps_stages_take_their_runs_locks_beside_the_sweeps(pipeline):  # noqa: F811
    step = (pipeline / "step.py").read_text()
    head, _, rest = step.partition("group, run = sys.argv[1:]\n")
    (pipeline / "step.py").write_text(head + "group, run = sys.argv[1:]\n" + LOCKING_STEP + rest)
    assert sweep.main(["--backend", "local", "-j", "2"]) == 0
    for run in "ab":
        held = (pipeline / f"held-{run}.txt").read_text()
        # Shared: a second sweep of the same params.yaml may run beside it (sweep/claims.py).
        assert held.startswith("the checkout: processes sharing it (sweeps of the same params.yaml)")
        assert " holds .scratch/locks/sweep.lock; " in held
    assert (pipeline / "total.txt").is_file()
