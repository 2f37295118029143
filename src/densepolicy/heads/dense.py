"""Dense Policy: bidirectional autoregressive action head (Su et al., ICCV 2025, section 3.3).

Generation starts from A^0 = 0, one token in the hidden space. While the sequence is shorter
than the horizon T, it is doubled by the expansion rule and refined by one encoder whose weights
are shared across levels: A^{n+1} = Enc(A^n_up, O). After ceil(log2 T) levels the first T tokens
are projected to actions and trained with an L2 loss against the normalized ground truth; there
is no per-level loss.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ..config import DenseConfig, PolicyConfig
from .transformer import Embedding, Stack, init_bert_weights


def expand(x: torch.Tensor, rule: str) -> torch.Tensor:
    """Double a token sequence (B, L, d) -> (B, 2L, d).

    `paper` (section 3.3): position 2i keeps keyframe i, position 2i+1 averages keyframes i and
    i+1, and the last new position copies the last keyframe.
    `linear`: the authors' released code, linear interpolation with align_corners=False, whose
    interior outputs blend neighbours 0.75 / 0.25.
    """
    if rule == "linear":
        return F.interpolate(x.transpose(1, 2), scale_factor=2, mode="linear", align_corners=False).transpose(1, 2)
    up = x.repeat_interleave(2, dim=1)
    up[:, 1:-1:2] = (x[:, :-1] + x[:, 1:]) / 2
    return up


class DenseEncoder(nn.Module):
    """The shared BERT-style encoder that refines one level: Enc(A^n_up, O) -> A^{n+1}."""

    def __init__(self, cfg: DenseConfig, d_model: int, max_actions: int, n_cond: int):
        super().__init__()
        self.concat = cfg.conditioning == "concat"
        # Concat: positions run over [actions; condition], so the condition's positions shift with L
        # from level to level, as in the authors' BertModel. Cross: positions index actions only.
        self.embed = Embedding(max_actions + (n_cond if self.concat else 0), d_model, cfg.dropout)
        self.memory_position = None if self.concat else nn.Parameter(0.02 * torch.randn(n_cond, d_model))
        self.layers = Stack(
            cfg.n_layers, d_model, cfg.n_heads, cfg.ffn_dim, cfg.dropout, cross_attention=not self.concat
        )

    def forward(self, actions: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        if self.concat:
            hidden = self.layers(self.embed(torch.cat([actions, cond], 1)))
            return hidden[:, : actions.shape[1]]
        return self.layers(self.embed(actions), memory=cond + self.memory_position)


class DenseHead(nn.Module):
    """cond (B, Nc, d) -> normalized actions (B, T, Da) in ceil(log2 T) encoder passes."""

    def __init__(self, config: PolicyConfig):
        super().__init__()
        cfg: DenseConfig = config.head
        self.horizon, self.rule = config.horizon, cfg.expansion
        self.encoder = DenseEncoder(cfg, config.d_model, 2**config.n_levels, config.n_cond_tokens)
        self.to_action = nn.Linear(config.d_model, config.action_dim)
        self.apply(init_bert_weights)

    def forward(self, cond: torch.Tensor) -> torch.Tensor:
        tokens = cond.new_zeros(cond.shape[0], 1, cond.shape[2])  # A^0 = 0: no learned start token
        while tokens.shape[1] < self.horizon:
            tokens = self.encoder(expand(tokens, self.rule), cond)
        return self.to_action(tokens[:, : self.horizon])

    def compute_loss(self, cond, action):
        loss = F.mse_loss(self(cond), action)
        return loss, {"mse": loss.detach()}

    def sample(self, cond, generators=None):  # deterministic: no noise to draw
        return self(cond)
