"""The sweep's plan of a profile's runs outside DVC (sweep/plan.py `profile_plan`): what is pending, what each
stage reads, and the order the local pool takes ready stages in (`in_run_order`)."""

import json

from densepolicy.layout import Layout, grid
from densepolicy.sweep.plan import in_run_order, profile_plan

from conftest import TASK, tiny_settings


def trained_to(run, epochs: int, resumable: bool = False) -> None:
    """A run's training log up to `epochs`, with that epoch's checkpoint (and its resume state if `resumable`)."""
    run.train_log.parent.mkdir(parents=True, exist_ok=True)
    run.train_log.write_text("".join(json.dumps({"epoch": epoch}) + "\n" for epoch in range(1, epochs + 1)))
    run.checkpoint(epochs).parent.mkdir(parents=True, exist_ok=True)
    run.checkpoint(epochs).write_bytes(b"")
    if resumable:
        run.scratch_dir.mkdir(parents=True)


def test_a_profile_plan_has_each_unfinished_runs_stages_and_what_each_reads(tmp_path):
    settings = tiny_settings()  # 2 variants x 1 task x seeds 0, 1; 3 epochs
    dense_0, diffusion_0, dense_1, diffusion_1 = sorted(grid(settings, Layout.of(settings, tmp_path)),
                                                        key=lambda run: (run.seed, run.variant))  # fmt: skip
    trained_to(dense_0, 3)
    dense_0.evaluation.write_text("{}")  # finished: not planned
    trained_to(diffusion_0, 3)  # trained whole: only its evaluation is left
    trained_to(dense_1, 2, resumable=True)  # killed in its training: resumes
    params = tmp_path / "params-try.yaml"
    plan = profile_plan(settings, params, tmp_path)
    stages = {stage.name: stage for wave in plan.waves for stage in wave}
    demos = f"demos@quick-{TASK}"
    assert set(stages) == {demos, diffusion_0.evaluate_stage, *(stage for run in (dense_1, diffusion_1)
                                                               for stage in (run.train_stage, run.evaluate_stage))}  # fmt: skip
    assert stages[diffusion_0.evaluate_stage].needs == frozenset()
    assert stages[dense_1.train_stage].needs == {demos} and stages[dense_1.evaluate_stage].needs == {
        dense_1.train_stage
    }
    command = stages[dense_1.train_stage].cmd
    assert command == f"python -m densepolicy.train --variant dense-state --task {TASK} --seed 1 --params {params}"
    assert stages[demos].cmd == f"python -m densepolicy.demos --task {TASK} --params {params}"
    # A training log that ends before the budget, or whose last line is not a log line, is not a whole run.
    trained_to(diffusion_0, 2)
    assert diffusion_0.train_stage in {
        stage.name for wave in profile_plan(settings, params, tmp_path).waves for stage in wave
    }
    diffusion_0.train_log.write_text("not json\n")
    assert diffusion_0.train_stage in {
        stage.name for wave in profile_plan(settings, params, tmp_path).waves for stage in wave
    }


def test_the_pool_takes_a_tasks_demos_first_then_each_run_with_its_evaluation_right_after_its_training(tmp_path):
    settings = tiny_settings()
    plan = profile_plan(settings, tmp_path / "params-try.yaml", tmp_path)
    order = [stage.name for stage in in_run_order(plan.waves, settings)]
    runs = [f"quick-{variant}-{TASK}-{seed}" for seed in (0, 1) for variant in ("dense-state", "diffusion-state")]
    assert order == [f"demos@quick-{TASK}", *(f"{group}@{run}" for run in runs for group in ("train", "evaluate"))]
