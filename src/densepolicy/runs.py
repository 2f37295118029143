"""One run = variant x task x seed, and every path of the project, derived from one root.

A variant (params.yaml `variants`) names a method, a modality, the head and encoder settings and
the optimizer, so that DVC tracks exactly the settings each run depends on. Paths, under `root`
(the repository, where DVC runs every stage):

    data/demos/<task>.zarr                        demo store (DVC-cached)
    results/demos/<task>.json                     its summary (in git)
    runs/<variant>/<task>/seed<s>/checkpoints/    saved policies, one per test point (DVC-cached)
    runs/<variant>/<task>/seed<s>/rollout.mp4     the final test point's first evaluation episode
    results/runs/<variant>/<task>/seed<s>/        train_log.jsonl, eval.json (small, in git)
    .scratch/<variant>/<task>/seed<s>/            resume state of an unfinished run (never an output)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .envs import check_task
from .settings import Settings


@dataclass(frozen=True)
class Layout:
    """Where the pipeline's files live under one project root."""

    root: Path = Path(".")

    def demo_store(self, task: str) -> Path:
        return self.root / "data" / "demos" / f"{task}.zarr"

    def demo_summary(self, task: str) -> Path:
        return self.root / "results" / "demos" / f"{task}.json"

    @property
    def figures(self) -> Path:
        return self.root / "results" / "figures"

    @property
    def table_sim(self) -> Path:
        return self.root / "results" / "table_sim.csv"

    @property
    def curves(self) -> Path:
        return self.root / "results" / "curves.csv"

    @property
    def profiles(self) -> Path:
        return self.root / "results" / "profile"


@dataclass(frozen=True)
class Run:
    variant: str
    task: str
    seed: int
    layout: Layout = field(default=Layout(), compare=False)

    @property
    def name(self) -> str:
        return f"{self.variant}/{self.task}/seed{self.seed}"

    @property
    def checkpoint_dir(self) -> Path:
        return self.layout.root / "runs" / self.name / "checkpoints"

    @property
    def video(self) -> Path:
        return self.layout.root / "runs" / self.name / "rollout.mp4"

    @property
    def result_dir(self) -> Path:
        return self.layout.root / "results" / "runs" / self.name

    @property
    def train_log(self) -> Path:
        return self.result_dir / "train_log.jsonl"

    @property
    def evaluation(self) -> Path:
        return self.result_dir / "eval.json"

    @property
    def scratch_dir(self) -> Path:
        return self.layout.root / ".scratch" / self.name

    @property
    def demo_store(self) -> Path:
        return self.layout.demo_store(self.task)

    @property
    def stage(self) -> str:
        """The suffix of its DVC stages: train@<stage>, evaluate@<stage>."""
        return f"{self.variant}-{self.task}-{self.seed}"


def grid(settings: Settings, layout: Layout = Layout()) -> list[Run]:
    """Every run of the training grid, in params order."""
    train = settings.train
    return [Run(v, t, s, layout) for v in train.variants for t in train.tasks for s in train.seeds]


def check_run(settings: Settings, run: Run) -> None:
    """Every check of a run's own arguments that can fail, before any compute."""
    settings.variant(run.variant)
    check_task(run.task)
    settings.demo_settings(run.task)
