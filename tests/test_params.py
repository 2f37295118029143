"""Every profile is complete and consistent; the paper profile holds the paper's protocol."""

import subprocess
from pathlib import Path

import pytest

from densepolicy.authors import SETTINGS, lookup
from densepolicy.paramsfile import read_params
from densepolicy.settings import load_settings

REPO = Path(__file__).resolve().parents[1]
METAWORLD_SHAPES = {"action": (4,), "agent_pos": (4,), "state": (39,)}


def load(name):
    """A profile materialised (overlays laid over what they extend), anchors resolved."""
    return read_params(REPO / name)[0]


@pytest.mark.parametrize("name", ["params.yaml", "params-paper.yaml"])
def test_every_variant_builds_a_valid_policy_and_the_grid_is_runnable(name):
    settings = load_settings(REPO / name)
    for variant in settings.variants:
        settings.policy_config(variant, METAWORLD_SHAPES)
    assert set(settings.train.variants) <= set(settings.variants)
    assert set(settings.train.tasks) <= set(settings.tasks_with_demos()), "every trained task needs its demos stage"


def test_every_profile_has_the_same_keys():
    """Sections and their keys; `policy` may leave a PolicyConfig field to its default (the paper profile
    writes proprio_mask_prob, the committed quick runs were made without it)."""

    def keys(tree, prefix=""):
        return {f"{prefix}{k}" for k, v in tree.items() if prefix != "policy."} | {
            key
            for k, v in tree.items()
            if isinstance(v, dict) and k not in ("heads", "variants", "optimizers")
            for key in keys(v, f"{prefix}{k}.")
        }

    profiles = sorted(path.name for path in REPO.glob("params-*.yaml"))
    assert {"params-paper.yaml", "params-cpu.yaml", "params-cpu-ourobs.yaml", "params-evidence.yaml"} <= set(profiles)
    for name in profiles:
        assert keys(load("params.yaml")) == keys(load(name)), name


def test_the_paper_profile_is_the_papers_protocol():
    settings = load_settings(REPO / "params-paper.yaml")
    assert settings.scale == "paper" and load_settings(REPO / "params.yaml").scale == "quick"
    assert settings.policy == {
        "horizon": 4,
        "n_obs_steps": 2,
        "n_action_steps": 3,
        "d_model": 256,
        "condition": "flattened",
        "proprio_hidden": [64, 64],
        "proprio_mask_prob": 0.0,
    }
    assert (settings.train.epochs, settings.train.eval_every, settings.train.seeds) == (3000, 200, (0, 1, 2))
    assert (settings.evaluate.episodes, settings.evaluate.episode_length, settings.demos.n_demos) == (20, 200, 10)
    assert len(settings.train.tasks) == 9 and settings.demos.image_size == 84
    door = settings.demo_settings("adroit-door")
    assert door.episode_length == 200 and door.depth_size == 84
    dense = settings.variant("dense-pointcloud")
    assert (dense.head["n_layers"], dense.head["n_heads"], dense.head["ffn_dim"]) == (4, 8, 1024)
    # One recipe for both heads in simulation: DP3's workspace (authors.py).
    assert dense.optim == settings.variant("diffusion-pointcloud").optim
    assert (dense.optim.lr, dense.optim.warmup_steps, dense.optim.ema) == (1e-4, 500, True)
    real_robot = settings.variant("dense_real_robot-pointcloud")
    assert (real_robot.optim.lr, real_robot.optim.warmup_steps, real_robot.optim.ema) == (3e-4, 2000, False)
    assert real_robot.policy == {"proprio_mask_prob": 0.3}
    assert settings.variant("diffusion-pointcloud").head["down_dims"] == [512, 1024, 2048]
    assert settings.variant("act-image").optim.lr == 1e-5


def test_the_paper_profile_holds_every_setting_the_authors_state():
    params = load("params-paper.yaml")
    for path, value, source in SETTINGS:
        assert lookup(params, path) == value, f"{path}: {lookup(params, path)!r}, but {source} says {value!r}"


def test_an_unknown_profile_stops_make_before_params_yaml_is_touched():
    before = (REPO / "params.yaml").read_bytes()
    done = subprocess.run(
        ["make", "-s", "profile-params", "PROFILE=nope"], cwd=REPO, capture_output=True, text=True, timeout=60
    )
    assert done.returncode != 0 and (REPO / "params.yaml").read_bytes() == before
    assert done.stderr.splitlines()[0].startswith("error: PROFILE=nope: no params-nope.yaml; expected one of: ")
    assert {"cpu", "paper"} <= set(done.stderr.splitlines()[0].split(": ")[-1].split())
