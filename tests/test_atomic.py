"""Write-then-rename: a new output replaces the old one whole, a failed write leaves the old one."""

import pytest

from densepolicy.atomic import replacing, write_text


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


def test_a_stale_temporary_from_a_killed_run_is_cleared(tmp_path):
    path = tmp_path / "rollout.mp4"
    with replacing(path) as tmp:
        tmp.write_text("first")
    tmp.write_text("stale")  # as a writer killed before its rename would leave it
    with replacing(path) as again:
        assert again == tmp and not again.exists()
        again.write_text("video")
    assert path.read_text() == "video" and not tmp.exists()
