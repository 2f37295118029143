"""Record in dvc.lock the current code of the stages a proven output-neutral change touched, for the
committed stages whose outputs are not on this machine (runs trained elsewhere), which `dvc commit`
cannot re-hash.

    .venv/bin/python scripts/restamp-lock.py --base bf12a31 --proof "quick: make check-reproduced, ..."

An edit that cannot change any output for valid inputs (a check, a message, a lock, a new setting
whose default is the old behaviour) still changes the code hashes every stage depends on, so DVC
would recompute every committed run. The project's rule: prove the edit neutral by rerunning at least
one stage of each kind it touches, check the outputs byte-identical and commit those entries; then
this script restamps the rest. For every profile it

1. finds, in a worktree of `--base` (the commit before the change), the stages that were already
   pending there: those are stale on their own account and keep their old entries;
2. in a copy of this checkout (git's files only, so no output is present, as in a fresh clone), with
   the profile materialised as params.yaml, finds the committed stages that are pending now, and for
   each one that was up to date at `--base` and whose outputs are absent here, saves its code and
   params dependencies (DVC's own hashing: `dep.save()`) and writes its lock entry, keeping the
   recorded hashes of its data dependencies and outputs.

The lock's new entries name nothing the proof did not cover: the proof is recorded, with the list of
restamped stages, in `--log` (default .scratch/restamp.log), for the commit message and the notes.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PROFILES = ("params.yaml", *sorted(path.name for path in REPO.glob("params-*.yaml")))
CODE = "src/"


def tracked_copy(source: Path, destination: Path, commit: str | None = None) -> None:
    """git's files of `source` (at `commit`, or as they are in the working tree) in `destination`."""
    if commit:
        subprocess.run(["git", "worktree", "add", "--detach", "-f", str(destination), commit], cwd=source,
                       check=True, capture_output=True)  # fmt: skip
        return
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=source,
                            capture_output=True, check=True).stdout.decode().split("\0")  # fmt: skip
    for name in filter(None, listed):
        if (source / name).is_file():
            (destination / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source / name, destination / name)
    subprocess.run(["git", "init", "-q"], cwd=destination, check=True)


PENDING = """
import sys
from dvc.repo import Repo
from densepolicy.sweep import find_pending
with Repo(".") as repo:
    plan = find_pending(repo, allow_missing=True)
print("\\n".join([*plan.upstream, *(stage.name for wave in plan.waves for stage in wave), *plan.after]))
"""


MATERIALISE = """
import sys
from pathlib import Path
try:
    from densepolicy.params.files import materialise
except ImportError:  # a base before the params package (5f7e7f8)
    from densepolicy.paramsfile import materialise
Path(sys.argv[2]).write_text(materialise(sys.argv[1])[0])
"""


def pending_at_base(base: Path) -> set[str]:
    """Stages pending at the base commit, profile by profile, each profile materialised by the base's own
    code (a profile extends another, params.yaml among them) before params.yaml is overwritten."""
    stale: set[str] = set()
    env = {**os.environ, "PYTHONPATH": str(base / "src")}
    profiles = ["params.yaml", *sorted(path.name for path in base.glob("params-*.yaml"))]
    with tempfile.TemporaryDirectory() as whole:
        for profile in profiles:
            subprocess.run([sys.executable, "-c", MATERIALISE, profile, f"{whole}/{profile}"], cwd=base, env=env,
                           check=True)  # fmt: skip
        original = (base / "params.yaml").read_text()
        for profile in profiles:
            (base / "params.yaml").write_text(Path(whole, profile).read_text())
            done = subprocess.run([sys.executable, "-c", PENDING], cwd=base, capture_output=True, text=True, env=env)
            if done.returncode:
                raise SystemExit(f"error: pending stages at the base with {profile}: {done.stderr.strip()[-300:]}")
            stale |= set(filter(None, done.stdout.splitlines()))
        (base / "params.yaml").write_text(original)
    return stale


def restamp(copy: Path, stale: set[str], locked: set[str]) -> tuple[list[str], list[str]]:
    """(restamped stages, committed stages left pending), profile by profile, in the copy's dvc.lock."""
    sys.path.insert(0, str(REPO / "src"))
    from dvc.dependency import ParamsDependency
    from dvc.repo import Repo

    from densepolicy.params.files import materialise
    from densepolicy.sweep import find_pending

    restamped, left = [], []
    for profile in PROFILES:
        (copy / "params.yaml").write_text(materialise(REPO / profile)[0])
        with contextlib.chdir(copy), Repo(str(copy)) as repo:  # DVC resolves a stage's paths from the cwd
            plan = find_pending(repo, allow_missing=True)
            pending = {*plan.upstream, *(s.name for wave in plan.waves for s in wave), *plan.after} & locked
            by_file: dict[str, list] = {}
            for stage in repo.index.stages:
                if stage.addressing not in pending:
                    continue
                if stage.addressing in stale or any(out.exists for out in stage.outs if out.use_cache):
                    left.append(stage.addressing)
                    continue
                for dep in stage.deps:
                    if isinstance(dep, ParamsDependency) or str(dep.def_path).startswith(CODE):
                        dep.save()
                by_file.setdefault(stage.path, []).append(stage)
                restamped.append(stage.addressing)
            # One write of the lock per profile: `stage.dump` rewrites the whole 626 KB dvc.lock for each
            # stage, about 5 s each beside two training runs, 70 min for the 175 stages of 5f12ad1.
            for stages in by_file.values():
                stages[0].dvcfile.dump_stages(stages, update_pipeline=False)
    return restamped, left


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--base", required=True, help="the commit before the output-neutral change")
    parser.add_argument("--proof", required=True, help="which stages were rerun, byte-identical, on the new code")
    parser.add_argument("--log", type=Path, default=REPO / ".scratch" / "restamp.log")
    args = parser.parse_args()
    import yaml

    locked = set(yaml.safe_load((REPO / "dvc.lock").read_text())["stages"])
    with tempfile.TemporaryDirectory() as base_dir, tempfile.TemporaryDirectory() as copy_dir:
        base, copy = Path(base_dir) / "base", Path(copy_dir)
        tracked_copy(REPO, base, args.base)
        try:
            stale = pending_at_base(base)
        finally:
            with contextlib.suppress(subprocess.CalledProcessError):
                subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=REPO, check=True)
        tracked_copy(REPO, copy)
        restamped, left = restamp(copy, stale, locked)
        shutil.copy2(copy / "dvc.lock", REPO / "dvc.lock")
    args.log.parent.mkdir(parents=True, exist_ok=True)
    report = [
        f"proof: {args.proof}",
        f"base: {args.base}; stale there already: {len(stale & locked)} committed stages",
        f"restamped ({len(restamped)}): {' '.join(sorted(restamped))}",
        f"left pending ({len(left)}): {' '.join(sorted(left))}",
    ]
    args.log.write_text("\n".join(report) + "\n")
    print("\n".join(line[:300] for line in report))


if __name__ == "__main__":
    main()
