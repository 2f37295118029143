"""Dense Policy's exact rules: the expansion equation, the level count, A^0 = 0, and proprio masking."""

import math

import pytest
import torch

from densepolicy import PolicyConfig
from densepolicy.heads import build_head
from densepolicy.heads.dense import expand

from conftest import fitted_policy, tiny_batch, tiny_config


def seq(*values):
    return torch.tensor(values, dtype=torch.float32)[None, :, None]  # (B=1, L, d=1)


@pytest.mark.parametrize(
    "keyframes, expected",
    [
        ((5.0,), (5.0, 5.0)),
        ((0.0, 4.0), (0.0, 2.0, 4.0, 4.0)),
        ((0.0, 4.0, 8.0, 2.0), (0.0, 2.0, 4.0, 6.0, 8.0, 5.0, 2.0, 2.0)),
    ],
)
def test_paper_expansion_keeps_keyframes_averages_neighbours_and_copies_the_last(keyframes, expected):
    assert torch.equal(expand(seq(*keyframes), "paper"), seq(*expected))


@pytest.mark.parametrize(
    "keyframes, expected",
    [
        ((5.0,), (5.0, 5.0)),
        ((0.0, 4.0), (0.0, 1.0, 3.0, 4.0)),
        ((0.0, 4.0, 8.0, 2.0), (0.0, 1.0, 3.0, 5.0, 7.0, 6.5, 3.5, 2.0)),
    ],
)
def test_linear_expansion_is_the_authors_align_corners_false_upsampling(keyframes, expected):
    assert torch.allclose(expand(seq(*keyframes), "linear"), seq(*expected))


def test_expansion_acts_on_every_feature_and_batch_element_independently():
    x = torch.randn(3, 4, 5)
    up = expand(x, "paper")
    assert up.shape == (3, 8, 5)
    assert torch.equal(up[:, ::2], x)
    assert torch.allclose(up[:, 1:-1:2], (x[:, :-1] + x[:, 1:]) / 2)
    assert torch.equal(up[:, -1], x[:, -1])


@pytest.mark.parametrize("horizon", [2, 4, 16, 20, 64])
@pytest.mark.parametrize("conditioning", ["concat", "cross"])
def test_encoder_runs_ceil_log2_T_times(horizon, conditioning):
    config = tiny_config(horizon=horizon, n_action_steps=1, head={"conditioning": conditioning})
    batch = tiny_batch(config, batch_size=2)
    policy = fitted_policy(config, batch).eval()
    lengths = []
    policy.head.encoder.register_forward_hook(lambda module, args, out: lengths.append(args[0].shape[1]))
    out = policy.predict_action(batch["obs"])
    assert len(lengths) == math.ceil(math.log2(horizon))
    assert lengths == [2 ** (i + 1) for i in range(len(lengths))]  # 1 -> 2 -> 4 -> ... doubling
    assert out["action_pred"].shape == (2, horizon, config.action_dim)


def test_generation_starts_from_a_zero_token():
    config = tiny_config(horizon=4, n_action_steps=1)
    policy = fitted_policy(config, tiny_batch(config)).eval()
    first_inputs = []
    policy.head.encoder.register_forward_hook(
        lambda module, args, out: first_inputs.append(args[0]) if not first_inputs else None
    )
    policy.predict_action(tiny_batch(config)["obs"])
    assert torch.equal(first_inputs[0], torch.zeros_like(first_inputs[0]))


def test_horizon_one_is_rejected_because_no_level_would_run():
    with pytest.raises(ValueError, match=r"^horizon: Dense Policy needs T >= 2"):
        tiny_config(horizon=1, n_obs_steps=1, n_action_steps=1)


@pytest.mark.parametrize("horizon", [4, 16, 20])
def test_output_shapes(horizon):
    config = tiny_config(horizon=horizon, n_obs_steps=2, n_action_steps=3)
    batch = tiny_batch(config, batch_size=5)
    policy = fitted_policy(config, batch).eval()
    out = policy.predict_action(batch["obs"])
    assert out["action_pred"].shape == (5, horizon, 3)
    assert out["action"].shape == (5, 3, 3)
    assert torch.equal(out["action"], out["action_pred"][:, 1:4])  # starts at To - 1 = the current step


def test_proprio_is_masked_in_training_only():
    config = tiny_config()
    assert config.proprio_mask_prob == 0.3
    batch = tiny_batch(config, batch_size=64)
    policy = fitted_policy(config, batch)
    proprio = policy.encoder.proprio
    seen = []
    proprio.net.register_forward_hook(lambda module, args, out: seen.append(args[0]))
    agent_pos = torch.ones(512, 2, 2)
    proprio.train()
    proprio(agent_pos)
    zeroed = (seen[-1] == 0).float().mean().item()
    assert 0.25 < zeroed < 0.35
    policy.eval()
    first = policy.predict_action(batch["obs"])["action_pred"]
    second = policy.predict_action(batch["obs"])["action_pred"]
    assert torch.equal(first, second)
    proprio(agent_pos)
    assert torch.equal(seen[-1], agent_pos)


def test_baselines_do_not_mask_proprio_by_default():
    assert PolicyConfig(method="diffusion").proprio_mask_prob == 0.0
    assert PolicyConfig(method="act").proprio_mask_prob == 0.0
    assert PolicyConfig(method="next_chunk").proprio_mask_prob == 0.3


def test_defaults_are_the_papers_dense_head():
    head = PolicyConfig().head
    assert (head.n_layers, head.n_heads, head.ffn_dim, head.dropout) == (4, 8, 2048, 0.1)
    assert (head.expansion, head.conditioning, PolicyConfig().d_model) == ("paper", "concat", 512)


def test_concat_and_cross_conditioning_both_depend_on_the_observation():
    for conditioning in ("concat", "cross"):
        config = tiny_config(head={"conditioning": conditioning})
        batch = tiny_batch(config)
        policy = fitted_policy(config, batch).eval()
        other = {**batch["obs"], "state": batch["obs"]["state"] + 1}
        a = policy.predict_action(batch["obs"])["action_pred"]
        b = policy.predict_action(other)["action_pred"]
        assert not torch.allclose(a, b)


def test_concat_conditioning_keeps_the_outputs_at_the_action_positions():
    # The encoder runs over [L action tokens; condition] and keeps the first L outputs. With every
    # attention output zeroed, a position's output depends on its own input alone: the kept outputs
    # must then follow the action tokens and ignore the condition.
    config = tiny_config(head={"conditioning": "concat"})
    encoder = build_head(config).eval().encoder
    for block in encoder.layers.blocks:
        torch.nn.init.zeros_(block.attn.out.weight)
        torch.nn.init.zeros_(block.attn.out.bias)
    actions, cond = torch.randn(2, 4, config.d_model), torch.randn(2, config.n_cond_tokens, config.d_model)
    kept = encoder(actions, cond)
    assert kept.shape == actions.shape
    assert torch.equal(kept, encoder(actions, torch.randn_like(cond)))
    assert not torch.allclose(kept, encoder(torch.randn_like(actions), cond))
