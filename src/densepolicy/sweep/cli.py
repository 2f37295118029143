"""The sweep's command line: plan, claim, run on a backend, record each stage as it finishes, then `dvc repro`.

python -m densepolicy.sweep --backend local -j 4
python -m densepolicy.sweep --backend slurm --partition gpu --timeout-min 720
python -m densepolicy.sweep --allow-missing --dry-run   # what a fresh clone would run (make repro's way)
python -m densepolicy.sweep --force                     # every stage again (make check-reproduced)
python -m densepolicy.sweep --profile params-cpu.yaml   # it over params.yaml first (make repro PROFILE=cpu)
python -m densepolicy.sweep --params params-try.yaml    # a profile's runs outside DVC (make experiment)
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import fcntl
import logging
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from dvc.exceptions import DvcException
from dvc.repo import Repo

from .. import runtime
from ..atomic import replacing
from ..fields import build
from ..layout import Layout
from ..params.files import materialise
from ..params.settings import Settings, SweepSettings, load_settings
from ..progress import Status, estimates
from ..writer_lock import LOCKS, exclusive, shared, sweep_lock
from .claims import Claims, DoneElsewhere, Elsewhere
from .local import CHILD_ENV, Blocked, LocalPool
from .plan import LOG_DIR, PendingStage, Plan, find_pending, in_run_order, log_path, missing_params, profile_plan
from .slurm import SubmititArray, check_request


def new_status(root: Path, waves: list[list[PendingStage]], backend, layout: Layout, **options) -> Status:
    stages = [stage for wave in waves for stage in wave]
    expected = estimates({stage.name: stage.cmd for stage in stages}, layout)
    logs = {stage.name: log_path(root, stage) for stage in stages}
    return Status(logs, expected, backend.slots, len(waves), **options)


def sweep(
    waves: list[list[PendingStage]],
    backend: LocalPool | SubmititArray,
    status: Status,
    claims: Claims,
    record: Callable[[str], None] | None,
    settings: Settings | None = None,
) -> tuple[dict[str, str], dict[str, str]]:
    """Run the stages, recording each with `record` (None: outside DVC) as it finishes: on the local pool
    each as soon as what it reads is done, in the order of `in_run_order`; on Slurm as chained jobs; else
    wave after wave. Returns why the stages that did not finish here did not: failures, and the stages
    left to another sweep of this checkout."""
    total = sum(len(wave) for wave in waves)
    print(f"sweep: {total} pending stages in {len(waves)} waves on {backend.describe()}", flush=True)
    if waves:
        print(f"  each stage's output goes to {LOG_DIR / 'logs'}/<stage>.log", flush=True)
    failures: dict[str, str] = {}
    left: dict[str, str] = {}

    def finished(stage: PendingStage, error: BaseException | None) -> None:
        failed_needs = sorted(stage.needs & failures.keys())
        if failed_needs:  # on Slurm, cancelled because a job it waited for failed
            failures[stage.name] = f"not run: needs {', '.join(failed_needs)}"
            return
        if left_needs := sorted(stage.needs & left.keys()):
            error = Elsewhere(f"reads {', '.join(left_needs)}, left to another sweep")
        if isinstance(error, (Elsewhere, DoneElsewhere)):
            if isinstance(error, Elsewhere):
                left[stage.name] = str(error)
            status.skipped(stage.name, str(error))
            return
        if error is None and record is not None:
            try:
                record(stage.name)
            except DvcException as record_error:
                error = record_error
        claims.finish(stage.name, recorded=error is None)
        if error is not None:
            failures[stage.name] = str(error)
        # At once, not only in the summary: the name, the error's last line and the log.
        last = next((line.strip() for line in reversed(str(error).splitlines()) if line.strip()), "")
        status.finished(stage.name, None if error is None else last)

    try:
        if isinstance(backend, LocalPool):
            if waves:
                status.waves = 1
                status.start_wave([stage.name for wave in waves for stage in wave])
            for stage, error in backend.run_all(in_run_order(waves, settings), claims, failures):
                finished(stage, error)
            return failures, left
        waves = _claimed(waves, claims, finished)
        if backend.chains and waves:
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
            return failures, left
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
    return failures, left


def _claimed(waves: list[list[PendingStage]], claims: Claims, finished) -> list[list[PendingStage]]:
    """The stages this sweep claims now, all at once (Slurm jobs are submitted together): a stage another
    sweep claims is left to it, with what reads it, and `finished` is told of each stage not kept."""
    dropped: set[str] = set()
    kept = []
    for wave in waves:
        kept.append([])
        for stage in wave:
            taken = Blocked("") if stage.needs & dropped else claims.take(stage.name)
            if taken is None:
                kept[-1].append(stage)
                continue
            finished(stage, taken)
            if not isinstance(taken, DoneElsewhere):
                dropped.add(stage.name)
    return [wave for wave in kept if wave]


def recorder(repo: Repo, root: Path) -> Callable[[str], None]:
    """`dvc commit` of one stage, one sweep at a time: DVC's own lock gives up after a few seconds, and two
    sweeps of one checkout may finish stages together."""

    def record(name: str) -> None:
        lock_file = root / LOCKS / "dvc-commit.lock"
        lock_file.parent.mkdir(parents=True, exist_ok=True)
        with lock_file.open("w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            repo.commit(name, force=True)

    return record


def _repro(stages: list[str], force: bool, *flags: str) -> int:
    """`dvc repro` for what the sweep does not run. Forced, each of `stages` runs once, in order; DVC's
    own `--force` would also rerun every stage they depend on, the sweep's runs included."""
    if not force:
        return _dvc("repro", *flags, *stages)
    for name in stages:
        if code := _dvc("repro", "--force", "--single-item", name):
            return code
    return 0


def _dvc(*args: str) -> int:
    return subprocess.run([sys.executable, "-m", "dvc", *args], env={**os.environ, **CHILD_ENV}).returncode


def _at_least_one(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return int(text)


def _flag(key: str) -> str:
    """The command-line flag of the `sweep.<key>` setting."""
    return f"--{key.replace('_', '-')}"


def profile_text(profile: Path) -> str:
    """`profile` materialised (the files it extends laid under it): what `--profile` writes over params.yaml."""
    if not profile.is_file():
        names = ", ".join(path.name for path in sorted(Path().glob("params-*.yaml")))
        raise FileNotFoundError(f"--profile {profile}: no such file; expected one of {names}")
    return materialise(profile)[0]


@contextlib.contextmanager
def profile_in_place(text: str, keep: bool) -> Iterator[None]:
    """`text` written over params.yaml, whole or not at all, for the block; unless `keep`, params.yaml is
    put back as it was when the block ends, whatever happened in it."""
    params = Path("params.yaml")
    before = params.read_bytes() if params.is_file() else None
    with replacing(params, "params.yaml") as tmp:
        tmp.write_text(text)
    try:
        yield
    finally:
        if not keep:
            if before is None:
                params.unlink(missing_ok=True)
            else:
                with replacing(params, "params.yaml") as tmp:
                    tmp.write_bytes(before)


def checkout_params(root: Path, args: argparse.Namespace, held: contextlib.ExitStack) -> Path:
    """params.yaml, holding the checkout's lock: shared, as every sweep of the same params.yaml holds it,
    so that they share the pending stages (claims.py); exclusive while `--profile` writes another profile
    over it (shared from then on, or put back when a dry run ends). A dry run that writes nothing takes
    no lock."""
    params = Path("params.yaml")
    text = profile_text(args.profile.resolve()) if args.profile else None
    if text is not None and (not params.is_file() or params.read_text() != text):
        # A second sweep stops here, before it rewrites the params.yaml this one's stages read.
        holding = held.enter_context(exclusive(sweep_lock(root), "this checkout's sweep"))
        held.enter_context(profile_in_place(text, keep=not args.dry_run))
        if not args.dry_run:
            holding.share()
    elif not args.dry_run:
        held.enter_context(shared(sweep_lock(root), "this checkout's sweep"))
    # Bad settings stop the sweep here, in one line, before any stage starts. DVC's stages read
    # params.yaml and no other file, so neither does the sweep (`make repro PROFILE=<profile>` copies
    # params-<profile>.yaml over it).
    if not params.is_file():
        raise FileNotFoundError(
            f"{root / params}: no params file; dvc.yaml's stages read it (`git checkout params.yaml`, or"
            " `make repro PROFILE=<profile>` to copy params-<profile>.yaml over it)"
        )
    return params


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
    runs_what = parser.add_mutually_exclusive_group()
    runs_what.add_argument(
        "--profile",
        type=Path,
        help="first write this profile, materialised, over params.yaml, under the checkout's lock",
    )
    runs_what.add_argument(
        "--params",
        type=Path,
        help="run this params file's pending runs outside DVC, as its stage commands with --params: params.yaml"
        " and dvc.lock stay as they are (make experiment)",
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
    held = contextlib.ExitStack()
    try:
        # DVC names stages relative to the working directory (`../dvc.yaml:train@a` from a subfolder),
        # and `dvc repro` reproduces the dvc.yaml it finds there: the sweep works from the root.
        root = Path(Repo.find_root())
        if args.params:
            if args.force:
                raise ValueError("--params runs outside DVC: --force is dvc repro's (delete a run's eval.json)")
            if not args.params.is_file():
                raise FileNotFoundError(f"--params {args.params}: no such file")
            params = args.params.resolve()
            os.chdir(root)
        else:
            os.chdir(root)
            params = checkout_params(root, args, held)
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
            check_request(swept, {key: _flag(key) for key in flags})
    except (ValueError, FileNotFoundError, DvcException) as error:
        held.close()
        raise SystemExit(f"error: {error}") from None
    with held:
        planned_at = time.time()  # a stage another sweep records from now on is done for this one
        repo = None if args.params else held.enter_context(Repo(root))
        if repo is not None:
            try:
                problem = missing_params(repo)
            except DvcException as error:  # dvc.yaml's stages read a key params.yaml lacks (a matrix's list)
                raise SystemExit(f"error: {error}") from None
            if problem:
                raise SystemExit(f"error: {problem}")
        if repo is None:
            plan = profile_plan(settings, params, root)
        else:
            plan = find_pending(repo, args.allow_missing, args.force)
        local = args.backend == "local"
        backend = LocalPool(root, args.jobs) if local else SubmititArray(root, args.cluster, swept)
        if args.dry_run:
            print_plan(plan, backend, args)
            return 0
        if plan.upstream:
            print(f"sweep: `dvc repro` first for what the runs read: {' '.join(plan.upstream)}", flush=True)
            if code := _repro(plan.upstream, args.force):
                return code
        status = new_status(root, plan.waves, backend, Layout.of(settings, root))
        # The "done" lines say that a stage is committed; DVC's own "Updating lock file" would break the
        # status line in two.
        logging.getLogger("dvc").setLevel(logging.WARNING)
        record = recorder(repo, root) if repo is not None else None
        claims = Claims(root, planned_at)
        failures, left = sweep(plan.waves, backend, status, claims, record, settings)
        code = 1 if failures else 0
        if repo is not None and not failures:
            code = finish(root, args, plan, left, claims)
        print(status.summary(failures | left, plan.up_to_date, Layout.of(settings).results), flush=True)
        if args.profile and not args.dry_run:
            print(f"params.yaml now holds {args.profile.name}, materialised; `git checkout params.yaml` puts the "
                  "committed one back")  # fmt: skip
        if failures:
            print(f"sweep: {len(failures)} stages did not finish; rerun to retry only these:", file=sys.stderr)
            for name, reason in failures.items():
                print(f"  {name}: {reason}", file=sys.stderr)
        return code


def finish(root: Path, args: argparse.Namespace, plan: Plan, left: dict[str, str], claims: Claims) -> int:
    """The final `dvc repro` (what depends on the runs: aggregate, notebooks), once every run is recorded.
    With stages left to another sweep, only the last sweep to finish runs it: dvc.lock is read afresh, and
    while runs are still pending (another sweep runs them, or they failed there) this one stops here."""
    missing = ["--allow-missing"] if args.allow_missing else []
    if left:
        with Repo(root) as fresh:
            pending = sum(len(wave) for wave in find_pending(fresh, args.allow_missing).waves)
        if pending:
            others = claims.others_live()
            why = f"another sweep runs {len(others)} of them" if others else "none runs now: rerun to retry them"
            print(f"sweep: {pending} run stages are still pending ({why}); the last sweep to finish runs "
                  "what follows them")  # fmt: skip
            return 0 if others else 1
    return _repro(plan.after if args.force else [], args.force, *missing)


def print_plan(plan: Plan, backend: LocalPool | SubmititArray, args: argparse.Namespace) -> None:
    """What would be submitted, and where; nothing is."""
    pending = sum(len(wave) for wave in plan.waves)
    print(f"{pending} pending stages ({plan.up_to_date} up to date) on {backend.describe()}")
    for name in plan.upstream:
        print(f"dvc repro first: {name}")
    for index, wave in enumerate(plan.waves):
        size = f"one array of {len(wave)}" if args.backend == "slurm" else f"{len(wave)} stages"
        print(f"wave {index + 1} ({size}): {' '.join(stage.name for stage in wave)}")
    if plan.after:
        print(f"then dvc repro: {' '.join(plan.after)}")
    if args.profile:
        print(f"params.yaml is as it was: a dry run of {args.profile.name} wrote it only while it planned")
