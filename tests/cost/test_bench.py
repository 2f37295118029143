"""The evaluation benchmark: serial and parallel episodes of one policy, timed side by side, must agree."""

import argparse
import json

import pytest

from densepolicy import evaluate
from densepolicy.cost import bench
from densepolicy.layout import Layout, Run

from conftest import TASK, tiny_params, tiny_settings

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: minutes of CPU or many processes


def test_the_evaluation_bench_times_serial_and_parallel_episodes_of_one_policy(tmp_path):
    settings = tiny_settings(variants=["dense-state"], seeds=[0])
    result = bench.bench_evaluate(settings, "dense-state", TASK, episodes=2, workers=2, root=tmp_path)
    assert 0 < result["env steps/episode"] <= settings.evaluate.episode_length
    assert result["serial s/episode"] > 0 and result["2 workers s/episode"] > 0
    assert result["successes"] in (0, 1, 2)


def test_the_evaluation_bench_refuses_parallel_outcomes_that_differ_from_serial_ones(tmp_path, monkeypatch):
    def one_more_step(checkpoints, task, episodes, env_settings, workers, frames, progress):
        point = evaluate.evaluate_policy(evaluate.load_policy(checkpoints[0]), task, episodes, env_settings)
        return [point | {"env_steps": point["env_steps"] + 1}]

    monkeypatch.setattr(evaluate, "evaluate_in_parallel", one_more_step)
    settings = tiny_settings(variants=["dense-state"], seeds=[0])
    with pytest.raises(RuntimeError, match="2 workers gave other outcomes than a serial evaluation"):
        bench.bench_evaluate(settings, "dense-state", TASK, episodes=1, workers=2, root=tmp_path)


@pytest.mark.parametrize("flag", ["--episodes", "--workers", "--steps"])
def test_a_count_below_one_stops_the_bench_in_one_line(flag, capsys):
    with pytest.raises(SystemExit):
        bench.main(["evaluate", flag, "0"])
    assert f"{flag}: expected an integer >= 1, got 0" in capsys.readouterr().err.splitlines()[-1]


def test_a_missing_params_file_stops_the_bench_in_one_line(tmp_path):
    with pytest.raises(SystemExit, match=r"^error: .*nope.yaml: no params file"):
        bench.main(["train", "--params", str(tmp_path / "nope.yaml")])


def test_the_step_bench_times_each_setting_in_its_own_process_against_the_floor(tmp_path, capsys):
    params = tmp_path / "params.yaml"
    params.write_text(json.dumps(tiny_params()))
    rows = bench.bench_step(params, ["diffusion-state"], TASK, steps=1, repeats=1)
    assert [row["setting"] for row in rows] == [name for name, _, _ in bench.STEP_SETTINGS]
    assert all(row["median_s"] > 0 and row["floor_s"] > 0 and row["gflop"] > 0 for row in rows)
    assert all(row["faults_per_step"] >= 0 and row["committed_s"] is None for row in rows)
    bench.print_step_table(rows, argparse.Namespace(params=params, task=TASK, repeats=1, steps=1))
    assert "diffusion-state: against glibc defaults, exact: memory kept, exact" in capsys.readouterr().out


def test_the_committed_step_time_is_an_epochs_median_over_its_steps(tmp_path):
    settings = tiny_settings(variants=["dense-state"], seeds=[0])
    run = Run("dense-state", TASK, 0, Layout(tmp_path, settings.scale))
    run.train_timing.parent.mkdir(parents=True)
    run.train_timing.write_text("".join(json.dumps({"epoch": e, "seconds": s}) + "\n" for e, s in enumerate([9, 4, 5])))
    run.train_log.parent.mkdir(parents=True)
    run.train_log.write_text(json.dumps({"epoch": 1, "step": 10, "loss": 1.0}) + "\n")
    assert bench.committed_step_seconds(settings, "dense-state", TASK, Layout(tmp_path, settings.scale)) == 0.5


def test_the_render_bench_times_each_rasteriser_setting_in_its_own_process_and_compares_the_bytes(tmp_path, capsys):
    params = tmp_path / "params.yaml"
    params.write_text(json.dumps(tiny_params()))
    rows = bench.bench_render(params, TASK, steps=4, repeats=1)
    assert [row["setting"] for row in rows] == [name for name, _ in bench.RENDER_SETTINGS]
    assert all(row["observe_ms"] > 0 and row["depth_ms"] > 0 for row in rows)
    assert len({digest for row in rows for digest in row["sha256"]}) == 1
    bench.print_render_table(rows, argparse.Namespace(params=params, task=TASK, repeats=1, steps=4))
    assert "observations' bytes the same in every process" in capsys.readouterr().out


def image_params(tmp_path) -> tuple:
    """tiny_params with an image variant of Dense (the tiny head, a 20-pixel crop of params.yaml's 48)."""
    params = tiny_params()
    params["variants"]["dense-image"] = params["variants"]["dense-state"] | {
        "modality": "image", "encoder": {"cameras": ["image"], "crop_size": 20},
    }  # fmt: skip
    path = tmp_path / "params.yaml"
    path.write_text(json.dumps(params))
    return path, params


def test_a_cheaper_image_size_reaches_every_tasks_images_and_only_the_image_variants_crops(tmp_path):
    from densepolicy.params.settings import parse_settings

    _, params = image_params(tmp_path)
    smaller = bench.at_image_size(parse_settings(params), 24, 16)
    assert smaller.task_shapes(TASK)["image"] == (24, 24, 3)
    assert smaller.demo_settings("adroit-door").image_size == 24  # a suite section's own tasks too
    assert smaller.variants["dense-image"].encoder["crop_size"] == 16
    assert "crop_size" not in smaller.variants["dense-state"].encoder


@pytest.mark.parametrize("text", ["84", "76/84", "84/0", "a/b", "84/76/1"])
def test_an_image_size_is_an_image_and_a_crop_no_larger(text):
    with pytest.raises(argparse.ArgumentTypeError, match="expected IMAGE/CROP"):
        bench.image_size(text)


def test_the_image_size_bench_times_each_size_in_its_own_process_and_prices_a_run(tmp_path, capsys):
    path, _ = image_params(tmp_path)
    sizes = [(24, 20), (16, 12)]
    rows = bench.bench_image_size(path, ["dense-image"], TASK, sizes, steps=1, repeats=1)
    assert [(row["image"], row["crop"]) for row in rows] == sizes
    assert all(row["step_s"] > 0 and row["inference_s"] > 0 for row in rows)
    settings = bench.load_settings(path)
    bench.print_image_size_table(rows, settings, argparse.Namespace(params=path, task=TASK, repeats=1, steps=1,
                                                                    steps_per_epoch=3))  # fmt: skip
    first, second = capsys.readouterr().out.splitlines()[-2:]
    assert first.split()[:2] == ["dense-image", "24/20"] and first.split()[-2] == "1.00x"
    assert second.split()[:2] == ["dense-image", "16/12"]
    with pytest.raises(ValueError, match="dense-state is not an image variant"):
        bench.bench_image_size(path, ["dense-state"], TASK, sizes, steps=1, repeats=1)
