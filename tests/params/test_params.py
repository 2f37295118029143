"""Every profile is complete and consistent; the paper profile holds the paper's protocol."""

import json
import subprocess
from pathlib import Path

import jsonschema
import pytest
import yaml

from densepolicy.authors import SETTINGS, lookup
from densepolicy.params.files import read_params
from densepolicy.params.json_schema import SCHEMA_FILE, params_schema
from densepolicy.params.settings import load_settings

REPO = Path(__file__).resolve().parents[2]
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


# ------------------------------------------------------------------------------------ the editors' schema

PARAMS_FILES = sorted(path.name for path in REPO.glob("params*.yaml"))
_UNSET = object()


class _UnsetLoader(yaml.SafeLoader):
    """YAML as an editor's server reads it: `!unset` a value of its own, removed before validating."""


_UnsetLoader.add_constructor("!unset", lambda loader, node: _UNSET)


def _as_edited(text: str):
    def strip(value):
        if isinstance(value, dict):
            return {key: strip(item) for key, item in value.items() if item is not _UNSET}
        return [strip(item) for item in value] if isinstance(value, list) else value

    return strip(yaml.load(text, Loader=_UnsetLoader))


def validator() -> jsonschema.Draft7Validator:
    schema = json.loads((REPO / SCHEMA_FILE).read_text())
    jsonschema.Draft7Validator.check_schema(schema)
    return jsonschema.Draft7Validator(schema)


def test_the_committed_schema_is_the_one_the_settings_make():
    assert json.loads((REPO / SCHEMA_FILE).read_text()) == params_schema(), (
        f"stale: python -m densepolicy.params --json-schema > {SCHEMA_FILE}"
    )


@pytest.mark.parametrize("name", PARAMS_FILES)
def test_every_params_file_names_the_schema_and_validates_against_it(name):
    text = (REPO / name).read_text()
    assert text.splitlines()[0] == f"# yaml-language-server: $schema={SCHEMA_FILE}"
    assert [error.message for error in validator().iter_errors(_as_edited(text))] == []


@pytest.mark.parametrize(
    "edit, flagged",
    [
        ("train:\n  epoch: 3\n", "Additional properties are not allowed ('epoch' was unexpected)"),
        ("train:\n  epochs: 0\n", "0 is less than the minimum of 1"),
        ("train:\n  kernels: gemm\n", "'gemm' is not one of ['exact', 'fast']"),
        ("demos:\n  crop_box: [[0, 0], [1, 1, 1]]\n", "[0, 0] is too short"),
        ("variants:\n  a/b: {method: dense}\n", "'a/b' does not match"),
        ("scale: Big Profile\n", "'Big Profile' does not match"),
    ],
)
def test_the_schema_flags_what_the_loader_refuses(edit, flagged):
    messages = [error.message for error in validator().iter_errors(_as_edited(f"extends: params.yaml\n{edit}"))]
    assert any(message.startswith(flagged) for message in messages), messages
