"""ACT's two paths: the CVAE posterior reads proprio tokens and actions only; inference decodes z = 0."""

import pytest
import torch

from densepolicy import Policy

from conftest import fitted_policy, tiny_batch, tiny_config


@pytest.fixture(scope="module")
def act():
    config = tiny_config(method="act", modality="pointcloud", head={"dropout": 0.0})
    policy = fitted_policy(config, tiny_batch(config)).eval()
    cond = policy.encoder(policy._normalize_obs(tiny_batch(config)["obs"]))
    return policy, cond


def posterior(head, cond: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """(mu, logvar) of q(z | proprio, actions), caught where the CVAE encoder hands them on."""
    caught = []
    hook = head.to_latent.register_forward_hook(lambda module, inputs, output: caught.append(output.detach()))
    try:
        torch.manual_seed(0)
        head.compute_loss(cond, action)
    finally:
        hook.remove()
    return caught[0]


def test_the_condition_ends_with_one_proprio_token_per_step_and_the_posterior_reads_only_those(act):
    policy, cond = act
    config = policy.config
    assert config.n_proprio_tokens == config.n_obs_steps == 2 and cond.shape[1] == config.n_cond_tokens
    # The encoder puts the proprio tokens last: they are the proprio MLP's output, step by step.
    obs = policy._normalize_obs(tiny_batch(config)["obs"])
    assert torch.equal(cond[:, -2:], policy.encoder.proprio(obs["agent_pos"]))
    action = torch.randn(len(cond), config.horizon, config.action_dim, generator=torch.Generator().manual_seed(2))
    head = policy.head
    reference = posterior(head, cond, action)
    visual_changed, proprio_changed = cond.clone(), cond.clone()
    visual_changed[:, :-2] += 1.0
    proprio_changed[:, -2:] += 1.0
    assert torch.equal(posterior(head, visual_changed, action), reference)
    assert not torch.allclose(posterior(head, proprio_changed, action), reference)
    assert not torch.allclose(posterior(head, cond, action + 1.0), reference)


def test_inference_decodes_the_prior_mean_whatever_the_random_state(act):
    policy, cond = act
    head = policy.head
    with torch.inference_mode():
        torch.manual_seed(1)
        first = head.sample(cond)
        torch.manual_seed(2)
        second = head.sample(cond)
        at_zero = head._decode(cond, torch.zeros(len(cond), head.latent_dim))
        elsewhere = head._decode(cond, torch.ones(len(cond), head.latent_dim))
    assert torch.equal(first, second) and torch.equal(first, at_zero)
    assert not torch.allclose(first, elsewhere), "the latent must reach the decoder, or z = 0 would test nothing"


def test_a_policy_without_proprio_gives_act_no_proprio_tokens():
    config = tiny_config(method="act", modality="state", proprio_dim=0)
    policy = Policy(config)
    assert config.n_proprio_tokens == 0 and policy.head.n_proprio == 0
    assert policy.head._proprio(torch.zeros(3, config.n_cond_tokens, config.d_model)).shape == (3, 0, config.d_model)
