"""Did a rerun reproduce the committed results? `make check-reproduced` reruns every stage of the profile
(`dvc repro --force`) and then calls this:

    python -m densepolicy.reproduced

It compares the working tree with the last commit: every changed file under results/ and every stage of
dvc.lock whose outputs' hashes changed is either a timing (wall-clock figures: results/<scale>/timings/, the profile
stage's measurements and the two figures drawn from them) or a result. No changed result: reproduced,
bit for bit, and the exit status is 0; otherwise the changed results are listed and it is 1.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys

import yaml

# Files that hold wall-clock figures, and the stages that write them: they change on every rerun.
TIMING_FILES = re.compile(r"^results/[^/]+/(timings/|profile/|figures/fig_inference/|figures/fig_training_efficiency/)")
TIMING_STAGES = re.compile(r"^(profile@.*|notebooks@.*-(fig_inference|fig_training_efficiency))$")


def changed_files(root: str = ".") -> list[str]:
    """Paths under results/ that differ from the last commit (modified, added, deleted, untracked)."""
    out = subprocess.run(
        ["git", "status", "--porcelain", "--untracked-files=all", "--", "results"],
        cwd=root, capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    return sorted(line[3:].strip('"') for line in out.splitlines() if line)


def changed_stages(committed: dict, current: dict) -> list[str]:
    """Stages of dvc.lock whose outputs' hashes differ between two parsed lock files (a stage whose code
    or params hashes changed but whose outputs came out the same reproduced them)."""
    old, new = committed.get("stages", {}), current.get("stages", {})
    return sorted(
        name for name in old.keys() | new.keys() if old.get(name, {}).get("outs") != new.get(name, {}).get("outs")
    )


def verdict(files: list[str], stages: list[str]) -> tuple[list[str], list[str]]:
    """(changed results, changed timings) among the changed files and lock stages."""
    results = [f for f in files if not TIMING_FILES.match(f)] + [
        f"dvc.lock: {s}" for s in stages if not TIMING_STAGES.match(s)
    ]
    timings = [f for f in files if TIMING_FILES.match(f)] + [f"dvc.lock: {s}" for s in stages if TIMING_STAGES.match(s)]
    return results, timings


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.parse_args(argv)
    committed = subprocess.run(["git", "show", "HEAD:dvc.lock"], capture_output=True, text=True, check=True).stdout
    with open("dvc.lock") as lock:
        current = yaml.safe_load(lock)
    results, timings = verdict(changed_files(), changed_stages(yaml.safe_load(committed), current))
    for item in timings:
        print(f"timing (changes on every run): {item}")
    if results:
        for item in results:
            print(f"RESULT CHANGED: {item}")
        print(f"not reproduced: {len(results)} results differ from the commit (`git diff` shows how)")
        return 1
    print(f"reproduced: no result differs from the commit ({len(timings)} timing files and lock entries changed)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
