"""Diffusion Policy / DP3 action head: a 1-D temporal UNet with FiLM conditioning.

The observation tokens are flattened into one global condition vector which, with the diffusion
step embedding, modulates every residual block (scale and bias, FiLM). Training is the DDPM
objective over `train_steps` noise levels; inference runs `inference_steps` DDIM steps. The
schedulers come from diffusers, configured as in DP3 (squared-cosine betas, clipped samples).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from ..config import DiffusionConfig, PolicyConfig


class StepEmbedding(nn.Module):
    """Sinusoidal embedding of the diffusion step, then an MLP (Linear -> Mish -> Linear)."""

    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim
        self.mlp = nn.Sequential(nn.Linear(dim, 4 * dim), nn.Mish(), nn.Linear(4 * dim, dim))

    def forward(self, step: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freqs = torch.exp(-math.log(10000) * torch.arange(half, device=step.device) / (half - 1))
        angles = step.float()[:, None] * freqs[None]
        return self.mlp(torch.cat([angles.sin(), angles.cos()], -1))


class Conv1d(nn.Conv1d):
    """nn.Conv1d, or with `as_gemm` the same convolution as one matrix product: pad, unfold the windows,
    `F.linear` (`train.kernels: fast`). At DP3's horizon 4 the sequences are 1 to 4 steps long, and
    oneDNN convolves them one sample at a time, reading the weights again for each; one GEMM over the
    batch made DP3's training step 4.7x faster at 512-1024-2048 and 2.15x at 64-128-256 with the
    allocator fix (issue 42, one thread of an AMD EPYC). Another summation order: about 1e-6 apart per
    convolution, so the default (`exact`) keeps oneDNN's bits. The parameters are nn.Conv1d's, so a
    checkpoint loads into either form."""

    as_gemm = False

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.as_gemm:
            return super().forward(x)
        (kernel,), (stride,), (padding,) = self.kernel_size, self.stride, self.padding
        windows = F.pad(x, (padding, padding)).unfold(2, kernel, stride)  # (B, C, L', k)
        out = F.linear(windows.transpose(1, 2).flatten(2), self.weight.flatten(1), self.bias)  # (B, L', C_out)
        return out.transpose(1, 2)


def use_gemm_convolutions(module: nn.Module, on: bool) -> None:
    """Every UNet convolution in `module` as one GEMM (`on`) or oneDNN's (`Conv1d`)."""
    for conv in module.modules():
        if isinstance(conv, Conv1d):
            conv.as_gemm = on


def conv_block(c_in: int, c_out: int, kernel: int, groups: int) -> nn.Sequential:
    return nn.Sequential(Conv1d(c_in, c_out, kernel, padding=kernel // 2), nn.GroupNorm(groups, c_out), nn.Mish())


class ResidualBlock(nn.Module):
    """conv -> FiLM(scale, bias from the condition) -> conv, plus a 1x1-projected residual."""

    def __init__(self, c_in, c_out, cond_dim, kernel, groups):
        super().__init__()
        self.conv1, self.conv2 = conv_block(c_in, c_out, kernel, groups), conv_block(c_out, c_out, kernel, groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * c_out))
        self.residual = Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x, cond):
        scale, bias = self.film(cond)[:, :, None].chunk(2, dim=1)
        return self.conv2(scale * self.conv1(x) + bias) + self.residual(x)


class ConditionalUnet1D(nn.Module):
    """Diffusion Policy's UNet over the action sequence (B, Da, T), halving T at each level but the last."""

    def __init__(self, action_dim: int, global_cond_dim: int, cfg: DiffusionConfig):
        super().__init__()
        k, g, dims = cfg.kernel_size, cfg.n_groups, cfg.down_dims
        self.step_embed = StepEmbedding(cfg.step_embed_dim)
        cond_dim = cfg.step_embed_dim + global_cond_dim
        block = lambda c_in, c_out: ResidualBlock(c_in, c_out, cond_dim, k, g)  # noqa: E731
        levels = list(zip((action_dim, *dims[:-1]), dims))
        self.down = nn.ModuleList(
            nn.ModuleList(
                [
                    block(c_in, c_out),
                    block(c_out, c_out),
                    Conv1d(c_out, c_out, 3, 2, 1) if i < len(levels) - 1 else nn.Identity(),
                ]
            )
            for i, (c_in, c_out) in enumerate(levels)
        )
        self.mid = nn.ModuleList([block(dims[-1], dims[-1]), block(dims[-1], dims[-1])])
        # As in Diffusion Policy, the first level's skip connection is never read.
        self.up = nn.ModuleList(
            nn.ModuleList([block(2 * c_out, c_in), block(c_in, c_in), nn.ConvTranspose1d(c_in, c_in, 4, 2, 1)])
            for c_in, c_out in reversed(levels[1:])
        )
        self.final = nn.Sequential(conv_block(dims[0], dims[0], k, g), Conv1d(dims[0], action_dim, 1))

    def forward(self, sample: torch.Tensor, step: torch.Tensor, global_cond: torch.Tensor) -> torch.Tensor:
        """sample (B, T, Da), step (B,), global_cond (B, C) -> (B, T, Da)."""
        cond = torch.cat([self.step_embed(step), global_cond], -1)
        x, skips = sample.transpose(1, 2), []
        for res1, res2, downsample in self.down:
            x = res2(res1(x, cond), cond)
            skips.append(x)
            x = downsample(x)
        for res in self.mid:
            x = res(x, cond)
        for res1, res2, upsample in self.up:
            x = upsample(res2(res1(torch.cat([x, skips.pop()], 1), cond), cond))
        return self.final(x).transpose(1, 2)


class DiffusionHead(nn.Module):
    """cond (B, Nc, d) -> normalized actions (B, T, Da) by `inference_steps` DDIM denoising steps."""

    def __init__(self, config: PolicyConfig):
        super().__init__()
        cfg: DiffusionConfig = config.head
        self.horizon, self.action_dim, self.steps = config.horizon, config.action_dim, cfg.inference_steps
        self.unet = ConditionalUnet1D(config.action_dim, config.n_cond_tokens * config.d_model, cfg)
        from diffusers import (
            DDIMScheduler,
        )  # imported here: diffusers loads torch._dynamo, seconds other heads need not pay

        self.scheduler = DDIMScheduler(
            num_train_timesteps=cfg.train_steps,
            beta_schedule=cfg.beta_schedule,
            clip_sample=True,
            set_alpha_to_one=True,
            steps_offset=0,
            prediction_type=cfg.prediction_type,
        )

    def compute_loss(self, cond, action):
        noise = torch.randn_like(action)
        step = torch.randint(0, self.scheduler.config.num_train_timesteps, (action.shape[0],), device=action.device)
        noisy = self.scheduler.add_noise(action, noise, step)
        target = noise if self.scheduler.config.prediction_type == "epsilon" else action
        loss = F.mse_loss(self.unet(noisy, step, cond.flatten(1)), target)
        return loss, {"mse": loss.detach()}

    def sample(self, cond: torch.Tensor, generators: list[torch.Generator] | None = None) -> torch.Tensor:
        global_cond = cond.flatten(1)
        shape, like = (self.horizon, self.action_dim), {"device": cond.device, "dtype": cond.dtype}
        if generators is None:
            x = torch.randn(cond.shape[0], *shape, **like)
        else:  # row i's noise from its own generator (CPU ones: the same numbers on any device)
            x = torch.stack([torch.randn(shape, generator=generator) for generator in generators]).to(**like)
        self.scheduler.set_timesteps(self.steps, device=cond.device)
        for step in self.scheduler.timesteps:
            model_output = self.unet(x, step.expand(x.shape[0]), global_cond)
            x = self.scheduler.step(model_output, step, x).prev_sample
        return x
