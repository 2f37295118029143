"""Observation encoders: every modality becomes d_model-wide condition tokens for the action head."""

from __future__ import annotations

import torch
from torch import nn

from ..config import PolicyConfig
from .image import ImageEncoder
from .pointcloud import PointCloudEncoder
from .state import ProprioEncoder, StateEncoder

VISUAL_ENCODERS = {"image": ImageEncoder, "pointcloud": PointCloudEncoder, "state": StateEncoder}


def observation_keys(config: PolicyConfig) -> tuple[str, ...]:
    """The obs dict keys a policy with this config reads."""
    visual = {"image": config.encoder.cameras if config.modality == "image" else (), "pointcloud": ("point_cloud",), "state": ("state",)}
    return (*visual[config.modality], *(("agent_pos",) if config.proprio_dim else ()))


class ObservationEncoder(nn.Module):
    """Normalized obs dict (B, To, ...) -> condition tokens (B, Nc, d_model): visual tokens, then proprio tokens."""

    def __init__(self, config: PolicyConfig):
        super().__init__()
        self.visual = VISUAL_ENCODERS[config.modality](config.encoder, config.d_model)
        self.proprio = (
            ProprioEncoder(config.proprio_dim, config.proprio_hidden, config.d_model, config.proprio_mask_prob)
            if config.proprio_dim
            else None
        )

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        tokens = self.visual(obs)
        if self.proprio is not None:
            tokens = torch.cat([tokens, self.proprio(obs["agent_pos"])], 1)
        return tokens
