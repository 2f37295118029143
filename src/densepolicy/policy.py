"""The one policy interface every method sits behind: normalizer + observation encoder + action head.

    obs    dict of tensors (B, To, ...)      latest To observations, raw units
    action (B, T, Da) in training             the window's T actions, raw units
    predict_action(obs) -> {"action": (B, Ta, Da), "action_pred": (B, T, Da)}

The predicted window starts To - 1 steps in the past (Diffusion Policy's convention), so the
executed actions are action_pred[:, To - 1 : To - 1 + Ta]. A saved policy is one safetensors file
holding the weights, the fitted normalizer and, in its metadata, the config as JSON.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file
from torch import nn

from .atomic import replacing
from .config import KERNELS, PolicyConfig
from .encoders import ObservationEncoder
from .heads import build_head
from .heads.diffusion import use_gemm_convolutions
from .normalizer import Normalizer

# One metadata key: safetensors writes its metadata map in a random order per process, so two keys
# gave two different files for the same policy (seen: 2 md5s in 8 processes); one key gives one.
_METADATA_KEY, _FORMAT = "densepolicy", "densepolicy/2"
# The two-key layout of earlier checkpoints, still read.
_FORMAT_1 = "densepolicy/1"


class Policy(nn.Module):
    def __init__(self, config: PolicyConfig, kernels: str = "exact"):
        super().__init__()
        self.config = config
        self.normalizer = Normalizer()
        self.encoder = ObservationEncoder(config)
        self.head = build_head(config)
        self.use_kernels(kernels)

    def use_kernels(self, kernels: str) -> None:
        """`exact`: torch's own kernels, the bits every committed run was made with; `fast`: the UNet's
        convolutions as GEMMs (heads/diffusion.py `Conv1d`), other bits. Weights and files are the same."""
        if kernels not in KERNELS:
            raise ValueError(f"kernels: unknown value {kernels!r}; expected one of {', '.join(KERNELS)}")
        use_gemm_convolutions(self, kernels == "fast")

    @property
    def obs_keys(self) -> tuple[str, ...]:
        return tuple(obs.key for obs in self.config.obs_spec())

    @property
    def normalized_keys(self) -> tuple[str, ...]:
        """Keys whose min-max statistics must be fitted (images are only rescaled to [0, 1])."""
        return ("action", *(obs.key for obs in self.config.obs_spec() if obs.normalized))

    def compute_loss(self, batch: dict) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """batch = {"obs": {key: (B, To, ...)}, "action": (B, T, Da)} -> (scalar loss, logs)."""
        action = torch.as_tensor(batch["action"], device=self.device)
        cfg = self.config
        if action.ndim != 3 or action.shape[1:] != (cfg.horizon, cfg.action_dim):
            raise ValueError(
                f"batch['action']: expected shape (B, {cfg.horizon}, {cfg.action_dim}), got {tuple(action.shape)}"
            )
        cond = self.encoder(self._normalize_obs(batch["obs"]))
        return self.head.compute_loss(cond, self.normalizer.normalize("action", action.float()))

    @torch.no_grad()
    def predict_action(self, obs: dict, generators: list[torch.Generator] | None = None) -> dict[str, torch.Tensor]:
        """`generators`: one per row, from which a sampling head draws that row's noise (None: torch's own)."""
        cond = self.encoder(self._normalize_obs(obs))
        action_pred = self.normalizer.unnormalize("action", self.head.sample(cond, generators))
        start = self.config.n_obs_steps - 1
        return {"action": action_pred[:, start : start + self.config.n_action_steps], "action_pred": action_pred}

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def _normalize_obs(self, obs: dict) -> dict[str, torch.Tensor]:
        self._check_obs(obs)
        out = {}
        for spec in self.config.obs_spec():
            x = torch.as_tensor(obs[spec.key], device=self.device)
            out[spec.key] = self.normalizer.normalize(spec.key, x.float()) if spec.normalized else x
        return out

    def _check_obs(self, obs: dict) -> None:
        steps, batch = self.config.n_obs_steps, None
        for spec in self.config.obs_spec():
            if spec.key not in obs:
                raise ValueError(
                    f"obs: missing key '{spec.key}'; a {self.config.modality} policy reads {', '.join(self.obs_keys)}"
                )
            shape = tuple(obs[spec.key].shape)
            if len(shape) < 2 or shape[1] != steps or not spec.accepts(shape[2:]):
                raise ValueError(f"obs['{spec.key}']: expected shape (B, {steps}, {spec.shape_text}), got {shape}")
            if batch is not None and shape[0] != batch:
                raise ValueError(f"obs['{spec.key}']: batch size {shape[0]} differs from the other keys' {batch}")
            batch = shape[0]

    def save(self, path: str | os.PathLike) -> Path:
        """Write weights, normalizer and config to one safetensors file, atomically."""
        tensors = {name: t.detach().cpu().contiguous() for name, t in self.state_dict().items()}
        metadata = {_METADATA_KEY: json.dumps({"format": _FORMAT, "config": self.config.to_dict()})}
        with replacing(path, "the policy") as tmp:
            save_file(tensors, tmp, metadata=metadata)
        return Path(path)


def saved_config(path: str | os.PathLike) -> PolicyConfig:
    """The config of a saved policy, read from its header alone (no tensors loaded)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no saved policy here")
    try:
        with safe_open(str(path), framework="pt") as f:
            metadata = f.metadata() or {}
    except Exception as error:  # safetensors raises its own error types for a damaged header
        raise ValueError(f"{path}: not a readable safetensors file ({type(error).__name__}: {error})") from None
    header = json.loads(metadata[_METADATA_KEY]) if _METADATA_KEY in metadata else metadata
    if header.get("format") not in (_FORMAT, _FORMAT_1):
        raise ValueError(
            f"{path}: not a densepolicy file (metadata format {header.get('format')!r}, expected {_FORMAT!r})"
        )
    config = header["config"]
    return PolicyConfig.from_dict(json.loads(config) if isinstance(config, str) else config)


def saved_tensors(path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """A saved policy's weights and normalizer statistics, read whole and each checked finite: a
    training that diverged would otherwise be evaluated, to actions of NaN."""
    try:
        tensors = load_file(str(path))
    except Exception as error:  # a truncated file fails here, with safetensors' own error type
        raise ValueError(f"{path}: not a readable safetensors file ({type(error).__name__}: {error})") from None
    for name, tensor in tensors.items():
        if tensor.is_floating_point() and not torch.isfinite(tensor).all():
            kind = "normalizer statistic" if name.startswith("normalizer.") else "weight"
            raise ValueError(f"{path}: the {kind} {name} holds a non-finite value")
    return tensors


def check_saved(path: str | os.PathLike) -> PolicyConfig:
    """Everything `load_policy` checks of a saved policy, without building it: its header, finite tensors, and
    tensors that are the ones its config makes (compared with a policy on the meta device, which allocates
    nothing: 0.08 s for DP3 at full width). Returns its config."""
    config, tensors = saved_config(path), saved_tensors(path)
    with torch.device("meta"):
        _check_tensors(path, tensors, Policy(config).state_dict())
    return config


def _check_tensors(path: str | os.PathLike, tensors: dict[str, torch.Tensor], expected: dict[str, torch.Tensor]):
    """A header that disagrees with the tensors (an edited file, another version's): one line naming the first
    tensor, not load_state_dict's list of every one. The normalizer makes its statistics as it loads them."""
    for name in sorted(key for key in expected.keys() | tensors.keys() if not key.startswith("normalizer.")):
        if name not in tensors:
            raise ValueError(f"{path}: its config makes the tensor {name}, which the file does not hold")
        if name not in expected:
            raise ValueError(f"{path}: holds the tensor {name}, which its config does not make")
        if tensors[name].shape != expected[name].shape:
            raise ValueError(f"{path}: the tensor {name} is {tuple(tensors[name].shape)}, its config makes "
                             f"{tuple(expected[name].shape)}")  # fmt: skip


def load_policy(path: str | os.PathLike, device: str | torch.device = "cpu", kernels: str = "exact") -> Policy:
    """Rebuild any saved policy from its file, in eval mode, computing with `kernels` (`Policy.use_kernels`)."""
    policy = Policy(saved_config(path), kernels)
    tensors = saved_tensors(path)
    _check_tensors(path, tensors, policy.state_dict())
    policy.load_state_dict(tensors)
    return policy.to(device).eval()
