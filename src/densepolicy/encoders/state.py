"""Low-dimensional encoders: the simulator state (a modality beyond the paper) and proprioception."""

import torch
from torch import nn

from ..config import StateEncoderConfig
from .mlp import mlp


class StateEncoder(nn.Module):
    """state (B, To, Ds) -> one token per step (B, To, d_model); without d_model its MLP's features."""

    def __init__(self, cfg: StateEncoderConfig, d_model: int | None):
        super().__init__()
        width = cfg.hidden[-1] if cfg.hidden else cfg.state_dim
        self.net = nn.Sequential(
            mlp((cfg.state_dim, *cfg.hidden)), nn.Linear(width, d_model) if d_model else nn.Identity()
        )
        self.out_features = d_model or width

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.net(obs["state"])


class ProprioEncoder(nn.Module):
    """agent_pos (B, To, Dp) -> one token per step (B, To, d_model).

    Without d_model (the flattened condition) it is DP3's state MLP: Linear + ReLU through `hidden`,
    the last layer bare (DP3: Dp -> 64 -> 64); with no hidden layers, the raw agent_pos (Diffusion
    Policy's low-dimensional input). In training each input element is zeroed with probability
    `mask_prob` (paper section 3.2: against memorising actions tied to fixed positions). The
    authors' code also masks at inference, which makes deployed actions random; here the mask is
    off in eval().
    """

    def __init__(self, proprio_dim: int, hidden: tuple[int, ...], d_model: int | None, mask_prob: float):
        super().__init__()
        self.mask_prob = mask_prob
        width = hidden[-1] if hidden else proprio_dim
        if d_model:
            self.net = nn.Sequential(mlp((proprio_dim, *hidden)), nn.Linear(width, d_model))
        else:
            self.net = mlp((proprio_dim, *hidden), last_activation=False)
        self.out_features = d_model or width

    def forward(self, agent_pos: torch.Tensor) -> torch.Tensor:
        if self.training and self.mask_prob > 0:
            agent_pos = agent_pos * (torch.rand_like(agent_pos) >= self.mask_prob)
        return self.net(agent_pos)
