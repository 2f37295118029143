"""Stage commands on this machine: one command (`run_stage`), and a pool that runs a plan's stages as soon
as what each reads is done, `jobs` at a time (`LocalPool`)."""

from __future__ import annotations

import ctypes
import os
import shlex
import signal
import subprocess
import sys
from collections.abc import Callable, Container, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from pathlib import Path

from .claims import Claims, DoneElsewhere
from .plan import PendingStage, log_path

LOG_TAIL_LINES = 20
# Children must find the venv's `python` and `dvc` first, as `make repro` arranges for `dvc repro`;
# their OpenMP waits passively (runtime.setup), set before their torch loads.
CHILD_PATH = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])
CHILD_ENV = {"PATH": CHILD_PATH, "OMP_WAIT_POLICY": "PASSIVE", "DVC_NO_ANALYTICS": "1"}
_PR_SET_PDEATHSIG = 1  # prctl(2)


class StageFailed(RuntimeError):
    pass


class Blocked(Exception):
    """Not run: a stage it reads failed, or is left to another sweep."""


def _ignore_requeue_signal() -> None:
    signal.signal(signal.SIGUSR2, signal.SIG_IGN)


def _end_with_the_sweep() -> None:
    """SIGTERM to the command when the thread that started it ends, the sweep killed (`kill -9`) included:
    a training left running would hold its run, uncommitted, while the next sweep resumes the grid. The
    thread waits for the command, so it outlives it otherwise. Training resumes from its last saved epoch."""
    ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def _argv(cmd: str) -> list[str] | str:
    """A command that is only words (dvc.yaml's run stages) as its words, run without a shell: Debian's sh
    forks the command instead of exec'ing it, so the command would outlive the shell's end with the
    sweep; anything else (quoting aside) as `cmd`, for the shell."""
    try:
        words = shlex.split(cmd)
    except ValueError:
        return cmd
    return words if words and shlex.join(words) == cmd else cmd


def run_stage(cmd: str, cwd: Path, log: Path, env: dict[str, str], job=None,
              started: Callable[[int], None] | None = None) -> None:  # fmt: skip
    """Run one stage's command with its output in `log`; a failure raises with the output's last lines.
    `started` is given the command's pid as it starts.

    job: the submitit job this runs in (`slurm.StageJob`). Slurm sends its signal to requeue (SIGUSR2, at a
    time limit or from `scancel --signal`) to every process of the job step, so the command ignores it:
    dying of it, the command made the job record a failure before submitit's handler had requeued it (the
    preemption test, on a loaded machine). The handler stops the command instead (`StageJob.checkpoint`),
    in a process group of its own, before the requeued job starts it again."""
    log.parent.mkdir(parents=True, exist_ok=True)
    argv = _argv(cmd)
    with log.open("w") as output:
        process = subprocess.Popen(
            argv,
            shell=argv == cmd,
            cwd=cwd,
            env={**os.environ, **CHILD_ENV, **env},
            stdout=output,
            stderr=subprocess.STDOUT,
            preexec_fn=_ignore_requeue_signal if job else _end_with_the_sweep,
            start_new_session=job is not None,
        )
        if job:
            job.process = process
        if started:
            started(process.pid)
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
        return f"local pool of {self.jobs} ({self.threads} cores each, OMP_NUM_THREADS{gpus})"

    def _run_in_slot(self, stage: PendingStage, slot: int, claims: Claims | None) -> None:
        # A slot is a worker's seat: its index picks the GPU, so no two concurrent runs share one unless
        # there are more workers than GPUs.
        env = {"OMP_NUM_THREADS": str(self.threads), "MKL_NUM_THREADS": str(self.threads)}
        if self.gpus:
            env["CUDA_VISIBLE_DEVICES"] = self.gpus[slot % len(self.gpus)]
        started = (lambda pid: claims.hold(stage.name, pid)) if claims else None
        run_stage(stage.cmd, stage.wdir, log_path(self.root, stage), env, started=started)

    def run_all(
        self, stages: list[PendingStage], claims: Claims | None = None, failed: Container[str] = ()
    ) -> Iterator[tuple[PendingStage, BaseException | None]]:
        """Each stage with its outcome (None: it ran), started in `stages`' order as soon as the stages it
        reads have run and are not in `failed` (the consumer's record, read after each outcome: a run's
        evaluation right after its own training, not after every training). With `claims`, a stage
        another sweep claims is left to it (`Elsewhere`), and one it recorded since is done
        (`DoneElsewhere`); what reads a stage that failed or was left comes out `Blocked`."""
        waiting, done, dropped = list(stages), set(), set()
        free_slots = list(range(self.jobs))
        running: dict[Future, tuple[PendingStage, int]] = {}
        pool = ThreadPoolExecutor(self.jobs)
        try:
            while waiting or running:
                before = len(waiting)
                for stage in list(waiting):
                    if stage.needs & dropped:
                        waiting.remove(stage)
                        dropped.add(stage.name)
                        yield stage, Blocked(", ".join(sorted(stage.needs & dropped)))
                    elif free_slots and stage.needs <= done:
                        waiting.remove(stage)
                        taken = claims.take(stage.name) if claims else None
                        if taken is None:
                            slot = free_slots.pop(0)
                            running[pool.submit(self._run_in_slot, stage, slot, claims)] = (stage, slot)
                            continue
                        (done if isinstance(taken, DoneElsewhere) else dropped).add(stage.name)
                        yield stage, taken
                if not running:
                    if len(waiting) == before:  # what is left reads stages outside the plan: none will come
                        for stage in waiting:
                            yield stage, Blocked(", ".join(sorted(stage.needs - done)))
                        return
                    continue  # what is left may read stages that ended in this pass: look again
                ended, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in ended:
                    stage, slot = running.pop(future)
                    free_slots.append(slot)
                    yield stage, future.exception()
                    (dropped if future.exception() or stage.name in failed else done).add(stage.name)
        finally:
            # On an interrupt, start nothing more (the running children got the same signal).
            pool.shutdown(cancel_futures=True)


def _visible_gpus() -> list[str]:
    if "CUDA_VISIBLE_DEVICES" in os.environ:
        return [gpu for gpu in os.environ["CUDA_VISIBLE_DEVICES"].split(",") if gpu]
    # Here only: the sweep, and each submitit job it starts, need no torch otherwise.
    import torch

    return [str(index) for index in range(torch.cuda.device_count())]
