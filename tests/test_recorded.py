"""A run's checkpoints and evaluation against the hashes dvc.lock records for them."""

import json
import subprocess
import sys

import pytest
import yaml

from densepolicy.layout import Layout, Run
from densepolicy.recorded import Lock, file_md5, folder_md5, listing


def test_a_folder_hash_is_dvcs_own(tmp_path):
    folder = tmp_path / "checkpoints"
    (folder / "nested").mkdir(parents=True)
    (folder / "epoch_00002.safetensors").write_bytes(bytes(range(256)) * 3)
    (folder / "epoch_00001.safetensors").write_bytes(b"first")
    (folder / "nested" / "a b.txt").write_text("a name with a space\n")
    subprocess.run([sys.executable, "-m", "dvc", "init", "--no-scm", "-q"], cwd=tmp_path, check=True)
    subprocess.run([sys.executable, "-m", "dvc", "add", "-q", "checkpoints"], cwd=tmp_path, check=True)
    recorded = yaml.safe_load((tmp_path / "checkpoints.dvc").read_text())["outs"][0]["md5"]
    assert folder_md5(listing(folder)) == recorded
    cached = tmp_path / ".dvc" / "cache" / "files" / "md5" / recorded[:2] / recorded[2:]
    assert json.loads(cached.read_text()) == listing(folder), "the listing DVC's cache keeps names each file"


def trained_run(root, scale="t"):
    run = Run("dense-state", "reach-v3", 0, Layout(root, scale))
    run.checkpoint_dir.mkdir(parents=True)
    for epoch in (1, 2):
        run.checkpoint(epoch).write_bytes(bytes([epoch]) * 64)
    run.train_log.parent.mkdir(parents=True)
    run.train_log.write_text('{"epoch": 2, "loss": 0.5}\n')
    run.evaluation.write_text('{"top5_success": 0.5}\n')
    return run


def write_lock(run, scored=None):
    """dvc.lock as DVC writes it after `dvc repro` of the run's two stages (paths relative to the root)."""
    relative = lambda path: str(path.relative_to(run.layout.root))  # noqa: E731
    checkpoints = folder_md5(listing(run.checkpoint_dir))
    stages = {
        run.train_stage: {"outs": [{"path": relative(run.train_log), "md5": file_md5(run.train_log)},
                                   {"path": relative(run.checkpoint_dir), "md5": checkpoints}]},
        run.evaluate_stage: {"deps": [{"path": relative(run.checkpoint_dir), "md5": scored or checkpoints}],
                             "outs": [{"path": relative(run.evaluation), "md5": file_md5(run.evaluation)}]},
    }  # fmt: skip
    (run.layout.root / "dvc.lock").write_text(yaml.safe_dump({"schema": "2.0", "stages": stages}))


def test_checkpoints_that_are_not_the_recorded_bytes_are_named_while_the_lock_describes_the_training(tmp_path):
    run = trained_run(tmp_path)
    Lock.of(tmp_path).check_checkpoints(run)  # no lock: nothing to check against
    write_lock(run)
    Lock.of(tmp_path).check_checkpoints(run)
    run.checkpoint(2).write_bytes(bytes([9]) * 64)  # the same size, other bytes
    with pytest.raises(ValueError, match=r"checkpoints: not the files dvc.lock records for train@t-dense-state-reach-v3-0, "
                                         r"whose training log this is: damaged or changed since; `dvc checkout "):  # fmt: skip
        Lock.of(tmp_path).check_checkpoints(run)
    recorded = Lock.of(tmp_path).hash_of(run.train_stage, run.checkpoint_dir)
    cached = tmp_path / ".dvc" / "cache" / "files" / "md5" / recorded[:2] / recorded[2:]
    cached.parent.mkdir(parents=True)
    run.checkpoint(2).write_bytes(bytes([2]) * 64)
    cached.write_text(json.dumps(listing(run.checkpoint_dir)))
    run.checkpoint(2).write_bytes(bytes([9]) * 64)
    with pytest.raises(ValueError, match=r"checkpoints: epoch_00002.safetensors is not the file dvc.lock records"):
        Lock.of(tmp_path).check_checkpoints(run)
    run.train_log.write_text('{"epoch": 2, "loss": 0.4}\n')  # trained again outside DVC: not yet recorded
    Lock.of(tmp_path).check_checkpoints(run)


def test_an_evaluation_the_lock_records_must_have_scored_the_training_on_disk(tmp_path):
    run = trained_run(tmp_path)
    write_lock(run)
    Lock.of(tmp_path).check_evaluation_current(run)
    write_lock(run, scored="0" * 32 + ".dir")
    with pytest.raises(ValueError, match=rf"eval.json: scored checkpoints 0+\.dir, but dvc.lock records \S+ for "
                                         rf"{run.train_stage}: an evaluation of an earlier training; rerun `dvc "
                                         rf"repro {run.evaluate_stage}`$"):  # fmt: skip
        Lock.of(tmp_path).check_evaluation_current(run)
    write_lock(run)
    run.train_log.write_text('{"epoch": 2, "loss": 0.4}\n')
    with pytest.raises(ValueError, match="is not the log of the training it scored: the run was trained again since"):
        Lock.of(tmp_path).check_evaluation_current(run)
    run.evaluation.write_text('{"top5_success": 0.25}\n')  # evaluated again outside DVC: dated by its test points
    Lock.of(tmp_path).check_evaluation_current(run)


def test_a_lock_that_is_not_one_is_named(tmp_path):
    (tmp_path / "dvc.lock").write_text("- just a list\n")
    with pytest.raises(
        ValueError, match=r"dvc.lock: not a DVC lock file \(no `stages:` mapping\); restore it with git$"
    ):
        Lock.of(tmp_path)
