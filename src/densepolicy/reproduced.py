"""Did a rerun reproduce the committed results? `make check-reproduced` reruns every stage of the profile
(`dvc repro --force`) and then calls this:

    python -m densepolicy.reproduced

It compares the working tree with the last commit: every changed file under results/ and every stage of
dvc.lock whose outputs' hashes changed is either a timing (wall-clock figures: results/<scale>/timings/, the profile
stage's measurements and the two figures drawn from them) or a result. No changed result: reproduced,
bit for bit, and the exit status is 0; otherwise the changed results are listed and it is 1.

A run's bits hold on another machine only where torch picks the same kernels: the same instruction set
(`torch.backends.cpu.get_cpu_capability()`), torch and thread count. An AVX-512 machine gives an AVX2 one's
bits with its kernels capped at AVX2, as far as measured (`AVX2_CAPS`, which `make ... ISA=avx2` exports).
Each run records the machine that trained and evaluated it (`runtime.machine`, in its timings). So, per run of
the profile (`--params`, default params.yaml), it first says whether this machine can be expected to reproduce
the run bit for bit (`--expect` says only that, before a rerun). A changed run that cannot be (no record, from
before runs kept one, or another machine's kernels) is compared by its success instead: the rerun's top-5
against the committed one's, with the bootstrap interval over the evaluation's shared starts (`comparison`).
Within the spread, it and the profile's tables drawn from it are not counted against the rerun, and the
verdict says so: reproduced within the spread, not bit for bit.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import yaml

from .layout import Layout, Run, grid

# Files that hold wall-clock figures, and the stages that write them: they change on every rerun.
TIMING_FILES = re.compile(r"^results/[^/]+/(timings/|latency/|figures/fig_inference/|figures/fig_training_efficiency/)")
TIMING_STAGES = re.compile(r"^(latency@.*|notebooks@.*-(fig_inference|fig_training_efficiency))$")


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


# torch's (ATen, oneDNN, MKL) and numpy's kernels capped at AVX2. On an AVX-512 AMD EPYC the first 3 epochs of
# the cpu profile's 3D Dense on Hammer then equalled the log an AVX2 machine committed, where the kernels picked
# there moved epoch 1's loss in the 8th digit (scripts/cross-cpu-check.py); and numpy's cap alone made Door's
# demo store (the planning expert's numpy) as the AVX2 machine did, where its AVX-512 paths gave other bytes
# (docs/reproducibility.md). torch reports AVX2 under ATen's cap alone, so they count only together.
AVX2_CAPS = {
    "ATEN_CPU_CAPABILITY": "avx2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "MKL_ENABLE_INSTRUCTIONS": "AVX2",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
}


def caps_in_part(environ=os.environ) -> list[str]:
    """The AVX2_CAPS variables not set to their cap where others are: ATen capped alone makes torch report
    AVX2 while oneDNN, MKL and numpy still run AVX-512 kernels."""
    capped = [key for key, value in AVX2_CAPS.items() if environ.get(key, "").lower() == value.lower()]
    return [key for key in AVX2_CAPS if key not in capped] if capped else []


def committed(path: Path | str) -> str | None:
    """The file's text at HEAD, None where HEAD has none."""
    shown = subprocess.run(["git", "show", f"HEAD:{Path(path).as_posix()}"], capture_output=True, text=True)
    return shown.stdout if shown.returncode == 0 else None


def expectation(run: Run, threads: int, here: dict) -> str | None:
    """None where this machine (`here`, `runtime.machine`) can be expected to give `run`'s committed bits,
    trained and evaluated with `threads` torch threads; else why not."""
    trained, evaluated = committed(run.machine_record), committed(run.eval_timing)
    records = [json.loads(trained) if trained else None, json.loads(evaluated).get("machine") if evaluated else None]
    if None in records:
        return "no machine record: made before runs kept one"
    differ = []
    for stage, record in zip(("trained", "evaluated"), records):
        differ += [f"{stage} with {key} {record.get(key)}, here {here[key]}" for key in ("cpu_capability", "torch")
                   if record.get(key) != here[key]]  # fmt: skip
        differ += [f"{stage} on {record.get('threads')} threads"] if record.get("threads") != threads else []
    if missing := caps_in_part():
        differ.append(f"kernels capped at AVX2 in part: {', '.join(missing)} not set (ISA=avx2 sets them all)")
    elif here["cpu_capability"] == "AVX512" and any(r.get("cpu_capability") == "AVX2" for r in records):
        differ.append("ISA=avx2 caps this machine's kernels at AVX2, whose bits it then gives")
    return "; ".join(dict.fromkeys(differ)) or None


def success_within_spread(run: Run) -> tuple[bool, str]:
    """Whether the rerun's top-5 is within the spread of the committed one's (the bootstrap over the starts
    both share), and the line that says so."""
    from .comparison import bootstrap_difference

    old, new = json.loads(committed(run.evaluation)), json.loads(run.evaluation.read_text())
    points = [[[bool(s) for s in point["successes"]] for point in ev["test_points"]] for ev in (new, old)]
    difference, low, high = bootstrap_difference([points[0]], [points[1]])
    within = low <= 0 <= high
    said = "within the spread" if within else "BEYOND THE SPREAD"
    return (
        within,
        f"top-5 {100 * new['top5_success']:.0f} against {100 * old['top5_success']:.0f} committed: "
        f"{100 * difference:+.0f} [{100 * low:+.0f}, {100 * high:+.0f}], {said}",
    )


def runs_of(params: Path) -> tuple[list[Run], int]:
    """The profile's runs whose results HEAD holds, and its torch threads per run."""
    from .params.settings import load_settings

    settings = load_settings(params)
    return [run for run in grid(settings, Layout.of(settings)) if committed(run.evaluation)], settings.train.threads


def run_of_change(item: str, runs: list[Run]) -> Run | None:
    """The run a changed file or lock stage belongs to, None for a profile-wide one (tables, demos, notebooks)."""
    for run in runs:
        if item.startswith(f"{run.result_dir.as_posix()}/") or item.split("@")[-1] == run.stage:
            return run
    return None


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--params", type=Path, default=Path("params.yaml"), help="the profile (default: params.yaml)")
    parser.add_argument("--expect", action="store_true", help="only say which runs this machine can reproduce bit "
                        "for bit, before a rerun")  # fmt: skip
    args = parser.parse_args(argv)
    runs, expected = [], {}
    if args.params.is_file():
        from .runtime import machine

        runs, threads = runs_of(args.params)
        here = machine()
        expected = {run: expectation(run, threads, here) for run in runs}
        print(f"this machine: {here['cpu']}, torch {here['torch']} kernels {here['cpu_capability']}")
        for run, why in expected.items():
            print(f"{run.name}: " + ("bit for bit expected here" if why is None else f"not bit for bit here: {why}"))
    if args.expect:
        return 0
    lock = committed("dvc.lock")
    with open("dvc.lock") as current:
        results, timings = verdict(changed_files(), changed_stages(yaml.safe_load(lock), yaml.safe_load(current)))
    for item in timings:
        print(f"timing (changes on every run): {item}")
    owners = {item: run_of_change(item.removeprefix("dvc.lock: "), runs) for item in results}
    excused = set()
    for run in dict.fromkeys(run for run in owners.values() if run):
        if expected.get(run) is not None:
            within, said = success_within_spread(run)
            print(f"{run.name}: not bit for bit here, compared by success: {said}")
            excused |= {run} if within else set()
    # The tables and figures drawn from the runs change with them, where every changed run is excused.
    every_run_excused = bool(excused) and excused == {run for run in owners.values() if run}
    excused_items = [item for item, run in owners.items()
                     if run in excused or (run is None and every_run_excused and not _demos(item))]  # fmt: skip
    for item in excused_items:
        print(f"changed with a run not expected bit for bit, within the spread: {item}")
    results = [item for item in results if item not in excused_items]
    if results:
        for item in results:
            print(f"RESULT CHANGED: {item}")
        print(f"not reproduced: {len(results)} results differ from the commit (`git diff` shows how)")
        return 1
    if excused_items:
        print(f"reproduced within the spread: {len(excused)} runs not bit for bit on this machine's kernels, each "
              f"within the spread of its committed success; every other result bit for bit")  # fmt: skip
        return 0
    print(f"reproduced: no result differs from the commit ({len(timings)} timing files and lock entries changed)")
    return 0


def _demos(item: str) -> bool:
    """A demo store or its summary: made by the simulator, not by torch's kernels, so never excused."""
    return "/demos/" in item or item.startswith("dvc.lock: demos")


if __name__ == "__main__":
    sys.exit(main())
