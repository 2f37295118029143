"""Expert demos: seeded and reproducible, only successes kept, bounded attempts, DP replay-buffer layout."""

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import torch
import zarr

from densepolicy import Policy
from densepolicy.data import SequenceDataset
from densepolicy.demos import collect, generate
from densepolicy.layout import Layout
from densepolicy.params.settings import load_settings

from conftest import tiny_config

# Small frames and clouds: the byte-identity and layout checks hold at any size, and rendering 128-pixel depth
# frames was most of this file's time.
SETTINGS = dataclasses.replace(
    load_settings(Path(__file__).parents[1] / "params.yaml").demos,
    n_demos=2, max_attempts=4, image_size=16, depth_size=32, n_points=64,
)  # fmt: skip


def digest(episodes) -> str:
    h = hashlib.sha256()
    for episode in episodes:
        for key in sorted(episode):
            h.update(key.encode() + episode[key].tobytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    root = tmp_path_factory.mktemp("demos")
    summary = generate("reach-v3", SETTINGS, Layout(root), progress=False)
    return root, summary


@pytest.mark.slow
def test_same_seed_gives_byte_identical_demos_and_another_seed_does_not():
    one = dataclasses.replace(SETTINGS, n_demos=1, max_attempts=2)
    first, *_ = collect("reach-v3", one, progress=False)
    again, *_ = collect("reach-v3", one, progress=False)
    other, *_ = collect("reach-v3", dataclasses.replace(one, seed=one.seed + 1), progress=False)
    assert digest(first) == digest(again) != digest(other)


def test_store_has_the_replay_buffer_layout_and_records_its_provenance(store):
    root, summary = store
    path = Layout(root).demo_store("reach-v3")
    group = zarr.open_group(path, mode="r")
    ends = group["meta/episode_ends"][:]
    assert len(ends) == 2 and ends[-1] == group["data/action"].shape[0]
    shapes = {key: group[f"data/{key}"].shape[1:] for key in group["data"].array_keys()}
    assert shapes == {
        "action": (4,),
        "state": (39,),
        "agent_pos": (4,),
        "point_cloud": (SETTINGS.n_points, 3),
        "image": (SETTINGS.image_size, SETTINGS.image_size, 3),
    }
    assert (
        group.attrs["task"] == "reach-v3" and group.attrs["camera"] == "corner2" and "mujoco" in group.attrs["versions"]
    )
    assert group.attrs["crop_box"] == [list(corner) for corner in SETTINGS.crop_box]
    assert [p.name for p in path.parent.iterdir()] == ["reach-v3.zarr"]  # the temporary store was renamed away
    assert json.loads(Layout(root).demo_summary("reach-v3").read_text()) == summary
    assert summary["n_demos"] == 2 and summary["attempts"] >= 2 and summary["mean_length"] == ends[-1] / 2


def test_kept_episodes_end_with_the_expert_reaching_the_goal(store):
    root, _ = store
    group = zarr.open_group(Layout(root).demo_store("reach-v3"), mode="r")
    state = group["data/state"][:]
    for end in group["meta/episode_ends"][:]:
        hand, goal = state[end - 1, :3], state[end - 1, -3:]
        assert np.linalg.norm(hand - goal) < 0.06  # reach succeeds within 5 cm, one step after the last stored one


def test_generation_stops_after_max_attempts():
    with pytest.raises(ValueError, match=r"^demos.max_attempts: the reach-v3 expert succeeded in 0 of 3 episodes"):
        collect("reach-v3", dataclasses.replace(SETTINGS, n_demos=2, max_attempts=3, episode_length=3), progress=False)


@pytest.mark.slow
def test_dp3_style_demos_run_their_full_length_and_begin_as_the_first_success_demos_do():
    first_success = dataclasses.replace(SETTINGS, n_demos=1, max_attempts=2)
    dp3_style = dataclasses.replace(first_success, stop_at_success=False, success_steps=5)
    (short,), kept, _, _ = collect("reach-v3", first_success, progress=False)
    (full,), kept_full, summary, _ = collect("reach-v3", dp3_style, progress=False)
    assert kept == kept_full and summary["replays_succeeding"] == 1
    length = len(short["action"])
    assert len(full["action"]) == SETTINGS.episode_length > length
    for key in short:  # the same start and expert: the frames up to the first success are the same bytes
        np.testing.assert_array_equal(full[key][:length], short[key])


@pytest.mark.slow
def test_a_demo_needs_its_success_steps_and_one_that_stops_at_success_cannot_need_more(tmp_path):
    needs_too_many = dataclasses.replace(SETTINGS, stop_at_success=False, success_steps=10_000, max_attempts=1)
    with pytest.raises(ValueError, match=r"^demos.max_attempts: the reach-v3 expert succeeded in 0 of 1 episodes"):
        collect("reach-v3", needs_too_many, progress=False)
    params = tmp_path / "params.yaml"
    params.write_text((Path(__file__).parents[1] / "params.yaml").read_text().replace(
        "  stop_at_success: true\n  success_steps: 1\n", "  stop_at_success: true\n  success_steps: 5\n", 1
    ))  # fmt: skip
    with pytest.raises(ValueError, match=r"^demos.success_steps: a demo that stops at its first success has one"):
        load_settings(params)


@pytest.mark.slow
@pytest.mark.parametrize(
    "modality, keys", [("pointcloud", ("point_cloud", "agent_pos")), ("image", ("image", "agent_pos"))]
)
def test_a_batch_of_real_demos_trains_a_tiny_policy(store, modality, keys):
    root, _ = store
    config = tiny_config(
        "dense",
        modality,
        action_dim=4,
        proprio_dim=4,
        encoder={"crop_size": SETTINGS.image_size - 8} if modality == "image" else None,
    )
    assert tuple(obs.key for obs in config.obs_spec()) == keys
    dataset = SequenceDataset.for_policy(Layout(root).demo_store("reach-v3"), config)
    torch.manual_seed(0)  # the weights, the batch drawn, the crops and dropout: whichever tests ran before
    policy = Policy(config)
    policy.normalizer.fit(dataset.normalizer_data(policy.normalized_keys))
    batch = next(iter(torch.utils.data.DataLoader(dataset, batch_size=4, shuffle=True)))
    optimizer = torch.optim.AdamW(policy.parameters(), lr=1e-3)

    def evaluation_loss() -> float:  # no dropout, the centre crop: the same number for the same weights
        with torch.no_grad():
            return policy.eval().compute_loss(batch)[0].item()

    before = evaluation_loss()
    for _ in range(40):
        loss, _ = policy.train().compute_loss(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    # The stored windows are learnable: the loss on them falls (measured: to 0.12 of its start with the
    # point cloud, 0.43 with images; between seeds the image case ranged from 0.05 to 0.6).
    assert evaluation_loss() < 0.7 * before
