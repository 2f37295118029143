"""A lab shares its DVC-cached artefacts (demos, checkpoints, videos) through a remote: push from one
clone, pull into another, and `dvc status` there is clean. Shown with a local-directory remote."""

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: minutes of CPU or many processes


PIPELINE = """\
stages:
  make:
    cmd: python -c "import pathlib; pathlib.Path('store').mkdir(exist_ok=True); pathlib.Path('store/data.bin').write_bytes(bytes(range(256)) * 64)"
    outs:
      - store
"""


def run(*args, cwd, env):
    return subprocess.run(args, cwd=cwd, env=env, check=True, capture_output=True, text=True).stdout


def test_push_from_one_clone_and_pull_into_another_leaves_status_clean(tmp_path):
    env = {**os.environ, "DVC_NO_ANALYTICS": "1", "HOME": str(tmp_path), "GIT_CONFIG_NOSYSTEM": "1",
           "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@example.org", "GIT_COMMITTER_NAME": "t",
           "GIT_COMMITTER_EMAIL": "t@example.org"}  # fmt: skip
    dvc = (sys.executable, "-m", "dvc")
    lab, remote, clone = tmp_path / "lab", tmp_path / "remote", tmp_path / "clone"
    lab.mkdir()
    run("git", "init", "-q", cwd=lab, env=env)
    run(*dvc, "init", "-q", cwd=lab, env=env)
    (lab / "dvc.yaml").write_text(PIPELINE)
    run(*dvc, "repro", "-q", cwd=lab, env=env)
    run(*dvc, "remote", "add", "-d", "shared", str(remote), cwd=lab, env=env)
    run("git", "add", "-A", cwd=lab, env=env)
    run("git", "commit", "-qm", "pipeline", cwd=lab, env=env)
    run(*dvc, "push", "-q", cwd=lab, env=env)

    run("git", "clone", "-q", str(lab), str(clone), cwd=tmp_path, env=env)
    assert not (clone / "store").exists()
    assert "make" in run(*dvc, "status", cwd=clone, env=env), "a fresh clone lacks the cached output"
    run(*dvc, "pull", "-q", cwd=clone, env=env)
    assert (clone / "store/data.bin").read_bytes() == (lab / "store/data.bin").read_bytes()
    assert "up to date" in run(*dvc, "status", cwd=clone, env=env)
