"""Bad input as a new user gives it, tried on a clone: does each case stop in one line, before compute,
with nothing touched? And do the few things that must go on working still work?

    git clone . /tmp/trial && make -C /tmp/trial repro && .venv/bin/python scripts/bad-input-trial.py /tmp/trial
    .venv/bin/python scripts/bad-input-trial.py /tmp/trial --only lock store      the cases naming either word

Each case runs one entry point with the clone's venv, after an edit of the clone's params.yaml, of its
demo store or of a checkpoint (each restored after it), beside a process that holds a lock, or with
its writes made to fail. A bad input is reported OK when the command exits non-zero without a
traceback, its last line names what was wrong (the key, file or holder the case expects, where it
expects one), and the md5 of every file under results/, data/, runs/ and of dvc.lock is unchanged. A
case still running after 40 s (180 where the write that fails comes after the first epoch) has started
compute and is killed: it counts as accepted. A good input
(`works`) is OK when it exits 0 without a traceback. The cases are examples of classes (counts,
types, names, sections, files, flags, environment, rules across sections, YAML, stores, checkpoints,
concurrent writers, resources), not the ones tests/params/test_settings.py and tests/test_reliability.py
already hold; add your own. Names of the clone's runs come from its params.yaml: `{variant}`,
`{task}` and `{seed}` are the first run of its grid, `{image_variant}` its first image variant.

tests/test_bad_input_trial.py runs the cases marked `fast` (no DVC, no namespaces) on a tiny project.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import resource
import shutil
import signal
import string
import subprocess
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

DELETE = object()
TIMEOUT_S = 40
# A write that fails where the training state is saved comes after the first epoch, not before compute, so those
# cases may run longer before they count as accepted: on 2 cores beside two 2-D training runs and the test suite's
# workers, the ENOSPC case was still running at 40 s (25 December 2026).
FIRST_WRITE_TIMEOUT_S = 180
# A process that holds a lock file (densepolicy.writer_lock, as a running stage does) until it is killed.
HOLD = """\
import sys, time
from pathlib import Path
from densepolicy.writer_lock import exclusive
with exclusive(Path(sys.argv[1]), "the trial's holder"):
    print("held", flush=True)
    time.sleep(3600)
"""


@dataclass(frozen=True)
class Clone:
    """A project root to try cases on, and the names its params.yaml gives its first run."""

    root: Path
    python: Path
    names: dict[str, str]

    @classmethod
    def of(cls, root: Path, python: Path) -> Clone:
        params = yaml.safe_load((root / "params.yaml").read_text())
        train, scale = params["train"], params["scale"]
        variant, task, seed = train["variants"][0], train["tasks"][0], train["seeds"][0]
        run = f"{variant}/{task}/seed{seed}"
        images = [name for name, variant in params["variants"].items() if variant["modality"] == "image"]
        names = {
            "variant": variant, "task": task, "seed": str(seed), "scale": scale,
            "run": run,
            "checkpoint": f"runs/{scale}/{run}/checkpoints/epoch_{train['epochs']:05d}.safetensors",
            "store": f"data/{scale}/demos/{task}.zarr",
            "run_lock": f".scratch/locks/runs/{scale}/{run}.lock",
            "demos_lock": f".scratch/locks/demos/{scale}/{task}.lock",
            "sweep_lock": ".scratch/locks/sweep.lock",
        }  # fmt: skip
        if images:
            names["image_variant"] = images[0]
        return cls(root, python, names)

    def fill(self, text: str, extra: dict | None = None) -> str:
        return text.format(**self.names, **(extra or {}))


# ------------------------------------------------------------------------------------------ edits


def set_key(path: str, value) -> Callable[[str, Clone], str]:
    """A params edit: the key at the dotted path (names filled in) set to value (DELETE removes it)."""

    def edit(text: str, clone: Clone) -> str:
        params = yaml.safe_load(text)
        *parents, last = clone.fill(path).split(".")
        node = params
        for key in parents:
            node = node[key]
        if value is DELETE:
            del node[last]
        else:
            node[last] = value
        return yaml.safe_dump(params, sort_keys=False)

    return edit


def replace_params(text: str) -> Callable[[str, Clone], str]:
    return lambda original, clone: text


def add_params(change: Callable[[dict], dict]) -> Callable[[str, Clone], str]:
    return lambda text, clone: yaml.safe_dump(change(yaml.safe_load(text)), sort_keys=False)


def without_extra_grid(params: dict) -> dict:
    """The settings take no extra grid as none (`train.extra_variants` is optional); dvc.yaml's matrices read it."""
    return params | {"train": {key: value for key, value in params["train"].items() if not key.startswith("extra_")}}


def written_twice(section: str, line: str) -> Callable[[str, Clone], str]:
    """A params edit PyYAML accepts, the last value winning: `line` written again at the top of `section`."""

    def edit(text: str, clone: Clone) -> str:
        header = re.search(rf"^{section}:\n", text, re.MULTILINE)
        return text[: header.end()] + f"  {line}\n" + text[header.end() :]

    return edit


# ------------------------------------------------------------------------------------------ setups


@contextmanager
def holding(lock: str, clone: Clone, killed: bool = False) -> Iterator[dict]:
    """A process of the clone's venv holding `lock` (names filled in): {holder: its pid}. killed: it is
    killed with SIGKILL before the case runs, its name left in the lock file."""
    path = clone.root / clone.fill(lock)
    process = subprocess.Popen(
        [str(clone.python), "-c", HOLD, str(path)], cwd=clone.root, stdout=subprocess.PIPE, text=True
    )
    try:
        if process.stdout.readline() != "held\n":
            raise RuntimeError(f"the holder of {path} did not take it")
        if killed:
            process.send_signal(signal.SIGKILL)
            process.wait()
        yield {"holder": str(process.pid)}
    finally:
        process.kill()
        process.wait()


def holder_of(lock: str, killed: bool = False) -> Callable[[Clone], contextmanager]:
    return lambda clone: holding(lock, clone, killed)


@contextmanager
def restored(path: Path) -> Iterator[None]:
    """`path` (a file or folder) as it was before the block, whatever the block did to it."""
    with tempfile.TemporaryDirectory() as scratch:
        backup = Path(scratch) / path.name
        (shutil.copytree if path.is_dir() else shutil.copy2)(path, backup)
        try:
            yield
        finally:
            if path.is_dir():
                shutil.rmtree(path)
            else:
                path.unlink(missing_ok=True)
            (shutil.copytree if backup.is_dir() else shutil.copy2)(backup, path)


def overlay(text: str) -> Callable[[Clone], contextmanager]:
    """A context with params-overlay.yaml (`text`, names filled in) written beside params.yaml, then removed."""

    @contextmanager
    def setup(clone: Clone) -> Iterator[dict]:
        path = clone.root / "params-overlay.yaml"
        path.write_text(clone.fill(text))
        try:
            yield {}
        finally:
            path.unlink(missing_ok=True)

    return setup


def with_variant(name: str) -> Callable[[str, Clone], str]:
    """A params edit: the first variant copied under `name`, and trained in its place."""

    def edit(text: str, clone: Clone) -> str:
        params = yaml.safe_load(text)
        params["variants"][name] = params["variants"][clone.names["variant"]]
        params["train"]["variants"] = [name]
        return yaml.safe_dump(params, sort_keys=False)

    return edit


def store_edit(change: Callable[[dict[str, np.ndarray]], None]) -> Callable[[Clone], contextmanager]:
    """The clone's demo store with `change` applied to its arrays in place, and a manifest that agrees:
    what a hash cannot see (densepolicy.store's manifest: shape, dtype and SHA-256 per array)."""

    @contextmanager
    def setup(clone: Clone) -> Iterator[dict]:
        import zarr

        store = clone.root / clone.fill("{store}")
        with restored(store):
            group = zarr.open_group(store, mode="r+")
            manifest = dict(group.attrs["manifest"])
            arrays = {name: group[name][:] for name in manifest["arrays"]}
            change(arrays)
            for name, values in arrays.items():
                group[name][:] = values
                manifest["arrays"][name]["sha256"] = hashlib.sha256(np.ascontiguousarray(values).tobytes()).hexdigest()
            group.attrs["manifest"] = manifest
            yield {}

    return setup


def first_value(name: str, value) -> Callable[[dict[str, np.ndarray]], None]:
    def change(arrays: dict[str, np.ndarray]) -> None:
        arrays[name].reshape(-1)[0] = value

    return change


def swap_first_episodes(arrays: dict[str, np.ndarray]) -> None:
    ends = arrays["meta/episode_ends"]
    ends[0], ends[1] = ends[1], ends[0]  # still ending at the row count


def short_first_episode(arrays: dict[str, np.ndarray]) -> None:
    arrays["meta/episode_ends"][0] = 1  # episode 0 one step long, the next one the longer


def edited_checkpoint(change: Callable[[dict[str, np.ndarray]], None]) -> Callable[[Clone], contextmanager]:
    """The run's last checkpoint with its tensors changed in place by `change`, its metadata (the policy's
    config) kept, restored afterwards."""

    @contextmanager
    def setup(clone: Clone) -> Iterator[dict]:
        from safetensors import safe_open
        from safetensors.numpy import load_file, save_file

        path = clone.root / clone.fill("{checkpoint}")
        with restored(path):
            with safe_open(path, "np") as saved:
                metadata = saved.metadata()
            tensors = load_file(path)
            change(tensors)
            save_file(tensors, path, metadata)
            yield {}

    return setup


def checkpoint_edit(which: str, value: float) -> Callable[[Clone], contextmanager]:
    """One value of the first float tensor whose name holds `which` set to `value`."""

    def change(tensors: dict[str, np.ndarray]) -> None:
        name = next(name for name in sorted(tensors) if which in name and tensors[name].dtype.kind == "f")
        tensors[name] = tensors[name].copy()
        tensors[name].reshape(-1)[0] = value

    return edited_checkpoint(change)


def checkpoint_without(which: str) -> Callable[[Clone], contextmanager]:
    """The first tensor whose name holds `which` left out."""
    return edited_checkpoint(lambda tensors: tensors.pop(next(name for name in sorted(tensors) if which in name)))


def file_in_place_of(folder: str) -> Callable[[Clone], contextmanager]:
    """The folder `folder` (names filled in) replaced by a file, restored afterwards."""

    @contextmanager
    def setup(clone: Clone) -> Iterator[dict]:
        path = clone.root / clone.fill(folder)
        path.mkdir(parents=True, exist_ok=True)
        with restored(path):
            shutil.rmtree(path)
            path.write_text("a file where a folder goes\n")
            yield {}

    return setup


def dangling_link(target: str) -> Callable[[Clone], contextmanager]:
    """`target` (names filled in) replaced by a symbolic link to nothing, restored afterwards."""

    @contextmanager
    def setup(clone: Clone) -> Iterator[dict]:
        path = clone.root / clone.fill(target)
        path.parent.mkdir(parents=True, exist_ok=True)
        existed = path.exists()
        if not existed:
            path.mkdir()
        with restored(path):
            shutil.rmtree(path) if path.is_dir() else path.unlink()
            path.symlink_to(clone.root / ".dvc" / "cache" / "gone")
            yield {}
        if not existed:
            shutil.rmtree(path)

    return setup


def stray_checkpoint_file(name: str) -> Callable[[Clone], contextmanager]:
    """A file `name` among the run's checkpoints, removed afterwards."""

    @contextmanager
    def setup(clone: Clone) -> Iterator[dict]:
        path = (clone.root / clone.fill("{checkpoint}")).parent / name
        path.write_text("left here by hand\n")
        try:
            yield {}
        finally:
            path.unlink(missing_ok=True)

    return setup


def edited_file(relative: str, change: Callable[[str], str]) -> Callable[[Clone], contextmanager]:
    """The text file `relative` (names filled in) changed by `change`, or moved away where `change` is None;
    restored afterwards."""

    @contextmanager
    def setup(clone: Clone) -> Iterator[dict]:
        path = clone.root / clone.fill(relative)
        with restored(path):
            path.unlink() if change is None else path.write_text(change(path.read_text()))
            yield {}

    return setup


def another_training(log: str) -> str:
    """A training log as another training of the run writes it: its first loss otherwise."""
    return log.replace('"loss": ', '"loss": 1', 1)


def namespaces_work() -> bool:
    try:
        return subprocess.run(["unshare", "-Urm", "true"], capture_output=True).returncode == 0
    except FileNotFoundError:
        return False


def on_full_scratch(args: list[str]) -> list[str]:
    """The command in a mount namespace of its own where .scratch/ is a 64 kB tmpfs: its first checkpoint
    or training state runs out of space (ENOSPC), as on a full disk; nothing outside sees the mount."""
    mount = 'mkdir -p .scratch && mount -t tmpfs -o size=64k trial-full-disk .scratch && exec "$@"'
    return ["unshare", "-Urm", "sh", "-c", mount, "sh", *args]


# ------------------------------------------------------------------------------------------ cases


def train(variant: str = "{variant}", task: str = "{task}", seed: str = "{seed}") -> list[str]:
    return ["-m", "densepolicy.train", "--variant", variant, "--task", task, "--seed", seed]


def evaluate(checkpoint: str = "{checkpoint}", task: str = "{task}", *flags: str) -> list[str]:
    return ["-m", "densepolicy.evaluate", "--checkpoint", checkpoint, "--task", task, *flags]


TRAIN = train()
EVALUATE_RUN = ["-m", "densepolicy.evaluate", "--variant", "{variant}", "--task", "{task}", "--seed", "{seed}"]
DEMOS = ["-m", "densepolicy.demos", "--task", "{task}"]
AGGREGATE = ["-m", "densepolicy.aggregate"]


@dataclass(frozen=True)
class Case:
    name: str
    args: list[str]
    """The entry point's arguments after the clone's python, names filled in."""
    edit: Callable[[str, Clone], str] | None = None
    """params.yaml's text -> the edited text."""
    setup: Callable[[Clone], contextmanager] | None = None
    """A context around the command (a lock holder, an edited store), yielding names for `expect`."""
    expect: str | None = None
    """What the last line must hold (names filled in), besides a non-zero exit."""
    env: dict[str, str] = field(default_factory=dict)
    wrap: Callable[[list[str]], list[str]] | None = None
    """The command run inside another (a namespace)."""
    file_size_limit: int | None = None
    """RLIMIT_FSIZE of the command, bytes: a write past it fails (EFBIG)."""
    timeout_s: float = TIMEOUT_S
    """How long the command may run before it counts as having started compute, and so as accepted."""
    works: bool = False
    """A good input: it must exit 0."""
    fast: bool = False
    """In the subset that tests/test_bad_input_trial.py runs on a tiny project (no DVC repository there):
    one or two of each class."""


CASES = [
    # Counts, types, ranges, sections.
    Case("train.epochs: 0", TRAIN, set_key("train.epochs", 0), expect="train.epochs", fast=True),
    Case("train.epochs: 'ten'", TRAIN, set_key("train.epochs", "ten"), expect="train.epochs"),
    Case("train.batch_size: -4", TRAIN, set_key("train.batch_size", -4), expect="train.batch_size"),
    Case("train.tasks: an unknown task", TRAIN, set_key("train.tasks", ["no-such-task-v3"]), expect="train.tasks"),
    Case("train.variants: an unknown variant", TRAIN, set_key("train.variants", ["missing"]), expect="train.variants"),
    Case("train.seeds: [-1]", TRAIN, set_key("train.seeds", [-1]), expect="train.seeds"),
    Case("train.seeds: [0, 0]", TRAIN, set_key("train.seeds", [0, 0]), expect="train.seeds"),
    Case("train.seeds: [4294967296], past numpy's seeds", TRAIN, set_key("train.seeds", [2**32]), expect="train.seeds"),
    Case("demos.stop_at_success with success_steps 5", DEMOS, set_key("demos.success_steps", 5),
         expect="demos.success_steps"),
    # Names that become folders and stage names, and profiles that would write over another's.
    Case("a variant named a/b", train("a/b"), with_variant("a/b"), expect="variants.a/b", fast=True),
    Case("a variant named ..", train(".."), with_variant(".."), expect="variants...", fast=True),
    Case("an overlay without its own scale", [*TRAIN, "--params", "params-overlay.yaml"],
         setup=overlay("extends: params.yaml\ntrain: {{epochs: 3}}\n"), expect="overwrite", fast=True),
    Case("train.seeds: a mapping", TRAIN, set_key("train.seeds", {"a": 1}), expect="train.seeds", fast=True),
    Case("train.precision: fp16", TRAIN, set_key("train.precision", "fp16"), expect="train.precision"),
    Case("train.threads: 0", TRAIN, set_key("train.threads", 0), expect="train.threads"),
    Case("train.save_every_min: -1", TRAIN, set_key("train.save_every_min", -1), expect="train.save_every_min"),
    Case("train: section deleted", TRAIN, set_key("train", DELETE), expect="train"),
    Case("evaluate.episode_length: 0", TRAIN, set_key("evaluate.episode_length", 0), expect="evaluate.episode_length"),
    Case("evaluate.workers: 0", TRAIN, set_key("evaluate.workers", 0), expect="evaluate.workers"),
    Case("demos.n_points: 0", TRAIN, set_key("demos.n_points", 0), expect="demos.n_points"),
    Case("demos.image_size: 0", TRAIN, set_key("demos.image_size", 0), expect="demos.image_size"),
    Case("demos.crop_box: one corner", TRAIN, set_key("demos.crop_box", [[0, 0, 0]]), expect="demos.crop_box"),
    Case("policy.horizon: 1", TRAIN, set_key("policy.horizon", 1), expect="horizon"),
    Case("policy.n_obs_steps: 0", TRAIN, set_key("policy.n_obs_steps", 0), expect="n_obs_steps"),
    Case("policy.condition: sideways", TRAIN, set_key("policy.condition", "sideways"), expect="condition"),
    Case("variants.<v>.optim.lr: abc", TRAIN, set_key("variants.{variant}.optim.lr", "abc"), expect="optim.lr"),
    Case("variants.<v>.head.n_heads: 3", TRAIN, set_key("variants.{variant}.head.n_heads", 3), expect="n_heads"),
    Case("variants.<v>.method: magic", TRAIN, set_key("variants.{variant}.method", "magic"), expect="method"),
    Case("sweep.mem_gb: -1", TRAIN, set_key("sweep.mem_gb", -1), expect="sweep.mem_gb"),
    Case("latency.heads: an unknown head", TRAIN, set_key("latency.heads", ["nonexistent"]), expect="latency.heads"),
    Case("an unknown section", TRAIN, add_params(lambda params: params | {"traing": {"epochs": 3}}), expect="traing",
         fast=True),
    # Rules across sections: checked when the settings are parsed, whichever entry point comes first.
    Case("variants.<image>.encoder.crop_size: 200", train("{image_variant}"),
         set_key("variants.{image_variant}.encoder.crop_size", 200), expect="crop_size"),
    Case("demos.image_size smaller than the crop, on demos", DEMOS, set_key("demos.image_size", 8),
         expect="variants.{image_variant}.encoder.crop_size", fast=True),
    Case("demos.camera: an unknown camera, on train", TRAIN, set_key("demos.camera", "nowhere"), expect="demos.camera",
         fast=True),
    Case("demos.camera: an unknown camera, on demos", DEMOS, set_key("demos.camera", "nowhere"), expect="demos.camera"),
    Case("adroit.adroit-door.camera: MetaWorld's", TRAIN, set_key("adroit.adroit-door.camera", "corner2"),
         expect="adroit.adroit-door.camera"),
    Case("demos.depth_size: 8, fewer pixels than points", TRAIN, set_key("demos.depth_size", 8),
         expect="demos.n_points"),
    Case("demos.max_attempts below n_demos", DEMOS, set_key("demos.max_attempts", 1), expect="demos.max_attempts"),
    Case("demos.episode_length: 2, shorter than a window", TRAIN, set_key("demos.episode_length", 2),
         expect="demos.episode_length", fast=True),
    Case("variants.<image>.encoder.cameras: [front]", TRAIN,
         set_key("variants.{image_variant}.encoder.cameras", ["front"]), expect="encoder.cameras"),
    # YAML: the file itself.
    Case("params.yaml empty", TRAIN, replace_params("")),
    Case("params.yaml not YAML", TRAIN, replace_params("train: [unclosed\n"), fast=True),
    Case("params.yaml a list", TRAIN, replace_params("- train\n- demos\n")),
    Case("train.epochs written twice", TRAIN, written_twice("train", "epochs: 1"), expect="written twice", fast=True),
    Case("a section written twice", TRAIN, lambda text, clone: text + "\ntrain:\n  epochs: 1\n",
         expect="written twice"),
    Case("epochs under evaluate, a key of train", TRAIN, set_key("evaluate.epochs", 3), expect="is a key of train",
         fast=True),
    Case("crop_size under demos, a key of an encoder", TRAIN, set_key("demos.crop_size", 40), expect="demos.crop_size"),
    # Flags.
    Case("train --seed 99, not in the grid", train(seed="99"), expect="99"),
    Case("train --seed abc", train(seed="abc"), expect="--seed"),
    Case("train --seed -1", train(seed="-1"), expect="--seed", fast=True),
    Case("evaluate --seed 4294967296", [*EVALUATE_RUN[:-1], str(2**32)], expect="--seed"),
    Case("train --variant nope", train(variant="nope"), expect="nope"),
    Case("train --task nope-v3", train(task="nope-v3"), expect="nope-v3", fast=True),
    Case("train --params a missing file", [*TRAIN, "--params", "nope.yaml"], expect="nope.yaml"),
    Case("train --epochs 3, not a flag", [*TRAIN, "--epochs", "3"], expect="--epochs"),
    Case("evaluate --checkpoint a missing file", evaluate("missing.safetensors"), expect="missing.safetensors"),
    Case("evaluate --checkpoint a YAML file", evaluate("params.yaml"), expect="params.yaml", fast=True),
    Case("evaluate --episodes -3", evaluate("{checkpoint}", "{task}", "--episodes", "-3"), expect="--episodes"),
    Case("evaluate a policy on Adroit Door", evaluate("{checkpoint}", "adroit-door")),
    Case("evaluate a run without --seed", ["-m", "densepolicy.evaluate", "--variant", "{variant}", "--task", "{task}"]),
    Case("evaluate a run that was never trained", [*EVALUATE_RUN[:-1], "7"], expect="no checkpoints"),
    Case("demos --task nope", ["-m", "densepolicy.demos", "--task", "nope"], expect="nope"),
    Case("MUJOCO_GL=nonsense demos", DEMOS, env={"MUJOCO_GL": "nonsense"}, expect="MUJOCO_GL"),
    Case("render an unknown notebook", ["-m", "densepolicy.render", "nope"], expect="nope"),
    Case("bench evaluate --episodes 0", ["-m", "densepolicy.cost.bench", "evaluate", "--episodes", "0"],
         expect="--episodes"),
    Case("bench train --params a missing file", ["-m", "densepolicy.cost.bench", "train", "--params", "nope.yaml"],
         expect="nope.yaml"),
    Case("sweep -j 0", ["-m", "densepolicy.sweep", "-j", "0", "--dry-run"], expect="-j", fast=True),
    Case("sweep --mem-gb 0", ["-m", "densepolicy.sweep", "--mem-gb", "0", "--dry-run"], expect="--mem-gb"),
    # Stores: a manifest that agrees with the bytes, bytes that do not make a store.
    Case("a NaN in the store's actions", TRAIN, setup=store_edit(first_value("data/action", np.nan)),
         expect="non-finite", fast=True),
    Case("an infinity in the store's agent_pos", TRAIN, setup=store_edit(first_value("data/agent_pos", np.inf)),
         expect="non-finite"),
    Case("episode_ends not increasing", TRAIN, setup=store_edit(swap_first_episodes), expect="episode_ends",
         fast=True),
    Case("an episode shorter than a training window", TRAIN, setup=store_edit(short_first_episode), expect="episode",
         fast=True),
    Case("a store made with another crop box", TRAIN, set_key("demos.crop_box", [[-0.5, 0.2, 0.01], [0.6, 1.0, 0.6]]),
         expect="made with demos.crop_box"),
    Case("a store made with fewer demos", TRAIN, set_key("demos.n_demos", 9), expect="made with demos.n_demos"),
    # Checkpoints: bytes that load, values that cannot act.
    Case("a NaN weight in the run's checkpoint", EVALUATE_RUN, setup=checkpoint_edit("weight", np.nan),
         expect="non-finite", fast=True),
    Case("an infinite normalizer statistic in the checkpoint", EVALUATE_RUN,
         setup=checkpoint_edit("normalizer", np.inf), expect="non-finite"),
    Case("a checkpoint whose header makes a tensor it lacks", EVALUATE_RUN, setup=checkpoint_without("weight"),
         expect="which the file does not hold", fast=True),
    Case("a stray file among the run's checkpoints", EVALUATE_RUN, setup=stray_checkpoint_file("notes.txt"),
         expect="notes.txt", fast=True),
    Case("evaluate --checkpoint with a NaN weight", evaluate("{checkpoint}", "{task}", "--episodes", "1"),
         setup=checkpoint_edit("weight", np.nan), expect="non-finite"),
    Case("a checkpoint changed in place to other finite values", EVALUATE_RUN, setup=checkpoint_edit("weight", 0.5),
         expect="dvc.lock records for train@"),
    # Evaluations and notebook inputs: what a later stage reads.
    Case("the evaluation dvc.lock records, beside the log of a later training", AGGREGATE,
         setup=edited_file("results/{scale}/runs/{run}/train_log.jsonl", another_training),
         expect="trained again since"),
    Case("a table without a column its notebook reads", ["-m", "densepolicy.render", "table_sim"],
         setup=edited_file("results/{scale}/table_sim.csv", lambda text: text.replace("top5_std", "top5_sd", 1)),
         expect="lacks the column top5_std"),
    Case("a notebook that is missing", ["-m", "densepolicy.render", "fig_ablation"],
         setup=edited_file("notebooks/fig_ablation.ipynb", None), expect="fig_ablation.ipynb: missing"),
    # Two writers of one output.
    Case("train while another process trains the run", TRAIN, setup=holder_of("{run_lock}"), expect="pid {holder}",
         fast=True),
    Case("evaluate while another process trains the run", EVALUATE_RUN, setup=holder_of("{run_lock}"),
         expect="pid {holder}"),
    Case("demos while another process makes the store", DEMOS, setup=holder_of("{demos_lock}"), expect="pid {holder}",
         fast=True),
    Case("train's extra grid deleted, on sweep", ["-m", "densepolicy.sweep", "--dry-run"],
         add_params(without_extra_grid), expect="train.extra_variants"),
    Case("sweep while another sweep runs", ["-m", "densepolicy.sweep", "--allow-missing"],
         setup=holder_of("{sweep_lock}"), expect="pid {holder}"),
    # Resources: writes that fail where the training state is saved (the first test point comes at once).
    Case("a full disk under .scratch (ENOSPC)", TRAIN, set_key("train.eval_every", 1), wrap=on_full_scratch,
         expect="space", timeout_s=FIRST_WRITE_TIMEOUT_S, fast=True),
    Case("the run's results folder is a file", TRAIN, setup=file_in_place_of("results/{scale}/runs/{run}"),
         expect="a file stands where a folder", fast=True),
    Case("a dangling symbolic link at the demo store", DEMOS, setup=dangling_link("{store}"), expect="symbolic link",
         fast=True),
    Case("a file-size limit (EFBIG, ulimit -f 16 kB)", TRAIN, set_key("train.eval_every", 1),
         file_size_limit=16 * 1024, expect="large", timeout_s=FIRST_WRITE_TIMEOUT_S, fast=True),
    # Good inputs, which must go on working.
    Case("evaluate --checkpoint beside the run's training (a reader)",
         evaluate("{checkpoint}", "{task}", "--episodes", "1"), setup=holder_of("{run_lock}"), works=True, fast=True),
    Case("demos --figure after the store's holder was killed (kill -9)", [*DEMOS, "--figure"],
         setup=holder_of("{demos_lock}", killed=True), works=True, fast=True),
    Case("sweep --dry-run beside another sweep", ["-m", "densepolicy.sweep", "--allow-missing", "--dry-run"],
         setup=holder_of("{sweep_lock}"), works=True),
]  # fmt: skip


# ------------------------------------------------------------------------------------------ running


@dataclass(frozen=True)
class Outcome:
    case: Case
    ok: bool | None
    """None: not run here (a name or tool the clone lacks)."""
    code: int | None
    touched: list[str]
    last: str

    def line(self) -> str:
        if self.ok is None:
            return f"SKIP {self.case.name}: {self.last}"
        verdict = "OK  " if self.ok else "BAD "
        return f"{verdict}{self.case.name}: exit {self.code}, {len(self.touched)} files touched\n    {self.last[:200]}"


def digest(root: Path) -> dict[str, str]:
    """md5 of every committed or DVC-tracked output: what 'nothing touched' compares."""
    files = [p for top in ("results", "data", "runs") for p in sorted((root / top).rglob("*")) if p.is_file()]
    files += [root / "dvc.lock"] if (root / "dvc.lock").is_file() else []
    return {str(p.relative_to(root)): hashlib.md5(p.read_bytes()).hexdigest() for p in files}


def missing_names(case: Case, clone: Clone) -> list[str]:
    texts = [*case.args, case.expect or ""]
    wanted = {name for text in texts for _, name, _, _ in string.Formatter().parse(text) if name}
    return sorted(wanted - clone.names.keys() - {"holder"})


def run_case(case: Case, clone: Clone) -> Outcome:
    """Run one case on the clone; params.yaml and what its setup changed are restored after it."""
    if missing := missing_names(case, clone):
        return Outcome(case, None, None, [], f"the clone's params.yaml has no {', '.join(missing)}")
    if case.wrap is not None and not namespaces_work():
        return Outcome(case, None, None, [], "no unprivileged mount namespaces here (`unshare -Urm` failed)")
    params = clone.root / "params.yaml"
    original = params.read_text()
    setup = case.setup(clone) if case.setup else _nothing()
    try:
        if case.edit is not None:
            params.write_text(case.edit(original, clone))
        with setup as extra:
            before = digest(clone.root)
            args = [str(clone.python), *(clone.fill(arg) for arg in case.args)]
            limit = case.file_size_limit
            try:
                done = subprocess.run(
                    case.wrap(args) if case.wrap else args, cwd=clone.root, capture_output=True, text=True,
                    timeout=case.timeout_s, env=_env(clone, case.env),
                    preexec_fn=(lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))) if limit else None,
                )  # fmt: skip
                code, output = done.returncode, (done.stderr.strip() or done.stdout.strip())
            except subprocess.TimeoutExpired:
                code, output = None, f"still running after {case.timeout_s:g} s: compute started"
            after = digest(clone.root)
    finally:
        params.write_text(original)
    touched = sorted(key for key in before.keys() | after.keys() if before.get(key) != after.get(key))
    last = output.splitlines()[-1] if output else "(no output)"
    clean = "Traceback" not in output
    if case.works:
        ok = code == 0 and clean
    else:
        named = case.expect is None or clone.fill(case.expect, extra).lower() in last.lower()
        ok = code not in (None, 0) and clean and named and not touched
    return Outcome(case, ok, code, touched, last)


@contextmanager
def _nothing() -> Iterator[dict]:
    yield {}


def _env(clone: Clone, extra: dict[str, str]) -> dict[str, str]:
    return {**os.environ, "PATH": f"{clone.python.parent}{os.pathsep}{os.environ['PATH']}", **extra}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("clone", type=Path, help="a clone of this repository with its own .venv, after `make repro`")
    parser.add_argument("--python", type=Path, help="the interpreter to run the cases with (default: the clone's venv)")
    parser.add_argument("--only", nargs="+", metavar="WORD", help="only the cases whose name holds one of the words")
    args = parser.parse_args()
    root = args.clone.resolve()
    python = args.python or root / ".venv" / "bin" / "python"
    if not python.is_file() or not (root / "params.yaml").is_file():
        raise SystemExit(f"error: {root}: expected a clone with .venv/bin/python and params.yaml (`make repro` there)")
    clone = Clone.of(root, python)
    cases = [case for case in CASES if not args.only or any(word in case.name for word in args.only)]
    outcomes = []
    for case in cases:
        outcomes.append(run_case(case, clone))
        print(outcomes[-1].line(), flush=True)
    bad = [outcome for outcome in outcomes if not outcome.case.works and outcome.ok is not None]
    good = [outcome for outcome in outcomes if outcome.case.works and outcome.ok is not None]
    skipped = len(outcomes) - len(bad) - len(good)
    print(
        f"{sum(o.ok for o in bad)} of {len(bad)} bad inputs stopped cleanly with nothing touched; "
        f"{sum(o.ok for o in good)} of {len(good)} good ones worked" + (f"; {skipped} skipped" if skipped else "")
    )


if __name__ == "__main__":
    main()
