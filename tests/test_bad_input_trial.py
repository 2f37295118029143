"""scripts/bad-input-trial.py on a tiny project, one table row per case: each bad input stops in one line
naming what was wrong, with every output's md5 unchanged, and each good one works.

The project is the tests' tiny profile with one trained dense-state run and an image variant outside the
grid; the trial's cases that need a DVC repository or a mount namespace (`fast=False`) run on a real clone
only (`scripts/bad-input-trial.py <clone>`).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from densepolicy import sweep
from densepolicy.layout import Layout, Run
from densepolicy.params.settings import parse_settings
from densepolicy.store import write_store
from densepolicy.train import train

from conftest import REPO, TASK, TINY_ENCODERS, TINY_HEADS, synthetic_episode, tiny_params
from test_sweep import pipeline  # noqa: F401 (a fixture)

pytestmark = pytest.mark.slow  # `make test-fast` leaves it out: minutes of CPU or many processes


spec = importlib.util.spec_from_file_location("bad_input_trial", REPO / "scripts" / "bad-input-trial.py")
trial = importlib.util.module_from_spec(spec)
sys.modules[spec.name] = trial  # its dataclasses look their module up
spec.loader.exec_module(trial)

# Cases whose fix has not landed yet: the trial reports them BAD until it does.
AWAITING: dict[str, str] = {}
FAST = [
    pytest.param(
        case, id=case.name, marks=[pytest.mark.xfail(reason=AWAITING[case.name])] if case.name in AWAITING else []
    )
    for case in trial.CASES
    if case.fast
]


def episode(rng, length: int, image_size: int, n_points: int) -> dict:
    """A synthetic demo episode with every array the environments make, at the profile's sizes."""
    return synthetic_episode(rng, length) | {
        "image": rng.integers(0, 255, (length, image_size, image_size, 3), dtype=np.uint8),
        "point_cloud": rng.normal(size=(length, n_points, 3)).astype(np.float32),
    }


@pytest.fixture(scope="module")
def clone(tmp_path_factory):
    root = tmp_path_factory.mktemp("clone")
    params = tiny_params(epochs=2, seeds=[0], variants=["dense-state"])
    state = params["variants"]["dense-state"]
    params["variants"]["dense-image"] = state | {"modality": "image", "encoder": TINY_ENCODERS["image"]}
    params["variants"]["dense-image"]["head"] = TINY_HEADS["dense"]
    (root / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    settings = parse_settings(params)
    layout, demos = Layout.of(settings, root), settings.demos
    rng = np.random.default_rng(0)
    episodes = [episode(rng, length, demos.image_size, demos.n_points) for length in (20, 15)]
    write_store(layout.demo_store(TASK), episodes, {"task": TASK})
    train(Run("dense-state", TASK, 0, layout), settings, progress=False)
    return trial.Clone.of(root, Path(sys.executable))


def test_the_trial_holds_a_case_of_every_class_of_issue_31():
    names = " | ".join(case.name for case in trial.CASES)
    for words in (
        "NaN in the store", "episode_ends not increasing", "written twice", "while another process trains",
        "full disk", "smaller than the crop", "unknown camera", "a key of train",
    ):  # fmt: skip
        assert words in names, words


@pytest.mark.parametrize("case", FAST)
def test_a_case_of_the_trial(clone, case):
    outcome = trial.run_case(case, clone)
    if outcome.ok is None:
        pytest.skip(outcome.line())
    assert outcome.ok, outcome.line()


def test_the_sweep_on_a_dvc_yaml_that_reads_a_missing_key_stops_in_one_line(pipeline):  # noqa: F811
    """A trial case of a real clone (`train's extra grid deleted, on sweep`): the settings take a missing
    extra grid as none, but dvc.yaml's matrices read it, and DVC's parser raised a traceback."""
    (pipeline / "dvc.yaml").write_text("stages:\n  extra:\n    matrix:\n      variant: ${train.extra_variants}\n"
                                       "    cmd: echo ${item.variant}\n")  # fmt: skip
    expected = (
        r"^error: failed to parse 'stages\.extra\.matrix' in 'dvc\.yaml': Could not find 'train\.extra_variants'$"
    )
    with pytest.raises(SystemExit, match=expected):
        sweep.main(["--dry-run"])
