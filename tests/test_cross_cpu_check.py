"""scripts/cross-cpu-check.py, as docs/reproducibility.md gives it: a committed run's first epochs retrained in a
clone of HEAD, per kernel setting, against its committed log; profiles that are overlays included."""

import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from densepolicy.layout import run_of
from densepolicy.params.settings import load_settings, parse_settings
from densepolicy.train import train

from conftest import REPO, TASK, project_with_demos, tiny_params

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: minutes of CPU or many processes


SCRIPT = REPO / "scripts" / "cross-cpu-check.py"


def load_script():
    spec = importlib.util.spec_from_file_location("cross_cpu_check", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("profile", sorted(path.name for path in REPO.glob("params-*.yaml")))
def test_every_committed_profile_is_cut_to_its_first_epochs_through_the_projects_loader(profile, tmp_path):
    short = tmp_path / "short.yaml"
    load_script().short_params(REPO / profile, 3, short)
    settings = parse_settings(yaml.safe_load(short.read_text()))
    assert (settings.train.epochs, settings.train.eval_every) == (3, 3)
    assert settings.scale == load_settings(REPO / profile).scale


def test_the_docs_command_on_an_overlay_finds_its_committed_log_identical_here(tmp_path):
    base = tiny_params(variants=["dense-state"], seeds=[0], epochs=3, eval_every=3)
    base["variants"]["dense-state"]["optim"]["warmup_steps"] = 1000  # every epoch within the warm-up
    base["variants"]["dense-state"]["head"]["dropout"] = 0.0
    (tmp_path / "params-base.yaml").write_text(yaml.safe_dump(base, sort_keys=False))
    overlay = "extends: params-base.yaml\nscale: overlay\nvariants:\n  dense-state:\n    head:\n      dropout: !unset\n"
    (tmp_path / "params-overlay.yaml").write_text(overlay)
    settings = load_settings(tmp_path / "params-overlay.yaml")
    run = run_of(settings, "dense-state", TASK, 0, tmp_path)
    shutil.copytree(project_with_demos(tmp_path / "demos").demo_store(TASK), run.demo_store)
    shutil.rmtree(tmp_path / "demos")
    train(run, settings, progress=False)
    for command in (["init", "-q"], ["add", "params-base.yaml", "params-overlay.yaml", str(run.train_log.relative_to(tmp_path))],
                    ["-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "committed run"]):  # fmt: skip
        subprocess.run(["git", *command], cwd=tmp_path, check=True)
    (tmp_path / ".venv").symlink_to(Path(sys.executable).parents[1])
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, str(SCRIPT), "params-overlay.yaml", "dense-state", TASK, "0"], cwd=tmp_path,
                          capture_output=True, text=True, env=env, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stdout.splitlines()
    assert "kernels: " in lines[0] and "allocator: " in lines[0]
    assert "the first 3 epochs" in lines[1]
    assert len(lines[2:]) == len(load_script().KERNEL_SETTINGS)
    here = next(line for line in lines[2:] if line.strip().startswith("as picked here"))
    assert here.endswith(": identical"), done.stdout
