"""Windowed dataset: Diffusion Policy's edge padding, channels-first images, normalizer data, errors."""

import numpy as np
import pytest
import torch

from densepolicy import Policy
from densepolicy.config import ObsKey
from densepolicy.data import SequenceDataset
from densepolicy.store import write_store

from conftest import tiny_config

AGENT_POS, IMAGE, STATE = ObsKey("agent_pos", "vector", 4), ObsKey("image", "rgb"), ObsKey("state", "vector", 6)


def episode(first_step: int, length: int) -> dict:
    """Every value of step t encodes t, so windows can be read back exactly."""
    t = np.arange(first_step, first_step + length, dtype=np.float32)
    return {
        "action": np.repeat(t[:, None], 4, 1),
        "agent_pos": np.repeat(t[:, None], 4, 1),
        "state": np.repeat(t[:, None], 6, 1),
        "image": np.broadcast_to(t[:, None, None, None], (length, 8, 6, 3)).astype(np.uint8),
    }


@pytest.fixture
def store(tmp_path):
    return write_store(tmp_path / "tiny.zarr", [episode(0, 6), episode(100, 5)], {"task": "synthetic"})


def test_windows_pad_by_repeating_the_episode_edges(store):
    dataset = SequenceDataset(store, (AGENT_POS, IMAGE), horizon=4, n_obs_steps=2, n_action_steps=2)
    # Per episode: starts -1 .. L - T + 1 (pad_before = To - 1, pad_after = Ta - 1), as in DP's SequenceSampler.
    assert len(dataset) == (6 - 4 + 3) + (5 - 4 + 3)
    first = dataset[0]
    assert first["action"][:, 0].tolist() == [0, 0, 1, 2]
    assert first["obs"]["agent_pos"][:, 0].tolist() == [0, 0]
    last_of_first_episode = dataset[4]
    assert last_of_first_episode["action"][:, 0].tolist() == [3, 4, 5, 5]  # only Ta - 1 steps of padding
    assert last_of_first_episode["obs"]["agent_pos"][:, 0].tolist() == [3, 4]
    second = dataset[5]
    assert second["action"][:, 0].tolist() == [100, 100, 101, 102]  # never crosses into the previous episode


def test_a_batch_is_the_windows_gathered_at_once(store):
    dataset = SequenceDataset(store, (AGENT_POS, IMAGE), horizon=4, n_obs_steps=2, n_action_steps=2)
    indices = torch.tensor([8, 0, 4, 5, 3])
    batch = dataset.batch(indices)
    assert batch["action"].shape == (5, 4, 4) and batch["obs"]["image"].shape == (5, 2, 3, 8, 6)
    actions = np.concatenate([episode(0, 6)["action"], episode(100, 5)["action"]])
    for row, i in enumerate(indices.tolist()):
        t, start, end = dataset.windows[i].tolist()
        steps = np.clip(np.arange(t, t + 4), start, end - 1)  # an independent reference, per window
        assert np.array_equal(batch["action"][row].numpy(), actions[steps])
        assert torch.equal(batch["obs"]["agent_pos"][row], dataset[i]["obs"]["agent_pos"])


def test_images_come_channels_first_as_uint8(store):
    sample = SequenceDataset(store, (IMAGE,), horizon=4, n_obs_steps=2, n_action_steps=2)[1]
    assert sample["obs"]["image"].shape == (2, 3, 8, 6) and sample["obs"]["image"].dtype == torch.uint8
    assert sample["obs"]["image"][:, 0, 0, 0].tolist() == [0, 1]


def test_normalizer_data_is_every_stored_step(store):
    data = SequenceDataset(store, (AGENT_POS,), horizon=4, n_obs_steps=2, n_action_steps=2).normalizer_data(
        ["action", "agent_pos"]
    )
    assert data["action"].shape == (11, 4) and data["action"][:, 0].tolist() == [*range(6), *range(100, 105)]
    with pytest.raises(ValueError, match="'state' was not loaded"):
        SequenceDataset(store, (AGENT_POS,), 4, 2, 2).normalizer_data(["state"])


def test_missing_keys_and_stores_are_named(store, tmp_path):
    with pytest.raises(ValueError, match="no data/point_cloud; the store holds action, agent_pos, image, state"):
        SequenceDataset(store, (ObsKey("point_cloud", "points"),), 4, 2, 2)
    with pytest.raises(ValueError, match="missing.zarr: no demo store"):
        SequenceDataset(tmp_path / "missing.zarr", (STATE,), 4, 2, 2)
    with pytest.raises(ValueError, match="tiny.zarr: episode 0 has 6 steps, fewer than the 14 of the shortest"):
        SequenceDataset(store, (STATE,), 16, 2, 2)


def test_one_batch_goes_through_a_tiny_policy(store):
    config = tiny_config("dense", "state", action_dim=4, proprio_dim=4, horizon=4, n_action_steps=2)
    dataset = SequenceDataset.for_policy(store, config)
    policy = Policy(config)
    policy.normalizer.fit(dataset.normalizer_data(policy.normalized_keys))
    batch = next(iter(torch.utils.data.DataLoader(dataset, batch_size=3)))
    assert batch["obs"]["state"].shape == (3, 2, 6) and batch["action"].shape == (3, 4, 4)
    loss, _ = policy.compute_loss(batch)
    assert torch.isfinite(loss)
