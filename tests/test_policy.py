"""The shared policy interface: shapes, save/load, normalizer, determinism, and one-line config errors."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors import safe_open

from densepolicy import METHODS, MODALITIES, Policy, PolicyConfig, load_policy
from densepolicy.encoders.state import ProprioEncoder
from densepolicy.normalizer import Normalizer
from densepolicy.policy import saved_config

from conftest import fitted_policy, tiny_batch, tiny_config


@pytest.mark.parametrize("modality", MODALITIES)
@pytest.mark.parametrize("method", METHODS)
def test_save_then_load_policy_gives_identical_predictions(method, modality, tmp_path):
    config = tiny_config(method, modality)
    batch = tiny_batch(config)
    policy = fitted_policy(config, batch).eval()
    path = policy.save(tmp_path / "policy.safetensors")
    loaded = load_policy(path)
    assert loaded.config == policy.config and not loaded.training
    torch.manual_seed(3)  # diffusion samples from noise
    expected = policy.predict_action(batch["obs"])
    torch.manual_seed(3)
    got = loaded.predict_action(batch["obs"])
    assert got["action"].shape == (4, config.n_action_steps, config.action_dim)
    assert torch.equal(got["action_pred"], expected["action_pred"])


def test_saved_file_holds_config_json_and_plain_tensors_only(tmp_path):
    config = tiny_config("dense", "pointcloud")
    policy = fitted_policy(config, tiny_batch(config))
    path = policy.save(tmp_path / "deep" / "policy.safetensors")
    with safe_open(str(path), framework="pt") as f:
        assert PolicyConfig.from_dict(json.loads(f.metadata()["densepolicy"])["config"]) == config
        keys = set(f.keys())
    assert {"normalizer.action_scale", "normalizer.point_cloud_offset", "normalizer.agent_pos_scale"} <= keys
    assert [p.name for p in path.parent.iterdir()] == ["policy.safetensors"]  # no temporary file left behind


def test_load_rejects_files_that_are_not_policies(tmp_path):
    with pytest.raises(FileNotFoundError, match="no saved policy"):
        load_policy(tmp_path / "missing.safetensors")
    from safetensors.torch import save_file

    save_file({"x": torch.zeros(1)}, tmp_path / "other.safetensors")
    with pytest.raises(ValueError, match="not a densepolicy file"):
        load_policy(tmp_path / "other.safetensors")


SAVE_IN_A_PROCESS = """
import sys, torch
sys.path.insert(0, {tests!r})
from conftest import fitted_policy, tiny_batch, tiny_config
config = tiny_config("diffusion", "pointcloud")
fitted_policy(config, tiny_batch(config)).save({path!r})
"""


@pytest.mark.slow
def test_the_same_policy_saved_by_separate_processes_is_byte_identical(tmp_path):
    paths = [tmp_path / f"{i}.safetensors" for i in range(4)]
    for path in paths:
        code = SAVE_IN_A_PROCESS.format(tests=str(Path(__file__).parent), path=str(path))
        subprocess.run([sys.executable, "-c", code], check=True, timeout=300)
    assert len({path.read_bytes() for path in paths}) == 1


def test_a_damaged_or_earlier_format_file(tmp_path):
    config = tiny_config("dense", "state")
    policy = fitted_policy(config, tiny_batch(config))
    path = policy.save(tmp_path / "policy.safetensors")
    truncated = tmp_path / "truncated.safetensors"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(ValueError, match=r"truncated\.safetensors: not a readable safetensors file \(") as error:
        load_policy(truncated)
    assert "\n" not in str(error.value)
    from safetensors.torch import load_file, save_file

    # densepolicy/1 wrote the format and the config as two metadata keys.
    legacy = tmp_path / "legacy.safetensors"
    save_file(load_file(path), legacy, metadata={"format": "densepolicy/1", "config": json.dumps(config.to_dict())})
    assert saved_config(legacy) == config and load_policy(legacy).config == config


def test_normalizer_maps_the_data_range_to_minus_one_one_and_back():
    data = torch.tensor([[0.0, 10.0, 5.0], [2.0, 30.0, 5.0], [1.0, 20.0, 5.0]])
    norm = Normalizer().fit({"x": data})
    out = norm.normalize("x", data)
    assert torch.allclose(out[:, :2].min(0).values, torch.tensor([-1.0, -1.0]))
    assert torch.allclose(out[:, :2].max(0).values, torch.tensor([1.0, 1.0]))
    assert torch.equal(out[:, 2], torch.zeros(3))  # a constant feature is centred, not divided by zero
    assert torch.allclose(norm.unnormalize("x", out), data)


def test_unfitted_normalizer_names_the_missing_key():
    config = tiny_config()
    policy = Policy(config)
    with pytest.raises(
        ValueError, match=r"^normalizer: no statistics for 'state' \(fitted: none\); call policy.normalizer.fit first$"
    ):
        policy.compute_loss(tiny_batch(config))


def test_fitting_on_no_samples_names_the_key():
    with pytest.raises(ValueError, match=r"^normalizer\.fit: 'action' has no samples$"):
        Normalizer().fit({"agent_pos": torch.zeros(4, 2), "action": torch.zeros(0, 3)})


def test_normalizer_statistics_are_saved_with_the_policy(tmp_path):
    config = tiny_config()
    batch = tiny_batch(config)
    policy = fitted_policy(config, batch)
    loaded = load_policy(policy.save(tmp_path / "p.safetensors"))
    assert loaded.normalizer.keys == ["action", "agent_pos", "state"]
    assert torch.equal(
        loaded.normalizer.normalize("action", batch["action"]), policy.normalizer.normalize("action", batch["action"])
    )


@pytest.mark.parametrize(
    "fields, message",
    [
        (
            dict(method="dense_policy"),
            r"^method: unknown value 'dense_policy'; expected one of dense, diffusion, act, next_token, next_chunk$",
        ),
        (dict(modality="depth"), r"^modality: unknown value 'depth'; expected one of image, pointcloud, state$"),
        (dict(method="dense", horizon=1, n_obs_steps=1, n_action_steps=1), r"^horizon: Dense Policy needs T >= 2"),
        (
            dict(method="next_chunk", horizon=6, head={"chunk_size": 4}, n_action_steps=1),
            r"^head\.chunk_size: chunk_size=4 does not divide horizon=6$",
        ),
        (dict(d_model=100), r"^head\.n_heads: d_model=100 is not divisible by n_heads=8$"),
        (dict(method="act", d_model=100), r"^head\.n_heads: d_model=100 is not divisible by n_heads=8$"),
        (
            dict(head={"n_layer": 4}),
            r"^head\.n_layer: unknown key; expected one of n_layers, n_heads, ffn_dim, dropout, expansion, "
            r"conditioning$",
        ),
        (dict(head={"expansion": "cubic"}), r"^head\.expansion: unknown value 'cubic'; expected one of paper, linear$"),
        (
            dict(horizon=16, n_obs_steps=2, n_action_steps=16),
            r"^n_action_steps: 16 exceeds horizon - n_obs_steps \+ 1 = 15$",
        ),
        (
            dict(method="diffusion", horizon=6, head={"down_dims": [32, 64, 128]}, n_action_steps=1),
            r"^horizon: the UNet with 3 levels needs a horizon divisible by 4, got 6$",
        ),
        (dict(proprio_mask_prob=1.5), r"^proprio_mask_prob: expected a probability in \[0, 1\), got 1.5$"),
        (
            dict(method="diffusion", head={"down_dims": [30, 64]}),
            r"^head\.down_dims: width 30 is not divisible by n_groups=8$",
        ),
        (
            dict(method="diffusion", head={"down_dims": []}),
            r"^head\.down_dims: expected a non-empty list of integers >= 1, got \[\]$",
        ),
        (dict(method="diffusion", head={"n_groups": 0}), r"^head\.n_groups: expected an integer >= 1, got 0$"),
        (
            dict(method="diffusion", head={"inference_steps": 200}),
            r"^head\.inference_steps: 200 exceeds train_steps=100$",
        ),
        (
            dict(method="diffusion", head={"prediction_type": "v_prediction"}),
            r"^head\.prediction_type: unknown value 'v_prediction'; expected one of epsilon, sample$",
        ),
        (dict(method="act", head={"kl_weight": -1}), r"^head\.kl_weight: expected a number >= 0, got -1$"),
        (
            dict(method="diffusion", head=[1, 2]),
            r"^head: expected a mapping of down_dims, kernel_size, .*, beta_schedule, got \[1, 2\]$",
        ),
    ],
)
def test_bad_configs_raise_one_line_errors_naming_the_field(fields, message):
    with pytest.raises(ValueError, match=message) as error:
        PolicyConfig.from_dict(fields)
    assert "\n" not in str(error.value)


def test_unknown_top_level_key_is_named():
    with pytest.raises(ValueError, match=r"^horizn: unknown key; expected one of method, modality"):
        PolicyConfig.from_dict({"horizn": 16})


def test_config_survives_a_json_round_trip():
    config = tiny_config("diffusion", "image", encoder={"cameras": ("front", "wrist")})
    assert PolicyConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config


@pytest.mark.parametrize(
    "mutate, message",
    [
        (
            lambda obs: obs.pop("agent_pos"),
            r"^obs: missing key 'agent_pos'; a pointcloud policy reads point_cloud, agent_pos$",
        ),
        (
            lambda obs: obs.update(point_cloud=obs["point_cloud"][:, :1]),
            r"^obs\['point_cloud'\]: expected shape \(B, 2, N, 3\), got \(4, 1, 32, 3\)$",
        ),
        (
            lambda obs: obs.update(agent_pos=obs["agent_pos"][..., :1]),
            r"^obs\['agent_pos'\]: expected shape \(B, 2, 2\), got \(4, 2, 1\)$",
        ),
        (
            lambda obs: obs.update(agent_pos=obs["agent_pos"][:3]),
            r"^obs\['agent_pos'\]: batch size 3 differs from the other keys' 4$",
        ),
    ],
)
def test_bad_observations_raise_one_line_errors_naming_the_key(mutate, message):
    config = tiny_config("dense", "pointcloud")
    batch = tiny_batch(config)
    policy = fitted_policy(config, batch).eval()
    mutate(batch["obs"])
    with pytest.raises(ValueError, match=message):
        policy.predict_action(batch["obs"])


def test_bad_action_shape_is_named():
    config = tiny_config()
    batch = tiny_batch(config)
    policy = fitted_policy(config, batch)
    with pytest.raises(ValueError, match=r"^batch\['action'\]: expected shape \(B, 8, 3\), got \(4, 7, 3\)$"):
        policy.compute_loss({"obs": batch["obs"], "action": batch["action"][:, :7]})


@pytest.mark.parametrize("method", METHODS)
def test_same_seed_same_training_on_the_cpu(method):
    def train(seed):
        config = tiny_config(method, "pointcloud")
        batch = tiny_batch(config)
        torch.manual_seed(seed)
        policy = Policy(config)
        policy.normalizer.fit(
            {
                "action": batch["action"],
                "agent_pos": batch["obs"]["agent_pos"],
                "point_cloud": batch["obs"]["point_cloud"],
            }
        )
        opt = torch.optim.AdamW(policy.parameters(), lr=1e-3)
        for _ in range(3):
            loss, _ = policy.compute_loss(batch)
            opt.zero_grad()
            loss.backward()
            opt.step()
        return loss.item(), torch.cat([p.flatten() for p in policy.parameters()])

    (loss_a, params_a), (loss_b, params_b), (_, params_c) = train(0), train(0), train(1)
    assert loss_a == loss_b and torch.equal(params_a, params_b)
    assert not torch.equal(params_a, params_c)


def test_image_policy_crops_randomly_in_training_and_centrally_in_evaluation():
    config = tiny_config("dense", "image")
    encoder = Policy(config).encoder.visual
    images = torch.arange(2 * 3 * 16 * 16, dtype=torch.float32).reshape(2, 3, 16, 16)
    encoder.eval()
    assert torch.equal(encoder._crop(images), images[..., 1:15, 1:15])
    encoder.train()
    torch.manual_seed(0)
    crops = {tuple(encoder._crop(images)[:, 0, 0, 0].tolist()) for _ in range(20)}
    assert len(crops) > 1


def test_the_proprio_mask_zeroes_inputs_in_training_and_is_off_at_inference():
    torch.manual_seed(0)
    masked = ProprioEncoder(4, (8,), 16, mask_prob=1.0)
    unmasked = ProprioEncoder(4, (8,), 16, mask_prob=0.0)
    unmasked.load_state_dict(masked.state_dict())
    agent_pos = torch.randn(3, 2, 4)
    with torch.no_grad():
        assert torch.equal(masked.eval()(agent_pos), unmasked.eval()(agent_pos))
        # Probability 1: every element is zeroed, so the output is the network's response to zeros.
        assert torch.equal(masked.train()(agent_pos), unmasked(torch.zeros_like(agent_pos)))


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda tensors, weight: tensors.pop(weight), r"its config makes the tensor {weight}, which the file does not hold$"),
        (lambda tensors, weight: tensors.update(extra=torch.zeros(2)), r"holds the tensor extra, which its config does not make$"),
        (lambda tensors, weight: tensors.update({weight: torch.ones(7)}), r"the tensor {weight} is \(7,\), its config makes \("),
    ],
)  # fmt: skip
def test_a_checkpoint_whose_header_disagrees_with_its_tensors_is_one_line(tmp_path, edit, message):
    from safetensors.torch import load_file, save_file

    config = tiny_config("dense", "state")
    path = fitted_policy(config, tiny_batch(config)).save(tmp_path / "policy.safetensors")
    with safe_open(str(path), framework="pt") as f:
        metadata = f.metadata()
    tensors = load_file(path)
    weight = min(name for name in tensors if not name.startswith("normalizer."))
    edit(tensors, weight)
    save_file(tensors, tmp_path / "edited.safetensors", metadata=metadata)
    with pytest.raises(ValueError, match=message.format(weight=re.escape(weight))) as error:
        load_policy(tmp_path / "edited.safetensors")
    assert "\n" not in str(error.value)
