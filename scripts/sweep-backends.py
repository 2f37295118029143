"""The sweep's overhead per backend, and its per-run chaining on Slurm, on the tests' tiny pipeline
(tests/sweep/test_sweep.py: 2 train and 2 evaluate stages of a second or less, then an aggregate).

    scripts/slurm-local.sh up && export SLURM_CONF=/tmp/densepolicy-slurm/slurm.conf
    PATH=$PWD/.venv/bin:$PATH .venv/bin/python scripts/sweep-backends.py [--rounds 2]

Each round sweeps a fresh copy of the pipeline through the local pool (-j 2) and then through the
local Slurm, so both see the same load. Then train@b is made 15 s slower and the Slurm sweep's jobs
are printed from sacct: each evaluation should start when its own training ends.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_sweep import write_pipeline  # noqa: E402 (the tests' tiny pipeline, not a copy of it)

BACKENDS = {
    "local pool -j 2": ["--backend", "local", "-j", "2"],
    "slurm": ["--backend", "slurm", "--partition", "debug", "--cpus-per-task", "1", "--timeout-min", "5"],
}


def tiny_pipeline(slow_b: bool = False) -> Path:
    root = Path(tempfile.mkdtemp(prefix="sweep-backends-"))
    write_pipeline(root)
    if slow_b:
        (root / "slow-b").touch()
    return root


def sweep(root: Path, args: list[str]) -> tuple[float, str]:
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "densepolicy.sweep", *args], cwd=root, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"error: sweep {' '.join(args)} failed in {root}:\n{done.stderr[-2000:]}")
    return time.perf_counter() - start, done.stdout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=2)
    rounds = parser.parse_args().rounds
    os.environ.update(HOME=tempfile.mkdtemp(), GIT_CONFIG_NOSYSTEM="1", DVC_NO_ANALYTICS="1")
    seconds = {name: [] for name in BACKENDS}
    for _ in range(rounds):
        for name, args in BACKENDS.items():
            seconds[name].append(sweep(tiny_pipeline(), args)[0])
    for name, values in seconds.items():
        print(f"{name:<16} " + ", ".join(f"{value:.1f} s" for value in values))
    ratio = sum(seconds["slurm"]) / sum(seconds["local pool -j 2"])
    print(f"slurm / local pool: {ratio:.2f}x")
    _, printed = sweep(tiny_pipeline(slow_b=True), BACKENDS["slurm"])
    arrays = re.findall(r"submitted \d+ jobs: (\d+)_0", printed)
    time.sleep(5)  # slurmdbd records the jobs' ends through a queue
    accounted = subprocess.run(
        ["sacct", "-n", "-X", "-P", "-j", ",".join(arrays), "-o", "JobID,State,Start,End"],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    print(f"train@b 15 s slower; arrays {arrays[0]} (train a, b) and {arrays[1]} (evaluate a, b), from sacct:")
    print(accounted.strip())


if __name__ == "__main__":
    main()
