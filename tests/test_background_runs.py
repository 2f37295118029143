"""scripts/background-runs.py's claims: two instances never run one run at once, also after one is killed."""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

from densepolicy.runs import Layout, Run

SCRIPT = Path(__file__).parents[1] / "scripts" / "background-runs.py"


def load_script():
    spec = importlib.util.spec_from_file_location("background_runs", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_run_stays_claimed_while_its_instance_or_a_stage_it_started_lives(tmp_path):
    background = load_script()
    run = Run("dense-state", "hammer-v3", 0, Layout(tmp_path))
    claim_file = tmp_path / run.stage

    assert background.claim(run, tmp_path)  # unclaimed: this process takes it
    assert background.claim(run, tmp_path)  # and keeps it
    assert claim_file.read_text().split() == [str(os.getpid()), background.process_start(os.getpid())]

    # Another instance's stage left running after that instance was killed (its own line names a dead
    # process): the run is still taken.
    orphan = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        claim_file.write_text(f"999999999 {background.process_start(os.getpid())}\n")
        background.hold(claim_file, orphan.pid)
        assert not background.claim(run, tmp_path)
    finally:
        orphan.kill()
        orphan.wait()
    # Once the orphan is gone, the run is free again, and this process's claim replaces the dead ones.
    assert background.claim(run, tmp_path)
    assert claim_file.read_text().split() == [str(os.getpid()), background.process_start(os.getpid())]


def test_a_reused_pid_or_an_old_style_claim_does_not_hold_a_run(tmp_path):
    background = load_script()
    run = Run("dense-state", "hammer-v3", 1, Layout(tmp_path))
    # A live pid with another start time is a later process that reused a dead holder's pid.
    (tmp_path / run.stage).write_text(f"{os.getppid()} 0\n")
    assert background.process_start(os.getppid()) != "0"
    assert background.claim(run, tmp_path)
    (tmp_path / run.stage).write_text("12345\n")  # a claim written before holders had start times
    assert background.claim(run, tmp_path)
    assert background.process_start(999999999) is None
