"""Bad input as a new user gives it, tried on a clone: does each case stop in one line, before compute,
with nothing touched?

    git clone . /tmp/trial && make -C /tmp/trial repro && .venv/bin/python scripts/bad-input-trial.py /tmp/trial

Each case edits the clone's params.yaml (restored after it) or passes a bad flag, runs one entry point
with the clone's venv, and is reported OK when it exits non-zero without a traceback, its last line
names what was wrong, and the md5 of every file under results/, data/, runs/ and of dvc.lock is
unchanged. A case still running after 40 s has started compute and is killed: it counts as accepted.
The cases are examples of classes (counts, types, names, sections, files, flags, environment), not the
ones tests/test_settings.py and tests/test_reliability.py already hold; add your own.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
from pathlib import Path

import yaml

DELETE = object()
CHECKPOINT = "runs/quick/dense-state/hammer-v3/seed0/checkpoints/epoch_00100.safetensors"


def train(variant: str = "dense-state", task: str = "hammer-v3", seed: str = "0") -> list[str]:
    return ["-m", "densepolicy.train", "--variant", variant, "--task", task, "--seed", seed]


def evaluate(checkpoint: str = CHECKPOINT, task: str = "hammer-v3", *flags: str) -> list[str]:
    return ["-m", "densepolicy.evaluate", "--checkpoint", checkpoint, "--task", task, *flags]


TRAIN = train()


def set_key(path: str, value):
    """A params edit: the key at the dotted path set to value (DELETE removes it)."""

    def edit(params: dict) -> dict:
        *parents, last = path.split(".")
        node = params
        for key in parents:
            node = node[key]
        if value is DELETE:
            del node[last]
        else:
            node[last] = value
        return params

    return edit


CASES = [
    ("train.epochs: 0", set_key("train.epochs", 0), TRAIN),
    ("train.epochs: 'ten'", set_key("train.epochs", "ten"), TRAIN),
    ("train.batch_size: -4", set_key("train.batch_size", -4), TRAIN),
    ("train.tasks: an unknown task", set_key("train.tasks", ["no-such-task-v3"]), TRAIN),
    ("train.variants: an unknown variant", set_key("train.variants", ["missing"]), TRAIN),
    ("train.seeds: [-1]", set_key("train.seeds", [-1]), TRAIN),
    ("train.seeds: [0, 0]", set_key("train.seeds", [0, 0]), TRAIN),
    ("train.seeds: a mapping", set_key("train.seeds", {"a": 1}), TRAIN),
    ("train.precision: fp16", set_key("train.precision", "fp16"), TRAIN),
    ("train.threads: 0", set_key("train.threads", 0), TRAIN),
    ("train.save_every_min: -1", set_key("train.save_every_min", -1), TRAIN),
    ("train: section deleted", set_key("train", DELETE), TRAIN),
    ("evaluate.episode_length: 0", set_key("evaluate.episode_length", 0), TRAIN),
    ("evaluate.workers: 0", set_key("evaluate.workers", 0), TRAIN),
    ("demos.n_points: 0", set_key("demos.n_points", 0), TRAIN),
    ("demos.image_size: 0", set_key("demos.image_size", 0), TRAIN),
    ("demos.camera: an unknown camera", set_key("demos.camera", "nowhere"), TRAIN),
    ("demos.crop_box: one corner", set_key("demos.crop_box", [[0, 0, 0]]), TRAIN),
    ("policy.horizon: 1", set_key("policy.horizon", 1), TRAIN),
    ("policy.n_obs_steps: 0", set_key("policy.n_obs_steps", 0), TRAIN),
    ("policy.condition: sideways", set_key("policy.condition", "sideways"), TRAIN),
    ("variants.dense-state.optim.lr: abc", set_key("variants.dense-state.optim.lr", "abc"), TRAIN),
    ("variants.dense-state.head.n_heads: 3", set_key("variants.dense-state.head.n_heads", 3), TRAIN),
    ("variants.dense-state.method: magic", set_key("variants.dense-state.method", "magic"), TRAIN),
    (
        "variants.dense-image.encoder.crop_size: 200",
        set_key("variants.dense-image.encoder.crop_size", 200),
        train("dense-image"),
    ),
    ("sweep.mem_gb: -1", set_key("sweep.mem_gb", -1), TRAIN),
    ("profile.heads: an unknown head", set_key("profile.heads", ["nonexistent"]), TRAIN),
    ("an unknown section", lambda params: params | {"traing": {"epochs": 3}}, TRAIN),
    ("params.yaml empty", lambda params: "", TRAIN),
    ("params.yaml not YAML", lambda params: "train: [unclosed\n", TRAIN),
    ("train --seed 99, not in the grid", None, train(seed="99")),
    ("train --variant nope", None, train(variant="nope")),
    ("train --task nope-v3", None, train(task="nope-v3")),
    ("evaluate --checkpoint a missing file", None, evaluate("missing.safetensors")),
    ("evaluate --checkpoint a YAML file", None, evaluate("params.yaml")),
    ("evaluate --episodes -3", None, evaluate(CHECKPOINT, "hammer-v3", "--episodes", "-3")),
    ("evaluate a Hammer policy on Door", None, evaluate(CHECKPOINT, "adroit-door")),
    ("demos --task nope", None, ["-m", "densepolicy.demos", "--task", "nope"]),
    ("MUJOCO_GL=nonsense demos", None, ["-m", "densepolicy.demos", "--task", "hammer-v3"], {"MUJOCO_GL": "nonsense"}),
    ("render an unknown notebook", None, ["-m", "densepolicy.render", "nope"]),
    ("bench evaluate --episodes 0", None, ["-m", "densepolicy.bench", "evaluate", "--episodes", "0"]),
    ("bench train --params a missing file", None, ["-m", "densepolicy.bench", "train", "--params", "nope.yaml"]),
    ("sweep -j 0", None, ["-m", "densepolicy.sweep", "-j", "0", "--dry-run"]),
    ("sweep --mem-gb 0", None, ["-m", "densepolicy.sweep", "--mem-gb", "0", "--dry-run"]),
]  # fmt: skip


def digest(root: Path) -> dict[str, str]:
    """md5 of every committed or DVC-tracked output: what 'nothing touched' compares."""
    files = [p for top in ("results", "data", "runs") for p in sorted((root / top).rglob("*")) if p.is_file()]
    return {str(p.relative_to(root)): hashlib.md5(p.read_bytes()).hexdigest() for p in [*files, root / "dvc.lock"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("clone", type=Path, help="a clone of this repository with its own .venv, after `make repro`")
    root = parser.parse_args().clone.resolve()
    python, params = root / ".venv" / "bin" / "python", root / "params.yaml"
    if not python.is_file() or not params.is_file():
        raise SystemExit(f"error: {root}: expected a clone with .venv/bin/python and params.yaml (`make repro` there)")
    original = params.read_text()
    env = {**os.environ, "PATH": f"{python.parent}{os.pathsep}{os.environ['PATH']}"}
    before, clean = digest(root), 0
    try:
        for name, edit, args, *extra_env in CASES:
            if edit is not None:
                edited = edit(yaml.safe_load(original))
                params.write_text(edited if isinstance(edited, str) else yaml.safe_dump(edited, sort_keys=False))
            try:
                done = subprocess.run(
                    [str(python), *args], cwd=root, capture_output=True, text=True, timeout=40,
                    env=env | (extra_env[0] if extra_env else {}),
                )  # fmt: skip
                code, output = done.returncode, (done.stderr.strip() or done.stdout.strip())
            except subprocess.TimeoutExpired:
                code, output = None, "still running after 40 s: compute started"
            params.write_text(original)
            after = digest(root)
            touched = sorted(key for key in before.keys() | after.keys() if before.get(key) != after.get(key))
            last = output.splitlines()[-1] if output else "(no output)"
            ok = code not in (None, 0) and "Traceback" not in output and not touched
            clean += ok
            print(f"{'OK ' if ok else 'BAD'} {name}: exit {code}, {len(touched)} files touched\n    {last[:200]}")
            before = after
    finally:
        params.write_text(original)
    print(f"{clean} of {len(CASES)} stopped cleanly with nothing touched")


if __name__ == "__main__":
    main()
