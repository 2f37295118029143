"""Bad stores and checkpoints: one line naming the file, raised before compute, existing outputs untouched."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import zarr

from densepolicy.evaluate import evaluate_run
from densepolicy.evaluate import main as evaluate_main
from densepolicy.layout import Layout, Run
from densepolicy.store import read_arrays, write_store
from densepolicy.train import train

from conftest import TASK, synthetic_episode, tiny_params, tiny_settings


def digest_tree(root: Path) -> dict[str, str]:
    """Every file under root (hidden ones included) -> its md5: what 'nothing touched' compares."""
    return {
        str(p.relative_to(root)): hashlib.md5(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def project(tmp_path_factory) -> Layout:
    """A project with a store, a trained and evaluated dense-state run, and a trained diffusion-state run."""
    layout = Layout(tmp_path_factory.mktemp("project"))
    rng = np.random.default_rng(0)
    write_store(layout.demo_store(TASK), [synthetic_episode(rng, 20), synthetic_episode(rng, 15)], {"task": TASK})
    settings = tiny_settings(epochs=2)
    for variant in ("dense-state", "diffusion-state"):
        train(Run(variant, TASK, 0, layout), settings, progress=False)
    evaluate_run(Run("dense-state", TASK, 0, layout), settings, progress=False)
    return layout


@pytest.fixture
def copy(project, tmp_path) -> Layout:
    shutil.copytree(project.root, tmp_path / "project")
    return Layout(tmp_path / "project")


def chunk(layout: Layout, array: str, index: int = 0) -> Path:
    return (
        layout.demo_store(TASK)
        / array
        / ".".join([str(index)] + ["0"] * (zarr.open_array(layout.demo_store(TASK) / array).ndim - 1))
    )


def delete_chunk(layout, array):
    chunk(layout, array).unlink()


def truncate_chunk(layout, array):
    path = chunk(layout, array)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def change_value(layout, array):
    values = zarr.open_array(layout.demo_store(TASK) / array, mode="r+")
    values[3] = values[3] + 1


def three_dimensional_actions(layout):
    rng = np.random.default_rng(1)
    episodes = [synthetic_episode(rng, 20) | {"action": rng.uniform(-1, 1, (20, 3)).astype(np.float32)}]
    write_store(layout.demo_store(TASK), episodes, {"task": TASK})


def no_manifest(layout):
    attrs = zarr.open_group(layout.demo_store(TASK), mode="r+").attrs
    del attrs["manifest"]


STORE = r"reach-v3\.zarr: "
HINT = r"; run `dvc checkout .*reach-v3\.zarr` or `dvc repro demos@reach-v3`$"
TRAIN_CASES = {
    "deleted action chunk": (lambda layout: delete_chunk(layout, "data/action"), STORE + r"data/action does not match the store's manifest \(shape, dtype or content\)" + HINT),
    # Whether a codec rejects half a chunk or decodes it to other values depends on the bytes cut off.
    "truncated state chunk": (lambda layout: truncate_chunk(layout, "data/state"), STORE + r"data/state (cannot be read \(\w+\)|does not match the store's manifest \(shape, dtype or content\))" + HINT),
    "changed value": (lambda layout: change_value(layout, "data/agent_pos"), STORE + r"data/agent_pos does not match the store's manifest"),
    "deleted episode_ends chunk": (lambda layout: delete_chunk(layout, "meta/episode_ends"), STORE + r"meta/episode_ends does not match the store's manifest"),
    "3-d actions": (three_dimensional_actions, STORE + r"data/action holds steps of shape \(3,\), but the reach-v3 environment gives \(4,\)" + HINT),
    "store of an earlier version": (no_manifest, STORE + r"the store has no manifest \(written by an earlier version\)" + HINT),
}  # fmt: skip


@pytest.mark.parametrize("case", TRAIN_CASES)
def test_a_bad_store_stops_training_in_one_line_and_keeps_the_outputs(copy, case):
    damage, message = TRAIN_CASES[case]
    damage(copy)
    outputs = digest_tree(copy.root / "runs") | digest_tree(copy.root / "results")
    with pytest.raises(ValueError, match=message) as error:
        train(Run("dense-state", TASK, 0, copy), tiny_settings(epochs=2), progress=False)
    assert "\n" not in str(error.value)
    assert digest_tree(copy.root / "runs") | digest_tree(copy.root / "results") == outputs
    assert not Run("dense-state", TASK, 0, copy).scratch_dir.exists()


def test_the_manifest_accepts_the_store_it_was_written_with(project):
    arrays = read_arrays(project.demo_store(TASK), ("action", "state"))
    assert arrays["action"].shape == (35, 4) and arrays["episode_ends"].tolist() == [20, 35]


def checkpoints(layout: Layout, variant: str) -> Path:
    return Run(variant, TASK, 0, layout).checkpoint_dir


def diffusion_in_dense_folder(layout):
    target = checkpoints(layout, "dense-state")
    shutil.rmtree(target)
    shutil.copytree(checkpoints(layout, "diffusion-state"), target)


def truncated_checkpoint(layout):
    path = sorted(checkpoints(layout, "dense-state").iterdir())[-1]
    path.write_bytes(path.read_bytes()[:100])


def changed_head_setting(layout):
    return tiny_params(epochs=2) | {
        "variants": {**tiny_params()["variants"], "dense-state": {**tiny_params()["variants"]["dense-state"], "head": {"n_layers": 1}}}
    }  # fmt: skip


EVALUATE_CASES = {
    "diffusion checkpoint in a dense run": (diffusion_in_dense_folder, r"epoch_00001\.safetensors: saved with method='diffusion', but variant dense-state has method='dense'; retrain it \(`dvc repro train@dense-state-reach-v3-0`\)$"),
    "truncated checkpoint": (truncated_checkpoint, r"epoch_00002\.safetensors: not a readable safetensors file \(.*\); retrain the run \(`dvc repro train@dense-state-reach-v3-0`\)$"),
    "settings changed since training": (changed_head_setting, r"epoch_00001\.safetensors: saved with head=.*'n_layers': 2.*, but variant dense-state has head=.*'n_layers': 1"),
}  # fmt: skip


@pytest.mark.parametrize("case", EVALUATE_CASES)
def test_a_checkpoint_that_is_not_the_runs_stops_evaluation_before_any_environment(copy, case, monkeypatch):
    change, message = EVALUATE_CASES[case]
    params = change(copy) or tiny_params(epochs=2)
    outputs = digest_tree(copy.root / "runs") | digest_tree(copy.root / "results")
    from densepolicy import evaluate
    from densepolicy.params.settings import parse_settings

    monkeypatch.setattr(evaluate, "make_env", lambda *a, **k: pytest.fail("an environment was built"))
    with pytest.raises(ValueError, match=message) as error:
        evaluate_run(Run("dense-state", TASK, 0, copy), parse_settings(params), progress=False)
    assert "\n" not in str(error.value)
    assert digest_tree(copy.root / "runs") | digest_tree(copy.root / "results") == outputs


@pytest.mark.parametrize(
    "args, message",
    [
        (["--task", "adroit-door"], r"^error: .*epoch_00002\.safetensors: a policy for action of size 4, but adroit-door has 28$"),
        (["--task", TASK, "--episodes", "0"], r"^error: --episodes: expected an integer >= 1, got 0$"),
        (["--task", TASK, "--episodes", "-1"], r"^error: --episodes: expected an integer >= 1, got -1$"),
    ],
)  # fmt: skip
def test_evaluating_one_checkpoint_checks_it_against_the_task_first(project, tmp_path, monkeypatch, args, message):
    from densepolicy import evaluate

    (tmp_path / "params.yaml").write_text(json.dumps(tiny_params()))
    checkpoint = sorted(checkpoints(project, "dense-state").iterdir())[-1]
    monkeypatch.setattr(evaluate, "make_env", lambda *a, **k: pytest.fail("an environment was built"))
    with pytest.raises(SystemExit, match=message):
        evaluate_main(["--checkpoint", str(checkpoint), "--params", str(tmp_path / "params.yaml"), *args])


WRITE_ARTEFACTS = """
import sys
import numpy as np
from pathlib import Path
from densepolicy import plots, runtime
from densepolicy.evaluate import write_video
from densepolicy.store import write_store

runtime.setup(plots=True)
out, rng = Path(sys.argv[1]), np.random.default_rng(0)
write_video([rng.integers(0, 255, (32, 32, 3), dtype=np.uint8) for _ in range(8)], out / "rollout.mp4")
write_store(out / "demo.zarr", [{"action": rng.normal(size=(9, 4)).astype(np.float32)}], {"task": "x", "b": 1, "a": [1, 2]})
plots.rgb_and_point_cloud(rng.integers(0, 255, (8, 8, 3), dtype=np.uint8), rng.normal(size=(16, 3)), out / "figure.png")
"""


@pytest.mark.slow
def test_videos_stores_and_figures_are_byte_identical_across_processes(tmp_path):
    import subprocess
    import sys

    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        subprocess.run([sys.executable, "-c", WRITE_ARTEFACTS, str(tmp_path / name)], check=True, timeout=300)
    assert digest_tree(tmp_path / "a") == digest_tree(tmp_path / "b")
    assert {"rollout.mp4", "figure.png", "demo.zarr/.zattrs"} <= digest_tree(tmp_path / "a").keys()
