"""Write-then-rename: a new output replaces the old one whole, a failed write leaves the old one."""

import pytest

from densepolicy.atomic import recover, replace_together, replacing, write_text


def test_a_file_is_replaced_only_when_the_write_succeeds(tmp_path):
    path = tmp_path / "out" / "eval.json"
    write_text(path, "old")
    with pytest.raises(RuntimeError), replacing(path) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed mid-write")
    assert path.read_text() == "old" and sorted(p.name for p in path.parent.iterdir()) == ["eval.json"]
    write_text(path, "new")
    assert path.read_text() == "new" and sorted(p.name for p in path.parent.iterdir()) == ["eval.json"]


def test_a_directory_is_swapped_whole_and_the_suffix_is_kept(tmp_path):
    store = tmp_path / "task.zarr"
    (store / "old").mkdir(parents=True)
    with replacing(store) as tmp:
        assert tmp.suffix == ".zarr" and not tmp.exists()
        (tmp / "new").mkdir(parents=True)
    assert [p.name for p in store.iterdir()] == ["new"] and [p.name for p in tmp_path.iterdir()] == ["task.zarr"]


def test_outputs_replaced_together_change_all_or_none_and_a_refusal_names_its_own(tmp_path):
    folder, log = tmp_path / "checkpoints", tmp_path / "log" / "train_log.jsonl"
    (folder / "epoch_1").mkdir(parents=True)
    write_text(log, "old")

    def refused(tmp):
        raise OSError(28, "No space left on device")

    def new_folder(tmp):
        (tmp / "epoch_2").mkdir(parents=True)

    with pytest.raises(ValueError, match=f"^{log}: no space left on device while writing the log$"):
        replace_together({folder: ("the checkpoints", new_folder), log: ("the log", refused)})
    assert [p.name for p in folder.iterdir()] == ["epoch_1"] and log.read_text() == "old"
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["checkpoints", "epoch_1", "log", "train_log.jsonl"]
    replace_together({folder: ("the checkpoints", new_folder), log: ("the log", lambda tmp: tmp.write_text("new"))})
    assert [p.name for p in folder.iterdir()] == ["epoch_2"] and log.read_text() == "new"


def test_a_stale_temporary_from_a_killed_run_is_cleared(tmp_path):
    path = tmp_path / "rollout.mp4"
    with replacing(path) as tmp:
        tmp.write_text("first")
    tmp.write_text("stale")  # as a writer killed before its rename would leave it
    with replacing(path) as again:
        assert again == tmp and not again.exists()
        again.write_text("video")
    assert path.read_text() == "video" and not tmp.exists()


# A child process that swaps a directory and is killed (os._exit) at the n-th call of one step.
KILLED_SWAP = """
import os, shutil, sys
from pathlib import Path
from densepolicy import atomic

step, n = sys.argv[1], int(sys.argv[2])
calls = {"replace": 0, "unlink": 0, "write": 0}
real_replace, real_unlink = os.replace, os.unlink

def counted(kind, real):
    def call(*args, **kwargs):
        calls[kind] += 1
        if kind == step and calls[kind] == n:
            os._exit(9)
        return real(*args, **kwargs)
    return call

os.replace, os.unlink = counted("replace", real_replace), counted("unlink", real_unlink)
write = counted("write", lambda path, text: path.write_text(text))
with atomic.replacing(Path(sys.argv[3])) as tmp:
    tmp.mkdir()
    for i in range(3):
        write(tmp / f"new{i}", "new")
"""

# (step, call): inside the write; after the old one went aside; after the new one came in; inside the deletion.
KILL_POINTS = [("write", 2), ("replace", 2), ("unlink", 1), ("unlink", 2)]


@pytest.mark.parametrize("step, call", KILL_POINTS)
def test_a_kill_inside_any_step_of_a_directory_swap_leaves_old_or_new_whole(tmp_path, step, call):
    import subprocess
    import sys

    store = tmp_path / "task.zarr"
    store.mkdir()
    for i in range(3):
        (store / f"old{i}").write_text("old")
    done = subprocess.run([sys.executable, "-c", KILLED_SWAP, step, str(call), str(store)], timeout=120)
    assert done.returncode == 9, "the child was to be killed"
    if store.exists():
        names = sorted(p.name for p in store.iterdir())
        assert names in (["new0", "new1", "new2"], ["old0", "old1", "old2"])
    with replacing(store) as tmp:  # the next write recovers, then swaps
        (tmp / "newer").mkdir(parents=True)
    assert [p.name for p in store.iterdir()] == ["newer"]
    assert [p.name for p in tmp_path.iterdir()] == ["task.zarr"], "no temporary or aside copy is left"


def test_recover_puts_back_an_old_directory_whose_swap_stopped_between_the_renames(tmp_path):
    store = tmp_path / "task.zarr"
    (tmp_path / ".task.old.zarr").mkdir()
    (tmp_path / ".task.old.zarr" / "old").write_text("old")
    (tmp_path / ".task.tmp.zarr").mkdir()
    recover(store)
    assert [p.name for p in store.iterdir()] == ["old"] and [p.name for p in tmp_path.iterdir()] == ["task.zarr"]


def test_an_output_at_a_dangling_symbolic_link_is_one_line_and_leaves_the_link(tmp_path):
    link = tmp_path / "store.zarr"
    link.symlink_to(tmp_path / "cache" / "gone")
    with (
        pytest.raises(
            ValueError, match=r"store\.zarr: a symbolic link to .*gone, which does not exist; remove"
        ) as error,
        replacing(link, "the demo store") as tmp,
    ):
        tmp.mkdir()
    assert "\n" not in str(error.value) and link.is_symlink()
