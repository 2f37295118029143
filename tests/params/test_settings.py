"""params.yaml parsed once into typed settings: every kind of bad input is one line naming the key path."""

from pathlib import Path

import pytest
import yaml

from densepolicy.fields import SettingsError
from densepolicy.params.settings import DemoSettings, load_settings, parse_settings

from conftest import changed_params

REPO = Path(__file__).resolve().parents[2]
PARAMS = yaml.safe_load((REPO / "params.yaml").read_text())


def dense_image_encoder(**encoder):
    return lambda p: p["variants"]["dense-image"].update(encoder={**p["variants"]["dense-image"]["encoder"], **encoder})


CASES = {
    "empty list": (lambda p: p["train"].update(seeds=[]), r"^train\.seeds: expected a non-empty list of integers in \[0, 4294967296\), got \[\]$"),
    "seed past numpy's": (lambda p: p["train"].update(seeds=[2**32]), r"^train\.seeds: expected a non-empty list of integers in \[0, 4294967296\), got \[4294967296\]$"),
    "variant name with a slash": (lambda p: p["variants"].update({"a/b": p["variants"]["dense-state"]}),
                                  r"^variants\.a/b: expected a variant name of letters, digits, -, _ and \. \(it names folders and stages\), got 'a/b'$"),
    "more success steps than a first-success demo has": (lambda p: p["demos"].update(success_steps=5),
                                                         r"^demos\.success_steps: a demo that stops at its first success has one step in success, got 5"),
    "zero count": (lambda p: p["demos"].update(n_demos=0), r"^demos\.n_demos: expected an integer >= 1, got 0$"),
    "bool for int": (lambda p: p["evaluate"].update(episodes=True), r"^evaluate\.episodes: expected an integer >= 1, got True$"),
    "string for list": (lambda p: p["train"].update(variants="dense-pointcloud"), r"^train\.variants: expected a non-empty list of strings"),
    "missing section": (lambda p: p.pop("evaluate"), r"^evaluate: missing section in params\.yaml; expected episodes and episode_length$"),
    "unknown section": (lambda p: p.update(evaluation={}), r"^evaluation: unknown section in params\.yaml; expected some of "),
    "unknown kernels": (lambda p: p["train"].update(kernels="gemm"), r"^train\.kernels: unknown value 'gemm'; expected one of exact, fast$"),
    "missing key": (lambda p: p["train"].pop("batch_size"), r"^train\.batch_size: missing; expected an integer >= 1$"),
    "unknown key": (lambda p: p["train"].update(epoch=3), r"^train\.epoch: unknown key; expected one of variants, tasks, seeds"),
    "negative rate": (lambda p: p["variants"]["act-image"].update(optim={**p["variants"]["act-image"]["optim"], "lr": -1e-3}),
                      r"^variants\.act-image\.optim\.lr: expected a number > 0, got -0\.001$"),
    "beta out of range": (lambda p: p["variants"]["act-image"].update(optim={**p["variants"]["act-image"]["optim"], "betas": [0.9, 1.0]}),
                          r"^variants\.act-image\.optim\.betas: expected a probability in \[0, 1\), got \[0\.9, 1\.0\]$"),
    "unknown method": (lambda p: p["variants"]["act-image"].update(method="bc"), r"^variants\.act-image\.method: unknown value 'bc'; expected one of dense, "),
    "bad head key": (lambda p: p["variants"].update({"x": {**p["variants"]["act-image"], "head": {"n_layer": 2}}}),
                     r"^variants\.x\.head\.n_layer: unknown key; expected one of n_encoder_layers"),
    "head vs width": (lambda p: p["variants"].update({"dense-pointcloud": {**p["variants"]["dense-pointcloud"], "head": {"n_heads": 3}}}),
                      r"^variants\.dense-pointcloud\.head\.n_heads: d_model=128 is not divisible by n_heads=3$"),
    "policy rule": (lambda p: p["policy"].update(n_action_steps=16), r"^policy\.n_action_steps: 16 exceeds horizon - n_obs_steps \+ 1 = 15$"),
    "policy key": (lambda p: p["policy"].update(method="dense"), r"^policy\.method: unknown key; expected one of horizon, "),
    "untrained variant": (lambda p: p["train"].update(variants=["dense-lidar"]), r"^train\.variants: unknown variant 'dense-lidar'"),
    "task without demos": (lambda p: p["train"].update(tasks=["door-open-v3"]), r"^train\.tasks: 'door-open-v3' has no demos stage; add it to `demos\.tasks`$"),
    "unknown task": (lambda p: p["demos"].update(tasks=["hammer-v2"]), r"^demos\.tasks: unknown task 'hammer-v2'; expected a task of one of the suites"),
    "task of another suite": (lambda p: p["demos"].update(tasks=["adroit-door"]), r"^demos\.tasks: 'adroit-door' belongs in the `adroit` section's tasks$"),
    "duplicate seed": (lambda p: p["train"].update(seeds=[0, 0]), r"^train\.seeds: lists 0 twice$"),
    "eval after the end": (lambda p: p["train"].update(eval_every=500), r"^train\.eval_every: 500 is larger than train\.epochs=100"),
    "extra eval after its end": (lambda p: p["train"].update(extra_epochs=2, extra_eval_every=3), r"^train\.extra_eval_every: the extra grid's eval_every \(3\) is larger than its epochs \(2\)"),
    "extra epochs before the first test point": (lambda p: p["train"].update(extra_epochs=10, extra_eval_every=None), r"^train\.extra_epochs: the extra grid's eval_every \(25\) is larger than its epochs \(10\)"),
    "extra episodes": (lambda p: p["evaluate"].update(extra_episodes=0), r"^evaluate\.extra_episodes: expected an integer >= 1 or null, got 0$"),
    "overlay key": (lambda p: p["adroit"]["adroit-door"].update(cam="top"), r"^adroit\.adroit-door\.cam: unknown key; expected one of n_demos"),
    "overlay type": (lambda p: p["adroit"].update(depth_size="84"), r"^adroit\.depth_size: expected an integer >= 1, got '84'$"),
    "overlay task section": (lambda p: p["adroit"].update(tasks=["adroit-door"]) or p["adroit"].pop("adroit-door"), r"^adroit\.adroit-door: missing section in params\.yaml"),
    "expert key": (lambda p: p["adroit"]["adroit-pen"]["expert"].update(plan=1), r"^adroit\.adroit-pen\.expert\.plan: unknown key; expected one of planner, approach_steps, palm_offset$"),
    "planner range": (lambda p: p["adroit"]["adroit-door"]["expert"]["planner"].update(samples=0), r"^adroit\.adroit-door\.expert\.planner\.samples: expected an integer >= 1, got 0$"),
    "metaworld expert": (lambda p: p["demos"].update(expert={"x": 1}), r"^demos\.expert: the metaworld experts take no settings, got \{'x': 1\}$"),
    "crop box": (lambda p: p["demos"].update(crop_box=[[0, 0, 0], [1, 0, 1]]), r"^demos\.crop_box: expected \(min xyz, max xyz\) with min < max"),
    "crop box shape": (lambda p: p["demos"].update(crop_box=[[0, 0], [1, 1]]), r"^demos\.crop_box\[0\]: expected a list of 3"),
    "cloud frame": (lambda p: p["demos"].update(cloud_frame="robot"), r"^demos\.cloud_frame: unknown value 'robot'; expected one of world, camera$"),
    "depth clip": (lambda p: p["demos"].update(depth_clip=[1.5, 0.1]), r"^demos\.depth_clip: expected \(znear, zfar\) with 0 < znear < zfar, got \[1\.5, 0\.1\]$"),
    "suite depth clip": (lambda p: p["adroit"].update(depth_clip=[0, 1]), r"^adroit\.depth_clip: expected \(znear, zfar\) with 0 < znear"),
    "rotation": (lambda p: p["demos"].update(cloud_rotation=[61.4, -7]), r"^demos\.cloud_rotation: expected a list of 3"),
    "proprio": (lambda p: p["demos"].update(proprio="fingers"), r"^demos\.proprio: unknown value 'fingers' for .*-v3; expected one of hand_gripper, hand_fingers$"),
    "proprio of another suite": (lambda p: p["adroit"].update(proprio="hand_fingers"), r"^adroit\.proprio: unknown value 'hand_fingers' for adroit-door; expected one of hand_joints$"),
    "latency head": (lambda p: p["latency"].update(heads=["dense", "dp4"]), r"^latency\.heads: unknown head 'dp4'"),
    "sweep memory": (lambda p: p["sweep"].update(mem_gb=0), r"^sweep\.mem_gb: expected a number > 0 or null, got 0$"),
    "not a mapping": (lambda p: p.update(train=[1, 2]), r"^train: expected a mapping of variants, tasks, seeds, epochs, eval_every, batch_size, precision, kernels, save_every_min, threads, extra_variants, extra_tasks, extra_epochs, extra_eval_every, got \[1, 2\]$"),
    # Rules across sections.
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
def test_bad_settings_are_one_line_naming_the_key(case):
    change, message = CASES[case]
    with pytest.raises(SettingsError, match=message) as error:
        parse_settings(changed_params(change))
    assert "\n" not in str(error.value)


def test_the_limits_themselves_are_accepted():
    crop = PARAMS["variants"]["dense-image"]["encoder"]["crop_size"]
    parse_settings(changed_params(lambda p: p["demos"].update(image_size=crop, depth_size=23, n_points=23 * 23)))
    parse_settings(changed_params(lambda p: p["demos"].update(max_attempts=10, episode_length=8)))


def test_the_committed_profiles_parse_and_1e_minus_4_is_a_number():
    for name in ("params.yaml", "params-paper.yaml"):
        load_settings(REPO / name)
    settings = parse_settings(changed_params(lambda p: p["variants"]["act-image"].update(optim={**p["variants"]["act-image"]["optim"], "lr": "1e-4"})))  # fmt: skip
    assert settings.variant("act-image").optim.lr == 1e-4


def test_suite_sections_lay_over_demos():
    settings = load_settings(REPO / "params.yaml")
    assert isinstance(settings.demo_settings("adroit-pen"), DemoSettings)
    pen = settings.demo_settings("adroit-pen")
    assert (pen.max_attempts, pen.camera, pen.episode_length, pen.image_size) == (
        40,
        "vil_camera",
        200,
        settings.demos.image_size,
    )


def test_yaml_errors_are_one_line_and_name_the_anchor_sections(tmp_path):
    text = (REPO / "params.yaml").read_text()
    start, end = text.index("heads:\n  dense:"), text.index("encoders:")
    (tmp_path / "params.yaml").write_text(text[:start] + text[end:])
    with pytest.raises(SettingsError, match=r"params\.yaml: not valid YAML at line \d+: found undefined alias 'dense_head' \(the variants refer to anchors defined in the heads, encoders, optimizers sections\)$"):  # fmt: skip
        load_settings(tmp_path / "params.yaml")
    with pytest.raises(FileNotFoundError, match="no params file"):
        load_settings(tmp_path / "missing.yaml")
