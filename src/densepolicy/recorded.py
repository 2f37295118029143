"""What dvc.lock records of a run's stages, and whether the files here are the bytes it records.

dvc.lock holds every stage's output hashes: DVC's md5 of a file's bytes, and of a folder the md5 of
its listing (`folder_md5`). A run's outputs carry no hash of their own (their bytes are committed and
keep their format), so a reader checks them against the lock, but only where the lock describes the
training on disk: where the run's training log is the one the lock records. A run trained outside
DVC (a background grid) has another log until its entry is written, and is not checked against the
entry of the training it replaced.

    runs/evidence/dense-pointcloud/hammer-v3/seed0/checkpoints: epoch_00400.safetensors is not the file dvc.lock
    records for train@evidence-dense-pointcloud-hammer-v3-0, whose training log this is: damaged or changed ...
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import yaml

from .layout import Run

_CHUNK = 1 << 20
_PARSED: dict[tuple[Path, str], dict] = {}  # the last lock parsed: (root, md5 of its bytes) -> its stages


def file_md5(path: Path) -> str:
    digest = hashlib.md5()
    with open(path, "rb") as file:
        while chunk := file.read(_CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


def listing(folder: Path) -> list[dict[str, str]]:
    """A folder as DVC lists it: each file's md5 and its path inside the folder, sorted by path."""
    files = (path for path in folder.rglob("*") if path.is_file())
    return sorted(({"md5": file_md5(path), "relpath": path.relative_to(folder).as_posix()} for path in files),
                  key=lambda entry: entry["relpath"])  # fmt: skip


def folder_md5(entries: list[dict[str, str]]) -> str:
    """DVC's hash of a folder: the md5 of its listing as JSON, with ".dir" after it (dvc-data's Tree.digest)."""
    return hashlib.md5(json.dumps(entries, sort_keys=True).encode()).hexdigest() + ".dir"


@dataclass(frozen=True)
class Lock:
    """dvc.lock's stages, read once; an empty one where the project has no lock."""

    root: Path
    stages: dict

    @classmethod
    def of(cls, root: Path) -> Lock:
        """The project's lock as it is now, parsed once per content (aggregate reads every run's evaluation, and
        the lock of every profile is a megabyte of YAML: 0.5-1 s to parse here, 2 ms to hash)."""
        path = root / "dvc.lock"
        try:
            text = path.read_bytes()
        except FileNotFoundError:
            return cls(root, {})
        key = (root, hashlib.md5(text).hexdigest())
        if key not in _PARSED:
            try:
                stages = yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))["stages"]
            except (yaml.YAMLError, TypeError, KeyError):
                raise ValueError(f"{path}: not a DVC lock file (no `stages:` mapping); restore it with git") from None
            _PARSED.clear()
            _PARSED[key] = stages if isinstance(stages, dict) else {}
        return cls(root, _PARSED[key])

    def hash_of(self, stage: str, path: Path, section: str = "outs") -> str | None:
        """The md5 the lock records for `path` among `stage`'s outs (or deps), None where it records none."""
        relative = Path(os.path.relpath(path, self.root)).as_posix()
        entries = self.stages.get(stage, {}).get(section, [])
        return next((entry.get("md5") for entry in entries if entry.get("path") == relative), None)

    def describes_training(self, run: Run) -> bool:
        """Whether the run's training log on disk is the one the lock records for its train stage."""
        recorded = self.hash_of(run.train_stage, run.train_log)
        return recorded is not None and run.train_log.is_file() and file_md5(run.train_log) == recorded

    def check_checkpoints(self, run: Run) -> None:
        """The run's checkpoints are the bytes the lock records for its training, where it describes it; a
        ValueError in one line naming the file that differs (where DVC's cache holds the listing) otherwise."""
        recorded = self.hash_of(run.train_stage, run.checkpoint_dir)
        if recorded is None or not self.describes_training(run):
            return
        entries = listing(run.checkpoint_dir)
        if folder_md5(entries) == recorded:
            return
        cached = self.root / ".dvc" / "cache" / "files" / "md5" / recorded[:2] / recorded[2:]
        try:
            expected = {entry["relpath"]: entry["md5"] for entry in json.loads(cached.read_text())}
            differ = [entry["relpath"] for entry in entries if expected.get(entry["relpath"]) != entry["md5"]]
        except (OSError, ValueError, TypeError, KeyError):
            differ = []
        which = f"{', '.join(differ)} {'is' if len(differ) == 1 else 'are'} not the file" if differ else "not the files"
        raise ValueError(f"{run.checkpoint_dir}: {which} dvc.lock records for {run.train_stage}, whose training log "
                         f"this is: damaged or changed since; `dvc checkout {run.train_stage}` restores them, or "
                         f"retrain the run (`dvc repro --force {run.train_stage}`)")  # fmt: skip

    def check_evaluation_current(self, run: Run) -> None:
        """Where the lock records the run's eval.json as it is here, it scored the checkpoints of the training on
        disk: the training log is the recorded one, and the checkpoints the evaluation read are the ones that
        training made. A ValueError in one line otherwise: an evaluation of an earlier training."""
        recorded = self.hash_of(run.evaluate_stage, run.evaluation)
        if recorded is None or file_md5(run.evaluation) != recorded:
            return  # an evaluation the lock does not record (yet): dated by its test points only
        redo = f"rerun `dvc repro {run.evaluate_stage}`"
        if run.train_log.is_file() and not self.describes_training(run):
            raise ValueError(f"{run.evaluation}: the evaluation dvc.lock records, but {run.train_log} is not the log "
                             f"of the training it scored: the run was trained again since; {redo}")  # fmt: skip
        scored = self.hash_of(run.evaluate_stage, run.checkpoint_dir, "deps")
        trained = self.hash_of(run.train_stage, run.checkpoint_dir)
        if None not in (scored, trained) and scored != trained:
            raise ValueError(f"{run.evaluation}: scored checkpoints {scored}, but dvc.lock records {trained} for "
                             f"{run.train_stage}: an evaluation of an earlier training; {redo}")  # fmt: skip
