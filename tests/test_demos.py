"""Expert demos: seeded and reproducible, only successes kept, bounded attempts, DP replay-buffer layout."""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
import zarr

from densepolicy import Policy
from densepolicy.data import SequenceDataset
from densepolicy.demos import ENV_SETTINGS, collect, generate

from conftest import tiny_config

SETTINGS = {**yaml.safe_load((Path(__file__).parents[1] / "params.yaml").read_text())["demos"], "n_demos": 2, "max_attempts": 4}
ENV = {key: SETTINGS[key] for key in ENV_SETTINGS}


def digest(episodes) -> str:
    h = hashlib.sha256()
    for episode in episodes:
        for key in sorted(episode):
            h.update(key.encode() + episode[key].tobytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    root = tmp_path_factory.mktemp("demos")
    summary = generate("reach-v3", SETTINGS, out_dir=root / "data", results_dir=root / "results", progress=False)
    return root, summary


def test_same_seed_gives_byte_identical_demos_and_another_seed_does_not():
    first, _, _ = collect("reach-v3", 1, 2, progress=False, **ENV)
    again, _, _ = collect("reach-v3", 1, 2, progress=False, **ENV)
    other, _, _ = collect("reach-v3", 1, 2, progress=False, **{**ENV, "seed": ENV["seed"] + 1})
    assert digest(first) == digest(again) != digest(other)


def test_store_has_the_replay_buffer_layout_and_records_its_provenance(store):
    root, summary = store
    path = root / "data" / "reach-v3.zarr"
    group = zarr.open_group(path, mode="r")
    ends = group["meta/episode_ends"][:]
    assert len(ends) == 2 and ends[-1] == group["data/action"].shape[0]
    shapes = {key: group[f"data/{key}"].shape[1:] for key in group["data"].array_keys()}
    assert shapes == {"action": (4,), "state": (39,), "agent_pos": (4,), "point_cloud": (512, 3),
                      "image": (SETTINGS["image_size"], SETTINGS["image_size"], 3)}
    assert group.attrs["task"] == "reach-v3" and group.attrs["camera"] == "corner2" and "mujoco" in group.attrs["versions"]
    assert group.attrs["crop_box"] == SETTINGS["crop_box"]
    assert [p.name for p in path.parent.iterdir()] == ["reach-v3.zarr"]  # the temporary store was renamed away
    assert json.loads((root / "results" / "reach-v3.json").read_text()) == summary
    assert summary["n_demos"] == 2 and summary["attempts"] >= 2 and summary["mean_length"] == ends[-1] / 2


def test_kept_episodes_end_with_the_expert_reaching_the_goal(store):
    root, _ = store
    group = zarr.open_group(root / "data" / "reach-v3.zarr", mode="r")
    state = group["data/state"][:]
    for end in group["meta/episode_ends"][:]:
        hand, goal = state[end - 1, :3], state[end - 1, -3:]
        assert np.linalg.norm(hand - goal) < 0.06  # reach succeeds within 5 cm, one step after the last stored one


def test_generation_stops_after_max_attempts():
    with pytest.raises(ValueError, match=r"^demos.max_attempts: the reach-v3 expert succeeded in 0 of 3 episodes"):
        collect("reach-v3", 2, 3, progress=False, **{**ENV, "episode_length": 3})


@pytest.mark.parametrize("modality, keys", [("pointcloud", ("point_cloud", "agent_pos")), ("image", ("image", "agent_pos"))])
def test_a_batch_of_real_demos_trains_a_tiny_policy(store, modality, keys):
    root, _ = store
    config = tiny_config("dense", modality, action_dim=4, proprio_dim=4, encoder={"crop_size": SETTINGS["image_size"] - 8} if modality == "image" else None)
    dataset = SequenceDataset(root / "data" / "reach-v3.zarr", keys, config.horizon, config.n_obs_steps, config.n_action_steps)
    policy = Policy(config)
    policy.normalizer.fit(dataset.normalizer_data(policy.normalized_keys))
    batch = next(iter(torch.utils.data.DataLoader(dataset, batch_size=4, shuffle=True)))
    loss, _ = policy.compute_loss(batch)
    assert torch.isfinite(loss)
    loss.backward()
