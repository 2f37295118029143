"""The diffusion head's scheduler as DP3 runs it (docs/dp3-comparison.md): DDIM at 90, 80, ..., 0 over 100
training steps, the predicted sample clipped to the normalized range, and the loss's target per prediction type."""

import pytest
import torch
from torch import nn

from densepolicy.config import PolicyConfig
from densepolicy.heads import build_head
from densepolicy.heads.diffusion import Conv1d

from conftest import fitted_policy, tiny_batch, tiny_config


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


@pytest.mark.parametrize(("kernel", "stride", "padding"), [(5, 1, 2), (3, 2, 1), (1, 1, 0)])
@pytest.mark.parametrize("length", [1, 2, 4, 9])
def test_a_convolution_as_one_gemm_equals_torchs_within_rounding(kernel, stride, padding, length):
    conv = Conv1d(6, 10, kernel, stride, padding)
    x = torch.randn(5, 6, length)
    exact = conv(x)
    conv.as_gemm = True
    fast = conv(x)
    assert fast.shape == exact.shape and torch.allclose(fast, exact, atol=1e-5)
    fast.sum().backward()
    gemm_grad = conv.weight.grad.clone()
    conv.weight.grad, conv.as_gemm = None, False
    conv(x).sum().backward()
    assert torch.allclose(gemm_grad, conv.weight.grad, atol=1e-4)


def test_fast_kernels_turn_every_unet_convolution_into_a_gemm_and_predict_what_exact_ones_do():
    config = tiny_config("diffusion", "pointcloud")
    batch = tiny_batch(config)
    policy = fitted_policy(config, batch)
    convolutions = [m for m in policy.modules() if isinstance(m, nn.Conv1d)]
    assert convolutions and all(isinstance(m, Conv1d) for m in convolutions)

    def predicted(kernels: str) -> torch.Tensor:
        policy.use_kernels(kernels)
        generators = [torch.Generator().manual_seed(i) for i in range(len(batch["action"]))]
        return policy.predict_action(batch["obs"], generators)["action_pred"]

    exact = predicted("exact")
    assert not any(m.as_gemm for m in convolutions)
    fast = predicted("fast")
    assert all(m.as_gemm for m in convolutions)
    assert torch.allclose(fast, exact, atol=1e-4) and torch.equal(predicted("exact"), exact)
    with pytest.raises(ValueError, match=r"^kernels: unknown value 'gemm'; expected one of exact, fast$"):
        policy.use_kernels("gemm")
