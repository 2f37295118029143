"""Both profiles are complete and consistent; the paper profile holds the paper's protocol."""

from pathlib import Path

import pytest
import yaml

from densepolicy.runs import policy_config, train_settings, variant_settings

REPO = Path(__file__).resolve().parents[1]
METAWORLD_SHAPES = {"action": (4,), "agent_pos": (4,), "state": (39,)}


def load(name):
    return yaml.safe_load((REPO / name).read_text())


@pytest.mark.parametrize("name", ["params.yaml", "params-paper.yaml"])
def test_every_variant_builds_a_valid_policy_and_the_grid_is_runnable(name):
    params = load(name)
    for variant in params["variants"]:
        policy_config(params, variant, METAWORLD_SHAPES)
    train = train_settings(params)
    assert set(train["variants"]) <= set(params["variants"])
    demo_tasks = {*params["demos"]["tasks"], *params["adroit"]["tasks"]}
    assert set(train["tasks"]) <= demo_tasks, "every trained task needs its demos stage"


def test_both_profiles_have_the_same_keys():
    def keys(tree, prefix=""):
        return {f"{prefix}{k}" for k, v in tree.items()} | {key for k, v in tree.items() if isinstance(v, dict) and k not in ("heads", "variants") for key in keys(v, f"{prefix}{k}.")}

    assert keys(load("params.yaml")) == keys(load("params-paper.yaml"))


def test_the_paper_profile_is_the_papers_protocol():
    params = load("params-paper.yaml")
    assert params["scale"] == "paper" and load("params.yaml")["scale"] == "cpu"
    assert params["policy"] == {"horizon": 16, "n_obs_steps": 2, "n_action_steps": 8, "d_model": 512}
    assert (params["train"]["epochs"], params["train"]["eval_every"], params["train"]["seeds"]) == (3000, 200, [0, 1, 2])
    assert (params["evaluate"]["episodes"], params["evaluate"]["episode_length"], params["demos"]["n_demos"]) == (20, 200, 10)
    assert len(params["train"]["tasks"]) == 9 and params["demos"]["image_size"] == 84
    assert params["adroit"]["episode_length"] == 200 and params["adroit"]["depth_size"] == 84
    dense = variant_settings(params, "dense-pointcloud")
    assert (dense["head"]["n_layers"], dense["head"]["n_heads"], dense["optim"]["lr"]) == (4, 8, 3e-4)
    assert variant_settings(params, "diffusion-pointcloud")["head"]["down_dims"] == [512, 1024, 2048]
    assert variant_settings(params, "act-image")["optim"]["lr"] == 1e-5
