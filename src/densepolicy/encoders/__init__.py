"""Observation encoders: every modality becomes d_model-wide condition tokens for the action head.

Which class serves which modality is `config.MODALITY_SPECS[modality].module`; which observations it
reads, and in which layout, is its config's `obs_spec()`.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ..config import MODALITY_SPECS, ObsKey, PolicyConfig
from ..schema import resolve
from .state import ProprioEncoder


def policy_layout(spec: tuple[ObsKey, ...], frames: dict) -> dict[str, torch.Tensor]:
    """Observations as environments and demo stores hold them, (..., *per-step shape) arrays or
    tensors, -> the policy's layout: the keys of `spec`, RGB frames moved channels-first. Training
    batches and evaluation histories both pass through here."""
    out = {}
    for obs in spec:
        values = frames[obs.key]
        values = values if isinstance(values, torch.Tensor) else torch.from_numpy(np.ascontiguousarray(values))
        out[obs.key] = values.movedim(-1, -3).contiguous() if obs.kind == "rgb" else values
    return out


def build_visual_encoder(config: PolicyConfig) -> nn.Module:
    return resolve(MODALITY_SPECS[config.modality].module)(config.encoder, config.d_model)


class ObservationEncoder(nn.Module):
    """Normalized obs dict (B, To, ...) -> condition tokens (B, Nc, d_model): visual tokens, then proprio tokens."""

    def __init__(self, config: PolicyConfig):
        super().__init__()
        self.visual = build_visual_encoder(config)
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
