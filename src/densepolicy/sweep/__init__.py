"""Run the pending demos/train/evaluate stages of the pipeline in parallel, then the rest with `dvc repro`.

`dvc repro` runs one stage at a time. The sweep finds the pending `demos@...`, `adroit_demos@...`,
`train@...`, `evaluate@...` (and the extra grid's `train_extra@...`, `evaluate_extra@...`) matrix stages
(plan.py), runs their commands on a backend (local.py: a pool of -j processes, each stage as soon as what
it reads is done, a run's evaluation right after its own training; slurm.py: job arrays through submitit,
chained per run), records each finished one in dvc.lock with `dvc commit` as it finishes, and finally runs
`dvc repro`, which finds the runs up to date and reproduces what depends on them (aggregate, ...).

A killed sweep loses only the stages in flight: the same command resumes them (training from its last
saved epoch in .scratch/), and a run whose training finished whole is only evaluated. Two sweeps of the
same params.yaml share the pending stages, each claiming a stage before it starts it (claims.py), so a
second sweep started beside a long one takes what the first has not started. A run that fails stops
neither the others nor the sweep: it is reported with the end of its output, the sweep exits non-zero,
and a rerun picks up only what is still pending. `--params <file>` runs a profile's runs the same way
outside DVC, with params.yaml and dvc.lock untouched (`make experiment`). The command line: cli.py.
"""

from .cli import main
from .local import CHILD_PATH, LocalPool, StageFailed, run_stage
from .plan import LOG_DIR, PendingStage, find_pending
from .slurm import StageJob

__all__ = ["CHILD_PATH", "LOG_DIR", "LocalPool", "PendingStage", "StageFailed", "StageJob", "find_pending", "main",
           "run_stage"]  # fmt: skip
