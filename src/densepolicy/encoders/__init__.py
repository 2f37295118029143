"""Observation encoders: every modality becomes d_model-wide condition tokens for the action head.

Which class serves which modality is `config.MODALITY_SPECS[modality].module`; which observations it
reads, and in which layout, is its config's `obs_spec()`.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ..config import MODALITY_SPECS, ObsKey, PolicyConfig
from ..fields import resolve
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


def build_visual_encoder(config: PolicyConfig, d_model: int | None) -> nn.Module:
    return resolve(MODALITY_SPECS[config.modality].module)(config.encoder, d_model)


class ObservationEncoder(nn.Module):
    """Normalized obs dict (B, To, ...) -> condition tokens (B, Nc, d_model).

    per_step: visual tokens (one per key and step, step-major), then proprio tokens.
    flattened: per step, the visual features and the proprio feature concatenated (DP3's 128-d
    feature), all To steps flattened into one token, (B, 1, To x width), projected to d_model only
    where the widths differ (the authors' 3D setting: 2 x (64 + 64) = 256 = d_model, no projection).
    """

    def __init__(self, config: PolicyConfig):
        super().__init__()
        self.flattened, steps = config.condition == "flattened", config.n_obs_steps
        width = None if self.flattened else config.d_model
        self.visual = build_visual_encoder(config, width)
        self.proprio = (
            ProprioEncoder(config.proprio_dim, config.proprio_hidden, width, config.proprio_mask_prob)
            if config.proprio_dim
            else None
        )
        if self.flattened:
            per_step = self.visual.out_features * len(config.encoder.obs_spec())
            per_step += self.proprio.out_features if self.proprio is not None else 0
            self.steps = steps
            self.project = (
                nn.Linear(steps * per_step, config.d_model) if steps * per_step != config.d_model else nn.Identity()
            )

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        tokens = self.visual(obs)
        if not self.flattened:
            if self.proprio is not None:
                tokens = torch.cat([tokens, self.proprio(obs["agent_pos"])], 1)
            return tokens
        per_step = [tokens.unflatten(1, (self.steps, -1)).flatten(2)]
        if self.proprio is not None:
            per_step.append(self.proprio(obs["agent_pos"]))
        return self.project(torch.cat(per_step, -1).flatten(1))[:, None]
