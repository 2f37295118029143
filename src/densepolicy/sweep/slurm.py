"""Stage commands as Slurm jobs through submitit: each wave as one job array, chained per run on Slurm
(`SubmititArray`), each job requeued when it times out or is preempted (`StageJob`)."""

from __future__ import annotations

import contextlib
import dataclasses
import os
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import submitit

from ..params.settings import SweepSettings
from ..reproduced import AVX2_CAPS
from .local import StageFailed, run_stage
from .plan import LOG_DIR, PendingStage, log_path

# The sbatch option submitit sets from each job setting (its AutoExecutor's names); array_parallelism is
# the array's throttle, not a job's request.
SBATCH_OPTIONS = {
    "partition": "partition",
    "timeout_min": "time",
    "cpus_per_task": "cpus-per-task",
    "gpus_per_node": "gpus-per-node",
    "mem_gb": "mem",
}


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
        # The allocator setting of this process (runtime.setup) and its kernels' caps (`make ... ISA=avx2`),
        # whatever environment the cluster gives a job.
        env |= {key: os.environ[key] for key in ("GLIBC_TUNABLES", *AVX2_CAPS) if key in os.environ}
        jobs = self.executor.map_array(
            StageJob(),
            [stage.cmd for stage in stages],
            [stage.wdir for stage in stages],
            [log_path(self.root, stage) for stage in stages],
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


def check_request(settings: SweepSettings, flags: dict[str, str]) -> None:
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
