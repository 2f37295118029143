"""What a sweep runs: the pending stages of dvc.yaml (`find_pending`), or a profile's pending runs outside DVC
(`profile_plan`), each stage with the pending stages it reads, and the order a pool takes them in."""

from __future__ import annotations

import json
import os
import shlex
from dataclasses import dataclass, field
from pathlib import Path

import networkx as nx
from dvc.dependency.param import ParamsDependency, read_param_file
from dvc.parsing import JOIN
from dvc.repo import Repo

from ..envs import suite_of
from ..layout import Layout, Run, grid
from ..params.settings import Settings

SWEPT_GROUPS = ("demos", "adroit_demos", "train", "evaluate", "train_extra", "evaluate_extra")
LOG_DIR = Path(".scratch") / "sweep"


@dataclass(frozen=True)
class PendingStage:
    name: str
    cmd: str
    wdir: Path  # where DVC would run the command
    needs: frozenset[str]  # pending swept stages whose outputs this one reads


@dataclass(frozen=True)
class Plan:
    upstream: list[str]  # pending stages the runs depend on (demos): `dvc repro` brings them up to date first
    waves: list[list[PendingStage]]  # every stage of a wave needs only stages of earlier waves
    up_to_date: int = 0  # swept stages that are not pending
    after: list[str] = field(default_factory=list)  # the other pending stages, the final `dvc repro`'s
    # Changed stages and those downstream of them, by name: pending on their own account, not only because
    # a pending stage reads an output that is missing here (a fresh clone's demo stores).
    stale: frozenset[str] = frozenset()


def find_pending(repo: Repo, allow_missing: bool = False, force: bool = False) -> Plan:
    """The pending swept stages in dependency order, and the pending stages they depend on.

    `dvc status` lists a stage whose own dependencies changed, but not evaluate@X while train@X is
    still to run (its checkpoints have not changed yet); every stage downstream of a changed one is
    pending too, so the changed set is closed over the stage graph.

    allow_missing (`dvc repro --allow-missing`): a stage whose outputs or inputs are only missing, as
    the DVC-cached ones are in a fresh clone, is not pending. A pending stage that reads a missing
    output still needs it: the stage that makes it (demos, deterministic and hash-checked) is pending.

    force (`dvc repro --force`): every stage is pending, changed or not.
    """
    graph = repo.index.graph  # edges point from a stage to the stages it depends on
    if force:
        pending = set(graph)
    elif allow_missing:
        with repo.lock:  # Stage.changed reads the workspace under DVC's lock, as `dvc repro` does
            pending = {stage for stage in graph if stage.changed(allow_missing=True)}
    else:
        changed = set(repo.status())
        pending = {stage for stage in graph if stage.addressing in changed}
    pending |= {downstream for stage in list(pending) for downstream in nx.ancestors(graph, stage)}
    stale = frozenset(stage.addressing for stage in pending)
    if allow_missing:
        needed = list(pending)
        while needed:
            stage = needed.pop()
            for producer in graph.successors(stage):
                if producer not in pending and _reads_missing(stage, producer):
                    pending.add(producer)
                    needed.append(producer)
    swept = {stage for stage in pending if _is_swept(stage.addressing)}
    upstream = {dependency for stage in swept for dependency in nx.descendants(graph, stage)} & pending - swept
    order = graph.subgraph(swept).reverse()
    waves = [
        [
            PendingStage(
                stage.addressing,
                stage.cmd,
                Path(stage.wdir),
                frozenset(needed.addressing for needed in order.predecessors(stage)),
            )
            for stage in sorted(generation, key=lambda stage: stage.addressing)
        ]
        for generation in nx.topological_generations(order)
    ]
    up_to_date = sum(_is_swept(stage.addressing) for stage in graph) - len(swept)
    return Plan(_in_order(graph, upstream), waves, up_to_date, _in_order(graph, pending - swept - upstream), stale)


def _in_order(graph: nx.DiGraph, stages: set) -> list[str]:
    """The stages' names, each after every stage it depends on (by name where the order is free)."""
    ordered = nx.lexicographical_topological_sort(graph.subgraph(stages).reverse(), key=lambda stage: stage.addressing)
    return [stage.addressing for stage in ordered]


def missing_params(repo: Repo) -> str | None:
    """A line naming the params that dvc.yaml's stages track and their params file lacks, or None.

    DVC takes a deleted key for a changed one and reruns every stage that tracks it, although the
    settings would fill in its default (train.precision, train.threads, ...): a user who trimmed
    params.yaml would recompute the whole grid without a word."""
    missing: dict[tuple[str, str], list[str]] = {}
    locked: dict[str, object] = {}  # the value dvc.lock recorded for the key, if any
    files: dict[str, dict] = {}  # each params file read once: DVC's own read per stage took 28 s for the paper grid
    for stage in repo.index.stages:
        for dep in stage.deps:
            if isinstance(dep, ParamsDependency) and dep.exists:
                if dep.fs_path not in files:
                    files[dep.fs_path] = read_param_file(repo.fs, dep.fs_path)
                for key in dep.params:
                    if not _has_key(files[dep.fs_path], key):
                        missing.setdefault((str(dep), key), []).append(stage.addressing)
                        if isinstance(dep.hash_info.value, dict) and key in dep.hash_info.value:
                            locked[key] = dep.hash_info.value[key]
    if not missing:
        return None
    (path, key), stages = next(iter(missing.items()))
    others = f" (and {len(missing) - 1} more keys)" if len(missing) > 1 else ""
    tracked_by = stages[0] + (f" and {len(stages) - 1} more" if len(stages) > 1 else "")
    put_back = f"dvc.lock has {key}: {locked[key]!r}" if key in locked else "every committed profile has it"
    return (
        f"{path}: {key} is missing{others}; dvc.yaml tracks it ({tracked_by}), so DVC would rerun those stages:"
        f" put it back ({put_back})"
    )


def _has_key(params: dict, dotted: str) -> bool:
    for part in dotted.split("."):
        if not isinstance(params, dict) or part not in params:
            return False
        params = params[part]
    return True


def _reads_missing(stage, producer) -> bool:
    """Whether `stage` reads an output of `producer` that is not in the workspace (a dependency that is
    the output, lies inside it, or holds it)."""
    for out in producer.outs:
        if out.exists:
            continue
        for dep in stage.deps:
            inside = out.fs_path.startswith(dep.fs_path + os.sep) or dep.fs_path.startswith(out.fs_path + os.sep)
            if dep.fs_path == out.fs_path or inside:
                return True
    return False


def _is_swept(name: str) -> bool:
    group, _, item = name.partition(JOIN)
    return group in SWEPT_GROUPS and bool(item)


def log_path(root: Path, stage: PendingStage) -> Path:
    return root / LOG_DIR / "logs" / f"{stage.name}.log"


def demos_stage(run: Run) -> str:
    """The dvc.yaml stage that makes `run`'s demo store (`demos@...` or `adroit_demos@...`)."""
    prefix = f"{run.layout.scale}-" if run.layout.scale else ""
    return f"{suite_of(run.task).demos_stage}{JOIN}{prefix}{run.task}"


def in_table_order(runs: list[Run], settings: Settings) -> list[Run]:
    """`runs` task by task, seed by seed (the variants of a table cell side by side, in params order), the
    main grid before the extra one, image variants last: a 2-D run trains 8 to 14 times longer than a 3-D
    one, and the cheap cells finish first."""
    tasks = list(dict.fromkeys(run.task for run in runs))

    def order(run: Run) -> tuple:
        return run.extra, settings.variant(run.variant).modality == "image", tasks.index(run.task), run.seed

    return sorted(runs, key=order)  # stable: variants in params order


def in_run_order(waves: list[list[PendingStage]], settings: Settings | None) -> list[PendingStage]:
    """The stages in the order a pool starts those that are ready: a task's demos, then its runs in table
    order, each run's evaluation right after its own training (ready first, so a run finishes before the
    next one starts); stages outside the grid (a test's pipeline) after them, the later waves' first."""
    rank: dict[str, int] = {}
    if settings is not None:
        for run in in_table_order(grid(settings, Layout.of(settings)), settings):
            for name in (demos_stage(run), run.train_stage, run.evaluate_stage):
                rank.setdefault(name, len(rank))
    stages = [(stage, -depth) for depth, wave in enumerate(waves) for stage in wave]
    stages.sort(key=lambda item: (rank.get(item[0].name, len(rank)), item[1], item[0].name))
    return [stage for stage, _ in stages]


def trained(run: Run, epochs: int) -> bool:
    """Whether `run`'s training finished whole for `epochs` and only its evaluation is left: train publishes
    the checkpoints, then the log, then deletes its resumable state, so the last epoch's checkpoint and log
    line without that state mean a whole run. Training it again would rewrite the same bytes."""
    if run.scratch_dir.exists() or not run.train_log.is_file():
        return False
    lines = run.train_log.read_text().splitlines()
    try:
        last_epoch = json.loads(lines[-1])["epoch"] if lines else None
    except (ValueError, KeyError, TypeError):
        return False
    return last_epoch == epochs and run.checkpoint(epochs).is_file()


def profile_plan(settings: Settings, params: Path, root: Path) -> Plan:
    """A profile's pending runs as stages outside DVC: the commands of dvc.yaml's demos, train and evaluate
    stages with `--params <file>`, so params.yaml and dvc.lock stay as they are (`make experiment`). A run
    is pending while it has no eval.json; one whose training finished whole is only evaluated; a task's
    demo store is made when it is not there."""
    flag = f"--params {shlex.quote(str(params))}"
    demos: dict[str, PendingStage] = {}
    trains, evaluations = [], []
    for run in grid(settings, Layout.of(settings, root)):
        if run.evaluation.is_file():
            continue
        run_flags = f"--variant {run.variant} --task {run.task} --seed {run.seed} {flag}"
        evaluate_needs = frozenset()
        if not trained(run, settings.budget(run.extra).epochs):
            needs = frozenset()
            if not run.demo_store.exists():
                name = demos_stage(run)
                demos.setdefault(name, PendingStage(name, f"python -m densepolicy.demos --task {run.task} {flag}",
                                                    root, frozenset()))  # fmt: skip
                needs = frozenset({name})
            trains.append(PendingStage(run.train_stage, f"python -m densepolicy.train {run_flags}", root, needs))
            evaluate_needs = frozenset({run.train_stage})
        command = f"python -m densepolicy.evaluate {run_flags}"
        evaluations.append(PendingStage(run.evaluate_stage, command, root, evaluate_needs))
    return Plan([], [wave for wave in (list(demos.values()), trains, evaluations) if wave])
