"""Action-head parameter counts in the paper's profiling configuration (Figure "inference time & parameters").

The paper counts the action head alone, without the vision backbone, on one 512-d observation
feature plus (for Dense and ACT) the proprio token, with d_model 512, 4 encoder layers, 8 heads,
action dimension 10 and T = 16. `python -m densepolicy.cost.paramcount` prints the README's table.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from torch import nn

from .. import paper
from ..config import PolicyConfig
from ..policy import Policy

PAPER_PARAMS = Path(__file__).resolve().parents[3] / "params-paper.yaml"
METAWORLD_SIZES = {"action": (4,), "agent_pos": (4,), "state": (39,)}
# HuggingFace BertConfig defaults the authors' BertModel inherits but never uses for actions.
BERT_VOCAB, BERT_MAX_POSITIONS, BERT_TOKEN_TYPES = 30522, 512, 2


@dataclass(frozen=True)
class HeadVariant:
    label: str
    method: str
    head: dict
    uses_proprio: bool
    paper_millions: float | None
    note: str


VARIANTS = (
    HeadVariant(
        "Dense Policy",
        "dense",
        {},
        True,
        paper.INFERENCE["Dense"]["parameters_millions"],
        "paper's figure counts a HuggingFace BertModel: see below",
    ),
    HeadVariant(
        "Diffusion (small UNet 256-512, DP in the paper)",
        "diffusion",
        {"down_dims": (256, 512)},
        False,
        paper.INFERENCE["DP"]["parameters_millions"],
        "conditioned on the 512-d observation feature alone, as the paper's count implies",
    ),
    HeadVariant(
        "Diffusion (DP3-size UNet 512-1024-2048)",
        "diffusion",
        {"down_dims": (512, 1024, 2048)},
        False,
        None,
        "DP3's own head; DP3 conditions on 2 x 128-d features, not 512",
    ),
    HeadVariant(
        "ACT (1 decoder layer, as ACT runs)",
        "act",
        {},
        True,
        paper.INFERENCE["ACT"]["parameters_millions"],
        "62.35M matches no head-only count; it probably includes a ResNet-18 trunk",
    ),
    HeadVariant("ACT (7 decoder layers, as ACT declares)", "act", {"n_decoder_layers": 7}, True, None, ""),
    HeadVariant("Next-token (ablation)", "next_token", {}, True, None, "same width and depth as Dense"),
    HeadVariant("Next-chunk, k = 2 (ablation)", "next_chunk", {}, True, None, "same width and depth as Dense"),
)


def profiling_config(
    method: str, head: dict | None = None, uses_proprio: bool = True, horizon: int = 16
) -> PolicyConfig:
    """The paper's profiling setting. The 'state' encoder stands in for the vision backbone, which is not counted."""
    return PolicyConfig(
        method=method, modality="state", action_dim=10, proprio_dim=10 if uses_proprio else 0,
        horizon=horizon, n_obs_steps=1, n_action_steps=horizon, d_model=512, proprio_hidden=(),
        head=head, encoder={"state_dim": 512, "hidden": ()},
    )  # fmt: skip


def n_params(module: nn.Module | None) -> int:
    return sum(p.numel() for p in module.parameters()) if module is not None else 0


def head_parameters(policy: Policy) -> int:
    """Everything but the observation backbone: the action head plus the proprio projection."""
    return n_params(policy.head) + n_params(policy.encoder.proprio)


def bert_equivalent(policy: Policy) -> dict[str, int]:
    """What the authors' BertModel-based Dense head holds on top of ours, table by table."""
    d = policy.config.d_model
    used_positions = policy.head.encoder.embed.position.num_embeddings
    return {
        "word_embeddings (unused)": BERT_VOCAB * d,
        "pooler (unused)": d * d + d,
        "position rows beyond those used": (BERT_MAX_POSITIONS - used_positions) * d,
        "second token type (unused)": (BERT_TOKEN_TYPES - 1) * d,
    }


def rows() -> list[dict]:
    out = []
    for v in VARIANTS:
        policy = Policy(profiling_config(v.method, v.head, v.uses_proprio))
        out.append(
            {"head": v.label, "ours": head_parameters(policy), "paper_millions": v.paper_millions, "note": v.note}
        )
    return out


def markdown() -> str:
    lines = ["| Action head | Parameters (ours) | Paper's figure | Note |", "|---|---:|---:|---|"]
    for row in rows():
        paper = f"{row['paper_millions']:.2f}M" if row["paper_millions"] else "-"
        lines.append(f"| {row['head']} | {row['ours'] / 1e6:.2f}M ({row['ours']:,}) | {paper} | {row['note']} |")
    dense = Policy(profiling_config("dense"))
    extra = bert_equivalent(dense)
    ours = head_parameters(dense)
    lines += ["", f"Dense as a HuggingFace BertModel: {ours:,} (ours)"]
    lines += [f"+ {count:,} {name}" for name, count in extra.items()]
    lines.append(f"= {ours + sum(extra.values()):,} parameters, the paper's {VARIANTS[0].paper_millions}M.")
    return "\n".join(lines + ["", training_markdown()])


# DP3's paper reports its policy at 255M parameters.
DP3_REPORTED_MILLIONS = 255


def training_markdown(params: Path = PAPER_PARAMS) -> str:
    """Whole policies (encoder + head) at the paper profile's training settings, MetaWorld sizes."""
    from ..params.settings import load_settings

    settings = load_settings(params)
    lines = [
        "| Variant (params-paper.yaml, MetaWorld) | Parameters | of which the encoder | Reported |",
        "|---|---:|---:|---|",
    ]
    for variant, reported in (("dense-pointcloud", "-"), ("diffusion-pointcloud", f"DP3: {DP3_REPORTED_MILLIONS}M")):
        policy = Policy(settings.policy_config(variant, METAWORLD_SIZES))
        total, encoder = n_params(policy), n_params(policy.encoder)
        lines.append(f"| `{variant}` | {total / 1e6:.2f}M ({total:,}) | {encoder / 1e6:.3f}M | {reported} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown())
