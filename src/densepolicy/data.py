"""Windowed training samples from a demo replay buffer (the zarr store written by `densepolicy.demos`).

A sample at t covers steps t .. t+T-1 of one episode: its T actions, and observations for the
first To steps. As in Diffusion Policy's SequenceSampler, windows may start up to To-1 steps before
an episode and end up to Ta-1 steps after it; the missing steps repeat the first or last frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from .config import ObsKey, PolicyConfig
from .encoders import policy_layout
from .fields import fail
from .store import read_arrays


class SequenceDataset(torch.utils.data.Dataset):
    """sample i -> {"obs": {key: (To, ...)}, "action": (T, Da)}; images are uint8 (To, 3, H, W).

    Training takes whole batches, `batch(indices)`: the arrays live on the training device (`to`)
    and a batch of windows is gathered with index arithmetic in one operation per key, no Python
    per sample. A sample is the batch of one.
    """

    def __init__(self, path: str | Path, spec: tuple[ObsKey, ...], horizon: int, n_obs_steps: int, n_action_steps: int):
        path = Path(path)
        self.path, self.spec, self.horizon, self.n_obs_steps = path, tuple(spec), horizon, n_obs_steps
        # Demo stores are tens of MB: hold them in memory (verified against the manifest) rather than
        # decompress per sample.
        arrays = read_arrays(path, ("action", *(obs.key for obs in spec)))
        ends = arrays.pop("episode_ends")
        self.data = {key: torch.from_numpy(values) for key, values in arrays.items()}
        starts = np.concatenate([[0], ends[:-1]])
        pad_before, pad_after = n_obs_steps - 1, n_action_steps - 1
        # The padding stands in for up to To - 1 + Ta - 1 of a window's steps; an episode shorter than the
        # rest holds no window, and training would leave it out without a word.
        shortest = horizon - pad_before - pad_after
        if (ends - starts < shortest).any():
            k = int(np.argmax(ends - starts < shortest))
            fail(
                str(path),
                f"episode {k} has {ends[k] - starts[k]} steps, fewer than the {shortest} of the shortest training "
                f"window (horizon {horizon} - n_obs_steps {n_obs_steps} - n_action_steps {n_action_steps} + 2)",
            )
        self.windows = np.array(
            [
                (t, start, end)
                for start, end in zip(starts, ends)
                for t in range(start - pad_before, end - horizon + pad_after + 1)
            ],
            dtype=np.int64,
        ).reshape(-1, 3)
        self.windows = torch.from_numpy(self.windows)
        self.offsets = torch.arange(horizon)

    def to(self, device: torch.device) -> SequenceDataset:
        """Hold the arrays (tens of MB) and the window table on `device`."""
        self.data = {key: values.to(device) for key, values in self.data.items()}
        self.windows, self.offsets = self.windows.to(device), self.offsets.to(device)
        return self

    @classmethod
    def for_policy(cls, path: str | Path, config: PolicyConfig) -> SequenceDataset:
        """The windows a policy with this config trains on."""
        return cls(path, config.obs_spec(), config.horizon, config.n_obs_steps, config.n_action_steps)

    def __len__(self) -> int:
        return len(self.windows)

    def batch(self, indices: torch.Tensor) -> dict:
        """Windows `indices` (B,) -> {"obs": {key: (B, To, ...)}, "action": (B, T, Da)}, on the data's device.

        Steps before an episode's start or after its end repeat its first or last step."""
        t, start, end = self.windows[indices].unbind(1)
        steps = torch.clamp(t[:, None] + self.offsets, start[:, None], end[:, None] - 1)  # (B, T)
        frames = {obs.key: self.data[obs.key][steps[:, : self.n_obs_steps]] for obs in self.spec}
        return {"obs": policy_layout(self.spec, frames), "action": self.data["action"][steps]}

    def __getitem__(self, i: int) -> dict:
        one = self.batch(torch.tensor([i], device=self.windows.device))
        return {"obs": {key: values[0] for key, values in one["obs"].items()}, "action": one["action"][0]}

    def normalizer_data(self, keys) -> dict[str, torch.Tensor]:
        """Every stored value of each key: `policy.normalizer.fit(dataset.normalizer_data(policy.normalized_keys))`."""
        unknown = [key for key in keys if key not in self.data]
        if unknown:
            raise ValueError(f"{self.path}: '{unknown[0]}' was not loaded; the dataset reads {', '.join(self.data)}")
        return {key: self.data[key] for key in keys}
