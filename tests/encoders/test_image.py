"""The 2-D observation path: stored frames to channels-first tensors, one token per camera and step, the crop."""

from collections import deque

import numpy as np
import pytest
import torch
from torch import nn

from densepolicy import Policy
from densepolicy.config import ImageEncoderConfig
from densepolicy.encoders.image import ImageEncoder
from densepolicy.evaluate import policy_input

from conftest import IMAGE_SIZE, tiny_config


def test_policy_input_is_the_last_to_frames_oldest_first_and_channels_first():
    config = tiny_config(modality="image", n_obs_steps=2)
    policy = Policy(config)
    rng = np.random.default_rng(0)
    steps = [
        {
            "image": rng.integers(0, 256, (IMAGE_SIZE, IMAGE_SIZE, 3), dtype=np.uint8),
            "agent_pos": rng.standard_normal(config.proprio_dim).astype(np.float32),
        }
        for _ in range(3)
    ]
    history = deque(steps, maxlen=2)  # the oldest of the three has left the history
    obs = policy_input([history], policy)
    assert obs["image"].shape == (1, 2, 3, IMAGE_SIZE, IMAGE_SIZE) and obs["image"].dtype == torch.uint8
    assert obs["image"].is_contiguous()
    for t, step in enumerate(steps[1:]):
        for channel in range(3):
            assert np.array_equal(obs["image"][0, t, channel].numpy(), step["image"][..., channel])
        assert np.array_equal(obs["agent_pos"][0, t].numpy(), step["agent_pos"])


class CameraAndStepProbe(nn.Module):
    """A stand-in backbone whose 512-d feature says which camera it is and the image's mean grey level."""

    def __init__(self, camera_index: int):
        super().__init__()
        self.camera_index = camera_index

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        feature = torch.zeros(len(images), 512)
        feature[:, 0] = self.camera_index
        feature[:, 1] = images.mean((1, 2, 3))
        return feature


def test_tokens_are_step_major_with_the_cameras_in_config_order_within_a_step():
    encoder = ImageEncoder(ImageEncoderConfig(cameras=("front", "wrist"), crop_size=8), d_model=None).eval()
    encoder.backbones = nn.ModuleDict({"front": CameraAndStepProbe(0), "wrist": CameraAndStepProbe(1)})
    # Image (camera c, step t) is the constant grey level 10 * (c + 1) + t, in uint8.
    levels = {camera: [10 * (c + 1) + t for t in range(3)] for c, camera in enumerate(("front", "wrist"))}
    obs = {
        camera: torch.tensor(values, dtype=torch.uint8)[None, :, None, None, None].expand(2, 3, 3, 12, 12)
        for camera, values in levels.items()
    }
    tokens = encoder(obs)
    assert tokens.shape == (2, 6, 512)
    order = [(int(token[0]), round(float(token[1]) * 255)) for token in tokens[0]]
    assert order == [(c, 10 * (c + 1) + t) for t in range(3) for c in range(2)]


def test_a_crop_larger_than_the_frames_names_the_key_and_both_sizes():
    encoder = ImageEncoder(ImageEncoderConfig(crop_size=IMAGE_SIZE + 1), d_model=None)
    frames = torch.zeros(1, 2, 3, IMAGE_SIZE, IMAGE_SIZE, dtype=torch.uint8)
    with pytest.raises(ValueError, match=rf"^encoder.crop_size: {IMAGE_SIZE + 1} is larger than the 16x16 images$"):
        encoder({"image": frames})


def test_the_evaluation_crop_is_the_centre_and_a_crop_the_size_of_the_frame_is_the_frame():
    frames = torch.arange(2 * 3 * 10 * 10, dtype=torch.float32).reshape(2, 3, 10, 10) / 600
    centre = ImageEncoder(ImageEncoderConfig(crop_size=6), d_model=None).eval()._crop(frames)
    assert torch.equal(centre, frames[..., 2:8, 2:8])
    whole = ImageEncoder(ImageEncoderConfig(crop_size=10), d_model=None).train()._crop(frames)
    assert torch.equal(whole, frames)
