"""The condition forms: per-step tokens, and the authors' simulation setting, one token flattened over To."""

import pytest
import torch

from densepolicy import Policy, PolicyConfig
from densepolicy.cost.latency import count_evaluations

from conftest import tiny_batch


def paper_3d_dense(**overrides) -> PolicyConfig:
    """3D Dense as the authors ran it in simulation: DP3's encoder (64-128-256 -> 64) and state MLP
    (64, 64), To 2, T 4, one flattened 2 x 128 = 256-d token, BERT 256/8/1024/4."""
    fields = dict(
        method="dense", modality="pointcloud", action_dim=4, proprio_dim=4, horizon=4, n_obs_steps=2,
        n_action_steps=3, d_model=256, proprio_hidden=(64, 64), condition="flattened",
        head={"n_layers": 4, "n_heads": 8, "ffn_dim": 1024, "dropout": 0.1},
        encoder={"point_dims": (64, 128, 256), "out_dim": 64},
    )  # fmt: skip
    return PolicyConfig(**(fields | overrides))


def test_the_authors_condition_is_one_token_of_to_times_128_and_dense_runs_two_levels():
    config = paper_3d_dense()
    assert config.n_cond_tokens == 1 and config.n_levels == 2
    policy = Policy(config)
    assert isinstance(policy.encoder.project, torch.nn.Identity), "2 x (64 + 64) = 256 = d_model: no projection"
    assert policy.encoder.visual.out_features == 64 and policy.encoder.proprio.out_features == 64
    batch = tiny_batch(config, batch_size=8)
    data = {"action": batch["action"], **{k: v for k, v in batch["obs"].items() if k in policy.normalized_keys}}
    policy.normalizer.fit(data)
    cond = policy.encoder(policy._normalize_obs(batch["obs"]))
    assert cond.shape == (8, 1, 256)
    with torch.inference_mode():
        passes, _ = count_evaluations(policy.head.eval(), "dense", cond[:1])
    assert passes == 2  # T = 4: 1 -> 2 -> 4
    # A few training steps on the batch: the loss falls.
    policy.train()
    optimizer = torch.optim.AdamW(policy.parameters(), lr=1e-3)
    losses = []
    for _ in range(30):
        loss, _ = policy.compute_loss(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < 0.75 * losses[0]


def test_the_flattened_condition_is_the_per_step_features_side_by_side():
    config = paper_3d_dense(d_model=64, head={"n_layers": 1, "n_heads": 4, "ffn_dim": 32, "dropout": 0.0})
    policy = Policy(config).eval()
    batch = tiny_batch(config, batch_size=3)
    obs = {k: v.float() for k, v in batch["obs"].items()}
    encoder = policy.encoder
    assert isinstance(encoder.project, torch.nn.Linear) and encoder.project.in_features == 256
    visual, proprio = encoder.visual(obs), encoder.proprio(obs["agent_pos"])  # (3, 2, 64) each
    expected = encoder.project(torch.cat([visual, proprio], -1).flatten(1))[:, None]
    assert torch.equal(encoder(obs), expected)


def test_act_needs_per_step_tokens():
    with pytest.raises(
        ValueError, match=r"^condition: ACT reads its proprio tokens apart from the visual ones; use per_step$"
    ):
        PolicyConfig(method="act", modality="state", condition="flattened")
