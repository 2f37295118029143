"""DP3's point-cloud encoder (Ze et al., 2024): a shared per-point MLP, max-pooled over points."""

import torch
from torch import nn

from ..config import PointCloudEncoderConfig
from .mlp import mlp


class PointCloudEncoder(nn.Module):
    """point_cloud (B, To, N, >=3) -> one token per step (B, To, d_model); only xyz is used."""

    def __init__(self, cfg: PointCloudEncoderConfig, d_model: int | None):
        super().__init__()
        self.points = mlp((3, *cfg.point_dims), layer_norm=True)
        self.pool_proj = nn.Sequential(nn.Linear(cfg.point_dims[-1], cfg.out_dim), nn.LayerNorm(cfg.out_dim))
        self.to_token = nn.Linear(cfg.out_dim, d_model) if d_model else nn.Identity()
        self.out_features = d_model or cfg.out_dim

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        features = self.points(obs["point_cloud"][..., :3]).max(dim=-2).values
        return self.to_token(self.pool_proj(features))
