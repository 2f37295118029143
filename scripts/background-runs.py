"""Train and evaluate a profile's runs in the background, one run per worker, each run's evaluation right
after its own training, task by task and every seed of a task together, so whole table cells finish first.

    nohup .venv/bin/python scripts/background-runs.py params-cpu.yaml -j 2 > .scratch/background.log 2>&1 &

`--variants dense_per_step-pointcloud ...` takes only those variants' runs, to put one comparison first, and
`--seeds 0` only those seeds' runs.

A run whose eval.json exists is skipped, and so is a run that another instance of this script is running
now (it claims each run in .scratch/background-logs/claims/ first, and the claim lasts while that
instance or a stage it started lives), so two instances, say one started
after another profile's runs, share the pending runs; a killed run resumes from its saved state
(`train`), and one killed during its evaluation is only evaluated, so the same command continues where
the last session stopped. A run's demo store is made when the first run that reads it starts; while
another worker makes it, a worker takes the next run that does not read it instead of waiting. It runs
the stage commands of dvc.yaml with `--params`; afterwards scripts/commit-finished.py (or `make repro
PROFILE=<scale>`) records them in dvc.lock.
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from densepolicy import runtime
from densepolicy.aggregate import finished
from densepolicy.runs import Layout, Run, grid
from densepolicy.settings import Settings, load_settings


def pending_runs(settings: Settings) -> list[Run]:
    """The grid's runs without an eval.json: the main grid task by task, seed by seed (the variants of a
    cell side by side), then the extra grid the same way, its image variants last: a 2-D run trains 8 to
    14 times longer than a 3-D one (README, "Profiles"), and the cheap cells finish first."""
    runs = grid(settings, Layout.of(settings))
    tasks = list(dict.fromkeys(run.task for run in runs))

    def order(run: Run) -> tuple:
        return run.extra, settings.variant(run.variant).modality == "image", tasks.index(run.task), run.seed

    runs.sort(key=order)  # stable: variants in params order
    done = finished(runs)
    return [run for run in runs if run not in done]


def demos_name(run: Run) -> str:
    """A file name for `run`'s demo store, from its path: two profiles' stores of one task (data/cpu/... and
    data/cpu-ourobs/...) are different stores, made side by side."""
    return run.demo_store.with_suffix("").as_posix().strip("/").replace("/", "-")


def demos_lock(run: Run, logs: Path) -> Path:
    """The file whose lock the maker of `run`'s demo store holds while it makes it."""
    return logs / "claims" / f"{demos_name(run)}.lock"


def make_demos(run: Run, params: Path, logs: Path) -> None:
    """The demo store `run` reads, made when a run first needs it (deterministic, so any instance may make
    it), under a lock that another instance needing the same store waits on."""
    if run.demo_store.exists():
        return
    with demos_lock(run, logs).open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not run.demo_store.exists():
            print(f"making the {run.task} demos", flush=True)
            command = [sys.executable, "-m", "densepolicy.demos", "--task", run.task, "--params", str(params)]
            with (logs / f"{demos_name(run)}.log").open("a") as out:
                subprocess.run(command, check=True, stdout=out, stderr=subprocess.STDOUT, env=run_env())


def run_env() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "OMP_WAIT_POLICY": "PASSIVE", "MUJOCO_GL": "egl"}


def process_start(pid: int) -> str | None:
    """When process `pid` started (clock ticks after boot, field 22 of /proc/<pid>/stat), None if there is
    none: with its pid, this names one process, where a pid alone may name a later one that reused it."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (FileNotFoundError, ProcessLookupError):
        return None


def hold(claim_file: Path, pid: int) -> None:
    """Add process `pid` to the holders of the claim in `claim_file`."""
    with claim_file.open("a") as out:
        out.write(f"{pid} {process_start(pid)}\n")


def claim(run: Run, claims: Path) -> bool:
    """Whether this process may run `run`: no live process of another instance holds its claim. The holders
    are the instance that claimed it and each stage it started, so a stage left running by a killed
    instance keeps the run: another instance must not train it beside that orphan, the two writing the
    same resumable state."""
    path = claims / run.stage
    with (claims / ".lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # between reading the holders and writing this one
        holders = [line.split() for line in path.read_text().splitlines()] if path.exists() else []
        live = [int(fields[0]) for fields in holders if len(fields) == 2 and process_start(int(fields[0])) == fields[1]]
        if live:
            return os.getpid() in live
        path.unlink(missing_ok=True)
        hold(path, os.getpid())
        return True


def demos_being_made(run: Run, logs: Path) -> bool:
    """Whether another process is making the demo store `run` reads now (it holds the store's lock)."""
    if run.demo_store.exists():
        return False
    with demos_lock(run, logs).open("w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(lock, fcntl.LOCK_UN)
        return False


def take(queue: list[Run], logs: Path) -> Run | None:
    """The next run for this worker, removed from `queue`: the first that is not finished and not claimed
    by another instance, passing over runs whose demos another instance is making (Door's take 15
    minutes, which a worker would otherwise spend waiting on the lock). None when the queue is empty."""
    while queue:
        for run in list(queue):
            if run in finished([run]):
                queue.remove(run)
            elif demos_being_made(run, logs):
                continue
            else:
                queue.remove(run)
                if claim(run, logs / "claims"):
                    return run
        if queue:
            time.sleep(30)  # every remaining run waits on demos being made
    return None


def trained(run: Run, epochs: int) -> bool:
    """Whether `run`'s training finished for `epochs` and only its evaluation is left (a session stopped
    while it was evaluated): train publishes the checkpoints, then the log, then deletes its resumable
    state, so the last epoch's checkpoint and log line without that state mean a whole run. Training it
    again would take its 20-45 minutes to rewrite the same bytes."""
    if run.scratch_dir.exists() or not run.train_log.is_file():
        return False
    last_epoch = json.loads(run.train_log.read_text().splitlines()[-1])["epoch"]
    return last_epoch == epochs and run.checkpoint(epochs).is_file()


def run_one(run: Run, settings: Settings, params: Path, logs: Path) -> str:
    make_demos(run, params, logs)
    env = run_env()
    log = logs / f"{run.stage}.log"
    started = time.monotonic()
    stages = ["evaluate"] if trained(run, settings.budget(run.extra).epochs) else ["train", "evaluate"]
    with log.open("a") as out:
        for stage in stages:
            command = [sys.executable, "-m", f"densepolicy.{stage}", "--variant", run.variant, "--task", run.task]
            command += ["--seed", str(run.seed), "--params", str(params)]
            process = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, env=env)
            hold(logs / "claims" / run.stage, process.pid)
            if process.wait():
                return f"FAILED {run.name} in {stage} (log: {log})"
    return f"done {run.name} in {(time.monotonic() - started) / 60:.1f} min"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("params", type=Path)
    parser.add_argument("-j", "--jobs", type=int, default=os.cpu_count())
    parser.add_argument("--variants", nargs="+", metavar="VARIANT", help="only these variants' runs (default: all)")
    parser.add_argument("--seeds", nargs="+", type=int, metavar="SEED", help="only these seeds' runs (default: all)")
    args = parser.parse_args()
    runtime.setup()  # its stages inherit the allocator setting (GLIBC_TUNABLES)
    settings = load_settings(args.params)
    queue = [
        run
        for run in pending_runs(settings)
        if (not args.variants or run.variant in args.variants) and (not args.seeds or run.seed in args.seeds)
    ]
    logs = Path(".scratch") / "background-logs"
    (logs / "claims").mkdir(parents=True, exist_ok=True)
    print(f"{len(queue)} pending runs of {args.params}, {args.jobs} at a time; logs in {logs}/", flush=True)
    guard = threading.Lock()  # the workers take runs from one queue

    def worker() -> None:
        while True:
            with guard:
                run = take(queue, logs)
            if run is None:
                return
            print(time.strftime("%H:%M:%S"), f"started {run.name}", flush=True)
            outcome = run_one(run, settings, args.params, logs)
            print(time.strftime("%H:%M:%S"), outcome, flush=True)

    with ThreadPoolExecutor(args.jobs) as pool:
        for future in [pool.submit(worker) for _ in range(args.jobs)]:
            future.result()


if __name__ == "__main__":
    main()
