"""Unidirectional autoregressive heads for the paper's ablation (section 4.3): next-token and next-chunk.

Same width, depth and layer code as the Dense encoder, so only the generation order differs.
The sequence is [condition (Nc tokens); start chunk; actions of chunks 0 .. T/k - 2]: chunk c's
output tokens predict the actions of chunk c from the observation and the actions of earlier
chunks. Training uses teacher forcing under a block-causal mask; inference runs T/k sequential
passes, each adding one chunk to a key/value cache (chunk k = 1 is next-token prediction).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ..config import PolicyConfig
from .transformer import Embedding, Stack, init_bert_weights


class AutoregressiveHead(nn.Module):
    """cond (B, Nc, d) -> normalized actions (B, T, Da) in T / chunk_size sequential passes."""

    def __init__(self, config: PolicyConfig):
        super().__init__()
        cfg, d = config.head, config.d_model
        self.horizon, self.chunk, self.n_cond = config.horizon, cfg.chunk_size, config.n_cond_tokens
        self.start = nn.Parameter(torch.zeros(self.chunk, d))
        self.action_in = nn.Linear(config.action_dim, d)
        self.embed = Embedding(self.n_cond + self.horizon, d, cfg.dropout)
        self.layers = Stack(cfg.n_layers, d, cfg.n_heads, cfg.ffn_dim, cfg.dropout)
        self.to_action = nn.Linear(d, config.action_dim)
        self.apply(init_bert_weights)
        nn.init.normal_(self.start, std=0.02)
        self.register_buffer("mask", self._block_causal_mask(), persistent=False)

    def _block_causal_mask(self) -> torch.Tensor:
        """(Nc + T)^2, True = may attend. The condition sees only itself (so it can be cached);
        chunk c sees the condition and chunks 0..c, itself included."""
        group = torch.cat([torch.full((self.n_cond,), -1), torch.arange(self.horizon) // self.chunk])
        return group[None, :] <= group[:, None]

    def forward(self, cond: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Teacher forcing: predictions for all T positions, each seeing only earlier chunks' ground truth."""
        start = self.start.expand(cond.shape[0], -1, -1)
        shifted = self.action_in(action[:, : self.horizon - self.chunk])
        hidden = self.layers(self.embed(torch.cat([cond, start, shifted], 1)), mask=self.mask)
        return self.to_action(hidden[:, self.n_cond :])

    def compute_loss(self, cond, action):
        loss = F.mse_loss(self(cond, action), action)
        return loss, {"mse": loss.detach()}

    def sample(self, cond: torch.Tensor, generators=None) -> torch.Tensor:  # greedy: no noise to draw
        caches = [{} for _ in self.layers.blocks]
        first = torch.cat([cond, self.start.expand(cond.shape[0], -1, -1)], 1)
        n_first = first.shape[1]
        hidden = self.layers(self.embed(first), mask=self.mask[:n_first, :n_first], caches=caches)
        chunks = [self.to_action(hidden[:, self.n_cond :])]
        for start in range(n_first, self.n_cond + self.horizon, self.chunk):
            # The new chunk sees every cached token and itself, so no mask is needed.
            hidden = self.layers(self.embed(self.action_in(chunks[-1]), start=start), caches=caches)
            chunks.append(self.to_action(hidden))
        return torch.cat(chunks, 1)
