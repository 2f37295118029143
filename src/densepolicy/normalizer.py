"""Min-max normalization to [-1, 1] per feature of the last dimension, stored as module buffers.

The statistics are buffers, so they travel in the policy's state dict and a saved policy
normalizes exactly as it did in training.
"""

from __future__ import annotations

import torch
from torch import nn

# A feature whose range is below this is constant in the data: centre it instead of dividing by ~0.
_MIN_RANGE = 1e-4


class Normalizer(nn.Module):
    """x_n = x * scale + offset, with scale and offset fitted so that [min, max] maps to [-1, 1]."""

    def fit(self, data: dict[str, torch.Tensor]) -> Normalizer:
        """Fit each key on all its values, shaped (..., D); statistics are taken over all but the last axis."""
        for key, values in data.items():
            flat = torch.as_tensor(values, dtype=torch.float32).reshape(-1, values.shape[-1])
            if not len(flat):
                raise ValueError(f"normalizer.fit: '{key}' has no samples")
            low, high = flat.min(0).values, flat.max(0).values
            span = high - low
            constant = span < _MIN_RANGE
            scale = torch.where(constant, torch.ones_like(span), 2.0 / span.clamp_min(_MIN_RANGE))
            offset = torch.where(constant, -(low + high) / 2, -1.0 - low * scale)
            self._set(key, scale, offset)
        return self

    @property
    def keys(self) -> list[str]:
        return sorted(name.removesuffix("_scale") for name, _ in self.named_buffers() if name.endswith("_scale"))

    def normalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        scale, offset = self._get(key)
        return x * scale + offset

    def unnormalize(self, key: str, x: torch.Tensor) -> torch.Tensor:
        scale, offset = self._get(key)
        return (x - offset) / scale

    def _set(self, key: str, scale: torch.Tensor, offset: torch.Tensor) -> None:
        self.register_buffer(f"{key}_scale", scale.float())
        self.register_buffer(f"{key}_offset", offset.float())

    def _get(self, key: str) -> tuple[torch.Tensor, torch.Tensor]:
        scale = getattr(self, f"{key}_scale", None)
        if scale is None:
            raise ValueError(
                f"normalizer: no statistics for '{key}' (fitted: {', '.join(self.keys) or 'none'}); "
                "call policy.normalizer.fit first"
            )
        return scale, getattr(self, f"{key}_offset")

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # The fitted keys are data, not architecture: create their buffers before loading into them.
        for name, value in state_dict.items():
            if name.startswith(prefix) and name.endswith("_scale"):
                key = name[len(prefix) : -len("_scale")]
                self._set(key, torch.empty_like(value), torch.empty_like(state_dict[f"{prefix}{key}_offset"]))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
