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
from .store import read_arrays


class SequenceDataset(torch.utils.data.Dataset):
    """sample i -> {"obs": {key: (To, ...)}, "action": (T, Da)}; images are uint8 (To, 3, H, W)."""

    def __init__(self, path: str | Path, spec: tuple[ObsKey, ...], horizon: int, n_obs_steps: int, n_action_steps: int):
        path = Path(path)
        self.path, self.spec, self.horizon, self.n_obs_steps = path, tuple(spec), horizon, n_obs_steps
        # Demo stores are tens of MB: hold them in memory (verified against the manifest) rather than
        # decompress per sample.
        self.data = read_arrays(path, ("action", *(obs.key for obs in spec)))
        ends = self.data.pop("episode_ends")
        starts = np.concatenate([[0], ends[:-1]])
        pad_before, pad_after = n_obs_steps - 1, n_action_steps - 1
        self.windows = np.array(
            [
                (t, start, end)
                for start, end in zip(starts, ends)
                for t in range(start - pad_before, end - horizon + pad_after + 1)
            ],
            dtype=np.int64,
        ).reshape(-1, 3)
        if not len(self.windows):
            raise ValueError(f"{path}: no episode is long enough for a window of horizon={horizon}")

    @classmethod
    def for_policy(cls, path: str | Path, config: PolicyConfig) -> SequenceDataset:
        """The windows a policy with this config trains on."""
        return cls(path, config.obs_spec(), config.horizon, config.n_obs_steps, config.n_action_steps)

    def __len__(self) -> int:
        return len(self.windows)

    def __getitem__(self, i: int) -> dict:
        t, start, end = self.windows[i]
        steps = np.clip(np.arange(t, t + self.horizon), start, end - 1)
        obs = policy_layout(self.spec, {obs.key: self.data[obs.key][steps[: self.n_obs_steps]] for obs in self.spec})
        return {"obs": obs, "action": torch.from_numpy(self.data["action"][steps])}

    def normalizer_data(self, keys) -> dict[str, torch.Tensor]:
        """Every stored value of each key: `policy.normalizer.fit(dataset.normalizer_data(policy.normalized_keys))`."""
        unknown = [key for key in keys if key not in self.data]
        if unknown:
            raise ValueError(f"{self.path}: '{unknown[0]}' was not loaded; the dataset reads {', '.join(self.data)}")
        return {key: torch.from_numpy(self.data[key]) for key in keys}
