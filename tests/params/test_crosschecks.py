"""Rules across sections are checked when the settings are parsed (their cases are in test_settings.py),
whichever entry point parses them first: one line naming the full key path, before any simulator, store
or model exists."""

import pytest
import yaml

from densepolicy import demos, evaluate, train
from densepolicy.envs import SUITES

from conftest import changed_params

ENTRY_POINTS = {
    "demos": lambda params: demos.main(["--task", "hammer-v3", "--params", params]),
    "train": lambda params: train.main(["--variant", "dense-state", "--task", "hammer-v3", "--seed", "0", "--params", params]),
    "evaluate": lambda params: evaluate.main(["--variant", "dense-state", "--task", "hammer-v3", "--seed", "0", "--params", params]),
}  # fmt: skip


@pytest.mark.parametrize("entry_point", ENTRY_POINTS)
def test_every_entry_point_refuses_an_unknown_camera_before_it_starts(entry_point, tmp_path, monkeypatch):
    """Training accepted `demos.camera: nowhere` and the demos stage refused it only once its simulator was
    built; now each stops while it parses the settings, in a folder where nothing else exists."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(changed_params(lambda p: p["demos"].update(camera="nowhere"))))
    with pytest.raises(SystemExit, match=r"^error: demos\.camera: unknown camera 'nowhere' for hammer-v3; "):
        ENTRY_POINTS[entry_point]("params.yaml")
    assert sorted(path.name for path in tmp_path.iterdir()) == ["params.yaml"]


@pytest.mark.slow
def test_the_static_camera_lists_are_the_simulators_models():
    """`Suite.cameras` lets the settings check a camera name without importing a simulator; it must be the
    cameras each task's model has, as the environment builds it (Door's added `top` included)."""
    from densepolicy.envs.adroit import AdroitEnv
    from densepolicy.envs.metaworld import MetaWorldEnv

    for suite, environment in (("metaworld", MetaWorldEnv), ("adroit", AdroitEnv)):
        for task in SUITES[suite].tasks:
            with environment(task, obs_keys=()) as env:
                model = env.env.model
                names = tuple(model.camera(index).name for index in range(model.ncam))
            assert SUITES[suite].camera_names(task) == names, task
