"""The evaluation benchmark: serial and parallel episodes of one policy, timed side by side, must agree."""

import pytest

from densepolicy import bench, evaluate

from conftest import TASK, tiny_settings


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
