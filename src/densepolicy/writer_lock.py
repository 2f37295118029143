"""One writer per output: an exclusive lock that dies with the process holding it.

    with exclusive(run_lock(run), f"run {run.name}"):        train.main and evaluate.main
        train(run, settings)

The lock is flock(2) on a lock file, held through an open descriptor: the kernel drops it when the
process ends, however it ends (`kill -9` too), so no stale lock is ever left to clean up. The holder
writes its pid and command line into the file; a second writer reads them and stops in one line:

    run dense-state/hammer-v3/seed0: pid 4242 (python -m densepolicy.train --variant dense-state ...) holds
    .scratch/locks/runs/quick/dense-state/hammer-v3/seed0.lock; one writer at a time: wait for it to end or stop it

Which outputs have a lock of their own:

    .scratch/locks/runs/<scale>/<variant>/<task>/seed<s>.lock   a run: its train and evaluate stages
    .scratch/locks/demos/<scale>/<task>.lock                    a task's demo store (the demos stage)
    .scratch/locks/sweep.lock                                   the checkout's params.yaml and dvc.lock

A sweep holds the checkout's lock shared (`shared`): two sweeps of the same params.yaml share its
pending stages (sweep/claims.py). Writing params.yaml takes it exclusively: a sweep with another
profile, or scripts/commit-finished.py, stops while a sweep runs. The lock is a file of its own, so the
stages a sweep starts take their runs' locks beside it. Each lock file lies apart from the run's
`.scratch/<scale>/<run>/` folder: training deletes that folder when it publishes, and the sweep reads
its presence as an unfinished training (sweep/plan.py `trained`).
"""

from __future__ import annotations

import fcntl
import os
import shlex
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .layout import Layout, Run

LOCKS = Path(".scratch") / "locks"
# How long a second writer waits for a holder that has the lock but has not written its name yet.
_NAME_WAIT_S = 2.0


class Held(ValueError):
    """Another process holds the lock; the message is one line naming its pid and command."""


def run_lock(run: Run) -> Path:
    return run.layout.root / LOCKS / "runs" / run.layout.scale / f"{run.name}.lock"


def demos_lock(layout: Layout, task: str) -> Path:
    return layout.root / LOCKS / "demos" / layout.scale / f"{task}.lock"


def sweep_lock(root: Path) -> Path:
    return root / LOCKS / "sweep.lock"


class Holding:
    """An exclusive lock held now (what `exclusive` gives its block)."""

    def __init__(self, descriptor: int):
        self.descriptor = descriptor

    def share(self) -> None:
        """Hold it shared from here on, as `shared` does: the sweep once it has written params.yaml, so that
        a second sweep of the same params.yaml runs beside it and one that would rewrite it stops."""
        os.ftruncate(self.descriptor, 0)
        fcntl.flock(self.descriptor, fcntl.LOCK_SH)


@contextmanager
def exclusive(path: Path, what: str) -> Iterator[Holding]:
    """Hold the lock at `path` for the block, or raise `Held` at once if another process holds it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    # Opened without truncating: the file holds the current holder's name until this process has the lock.
    descriptor = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        _take(descriptor, path, what, fcntl.LOCK_EX)
        # On one line, as the second writer's message is (`python -c` takes whole scripts).
        command = shlex.join(sys.orig_argv).replace("\n", "\\n")
        os.ftruncate(descriptor, 0)
        os.pwrite(descriptor, f"{os.getpid()}\n{command}\n".encode(), 0)
        try:
            yield Holding(descriptor)
        finally:
            # Emptied before the kernel drops the lock, so the file never names a process that has let go.
            os.ftruncate(descriptor, 0)
    finally:
        os.close(descriptor)


@contextmanager
def shared(path: Path, what: str) -> Iterator[None]:
    """Hold the lock at `path` for the block beside other shared holders, or raise `Held` at once if a
    process holds it exclusively. Shared holders write no name (there may be several)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    descriptor = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        _take(descriptor, path, what, fcntl.LOCK_SH)
        yield
    finally:
        os.close(descriptor)


def _take(descriptor: int, path: Path, what: str, kind: int) -> None:
    """The lock (`kind`: LOCK_EX or LOCK_SH), or `Held` naming its holder. An exclusive holder writes its
    name just after taking the lock and empties the file just before letting go, so an empty file is a
    holder about to write or to leave, or shared holders: it is read again, and the lock tried again, for
    a moment."""
    deadline = time.monotonic() + _NAME_WAIT_S
    while True:
        try:
            fcntl.flock(descriptor, kind | fcntl.LOCK_NB)
            return
        except BlockingIOError:
            pid, _, command = os.pread(descriptor, 65536, 0).decode(errors="replace").partition("\n")
        if command.endswith("\n") or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    holder = (
        f"pid {pid.strip()} ({command.strip()})"
        if pid.strip()
        else "processes sharing it (sweeps of the same params.yaml), or one that has not written its pid yet,"
    )
    raise Held(f"{what}: {holder} holds {path}; one writer at a time: wait for it to end or stop it")
