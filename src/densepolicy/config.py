"""Typed, validated configuration for every policy: one dataclass per head and per encoder, and the
registries that give each method and each modality its one home.

Every field carries a type, a range and a docstring. `PolicyConfig.from_dict` rebuilds a config from
JSON or YAML through `fields.build` and rejects unknown keys and bad values with a one-line
`ValueError` that names the field. Nothing here imports torch: settings are checked before any model
exists.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from .fields import at_least, build, check_fields, choices, fail, fraction

# How a policy computes (`train.kernels`, `Policy.use_kernels`): torch's own kernels, or faster ones with other bits.
KERNELS = ("exact", "fast")


# ---------------------------------------------------------------------------------------- heads


@dataclass
class TransformerConfig:
    """Width-independent shape of a transformer stack (the width is `PolicyConfig.d_model`)."""

    n_layers: int = field(default=4, metadata=at_least(1))
    """Encoder layers. Dense Policy: 4 BERT layers shared by every level."""
    n_heads: int = field(default=8, metadata=at_least(1))
    """Attention heads; must divide `d_model`."""
    ffn_dim: int = field(default=2048, metadata=at_least(1))
    """Hidden width of the feed-forward block (BERT: 4 x d_model)."""
    dropout: float = field(default=0.1, metadata=fraction())
    """Dropout on embeddings, attention probabilities and residual branches (training only)."""

    def validate(self, d_model: int, horizon: int) -> None:
        check_fields(self, "head.")
        if d_model % self.n_heads:
            fail("head.n_heads", f"d_model={d_model} is not divisible by n_heads={self.n_heads}")


@dataclass
class DenseConfig(TransformerConfig):
    """Dense Policy head (paper section 3.3): one shared encoder refines 1 -> 2 -> 4 -> ... tokens."""

    expansion: str = field(default="paper", metadata=choices("paper", "linear"))
    """How A^n is doubled: `paper` (section 3.3's equation: keep keyframes, average neighbours,
    copy the last) or `linear` (the authors' released code: linear upsampling, align_corners=False)."""
    conditioning: str = field(default="concat", metadata=choices("concat", "cross"))
    """`concat`: self-attention over [action tokens; observation tokens] as in the authors' code;
    `cross`: action tokens self-attend, then cross-attend to the observation tokens."""

    def validate(self, d_model: int, horizon: int) -> None:
        super().validate(d_model, horizon)
        if horizon < 2:
            fail(
                "horizon",
                "Dense Policy needs T >= 2 (with T=1 no level runs and the head never sees the observation), "
                f"got {horizon}",
            )


@dataclass
class NextTokenConfig(TransformerConfig):
    """Causal next-token head (ablation, section 4.3): T sequential passes with a key/value cache."""

    @property
    def chunk_size(self) -> int:
        return 1


@dataclass
class NextChunkConfig(TransformerConfig):
    """Causal next-chunk head (ablation, section 4.3): T / chunk_size sequential passes."""

    chunk_size: int = field(default=2, metadata=at_least(1))
    """Actions predicted per pass (the paper's ablation uses 2); must divide the horizon."""

    def validate(self, d_model: int, horizon: int) -> None:
        super().validate(d_model, horizon)
        if horizon % self.chunk_size:
            fail("head.chunk_size", f"chunk_size={self.chunk_size} does not divide horizon={horizon}")


@dataclass
class DiffusionConfig:
    """Diffusion Policy / DP3 head: 1-D conditional UNet with FiLM, DDPM training, DDIM sampling."""

    down_dims: tuple[int, ...] = field(default=(256, 512), metadata={"nonempty": True, "min": 1})
    """UNet channel widths per level. (256, 512) is the paper's 19.58M profiling head; DP3 uses (512, 1024, 2048)."""
    kernel_size: int = field(default=5, metadata=at_least(1))
    """Temporal convolution kernel."""
    n_groups: int = field(default=8, metadata=at_least(1))
    """GroupNorm groups in every convolution block."""
    step_embed_dim: int = field(default=256, metadata=at_least(2))
    """Width of the sinusoidal diffusion-step embedding (DP: 256, DP3: 128)."""
    train_steps: int = field(default=100, metadata=at_least(1))
    """DDPM noise levels used in training."""
    inference_steps: int = field(default=10, metadata=at_least(1))
    """DDIM steps at inference (DP3: 10)."""
    prediction_type: str = field(default="epsilon", metadata=choices("epsilon", "sample"))
    """What the UNet predicts: `epsilon` (Diffusion Policy) or `sample` (DP3)."""
    beta_schedule: str = field(
        default="squaredcos_cap_v2", metadata=choices("squaredcos_cap_v2", "linear", "scaled_linear")
    )
    """Noise schedule name understood by diffusers."""

    def validate(self, d_model: int, horizon: int) -> None:
        check_fields(self, "head.")
        for width in self.down_dims:
            if width % self.n_groups:
                fail("head.down_dims", f"width {width} is not divisible by n_groups={self.n_groups}")
        if self.inference_steps > self.train_steps:
            fail("head.inference_steps", f"{self.inference_steps} exceeds train_steps={self.train_steps}")
        stride = 2 ** (len(self.down_dims) - 1)
        if horizon % stride:
            fail(
                "horizon",
                f"the UNet with {len(self.down_dims)} levels needs a horizon divisible by {stride}, got {horizon}",
            )


@dataclass
class ACTConfig:
    """ACT head: CVAE encoder, transformer encoder over observation tokens, query decoder."""

    n_encoder_layers: int = field(default=4, metadata=at_least(1))
    """Transformer encoder layers over [latent; proprio; observation] tokens."""
    n_decoder_layers: int = field(default=1, metadata=at_least(1))
    """Decoder layers. The original declares 7 but, through a known bug, only uses the first."""
    n_vae_layers: int = field(default=4, metadata=at_least(1))
    """Layers of the CVAE encoder over [CLS; proprio; actions] (training only)."""
    n_heads: int = field(default=8, metadata=at_least(1))
    """Attention heads; must divide `d_model`."""
    ffn_dim: int = field(default=3200, metadata=at_least(1))
    """Feed-forward width (ACT: 3200)."""
    dropout: float = field(default=0.1, metadata=fraction())
    """Dropout inside the transformer layers."""
    latent_dim: int = field(default=32, metadata=at_least(1))
    """Size of the CVAE latent; zero at inference."""
    kl_weight: float = field(default=10.0, metadata=at_least(0))
    """Weight of the KL term next to the L1 reconstruction."""

    def validate(self, d_model: int, horizon: int) -> None:
        check_fields(self, "head.")
        if d_model % self.n_heads:
            fail("head.n_heads", f"d_model={d_model} is not divisible by n_heads={self.n_heads}")


# ---------------------------------------------------------------------------------- observations


@dataclass(frozen=True)
class ObsKey:
    """One observation a policy reads, per step, in the policy's layout.

    kind: `rgb` (uint8 frames, stored (H, W, 3), read channels-first (3, H, W), rescaled to [0, 1]
    by the encoder), `points` (N, >= 3) xyz first, or `vector` (D,); `points` and `vector` are
    min-max normalized with statistics fitted on the demos.
    """

    key: str
    kind: str
    size: int | None = None  # vector: D; the other kinds have free sizes

    @property
    def normalized(self) -> bool:
        return self.kind != "rgb"

    @property
    def shape_text(self) -> str:
        return {"rgb": "3, H, W", "points": "N, 3", "vector": str(self.size)}[self.kind]

    def accepts(self, shape: tuple[int, ...]) -> bool:
        """Whether a per-step shape in the policy's layout fits."""
        if self.kind == "rgb":
            return len(shape) == 3 and shape[0] == 3
        if self.kind == "points":
            return len(shape) == 2 and shape[1] >= 3
        return shape == (self.size,)

    def stored_accepts(self, shape: tuple[int, ...]) -> bool:
        """Whether a per-step shape as environments and demo stores hold it (frames channels-last) fits."""
        return self.accepts((shape[-1], *shape[:-1]) if self.kind == "rgb" and shape else shape)


# --------------------------------------------------------------------------------------- encoders


@dataclass
class ImageEncoderConfig:
    """ResNet18 with GroupNorm, one per camera, trained from scratch (2D Dense Policy, Diffusion Policy)."""

    cameras: tuple[str, ...] = field(default=("image",), metadata={"nonempty": True})
    """Observation keys, one RGB stream each, shaped (B, To, 3, H, W)."""
    crop_size: int = field(default=76, metadata=at_least(1))
    """Square crop: random in training, centred in evaluation (Diffusion Policy: 76 of 84)."""
    channels_per_group: int = field(default=16, metadata=at_least(1))
    """GroupNorm replaces every BatchNorm with channels // channels_per_group groups."""

    def validate(self) -> None:
        check_fields(self, "encoder.")

    def obs_spec(self) -> tuple[ObsKey, ...]:
        """One token per camera and step, step-major."""
        return tuple(ObsKey(camera, "rgb") for camera in self.cameras)


@dataclass
class PointCloudEncoderConfig:
    """DP3's point encoder: shared per-point MLP with LayerNorm, max-pool, projection."""

    point_dims: tuple[int, ...] = field(default=(64, 128, 256), metadata={"nonempty": True, "min": 1})
    """Per-point MLP widths (3 -> 64 -> 128 -> 256 in DP3)."""
    out_dim: int = field(default=64, metadata=at_least(1))
    """Width of the pooled feature after Linear + LayerNorm (DP3: 64)."""

    def validate(self) -> None:
        check_fields(self, "encoder.")

    def obs_spec(self) -> tuple[ObsKey, ...]:
        return (ObsKey("point_cloud", "points"),)


@dataclass
class StateEncoderConfig:
    """MLP over the low-dimensional simulator state. Not in the paper: a CPU-friendly modality."""

    state_dim: int = field(default=39, metadata=at_least(1))
    """Size of the state vector (MetaWorld's observation: 39); set from the demo store by the pipeline."""
    hidden: tuple[int, ...] = field(default=(256, 256), metadata=at_least(1))
    """Hidden widths of the MLP."""

    def validate(self) -> None:
        check_fields(self, "encoder.")

    def obs_spec(self) -> tuple[ObsKey, ...]:
        return (ObsKey("state", "vector", self.state_dim),)


# --------------------------------------------------------------------------------------- registry


@dataclass(frozen=True)
class MethodSpec:
    """Everything the package knows about one action head, in one place."""

    config: type
    """Its config dataclass (the `head:` settings of a variant)."""
    module: str
    """`module:Class` of its nn.Module (`Class(policy_config)`), imported when a policy is built."""
    masks_proprio: bool
    """Whether training masks proprioception (paper section 3.2; the Dense family) by default."""
    sequential_module: str
    """The submodule of the head one call of which is one sequential network evaluation."""
    passes: Callable[[PolicyConfig], int]
    """Figure 2b's sequential network evaluations per inference, by formula."""
    tiny: Mapping[str, typing.Any]
    """Head settings small enough for tests and smoke runs (with d_model 16 or 32)."""


@dataclass(frozen=True)
class ModalitySpec:
    """Everything the package knows about one observation modality, in one place."""

    config: type
    """Its config dataclass (the `encoder:` settings of a variant), with `obs_spec()`."""
    module: str
    """`module:Class` of its encoder: `Class(encoder_config, d_model)` -> one d_model token per key and
    step; with d_model None (the flattened condition) its own features, `out_features` wide."""
    sized_from_store: Mapping[str, str]
    """Encoder fields the pipeline sets from the demo store: field -> array whose last dimension it is."""
    tiny: Mapping[str, typing.Any]
    """Encoder settings small enough for tests and smoke runs."""


_TINY_TRANSFORMER = {"n_layers": 2, "n_heads": 4, "ffn_dim": 64, "dropout": 0.0}

METHOD_SPECS: dict[str, MethodSpec] = {
    # Dense: ceil(log2 T) levels of the shared encoder.
    "dense": MethodSpec(DenseConfig, "densepolicy.heads.dense:DenseHead", True, "encoder",
                        lambda c: math.ceil(math.log2(c.horizon)), _TINY_TRANSFORMER),
    "diffusion": MethodSpec(DiffusionConfig, "densepolicy.heads.diffusion:DiffusionHead", False, "unet",
                            lambda c: c.head.inference_steps, {"down_dims": (32, 64), "step_embed_dim": 32}),
    # ACT decodes all T queries in one pass.
    "act": MethodSpec(ACTConfig, "densepolicy.heads.act:ACTHead", False, "decoder", lambda c: 1,
                      {"n_encoder_layers": 2, "n_vae_layers": 2, "n_heads": 4, "ffn_dim": 64, "dropout": 0.0}),
    "next_token": MethodSpec(NextTokenConfig, "densepolicy.heads.autoregressive:AutoregressiveHead", True, "layers",
                             lambda c: c.horizon, _TINY_TRANSFORMER),
    "next_chunk": MethodSpec(NextChunkConfig, "densepolicy.heads.autoregressive:AutoregressiveHead", True, "layers",
                             lambda c: c.horizon // c.head.chunk_size, _TINY_TRANSFORMER),
}  # fmt: skip

MODALITY_SPECS: dict[str, ModalitySpec] = {
    "image": ModalitySpec(ImageEncoderConfig, "densepolicy.encoders.image:ImageEncoder", {}, {"crop_size": 14}),
    "pointcloud": ModalitySpec(PointCloudEncoderConfig, "densepolicy.encoders.pointcloud:PointCloudEncoder", {},
                               {"point_dims": (16, 32), "out_dim": 16}),
    "state": ModalitySpec(StateEncoderConfig, "densepolicy.encoders.state:StateEncoder", {"state_dim": "state"},
                          {"state_dim": 6, "hidden": (32,)}),
}  # fmt: skip

# The registered names at import; the checks below read the registries themselves, so an entry added
# later (a plug-in, a test's toy head) is accepted too.
METHODS = tuple(METHOD_SPECS)
MODALITIES = tuple(MODALITY_SPECS)


@dataclass
class PolicyConfig:
    """A policy = normalizer + observation encoder + action head. Shapes: obs (B, To, ...) -> action (B, Ta, Da)."""

    method: str = field(default="dense", metadata=choices(METHOD_SPECS))
    """Action head: one of `METHOD_SPECS` (dense, diffusion, act, next_token, next_chunk)."""
    modality: str = field(default="pointcloud", metadata=choices(MODALITY_SPECS))
    """Observation encoder: image (ResNet18-GN), pointcloud (DP3), or state (MLP, beyond the paper)."""
    action_dim: int = field(default=4, metadata=at_least(1))
    """Da: size of one action (MetaWorld: 4)."""
    proprio_dim: int = field(default=4, metadata=at_least(0))
    """Size of `agent_pos` (MetaWorld: hand xyz + gripper = 4); 0 disables the proprio token."""
    horizon: int = field(default=16, metadata=at_least(1))
    """T (the paper's Tp): actions predicted per inference, starting To - 1 steps in the past."""
    n_obs_steps: int = field(default=2, metadata=at_least(1))
    """To: observation steps the policy sees (the latest To)."""
    n_action_steps: int = field(default=8, metadata=at_least(1))
    """Ta: actions executed per inference, starting at the current step."""
    d_model: int = field(default=512, metadata=at_least(1))
    """Width of every observation token and of the transformer heads."""
    proprio_hidden: tuple[int, ...] = field(default=(64, 64), metadata=at_least(1))
    """Hidden widths of the proprio MLP before the d_model projection; () is the authors' single Linear."""
    condition: str = field(default="per_step", metadata=choices("per_step", "flattened"))
    """How the observation conditions the head. `per_step`: one d_model token per step and key (visual
    tokens, then proprio tokens). `flattened`: the authors' simulation setting (their GitHub issues #1,
    #2), DP3's per-step feature (the encoder's own output, e.g. 64-d points + 64-d proprio MLP) concatenated
    and flattened over To into one token, (B, 1, To x 128); projected to d_model only if the widths differ."""
    proprio_mask_prob: float | None = field(default=None, metadata=fraction())
    """Training-only probability of zeroing each proprio element. None: 0.3 for the methods that mask
    proprioception (`MethodSpec.masks_proprio`, paper section 3.2), 0 for the others."""
    head: typing.Any = None
    """The method's config (DenseConfig, DiffusionConfig, ...); None: its defaults."""
    encoder: typing.Any = None
    """The modality's config (ImageEncoderConfig, ...); None: its defaults."""

    def __post_init__(self) -> None:
        check_fields(self)
        self.head = build(METHOD_SPECS[self.method].config, self.head, "head")
        self.encoder = build(MODALITY_SPECS[self.modality].config, self.encoder, "encoder")
        if self.proprio_mask_prob is None:
            self.proprio_mask_prob = 0.3 if METHOD_SPECS[self.method].masks_proprio else 0.0
        self.validate()

    def validate(self) -> None:
        if self.condition == "flattened" and self.method == "act":
            fail("condition", "ACT reads its proprio tokens apart from the visual ones; use per_step")
        executable = self.horizon - self.n_obs_steps + 1
        if self.n_action_steps > executable:
            fail("n_action_steps", f"{self.n_action_steps} exceeds horizon - n_obs_steps + 1 = {executable}")
        self.head.validate(self.d_model, self.horizon)
        self.encoder.validate()

    @property
    def spec(self) -> MethodSpec:
        return METHOD_SPECS[self.method]

    def obs_spec(self) -> tuple[ObsKey, ...]:
        """What the policy reads: the modality's keys, then `agent_pos` when there is proprioception."""
        proprio = (ObsKey("agent_pos", "vector", self.proprio_dim),) if self.proprio_dim else ()
        return (*self.encoder.obs_spec(), *proprio)

    def store_sizes(self) -> dict[str, tuple[int]]:
        """The per-step sizes a demo store gave this config (`Settings.policy_config`): action,
        agent_pos, and the arrays behind the encoder's `sized_from_store` fields."""
        sized = MODALITY_SPECS[self.modality].sized_from_store.items()
        return {"action": (self.action_dim,), "agent_pos": (self.proprio_dim,)} | {
            array: (getattr(self.encoder, key),) for key, array in sized
        }

    @property
    def n_visual_tokens(self) -> int:
        return self.n_obs_steps * len(self.encoder.obs_spec())

    @property
    def n_proprio_tokens(self) -> int:
        return self.n_obs_steps if self.proprio_dim else 0

    @property
    def n_cond_tokens(self) -> int:
        """Observation tokens every head conditions on: visual tokens, then proprio tokens (`per_step`),
        or the one flattened token."""
        return 1 if self.condition == "flattened" else self.n_visual_tokens + self.n_proprio_tokens

    @property
    def n_levels(self) -> int:
        """Dense levels n = ceil(log2 T): sequential encoder passes of the Dense head."""
        return math.ceil(math.log2(self.horizon))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> PolicyConfig:
        return build(cls, data)


__all__ = [
    "METHODS",
    "METHOD_SPECS",
    "MODALITIES",
    "MODALITY_SPECS",
    "ACTConfig",
    "DenseConfig",
    "DiffusionConfig",
    "ImageEncoderConfig",
    "MethodSpec",
    "ModalitySpec",
    "NextChunkConfig",
    "NextTokenConfig",
    "ObsKey",
    "PointCloudEncoderConfig",
    "PolicyConfig",
    "StateEncoderConfig",
]
