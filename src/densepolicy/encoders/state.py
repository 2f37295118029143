"""Low-dimensional encoders: the simulator state (a modality beyond the paper) and proprioception."""

import torch
from torch import nn

from ..config import StateEncoderConfig
from .mlp import mlp


class StateEncoder(nn.Module):
    """state (B, To, Ds) -> one token per step (B, To, d_model)."""

    def __init__(self, cfg: StateEncoderConfig, d_model: int):
        super().__init__()
        self.net = nn.Sequential(
            mlp((cfg.state_dim, *cfg.hidden)), nn.Linear(cfg.hidden[-1] if cfg.hidden else cfg.state_dim, d_model)
        )

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.net(obs["state"])


class ProprioEncoder(nn.Module):
    """agent_pos (B, To, Dp) -> one token per step (B, To, d_model).

    In training each input element is zeroed with probability `mask_prob` (paper section 3.2:
    against memorising actions tied to fixed positions). The authors' code also masks at
    inference, which makes deployed actions random; here the mask is off in eval().
    """

    def __init__(self, proprio_dim: int, hidden: tuple[int, ...], d_model: int, mask_prob: float):
        super().__init__()
        self.mask_prob = mask_prob
        self.net = nn.Sequential(mlp((proprio_dim, *hidden)), nn.Linear(hidden[-1] if hidden else proprio_dim, d_model))

    def forward(self, agent_pos: torch.Tensor) -> torch.Tensor:
        if self.training and self.mask_prob > 0:
            agent_pos = agent_pos * (torch.rand_like(agent_pos) >= self.mask_prob)
        return self.net(agent_pos)
