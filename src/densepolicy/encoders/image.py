"""2-D encoder: ResNet18 with GroupNorm in place of BatchNorm, one per camera (Diffusion Policy's setting)."""

import torch
from torch import nn

from ..config import ImageEncoderConfig


def resnet18_groupnorm(channels_per_group: int = 16) -> nn.Module:
    """torchvision's ResNet18, randomly initialised, GroupNorm(C // 16, C) everywhere, 512-d output."""
    import torchvision  # imported here: it pulls in torch._dynamo, seconds that non-image runs need not pay

    net = torchvision.models.resnet18(weights=None, norm_layer=lambda c: nn.GroupNorm(c // channels_per_group, c))
    net.fc = nn.Identity()
    return net


class ImageEncoder(nn.Module):
    """{camera: (B, To, 3, H, W)} -> one token per camera and step (B, To * n_cameras, d_model).

    Images are uint8 in [0, 255] or float in [0, 1]. Training takes a random crop per image,
    evaluation the centre crop, both `crop_size` square.
    """

    def __init__(self, cfg: ImageEncoderConfig, d_model: int | None):
        super().__init__()
        self.cameras, self.crop = cfg.cameras, cfg.crop_size
        self.backbones = nn.ModuleDict({camera: resnet18_groupnorm(cfg.channels_per_group) for camera in cfg.cameras})
        self.to_token = nn.Linear(512, d_model) if d_model else nn.Identity()
        self.out_features = d_model or 512

    def _crop(self, images: torch.Tensor) -> torch.Tensor:
        height, width = images.shape[-2:]
        if height < self.crop or width < self.crop:
            raise ValueError(f"encoder.crop_size: {self.crop} is larger than the {height}x{width} images")
        if not self.training:
            top, left = (height - self.crop) // 2, (width - self.crop) // 2
            return images[..., top : top + self.crop, left : left + self.crop]
        # One random crop per image, gathered for the whole batch at once on the images' device.
        tops = torch.randint(0, height - self.crop + 1, (len(images),), device=images.device)
        lefts = torch.randint(0, width - self.crop + 1, (len(images),), device=images.device)
        span = torch.arange(self.crop, device=images.device)
        rows, cols = (tops[:, None] + span)[:, :, None], (lefts[:, None] + span)[:, None, :]
        index = torch.arange(len(images), device=images.device)[:, None, None]
        # Contiguous, as the per-image slices were: a channels-last stride would pick other conv kernels.
        return images[index, :, rows, cols].permute(0, 3, 1, 2).contiguous()

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        tokens = []
        for camera in self.cameras:
            images = obs[camera]
            if images.dtype == torch.uint8:
                images = images.float() / 255
            batch, steps = images.shape[:2]
            features = self.backbones[camera](self._crop(images.flatten(0, 1)))
            tokens.append(features.unflatten(0, (batch, steps)))
        # (B, To, n_cameras, 512): tokens ordered step-major, cameras within a step
        return self.to_token(torch.stack(tokens, 2).flatten(1, 2))
