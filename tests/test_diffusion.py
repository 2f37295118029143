"""The diffusion head's scheduler as DP3 runs it (docs/dp3-comparison.md): DDIM at 90, 80, ..., 0 over 100
training steps, the predicted sample clipped to the normalized range, and the loss's target per prediction type."""

import pytest
import torch
from torch import nn

from densepolicy.config import PolicyConfig
from densepolicy.heads import build_head

from conftest import tiny_config


class ConstantUnet(nn.Module):
    """Stands in for the UNet: predicts `value` everywhere and records the steps it was called at."""

    def __init__(self, value: float):
        super().__init__()
        self.value, self.steps = value, []

    def forward(self, x, step, global_cond):
        self.steps.append(int(step[0]))
        return torch.full_like(x, self.value)


def head_of(config: PolicyConfig, unet_value: float):
    head = build_head(config)
    head.unet = ConstantUnet(unet_value)
    return head


def dp3_config(prediction_type="sample") -> PolicyConfig:
    return tiny_config(
        "diffusion", head={"train_steps": 100, "inference_steps": 10, "prediction_type": prediction_type}
    )


def test_ddim_samples_at_dp3s_ten_timesteps():
    head = head_of(dp3_config(), 0.0)
    head.sample(torch.zeros(2, 3, 32))
    assert head.unet.steps == [90, 80, 70, 60, 50, 40, 30, 20, 10, 0]


def test_a_predicted_sample_beyond_the_normalized_range_is_clipped_to_it():
    # clip_sample: DP3 clips the predicted x0 to [-1, 1]; with alpha at step -1 set to one, the last
    # DDIM step returns that x0, so a UNet that predicts 3 everywhere samples 1 everywhere.
    head = head_of(dp3_config(), 3.0)
    assert torch.equal(head.sample(torch.zeros(2, 3, 32)), torch.ones(2, 8, 3))


@pytest.mark.parametrize("prediction_type", ["sample", "epsilon"])
def test_the_loss_target_is_the_clean_action_for_sample_prediction_and_the_noise_for_epsilon(prediction_type):
    head = head_of(dp3_config(prediction_type), 0.0)
    action = torch.randn(4, 8, 3)
    torch.manual_seed(0)
    loss, _ = head.compute_loss(torch.zeros(4, 3, 32), action)
    torch.manual_seed(0)
    noise = torch.randn_like(action)  # the head's first draw
    target = action if prediction_type == "sample" else noise
    assert torch.allclose(loss, target.pow(2).mean())
