"""Evaluation by DP3's protocol: the top-5 metric, a run's eval.json and video, any saved policy, aggregation."""

import json
import shutil
import subprocess
import sys

import imageio.v3 as iio
import pandas as pd
import pytest
import torch
import yaml

from densepolicy import Policy, aggregate
from densepolicy.envs import SUITES, make_env
from densepolicy.envs.adroit import AdroitEnv
from densepolicy.envs.metaworld import MetaWorldEnv
from densepolicy.evaluate import batches, evaluate_policy, evaluate_run, load_policy, run_episodes
from densepolicy.layout import Layout, Run, grid, run_of
from densepolicy.metrics import top_k_mean
from densepolicy.params.settings import parse_settings
from densepolicy.train import train

from conftest import TASK, fitted_policy, project_with_demos, tiny_config, tiny_params, tiny_settings


def test_top5_is_the_mean_of_the_five_best_test_points():
    assert top_k_mean([0.1, 0.5, 0.9, 0.2, 0.3, 0.8]) == pytest.approx((0.9 + 0.8 + 0.5 + 0.3 + 0.2) / 5)
    assert top_k_mean([0.4, 0.2]) == pytest.approx(0.3)  # fewer than five: all of them


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """One trained run shared by the tests that only read its checkpoints (each evaluation rewrites its
    outputs whole)."""
    params = tiny_settings(epochs=2)
    run = Run("dense-state", TASK, 0, project_with_demos(tmp_path_factory.mktemp("trained")))
    train(run, params, progress=False)
    return run, params


def test_a_run_is_evaluated_at_every_test_point_with_a_video(trained):
    run, params = trained
    metrics = evaluate_run(run, params, progress=False)
    saved = json.loads(run.evaluation.read_text())
    assert saved == metrics
    assert [p["epoch"] for p in saved["test_points"]] == [1, 2]
    assert {"top5_success", "final_success", "episodes", "scale", "video_success"} <= saved.keys()
    # No wall-clock figure among the results: they are in the run's timings file.
    assert "inference_ms" not in saved and all("inference_ms" not in point for point in saved["test_points"])
    timing = json.loads(run.eval_timing.read_text())
    assert [p["epoch"] for p in timing["test_points"]] == [1, 2] and timing["seconds"] > 0
    assert all(p["inference_ms"] > 0 for p in timing["test_points"])
    assert all(p["env_steps"] >= params.evaluate.episodes for p in saved["test_points"])
    assert saved["final_success"] == saved["test_points"][-1]["success_rate"]
    assert saved["top5_success"] == pytest.approx(top_k_mean([p["success_rate"] for p in saved["test_points"]]))
    assert all(len(p["successes"]) == params.evaluate.episodes for p in saved["test_points"])
    frames = iio.imread(run.video)
    # The first observation and one frame per step of the final test point's first episode, replayed here.
    policy = load_policy(sorted(run.checkpoint_dir.glob("*.safetensors"))[-1]).eval()
    with make_env(TASK, obs_keys=policy.obs_keys, **params.env_settings(TASK)) as env:
        success, _, steps = run_episodes(policy, [env], [0])[0]
    assert success == saved["video_success"] and frames.shape[0] == 1 + steps
    assert frames.shape[-1] == 3 and frames.std() > 0


@pytest.mark.slow
def test_any_saved_policy_can_be_evaluated_from_the_command_line(trained, tmp_path):
    run, _ = trained
    (tmp_path / "params.yaml").write_text(json.dumps(tiny_params(epochs=2)))  # JSON is YAML
    checkpoint = sorted(run.checkpoint_dir.iterdir())[-1]
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "densepolicy.evaluate",
            "--checkpoint",
            str(checkpoint),
            "--task",
            TASK,
            "--episodes",
            "2",
        ],
        capture_output=True,
        text=True,
        check=True,
        cwd=tmp_path,
    )
    result = json.loads(out.stdout)
    assert result["episodes"] == 2 and result["inference_ms"] > 0
    # The same successes as the same checkpoint evaluated in this process.
    here = evaluate_policy(load_policy(checkpoint), TASK, 2, tiny_settings(epochs=2).env_settings(TASK), progress=False)
    assert result["successes"] == here["successes"]


def test_evaluating_an_untrained_run_names_the_stage_to_run(workdir):
    with pytest.raises(
        FileNotFoundError, match=r"no checkpoints; train the run first \(`dvc repro train@dense-state-reach-v3-0`\)"
    ):
        evaluate_run(Run("dense-state", TASK, 0, workdir), tiny_settings(), progress=False)


@pytest.mark.parametrize(
    "change, error, message",
    [
        (lambda folder: (folder / "notes.txt").write_text("x"), ValueError,
         r"checkpoints: holds notes\.txt, which no test point of the run explains \(expected epoch_00001\.safetensors "
         r"\.\.\. epoch_00002\.safetensors\); remove it or retrain"),
        (lambda folder: (folder / "epoch_00001.safetensors").unlink(), FileNotFoundError,
         r"checkpoints: lacks epoch_00001\.safetensors; retrain the run"),
    ],
)  # fmt: skip
def test_a_checkpoint_folder_with_a_file_no_test_point_explains_stops_before_any_episode(
    trained, tmp_path, change, error, message
):
    run, params = trained
    copy = Run(run.variant, run.task, run.seed, Layout(tmp_path, run.layout.scale))
    shutil.copytree(run.checkpoint_dir, copy.checkpoint_dir)
    change(copy.checkpoint_dir)
    with pytest.raises(error, match=message) as raised:
        evaluate_run(copy, params, progress=False)
    assert "\n" not in str(raised.value) and not copy.evaluation.exists()


def write_eval(run: Run, rates: list[float]) -> None:
    """An eval.json of 2 episodes per test point, each rate a multiple of 1/2, its successes to match."""
    run.result_dir.mkdir(parents=True, exist_ok=True)
    points = [
        {"epoch": 10 * (i + 1), "success_rate": r, "successes": [k < round(2 * r) for k in range(2)], "env_steps": 10}
        for i, r in enumerate(rates)
    ]
    metrics = {
        "variant": run.variant,
        "task": run.task,
        "seed": run.seed,
        "scale": run.layout.scale,
        "episodes": 2,
        "top5_success": top_k_mean(rates),
        "final_success": rates[-1],
        "test_points": points,
    }
    run.evaluation.write_text(json.dumps(metrics))


def test_aggregate_writes_mean_and_std_over_seeds_and_running_top5_curves(workdir):
    params = tiny_settings(variants=["dense-state"], seeds=[0, 1])
    write_eval(Run("dense-state", TASK, 0, workdir), [0.0, 0.5, 1.0, 0.5, 0.5, 0.0])
    write_eval(Run("dense-state", TASK, 1, workdir), [0.0, 0.0, 0.0, 0.0, 0.0, 0.5])
    evaluations = aggregate.load_evaluations(grid(params, workdir))
    row = aggregate.table(evaluations, params).iloc[0]
    assert (row["seeds"], row["top5_mean"], row["top5_std"]) == (2, 30.0, 28.28)  # 50 and 10, ddof=1
    assert (row["final_mean"], row["method"], row["modality"]) == (25.0, "dense", "state")
    curves = aggregate.curves(evaluations, params)
    seed0 = curves[curves.seed == 0]
    assert seed0["running_top5"].round(4).tolist() == [0.0, 25.0, 50.0, 50.0, 50.0, 50.0]
    assert seed0["success"].tolist() == [0.0, 50.0, 100.0, 50.0, 50.0, 0.0]


def test_wallclock_curves_put_each_test_point_at_the_training_hours_spent_to_reach_it(workdir):
    params = tiny_settings(variants=["dense-state"], seeds=[0, 1])
    runs = grid(params, workdir)
    for run in runs:
        write_eval(run, [0.0, 0.5, 1.0])  # test points at epochs 10, 20, 30
    runs[0].train_timing.parent.mkdir(parents=True)
    runs[0].train_timing.write_text("".join(f'{{"epoch": {e}, "seconds": 360}}\n' for e in range(1, 31)))
    curve = aggregate.curves(aggregate.load_evaluations(runs), params)
    wall = aggregate.wallclock_curves(runs, curve)
    assert wall["seed"].tolist() == [0, 0, 0]  # seed 1 has no timings: left out, not guessed
    assert wall["train_hours"].round(6).tolist() == [1.0, 2.0, 3.0] and wall["success"].tolist() == [0.0, 50.0, 100.0]


def test_a_markdown_table_of_the_finished_runs_says_how_many_seeds_each_cell_has(workdir):
    params = tiny_settings(variants=["dense-state"], seeds=[0, 1])
    write_eval(grid(params, workdir)[0], [0.0, 0.5])
    text = aggregate.markdown(params, workdir)
    assert "1 of 2 runs finished" in text and "| `dense-state` | 25 (1 seed) | - |" in text


def test_a_cell_still_to_come_reads_not_yet_and_one_outside_the_grid_says_so(workdir):
    params = tiny_params(variants=["dense-state"], tasks=[TASK, "hammer-v3"], seeds=[0])
    params["demos"]["tasks"] = [TASK, "hammer-v3"]
    params["train"] |= {"extra_variants": ["diffusion-state"], "extra_tasks": [TASK]}
    settings = parse_settings(params)
    for run in grid(settings, workdir):
        if (run.variant, run.task) != ("dense-state", TASK):
            write_eval(run, [0.5])
    text = aggregate.markdown(settings, workdir)
    # The grid's order of tasks and variants, whether or not a run of them has finished.
    assert (
        "| variant | Reach (ours) | Reach (paper) | Hammer (ours) | Hammer (paper) | Avg (ours) | Avg (paper, same tasks) |"
        in text
    )
    assert "| `dense-state` | not yet | - | 50 (1 seed) | - | 50 (1 task) | - |" in text
    assert "| `diffusion-state` | 50 (1 seed) | - | not in the grid | - | 50 (1 task) | - |" in text


def test_a_variant_and_a_task_with_no_finished_run_yet_have_their_row_and_column(workdir):
    params = tiny_params(variants=["dense-state", "diffusion-state"], tasks=[TASK, "hammer-v3"], seeds=[0])
    params["demos"]["tasks"] = [TASK, "hammer-v3"]
    settings = parse_settings(params)
    write_eval(grid(settings, workdir)[0], [0.5])  # dense-state on the first task only
    lines = aggregate.markdown(settings, workdir).splitlines()
    header = "| variant | Reach (ours) | Reach (paper) | Hammer (ours) | Hammer (paper) | Avg (ours) | Avg (paper, same tasks) |"
    assert lines[2] == header
    assert lines[4:] == [
        "| `dense-state` | 50 (1 seed) | - | not yet | - | 50 (1 task) | - |",
        "| `diffusion-state` | not yet | - | not yet | - | not yet | - |",
    ]


def test_aggregate_of_the_finished_runs_writes_only_theirs_and_says_how_many(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    params = tiny_params(variants=["dense-state"], seeds=[0, 1])
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    settings = parse_settings(params)
    layout = Layout.of(settings)
    with pytest.raises(SystemExit, match=r"runs: no run of profile `quick` has finished yet$"):
        aggregate.main(["--finished"])
    write_eval(grid(settings, layout)[1], [0.0, 0.5])
    with pytest.raises(SystemExit, match=r"seed0/eval\.json: missing"):
        aggregate.main([])  # the stage itself takes every run of the grid
    assert not layout.table_sim.exists()
    aggregate.main(["--finished"])
    assert "aggregating the 1 finished runs of 2" in capsys.readouterr().out
    table = pd.read_csv(layout.table_sim)
    assert table[["seeds", "top5_mean"]].values.tolist() == [[1, 25.0]]
    assert pd.read_csv(layout.curves)["seed"].tolist() == [1, 1]


def test_aggregate_of_the_finished_runs_keeps_a_row_for_each_cell_still_to_come(tmp_path, monkeypatch):
    """The notebooks read only table_sim.csv: a cell of the grid with no finished run is there with 0 seeds at
    its planned budget, so that their tables say "not yet"; the stage over the whole grid writes no such row."""
    monkeypatch.chdir(tmp_path)
    params = tiny_params(variants=["dense-state", "diffusion-state"], seeds=[0])
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    settings = parse_settings(params)
    layout = Layout.of(settings)
    dense, diffusion = grid(settings, layout)
    write_eval(dense, [0.5])
    aggregate.main(["--finished"])
    table = pd.read_csv(layout.table_sim).set_index("variant")
    assert table.loc["dense-state", ["seeds", "top5_mean"]].tolist() == [1, 50.0]
    waiting = table.loc["diffusion-state"]
    assert waiting["seeds"] == 0 and pd.isna(waiting["top5_mean"]) and waiting["task"] == TASK
    budget = settings.budget(extra=False)
    assert [waiting["epochs"], waiting["episodes"], waiting["scale"]] == [budget.epochs, budget.episodes, "quick"]
    write_eval(diffusion, [0.0])
    aggregate.main([])
    assert pd.read_csv(layout.table_sim)["seeds"].tolist() == [1, 1]


def test_a_grid_with_no_run_finished_is_a_table_of_cells_still_to_come(tmp_path, monkeypatch):
    """The README's Table 1 draws a pilot's cells from its grid before any of its runs has finished."""
    monkeypatch.chdir(tmp_path)
    settings = parse_settings(tiny_params(variants=["dense-state", "diffusion-state"], seeds=[0]))
    waiting = aggregate.table([], settings, grid(settings, Layout.of(settings)))
    assert waiting["variant"].tolist() == ["dense-state", "diffusion-state"] and waiting["seeds"].tolist() == [0, 0]
    assert waiting["top5_mean"].isna().all() and (waiting["task"] == TASK).all()


def test_aggregate_names_the_first_missing_evaluation(workdir):
    params = tiny_settings(variants=["dense-state"], seeds=[0, 1])
    write_eval(Run("dense-state", TASK, 0, workdir), [0.5])
    with pytest.raises(
        FileNotFoundError, match=r"seed1/eval\.json: missing; run `dvc repro evaluate@dense-state-reach-v3-1` \(1 of 2"
    ):
        aggregate.load_evaluations(grid(params, workdir))


def test_a_sampling_policy_evaluates_the_same_on_every_rerun():
    policy = Policy(tiny_config("diffusion", encoder={"state_dim": 39}, action_dim=4, proprio_dim=4)).eval()
    policy.normalizer.fit(
        {"action": torch.rand(10, 4) * 2 - 1, "agent_pos": torch.rand(10, 4), "state": torch.rand(10, 39)}
    )
    predicted, sample = [], policy.predict_action

    def recording(obs, generators=None):
        out = sample(obs, generators)
        predicted.append(out["action"])
        return out

    policy.predict_action = recording

    def actions_of_episode(k):
        predicted.clear()
        with MetaWorldEnv(TASK, obs_keys=("state", "agent_pos"), episode_length=8) as env:
            run_episodes(policy, [env], [k])[0]
        return torch.cat(predicted)

    first = actions_of_episode(0)
    torch.manual_seed(123)  # whatever ran before
    assert torch.equal(first, actions_of_episode(0))
    assert not torch.equal(first, actions_of_episode(1))


@pytest.mark.slow
@pytest.mark.parametrize("batch", [1, 2])
def test_episodes_in_worker_processes_give_the_serial_successes(trained, batch):
    import dataclasses

    run, params = trained

    def evaluated(**changes):
        evaluate = dataclasses.replace(params.evaluate, episodes=3, batch_episodes=batch, **changes)
        return evaluate_run(run, dataclasses.replace(params, evaluate=evaluate), progress=False)

    serial = evaluated()
    video = run.video.read_bytes()
    parallel = evaluated(workers=2)
    assert [p["successes"] for p in parallel["test_points"]] == [p["successes"] for p in serial["test_points"]]
    assert [p["env_steps"] for p in parallel["test_points"]] == [p["env_steps"] for p in serial["test_points"]]
    assert run.video.read_bytes() == video, "the same episode is recorded"


def test_episodes_run_in_lockstep_batches_fixed_by_their_indices():
    assert batches(5, 2) == [[0, 1], [2, 3], [4]]
    assert batches(3, 20) == [[0, 1, 2]] and batches(2, 1) == [[0], [1]]


def test_each_row_of_a_batch_draws_its_noise_from_its_own_episodes_generator():
    """Episode k's sampling noise is the same alone and beside others: the batch changes only the last
    bits of the arithmetic, never which noise an episode gets (one shared generator would)."""
    policy = Policy(tiny_config("diffusion", encoder={"state_dim": 39}, action_dim=4, proprio_dim=4)).eval()
    cond = torch.randn(3, policy.config.n_cond_tokens, policy.config.d_model)

    def sampled(rows, ks):
        return policy.head.sample(cond[rows], [torch.Generator().manual_seed(k) for k in ks])

    together = sampled([0, 1, 2], [5, 6, 7])
    for row, k in enumerate([5, 6, 7]):
        assert torch.allclose(together[row], sampled([row], [k])[0], atol=1e-5)
    assert not torch.allclose(together[0], sampled([0], [6])[0], atol=1e-3)
    # One generator per row is torch's own stream seeded so: the serial evaluation's noise, bit for bit.
    torch.manual_seed(5)
    assert torch.equal(policy.head.sample(cond[:1]), sampled([0], [5]))


def test_the_evaluation_cost_is_seconds_per_env_step_scaled_to_the_paper_protocol(workdir):
    params = tiny_settings(variants=["dense-state"], seeds=[0])
    run = grid(params, workdir)[0]
    write_eval(run, [0.0, 0.5])  # 2 test points of 10 env steps each (write_eval)
    run.eval_timing.parent.mkdir(parents=True, exist_ok=True)
    run.eval_timing.write_text(json.dumps({"seconds": 2.0, "workers": 1, "test_points": []}))
    text = aggregate.evaluation_cost(params, workdir)
    # 2 s over 20 steps: 0.1 s per step; 60000 steps take 6000 s = 1.67 h.
    assert "| `dense-state` | 1 | 20 | 0.1000 | 1.67 |" in text


def test_the_curve_table_has_every_test_point_of_every_finished_run(workdir):
    params = tiny_settings(variants=["dense-state"], seeds=[0, 1])
    write_eval(grid(params, workdir)[1], [0.0, 0.5, 1.0])
    text = aggregate.curve_markdown(params, workdir)
    assert (
        "| run | epoch 10 | epoch 20 | epoch 30 |" in text and "| `dense-state/reach-v3/seed1` | 0 | 50 | 100 |" in text
    )


@pytest.mark.slow
def test_the_extra_grid_trains_and_is_evaluated_for_its_own_budget(workdir):
    params = tiny_params(variants=["dense-state"], seeds=[0], epochs=3, eval_every=1)
    params["train"] |= {"extra_variants": ["diffusion-state"], "extra_tasks": [TASK], "extra_epochs": 2}
    params["evaluate"] |= {"episodes": 2, "extra_episodes": 1}
    settings = parse_settings(params)
    main, extra = Run("dense-state", TASK, 0, workdir), Run("diffusion-state", TASK, 0, workdir, extra=True)
    assert [run_of(settings, run.variant, TASK, 0).extra for run in (main, extra)] == [False, True]
    for run in (main, extra):
        train(run, settings, progress=False)
    epochs = {
        run.variant: [json.loads(line)["epoch"] for line in run.train_log.read_text().splitlines()]
        for run in (main, extra)
    }
    assert epochs == {"dense-state": [1, 2, 3], "diffusion-state": [1, 2]}
    # extra_eval_every is null: the main grid's eval_every, so both of the extra run's epochs are test points.
    assert len(list(extra.checkpoint_dir.glob("*.safetensors"))) == 2
    episodes = {run.variant: evaluate_run(run, settings, progress=False)["episodes"] for run in (main, extra)}
    assert episodes == {"dense-state": 2, "diffusion-state": 1}
    table = aggregate.table(aggregate.load_evaluations([main, extra]), settings)
    assert table[["variant", "epochs", "episodes"]].values.tolist() == [
        ["dense-state", 3, 2],
        ["diffusion-state", 2, 1],
    ]
    note = aggregate.markdown(settings, workdir)
    assert "3 of the paper's 3000 epochs" in note and "extra grid (diffusion-state): 2 of the paper's" in note


def adroit_policy(task: str) -> Policy:
    """An untrained state policy shaped for an Adroit task (Door: 28-d actions, 24-d joints, 39-d state)."""
    dims = SUITES["adroit"].dims[task]
    action, proprio, state = dims["action"], dims["agent_pos"]["hand_joints"], dims["state"]
    config = tiny_config("dense", "state", action_dim=action, proprio_dim=proprio, encoder={"state_dim": state})
    g = torch.Generator().manual_seed(0)
    obs = {"agent_pos": torch.randn(4, 2, proprio, generator=g), "state": torch.randn(4, 2, state, generator=g)}
    return fitted_policy(config, {"obs": obs, "action": torch.randn(4, config.horizon, action, generator=g)}).eval()


@pytest.mark.parametrize(
    ("successes", "expected"),
    [
        ({50, 51, 52}, False),  # succeeded mid-episode, then not: a failure, as DP3 scores Adroit
        ({199}, False),  # the step before the last does not count either
        ({200}, True),  # only the last of the 200 steps decides
    ],
)
def test_an_adroit_episode_runs_all_200_steps_and_is_scored_at_the_last(monkeypatch, successes, expected):
    with AdroitEnv("adroit-door", obs_keys=("state", "agent_pos")) as env:
        # The success test scripted by step; the episode's stepping, truncation and scoring are the real ones.
        monkeypatch.setattr(env, "success", lambda: (env.steps in successes, False))
        success, _, steps = run_episodes(adroit_policy("adroit-door"), [env], [0])[0]
    assert (success, steps) == (expected, 200)


def test_a_dropped_pen_ends_the_episode_early_as_a_failure(monkeypatch):
    with AdroitEnv("adroit-pen", obs_keys=("state", "agent_pos")) as env:
        heights = iter([0.2] * 29 + [0.05] * 200)  # the pen's height at each step: below 0.075 m from step 30

        def pen_at_next_height() -> tuple[bool, bool]:
            env.data.xpos[env.env.obj_body_id][2] = next(heights)
            return AdroitEnv.success(env)  # the real test, on the scripted height

        monkeypatch.setattr(env, "success", pen_at_next_height)
        success, _, steps = run_episodes(adroit_policy("adroit-pen"), [env], [0])[0]
    assert (success, steps) == (False, 30)
