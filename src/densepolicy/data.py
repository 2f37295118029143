"""Windowed training samples from a demo replay buffer (the zarr store written by `densepolicy.demos`).

A sample at t covers steps t .. t+T-1 of one episode: its T actions, and observations for the
first To steps. As in Diffusion Policy's SequenceSampler, windows may start up to To-1 steps before
an episode and end up to Ta-1 steps after it; the missing steps repeat the first or last frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import zarr

class SequenceDataset(torch.utils.data.Dataset):
    """sample i -> {"obs": {key: (To, ...)}, "action": (T, Da)}; images are uint8 (To, 3, H, W)."""

    def __init__(self, path: str | Path, obs_keys, horizon: int, n_obs_steps: int, n_action_steps: int):
        path = Path(path)
        if not (path / "meta").is_dir():
            raise ValueError(f"{path}: not a demo store (expected data/ and meta/episode_ends, written by densepolicy.demos)")
        root = zarr.open_group(path, mode="r")
        stored = set(root["data"].array_keys())
        missing = [key for key in ("action", *obs_keys) if key not in stored]
        if missing:
            raise ValueError(f"{path}: no data/{missing[0]}; the store holds {', '.join(sorted(stored))}")
        self.path, self.obs_keys, self.horizon, self.n_obs_steps = path, tuple(obs_keys), horizon, n_obs_steps
        # Demo stores are tens of MB: hold them in memory rather than decompress per sample.
        self.data = {key: root[f"data/{key}"][:] for key in ("action", *self.obs_keys)}
        # Camera frames are stored (N, H, W, 3); the policy takes them channels first.
        self.image_keys = [key for key in self.obs_keys if self.data[key].ndim == 4]
        ends = root["meta/episode_ends"][:]
        starts = np.concatenate([[0], ends[:-1]])
        pad_before, pad_after = n_obs_steps - 1, n_action_steps - 1
        self.windows = np.array([(t, start, end) for start, end in zip(starts, ends)
                                 for t in range(start - pad_before, end - horizon + pad_after + 1)], dtype=np.int64).reshape(-1, 3)
        if not len(self.windows):
            raise ValueError(f"{path}: no episode is long enough for a window of horizon={horizon}")

    def __len__(self) -> int:
        return len(self.windows)

    def __getitem__(self, i: int) -> dict:
        t, start, end = self.windows[i]
        steps = np.clip(np.arange(t, t + self.horizon), start, end - 1)
        obs = {key: torch.from_numpy(self.data[key][steps[: self.n_obs_steps]]) for key in self.obs_keys}
        for key in self.image_keys:
            obs[key] = obs[key].permute(0, 3, 1, 2).contiguous()
        return {"obs": obs, "action": torch.from_numpy(self.data["action"][steps])}

    def normalizer_data(self, keys) -> dict[str, torch.Tensor]:
        """Every stored value of each key, for `policy.normalizer.fit(dataset.normalizer_data(policy.normalized_keys))`."""
        unknown = [key for key in keys if key not in self.data]
        if unknown:
            raise ValueError(f"{self.path}: '{unknown[0]}' was not loaded; the dataset reads {', '.join(self.data)}")
        return {key: torch.from_numpy(self.data[key]) for key in keys}
