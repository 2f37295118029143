"""The post-LayerNorm transformer layer shared by the Dense, autoregressive and ACT heads.

One implementation serves all three so that their ablations differ only in what the paper
varies (the order in which actions are generated), not in the layer code. Post-LN as in BERT
(Dense Policy's encoder) and DETR (ACT). Attention supports an optional key/value cache so that
autoregressive decoding adds one step's tokens per pass instead of recomputing the prefix.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

# BERT's LayerNorm epsilon; the authors' encoder is a HuggingFace BertModel.
LAYER_NORM_EPS = 1e-12


class Attention(nn.Module):
    """Multi-head attention with separate q/k/v projections (BERT's layout and parameter count)."""

    def __init__(self, d_model: int, n_heads: int, dropout: float):
        super().__init__()
        self.n_heads, self.dropout = n_heads, dropout
        self.q, self.k, self.v, self.out = (nn.Linear(d_model, d_model) for _ in range(4))

    def forward(self, x, context=None, mask=None, cache: dict | None = None):
        """x (B, L, d) attends to context (B, S, d) (x itself if None). mask (L, S'): True = may attend.

        With `cache`, this pass's keys and values are appended to those of earlier passes, and
        `mask` (if given) covers the cached and new keys together.
        """
        context = x if context is None else context
        q, k, v = self._split(self.q(x)), self._split(self.k(context)), self._split(self.v(context))
        if cache is not None:
            if "k" in cache:
                k, v = torch.cat([cache["k"], k], 2), torch.cat([cache["v"], v], 2)
            cache["k"], cache["v"] = k, v
        p = self.dropout if self.training else 0.0
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=p)
        return self.out(y.transpose(1, 2).flatten(2))

    def _split(self, x):
        return x.unflatten(-1, (self.n_heads, -1)).transpose(1, 2)


class Block(nn.Module):
    """Post-LN layer: x = LN(x + SelfAttn(x)); [x = LN(x + CrossAttn(x, memory))]; x = LN(x + FFN(x))."""

    def __init__(self, d_model, n_heads, ffn_dim, dropout, activation="gelu", cross_attention=False):
        super().__init__()
        self.attn = Attention(d_model, n_heads, dropout)
        self.attn_norm = nn.LayerNorm(d_model, eps=LAYER_NORM_EPS)
        self.cross = Attention(d_model, n_heads, dropout) if cross_attention else None
        self.cross_norm = nn.LayerNorm(d_model, eps=LAYER_NORM_EPS) if cross_attention else None
        act = {"gelu": nn.GELU(), "relu": nn.ReLU()}[activation]
        self.ffn = nn.Sequential(nn.Linear(d_model, ffn_dim), act, nn.Linear(ffn_dim, d_model))
        self.ffn_norm = nn.LayerNorm(d_model, eps=LAYER_NORM_EPS)
        self.drop = nn.Dropout(dropout)

    def forward(self, x, memory=None, mask=None, cache: dict | None = None):
        x = self.attn_norm(x + self.drop(self.attn(x, mask=mask, cache=cache)))
        if self.cross is not None:
            x = self.cross_norm(x + self.drop(self.cross(x, context=memory)))
        return self.ffn_norm(x + self.drop(self.ffn(x)))


class Stack(nn.Module):
    """n identical-shape blocks applied in order; `caches` holds one dict per block."""

    def __init__(self, n_layers, *block_args, **block_kwargs):
        super().__init__()
        self.blocks = nn.ModuleList(Block(*block_args, **block_kwargs) for _ in range(n_layers))

    def forward(self, x, memory=None, mask=None, caches: list[dict] | None = None):
        for i, block in enumerate(self.blocks):
            x = block(x, memory=memory, mask=mask, cache=None if caches is None else caches[i])
        return x


class Embedding(nn.Module):
    """BERT's input embedding for continuous tokens: LN(x + position + token type), then dropout.

    The authors feed `inputs_embeds` with the default token type 0 everywhere, so the type
    embedding acts as one learned bias vector; we keep it for a faithful parameter count.
    """

    def __init__(self, max_positions: int, d_model: int, dropout: float):
        super().__init__()
        self.position = nn.Embedding(max_positions, d_model)
        self.token_type = nn.Parameter(torch.zeros(d_model))
        self.norm = nn.LayerNorm(d_model, eps=LAYER_NORM_EPS)
        self.drop = nn.Dropout(dropout)

    def forward(self, x, start: int = 0):
        positions = torch.arange(start, start + x.shape[1], device=x.device)
        return self.drop(self.norm(x + self.position(positions) + self.token_type))


def init_bert_weights(module: nn.Module) -> None:
    """BERT's initialization: N(0, 0.02) weights, zero biases, unit LayerNorm (use with `Module.apply`)."""
    if isinstance(module, (nn.Linear, nn.Embedding)):
        nn.init.normal_(module.weight, std=0.02)
        if getattr(module, "bias", None) is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, Embedding):
        nn.init.normal_(module.token_type, std=0.02)
