"""One run = variant x task x seed: its settings from params.yaml, validated up front, and its paths.

A variant (params.yaml `variants`) names a method, a modality, the head and encoder settings and
the optimizer, so that DVC tracks exactly the settings each run depends on. Paths:

    runs/<variant>/<task>/seed<s>/checkpoints/    saved policies, one per test point (DVC-cached)
    results/runs/<variant>/<task>/seed<s>/        train_log.jsonl, eval.json (small, in git)
    .scratch/<variant>/<task>/seed<s>/            resume state of an unfinished run (never an output)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import yaml

from .config import METHODS, MODALITIES, PolicyConfig
from .envs import check_task

PARAMS = Path("params.yaml")
OPTIMIZER_KEYS = ("lr", "betas", "weight_decay", "warmup_steps", "ema")


def load_params(path: str | Path = PARAMS) -> dict:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no params file (run from the repository root)")
    return yaml.safe_load(path.read_text())


def _section(params: dict, name: str, where: str = "params.yaml") -> dict:
    if not isinstance(params.get(name), dict):
        raise ValueError(f"{name}: missing section in {where}")
    return params[name]


@dataclass(frozen=True)
class Run:
    variant: str
    task: str
    seed: int

    @property
    def name(self) -> str:
        return f"{self.variant}/{self.task}/seed{self.seed}"

    @property
    def checkpoint_dir(self) -> Path:
        return Path("runs") / self.name / "checkpoints"

    @property
    def result_dir(self) -> Path:
        return Path("results/runs") / self.name

    @property
    def scratch_dir(self) -> Path:
        return Path(".scratch") / self.name

    @property
    def demo_store(self) -> Path:
        return Path("data/demos") / f"{self.task}.zarr"


def variant_settings(params: dict, variant: str) -> dict:
    """The variant's method, modality, head, encoder and optimizer, checked."""
    variants = _section(params, "variants")
    if variant not in variants:
        raise ValueError(f"variant: unknown value {variant!r}; expected one of {', '.join(variants)}")
    settings = variants[variant]
    name = f"variants.{variant}"
    for key, allowed in (("method", METHODS), ("modality", MODALITIES)):
        if settings.get(key) not in allowed:
            raise ValueError(f"{name}.{key}: unknown value {settings.get(key)!r}; expected one of {', '.join(allowed)}")
    optim = settings.get("optim") or {}
    missing = [key for key in OPTIMIZER_KEYS if key not in optim]
    if missing:
        raise ValueError(f"{name}.optim.{missing[0]}: missing; expected keys {', '.join(OPTIMIZER_KEYS)}")
    if not optim["lr"] > 0:
        raise ValueError(f"{name}.optim.lr: expected > 0, got {optim['lr']}")
    return settings


def train_settings(params: dict) -> dict:
    train = _section(params, "train")
    for key in ("epochs", "eval_every", "batch_size"):
        value = train.get(key)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"train.{key}: expected an integer >= 1, got {value!r}")
    if train["eval_every"] > train["epochs"]:
        raise ValueError(f"train.eval_every: {train['eval_every']} is larger than train.epochs={train['epochs']}; no test point would be saved")
    return train


def policy_config(params: dict, variant: str, store_shapes: dict[str, tuple]) -> PolicyConfig:
    """PolicyConfig of a variant, sized from the demo store (action, proprio and state dimensions)."""
    settings = variant_settings(params, variant)
    encoder = dict(settings.get("encoder") or {})
    if settings["modality"] == "state":
        encoder["state_dim"] = store_shapes["state"][-1]
    return PolicyConfig.from_dict({
        **_section(params, "policy"),
        "method": settings["method"],
        "modality": settings["modality"],
        "action_dim": store_shapes["action"][-1],
        "proprio_dim": store_shapes["agent_pos"][-1],
        "head": settings.get("head"),
        "encoder": encoder,
    })


def check_run(params: dict, run: Run) -> None:
    """Every check that can fail, before any compute."""
    variant_settings(params, run.variant)
    check_task(run.task)
    train_settings(params)
