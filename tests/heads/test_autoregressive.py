"""Next-token / next-chunk ablation heads: causality, cached decoding, and the number of passes."""

import pytest
import torch

from conftest import fitted_policy, tiny_batch, tiny_config

CASES = [("next_token", {}, 1), ("next_chunk", {"chunk_size": 2}, 2), ("next_chunk", {"chunk_size": 4}, 4)]


def head_and_cond(method, head, horizon=8):
    config = tiny_config(method, head=head, horizon=horizon)
    batch = tiny_batch(config)
    policy = fitted_policy(config, batch).eval()
    return policy.head, policy.encoder(policy._normalize_obs(batch["obs"])), batch["action"]


@pytest.mark.parametrize("method, head, chunk", CASES)
def test_changing_action_j_leaves_training_outputs_up_to_j_unchanged(method, head, chunk):
    model, cond, action = head_and_cond(method, head)
    reference = model(cond, action)
    for j in range(action.shape[1]):
        changed = action.clone()
        changed[:, j] += 10.0
        out = model(cond, changed)
        assert torch.allclose(out[:, : j + 1], reference[:, : j + 1], atol=1e-6), f"output <= {j} saw action {j}"
        first_later_chunk = (j // chunk + 1) * chunk
        if first_later_chunk < action.shape[1]:
            assert not torch.allclose(out[:, first_later_chunk:], reference[:, first_later_chunk:])


@pytest.mark.parametrize("method, head, chunk", CASES)
def test_cached_decoding_equals_recomputing_the_whole_prefix(method, head, chunk):
    model, cond, action = head_and_cond(method, head)
    generated = torch.zeros_like(action)
    for start in range(0, action.shape[1], chunk):
        # Teacher forcing on our own predictions so far: what uncached decoding would compute.
        generated[:, start : start + chunk] = model(cond, generated)[:, start : start + chunk]
    assert torch.allclose(model.sample(cond), generated, atol=1e-5)


@pytest.mark.parametrize("method, head, chunk", CASES)
@pytest.mark.parametrize("horizon", [8, 16])
def test_inference_takes_T_over_k_sequential_passes(method, head, chunk, horizon):
    model, cond, _ = head_and_cond(method, head, horizon)
    passes = []
    model.layers.register_forward_hook(lambda module, args, out: passes.append(args[0].shape[1]))
    model.sample(cond)
    assert len(passes) == horizon // chunk
    assert passes[0] == cond.shape[1] + chunk and set(passes[1:]) <= {chunk}
