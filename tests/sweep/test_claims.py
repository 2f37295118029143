"""The sweep's claims (sweep/claims.py): two sweeps never run one stage at once, also after one is killed."""

import os
import subprocess
import sys
import time
from pathlib import Path

from densepolicy.sweep.claims import Claims, DoneElsewhere, Elsewhere, process_start

STAGE = "train@quick-dense-state-hammer-v3-0"


def test_a_stage_stays_claimed_while_its_sweep_or_a_command_it_started_lives(tmp_path):
    claims = Claims(tmp_path, planned_at=time.time())
    claim_file = claims.folder / STAGE
    assert claims.take(STAGE) is None  # unclaimed: this process takes it
    assert claims.take(STAGE) is None  # and keeps it
    assert claim_file.read_text().split() == [str(os.getpid()), process_start(os.getpid())]

    # Another sweep's command left running after that sweep was killed (its own line names a dead process):
    # the stage is still taken.
    orphan = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        claim_file.write_text(f"999999999 {process_start(os.getpid())}\n")
        claims.hold(STAGE, orphan.pid)
        taken = claims.take(STAGE)
        assert isinstance(taken, Elsewhere) and str(taken) == f"another sweep runs it (pid {orphan.pid})"
        assert claims.others_live() == [STAGE]
    finally:
        orphan.kill()
        orphan.wait()
    # Once the orphan is gone, the stage is free again, and this process's claim replaces the dead ones.
    assert claims.take(STAGE) is None and claims.others_live() == []
    assert claim_file.read_text().split() == [str(os.getpid()), process_start(os.getpid())]


def test_a_reused_pid_or_a_zombie_does_not_hold_a_stage(tmp_path):
    claims = Claims(tmp_path, planned_at=time.time())
    # A live pid with another start time is a later process that reused a dead holder's pid.
    (claims.folder / STAGE).write_text(f"{os.getppid()} 0\n")
    assert process_start(os.getppid()) != "0" and claims.take(STAGE) is None
    # A killed sweep's command that nobody has reaped yet has ended.
    zombie = subprocess.Popen([sys.executable, "-c", "pass"])
    while Path(f"/proc/{zombie.pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z":
        time.sleep(0.01)
    assert process_start(zombie.pid) is None and process_start(999999999) is None
    zombie.wait()


def test_a_stage_recorded_by_another_sweep_after_this_one_planned_is_done_and_one_recorded_before_is_not(tmp_path):
    before = Claims(tmp_path, planned_at=time.time())
    assert before.take(STAGE) is None
    before.finish(STAGE, recorded=True)  # this stands for the other sweep
    assert isinstance(before.take(STAGE), DoneElsewhere)
    # A sweep that plans later found the stage recorded in dvc.lock, or planned it again after a change.
    later = Claims(tmp_path, planned_at=time.time() + 1)
    assert later.take(STAGE) is None
    later.finish(STAGE, recorded=False)  # failed: free for the next sweep
    assert not (later.folder / STAGE).exists()
