"""eval.json is checked where it is read: a file no evaluation of the run could have written stops the reader in
one line naming the file, what is wrong and the stage that writes it again; every committed one passes."""

import json

import pytest

from densepolicy.evaluations import read_evaluation
from densepolicy.layout import Layout, Run, grid
from densepolicy.metrics import top_k_mean
from densepolicy.params.settings import load_settings

from conftest import REPO


def evaluation(**changed) -> dict:
    points = [{"epoch": 2, "success_rate": 1 / 3, "successes": [True, False, False], "env_steps": 30},
              {"epoch": 4, "success_rate": 2 / 3, "successes": [True, True, False], "env_steps": 25}]  # fmt: skip
    rates = [p["success_rate"] for p in points]
    data = {"variant": "dense-state", "task": "hammer-v3", "seed": 0, "scale": "x", "episodes": 3,
            "top5_success": top_k_mean(rates), "final_success": rates[-1], "video_success": True,
            "test_points": points}  # fmt: skip
    return data | changed


def written(tmp_path, data) -> Run:
    run = Run("dense-state", "hammer-v3", 0, Layout(tmp_path, "x"))
    run.evaluation.parent.mkdir(parents=True)
    run.evaluation.write_text(data if isinstance(data, str) else json.dumps(data))
    return run


def point(**changed) -> list[dict]:
    points = evaluation()["test_points"]
    return [points[0] | changed, points[1]]


CASES = {
    "not JSON": ('{"variant": ', r"not JSON \(Expecting value at line 1\)"),
    "a list": ([1, 2], r"expected a mapping, got list"),
    "another run's": (evaluation(seed=1), r"seed is 1, expected 0: another run's evaluation"),
    "another profile's": (evaluation(scale="quick"), r"scale is 'quick', expected 'x': another run's evaluation"),
    "no test points": (evaluation(test_points=[]), r"test_points: expected a non-empty list, got \[\]"),
    "negative rate": (evaluation(test_points=point(success_rate=-0.1)), r"test_points\[0\]\.success_rate: expected a number in \[0, 1\], got -0\.1"),
    "NaN rate": (evaluation(test_points=point(success_rate=float("nan"))), r"test_points\[0\]\.success_rate: expected a number in \[0, 1\], got nan"),
    "rate not its successes'": (evaluation(test_points=point(success_rate=1.0)), r"test_points\[0\]\.success_rate is 1\.0, but its successes give 0\.333"),
    "more successes than episodes": (evaluation(test_points=point(successes=[True] * 4, success_rate=1.0)), r"test_points\[0\]: 4 successes, expected one per episode \(3\)"),
    "a success not a bool": (evaluation(test_points=point(successes=[1, 0, 0])), r"test_points\[0\]\.successes: expected a list of true/false"),
    "epochs out of order": (evaluation(test_points=point(epoch=6)), r"test_points: epochs \[6, 4\], expected increasing"),
    "top-5 not its rates'": (evaluation(top5_success=0.9), r"top5_success is 0\.9, but its test points' rates give 0\.5"),
    "no env steps": (evaluation(test_points=point(env_steps=0)), r"test_points\[0\]\.env_steps: expected an integer >= its 3 episodes, got 0"),
}  # fmt: skip


@pytest.mark.parametrize("case", CASES)
def test_a_file_no_evaluation_of_the_run_could_have_written_is_one_line_naming_it(case, tmp_path):
    data, message = CASES[case]
    run = written(tmp_path, data)
    with pytest.raises(
        ValueError, match=rf"^{run.evaluation}: {message}.*; rerun `dvc repro evaluate@x-dense-state-hammer-v3-0`$"
    ):
        read_evaluation(run)


def test_an_evaluation_of_an_earlier_training_is_named_by_the_runs_log(tmp_path):
    run = written(tmp_path, evaluation())
    assert read_evaluation(run)["top5_success"] == pytest.approx(0.5)  # no log here: nothing to date it by
    run.train_log.write_text("".join(json.dumps({"epoch": e, "loss": 1.0}) + "\n" for e in range(1, 5)))
    assert read_evaluation(run)["final_success"] == pytest.approx(2 / 3)
    run.train_log.write_text("".join(json.dumps({"epoch": e, "loss": 1.0}) + "\n" for e in range(1, 7)))
    with pytest.raises(ValueError, match=r"its last test point is epoch 4, but train_log.jsonl ends at epoch 6: an "
                       "evaluation of another training"):  # fmt: skip
        read_evaluation(run)


def test_every_committed_evaluation_passes_against_its_profiles_budget():
    read = 0
    for params in ["params.yaml", *sorted(path.name for path in REPO.glob("params-*.yaml"))]:
        settings = load_settings(REPO / params)
        for run in grid(settings, Layout.of(settings, REPO)):
            if run.evaluation.is_file():
                read_evaluation(run)
                read += 1
    assert read >= 100
