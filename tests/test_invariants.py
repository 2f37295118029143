"""Bad input that a hash cannot see, by class (issue 31): a store that breaks its invariants, a
training that goes non-finite, a checkpoint of non-finite weights, a write that the system refuses.
Each case stops its entry point with one line naming the invariant or the file, a non-zero exit,
and every output's md5 unchanged."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import torch
import zarr
from safetensors import safe_open
from safetensors.torch import load_file, save_file
from test_reliability import digest_tree

from densepolicy import evaluate
from densepolicy.evaluate import evaluate_run
from densepolicy.evaluate import main as evaluate_main
from densepolicy.layout import Run, run_of
from densepolicy.params.settings import parse_settings
from densepolicy.policy import Policy
from densepolicy.store import _digest, write_store
from densepolicy.train import main as train_main
from densepolicy.train import train

from conftest import TASK, synthetic_episode, tiny_params

TRAIN = ["--variant", "dense-state", "--task", TASK, "--seed", "0"]


def run_in(root: Path, params: dict) -> Run:
    return run_of(parse_settings(params), "dense-state", TASK, 0, root)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A project root as the entry points read it: params.yaml, a demo store of two episodes (20 and
    15 steps) and a dense-state run trained for 2 epochs and evaluated."""
    root = tmp_path_factory.mktemp("trained")
    params = tiny_params(epochs=2)
    (root / "params.yaml").write_text(json.dumps(params))
    run = run_in(root, params)
    rng = np.random.default_rng(0)
    write_store(run.demo_store, [synthetic_episode(rng, 20), synthetic_episode(rng, 15)], {"task": TASK})
    train(run, parse_settings(params), progress=False)
    evaluate_run(run, parse_settings(params), progress=False)
    return root


@pytest.fixture
def project(trained, tmp_path, monkeypatch) -> Path:
    """A copy of the trained project, the working directory of the entry points run in this process."""
    root = tmp_path / "project"
    shutil.copytree(trained, root)
    monkeypatch.chdir(root)
    return root


def outputs(root: Path) -> dict[str, str]:
    return digest_tree(root / "runs") | digest_tree(root / "results") | digest_tree(root / "data")


def exit_of(main, args) -> tuple[int, str]:
    """An entry point's exit status and message, as the interpreter would give them for its SystemExit."""
    with pytest.raises(SystemExit) as stopped:
        main(args)
    code = stopped.value.code
    return (1 if isinstance(code, str) else code), str(code)


def check_refused(main, args, root: Path, message: str) -> None:
    before = outputs(root)
    status, text = exit_of(main, args)
    assert status != 0 and "\n" not in text
    assert re.fullmatch(f"error: {message}", text), text
    assert outputs(root) == before


# --- Stores: each case rewrites the store and its manifest consistently, as an old writer or an edit would.


def rewrite(root: Path, name: str, change) -> None:
    """Replace array `name` of the project's store by change(its values), its manifest entry to match."""
    store = run_in(root, tiny_params()).demo_store
    group = zarr.open_group(store, mode="r+")
    values = change(group[name][:])
    del group[name]
    group.create_array(name, data=values)
    manifest = group.attrs["manifest"]
    manifest["arrays"][name] = {"shape": list(values.shape), "dtype": str(values.dtype), "sha256": _digest(values)}
    group.attrs["manifest"] = manifest


def set_value(row, column, value):
    def change(values):
        values[row, column] = value
        return values

    return change


STORE = r"data/quick/demos/reach-v3\.zarr: "
HINT = r"; run `dvc checkout data/quick/demos/reach-v3\.zarr` or `dvc repro demos@quick-reach-v3`"
STORE_CASES = {
    "a NaN action": ("data/action", set_value(23, 1, np.nan), STORE + r"data/action holds a non-finite value \(nan\) at row 23 \(episode 1\)" + HINT),
    "an infinite state": ("data/state", set_value(5, 0, -np.inf), STORE + r"data/state holds a non-finite value \(-inf\) at row 5 \(episode 0\)" + HINT),
    "episode ends that fall": ("meta/episode_ends", lambda _: np.array([20, 12, 35]), STORE + r"meta/episode_ends does not increase strictly: episode 1 ends at 12, not after episode 0's end, 20" + HINT),
    "an empty episode": ("meta/episode_ends", lambda _: np.array([20, 20, 35]), STORE + r"meta/episode_ends does not increase strictly: episode 1 ends at 20, not after episode 0's end, 20" + HINT),
    "a first episode of no steps": ("meta/episode_ends", lambda _: np.array([0, 35]), STORE + r"meta/episode_ends does not increase strictly: episode 0 ends at 0, not after 0" + HINT),
    "episode ends past the rows": ("meta/episode_ends", lambda _: np.array([20, 40]), STORE + r"meta/episode_ends ends at row 40, but data/action holds 35 rows" + HINT),
    "a data array of fewer rows": ("data/state", lambda values: values[:30], STORE + r"meta/episode_ends ends at row 35, but data/state holds 30 rows" + HINT),
    "episode ends as floats": ("meta/episode_ends", lambda ends: ends.astype(np.float64), STORE + r"meta/episode_ends holds float64 values of shape \(2,\), not the episodes' ends \(1-D integers\)" + HINT),
    # horizon 8, n_obs_steps 2, n_action_steps 4: a window takes 8 - 1 - 3 = 4 steps of its episode.
    "an episode shorter than a window": ("meta/episode_ends", lambda _: np.array([20, 23, 35]), STORE + r"episode 1 has 3 steps, fewer than the 4 of the shortest training window \(horizon 8 - n_obs_steps 2 - n_action_steps 4 \+ 2\)"),
}  # fmt: skip


@pytest.mark.parametrize("case", STORE_CASES)
def test_a_store_that_breaks_an_invariant_stops_training_in_one_line(project, case):
    name, change, message = STORE_CASES[case]
    rewrite(project, name, change)
    check_refused(train_main, TRAIN, project, message)
    assert not run_in(project, tiny_params()).scratch_dir.exists()  # stopped before anything was trained


def episodes(n: int = 2) -> list[dict]:
    rng = np.random.default_rng(1)
    return [
        synthetic_episode(rng, 20) | {"point_cloud": rng.normal(size=(20, 8, 3)).astype(np.float32)} for _ in range(n)
    ]


def with_value(k, key, index, value):
    def change(episodes):
        episodes[k][key][index] = value
        return episodes

    return change


def with_array(k, key, values):
    """Episode k's array `key` replaced by `values` (None: removed)."""

    def change(episodes):
        episodes[k] = {name: array for name, array in (episodes[k] | {key: values}).items() if array is not None}
        return episodes

    return change


WRITE_CASES = {
    "a NaN point": (with_value(1, "point_cloud", (7, 2, 0), np.nan), r"data/point_cloud holds a non-finite value \(nan\) at row 27 \(episode 1\)"),
    "an infinite action": (with_value(0, "action", (0, 3), np.inf), r"data/action holds a non-finite value \(inf\) at row 0 \(episode 0\)"),
    "an episode of no steps": (lambda episodes: [episodes[0], {key: values[:0] for key, values in episodes[1].items()}], r"meta/episode_ends does not increase strictly: episode 1 ends at 20, not after episode 0's end, 20"),
    "steps of another shape": (with_array(1, "state", np.zeros((20, 38), np.float32)), r"episode 1's state holds float32 steps of shape \(38,\), episode 0's float32 steps of shape \(39,\)"),
    "steps of another dtype": (with_array(1, "state", np.zeros((20, 39), np.float64)), r"episode 1's state holds float64 steps of shape \(39,\), episode 0's float32 steps of shape \(39,\)"),
    "an array missing": (with_array(1, "point_cloud", None), r"episode 1 holds action, agent_pos, state, episode 0 action, agent_pos, state, point_cloud"),
    "an array of other length": (with_array(1, "state", np.zeros((19, 39), np.float32)), r"episode 1 holds 19 steps of state but 20 actions"),
    "no episodes": (lambda episodes: [], r"no episodes to store"),
}  # fmt: skip


@pytest.mark.parametrize("case", WRITE_CASES)
def test_the_writer_refuses_a_store_that_would_break_an_invariant_and_keeps_the_old_one(tmp_path, case):
    change, message = WRITE_CASES[case]
    path = write_store(tmp_path / "task.zarr", episodes(), {"task": TASK})
    before = digest_tree(tmp_path)
    with pytest.raises(ValueError, match=f"^{re.escape(str(path))}: {message}$"):
        write_store(path, change(episodes()), {"task": TASK})
    assert digest_tree(tmp_path) == before


# --- Training that goes non-finite: stopped at the epoch's end, naming the first bad step; 4 steps an epoch here
# (windows 17 + 12 of the two episodes, batches of 8).


def diverging(params: dict) -> dict:
    dense = params["variants"]["dense-state"]
    return params | {"variants": params["variants"] | {"dense-state": dense | {"optim": dense["optim"] | {"lr": 1e30}}}}


def spoiled_at(step: int, loss: bool):
    """Policy.compute_loss with its `step`-th call (from 1) spoiled: a NaN loss, or (`loss` False) the same
    finite loss with a NaN gradient (0 times the infinite slope of sqrt at 0)."""
    real, calls = Policy.compute_loss, []

    def compute_loss(self, batch):
        value, logs = real(self, batch)
        calls.append(step)
        if len(calls) == step:
            weight = next(self.parameters())
            value = value * np.nan if loss else value + 0 * torch.sqrt((weight - weight.detach()).sum())
        return value, logs

    return compute_loss


SCRATCH = ".scratch/quick/dense-state/reach-v3/seed0"
NON_FINITE_CASES = {
    # lr 0 at step 1 (warm-up), weights of 1e29 after step 2, an overflowing forward pass at step 3.
    "a learning rate that diverges": (diverging, None, r"non-finite loss at epoch 1, step 3 \(the epoch's step 3 of 4\); nothing is published, and no state was saved before it", 0),
    "a NaN loss in the second epoch": (None, spoiled_at(7, loss=True), rf"non-finite loss at epoch 2, step 7 \(the epoch's step 3 of 4\); nothing is published, and {SCRATCH}/state\.pt holds epoch 1", 1),
    "a NaN gradient with a finite loss": (None, spoiled_at(6, loss=False), rf"non-finite gradient at epoch 2, step 6 \(the epoch's step 2 of 4\); nothing is published, and {SCRATCH}/state\.pt holds epoch 1", 1),
    # A bad gradient at an epoch's last step shows in no loss of that epoch.
    "a NaN gradient at an epoch's last step": (None, spoiled_at(4, loss=False), r"non-finite gradient at epoch 1, step 4 \(the epoch's step 4 of 4\); nothing is published, and no state was saved before it", 0),
}  # fmt: skip


@pytest.mark.parametrize("case", NON_FINITE_CASES)
def test_a_non_finite_loss_or_gradient_stops_training_at_its_epoch_and_keeps_the_state_before_it(
    project, monkeypatch, case
):
    edit, compute_loss, message, saved_epoch = NON_FINITE_CASES[case]
    if edit:
        (project / "params.yaml").write_text(json.dumps(edit(tiny_params(epochs=2))))
    if compute_loss:
        monkeypatch.setattr(Policy, "compute_loss", compute_loss)
    check_refused(train_main, TRAIN, project, "dense-state/reach-v3/seed0: " + message)
    # The scratch directory holds what was saved before the bad epoch, for inspection, and nothing after it.
    scratch = project / SCRATCH
    assert sorted(path.name for path in (scratch / "checkpoints").iterdir()) == [
        f"epoch_{epoch:05d}.safetensors" for epoch in range(1, saved_epoch + 1)
    ]
    assert (scratch / "state.pt").exists() == bool(saved_epoch)
    if saved_epoch:
        assert torch.load(scratch / "state.pt", weights_only=True)["epoch"] == saved_epoch


# --- Checkpoints of non-finite weights or statistics: refused before any environment exists.


def spoil_checkpoint(root: Path, epoch: int, pick) -> tuple[Path, str]:
    """Checkpoint `epoch` of the project's run with the first value of tensor pick(names) made NaN."""
    path = Path("runs/quick/dense-state/reach-v3/seed0/checkpoints") / f"epoch_{epoch:05d}.safetensors"
    with safe_open(root / path, framework="pt") as file:
        metadata = file.metadata()
    tensors = load_file(root / path)
    name = pick(sorted(tensors))
    tensors[name].view(-1)[0] = np.inf if name.startswith("normalizer.") else np.nan
    save_file(tensors, root / path, metadata=metadata)
    return path, name


def first_weight(names):
    return next(name for name in names if not name.startswith("normalizer."))


RETRAIN = r"; retrain the run \(`dvc repro train@quick-dense-state-reach-v3-0`\)"
EVALUATE_RUN = ["--variant", "dense-state", "--task", TASK, "--seed", "0"]
CHECKPOINT_CASES = {
    "a NaN weight in the last checkpoint": (2, first_weight, lambda path: EVALUATE_RUN, "the weight {name} holds a non-finite value" + RETRAIN),
    "an infinite normalizer statistic in the first": (1, lambda names: "normalizer.action_scale", lambda path: EVALUATE_RUN, "the normalizer statistic {name} holds a non-finite value" + RETRAIN),
    "a NaN weight in a checkpoint evaluated alone": (2, first_weight, lambda path: ["--checkpoint", str(path), "--task", TASK], "the weight {name} holds a non-finite value"),
}  # fmt: skip


@pytest.mark.parametrize("case", CHECKPOINT_CASES)
def test_a_checkpoint_of_non_finite_values_stops_evaluation_before_any_environment(project, monkeypatch, case):
    epoch, pick, args, message = CHECKPOINT_CASES[case]
    path, name = spoil_checkpoint(project, epoch, pick)
    monkeypatch.setattr(evaluate, "make_env", lambda *a, **k: pytest.fail("an environment was built"))
    check_refused(evaluate_main, args(path), project, re.escape(f"{path}: ") + message.format(name=re.escape(name)))


# --- Writes the system refuses, for real: a small tmpfs (a full disk; read-only), a folder without write
# permission. Each entry point runs in its own process, whose whole stderr is the one line.


@contextmanager
def tmpfs(path: Path, read_only: bool = False):
    path.mkdir(parents=True, exist_ok=True)
    options = "size=1m,ro" if read_only else "size=1m"
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True, text=True
    )
    if mounted.returncode:
        pytest.skip(
            f"a full or read-only disk is a small tmpfs here, and mounting one failed: {mounted.stderr.strip()}"
        )
    try:
        yield
    finally:
        subprocess.run(["umount", "--lazy", str(path)], check=True)


def fill(folder: Path, room: int) -> None:
    """Leave `room` bytes free on folder's file system."""
    stats = os.statvfs(folder)
    with open(folder / ".filler", "wb") as filler:
        os.posix_fallocate(filler.fileno(), 0, stats.f_bavail * stats.f_frsize - room)


def checkpoint_bytes(root: Path) -> int:
    return (root / "runs/quick/dense-state/reach-v3/seed0/checkpoints/epoch_00001.safetensors").stat().st_size


@contextmanager
def full_scratch(root: Path, room):
    with tmpfs(root / ".scratch/quick"):
        fill(root / ".scratch/quick", room(root))
        yield []


@contextmanager
def full_demos(root: Path):
    demos = root / "data/quick/demos"
    shutil.move(demos, root / "demos")
    with tmpfs(demos):
        shutil.copytree(root / "demos", demos, dirs_exist_ok=True)
        fill(demos, 32 << 10)  # the new store takes 160 kB
        yield []


@contextmanager
def read_only_scratch(root: Path):
    with tmpfs(root / ".scratch/quick", read_only=True):
        yield []


@contextmanager
def unwritable_run_folder(root: Path):
    """The run's folder of published outputs without write permission, which root has only without
    CAP_DAC_OVERRIDE (setpriv drops it)."""
    if os.geteuid() == 0 and not shutil.which("setpriv"):
        pytest.skip(
            "root writes whatever the permissions say; dropping its CAP_DAC_OVERRIDE needs setpriv (util-linux)"
        )
    folder = root / "runs/quick/dense-state/reach-v3/seed0"
    folder.chmod(0o555)
    try:
        yield ["setpriv", "--bounding-set=-dac_override,-dac_read_search"] if os.geteuid() == 0 else []
    finally:
        folder.chmod(0o755)


PROGRESS = re.compile(rf"({TASK}|dense-state/{TASK}/seed0): +\d+%\|")
DEMOS = ["-m", "densepolicy.demos", "--task", TASK, "--params", "params-demos.yaml"]
RESOURCE_CASES = {
    "a full disk at the training state": (lambda root: full_scratch(root, lambda root: checkpoint_bytes(root) + (64 << 10)), ["-m", "densepolicy.train", *TRAIN], rf"{SCRATCH}/state\.pt: no space left on device while writing the training state"),
    "a full disk at a checkpoint": (lambda root: full_scratch(root, lambda root: 4 << 10), ["-m", "densepolicy.train", *TRAIN], rf"{SCRATCH}/checkpoints/epoch_00001\.safetensors: no space left on device while writing the policy"),
    "a full disk at the demo store": (full_demos, DEMOS, r"data/quick/demos/reach-v3\.zarr: no space left on device while writing the demo store"),
    "a read-only scratch directory": (read_only_scratch, ["-m", "densepolicy.train", *TRAIN], rf"{SCRATCH}: read-only file system while writing the run's scratch directory"),
    "no permission in the run's folder": (unwritable_run_folder, ["-m", "densepolicy.train", *TRAIN], r"runs/quick/dense-state/reach-v3/seed0/checkpoints: permission denied while writing the checkpoints"),
}  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("case", RESOURCE_CASES)
def test_a_refused_write_stops_in_one_line_naming_the_file_and_leaves_no_temporary(project, case):
    condition, args, message = RESOURCE_CASES[case]
    # One demo of reach-v3 with small frames and clouds, as tests/test_demos.py makes them.
    demos = {"n_demos": 1, "max_attempts": 2, "episode_length": 200, "image_size": 16, "depth_size": 32, "n_points": 64}
    params = tiny_params(epochs=2)
    (project / "params-demos.yaml").write_text(json.dumps(params | {"demos": params["demos"] | demos}))
    environment = {**os.environ, "OMP_NUM_THREADS": "1", "TQDM_DISABLE": "1"}
    with condition(project) as prefix:
        before = outputs(project)
        done = subprocess.run(
            [*prefix, sys.executable, *args], cwd=project, env=environment, capture_output=True, text=True, timeout=300
        )
        # Progress bars, then the line: no traceback, and none of the lines zarr's pending writes printed at exit.
        *progress, last = [line for line in done.stderr.splitlines() if line]
        assert done.returncode != 0
        assert re.fullmatch(f"error: {message}", last) and all(PROGRESS.match(line) for line in progress), done.stderr
        assert outputs(project) == before
        assert not [path for path in project.rglob("*.tmp*")]
