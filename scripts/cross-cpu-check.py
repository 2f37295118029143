"""Does this CPU reproduce a committed training log bit for bit, and which kernel choices would move it?

    .venv/bin/python scripts/cross-cpu-check.py params-cpu.yaml dense-pointcloud hammer-v3 0

Trains the run's first epochs in a temporary clone of HEAD, once with the kernels torch picks here and
once per setting of KERNEL_SETTINGS, and compares each training log, line by line, with the committed
one. Only the epochs whose optimizer steps all fall in the linear warm-up are trained: their learning
rates do not depend on the run's length, so their lines must equal the full run's. The demo store is
copied from this checkout (`dvc repro demos@<scale>-<task>` makes it). It prints the CPU, torch's
kernel capability and, per setting, "identical" or the first epoch whose loss differs. The cpu profile's
3D Dense on Hammer: 3 epochs, about 40 s per setting on one thread.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

from densepolicy import runtime
from densepolicy.layout import run_of
from densepolicy.params.files import read_params
from densepolicy.params.settings import load_settings
from densepolicy.reproduced import AVX2_CAPS

# Environment variables that choose the CPU kernels of torch's three back ends (ATen's vectorised ops,
# oneDNN's convolutions and MKL's matrix products), each capped or changed alone, and all three capped at
# AVX2 together, with numpy's dispatch (reproduced.AVX2_CAPS): what an AVX-512 machine needs to compute as an
# AVX2 one does.
KERNEL_SETTINGS = {
    "as picked here": {},
    "all capped at AVX2": AVX2_CAPS,
    "ATen: default (no SIMD)": {"ATEN_CPU_CAPABILITY": "default"},
    "oneDNN: SSE4.1": {"ONEDNN_MAX_CPU_ISA": "SSE41"},
    "MKL: reproducible AVX2 path": {"MKL_CBWR": "AVX2"},
}
KERNEL_VARIABLES = {key for variables in KERNEL_SETTINGS.values() for key in variables}


def cpu_description() -> str:
    machine = runtime.machine()
    return (
        f"{machine['cpu']}, flags {' '.join(machine['isa_flags']) or 'none of sse4/avx/fma'}; torch {machine['torch']} "
        f"kernels: {machine['cpu_capability']}; allocator: {machine['allocator']}"
    )


def warmup_epochs(log: list[dict], warmup_steps: int) -> int:
    """How many of the log's first epochs end within the warm-up."""
    epochs = sum(1 for record in log if record["step"] <= warmup_steps)
    if epochs == 0:
        sys.exit(f"the warm-up ({warmup_steps} steps) ends within the first epoch; no epoch can be compared")
    return epochs


def short_params(params: Path, epochs: int, destination: Path) -> None:
    """The profile, materialised (an overlay with every file it `extends` laid under it), with both grids cut
    to `epochs` epochs and one test point."""
    data, _ = read_params(params)
    for key in ("epochs", "eval_every", "extra_epochs", "extra_eval_every"):
        data["train"][key] = epochs
    destination.write_text(yaml.safe_dump(data, sort_keys=False))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("params", type=Path, help="the profile that made the committed run")
    parser.add_argument("variant")
    parser.add_argument("task")
    parser.add_argument("seed", type=int)
    args = parser.parse_args()
    runtime.setup()  # the allocator setting its stages inherit, as every entry point's
    settings = load_settings(args.params)
    run = run_of(settings, args.variant, args.task, args.seed)
    if not run.train_log.exists():
        sys.exit(f"{run.train_log}: no committed training log for this run")
    if not run.demo_store.exists():
        sys.exit(f"{run.demo_store}: missing; make it first (dvc repro demos@{run.layout.scale}-{args.task})")
    committed = run.train_log.read_text().splitlines()
    epochs = warmup_epochs([json.loads(line) for line in committed], settings.variant(args.variant).optim.warmup_steps)

    print(cpu_description())
    print(f"{run.name}: the first {epochs} epochs (within the warm-up) against {run.train_log}")
    with tempfile.TemporaryDirectory(prefix="cross-cpu-") as tmp:
        clone = Path(tmp) / "repo"
        subprocess.run(["git", "clone", "-q", ".", str(clone)], check=True)
        (clone / ".venv").symlink_to(Path(".venv").resolve())
        shutil.copytree(run.demo_store, clone / run.demo_store)
        short_params(args.params, epochs, clone / "params-check.yaml")
        command = [".venv/bin/python", "-m", "densepolicy.train", "--variant", args.variant, "--task", args.task]
        command += ["--seed", str(args.seed), "--params", "params-check.yaml"]
        for name, variables in KERNEL_SETTINGS.items():
            for path in (run.result_dir, run.checkpoint_dir.parent, run.scratch_dir):
                shutil.rmtree(clone / path, ignore_errors=True)
            env = {key: value for key, value in os.environ.items() if key not in KERNEL_VARIABLES}
            done = subprocess.run(command, cwd=clone, env=env | variables, capture_output=True, text=True)
            if done.returncode != 0:
                sys.exit(f"{name}: train failed: {done.stderr.strip().splitlines()[-1]}")
            lines = (clone / run.train_log).read_text().splitlines()
            differing = [(ours, theirs) for ours, theirs in zip(lines, committed[:epochs]) if ours != theirs]
            if not differing:
                verdict = "identical"
            else:
                ours, theirs = (json.loads(line) for line in differing[0])
                verdict = f"differs from epoch {ours['epoch']}: loss {ours['loss']!r} against {theirs['loss']!r}"
            print(f"  {name:<28} {' '.join(f'{k}={v}' for k, v in variables.items()) or '(no variable)'}: {verdict}")


if __name__ == "__main__":
    main()
