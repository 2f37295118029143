"""Which sweep runs which stage, so that two sweeps of one checkout share its pending stages.

Before a sweep starts a stage it claims it, in `.scratch/sweep/claims/<stage>`: a file of holders, one
`<pid> <start>` line each, the sweep and then the stage's command. A claim is live while one of its
holders is (the pid with the start time it had: a pid alone may name a later process that reused it),
so a command that a killed sweep left running keeps its stage, and no second sweep runs it beside that
orphan, both writing one run's resumable state. When a sweep has recorded a stage the file says `done`:
a sweep that planned before then takes the stage as done, and one that plans later finds it up to date
in dvc.lock (or its eval.json). A claim is read and written under `.lock` in the same folder.
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .plan import LOG_DIR

DONE = "done"


class Elsewhere(Exception):
    """Another sweep of this checkout runs the stage now (the message names its live holders)."""


class DoneElsewhere(Exception):
    """Another sweep recorded the stage after this one planned it."""


def process_start(pid: int) -> str | None:
    """When process `pid` started (clock ticks after boot, field 22 of /proc/<pid>/stat), None if there is
    none or it has ended (a zombie: a killed sweep's stage waits there for a reaper that may never come):
    with its pid, this names one live process."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None if len(fields) < 20 or fields[0] in ("Z", "X") else fields[19]


class Claims:
    """The claims of one sweep, which planned at `planned_at` (time.time())."""

    def __init__(self, root: Path, planned_at: float):
        self.folder, self.planned_at = root / LOG_DIR / "claims", planned_at
        self.folder.mkdir(parents=True, exist_ok=True)

    @contextmanager
    def _locked(self) -> Iterator[None]:
        with (self.folder / ".lock").open("w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            yield

    def _path(self, stage: str) -> Path:
        return self.folder / stage

    def _live_holders(self, path: Path) -> list[int]:
        lines = path.read_text().splitlines() if path.exists() else []
        holders = [line.split() for line in lines if line != DONE]
        return [int(fields[0]) for fields in holders if len(fields) == 2 and process_start(int(fields[0])) == fields[1]]

    def take(self, stage: str) -> Exception | None:
        """None when `stage` is now this sweep's; else why not: `Elsewhere` (another sweep's live claim) or
        `DoneElsewhere` (recorded by another sweep since this one planned)."""
        path = self._path(stage)
        with self._locked():
            live = [pid for pid in self._live_holders(path) if pid != os.getpid()]
            if live:
                return Elsewhere(f"another sweep runs it (pid {', '.join(map(str, live))})")
            if path.exists() and path.read_text() == DONE + "\n" and path.stat().st_mtime >= self.planned_at:
                return DoneElsewhere("recorded by another sweep since this one planned")
            path.write_text("")
            self._hold(path, os.getpid())
        return None

    def hold(self, stage: str, pid: int) -> None:
        """Add process `pid` (the stage's command) to the holders of this sweep's claim on `stage`."""
        with self._locked():
            self._hold(self._path(stage), pid)

    @staticmethod
    def _hold(path: Path, pid: int) -> None:
        with path.open("a") as out:
            out.write(f"{pid} {process_start(pid)}\n")

    def finish(self, stage: str, recorded: bool) -> None:
        """Let go of `stage`: `done` when this sweep recorded it, else free for the next sweep."""
        with self._locked():
            if recorded:
                self._path(stage).write_text(DONE + "\n")
            else:
                self._path(stage).unlink(missing_ok=True)

    def others_live(self) -> list[str]:
        """The stages another live sweep (or a command one left running) holds now."""
        with self._locked():
            paths = [path for path in self.folder.iterdir() if path.name != ".lock"]
            return sorted(path.name for path in paths if set(self._live_holders(path)) - {os.getpid()})
