"""Typed, validated configuration for every policy: one dataclass per head and per encoder.

Every field carries a docstring. `PolicyConfig.from_dict` rebuilds a config from JSON or YAML and
rejects unknown keys and bad values with a one-line `ValueError` that names the field.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass

METHODS = ("dense", "diffusion", "act", "next_token", "next_chunk")
MODALITIES = ("image", "pointcloud", "state")


def _fail(name: str, message: str) -> typing.NoReturn:
    raise ValueError(f"{name}: {message}")


def _one_of(name: str, value, allowed) -> None:
    if value not in allowed:
        _fail(name, f"unknown value {value!r}; expected one of {', '.join(map(str, allowed))}")


def _positive(name: str, value, minimum: int = 1) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        _fail(name, f"expected an integer >= {minimum}, got {value!r}")


def _probability(name: str, value) -> None:
    if not 0.0 <= value < 1.0:
        _fail(name, f"expected a probability in [0, 1), got {value!r}")


# ---------------------------------------------------------------------------------------- heads


@dataclass
class TransformerConfig:
    """Width-independent shape of a transformer stack (the width is `PolicyConfig.d_model`)."""

    n_layers: int = 4
    """Encoder layers. Dense Policy: 4 BERT layers shared by every level."""
    n_heads: int = 8
    """Attention heads; must divide `d_model`."""
    ffn_dim: int = 2048
    """Hidden width of the feed-forward block (BERT: 4 x d_model)."""
    dropout: float = 0.1
    """Dropout on embeddings, attention probabilities and residual branches (training only)."""

    def validate(self, d_model: int, horizon: int) -> None:
        _positive("head.n_layers", self.n_layers)
        _positive("head.n_heads", self.n_heads)
        _positive("head.ffn_dim", self.ffn_dim)
        _probability("head.dropout", self.dropout)
        if d_model % self.n_heads:
            _fail("head.n_heads", f"d_model={d_model} is not divisible by n_heads={self.n_heads}")


@dataclass
class DenseConfig(TransformerConfig):
    """Dense Policy head (paper section 3.3): one shared encoder refines 1 -> 2 -> 4 -> ... tokens."""

    expansion: str = "paper"
    """How A^n is doubled: `paper` (section 3.3's equation: keep keyframes, average neighbours,
    copy the last) or `linear` (the authors' released code: linear upsampling, align_corners=False)."""
    conditioning: str = "concat"
    """`concat`: self-attention over [action tokens; observation tokens] as in the authors' code;
    `cross`: action tokens self-attend, then cross-attend to the observation tokens."""

    def validate(self, d_model: int, horizon: int) -> None:
        super().validate(d_model, horizon)
        _one_of("head.expansion", self.expansion, ("paper", "linear"))
        _one_of("head.conditioning", self.conditioning, ("concat", "cross"))
        if horizon < 2:
            _fail("horizon", f"Dense Policy needs T >= 2 (with T=1 no level runs and the head never sees the observation), got {horizon}")


@dataclass
class NextTokenConfig(TransformerConfig):
    """Causal next-token head (ablation, section 4.3): T sequential passes with a key/value cache."""

    @property
    def chunk_size(self) -> int:
        return 1


@dataclass
class NextChunkConfig(TransformerConfig):
    """Causal next-chunk head (ablation, section 4.3): T / chunk_size sequential passes."""

    chunk_size: int = 2
    """Actions predicted per pass (the paper's ablation uses 2); must divide the horizon."""

    def validate(self, d_model: int, horizon: int) -> None:
        super().validate(d_model, horizon)
        _positive("head.chunk_size", self.chunk_size)
        if horizon % self.chunk_size:
            _fail("head.chunk_size", f"chunk_size={self.chunk_size} does not divide horizon={horizon}")


@dataclass
class DiffusionConfig:
    """Diffusion Policy / DP3 head: 1-D conditional UNet with FiLM, DDPM training, DDIM sampling."""

    down_dims: tuple[int, ...] = (256, 512)
    """UNet channel widths per level. (256, 512) is the paper's 19.58M profiling head; DP3 uses (512, 1024, 2048)."""
    kernel_size: int = 5
    """Temporal convolution kernel."""
    n_groups: int = 8
    """GroupNorm groups in every convolution block."""
    step_embed_dim: int = 256
    """Width of the sinusoidal diffusion-step embedding (DP: 256, DP3: 128)."""
    train_steps: int = 100
    """DDPM noise levels used in training."""
    inference_steps: int = 10
    """DDIM steps at inference (DP3: 10)."""
    prediction_type: str = "epsilon"
    """What the UNet predicts: `epsilon` (Diffusion Policy) or `sample` (DP3)."""
    beta_schedule: str = "squaredcos_cap_v2"
    """Noise schedule name understood by diffusers."""

    def validate(self, d_model: int, horizon: int) -> None:
        if not self.down_dims:
            _fail("head.down_dims", "expected at least one level")
        for width in self.down_dims:
            _positive("head.down_dims", width)
            if width % self.n_groups:
                _fail("head.down_dims", f"width {width} is not divisible by n_groups={self.n_groups}")
        _positive("head.train_steps", self.train_steps)
        _positive("head.inference_steps", self.inference_steps)
        if self.inference_steps > self.train_steps:
            _fail("head.inference_steps", f"{self.inference_steps} exceeds train_steps={self.train_steps}")
        _one_of("head.prediction_type", self.prediction_type, ("epsilon", "sample"))
        stride = 2 ** (len(self.down_dims) - 1)
        if horizon % stride:
            _fail("horizon", f"the UNet with {len(self.down_dims)} levels needs a horizon divisible by {stride}, got {horizon}")


@dataclass
class ACTConfig:
    """ACT head: CVAE encoder, transformer encoder over observation tokens, query decoder."""

    n_encoder_layers: int = 4
    """Transformer encoder layers over [latent; proprio; observation] tokens."""
    n_decoder_layers: int = 1
    """Decoder layers. The original declares 7 but, through a known bug, only uses the first."""
    n_vae_layers: int = 4
    """Layers of the CVAE encoder over [CLS; proprio; actions] (training only)."""
    n_heads: int = 8
    """Attention heads; must divide `d_model`."""
    ffn_dim: int = 3200
    """Feed-forward width (ACT: 3200)."""
    dropout: float = 0.1
    """Dropout inside the transformer layers."""
    latent_dim: int = 32
    """Size of the CVAE latent; zero at inference."""
    kl_weight: float = 10.0
    """Weight of the KL term next to the L1 reconstruction."""

    def validate(self, d_model: int, horizon: int) -> None:
        for name in ("n_encoder_layers", "n_decoder_layers", "n_vae_layers", "n_heads", "ffn_dim", "latent_dim"):
            _positive(f"head.{name}", getattr(self, name))
        _probability("head.dropout", self.dropout)
        if d_model % self.n_heads:
            _fail("head.n_heads", f"d_model={d_model} is not divisible by n_heads={self.n_heads}")
        if self.kl_weight < 0:
            _fail("head.kl_weight", f"expected >= 0, got {self.kl_weight}")


HEAD_CONFIGS: dict[str, type] = {
    "dense": DenseConfig,
    "diffusion": DiffusionConfig,
    "act": ACTConfig,
    "next_token": NextTokenConfig,
    "next_chunk": NextChunkConfig,
}

# --------------------------------------------------------------------------------------- encoders


@dataclass
class ImageEncoderConfig:
    """ResNet18 with GroupNorm, one per camera, trained from scratch (2D Dense Policy, Diffusion Policy)."""

    cameras: tuple[str, ...] = ("image",)
    """Observation keys, one RGB stream each, shaped (B, To, 3, H, W)."""
    crop_size: int = 76
    """Square crop: random in training, centred in evaluation (Diffusion Policy: 76 of 84)."""
    channels_per_group: int = 16
    """GroupNorm replaces every BatchNorm with channels // channels_per_group groups."""

    def validate(self) -> None:
        if not self.cameras:
            _fail("encoder.cameras", "expected at least one camera key")
        _positive("encoder.crop_size", self.crop_size)
        _positive("encoder.channels_per_group", self.channels_per_group)

    def n_tokens_per_step(self) -> int:
        return len(self.cameras)


@dataclass
class PointCloudEncoderConfig:
    """DP3's point encoder: shared per-point MLP with LayerNorm, max-pool, projection."""

    point_dims: tuple[int, ...] = (64, 128, 256)
    """Per-point MLP widths (3 -> 64 -> 128 -> 256 in DP3)."""
    out_dim: int = 64
    """Width of the pooled feature after Linear + LayerNorm (DP3: 64)."""

    def validate(self) -> None:
        for width in (*self.point_dims, self.out_dim):
            _positive("encoder.point_dims", width)

    def n_tokens_per_step(self) -> int:
        return 1


@dataclass
class StateEncoderConfig:
    """MLP over the low-dimensional simulator state. Not in the paper: a CPU-friendly modality."""

    state_dim: int = 39
    """Size of the state vector (MetaWorld's observation: 39)."""
    hidden: tuple[int, ...] = (256, 256)
    """Hidden widths of the MLP."""

    def validate(self) -> None:
        _positive("encoder.state_dim", self.state_dim)
        for width in self.hidden:
            _positive("encoder.hidden", width)

    def n_tokens_per_step(self) -> int:
        return 1


ENCODER_CONFIGS: dict[str, type] = {
    "image": ImageEncoderConfig,
    "pointcloud": PointCloudEncoderConfig,
    "state": StateEncoderConfig,
}

# Heads whose paper or authors' code masks proprioception in training (the Dense family).
_MASKED_PROPRIO_METHODS = ("dense", "next_token", "next_chunk")


@dataclass
class PolicyConfig:
    """A policy = normalizer + observation encoder + action head. Shapes: obs (B, To, ...) -> action (B, Ta, Da)."""

    method: str = "dense"
    """Action head: one of dense, diffusion, act, next_token, next_chunk."""
    modality: str = "pointcloud"
    """Observation encoder: image (ResNet18-GN), pointcloud (DP3), or state (MLP, beyond the paper)."""
    action_dim: int = 4
    """Da: size of one action (MetaWorld: 4)."""
    proprio_dim: int = 4
    """Size of `agent_pos` (MetaWorld: hand xyz + gripper = 4); 0 disables the proprio token."""
    horizon: int = 16
    """T (the paper's Tp): actions predicted per inference, starting To - 1 steps in the past."""
    n_obs_steps: int = 2
    """To: observation steps the policy sees (the latest To)."""
    n_action_steps: int = 8
    """Ta: actions executed per inference, starting at the current step."""
    d_model: int = 512
    """Width of every observation token and of the transformer heads."""
    proprio_hidden: tuple[int, ...] = (64, 64)
    """Hidden widths of the proprio MLP before the d_model projection; () is the authors' single Linear."""
    proprio_mask_prob: float | None = None
    """Training-only probability of zeroing each proprio element. None: 0.3 for the Dense family
    (paper section 3.2), 0 for diffusion and act."""
    head: typing.Any = None
    """The method's config (DenseConfig, DiffusionConfig, ...); None: its defaults."""
    encoder: typing.Any = None
    """The modality's config (ImageEncoderConfig, ...); None: its defaults."""

    def __post_init__(self) -> None:
        _one_of("method", self.method, METHODS)
        _one_of("modality", self.modality, MODALITIES)
        self.head = _coerce(HEAD_CONFIGS[self.method], self.head, "head")
        self.encoder = _coerce(ENCODER_CONFIGS[self.modality], self.encoder, "encoder")
        if self.proprio_mask_prob is None:
            self.proprio_mask_prob = 0.3 if self.method in _MASKED_PROPRIO_METHODS else 0.0
        self.validate()

    def validate(self) -> None:
        _positive("action_dim", self.action_dim)
        _positive("proprio_dim", self.proprio_dim, minimum=0)
        _positive("horizon", self.horizon)
        _positive("n_obs_steps", self.n_obs_steps)
        _positive("n_action_steps", self.n_action_steps)
        _positive("d_model", self.d_model)
        _probability("proprio_mask_prob", self.proprio_mask_prob)
        executable = self.horizon - self.n_obs_steps + 1
        if self.n_action_steps > executable:
            _fail("n_action_steps", f"{self.n_action_steps} exceeds horizon - n_obs_steps + 1 = {executable}")
        self.head.validate(self.d_model, self.horizon)
        self.encoder.validate()

    @property
    def n_visual_tokens(self) -> int:
        return self.n_obs_steps * self.encoder.n_tokens_per_step()

    @property
    def n_proprio_tokens(self) -> int:
        return self.n_obs_steps if self.proprio_dim else 0

    @property
    def n_cond_tokens(self) -> int:
        """Observation tokens every head conditions on: visual tokens, then proprio tokens."""
        return self.n_visual_tokens + self.n_proprio_tokens

    @property
    def n_levels(self) -> int:
        """Dense levels n = ceil(log2 T): sequential encoder passes of the Dense head."""
        return math.ceil(math.log2(self.horizon))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "PolicyConfig":
        return _coerce(cls, data, "")


def _coerce(cls: type, data, name: str):
    """Build dataclass `cls` from a mapping, rejecting unknown keys; pass instances through."""
    if data is None:
        return cls()
    if isinstance(data, cls):
        return data
    if not isinstance(data, dict):
        _fail(name or "config", f"expected a mapping for {cls.__name__}, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        _fail(f"{name}.{unknown[0]}" if name else unknown[0], f"unknown key; expected one of {', '.join(fields)}")
    hints = typing.get_type_hints(cls)
    values = {key: _tuples(hints[key], value) for key, value in data.items()}
    return cls(**values)


def _tuples(hint, value):
    """JSON and YAML give lists where a field is a tuple; convert them back."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        origin = next((typing.get_origin(arg) for arg in typing.get_args(hint) if typing.get_origin(arg)), None)
    return tuple(value) if origin is tuple and isinstance(value, list) else value


__all__ = [
    "METHODS",
    "MODALITIES",
    "PolicyConfig",
    "DenseConfig",
    "DiffusionConfig",
    "ACTConfig",
    "NextTokenConfig",
    "NextChunkConfig",
    "ImageEncoderConfig",
    "PointCloudEncoderConfig",
    "StateEncoderConfig",
]
