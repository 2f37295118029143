"""Run the pending demos/train/evaluate stages of the pipeline in parallel, then the rest with `dvc repro`.

`dvc repro` runs one stage at a time. The sweep finds the pending `demos@...`, `adroit_demos@...`,
`train@...`, `evaluate@...` (and the extra grid's `train_extra@...`, `evaluate_extra@...`) matrix
stages, runs their commands on a backend (`local`: a
pool of -j processes; `slurm`: a job array through submitit), records each finished one in dvc.lock
with `dvc commit`, and finally runs `dvc repro`, which finds the runs up to date and reproduces what
depends on them (aggregate, ...).

A run that fails stops neither the others nor the sweep: the sweep reports it with the end of its
output, exits non-zero, and a rerun picks up only what is still pending (training resumes from
.scratch/). Stage outputs are written by the runs; only this process touches dvc.lock, one commit
at a time, so DVC's lock is never contended.

    python -m densepolicy.sweep --backend local -j 4
    python -m densepolicy.sweep --backend slurm --partition gpu --timeout-min 720
    python -m densepolicy.sweep --allow-missing --dry-run   # what a fresh clone would run (make repro's way)
    python -m densepolicy.sweep --force                     # every stage again (make check-reproduced)
    python -m densepolicy.sweep --profile params-cpu.yaml   # it over params.yaml first (make repro PROFILE=cpu)
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import logging
import os
import queue
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import networkx as nx
import submitit
from dvc.dependency.param import ParamsDependency, read_param_file
from dvc.exceptions import DvcException
from dvc.parsing import JOIN
from dvc.repo import Repo

from . import runtime
from .atomic import replacing
from .lock import exclusive, sweep_lock
from .paramsfile import materialise
from .progress import Status, estimates
from .runs import Layout
from .schema import build
from .settings import SweepSettings, load_settings

SWEPT_GROUPS = ("demos", "adroit_demos", "train", "evaluate", "train_extra", "evaluate_extra")
LOG_DIR = Path(".scratch") / "sweep"
LOG_TAIL_LINES = 20
# The sbatch option submitit sets from each job setting (its AutoExecutor's names); array_parallelism is
# the array's throttle, not a job's request.
SBATCH_OPTIONS = {
    "partition": "partition",
    "timeout_min": "time",
    "cpus_per_task": "cpus-per-task",
    "gpus_per_node": "gpus-per-node",
    "mem_gb": "mem",
}
# Children must find the venv's `python` and `dvc` first, as `make repro` arranges for `dvc repro`;
# their OpenMP waits passively (runtime.setup), set before their torch loads.
CHILD_PATH = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])
CHILD_ENV = {"PATH": CHILD_PATH, "OMP_WAIT_POLICY": "PASSIVE", "DVC_NO_ANALYTICS": "1"}


@dataclass(frozen=True)
class PendingStage:
    name: str
    cmd: str
    wdir: Path  # where DVC would run the command
    needs: frozenset[str]  # pending swept stages whose outputs this one reads


@dataclass(frozen=True)
class Plan:
    upstream: list[str]  # pending stages the runs depend on (demos): `dvc repro` brings them up to date first
    waves: list[list[PendingStage]]  # every stage of a wave needs only stages of earlier waves
    up_to_date: int = 0  # swept stages that are not pending
    after: list[str] = field(default_factory=list)  # the other pending stages, the final `dvc repro`'s


class StageFailed(RuntimeError):
    pass


def find_pending(repo: Repo, allow_missing: bool = False, force: bool = False) -> Plan:
    """The pending swept stages in dependency order, and the pending stages they depend on.

    `dvc status` lists a stage whose own dependencies changed, but not evaluate@X while train@X is
    still to run (its checkpoints have not changed yet); every stage downstream of a changed one is
    pending too, so the changed set is closed over the stage graph.

    allow_missing (`dvc repro --allow-missing`): a stage whose outputs or inputs are only missing, as
    the DVC-cached ones are in a fresh clone, is not pending. A pending stage that reads a missing
    output still needs it: the stage that makes it (demos, deterministic and hash-checked) is pending.

    force (`dvc repro --force`): every stage is pending, changed or not.
    """
    graph = repo.index.graph  # edges point from a stage to the stages it depends on
    if force:
        pending = set(graph)
    elif allow_missing:
        with repo.lock:  # Stage.changed reads the workspace under DVC's lock, as `dvc repro` does
            pending = {stage for stage in graph if stage.changed(allow_missing=True)}
    else:
        changed = set(repo.status())
        pending = {stage for stage in graph if stage.addressing in changed}
    pending |= {downstream for stage in list(pending) for downstream in nx.ancestors(graph, stage)}
    if allow_missing:
        needed = list(pending)
        while needed:
            stage = needed.pop()
            for producer in graph.successors(stage):
                if producer not in pending and _reads_missing(stage, producer):
                    pending.add(producer)
                    needed.append(producer)
    swept = {stage for stage in pending if _is_swept(stage.addressing)}
    upstream = {dependency for stage in swept for dependency in nx.descendants(graph, stage)} & pending - swept
    order = graph.subgraph(swept).reverse()
    waves = [
        [
            PendingStage(
                stage.addressing,
                stage.cmd,
                Path(stage.wdir),
                frozenset(needed.addressing for needed in order.predecessors(stage)),
            )
            for stage in sorted(generation, key=lambda stage: stage.addressing)
        ]
        for generation in nx.topological_generations(order)
    ]
    up_to_date = sum(_is_swept(stage.addressing) for stage in graph) - len(swept)
    return Plan(_in_order(graph, upstream), waves, up_to_date, _in_order(graph, pending - swept - upstream))


def _in_order(graph: nx.DiGraph, stages: set) -> list[str]:
    """The stages' names, each after every stage it depends on (by name where the order is free)."""
    ordered = nx.lexicographical_topological_sort(graph.subgraph(stages).reverse(), key=lambda stage: stage.addressing)
    return [stage.addressing for stage in ordered]


def _repro(stages: list[str], force: bool, *flags: str) -> int:
    """`dvc repro` for what the waves do not run. Forced, each of `stages` runs once, in order; DVC's
    own `--force` would also rerun every stage they depend on, the waves' runs included."""
    if not force:
        return _dvc("repro", *flags, *stages)
    for name in stages:
        if code := _dvc("repro", "--force", "--single-item", name):
            return code
    return 0


def missing_params(repo: Repo) -> str | None:
    """A line naming the params that dvc.yaml's stages track and their params file lacks, or None.

    DVC takes a deleted key for a changed one and reruns every stage that tracks it, although the
    settings would fill in its default (train.precision, train.threads, ...): a user who trimmed
    params.yaml would recompute the whole grid without a word."""
    missing: dict[tuple[str, str], list[str]] = {}
    locked: dict[str, object] = {}  # the value dvc.lock recorded for the key, if any
    files: dict[str, dict] = {}  # each params file read once: DVC's own read per stage took 28 s for the paper grid
    for stage in repo.index.stages:
        for dep in stage.deps:
            if isinstance(dep, ParamsDependency) and dep.exists:
                if dep.fs_path not in files:
                    files[dep.fs_path] = read_param_file(repo.fs, dep.fs_path)
                for key in dep.params:
                    if not _has_key(files[dep.fs_path], key):
                        missing.setdefault((str(dep), key), []).append(stage.addressing)
                        if isinstance(dep.hash_info.value, dict) and key in dep.hash_info.value:
                            locked[key] = dep.hash_info.value[key]
    if not missing:
        return None
    (path, key), stages = next(iter(missing.items()))
    others = f" (and {len(missing) - 1} more keys)" if len(missing) > 1 else ""
    tracked_by = stages[0] + (f" and {len(stages) - 1} more" if len(stages) > 1 else "")
    put_back = f"dvc.lock has {key}: {locked[key]!r}" if key in locked else "every committed profile has it"
    return (
        f"{path}: {key} is missing{others}; dvc.yaml tracks it ({tracked_by}), so DVC would rerun those stages:"
        f" put it back ({put_back})"
    )


def _has_key(params: dict, dotted: str) -> bool:
    for part in dotted.split("."):
        if not isinstance(params, dict) or part not in params:
            return False
        params = params[part]
    return True


def _reads_missing(stage, producer) -> bool:
    """Whether `stage` reads an output of `producer` that is not in the workspace (a dependency that is
    the output, lies inside it, or holds it)."""
    for out in producer.outs:
        if out.exists:
            continue
        for dep in stage.deps:
            inside = out.fs_path.startswith(dep.fs_path + os.sep) or dep.fs_path.startswith(out.fs_path + os.sep)
            if dep.fs_path == out.fs_path or inside:
                return True
    return False


def _is_swept(name: str) -> bool:
    group, _, item = name.partition(JOIN)
    return group in SWEPT_GROUPS and bool(item)


def _ignore_requeue_signal() -> None:
    signal.signal(signal.SIGUSR2, signal.SIG_IGN)


def run_stage(cmd: str, cwd: Path, log: Path, env: dict[str, str], job: StageJob | None = None) -> None:
    """Run one stage's command with its output in `log`; a failure raises with the output's last lines.

    job: the submitit job this runs in. Slurm sends its signal to requeue (SIGUSR2, at a time limit or from
    `scancel --signal`) to every process of the job step, so the command ignores it: dying of it, the
    command made the job record a failure before submitit's handler had requeued it (the preemption test,
    on a loaded machine). The handler stops the command instead (`StageJob.checkpoint`), in a process group
    of its own, before the requeued job starts it again."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("w") as output:
        process = subprocess.Popen(
            cmd,
            shell=True,
            cwd=cwd,
            env={**os.environ, **CHILD_ENV, **env},
            stdout=output,
            stderr=subprocess.STDOUT,
            preexec_fn=_ignore_requeue_signal if job else None,
            start_new_session=job is not None,
        )
        if job:
            job.process = process
        code = process.wait()
    if code:
        # Progress bars redraw with carriage returns: only the last state of each line is worth showing.
        lines = [line.rsplit("\r", 1)[-1] for line in log.read_text(errors="replace").splitlines()]
        tail = "\n".join(f"    {line}" for line in lines[-LOG_TAIL_LINES:])
        raise StageFailed(f"`{cmd}` exited with {code}; the end of {log}:\n{tail}")


class LocalPool:
    """`jobs` stage commands at a time on this machine, the cores and GPUs shared out between them."""

    def __init__(self, root: Path, jobs: int):
        self.root, self.jobs = root, jobs
        self.threads = max(1, len(os.sched_getaffinity(0)) // jobs)
        self.gpus = _visible_gpus()

    @property
    def slots(self) -> int:
        return self.jobs

    def describe(self) -> str:
        gpus = f", GPUs {','.join(self.gpus)} shared round-robin" if self.gpus else ""
        return f"local pool of {self.jobs} ({self.threads} torch threads each{gpus})"

    def run(self, stages: list[PendingStage]) -> Iterator[tuple[PendingStage, BaseException | None]]:
        # A slot is a worker's seat: its index picks the GPU, so no two concurrent runs share one unless
        # there are more workers than GPUs.
        free_slots = queue.SimpleQueue()
        for slot in range(self.jobs):
            free_slots.put(slot)

        def run_in_slot(stage: PendingStage) -> None:
            slot = free_slots.get()
            env = {"OMP_NUM_THREADS": str(self.threads), "MKL_NUM_THREADS": str(self.threads)}
            if self.gpus:
                env["CUDA_VISIBLE_DEVICES"] = self.gpus[slot % len(self.gpus)]
            try:
                run_stage(stage.cmd, stage.wdir, _log_path(self.root, stage), env)
            finally:
                free_slots.put(slot)

        pool = ThreadPoolExecutor(self.jobs)
        try:
            futures = {pool.submit(run_in_slot, stage): stage for stage in stages}
            for future in as_completed(futures):
                yield futures[future], future.exception()
        finally:
            # On an interrupt, start nothing more (the running children got the same signal).
            pool.shutdown(cancel_futures=True)


def _visible_gpus() -> list[str]:
    if "CUDA_VISIBLE_DEVICES" in os.environ:
        return [gpu for gpu in os.environ["CUDA_VISIBLE_DEVICES"].split(",") if gpu]
    # Here only: the sweep, and each submitit job it starts, need no torch otherwise.
    import torch

    return [str(index) for index in range(torch.cuda.device_count())]


class StageJob(submitit.helpers.Checkpointable):
    """A stage's command as a job that submitit requeues when it times out or is preempted.

    The requeued job runs the command again, and training resumes from its last epoch in .scratch/.
    """

    process: subprocess.Popen | None = None  # the command running now (not pickled with the job)

    def __call__(self, cmd: str, wdir: Path, log: Path, env: dict[str, str]) -> None:
        run_stage(cmd, wdir, log, env, job=self)

    def checkpoint(self, *args, **kwargs) -> submitit.helpers.DelayedSubmission:
        """Called by submitit's signal handler before it requeues the job: stop the command and wait until
        none of its processes is left, or the requeued job would resume the run beside it (both wrote the
        run's saved state, and one of them failed)."""
        if self.process is not None:
            _stop_process_group(self.process.pid)
            self.process = None
        return super().checkpoint(*args, **kwargs)


def _stop_process_group(leader: int, grace_s: float = 30.0) -> None:
    """SIGTERM to the process group `leader` leads; SIGKILL to what is left of it after `grace_s`."""
    try:
        os.killpg(leader, signal.SIGTERM)
    except ProcessLookupError:  # the command had ended
        return
    deadline = time.monotonic() + grace_s
    while _group_alive(leader) and time.monotonic() < deadline:
        time.sleep(0.1)
    if _group_alive(leader):
        # A killed process writes nothing more, even while it waits, a zombie, for a parent to reap it.
        os.killpg(leader, signal.SIGKILL)


def _group_alive(leader: int) -> bool:
    """Whether any process of the group is left. This runs inside a signal handler that may have interrupted
    Popen.wait, which holds the Popen's lock: the leader is reaped here with os.waitpid (its zombie would
    keep the group alive)."""
    with contextlib.suppress(ChildProcessError):  # reaped already
        os.waitpid(leader, os.WNOHANG)
    try:
        os.killpg(leader, 0)
    except ProcessLookupError:
        return False
    return True


class SubmititArray:
    """Each wave as one job array through submitit: SLURM, or submitit's local executor (`cluster="local"`)."""

    def __init__(self, root: Path, cluster: str, settings: SweepSettings):
        self.root, self.settings = root, settings
        self.executor = submitit.AutoExecutor(folder=root / LOG_DIR / "submitit", cluster=cluster)
        # None leaves a setting to the cluster's default.
        self.executor.update_parameters(
            name="densepolicy-sweep",
            timeout_min=settings.timeout_min,
            cpus_per_task=settings.cpus_per_task,
            gpus_per_node=settings.gpus_per_node,
            mem_gb=settings.mem_gb,
            slurm_partition=settings.partition,
            slurm_array_parallelism=settings.array_parallelism,
        )

    @property
    def slots(self) -> int:
        """Jobs at once, for the time-left estimate: the array's throttle, else every job of a wave."""
        return self.settings.array_parallelism or 1_000_000

    def describe(self) -> str:
        shown = ", ".join(
            f"{key} {value}" for key, value in dataclasses.asdict(self.settings).items() if value is not None
        )
        return f"submitit ({self.executor.cluster}) job arrays: {shown}"

    @property
    def chains(self) -> bool:
        """On Slurm every wave is submitted at once, each job after the jobs of the stages it reads
        (`run_all`); submitit's local executor has no dependencies, so it runs wave after wave."""
        return self.executor.cluster == "slurm"

    def _submit(self, stages: list[PendingStage]) -> list:
        threads = self.settings.cpus_per_task
        env = {"OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)} if threads else {}
        # The allocator setting of this process (runtime.setup), whatever environment the cluster gives a job.
        env |= {key: os.environ[key] for key in ("GLIBC_TUNABLES",) if key in os.environ}
        jobs = self.executor.map_array(
            StageJob(),
            [stage.cmd for stage in stages],
            [stage.wdir for stage in stages],
            [_log_path(self.root, stage) for stage in stages],
            [env] * len(stages),
        )
        print(f"  submitted {len(jobs)} jobs: {jobs[0].job_id} ... (logs in {LOG_DIR / 'submitit'})", flush=True)
        return jobs

    def run(self, stages: list[PendingStage]) -> Iterator[tuple[PendingStage, BaseException | None]]:
        yield from self._watch(dict(zip(self._submit(stages), stages)))

    def run_all(self, waves: list[list[PendingStage]]) -> Iterator[tuple[PendingStage, BaseException | None]]:
        """Every wave as one held job array; then each job gets `afterok` on the jobs of the stages it
        reads (a run's evaluation waits for its own training, not for the whole wave), and the arrays
        are released. A failed job's dependants are cancelled by Slurm (`kill-on-invalid-dep`)."""
        self.executor.update_parameters(slurm_additional_parameters={"hold": True, "kill_on_invalid_dep": "yes"})
        job_of, stage_of = {}, {}
        for wave in waves:
            for job, stage in zip(self._submit(wave), wave):
                needs = sorted(job_of[name].job_id for name in stage.needs if name in job_of)
                if needs:
                    _scontrol("update", f"JobId={job.job_id}", f"Dependency=afterok:{':'.join(needs)}")
                job_of[stage.name], stage_of[job] = job, stage
        for array in dict.fromkeys(job.job_id.split("_")[0] for job in stage_of):
            _scontrol("release", array)
        yield from self._watch(stage_of)

    def _watch(self, stage_of: dict) -> Iterator[tuple[PendingStage, BaseException | None]]:
        try:
            # submitit's watcher rate-limits its queries to the cluster itself, so polling often is cheap.
            for job in submitit.helpers.as_completed(list(stage_of), poll_frequency=1):
                yield stage_of[job], job.exception()
        finally:
            # On an interrupt, leave no job behind that a rerun would submit a second time.
            for job in stage_of:
                if not job.done():
                    job.cancel(check=False)


def _slurm(command: list[str]) -> tuple[str, str | None]:
    """A Slurm client command that talks to the controller: its output, and the last line of its error if it
    failed; one that does not answer is named."""
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired:
        raise ValueError(f"--backend slurm: {command[0]} did not answer in 60 s; is Slurm's controller up?") from None
    if done.returncode == 0:
        return done.stdout, None
    return done.stdout, (done.stderr.strip().splitlines() or [f"exit code {done.returncode}"])[-1]


def _check_request(settings: SweepSettings, flags: dict[str, str]) -> None:
    """Stops on a job request that Slurm would refuse, before anything runs: sbatch would refuse each
    array only after the demos. `flags` names the settings that came from the command line (the others
    are the params file's `sweep.<key>`). The request is submitit's for these settings, tried with
    `sbatch --test-only`, which submits nothing."""
    source = {key: flags.get(key, f"sweep.{key}") for key in dataclasses.asdict(settings)}
    if settings.partition is not None:
        listed, problem = _slurm(["sinfo", "-h", "-o", "%R"])
        if problem:
            raise ValueError(f"--backend slurm: sinfo failed ({problem}); is Slurm's controller up?")
        partitions = listed.split()
        if settings.partition not in partitions:
            raise ValueError(
                f"{source['partition']}: Slurm has no partition {settings.partition!r};"
                f" sinfo lists {', '.join(partitions) or 'none'}"
            )
    asked = {
        key: value for key, value in dataclasses.asdict(settings).items() if key in SBATCH_OPTIONS and value is not None
    }
    sbatch_flags = [
        f"--{SBATCH_OPTIONS[key]}={f'{round(value * 1024)}M' if key == 'mem_gb' else value}"
        for key, value in asked.items()
    ]
    _, problem = _slurm(["sbatch", "--test-only", *sbatch_flags, "--wrap", "true"])
    if problem:
        request = ", ".join(f"{source[key]}={value}" for key, value in asked.items())
        raise ValueError(f"--backend slurm: Slurm refuses the job request ({problem}): {request or 'the defaults'}")


def _scontrol(*args: str) -> None:
    done = subprocess.run(["scontrol", *args], capture_output=True, text=True)
    if done.returncode:
        raise StageFailed(f"`scontrol {' '.join(args)}` failed: {done.stderr.strip()}")


def _log_path(root: Path, stage: PendingStage) -> Path:
    return root / LOG_DIR / "logs" / f"{stage.name}.log"


def new_status(root: Path, waves: list[list[PendingStage]], backend, layout: Layout, **options) -> Status:
    stages = [stage for wave in waves for stage in wave]
    expected = estimates({stage.name: stage.cmd for stage in stages}, layout)
    logs = {stage.name: _log_path(root, stage) for stage in stages}
    return Status(logs, expected, backend.slots, len(waves), **options)


def sweep(
    repo: Repo, waves: list[list[PendingStage]], backend: LocalPool | SubmititArray, status: Status
) -> dict[str, str]:
    """Run the stages wave after wave, committing each as it finishes; returns why the others did not."""
    total = sum(len(wave) for wave in waves)
    print(f"sweep: {total} pending stages in {len(waves)} waves on {backend.describe()}", flush=True)
    if waves:
        print(f"  each stage's output goes to {LOG_DIR / 'logs'}/<stage>.log", flush=True)
    failures: dict[str, str] = {}

    def finished(stage: PendingStage, error: BaseException | None) -> None:
        failed_needs = sorted(stage.needs & failures.keys())
        if failed_needs:  # on Slurm, cancelled because a job it waited for failed
            failures[stage.name] = f"not run: needs {', '.join(failed_needs)}"
            return
        if error is None:
            try:
                repo.commit(stage.name, force=True)
            except DvcException as commit_error:
                error = commit_error
        if error is not None:
            failures[stage.name] = str(error)
        # At once, not only in the summary: the name, the error's last line and the log.
        last = next((line.strip() for line in reversed(str(error).splitlines()) if line.strip()), "")
        status.finished(stage.name, None if error is None else last)

    try:
        if getattr(backend, "chains", False) and waves:
            # One wave of chained jobs. A job cancelled because one it waited for failed may be seen
            # before that one: an error is reported once the stages it reads have all been seen.
            status.waves = 1
            status.start_wave([stage.name for wave in waves for stage in wave])
            seen, errors = set(), []
            for stage, error in backend.run_all(waves):
                seen.add(stage.name)
                if error is None:
                    finished(stage, None)
                else:
                    errors.append((stage, error))
                for waiting in [item for item in errors if item[0].needs <= seen]:
                    errors.remove(waiting)
                    finished(*waiting)
            return failures
        for wave in waves:
            blocked = [stage for stage in wave if stage.needs & failures.keys()]
            for stage in blocked:
                failures[stage.name] = f"not run: needs {', '.join(sorted(stage.needs & failures.keys()))}"
            runnable = [stage for stage in wave if stage not in blocked]
            if not runnable:
                continue
            status.start_wave([stage.name for stage in runnable])
            for stage, error in backend.run(runnable):
                finished(stage, error)
    finally:
        status.close()
    return failures


def _dvc(*args: str) -> int:
    return subprocess.run([sys.executable, "-m", "dvc", *args], env={**os.environ, **CHILD_ENV}).returncode


def _at_least_one(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return int(text)


def _flag(key: str) -> str:
    """The command-line flag of the `sweep.<key>` setting."""
    return f"--{key.replace('_', '-')}"


@contextlib.contextmanager
def profile_in_place(profile: Path, keep: bool) -> Iterator[None]:
    """`profile` written over params.yaml (`write_profile`) for the block; unless `keep`, params.yaml is put
    back as it was when the block ends, whatever happened in it."""
    params = Path("params.yaml")
    before = params.read_bytes() if params.is_file() else None
    write_profile(profile)
    try:
        yield
    finally:
        if not keep:
            if before is None:
                params.unlink(missing_ok=True)
            else:
                with replacing(params, "params.yaml") as tmp:
                    tmp.write_bytes(before)


def write_profile(profile: Path) -> None:
    """`profile` materialised (the files it extends laid under it) over params.yaml, whole or not at all."""
    if not profile.is_file():
        names = ", ".join(path.name for path in sorted(Path().glob("params-*.yaml")))
        raise FileNotFoundError(f"--profile {profile}: no such file; expected one of {names}")
    text, _ = materialise(profile)
    with replacing(Path("params.yaml"), "params.yaml") as tmp:
        tmp.write_text(text)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--backend", choices=["local", "slurm"], default="local")
    parser.add_argument(
        "-j",
        "--jobs",
        type=_at_least_one,
        default=len(os.sched_getaffinity(0)),
        help="local: stages at once (default: one per core); the cores are split between them",
    )
    parser.add_argument(
        "--cluster",
        default="slurm",
        help="slurm: submitit's executor; `local` runs the same job arrays on this machine",
    )
    for setting in dataclasses.fields(SweepSettings):
        kind = {"partition": str, "mem_gb": float}.get(setting.name, int)
        parser.add_argument(
            _flag(setting.name),
            dest=setting.name,
            type=kind,
            help=f"slurm: default params.yaml sweep.{setting.name}",
        )
    parser.add_argument(
        "--profile",
        type=Path,
        help="first write this profile, materialised, over params.yaml, under the checkout's lock",
    )
    parser.add_argument("--dry-run", action="store_true", help="list the pending stages and stop")
    parser.add_argument("--force", action="store_true", help="rerun every stage, changed or not, as dvc repro's flag")
    parser.add_argument(
        "--allow-missing",
        action="store_true",
        help="skip stages whose DVC-cached data is only missing (a fresh clone's committed runs), as dvc repro's flag",
    )
    args = parser.parse_args(argv)
    runtime.setup()
    # The checkout's lock, from the settings' check to the end: one sweep of dvc.yaml's outputs at a time.
    # Its stages take their own runs' locks (other files); a dry run takes none unless it writes params.yaml.
    held = contextlib.ExitStack()
    try:
        profile = args.profile.resolve() if args.profile else None
        # DVC names stages relative to the working directory (`../dvc.yaml:train@a` from a subfolder),
        # and `dvc repro` reproduces the dvc.yaml it finds there: the sweep works from the root.
        root = Path(Repo.find_root())
        os.chdir(root)
        if not args.dry_run or profile:
            held.enter_context(exclusive(sweep_lock(root), "this checkout's sweep"))
        if profile:
            # Under the lock: a second sweep stops before it rewrites the params.yaml this one's stages read.
            # A dry run puts params.yaml back as it was when it ends (the lock's exit comes after).
            held.enter_context(profile_in_place(profile, keep=not args.dry_run))
        # Bad settings stop the sweep here, in one line, before any stage starts. DVC's stages read
        # params.yaml and no other file, so neither does the sweep (`make repro PROFILE=<profile>` copies
        # params-<profile>.yaml over it).
        params = Path("params.yaml")
        if not params.is_file():
            raise FileNotFoundError(
                f"{root / params}: no params file; dvc.yaml's stages read it (`git checkout params.yaml`, or"
                " `make repro PROFILE=<profile>` to copy params-<profile>.yaml over it)"
            )
        settings = load_settings(params)
        swept = settings.sweep
        flags = {key: getattr(args, key) for key in dataclasses.asdict(swept) if getattr(args, key) is not None}
        try:
            swept = build(SweepSettings, dataclasses.asdict(swept) | flags, "sweep")
        except ValueError as error:  # name the flag that gave the value
            key = str(error).partition(":")[0].removeprefix("sweep.")
            raise ValueError(str(error).replace(f"sweep.{key}:", f"{_flag(key)}:", 1)) from None
        if args.backend == "slurm" and args.cluster == "slurm" and not all(map(shutil.which, ("sbatch", "srun"))):
            raise ValueError(
                "--backend slurm: no sbatch or srun on PATH; run the sweep where Slurm's commands are (a login"
                " node), or use --backend local (--cluster local runs the same job arrays on this machine)"
            )
        if args.backend == "slurm" and args.cluster == "slurm":
            _check_request(swept, {key: _flag(key) for key in flags})
    except (ValueError, FileNotFoundError, DvcException) as error:
        held.close()
        raise SystemExit(f"error: {error}") from None
    with held:
        with Repo(root) as repo:
            try:
                problem = missing_params(repo)
            except DvcException as error:  # dvc.yaml's stages read a key params.yaml lacks (a matrix's list)
                raise SystemExit(f"error: {error}") from None
            if problem:
                raise SystemExit(f"error: {problem}")
            plan = find_pending(repo, args.allow_missing, args.force)
            local = args.backend == "local"
            backend = LocalPool(root, args.jobs) if local else SubmititArray(root, args.cluster, swept)
            if args.dry_run:
                # What would be submitted, and where; nothing is.
                pending = sum(len(wave) for wave in plan.waves)
                print(f"{pending} pending stages ({plan.up_to_date} up to date) on {backend.describe()}")
                for name in plan.upstream:
                    print(f"dvc repro first: {name}")
                for index, wave in enumerate(plan.waves):
                    size = f"one array of {len(wave)}" if args.backend == "slurm" else f"{len(wave)} stages"
                    print(f"wave {index + 1} ({size}): {' '.join(stage.name for stage in wave)}")
                if plan.after:
                    print(f"then dvc repro: {' '.join(plan.after)}")
                if profile:
                    print(f"params.yaml is as it was: a dry run of {profile.name} wrote it only while it planned")
                return 0
            if plan.upstream:
                print(f"sweep: `dvc repro` first for what the runs read: {' '.join(plan.upstream)}", flush=True)
                if code := _repro(plan.upstream, args.force):
                    return code
            status = new_status(root, plan.waves, backend, Layout.of(settings, root))
            # The "done" lines say that a stage is committed; DVC's own "Updating lock file" would break the
            # status line in two.
            logging.getLogger("dvc").setLevel(logging.WARNING)
            failures = sweep(repo, plan.waves, backend, status)
        missing = ["--allow-missing"] if args.allow_missing else []
        code = 1 if failures else _repro(plan.after if args.force else [], args.force, *missing)
        print(status.summary(failures, plan.up_to_date, Layout.of(settings).results), flush=True)
        if profile:
            print(f"params.yaml now holds {profile.name}, materialised; `git checkout params.yaml` puts the "
                  "committed one back")  # fmt: skip
        if failures:
            print(f"sweep: {len(failures)} stages did not finish; rerun to retry only these:", file=sys.stderr)
            for name, reason in failures.items():
                print(f"  {name}: {reason}", file=sys.stderr)
        return code


if __name__ == "__main__":
    try:
        sys.exit(main())
    except BrokenPipeError:
        # The reader stopped early (`--dry-run | head`): say nothing more, as other command-line tools do.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        sys.exit(1)
