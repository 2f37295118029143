"""Rules across sections, checked when the settings are parsed, whichever entry point parses them first: one
line naming the full key path, before any simulator, store or model exists."""

import copy
from pathlib import Path

import pytest
import yaml

from densepolicy import demos, evaluate, train
from densepolicy.envs import SUITES
from densepolicy.schema import SettingsError
from densepolicy.settings import parse_settings

REPO = Path(__file__).resolve().parents[1]
PARAMS = yaml.safe_load((REPO / "params.yaml").read_text())


def changed(change) -> dict:
    params = copy.deepcopy(PARAMS)
    change(params)
    return params


def dense_image_encoder(**encoder):
    return lambda p: p["variants"]["dense-image"].update(encoder={**p["variants"]["dense-image"]["encoder"], **encoder})


CASES = {
    "unknown camera": (lambda p: p["demos"].update(camera="nowhere"),
                       r"^demos\.camera: unknown camera 'nowhere' for hammer-v3; expected one of topview, corner, corner2, corner3, corner4, behindGripper, gripperPOV$"),
    "another suite's camera": (lambda p: p["adroit"]["adroit-door"].update(camera="corner2"),
                               r"^adroit\.adroit-door\.camera: unknown camera 'corner2' for adroit-door; expected one of fixed, vil_camera, top$"),
    "crop larger than the frames": (dense_image_encoder(crop_size=200),
                                    r"^variants\.dense-image\.encoder\.crop_size: 200 is larger than demos\.image_size 48$"),
    "frames smaller than the crop": (lambda p: p["demos"].update(image_size=32),
                                     r"^variants\.dense-image\.encoder\.crop_size: 44 is larger than demos\.image_size 32$"),
    "a suite's frames": (lambda p: p["adroit"].update(tasks=["adroit-door"], image_size=32),
                         r"^variants\.dense-image\.encoder\.crop_size: 44 is larger than adroit\.image_size 32$"),
    "a variant outside the grid": (lambda p: p["train"].update(extra_variants=[], extra_tasks=[]) or p["demos"].update(image_size=40),
                                   r"^variants\.dense-image\.encoder\.crop_size: 44 is larger than demos\.image_size 40$"),
    "an image the environments do not make": (dense_image_encoder(cameras=["front"]),
                                              r"^variants\.dense-image\.encoder\.cameras: 'front' is not an image of the hammer-v3 demos; expected some of image$"),
    "more points than pixels": (lambda p: p["demos"].update(depth_size=16),
                                r"^demos\.n_points: 512 is more than the 256 pixels of the depth frames \(demos\.depth_size 16\); every point cloud would repeat points$"),
    "a suite's depth frames": (lambda p: p["adroit"]["adroit-pen"].update(depth_size=8),
                               r"^demos\.n_points: 512 is more than the 64 pixels of the depth frames \(adroit\.adroit-pen\.depth_size 8\)"),
    "fewer attempts than demos": (lambda p: p["demos"].update(max_attempts=5),
                                  r"^demos\.max_attempts: 5 expert episodes cannot give demos\.n_demos 10 successful ones$"),
    "a suite's attempts": (lambda p: p["adroit"]["adroit-pen"].update(max_attempts=3),
                           r"^adroit\.adroit-pen\.max_attempts: 3 expert episodes cannot give demos\.n_demos 10 successful ones$"),
    "episodes shorter than a window": (lambda p: p["demos"].update(episode_length=5),
                                       r"^demos\.episode_length: 5 steps are fewer than the 8 of dense-pointcloud's shortest training window \(horizon 16 - n_obs_steps 2 - n_action_steps 8 \+ 2\); no hammer-v3 demo could train it$"),
    "a variant's own horizon": (lambda p: p["demos"].update(episode_length=10) or p["variants"]["dense-state"].update(policy={"horizon": 32}),
                                r"^demos\.episode_length: 10 steps are fewer than the 24 of dense-state's shortest training window \(horizon 32 - "),
}  # fmt: skip


@pytest.mark.parametrize("case", CASES)
def test_a_rule_across_sections_is_one_line_naming_the_key(case):
    change, message = CASES[case]
    with pytest.raises(SettingsError, match=message) as error:
        parse_settings(changed(change))
    assert "\n" not in str(error.value)


def test_the_limits_themselves_are_accepted():
    crop = PARAMS["variants"]["dense-image"]["encoder"]["crop_size"]
    parse_settings(changed(lambda p: p["demos"].update(image_size=crop, depth_size=23, n_points=23 * 23)))
    parse_settings(changed(lambda p: p["demos"].update(max_attempts=10, episode_length=8)))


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
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(changed(lambda p: p["demos"].update(camera="nowhere"))))
    with pytest.raises(SystemExit, match=r"^error: demos\.camera: unknown camera 'nowhere' for hammer-v3; "):
        ENTRY_POINTS[entry_point]("params.yaml")
    assert sorted(path.name for path in tmp_path.iterdir()) == ["params.yaml"]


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
