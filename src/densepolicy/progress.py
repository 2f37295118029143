"""The sweep's live status and its summary at the end.

While a wave runs, one status line says how many stages are done, which run now with their own
progress (the last tqdm state in each stage's log: `epoch 57/100`, `demo 3/10`), the elapsed time
and an estimate of what is left. On a terminal the line is redrawn in place; elsewhere (CI, a log
file, SLURM) it is printed as a plain line every `interval` seconds. The estimate comes from the
wall times the stages themselves recorded (results/<scale>/timings/: training epochs, evaluations,
demos), for the same run where it ran before, else the mean of its kind.
"""

from __future__ import annotations

import json
import re
import shutil
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

from .layout import Layout, Run

# The commands of dvc.yaml's run stages; their arguments name the run and its timing file.
STAGE_COMMAND = re.compile(r"-m densepolicy\.(?P<kind>train|evaluate|demos)\b(?P<args>.*)")
STAGE_ARGUMENT = re.compile(r"--(variant|task|seed) (\S+)")
# A tqdm state: "<desc>:  57%|#####     | 57/100 [..." (the bar's own characters vary).
TQDM_STATE = re.compile(r"(?P<desc>[^\r\n|]*?):\s+\d+%\|[^|\r\n]*\|\s*(?P<done>\d+)/(?P<total>\d+)")


def stage_kind(cmd: str) -> tuple[str, dict[str, str]] | None:
    """("train" | "evaluate" | "demos", its --variant/--task/--seed) of a run stage's command."""
    match = STAGE_COMMAND.search(cmd)
    return (match["kind"], dict(STAGE_ARGUMENT.findall(match["args"]))) if match else None


def recorded_seconds(cmd: str, layout: Layout) -> float | None:
    """The wall time this stage's command took when it last ran here, from its timings file."""
    kind = stage_kind(cmd)
    if kind is None:
        return None
    kind, args = kind
    try:
        if kind == "demos":
            return float(json.loads(layout.demo_timing(args["task"]).read_text())["seconds"])
        run = Run(args["variant"], args["task"], int(args["seed"]), layout)
        if kind == "train":
            return sum(float(json.loads(line)["seconds"]) for line in run.train_timing.read_text().splitlines())
        return float(json.loads(run.eval_timing.read_text())["seconds"])
    except (FileNotFoundError, KeyError, ValueError, json.JSONDecodeError):
        return None


def estimates(commands: dict[str, str], layout: Layout) -> dict[str, float | None]:
    """Expected seconds per stage: its own recorded time, else the mean of the recorded times of the
    same kind (train, evaluate, demos) among these stages, else None."""
    recorded = {name: recorded_seconds(cmd, layout) for name, cmd in commands.items()}
    kinds = {name: (stage_kind(cmd) or ("",))[0] for name, cmd in commands.items()}
    by_kind: dict[str, list[float]] = {}
    for name, seconds in recorded.items():
        if seconds is not None:
            by_kind.setdefault(kinds[name], []).append(seconds)
    means = {kind: sum(values) / len(values) for kind, values in by_kind.items()}
    return {name: seconds if seconds is not None else means.get(kinds[name]) for name, seconds in recorded.items()}


TAIL_BYTES = 8192  # a log's end that `log_progress` reads: some 50 states of a training bar


def log_progress(log: Path) -> tuple[str, int, int] | None:
    """(description, done, total) of the outermost progress bar's last state in a stage's log: of nested
    bars (evaluation: test points, then episodes) the one that appears first."""
    try:
        with log.open("rb") as file:
            start = max(0, log.stat().st_size - TAIL_BYTES)
            file.seek(start)
            tail = file.read().decode(errors="replace")
    except FileNotFoundError:
        return None
    if start:  # the tail's first state may begin inside its description: from the first state it holds whole
        line_end = re.search(r"[\r\n]", tail)
        tail = tail[line_end.start() :] if line_end else ""
    states = list(TQDM_STATE.finditer(tail))
    if not states:
        return None
    outermost = states[0]["desc"].strip()
    last = next(state for state in reversed(states) if state["desc"].strip() == outermost)
    return outermost, int(last["done"]), int(last["total"])


def duration(seconds: float) -> str:
    minutes, seconds = divmod(int(seconds), 60)
    return f"{minutes // 60}:{minutes % 60:02d}:{seconds:02d}" if minutes >= 60 else f"{minutes}:{seconds:02d}"


@dataclass
class WaveReport:
    stages: int
    seconds: float = 0.0
    failed: list[str] = field(default_factory=list)


class Status:
    """Status of one sweep: `start_wave`, `finished` per stage, `close`; a thread redraws or prints it."""

    def __init__(self, logs: dict[str, Path], expected: dict[str, float | None], slots: int, waves: int,
                 stream: TextIO | None = None, interval: float | None = None):  # fmt: skip
        self.logs, self.expected, self.slots, self.waves = logs, expected, max(1, slots), waves
        self.stream = stream or sys.stdout  # looked up now: the caller may have replaced it
        self.live = self.stream.isatty()
        self.interval = interval if interval is not None else (1.0 if self.live else 60.0)
        # Wall-clock times throughout (log files' times are compared with the wave's start); a stage's own
        # elapsed time counts from when the status first saw it running.
        self.started = time.time()
        self.wave, self.wave_stages, self.wave_started, self.done = 0, [], self.started, set()
        self.reports: list[WaveReport] = []
        self.seen_running: dict[str, float] = {}  # when each stage was first seen running
        self._lock, self._stop, self._thread = threading.Lock(), threading.Event(), None

    def start_wave(self, stages: list[str]) -> None:
        with self._lock:
            self.wave += 1
            self.wave_stages, self.wave_started = stages, time.time()
            self.reports.append(WaveReport(len(stages)))
        if self._thread is None:
            self._thread = threading.Thread(target=self._refresh, daemon=True)
            self._thread.start()

    def finished(self, name: str, error: str | None = None) -> None:
        """A stage ended: its line (and the error's last line and log at once), then the status again."""
        with self._lock:
            self.done.add(name)
            report = self.reports[-1]
            report.seconds = time.time() - self.wave_started
            if error is None:
                self._print(f"  done   {name} ({duration(report.seconds)} into wave {self.wave})")
            else:
                report.failed.append(name)
                self._print(f"  FAILED {name}: {error} (log: {self.logs[name]})")

    def skipped(self, name: str, why: str) -> None:
        """A stage this sweep does not run (another sweep runs it, or ran it): its line, then the status."""
        with self._lock:
            self.done.add(name)
            self._print(f"  left   {name}: {why}")

    def line(self) -> str:
        """The status now: elapsed, the wave and its stages done, the time left, the running stages with
        their progress (each as its matrix item: `quick-dense-state-hammer-v3-0 57/100`)."""
        now = time.time()
        running = self._note_running(now)
        progress = {name: log_progress(self.logs[name]) for name in running}
        shown = []
        for name, bar in progress.items():
            item = name.partition("@")[2] or name
            shown.append(f"{item} {bar[1]}/{bar[2]}" if bar else item)
        done = sum(name in self.done for name in self.wave_stages)
        left = self._left(progress, now)
        text = (
            f"sweep {duration(now - self.started)} | wave {self.wave}/{self.waves}: {done}/{len(self.wave_stages)} done"
        )
        text += f", about {duration(left)} left" if left is not None else ", time left unknown"
        return text + (f" | running: {', '.join(shown)}" if shown else "")

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self.live:
            self.stream.write("\r\x1b[K")
            self.stream.flush()

    def _note_running(self, now: float) -> list[str]:
        """The wave's stages running now; each one's start is when it was first seen running."""
        running = [name for name in self.wave_stages if name not in self.done and self._started(name)]
        for name in running:
            self.seen_running.setdefault(name, now)
        return running

    def _started(self, name: str) -> bool:
        """Whether the stage runs now: its log was written since the wave began (the stage opens it)."""
        log = self.logs[name]
        return log.exists() and log.stat().st_mtime >= self.wave_started - 1.0

    def _left(self, running: dict[str, tuple[str, int, int] | None], now: float) -> float | None:
        """Seconds left in this wave, shared out over the slots: for a running stage (with its progress bar's
        state) what the bar says is left at its rate so far (else its expected time less its elapsed), for
        a waiting one its expected time; None while one of them has neither."""
        total = 0.0
        for name in self.wave_stages:
            if name in self.done:
                continue
            expected = self.expected.get(name)
            if name in running:
                elapsed, progress = now - self.seen_running[name], running[name]
                if progress and progress[1]:
                    total += elapsed * (progress[2] - progress[1]) / progress[1]
                    continue
                if expected is not None:
                    total += max(expected - elapsed, 0.0)
                    continue
            if expected is None:
                return None
            total += expected
        unfinished = sum(name not in self.done for name in self.wave_stages)
        return total / min(self.slots, max(1, unfinished))

    def _refresh(self) -> None:
        # Stages are looked for every second, whatever the printing interval: off a terminal a line comes
        # every minute, and a stage first seen then would have its rate, so the time left, from a minute
        # too little (the quick profile's first line said about 1:08 left of a wave that took minutes).
        printed = time.time()
        while not self._stop.wait(min(1.0, self.interval)):
            with self._lock:
                now = time.time()
                self._note_running(now)
                if now - printed >= self.interval:
                    self._print(None)
                    printed = now

    def _print(self, message: str | None) -> None:
        """A message line (None: only the status); on a terminal the status is then redrawn below it."""
        if self.live:
            width = shutil.get_terminal_size().columns
            text = "\r\x1b[K" + (message + "\n" if message else "") + self.line()[: width - 1]
            self.stream.write(text)
        else:
            self.stream.write((message if message is not None else self.line()) + "\n")
        self.stream.flush()

    def summary(self, skipped: dict[str, str], up_to_date: int, results: Path) -> str:
        """What ran and how long each wave took, what did not and why, and where to look."""
        lines = [f"sweep summary ({duration(time.time() - self.started)} in all):"]
        for index, report in enumerate(self.reports, 1):
            failed = f", {len(report.failed)} failed" if report.failed else ""
            wave = f"wave {index}: " if len(self.reports) > 1 else ""
            lines.append(f"  {wave}{report.stages} stages in {duration(report.seconds)}{failed}")
        if up_to_date:
            lines.append(f"  {up_to_date} run stages were up to date (committed in dvc.lock) and did not run")
        for name, reason in skipped.items():
            lines.append(f"  not finished: {name}: {reason.splitlines()[0]}")
        lines += [
            f"  results: {results}/ (tables: table_sim.csv, curves.csv; per run: runs/<variant>/<task>/seed<n>/)",
            f"  open first: {results}/figures/table_sim/table_sim.html (Table 1, ours beside the paper's)",
            "  explore: `make lab` opens the notebooks in JupyterLab",
        ]
        return "\n".join(lines)
