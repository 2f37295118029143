"""One run = variant x task x seed, and every path of the project, derived from one root and profile.

A variant (params.yaml `variants`) names a method, a modality, the head and encoder settings and
the optimizer, so that DVC tracks exactly the settings each run depends on. Paths, under `root`
(the repository, where DVC runs every stage), each profile (params `scale`) in its own folders, so
that the profiles' results live side by side and one never overwrites another's:

    data/<scale>/demos/<task>.zarr                        demo store (DVC-cached)
    results/<scale>/demos/<task>.json                     its summary (in git)
    runs/<scale>/<variant>/<task>/seed<s>/checkpoints/    saved policies, one per test point (DVC-cached)
    runs/<scale>/<variant>/<task>/seed<s>/rollout.mp4     the final test point's first evaluation episode
    results/<scale>/runs/<variant>/<task>/seed<s>/        train_log.jsonl, eval.json (small, in git)
    results/<scale>/timings/...                           wall-clock figures, apart from the results
    .scratch/<scale>/<variant>/<task>/seed<s>/            resume state of an unfinished run (never an output)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .envs import check_task
from .params.settings import Settings, check_seed


@dataclass(frozen=True)
class Layout:
    """Where one profile's files live under one project root ("" scale: no profile folders, for tests)."""

    root: Path = Path(".")
    scale: str = ""

    @classmethod
    def of(cls, settings: Settings, root: Path = Path(".")) -> Layout:
        return cls(root, settings.scale)

    @property
    def results(self) -> Path:
        return self.root / "results" / self.scale

    @property
    def runs(self) -> Path:
        return self.root / "runs" / self.scale

    @property
    def timings(self) -> Path:
        """Wall-clock figures (demo, epoch and inference times): they change on every rerun, results do not."""
        return self.results / "timings"

    @property
    def demos(self) -> Path:
        return self.root / "data" / self.scale / "demos"

    def demo_store(self, task: str) -> Path:
        return self.demos / f"{task}.zarr"

    def demo_summary(self, task: str) -> Path:
        return self.results / "demos" / f"{task}.json"

    def demo_timing(self, task: str) -> Path:
        return self.timings / "demos" / f"{task}.json"

    @property
    def figures(self) -> Path:
        return self.results / "figures"

    @property
    def table_sim(self) -> Path:
        return self.results / "table_sim.csv"

    @property
    def curves(self) -> Path:
        return self.results / "curves.csv"

    @property
    def latency(self) -> Path:
        return self.results / "latency"


@dataclass(frozen=True)
class Run:
    variant: str
    task: str
    seed: int
    layout: Layout = field(default=Layout(), compare=False)
    extra: bool = False
    """In the second grid (`train.extra_variants`): its stages are train_extra@ and evaluate_extra@."""

    @property
    def name(self) -> str:
        return f"{self.variant}/{self.task}/seed{self.seed}"

    @property
    def checkpoint_dir(self) -> Path:
        return self.layout.runs / self.name / "checkpoints"

    def checkpoint(self, epoch: int, folder: Path | None = None) -> Path:
        """The policy saved at test point `epoch`, in `folder` (default: the run's checkpoint folder)."""
        return (folder or self.checkpoint_dir) / f"epoch_{epoch:05d}.safetensors"

    @property
    def video(self) -> Path:
        return self.layout.runs / self.name / "rollout.mp4"

    @property
    def result_dir(self) -> Path:
        return self.layout.results / "runs" / self.name

    @property
    def train_timing(self) -> Path:
        """Seconds per epoch, one JSON line each (the training log holds no wall-clock figure)."""
        return self.layout.timings / "runs" / self.name / "train.jsonl"

    @property
    def machine_record(self) -> Path:
        """The machine that trained the run (`runtime.machine`): which kernels made its bits."""
        return self.layout.timings / "runs" / self.name / "machine.json"

    @property
    def eval_timing(self) -> Path:
        """The evaluation's wall time, its worker count and milliseconds per inference at each test point."""
        return self.layout.timings / "runs" / self.name / "eval.json"

    @property
    def train_log(self) -> Path:
        return self.result_dir / "train_log.jsonl"

    @property
    def evaluation(self) -> Path:
        return self.result_dir / "eval.json"

    @property
    def scratch_dir(self) -> Path:
        return self.layout.root / ".scratch" / self.layout.scale / self.name

    @property
    def demo_store(self) -> Path:
        return self.layout.demo_store(self.task)

    @property
    def stage(self) -> str:
        """The suffix of its DVC stages (dvc.yaml's matrix keys, in order)."""
        prefix = f"{self.layout.scale}-" if self.layout.scale else ""
        return f"{prefix}{self.variant}-{self.task}-{self.seed}"

    @property
    def train_stage(self) -> str:
        return f"train{'_extra' if self.extra else ''}@{self.stage}"

    @property
    def evaluate_stage(self) -> str:
        return f"evaluate{'_extra' if self.extra else ''}@{self.stage}"


def run_of(settings: Settings, variant: str, task: str, seed: int, root: Path = Path(".")) -> Run:
    """The run of a profile's grid (or of its extra grid) with these arguments."""
    return Run(variant, task, seed, Layout.of(settings, root), extra=variant in settings.train.extra_variants)


def grid(settings: Settings, layout: Layout = Layout()) -> list[Run]:
    """Every run of the training grids (the main one, then the extra one), in params order."""
    train = settings.train
    main = [Run(v, t, s, layout) for v in train.variants for t in train.tasks for s in train.seeds]
    extra = [Run(v, t, s, layout, True) for v in train.extra_variants for t in train.extra_tasks for s in train.seeds]
    return main + extra


def check_run(settings: Settings, run: Run) -> None:
    """Every check of a run's own arguments that can fail, before any compute."""
    check_seed(run.seed, "--seed")
    settings.variant(run.variant)
    check_task(run.task)
    settings.demo_settings(run.task)
